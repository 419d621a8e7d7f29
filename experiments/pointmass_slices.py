"""Point-mass throughput by slice size: one population simulated at once and in slices of each size.

Usage (on the GPU):
    python experiments/pointmass_slices.py --populations 65536 262144 --slices 8192 16384 32768 65536 \
        --out runs/pointmass_slices.json

Each row is ``spider-mjx bench``'s point-mass row (``bench.pointmass_rows``: the same random tables,
median of 3 after the compile) with ``slice_candidates=S`` (a slice of the population's size: at once).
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

    from spider_mjx import bench, files

    result = {"device": jax.devices()[0].device_kind, "duration_s": args.duration_s, "rows": []}
    for population in args.populations:
        for size in sorted({min(s, population) for s in args.slices}):
            for row in bench.pointmass_rows([population], args.duration_s, 3, slice_candidates=size):
                row["slice_candidates"] = size
                result["rows"].append(row)
                print(json.dumps(row), flush=True)
    files.atomic_write_json(args.out, result)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
