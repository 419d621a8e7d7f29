"""How far MJX and MuJoCo C part on the noisy walking gaits of tests/test_rigid.py when only the rounding changes.

Usage (CPU):
    python experiments/backend_rounding.py --out data/backend_rounding_cpu.json

MJX runs in float32 and MuJoCo C in float64, so over a full evaluation (3.5 s) a gait's trajectory in MJX carries
float32 rounding that contact events can amplify. XLA's LLVM optimization level changes that rounding (which
operations fuse into FMAs) and nothing else, so the script evaluates the same 8 gaits (the alternating tetrapod
plus N(0, 0.2) noise, seed 1, no warm-up) in one process per level (``XLA_FLAGS`` holds for a whole process) at 4
and 8 solver iterations, and records each gait's forward velocity in both simulators.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

LEVELS = (3, 2, 1, 0)  # 3 is XLA's default (the same rounding as no flag)
ITERATIONS = (4, 8)


def velocities() -> list[dict]:
    """Forward velocity (m/s) of the 8 gaits on MuJoCo C and MJX, per solver iteration cap, in this process."""
    from spider_mjx import models
    from spider_mjx.models.rigid import comparison_gaits

    rows = []
    for iterations in ITERATIONS:
        c, x = (models.load("rigid", backend=b, warmup_s=0.0, solver_iterations=iterations) for b in ("mujoco", "mjx"))
        tables = comparison_gaits(np.random.default_rng(1), 8, 0, c.control_low, c.control_high)
        rows.append({"solver_iterations": iterations,
                     "mujoco_c_m_per_s": np.asarray(c.evaluate(tables)["forward_velocity"]).tolist(),
                     "mjx_m_per_s": np.asarray(x.evaluate(tables)["forward_velocity"]).tolist()})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="JSON file for the rows")
    parser.add_argument("--in-this-process", action="store_true", help="print this process's rows as JSON (internal)")
    args = parser.parse_args()
    if args.in_this_process:
        print(json.dumps(velocities()))
        return
    rows = []
    for level in LEVELS:
        env = {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": f"--xla_backend_optimization_level={level}"}
        out = subprocess.run([sys.executable, __file__, "--in-this-process"], env=env, check=True,
                             capture_output=True, text=True).stdout
        for row in json.loads(out.strip().splitlines()[-1]):
            c, x = np.asarray(row["mujoco_c_m_per_s"]), np.asarray(row["mjx_m_per_s"])
            difference = np.abs(x - c)
            row = {"xla_backend_optimization_level": level, **row,
                   "abs_difference_mm_per_s": (1000 * difference).round(3).tolist(),
                   "relative_difference": (difference / np.abs(c)).round(5).tolist(),
                   "median_relative_difference": float(np.median(difference / np.abs(c))),
                   "max_abs_difference_mm_per_s": float(1000 * difference.max())}
            rows.append(row)
            print(f"O{level}, {row['solver_iterations']} iterations: median {row['median_relative_difference']:.2%},"
                  f" worst {max(row['relative_difference']):.1%}, largest {row['max_abs_difference_mm_per_s']:.2f} mm/s",
                  flush=True)
    if args.out:
        from spider_mjx import files

        args.out.parent.mkdir(parents=True, exist_ok=True)
        files.atomic_write_json(args.out, rows)


if __name__ == "__main__":
    main()
