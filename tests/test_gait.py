"""Footfall analysis on contact patterns whose answers are known."""

import numpy as np
import pytest

from spider_mjx import gait

T = np.arange(300)


def square(phase, duty=0.5, period=100):
    return ((T / period + phase) % 1.0) < duty


def pattern(phases, duty=0.5):
    return np.stack([square(p, duty) for p in phases], axis=1)


def test_duty_factor_and_phases():
    contact = pattern([0.0, 0.25, 0.5, 0.75, 0.0, 0.25, 0.5, 0.75], duty=0.6)
    np.testing.assert_allclose(gait.duty_factors(contact), 0.6, atol=0.01)
    # A foot whose pattern starts later by 0.25 cycle lags: its offset is 0.75 cycles after L1's.
    np.testing.assert_allclose(gait.phase_offsets(contact)[:4], [0.0, 0.75, 0.5, 0.25], atol=0.01)


@pytest.mark.parametrize(
    "contact, expected",
    [
        (np.ones((300, 8), bool), "standing"),
        (pattern([0.0] * 8, duty=0.3), "hopping"),
        (pattern([0, 0.5, 0, 0.5, 0.5, 0, 0.5, 0]), "alternating tetrapod"),
        (pattern([0.0] * 8, duty=0.92), "synchronous"),
        (pattern([0.0, 0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875], duty=0.7), "wave"),
        (np.random.default_rng(0).random((300, 8)) < 0.5, "irregular"),
    ],
)
def test_classification(contact, expected):
    assert gait.classify(contact) == expected


def test_cost_of_transport():
    assert gait.cost_of_transport(9.8, 1.0, 2.0) == pytest.approx(0.5)
    assert gait.cost_of_transport(1.0, 1.0, 0.0) == np.inf
