"""The rigid spider's terms and commands, the same arithmetic for every simulator that reads sensors.

Terms (scored window; "forward" is the start heading, +x unless ``start_heading_rad`` turns it, "lateral" 90
degrees to its left): forward_velocity (m/s, the cephalothorax's forward displacement over the window / its
duration), lateral_drift (m), heading_change (rad, yaw turned), turn_rate (rad/s, heading_change / duration),
path_speed (m/s, the cephalothorax's displacement along its own heading summed tick by tick / duration: the speed
along a curved path, negative walking backwards), energy (J, motor work: the integral of |torque x
joint rate| over every motor), smoothness (Eu of the table, rad/s), height_mean (m), airborne_fraction (ticks with
neither a foot nor the body on the ground), duty_factor (mean fraction of ticks a foot is on the ground), lowest_up
(the least vertical component of the body's up axis, 1 level, -1 upside down), fallen (1 if it went below
``objective.UPRIGHT_MIN``, else 0), steadiness (m, the spread of the forward displacement per control period),
righting_time (s, the first scored tick with the body's up axis within 60 degrees of vertical; the duration if none),
upright_after (the share of scored ticks from then on that are upright; 0 if never) and highest_up (the most
vertical the up axis got). A foot is on the ground when its tip is within 2 mm of touching the ground under it;
heights are above it.

Every function takes the array module ``xp``: jax.numpy inside MJX's jitted rollout, numpy for MuJoCo C (a host
callback must not call back into jax, or the CPU runtime deadlocks). MuJoCo Warp sums the same definitions in its
kernels (``warp_rollout``).
"""

from __future__ import annotations

import numpy as np

from spider_mjx import controls
from spider_mjx.models.contract import in_heading_frame, period_spread, quaternion_yaw, up_component
from spider_mjx.models.rigid.config import CONTACT_TOLERANCE_M, LEGS, RigidConfig
from spider_mjx.models.rigid.mjcf import Layout
from spider_mjx.objective import UPRIGHT_MIN

def motor_work(sensors, layout: Layout, dt: float, xp):
    """Work of all motors in one physics step, sum of |torque x rate| dt (J), from its sensor data (..., nsensor)."""
    return xp.sum(xp.abs(sensors[..., layout.torque] * sensors[..., layout.rate]), axis=-1) * dt


def readings(sensors, layout: Layout) -> dict:
    """What the terms read of sensor data (..., nsensor): body position and quaternion, foot heights (and, on
    terrain other than flat, the feet's x and y)."""
    readings = {"body": sensors[..., layout.body_pos], "quat": sensors[..., layout.body_quat],
                "foot_z": sensors[..., layout.foot_z]}
    if layout.foot_xy is not None:
        readings["foot_x"], readings["foot_y"] = (sensors[..., where] for where in layout.foot_xy)
    return readings


def tick_last(steps, substeps: int):
    """Each tick's last physics step of (..., steps, k)."""
    return steps[..., substeps - 1 :: substeps, :]


def tick_sums(work, substeps: int):
    """Per-tick sums of per-physics-step work (..., steps)."""
    return work.reshape(work.shape[:-1] + (-1, substeps)).sum(axis=-1)


def per_tick(readings: dict, work, substeps: int) -> dict:
    """Per-tick records from per-physics-step readings (..., steps, k) and work (..., steps): the readings at each
    tick's last step, the work summed over its steps."""
    return {**{k: tick_last(v, substeps) for k, v in readings.items()}, "work": tick_sums(work, substeps)}


def tick_records(sensors, substeps: int, layout: Layout, dt: float, xp):
    """Per-tick records from per-physics-step sensor data (..., steps, nsensor); readings only where kept."""
    return {**readings(tick_last(sensors, substeps), layout),
            "work": tick_sums(motor_work(sensors, layout, dt, xp), substeps)}


def feet_down(foot_clearance, layout: Layout, xp):
    """(..., 8) bool from the feet's heights above the ground under them: within 2 mm of touching, and not
    amputated."""
    contact = foot_clearance <= layout.foot_radius + CONTACT_TOLERANCE_M
    return contact if np.all(layout.present) else contact & xp.asarray(layout.present)


