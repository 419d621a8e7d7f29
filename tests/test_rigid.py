"""The rigid-body spider: its MJCF, physics sanity, and agreement of the MJX and MuJoCo C backends."""

import importlib.util

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import compiles_during

from spider_mjx import models, objective
from spider_mjx.models import rigid
from spider_mjx.models.rigid import alternating_gait, comparison_gaits


def test_mjcf_structure(rigid_c):
    m = rigid_c.mj_model
    legs = [m.body(f"{leg}_leg") for leg in rigid.LEGS.names]
    azimuth = np.sort(np.rad2deg(np.arctan2([b.pos[1] for b in legs], [b.pos[0] for b in legs])))
    np.testing.assert_allclose(np.diff(azimuth), 40.0, atol=1e-6)
    for b in legs:
        capsules = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b.id and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE]
        assert len(capsules) == 3
    hinges = [j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    assert len(hinges) == 16
    np.testing.assert_allclose(np.rad2deg(m.jnt_range[hinges]), [[-30, 30]] * 16, atol=1e-9)
    assert m.nu == 16 and rigid_c.control_shape == (16, 4)
    body = m.geom(rigid.ROOT_BODY)
    assert body.type == mujoco.mjtGeom.mjGEOM_SPHERE
    # Each hip's two axes are perpendicular (a universal joint).
    for leg in rigid.LEGS.names:
        assert abs(np.dot(m.joint(f"{leg}_hip_yaw").axis, m.joint(f"{leg}_hip_pitch").axis)) < 1e-12
    # Only the floor meets the tarsi and the body.
    floor = m.geom("floor").id
    colliding = [g for g in range(m.ngeom) if g != floor and (m.geom_contype[floor] & m.geom_conaffinity[g]
                                                              or m.geom_contype[g] & m.geom_conaffinity[floor])]
    names = sorted(m.geom(g).name for g in colliding)
    assert names == sorted([rigid.ROOT_BODY] + [f"{leg}_tarsus" for leg in rigid.LEGS.names])
    assert all(m.geom_contype[g] == 0 for g in colliding)  # so they never meet each other


def test_zero_commands_stand_still(rigid_c):
    terms = rigid_c.evaluate(np.zeros((1, 16, 4), np.float32))
    assert abs(terms["forward_velocity"][0]) < 1e-3
    assert abs(terms["lateral_drift"][0]) < 1e-3
    assert terms["airborne_fraction"][0] == 0.0 and terms["duty_factor"][0] == 1.0


def test_alternating_gait_walks_forward_and_its_mirror_backward(rigid_c):
    terms = rigid_c.evaluate(np.stack([alternating_gait(+1.0), alternating_gait(-1.0)]))
    vx = terms["forward_velocity"]
    assert vx[0] > 0.05 and vx[1] < -0.05, vx
    assert np.all(terms["energy"] > 0)


@pytest.mark.production_compiler
def test_backends_agree_on_qpos_over_the_first_fifth_of_a_second():
    kw = dict(settle_s=0.0, warmup_s=0.0, duration_s=0.2)
    c, x = models.load("rigid", backend="mujoco", **kw), models.load("rigid", backend="mjx", **kw)
    rng = np.random.default_rng(0)
    for table in (alternating_gait(), rng.uniform(c.control_low, c.control_high, (16, 4)).astype(np.float32)):
        qc, qx = c.trajectory(table).extra["qpos"], x.trajectory(table).extra["qpos"]
        assert qc.shape == qx.shape == (20, c.mj_model.nq)
        np.testing.assert_allclose(qx, qc, atol=1e-4, rtol=0)


@pytest.mark.production_compiler
def test_backends_agree_on_forward_velocity_of_full_evaluations():
    # The paper's window, 3.5 s simulated. Over it MJX's float32 rounding, which contacts amplify, moves single gaits
    # by up to 2.6 mm/s when only XLA's optimization level changes (11.6% of a slow one), their median by up to 2.54%
    # (experiments/backend_rounding.py, docs/results.md): the check is of the physics, not of one compiler's rounding.
    c, x = (models.load("rigid", backend=backend, warmup_s=0.0) for backend in ("mujoco", "mjx"))
    tables = comparison_gaits(np.random.default_rng(1), 8, 0, c.control_low, c.control_high)
    vc = c.evaluate(tables)["forward_velocity"]
    vx = np.asarray(x.evaluate(tables)["forward_velocity"])
    assert np.all(np.abs(vc) > 0.01), vc  # the comparison is of candidates that move
    difference = np.abs(vx - vc)
    assert np.median(difference / np.abs(vc)) < 0.05, difference / np.abs(vc)
    # Each within 0.05 body lengths/s or 5% of its speed: the walking gaits move about 2 body lengths/s since the set
    # point stops at the joint's limit, and the rounding's spread grows with a gait's speed.
    assert np.all(difference < np.maximum(0.05 * c.body_length_m, 0.05 * np.abs(vc))), difference


@pytest.mark.production_compiler
@pytest.mark.slow
def test_mjx_terms_reduced_in_the_loop_equal_terms_from_every_physics_step(rigid_mjx):
    from spider_mjx.models import rigid

    tables = np.stack([alternating_gait(), alternating_gait(direction=-1.0)])
    reduced = jax.device_get(rigid_mjx.evaluate(tables))
    # Batched like the evaluation: a lone candidate's physics rounds differently, and gaits are chaotic.
    _, sensors = rigid_mjx.physics_steps(tables)
    records = rigid.tick_records(np.asarray(sensors), rigid_mjx.substeps, rigid_mjx.layout, rigid_mjx.dt, np)
    full = rigid.terms_from_records(records, tables, rigid_mjx.layout, rigid_mjx.config, np)
    for name, value in full.items():
        np.testing.assert_allclose(reduced[name], value, rtol=1e-5, atol=1e-7, err_msg=name)


@pytest.mark.slow
def test_mjx_runs_another_start_on_the_nominal_program_turned_raised_shifted_or_flipped():
    nominal = models.load("rigid", backend="mjx", duration_s=1.0, warmup_s=0.5)
    gait = alternating_gait()
    tables = np.stack([gait, np.roll(gait, -1, axis=1)])  # the second: one value (25 ticks) into its cycle
    walked, rolled = (jax.device_get(nominal.evaluate(t[None])) for t in tables)
    qpos, _ = nominal.physics_steps(gait[None])
    with compiles_during() as compiles:
        turned = jax.device_get(models.variant(nominal, start_heading_rad=np.pi / 2).evaluate(gait[None]))
        shifted = jax.device_get(models.variant(nominal, phase_offset_s=0.25).evaluate(gait[None]))
        raised_qpos, _ = models.variant(nominal, start_raise_m=0.005).physics_steps(gait[None])
        flipped = jax.device_get(models.variant(nominal, start_pose="upside-down").evaluate(gait[None]))
    assert compiles == []  # the start is an input of the compiled evaluation and replay, not a constant of them
    assert walked["forward_velocity"][0] > 0.05
    # Flat ground, isotropic friction: turned a quarter turn, the gait walks as far along its own heading (scored
    # along +x instead, it would not move forward at all but sideways by its whole path). Within 15%: float32
    # rounding, which contacts amplify, moves single gaits by up to 11.6% (test_backends_agree_on_forward_velocity...).
    np.testing.assert_allclose(turned["forward_velocity"], walked["forward_velocity"], rtol=0.15)
    np.testing.assert_allclose(turned["lateral_drift"], walked["lateral_drift"], atol=0.1 * nominal.body_length_m)
    np.testing.assert_allclose(turned["heading_change"], walked["heading_change"], atol=0.05)
    # Starting the table one value (0.25 s) into its cycle is running the table rolled by one column.
    for name in walked:
        np.testing.assert_allclose(shifted[name], rolled[name], rtol=1e-5, atol=1e-7, err_msg=name)
    # Raised 5 mm, the body starts 5 mm higher (less its fall through the first 5 ms step).
    assert 0.005 - 2e-4 < raised_qpos[0, 0, 2] - qpos[0, 0, 2] <= 0.005 + 1e-6
    # Started on its back, it does not right itself with a walking gait.
    assert flipped["highest_up"][0] < -0.5 < walked["lowest_up"][0]


@pytest.mark.parametrize("backend", ["mujoco", pytest.param("mjx", marks=pytest.mark.slow)])
def test_nan_candidate_gets_infinite_energy_and_spreads_nowhere(backend, rigid_c, rigid_mjx):
    model = rigid_c if backend == "mujoco" else rigid_mjx
    tables = np.tile(alternating_gait(), (8, 1, 1)) * np.linspace(0.2, 1.0, 8)[:, None, None]
    dirty = tables.copy()
    dirty[3, 5, 2] = np.nan
    energy = objective.energy_function(model)
    weights = objective.weight_matrix(rigid.PRESETS["ev-lateral"], 8)
    e_clean, _ = jax.jit(energy)(jnp.asarray(tables.reshape(8, -1)), weights)
    e_dirty, _ = jax.jit(energy)(jnp.asarray(dirty.reshape(8, -1)), weights)
    e_clean, e_dirty = np.asarray(e_clean), np.asarray(e_dirty)
    assert np.isinf(e_dirty[3]) and np.all(np.isfinite(e_clean))
    keep = np.arange(8) != 3
    np.testing.assert_array_equal(e_dirty[keep], e_clean[keep])


def test_batch_equals_one_by_one(rigid_c):
    tables = np.random.default_rng(2).uniform(-3.0, 3.0, (3, 16, 4)).astype(np.float32)
    batch = rigid_c.evaluate(tables)
    for i in range(3):
        single = rigid_c.evaluate(tables[i : i + 1])
        for name in batch:
            np.testing.assert_allclose(batch[name][i], single[name][0], rtol=1e-6, atol=1e-8)


def test_default_backend_is_mujoco_on_cpu():
    assert rigid.default_backend() == "mujoco"
    assert models.load("rigid").backend == "mujoco"


def test_bad_settings_refused(monkeypatch):
    with pytest.raises(ValueError, match="backend"):
        models.load("rigid", backend="ode")
    with pytest.raises(ValueError, match="mjx_impl must be one of jax, warp"):
        models.load("rigid", mjx_impl="cuda")
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    with pytest.raises(ValueError, match="warp-lang"):
        models.load("rigid", mjx_impl="warp")
    monkeypatch.undo()
    with pytest.raises(ValueError, match="timestep"):
        models.load("rigid", timestep_s=0.003)
    with pytest.raises(ValueError, match="unknown rigid-spider setting"):
        models.load("rigid", legs=6)
    with pytest.raises(ValueError, match="lie in"):
        models.load("rigid", backend="mujoco").evaluate(np.full((1, 16, 4), 9.0, np.float32))


def test_evenly_spaced_sensor_addresses_are_read_as_slices_and_others_as_indices():
    addresses = [9, 12, 15, 18]
    view = rigid.strided(addresses)
    assert isinstance(view, slice) and np.arange(40)[view].tolist() == addresses
    for uneven in ([1, 2, 4], [5], [3, 2, 1]):
        np.testing.assert_array_equal(rigid.strided(uneven), uneven)


def test_warp_buffers_hold_every_contact_a_rollout_makes(rigid_c):
    contacts, rows = rigid.warp_capacity(rigid_c.mj_model)
    assert (contacts, rows) == (8 * 2 + 1, 17 * 3 + 16)  # capsule tarsi 2 each, the body 1; elliptic cones; hip limits
    m, d = rigid_c.mj_model, mujoco.MjData(rigid_c.mj_model)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    rng = np.random.default_rng(2)
    most_contacts = most_rows = 0
    for step in range(400):  # 2 s of random commands: feet and body on and off the floor
        d.ctrl[:] = rng.uniform(rigid_c.control_low, rigid_c.control_high, m.nu)
        mujoco.mj_step(m, d)
        most_contacts, most_rows = max(most_contacts, d.ncon), max(most_rows, d.nefc)
    assert 0 < most_contacts <= contacts and 0 < most_rows <= rows


@pytest.mark.slow
def test_mjx_on_warp_agrees_with_mujoco_c_once_the_solver_converges():
    pytest.importorskip("warp")
    # MJX's own FFI path to MuJoCo Warp (mjx_impl='warp'; tests/test_warp.py checks the warp backend). At the MJCF's
    # 4 Newton iterations the solver stops short of convergence and MuJoCo Warp's solver, which is not MuJoCo C's
    # step for step, ends elsewhere (docs/performance.md); converged, the three implementations agree.
    kw = dict(duration_s=0.5, warmup_s=0.0, solver_iterations=30)
    c, w = models.load("rigid", backend="mujoco", **kw), models.load("rigid", backend="mjx", mjx_impl="warp", **kw)
    tables = comparison_gaits(np.random.default_rng(0), 2, 2, c.control_low, c.control_high)
    tc, tw = c.evaluate(tables), jax.device_get(w.evaluate(tables))
    assert np.all(np.abs(tc["forward_velocity"][:2]) > 0.01), tc["forward_velocity"]  # the two walking gaits move
    np.testing.assert_allclose(tw["forward_velocity"], tc["forward_velocity"], rtol=1e-3)
    np.testing.assert_allclose(tw["energy"], tc["energy"], rtol=1e-3)
    np.testing.assert_allclose(w.trajectory(tables[0]).extra["qpos"], c.trajectory(tables[0]).extra["qpos"], atol=1e-3)


def _hips_at_limits(spider, table, seconds):
    """The share of hip joints within 1 degree of a limit at each of ``seconds`` after the settle phase."""
    hips = spider.trajectory(table).extra["qpos"][:, 7:]
    near = np.abs(np.abs(hips) - rigid.JOINT_LIMIT_RAD) < np.radians(1.0)
    ticks = spider.config.settle_ticks + np.round(np.asarray(seconds) / spider.config.tick_s).astype(int) - 1
    return near.mean(axis=1)[ticks]


def _per_period_forward(spider, table):
    """Forward displacement (m) of the body in every control period after the settle phase."""
    body = spider.trajectory(table).body_position_m
    ends = spider.config.settle_ticks - 1 + spider.period_ticks * np.arange(int(spider.config.duration_s) + 1)
    return np.diff(body[ends, 0])


def test_a_drifting_table_pins_the_hips_only_where_the_set_point_winds_up(rigid_c):
    # The diagnosis of Experiment II's transients: a row whose values do not sum to zero moves its set point by its
    # mean each period. Wound up past the joint's limit (the MJCF as read before), the set point never comes back and
    # the hips stay on their limits within a few periods; held at the limit, it leaves it when the command reverses.
    wound = models.variant(rigid_c, windup=True, duration_s=6.0, warmup_s=0.0)
    held = models.variant(rigid_c, duration_s=6.0, warmup_s=0.0)
    tables = np.random.default_rng(0).uniform(rigid_c.control_low, rigid_c.control_high, (3, 16, 4)).astype(np.float32)
    assert np.median(np.abs(tables.mean(axis=-1))) > 0.3  # rad/s: most rows drift, by 0.075 rad a period or more
    for table in tables:
        assert _hips_at_limits(wound, table, [5.0, 6.0]).min() >= 0.8
        assert _hips_at_limits(held, table, np.arange(5.0, 6.0, 0.1)).mean() <= 0.6


@pytest.mark.parametrize("backend", ["mujoco", pytest.param("mjx", marks=pytest.mark.slow)])
def test_a_periodic_table_moves_the_body_the_same_each_period_from_its_second_on(backend):
    # The alternating tetrapod's rows sum to zero: the set points return every period, and so does the stride.
    spider = models.load("rigid", backend=backend, duration_s=6.0, warmup_s=0.0)
    steps = _per_period_forward(spider, rigid.alternating_gait())
    assert np.median(steps[1:]) > 0.15  # m per 1-s period: 1.5 body lengths/s and more
    np.testing.assert_allclose(steps[1:], np.median(steps[1:]), rtol=0.05)
    wound = _per_period_forward(models.load("rigid", backend=backend, duration_s=6.0, warmup_s=0.0, windup=True),
                                rigid.alternating_gait())
    assert np.median(wound[1:]) < 0.6 * np.median(steps[1:])  # a set point wound past the limit loses most strides
