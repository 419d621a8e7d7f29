"""The rigid spider's evaluation kept inside MuJoCo Warp: the kernels of the ``warp`` simulator (``simulators.Warp``).

MuJoCo Warp (vendored in ``mujoco-mjx``, run by NVIDIA Warp, the ``warp-lang`` package) holds one world per
candidate. An evaluation of a batch copies its tables in once and the terms out once; everything between stays on
the Warp device:

* every control tick, a kernel writes each world's commands into ``ctrl`` from its table and the tick number, which
  it reads from a device counter (zero while settling, or with ``posture`` each row's angle over the settle phase;
  then each table value held ``ticks_per_value`` ticks, as ``rigid.terms.control_steps``);
* MuJoCo Warp then steps the physics ``substeps`` times, a kernel adding each step's motor work to the energy;
* a kernel folds the tick's sensor readings into per-candidate running sums (``SUM_COLUMNS`` numbers and the forward
  position at the end of each scored control period), and another advances the counter.

On a CUDA device one tick is captured once per batch size as a CUDA graph (Warp's solver then stops iterating as soon
as every world has converged, through a conditional node) and launched for every tick; on the CPU the same kernels
run as they are launched. ``terms`` turns the sums into ``contract.TERM_NAMES`` with the definitions of
``rigid.terms`` (flat ground only); ``physics_steps`` records qpos and every sensor at every physics step instead, for
replays and for checking the sums against ``rigid.terms_from_records``.
"""

from __future__ import annotations

import dataclasses
import threading

import mujoco
import numpy as np
import warp as wp

from spider_mjx import controls
from spider_mjx.models.contract import ScoredWindow, period_spread, quaternion_yaw

import mujoco.mjx.third_party.mujoco_warp as mjw

wp.config.log_level = wp.LOG_WARNING  # no banner and no line per compiled kernel module
wp.config.quiet = True

# Columns of the per-candidate running sums.
(START_FORWARD, START_LATERAL, LAST_YAW, TURN, LOWEST_UP, HIGHEST_UP, FIRST_UPRIGHT, UPRIGHT_TICKS, ENERGY,
 HEIGHT_SUM, AIRBORNE_TICKS, FOOT_CONTACTS, LAST_FORWARD, LAST_LATERAL, NOT_FINITE, LAST_X, LAST_Y, PATH) = range(18)
SUM_COLUMNS = 18


@dataclasses.dataclass(frozen=True)
class Scoring:
    """What the kernels need of the spider and its window (``rigid.mjcf.Layout`` and ``RigidConfig``), as plain numbers."""

    substeps: int
    dt_s: float
    window: ScoredWindow
    ticks_per_value: int
    values_per_cycle: int
    period_ticks: int
    posture: bool
    """Each table row starts with a posture angle, commanded at angle / settle_s while settling."""
    body_pos: int
    """Sensor address of the cephalothorax's x (y and z follow)."""
    body_quat: int
    foot_z: tuple[int, ...]
    present: tuple[bool, ...]
    torque: tuple[int, ...]
    rate: tuple[int, ...]
    motor_of_actuator: tuple[int, ...]
    foot_down_m: float
    """A foot is on the ground when its tip's sensor height is at most this (radius + tolerance)."""
    body_down_m: float
    upright_min: float
    start_qpos: tuple[float, ...]


