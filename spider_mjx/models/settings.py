"""The model settings a run may change on either spider, as one typed spec: what the command line's flags are made
from (the scored window, the conditions, the rigid spider's control resolution, physics levers and morphology).

Every field keeps the model's own setting unless given (None, or a flag left off): the defaults live in the models'
configs (``contract.ScoredWindow``, ``contract.Conditions``, ``rigid.RigidConfig``), written once there, and a
model refuses a setting it does not take in one sentence (``models.load``). Sweeps and studies set any field of the
model's config in their ``[model_settings]`` table, which ``models.load`` reads the same way.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from spider_mjx.models.contract import LEG_LOSSES, START_POSES
from spider_mjx.models.rigid.config import CONES, FOOT_TIPS, RigidConfig

FootTips = Literal[FOOT_TIPS]
Cone = Literal[tuple(CONES)]
LegLoss = Literal[LEG_LOSSES]
StartPose = Literal[START_POSES]


def given(settings) -> dict:
    """The fields of a settings dataclass that are set (not None), nested ones flattened into the same dict."""
    out = {}
    for field in dataclasses.fields(settings):
        value = getattr(settings, field.name)
        if dataclasses.is_dataclass(value):
            out.update(value.given())
        elif value is not None:
            out[field.name] = value
    return out


@dataclasses.dataclass(frozen=True)
class RigidLevers:
    """The rigid spider's physics levers (each None: the MJCF's)."""

    solver_iterations: int | None = None
    """rigid: Newton iterations per physics step (default: the MJCF's 4; 8 reaches converged physics,
    docs/performance.md)."""
    foot_tips: FootTips | None = None
    """rigid: what of a tarsus touches the ground, the whole capsule (the MJCF's) or a sphere at its tip (one
    contact per foot instead of two)."""
    cone: Cone | None = None
    """rigid: the friction cone, elliptic (the MJCF's) or pyramidal (other physics, about twice the speed on MuJoCo
    Warp: docs/performance.md)."""

    def given(self) -> dict:
        return given(self)


@dataclasses.dataclass(frozen=True)
class RigidMorphology:
    """The robot's body (each None: the model's own, for the rigid spider the paper's robot as the MJCF has it;
    ``RigidConfig`` says each one's meaning; the segment lengths and the body's mass are the point-mass spider's
    settings too)."""

    hip_yaw_range_deg: float | None = None
    """rigid: each hip's yaw moves within +-this many degrees (default 30)."""
    hip_pitch_range_deg: float | None = None
    """rigid: each hip's pitch moves within +-this many degrees (default 30)."""
    motor_torque_n_m: float | None = None
    """rigid: the most torque of each hip motor, N m (default 0.6)."""
    motor_speed_rad_s: float | None = None
    """rigid: the fastest command of each hip motor, rad/s (default pi)."""
    femur_m: float | None = None
    """Femur length, m (default: the model's; rigid 0.08, where a segment's mass follows its length)."""
    tibia_m: float | None = None
    """Tibia length, m (default: the model's; rigid 0.10)."""
    tarsus_m: float | None = None
    """Tarsus length, m (default: the model's; rigid 0.06)."""
    body_mass_kg: float | None = None
    """The cephalothorax's mass, kg (default: the model's; rigid 0.5 of the robot's 0.98)."""

    def given(self) -> dict:
        return given(self)


@dataclasses.dataclass(frozen=True)
class ModelSettings:
    """The scored window, the conditions (lost legs, terrain, start pose), the rigid spider's control resolution,
    levers and morphology of a run (each None: the model's)."""

    duration_s: float | None = None
    """Scored simulated seconds per candidate (default: the model's, 3 control periods)."""
    settle_s: float | None = None
    """Seconds a candidate is held still at the start while it drops onto the ground (default: the model's, 0.5)."""
    warmup_s: float | None = None
    """Seconds the control table runs unscored after the settle phase (default: the model's, 1 period; 0: the
    paper's)."""
    disabled_legs: str | None = None
    """Legs the spider has lost, by name (L1..L4 left, R1..R4 right, front to back), comma-separated: L1,R3."""
    leg_loss: LegLoss | None = None
    """How the disabled legs are lost: amputated (the default: gone, no mass, no contact), limp (present, no muscle
    or motor force) or held (point-mass: occupied, held up off the ground as if carrying something)."""
    terrain: str | None = None
    """Ground: flat (the default), slope:DEG (rising along the start heading; negative: downhill), steps:HEIGHT_M
    (steps rising ahead), rough:AMPLITUDE_M,SEED (random smooth bumps of that peak height)."""
    start_pose: StartPose | None = None
    """How the body lies at the start (default upright; others rigid only: the point-mass body cannot pitch or
    roll); random is drawn from the start pose seed. With the righting preset: learn to right itself."""
    start_pose_seed: int | None = None
    """Seed of the random start pose (default 0)."""
    whole_legs_collide: bool = RigidConfig.whole_legs_collide
    """rigid: every leg capsule touches the ground, not only the tarsi and the body (needed to right from the back)."""
    values_per_cycle: int | None = None
    """Values of each control function per control period (default: the model's; rigid 4, the paper's)."""
    period_s: float | None = None
    """rigid: seconds of one control period, which the table repeats (default 1, the paper's); each value is held
    period / values per cycle, a whole number of 10-ms ticks."""
    levers: RigidLevers = RigidLevers()
    morphology: RigidMorphology = RigidMorphology()

    def given(self) -> dict:
        """The model settings these change, as ``models.load`` takes them."""
        out = given(self)
        if out.get("whole_legs_collide") == RigidConfig.whole_legs_collide:
            del out["whole_legs_collide"]
        if "disabled_legs" in out:
            out["disabled_legs"] = tuple(leg.strip() for leg in out["disabled_legs"].split(",") if leg.strip())
        return out


@dataclasses.dataclass(frozen=True)
class NamedSettings:
    """Settings of a model's config under a name: a study's case, a repertoire's condition (over the study's or the
    repertoire's own ``model_settings``)."""

    name: str
    settings: dict
