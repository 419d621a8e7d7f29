"""The bench's point-mass and rigid MJX rows of another tree of the package beside this one's, in one process each.

Usage (on the GPU; the device's copy has no git history, so the other tree travels as files):
    mkdir -p .ab/old && git archive 1af32d5 spider_mjx | tar -x -C .ab/old
    python experiments/ab_trees.py --baseline .ab/old --out data/ab_restructure_h100.json

Each tree runs twice, in a fresh interpreter whose ``spider_mjx`` is that tree's, through the same
calls of its ``bench`` module (the rows of ``spider-mjx bench``): point-mass at 16,384 and 65,536
candidates, rigid MJX at 4,096 and 16,384 (not with ``--pointmass-only``), 1 s scored, median of 3 after the compile.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROWS = """
import json, sys
from spider_mjx import bench
rows = bench.pointmass_rows([16384, 65536], 1.0, 3)
# Trees before the warp backend have rigid_mjx_rows(batches, duration_s, repeats); later ones rigid_rows(model, ...).
if "rigid" not in sys.argv[1:]:
    pass
elif hasattr(bench, "rigid_mjx_rows"):
    rows += bench.rigid_mjx_rows([4096, 16384], 1.0, 3)
else:
    from spider_mjx import models
    rows += bench.rigid_rows(models.load("rigid", backend="mjx", duration_s=1.0), [4096, 16384], 3)
print("FROM", bench.__file__)
print("ROWS" + json.dumps(rows))
"""


def rows_of(tree: Path, rigid: bool = True) -> list[dict]:
    env = {**os.environ, "PYTHONPATH": f"{tree.resolve()}:{os.environ.get('PYTHONPATH', '')}"}
    # Run outside the checkout, so that the current directory's package does not shadow the tree's.
    done = subprocess.run([sys.executable, "-c", ROWS] + (["rigid"] if rigid else []), env=env, capture_output=True,
                          text=True, cwd="/tmp")
    line = next((l for l in done.stdout.splitlines() if l.startswith("ROWS")), None)
    if line is None:
        raise SystemExit(done.stderr[-3000:])
    print(next(l for l in done.stdout.splitlines() if l.startswith("FROM")), flush=True)
    return json.loads(line[4:])


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline", type=Path, required=True, help="a folder holding the other tree's spider_mjx/")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--pointmass-only", action="store_true", help="the point-mass rows alone")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    result = {}
    for name, tree in (("before", args.baseline), ("after", Path(__file__).resolve().parents[1])):
        for repeat in range(args.repeats):
            result.setdefault(name, []).append(rows_of(tree, not args.pointmass_only))
            for row in result[name][-1]:
                print(name, repeat, row["row"], row["batch"], f"{row.get('candidate_sim_s_per_s', 0):.4g}", flush=True)
    import jax

    result["device"] = str(jax.devices()[0].device_kind)
    if args.out is not None:
        from spider_mjx import files

        files.atomic_write_json(args.out, result)
    return result


if __name__ == "__main__":
    main()
