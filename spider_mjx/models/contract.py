"""The contract every spider model keeps (:class:`SpiderModel`), and what the models share.

A model evaluates a whole batch of periodic control tables in one call and reports the scored
terms of each; it replays one table into a :class:`Trajectory` of one shared format, and says
how it is drawn (:class:`Drawing`), so that viz, gait analysis, sweeps, bench and experiments use
every model alike and never its private names.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Protocol, runtime_checkable

import numpy as np

from spider_mjx.objective import Weights


class ScoredWindow:
    """Ticks of the settle phase and of the scored window, for configs with settle_s, duration_s, tick_s."""

    @property
    def settle_ticks(self) -> int:
        return int(round(self.settle_s / self.tick_s))

    @property
    def score_ticks(self) -> int:
        return int(round(self.duration_s / self.tick_s))


@dataclasses.dataclass(frozen=True)
class Drawing:
    """How a spider is drawn: spheres at its trajectory's points and capsules between pairs of them.

    Colours are RGBA in [0, 1]. ``foot_points`` index the points drawn as feet (coloured while on
    the ground), one per leg in leg order.
    """

    point_radii_m: np.ndarray  # (P,) sphere radius at each point; 0 draws nothing there
    point_rgba: np.ndarray  # (P, 4)
    segments: np.ndarray  # (S, 2) int: the two points each capsule joins
    segment_radii_m: np.ndarray  # (S,)
    segment_rgba: np.ndarray  # (S, 4)
    foot_points: np.ndarray  # (8,) int


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """One replayed control table, one row per 10 ms control tick (settle phase included).

    ``time_s`` is the end of each tick measured from the start of the scored window, so the
    settle phase has ``time_s <= 0`` and the scored window ``time_s > 0``.
    """

    time_s: np.ndarray  # (T,) s
    body_position_m: np.ndarray  # (T, 3) the cephalothorax's centre
    body_quaternion: np.ndarray  # (T, 4) w, x, y, z: the cephalothorax's orientation
    feet_m: np.ndarray  # (T, 8, 3) foot tips, leg order
    foot_contact: np.ndarray  # (T, 8) bool: foot on the ground
    points_m: np.ndarray  # (T, P, 3) the points of the model's Drawing
    extra: dict  # model-specific series (point-mass: joint angles, energies; rigid: qpos)

    @property
    def scored(self) -> np.ndarray:
        """(T,) bool: the ticks of the scored window."""
        return self.time_s > 0


@runtime_checkable
class SpiderModel(Protocol):
    """What every spider model offers (``models.load(name)`` returns one)."""

    name: str
    config: Any  # the model's frozen config dataclass (settle_s, duration_s, tick_s, ...)
    control_shape: tuple[int, int]  # (control functions, values per cycle)
    control_low: float
    control_high: float
    body_length_m: float  # the unit of "body lengths per second"
    total_mass_kg: float
    leg_names: tuple[str, ...]
    term_scales: dict[str, float]  # reference magnitudes of the objective's terms
    presets: dict[str, Weights]  # named objective weights (the paper's settings)
    default_preset: str
    drawing: Drawing

    def terms(self, controls_batch) -> dict:
        """Pure and jittable: (B, *control_shape) tables -> dict of (B,) terms."""

    def evaluate(self, controls_batch, validate: bool = True) -> dict:
        """The compiled ``terms`` of a batch; ``validate`` first checks shape and bounds (one sentence)."""

    def trajectory(self, table, seconds: float | None = None) -> Trajectory:
        """Replay one table (``seconds`` replacing the scored duration)."""


def check_controls(model, controls, batched: bool = True, unit: str = "") -> np.ndarray:
    """``controls`` as float32 if it is (B, *control_shape) (or one table) within the bounds, else ValueError."""
    arr = np.asarray(controls, np.float32)
    shape = arr.shape[1:] if batched else arr.shape
    if arr.ndim != len(model.control_shape) + batched or shape != model.control_shape:
        want = ("(B, " if batched else "(") + ", ".join(map(str, model.control_shape)) + ")"
        raise ValueError(f"controls must have shape {want}, got {arr.shape}.")
    if not np.all(np.isfinite(arr)) or arr.min() < model.control_low or arr.max() > model.control_high:
        raise ValueError(f"controls must be finite and lie in [{model.control_low:.4g}, {model.control_high:.4g}]{unit}.")
    return arr


def yaw_quaternion(yaw) -> np.ndarray:
    """(..., 4) w, x, y, z quaternions of rotations by ``yaw`` (rad) about the vertical."""
    half = 0.5 * np.asarray(yaw, np.float64)
    zero = np.zeros_like(half)
    return np.stack([np.cos(half), zero, zero, np.sin(half)], axis=-1)
