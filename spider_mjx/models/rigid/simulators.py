"""The rigid spider's simulators behind one protocol (``Simulator``), and what they all simulate (``Physics``).

Each simulator scores a batch of control tables (``terms``, jittable; ``evaluate``, called eagerly) and records qpos
and every sensor at every physics step (``physics_steps``, ``replay``), from the same MJCF, start and commands
(``Physics``), so that their terms are the same definitions of the same sensor readings (``rigid.terms``):

* ``MujocoC`` (backend ``mujoco``): MuJoCo C through ``mujoco.rollout`` on all CPU threads;
* ``Warp`` (backend ``warp``): the whole evaluation inside MuJoCo Warp (``warp_rollout``: commands written and terms
  summed by Warp kernels, one CUDA graph per control tick on a GPU; needs ``warp-lang``; flat ground);
* ``rigid.mjx.Mjx`` (backend ``mjx``): ``jax.vmap`` over candidates of a ``lax.scan`` of ``mjx.step``.

``MujocoC`` and ``Warp`` run outside JAX and reach a jitted caller through ``jax.pure_callback``.
"""

from __future__ import annotations

import atexit
import dataclasses
import os
import threading
from typing import Protocol

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from spider_mjx.models.contract import TERM_NAMES
from spider_mjx.models.rigid.config import CONTACT_TOLERANCE_M, RigidConfig
from spider_mjx.models.rigid.mjcf import Layout, load_mj_model, warp_capacity
from spider_mjx.models.rigid.terms import control_steps, terms_from_records, tick_records
from spider_mjx.objective import UPRIGHT_MIN


@dataclasses.dataclass(frozen=True, eq=False)
class Physics:
    """One config's compiled MJCF and what is looked up in it: what every simulator of that config simulates."""

    config: RigidConfig
    mj_model: mujoco.MjModel
    layout: Layout
    dt: float
    """The physics timestep (s)."""
    substeps: int
    """Physics steps per control tick."""

    @classmethod
    def of(cls, config: RigidConfig) -> Physics:
        mj_model = load_mj_model(config)
        dt = float(mj_model.opt.timestep)
        return cls(config, mj_model, Layout(mj_model, config), dt, int(round(config.tick_s / dt)))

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
        return control_steps(np.asarray(tables, np.float64), self.layout, self.config, self.substeps,
                             self.config.phase_ticks, np)


class Simulator(Protocol):
    """How one backend simulates and scores the candidates of a ``Physics``; tables are checked before they come."""

    def terms(self, tables) -> dict:
        """Pure, jittable: (B, 16, 4) tables -> dict of (B,) terms (``contract.TERM_NAMES``)."""

    def evaluate(self, tables) -> dict:
        """The terms of a batch, called outside any jit."""

    def physics_steps(self, tables) -> tuple[np.ndarray, np.ndarray]:
        """qpos (B, steps, nq) and every sensor (B, steps, nsensor) at every physics step of a batch."""

    def replay(self, table) -> tuple[np.ndarray, np.ndarray]:
        """qpos (steps, nq) and every sensor (steps, nsensor) at every physics step of one table."""

    def continued(self, table, first_step: int, steps: int, state) -> tuple[np.ndarray, np.ndarray, object]:
        """``replay``'s qpos and sensors of the ``steps`` physics steps after ``first_step`` of one table, simulated
        from ``state`` (the state this method returned after ``first_step`` steps; None at the start), and the state
        after them."""

    def batch_input(self, tables):
        """A batch as this simulator reads it (a device array for JAX, host arrays otherwise)."""


class HostSimulator:
    """The part of a simulator outside JAX that does not depend on which: its subclasses give ``host_terms`` and
    ``physics_steps``."""

    def __init__(self, physics: Physics):
        self.physics = physics
        # XLA may run independent host callbacks at once: what a subclass makes at its first use is made once.
        self.lock = threading.Lock()

    def terms(self, tables):
        shapes = {k: jax.ShapeDtypeStruct((tables.shape[0],), jnp.float32) for k in TERM_NAMES}
        return jax.pure_callback(self.host_terms, shapes, tables, vmap_method="sequential")

    def evaluate(self, tables) -> dict:
        return self.host_terms(np.asarray(tables))

    def replay(self, table) -> tuple[np.ndarray, np.ndarray]:
        return tuple(a[0] for a in self.physics_steps(np.asarray(table)[None]))

    def continued(self, table, first_step: int, steps: int, state) -> tuple[np.ndarray, np.ndarray, object]:
        """Without a state to start from: the table replayed from the start, the asked steps kept (a walk of many parts
        costs the square of its length; ``MujocoC`` overrides it)."""
        qpos, sensors = self.replay(table)
        return qpos[first_step : first_step + steps], sensors[first_step : first_step + steps], None

    def batch_input(self, tables):
        return np.asarray(tables)


