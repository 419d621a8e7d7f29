"""Gait analysis from foot contacts: footfall diagrams, duty factor, phases, a gait class, cost of transport.

``contact`` is a boolean (T, legs) array, one row per control tick, legs in the order the model declares
(``spider_mjx.legs``; the spiders' L1..L4, R1..R4). Gaits are
periodic with the control cycle (``period_ticks``, 100 ticks = 1 s for both spiders), and a
gait may take several strides per cycle: its stride is the cycle divided by the lowest harmonic
(1..``MAX_STRIDES_PER_CYCLE``) in which the feet's contact is at least half as periodic as in the most
periodic one (:func:`strides_per_cycle`; a contact pattern of k strides per cycle has no lower harmonics,
one of one stride has weaker higher ones), and periodicity and phases are measured over the stride.

Classification (first rule that matches):
* ``standing``: every foot down at least 95% of the time;
* ``hopping``: no foot down for at least 10% of the time (the paper's frog-like jumps);
* ``irregular``: the feet's contact is not periodic with the stride (mean first-harmonic
  strength below 0.25 of what a square wave of the same duty factor would have);
* ``alternating tetrapod`` (the body's ``Legs.alternating_gait``): the halves of ``Legs.alternating``, the
  spiders' tetrapods {L1, L3, R2, R4} and {L2, L4, R1, R3}, are each in phase (resultant length > 0.7) and
  half a cycle apart (0.35..0.65 cycles);
* ``synchronous``: all the feet in phase (resultant > 0.8), bounding or pronking;
* ``wave``: periodic otherwise (metachronal waves and the like).

A gait *walks* (:func:`walks`) when its class is a periodic footfall pattern (alternating tetrapod,
synchronous or wave), it has no flight phase to speak of (no foot down at most ``WALK_MAX_FLIGHT`` of
the time) and its feet carry it (mean duty factor at least ``objective.WALKING_DUTY``, 0.5, the walk/run
boundary, below which the objective's support term counts the shortfall).
"""

from __future__ import annotations

import numpy as np

from spider_mjx.legs import Legs
from spider_mjx.objective import WALKING_DUTY

WALK_MAX_FLIGHT = 0.02
"""Largest share of the time with no foot on the ground of a gait that walks."""
NOT_WALKING = ("standing", "hopping", "irregular")
"""Gait classes that are not walking, whatever their flight share and duty factor."""


def walks(gait_class: str, flight_fraction: float, duty_factor: float) -> bool:
    """Whether a gait of this class, flight share and mean duty factor walks (the module docstring)."""
    return (gait_class not in NOT_WALKING and float(flight_fraction) <= WALK_MAX_FLIGHT
            and float(duty_factor) >= WALKING_DUTY)


def duty_factors(contact) -> np.ndarray:
    """Fraction of ticks each foot is on the ground, (8,)."""
    return np.mean(np.asarray(contact, bool), axis=0)


def _harmonic(contact, period_ticks: float) -> np.ndarray:
    c = np.asarray(contact, float)
    t = np.arange(c.shape[0])
    return np.mean(c * np.exp(-2j * np.pi * t / period_ticks)[:, None], axis=0)


MAX_STRIDES_PER_CYCLE = 4
"""The most strides per control cycle a gait is looked for with (100 ticks: strides of 25 ticks and longer)."""


def strides_per_cycle(contact, period_ticks: int = 100) -> int:
    """The number of strides per control cycle (the module docstring says how it is found)."""
    strengths = np.array([periodicity(contact, period_ticks / k) for k in range(1, MAX_STRIDES_PER_CYCLE + 1)])
    return int(np.flatnonzero(strengths >= 0.5 * strengths.max())[0]) + 1


def phase_offsets(contact, period_ticks: float = 100) -> np.ndarray:
    """Phase of each foot's contact pattern relative to L1, in cycles [0, 1) (NaN: foot never cycles)."""
    h = _harmonic(contact, period_ticks)
    phase = -np.angle(h) / (2 * np.pi)
    offsets = np.mod(phase - phase[0], 1.0)
    return np.where(np.abs(h) > 1e-6, offsets, np.nan)


def periodicity(contact, period_ticks: float = 100) -> float:
    """Mean first-harmonic strength relative to a square wave of the same duty factor (0..1)."""
    duty = duty_factors(contact)
    square = np.abs(np.sin(np.pi * duty)) / np.pi  # |first harmonic| of a duty-d square wave
    h = np.abs(_harmonic(contact, period_ticks))
    cycling = square > 1e-6
    return float(np.mean(h[cycling] / square[cycling])) if np.any(cycling) else 0.0


def _resultant(phases) -> tuple[float, float]:
    z = np.mean(np.exp(2j * np.pi * np.asarray(phases)))
    return float(np.abs(z)), float(np.mod(np.angle(z) / (2 * np.pi), 1.0))


def classify(contact, legs: Legs, period_ticks: int = 100) -> str:
    """The gait class of ``contact`` ((T, legs.count) bool) by the module docstring's rules, ``legs``' alternating
    halves (``legs.alternating_gait``: the spiders' ``alternating tetrapod``) for the alternating rule."""
    contact = np.asarray(contact, bool)
    duty = duty_factors(contact)
    if np.all(duty >= 0.95):
        return "standing"
    if np.mean(~np.any(contact, axis=1)) >= 0.1:
        return "hopping"
    stride_ticks = period_ticks / strides_per_cycle(contact, period_ticks)
    if periodicity(contact, stride_ticks) < 0.25:
        return "irregular"
    phases = np.nan_to_num(phase_offsets(contact, stride_ticks))
    (r_a, mean_a), (r_b, mean_b) = (_resultant(phases[list(half)]) for half in legs.alternating)
    apart = np.mod(mean_b - mean_a, 1.0)
    if r_a > 0.7 and r_b > 0.7 and 0.35 <= apart <= 0.65:
        return legs.alternating_gait
    if _resultant(phases)[0] > 0.8:
        return "synchronous"
    return "wave"


def cost_of_transport(energy_j, mass_kg, distance_m, gravity=9.8):
    """Dimensionless energy per weight per distance; inf when the body did not advance."""
    distance = np.abs(np.asarray(distance_m, float))
    with np.errstate(divide="ignore"):
        return np.where(distance > 0, np.asarray(energy_j) / (mass_kg * gravity * np.maximum(distance, 1e-12)), np.inf)


def footfall_diagram(ax, contact, time_s, legs: Legs):
    """Hildebrand footfall diagram: a bar where each foot is on the ground."""
    contact = np.asarray(contact, bool)
    dt = float(np.median(np.diff(time_s))) if len(time_s) > 1 else 0.01
    for leg in range(contact.shape[1]):
        down = contact[:, leg].astype(int)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], down, [0]])))
        spans = [(time_s[a], (b - a) * dt) for a, b in zip(edges[::2], edges[1::2])]
        ax.broken_barh(spans, (leg - 0.4, 0.8), color="0.2")
    ax.set_yticks(range(contact.shape[1]), legs.names)
    ax.invert_yaxis()
    ax.set_xlabel("time (s)")
    return ax
