"""Which annealer settings make it a general tool: variants of the annealer's defaults on the benchmark functions.

Usage (CPU, about 10 s per function, dimension and variant):
    python experiments/function_variants.py --out data/optimizers/functions_cpu/variants.json

Each variant replaces some settings of ``anneal.AnnealConfig()`` and runs ``function_benchmark.ours`` (64 chains,
one group, 20,000 evaluations each unless told, float64 re-evaluation of the best points); prints the median best per
function and dimension.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from spider_mjx import anneal, files, function_benchmark, functions

ALONE = {"proposal": "values"}
"""No population moves: Cauchy steps on one coordinate at a time, each chain on its own."""
VARIANTS = {
    "the paper's annealer (anneal.PAPER)": {f.name: getattr(anneal.PAPER, f.name) for f in
                                            dataclasses.fields(anneal.PAPER)},
    "alone, Gaussian steps up to the whole box, down to 1e-4": {**ALONE, "step_tails": "gaussian",
                                                               "min_step_size": 1e-4},
    "alone, Gaussian steps down to 1e-5": {**ALONE, "step_tails": "gaussian"},
    "alone, steps adapted to 20% acceptance": {**ALONE, "step_tails": "gaussian", "step_adaptation": "one-fifth"},
    "alone (Cauchy steps, one coordinate, 1e-5 to the whole box)": ALONE,
    "alone, cooling 0.98": {**ALONE, "cooling_factor": 0.98},
    "alone, cooling 0.99": {**ALONE, "cooling_factor": 0.99},
    "alone, 30 accepts per temperature": {**ALONE, "accepts_per_temperature": 30},
    "alone, T0 at 95% acceptance": {**ALONE, "auto_acceptance": 0.95},
    "alone, boltzmann resampling every 100": {**ALONE, "resampling": "boltzmann", "resample_interval": 100},
    "alone, boltzmann resampling every 1000": {**ALONE, "resampling": "boltzmann", "resample_interval": 1000},
    "alone, acceptance schedule to 1%": {**ALONE, "schedule": "acceptance"},
    "de:0.2": {"proposal": "de:0.2,values:0.8"},
    "AnnealConfig() (de:0.5)": {},
    "de:0.5, boltzmann resampling every 100": {"resampling": "boltzmann", "resample_interval": 100},
    "de:0.5, boltzmann resampling every 1000": {"resampling": "boltzmann", "resample_interval": 1000},
    "de:0.2, boltzmann resampling every 100": {"proposal": "de:0.2,values:0.8", "resampling": "boltzmann",
                                               "resample_interval": 100},
    "de:0.2, boltzmann resampling every 1000": {"proposal": "de:0.2,values:0.8", "resampling": "boltzmann",
                                                "resample_interval": 1000},
    "de:0.3, boltzmann resampling every 300": {"proposal": "de:0.3,values:0.7", "resampling": "boltzmann",
                                               "resample_interval": 300},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dims", type=int, nargs="+", default=[10, 30])
    parser.add_argument("--evaluations", type=int, default=20000, help="per chain")
    parser.add_argument("--variants", nargs="+", default=None, help="labels (or their starts) of the variants to run")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    rows = []
    for label, settings in VARIANTS.items():
        if args.variants is not None and not any(label.startswith(v) for v in args.variants):
            continue
        config = dataclasses.replace(anneal.AnnealConfig(), **settings)
        for name in functions.BENCHMARKS:
            for dim in args.dims:
                values, seconds = function_benchmark.ours(name, dim, args.evaluations, 64, 0, config)
                rows.append({"variant": label, "function": name, "dim": dim, "median": float(np.median(values)),
                             "best": float(values.min()), "seconds": seconds})
                print(f"{label} | {name} {dim}: median {rows[-1]['median']:.3g}", flush=True)
    if args.out is not None:
        files.atomic_write_json(args.out, {"rows": rows})


if __name__ == "__main__":
    main()
