"""Model registry: ``load(name, **overrides)`` returns a spider with a common contract.

Every model has ``name``, ``control_shape``, ``control_low``, ``control_high``,
``body_length_m``, ``term_scales`` (reference magnitudes for the objective), a pure jittable
``terms(controls)`` ((B, *control_shape) -> dict of (B,) arrays), a validated jitted
``evaluate(controls)`` and ``trajectory(table, seconds=None)`` for replay.
"""

from __future__ import annotations

import importlib

_REGISTRY = {
    "pointmass": "spider_mjx.models.pointmass",
    "mjx": "spider_mjx.models.rigid",
}
NAMES = tuple(_REGISTRY)


def load(name: str, **overrides):
    if name not in _REGISTRY:
        raise ValueError(f"unknown model {name!r}; choose one of: {', '.join(NAMES)}.")
    return importlib.import_module(_REGISTRY[name]).load(**overrides)
