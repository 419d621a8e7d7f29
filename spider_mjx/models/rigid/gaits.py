"""Hand-written reference gaits of the rigid spider: the walking gait of the tests and of the speed levers, the
tables on which simulators are compared, and random stepping gaits whose legs keep the phase lags of arthropod gaits
(the chains' ``stepping`` start)."""

from __future__ import annotations

import jax
import numpy as np

from spider_mjx.models.rigid.config import LEGS

YAW_RATE = (1.5, 3.0)
"""The range of the swing's hip yaw rate (rad/s) ``random_stepping`` draws per gait."""
PITCH_RATE = (1.0, 3.0)
"""The range of the lift's hip pitch rate (rad/s) ``random_stepping`` draws per gait."""


def leg_rates(leg: int, yaw_rate: float, pitch_rate: float, direction: float = 1.0, values: int = 4) -> np.ndarray:
    """(2, values) hip rates (rad/s) of one stepping leg over a cycle, yaw then pitch: swung forward over the first
    half while lifted (pitch up over the first quarter, down over the second) and pushed back over the second half,
    foot down; each row sums to zero where ``values`` is a multiple of 4."""
    forward = -1.0 if LEGS.is_left(leg) else 1.0  # left hips swing forward clockwise, right ones anticlockwise
    t = np.arange(values) / values
    yaw = direction * forward * yaw_rate * np.where(t < 0.5, 1.0, -1.0)
    pitch = pitch_rate * np.where(t < 0.25, 1.0, np.where(t < 0.5, -1.0, 0.0))
    return np.stack([yaw, pitch])


def random_stepping(key, count: int, low: float, high: float, values: int = 4) -> np.ndarray:
    """(count, 16, values) float32 hip-rate tables of random stepping gaits: every leg steps as ``leg_rates`` says,
    at a yaw and a pitch rate drawn per gait from ``YAW_RATE`` and ``PITCH_RATE``, clipped to [low, high], its pattern
    started ``metachronal_shifts`` values into the cycle."""
    k_yaw, k_pitch, k_phase = jax.random.split(key, 3)
    yaw = np.asarray(jax.random.uniform(k_yaw, (count,), minval=YAW_RATE[0], maxval=YAW_RATE[1]))
    pitch = np.asarray(jax.random.uniform(k_pitch, (count,), minval=PITCH_RATE[0], maxval=PITCH_RATE[1]))
    shifts = metachronal_shifts(k_phase, count, values)
    unit = np.stack([leg_rates(leg, 1.0, 1.0, values=values) for leg in range(LEGS.count)])  # (8, 2, values)
    rates = unit[None] * np.stack([yaw, pitch], axis=-1)[:, None, :, None]  # (count, 8, 2, values)
    rolled = (np.arange(values) - shifts[..., None]) % values  # np.roll of each leg's pattern by its shift
    tables = np.take_along_axis(rates, rolled[:, :, None, :], axis=-1).reshape(count, 2 * LEGS.count, values)
    return np.clip(tables, low, high).astype(np.float32)


def metachronal_shifts(key, count: int, values: int) -> np.ndarray:
    """(count, 8) integer shifts (values into the cycle) at which each leg of each gait starts its step, coordinated
    as arthropods' legs are: a gait draws a start, a lag from each leg to the one behind it on its side and a lag from
    each left leg to its right partner, each uniform over the ``values`` of the cycle, so leg i of a side starts at
    ``start + i x front-to-back lag (+ left-right lag on the right)``. With 4 values the 64 patterns hold the
    alternating tetrapod (both lags half a cycle), waves running either way along a side, and gaits whose left and
    right partners step together."""
    lags = np.asarray(jax.random.randint(key, (count, 3), 0, values))  # start, front-to-back lag, left-right lag
    position = np.arange(LEGS.count) % (LEGS.count // 2)
    right = ~np.vectorize(LEGS.is_left)(np.arange(LEGS.count))
    return (lags[:, :1] + lags[:, 1:2] * position + lags[:, 2:3] * right) % values


def alternating_gait(direction=1.0, yaw_rate=3.0, pitch_rate=2.0, values: int = 4, strides: int = 1):
    """A hand-written gait: (16, values) hip rates (rad/s) of an alternating tetrapod, ``strides`` strides per cycle
    of ``values / strides`` values each, swinging forward lifted and pushing back down (``direction=-1`` walks
    backwards), the second tetrapod half a stride after the first. The reference walking gait of the tests and of the
    speed levers (the paper's 4 values, one stride)."""
    per_stride = values // strides
    if per_stride * strides != values or per_stride % 4:
        raise ValueError(f"a stride needs a multiple of 4 values (swing up, swing down, two of stance): {values} values "
                         f"make no {strides} equal strides of them.")
    table = np.zeros((16, values), np.float32)
    for leg in range(LEGS.count):
        rates = np.tile(leg_rates(leg, yaw_rate, pitch_rate, direction, per_stride), strides)
        table[2 * leg: 2 * leg + 2] = np.roll(rates, per_stride // 2, axis=-1) if leg in LEGS.alternating[1] else rates
    return table


def comparison_gaits(rng: np.random.Generator, walking: int, random: int, low: float, high: float) -> np.ndarray:
    """(walking + random, 16, 4) float32 hip-rate tables (rad/s) on which simulators are compared: ``walking``
    alternating gaits with N(0, 0.2 rad/s) noise on every value (candidates that move, each a little differently),
    then ``random`` tables uniform in [low, high]; every value clipped to [low, high]."""
    noisy = alternating_gait()[None] + rng.normal(0.0, 0.2, (walking, 16, 4))
    uniform = rng.uniform(low, high, (random, 16, 4))
    return np.clip(np.concatenate([noisy, uniform]), low, high).astype(np.float32)

