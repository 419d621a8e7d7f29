"""Footfall diagrams of the validated best gait of every setting of one or more sweeps, side by side.

Usage:
    python experiments/footfall_figure.py data/exp1_walk_gpu data/exp2_zero_mean_cpu --out docs/figures/footfall.png

For each run directory (one column each), every objective setting's best validated chain
(``spider_mjx.validation.best_of`` of the setting's validated chains in summary.json) is replayed
for the validation's seconds in the model's reference simulator (MuJoCo C for the rigid spider),
as the validation classified it, and the last ``--last-s`` seconds of its feet are drawn.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from spider_mjx import files, models, validation
from spider_mjx.viz import plots


def panels(run_dir: Path) -> list[dict]:
    """One footfall panel per objective setting of a finished, validated run directory."""
    config = json.loads((run_dir / "config.json").read_text())
    summary = json.loads((run_dir / "summary.json").read_text())
    rows = summary["validation"]["chains"]
    controls = np.load(run_dir / "best_controls.npz")["controls"]
    model = models.load_saved(config, duration_s=summary["validation"]["seconds"])
    if model.reference_simulator:
        model = models.variant(model, **model.reference_simulator)
    out = []
    for label in dict.fromkeys(r["label"] for r in rows):
        best = validation.best_of([r for r in rows if r["label"] == label])
        record = model.trajectory(controls[best["chain"]])
        out.append({"title": f"{config['model']} {label}, {best['speed_body_lengths_per_s']:.2f} BL/s",
                    "contact": record.foot_contact[record.scored], "time_s": record.time_s[record.scored],
                    "legs": model.legs})
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, help="finished, validated run directories (one column each)")
    parser.add_argument("--out", type=Path, required=True, help="PNG to write")
    parser.add_argument("--last-s", type=float, default=3.0, help="seconds of the end of each validation to draw")
    args = parser.parse_args(argv)
    columns = [panels(run_dir) for run_dir in args.runs]
    height = max(len(c) for c in columns)
    padded = [p for c in columns for p in c + [None] * (height - len(c))]
    files.atomic_write_bytes(args.out, plots.footfall_png(padded, columns=len(columns), last_s=args.last_s))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
