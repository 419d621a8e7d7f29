"""Model registry: ``load(name, **overrides)`` returns a spider that keeps the :class:`SpiderModel` contract.

``pointmass`` is Experiment I (naive physics), ``rigid`` Experiment II (MuJoCo MJX, or MuJoCo C
with ``backend="mujoco"``). Overrides are fields of the model's config dataclass. A model's package is imported when
it is first asked for, so a point-mass user never loads MuJoCo.
"""

from __future__ import annotations

import dataclasses
import importlib
from types import ModuleType

from spider_mjx.models.contract import Capabilities, Drawing, SpiderModel, Trajectory

PACKAGES = {"pointmass": "spider_mjx.models.pointmass", "rigid": "spider_mjx.models.rigid"}
"""Each model's package, by name: it gives ``load``, ``CAPABILITIES``, ``PRESETS``, ``DEFAULT_PRESET`` and
``SETTINGS_OF_EARLIER_RUNS``."""
NAMES = tuple(PACKAGES)
RENAMED = {"mjx": "rigid"}
"""Names the models had before, and what they are called now."""

__all__ = ["NAMES", "PACKAGES", "RENAMED", "Capabilities", "Drawing", "SpiderModel", "Trajectory", "capabilities", "check_name",
           "check_settings", "default_preset", "load", "load_saved", "package", "presets", "variant"]
SETTINGS_BEFORE_WARMUP = {"warmup_s": 0.0}
"""Settings a run directory's config.json lacks when it was written before they existed: what its run used (each
model's ``SETTINGS_OF_EARLIER_RUNS`` adds its own)."""


def check_name(name: str) -> str:
    """``name`` if it names a model, else ValueError in one sentence (naming the new name of an old one)."""
    if name in RENAMED:
        raise ValueError(f"the model {name!r} is now called {RENAMED[name]!r}: use `model` {RENAMED[name]} "
                         f"(and `backend` mjx|mujoco|warp for its simulator).")
    if name not in PACKAGES:
        raise ValueError(f"unknown model {name!r}; choose one of: {', '.join(NAMES)}.")
    return name


def package(name: str) -> ModuleType:
    """The package of the model ``name``, imported at its first use."""
    return importlib.import_module(PACKAGES[check_name(name)])


def capabilities(name: str) -> Capabilities:
    """What the model ``name`` can do: its simulators, settings, start poses, gradients."""
    return package(name).CAPABILITIES


def check_settings(name: str, settings) -> None:
    """One sentence for a setting that only other models take (naming them, and why this one has none)."""
    mine = capabilities(name)
    for key in settings:
        if key in mine.setting_names:
            continue
        others = [other for other in NAMES if key in capabilities(other).setting_names]
        if others:
            why = mine.missing.get(key)
            raise ValueError(f"{key} applies to the {' and '.join(others)} model only, not {name}"
                             f"{f' ({why})' if why else ''}.")


def load(name: str, **overrides) -> SpiderModel:
    """The model ``name`` with settings of its config replaced (one sentence for one it does not take)."""
    check_settings(name, overrides)
    return package(name).load(**overrides)


def load_saved(saved: dict, **overrides) -> SpiderModel:
    """The model a run directory's ``config.json`` names (its ``model`` and ``model_config``, a renamed model under
    its new name), with any settings overridden."""
    name = RENAMED.get(saved["model"], saved["model"])
    earlier = {**SETTINGS_BEFORE_WARMUP, **package(name).SETTINGS_OF_EARLIER_RUNS}
    return load(name, **{**earlier, **saved["model_config"], **overrides})


def variant(model: SpiderModel, **overrides) -> SpiderModel:
    """The same model with some settings of its config replaced (a longer window, a perturbed start)."""
    return load(model.name, **{**dataclasses.asdict(model.config), **overrides})


def presets(name: str) -> dict:
    """The named objective weights of a model (the paper's settings), by preset name."""
    return package(name).PRESETS


def default_preset(name: str) -> str:
    return package(name).DEFAULT_PRESET
