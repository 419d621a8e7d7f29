"""The stepping start: random stepping gaits of the point-mass spider, the searched vectors nearest to them, and the
population that starts from them."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from spider_mjx import controls, gait, population
from spider_mjx.legs import TETRAPOD_A, TETRAPOD_B
from spider_mjx.models.pointmass import stepping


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
    assert not np.any(lifted[list(TETRAPOD_B)].any(axis=0) & lifted[list(TETRAPOD_A)].any(axis=0))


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
    with pytest.raises(ValueError, match="posture searches a posture angle"):
        controls.parse("posture", shape, low, high, posture_limit=1.0).encode(tables)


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
