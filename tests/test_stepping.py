"""The stepping start: random stepping gaits of both spiders, the searched vectors nearest to them, and the
population that starts from them."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from spider_mjx import controls, gait, population
from spider_mjx.legs import SPIDER
from spider_mjx.models.pointmass import stepping
from spider_mjx.models.rigid import gaits


def test_random_stepping_gaits_lie_in_the_bounds_and_follow_their_key(pointmass):
    key = jax.random.key(3)
    tables = pointmass.stepping_gaits(key, 6)
    assert tables.shape == (6,) + pointmass.control_shape and tables.dtype == np.float32
    assert tables.min() >= pointmass.control_low and tables.max() <= pointmass.control_high
    np.testing.assert_array_equal(tables, pointmass.stepping_gaits(key, 6))
    assert not np.array_equal(tables, pointmass.stepping_gaits(jax.random.key(4), 6))
    assert len({t.tobytes() for t in tables}) == 6


def test_a_stepping_leg_lifts_over_its_swing_and_sweeps_back_over_its_stance(pointmass):
    limit = np.asarray(pointmass.geometry.limit)
    theta = stepping.stepping_angles(limit, 100, 2, 0.8, 0.25, stepping.tetrapod_phases())  # (8, 4, 100)
    lifted = theta[:, 0] > 0
    assert np.all(lifted.sum(axis=-1) == 24)  # 2 swings of 12.5 ticks, less the tick each starts on at zero lift
    assert np.all(theta[:, 2:] == 0)
    assert np.allclose(np.abs(theta[:, 1]).max(axis=-1), 0.8 * limit[:, 1])
    # the alternating tetrapod: each leg of one half lifts while every leg of the other is down
    assert not np.any(lifted[list(SPIDER.alternating[1])].any(axis=0) & lifted[list(SPIDER.alternating[0])].any(axis=0))


def test_random_stepping_gaits_keep_a_foot_on_the_ground(pointmass):
    """The start the search is given walks: no flight phase and most feet down, whatever the legs' phases."""
    tables = pointmass.stepping_gaits(jax.random.key(0), 4)
    for table in tables:
        contact = pointmass.trajectory(table).foot_contact[-200:]
        assert contact.any(axis=1).all()
        assert gait.duty_factors(contact).mean() > 0.5


def test_the_nearest_searched_vectors_render_to_the_tables(pointmass):
    tables = pointmass.stepping_gaits(jax.random.key(1), 3)
    shape, low, high = pointmass.control_shape, pointmass.control_low, pointmass.control_high
    table_space = controls.parse("table", shape, low, high)
    np.testing.assert_array_equal(np.asarray(table_space.render(table_space.encode(tables), np)), tables)
    fourier = controls.parse("fourier:3", shape, low, high)
    harmonics = np.array(fourier.initial(jax.random.key(2), 3)).reshape((3,) + fourier.shape)
    harmonics[..., 0], harmonics[..., 1:] = 0.5, 0.1 * harmonics[..., 1:]  # within the bounds: nothing clipped
    smooth = np.asarray(fourier.render(harmonics.reshape(3, -1), np))
    np.testing.assert_allclose(fourier.encode(smooth), harmonics.reshape(3, -1), atol=2e-6)
    rendered = np.asarray(fourier.render(fourier.encode(tables), np))  # three harmonics cannot hold a stride's corners
    assert 0.0 < np.abs(rendered - tables).mean() < np.abs(tables - tables.mean(-1, keepdims=True)).mean()


def test_a_population_starts_from_stepping_gaits_and_keeps_its_start_in_config_json(pointmass):
    weights = population.resolve_weights("pointmass")
    stepping_start = population.anneal_population(pointmass, weights, 4, seed=2, controls="table")
    assert stepping_start.start == "stepping"  # the point-mass spider's default
    key = jax.random.key(5)
    np.testing.assert_array_equal(stepping_start.first_vectors(key),
                                  pointmass.stepping_gaits(key, 4).reshape(4, -1))
    uniform = dataclasses.replace(stepping_start, start="uniform")
    np.testing.assert_array_equal(uniform.first_vectors(key), np.asarray(uniform.search_space.initial(key, 4)))
    saved = stepping_start.resolved()
    assert saved["start"] == "stepping"
    assert population.Population.from_resolved(saved).start == "stepping"
    del saved["start"]  # a run directory of an earlier version started uniformly
    assert population.Population.from_resolved(saved).start == "uniform"
    with pytest.raises(ValueError, match="`start` must be one of uniform, stepping, got 'grid'"):
        dataclasses.replace(stepping_start, start="grid")


def test_rigid_stepping_gaits_step_every_leg_with_the_lags_of_a_metachronal_gait_and_return_every_set_point(rigid_c):
    tables = rigid_c.stepping_gaits(jax.random.key(0), 16)
    assert tables.shape == (16,) + rigid_c.control_shape
    assert tables.min() >= rigid_c.control_low and tables.max() <= rigid_c.control_high
    np.testing.assert_allclose(tables.sum(axis=-1), 0.0, atol=1e-6)  # zero-mean rows: set points return each cycle
    lags = set()
    for table in tables:
        quarters = []
        for leg in range(8):
            yaw, pitch = table[2 * leg: 2 * leg + 2]
            quarter = next(q for q in range(4) if np.allclose(np.roll(np.sign(pitch), -q), [1, -1, 0, 0]))
            reference = gaits.leg_rates(leg, abs(yaw[0]), abs(pitch).max())
            np.testing.assert_allclose(np.roll(table[2 * leg: 2 * leg + 2], -quarter, axis=-1), reference, rtol=1e-6)
            quarters.append(quarter)
        left, right = np.array(quarters[:4]), np.array(quarters[4:])  # L1..L4, R1..R4
        behind = set(np.diff(left) % 4) | set(np.diff(right) % 4)  # each leg to the one behind it, both sides
        partner = set((right - left) % 4)
        assert len(behind) == 1 and len(partner) == 1, quarters
        lags.add((behind.pop(), partner.pop()))
    assert len(lags) >= 8  # 16 gaits draw many of the 16 pairs of lags
    shifts = gaits.metachronal_shifts(jax.random.key(1), 256, 4)  # (256, 8)
    pairs = {(int(s[1] - s[0]) % 4, int(s[4] - s[0]) % 4) for s in shifts}
    assert len(pairs) == 16  # every pair of lags is drawn, the alternating tetrapod's (2, 2) among them
    posture = population.model_for_controls(rigid_c, "posture")  # a posture column: the rest pose, 0 rad
    with_posture = posture.stepping_gaits(jax.random.key(0), 16)
    np.testing.assert_array_equal(with_posture[..., 0], 0.0)
    np.testing.assert_array_equal(with_posture[..., 1:], tables)
    space = controls.parse("posture", posture.control_shape, posture.control_low, posture.control_high,
                           posture.posture_limit_rad)
    np.testing.assert_allclose(np.asarray(space.render(space.encode(with_posture), np)), with_posture, atol=1e-6)
