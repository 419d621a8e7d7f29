"""Model registry: ``load(name, **overrides)`` returns a spider that keeps the :class:`SpiderModel` contract.

``pointmass`` is Experiment I (naive physics), ``rigid`` Experiment II (MuJoCo MJX, or MuJoCo C
with ``backend="mujoco"``). Overrides are fields of the model's config dataclass.
"""

from __future__ import annotations

import dataclasses

from spider_mjx.models import pointmass, rigid
from spider_mjx.models.contract import Drawing, SpiderModel, Trajectory

_REGISTRY = {"pointmass": pointmass, "rigid": rigid}
NAMES = tuple(_REGISTRY)
RENAMED = {"mjx": "rigid"}
"""Names the models had before, and what they are called now."""

__all__ = ["NAMES", "RENAMED", "Drawing", "SpiderModel", "Trajectory", "check_name", "default_preset", "load", "load_saved", "presets", "variant"]
SETTINGS_BEFORE_WARMUP = {"warmup_s": 0.0}
"""Settings a run directory's config.json lacks when it was written before they existed: what its run used (each
model's ``SETTINGS_OF_EARLIER_RUNS`` adds its own)."""


def check_name(name: str) -> str:
    """``name`` if it names a model, else ValueError in one sentence (naming the new name of an old one)."""
    if name in RENAMED:
        raise ValueError(f"the model {name!r} is now called {RENAMED[name]!r}: use --model {RENAMED[name]} "
                         f"(and --backend mjx|mujoco|warp for its simulator).")
    if name not in _REGISTRY:
        raise ValueError(f"unknown model {name!r}; choose one of: {', '.join(NAMES)}.")
    return name


def load(name: str, **overrides) -> SpiderModel:
    return _REGISTRY[check_name(name)].load(**overrides)


def load_saved(saved: dict, **overrides) -> SpiderModel:
    """The model a run directory's ``config.json`` names (its ``model`` and ``model_config``, a renamed model under
    its new name), with any settings overridden."""
    name = RENAMED.get(saved["model"], saved["model"])
    earlier = {**SETTINGS_BEFORE_WARMUP, **_REGISTRY[check_name(name)].SETTINGS_OF_EARLIER_RUNS}
    return load(name, **{**earlier, **saved["model_config"], **overrides})


def variant(model: SpiderModel, **overrides) -> SpiderModel:
    """The same model with some settings of its config replaced (a longer window, a perturbed start)."""
    return load(model.name, **{**dataclasses.asdict(model.config), **overrides})


def presets(name: str) -> dict:
    """The named objective weights of a model (the paper's settings), by preset name."""
    return _REGISTRY[check_name(name)].PRESETS


def default_preset(name: str) -> str:
    return _REGISTRY[check_name(name)].DEFAULT_PRESET
