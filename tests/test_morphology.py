"""The rigid spider's control resolution (values per cycle, the period) and morphology settings: what they change in
the MJCF, that the defaults are the paper's robot bit for bit, and the sentences for values outside their range."""

import math

import mujoco
import numpy as np
import pytest

from spider_mjx import models
from spider_mjx.cli import main
from spider_mjx.models import rigid
from spider_mjx.models.rigid import alternating_gait
from spider_mjx.models.rigid.config import MORPHOLOGY_LIMITS, RigidConfig

SHORT = dict(backend="mujoco", settle_s=0.2, warmup_s=0.0, duration_s=1.0)


def model_arrays(m: mujoco.MjModel) -> dict:
    return {name: np.array(getattr(m, name)) for name in (
        "jnt_range", "actuator_actrange", "actuator_ctrlrange", "actuator_forcerange", "geom_size", "geom_pos",
        "body_mass", "body_inertia", "site_pos", "key_qpos", "body_pos")}


def test_the_default_morphology_given_explicitly_is_the_paper_robot_bit_for_bit(rigid_c):
    explicit = rigid.load(backend="mujoco", **{name: getattr(RigidConfig, name) for name in MORPHOLOGY_LIMITS})
    assert explicit.config.morphology == {}
    for name, value in model_arrays(rigid_c.mj_model).items():
        np.testing.assert_array_equal(model_arrays(explicit.mj_model)[name], value, err_msg=name)


def test_longer_legs_keep_their_angles_mass_share_and_the_home_pose_clearance(rigid_c):
    longer = rigid.load(backend="mujoco", femur_m=0.1, tibia_m=0.15, tarsus_m=0.09, body_mass_kg=0.3)
    m = longer.mj_model
    tip = m.site("L1_foot").pos
    expected = sum(length * np.array([math.cos(math.radians(a)), 0.0, math.sin(math.radians(a))])
                   for length, a in ((0.1, 30.0), (0.15, -60.0), (0.09, -80.0)))
    np.testing.assert_allclose(tip, expected, atol=1e-12)
    legs = 8 * 0.02 * (0.1 / 0.08 + 0.15 / 0.10 + 0.09 / 0.06)
    assert longer.total_mass_kg == pytest.approx(0.3 + legs, rel=1e-9)
    paper = rigid.ground_clearance(rigid_c.mj_model, rigid_c.layout.start, rigid_c.layout.ground)
    assert rigid.ground_clearance(m, longer.layout.start, longer.layout.ground) == pytest.approx(paper, abs=1e-9)
    assert longer.layout.start[2] > rigid_c.layout.start[2] + 0.05  # the body stands higher on longer legs


def test_hip_ranges_and_motors_reach_the_joints_set_points_and_control_bounds():
    robot = rigid.load(backend="mujoco", hip_yaw_range_deg=20.0, hip_pitch_range_deg=60.0, motor_torque_n_m=1.5,
                       motor_speed_rad_s=5.0, posture=True)
    m = robot.mj_model
    yaw, pitch = m.joint("R3_hip_yaw").id, m.joint("R3_hip_pitch").id
    np.testing.assert_allclose(m.jnt_range[[yaw, pitch]], [[-math.radians(20)] * 1 + [math.radians(20)],
                                                          [-math.radians(60), math.radians(60)]])
    np.testing.assert_allclose(m.actuator_actrange[m.actuator("R3_pitch").id], [-math.radians(60), math.radians(60)])
    np.testing.assert_allclose(m.actuator_forcerange, [[-1.5, 1.5]] * 16)
    assert (robot.control_low, robot.control_high) == (-5.0, 5.0)
    assert robot.posture_limit_rad == pytest.approx(math.radians(20))  # a posture lies in the narrower range


def test_stronger_motors_move_a_heavier_robot_that_the_paper_motors_cannot():
    """Physics sanity: a robot four times as heavy walks slower on the paper's motors than on motors four times as
    strong, and the designed gait walks forward on both."""
    gait = alternating_gait()[None]
    heavy = rigid.load(**SHORT, body_mass_kg=2.0).evaluate(gait)["forward_velocity"][0]
    strong = rigid.load(**SHORT, body_mass_kg=2.0, motor_torque_n_m=2.4).evaluate(gait)["forward_velocity"][0]
    assert strong > heavy + 0.01 and strong > 0.02, (heavy, strong)


def test_a_table_at_half_the_period_is_the_table_repeated_twice_at_eight_values():
    """The period and the values per cycle only say when each value is applied: a (16, 4) table over 0.5 s commands
    the motors exactly as the same values twice over a 1-s period of 8 values."""
    table = alternating_gait()
    fast = rigid.load(**SHORT, period_s=0.4)
    fine = rigid.load(**SHORT, values_per_cycle=8, period_s=0.8)
    assert fast.control_shape == (16, 4) and fine.control_shape == (16, 8)
    assert fast.config.seconds_per_value == fine.config.seconds_per_value == 0.1
    qpos_fast, _ = fast.physics_steps(table[None])
    qpos_fine, _ = fine.physics_steps(np.tile(table, 2)[None])
    np.testing.assert_array_equal(qpos_fast, qpos_fine)
    slow, _ = rigid.load(**SHORT, period_s=0.8).physics_steps(table[None])
    assert np.abs(slow - qpos_fast).max() > 1e-3  # the period does change the motion


def test_earlier_run_directories_name_the_period_by_its_value_length():
    spider = models.load_saved({"model": "rigid", "model_config": {"seconds_per_value": 0.25, "values_per_cycle": 2,
                                                                   "backend": "mujoco"}})
    assert spider.config.period_s == 0.5 and spider.control_shape == (16, 2)


@pytest.mark.parametrize("name", sorted(MORPHOLOGY_LIMITS))
def test_a_morphology_value_outside_its_physical_range_is_one_sentence(name):
    low, high, _ = MORPHOLOGY_LIMITS[name]
    for bad in (low, -abs(high), high * 2, math.nan):
        with pytest.raises(ValueError, match=rf"^{name} must be"):
            rigid.load(backend="mujoco", **{name: bad})


@pytest.mark.parametrize("args, said", [
    (["--body-mass-kg", "-1"], "--body-mass-kg must be more than 0"),
    (["--hip-pitch-range-deg", "100"], "--hip-pitch-range-deg must be more than 0 and at most 90 degrees"),
    (["--motor-torque-n-m", "0"], "--motor-torque-n-m must be more than 0"),
    (["--period-s", "0.5"], "--period-s / --values-per-cycle must be a whole number of ticks (0.01 s)"),
    (["--values-per-cycle", "8"], "1 s / 8 is 0.125 s"),
    (["--values-per-cycle", "0"], "--values-per-cycle must be a positive integer"),
])
def test_bad_morphology_and_resolution_flags_exit_2_before_anything_is_written(args, said, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["anneal", "--model", "rigid", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert said in err and err.count("\n") == 1, err
    assert not out.exists()
