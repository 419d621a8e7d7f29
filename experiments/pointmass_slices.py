"""Point-mass throughput by slice size: one population simulated at once and in slices of each size.

Usage (on the GPU):
    python experiments/pointmass_slices.py --populations 65536 262144 --slices 8192 16384 32768 65536 \
        --out runs/pointmass_slices.json

Each row evaluates the same random tables with ``models.load("pointmass", duration_s=...,
slice_candidates=S)._jit_terms`` (a slice of the population's size: at once), timed by
``spider_mjx.bench.timed`` (first call incl. compile, median of 3).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--populations", type=int, nargs="+", default=[65536, 262144])
    parser.add_argument("--slices", type=int, nargs="+", default=[8192, 16384, 32768, 65536])
    parser.add_argument("--duration-s", type=float, default=1.0, help="scored seconds (after the settle phase)")
    parser.add_argument("--out", type=Path, default=Path("runs/pointmass_slices.json"))
    args = parser.parse_args()
    if min(args.populations + args.slices) < 1 or args.duration_s <= 0:
        parser.error("--populations and --slices must be positive and --duration-s > 0.")

    import jax

    from spider_mjx import bench, models, runs

    result = {"device": jax.devices()[0].device_kind, "duration_s": args.duration_s, "rows": []}
    for population in args.populations:
        for size in sorted({min(s, population) for s in args.slices}):
            model = models.load("pointmass", duration_s=args.duration_s, slice_candidates=size)
            tables = jax.numpy.asarray(bench.random_tables(model, population))
            first, median = bench.timed(model._jit_terms, tables)
            row = {"population": population, "slice_candidates": size, "first_call_s": first, "median_s": median,
                   "candidate_sim_s_per_s": population * bench.simulated_seconds(model) / median}
            result["rows"].append(row)
            print(json.dumps(row), flush=True)
    runs.atomic_write_json(args.out, result)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
