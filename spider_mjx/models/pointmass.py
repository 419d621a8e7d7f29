"""Experiment I: the naive-physics point-mass spider (paper section 3), batched and jitted.

What is simulated
    Generalised coordinates, not free particles: the cephalothorax's position (x, y, z), its
    heading (yaw about the vertical) and 32 joint angles, four per leg (vertical hip, horizontal
    hip, knee, ankle). Forward kinematics places 33 point masses from them: the cephalothorax C
    and, per leg, the hip H, knee K, ankle A and foot F. The 8 hips sit on a ring of radius
    ``hip_radius_m`` just below C, at azimuths +-20, +-60, +-100, +-140 degrees from the forward
    axis +x (40 degree spacing, the layout of the paper's Experiment II), turning with the yaw.
    The segments H-K, K-A, A-F have fixed lengths (they are rigid by construction, not springs).
    The vertical hip angle raises or lowers the femur, the horizontal hip angle swings the leg
    about the vertical (positive swings towards the front on both sides, so mirror legs share
    commands for mirror motion), and knee and ankle bend the leg within its vertical plane. Angles
    are measured from the rest pose; a stiff one-sided spring stops each joint beyond its limit.

What it leaves out, and why
    * The body cannot pitch or roll: its orientation is its heading alone, as in the paper's
      naive physics, where the cephalothorax is one point carried by the legs. A spider that would
      tip over in the rigid model here keeps its body level and lets its legs take the load.
    * The inertia is a constant diagonal: each coordinate's mass or moment of inertia is taken
      from the rest pose (the whole mass for the body's translation, the masses distal to a joint
      about that joint), and the coupling terms of a full mass matrix (Coriolis, centrifugal,
      reaction between coordinates) are dropped. So a leg swung in the air does not shove the
      body back: only external forces (gravity and the ground, mapped onto every coordinate
      through the kinematics) move the cephalothorax, which moves as the whole spider's centre
      of mass would under them, while the legs' momentum relative to it is not carried over. This keeps each
      sub-step a handful of element-wise operations per coordinate (the batch runs as the last
      axis of every array), which is what makes large populations cheap on a GPU.

Muscles (4 per leg, 32): the paper's eq. (2) relates a muscle's length to its joint's angle,
    L(theta) = sqrt((a + r (1 - sin theta))^2 + (r cos theta)^2),
    with joint radius r and anchor gap a. Its shortest and longest lengths are L at the joint's
    limits +-theta_max (hip: the paper's 60 degree arc, +-30 degrees), and a command p in [0, 1]
    sets the target length by eq. (1) as intended, L* = Lmin + p (Lmax - Lmin). The muscle is a
    spring-damper on its own length, U = 1/2 k (L(theta) - L*)^2 with damping c dL/dt, which acts
    on its joint's angle as the generalised force -dU/dtheta (eq. (3) applied to the muscle
    length) minus the damping.

Forces: gravity 9.8 m/s^2 on every point mass; the ground (z = 0, or the terrain's height) under every point: a one-sided
    normal spring-damper (penetration about 1 mm under the body's weight) and Coulomb friction by
    stick-slip anchors: a point touching down is tied to its touchdown point by a tangential
    spring-damper, and slides (its anchor dragged along) when that force would exceed mu * F_n.
    So a stance foot swept backwards pushes the body forward, a foot at rest does not creep, and
    the weight is carried by whatever touches the ground. Each point's force reaches the
    coordinates through the transpose of the kinematics' Jacobian.

Integration: semi-implicit Euler on the coordinates, ``substeps`` per 10 ms control tick (default
5, dt = 2 ms).

Control: (32, 100) table of commands in [0, 1], muscle order per leg (vertical hip, horizontal
hip, upper leg, lower leg), legs L1..L4 then R1..R4 front to back; column j is applied during
tick j mod 100 of the table's run, so the table repeats every second (one control period). A
candidate is dropped 1 mm above the ground in its rest pose (heading ``start_heading_rad``),
settles for ``settle_s`` holding the table's first column, runs the table unscored for
``warmup_s``, and is then scored over ``duration_s`` (``ScoredWindow``).

Terms returned by ``evaluate`` (one (B,) array each; scored window only). "Forward" is the start
heading (+x unless ``start_heading_rad`` turns it), "lateral" 90 degrees to its left.
    forward_velocity (m/s, forward displacement of C over the window / duration), lateral_drift (m,
    signed lateral displacement of C), heading_change (rad), energy (J, the paper's sum over muscles
    and ticks of 1/2 k x^2 with x the muscle's displacement from its rest length L(0)), smoothness
    (Eu of the table), height_mean (m, C above the ground under it), airborne_fraction (ticks with
    no foot on the ground), duty_factor (mean fraction of ticks each present foot is on the
    ground), lowest_up, highest_up, fallen, righting_time and upright_after (the body's up axis:
    always 1, 1, 0, 0 and 1 here, since the body cannot pitch or roll), and steadiness (m, the spread of the
    forward displacement per control period).

Lost legs and terrain (``Conditions``): an amputated leg's four points have no mass (no weight, and
the body's inertia is the rest's), touch nothing and are not drawn, and its muscles give no force
(its control rows do nothing); a limp leg keeps its mass and contacts but its muscles give no
force or energy (its joint stops still hold). On terrain other than flat the ground's spring
pushes along the height function's normal (``_ground``), and the start is raised until every
point clears the ground under it.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx import batching, controls, sharding
from spider_mjx.models.contract import (Capabilities, Conditions, Drawing, ScoredWindow, Trajectory, check_controls, disabled_look,
                                        in_heading_frame, settings_from_json, yaw_quaternion)
from spider_mjx.legs import LEG_NAMES, N_LEGS
from spider_mjx.objective import Weights
from spider_mjx.terrain import Terrain

LEG_AZIMUTH_DEG = (20.0, 60.0, 100.0, 140.0, -20.0, -60.0, -100.0, -140.0)
MUSCLE_NAMES = ("vertical_hip", "horizontal_hip", "upper_leg", "lower_leg")
N_MUSCLES_PER_LEG, N_POINTS = 4, 33
CONDITION_FIELDS = {f.name for f in dataclasses.fields(Conditions)}
# Per leg, the points from the cephalothorax to the foot (indices into the (33, 3) positions of ``_positions``).
LEG_POINT_CHAINS = np.stack([np.zeros(N_LEGS, int)] + [1 + N_LEGS * j + np.arange(N_LEGS) for j in range(4)], axis=1)


@dataclasses.dataclass(frozen=True)
class PointMassConfig(ScoredWindow, Conditions):
    """Every physical constant of the point-mass spider, in SI units, in one place (and the shared ``Conditions``:
    lost legs, terrain; its body cannot pitch or roll, so it only starts upright)."""

    # Geometry (m) and rest pose (deg, elevation of each segment in the leg plane).
    hip_radius_m: float = 0.05
    body_above_hips_m: float = 0.01
    femur_m: float = 0.08
    tibia_m: float = 0.10
    tarsus_m: float = 0.05
    femur_elevation_deg: float = 35.0
    tibia_elevation_deg: float = -60.0
    tarsus_elevation_deg: float = -80.0
    # Masses (kg).
    body_mass_kg: float = 0.3
    joint_mass_kg: float = 0.02
    # Joint limits (deg, symmetric about rest): the paper's 60 degree hip arc is +-30.
    hip_limit_deg: float = 30.0
    knee_limit_deg: float = 45.0
    ankle_limit_deg: float = 45.0
    # Muscle geometry of eq. (2) per muscle type (vertical hip, horizontal hip, upper, lower), m.
    joint_radius_m: tuple[float, float, float, float] = (0.010, 0.010, 0.008, 0.006)
    anchor_gap_m: tuple[float, float, float, float] = (0.020, 0.020, 0.020, 0.015)
    muscle_stiffness_n_per_m: tuple[float, float, float, float] = (2.0e4, 2.0e4, 2.0e4, 2.0e4)
    muscle_damping_ns_per_m: tuple[float, float, float, float] = (400.0, 400.0, 400.0, 400.0)
    # Joint stops beyond the limits (N m / rad).
    limit_stiffness_nm_per_rad: float = 20.0
    # Ground.
    gravity_m_per_s2: float = 9.8
    ground_stiffness_n_per_m: float = 1500.0
    ground_damping_ns_per_m: float = 3.0
    friction_coefficient: float = 0.8
    # Objective reference: muscle energy of about a random control table, per scored second (J/s).
    reference_power_w: float = 50.0
    # Time (the scored window and the start: ScoredWindow).
    substeps: int = 5
    values_per_cycle: int = 100
    drop_height_m: float = 0.001
    """Height of the lowest point above the ground at the start."""
    # Computation.
    slice_candidates: int = 32768
    """Most candidates one evaluation simulates at once (on several devices the driver gives each its own
    chains to evaluate): larger batches run in slices of at most this many, one slice after another, which
    keeps a GPU's working set small enough to run faster than all at once (docs/performance.md)."""

    def __post_init__(self):
        self.check_conditions()
        if self.start_pose != "upright":
            raise ValueError(f"start_pose {self.start_pose}: the point-mass spider's body cannot pitch or roll (its "
                             "orientation is its heading alone), so it only starts upright; righting is a study of "
                             "the rigid spider.")
        for f in dataclasses.fields(self):
            if f.name in CONDITION_FIELDS:
                continue
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            for v in values:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ValueError(f"{f.name} must be a finite number, got {value!r}.")
            if isinstance(value, tuple) and len(value) != N_MUSCLES_PER_LEG:
                raise ValueError(f"{f.name} needs one value per muscle type ({N_MUSCLES_PER_LEG}), got {len(value)}.")
        if self.substeps < 1 or self.values_per_cycle < 1 or int(self.substeps) != self.substeps:
            raise ValueError("substeps and values_per_cycle must be positive integers.")
        if self.slice_candidates < 1 or int(self.slice_candidates) != self.slice_candidates:
            raise ValueError(f"slice_candidates must be a positive integer, got {self.slice_candidates!r}.")
        self.check_window()
        positive = ("hip_radius_m", "femur_m", "tibia_m", "tarsus_m", "body_mass_kg", "joint_mass_kg",
                    "ground_stiffness_n_per_m", "gravity_m_per_s2")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}.")
        if not 0 <= self.friction_coefficient:
            raise ValueError("friction_coefficient must be >= 0.")
        for name in ("hip_limit_deg", "knee_limit_deg", "ankle_limit_deg"):
            if not 0 < getattr(self, name) < 90:
                raise ValueError(f"{name} must lie in (0, 90) degrees (eq. 2 is monotonic there).")

    @property
    def body_length_m(self) -> float:
        """Carapace diameter (the hip ring), the unit of 'body lengths per second'."""
        return 2.0 * self.hip_radius_m


