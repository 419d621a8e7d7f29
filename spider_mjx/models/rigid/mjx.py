"""The rigid spider in MuJoCo MJX (backend ``mjx``): ``jax.vmap`` over candidates of a ``lax.scan`` of ``mjx.step``.

On a GPU or the CPU, with MJX's own JAX physics (``mjx_impl='jax'``) or MuJoCo Warp's kernels called once per step
through JAX's FFI (``mjx_impl='warp'``, needs ``warp-lang``). The start (qpos, heading, phase) is an input of the
compiled programs (``Start``), so every start of one spider shares them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from spider_mjx.models.rigid.config import RigidConfig
from spider_mjx.models.rigid.mjcf import Layout, warp_capacity
from spider_mjx.models.rigid.simulators import Physics
from spider_mjx.models.rigid.terms import control_steps, motor_work, per_tick, readings, terms_from_start


def import_mjx():
    """MuJoCo MJX, imported when an MJX model is first built rather than with this module: it takes seconds, which
    the command line's help, its errors and every MuJoCo C run would otherwise wait for. Importing it prints a line
    to stdout when the optional NVIDIA Warp is not installed (the CPU install has none)."""
    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx
    return mjx


def warp_model(mj_model: mujoco.MjModel):
    """MJX's model on MuJoCo Warp, without its per-step warning that the solver used all its iterations (true at
    the MJCF's 4 for MuJoCo C and MJX alike: the iteration cap is a setting here, not an overflow)."""
    import warp

    from mujoco.mjx.third_party.mujoco_warp import OverflowType

    warp.config.log_level = warp.LOG_WARNING  # no banner and no line per compiled kernel module
    model = import_mjx().put_model(mj_model, impl="warp")
    quiet = model.opt._impl.replace(warn_overflow=int(OverflowType.ALL & ~OverflowType.ITERATIONS))
    return model.replace(opt=model.opt.replace(_impl=quiet))


class Start(NamedTuple):
    """A config's start (its qpos, the heading's cosine and sine, the phase in ticks) passed to the compiled MJX
    evaluation and replays rather than folded into them, so that every start of one spider (another pose, or the
    validation's turned, raised and phase-shifted ones) shares one compiled program."""

    qpos: jax.Array  # (nq,) float32: ``start_qpos``
    cos_heading: jax.Array
    sin_heading: jax.Array
    phase_ticks: jax.Array  # int32


def start_of(layout: Layout, cfg: RigidConfig) -> Start:
    cos, sin = cfg.heading_cos_sin
    return Start(np.asarray(layout.start, np.float32), np.float32(cos), np.float32(sin), np.int32(cfg.phase_ticks))


def without_start(cfg: RigidConfig) -> RigidConfig:
    """The config every start of ``cfg`` (its pose, heading, raise and phase) shares its compiled MJX functions
    with."""
    return dataclasses.replace(cfg, start_pose="upright", start_pose_seed=0, start_heading_rad=0.0, start_raise_m=0.0,
                               phase_offset_s=0.0)


def model_and_initial_data(mjx, mj_model: mujoco.MjModel, impl: str):
    """MJX's model of ``mj_model`` on ``impl`` (jax or warp) and ``initial_data(batch, start)``: the data a candidate
    starts from."""
    if impl == "warp":
        model = warp_model(mj_model)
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
    return model, initial_data


@functools.lru_cache(maxsize=None)
def mjx_functions(config: RigidConfig) -> dict:
    """The MJX evaluation and replays of ``config``'s spider, each taking the ``Start`` after the tables; the
    config's own start fields are not read (``without_start``)."""
    physics = Physics.of(config)
    mj_model, layout, dt, substeps = physics.mj_model, physics.layout, physics.dt, physics.substeps
    mjx = import_mjx()
    model, initial_data = model_and_initial_data(mjx, mj_model, config.mjx_impl)

    def physics_step(d, u):
        return mjx.step(model, d.replace(ctrl=u))

    def commands(table, start):
        return control_steps(table, layout, config, substeps, start.phase_ticks, jnp)

    def simulate_from(data, commands):
        """The data after ``commands`` from ``data``, and qpos and every sensor at every physics step (a walk's part)."""
        def record(d, u):
            d = physics_step(d, u)
            return d, (d.qpos, d.sensordata)

        return jax.lax.scan(record, data, commands)

    def simulate(table, start):
        """qpos and every sensor at every physics step of one candidate (replays)."""
        return simulate_from(initial_data(1, start), commands(table, start))[1]

    def tick_records(table, data0, start):
        """The per-tick records of one candidate from only what the terms read at each physics step (15 readings
        and the motors' work), not every sensor: a candidate's memory does not grow with what is not scored."""

        def read(d, u):
            d = physics_step(d, u)
            return d, {**readings(d.sensordata, layout), "work": motor_work(d.sensordata, layout, dt, jnp)}

        steps = jax.lax.scan(read, data0, commands(table, start), unroll=config.scan_unroll)[1]
        work = steps.pop("work")
        return per_tick(steps, work, substeps)

    def terms(tables, start):
        data0 = initial_data(tables.shape[0], start)
        heading = (start.cos_heading, start.sin_heading)
        return jax.vmap(lambda table: terms_from_start(tick_records(table, data0, start), table, start.qpos, heading,
                                                       layout, config, jnp))(tables)

    return {"terms": terms, "jit_terms": jax.jit(terms), "physics_steps": jax.jit(simulate),
            "batch_physics_steps": jax.jit(jax.vmap(simulate, in_axes=(0, None))),
            "walk_start": lambda start: initial_data(1, start), "commands": jax.jit(commands),
            "simulate_from": jax.jit(simulate_from)}



class Mjx:
    """The ``mjx`` simulator: one config's compiled MJX functions (shared by every start of its spider) and its
    start."""

    def __init__(self, physics: Physics):
        self.physics = physics
        self.functions = mjx_functions(without_start(physics.config))
        self.start = start_of(physics.layout, physics.config)

    def terms(self, tables) -> dict:
        return self.functions["terms"](tables, self.start)

    def evaluate(self, tables) -> dict:
        return self.functions["jit_terms"](jnp.asarray(tables), self.start)

    def physics_steps(self, tables) -> tuple[np.ndarray, np.ndarray]:
        steps = self.functions["batch_physics_steps"](jnp.asarray(tables), self.start)
        return tuple(np.asarray(a) for a in jax.device_get(steps))

    def replay(self, table) -> tuple[np.ndarray, np.ndarray]:
        steps = self.functions["physics_steps"](jnp.asarray(table), self.start)
        return tuple(np.asarray(a) for a in jax.device_get(steps))

    def continued(self, table, first_step: int, steps: int, state) -> tuple[np.ndarray, np.ndarray, object]:
        """MJX's data carried on the device from part to part."""
        data = self.functions["walk_start"](self.start) if state is None else state
        commands = self.functions["commands"](jnp.asarray(table), self.start)[first_step : first_step + steps]
        data, steps_read = self.functions["simulate_from"](data, commands)
        qpos, sensors = (np.asarray(a) for a in jax.device_get(steps_read))
        return qpos, sensors, data

    def batch_input(self, tables):
        return jnp.asarray(tables)
