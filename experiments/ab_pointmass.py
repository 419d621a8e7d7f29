"""The point-mass evaluator of this tree against another commit's, timed side by side in one process.

Usage (the device's copy of the tree has no git history, so the baseline travels as a file):
    git show main:spider_mjx/models/pointmass.py > experiments/pointmass_main.py
    python experiments/ab_pointmass.py --baseline experiments/pointmass_main.py --batches 16384 65536 262144 \
        --out runs/ab_pointmass.json

The baseline module is imported beside the current one (it must run against the current package); it is the
single-file ``pointmass.py`` of a commit from before ``models/pointmass/`` became a package. For later commits,
``experiments/ab_trees.py`` compares whole trees.
Both evaluate the same random tables (``models.load("pointmass", duration_s=...).evaluate(tables, validate=False)``),
timed by ``spider_mjx.bench.timed`` (first call incl. compile, median of 3), alternating A, B, A, B;
the terms' largest differences are reported per term.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path


def load_baseline(path: Path):
    spec = importlib.util.spec_from_file_location("pointmass_baseline", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["pointmass_baseline"] = module  # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)
    return module


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, required=True, help="the baseline's pointmass.py")
    parser.add_argument("--batches", type=int, nargs="+", default=[16384, 65536])
    parser.add_argument("--duration-s", type=float, default=1.0, help="scored seconds (after the settle phase)")
    parser.add_argument("--out", type=Path, default=Path("runs/ab_pointmass.json"))
    args = parser.parse_args()
    if not args.baseline.is_file():
        parser.error(f"--baseline {args.baseline} is not a file.")
    if min(args.batches) < 1 or args.duration_s <= 0:
        parser.error("--batches must be positive and --duration-s > 0.")

    import jax
    import numpy as np

    from spider_mjx import bench, files
    from spider_mjx.models import pointmass

    modules = {f"baseline ({args.baseline.name})": load_baseline(args.baseline), "this tree": pointmass}
    result = {"device": jax.devices()[0].device_kind, "baseline": str(args.baseline), "rows": [], "max_term_difference": {}}
    for batch in args.batches:
        models = {name: module.load(duration_s=args.duration_s) for name, module in modules.items()}
        tables = jax.numpy.asarray(bench.random_tables(models["this tree"], batch))
        seconds = bench.simulated_seconds(models["this tree"])
        for _ in range(2):
            for name, model in models.items():
                first, median = bench.timed(lambda t: model.evaluate(t, validate=False), tables)
                row = {"module": name, "batch": batch, "first_call_s": first, "median_s": median,
                       "candidate_sim_s_per_s": batch * seconds / median}
                result["rows"].append(row)
                print(json.dumps(row), flush=True)
        terms = [jax.device_get(model.evaluate(tables, validate=False)) for model in models.values()]
        result["max_term_difference"][str(batch)] = {k: float(np.abs(terms[0][k] - terms[1][k]).max()) for k in terms[1]}
    files.atomic_write_json(args.out, result)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