def muscle_length(theta, radius, gap):
    """The paper's eq. (2): muscle length (m) at joint angle theta (rad)."""
    return jnp.sqrt((gap + radius * (1.0 - jnp.sin(theta))) ** 2 + (radius * jnp.cos(theta)) ** 2)


def muscle_angle(length, radius, gap):
    """Inverse of eq. (2) on theta in [-pi/2, pi/2]: joint angle (rad) at a muscle length (m).

    Expanding eq. (2): L^2 = (a + r)^2 + r^2 - 2 r (a + r) sin(theta).
    """
    s = ((gap + radius) ** 2 + radius**2 - length**2) / (2.0 * radius * (gap + radius))
    return jnp.arcsin(jnp.clip(s, -1.0, 1.0))


class Vec3(NamedTuple):
    """Three components of points or forces, each an array of the same shape."""

    x: jax.Array
    y: jax.Array
    z: jax.Array


class Coordinates(NamedTuple):
    """Generalised coordinates, or their rates, forces or inertias, batch axis last.

    Per-candidate quantities are (1, B) arrays and per-leg ones (8, B): every array of the physics
    has the batch as its contiguous axis, the layout XLA's GPU kernels run fastest (one candidate's
    physics under ``jax.vmap`` puts the batch first; docs/performance.md).
    """

    body: Vec3
    """(1, B) each: position of the cephalothorax (m)."""
    yaw: jax.Array
    """(1, B) heading about the vertical (rad)."""
    theta: tuple
    """Four (8, B) arrays, one per muscle type: joint angles relative to the rest pose (rad)."""