def scored_terms(records, table, start_body, start_quat, heading_cos_sin, layout: Layout, cfg: RigidConfig, xp):
    """Terms of one candidate (or a batch, leading axes) from its scored per-tick records; forward and lateral are
    along and across the start heading of cosine and sine ``heading_cos_sin``."""
    body, quat = records["body"], records["quat"]
    yaw = xp.concatenate([quaternion_yaw(start_quat, xp)[..., None], quaternion_yaw(quat, xp)], axis=-1)
    turn = xp.angle(xp.exp(1j * xp.diff(yaw, axis=-1)))
    # The body's heading at every scored tick: the start heading turned by the yaw turned since the window began.
    heading = xp.arctan2(heading_cos_sin[1], heading_cos_sin[0]) + xp.cumsum(turn, axis=-1)
    step = xp.diff(xp.concatenate([start_body[..., None, :2], body[..., :2]], axis=-2), axis=-2)
    foot_clearance, body_clearance = records["foot_z"], body[..., 2]
    if "foot_x" in records:
        foot_clearance = foot_clearance - layout.ground.height(records["foot_x"], records["foot_y"], xp)
        body_clearance = body_clearance - layout.ground.height(body[..., 0], body[..., 1], xp)
    contact = feet_down(foot_clearance, layout, xp)
    body_down = body_clearance <= layout.body_radius + CONTACT_TOLERANCE_M
    forward, lateral = in_heading_frame(body[..., 0], body[..., 1], *heading_cos_sin)
    start_forward, start_lateral = in_heading_frame(start_body[..., 0], start_body[..., 1], *heading_cos_sin)
    up = up_component(quat, xp)
    lowest_up, highest_up = xp.min(up, axis=-1), xp.max(up, axis=-1)
    upright = up >= UPRIGHT_MIN
    righted = xp.any(upright, axis=-1)
    first = xp.argmax(upright, axis=-1)
    after = xp.arange(up.shape[-1]) >= first[..., None]
    return {
        "forward_velocity": (forward[..., -1] - start_forward) / cfg.duration_s,
        "lateral_drift": lateral[..., -1] - start_lateral,
        "heading_change": xp.sum(turn, axis=-1),
        "turn_rate": xp.sum(turn, axis=-1) / cfg.duration_s,
        "path_speed": xp.sum(step[..., 0] * xp.cos(heading) + step[..., 1] * xp.sin(heading), axis=-1) / cfg.duration_s,
        "lowest_up": lowest_up,
        "highest_up": highest_up,
        "fallen": (lowest_up < UPRIGHT_MIN).astype(lowest_up.dtype),
        "steadiness": period_spread(forward, start_forward, cfg.scored_periods(cfg.period_ticks), cfg.period_ticks, xp),
        "energy": xp.sum(records["work"], axis=-1),
        "smoothness": controls.smoothness(cycle_of(table, cfg), xp),
        "height_mean": xp.mean(body_clearance, axis=-1),
        "airborne_fraction": xp.mean(~xp.any(contact, axis=-1) & ~body_down, axis=-1),
        "duty_factor": xp.mean(contact, axis=(-1, -2)) * (LEGS.count / float(np.sum(layout.present))),
        "righting_time": xp.where(righted, (first + 1) * cfg.tick_s, cfg.duration_s).astype(lowest_up.dtype),
        "upright_after": xp.where(righted, xp.sum(upright & after, axis=-1) / xp.sum(after, axis=-1), 0.0
                                  ).astype(lowest_up.dtype),
    }


def control_steps(table, layout: Layout, cfg: RigidConfig, substeps: int, phase_ticks, xp):
    """(..., 16, 4) table (or (..., 16, 1 + 4) with ``posture``) -> (..., steps, nu) commands per physics step in
    actuator order: zero while settling (with ``posture``: each row's angle / ``settle_s``), then the table's cycle
    started ``phase_ticks`` ticks into it."""
    # Rows put in actuator order first: the (..., 16, 4) table, not the (..., steps, 16) commands, is permuted.
    table = table[..., layout.motor_of_actuator, :]
    settling = table[..., 0] / cfg.settle_s if cfg.posture else xp.zeros_like(table[..., 0])
    table = cycle_of(table, cfg)
    ticks = xp.arange(cfg.simulated_ticks)
    running = xp.maximum(ticks - cfg.settle_ticks, 0) + phase_ticks
    columns = (running // cfg.ticks_per_value) % table.shape[-1]
    per_tick = xp.where((ticks >= cfg.settle_ticks)[:, None], xp.moveaxis(table[..., columns], -1, -2),
                        settling[..., None, :])
    return xp.repeat(per_tick, substeps, axis=-2)


def cycle_of(table, cfg: RigidConfig):
    """The (..., 16, 4) velocity table of a control table: all of it, or (``posture``) what follows the angles."""
    return table[..., 1:] if cfg.posture else table

def terms_from_records(records, tables, layout: Layout, cfg: RigidConfig, xp):
    """Terms from the per-tick records (..., ticks, ...) of a settled, warmed-up, then scored run."""
    return terms_from_start(records, tables, layout.start, cfg.heading_cos_sin, layout, cfg, xp)


def terms_from_start(records, tables, start, heading_cos_sin, layout: Layout, cfg: RigidConfig, xp):
    """``terms_from_records`` of a run from start qpos ``start`` with the start heading's ``heading_cos_sin``."""
    lead = cfg.lead_ticks
    if lead > 0:
        start_body, start_quat = records["body"][..., lead - 1, :], records["quat"][..., lead - 1, :]
    else:
        start_body = xp.broadcast_to(xp.asarray(start[:3]), records["body"].shape[:-2] + (3,))
        start_quat = xp.broadcast_to(xp.asarray(start[3:7]), records["quat"].shape[:-2] + (4,))
    scored = {k: v[..., lead:, :] for k, v in records.items() if k != "work"}
    scored["work"] = records["work"][..., lead:]
    return scored_terms(scored, tables, start_body, start_quat, heading_cos_sin, layout, cfg, xp)

