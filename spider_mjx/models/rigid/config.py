"""The rigid spider's settings (``RigidConfig``) and the names and limits of its MJCF that every part reads."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from pathlib import Path
from typing import ClassVar

import jax
import mujoco

from spider_mjx.legs import SPIDER, Legs
from spider_mjx.models.contract import Conditions, ScoredWindow

LEGS = SPIDER
"""The legs this model's body has (``spider_mjx.legs``)."""

XML_PATH = Path(__file__).parents[1] / "xmls" / "spider.xml"
MOTOR_NAMES = tuple(f"{leg}_{axis}" for leg in LEGS.names for axis in ("yaw", "pitch"))
ROOT_BODY = "cephalothorax"
LEG_SEGMENTS = ("femur", "tibia", "tarsus")
CONTACT_TOLERANCE_M = 0.002
BACKENDS = ("mjx", "mujoco", "warp")
MJX_IMPLS = ("jax", "warp")
FOOT_TIPS = ("capsule", "sphere")
CONES = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}
INTEGRATORS = {"Euler": mujoco.mjtIntegrator.mjINT_EULER, "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}
JOINT_LIMIT_RAD = math.radians(30.0)
"""The paper's robot: every hip joint's range is +-this (the MJCF's ``hip`` class), and so is its motor's set point."""
SEGMENT_ANGLES_DEG = {"femur": 30.0, "tibia": -60.0, "tarsus": -80.0}
"""How steeply each leg segment of the MJCF rises (+) or falls (-) from the horizontal, outwards from the hip."""
MORPHOLOGY_LIMITS = {
    "hip_yaw_range_deg": (0.0, 90.0, "degrees either way (a range wider than 180 degrees would let a leg swing "
                                     "through the body)"),
    "hip_pitch_range_deg": (0.0, 90.0, "degrees either way (a range wider than 180 degrees would let a leg swing "
                                       "through the body)"),
    "motor_torque_n_m": (0.0, 100.0, "N m (zero torque moves nothing)"),
    "motor_speed_rad_s": (0.0, 100.0, "rad/s (zero speed moves nothing)"),
    "femur_m": (0.0, 1.0, "m"), "tibia_m": (0.0, 1.0, "m"), "tarsus_m": (0.0, 1.0, "m"),
    "body_mass_kg": (0.0, 100.0, "kg"),
}
"""Each morphology setting's physical range, open at 0 and closed at the top, and its unit: a value outside it is
refused in one sentence."""
WINDUP_RANGE_RAD = 30.0
"""The set point's range as the MJCF was read before ``windup`` existed (its actrange, meant in degrees)."""
SETTINGS_OF_EARLIER_RUNS = {"windup": True}
"""Settings a run directory's config.json lacks when it was written before they existed: what its run used."""


def present_names(settings: dict) -> dict:
    """Settings under their present names, as earlier run directories' config.json files hold them: their
    ``seconds_per_value`` times ``values_per_cycle`` is ``period_s``."""
    settings = dict(settings)
    if "seconds_per_value" in settings:
        seconds = settings.pop("seconds_per_value")
        if "period_s" not in settings:
            settings["period_s"] = seconds * settings.get("values_per_cycle", RigidConfig.values_per_cycle)
    return settings



def default_backend() -> str:
    """``mjx`` when jax sees a GPU, else ``mujoco`` (MJX on a CPU is far slower than MuJoCo C)."""
    return "mjx" if any(d.platform == "gpu" for d in jax.devices()) else "mujoco"


NO_HELD_LEGS = "the rigid spider's motors have no fixed raised pose to hold a leg in"


@dataclasses.dataclass(frozen=True)
class RigidConfig(ScoredWindow, Conditions):
    """Simulation settings of the rigid spider; the body itself lives in the MJCF (``Conditions`` change it: lost
    legs, terrain, the start pose)."""

    LEGS: ClassVar[Legs] = LEGS

    backend: str = "auto"
    """'mjx', 'mujoco', 'warp' (the whole evaluation in MuJoCo Warp), or 'auto' (mjx on a GPU, mujoco otherwise)."""
    period_s: float = 1.0
    """Seconds of one control period, the cycle the table repeats (the paper's 1 s); each of its values is held
    ``period_s / values_per_cycle``, a whole number of ticks (so that a zero-mean row returns its set point)."""
    values_per_cycle: int = 4
    """Commanded rates per motor and period (the paper's 4)."""
    timestep_s: float | None = None
    """Physics timestep; None keeps the MJCF's (5 ms). Must divide the tick."""
    solver_iterations: int | None = None
    """Newton iterations; None keeps the MJCF's."""
    line_search_iterations: int | None = None
    foot_tips: str = "capsule"
    """What of a tarsus touches the ground: the whole 'capsule' (the MJCF's), or only a 'sphere' at its tip."""
    cone: str | None = None
    """Friction cone, 'elliptic' or 'pyramidal'; None keeps the MJCF's (elliptic)."""
    integrator: str | None = None
    """'Euler' or 'implicitfast'; None keeps the MJCF's (Euler)."""
    reference_power_w: float = 2.0
    """Objective reference: about the motor power of a random table (W)."""
    threads: int | None = None
    """Threads of the mujoco backend; None uses every CPU."""
    scan_unroll: int = 1
    """Physics steps per iteration of the mjx backend's lax.scan: a speed knob that changes float rounding (on a GPU
    enough to move chaotic gaits, docs/performance.md)."""
    mjx_impl: str = "jax"
    """Physics of the mjx backend: 'jax' (MJX's own) or 'warp' (MuJoCo Warp's kernels, through NVIDIA Warp)."""
    whole_legs_collide: bool = False
    """Every leg capsule touches the ground, not only the tarsi and the body (a spider on its back rests on its
    femurs and tibiae: righting needs it)."""
    posture: bool = False
    """The controls start every row with a set-point angle (rad) that the motor reaches while the spider settles,
    and the cycle starts from: (16, 1 + values_per_cycle) (``--controls posture`` searches it)."""
    windup: bool = False
    """Set points held within +-30 rad instead of the joint's +-30 degrees: the MJCF as read before this setting
    (a set point then winds up past the joint's limit), for the run directories made with it."""
    hip_yaw_range_deg: float = 30.0
    """Morphology: each hip's yaw (forward and back) moves within +-this many degrees, and so does its set point (the
    paper's robot: 30)."""
    hip_pitch_range_deg: float = 30.0
    """Morphology: each hip's pitch (up and down) moves within +-this many degrees (the paper's robot: 30)."""
    motor_torque_n_m: float = 0.6
    """Morphology: the most torque each hip motor gives (N m; the MJCF's 0.6)."""
    motor_speed_rad_s: float = 3.14159
    """Morphology: the fastest rate a motor is commanded (rad/s): the control range is +-this (the MJCF's pi)."""
    femur_m: float = 0.08
    """Morphology: length of each femur (m; the MJCF's 0.08); a segment's mass keeps its length's share of 0.02 kg
    per 8 cm (the MJCF's density and radius)."""
    tibia_m: float = 0.10
    """Morphology: length of each tibia (m; the MJCF's 0.10)."""
    tarsus_m: float = 0.06
    """Morphology: length of each tarsus (m; the MJCF's 0.06)."""
    body_mass_kg: float = 0.5
    """Morphology: mass of the cephalothorax (kg; the MJCF's 0.5, of the robot's 0.98)."""

    def __post_init__(self):
        self.check_conditions()
        if self.disabled_legs and self.leg_loss == "held":
            raise ValueError(f"leg_loss held: {NO_HELD_LEGS}; held legs are the point-mass spider's (amputated and "
                             "limp are both models').")
        for name in ("whole_legs_collide", "posture", "windup"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}.")
        if self.backend not in BACKENDS + ("auto",):
            raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, auto; got {self.backend!r}.")
        if self.mjx_impl not in MJX_IMPLS:
            raise ValueError(f"mjx_impl must be one of {', '.join(MJX_IMPLS)}; got {self.mjx_impl!r}.")
        for name, choices in (("foot_tips", FOOT_TIPS), ("cone", CONES), ("integrator", INTEGRATORS)):
            value = getattr(self, name)
            if value is not None and value not in choices:
                raise ValueError(f"{name} must be one of {', '.join(choices)}; got {value!r}.")
        on_warp = "backend='warp'" if self.backend == "warp" else "mjx_impl='warp'" if self.mjx_impl == "warp" else None
        if on_warp and not self.ground.flat:
            raise ValueError(f"terrain {self.terrain}: {on_warp} sizes its contacts for the flat floor only; "
                             "use the mjx backend (mjx_impl='jax') or the mujoco backend on other terrain.")
        if on_warp and importlib.util.find_spec("warp") is None:
            raise ValueError(f"{on_warp} needs NVIDIA Warp: pip install -e '.[warp]' (the warp-lang package).")
        self.check_window()
        for name in ("period_s", "reference_power_w", *MORPHOLOGY_LIMITS):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}.")
        for name, (low, high, unit) in MORPHOLOGY_LIMITS.items():
            if not low < getattr(self, name) <= high:
                raise ValueError(f"{name} must be more than {low:g} and at most {high:g} {unit}, got "
                                 f"{getattr(self, name)!r}.")
        self.check_values_per_cycle()
        if self.posture and self.settle_s < self.posture_settle_min_s:
            raise ValueError(f"posture needs settle_s >= {self.posture_settle_min_s:.3g} s (a motor reaches any angle of "
                             f"its joint's range at its top rate in that time), got {self.settle_s!r}.")
        ticks_per_value = self.seconds_per_value / self.tick_s
        if abs(ticks_per_value - round(ticks_per_value)) > 1e-6 or round(ticks_per_value) < 1:
            raise ValueError(f"`period_s` / `values_per_cycle` must be a whole number of ticks ({self.tick_s:g} s), so "
                             f"that every value is held as long: {self.period_s:g} s / {self.values_per_cycle} is "
                             f"{self.seconds_per_value:.4g} s.")
        if self.timestep_s is not None:
            sub = self.tick_s / self.timestep_s
            if not self.timestep_s > 0 or abs(sub - round(sub)) > 1e-6:
                raise ValueError("timestep_s must divide tick_s into a whole number of sub-steps.")
        for name in ("solver_iterations", "line_search_iterations", "threads", "scan_unroll"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ValueError(f"{name} must be a positive integer, got {value!r}.")

    def check_values_per_cycle(self) -> None:
        value = self.values_per_cycle
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"values_per_cycle must be a positive integer, got {value!r}.")

    @property
    def seconds_per_value(self) -> float:
        """How long each value of the table is held (s)."""
        return self.period_s / self.values_per_cycle

    @property
    def hip_limits_rad(self) -> tuple[float, float]:
        """(yaw, pitch): each hip joint's range is +-these."""
        return math.radians(self.hip_yaw_range_deg), math.radians(self.hip_pitch_range_deg)

    @property
    def posture_settle_min_s(self) -> float:
        """The shortest settle phase in which a motor at its top rate reaches any posture angle."""
        return min(self.hip_limits_rad) / self.motor_speed_rad_s

    @property
    def morphology(self) -> dict:
        """The morphology settings that depart from the paper's robot (the MJCF), by name."""
        return {name: getattr(self, name) for name in MORPHOLOGY_LIMITS
                if getattr(self, name) != getattr(RigidConfig, name)}

    @property
    def ticks_per_value(self) -> int:
        return int(round(self.seconds_per_value / self.tick_s))

    @property
    def period_ticks(self) -> int:
        return self.ticks_per_value * self.values_per_cycle

