"""The rigid spider's warp backend (the whole evaluation in MuJoCo Warp) and the model levers it is measured with."""

import importlib.util

import mujoco
import numpy as np
import pytest

from spider_mjx import cli, models
from spider_mjx.models import rigid
from spider_mjx.models.contract import TERM_NAMES
from spider_mjx.models.rigid import alternating_gait, comparison_gaits

# Scored over two control periods of 0.4 s (so the steadiness term is a spread), started turned and phase-shifted,
# with a converged solver: MuJoCo Warp and MuJoCo C then agree (docs/performance.md).
WINDOW = dict(settle_s=0.05, warmup_s=0.05, duration_s=0.8, period_s=0.4, start_heading_rad=0.5,
              phase_offset_s=0.1, solver_iterations=30)


def fidelity_tables(model, seed=0):
    return comparison_gaits(np.random.default_rng(seed), 2, 2, model.control_low, model.control_high)


@pytest.fixture(scope="module")
def warp_and_c():
    pytest.importorskip("warp")
    return models.load("rigid", backend="warp", **WINDOW), models.load("rigid", backend="mujoco", **WINDOW)


def test_kernel_sums_give_the_terms_of_the_recorded_steps(warp_and_c):
    warp, _ = warp_and_c
    tables = fidelity_tables(warp)
    terms = warp.evaluate(tables)
    # The same physics recorded step by step, scored by the records' definitions (rigid.terms).
    qpos, sensors = warp.physics_steps(tables)
    records = rigid.tick_records(sensors.astype(np.float64), warp.substeps, warp.layout, warp.dt, np)
    expected = rigid.terms_from_records(records, tables, warp.layout, warp.config, np)
    assert set(terms) == set(expected) == set(TERM_NAMES)
    for name in expected:
        np.testing.assert_allclose(terms[name], expected[name], rtol=1e-4, atol=1e-6, err_msg=name)
    assert np.all(terms["steadiness"] > 0) and np.all(terms["energy"] > 1.0) and terms["forward_velocity"][0] > 0.05
    assert np.all(terms["duty_factor"] > 0.1) and qpos.shape == (4, sensors.shape[1], warp.mj_model.nq)
    # A batch is independent of what else it holds, and an evaluation of what came before.
    again = warp.evaluate(tables[1:3])
    for name in expected:
        np.testing.assert_allclose(again[name], terms[name][1:3], rtol=1e-5, atol=1e-7, err_msg=name)


def test_cuda_graphs_compute_what_the_kernels_one_by_one_do(warp_and_c):
    warp, _ = warp_and_c
    rollout = warp.warp_rollout()
    if not rollout.use_graphs:
        pytest.skip("no CUDA device: the kernels run one by one, as the test above checks")
    tables = fidelity_tables(warp)
    graphed = rollout.sums(tables)  # one captured graph per tick
    rollout.use_graphs = False
    try:
        one_by_one = rollout.sums(tables)
    finally:
        rollout.use_graphs = True
    assert np.isfinite(graphed[0]).all()
    for a, b in zip(graphed, one_by_one):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)


def test_warp_agrees_with_mujoco_c_once_the_solver_converges(warp_and_c):
    warp, c = warp_and_c
    tables = fidelity_tables(c)
    tw, tc = warp.evaluate(tables), c.evaluate(tables)
    # float32 against float64 over 0.9 s of contacts (at the MJCF's 4 iterations they are tens of percent apart): in
    # one of the random tables a foot touches down one physics step apart 0.15 s in (a contact's onset is a threshold),
    # which parts its speed by 0.7%, its energy by 1% and its heading by 0.03 rad; the other three agree to 1e-5.
    def agree(name, rtol, atol):
        return np.isclose(tw[name], tc[name], rtol=rtol, atol=atol)

    strict = agree("forward_velocity", 3e-3, 2e-5) & agree("energy", 1e-3, 0.0) & agree("heading_change", 0.0, 5e-3)
    assert strict.sum() >= 3, strict
    assert np.all(agree("forward_velocity", 2e-2, 2e-5) & agree("energy", 3e-2, 0.0) & agree("heading_change", 0.0, 0.05)
                  & agree("path_speed", 2e-2, 2e-5))
    np.testing.assert_allclose(warp.trajectory(tables[0]).extra["qpos"], c.trajectory(tables[0]).extra["qpos"],
                               atol=1e-3)
    assert warp.reference_simulator == {"backend": "mujoco"}  # its gaits are validated in MuJoCo C


def test_sphere_foot_tips_touch_where_the_capsules_ended(rigid_c):
    spheres = models.load("rigid", backend="mujoco", foot_tips="sphere")
    m = spheres.mj_model
    assert rigid.warp_capacity(m) == (8 + 1, 9 * 3 + 16)  # one contact per foot and one for the body
    assert spheres.total_mass_kg == pytest.approx(rigid_c.total_mass_kg, abs=1e-12)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_kinematics(m, d)
    for leg in rigid.LEGS.names:
        tip = m.geom(f"{leg}_tip")
        assert tip.type == mujoco.mjtGeom.mjGEOM_SPHERE and tip.conaffinity[0] == 1
        assert m.geom(f"{leg}_tarsus").conaffinity[0] == 0
        np.testing.assert_allclose(d.geom_xpos[tip.id], d.site_xpos[m.site(f"{leg}_foot").id], atol=1e-12)
    # A walking gait's capsules touch the floor with their tips: the two bodies walk alike.
    gait = alternating_gait()[None]
    v_capsule = rigid_c.evaluate(gait)["forward_velocity"][0]
    v_sphere = spheres.evaluate(gait)["forward_velocity"][0]
    assert v_capsule > 0.02 and v_sphere == pytest.approx(v_capsule, rel=0.05)
    amputated = models.load("rigid", backend="mujoco", foot_tips="sphere", disabled_legs=("L1",))
    assert amputated.mj_model.geom("L1_tip").conaffinity[0] == 0


def test_levers_set_the_physics_options():
    m = models.load("rigid", backend="mujoco", cone="pyramidal", integrator="implicitfast").mj_model
    assert m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    default = models.load("rigid", backend="mujoco").mj_model
    assert default.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and default.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER


def test_bad_warp_settings_are_refused(monkeypatch):
    with pytest.raises(ValueError, match="foot_tips must be one of capsule, sphere"):
        models.load("rigid", foot_tips="cube")
    with pytest.raises(ValueError, match="cone must be one of elliptic, pyramidal"):
        models.load("rigid", cone="round")
    with pytest.raises(ValueError, match="integrator must be one of Euler, implicitfast"):
        models.load("rigid", integrator="RK4")
    with pytest.raises(ValueError, match="backend='warp' sizes its contacts for the flat floor only"):
        models.load("rigid", backend="warp", terrain="slope:5")
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    with pytest.raises(ValueError, match=r"backend='warp' needs NVIDIA Warp: pip install -e '.\[warp\]'"):
        models.load("rigid", backend="warp")


def test_the_command_line_refuses_warp_on_terrain_in_one_sentence(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["anneal", "--model", "rigid", "--backend", "warp", "--terrain", "steps:0.01",
                     "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "flat floor only" in err and len(err.splitlines()) == 1
    assert not out.exists()
