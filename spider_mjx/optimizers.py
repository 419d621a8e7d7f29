"""The registry of population optimizers: a name (as in ``--optimizer``) -> its module.

Every module has the shape that :mod:`spider_mjx.search` describes (``Config``, ``State``,
``init``, ``make_chunk``, ``SERIES``), which :class:`Optimizer` states as a typed contract, so the
host loop, checkpoints and the run directory treat them all alike.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from spider_mjx import anneal, evolution, gradient


class Optimizer(Protocol):
    """What the host loop (``driver.run``), checkpoints and runs need of an optimizer module."""

    Config: type
    State: type
    SERIES: tuple[str, ...]

    def init(self, energy_fn: Callable, x0, *, key, config, chain_params=None) -> Any: ...

    def make_chunk(self, energy_fn: Callable, config) -> Callable: ...


OPTIMIZERS: dict[str, Optimizer] = {
    "sa": anneal,
    "cmaes": evolution,
    "sep-cmaes": evolution,
    "openes": evolution,
    "gradient": gradient,
}
NAMES = tuple(OPTIMIZERS)


def module(optimizer: str) -> Optimizer:
    """The module implementing ``optimizer`` (one of ``NAMES``)."""
    if optimizer not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {optimizer!r}; choose one of: {', '.join(NAMES)}.")
    return OPTIMIZERS[optimizer]
