"""The point-mass spider itself (``PointMassSpider``, the model contract of Experiment I), its presets, capabilities
and drawing."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx.models.contract import (Capabilities, Continuation, Drawing, Trajectory, check_controls, disabled_look,
                                        settings_from_json, yaw_quaternion)
from spider_mjx.models.pointmass.config import LEGS, LEG_POINT_CHAINS, N_MUSCLES_PER_LEG, N_POINTS, PointMassConfig
from spider_mjx.models.pointmass.geometry import muscle_length, stacked_positions
from spider_mjx.models.pointmass.physics import start_of, without_start
from spider_mjx.models.pointmass.rollout import compiled
from spider_mjx.models.pointmass.stepping import random_stepping
from spider_mjx.objective import Weights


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
DEFAULT_CONTROLS = "table"
"""What `spider-mjx anneal` searches unless --controls says otherwise: the table's values, which from stepping starts
measure best with the default annealer (docs/results.md; from uniform starts three Fourier harmonics do,
docs/baselines.md)."""
DEFAULT_START = "stepping"
"""Where the chains start unless --start says otherwise: random stepping gaits, from which the search keeps walking
gaits (docs/results.md); ``uniform`` is the paper's start."""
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


def drawing(cfg: PointMassConfig) -> Drawing:
    """The carapace as a sphere through the hips, each leg as capsules joint to joint, a small sphere at each foot."""
    radii = np.zeros(N_POINTS, np.float32)
    radii[0] = cfg.hip_radius_m
    radii[FOOT_POINTS] = 0.005
    segments = np.concatenate([np.stack([chain[:-1], chain[1:]], axis=1) for chain in LEG_POINT_CHAINS])
    rgba = lambda colour, n: np.tile(np.asarray(colour, np.float32), (n, 1))
    shapes = Drawing(point_radii_m=radii, point_rgba=np.concatenate([rgba(BODY_RGBA, 1), rgba(LEG_RGBA, N_POINTS - 1)]),
                     segments=segments, segment_radii_m=np.full(len(segments), 0.003, np.float32),
                     segment_rgba=rgba(LEG_RGBA, len(segments)), foot_points=FOOT_POINTS)
    leg_of_point = np.r_[-1, np.tile(np.arange(LEGS.count), 4)]
    return disabled_look(shapes, cfg, leg_of_point, np.repeat(np.arange(LEGS.count), 4))


class PointMassSpider:
    """The Experiment I model: ``evaluate`` a batch of (32, 100) control tables in one jitted call (the package
    docstring describes it)."""

    name = "pointmass"
    control_low, control_high = 0.0, 1.0
    presets = PRESETS
    default_preset = DEFAULT_PRESET
    default_controls = DEFAULT_CONTROLS
    default_start = DEFAULT_START
    posture_limit_rad = None
    capabilities = CAPABILITIES

    def __init__(self, config: PointMassConfig):
        self.config = config
        self.control_shape = (LEGS.count * N_MUSCLES_PER_LEG, config.values_per_cycle)
        self.period_ticks = config.values_per_cycle
        self.reference_simulator = {}
        self._compiled = compiled(without_start(config))
        self.geometry = self._compiled.geometry
        self._start = start_of(config)
        self.body_length_m = config.body_length_m
        self.total_mass_kg = float(self.geometry.mass.sum())
        self.legs = LEGS
        self.drawing = drawing(config)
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

    def stepping_gaits(self, key, count: int) -> np.ndarray:
        """(count, 32, V) tables of random stepping gaits (``stepping.random_stepping``) drawn with ``key``."""
        return random_stepping(self, key, count)

    def terms(self, controls_batch):
        """Pure, jittable: (B, 32, V) commands -> dict of (B,) terms (the package docstring names them)."""
        return self._compiled.terms(controls_batch, self._start)

    def evaluate(self, controls_batch, validate: bool = True) -> dict:
        """Jitted ``terms``: (B, 32, V) -> dict of (B,) arrays; ``validate`` checks shape and bounds first."""
        return self._compiled.jit_terms(check_controls(self, controls_batch) if validate else controls_batch, self._start)

    def trajectory(self, table, seconds: float | None = None) -> Trajectory:
        """Replay one (32, V) table; ``seconds`` replaces the scored duration (the settle phase is kept before it).

        ``points_m`` are the 33 point masses (cephalothorax, then hips, knees, ankles and feet, each
        L1..L4, R1..R4); ``extra`` holds ``joint_angles`` (T, 8, 4) rad, ``heading`` (T,) rad,
        ``muscle_energy`` (T,) J and ``mechanical_energy`` (T,) J.
        """
        table = check_controls(self, table, batched=False)
        if seconds is not None and seconds != self.config.duration_s:
            return PointMassSpider(dataclasses.replace(self.config, duration_s=seconds)).trajectory(table)
        return self.trajectory_of(self._compiled.trajectory(table, self._start), self.config.tick_end_s)

    def continued(self, table, ticks: int, state: Continuation | None = None) -> tuple[Trajectory, Continuation]:
        """The contract's ``continued``: the JAX physics' state carried from part to part."""
        table = check_controls(self, table, batched=False)
        first = 0 if state is None else state.tick
        physics = self._compiled.walk_start(self._start) if state is None else state.physics
        physics, records = self._compiled.walk_part(table, physics, first, self._start, ticks=ticks)
        return (self.trajectory_of(records, self.config.tick_end_s[first : first + ticks]),
                Continuation(first + ticks, physics))

    def trajectory_of(self, records: dict, time_s: np.ndarray) -> Trajectory:
        """The ``Trajectory`` of per-tick records (``rollout.records_from``) ending at ``time_s``."""
        records = dict(jax.device_get(records))
        positions = stacked_positions(records.pop("points"))
        feet = positions[:, FOOT_POINTS]
        extra = {"joint_angles": np.stack([t[..., 0] for t in records["joint_angles"]], axis=-1),
                 "heading": np.asarray(records["heading"]), "muscle_energy": np.asarray(records["muscle_energy"]),
                 "mechanical_energy": np.asarray(records["mechanical_energy"])}
        return Trajectory(time_s=time_s,
                          body_position_m=positions[:, 0], body_quaternion=yaw_quaternion(extra["heading"]),
                          feet_m=feet, foot_contact=self.on_ground(feet), points_m=positions, extra=extra)

    def sequenced(self, periods: int) -> "PointMassSpider":
        """The contract's ``sequenced``: ``values_per_cycle`` ``periods`` times as many (one tick each)."""
        c = self.config
        return PointMassSpider(dataclasses.replace(c, values_per_cycle=periods * c.values_per_cycle, warmup_s=0.0,
                                                   duration_s=periods * c.values_per_cycle * c.tick_s))

    def batch_input(self, controls_batch):
        """A batch as the JAX physics reads it: a device array."""
        return jnp.asarray(controls_batch)

    def on_ground(self, feet_m) -> np.ndarray:
        """(..., 8) bool from (..., 8, 3) foot positions: on or below the ground, and not amputated or held."""
        height = self.geometry.ground.height(feet_m[..., 0], feet_m[..., 1])
        return (feet_m[..., 2] <= height) & self.geometry.touches[:, 0].astype(bool)


def load(**overrides) -> PointMassSpider:
    """The point-mass spider with any PointMassConfig field overridden."""
    unknown = set(overrides) - {f.name for f in dataclasses.fields(PointMassConfig)}
    if unknown:
        raise ValueError(f"unknown point-mass setting(s): {', '.join(sorted(unknown))}.")
    overrides = settings_from_json(overrides)
    return PointMassSpider(PointMassConfig(**overrides))
