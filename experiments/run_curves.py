"""Best energy against evaluations per chain and against wall time, for finished run directories of `spider-mjx anneal`.

Usage:
    python experiments/run_curves.py LABEL=RUN_DIR [LABEL=RUN_DIR ...] --figure docs/figures/main_job_optimizers_cpu.png

Each run's curve is the lowest best energy over its chains after every chunk (``history.npz``: ``evaluations``,
``best_energy`` and ``elapsed_s``, the seconds of optimisation so far); runs of one label (several seeds) are drawn
in one colour. Prints, per label, the mean over its runs of the final best energy and of the optimisation seconds.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def curve(run_dir: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(evaluations per chain, optimisation seconds, lowest best energy) after every chunk of a run."""
    with np.load(run_dir / "history.npz") as history:
        return (history["evaluations"][:, 0], history["elapsed_s"][:, 0], history["best_energy"].min(axis=1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", help="LABEL=RUN_DIR")
    parser.add_argument("--figure", type=Path, required=True)
    args = parser.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labelled: dict[str, list[Path]] = {}
    for item in args.runs:
        label, _, path = item.partition("=")
        if not path or not (Path(path) / "history.npz").is_file():
            parser.error(f"{item!r} is not LABEL=RUN_DIR of a finished run (with history.npz).")
        labelled.setdefault(label, []).append(Path(path))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for i, (label, dirs) in enumerate(labelled.items()):
        finals, seconds = [], []
        for j, run_dir in enumerate(dirs):
            evaluations, elapsed, best = curve(run_dir)
            style = {"color": f"C{i}", "label": label if j == 0 else None, "alpha": 0.8}
            axes[0].plot(evaluations, best, **style)
            axes[1].plot(elapsed, best, **style)
            finals.append(best[-1])
            seconds.append(elapsed[-1])
        print(f"{label}: {len(dirs)} runs, final best E {np.mean(finals):.2f} (mean), {np.mean(seconds):.0f} s of "
              "optimisation (mean)")
    axes[0].set(xlabel="evaluations per chain", ylabel="best E (lowest over the chains)")
    axes[1].set(xlabel="seconds of optimisation", ylabel="best E (lowest over the chains)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.figure, dpi=110)
    print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