class Points(NamedTuple):
    """The 33 point masses: the cephalothorax ((1, B) leaves) and four (8, B) groups, one leg each."""

    body: Vec3
    hips: Vec3
    knees: Vec3
    ankles: Vec3
    feet: Vec3


class LegConstants(NamedTuple):
    """Per-leg constants of the kinematics, (8, 1) float32 each."""

    azimuth: np.ndarray
    side: np.ndarray
    hip_x: np.ndarray
    hip_y: np.ndarray
    hip_z: np.ndarray


class MuscleType(NamedTuple):
    """Eq. (2) and spring constants of one muscle type (float32 scalars, SI units)."""

    radius: np.float32
    gap: np.float32
    stiffness: np.float32
    damping: np.float32
    limit: np.float32
    length_min: np.float32
    length_max: np.float32
    length_rest: np.float32


class Geometry:
    """Constants derived from a config: rest pose, masses, inertias, muscle tables (numpy float32)."""

    def __init__(self, cfg: PointMassConfig):
        az = np.deg2rad(np.asarray(LEG_AZIMUTH_DEG))
        self.azimuth = az.astype(np.float32)
        self.side = np.where(az > 0, -1.0, 1.0).astype(np.float32)  # positive = swing to the front
        self.hip_offset = np.stack([cfg.hip_radius_m * np.cos(az), cfg.hip_radius_m * np.sin(az),
                                    np.full(8, -cfg.body_above_hips_m)], axis=1).astype(np.float32)
        self.segment = np.array([cfg.femur_m, cfg.tibia_m, cfg.tarsus_m], np.float32)
        self.elevation_rest = np.float32(np.deg2rad(cfg.femur_elevation_deg))
        self.rest_bend = np.deg2rad([cfg.femur_elevation_deg - cfg.tibia_elevation_deg,
                                     cfg.tibia_elevation_deg - cfg.tarsus_elevation_deg]).astype(np.float32)
        present, driven = cfg.leg_present.astype(np.float32), cfg.leg_driven.astype(np.float32)
        self.present = present.reshape(N_LEGS, 1)
        """(8, 1) 1 for a leg with mass and contacts (not amputated), 0 for an amputated one."""
        self.driven = None if driven.all() else driven.reshape(N_LEGS, 1)
        """(8, 1) 1 for a leg whose muscles pull, 0 for a disabled one; None when every leg's do (the intact
        spider's arithmetic stays as it is without the mask)."""
        self.ground = cfg.ground
        self.mass = np.concatenate([[cfg.body_mass_kg], np.tile(cfg.joint_mass_kg * present, 4)]).astype(np.float32)
        limits = np.deg2rad([cfg.hip_limit_deg, cfg.hip_limit_deg, cfg.knee_limit_deg, cfg.ankle_limit_deg])
        per_muscle = lambda v: np.broadcast_to(np.asarray(v, np.float32), (8, 4)).astype(np.float32)
        self.limit = per_muscle(limits)
        self.radius, self.gap = per_muscle(cfg.joint_radius_m), per_muscle(cfg.anchor_gap_m)
        self.k, self.c = per_muscle(cfg.muscle_stiffness_n_per_m), per_muscle(cfg.muscle_damping_ns_per_m)
        self.length_min = np.asarray(muscle_length(self.limit, self.radius, self.gap), np.float32)
        self.length_max = np.asarray(muscle_length(-self.limit, self.radius, self.gap), np.float32)
        self.length_rest = np.asarray(muscle_length(0.0 * self.limit, self.radius, self.gap), np.float32)
        self.muscles = tuple(MuscleType(*(np.float32(a[0, j]) for a in (
            self.radius, self.gap, self.k, self.c, self.limit, self.length_min, self.length_max, self.length_rest)))
            for j in range(N_MUSCLES_PER_LEG))
        column = lambda v: np.asarray(v, np.float32).reshape(N_LEGS, 1)
        self.legs = LegConstants(column(self.azimuth), column(self.side), *(column(c) for c in self.hip_offset.T))
        # Rest pose, with its lowest point drop_height_m above the ground under it.
        pose = _positions(_points(_zero_coordinates((1,), np), self))
        clearance = pose[:, 2] - self.ground.height(pose[:, 0], pose[:, 1])
        self.start_height = np.float32(cfg.drop_height_m - clearance.min())
        pose[:, 2] += self.start_height
        # Constant diagonal inertia of each generalised coordinate, from the rest pose.
        legs_pose = pose[1:].reshape(4, 8, 3)  # (hip, knee, ankle, foot) x leg
        m = cfg.joint_mass_kg  # an amputated leg's joints keep their inertia: nothing moves them, nothing divides by 0
        distal = lambda j: legs_pose[j + 1:] - legs_pose[j]
        joints = (m * np.sum(distal(0) ** 2, axis=(0, 2)), m * np.sum(distal(0)[..., :2] ** 2, axis=(0, 2)),
                  m * np.sum(distal(1) ** 2, axis=(0, 2)), m * np.sum(distal(2) ** 2, axis=(0, 2)))
        total = np.float32(self.mass.sum())
        yaw = np.float32(np.sum(self.mass * np.sum((pose[:, :2] - pose[0, :2]) ** 2, axis=1)))
        self.inertia = Coordinates(Vec3(total, total, total), yaw, tuple(column(j) for j in joints))
        body_n, joint_n = (np.float32(-cfg.gravity_m_per_s2 * m) for m in (cfg.body_mass_kg, cfg.joint_mass_kg))
        legs_n = joint_n if present.all() else joint_n * self.present
        self.weight_n = Points(body_n, legs_n, legs_n, legs_n, legs_n)
        """Weight of one point of each group (N, negative: downwards; (8, 1) per leg, 0 for an amputated one)."""

    PHYSICS_CONSTANTS = ("legs", "muscles", "inertia", "weight_n", "segment", "elevation_rest", "rest_bend",
                         "start_height", "driven")
    """The constants the physics computes with (``present`` and ``ground`` also decide what is traced)."""

    def at_run_time(self) -> "Geometry":
        """A copy whose physics constants are run-time values inside a jit (``sharding.runtime_values``), so that
        the physics rounds alike on any number of devices."""
        geo = copy.copy(self)
        values = sharding.runtime_values(tuple(getattr(self, name) for name in self.PHYSICS_CONSTANTS))
        for name, value in zip(self.PHYSICS_CONSTANTS, values):
            setattr(geo, name, value)
        return geo


