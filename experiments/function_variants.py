"""Which annealer settings make it a general tool: variants of the annealer's defaults on the benchmark functions.

Usage (CPU, about 10 s per function, dimension, variant and seed):
    python experiments/function_variants.py --out data/optimizers/functions_cpu/variants.json
    python experiments/function_variants.py --functions rotated-ellipsoid rosenbrock rotated-rastrigin --dims 30 \
        --variants "population, target_ess 0.8" --seeds 5

Each variant replaces some settings of ``anneal.PER_CHAIN`` (the general annealer before it learned from its
population, ``AnnealConfig()`` until then) and runs ``function_benchmark.ours`` (64 chains, one group, 20,000
evaluations each unless told, float64 re-evaluation of the best points) for each seed; prints the median best per
function, dimension and seed, and the median over the seeds. ``--functions`` takes names of ``functions.ALL``.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from spider_mjx import anneal, files, function_benchmark, functions

LEARNED = {"proposal": "covariance:0.4,de:0.3,values:0.3", "schedule": "population"}
"""Population annealing with 40% of the proposals from the learned covariance (``AnnealConfig()`` but its ESS)."""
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
    "per-chain (anneal.PER_CHAIN, de:0.5)": {},
    "de:0.5, boltzmann resampling every 100": {"resampling": "boltzmann", "resample_interval": 100},
    "de:0.5, boltzmann resampling every 1000": {"resampling": "boltzmann", "resample_interval": 1000},
    "de:0.2, boltzmann resampling every 100": {"proposal": "de:0.2,values:0.8", "resampling": "boltzmann",
                                               "resample_interval": 100},
    "de:0.2, boltzmann resampling every 1000": {"proposal": "de:0.2,values:0.8", "resampling": "boltzmann",
                                                "resample_interval": 1000},
    "de:0.3, boltzmann resampling every 300": {"proposal": "de:0.3,values:0.7", "resampling": "boltzmann",
                                               "resample_interval": 300},
    "per-chain, covariance:0.4": {"proposal": "covariance:0.4,de:0.3,values:0.3"},
    **{f"population, target_ess {ess}" + (" (AnnealConfig())" if ess == 0.8 else ""): {**LEARNED, "target_ess": ess}
       for ess in (0.5, 0.7, 0.8, 0.85, 0.9, 0.97)},
    "population, target_ess 0.9, 50 sweeps": {**LEARNED, "target_ess": 0.9, "sweeps_per_temperature": 50,
                                              "covariance_interval": 50},
    "population, target_ess 0.9, 20 sweeps": {**LEARNED, "target_ess": 0.9, "sweeps_per_temperature": 20,
                                              "covariance_interval": 20},
    "population, target_ess 0.9, covariance:0.8": {**LEARNED, "target_ess": 0.9,
                                                   "proposal": "covariance:0.8,values:0.2"},
    "population, target_ess 0.9, de-whole": {**LEARNED, "target_ess": 0.9,
                                             "proposal": "covariance:0.6,de-whole:0.2,values:0.2"},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dims", type=int, nargs="+", default=[10, 30])
    parser.add_argument("--functions", nargs="+", default=list(functions.BENCHMARKS), choices=list(functions.ALL))
    parser.add_argument("--seeds", type=int, default=1, help="seeds 0, 1, ... of the starts and streams")
    parser.add_argument("--with-cma", action="store_true", help="also CMA-ES and sep-CMA-ES (4 strategies of 16)")
    parser.add_argument("--evaluations", type=int, default=20000, help="per chain")
    parser.add_argument("--variants", nargs="+", default=None, help="labels (or their starts) of the variants to run")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    rows = []
    peers = {"CMA-ES": "cmaes", "sep-CMA-ES": "sep-cmaes"} if args.with_cma else {}
    for label, algorithm in peers.items():
        for name in args.functions:
            for dim in args.dims:
                medians = [float(np.median(function_benchmark.evolution_strategy(name, dim, args.evaluations, 64, seed,
                                                                                 algorithm)[0]))
                           for seed in range(args.seeds)]
                rows += [{"variant": label, "function": name, "dim": dim, "seed": seed, "median": m}
                         for seed, m in enumerate(medians)]
                print(f"{label} | {name} {dim}: median {' / '.join(f'{m:.3g}' for m in medians)}"
                      + (f" (median over seeds {np.median(medians):.3g})" if args.seeds > 1 else ""), flush=True)
    for label, settings in VARIANTS.items():
        if args.variants is not None and not any(label.startswith(v) for v in args.variants):
            continue
        config = dataclasses.replace(anneal.PER_CHAIN, **settings)
        for name in args.functions:
            for dim in args.dims:
                medians = []
                for seed in range(args.seeds):
                    values, seconds = function_benchmark.ours(name, dim, args.evaluations, 64, seed, config)
                    rows.append({"variant": label, "function": name, "dim": dim, "seed": seed,
                                 "median": float(np.median(values)), "best": float(values.min()), "seconds": seconds})
                    medians.append(rows[-1]["median"])
                print(f"{label} | {name} {dim}: median {' / '.join(f'{m:.3g}' for m in medians)}"
                      + (f" (median over seeds {np.median(medians):.3g})" if args.seeds > 1 else ""), flush=True)
    if args.out is not None:
        files.atomic_write_json(args.out, {"rows": rows})


if __name__ == "__main__":
    main()
