"""How fast can the rigid spider walk at each control resolution? The physics ceiling, and designed gaits validated.

Usage:
    python experiments/rigid_ceiling.py --out data/walk/rigid_ceiling.json

For each control resolution (``values`` per cycle, ``period`` s), the ceiling of an alternating tetrapod with a duty
factor of 0.5: ``strides`` strides per cycle, each of ``values / strides`` values (a multiple of 4: the foot lifted
over one, lowered over the next, stance over the other half), so each tetrapod's stance lasts ``T = period / (2
strides)`` and its feet sweep at most ``min(speed limit x T, the yaw range)``. The body moves at most one sweep per
stance: the ceiling is the longest leg's forward sweep over T (``longest``) and, with every leg of a tetrapod pushing
(the others slip), the mean of the four legs' sweeps over T (``tetrapod``); the motors' top rate bounds any gait
without flight at the foot's own speed (``foot speed``). The sweeps are MuJoCo kinematics of the MJCF (each foot's
forward travel over the best window of that angle within the hip's range).

Then ``rigid.alternating_gait`` at each resolution and stride count, over a grid of yaw and pitch rates, validated as a
run's best chains are (20 s, nominal and perturbed starts, MuJoCo C): the fastest that walks straight is the measured
ceiling of designed gaits. Prints one line per resolution and writes the rows as JSON.
"""

from __future__ import annotations

import argparse
import itertools
import math
from pathlib import Path

import mujoco
import numpy as np

from spider_mjx import files, validation
from spider_mjx.legs import SPIDER
from spider_mjx.models import rigid

RESOLUTIONS = ((4, 1.0), (4, 0.8), (8, 0.8), (16, 0.8), (4, 0.6), (4, 0.4), (8, 0.4))
"""(values per cycle, period s): the paper's, then 4, 8 and 16 values over one period they all divide (0.8 s, 20, 10
and 5 ticks a value), and shorter periods."""
YAW_RATES = (2.0, 2.5, 3.0, math.pi)
PITCH_RATES = (1.0, 2.0, 3.0, math.pi)


def forward_sweeps(model, angles: int = 121) -> tuple[np.ndarray, np.ndarray, float]:
    """(yaw angles (A,), each leg's foot x at each angle (8, A), the largest horizontal reach of a foot from its hip)
    with the body in its home pose and every pitch at 0."""
    m, d = model.mj_model, mujoco.MjData(model.mj_model)
    limit = model.config.hip_limits_rad[0]
    yaw = np.linspace(-limit, limit, angles)
    x = np.zeros((SPIDER.count, angles))
    reach = 0.0
    for i, angle in enumerate(yaw):
        d.qpos[:] = model.layout.home_qpos
        for leg in SPIDER.names:
            d.qpos[m.jnt_qposadr[m.joint(f"{leg}_hip_yaw").id]] = angle
        mujoco.mj_kinematics(m, d)
        for j, leg in enumerate(SPIDER.names):
            foot, hip = d.site_xpos[m.site(f"{leg}_foot").id], d.xpos[m.body(f"{leg}_leg").id]
            x[j, i] = foot[0]
            reach = max(reach, float(np.hypot(*(foot - hip)[:2])))
    return yaw, x, reach


def best_sweep(yaw: np.ndarray, x: np.ndarray, angle: float) -> np.ndarray:
    """(8,) each leg's largest forward travel of its foot over any window of ``angle`` rad within its yaw range."""
    step = yaw[1] - yaw[0]
    width = min(int(round(angle / step)), len(yaw) - 1)
    return np.max(np.abs(x[:, width:] - x[:, : len(yaw) - width]), axis=1)


def ceilings(model, values: int, period: float, sweeps) -> list[dict]:
    """One row per stride count at this resolution: stance time and angle, and the three ceilings (BL/s)."""
    yaw, x, reach = sweeps
    cfg = model.config
    rows = []
    for strides in range(1, values // 4 + 1):
        if values % strides or (values // strides) % 4:
            continue
        stance = period / (2 * strides)
        angle = min(cfg.motor_speed_rad_s * stance, 2 * cfg.hip_limits_rad[0])
        sweep = best_sweep(yaw, x, angle)
        rows.append({"values": values, "period_s": period, "strides": strides, "stance_s": stance,
                     "stance_angle_deg": math.degrees(angle),
                     "longest_bl_s": float(sweep.max() / stance / model.body_length_m),
                     "tetrapod_bl_s": float(sweep[:4].mean() / stance / model.body_length_m),
                     "foot_speed_bl_s": reach * cfg.motor_speed_rad_s / model.body_length_m})
    return rows


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--validate-s", type=float, default=validation.ValidationConfig.validate_s)
    args = parser.parse_args(argv)
    results = []
    for values, period in RESOLUTIONS:
        model = rigid.load(backend="mujoco", values_per_cycle=values, period_s=period)
        rows = ceilings(model, values, period, forward_sweeps(model))
        for row in rows:
            grid = list(itertools.product(YAW_RATES, PITCH_RATES))
            tables = np.stack([rigid.alternating_gait(yaw_rate=y, pitch_rate=p, values=values,
                                                      strides=row["strides"]) for y, p in grid])
            tables = np.clip(tables, model.control_low, model.control_high)
            labels = [f"{y:.2f},{p:.2f}" for y, p in grid]
            validated = validation.validate(model, tables, list(range(len(grid))), labels,
                                            validation.ValidationConfig(validate_s=args.validate_s))["chains"]
            walking = [(r, g) for r, g in zip(validated, grid) if r["walks"] and r["straight"]]
            best, rates = max(walking or zip(validated, grid), key=lambda rg: rg[0]["speed_body_lengths_per_s"])
            row.update({"designed_bl_s": best["speed_body_lengths_per_s"], "designed_walks": bool(walking),
                        "designed_duty": best["duty_factor"], "designed_gait": best["gait"],
                        "designed_yaw_rate": rates[0], "designed_pitch_rate": rates[1],
                        "designed_worst_bl_s": best["worst"]["speed_body_lengths_per_s"]})
            print(f"{values:2d} values, {period:.1f} s, {row['strides']} strides: stance {row['stance_s']:.3f} s "
                  f"({row['stance_angle_deg']:.0f} deg), ceiling longest {row['longest_bl_s']:.2f}, tetrapod "
                  f"{row['tetrapod_bl_s']:.2f}, foot speed {row['foot_speed_bl_s']:.2f} BL/s; designed "
                  f"{'walking ' if walking else ''}{row['designed_bl_s']:.2f} BL/s (yaw {rates[0]:.2f}, pitch "
                  f"{rates[1]:.2f} rad/s; duty {row['designed_duty']:.2f}, {row['designed_gait']})", flush=True)
            results.append(row)
    if args.out is not None:
        files.atomic_write_json(args.out, results)
    return results


if __name__ == "__main__":
    main()