def _zero_coordinates(batch_shape, xp=jnp) -> Coordinates:
    one, leg = xp.zeros((1,) + batch_shape, np.float32), xp.zeros((N_LEGS,) + batch_shape, np.float32)
    return Coordinates(Vec3(one, one, one), one, (leg,) * N_MUSCLES_PER_LEG)


def _along(origin: Vec3, length, elevation, azimuth) -> Vec3:
    horizontal = jnp.cos(elevation)
    return Vec3(origin.x + length * (horizontal * jnp.cos(azimuth)),
                origin.y + length * (horizontal * jnp.sin(azimuth)), origin.z + length * jnp.sin(elevation))


def _points(q: Coordinates, geo: Geometry) -> Points:
    """Forward kinematics: generalised coordinates -> the 33 points."""
    body, yaw, theta = q
    legs = geo.legs
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    hips = Vec3(body.x + (c * legs.hip_x - s * legs.hip_y), body.y + (s * legs.hip_x + c * legs.hip_y),
                body.z + legs.hip_z)
    azimuth = yaw + legs.azimuth + legs.side * theta[1]
    e1 = geo.elevation_rest + theta[0]
    e2 = e1 - (geo.rest_bend[0] + theta[2])
    e3 = e2 - (geo.rest_bend[1] + theta[3])
    knees = _along(hips, geo.segment[0], e1, azimuth)
    ankles = _along(knees, geo.segment[1], e2, azimuth)
    return Points(body, hips, knees, ankles, _along(ankles, geo.segment[2], e3, azimuth))


def _positions(x: Points) -> np.ndarray:
    """(..., 33, 3) positions of ONE candidate (leaves (..., n, 1)): cephalothorax, then hips, knees, ankles and
    feet, each L1..L4, R1..R4."""
    return np.concatenate([np.stack([np.asarray(c)[..., 0] for c in group], axis=-1) for group in x], axis=-2)


def _joint_force(theta, theta_rate, target_length, muscle: MuscleType, driven, cfg: PointMassConfig):
    """Generalised force of one muscle type (eq. 2 spring with damping; ``driven`` (8, 1): 0 where a leg's muscles
    give no force, None where all pull) and its joint stop."""
    length = muscle_length(theta, muscle.radius, muscle.gap)
    # dL/dtheta of eq. (2): from L^2 = (a + r)^2 + r^2 - 2 r (a + r) sin(theta).
    slope = -muscle.radius * (muscle.gap + muscle.radius) * jnp.cos(theta) / length
    excess = theta - jnp.clip(theta, -muscle.limit, muscle.limit)
    pull = muscle.stiffness * (length - target_length) * slope + muscle.damping * slope**2 * theta_rate
    return -((pull if driven is None else driven * pull) + cfg.limit_stiffness_nm_per_rad * excess)


def _ground(x: Vec3, v: Vec3, anchor, ground: Terrain, cfg: PointMassConfig):
    """Ground reaction on a group of points: normal spring-damper and stick-slip Coulomb friction.

    On flat ground the spring pushes up by the depth below z = 0. On other terrain it pushes along
    the surface's normal by the depth along that normal (the vertical depth below the height
    function times the normal's vertical component) and damps the velocity along it; friction acts
    horizontally, as on flat ground, capped by mu times the normal force.
    """
    k, c = cfg.ground_stiffness_n_per_m, cfg.ground_damping_ns_per_m
    if ground.flat:
        touching = x.z < 0
        normal = jnp.where(touching, jnp.maximum(k * -x.z - c * v.z, 0.0), 0.0)
        push = None
    else:
        height, slope_x, slope_y = ground.height_and_slope(x.x, x.y, jnp)
        up = jax.lax.rsqrt(1.0 + slope_x**2 + slope_y**2)
        nx, ny = -slope_x * up, -slope_y * up
        depth = (height - x.z) * up
        touching = depth > 0
        normal = jnp.where(touching, jnp.maximum(k * depth - c * (v.x * nx + v.y * ny + v.z * up), 0.0), 0.0)
        push = Vec3(normal * nx, normal * ny, normal * up)
    anchor = tuple(jnp.where(touching, a, p) for a, p in zip(anchor, (x.x, x.y)))
    tx, ty = (-k * (p - a) - c * rate for p, a, rate in zip((x.x, x.y), anchor, (v.x, v.y)))
    cap = cfg.friction_coefficient * normal
    size = jnp.sqrt(tx**2 + ty**2 + 1e-20)
    slipping = size > cap
    scale = cap / size
    tx, ty = jnp.where(slipping, tx * scale, tx), jnp.where(slipping, ty * scale, ty)
    # A slipping point drags its anchor so that the capped force is what the spring would give.
    anchor = tuple(jnp.where(slipping, p + (t + c * rate) / k, a)
                   for p, t, rate, a in zip((x.x, x.y), (tx, ty), (v.x, v.y), anchor))
    if push is None:
        return Vec3(tx, ty, normal), anchor
    return Vec3(tx + push.x, ty + push.y, push.z), anchor


