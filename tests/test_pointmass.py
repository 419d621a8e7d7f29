"""Physics sanity of the point-mass spider, and the contract every model shares."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import compiles_during, table_from_angles, tetrapod_angles

from spider_mjx import anneal, models, objective
from spider_mjx.models import pointmass as pm


def constant_table(model, value=0.5):
    return np.full(model.control_shape, value, np.float32)


def test_contract(pointmass):
    assert pointmass.control_shape == (32, 100)
    assert (pointmass.control_low, pointmass.control_high) == (0.0, 1.0)
    terms = pointmass.evaluate(np.full((3, 32, 100), 0.5, np.float32))
    for key in ("forward_velocity", "lateral_drift", "energy", "smoothness", "height_mean", "heading_change",
                "airborne_fraction", "duty_factor"):
        assert terms[key].shape == (3,)


def test_free_fall_at_g_until_the_feet_land():
    model = models.load("pointmass", drop_height_m=0.5, settle_s=0.0, warmup_s=0.0, duration_s=0.5)
    record = model.trajectory(constant_table(model))
    lowest = record.points_m[:, :, 2].min(axis=1)
    landing = int(np.argmax(lowest <= 0))
    assert landing > 20  # 0.5 m takes about 0.32 s
    t = record.time_s[:landing]
    z = record.body_position_m[:landing, 2]
    acceleration = 2 * np.polyfit(t, z, 2)[0]
    assert abs(acceleration / -9.8 - 1) < 0.01


def test_constant_commands_stand_still_without_energy_gain(pointmass_long):
    record = pointmass_long.trajectory(constant_table(pointmass_long))
    terms = pointmass_long.evaluate(constant_table(pointmass_long)[None])
    assert abs(float(terms["forward_velocity"][0])) < 1e-3
    assert abs(float(terms["lateral_drift"][0])) < 1e-3
    settled = record.time_s >= 1.0
    energy = record.extra["mechanical_energy"][settled]
    # Semi-implicit Euler with damping: no gain beyond float32 rounding of ~10 J totals.
    assert np.max(energy - energy[0]) < 1e-5
    assert record.foot_contact[-1].all()  # standing on all eight feet


@pytest.mark.parametrize("limit_deg", [30.0, 45.0])
def test_length_angle_relation_round_trips(limit_deg):
    radius, gap = 0.01, 0.02
    theta = np.linspace(-np.deg2rad(limit_deg), np.deg2rad(limit_deg), 101)
    length = pm.muscle_length(theta, radius, gap)
    np.testing.assert_allclose(pm.muscle_angle(length, radius, gap), theta, atol=2e-5)
    assert np.all(np.diff(np.asarray(length)) < 0)  # longer muscle, lower angle: monotonic
    # Eq. (2)'s end points: closest (theta = 90 deg) and farthest (-90 deg) points of the joint.
    np.testing.assert_allclose(pm.muscle_length(np.pi / 2, radius, gap), gap, rtol=1e-6)
    np.testing.assert_allclose(pm.muscle_length(-np.pi / 2, radius, gap), gap + 2 * radius, rtol=1e-6)


def test_commands_span_the_joint_arc(pointmass):
    g = pointmass.geometry
    for p, sign in ((0.0, 1.0), (1.0, -1.0)):
        length = g.length_min + p * (g.length_max - g.length_min)
        np.testing.assert_allclose(pm.muscle_angle(length, g.radius, g.gap), sign * g.limit, atol=1e-5)
    np.testing.assert_allclose(np.rad2deg(g.limit[:, :2]), 30.0)  # the paper's 60 degree hip arc


def test_travelling_wave_gait_walks_forward_and_its_mirror_backward(pointmass):
    forward = table_from_angles(pointmass, tetrapod_angles(pointmass, +1.0))
    backward = table_from_angles(pointmass, tetrapod_angles(pointmass, -1.0))
    terms = pointmass.evaluate(np.stack([forward, backward]))
    vx = np.asarray(terms["forward_velocity"])
    assert vx[0] > 0.05 and vx[1] < -0.05, vx
    assert np.all(np.abs(np.asarray(terms["lateral_drift"])) < 0.1 * np.abs(vx) * 2.0)
    # Walking straight, the speed along its heading is its forward speed, backwards too; its turn rate per second.
    np.testing.assert_allclose(terms["path_speed"], vx, rtol=0.05)
    np.testing.assert_allclose(terms["turn_rate"], terms["heading_change"] / pointmass.config.duration_s, rtol=1e-6)


def test_left_right_symmetric_commands_give_no_lateral_drift(pointmass):
    table = np.random.default_rng(0).uniform(size=(8, 4, 100)).astype(np.float32)
    table[4:] = table[:4]  # right legs copy the left: mirror-image motion
    terms = pointmass.evaluate(table.reshape(1, 32, 100))
    assert abs(float(terms["lateral_drift"][0])) < 1e-4
    assert abs(float(terms["heading_change"][0])) < 1e-4
    assert abs(float(terms["forward_velocity"][0])) > 1e-3  # it does move, just straight


@pytest.mark.slow
def test_random_and_extreme_candidates_never_give_nan(pointmass_long):
    rng = np.random.default_rng(1)
    tables = rng.uniform(size=(1000, 32, 100)).astype(np.float32)
    tables[:100] = rng.integers(0, 2, size=(100, 32, 100))  # bang-bang
    tables[100] = 0.0
    tables[101] = 1.0
    terms = jax.device_get(pointmass_long.evaluate(tables))
    for name, value in terms.items():
        assert np.all(np.isfinite(value)), name
    assert np.all(np.asarray(terms["height_mean"]) > 0)


@pytest.mark.production_compiler
def test_batch_equals_one_by_one(pointmass):
    tables = np.random.default_rng(2).uniform(size=(4, 32, 100)).astype(np.float32)
    batch = jax.device_get(pointmass.evaluate(tables))
    for i in range(4):
        single = jax.device_get(pointmass.evaluate(tables[i : i + 1]))
        for name in batch:
            np.testing.assert_allclose(batch[name][i], single[name][0], rtol=1e-4, atol=1e-6)


@pytest.mark.production_compiler
def test_slices_give_the_whole_batch_s_terms(pointmass):
    tables = np.random.default_rng(3).uniform(size=(4, 32, 100)).astype(np.float32)
    whole = jax.device_get(pointmass.evaluate(tables))  # the program of test_batch_equals_one_by_one's batch
    sliced = jax.device_get(models.variant(pointmass, slice_candidates=3).evaluate(tables))
    for name in whole:  # two slices of 3 (two padding tables); float32 rounding of the batch width only
        np.testing.assert_allclose(sliced[name], whole[name], rtol=1e-4, atol=1e-6)


@pytest.mark.production_compiler
def test_trajectory_matches_evaluate(pointmass):
    table = table_from_angles(pointmass, tetrapod_angles(pointmass))
    record = pointmass.trajectory(table)
    terms = pointmass.evaluate(table[None])
    scored = record.scored
    start = record.body_position_m[~scored][-1]
    end = record.body_position_m[scored][-1]
    np.testing.assert_allclose((end[0] - start[0]) / pointmass.config.duration_s, terms["forward_velocity"][0], rtol=1e-5)
    assert record.points_m.shape == (len(record.time_s), 33, 3)


def test_a_perturbed_start_runs_the_nominal_program_turned_raised_or_shifted(pointmass):
    table = table_from_angles(pointmass, tetrapod_angles(pointmass))
    shift = 7  # ticks
    nominal, rolled = (jax.device_get(pointmass.evaluate(t[None])) for t in (table, np.roll(table, -shift, axis=1)))
    nominal_path = pointmass.trajectory(table).body_position_m
    with compiles_during() as compiles:
        turned = jax.device_get(models.variant(pointmass, start_heading_rad=0.5).evaluate(table[None]))
        shifted = jax.device_get(models.variant(pointmass, phase_offset_s=shift * pointmass.config.tick_s)
                                 .evaluate(table[None]))
        raised_path = models.variant(pointmass, start_raise_m=0.005).trajectory(table).body_position_m
    assert compiles == []  # the start is an input of the compiled evaluation, not a constant of it
    # Flat ground and isotropic friction: the turned start walks the same in its own frame.
    for name in ("forward_velocity", "lateral_drift", "heading_change", "energy"):
        np.testing.assert_allclose(turned[name], nominal[name], rtol=1e-3, atol=1e-4, err_msg=name)
    # Starting the table 7 ticks into its cycle is running the table rolled by 7 columns.
    for name in nominal:
        np.testing.assert_allclose(shifted[name], rolled[name], rtol=1e-5, atol=1e-6, err_msg=name)
    # Raised 5 mm, the body falls freely through the first tick (semi-implicit Euler's fall over its sub-steps).
    cfg = pointmass.config
    dt = cfg.tick_s / cfg.substeps
    fall = cfg.gravity_m_per_s2 * dt**2 * sum(range(1, cfg.substeps + 1))
    assert raised_path[0, 2] == pytest.approx(pointmass.geometry.start_height + 0.005 - fall, abs=1e-6)
    assert nominal_path[0, 2] > raised_path[0, 2] - 0.005 + 1e-4  # while the nominal start's feet already push
    assert nominal["forward_velocity"][0] > 0.05


def test_bad_controls_and_settings_refused(pointmass):
    with pytest.raises(ValueError, match="shape"):
        pointmass.evaluate(np.zeros((2, 16, 4), np.float32))
    with pytest.raises(ValueError, match="lie in"):
        pointmass.evaluate(np.full((1, 32, 100), 1.5, np.float32))
    with pytest.raises(ValueError, match="finite"):
        pointmass.evaluate(np.full((1, 32, 100), np.nan, np.float32))
    with pytest.raises(ValueError, match="unknown point-mass setting"):
        models.load("pointmass", legs=6)
    with pytest.raises(ValueError, match="finite number"):
        models.load("pointmass", femur_m=float("nan"))
    for bad in (0, 2.5):
        with pytest.raises(ValueError, match="slice_candidates must be a positive integer"):
            models.load("pointmass", slice_candidates=bad)
    with pytest.raises(ValueError, match="unknown model"):
        models.load("hexapod")


def test_annealing_improves_forward_velocity_over_random_controls():
    model = models.load("pointmass", duration_s=0.5, settle_s=0.2, warmup_s=0.0)
    chains = 8
    x0 = jax.random.uniform(jax.random.key(0), (chains, 3200))
    weights = objective.weight_matrix(objective.Weights(velocity=1.0), chains)
    start = jax.device_get(model.evaluate(np.asarray(x0).reshape(chains, 32, 100)))["forward_velocity"]
    cfg = anneal.AnnealConfig(low=0.0, high=1.0, iterations=100, chunk_size=100, move_fraction=0.05)
    result = anneal.run(objective.energy_function(model), x0, key=1, config=cfg, chain_params=weights)
    best = np.asarray(result.best_aux["forward_velocity"])
    assert best.max() > start.max() + 0.05
    assert np.median(best) > np.median(start) + 0.05


def test_gradients_match_finite_differences_in_the_air():
    # In the air nothing switches (no contact), so the terms are smooth in the commands.
    model = models.load("pointmass", drop_height_m=0.5, settle_s=0.0, warmup_s=0.0, duration_s=0.2)
    table = jnp.asarray(np.random.default_rng(4).uniform(0.2, 0.8, (1, 32, 100)).astype(np.float32))
    direction = jnp.asarray(np.random.default_rng(5).normal(size=(1, 32, 100)).astype(np.float32))
    energy = lambda t: model.terms(t)["energy"].sum()  # internal forces move only the joints in the air
    analytic = float(jnp.vdot(jax.grad(energy)(table), direction))
    step = 1e-2
    numeric = (float(energy(table + step * direction)) - float(energy(table - step * direction))) / (2 * step)
    assert abs(analytic) > 1e-3
    assert abs(analytic - numeric) < 0.005 * abs(analytic), (analytic, numeric)
