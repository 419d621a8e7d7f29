"""The evolution strategies alone on the benchmark's test functions: the rows of ``spider-mjx bench --groups
functions`` for some strategies and functions, without re-running the others.

    python experiments/function_strategies.py --methods LM-MA-ES CR-FM-NES --out data/optimizers/strategies_cpu/large_scale.json
    python experiments/function_strategies.py --methods BIPOP-CMA-ES --functions rotated-ellipsoid rosenbrock \
        rotated-rastrigin --out data/optimizers/strategies_cpu/bipop.json

The sizes are the benchmark's (``function_benchmark.run``: 64 chains, 20,000 evaluations per chain, 10 and 30
dimensions, the correlated functions in 30; BIPOP-CMA-ES ``BIPOP_RUNS`` runs of ``BIPOP_SLOTS`` slots), seed 0.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from spider_mjx import files, function_benchmark, functions
from spider_mjx.tables import format_table


def rows_of(methods: list[str], names: list[str], evaluations: int, chains: int) -> list[dict]:
    rows = []
    for name, dim in function_benchmark.pairs((10, 30), tuple(names), (30,)):
        for method in methods:
            print(f"{name}, {dim} dimensions: {method} ...", flush=True)
            values, seconds = function_benchmark.STRATEGIES[method](name, dim, evaluations, chains, 0)
            rows.append({"function": name, "dim": dim, "method": method, "runs": len(values),
                         "median": float(np.median(values)), "best": float(np.min(values)),
                         "worst": float(np.max(values)), "seconds": seconds})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", nargs="+", required=True,
                        choices=list(function_benchmark.STRATEGIES))
    parser.add_argument("--functions", nargs="+", default=list(functions.ALL), choices=list(functions.ALL))
    parser.add_argument("--evaluations", type=int, default=20000)
    parser.add_argument("--chains", type=int, default=64)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    files.check_writable(args.out, "--out", create_folder=True)
    rows = rows_of(args.methods, args.functions, args.evaluations, args.chains)
    print(format_table(rows, function_benchmark.COLUMNS))
    files.atomic_write_json(args.out, {"rows": rows, "evaluations": args.evaluations, "chains": args.chains})
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
