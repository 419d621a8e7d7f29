"""Experiment II: the rigid-body spider (paper section 4) in MuJoCo MJX, MuJoCo C or MuJoCo Warp.

Control: a (16, ``values_per_cycle``) table of commanded hip angular velocities (rad/s, within the motors' control
range), rows in actuator order (L1 yaw, L1 pitch, ..., R4 pitch), each value held ``period_s / values_per_cycle``
(the paper's 4 values of 250 ms), the table repeating every ``period_s`` (one control period, the paper's 1 s). A
motor's command moves its servo's set point, which stays within the joint's range (``windup=True``: within +-30 rad,
the MJCF as runs before this setting read it, where a set point winds up far past the joint's limit). With
``posture=True`` each row starts with a set-point angle (rad): the motor is commanded at angle / ``settle_s``
throughout the settle phase, so the cycle starts from that posture, and the table is (16, 1 + values).

Morphology (``RigidConfig``: hip yaw and pitch ranges, motor torque and speed, femur, tibia and tarsus lengths, the
body's mass): the paper's robot, as the MJCF has it, unless a setting departs from it (``mjcf.reshaped``).
The control tick is 10 ms; physics sub-steps at the MJCF's timestep (default 5 ms). A candidate starts in the
``home`` keyframe (in the ``start_pose``, turned, raised or phase-shifted as ``ScoredWindow`` says), settles for
``settle_s`` with zero commands, runs its table unscored for ``warmup_s``, then is scored over ``duration_s``.

Model levers (each changes the MJCF for every backend alike, so they still agree): ``foot_tips='sphere'`` (each
tarsus touches the ground only with a sphere at its tip, one contact instead of a capsule's two), ``cone`` (friction
cone), ``integrator``, ``timestep_s`` and the solver's iterations.

The package, one module per concern:

* ``config``: ``RigidConfig`` (every setting and its check) and the names and limits of the MJCF;
* ``mjcf``: the MJCF changed for a config's conditions, the sensor ``Layout`` and the start pose;
* ``terms``: the commands of a table and the terms from sensor readings (their definitions and units);
* ``simulators``: the ``Simulator`` protocol, MuJoCo C and MuJoCo Warp (``warp_rollout``, its kernels); ``mjx``:
  MJX;
* ``drawing``: the points and shapes a replay is drawn with; ``gaits``: hand-written reference gaits;
* ``spider``: ``RigidSpider`` (the model contract), its presets and capabilities, and ``load``.
"""

from spider_mjx.models.rigid.config import (BACKENDS, JOINT_LIMIT_RAD, LEGS, MOTOR_NAMES, ROOT_BODY,
                                            SETTINGS_OF_EARLIER_RUNS, WINDUP_RANGE_RAD, RigidConfig, default_backend)
from spider_mjx.models.rigid.gaits import alternating_gait, comparison_gaits
from spider_mjx.models.rigid.mjcf import Layout, ground_clearance, strided, warp_capacity
from spider_mjx.models.rigid.simulators import Physics, Simulator
from spider_mjx.models.rigid.spider import (CAPABILITIES, DEFAULT_CONTROLS, DEFAULT_PRESET, PRESETS, RigidSpider,
                                            load)
from spider_mjx.models.rigid.terms import terms_from_records, tick_records

__all__ = ["BACKENDS", "CAPABILITIES", "DEFAULT_CONTROLS", "DEFAULT_PRESET", "JOINT_LIMIT_RAD", "LEGS",
           "MOTOR_NAMES", "PRESETS", "ROOT_BODY", "SETTINGS_OF_EARLIER_RUNS", "WINDUP_RANGE_RAD", "Layout", "Physics",
           "RigidConfig", "RigidSpider", "Simulator", "alternating_gait", "comparison_gaits", "default_backend",
           "ground_clearance", "load", "strided", "terms_from_records", "tick_records", "warp_capacity"]
