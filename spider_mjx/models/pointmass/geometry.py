"""The point-mass spider's geometry: eq. (2) of the paper, the generalised coordinates and points, the constants of
a config (``Geometry``) and the forward kinematics from coordinates to the 33 points."""

from __future__ import annotations

import copy
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx import sharding
from spider_mjx.models.pointmass.config import LEG_AZIMUTH_DEG, LEGS, N_MUSCLES_PER_LEG, PointMassConfig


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
        self.present = present.reshape(LEGS.count, 1)
        """(8, 1) 1 for a leg with mass (not amputated), 0 for an amputated one."""
        self.driven = None if driven.all() else driven.reshape(LEGS.count, 1)
        """(8, 1) 1 for a leg whose muscles pull, 0 for a disabled one; None when every leg's do (the intact
        spider's arithmetic stays as it is without the mask)."""
        self.touches = cfg.leg_touches.astype(np.float32).reshape(LEGS.count, 1)
        """(8, 1) 1 for a leg whose points touch the ground, 0 for an amputated or a held one."""
        self.held = cfg.leg_held.reshape(LEGS.count, 1) if cfg.leg_held.any() else None
        """(8, 1) bool: the legs held up (their muscles pull to ``held_target`` whatever the table says); None when
        none is."""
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
        # A held leg: its femur raised to its hip stop, its tibia straightened to its knee stop, yaw and ankle at rest.
        self.held_target = None if self.held is None else tuple(np.float32(muscle_length(
            theta, self.radius[0, j], self.gap[0, j])) for j, theta in enumerate((limits[0], 0.0, -limits[2], 0.0)))
        """The four muscle types' target lengths (m) of a held leg; None when no leg is held."""
        self.muscles = tuple(MuscleType(*(np.float32(a[0, j]) for a in (
            self.radius, self.gap, self.k, self.c, self.limit, self.length_min, self.length_max, self.length_rest)))
            for j in range(N_MUSCLES_PER_LEG))
        column = lambda v: np.asarray(v, np.float32).reshape(LEGS.count, 1)
        self.legs = LegConstants(column(self.azimuth), column(self.side), *(column(c) for c in self.hip_offset.T))
        # Rest pose, with its lowest point drop_height_m above the ground under it.
        pose = stacked_positions(kinematics(zero_coordinates((1,), np), self))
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
                         "start_height", "driven", "held_target")
    """The constants the physics computes with (``touches``, ``held`` and ``ground`` also decide what is traced)."""

    def at_run_time(self) -> "Geometry":
        """A copy whose physics constants are run-time values inside a jit (``sharding.runtime_values``), so that
        the physics rounds alike on any number of devices."""
        geo = copy.copy(self)
        values = sharding.runtime_values(tuple(getattr(self, name) for name in self.PHYSICS_CONSTANTS))
        for name, value in zip(self.PHYSICS_CONSTANTS, values):
            setattr(geo, name, value)
        return geo


def zero_coordinates(batch_shape, xp=jnp) -> Coordinates:
    one, leg = xp.zeros((1,) + batch_shape, np.float32), xp.zeros((LEGS.count,) + batch_shape, np.float32)
    return Coordinates(Vec3(one, one, one), one, (leg,) * N_MUSCLES_PER_LEG)


def along(origin: Vec3, length, elevation, azimuth) -> Vec3:
    horizontal = jnp.cos(elevation)
    return Vec3(origin.x + length * (horizontal * jnp.cos(azimuth)),
                origin.y + length * (horizontal * jnp.sin(azimuth)), origin.z + length * jnp.sin(elevation))


def kinematics(q: Coordinates, geo: Geometry) -> Points:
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
    knees = along(hips, geo.segment[0], e1, azimuth)
    ankles = along(knees, geo.segment[1], e2, azimuth)
    return Points(body, hips, knees, ankles, along(ankles, geo.segment[2], e3, azimuth))


def stacked_positions(x: Points) -> np.ndarray:
    """(..., 33, 3) positions of ONE candidate (leaves (..., n, 1)): cephalothorax, then hips, knees, ankles and
    feet, each L1..L4, R1..R4."""
    return np.concatenate([np.stack([np.asarray(c)[..., 0] for c in group], axis=-1) for group in x], axis=-2)
