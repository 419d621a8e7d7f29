"""The point-mass spider's forces and integration: muscles and joint stops, the ground's spring-damper and
stick-slip friction, one semi-implicit Euler sub-step, one control tick, and the start of a candidate."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx.models.pointmass.config import PointMassConfig
from spider_mjx.models.pointmass.geometry import (Geometry, MuscleType, Points, Vec3, kinematics, muscle_length,
                                                  zero_coordinates)
from spider_mjx.terrain import Terrain


def joint_force(theta, theta_rate, target_length, muscle: MuscleType, driven, cfg: PointMassConfig):
    """Generalised force of one muscle type (eq. 2 spring with damping; ``driven`` (8, 1): 0 where a leg's muscles
    give no force, None where all pull) and its joint stop."""
    length = muscle_length(theta, muscle.radius, muscle.gap)
    # dL/dtheta of eq. (2): from L^2 = (a + r)^2 + r^2 - 2 r (a + r) sin(theta).
    slope = -muscle.radius * (muscle.gap + muscle.radius) * jnp.cos(theta) / length
    excess = theta - jnp.clip(theta, -muscle.limit, muscle.limit)
    pull = muscle.stiffness * (length - target_length) * slope + muscle.damping * slope**2 * theta_rate
    return -((pull if driven is None else driven * pull) + cfg.limit_stiffness_nm_per_rad * excess)


def ground_reaction(x: Vec3, v: Vec3, anchor, ground: Terrain, cfg: PointMassConfig):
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


def body_height(body: Vec3, geo: Geometry):
    """(1, B) height of the cephalothorax above the ground under it."""
    return body.z if geo.ground.flat else body.z - geo.ground.height(body.x, body.y, jnp)


def feet_on_ground(feet: Vec3, geo: Geometry):
    """(8, B) bool: feet of legs that can touch the ground (not amputated or held), on or below it."""
    touching = feet.z <= (0.0 if geo.ground.flat else geo.ground.height(feet.x, feet.y, jnp))
    return touching if np.all(geo.touches) else touching & (geo.touches > 0)


def leg_sum(a):
    return jnp.sum(a, axis=0, keepdims=True)


def muscle_energy(theta, geo: Geometry):
    """The paper's muscle energy of one tick (J), (1, B): 1/2 k x^2 from each muscle's rest length."""
    driven = 1.0 if geo.driven is None else geo.driven
    return sum(leg_sum(driven * (0.5 * m.stiffness * (muscle_length(t, m.radius, m.gap) - m.length_rest) ** 2))
               for t, m in zip(theta, geo.muscles))


def mechanical_energy(state, target, geo: Geometry, cfg: PointMassConfig):
    """Kinetic + gravitational + muscle, stop and ground spring energy (J), (1, B), of a state."""
    q, dq, anchor = state
    x = kinematics(q, geo)
    kinetic = sum(leg_sum(inertia * rate**2) for inertia, rate in zip(jax.tree.leaves(geo.inertia),
                                                                        jax.tree.leaves(dq)))
    gravity = -sum(leg_sum(w * p.z) for w, p in zip(geo.weight_n, x))
    spring = sum(leg_sum(0.5 * m.stiffness * (muscle_length(t, m.radius, m.gap) - goal) ** 2
                          + 0.5 * cfg.limit_stiffness_nm_per_rad * (t - jnp.clip(t, -m.limit, m.limit)) ** 2)
                 for t, goal, m in zip(q.theta, target, geo.muscles))
    ground = 0.0
    for p, (ax, ay) in zip(x, anchor):
        depth = jnp.maximum(geo.ground.height(p.x, p.y, jnp) - p.z, 0.0)
        touching = depth > 0
        ground += leg_sum(depth**2 + jnp.where(touching, (p.x - ax) ** 2 + (p.y - ay) ** 2, 0.0))
    return 0.5 * kinetic + gravity + spring + 0.5 * cfg.ground_stiffness_n_per_m * ground


def substep(state, target, geo: Geometry, cfg: PointMassConfig):
    q, dq, anchor = state
    dt = cfg.tick_s / cfg.substeps
    x, linear = jax.linearize(lambda y: kinematics(y, geo), q)
    v = linear(dq)
    forces, anchor = ground_on_every_group(x, v, anchor, geo, cfg)
    load = Points(*(f._replace(z=f.z + w) for f, w in zip(forces, geo.weight_n)))
    (generalised,) = jax.linear_transpose(linear, q)(load)
    generalised = generalised._replace(theta=tuple(
        f + joint_force(t, rate, goal, m, geo.driven, cfg)
        for f, t, rate, goal, m in zip(generalised.theta, q.theta, dq.theta, target, geo.muscles)))
    dq = jax.tree.map(lambda rate, f, inertia: rate + dt * f / inertia, dq, generalised, geo.inertia)
    q = jax.tree.map(lambda coordinate, rate: coordinate + dt * rate, q, dq)
    return q, dq, anchor


def ground_on_every_group(x: Points, v: Points, anchor: Points, geo: Geometry, cfg: PointMassConfig):
    """``ground_reaction`` on each group of points: per group on a GPU, on all 33 points at once on a CPU.

    The same arithmetic either way. XLA's CPU backend compiles each group's arithmetic into kernels of
    its own, and small batches pay for every kernel; on the GPU the concatenations cost more than they
    save (docs/performance.md).
    """

    def per_group(x, v, anchor):
        forces, anchors = zip(*(ground_reaction(*group, geo.ground, cfg) for group in zip(x, v, anchor)))
        return Points(*forces), Points(*anchors)

    def at_once(x, v, anchor):
        sizes = np.cumsum([len(group[0]) for group in x])[:-1]
        every = lambda groups, parts: tuple(jnp.concatenate([g[i] for g in groups]) for i in range(parts))
        force, anchors = ground_reaction(Vec3(*every(x, 3)), Vec3(*every(v, 3)), every(anchor, 2), geo.ground, cfg)
        split = lambda parts: zip(*(jnp.split(c, sizes) for c in parts))
        return (Points(*(Vec3(*p) for p in split(force))), Points(*split(anchors)))

    forces, anchor = jax.lax.platform_dependent(x, v, anchor, cpu=at_once, default=per_group)
    if np.all(geo.touches):
        return forces, anchor
    # An amputated or a held leg's points touch nothing.
    return Points(forces.body, *(Vec3(*(c * geo.touches for c in f)) for f in forces[1:])), anchor


class Start(NamedTuple):
    """A config's start (``ScoredWindow``'s start fields) as float32 scalars passed to the compiled evaluation
    rather than folded into it, so that every start of one spider (the validation's perturbed ones) shares one
    compiled program."""

    cos_heading: jax.Array
    sin_heading: jax.Array
    heading_rad: jax.Array
    raise_m: jax.Array
    phase_ticks: jax.Array  # a whole number, float so that the gradient's pass over the start is all float


def start_of(cfg: PointMassConfig) -> Start:
    return Start(*(np.float32(v) for v in (*cfg.heading_cos_sin, cfg.start_heading_rad, cfg.start_raise_m,
                                           cfg.phase_ticks)))


def without_start(cfg: PointMassConfig) -> PointMassConfig:
    """The config every start of ``cfg`` shares its compiled functions with."""
    return dataclasses.replace(cfg, start_heading_rad=0.0, start_raise_m=0.0, phase_offset_s=0.0)


def initial_state(geo: Geometry, start: Start, batch_shape):
    """Rest pose dropped from ``drop_height_m`` (plus the start's raise), turned to the start's heading, at rest,
    every anchor under its point."""
    zero = zero_coordinates(batch_shape)
    q = zero._replace(body=zero.body._replace(z=zero.body.z + geo.start_height + start.raise_m),
                      yaw=zero.yaw + start.heading_rad)
    return q, zero, Points(*((p.x, p.y) for p in kinematics(q, geo)))


def control_tick(state, command, geo: Geometry, cfg: PointMassConfig, unrolled: bool = True):
    """One 10 ms control tick: command (four (8, B) arrays in [0, 1]) -> muscle targets -> sub-steps."""
    target = tuple(m.length_min + p * (m.length_max - m.length_min) for p, m in zip(command, geo.muscles))
    if geo.held is not None:
        target = tuple(jnp.where(geo.held, held, t) for t, held in zip(target, geo.held_target))
    if not unrolled:
        return jax.lax.fori_loop(0, cfg.substeps, lambda _, s: substep(s, target, geo, cfg), state), target
    for _ in range(cfg.substeps):
        state = substep(state, target, geo, cfg)
    return state, target


def command_at(commands, t, start: Start, cfg: PointMassConfig):
    """The four (8, B) commands in force at tick t, from ``commands_batch_last``'s (V, 4, 8, B): the first column
    (the start's phase into the cycle) while settling, then one column per tick, repeating."""
    phase = start.phase_ticks.astype(jnp.int32)
    column = jax.lax.rem(jnp.maximum(t - cfg.settle_ticks, 0) + phase, cfg.values_per_cycle)
    return tuple(jax.lax.dynamic_index_in_dim(commands, column, 0, keepdims=False))
