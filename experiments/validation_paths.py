"""The paths of a run's validated chains over their validation, seen from above: which gaits walk straight.

Usage:
    python experiments/validation_paths.py RUN_DIR --out docs/figures/validation_paths.png

Reads the run's ``summary.json`` (its ``validation``) and ``best_controls.npz``, replays each validated chain for
the validation's seconds (in the reference simulator where the model has one, as the validation does) and draws
the cephalothorax's path from the start of the scored window, straight chains in colour, the others grey.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from spider_mjx import models  # noqa: E402


def main(argv=None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    config = json.loads((args.run / "config.json").read_text())
    validated = json.loads((args.run / "summary.json").read_text())["validation"]
    controls = np.load(args.run / "best_controls.npz")["controls"]
    model = models.load_saved(config, duration_s=validated["seconds"])
    model = models.variant(model, **model.reference_simulator) if model.reference_simulator else model
    fig, ax = plt.subplots(figsize=(8, 4))
    for chain in validated["chains"]:
        trajectory = model.trajectory(controls[chain["chain"]])
        path = trajectory.body_position_m[trajectory.time_s >= 0, :2]
        path = path - path[0]
        label = (f"chain {chain['chain']}: {chain['speed_body_lengths_per_s']:.2f} BL/s, "
                 f"{chain['heading_change_rad']:+.2f} rad")
        style = {"lw": 2} if chain["straight"] else {"color": "0.6", "lw": 1, "ls": "--"}
        ax.plot(path[:, 0], path[:, 1], label=label, **style)
    ax.set(xlabel="forward x (m)", ylabel="lateral y (m)", aspect="equal",
           title=f"{config['model']}: validated chains over {validated['seconds']:g} s (dashed: not straight)")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return args.out


if __name__ == "__main__":
    main()
