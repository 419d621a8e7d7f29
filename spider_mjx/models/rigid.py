"""Experiment II: the rigid-body spider (paper section 4) in MuJoCo MJX, or in MuJoCo C.

The body is ``xmls/spider.xml`` (its header documents sizes, masses, joints and motors), loaded
unchanged by ``mujoco.MjModel`` and ``mjx.put_model`` unless the config's ``Conditions`` change it
(``_changed_spec``: lost legs lose their motors' force, and amputated ones their mass and
contacts; terrain adds a tilted floor, boxes or a height field; ``whole_legs_collide`` lets every
leg capsule touch the ground). Names are looked up, never indices.

Control: a (16, 4) table of commanded hip angular velocities (rad/s, within the motors' control
range), rows in actuator order (L1 yaw, L1 pitch, ..., R4 pitch), each value held 250 ms, the
table repeating every second (one control period). A motor's command moves its servo's set point,
which stays within the joint's +-30 degrees (``windup=True``: within +-30 rad, the MJCF as runs
before this setting read it, where a set point winds up far past the joint's limit). With
``posture=True`` each row starts with a set-point angle (rad): the motor is commanded at angle /
``settle_s`` throughout the settle phase, so the cycle starts from that posture, and the table is
(16, 1 + 4). The control tick is 10 ms; physics sub-steps at the MJCF's timestep (default 5 ms). A candidate starts in the ``home`` keyframe (in the
``start_pose``, turned, raised or phase-shifted as ``ScoredWindow`` says), settles for ``settle_s`` with zero commands,
runs its table unscored for ``warmup_s``, then is scored over ``duration_s``.

Backends (identical terms from identical sensor readings, see ``_terms``):
* ``mjx``: ``jax.vmap`` over candidates of a ``lax.scan`` of ``mjx.step`` (GPU or CPU), with MJX's
  own JAX physics (``mjx_impl='jax'``) or MuJoCo Warp's kernels called once per step through JAX's
  FFI (``mjx_impl='warp'``, needs ``warp-lang``); the start (qpos, heading, phase) is an input of the compiled
  programs, so every start of one spider shares them;
* ``warp``: the whole evaluation inside MuJoCo Warp (``warp_rollout``: commands written and terms
  summed by Warp kernels, one CUDA graph per control tick on a GPU; needs ``warp-lang``; flat ground);
* ``mujoco``: MuJoCo C through ``mujoco.rollout`` on all CPU threads.
The ``mujoco`` and ``warp`` backends run inside a jitted caller through ``jax.pure_callback``.

Model levers (each changes the MJCF for every backend alike, so they still agree): ``foot_tips='sphere'`` (each
tarsus touches the ground only with a sphere at its tip, one contact instead of a capsule's two), ``cone``
(friction cone), ``integrator``, ``timestep_s`` and the solver's iterations.

Terms (scored window; "forward" is the start heading, +x unless ``start_heading_rad`` turns it,
"lateral" 90 degrees to its left): forward_velocity (m/s, the cephalothorax's forward displacement
over the window / its duration), lateral_drift (m), heading_change (rad, yaw turned), energy (J,
motor work: the integral of |torque x joint rate| over every motor), smoothness (Eu of the table,
rad/s), height_mean (m), airborne_fraction (ticks with neither a foot nor the body on the
ground), duty_factor (mean fraction of ticks a foot is on the ground), lowest_up (the least
vertical component of the body's up axis, 1 level, -1 upside down), fallen (1 if it went below
``objective.UPRIGHT_MIN``, else 0), steadiness (m, the spread of the forward displacement per
control period), righting_time (s, the first scored tick with the body's up axis within 60
degrees of vertical; the duration if none), upright_after (the share of scored ticks from then on
that are upright; 0 if never) and highest_up (the most vertical the up axis got). A foot is on the
ground when its tip is within 2 mm of touching the ground under it; heights are above it.
"""

from __future__ import annotations

import atexit
import contextlib
import dataclasses
import functools
import importlib.util
import io
import math
import os
import threading
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from spider_mjx import controls
from spider_mjx import terrain
from spider_mjx.models.contract import (START_POSES, TERM_NAMES, Capabilities, Conditions, Drawing, ScoredWindow, Trajectory,
                                        check_controls, disabled_look, in_heading_frame, period_spread,
                                        quaternion_yaw, settings_from_json, up_component, yaw_quaternion)
from spider_mjx.legs import LEG_NAMES, TETRAPOD_B, is_left
from spider_mjx.objective import UPRIGHT_MIN, Weights

