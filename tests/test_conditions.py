"""Lost legs, terrain, start poses and righting: what they do to both spiders, and the sentences for bad settings."""

import numpy as np
import pytest

from conftest import table_from_angles, tetrapod_angles
from spider_mjx import cli, models, terrain
from spider_mjx.models import rigid
from spider_mjx.legs import SPIDER
from spider_mjx.models.rigid import alternating_gait


def test_terrain_heights_and_slopes():
    x = np.linspace(-1.0, 4.0, 501)
    y = np.linspace(-0.5, 0.5, 501)
    slope = terrain.parse("slope:10")
    np.testing.assert_allclose(slope.height(x, y), np.tan(np.radians(10)) * x, atol=1e-12)
    steps = terrain.parse("steps:0.02").height(x, 0 * x)
    assert steps[x < terrain.STEP_START_M].max() == 0.0 and np.all(np.diff(steps) >= 0)
    assert steps.max() == pytest.approx(0.02 * terrain.STEP_COUNT)
    rough = terrain.parse("rough:0.01,3")
    gx, gy = terrain.grid()
    assert rough.height(gx, gy).max() == pytest.approx(0.01, rel=1e-9)
    assert rough.height(gx, gy).std() > 0.001  # bumps, not a plane
    # The slopes are the height's derivatives (finite differences).
    h, hx, hy = rough.height_and_slope(x, y)
    eps = 1e-6
    np.testing.assert_allclose(hx, (rough.height(x + eps, y) - rough.height(x - eps, y)) / (2 * eps), atol=1e-6)
    np.testing.assert_allclose(hy, (rough.height(x, y + eps) - rough.height(x, y - eps)) / (2 * eps), atol=1e-6)
    assert terrain.parse(rough.spec) == rough and terrain.parse(slope.spec) == slope


@pytest.mark.parametrize("spec, says", [("slope:90", "strictly between -90 and 90"), ("slope:-95", "between"),
                                        ("steps:-0.01", "positive"), ("steps:0", "positive"),
                                        ("rough:0,1", "positive"), ("rough:0.01", "must be flat"), ("hills", "flat")])
def test_bad_terrain_is_one_sentence(spec, says):
    with pytest.raises(ValueError, match=says):
        terrain.parse(spec)


def test_the_point_mass_spider_walks_slower_uphill_and_faster_downhill(pointmass):
    table = table_from_angles(pointmass, tetrapod_angles(pointmass))
    speed = {}
    for spec in ("slope:10", "slope:-10"):
        model = models.load("pointmass", duration_s=2.0, warmup_s=0.0, terrain=spec)
        standing = model.trajectory(np.full(model.control_shape, 0.5, np.float32))
        # Standing still on the slope, it rests on the ground under it and, once it has landed, does not slide.
        assert standing.foot_contact[-1].sum() >= 4
        landed = standing.time_s >= 1.0
        assert np.ptp(standing.body_position_m[landed, 0]) < 0.001
        speed[spec] = float(model.evaluate(table[None])["forward_velocity"][0])
    flat = float(pointmass.evaluate(table[None])["forward_velocity"][0])
    assert speed["slope:10"] < flat < speed["slope:-10"], (speed, flat)


@pytest.fixture(scope="module")
def damaged():
    kw = dict(duration_s=1.0, warmup_s=0.0)
    return {loss: models.load("pointmass", disabled_legs=("L1", "R3"), leg_loss=loss, **kw)
            for loss in ("amputated", "limp", "held")}


def test_a_lost_legs_rows_do_nothing_and_an_amputated_leg_is_gone(damaged, pointmass):
    table = table_from_angles(pointmass, tetrapod_angles(pointmass))
    other = table.copy()
    for leg in (0, 6):  # L1 and R3: their four rows each
        other[4 * leg : 4 * leg + 4] = 1.0 - other[4 * leg : 4 * leg + 4]
    for loss, model in damaged.items():
        terms = model.evaluate(np.stack([table, other]))
        for name, value in terms.items():
            assert np.asarray(value)[0] == np.asarray(value)[1], (loss, name)
    amputated, limp = damaged["amputated"], damaged["limp"]
    assert amputated.total_mass_kg == pytest.approx(pointmass.total_mass_kg - 2 * 4 * 0.02)
    assert limp.total_mass_kg == pointmass.total_mass_kg
    trajectory = amputated.trajectory(table)
    assert not trajectory.foot_contact[:, [0, 6]].any() and trajectory.foot_contact[:, 1].any()
    # Drawn without the amputated legs, the limp ones grey.
    assert len(amputated.drawing.segments) == len(pointmass.drawing.segments) - 2 * 4
    assert amputated.drawing.point_radii_m[amputated.drawing.foot_points[[0, 6]]].max() == 0
    assert np.all(np.any(limp.drawing.segment_rgba[:4] != pointmass.drawing.segment_rgba[:4], axis=1))
    assert np.all(limp.drawing.segment_rgba[4:8] == pointmass.drawing.segment_rgba[4:8])