def _height(body: Vec3, geo: Geometry):
    """(1, B) height of the cephalothorax above the ground under it."""
    return body.z if geo.ground.flat else body.z - geo.ground.height(body.x, body.y, jnp)


def _on_ground(feet: Vec3, geo: Geometry):
    """(8, B) bool: feet of legs that are there, on or below the ground."""
    touching = feet.z <= (0.0 if geo.ground.flat else geo.ground.height(feet.x, feet.y, jnp))
    return touching if np.all(geo.present) else touching & (geo.present > 0)


def _leg_sum(a):
    return jnp.sum(a, axis=0, keepdims=True)


def _muscle_energy(theta, geo: Geometry):
    """The paper's muscle energy of one tick (J), (1, B): 1/2 k x^2 from each muscle's rest length."""
    driven = 1.0 if geo.driven is None else geo.driven
    return sum(_leg_sum(driven * (0.5 * m.stiffness * (muscle_length(t, m.radius, m.gap) - m.length_rest) ** 2))
               for t, m in zip(theta, geo.muscles))


def _mechanical_energy(state, target, geo: Geometry, cfg: PointMassConfig):
    """Kinetic + gravitational + muscle, stop and ground spring energy (J), (1, B), of a state."""
    q, dq, anchor = state
    x = _points(q, geo)
    kinetic = sum(_leg_sum(inertia * rate**2) for inertia, rate in zip(jax.tree.leaves(geo.inertia),
                                                                        jax.tree.leaves(dq)))
    gravity = -sum(_leg_sum(w * p.z) for w, p in zip(geo.weight_n, x))
    spring = sum(_leg_sum(0.5 * m.stiffness * (muscle_length(t, m.radius, m.gap) - goal) ** 2
                          + 0.5 * cfg.limit_stiffness_nm_per_rad * (t - jnp.clip(t, -m.limit, m.limit)) ** 2)
                 for t, goal, m in zip(q.theta, target, geo.muscles))
    ground = 0.0
    for p, (ax, ay) in zip(x, anchor):
        depth = jnp.maximum(geo.ground.height(p.x, p.y, jnp) - p.z, 0.0)
        touching = depth > 0
        ground += _leg_sum(depth**2 + jnp.where(touching, (p.x - ax) ** 2 + (p.y - ay) ** 2, 0.0))
    return 0.5 * kinetic + gravity + spring + 0.5 * cfg.ground_stiffness_n_per_m * ground


def _substep(state, target, geo: Geometry, cfg: PointMassConfig):
    q, dq, anchor = state
    dt = cfg.tick_s / cfg.substeps
    x, linear = jax.linearize(lambda y: _points(y, geo), q)
    v = linear(dq)
    forces, anchor = _ground_on_every_group(x, v, anchor, geo, cfg)
    load = Points(*(f._replace(z=f.z + w) for f, w in zip(forces, geo.weight_n)))
    (generalised,) = jax.linear_transpose(linear, q)(load)
    generalised = generalised._replace(theta=tuple(
        f + _joint_force(t, rate, goal, m, geo.driven, cfg)
        for f, t, rate, goal, m in zip(generalised.theta, q.theta, dq.theta, target, geo.muscles)))
    dq = jax.tree.map(lambda rate, f, inertia: rate + dt * f / inertia, dq, generalised, geo.inertia)
    q = jax.tree.map(lambda coordinate, rate: coordinate + dt * rate, q, dq)
    return q, dq, anchor


def _ground_on_every_group(x: Points, v: Points, anchor: Points, geo: Geometry, cfg: PointMassConfig):
    """``_ground`` on each group of points: per group on a GPU, on all 33 points at once on a CPU.

    The same arithmetic either way. XLA's CPU backend compiles each group's arithmetic into kernels of
    its own, and small batches pay for every kernel; on the GPU the concatenations cost more than they
    save (docs/performance.md).
    """

    def per_group(x, v, anchor):
        forces, anchors = zip(*(_ground(*group, geo.ground, cfg) for group in zip(x, v, anchor)))
        return Points(*forces), Points(*anchors)

    def at_once(x, v, anchor):
        sizes = np.cumsum([len(group[0]) for group in x])[:-1]
        every = lambda groups, parts: tuple(jnp.concatenate([g[i] for g in groups]) for i in range(parts))
        force, anchors = _ground(Vec3(*every(x, 3)), Vec3(*every(v, 3)), every(anchor, 2), geo.ground, cfg)
        split = lambda parts: zip(*(jnp.split(c, sizes) for c in parts))
        return (Points(*(Vec3(*p) for p in split(force))), Points(*split(anchors)))

    forces, anchor = jax.lax.platform_dependent(x, v, anchor, cpu=at_once, default=per_group)
    if np.all(geo.present):
        return forces, anchor
    # An amputated leg's points touch nothing.
    return Points(forces.body, *(Vec3(*(c * geo.present for c in f)) for f in forces[1:])), anchor


