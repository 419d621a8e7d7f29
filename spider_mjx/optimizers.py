"""The registry of population optimizers: a name (as in ``--optimizer``) -> its module.

Every module has the shape that :mod:`spider_mjx.search` describes (``Config``, ``State``,
``init``, ``make_chunk``, ``SERIES``, ``from_choice``, ``run_figures``, ``VERB``, ``NEEDS_GRADIENTS``), which
:class:`Optimizer` states as a typed contract, so the host loop, checkpoints, the population and the run directory
treat them all alike: a new optimizer is its module and its line in ``OPTIMIZERS``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from spider_mjx import anneal, bipop, evolution, gradient


class Optimizer(Protocol):
    """What the host loop (``driver.run``), checkpoints and runs need of an optimizer module."""

    Config: type
    State: type
    SERIES: tuple[str, ...]

    def init(self, energy_fn: Callable, x0, *, key, config, chain_params=None) -> Any: ...

    def make_chunk(self, energy_fn: Callable, config) -> Callable: ...

    VERB: str
    NEEDS_GRADIENTS: bool

    def from_choice(self, name: str, annealing, **choice) -> Any: ...

    def run_figures(self, state) -> dict: ...


OPTIMIZERS: dict[str, Optimizer] = {
    "sa": anneal,
    "cmaes": evolution,
    "sep-cmaes": evolution,
    "openes": evolution,
    "lm-ma-es": evolution,
    "cr-fm-nes": evolution,
    "bipop-cmaes": bipop,
    "gradient": gradient,
}
NAMES = tuple(OPTIMIZERS)
ANNEALER = "sa"
"""The annealer's name (its presets are ``annealing.ANNEALERS``)."""
DEFAULT = ANNEALER
"""The optimizer of a run that names none."""


def module(optimizer: str) -> Optimizer:
    """The module implementing ``optimizer`` (one of ``NAMES``)."""
    if optimizer not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {optimizer!r}; choose one of: {', '.join(NAMES)}.")
    return OPTIMIZERS[optimizer]


def config(optimizer: str, annealing, **choice):
    """``optimizer``'s config from ``annealing`` (the annealer's whole config, of which the others take the budget and
    chunking) and the command line's common settings (``population_size``, ``std_init``, ``learning_rate``: each
    module takes those it has)."""
    return module(optimizer).from_choice(optimizer, annealing, **choice)


def verb(optimizer: str) -> str:
    """How a run's progress names what ``optimizer`` does."""
    return module(optimizer).VERB.format(name=optimizer)
