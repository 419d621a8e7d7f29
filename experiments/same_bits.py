"""Run one `spider-mjx` command several times, each in a fresh process, and compare what the runs wrote bit for bit.

    python experiments/same_bits.py --runs 3 --out runs/same_bits -- anneal --optimizer sep-cmaes --chains 256 ...
    python experiments/same_bits.py --runs 2 --xla-flags=--xla_gpu_autotune_level=0 --out runs/same_bits_off -- ...

Every run gets its own ``--out`` (``OUT/run_N``) and ``XLA_FLAGS`` (with ``--xla-flags``, appended to the
environment's). Printed: each run's wall time (s), its summary's evaluations per second and, against the first run, how many arrays of
``best_controls.npz``, ``history.npz`` and ``checkpoint.npz`` differ (and by how much at most; wall-clock times
left out) and which keys of
``summary.json`` differ (its timings and command left out). The table is what docs/devices.md quotes for the
same command twice on one device.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ARRAYS = ("best_controls.npz", "history.npz", "checkpoint.npz")
UNCOMPARED = {"command", "wall_time_s", "wall_time_this_session_s", "evaluations_per_s"}
"""``summary.json`` keys that differ from run to run by design (the timings and the command's own ``--out``)."""
UNCOMPARED_ARRAYS = ("elapsed_s", "sha256")
"""Array names (their last part) that differ by design: wall-clock times, and a checkpoint's checksum of them."""


def differences(first: Path, other: Path) -> dict:
    """What ``other``'s run directory holds unlike ``first``'s: per file of ``ARRAYS`` the differing arrays and the
    largest absolute difference, and the differing keys of ``summary.json``."""
    found = {}
    for name in ARRAYS:
        if not (first / name).is_file():
            continue
        with np.load(first / name) as a, np.load(other / name) as b:
            compared = [k for k in a.files if k.rsplit("/", 1)[-1] not in UNCOMPARED_ARRAYS]
            unequal = [k for k in compared if not np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind in "fc")]
            largest = max((float(np.nanmax(np.abs(a[k].astype(np.float64) - b[k].astype(np.float64))))
                           for k in unequal if a[k].dtype.kind == "f"), default=0.0)
            found[name] = (len(unequal), len(compared), largest)
    summaries = [json.loads((d / "summary.json").read_text()) for d in (first, other)]
    found["summary.json"] = sorted(k for k in summaries[0] if k not in UNCOMPARED and summaries[0][k] != summaries[1].get(k))
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--xla-flags", default="", help="appended to XLA_FLAGS for every run")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- then the spider-mjx command without --out")
    args = parser.parse_args(argv)
    command = [a for a in args.command if a != "--"]
    if args.runs < 2 or not command:
        parser.error("give --runs of at least 2 and a command after --")
    env = dict(os.environ)
    env["XLA_FLAGS"] = " ".join(f for f in (env.get("XLA_FLAGS", ""), args.xla_flags) if f)
    runs = [args.out / f"run_{i}" for i in range(args.runs)]
    print("| run | XLA_FLAGS | wall (s) | evaluations/s | arrays unlike run 0 (largest difference) | summary keys unlike run 0 |")
    print("|---|---|---|---|---|---|")
    for i, out in enumerate(runs):
        started = time.perf_counter()
        subprocess.run([sys.executable, "-m", "spider_mjx.cli", *command, "--out", str(out)], env=env, check=True,
                       stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - started
        found = differences(runs[0], out) if i else {}
        arrays = ", ".join(f"{name}: {found[name][0]} of {found[name][1]} ({found[name][2]:.2g})" for name in ARRAYS
                           if found.get(name, (0,))[0])
        speed = json.loads((out / "summary.json").read_text())["evaluations_per_s"]
        print(f"| {i} | `{env['XLA_FLAGS'] or '-'}` | {wall:.1f} | {speed:,.0f} | {arrays or '-'} | "
              f"{', '.join(found.get('summary.json', [])) or '-'} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