class _Start(NamedTuple):
    """A config's start (``ScoredWindow``'s start fields) as float32 scalars passed to the compiled evaluation
    rather than folded into it, so that every start of one spider (the validation's perturbed ones) shares one
    compiled program."""

    cos_heading: jax.Array
    sin_heading: jax.Array
    heading_rad: jax.Array
    raise_m: jax.Array
    phase_ticks: jax.Array  # a whole number, float so that the gradient's pass over the start is all float


def _start_of(cfg: PointMassConfig) -> _Start:
    return _Start(*(np.float32(v) for v in (*cfg.heading_cos_sin, cfg.start_heading_rad, cfg.start_raise_m,
                                           cfg.phase_ticks)))


def _without_start(cfg: PointMassConfig) -> PointMassConfig:
    """The config every start of ``cfg`` shares its compiled functions with."""
    return dataclasses.replace(cfg, start_heading_rad=0.0, start_raise_m=0.0, phase_offset_s=0.0)


def _initial_state(geo: Geometry, start: _Start, batch_shape):
    """Rest pose dropped from ``drop_height_m`` (plus the start's raise), turned to the start's heading, at rest,
    every anchor under its point."""
    zero = _zero_coordinates(batch_shape)
    q = zero._replace(body=zero.body._replace(z=zero.body.z + geo.start_height + start.raise_m),
                      yaw=zero.yaw + start.heading_rad)
    return q, zero, Points(*((p.x, p.y) for p in _points(q, geo)))


def _tick(state, command, geo: Geometry, cfg: PointMassConfig, unrolled: bool = True):
    """One 10 ms control tick: command (four (8, B) arrays in [0, 1]) -> muscle targets -> sub-steps."""
    target = tuple(m.length_min + p * (m.length_max - m.length_min) for p, m in zip(command, geo.muscles))
    if not unrolled:
        return jax.lax.fori_loop(0, cfg.substeps, lambda _, s: _substep(s, target, geo, cfg), state), target
    for _ in range(cfg.substeps):
        state = _substep(state, target, geo, cfg)
    return state, target


def _command(commands, t, start: _Start, cfg: PointMassConfig):
    """The four (8, B) commands in force at tick t, from ``_commands_batch_last``'s (V, 4, 8, B): the first column
    (the start's phase into the cycle) while settling, then one column per tick, repeating."""
    phase = start.phase_ticks.astype(jnp.int32)
    column = jax.lax.rem(jnp.maximum(t - cfg.settle_ticks, 0) + phase, cfg.values_per_cycle)
    return tuple(jax.lax.dynamic_index_in_dim(commands, column, 0, keepdims=False))


class _Tally(NamedTuple):
    """Running sums over the scored ticks, and the body's pose when scoring starts ((1, B) each).

    Positions are in the start heading's frame: ``forward`` along it, ``lateral`` to its left.
    """

    start_forward: jax.Array
    start_lateral: jax.Array
    start_yaw: jax.Array
    energy: jax.Array
    height: jax.Array
    airborne: jax.Array
    contact: jax.Array
    period_start: jax.Array  # forward position at the last period boundary
    first_step: jax.Array  # forward displacement over the first scored period
    period_sum: jax.Array  # sums of the per-period forward displacement's difference from the first and of its square
    period_square: jax.Array


def _commands_batch_last(tables):
    """(B, 32, V) -> (V, 4, 8, B): at tick column v and muscle type j, the (8, B) commands of every leg."""
    batch, _, values = tables.shape
    return jnp.transpose(tables.reshape(batch, N_LEGS, N_MUSCLES_PER_LEG, values), (3, 2, 1, 0))


def _terms(tables, start: _Start, geo: Geometry, cfg: PointMassConfig, unrolled: bool = True) -> dict:
    """(B, 32, V) tables from ``start`` -> the scored terms of the module docstring, (B,) each."""
    lead, ticks, period = cfg.lead_ticks, cfg.score_ticks, cfg.values_per_cycle
    periods = cfg.scored_periods(period)
    geo, start = geo.at_run_time(), sharding.runtime_values(start)
    commands = _commands_batch_last(tables)
    state = _initial_state(geo, start, (tables.shape[0],))
    forward, lateral = in_heading_frame(state[0].body.x, state[0].body.y, start.cos_heading, start.sin_heading)
    zero = jnp.zeros_like(forward)
    tally = _Tally(forward, lateral, state[0].yaw, zero, zero, zero, zero, forward, zero, zero, zero)

    def tick(t, carry):
        state, tally = carry
        state, _ = _tick(state, _command(commands, t, start, cfg), geo, cfg, unrolled)
        q = state[0]
        forward, lateral = in_heading_frame(q.body.x, q.body.y, start.cos_heading, start.sin_heading)
        contact = _on_ground(_points(q, geo).feet, geo).astype(jnp.float32)
        scored, starting = t >= lead, t == lead - 1
        boundary = scored & (jax.lax.rem(t - lead + 1, period) == 0)
        step = forward - tally.period_start
        first_step = jnp.where(t - lead + 1 == period, step, tally.first_step)
        # Differences from the first period's step: the variance without the cancellation of float32 raw moments.
        deviation = step - first_step
        add = lambda total, value: jnp.where(scored, total + value, total)
        tally = _Tally(jnp.where(starting, forward, tally.start_forward), jnp.where(starting, lateral, tally.start_lateral),
                       jnp.where(starting, q.yaw, tally.start_yaw), add(tally.energy, _muscle_energy(q.theta, geo)),
                       add(tally.height, _height(q.body, geo)), add(tally.airborne, 1.0 - jnp.max(contact, axis=0, keepdims=True)),
                       add(tally.contact, _leg_sum(contact)),
                       jnp.where(starting | boundary, forward, tally.period_start), first_step,
                       jnp.where(boundary, tally.period_sum + deviation, tally.period_sum),
                       jnp.where(boundary, tally.period_square + deviation**2, tally.period_square))
        return state, tally

    (q, _, _), tally = jax.lax.fori_loop(0, lead + ticks, tick, (state, tally))
    forward, lateral = in_heading_frame(q.body.x, q.body.y, start.cos_heading, start.sin_heading)
    if periods >= 2:
        mean = tally.period_sum / periods
        steadiness = jnp.sqrt(jnp.maximum(tally.period_square / periods - mean**2, 0.0))
    else:
        steadiness = zero
    terms = {
        "forward_velocity": (forward - tally.start_forward) / cfg.duration_s,
        "lateral_drift": lateral - tally.start_lateral,
        "heading_change": q.yaw - tally.start_yaw,
        "energy": tally.energy,
        "height_mean": tally.height / ticks,
        "airborne_fraction": tally.airborne / ticks,
        "duty_factor": tally.contact / (ticks * float(geo.present.sum())),
        "lowest_up": jnp.ones_like(zero),
        "highest_up": jnp.ones_like(zero),
        "fallen": zero,
        "righting_time": zero,
        "upright_after": jnp.ones_like(zero),
        "steadiness": steadiness,
    }
    return {**{name: value[0] for name, value in terms.items()}, "smoothness": controls.smoothness(tables)}


