"""The rigid spider itself (``RigidSpider``, the model contract of Experiment II), its presets and capabilities."""

from __future__ import annotations

import dataclasses

import numpy as np

from spider_mjx.models.contract import (START_POSES, Capabilities, Continuation, Trajectory, check_controls,
                                        settings_from_json)
from spider_mjx.models.rigid.config import (BACKENDS, LEGS, MOTOR_NAMES, NO_HELD_LEGS, ROOT_BODY, RigidConfig,
                                            default_backend, present_names)
from spider_mjx.models.rigid.drawing import drawing, leg_points
from spider_mjx.models.rigid.gaits import random_stepping
from spider_mjx.models.rigid.mjx import Mjx
from spider_mjx.models.rigid.simulators import MujocoC, Physics, Simulator, Warp
from spider_mjx.models.rigid.terms import feet_down, tick_records
from spider_mjx.objective import Weights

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
DEFAULT_START = "stepping"
"""Where the chains start unless --start says otherwise: random stepping gaits, from which the search finds faster
gaits than from random tables, and on one GPU a walk (docs/results.md); ``uniform`` is the paper's start."""


CAPABILITIES = Capabilities(
    noun="rigid spider", settings=RigidConfig, simulators=BACKENDS, differentiable=False, start_poses=START_POSES,
    posture=True, leg_losses=("amputated", "limp"),
    missing={"held": NO_HELD_LEGS,
             "gradients": "MuJoCo C has none, and MJX's constraint solver blocks reverse mode (a while_loop; with "
                          "one iteration its line search returns NaN gradients)"})
"""Experiment II: MJX, MuJoCo C or MuJoCo Warp; any start pose; no gradients through its contacts."""



SIMULATORS: dict[str, type] = {"mjx": Mjx, "mujoco": MujocoC, "warp": Warp}
"""The simulator of each backend (``BACKENDS``)."""


