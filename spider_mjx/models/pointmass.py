"""Experiment I: the naive-physics point-mass spider (paper section 3), batched and jitted.

Body
    33 point masses: the cephalothorax C and, per leg, hip H, upper-leg (knee) K, lower-leg
    (ankle) A and foot F joints. The 8 hips sit on a ring of radius ``hip_radius_m`` just below C,
    at azimuths +-20, +-60, +-100, +-140 degrees from the forward axis +x (40 degree spacing, the
    layout of the paper's Experiment II). Leg segments H-K, K-A, A-F are massless links, modelled
    as stiff spring-dampers; C and the hips are braced into a stiff carapace (spokes, ring and
    cross braces) that defines the body frame: up ``n`` (normal of the hip ring), and per leg the
    radial ``e_r`` and tangential ``e_t = n x e_r`` directions.

Joint angles (all measured from the positions, in radians, relative to the rest pose)
    * vertical hip  theta_v = asin(u . n) - elevation_rest, u = (K - H)/|K - H| (positive raises)
    * horizontal hip theta_h = s * atan2(u . e_t, u . e_r), s chosen so positive swings the leg
      towards the front on both sides (mirror legs share commands for mirror motion)
    * knee / ankle: signed bend between consecutive segments about the leg-plane normal
      m = n x u (positive bends down), minus the rest bend. The knee and ankle rotate vertically
      only: a stiff penalty keeps A and F in the leg plane through H spanned by u and n.

Muscles (4 per leg, 32): the paper's eq. (2) relates a muscle's length to its joint's angle,
    L(theta) = sqrt((a + r (1 - sin theta))^2 + (r cos theta)^2),
    with joint radius r and anchor gap a. Its shortest and longest lengths are L at the joint's
    limits +-theta_max (hip: the paper's 60 degree arc, +-30 degrees), and a command p in [0, 1]
    sets the target length by eq. (1) as intended, L* = Lmin + p (Lmax - Lmin). The muscle is a
    spring-damper on its own length, U = 1/2 k (L(theta) - L*)^2 with damping c dL/dt; its forces
    on the point masses are the exact gradients of U through the angle (the spring law of eq. (3)
    applied to the muscle length), so momentum and angular momentum are conserved. A stiff
    one-sided spring stops each joint beyond its limit.

Forces
    gravity 9.8 m/s^2 on every mass; internal springs as above (forces = -grad U, damping =
    -J^T c J v through ``jax.linearize``); ground z = 0 under every point: a one-sided normal
    spring-damper (penetration ~1 mm under the body's weight) and Coulomb friction by stick-slip
    anchors: a point touching down is tied to its touchdown point by a tangential spring-damper,
    and slides (its anchor dragged along) when that force would exceed mu * F_n. So a stance foot
    swept backwards pushes the body forward, a foot at rest does not creep, and the weight is
    carried by whatever touches the ground.

Integration: semi-implicit Euler, ``substeps`` per 10 ms control tick (default 5, dt = 2 ms).

Control: (32, 100) table of commands in [0, 1], muscle order per leg (vertical hip, horizontal
hip, upper leg, lower leg), legs L1..L4 then R1..R4 front to back; column j is applied during
tick j mod 100, so the table repeats every second. A candidate is dropped 1 mm above the ground
in its rest pose, settles for ``settle_s`` holding column 0, and is then scored over
``duration_s``.

Terms returned by ``evaluate`` (one (B,) array each; scored window only)
    forward_velocity (m/s, mean +x velocity of C), lateral_drift (m, signed y displacement of C),
    heading_change (rad), energy (J, the paper's sum over muscles and ticks of 1/2 k x^2 with x
    the muscle's displacement from its rest length L(0)), smoothness (Eu of the table),
    height_mean (m, C above ground), airborne_fraction (ticks with no foot on the ground), and
    duty_factor (mean fraction of ticks each foot is on the ground).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx import controls
from spider_mjx.models.contract import ScoredWindow, check_controls

LEG_NAMES = ("L1", "L2", "L3", "L4", "R1", "R2", "R3", "R4")
LEG_AZIMUTH_DEG = (20.0, 60.0, 100.0, 140.0, -20.0, -60.0, -100.0, -140.0)
MUSCLE_NAMES = ("vertical_hip", "horizontal_hip", "upper_leg", "lower_leg")
N_LEGS, N_MUSCLES_PER_LEG, N_POINTS = 8, 4, 33
# Per leg, the points from the cephalothorax to the foot (indices into the point order of ``_points``).
LEG_POINT_CHAINS = np.stack([np.zeros(N_LEGS, int)] + [1 + N_LEGS * j + np.arange(N_LEGS) for j in range(4)], axis=1)


@dataclasses.dataclass(frozen=True)
class PointMassConfig(ScoredWindow):
    """Every physical constant of the point-mass spider, in SI units, in one place."""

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
    # Time.
    tick_s: float = 0.01
    substeps: int = 5
    values_per_cycle: int = 100
    settle_s: float = 0.5
    duration_s: float = 3.0
    drop_height_m: float = 0.001
    """Height of the lowest point above the ground at the start."""

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            for v in values:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ValueError(f"{f.name} must be a finite number, got {value!r}.")
            if isinstance(value, tuple) and len(value) != N_MUSCLES_PER_LEG:
                raise ValueError(f"{f.name} needs one value per muscle type ({N_MUSCLES_PER_LEG}), got {len(value)}.")
        if self.substeps < 1 or self.values_per_cycle < 1 or int(self.substeps) != self.substeps:
            raise ValueError("substeps and values_per_cycle must be positive integers.")
        if self.duration_s < self.tick_s or self.settle_s < 0 or self.tick_s <= 0:
            raise ValueError("duration_s must be at least one tick, settle_s >= 0 and tick_s > 0.")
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


class Coordinates(NamedTuple):
    """Generalised coordinates, or their rates, forces or inertias: one leaf per kind of coordinate.

    Kept apart rather than in one flat vector so that the forces transposed through the kinematics
    land in their own arrays: with a flat vector, XLA pads and adds each slice's forces into it, a
    kernel that took 35% of the GPU's time in a profile (README, Performance).
    """

    body: jax.Array
    """(3,) position of the cephalothorax (m)."""
    yaw: jax.Array
    """() heading about the vertical (rad)."""
    theta: jax.Array
    """(8, 4) joint angles relative to the rest pose (rad), muscle order per leg."""


def _zero_coordinates(xp=jnp) -> Coordinates:
    return Coordinates(xp.zeros(3, np.float32), xp.zeros((), np.float32),
                       xp.zeros((N_LEGS, N_MUSCLES_PER_LEG), np.float32))


class _Geometry:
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
        self.mass = np.array([cfg.body_mass_kg] + [cfg.joint_mass_kg] * 32, np.float32)
        limits = np.deg2rad([cfg.hip_limit_deg, cfg.hip_limit_deg, cfg.knee_limit_deg, cfg.ankle_limit_deg])
        per_muscle = lambda v: np.broadcast_to(np.asarray(v, np.float32), (8, 4)).astype(np.float32)
        self.limit = per_muscle(limits)
        self.radius, self.gap = per_muscle(cfg.joint_radius_m), per_muscle(cfg.anchor_gap_m)
        self.k, self.c = per_muscle(cfg.muscle_stiffness_n_per_m), per_muscle(cfg.muscle_damping_ns_per_m)
        self.length_min = np.asarray(muscle_length(self.limit, self.radius, self.gap), np.float32)
        self.length_max = np.asarray(muscle_length(-self.limit, self.radius, self.gap), np.float32)
        self.length_rest = np.asarray(muscle_length(0.0 * self.limit, self.radius, self.gap), np.float32)
        # Rest pose, with its lowest point drop_height_m above the ground.
        pose = np.array(_points(_zero_coordinates(np), self))
        self.start_height = np.float32(cfg.drop_height_m - pose[:, 2].min())
        pose[:, 2] += self.start_height
        self.rest_pose = pose
        # Constant diagonal inertia of each generalised coordinate, from the rest pose.
        legs = pose[1:].reshape(4, 8, 3)  # (hip, knee, ankle, foot) x leg
        m = cfg.joint_mass_kg
        distal = lambda j: legs[j + 1:] - legs[j]
        hip_vertical = m * np.sum(distal(0) ** 2, axis=(0, 2))
        hip_horizontal = m * np.sum(distal(0)[..., :2] ** 2, axis=(0, 2))
        knee = m * np.sum(distal(1) ** 2, axis=(0, 2))
        ankle = m * np.sum(distal(2) ** 2, axis=(0, 2))
        joints = np.stack([hip_vertical, hip_horizontal, knee, ankle], axis=1)
        total = float(self.mass.sum())
        yaw = float(np.sum(self.mass * np.sum((pose[:, :2] - pose[0, :2]) ** 2, axis=1)))
        self.inertia = Coordinates(np.full(3, total, np.float32), np.float32(yaw), joints.astype(np.float32))
        self.gravity_force = np.zeros((N_POINTS, 3), np.float32)
        self.gravity_force[:, 2] = -cfg.gravity_m_per_s2 * self.mass


def _direction(elevation, azimuth):
    return jnp.stack([jnp.cos(elevation) * jnp.cos(azimuth), jnp.cos(elevation) * jnp.sin(azimuth),
                      jnp.sin(elevation)], axis=-1)


def _points(q: Coordinates, geo: _Geometry):
    """Forward kinematics: generalised coordinates -> (33, 3) points.

    Point order: cephalothorax, then hips, knees, ankles, feet (each L1..L4, R1..R4).
    """
    body, yaw, theta = q
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    off = geo.hip_offset
    hips = body + jnp.stack([c * off[:, 0] - s * off[:, 1], s * off[:, 0] + c * off[:, 1], off[:, 2]], axis=-1)
    azimuth = yaw + geo.azimuth + geo.side * theta[:, 1]
    e1 = geo.elevation_rest + theta[:, 0]
    e2 = e1 - (geo.rest_bend[0] + theta[:, 2])
    e3 = e2 - (geo.rest_bend[1] + theta[:, 3])
    knees = hips + geo.segment[0] * _direction(e1, azimuth)
    ankles = knees + geo.segment[1] * _direction(e2, azimuth)
    feet = ankles + geo.segment[2] * _direction(e3, azimuth)
    return jnp.concatenate([body[None], hips, knees, ankles, feet])


def _joint_forces(theta, theta_rate, target_length, geo: _Geometry, cfg: PointMassConfig):
    """Generalised forces of the muscles (eq. 2 springs with damping) and joint stops, (8, 4)."""
    muscle = muscle_length(theta, geo.radius, geo.gap)
    # dL/dtheta of eq. (2): from L^2 = (a + r)^2 + r^2 - 2 r (a + r) sin(theta).
    slope = -geo.radius * (geo.gap + geo.radius) * jnp.cos(theta) / muscle
    excess = theta - jnp.clip(theta, -geo.limit, geo.limit)
    return -(geo.k * (muscle - target_length) * slope + geo.c * slope**2 * theta_rate
             + cfg.limit_stiffness_nm_per_rad * excess)


def _ground(x, v, anchor, cfg: PointMassConfig):
    """Ground reaction on every point: normal spring-damper and stick-slip Coulomb friction."""
    depth = -x[:, 2]
    touching = depth > 0
    normal = jnp.where(touching, jnp.maximum(cfg.ground_stiffness_n_per_m * depth
                                             - cfg.ground_damping_ns_per_m * v[:, 2], 0.0), 0.0)
    anchor = jnp.where(touching[:, None], anchor, x[:, :2])
    tangential = -cfg.ground_stiffness_n_per_m * (x[:, :2] - anchor) - cfg.ground_damping_ns_per_m * v[:, :2]
    cap = cfg.friction_coefficient * normal
    size = jnp.sqrt(jnp.sum(tangential**2, axis=-1) + 1e-20)
    slipping = size > cap
    tangential = jnp.where(slipping[:, None], tangential * (cap / size)[:, None], tangential)
    # A slipping point drags its anchor so that the capped force is what the spring would give.
    anchor = jnp.where(slipping[:, None], x[:, :2] + (tangential + cfg.ground_damping_ns_per_m * v[:, :2])
                       / cfg.ground_stiffness_n_per_m, anchor)
    return jnp.concatenate([tangential, normal[:, None]], axis=-1), anchor


def _mechanical_energy(state, target_length, geo: _Geometry, cfg: PointMassConfig):
    """Kinetic + gravitational + muscle, stop and ground spring energy (J) of one state."""
    q, dq, anchor = state
    x = _points(q, geo)
    theta = q.theta
    excess = theta - jnp.clip(theta, -geo.limit, geo.limit)
    depth = jnp.maximum(-x[:, 2], 0.0)
    stretch = jnp.where(depth[:, None] > 0, x[:, :2] - anchor, 0.0)
    kinetic = sum(jnp.sum(inertia * rate**2) for inertia, rate in zip(geo.inertia, dq))
    return (0.5 * kinetic + cfg.gravity_m_per_s2 * jnp.sum(geo.mass * x[:, 2])
            + jnp.sum(0.5 * geo.k * (muscle_length(theta, geo.radius, geo.gap) - target_length) ** 2)
            + 0.5 * cfg.limit_stiffness_nm_per_rad * jnp.sum(excess**2)
            + 0.5 * cfg.ground_stiffness_n_per_m * (jnp.sum(depth**2) + jnp.sum(stretch**2)))


def _substep(state, target_length, geo: _Geometry, cfg: PointMassConfig):
    q, dq, anchor = state
    dt = cfg.tick_s / cfg.substeps
    x, linear = jax.linearize(lambda y: _points(y, geo), q)
    v = linear(dq)
    force, anchor = _ground(x, v, anchor, cfg)
    (generalised,) = jax.linear_transpose(linear, q)(force + geo.gravity_force)
    generalised = generalised._replace(
        theta=generalised.theta + _joint_forces(q.theta, dq.theta, target_length, geo, cfg))
    dq = jax.tree.map(lambda rate, f, inertia: rate + dt * f / inertia, dq, generalised, geo.inertia)
    q = jax.tree.map(lambda coordinate, rate: coordinate + dt * rate, q, dq)
    return q, dq, anchor


def _rollout(table, geo: _Geometry, cfg: PointMassConfig, keep_positions: bool):
    """Simulate one candidate; per-tick records of the body (and optionally every point)."""
    settle = cfg.settle_ticks
    q0 = _zero_coordinates()._replace(body=jnp.array([0.0, 0.0, geo.start_height], jnp.float32))
    state0 = (q0, _zero_coordinates(), jnp.asarray(geo.rest_pose)[:, :2])

    def tick(state, t):
        command = controls.value_at(table, jnp.maximum(t - settle, 0)).reshape(N_LEGS, N_MUSCLES_PER_LEG)
        target = geo.length_min + command * (geo.length_max - geo.length_min)
        for _ in range(cfg.substeps):
            state = _substep(state, target, geo, cfg)
        q = state[0]
        x = _points(q, geo)
        theta = q.theta
        stretch = muscle_length(theta, geo.radius, geo.gap) - geo.length_rest
        record = {
            "body": q.body,
            "heading": q.yaw,
            "foot_contact": x[25:33, 2] <= 0.0,
            "muscle_energy": jnp.sum(0.5 * geo.k * stretch**2),
        }
        if keep_positions:
            record["positions"] = x
            record["joint_angles"] = theta
            record["mechanical_energy"] = _mechanical_energy(state, target, geo, cfg)
        return state, record

    _, records = jax.lax.scan(tick, state0, jnp.arange(settle + cfg.score_ticks))
    start = records["body"][settle - 1] if settle > 0 else q0.body
    start_heading = records["heading"][settle - 1] if settle > 0 else q0.yaw
    return records, start, start_heading


def _terms(table, geo: _Geometry, cfg: PointMassConfig):
    records, start, start_heading = _rollout(table, geo, cfg, keep_positions=False)
    settle = cfg.settle_ticks
    body = records["body"][settle:]
    contact = records["foot_contact"][settle:]
    return {
        "forward_velocity": (body[-1, 0] - start[0]) / cfg.duration_s,
        "lateral_drift": body[-1, 1] - start[1],
        "heading_change": records["heading"][-1] - start_heading,
        "energy": jnp.sum(records["muscle_energy"][settle:]),
        "smoothness": controls.smoothness(table),
        "height_mean": jnp.mean(body[:, 2]),
        "airborne_fraction": jnp.mean(~jnp.any(contact, axis=-1)),
        "duty_factor": jnp.mean(contact),
    }


@functools.lru_cache(maxsize=None)
def _compiled(cfg: PointMassConfig):
    geo = _Geometry(cfg)
    terms = jax.vmap(lambda table: _terms(table, geo, cfg))
    trajectory = jax.jit(lambda table: _rollout(table, geo, cfg, keep_positions=True)[0])
    return geo, terms, jax.jit(terms), trajectory


class PointMassSpider:
    """The Experiment I model: ``evaluate`` a batch of (32, 100) control tables in one jitted call."""

    name = "pointmass"
    control_low, control_high = 0.0, 1.0

    def __init__(self, config: PointMassConfig):
        self.config = config
        self.control_shape = (N_LEGS * N_MUSCLES_PER_LEG, config.values_per_cycle)
        self.geometry, self._terms, self._jit_terms, self._trajectory = _compiled(config)
        self.body_length_m = config.body_length_m
        self.total_mass_kg = float(self.geometry.mass.sum())
        self.leg_names = LEG_NAMES
        # Reference magnitudes that make the objective's weights dimensionless (see objective.py).
        self.term_scales = {
            "energy": config.reference_power_w * config.duration_s,
            "forward_velocity": config.body_length_m,
            "smoothness": float(self.control_shape[0]),
            "lateral_drift": config.body_length_m,
        }

    def command_for_angle(self, theta):
        """Commands p in [0, 1] whose target lengths hold the joints at ``theta`` (rad, (..., 8, 4))."""
        length = muscle_length(jnp.asarray(theta, jnp.float32), self.geometry.radius, self.geometry.gap)
        g = self.geometry
        return jnp.clip((length - g.length_min) / (g.length_max - g.length_min), 0.0, 1.0)

    def terms(self, controls_batch):
        """Pure, jittable: (B, 32, V) commands -> dict of (B,) terms (see the module docstring)."""
        return self._terms(controls_batch)

    def evaluate(self, controls_batch) -> dict:
        """Validated, jitted ``terms``: (B, 32, V) -> dict of (B,) numpy-convertible arrays."""
        return self._jit_terms(check_controls(self, controls_batch))

    def trajectory(self, table, seconds: float | None = None) -> dict:
        """Replay one (32, V) table: positions (T, 33, 3) of every point mass at each tick, and more.

        ``seconds`` replaces the scored duration (the settle phase is kept before it).
        """
        table = check_controls(self, table, batched=False)
        if seconds is not None and seconds != self.config.duration_s:
            return PointMassSpider(dataclasses.replace(self.config, duration_s=seconds)).trajectory(table)
        records = jax.device_get(self._trajectory(table))
        records["time_s"] = (np.arange(records["positions"].shape[0]) + 1) * self.config.tick_s - self.config.settle_s
        return records


def load(**overrides) -> PointMassSpider:
    """The point-mass spider with any PointMassConfig field overridden."""
    unknown = set(overrides) - {f.name for f in dataclasses.fields(PointMassConfig)}
    if unknown:
        raise ValueError(f"unknown point-mass setting(s): {', '.join(sorted(unknown))}.")
    # Per-muscle-type settings read back from JSON arrive as lists.
    overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
    return PointMassSpider(PointMassConfig(**overrides))