XML_PATH = Path(__file__).parent / "xmls" / "spider.xml"
MOTOR_NAMES = tuple(f"{leg}_{axis}" for leg in LEG_NAMES for axis in ("yaw", "pitch"))
ROOT_BODY = "cephalothorax"
LEG_SEGMENTS = ("femur", "tibia", "tarsus")
CONTACT_TOLERANCE_M = 0.002
BACKENDS = ("mjx", "mujoco", "warp")
MJX_IMPLS = ("jax", "warp")
FOOT_TIPS = ("capsule", "sphere")
CONES = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}
INTEGRATORS = {"Euler": mujoco.mjtIntegrator.mjINT_EULER, "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}
# Most contacts MuJoCo generates between the floor plane and one geom, by geom type.
_FLOOR_CONTACTS = {mujoco.mjtGeom.mjGEOM_SPHERE: 1, mujoco.mjtGeom.mjGEOM_CAPSULE: 2}


def default_backend() -> str:
    """``mjx`` when jax sees a GPU, else ``mujoco`` (MJX on a CPU is far slower than MuJoCo C)."""
    return "mjx" if any(d.platform == "gpu" for d in jax.devices()) else "mujoco"


@dataclasses.dataclass(frozen=True)
class RigidConfig(ScoredWindow, Conditions):
    """Simulation settings of the rigid spider; the body itself lives in the MJCF (``Conditions`` change it: lost
    legs, terrain, the start pose)."""

    backend: str = "auto"
    """'mjx', 'mujoco', 'warp' (the whole evaluation in MuJoCo Warp), or 'auto' (mjx on a GPU, mujoco otherwise)."""
    seconds_per_value: float = 0.25
    values_per_cycle: int = 4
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

    def __post_init__(self):
        self.check_conditions()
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
        if on_warp and self.terrain != "flat":
            raise ValueError(f"terrain {self.terrain}: {on_warp} sizes its contacts for the flat floor only; "
                             "use the mjx backend (mjx_impl='jax') or the mujoco backend on other terrain.")
        if on_warp and importlib.util.find_spec("warp") is None:
            raise ValueError(f"{on_warp} needs NVIDIA Warp: pip install -e '.[warp]' (the warp-lang package).")
        self.check_window()
        for name in ("seconds_per_value", "reference_power_w"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}.")
        if self.posture and self.settle_s < POSTURE_SETTLE_MIN_S:
            raise ValueError(f"posture needs settle_s >= {POSTURE_SETTLE_MIN_S:.3g} s (a motor reaches any angle of "
                             f"its joint's range at its top rate in that time), got {self.settle_s!r}.")
        ticks_per_value = self.seconds_per_value / self.tick_s
        if abs(ticks_per_value - round(ticks_per_value)) > 1e-6 or ticks_per_value < 1:
            raise ValueError("seconds_per_value must be a whole number of ticks.")
        if self.timestep_s is not None:
            sub = self.tick_s / self.timestep_s
            if not self.timestep_s > 0 or abs(sub - round(sub)) > 1e-6:
                raise ValueError("timestep_s must divide tick_s into a whole number of sub-steps.")
        for name in ("solver_iterations", "line_search_iterations", "threads", "values_per_cycle", "scan_unroll"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise ValueError(f"{name} must be a positive integer, got {value!r}.")

    @property
    def ticks_per_value(self) -> int:
        return int(round(self.seconds_per_value / self.tick_s))

    @property
    def period_ticks(self) -> int:
        return self.ticks_per_value * self.values_per_cycle


JOINT_LIMIT_RAD = math.radians(30.0)
"""Every hip joint's range is +-this (the MJCF's ``hip`` class), and so is its motor's set point."""
POSTURE_SETTLE_MIN_S = JOINT_LIMIT_RAD / math.pi
"""The shortest settle phase in which a motor at its top rate (pi rad/s) reaches any posture angle."""
WINDUP_RANGE_RAD = 30.0
"""The set point's range as the MJCF was read before ``windup`` existed (its actrange, meant in degrees)."""
SETTINGS_OF_EARLIER_RUNS = {"windup": True}
"""Settings a run directory's config.json lacks when it was written before they existed: what its run used."""
AMPUTATED_MASS_KG = 1e-6
"""Mass of each capsule of an amputated leg: MuJoCo needs a moving body to have some (its joints keep the motor
armature, so nothing divides by zero); 1 mg in a spider of about 1 kg."""
STEP_HALF_WIDTH_M = 5.0


def _changed_spec(config: RigidConfig) -> mujoco.MjSpec:
    """The MJCF with the config's lost legs, sphere foot tips, whole-leg contacts and terrain applied."""
    spec = mujoco.MjSpec.from_file(str(XML_PATH))
    for leg in config.disabled_legs:
        for axis in ("yaw", "pitch"):  # no force: the servo's gain and its bias are zero
            actuator = spec.actuator(f"{leg}_{axis}")
            actuator.gainprm[0] = 0.0
            actuator.biasprm[1] = actuator.biasprm[2] = 0.0
        if config.leg_loss == "amputated":
            for segment in LEG_SEGMENTS:
                geom = spec.geom(f"{leg}_{segment}")
                geom.mass, geom.contype, geom.conaffinity = AMPUTATED_MASS_KG, 0, 0
    if config.foot_tips == "sphere":
        for leg, present in zip(LEG_NAMES, config.leg_present):
            tarsus = spec.geom(f"{leg}_tarsus")
            spec.body(f"{leg}_leg").add_geom(
                name=f"{leg}_tip", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[tarsus.size[0], 0, 0],
                pos=spec.site(f"{leg}_foot").pos, mass=0.0, contype=0, conaffinity=int(present),
                condim=tarsus.condim, friction=tarsus.friction, rgba=tarsus.rgba)
            tarsus.conaffinity = 0
    if config.whole_legs_collide:
        for leg, present in zip(LEG_NAMES, config.leg_present):
            if not present:
                continue
            for segment in LEG_SEGMENTS[:-1]:
                spec.geom(f"{leg}_{segment}").conaffinity = 1
    ground = config.ground
    floor = spec.geom("floor")
    if ground.kind == "slope":
        half = math.radians(-ground.slope_deg) / 2  # a plane rising along +x: turned about +y by -DEG
        floor.quat = [math.cos(half), 0.0, math.sin(half), 0.0]
    elif ground.kind == "steps":
        for k in range(terrain.STEP_COUNT):
            start = terrain.STEP_START_M + k * terrain.STEP_TREAD_M
            end = terrain.STEP_START_M + terrain.STEP_COUNT * terrain.STEP_TREAD_M + 1.0
            spec.worldbody.add_geom(
                name=f"step{k}", type=mujoco.mjtGeom.mjGEOM_BOX, contype=1, conaffinity=0, rgba=floor.rgba,
                size=[(end - start) / 2, STEP_HALF_WIDTH_M, ground.step_height_m / 2],
                pos=[(start + end) / 2, 0.0, (k + 0.5) * ground.step_height_m])
    elif ground.kind == "rough":
        x, y = terrain.grid()
        height = ground.height(x, y)
        low, high = float(height.min()), float(height.max())
        x0, x1, y0, y1 = terrain.ROUGH_EXTENT_M
        spec.add_hfield(name="rough", nrow=x.shape[0], ncol=x.shape[1],
                        size=[(x1 - x0) / 2, (y1 - y0) / 2, high - low, 0.05],
                        userdata=((height - low) / (high - low)).astype(np.float32).ravel().tolist())
        spec.worldbody.add_geom(name="rough_ground", type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="rough",
                                contype=1, conaffinity=0, rgba=floor.rgba,
                                pos=[(x0 + x1) / 2, (y0 + y1) / 2, low])
        floor.pos = [0.0, 0.0, low - 0.05]  # beyond the height field's edge, the ground is its base
    return spec


def load_mj_model(config: RigidConfig) -> mujoco.MjModel:
    changed = config.disabled_legs or config.whole_legs_collide or config.terrain != "flat" or config.foot_tips != "capsule"
    model = _changed_spec(config).compile() if changed else mujoco.MjModel.from_xml_path(str(XML_PATH))
    if config.cone is not None:
        model.opt.cone = CONES[config.cone]
    if config.integrator is not None:
        model.opt.integrator = INTEGRATORS[config.integrator]
    if config.timestep_s is not None:
        model.opt.timestep = config.timestep_s
    if config.solver_iterations is not None:
        model.opt.iterations = config.solver_iterations
    if config.line_search_iterations is not None:
        model.opt.ls_iterations = config.line_search_iterations
    if config.windup:
        model.actuator_actrange[:] = (-WINDUP_RANGE_RAD, WINDUP_RANGE_RAD)
    return model


def strided(addresses):
    """Sensor addresses as a slice where they are evenly spaced (a view, not a gathered copy), else an index array."""
    addresses = np.asarray(addresses)
    steps = np.diff(addresses)
    if steps.size and steps[0] > 0 and np.all(steps == steps[0]):
        return slice(int(addresses[0]), int(addresses[-1]) + 1, int(steps[0]))
    return addresses


class Layout:
    """Sensor slices and other indices, looked up by name once per model, and the start and ground of its config."""

    def __init__(self, model: mujoco.MjModel, config: RigidConfig):
        def sensor(name):
            s = model.sensor(name)
            return slice(int(s.adr[0]), int(s.adr[0]) + int(s.dim[0]))

        self.body_pos = sensor("body_pos")
        self.body_quat = sensor("body_quat")
        self.foot_z = strided([sensor(f"{leg}_foot_pos").start + 2 for leg in LEG_NAMES])
        self.ground = config.ground
        self.foot_xy = None if self.ground.flat else tuple(
            strided([sensor(f"{leg}_foot_pos").start + i for leg in LEG_NAMES]) for i in range(2))
        """The sensor addresses of the feet's x and of their y, read only on terrain other than flat."""
        self.present = config.leg_present
        self.torque = strided([sensor(f"{m}_torque").start for m in MOTOR_NAMES])
        self.rate = strided([sensor(f"{m}_rate").start for m in MOTOR_NAMES])
        self.actuators = np.array([model.actuator(m).id for m in MOTOR_NAMES])
        self.motor_of_actuator = np.argsort(self.actuators)
        foot_geom = model.geom(f"{LEG_NAMES[0]}_tarsus")
        self.foot_radius = float(foot_geom.size[0])
        body_geom = model.geom(ROOT_BODY)
        self.body_radius = float(body_geom.size[0])
        self.home_qpos = np.array(model.key("home").qpos, np.float64)
        self.ctrl_low = model.actuator_ctrlrange[self.actuators, 0].astype(np.float32)
        self.ctrl_high = model.actuator_ctrlrange[self.actuators, 1].astype(np.float32)
        self.start = start_qpos(model, self, config)


# The helpers below take the array module ``xp`` (jax.numpy inside MJX's jitted rollout, numpy for
# MuJoCo C: a host callback must not call back into jax, or the CPU runtime deadlocks).


def _motor_work(sensors, layout: Layout, dt: float, xp):
    """Work of all motors in one physics step, sum of |torque x rate| dt (J), from its sensor data (..., nsensor)."""
    return xp.sum(xp.abs(sensors[..., layout.torque] * sensors[..., layout.rate]), axis=-1) * dt


def _readings(sensors, layout: Layout) -> dict:
    """What the terms read of sensor data (..., nsensor): body position and quaternion, foot heights (and, on
    terrain other than flat, the feet's x and y)."""
    readings = {"body": sensors[..., layout.body_pos], "quat": sensors[..., layout.body_quat],
                "foot_z": sensors[..., layout.foot_z]}
    if layout.foot_xy is not None:
        readings["foot_x"], readings["foot_y"] = (sensors[..., where] for where in layout.foot_xy)
    return readings


def _tick_last(steps, substeps: int):
    """Each tick's last physics step of (..., steps, k)."""
    return steps[..., substeps - 1 :: substeps, :]


def _tick_sums(work, substeps: int):
    """Per-tick sums of per-physics-step work (..., steps)."""
    return work.reshape(work.shape[:-1] + (-1, substeps)).sum(axis=-1)


def _per_tick(readings: dict, work, substeps: int) -> dict:
    """Per-tick records from per-physics-step readings (..., steps, k) and work (..., steps): the readings at each
    tick's last step, the work summed over its steps."""
    return {**{k: _tick_last(v, substeps) for k, v in readings.items()}, "work": _tick_sums(work, substeps)}


def tick_records(sensors, substeps: int, layout: Layout, dt: float, xp):
    """Per-tick records from per-physics-step sensor data (..., steps, nsensor); readings only where kept."""
    return {**_readings(_tick_last(sensors, substeps), layout),
            "work": _tick_sums(_motor_work(sensors, layout, dt, xp), substeps)}


def _feet_down(foot_clearance, layout: Layout, xp):
    """(..., 8) bool from the feet's heights above the ground under them: within 2 mm of touching, and not
    amputated."""
    contact = foot_clearance <= layout.foot_radius + CONTACT_TOLERANCE_M
    return contact if np.all(layout.present) else contact & xp.asarray(layout.present)


def _terms(records, table, start_body, start_quat, heading_cos_sin, layout: Layout, cfg: RigidConfig, xp):
    """Terms of one candidate (or a batch, leading axes) from its scored per-tick records; forward and lateral are
    along and across the start heading of cosine and sine ``heading_cos_sin``."""
    body, quat = records["body"], records["quat"]
    yaw = xp.concatenate([quaternion_yaw(start_quat, xp)[..., None], quaternion_yaw(quat, xp)], axis=-1)
    turn = xp.angle(xp.exp(1j * xp.diff(yaw, axis=-1)))
    foot_clearance, body_clearance = records["foot_z"], body[..., 2]
    if "foot_x" in records:
        foot_clearance = foot_clearance - layout.ground.height(records["foot_x"], records["foot_y"], xp)
        body_clearance = body_clearance - layout.ground.height(body[..., 0], body[..., 1], xp)
    contact = _feet_down(foot_clearance, layout, xp)
    body_down = body_clearance <= layout.body_radius + CONTACT_TOLERANCE_M
    forward, lateral = in_heading_frame(body[..., 0], body[..., 1], *heading_cos_sin)
    start_forward, start_lateral = in_heading_frame(start_body[..., 0], start_body[..., 1], *heading_cos_sin)
    up = up_component(quat, xp)
    lowest_up, highest_up = xp.min(up, axis=-1), xp.max(up, axis=-1)
    upright = up >= UPRIGHT_MIN
    righted = xp.any(upright, axis=-1)
    first = xp.argmax(upright, axis=-1)
    after = xp.arange(up.shape[-1]) >= first[..., None]
    return {
        "forward_velocity": (forward[..., -1] - start_forward) / cfg.duration_s,
        "lateral_drift": lateral[..., -1] - start_lateral,
        "heading_change": xp.sum(turn, axis=-1),
        "lowest_up": lowest_up,
        "highest_up": highest_up,
        "fallen": (lowest_up < UPRIGHT_MIN).astype(lowest_up.dtype),
        "steadiness": period_spread(forward, start_forward, cfg.scored_periods(cfg.period_ticks), cfg.period_ticks, xp),
        "energy": xp.sum(records["work"], axis=-1),
        "smoothness": controls.smoothness(cycle_of(table, cfg), xp),
        "height_mean": xp.mean(body_clearance, axis=-1),
        "airborne_fraction": xp.mean(~xp.any(contact, axis=-1) & ~body_down, axis=-1),
        "duty_factor": xp.mean(contact, axis=(-1, -2)) * (len(LEG_NAMES) / float(np.sum(layout.present))),
        "righting_time": xp.where(righted, (first + 1) * cfg.tick_s, cfg.duration_s).astype(lowest_up.dtype),
        "upright_after": xp.where(righted, xp.sum(upright & after, axis=-1) / xp.sum(after, axis=-1), 0.0
                                  ).astype(lowest_up.dtype),
    }


def _control_steps(table, layout: Layout, cfg: RigidConfig, substeps: int, phase_ticks, xp):
    """(..., 16, 4) table (or (..., 16, 1 + 4) with ``posture``) -> (..., steps, nu) commands per physics step in
    actuator order: zero while settling (with ``posture``: each row's angle / ``settle_s``), then the table's cycle
    started ``phase_ticks`` ticks into it."""
    # Rows put in actuator order first: the (..., 16, 4) table, not the (..., steps, 16) commands, is permuted.
    table = table[..., layout.motor_of_actuator, :]
    settling = table[..., 0] / cfg.settle_s if cfg.posture else xp.zeros_like(table[..., 0])
    table = cycle_of(table, cfg)
    ticks = xp.arange(cfg.simulated_ticks)
    running = xp.maximum(ticks - cfg.settle_ticks, 0) + phase_ticks
    columns = (running // cfg.ticks_per_value) % table.shape[-1]
    per_tick = xp.where((ticks >= cfg.settle_ticks)[:, None], xp.moveaxis(table[..., columns], -1, -2),
                        settling[..., None, :])
    return xp.repeat(per_tick, substeps, axis=-2)


def cycle_of(table, cfg: RigidConfig):
    """The (..., 16, 4) velocity table of a control table: all of it, or (``posture``) what follows the angles."""
    return table[..., 1:] if cfg.posture else table


POSE_QUATERNIONS = {"upright": (1.0, 0.0, 0.0, 0.0), "upside-down": (0.0, 1.0, 0.0, 0.0),
                    "on-side": (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)}
"""w, x, y, z of each start pose before the heading: upside down is turned half a turn about the forward axis, on
its side a quarter turn, left side up."""


def pose_quaternion(cfg: RigidConfig) -> np.ndarray:
    """The start pose's orientation (``random``: uniform over rotations, drawn from ``start_pose_seed``)."""
    if cfg.start_pose == "random":
        q = np.random.default_rng(cfg.start_pose_seed).normal(size=4)
        return q / np.linalg.norm(q)
    return np.asarray(POSE_QUATERNIONS[cfg.start_pose], np.float64)


def ground_clearance(m: mujoco.MjModel, qpos: np.ndarray, ground: terrain.Terrain) -> float:
    """Least height (m) of any geom that touches the ground above the ground under it, at ``qpos``."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    floor = m.geom("floor").id
    lowest = []
    for g in range(m.ngeom):
        if g == floor or not m.geom_conaffinity[g] or int(m.geom_type[g]) not in map(int, _FLOOR_CONTACTS):
            continue
        radius = m.geom_size[g, 0]
        ends = [d.geom_xpos[g]] if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE else _capsule_ends(m, d, g)
        lowest += [p[2] - radius - float(ground.height(np.float64(p[0]), np.float64(p[1]))) for p in ends]
    return min(lowest)


def start_qpos(m: mujoco.MjModel, layout: Layout, cfg: RigidConfig) -> np.ndarray:
    """The ``home`` keyframe's qpos in the start pose, turned by ``start_heading_rad`` about the vertical and raised
    by ``start_raise_m``. In another pose or on terrain other than flat it is first lifted or lowered until it
    clears the ground under it by as much as the home pose clears flat ground."""
    qpos = layout.home_qpos.copy()
    posed = np.zeros(4)
    mujoco.mju_mulQuat(posed, pose_quaternion(cfg), qpos[3:7])
    turn = np.zeros(4)
    mujoco.mju_mulQuat(turn, yaw_quaternion(cfg.start_heading_rad), posed)
    if cfg.start_pose != "upright" or not cfg.ground.flat:
        home = layout.home_qpos.copy()
        flat = ground_clearance(m, home, terrain.Terrain())
        qpos[3:7] = turn
        qpos[2] += flat - ground_clearance(m, qpos, cfg.ground)
    qpos[2] += cfg.start_raise_m
    qpos[3:7] = turn
    return qpos


PRESETS = {
    "ev-only": Weights(velocity=1.0),
    "ev-lateral": Weights(velocity=1.0, lateral=1.0),
    "em-ev": Weights(energy=1.0, velocity=1.0),
    "with-eu": Weights(velocity=1.0, lateral=1.0, smoothness=1.0),
    "walk": Weights(velocity=1.0, lateral=1.0, heading=3.0, upright=10.0, steadiness=1.0, flight=10.0, support=10.0),
    "righting": Weights(velocity=0.0, righting=1.0),
}
"""The paper's Experiment II settings (section 4.5: velocity only, with the lateral penalty, with energy, with Eu),
"walk": ev-lateral with penalties on turning, falling, uneven strides, a flight phase and too little support
(docs/results.md measures it), and
"righting": the time to right the body and staying upright afterwards (with ``start_pose`` on its back or side)."""
DEFAULT_PRESET = "walk"
DEFAULT_CONTROLS = "zero-mean"
"""What `spider-mjx anneal` searches unless --controls says otherwise: velocity tables whose rows sum to zero, so that
every set point returns each period (docs/results.md compares them with the paper's raw tables and with postures)."""


CAPABILITIES = Capabilities(
    noun="rigid spider", settings=RigidConfig, simulators=BACKENDS, differentiable=False, start_poses=START_POSES,
    posture=True,
    missing={"gradients": "MuJoCo C has none, and MJX's constraint solver blocks reverse mode (a while_loop; with "
                          "one iteration its line search returns NaN gradients)"})
"""Experiment II: MJX, MuJoCo C or MuJoCo Warp; any start pose; no gradients through its contacts."""


class RigidSpider:
    """The Experiment II model; see the module docstring."""

    name = "rigid"
    presets = PRESETS
    default_preset = DEFAULT_PRESET
    default_controls = DEFAULT_CONTROLS
    capabilities = CAPABILITIES

    def __init__(self, config: RigidConfig):
        backend = default_backend() if config.backend == "auto" else config.backend
        self.config = dataclasses.replace(config, backend=backend)
        self.backend = backend
        self.mj_model = load_mj_model(self.config)
        self.layout = Layout(self.mj_model, self.config)
        self.dt = float(self.mj_model.opt.timestep)
        self.substeps = int(round(config.tick_s / self.dt))
        self.control_shape = (len(MOTOR_NAMES), int(config.posture) + config.values_per_cycle)
        self.posture_limit_rad = JOINT_LIMIT_RAD if config.posture else None
        """The largest posture angle of a control table's first column (None: the tables have no posture)."""
        self.period_ticks = config.period_ticks
        # Gaits found in MJX or MuJoCo Warp are checked against MuJoCo C.
        self.reference_simulator = {"backend": "mujoco"} if backend != "mujoco" else {}
        # Every motor shares one symmetric range in the MJCF: the annealer's scalar bounds.
        self.control_low = float(self.layout.ctrl_low.min())
        self.control_high = float(self.layout.ctrl_high.max())
        if not (np.all(self.layout.ctrl_low == self.control_low) and np.all(self.layout.ctrl_high == self.control_high)):
            raise ValueError("every motor of the MJCF must share one control range.")
        hips = self.mj_model.jnt_range[self.mj_model.actuator_trnid[:, 0]]
        if not np.allclose(hips, (-JOINT_LIMIT_RAD, JOINT_LIMIT_RAD)):
            raise ValueError("every motor's joint in the MJCF must have the range +-30 degrees (JOINT_LIMIT_RAD).")
        sphere = self.mj_model.geom(ROOT_BODY).size[0]
        self.body_length_m = float(2 * sphere)
        self.total_mass_kg = float(self.mj_model.body_subtreemass[self.mj_model.body(ROOT_BODY).id])
        self.leg_names = LEG_NAMES
        self.term_scales = {
            "energy": config.reference_power_w * config.duration_s,
            "forward_velocity": self.body_length_m,
            "smoothness": float(self.control_shape[0] * self.control_high),
            "lateral_drift": self.body_length_m,
            "heading_change": 1.0,
            "steadiness": self.body_length_m,
            "righting_time": config.duration_s,
        }
        self.drawing = _drawing(self.mj_model, self.config)
        self._mjx = _mjx_functions(_without_start(self.config)) if backend == "mjx" else None
        self._start = _start_of(self.layout, self.config)
        self._warp = None  # the warp backend's WarpRollout, made at its first use (it allocates on the device)
        self._pool = None
        # XLA may run independent host callbacks at once; the thread pool and its MjData are shared.
        self._pool_lock = threading.Lock()

    # -- MuJoCo C ---------------------------------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        """The start (``start_qpos``) as a MuJoCo FULLPHYSICS state vector (what every rollout starts from)."""
        d = mujoco.MjData(self.mj_model)
        mujoco.mj_resetDataKeyframe(self.mj_model, d, self.mj_model.key("home").id)
        d.qpos[:] = self.layout.start
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        state = np.empty(mujoco.mj_stateSize(self.mj_model, spec))
        mujoco.mj_getState(self.mj_model, d, state, spec)
        return state

    def actuator_controls(self, tables: np.ndarray) -> np.ndarray:
        """(B, 16, 4) tables -> (B, steps, nu) float64 commands per physics step, in actuator order."""
        return _control_steps(np.asarray(tables, np.float64), self.layout, self.config, self.substeps,
                              self.config.phase_ticks, np)

    def _rollout_c(self, tables: np.ndarray):
        """Physics-step states and sensor data of a batch through mujoco.rollout (float64)."""
        ctrl = self.actuator_controls(tables)
        with self._pool_lock:
            if self._pool is None:
                threads = self.config.threads or os.cpu_count() or 1
                self._pool = mj_rollout.Rollout(nthread=threads)
                self._datas = [mujoco.MjData(self.mj_model) for _ in range(threads)]
                self._state0 = self.initial_state()
                atexit.register(self._pool.close)
            return self._pool.rollout(self.mj_model, self._datas, np.tile(self._state0, (ctrl.shape[0], 1)), ctrl)

    def warp_rollout(self):
        """The warp backend's ``warp_rollout.WarpRollout`` of this spider (made once, at the first call)."""
        with self._pool_lock:
            if self._warp is None:
                # Its kernels need NVIDIA Warp when it is imported: the one module imported where it is first used.
                from spider_mjx.models import warp_rollout

                scoring = warp_rollout.Scoring(**warp_scoring(self.mj_model, self.layout, self.config))
                self._warp = warp_rollout.WarpRollout(self.mj_model, scoring, *warp_capacity(self.mj_model))
            return self._warp

    def physics_steps(self, tables) -> tuple[np.ndarray, np.ndarray]:
        """qpos (B, steps, nq) and every sensor (B, steps, nsensor) at every physics step of a batch of tables."""
        tables = check_controls(self, tables, unit=" rad/s")
        if self.backend == "mjx":
            steps = self._mjx["batch_physics_steps"](jnp.asarray(tables), self._start)
            return tuple(np.asarray(a) for a in jax.device_get(steps))
        if self.backend == "warp":
            return self.warp_rollout().physics_steps(tables)
        states, sensors = self._rollout_c(tables)
        return states[:, :, 1 : 1 + self.mj_model.nq], sensors  # FULLPHYSICS state: time, qpos, qvel, ...

    def _terms_c(self, tables: np.ndarray) -> dict:
        tables = np.asarray(tables, np.float32)
        states, sensors = self._rollout_c(tables)
        records = tick_records(sensors, self.substeps, self.layout, self.dt, np)
        terms = terms_from_records(records, tables, self.layout, self.config, np)
        # MuJoCo C resets a diverging simulation (time jumps back to 0) instead of returning NaN:
        # such candidates, and any with non-finite readings, are reported as NaN.
        expected = (np.arange(states.shape[1]) + 1) * self.dt
        reset = ~np.all(np.abs(states[:, :, 0] - expected) < 0.5 * self.dt, axis=1)
        bad = reset | ~np.all(np.isfinite(sensors), axis=(1, 2))
        return {k: np.where(bad, np.nan, v).astype(np.float32) for k, v in terms.items()}

    # -- the shared contract ----------------------------------------------------------------------
    def terms(self, controls_batch):
        """Pure, jittable: (B, 16, 4) commands -> dict of (B,) terms."""
        if self.backend == "mjx":
            return self._mjx["terms"](controls_batch, self._start)
        batch = controls_batch.shape[0]
        shapes = {k: jax.ShapeDtypeStruct((batch,), jnp.float32) for k in TERM_NAMES}
        return jax.pure_callback(self._host_terms, shapes, controls_batch, vmap_method="sequential")

    def _host_terms(self, tables) -> dict:
        """Terms of the backends outside JAX: MuJoCo Warp's kernels or MuJoCo C."""
        if self.backend == "warp":
            return self.warp_rollout().terms(np.asarray(tables, np.float32))
        return self._terms_c(tables)

    def evaluate(self, controls_batch, validate: bool = True) -> dict:
        """The terms of a batch (MJX's jit, MuJoCo Warp or MuJoCo C); ``validate`` checks shape and bounds first."""
        tables = check_controls(self, controls_batch, unit=" rad/s") if validate else controls_batch
        if self.backend == "mjx":
            return self._mjx["jit_terms"](jnp.asarray(tables), self._start)
        return self._host_terms(np.asarray(tables))

    def batch_input(self, controls_batch):
        """A batch as its simulator reads it: a device array for MJX, host arrays for MuJoCo C and Warp."""
        return jnp.asarray(controls_batch) if self.backend == "mjx" else np.asarray(controls_batch)

    def on_ground(self, feet_m) -> np.ndarray:
        """(..., 8) bool from (..., 8, 3) foot tips: within 2 mm of touching the ground under them, and not amputated."""
        clearance = feet_m[..., 2] - self.layout.ground.height(feet_m[..., 0], feet_m[..., 1])
        return _feet_down(clearance, self.layout, np)

    def trajectory(self, table, seconds: float | None = None) -> Trajectory:
        """Replay one (16, 4) table; ``seconds`` replaces the scored duration (the settle phase is kept before it).

        ``points_m`` are the cephalothorax's centre, then the hips, knees, ankles and foot tips of
        L1..L4, R1..R4 (the ends of each leg's capsules); ``extra`` holds ``qpos`` (T, nq).
        """
        table = check_controls(self, table, batched=False, unit=" rad/s")
        if seconds is not None and seconds != self.config.duration_s:
            return RigidSpider(dataclasses.replace(self.config, duration_s=seconds)).trajectory(table)
        if self.backend == "mjx":
            qpos, sensors = jax.device_get(self._mjx["physics_steps"](jnp.asarray(table), self._start))
        else:
            qpos, sensors = (a[0] for a in self.physics_steps(table[None]))
        qpos = np.asarray(qpos)[self.substeps - 1 :: self.substeps]
        records = tick_records(np.asarray(sensors), self.substeps, self.layout, self.dt, np)
        points = leg_points(self.mj_model, qpos)
        return Trajectory(
            time_s=self.config.tick_end_s,
            body_position_m=np.asarray(records["body"], np.float64),
            body_quaternion=np.asarray(records["quat"], np.float64), feet_m=points[:, -len(LEG_NAMES):],
            foot_contact=self.on_ground(points[:, -len(LEG_NAMES):]),
            points_m=points, extra={"qpos": qpos})


def _capsule_ends(m: mujoco.MjModel, d: mujoco.MjData, geom: int) -> tuple[np.ndarray, np.ndarray]:
    """The two ends of a capsule's axis in world coordinates (after ``mj_kinematics``), as its MJCF fromto runs
    (MuJoCo points a fromto capsule's z axis from its second point to its first)."""
    axis = d.geom_xmat[geom].reshape(3, 3)[:, 2] * m.geom_size[geom, 1]
    return d.geom_xpos[geom] + axis, d.geom_xpos[geom] - axis


def leg_points(m: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    """(T, 33, 3) positions from (T, nq) qpos: the cephalothorax's centre, then the hips, knees, ankles and foot
    tips of every leg (each group in leg order), found from the capsules' ends by name."""
    d = mujoco.MjData(m)
    body = m.body(ROOT_BODY).id
    geoms = [[m.geom(f"{leg}_{segment}").id for leg in LEG_NAMES] for segment in LEG_SEGMENTS]
    points = np.empty((len(qpos), 1 + len(LEG_NAMES) * (len(LEG_SEGMENTS) + 1), 3))
    for t, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        points[t, 0] = d.xpos[body]
        for leg in range(len(LEG_NAMES)):
            hip, _ = _capsule_ends(m, d, geoms[0][leg])
            points[t, 1 + leg] = hip
            for j, segment in enumerate(geoms):
                points[t, 1 + len(LEG_NAMES) * (j + 1) + leg] = _capsule_ends(m, d, segment[leg])[1]
    return points


def _drawing(m: mujoco.MjModel, conditions: Conditions) -> Drawing:
    """The MJCF's own shapes and colours: the cephalothorax sphere and every leg capsule between its ends (amputated
    legs left out, limp ones grey)."""
    legs = len(LEG_NAMES)
    radii = np.zeros(1 + legs * (len(LEG_SEGMENTS) + 1), np.float32)
    rgba = np.zeros((len(radii), 4), np.float32)
    body = m.geom(ROOT_BODY)
    radii[0], rgba[0] = body.size[0], body.rgba
    segments, segment_radii, segment_rgba = [], [], []
    for j, segment in enumerate(LEG_SEGMENTS):
        for leg, name in enumerate(LEG_NAMES):
            geom = m.geom(f"{name}_{segment}")
            start = 1 + leg if j == 0 else 1 + legs * j + leg
            segments.append((start, 1 + legs * (j + 1) + leg))
            segment_radii.append(geom.size[0])
            segment_rgba.append(geom.rgba)
    feet = 1 + legs * len(LEG_SEGMENTS) + np.arange(legs)
    radii[feet] = m.geom(f"{LEG_NAMES[0]}_{LEG_SEGMENTS[-1]}").size[0]
    rgba[feet] = m.geom(f"{LEG_NAMES[0]}_{LEG_SEGMENTS[-1]}").rgba
    drawing = Drawing(point_radii_m=radii, point_rgba=rgba, segments=np.asarray(segments),
                      segment_radii_m=np.asarray(segment_radii, np.float32),
                      segment_rgba=np.asarray(segment_rgba, np.float32), foot_points=feet)
    leg_of_point = np.r_[-1, np.tile(np.arange(legs), len(LEG_SEGMENTS) + 1)]
    return disabled_look(drawing, conditions, leg_of_point, np.tile(np.arange(legs), len(LEG_SEGMENTS)))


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


def terms_from_records(records, tables, layout: Layout, cfg: RigidConfig, xp):
    """Terms from the per-tick records (..., ticks, ...) of a settled, warmed-up, then scored run."""
    return _terms_from_records(records, tables, layout.start, cfg.heading_cos_sin, layout, cfg, xp)


def _terms_from_records(records, tables, start, heading_cos_sin, layout: Layout, cfg: RigidConfig, xp):
    """``terms_from_records`` of a run from start qpos ``start`` with the start heading's ``heading_cos_sin``."""
    lead = cfg.lead_ticks
    if lead > 0:
        start_body, start_quat = records["body"][..., lead - 1, :], records["quat"][..., lead - 1, :]
    else:
        start_body = xp.broadcast_to(xp.asarray(start[:3]), records["body"].shape[:-2] + (3,))
        start_quat = xp.broadcast_to(xp.asarray(start[3:7]), records["quat"].shape[:-2] + (4,))
    scored = {k: v[..., lead:, :] for k, v in records.items() if k != "work"}
    scored["work"] = records["work"][..., lead:]
    return _terms(scored, tables, start_body, start_quat, heading_cos_sin, layout, cfg, xp)


def _mjx():
    """MuJoCo MJX, imported when an MJX model is first built rather than with this module: it takes seconds, which
    the command line's help, its errors and every MuJoCo C run would otherwise wait for. Importing it prints a line
    to stdout when the optional NVIDIA Warp is not installed (the CPU install has none)."""
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx
    return mjx


def _warp_model(mj_model: mujoco.MjModel):
    """MJX's model on MuJoCo Warp, without its per-step warning that the solver used all its iterations (true at
    the MJCF's 4 for MuJoCo C and MJX alike: the iteration cap is a setting here, not an overflow)."""
    import warp

    from mujoco.mjx.third_party.mujoco_warp import OverflowType

    warp.config.log_level = warp.LOG_WARNING  # no banner and no line per compiled kernel module
    model = _mjx().put_model(mj_model, impl="warp")
    quiet = model.opt._impl.replace(warn_overflow=int(OverflowType.ALL & ~OverflowType.ITERATIONS))
    return model.replace(opt=model.opt.replace(_impl=quiet))


def warp_scoring(mj_model: mujoco.MjModel, layout: Layout, cfg: RigidConfig) -> dict:
    """The fields of ``warp_rollout.Scoring``: what its kernels score a candidate with (sensor addresses, sizes, the
    window)."""
    address = np.arange(mj_model.nsensordata)
    dt = float(mj_model.opt.timestep)
    return dict(
        substeps=int(round(cfg.tick_s / dt)), dt_s=dt, window=cfg,
        ticks_per_value=cfg.ticks_per_value, values_per_cycle=cfg.values_per_cycle, period_ticks=cfg.period_ticks,
        posture=cfg.posture,
        body_pos=layout.body_pos.start, body_quat=layout.body_quat.start,
        foot_z=tuple(int(a) for a in address[layout.foot_z]), present=tuple(bool(p) for p in layout.present),
        torque=tuple(int(a) for a in address[layout.torque]),
        rate=tuple(int(a) for a in address[layout.rate]), motor_of_actuator=tuple(int(i) for i in layout.motor_of_actuator),
        foot_down_m=layout.foot_radius + CONTACT_TOLERANCE_M, body_down_m=layout.body_radius + CONTACT_TOLERANCE_M,
        upright_min=float(UPRIGHT_MIN), start_qpos=tuple(float(q) for q in layout.start))


def warp_capacity(mj_model: mujoco.MjModel) -> tuple[int, int]:
    """(contacts, constraint rows) one candidate can need: MuJoCo Warp allocates them up front."""
    floor = mj_model.geom("floor")
    touching = [g for g in range(mj_model.ngeom) if g != floor.id
                and (mj_model.geom_contype[g] & floor.conaffinity[0] or floor.contype[0] & mj_model.geom_conaffinity[g])]
    kinds = {int(mj_model.geom_type[g]) for g in touching} - set(_FLOOR_CONTACTS)
    if kinds:
        raise ValueError(f"mjx_impl='warp' sizes contacts for spheres and capsules on the floor only, not geom types {kinds}.")
    contacts = sum(_FLOOR_CONTACTS[int(mj_model.geom_type[g])] for g in touching)
    condim = int(mj_model.geom_condim[touching].max())
    rows_per_contact = condim if mj_model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC else 2 * (condim - 1)
    return contacts, contacts * rows_per_contact + int(np.sum(mj_model.jnt_limited))


class _Start(NamedTuple):
    """A config's start (its qpos, the heading's cosine and sine, the phase in ticks) passed to the compiled MJX
    evaluation and replays rather than folded into them, so that every start of one spider (another pose, or the
    validation's turned, raised and phase-shifted ones) shares one compiled program."""

    qpos: jax.Array  # (nq,) float32: ``start_qpos``
    cos_heading: jax.Array
    sin_heading: jax.Array
    phase_ticks: jax.Array  # int32


def _start_of(layout: Layout, cfg: RigidConfig) -> _Start:
    cos, sin = cfg.heading_cos_sin
    return _Start(np.asarray(layout.start, np.float32), np.float32(cos), np.float32(sin), np.int32(cfg.phase_ticks))


def _without_start(cfg: RigidConfig) -> RigidConfig:
    """The config every start of ``cfg`` (its pose, heading, raise and phase) shares its compiled MJX functions
    with."""
    return dataclasses.replace(cfg, start_pose="upright", start_pose_seed=0, start_heading_rad=0.0, start_raise_m=0.0,
                               phase_offset_s=0.0)


@functools.lru_cache(maxsize=None)
def _mjx_functions(config: RigidConfig) -> dict:
    """The MJX evaluation and replays of ``config``'s spider, each taking the ``_Start`` after the tables; the
    config's own start fields are not read (``_without_start``)."""
    mj_model = load_mj_model(config)
    layout = Layout(mj_model, config)
    dt = float(mj_model.opt.timestep)
    substeps = int(round(config.tick_s / dt))
    mjx = _mjx()
    if config.mjx_impl == "warp":
        model = _warp_model(mj_model)
        contacts, rows = warp_capacity(mj_model)

        def initial_data(batch, start):
            """MuJoCo Warp's contact buffer is shared by the whole batch: room for every candidate's most contacts."""
            data = mjx.make_data(mj_model, impl="warp", naconmax=batch * contacts, njmax=rows)
            return data.replace(qpos=start.qpos)
    else:
        model = mjx.put_model(mj_model)
        data_jax = mjx.make_data(model)

        def initial_data(batch, start):
            return data_jax.replace(qpos=start.qpos)

    def physics_step(d, u):
        return mjx.step(model, d.replace(ctrl=u))

    def control_steps(table, start):
        return _control_steps(table, layout, config, substeps, start.phase_ticks, jnp)

    def simulate(table, start):
        """qpos and every sensor at every physics step of one candidate (replays)."""

        def record(d, u):
            d = physics_step(d, u)
            return d, (d.qpos, d.sensordata)

        return jax.lax.scan(record, initial_data(1, start), control_steps(table, start))[1]

    def tick_records(table, data0, start):
        """The per-tick records of one candidate from only what the terms read at each physics step (15 readings
        and the motors' work), not every sensor: a candidate's memory does not grow with what is not scored."""

        def read(d, u):
            d = physics_step(d, u)
            return d, {**_readings(d.sensordata, layout), "work": _motor_work(d.sensordata, layout, dt, jnp)}

        steps = jax.lax.scan(read, data0, control_steps(table, start), unroll=config.scan_unroll)[1]
        work = steps.pop("work")
        return _per_tick(steps, work, substeps)

    def terms(tables, start):
        data0 = initial_data(tables.shape[0], start)
        heading = (start.cos_heading, start.sin_heading)
        return jax.vmap(lambda table: _terms_from_records(tick_records(table, data0, start), table, start.qpos, heading,
                                                          layout, config, jnp))(tables)

    return {"terms": terms, "jit_terms": jax.jit(terms), "physics_steps": jax.jit(simulate),
            "batch_physics_steps": jax.jit(jax.vmap(simulate, in_axes=(0, None)))}


def load(**overrides) -> RigidSpider:
    """The rigid spider with any RigidConfig field overridden (``backend='mjx'|'mujoco'|'auto'``)."""
    unknown = set(overrides) - {f.name for f in dataclasses.fields(RigidConfig)}
    if unknown:
        raise ValueError(f"unknown rigid-spider setting(s): {', '.join(sorted(unknown))}.")
    return RigidSpider(RigidConfig(**settings_from_json(overrides)))
