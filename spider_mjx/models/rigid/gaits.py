"""Hand-written reference gaits of the rigid spider: the walking gait of the tests and of the speed levers, and the
tables on which simulators are compared."""

from __future__ import annotations

import numpy as np

from spider_mjx.legs import LEG_NAMES, TETRAPOD_B, is_left

def alternating_gait(direction=1.0, yaw_rate=3.0, pitch_rate=2.0):
    """A hand-written gait: (16, 4) hip rates (rad/s) of an alternating tetrapod, swinging forward lifted and pushing
    back down (``direction=-1`` walks backwards). The reference walking gait of the tests and of the speed levers."""
    table = np.zeros((16, 4), np.float32)
    for leg in range(len(LEG_NAMES)):
        forward = -1.0 if is_left(leg) else 1.0  # left hips swing forward clockwise, right ones anticlockwise
        yaw = direction * forward * yaw_rate * np.array([1, 1, -1, -1.0])
        pitch = pitch_rate * np.array([1, -1, 0, 0.0])
        if leg in TETRAPOD_B:  # half a cycle later
            yaw, pitch = np.roll(yaw, 2), np.roll(pitch, 2)
        table[2 * leg], table[2 * leg + 1] = yaw, pitch
    return table


def comparison_gaits(rng: np.random.Generator, walking: int, random: int, low: float, high: float) -> np.ndarray:
    """(walking + random, 16, 4) float32 hip-rate tables (rad/s) on which simulators are compared: ``walking``
    alternating gaits with N(0, 0.2 rad/s) noise on every value (candidates that move, each a little differently),
    then ``random`` tables uniform in [low, high]; every value clipped to [low, high]."""
    noisy = alternating_gait()[None] + rng.normal(0.0, 0.2, (walking, 16, 4))
    uniform = rng.uniform(low, high, (random, 16, 4))
    return np.clip(np.concatenate([noisy, uniform]), low, high).astype(np.float32)

