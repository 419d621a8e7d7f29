"""The point-mass spider's rollouts: the scored terms of a batch (summed tick by tick on the device) with their
gradients, and the per-tick records of one replay; compiled once per start-free config."""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from spider_mjx import batching, controls, sharding
from spider_mjx.models.contract import in_heading_frame
from spider_mjx.models.pointmass.config import LEGS, N_MUSCLES_PER_LEG, PointMassConfig
from spider_mjx.models.pointmass.geometry import Geometry, kinematics
from spider_mjx.models.pointmass.physics import (Start, body_height, command_at, control_tick, feet_on_ground,
                                                 initial_state, leg_sum, mechanical_energy, muscle_energy)


class Tally(NamedTuple):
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
    path: jax.Array  # the distance walked along the body's own heading (signed: backwards is negative)


def commands_batch_last(tables):
    """(B, 32, V) -> (V, 4, 8, B): at tick column v and muscle type j, the (8, B) commands of every leg."""
    batch, _, values = tables.shape
    return jnp.transpose(tables.reshape(batch, LEGS.count, N_MUSCLES_PER_LEG, values), (3, 2, 1, 0))


def scored_terms(tables, start: Start, geo: Geometry, cfg: PointMassConfig, unrolled: bool = True) -> dict:
    """(B, 32, V) tables from ``start`` -> the scored terms of the module docstring, (B,) each."""
    lead, ticks, period = cfg.lead_ticks, cfg.score_ticks, cfg.values_per_cycle
    periods = cfg.scored_periods(period)
    geo, start = geo.at_run_time(), sharding.runtime_values(start)
    commands = commands_batch_last(tables)
    state = initial_state(geo, start, (tables.shape[0],))
    forward, lateral = in_heading_frame(state[0].body.x, state[0].body.y, start.cos_heading, start.sin_heading)
    zero = jnp.zeros_like(forward)
    tally = Tally(forward, lateral, state[0].yaw, zero, zero, zero, zero, forward, zero, zero, zero, zero)

    def tick(t, carry):
        state, tally = carry
        before = state[0].body
        state, _ = control_tick(state, command_at(commands, t, start, cfg), geo, cfg, unrolled)
        q = state[0]
        forward, lateral = in_heading_frame(q.body.x, q.body.y, start.cos_heading, start.sin_heading)
        contact = feet_on_ground(kinematics(q, geo).feet, geo).astype(jnp.float32)
        scored, starting = t >= lead, t == lead - 1
        boundary = scored & (jax.lax.rem(t - lead + 1, period) == 0)
        step = forward - tally.period_start
        first_step = jnp.where(t - lead + 1 == period, step, tally.first_step)
        # Differences from the first period's step: the variance without the cancellation of float32 raw moments.
        deviation = step - first_step
        add = lambda total, value: jnp.where(scored, total + value, total)
        tally = Tally(jnp.where(starting, forward, tally.start_forward), jnp.where(starting, lateral, tally.start_lateral),
                       jnp.where(starting, q.yaw, tally.start_yaw), add(tally.energy, muscle_energy(q.theta, geo)),
                       add(tally.height, body_height(q.body, geo)), add(tally.airborne, 1.0 - jnp.max(contact, axis=0, keepdims=True)),
                       add(tally.contact, leg_sum(contact)),
                       jnp.where(starting | boundary, forward, tally.period_start), first_step,
                       jnp.where(boundary, tally.period_sum + deviation, tally.period_sum),
                       jnp.where(boundary, tally.period_square + deviation**2, tally.period_square),
                       add(tally.path, (q.body.x - before.x) * jnp.cos(q.yaw) + (q.body.y - before.y) * jnp.sin(q.yaw)))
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
        "turn_rate": (q.yaw - tally.start_yaw) / cfg.duration_s,
        "path_speed": tally.path / cfg.duration_s,
        "energy": tally.energy,
        "height_mean": tally.height / ticks,
        "airborne_fraction": tally.airborne / ticks,
        "duty_factor": tally.contact / (ticks * float(geo.touches.sum())),
        "lowest_up": jnp.ones_like(zero),
        "highest_up": jnp.ones_like(zero),
        "fallen": zero,
        "righting_time": zero,
        "upright_after": jnp.ones_like(zero),
        "steadiness": steadiness,
    }
    return {**{name: value[0] for name, value in terms.items()}, "smoothness": controls.smoothness(tables)}


def terms_function(geo: Geometry, cfg: PointMassConfig):
    """Batched terms, sub-steps unrolled; their gradients from the same physics with its sub-steps in a loop.

    Differentiating the unrolled sub-steps makes XLA's compile time grow steeply with their number;
    the forward pass keeps them unrolled, which runs faster.
    """
    unrolled = functools.partial(scored_terms, geo=geo, cfg=cfg)
    looped = functools.partial(scored_terms, geo=geo, cfg=cfg, unrolled=False)
    terms = jax.custom_vjp(unrolled)
    terms.defvjp(lambda tables, start: (unrolled(tables, start), (tables, start)),
                 lambda inputs, g: jax.vjp(looped, *inputs)[1](g))
    return terms


def trajectory_records(table, start: Start, geo: Geometry, cfg: PointMassConfig):
    """Per-tick records of one candidate from ``start``: its points, joint angles, contacts and energies."""
    state = initial_state(geo.at_run_time(), sharding.runtime_values(start), (1,))
    return records_from(table, state, 0, cfg.simulated_ticks, start, geo, cfg)[1]


def records_from(table, state, first_tick, ticks: int, start: Start, geo: Geometry, cfg: PointMassConfig):
    """``ticks`` ticks of one candidate from ``state`` after ``first_tick`` ticks: the state after them and their
    per-tick records (``trajectory_records``)."""
    commands = commands_batch_last(table[None])
    geo, start = geo.at_run_time(), sharding.runtime_values(start)

    def tick(state, t):
        state, target = control_tick(state, command_at(commands, t, start, cfg), geo, cfg)
        q = state[0]
        return state, {"points": kinematics(q, geo), "joint_angles": q.theta, "heading": q.yaw[0, 0],
                       "muscle_energy": muscle_energy(q.theta, geo)[0, 0],
                       "mechanical_energy": mechanical_energy(state, target, geo, cfg)[0, 0]}

    return jax.lax.scan(tick, state, first_tick + jnp.arange(ticks))


class Compiled(NamedTuple):
    """What ``compiled`` makes once per start-free config."""

    geometry: Geometry
    terms: object
    jit_terms: object
    trajectory: object
    walk_start: object
    walk_part: object


@functools.lru_cache(maxsize=None)
def compiled(cfg: PointMassConfig):
    """A start-free config's geometry, terms (tables, start), their jit, the jitted trajectory (table, start), and a
    walk's jitted start state (start) and parts (table, state, first_tick, start; ``ticks`` static)."""
    geo = Geometry(cfg)
    in_one_pass = terms_function(geo, cfg)
    terms = lambda tables, start: batching.in_slices(lambda t: in_one_pass(t, start), tables, cfg.slice_candidates)
    part = lambda table, state, first_tick, start, ticks: records_from(table, state, first_tick, ticks, start, geo, cfg)
    return Compiled(geo, terms, jax.jit(terms), jax.jit(lambda table, start: trajectory_records(table, start, geo, cfg)),
                    jax.jit(lambda start: initial_state(geo.at_run_time(), sharding.runtime_values(start), (1,))),
                    jax.jit(part, static_argnames="ticks"))