def test_a_held_leg_keeps_its_mass_up_off_the_ground(damaged, pointmass):
    held = damaged["held"]
    assert held.total_mass_kg == pointmass.total_mass_kg
    table = table_from_angles(pointmass, tetrapod_angles(pointmass))
    trajectory = held.trajectory(table)
    after_settle = trajectory.time_s > held.config.settle_s
    assert not trajectory.foot_contact[:, [0, 6]].any() and trajectory.foot_contact[:, [1, 2, 3, 4, 5, 7]].any()
    # Its feet stay above the other feet's stance and the body's height, carried rather than dragged.
    lowest = trajectory.feet_m[after_settle][:, [0, 6], 2].min()
    assert lowest > trajectory.body_position_m[after_settle, 2].max(), lowest
    # The duty factor counts the six feet that can touch the ground: a tetrapod's stance is about half of it.
    assert 0.3 < float(held.evaluate(table[None])["duty_factor"][0]) <= 1.0


def test_a_limp_leg_stays_where_driven_legs_are_swung(damaged):
    model = damaged["limp"]
    swung = np.full(model.control_shape, 0.5, np.float32)
    swung[1::4] = 0.0  # every horizontal hip commanded to its limit
    angles = model.trajectory(swung).extra["joint_angles"][-1]  # (8, 4)
    limit = float(model.geometry.limit[0, 1])
    np.testing.assert_allclose(angles[[1, 2, 3, 4, 5, 7], 1], limit, rtol=0.02)  # driven legs go there
    assert np.all(np.abs(angles[[0, 6], 1]) < 0.2 * limit), angles[:, 1]  # the limp legs stay near rest


@pytest.mark.parametrize("settings, says", [
    ({"disabled_legs": ("L9",)}, "unknown leg 'L9'"),
    ({"disabled_legs": SPIDER.names}, "every leg"),
    ({"disabled_legs": ("L1", "L1")}, "twice"),
    ({"leg_loss": "broken"}, "leg_loss must be one of"),
    ({"terrain": "slope:90"}, "terrain slope:90"),
    ({"start_pose": "upside-down"}, "cannot pitch or roll"),
    ({"model": "rigid", "disabled_legs": ("L1",), "leg_loss": "held"}, "held legs are the point-mass spider's"),
])
def test_bad_conditions_are_one_sentence(settings, says):
    with pytest.raises(ValueError, match=says):
        settings = dict(settings)
        models.load(settings.pop("model", "pointmass"), **settings)


def test_rigid_lost_legs_and_poses(rigid_c):
    kw = dict(backend="mujoco", settle_s=0.2, warmup_s=0.0, duration_s=1.0)
    amputated = models.load("rigid", disabled_legs=("L1",), **kw)
    assert amputated.total_mass_kg == pytest.approx(rigid_c.total_mass_kg - 0.06, abs=1e-5)
    table = alternating_gait()
    other = table.copy()
    other[0:2] *= -1  # L1's yaw and pitch rows
    for loss in ("amputated", "limp"):
        model = amputated if loss == "amputated" else models.load("rigid", disabled_legs=("L1",), leg_loss=loss, **kw)
        terms = model.evaluate(np.stack([table, other]))
        np.testing.assert_array_equal(terms["forward_velocity"][0], terms["forward_velocity"][1])
    # Upside down it lies on its back, clear of the ground at the start, and does not right itself standing still.
    flipped = models.load("rigid", start_pose="upside-down", whole_legs_collide=True, **kw)
    clearance = rigid.ground_clearance(flipped.mj_model, flipped.layout.start, terrain.Terrain())
    home = rigid.ground_clearance(rigid_c.mj_model, rigid_c.layout.start, terrain.Terrain())
    assert clearance == pytest.approx(home, abs=1e-9)
    terms = flipped.evaluate(np.zeros((1, 16, 4), np.float32))
    assert terms["lowest_up"][0] < -0.9 and terms["righting_time"][0] == 1.0 and terms["upright_after"][0] == 0.0
    upright = models.load("rigid", **kw).evaluate(np.zeros((1, 16, 4), np.float32))
    assert upright["righting_time"][0] == pytest.approx(0.01) and upright["upright_after"][0] == 1.0


