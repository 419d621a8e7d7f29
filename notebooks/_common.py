"""Shared set-up of the analysis notebooks: which run directory to read, where figures go."""

import json
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

RUN = Path(os.environ.get("SPIDER_RUN", "runs/exp1"))
FIGURES = Path(os.environ.get("SPIDER_FIGURES", "notebooks/figures"))
FIGURES.mkdir(parents=True, exist_ok=True)


def load_config() -> dict:
    if not (RUN / "config.json").is_file():
        raise FileNotFoundError(f"{RUN} is not a run directory: set SPIDER_RUN to one written by spider-mjx.")
    return json.loads((RUN / "config.json").read_text())


def save(fig, name: str) -> Path:
    path = FIGURES / f"{RUN.name}_{name}.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return path
