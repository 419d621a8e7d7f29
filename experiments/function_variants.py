"""Which annealer settings make it a general tool: variants of GENERAL_ANNEALING on the benchmark functions.

Usage (CPU, about 10 s per function, dimension and variant):
    python experiments/function_variants.py --out data/optimizers/functions_cpu/variants.json

Each variant replaces some settings of ``function_benchmark.GENERAL_ANNEALING`` and runs
``function_benchmark.ours`` (64 independent chains, 20,000 evaluations each unless told, float64 re-evaluation
of the best points); prints the median best per function and dimension.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from spider_mjx import function_benchmark, functions, runs

VARIANTS = {
    "library defaults (Gaussian steps up to 10% on every coordinate)": {
        "move_fraction": 1.0, "step_size": 0.1, "min_step_size": 1e-4, "step_tails": "gaussian"},
    "one coordinate, Gaussian steps up to the whole box, down to 1e-4": {
        "step_tails": "gaussian", "min_step_size": 1e-4},
    "one coordinate, Gaussian steps down to 1e-5": {"step_tails": "gaussian"},
    "one coordinate, steps adapted to 20% acceptance": {"step_tails": "gaussian", "step_adaptation": "one-fifth"},
    "GENERAL_ANNEALING (Cauchy steps, one coordinate, 1e-5 to the whole box)": {},
    "GENERAL_ANNEALING, cooling 0.98": {"cooling_factor": 0.98},
    "GENERAL_ANNEALING, cooling 0.99": {"cooling_factor": 0.99},
    "GENERAL_ANNEALING, 30 accepts per temperature": {"accepts_per_temperature": 30},
    "GENERAL_ANNEALING, T0 at 95% acceptance": {"auto_acceptance": 0.95},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dims", type=int, nargs="+", default=[10, 30])
    parser.add_argument("--evaluations", type=int, default=20000, help="per chain")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    rows = []
    for label, settings in VARIANTS.items():
        config = dataclasses.replace(function_benchmark.GENERAL_ANNEALING, **settings)
        for name in functions.BENCHMARKS:
            for dim in args.dims:
                values, seconds = function_benchmark.ours(name, dim, args.evaluations, 64, 0, config)
                rows.append({"variant": label, "function": name, "dim": dim, "median": float(np.median(values)),
                             "best": float(values.min()), "seconds": seconds})
                print(f"{label} | {name} {dim}: median {rows[-1]['median']:.3g}", flush=True)
    if args.out is not None:
        runs.atomic_write_json(args.out, {"rows": rows})


if __name__ == "__main__":
    main()
