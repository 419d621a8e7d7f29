"""Every registered model keeps the SpiderModel contract: the shared trajectory format, its drawing, its presets."""

import numpy as np
import pytest

from spider_mjx import models
from spider_mjx.models import SpiderModel

SETTINGS = {"pointmass": {}, "rigid": {"backend": "mujoco"}}  # the rigid spider on MuJoCo C: the CPU's simulator


@pytest.fixture(scope="module", params=models.NAMES)
def model(request):
    return models.load(request.param, duration_s=0.3, **SETTINGS[request.param])


def test_the_registry_settings_cover_every_model():
    assert set(SETTINGS) == set(models.NAMES)


def test_a_model_keeps_the_contract(model):
    assert isinstance(model, SpiderModel)
    assert model.name in models.NAMES and model.legs.count == 8 and model.config.LEGS is model.legs
    assert model.default_preset in model.presets
    assert set(model.term_scales) == {"energy", "forward_velocity", "smoothness", "lateral_drift", "heading_change",
                                      "steadiness", "righting_time"}
    assert all(v > 0 for v in model.term_scales.values()) and model.body_length_m > 0 and model.total_mass_kg > 0


def test_the_trajectory_has_the_shared_format(model):
    rng = np.random.default_rng(0)
    table = rng.uniform(model.control_low, model.control_high, model.control_shape).astype(np.float32)
    trajectory = model.trajectory(table)
    ticks = model.config.simulated_ticks
    assert trajectory.time_s.shape == (ticks,)
    np.testing.assert_allclose(trajectory.time_s[-1], model.config.duration_s, atol=1e-9)
    assert trajectory.scored.sum() == model.config.score_ticks
    drawing = model.drawing
    points = len(drawing.point_radii_m)
    assert trajectory.points_m.shape == (ticks, points, 3) and drawing.point_rgba.shape == (points, 4)
    assert drawing.segments.min() >= 0 and drawing.segments.max() < points
    assert len(drawing.segment_radii_m) == len(drawing.segment_rgba) == len(drawing.segments)
    np.testing.assert_array_equal(trajectory.points_m[:, drawing.foot_points], trajectory.feet_m)
    assert trajectory.feet_m.shape == (ticks, 8, 3) and trajectory.foot_contact.shape == (ticks, 8)
    assert trajectory.foot_contact.dtype == bool
    np.testing.assert_allclose(np.linalg.norm(trajectory.body_quaternion, axis=1), 1.0, atol=1e-5)
    # The first point of every drawing is the cephalothorax's centre (MuJoCo reads its sensors before a step's
    # integration and the rigid spider's points come from qpos after it: one 5 ms step apart, a few mm at most).
    np.testing.assert_allclose(trajectory.points_m[:, 0], trajectory.body_position_m, atol=5e-3)
    # Whatever its feet and body, the replay scores what evaluate does.
    terms = model.evaluate(table[None])
    scored = trajectory.body_position_m[trajectory.scored]
    start = trajectory.body_position_m[~trajectory.scored][-1]
    np.testing.assert_allclose((scored[-1, 0] - start[0]) / model.config.duration_s,
                               np.asarray(terms["forward_velocity"])[0], rtol=1e-3, atol=1e-5)


def test_evaluate_without_validation_gives_the_same_terms(model):
    tables = np.full((2,) + model.control_shape, 0.5 * (model.control_low + model.control_high) + 0.1, np.float32)
    checked, unchecked = model.evaluate(tables), model.evaluate(tables, validate=False)
    for name in checked:
        np.testing.assert_array_equal(np.asarray(checked[name]), np.asarray(unchecked[name]))