def _terms_function(geo: Geometry, cfg: PointMassConfig):
    """Batched terms, sub-steps unrolled; their gradients from the same physics with its sub-steps in a loop.

    Differentiating the unrolled sub-steps makes XLA's compile time grow steeply with their number;
    the forward pass keeps them unrolled, which runs faster.
    """
    unrolled = functools.partial(_terms, geo=geo, cfg=cfg)
    looped = functools.partial(_terms, geo=geo, cfg=cfg, unrolled=False)
    terms = jax.custom_vjp(unrolled)
    terms.defvjp(lambda tables, start: (unrolled(tables, start), (tables, start)),
                 lambda inputs, g: jax.vjp(looped, *inputs)[1](g))
    return terms


def _trajectory(table, start: _Start, geo: Geometry, cfg: PointMassConfig):
    """Per-tick records of one candidate from ``start``: its points, joint angles, contacts and energies."""
    commands = _commands_batch_last(table[None])
    geo, start = geo.at_run_time(), sharding.runtime_values(start)

    def tick(state, t):
        state, target = _tick(state, _command(commands, t, start, cfg), geo, cfg)
        q = state[0]
        return state, {"points": _points(q, geo), "joint_angles": q.theta, "heading": q.yaw[0, 0],
                       "muscle_energy": _muscle_energy(q.theta, geo)[0, 0],
                       "mechanical_energy": _mechanical_energy(state, target, geo, cfg)[0, 0]}

    _, records = jax.lax.scan(tick, _initial_state(geo, start, (1,)), jnp.arange(cfg.simulated_ticks))
    return records


@functools.lru_cache(maxsize=None)
def _compiled(cfg: PointMassConfig):
    """Geometry, terms (tables, start), their jit and the jitted trajectory (table, start) of a start-free config."""
    geo = Geometry(cfg)
    in_one_pass = _terms_function(geo, cfg)
    terms = lambda tables, start: batching.in_slices(lambda t: in_one_pass(t, start), tables, cfg.slice_candidates)
    return geo, terms, jax.jit(terms), jax.jit(lambda table, start: _trajectory(table, start, geo, cfg))


PRESETS = {
    "velocity-only": Weights(velocity=1.0),
    "energy-heavy": Weights(energy=10.0, velocity=1.0),
    "velocity-heavy": Weights(energy=1.0, velocity=10.0),
    "paper-best": Weights(energy=1.0, velocity=10.0, smoothness=100.0),
    "walk": Weights(energy=1.0, velocity=10.0, smoothness=100.0, lateral=10.0, heading=100.0, steadiness=10.0,
                    flight=300.0, support=100.0),
}
"""The paper's Experiment I settings (section 3.6; "paper-best" is its Eu 10x Ev, Ev 10x Em) and "walk": paper-best
with penalties on sideways drift, turning and uneven strides, so that the best gaits walk straight for longer than
they are scored, and on a flight phase and too little support, so that they keep their feet on the ground
(docs/results.md measures the weights)."""
DEFAULT_PRESET = "walk"
SETTINGS_OF_EARLIER_RUNS: dict = {}
"""Settings a run directory's config.json lacks when it was written before they existed (none of this model's)."""
DEFAULT_CONTROLS = "fourier:3"
"""What `spider-mjx anneal` searches unless --controls says otherwise: three Fourier harmonics per muscle: the best measured with the default annealer (docs/baselines.md)."""
NO_CONTACT_SOLVER = "the point-mass spider has no contact solver"
CAPABILITIES = Capabilities(
    noun="point-mass spider", settings=PointMassConfig, simulators=(), differentiable=True, posture=False,
    missing={"backend": "its physics is its own JAX code", "solver_iterations": NO_CONTACT_SOLVER,
             "line_search_iterations": NO_CONTACT_SOLVER, "cone": NO_CONTACT_SOLVER, "integrator": NO_CONTACT_SOLVER,
             "foot_tips": "its feet are points", "whole_legs_collide": "the point-mass spider's ground touches every point",
             "posture": "its muscles hold no set-point angle",
             "start_pose": "the point-mass spider's body cannot pitch or roll"})
"""Experiment I: its own JAX physics, differentiable; it starts upright (its body cannot pitch or roll)."""
FOOT_POINTS = LEG_POINT_CHAINS[:, -1]
BODY_RGBA = (0.35, 0.25, 0.2, 1.0)
LEG_RGBA = (0.45, 0.3, 0.2, 1.0)


