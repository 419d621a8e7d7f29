"""Footfall analysis on contact patterns whose answers are known."""

import numpy as np
import pytest

from spider_mjx import gait
from spider_mjx.legs import SPIDER, Legs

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
    assert gait.classify(contact, SPIDER) == expected


def test_cost_of_transport():
    assert gait.cost_of_transport(9.8, 1.0, 2.0) == pytest.approx(0.5)
    assert gait.cost_of_transport(1.0, 1.0, 0.0) == np.inf


def test_a_gait_walks_with_a_periodic_pattern_no_flight_and_half_its_feet_down():
    assert gait.walks("alternating tetrapod", 0.0, 0.5) and gait.walks("wave", 0.02, 0.7)
    assert not gait.walks("wave", 0.021, 0.7)  # a flight phase
    assert not gait.walks("alternating tetrapod", 0.0, 0.49)  # too little support
    assert not any(gait.walks(kind, 0.0, 0.9) for kind in ("hopping", "irregular", "standing"))
    tetrapod = pattern([0, 0.5, 0, 0.5, 0.5, 0, 0.5, 0], duty=0.55)
    assert gait.walks(gait.classify(tetrapod, SPIDER), np.mean(~tetrapod.any(axis=1)), gait.duty_factors(tetrapod).mean())


def test_the_alternating_rule_reads_the_bodys_halves_a_hexapods_tripods():
    hexapod = Legs(("L1", "L2", "L3", "R1", "R2", "R3"), ((0, 2, 4), (1, 3, 5)), "alternating tripod")
    tripod = pattern([0, 0.5, 0, 0.5, 0, 0.5])  # L1 L3 R2 down together, then L2 R1 R3
    assert gait.classify(tripod, hexapod) == "alternating tripod"
    # The same six contacts read with halves that mix the tripods are no alternating gait.
    mixed = Legs(hexapod.names, ((0, 1, 2), (3, 4, 5)), "alternating tripod")
    assert gait.classify(tripod, mixed) == "wave"


def test_footfall_diagrams_draw_a_bar_where_a_foot_is_down():
    import io

    import matplotlib.image

    from spider_mjx.viz import plots

    def ink(duty):
        panel = {"title": "t", "contact": pattern([0, 0.5] * 4, duty), "time_s": T * 0.01,
                 "legs": SPIDER}
        image = matplotlib.image.imread(io.BytesIO(plots.footfall_png([panel, panel], columns=2)), format="png")
        return np.mean(image[..., :3].mean(axis=-1) < 0.3)

    assert ink(0.8) > 1.5 * ink(0.4) > 0


def test_a_gait_of_several_strides_per_cycle_is_classified_by_its_stride():
    two = np.stack([((T / 50 + p) % 1.0) < 0.55 for p in [0, 0.5, 0, 0.5, 0.5, 0, 0.5, 0]], axis=1)
    assert gait.strides_per_cycle(two) == 2 and gait.classify(two, SPIDER) == "alternating tetrapod"
    for duty in (0.2, 0.3, 0.5, 0.7):  # one stride per cycle, whose higher harmonics are weaker
        assert gait.strides_per_cycle(pattern([0, 0.5, 0, 0.5, 0.5, 0, 0.5, 0], duty)) == 1
    four = np.stack([((T / 25 + p) % 1.0) < 0.5 for p in [0, 0.5, 0, 0.5, 0.5, 0, 0.5, 0]], axis=1)
    assert gait.strides_per_cycle(four) == 4


def test_footfall_panels_fill_the_grid_column_by_column_and_leave_only_the_rest_empty():
    import io

    import matplotlib.image

    from spider_mjx.viz import plots

    panel = {"title": "t", "contact": pattern([0, 0.5] * 4), "time_s": T * 0.01, "legs": SPIDER}
    image = matplotlib.image.imread(io.BytesIO(plots.footfall_png([panel] * 7, columns=3)), format="png")
    dark = image[..., :3].mean(axis=-1) < 0.3
    h, w = dark.shape
    cell = lambda r, k: dark[r * h // 3:(r + 1) * h // 3, k * w // 3:(k + 1) * w // 3]
    drawn = {(r, k) for r in range(3) for k in range(3) if cell(r, k).any()}
    assert drawn == {(r, k) for r in range(3) for k in range(3)} - {(1, 2), (2, 2)}
