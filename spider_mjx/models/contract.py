"""The contract every spider model keeps (:class:`SpiderModel`), and what the models share.

A model evaluates a whole batch of periodic control tables in one call and reports the scored
terms of each; it replays one table into a :class:`Trajectory` of one shared format, and says
how it is drawn (:class:`Drawing`), so that viz, gait analysis, sweeps, bench and experiments use
every model alike and never its private names.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from spider_mjx import terrain
from spider_mjx.legs import Legs
from spider_mjx.objective import Weights

LEG_LOSSES = ("amputated", "limp", "held")
START_POSES = ("upright", "upside-down", "on-side", "random")


def in_heading_frame(x, y, cos, sin):
    """Positions (numpy or jax arrays) in the frame of the heading with this cosine and sine: (forward along it,
    lateral to its left)."""
    return x * cos + y * sin, y * cos - x * sin


MAX_SIMULATED_TICKS = 10_000_000
"""The most control ticks one candidate simulates (28 hours at 10 ms): beyond, a window is a typo, not a study."""


@dataclasses.dataclass(frozen=True)
class ScoredWindow:
    """When a candidate is scored, and how it starts: the settings every model's config shares (SI units).

    A candidate starts in its rest pose, held still for ``settle_s`` while it drops onto the ground;
    its control table then runs, unscored for ``warmup_s`` (the first strides, a transient; a whole
    number of control periods keeps the scored window on period boundaries), and is scored over
    ``duration_s`` (whole periods give a speed between period boundaries). ``warmup_s = 0`` is the
    paper's setup. The start can be perturbed (the validation of gaits does): the body turned by
    ``start_heading_rad`` about the vertical (its forward direction turns with it), raised by
    ``start_raise_m``, and the table started ``phase_offset_s`` into its cycle.
    """

    settle_s: float = 0.5
    warmup_s: float = 1.0
    duration_s: float = 3.0
    tick_s: float = 0.01
    start_heading_rad: float = 0.0
    start_raise_m: float = 0.0
    phase_offset_s: float = 0.0

    def check_window(self) -> None:
        """One sentence for a window or start that cannot be simulated."""
        for field in dataclasses.fields(ScoredWindow):
            name, value = field.name, getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}.")
        if self.tick_s <= 0:
            raise ValueError(f"tick_s must be a positive number of seconds, got {self.tick_s:g}.")
        if self.duration_s < self.tick_s:
            raise ValueError(f"duration_s must be at least one tick ({self.tick_s:g} s), got {self.duration_s:g}.")
        for name in ("settle_s", "warmup_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be a number of seconds >= 0, got {getattr(self, name):g}.")
        total = self.settle_s + self.warmup_s + self.duration_s
        if total / self.tick_s > MAX_SIMULATED_TICKS:
            raise ValueError(f"settle_s + warmup_s + duration_s must be at most {MAX_SIMULATED_TICKS:,} ticks of "
                             f"{self.tick_s:g} s, got {total:g} s.")
        if self.start_raise_m < 0:
            raise ValueError(f"start_raise_m must be >= 0 (the body starts above the ground), got {self.start_raise_m!r}.")
        ticks = self.phase_offset_s / self.tick_s
        if abs(ticks - round(ticks)) > 1e-6:
            raise ValueError(f"phase_offset_s must be a whole number of ticks ({self.tick_s:g} s), got {self.phase_offset_s!r}.")

    @property
    def settle_ticks(self) -> int:
        return int(round(self.settle_s / self.tick_s))

    @property
    def lead_ticks(self) -> int:
        """Ticks before the scored window: the settle phase and the warm-up."""
        return self.settle_ticks + int(round(self.warmup_s / self.tick_s))

    @property
    def score_ticks(self) -> int:
        return int(round(self.duration_s / self.tick_s))

    @property
    def simulated_ticks(self) -> int:
        """Every tick a candidate is simulated for."""
        return self.lead_ticks + self.score_ticks

    @property
    def phase_ticks(self) -> int:
        return int(round(self.phase_offset_s / self.tick_s))

    @property
    def tick_end_s(self) -> np.ndarray:
        """(simulated_ticks,) the end of every tick from the start of the scored window (a Trajectory's ``time_s``)."""
        return (np.arange(self.simulated_ticks) - self.lead_ticks + 1) * self.tick_s

    @property
    def heading_cos_sin(self) -> tuple[float, float]:
        """The start heading's cosine and sine."""
        return math.cos(self.start_heading_rad), math.sin(self.start_heading_rad)

    def heading_frame(self, x, y):
        """Positions (numpy or jax arrays) in the frame of the start heading: (forward along it, lateral to its left)."""
        return in_heading_frame(x, y, *self.heading_cos_sin)

    def scored_periods(self, period_ticks: int) -> int:
        """Whole control periods in the scored window (the spread of per-period displacement uses these)."""
        return self.score_ticks // period_ticks


@dataclasses.dataclass(frozen=True)
class Conditions:
    """What the spider has lost, what it stands on and how it lies at the start: the settings both models share.

    ``LEGS`` are the body's legs (each model's config declares its own, ``spider_mjx.legs``); ``disabled_legs``
    names legs of them that ``leg_loss`` takes away: ``amputated``
    (the leg is gone: no mass, no contact, no muscles or motors; its control rows do nothing) or
    ``limp`` (present, with its mass and contacts, but its muscles or motors give no force) or ``held`` (occupied, as
    if carrying something: present with its mass, held up off the ground in a fixed raised pose whatever the table
    says, touching nothing; the point-mass spider's only).
    ``terrain`` is a ``spider_mjx.terrain`` spec. ``start_pose`` turns the body before the settle phase
    (``upright``, ``upside-down``, ``on-side`` (rolled onto its right side), or ``random``, a random
    orientation drawn from ``start_pose_seed``); only the rigid spider can start other than upright.
    """

    LEGS: ClassVar[Legs]

    disabled_legs: tuple[str, ...] = ()
    leg_loss: str = "amputated"
    terrain: str = "flat"
    start_pose: str = "upright"
    start_pose_seed: int = 0

    def check_conditions(self) -> None:
        """One sentence for a damage, terrain or start pose that cannot be simulated."""
        legs = self.disabled_legs
        if isinstance(legs, str) or not all(isinstance(leg, str) for leg in legs):
            raise ValueError(f"disabled_legs must be leg names such as L1,R3, got {legs!r}.")
        unknown = [leg for leg in legs if leg not in self.LEGS.names]
        if unknown:
            raise ValueError(f"disabled_legs: unknown leg {unknown[0]!r}; the legs are {', '.join(self.LEGS.names)}.")
        if len(set(legs)) != len(legs):
            raise ValueError(f"disabled_legs names a leg twice: {','.join(legs)}.")
        if len(legs) == self.LEGS.count:
            raise ValueError("disabled_legs disables every leg: a spider needs at least one leg to move.")
        if self.leg_loss not in LEG_LOSSES:
            raise ValueError(f"leg_loss must be one of {', '.join(LEG_LOSSES)}, got {self.leg_loss!r}.")
        terrain.parse(self.terrain, "terrain")
        if self.start_pose not in START_POSES:
            raise ValueError(f"start_pose must be one of {', '.join(START_POSES)}, got {self.start_pose!r}.")
        if isinstance(self.start_pose_seed, bool) or not isinstance(self.start_pose_seed, int):
            raise ValueError(f"start_pose_seed must be an integer, got {self.start_pose_seed!r}.")

    @property
    def ground(self) -> terrain.Terrain:
        return terrain.parse(self.terrain, "terrain")

    @property
    def leg_present(self) -> np.ndarray:
        """(legs,) bool: the legs that have mass and touch the ground (all but the amputated ones)."""
        gone = self.disabled_legs if self.leg_loss == "amputated" else ()
        return np.array([leg not in gone for leg in self.LEGS.names])

    @property
    def leg_driven(self) -> np.ndarray:
        """(legs,) bool: the legs whose muscles or motors give force (all but the disabled ones; a held leg's hold it
        up)."""
        return np.array([leg not in self.disabled_legs or self.leg_loss == "held" for leg in self.LEGS.names])

    @property
    def leg_held(self) -> np.ndarray:
        """(legs,) bool: the legs held up off the ground (``leg_loss`` ``held``): their table rows do nothing."""
        return np.array([leg in self.disabled_legs and self.leg_loss == "held" for leg in self.LEGS.names])

    @property
    def leg_touches(self) -> np.ndarray:
        """(legs,) bool: the legs that can touch the ground (all but the amputated and the held ones)."""
        return self.leg_present & ~self.leg_held


@dataclasses.dataclass(frozen=True)
class Capabilities:
    """What a model can do, known before one is built (``models.capabilities(name)``): the command line, the
    population, studies and experiments ask it instead of testing the model's name."""

    noun: str
    """What the model is called in a sentence ("point-mass spider")."""
    settings: type
    """Its config dataclass: every setting it takes (a ``ScoredWindow`` and a ``Conditions``)."""
    simulators: tuple[str, ...] = ()
    """The ``backend`` values it can run on besides ``auto`` (none: its own JAX physics alone)."""
    differentiable: bool = False
    """Whether gradients flow through its physics (the ``gradient`` optimizer needs them)."""
    start_poses: tuple[str, ...] = ("upright",)
    leg_losses: tuple[str, ...] = LEG_LOSSES
    terrains: tuple[str, ...] = terrain.KINDS
    posture: bool = False
    """Whether its tables can start with a set-point angle per motor (``controls = "posture"``)."""
    missing: dict[str, str] = dataclasses.field(default_factory=dict)
    """Why it lacks a setting or capability that another model has, by name (one clause)."""

    @property
    def setting_names(self) -> frozenset[str]:
        return frozenset(f.name for f in dataclasses.fields(self.settings))


def settings_from_json(overrides: dict) -> dict:
    """Model settings read back from JSON, where tuples arrive as lists."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}


def disabled_look(drawing: "Drawing", conditions: Conditions, leg_of_point: np.ndarray,
                  leg_of_segment: np.ndarray) -> "Drawing":
    """A drawing with the amputated legs left out (radius 0, no segments) and the limp ones drawn grey."""
    present, driven = conditions.leg_present, conditions.leg_driven
    radii, point_rgba = drawing.point_radii_m.copy(), drawing.point_rgba.copy()
    segment_rgba = drawing.segment_rgba.copy()
    on_leg = leg_of_point >= 0
    radii[on_leg & ~present[np.maximum(leg_of_point, 0)]] = 0.0
    limp = on_leg & present[np.maximum(leg_of_point, 0)] & ~driven[np.maximum(leg_of_point, 0)]
    point_rgba[limp] = LIMP_RGBA
    segment_rgba[present[leg_of_segment] & ~driven[leg_of_segment]] = LIMP_RGBA
    kept = present[leg_of_segment]
    return dataclasses.replace(drawing, point_radii_m=radii, point_rgba=point_rgba, segments=drawing.segments[kept],
                               segment_radii_m=drawing.segment_radii_m[kept], segment_rgba=segment_rgba[kept])


LIMP_RGBA = (0.6, 0.6, 0.6, 1.0)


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
    """One replayed control table, one row per 10 ms control tick (settle phase and warm-up included).

    ``time_s`` is the end of each tick measured from the start of the scored window, so the
    settle phase and warm-up have ``time_s <= 0`` and the scored window ``time_s > 0``.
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

    @classmethod
    def joined(cls, parts: list["Trajectory"]) -> "Trajectory":
        """The trajectory of parts simulated one after another (``SpiderModel.continued``), ticks in order."""
        join = lambda values: np.concatenate([np.asarray(v) for v in values], axis=0)
        fields = {f.name: join([getattr(p, f.name) for p in parts]) for f in dataclasses.fields(cls) if f.name != "extra"}
        return cls(**fields, extra={k: join([p.extra[k] for p in parts]) for k in parts[0].extra})


@dataclasses.dataclass(frozen=True)
class Continuation:
    """Where a walk simulated part by part (``SpiderModel.continued``) stopped: the control ticks simulated and the
    simulator's state after them, which only the model that made it reads."""

    tick: int
    physics: Any


@runtime_checkable
class SpiderModel(Protocol):
    """What every spider model offers (``models.load(name)`` returns one)."""

    name: str
    config: Any  # the model's frozen config dataclass, a ScoredWindow (settle_s, warmup_s, duration_s, ...)
    control_shape: tuple[int, int]  # (control functions, values per cycle)
    control_low: float
    control_high: float
    body_length_m: float  # the unit of "body lengths per second"
    total_mass_kg: float
    legs: Legs  # the body's legs (its config's LEGS): names, sides, the alternating gait's halves
    term_scales: dict[str, float]  # reference magnitudes of the objective's terms
    presets: dict[str, Weights]  # named objective weights (the paper's settings)
    default_preset: str
    default_controls: str  # what the optimizer searches unless told (``spider_mjx.controls.parse``)
    default_start: str  # where the chains start unless told (``population.STARTS``)
    posture_limit_rad: float | None  # the largest posture angle of a table's first column (None: tables have none)
    drawing: Drawing

    capabilities: Capabilities  # what it can do (its module's CAPABILITIES)
    period_ticks: int  # ticks of one control period (the table's cycle)
    reference_simulator: dict  # settings that re-simulate it in an independent simulator ({} when it has none)

    def terms(self, controls_batch) -> dict:
        """Pure and jittable: (B, *control_shape) tables -> dict of (B,) terms, at least TERM_NAMES."""

    def evaluate(self, controls_batch, validate: bool = True) -> dict:
        """The compiled ``terms`` of a batch; ``validate`` first checks shape and bounds (one sentence)."""

    def trajectory(self, table, seconds: float | None = None) -> Trajectory:
        """Replay one table (``seconds`` replacing the scored duration)."""

    def continued(self, table, ticks: int, state: Continuation | None = None) -> tuple[Trajectory, Continuation]:
        """The next ``ticks`` control ticks of one table simulated from ``state`` (None: the start, before tick 0),
        the table read at those ticks, and the state after them: a walk simulated a part at a time costs the ticks
        it walks, whatever table each part plays. The parts ``Trajectory.joined`` are ``trajectory(table)`` of a
        table whose ticks are what each part read (to the simulator's rounding)."""

    def sequenced(self, periods: int) -> "SpiderModel":
        """This model with a control table ``periods`` of its periods long, played once through and then repeated, so
        that tables concatenated along their last axis are a gait sequence switching at period boundaries with the
        phase kept (a steered walk); no warm-up, the window those periods."""

    def stepping_gaits(self, key, count: int) -> np.ndarray:
        """(count, *control_shape) tables of random stepping gaits drawn with ``key``: every leg lifts and swings
        forward, then sweeps back foot down, at the phases the model draws (the chains' ``stepping`` start)."""

    def batch_input(self, controls_batch):
        """A batch as its simulator reads it without a copy (a device array for JAX physics, host arrays for
        simulators outside JAX): what a timing of ``evaluate`` passes."""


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


TERM_NAMES = ("forward_velocity", "lateral_drift", "heading_change", "energy", "smoothness", "height_mean",
              "airborne_fraction", "duty_factor", "lowest_up", "fallen", "steadiness", "righting_time", "upright_after",
              "highest_up", "turn_rate", "path_speed")
"""What every model's ``terms`` returns (units: spider_mjx.results.TERM_UNITS; meanings: each model's docstring)."""


def up_component(quat, xp=np):
    """The vertical component of a body's up axis from its (..., 4) w, x, y, z quaternion: the cosine of its tilt."""
    return 1.0 - 2.0 * (quat[..., 1] ** 2 + quat[..., 2] ** 2)


def quaternion_yaw(quat, xp=np):
    """The heading (rad, about the vertical) of a body from its (..., 4) w, x, y, z quaternion."""
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    return xp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def period_spread(forward, start, periods: int, period_ticks: int, xp=np):
    """Standard deviation of the forward displacement per control period (m) from the forward coordinate at every
    scored tick (..., ticks) and at the window's start (...): over its whole periods, 0 with fewer than two."""
    if periods < 2:
        return xp.zeros_like(start)
    ends = forward[..., period_ticks - 1 : periods * period_ticks : period_ticks]
    steps = xp.diff(xp.concatenate([start[..., None], ends], axis=-1), axis=-1)
    return xp.std(steps, axis=-1)


def yaw_quaternion(yaw) -> np.ndarray:
    """(..., 4) w, x, y, z quaternions of rotations by ``yaw`` (rad) about the vertical."""
    half = 0.5 * np.asarray(yaw, np.float64)
    zero = np.zeros_like(half)
    return np.stack([np.cos(half), zero, zero, np.sin(half)], axis=-1)