def test_righting_time_counts_from_the_window_to_the_first_upright_tick():
    model = models.load("rigid", backend="mujoco", settle_s=0.0, warmup_s=0.0, duration_s=3.0)
    ticks = 300
    quat = np.tile([0.0, 1.0, 0.0, 0.0], (ticks, 1))  # on its back
    quat[120:] = [1.0, 0.0, 0.0, 0.0]  # upright from tick 120 on (1.21 s) ...
    quat[250:260] = [0.0, 1.0, 0.0, 0.0]  # ... but on its back again for 10 ticks
    records = {"body": np.tile([0.0, 0.0, 0.1], (ticks, 1)), "quat": quat, "foot_z": np.zeros((ticks, 8)),
               "work": np.zeros(ticks)}
    terms = rigid.terms_from_records(records, np.zeros((16, 4)), model.layout, model.config, np)
    assert terms["righting_time"] == pytest.approx(1.21)
    assert terms["upright_after"] == pytest.approx(170 / 180)


def test_rigid_terrain_standing_feet_on_the_ground():
    for spec in ("slope:10", "steps:0.01", "rough:0.01,0"):
        model = models.load("rigid", backend="mujoco", terrain=spec, settle_s=0.5, warmup_s=0.0, duration_s=0.3)
        terms = model.evaluate(np.zeros((1, 16, 4), np.float32))
        assert terms["duty_factor"][0] == 1.0 and terms["lowest_up"][0] > 0.95, (spec, terms)
        assert 0.09 < terms["height_mean"][0] < 0.13, (spec, terms["height_mean"])


ROUGH_DISAGREES = pytest.mark.xfail(strict=True, reason=(
    "MJX's height-field collision (convex prisms of the cells under a geom) is not MuJoCo C's: bodies part 6.5 mm "
    "within 0.2 s, forward velocities of full evaluations by a median 14% (docs/studies.md)"))


@pytest.mark.production_compiler
@pytest.mark.slow
@pytest.mark.parametrize("spec", ["slope:10", "steps:0.01", pytest.param("rough:0.01,0", marks=ROUGH_DISAGREES)])
def test_backends_agree_on_qpos_over_the_first_fifth_of_a_second_on_terrain(spec):
    kw = dict(settle_s=0.0, warmup_s=0.0, duration_s=0.2, terrain=spec)
    c, x = models.load("rigid", backend="mujoco", **kw), models.load("rigid", backend="mjx", **kw)
    rng = np.random.default_rng(0)
    for table in (alternating_gait(), rng.uniform(c.control_low, c.control_high, (16, 4)).astype(np.float32)):
        np.testing.assert_allclose(x.trajectory(table).extra["qpos"], c.trajectory(table).extra["qpos"], atol=1e-4,
                                   rtol=0)


@pytest.mark.parametrize("argv, says", [
    (["--disabled-legs", "L9"], "--disabled-legs: unknown leg 'L9'"),
    (["--disabled-legs", "L1,L2,L3,L4,R1,R2,R3,R4"], "--disabled-legs disables every leg"),
    (["--terrain", "slope:90"], "--terrain slope:90"),
    (["--terrain", "steps:-0.01"], "--terrain steps:-0.01"),
    (["--start-pose", "upside-down"], "--start-pose upside-down"),
    (["--whole-legs-collide"], "--whole-legs-collide applies to the rigid model only"),
    (["--init-from", "."], "--init-from .: "),
    (["--model", "rigid", "--disabled-legs", "L1", "--leg-loss", "held"], "--leg-loss held: the rigid spider's motors"),
])
def test_bad_condition_flags_exit_2_with_one_sentence(argv, says, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["anneal", *argv, "--out", str(out), "--rerun", "off"]) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and err.count("\n") == 0, err
    assert not out.exists()