def _drawing(cfg: PointMassConfig) -> Drawing:
    """The carapace as a sphere through the hips, each leg as capsules joint to joint, a small sphere at each foot."""
    radii = np.zeros(N_POINTS, np.float32)
    radii[0] = cfg.hip_radius_m
    radii[FOOT_POINTS] = 0.005
    segments = np.concatenate([np.stack([chain[:-1], chain[1:]], axis=1) for chain in LEG_POINT_CHAINS])
    rgba = lambda colour, n: np.tile(np.asarray(colour, np.float32), (n, 1))
    drawing = Drawing(point_radii_m=radii, point_rgba=np.concatenate([rgba(BODY_RGBA, 1), rgba(LEG_RGBA, N_POINTS - 1)]),
                      segments=segments, segment_radii_m=np.full(len(segments), 0.003, np.float32),
                      segment_rgba=rgba(LEG_RGBA, len(segments)), foot_points=FOOT_POINTS)
    leg_of_point = np.r_[-1, np.tile(np.arange(N_LEGS), 4)]
    return disabled_look(drawing, cfg, leg_of_point, np.repeat(np.arange(N_LEGS), 4))


class PointMassSpider:
    """The Experiment I model: ``evaluate`` a batch of (32, 100) control tables in one jitted call."""

    name = "pointmass"
    control_low, control_high = 0.0, 1.0
    presets = PRESETS
    default_preset = DEFAULT_PRESET
    default_controls = DEFAULT_CONTROLS
    posture_limit_rad = None
    capabilities = CAPABILITIES

    def __init__(self, config: PointMassConfig):
        self.config = config
        self.control_shape = (N_LEGS * N_MUSCLES_PER_LEG, config.values_per_cycle)
        self.period_ticks = config.values_per_cycle
        self.reference_simulator = {}
        self.geometry, self._terms, self._jit_terms, self._trajectory = _compiled(_without_start(config))
        self._start = _start_of(config)
        self.body_length_m = config.body_length_m
        self.total_mass_kg = float(self.geometry.mass.sum())
        self.leg_names = LEG_NAMES
        self.drawing = _drawing(config)
        # Reference magnitudes that make the objective's weights dimensionless (see objective.py).
        self.term_scales = {
            "energy": config.reference_power_w * config.duration_s,
            "forward_velocity": config.body_length_m,
            "smoothness": float(self.control_shape[0]),
            "lateral_drift": config.body_length_m,
            "heading_change": 1.0,
            "steadiness": config.body_length_m,
            "righting_time": config.duration_s,
        }

    def command_for_angle(self, theta):
        """Commands p in [0, 1] whose target lengths hold the joints at ``theta`` (rad, (..., 8, 4))."""
        length = muscle_length(jnp.asarray(theta, jnp.float32), self.geometry.radius, self.geometry.gap)
        g = self.geometry
        return jnp.clip((length - g.length_min) / (g.length_max - g.length_min), 0.0, 1.0)

    def terms(self, controls_batch):
        """Pure, jittable: (B, 32, V) commands -> dict of (B,) terms (see the module docstring)."""
        return self._terms(controls_batch, self._start)

    def evaluate(self, controls_batch, validate: bool = True) -> dict:
        """Jitted ``terms``: (B, 32, V) -> dict of (B,) arrays; ``validate`` checks shape and bounds first."""
        return self._jit_terms(check_controls(self, controls_batch) if validate else controls_batch, self._start)

    def trajectory(self, table, seconds: float | None = None) -> Trajectory:
        """Replay one (32, V) table; ``seconds`` replaces the scored duration (the settle phase is kept before it).

        ``points_m`` are the 33 point masses (cephalothorax, then hips, knees, ankles and feet, each
        L1..L4, R1..R4); ``extra`` holds ``joint_angles`` (T, 8, 4) rad, ``heading`` (T,) rad,
        ``muscle_energy`` (T,) J and ``mechanical_energy`` (T,) J.
        """
        table = check_controls(self, table, batched=False)
        if seconds is not None and seconds != self.config.duration_s:
            return PointMassSpider(dataclasses.replace(self.config, duration_s=seconds)).trajectory(table)
        records = jax.device_get(self._trajectory(table, self._start))
        positions = _positions(records.pop("points"))
        feet = positions[:, FOOT_POINTS]
        extra = {"joint_angles": np.stack([t[..., 0] for t in records["joint_angles"]], axis=-1),
                 "heading": np.asarray(records["heading"]), "muscle_energy": np.asarray(records["muscle_energy"]),
                 "mechanical_energy": np.asarray(records["mechanical_energy"])}
        return Trajectory(time_s=self.config.tick_end_s,
                          body_position_m=positions[:, 0], body_quaternion=yaw_quaternion(extra["heading"]),
                          feet_m=feet, foot_contact=self.on_ground(feet), points_m=positions, extra=extra)

    def batch_input(self, controls_batch):
        """A batch as the JAX physics reads it: a device array."""
        return jnp.asarray(controls_batch)

    def on_ground(self, feet_m) -> np.ndarray:
        """(..., 8) bool from (..., 8, 3) foot positions: on or below the ground, and not amputated."""
        height = self.geometry.ground.height(feet_m[..., 0], feet_m[..., 1])
        return (feet_m[..., 2] <= height) & self.geometry.present[:, 0].astype(bool)


def load(**overrides) -> PointMassSpider:
    """The point-mass spider with any PointMassConfig field overridden."""
    unknown = set(overrides) - {f.name for f in dataclasses.fields(PointMassConfig)}
    if unknown:
        raise ValueError(f"unknown point-mass setting(s): {', '.join(sorted(unknown))}.")
    overrides = settings_from_json(overrides)
    return PointMassSpider(PointMassConfig(**overrides))