class MujocoC(HostSimulator):
    """MuJoCo C through ``mujoco.rollout``: one thread pool and its ``MjData`` per simulator, made at the first
    rollout (``threads`` of the config, or every CPU)."""

    def __init__(self, physics: Physics):
        super().__init__(physics)
        self._pool = None
        self._walk_data = None

    def rollout(self, tables: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """FULLPHYSICS states and sensor data at every physics step of a batch (float64)."""
        physics = self.physics
        ctrl = physics.actuator_controls(tables)
        with self.lock:
            if self._pool is None:
                threads = physics.config.threads or os.cpu_count() or 1
                self._pool = mj_rollout.Rollout(nthread=threads)
                self._datas = [mujoco.MjData(physics.mj_model) for _ in range(threads)]
                self._state0 = physics.initial_state()
                atexit.register(self._pool.close)
            return self._pool.rollout(physics.mj_model, self._datas, np.tile(self._state0, (ctrl.shape[0], 1)), ctrl)

    def physics_steps(self, tables) -> tuple[np.ndarray, np.ndarray]:
        states, sensors = self.rollout(tables)
        return states[:, :, 1 : 1 + self.physics.mj_model.nq], sensors  # FULLPHYSICS state: time, qpos, qvel, ...

    def continued(self, table, first_step: int, steps: int, state) -> tuple[np.ndarray, np.ndarray, object]:
        """One ``mujoco.rollout`` of the part from the FULLPHYSICS state and the solver's warm start where the last
        part stopped (so parts are one rollout's steps)."""
        physics = self.physics
        ctrl = physics.actuator_controls(np.asarray(table)[None])[:, first_step : first_step + steps]
        with self.lock:
            if self._walk_data is None:
                self._walk_data = mujoco.MjData(physics.mj_model)
            start, warm = (physics.initial_state(), None) if state is None else state
            states, sensors = mj_rollout.rollout(physics.mj_model, self._walk_data, start[None], ctrl,
                                                 initial_warmstart=None if warm is None else warm[None])
            after = (states[0, -1].copy(), self._walk_data.qacc_warmstart.copy())
        return states[0, :, 1 : 1 + physics.mj_model.nq], sensors[0], after

    def host_terms(self, tables) -> dict:
        physics = self.physics
        tables = np.asarray(tables, np.float32)
        states, sensors = self.rollout(tables)
        records = tick_records(sensors, physics.substeps, physics.layout, physics.dt, np)
        terms = terms_from_records(records, tables, physics.layout, physics.config, np)
        # MuJoCo C resets a diverging simulation (time jumps back to 0) instead of returning NaN:
        # such candidates, and any with non-finite readings, are reported as NaN.
        expected = (np.arange(states.shape[1]) + 1) * physics.dt
        reset = ~np.all(np.abs(states[:, :, 0] - expected) < 0.5 * physics.dt, axis=1)
        bad = reset | ~np.all(np.isfinite(sensors), axis=(1, 2))
        return {k: np.where(bad, np.nan, v).astype(np.float32) for k, v in terms.items()}


class Warp(HostSimulator):
    """The whole evaluation in MuJoCo Warp: a ``warp_rollout.WarpRollout``, made at the first use (it allocates on
    the Warp device)."""

    def __init__(self, physics: Physics):
        super().__init__(physics)
        self._rollout = None

    def rollout(self):
        """This simulator's ``warp_rollout.WarpRollout``."""
        with self.lock:
            if self._rollout is None:
                # Its kernels need NVIDIA Warp when it is imported: the one module imported where it is first used.
                from spider_mjx.models.rigid import warp_rollout

                scoring = warp_rollout.Scoring(**warp_scoring(self.physics))
                self._rollout = warp_rollout.WarpRollout(self.physics.mj_model, scoring,
                                                         *warp_capacity(self.physics.mj_model))
            return self._rollout

    def physics_steps(self, tables) -> tuple[np.ndarray, np.ndarray]:
        return self.rollout().physics_steps(tables)

    def host_terms(self, tables) -> dict:
        return self.rollout().terms(np.asarray(tables, np.float32))


def warp_scoring(physics: Physics) -> dict:
    """The fields of ``warp_rollout.Scoring``: what its kernels score a candidate with (sensor addresses, sizes, the
    window)."""
    mj_model, layout, cfg = physics.mj_model, physics.layout, physics.config
    address = np.arange(mj_model.nsensordata)
    return dict(
        substeps=physics.substeps, dt_s=physics.dt, window=cfg,
        ticks_per_value=cfg.ticks_per_value, values_per_cycle=cfg.values_per_cycle, period_ticks=cfg.period_ticks,
        posture=cfg.posture,
        body_pos=layout.body_pos.start, body_quat=layout.body_quat.start,
        foot_z=tuple(int(a) for a in address[layout.foot_z]), present=tuple(bool(p) for p in layout.present),
        torque=tuple(int(a) for a in address[layout.torque]),
        rate=tuple(int(a) for a in address[layout.rate]), motor_of_actuator=tuple(int(i) for i in layout.motor_of_actuator),
        foot_down_m=layout.foot_radius + CONTACT_TOLERANCE_M, body_down_m=layout.body_radius + CONTACT_TOLERANCE_M,
        upright_min=float(UPRIGHT_MIN), start_qpos=tuple(float(q) for q in layout.start))