@wp.kernel
def _write_ctrl(tick: wp.array(dtype=int), settle_ticks: int, phase_ticks: int, ticks_per_value: int, posture: int,
                settle_s: float, tables: wp.array3d(dtype=float), ctrl: wp.array2d(dtype=float)):
    world, actuator = wp.tid()
    t = tick[0]
    value = float(0.0)
    if t >= settle_ticks:
        column = posture + ((t - settle_ticks + phase_ticks) // ticks_per_value) % (tables.shape[2] - posture)
        value = tables[world, actuator, column]
    elif posture == 1:
        value = tables[world, actuator, 0] / settle_s
    ctrl[world, actuator] = value


@wp.kernel
def _add_work(tick: wp.array(dtype=int), lead_ticks: int, dt: float, sensordata: wp.array2d(dtype=float),
              torque: wp.array(dtype=int), rate: wp.array(dtype=int), sums: wp.array2d(dtype=float)):
    world = wp.tid()
    if tick[0] < lead_ticks:
        return
    work = float(0.0)
    for k in range(torque.shape[0]):
        work += wp.abs(sensordata[world, torque[k]] * sensordata[world, rate[k]])
    sums[world, ENERGY] = sums[world, ENERGY] + work * dt


@wp.kernel
def _score_tick(tick: wp.array(dtype=int), lead_ticks: int, cos_heading: float, sin_heading: float,
                body_pos: int, body_quat: int, foot_z: wp.array(dtype=int), present: wp.array(dtype=int),
                foot_down: float, body_down: float, upright_min: float, period_ticks: int,
                sensordata: wp.array2d(dtype=float), sums: wp.array2d(dtype=float),
                period_forward: wp.array2d(dtype=float)):
    world = wp.tid()
    t = tick[0]
    if t < lead_ticks - 1:
        return
    x, y, z = sensordata[world, body_pos], sensordata[world, body_pos + 1], sensordata[world, body_pos + 2]
    qw, qx = sensordata[world, body_quat], sensordata[world, body_quat + 1]
    qy, qz = sensordata[world, body_quat + 2], sensordata[world, body_quat + 3]
    if not wp.isfinite(x + y + z + qw + qx + qy + qz + sums[world, ENERGY]):
        sums[world, NOT_FINITE] = 1.0
    forward = x * cos_heading + y * sin_heading
    lateral = y * cos_heading - x * sin_heading
    yaw = wp.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    if t == lead_ticks - 1:  # the window's start
        sums[world, START_FORWARD] = forward
        sums[world, START_LATERAL] = lateral
        sums[world, LAST_YAW] = yaw
        sums[world, LAST_X] = x
        sums[world, LAST_Y] = y
        return
    scored = t - lead_ticks
    turn = yaw - sums[world, LAST_YAW]
    sums[world, TURN] = sums[world, TURN] + wp.atan2(wp.sin(turn), wp.cos(turn))
    sums[world, LAST_YAW] = yaw
    # Along the body's heading: the start heading turned by the yaw turned since the window began (rigid.terms).
    cos_turn, sin_turn = wp.cos(sums[world, TURN]), wp.sin(sums[world, TURN])
    along_x = cos_heading * cos_turn - sin_heading * sin_turn
    along_y = sin_heading * cos_turn + cos_heading * sin_turn
    sums[world, PATH] = sums[world, PATH] + (x - sums[world, LAST_X]) * along_x + (y - sums[world, LAST_Y]) * along_y
    sums[world, LAST_X] = x
    sums[world, LAST_Y] = y
    up = 1.0 - 2.0 * (qx * qx + qy * qy)
    sums[world, LOWEST_UP] = wp.min(sums[world, LOWEST_UP], up)
    sums[world, HIGHEST_UP] = wp.max(sums[world, HIGHEST_UP], up)
    if up >= upright_min:
        sums[world, UPRIGHT_TICKS] = sums[world, UPRIGHT_TICKS] + 1.0
        if sums[world, FIRST_UPRIGHT] < 0.0:
            sums[world, FIRST_UPRIGHT] = float(scored)
    feet = int(0)
    for j in range(foot_z.shape[0]):
        if present[j] != 0 and sensordata[world, foot_z[j]] <= foot_down:
            feet += 1
    sums[world, FOOT_CONTACTS] = sums[world, FOOT_CONTACTS] + float(feet)
    if feet == 0 and z > body_down:
        sums[world, AIRBORNE_TICKS] = sums[world, AIRBORNE_TICKS] + 1.0
    sums[world, HEIGHT_SUM] = sums[world, HEIGHT_SUM] + z
    sums[world, LAST_FORWARD] = forward
    sums[world, LAST_LATERAL] = lateral
    period = (scored + 1) // period_ticks
    if (scored + 1) % period_ticks == 0 and period <= period_forward.shape[1]:
        period_forward[world, period - 1] = forward


@wp.kernel
def _advance(tick: wp.array(dtype=int)):
    tick[0] = tick[0] + 1


@wp.kernel
def _record(step: int, qpos: wp.array2d(dtype=float), sensordata: wp.array2d(dtype=float),
            qpos_out: wp.array3d(dtype=float), sensors_out: wp.array3d(dtype=float)):
    world = wp.tid()
    for i in range(qpos.shape[1]):
        qpos_out[world, step, i] = qpos[world, i]
    for i in range(sensordata.shape[1]):
        sensors_out[world, step, i] = sensordata[world, i]


class _Batch:
    """MuJoCo Warp's data for one batch size and the buffers and graph of its evaluations."""

    def __init__(self, rollout: WarpRollout, batch: int):
        s, device = rollout.scoring, rollout.device
        self.size = batch
        with wp.ScopedDevice(device):
            self.data = mjw.make_data(rollout.mj_model, nworld=batch, naconmax=batch * rollout.contacts,
                                      njmax=rollout.constraint_rows)
            self.tables = wp.zeros((batch, len(s.torque), int(s.posture) + s.values_per_cycle), dtype=float)
            self.tick = wp.zeros(1, dtype=int)
            self.sums = wp.zeros((batch, SUM_COLUMNS), dtype=float)
            self.period_forward = wp.zeros((batch, max(s.window.scored_periods(s.period_ticks), 1)), dtype=float)
            self.start = wp.array(np.tile(np.asarray(s.start_qpos, np.float32), (batch, 1)), dtype=float)
        self.graph = None
        self.step_graph = None

    def reset(self, rollout: WarpRollout, tables: np.ndarray) -> None:
        """Every world at the start, the tick counter at 0, the sums at their initial values, ``tables`` copied in."""
        s = rollout.scoring
        mjw.reset_data(rollout.model, self.data)
        wp.copy(self.data.qpos, self.start)
        self.tables.assign(np.ascontiguousarray(tables[:, list(s.motor_of_actuator), :], np.float32))
        self.tick.zero_()
        sums = np.zeros((self.size, SUM_COLUMNS), np.float32)
        sums[:, LOWEST_UP], sums[:, HIGHEST_UP], sums[:, FIRST_UPRIGHT] = 2.0, -2.0, -1.0
        if s.window.lead_ticks == 0:  # the window starts at the start pose
            sums[:, START_FORWARD], sums[:, START_LATERAL] = s.window.heading_frame(s.start_qpos[0], s.start_qpos[1])
            sums[:, LAST_YAW] = quaternion_yaw(np.asarray(s.start_qpos[3:7]))
        self.sums.assign(sums)
        self.period_forward.zero_()


class WarpRollout:
    """Terms (``terms``) and physics-step records (``physics_steps``) of batches of control tables in MuJoCo Warp."""

    def __init__(self, mj_model: mujoco.MjModel, scoring: Scoring, contacts: int, constraint_rows: int,
                 device: str | None = None):
        self.mj_model, self.scoring = mj_model, scoring
        self.contacts, self.constraint_rows = contacts, constraint_rows
        self.device = wp.get_device(device) if device else wp.get_preferred_device()
        with wp.ScopedDevice(self.device):
            self.model = mjw.put_model(mj_model)
            # No line per step that the solver used all its (line-search) iterations: the caps are settings, not overflows.
            self.model.opt.warn_overflow = int(mjw.OverflowType.ALL & ~mjw.OverflowType.ITERATIONS & ~mjw.OverflowType.LS_ITERATIONS)
            self.foot_z = wp.array(np.asarray(scoring.foot_z, np.int32), dtype=int)
            self.present = wp.array(np.asarray(scoring.present, np.int32), dtype=int)
            self.torque = wp.array(np.asarray(scoring.torque, np.int32), dtype=int)
            self.rate = wp.array(np.asarray(scoring.rate, np.int32), dtype=int)
        self.use_graphs = self.device.is_cuda
        """Launch each tick as one captured CUDA graph (a profile of the kernels one by one turns it off)."""
        self._batches: dict[int, _Batch] = {}
        self._lock = threading.Lock()  # XLA may call a host callback from several threads at once

    # -- one tick ----------------------------------------------------------------------------------------------
    def _tick(self, b: _Batch, score: bool = True, record=None) -> None:
        s, w = self.scoring, self.scoring.window
        wp.launch(_write_ctrl, dim=(b.size, len(s.torque)),
                  inputs=[b.tick, w.settle_ticks, w.phase_ticks, s.ticks_per_value, int(s.posture), float(w.settle_s),
                          b.tables, b.data.ctrl])
        for sub in range(s.substeps):
            mjw.step(self.model, b.data)
            if score:
                wp.launch(_add_work, dim=b.size, inputs=[b.tick, w.lead_ticks, s.dt_s, b.data.sensordata, self.torque,
                                                         self.rate, b.sums])
            if record is not None:
                step = record[0] * s.substeps + sub
                wp.launch(_record, dim=b.size, inputs=[step, b.data.qpos, b.data.sensordata, record[1], record[2]])
        if score:
            wp.launch(_score_tick, dim=b.size,
                      inputs=[b.tick, w.lead_ticks, *w.heading_cos_sin,
                              s.body_pos, s.body_quat, self.foot_z, self.present, s.foot_down_m, s.body_down_m,
                              s.upright_min, s.period_ticks, b.data.sensordata, b.sums, b.period_forward])
        wp.launch(_advance, dim=1, inputs=[b.tick])

    def _batch(self, size: int) -> _Batch:
        if size not in self._batches:
            if len(self._batches) >= 2:  # a run uses one or two batch sizes (its chains, its validation)
                self._batches.pop(next(iter(self._batches)))
            self._batches[size] = _Batch(self, size)
        return self._batches[size]

    def _run_ticks(self, b: _Batch, tables: np.ndarray) -> None:
        """Every tick of an evaluation of ``tables`` from the start: one CUDA graph launch each on a GPU (captured
        at a batch size's first evaluation), the kernels one by one on the CPU."""
        if self.use_graphs and b.graph is None:
            b.reset(self, tables)
            self._tick(b)  # loads every kernel module, which a capture cannot
            with wp.ScopedCapture(self.device) as capture:
                self._tick(b)
            b.graph = capture.graph
        b.reset(self, tables)
        for _ in range(self.scoring.window.simulated_ticks):
            if self.use_graphs:
                wp.capture_launch(b.graph)
            else:
                self._tick(b)

    # -- what the rigid spider calls ---------------------------------------------------------------------------
    def sums(self, tables: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(B, SUM_COLUMNS) running sums and (B, periods) forward positions at the scored periods' ends."""
        tables = np.asarray(tables, np.float32)
        with self._lock, wp.ScopedDevice(self.device):
            b = self._batch(len(tables))
            self._run_ticks(b, tables)
            return b.sums.numpy(), b.period_forward.numpy()

    def terms(self, tables: np.ndarray) -> dict:
        """(B, 16, 4) tables -> dict of (B,) float32 terms (``contract.TERM_NAMES``); NaN where the physics did not
        stay finite."""
        tables = np.asarray(tables, np.float32)
        sums, period_forward = self.sums(tables)
        w, s = self.scoring.window, self.scoring
        ticks = w.score_ticks
        periods = w.scored_periods(s.period_ticks)
        lowest = sums[:, LOWEST_UP]
        first = sums[:, FIRST_UPRIGHT]
        righted = first >= 0
        terms = {
            "forward_velocity": (sums[:, LAST_FORWARD] - sums[:, START_FORWARD]) / w.duration_s,
            "lateral_drift": sums[:, LAST_LATERAL] - sums[:, START_LATERAL],
            "heading_change": sums[:, TURN],
            "turn_rate": sums[:, TURN] / w.duration_s,
            "path_speed": sums[:, PATH] / w.duration_s,
            "lowest_up": lowest,
            "highest_up": sums[:, HIGHEST_UP],
            "fallen": (lowest < s.upright_min).astype(np.float32),
            # period_forward holds one forward position per period: a "period" of one entry.
            "steadiness": period_spread(period_forward, sums[:, START_FORWARD], periods, 1, np),
            "energy": sums[:, ENERGY],
            "smoothness": controls.smoothness(tables[..., int(s.posture):], np),
            "height_mean": sums[:, HEIGHT_SUM] / ticks,
            "airborne_fraction": sums[:, AIRBORNE_TICKS] / ticks,
            "duty_factor": sums[:, FOOT_CONTACTS] / (ticks * float(sum(s.present))),
            "righting_time": np.where(righted, (first + 1) * w.tick_s, w.duration_s),
            "upright_after": np.where(righted, sums[:, UPRIGHT_TICKS] / np.maximum(ticks - first, 1), 0.0),
        }
        bad = sums[:, NOT_FINITE] > 0
        return {k: np.where(bad, np.nan, v).astype(np.float32) for k, v in terms.items()}

    def bare_steps(self, batch: int, steps: int) -> None:
        """``steps`` physics steps of ``batch`` worlds from the start with no commands, reading or scoring: MuJoCo
        Warp's own speed on this spider (one graph of a single step, launched ``steps`` times, on a GPU)."""
        with self._lock, wp.ScopedDevice(self.device):
            b = self._batch(batch)
            b.reset(self, np.zeros((batch, len(self.scoring.torque), self.scoring.values_per_cycle), np.float32))
            if b.step_graph is None and self.use_graphs:
                mjw.step(self.model, b.data)
                with wp.ScopedCapture(self.device) as capture:
                    mjw.step(self.model, b.data)
                b.step_graph = capture.graph
            for _ in range(steps):
                if self.use_graphs:
                    wp.capture_launch(b.step_graph)
                else:
                    mjw.step(self.model, b.data)
            wp.synchronize_device(self.device)

    def physics_steps(self, tables: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """qpos (B, steps, nq) and every sensor (B, steps, nsensor) at every physics step (float32)."""
        tables = np.asarray(tables, np.float32)
        s = self.scoring
        steps = s.window.simulated_ticks * s.substeps
        with self._lock, wp.ScopedDevice(self.device):
            b = self._batch(len(tables))
            b.reset(self, tables)
            qpos = wp.zeros((b.size, steps, self.mj_model.nq), dtype=float)
            sensors = wp.zeros((b.size, steps, self.mj_model.nsensordata), dtype=float)
            for tick in range(s.window.simulated_ticks):
                self._tick(b, score=False, record=(tick, qpos, sensors))
            return qpos.numpy(), sensors.numpy()
