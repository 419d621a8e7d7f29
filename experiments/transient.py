"""How long the start's transient lasts: per-period forward displacement of gaits over their first control periods.

Usage:
    python experiments/transient.py RUN_DIR [--periods 8] [--out data/transient.json]

RUN_DIR is a finished point-mass run (its 8 best tables); the rigid spider's rows are its
hand-written alternating gait and random tables (MuJoCo C). Each table starts as every candidate
does (dropped, held still for the settle phase) and then runs for ``--periods`` control periods
with no warm-up; the table printed is the forward displacement in each period, along the heading
the body had when that period began, as a fraction of the median over periods 3 and later. The
first period that is within 10% of that median for most gaits is where the transient has passed.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from spider_mjx import files, models
from spider_mjx.models import rigid


def per_period(model, table, periods: int) -> np.ndarray:
    """Forward displacement (m) in each control period, along the body's heading at the period's start."""
    trajectory = model.trajectory(table)
    lead = model.config.lead_ticks
    ends = lead - 1 + model.period_ticks * np.arange(periods + 1)
    quat = trajectory.body_quaternion[ends[:-1]]
    yaw = np.arctan2(2 * (quat[:, 0] * quat[:, 3] + quat[:, 1] * quat[:, 2]), 1 - 2 * (quat[:, 2] ** 2 + quat[:, 3] ** 2))
    step = np.diff(trajectory.body_position_m[ends, :2], axis=0)
    return step[:, 0] * np.cos(yaw) + step[:, 1] * np.sin(yaw)


def relative(steps: np.ndarray) -> np.ndarray:
    """Each period's displacement over the median of periods 3 and later."""
    return steps / np.median(steps[2:])


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a finished point-mass run directory")
    parser.add_argument("--periods", type=int, default=8)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    saved = np.load(args.run / "best_controls.npz")
    best = np.argsort(saved["best_energy"])[:8]
    pointmass = models.load("pointmass", warmup_s=0.0, duration_s=float(args.periods))
    rigid_c = models.load("rigid", backend="mujoco", warmup_s=0.0, duration_s=float(args.periods))
    rng = np.random.default_rng(0)
    rows = {f"pointmass chain {c}": per_period(pointmass, saved["controls"][c], args.periods) for c in best}
    rows["rigid alternating gait"] = per_period(rigid_c, rigid.alternating_gait(), args.periods)
    for i in range(4):
        table = rng.uniform(rigid_c.control_low, rigid_c.control_high, rigid_c.control_shape).astype(np.float32)
        rows[f"rigid random table {i}"] = per_period(rigid_c, table, args.periods)
    print(f"{'gait':>26}  " + "  ".join(f"p{k + 1:<4d}" for k in range(args.periods)) + "  (displacement / median of p3+)")
    for name, steps in rows.items():
        print(f"{name:>26}  " + "  ".join(f"{r:5.2f}" for r in relative(steps)))
    result = {"periods": args.periods, "period_s": pointmass.period_ticks * pointmass.config.tick_s,
              "settle_s": pointmass.config.settle_s, "displacement_m": {k: v.tolist() for k, v in rows.items()}}
    if args.out is not None:
        files.atomic_write_json(args.out, result)
    return result


if __name__ == "__main__":
    main()
