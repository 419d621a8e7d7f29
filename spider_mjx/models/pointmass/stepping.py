"""Stepping gaits of the point-mass spider: control tables in which every leg steps, with any coordination.

A stepping leg lifts its foot (vertical hip) and carries it forward (horizontal hip) over the ``swing`` share of
each stride, then lowers it and sweeps it back over the rest, linearly (the stance), so the foot is down about
``1 - swing`` of the time; knee and ankle hold their rest angles. A table holds ``strides`` strides per cycle at
``amplitude`` times each hip's range, and each leg starts its stride at its own ``phase`` (a fraction of a stride):
the alternating tetrapod is phases 0 and 1/2 (``Legs.stride_phases``), a wave any other pattern.

``random_stepping`` draws the stride count, amplitude, swing share and every leg's phase at random: gaits that keep
feet on the ground (none of 32 drawn had a moment with no foot down over 20 s, docs/results.md) but turn, drift or
stall, since nothing coordinates their legs. They are the chains' start (``start = "stepping"``) where the search should stay among walks; the
search is free to leave them.
"""

from __future__ import annotations

import jax
import numpy as np

from spider_mjx.models.pointmass.config import LEGS, N_MUSCLES_PER_LEG

STRIDES = (2, 4)
"""The fewest and most strides per cycle ``random_stepping`` draws (both included)."""
AMPLITUDE = (0.6, 1.0)
"""The range of the swing's amplitude ``random_stepping`` draws, as a fraction of each hip's range."""
SWING = (0.15, 0.4)
"""The range of the swing share of a stride ``random_stepping`` draws (the duty factor is about 1 - swing)."""


def stepping_angles(limit, values: int, strides, amplitude, swing, phase) -> np.ndarray:
    """Joint angles (rad) of stepping gaits: (..., 8, 4, values) float32 from ``limit`` (8, 4), the joint limits
    (rad), and per gait ``strides`` (...), ``amplitude`` (...), ``swing`` (...) and ``phase`` (..., 8); computed on the
    host in double precision."""
    strides, amplitude, swing = (np.asarray(a, np.float64)[..., None, None] for a in (strides, amplitude, swing))
    stride_phase = np.mod(strides * np.arange(values) / values + np.asarray(phase, np.float64)[..., None], 1.0)
    in_swing = stride_phase < swing
    sweep = np.where(in_swing, -1 + 2 * stride_phase / swing, 1 - 2 * (stride_phase - swing) / (1 - swing))
    lift = np.where(in_swing, np.sin(np.pi * stride_phase / swing), 0.0)
    limit = np.asarray(limit, np.float64)[:, :, None]  # (8, 4, 1)
    zero = np.zeros_like(lift)
    return np.stack([amplitude * limit[:, 0] * lift, amplitude * limit[:, 1] * sweep, zero, zero],
                    axis=-2).astype(np.float32)


def stepping_tables(model, strides, amplitude, swing, phase) -> np.ndarray:
    """(..., 32, V) command tables of ``model`` (a ``PointMassSpider``) for the stepping gaits ``stepping_angles``
    describes."""
    values = model.control_shape[1]
    theta = stepping_angles(model.geometry.limit, values, strides, amplitude, swing, phase)
    commands = np.asarray(model.command_for_angle(np.moveaxis(theta, -1, -3)))  # (..., V, 8, 4)
    commands = np.moveaxis(commands, -3, -1)
    return commands.reshape(commands.shape[:-3] + (LEGS.count * N_MUSCLES_PER_LEG, values)).astype(np.float32)


def tetrapod_phases() -> np.ndarray:
    """(8,) stride phases of the alternating tetrapod: its second half half a stride after the first."""
    return np.asarray(LEGS.stride_phases(), np.float32)


def random_stepping(model, key, count: int) -> np.ndarray:
    """(count, 32, V) tables of random stepping gaits: strides, amplitude and swing share uniform in ``STRIDES``,
    ``AMPLITUDE`` and ``SWING``, every leg's phase uniform in [0, 1)."""
    k_strides, k_amplitude, k_swing, k_phase = jax.random.split(key, 4)
    strides = jax.random.randint(k_strides, (count,), STRIDES[0], STRIDES[1] + 1)
    amplitude = jax.random.uniform(k_amplitude, (count,), minval=AMPLITUDE[0], maxval=AMPLITUDE[1])
    swing = jax.random.uniform(k_swing, (count,), minval=SWING[0], maxval=SWING[1])
    phase = jax.random.uniform(k_phase, (count, LEGS.count))
    return stepping_tables(model, strides, amplitude, swing, phase)
