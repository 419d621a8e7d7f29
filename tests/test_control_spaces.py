"""The periodic control spaces (``zero-mean``, ``posture``) and what they do to the rigid spider's set points."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from spider_mjx import controls, models, objective, population
from spider_mjx.annealing import COEFFICIENT_PROPOSAL
from spider_mjx.models import rigid

PI = 3.14159


def test_zero_mean_rows_sum_to_zero_within_the_bounds_and_keep_their_shape():
    space = controls.parse("zero-mean", (16, 4), -PI, PI)
    assert space.shape == (16, 4) and space.table_kernels and not space.searches_table
    x = space.initial(jax.random.key(0), 256)
    tables = np.asarray(space.render(x))
    assert tables.shape == (256, 16, 4) and tables.min() >= -PI and tables.max() <= PI
    np.testing.assert_allclose(tables.sum(axis=-1), 0.0, atol=1e-5)
    np.testing.assert_allclose(np.asarray(space.render(np.asarray(x), np)), tables, atol=1e-6)  # numpy and jax agree
    # A row is only moved to its mean and scaled, never clipped: its deviations keep their ratios.
    deviation = np.asarray(x).reshape(256, 16, 4) - np.asarray(x).reshape(256, 16, 4).mean(-1, keepdims=True)
    scale = tables / np.where(np.abs(deviation) > 1e-3, deviation, np.nan)
    assert np.nanmax(np.nanstd(scale, axis=-1)) < 1e-4 and np.nanmax(scale) <= 1.0 + 1e-4
    beyond = np.abs(deviation).max(-1) > PI  # rows whose mean-free values leave the bounds are shrunk onto them
    assert 0.05 < beyond.mean() < 0.95
    np.testing.assert_allclose(np.abs(tables).max(-1)[beyond], PI, atol=1e-5)
    np.testing.assert_allclose(tables[~beyond], deviation[~beyond], atol=1e-5)  # the others are only moved
    # A table whose rows already sum to zero within the bounds is its own image: the space is all of them.
    own = np.asarray(tables[:4]).reshape(4, -1)
    np.testing.assert_allclose(np.asarray(space.render(jnp.asarray(own))), tables[:4], atol=1e-5)


def test_zero_mean_of_asymmetric_bounds_averages_to_their_centre():
    space = controls.parse("zero-mean", (8, 5), 0.0, 1.0)
    tables = np.asarray(space.render(space.initial(jax.random.key(1), 64)))
    np.testing.assert_allclose(tables.mean(-1), 0.5, atol=1e-6)
    assert tables.min() >= 0.0 and tables.max() <= 1.0


def test_posture_searches_an_angle_within_the_joint_range_then_a_zero_mean_table():
    space = controls.parse("posture", (16, 5), -PI, PI, posture_limit=0.5)
    assert space.shape == (16, 5) and not space.table_kernels
    low, high = space.bounds()
    assert np.all(low.reshape(16, 5)[:, 0] == -0.5) and np.all(high.reshape(16, 5)[:, 1:] == np.float32(PI))
    x = np.asarray(space.initial(jax.random.key(2), 64))
    tables = np.asarray(space.render(jnp.asarray(x)))
    np.testing.assert_array_equal(tables[..., 0], x.reshape(64, 16, 5)[..., 0])
    np.testing.assert_allclose(tables[..., 1:].sum(-1), 0.0, atol=1e-5)
    with pytest.raises(ValueError, match="hold a set-point angle"):
        controls.parse("posture", (16, 5), -PI, PI)


def test_posture_controls_give_the_rigid_spider_its_posture_column_and_the_point_mass_one_sentence(pointmass):
    spider = models.load("rigid", backend="mujoco", duration_s=0.5, warmup_s=0.0)
    chains = population.anneal_population(spider, objective.Weights(velocity=1.0), 4, controls="posture")
    assert chains.model.config.posture and chains.model.control_shape == (16, 5)
    assert chains.model.posture_limit_rad == pytest.approx(np.radians(30))
    assert chains.config.proposal == COEFFICIENT_PROPOSAL  # no bumps across the posture column
    with pytest.raises(ValueError, match="set-point angle .* not pointmass"):
        population.anneal_population(pointmass, objective.Weights(velocity=1.0), 4, controls="posture")
    with pytest.raises(ValueError, match="posture needs settle_s >= 0.167"):
        models.load("rigid", backend="mujoco", posture=True, settle_s=0.1)


def test_a_posture_is_reached_while_the_spider_settles(rigid_c):
    spider = models.variant(rigid_c, posture=True, duration_s=1.0, warmup_s=0.0)
    angles = np.random.default_rng(3).uniform(-0.45, 0.45, 16).astype(np.float32)
    table = np.concatenate([angles[:, None], np.zeros((16, 4), np.float32)], axis=1)
    # The set point: the settle phase's commands integrate to each motor's angle, and the cycle's zeros hold it.
    commands = spider.actuator_controls(table[None])[0][:, spider.layout.actuators]  # (steps, 16) in row order
    settle_steps = spider.config.settle_ticks * spider.substeps
    np.testing.assert_allclose(commands[:settle_steps].sum(axis=0) * spider.dt, angles, atol=1e-5)
    assert np.all(commands[settle_steps:] == 0.0)
    # The hips follow within the servo's lag; a pitch that carries the body's weight may stop short (0.6 N m cap).
    m = spider.mj_model
    joints = [m.jnt_qposadr[m.actuator_trnid[m.actuator(name).id, 0]] for name in rigid.MOTOR_NAMES]
    hips = spider.trajectory(table).extra["qpos"][:, joints]
    error = np.abs(hips[[spider.config.settle_ticks - 1, -1]] - angles)
    assert np.all(error[:, 0::2] < np.radians(3)) and np.median(error) < np.radians(1)  # yaw rows are even
    plain = models.variant(rigid_c, duration_s=1.0, warmup_s=0.0).trajectory(np.zeros((16, 4), np.float32))
    assert np.abs(plain.extra["qpos"][-1, joints]).max() < np.radians(4)  # without a posture the hips stay at home


def test_run_directories_from_before_the_set_point_range_replay_with_it_wound_up():
    # A config.json without ``windup`` was written when every set point wound up past its joint's limit.
    earlier = models.load_saved({"model": "rigid", "model_config": {"backend": "mujoco"}})
    assert earlier.config.windup and earlier.mj_model.actuator_actrange.max() == rigid.WINDUP_RANGE_RAD
    now = models.load_saved({"model": "rigid", "model_config": {"backend": "mujoco", "windup": False}})
    assert not now.config.windup
    np.testing.assert_allclose(now.mj_model.actuator_actrange, np.tile([-1, 1], (16, 1)) * rigid.JOINT_LIMIT_RAD,
                               rtol=1e-6)
    assert not models.load("rigid", backend="mujoco").config.windup  # a new run holds its set points in the range