class RigidSpider:
    """The Experiment II model; see the package docstring."""

    name = "rigid"
    presets = PRESETS
    default_preset = DEFAULT_PRESET
    default_controls = DEFAULT_CONTROLS
    default_start = DEFAULT_START
    capabilities = CAPABILITIES

    def __init__(self, config: RigidConfig):
        backend = default_backend() if config.backend == "auto" else config.backend
        self.config = dataclasses.replace(config, backend=backend)
        self.backend = backend
        self.physics = Physics.of(self.config)
        self.mj_model, self.layout = self.physics.mj_model, self.physics.layout
        self.dt, self.substeps = self.physics.dt, self.physics.substeps
        self.control_shape = (len(MOTOR_NAMES), int(config.posture) + config.values_per_cycle)
        self.posture_limit_rad = min(config.hip_limits_rad) if config.posture else None
        """The largest posture angle of a control table's first column, the narrower hip range (None: the tables
        have no posture)."""
        self.period_ticks = config.period_ticks
        # Gaits found in MJX or MuJoCo Warp are checked against MuJoCo C.
        self.reference_simulator = {"backend": "mujoco"} if backend != "mujoco" else {}
        # Every motor shares one symmetric range in the MJCF: the annealer's scalar bounds.
        self.control_low = float(self.layout.ctrl_low.min())
        self.control_high = float(self.layout.ctrl_high.max())
        if not (np.all(self.layout.ctrl_low == self.control_low) and np.all(self.layout.ctrl_high == self.control_high)):
            raise ValueError("every motor of the MJCF must share one control range.")
        hips = self.mj_model.jnt_range[self.mj_model.actuator_trnid[:, 0]]
        if not np.allclose(np.abs(hips), np.tile(config.hip_limits_rad, LEGS.count)[:, None]):
            raise ValueError("every motor's joint in the MJCF must have the range of its hip axis (hip_limits_rad).")
        sphere = self.mj_model.geom(ROOT_BODY).size[0]
        self.body_length_m = float(2 * sphere)
        self.total_mass_kg = float(self.mj_model.body_subtreemass[self.mj_model.body(ROOT_BODY).id])
        self.legs = LEGS
        self.term_scales = {
            "energy": config.reference_power_w * config.duration_s,
            "forward_velocity": self.body_length_m,
            "smoothness": float(self.control_shape[0] * self.control_high),
            "lateral_drift": self.body_length_m,
            "heading_change": 1.0,
            "steadiness": self.body_length_m,
            "righting_time": config.duration_s,
        }
        self.drawing = drawing(self.mj_model, self.config)
        self.simulator: Simulator = SIMULATORS[backend](self.physics)

    def stepping_gaits(self, key, count: int) -> np.ndarray:
        """(count, 16, V) hip-rate tables of random stepping gaits (``gaits.random_stepping``) drawn with ``key``,
        after a posture column of zeros (the rest pose) where the tables have one."""
        tables = random_stepping(key, count, self.control_low, self.control_high, self.config.values_per_cycle)
        if self.posture_limit_rad is None:
            return tables
        return np.concatenate([np.zeros(tables.shape[:-1] + (1,), np.float32), tables], axis=-1)

    def initial_state(self) -> np.ndarray:
        """The start (``start_qpos``) as a MuJoCo FULLPHYSICS state vector (what every rollout starts from)."""
        return self.physics.initial_state()

    def actuator_controls(self, tables: np.ndarray) -> np.ndarray:
        """(B, 16, 4) tables -> (B, steps, nu) float64 commands per physics step, in actuator order."""
        return self.physics.actuator_controls(tables)

    def warp_rollout(self):
        """The warp backend's ``warp_rollout.WarpRollout`` of this spider (made once, at the first call)."""
        if not isinstance(self.simulator, Warp):
            raise ValueError(f"a WarpRollout belongs to backend 'warp', not {self.backend!r}.")
        return self.simulator.rollout()

    def physics_steps(self, tables) -> tuple[np.ndarray, np.ndarray]:
        """qpos (B, steps, nq) and every sensor (B, steps, nsensor) at every physics step of a batch of tables."""
        return self.simulator.physics_steps(check_controls(self, tables, unit=" rad/s"))

    # -- the shared contract ----------------------------------------------------------------------
    def terms(self, controls_batch):
        """Pure, jittable: (B, 16, 4) commands -> dict of (B,) terms."""
        return self.simulator.terms(controls_batch)

    def evaluate(self, controls_batch, validate: bool = True) -> dict:
        """The terms of a batch (MJX's jit, MuJoCo Warp or MuJoCo C); ``validate`` checks shape and bounds first."""
        tables = check_controls(self, controls_batch, unit=" rad/s") if validate else controls_batch
        return self.simulator.evaluate(tables)

    def batch_input(self, controls_batch):
        """A batch as its simulator reads it: a device array for MJX, host arrays for MuJoCo C and Warp."""
        return self.simulator.batch_input(controls_batch)

    def on_ground(self, feet_m) -> np.ndarray:
        """(..., 8) bool from (..., 8, 3) foot tips: within 2 mm of touching the ground under them, and not amputated."""
        clearance = feet_m[..., 2] - self.layout.ground.height(feet_m[..., 0], feet_m[..., 1])
        return feet_down(clearance, self.layout, np)

    def sequenced(self, periods: int) -> "RigidSpider":
        """The contract's ``sequenced``: ``values_per_cycle`` and ``period_s`` ``periods`` times as many."""
        c = self.config
        return RigidSpider(dataclasses.replace(c, values_per_cycle=periods * c.values_per_cycle,
                                               period_s=periods * c.period_s, warmup_s=0.0,
                                               duration_s=periods * c.period_s))

    def trajectory(self, table, seconds: float | None = None) -> Trajectory:
        """Replay one (16, 4) table; ``seconds`` replaces the scored duration (the settle phase is kept before it).

        ``points_m`` are the cephalothorax's centre, then the hips, knees, ankles and foot tips of
        L1..L4, R1..R4 (the ends of each leg's capsules); ``extra`` holds ``qpos`` (T, nq).
        """
        table = check_controls(self, table, batched=False, unit=" rad/s")
        if seconds is not None and seconds != self.config.duration_s:
            return RigidSpider(dataclasses.replace(self.config, duration_s=seconds)).trajectory(table)
        return self.trajectory_of(*self.simulator.replay(table), self.config.tick_end_s)

    def continued(self, table, ticks: int, state: Continuation | None = None) -> tuple[Trajectory, Continuation]:
        """The contract's ``continued``: the simulator's own state carried from part to part (MuJoCo Warp keeps none
        and replays the table from the start)."""
        table = check_controls(self, table, batched=False, unit=" rad/s")
        first = 0 if state is None else state.tick
        qpos, sensors, physics = self.simulator.continued(table, first * self.substeps, ticks * self.substeps,
                                                          None if state is None else state.physics)
        return (self.trajectory_of(qpos, sensors, self.config.tick_end_s[first : first + ticks]),
                Continuation(first + ticks, physics))

    def trajectory_of(self, qpos, sensors, time_s: np.ndarray) -> Trajectory:
        """The ``Trajectory`` of the qpos and sensors at every physics step of whole ticks ending at ``time_s``."""
        qpos = np.asarray(qpos)[self.substeps - 1 :: self.substeps]
        records = tick_records(np.asarray(sensors), self.substeps, self.layout, self.dt, np)
        points = leg_points(self.mj_model, qpos)
        return Trajectory(
            time_s=time_s,
            body_position_m=np.asarray(records["body"], np.float64),
            body_quaternion=np.asarray(records["quat"], np.float64), feet_m=points[:, -LEGS.count:],
            foot_contact=self.on_ground(points[:, -LEGS.count:]),
            points_m=points, extra={"qpos": qpos})


def load(**overrides) -> RigidSpider:
    """The rigid spider with any RigidConfig field overridden (``backend='mjx'|'mujoco'|'auto'``; earlier names of
    settings read as ``config.present_names`` says)."""
    overrides = present_names(overrides)
    unknown = set(overrides) - {f.name for f in dataclasses.fields(RigidConfig)}
    if unknown:
        raise ValueError(f"unknown rigid-spider setting(s): {', '.join(sorted(unknown))}.")
    return RigidSpider(RigidConfig(**settings_from_json(overrides)))
