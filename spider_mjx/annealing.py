"""The annealer's settings: ``AnnealConfig`` (its fields, their checks and the per-chain ones) and ``PAPER``, the
paper's annealer. ``spider_mjx.anneal`` describes what each setting does to the search."""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar, Literal

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx import proposals, search
from spider_mjx.legs import Legs

MIN_POPULATION_GROUP = 4
"""Chains a group needs for population moves (two halves of two) and a learned covariance; a smaller group draws from
the other kernels."""
UNIT_INTERVALS = {"rejection_ratio": True, "move_fraction": True, "auto_acceptance": False,
                  "target_acceptance": False, "adaptation_rate": True, "target_ess": False, "final_acceptance": False,
                  "schedule_rate": True}
"""The settings that are fractions: each lies in (0, 1] (True) or (0, 1) (False)."""
CHOICES = {"step_tails": ("gaussian", "cauchy"), "step_adaptation": ("off", "one-fifth"),
           "restart": ("revert", "population-best"), "resampling": ("off", "boltzmann"),
           "schedule": ("accepts", "acceptance", "population")}
"""The settings that name one of a few choices (their ``Literal`` annotations say the same)."""


@dataclasses.dataclass(frozen=True)
class AnnealConfig(search.SearchConfig):
    """Hyper-parameters of the annealer.

    The defaults are the best general-purpose annealer measured on the standard and the rotated test
    functions (docs/baselines.md): population annealing (one temperature per group, lowered every 100
    iterations as far as an effective sample size of 80% allows, then resampled), with 40% of the
    proposals stepping with the group's learned covariance, 30% along the differences of its chains
    (``de``) and 30% Cauchy steps on one coordinate at a time (and each other with probability 1%), of a
    scale drawn log-uniformly from 1e-5 of the box to the whole box. :data:`PER_CHAIN` is the general
    annealer before it learned from its population (each chain on the paper's cooling and revert);
    :data:`PAPER` is the paper's annealer.
    """

    PER_CHAIN: ClassVar[tuple[str, ...]] = ("cooling_factor", "initial_temperature")
    """The settings that take one value for every chain, or one per chain (a sweep's settings give them)."""
    FROM_RUN: ClassVar[tuple[str, ...]] = ("low", "high", "table_shape", "legs", "group_size")
    """The settings a run gives the annealer itself, never a flag or a config's key: the box and the table's shape
    come from the model and the controls, so do the body's legs, the groups from the population's settings."""

    initial_temperature: float | tuple[float, ...] | None = None
    """T0 in energy units (one, or one per chain); None picks it from sampled uphill moves."""
    cooling_factor: float | tuple[float, ...] = 0.95
    """Temperature multiplier per annealing step (paper: 0.95); one, or one per chain."""
    accepts_per_temperature: int = 10
    """Accepted solutions per annealing step (paper: 10)."""
    rejection_ratio: float = 0.998
    """Revert when a window's rejection ratio exceeds this (paper: 0.998)."""
    rejection_window: int = 1000
    """Proposals per tumbling window of the rejection ratio."""
    step_size: float = 1.0
    """Largest proposal standard deviation, as a fraction of (high - low)."""
    min_step_size: float = 1e-5
    """Smallest proposal standard deviation, as a fraction of (high - low)."""
    move_fraction: float = 0.01
    """Probability that a coordinate is perturbed by the ``values`` and ``de`` kernels (one is in any case)."""
    step_tails: Literal["gaussian", "cauchy"] = "cauchy"
    """Distribution of the ``values`` kernel's steps: Gaussian, or Cauchy (heavy-tailed, for distant basins)."""
    proposal: str | tuple = "covariance:0.4,de:0.3,values:0.3"
    """The proposal kernels and their probabilities, "name:p,..." (``spider_mjx.proposals.NAMES``), or a tuple of
    (kernel, probability) pairs of the caller's own symmetric kernels ``(key, x, scale, low, high) -> x'``."""
    table_shape: tuple[int, int] | None = None
    """(functions, values per cycle) of a solution seen as a periodic control table (the table kernels need it)."""
    legs: Legs | None = None
    """The body's legs, whose functions the leg-grouped table kernels (``mirror-...``, ``tetrapod-...``) move together."""
    step_adaptation: Literal["off", "one-fifth"] = "off"
    """Proposal scales: drawn log-uniformly in [min_step_size, step_size] (off), or adapted per chain and kernel to
    ``target_acceptance`` (one-fifth)."""
    target_acceptance: float = 0.2
    """one-fifth: the acceptance ratio each chain's kernel scales are adapted to."""
    adaptation_rate: float = 0.2
    """one-fifth: change of a kernel's log-scale on an accept."""
    restart: Literal["revert", "population-best"] = "revert"
    """When a rejection window fires: revert to the previous solution (the paper's), or restart from the best
    solution of the chain's group."""
    group_size: int | None = None
    """Consecutive chains of one objective setting (None: all chains): population moves, restarts from the group's
    best and resampling stay inside a group."""
    resampling: Literal["off", "boltzmann"] = "off"
    """Population annealing: every resample_interval iterations each group's chains are resampled by the Boltzmann
    weights of the cooling since the last resampling (off: the chains never copy each other's solutions)."""
    resample_interval: int = 100
    """boltzmann resampling: iterations between two resamplings."""
    schedule: Literal["accepts", "acceptance", "population"] = "population"
    """Cooling: the paper's (cooling_factor after accepts_per_temperature accepts, each chain its own), each chain's
    temperature steered so that its acceptance follows a path from auto_acceptance down to final_acceptance over the
    iterations (acceptance), or population annealing (population): a group shares one temperature, lowered every
    sweeps_per_temperature iterations as far as its reweighting keeps target_ess, then resampled (no reverts)."""
    sweeps_per_temperature: int = 100
    """population schedule: Metropolis proposals of every chain at each temperature."""
    target_ess: float = 0.8
    """population schedule: the effective sample size, as a share of the group, that each temperature step's
    reweighting keeps."""
    covariance_interval: int = 100
    """covariance kernel: iterations between two estimates of each group's covariance (held fixed in between, so the
    kernel is symmetric)."""
    final_acceptance: float = 0.01
    """acceptance schedule: the acceptance ratio the path reaches at the last iteration."""
    schedule_rate: float = 0.05
    """acceptance schedule: change of log T per proposal (down on an accept, up on a reject)."""
    auto_temperature_rounds: int = 8
    """Proposals per chain used to pick T0 when initial_temperature is None."""
    auto_acceptance: float = 0.8
    """Acceptance probability of the mean uphill move at T0 when it is picked automatically."""

    def __post_init__(self):
        super().__post_init__()
        search.check_numbers({name: getattr(self, name) for name in ("step_size", "min_step_size", *UNIT_INTERVALS)})
        search.check_positive_integers(self, ("accepts_per_temperature", "rejection_window", "auto_temperature_rounds",
                                               "resample_interval", "sweeps_per_temperature", "covariance_interval"))
        self.check_per_chain_values()
        if not 0 < self.step_size < math.inf:
            raise ValueError(f"step_size must be a positive finite number, got {self.step_size!r}.")
        if not 0 < self.min_step_size <= self.step_size:
            raise ValueError(f"min_step_size must lie in (0, step_size], got {self.min_step_size!r}.")
        for name, closed in UNIT_INTERVALS.items():
            value = getattr(self, name)
            if not (0 < value <= 1 if closed else 0 < value < 1):
                raise ValueError(f"{name} must lie in (0, 1{']' if closed else ')'}, got {value!r}.")
        for name, choices in CHOICES.items():
            if getattr(self, name) not in choices:
                said = ", ".join(choices[:-1]) + " or " + choices[-1]
                raise ValueError(f"{name} must be {said}, got {getattr(self, name)!r}.")
        if self.schedule == "population" and np.ndim(self.cooling_factor) == 1:
            raise ValueError("cooling_factor per chain needs `schedule` accepts: the population schedule cools each "
                             "group by its effective sample size, not by a factor.")
        if self.schedule == "population" and self.resampling != "off":
            raise ValueError("`schedule` population resamples at every temperature step: `resampling` must be off.")
        self.check_layout()

    def check_per_chain_values(self) -> None:
        """Refuse a per-chain setting (``PER_CHAIN``) that is not a number or a 1-D list of numbers, a temperature
        that is not positive and finite, and a cooling factor outside (0, 1]."""
        per_chain = {name: getattr(self, name) for name in self.PER_CHAIN if getattr(self, name) is not None}
        for name, value in per_chain.items():
            values = np.asarray(value, dtype=object).reshape(-1)
            if values.size == 0 or np.asarray(value).ndim > 1 or any(
                    isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) or math.isnan(v)
                    for v in values):
                raise ValueError(f"{name} must be a number or a 1-D list of numbers, got {value!r}.")
        t0 = np.asarray(self.initial_temperature if self.initial_temperature is not None else 1.0, np.float64)
        if not np.all((t0 > 0) & (t0 < math.inf)):
            raise ValueError(f"initial_temperature must be positive and finite (or None), got {self.initial_temperature!r}.")
        cooling = np.asarray(self.cooling_factor, np.float64)
        if not np.all((cooling > 0) & (cooling <= 1)):
            raise ValueError(f"cooling_factor must lie in (0, 1], got {self.cooling_factor!r}.")

    def check_layout(self) -> None:
        """Refuse groups and a table shape that are not positive integers, and a mixture that cannot propose."""
        if self.group_size is not None:
            search.check_positive_integers(self, ("group_size",))
        if self.table_shape is not None and (len(self.table_shape) != 2 or any(
                isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0 for n in self.table_shape)):
            raise ValueError(f"table_shape must be two positive integers (functions, values), got {self.table_shape!r}.")
        mixture = self.mixture  # refuses a bad proposal
        if mixture.population.all():
            raise ValueError(f"proposal {self.proposal!r} has only population kernels ({', '.join(mixture.names)}): "
                             "the half of a group that gives the differences needs another kernel (values, say).")
        if self.table_shape is not None:
            self.check_table_kernels()

    @property
    def mixture(self) -> proposals.Mixture:
        """The proposal's kernel names and probabilities (a caller's own kernels are named custom-0, ...)."""
        if isinstance(self.proposal, str):
            return proposals.parse_mixture(self.proposal)
        pairs = tuple(self.proposal)
        if not pairs or any(not (isinstance(p, tuple) and len(p) == 2 and callable(p[0])) for p in pairs):
            raise ValueError("proposal must be a string or a tuple of (kernel, probability) pairs.")
        weights = [float(p[1]) for p in pairs]
        if not all(0 < w < math.inf for w in weights):
            raise ValueError("the probabilities of the proposal kernels must be positive numbers.")
        return proposals.Mixture(tuple(f"custom-{i}" for i in range(len(pairs))),
                                 tuple(w / sum(weights) for w in weights))

    def kernels(self) -> tuple[proposals.Kernel, ...]:
        if isinstance(self.proposal, str):
            return proposals.kernels(self.mixture, self.table_shape, self.legs, self.move_fraction, self.step_tails)
        return tuple(kernel for kernel, _ in self.proposal)

    def check_table_kernels(self) -> None:
        """Refuse (one sentence) a named table kernel that ``table_shape`` cannot take (or that has none)."""
        if isinstance(self.proposal, str):
            for name in self.mixture.names:
                proposals.check_table(name, self.table_shape, self.legs)

    def check_chains(self, chains: int, dim: int) -> None:
        """Refuse settings that do not fit ``chains`` solutions of ``dim`` coordinates (one sentence)."""
        self.check_per_chain(chains)
        self.check_table_kernels()
        if self.table_shape is not None and int(np.prod(self.table_shape)) != dim:
            raise ValueError(f"table_shape {tuple(self.table_shape)} does not hold the {dim} coordinates of a solution.")
        size = self.group_size or chains
        if chains % size:
            raise ValueError(f"{chains} chains do not split into groups of {self.group_size}.")
        mixture = self.mixture
        if size < MIN_POPULATION_GROUP and (mixture.population | mixture.learned).all():
            raise ValueError(f"proposal {self.proposal!r} learns from the chains of a group, which needs at least "
                             f"{MIN_POPULATION_GROUP} chains, not {size}: add a kernel of its own (values, say).")


    @property
    def max_window_rejections(self) -> int:
        """Largest rejection count a closed window may hold without a revert (exact integer test)."""
        return math.floor(self.rejection_ratio * self.rejection_window + 1e-9)

    def check_per_chain(self, chains: int) -> None:
        """Refuse (one sentence) a per-chain setting (``PER_CHAIN``) whose list is not one value per chain."""
        for name in self.PER_CHAIN:
            value = getattr(self, name)
            if value is not None and np.ndim(value) == 1 and len(value) != chains:
                raise ValueError(f"{name} gives {len(value)} values for {chains} chains: give one value, or one per "
                                 "chain.")

    def per_chain(self, name: str, chains: int) -> jax.Array:
        """A per-chain setting broadcast to (chains,) float32, refusing a list of the wrong length."""
        self.check_per_chain(chains)
        return jnp.broadcast_to(jnp.asarray(np.asarray(getattr(self, name), np.float32)), (chains,))

    @property
    def initial_evaluations(self) -> int:
        """Evaluations per chain spent by ``init``: x0, plus the proposals that pick an automatic T0."""
        return 1 + (self.auto_temperature_rounds if self.initial_temperature is None else 0)

    def chain_settings(self) -> dict[str, tuple]:
        """The per-chain settings (``PER_CHAIN``) given one value per chain."""
        return {key: getattr(self, key) for key in self.PER_CHAIN if isinstance(getattr(self, key), tuple)}

    def for_run(self, space: search.RunSpace) -> "AnnealConfig":
        """The box, the table's shape and the body's legs for the table kernels, the groups (population moves, restarts, resampling)
        of one setting's chains, and on vectors that are not a table's values the coefficient kernels in place of
        the table kernels of ``TABLE_PROPOSAL``."""
        derived = {**space.box(), "table_shape": space.table_shape, "legs": space.legs,
                   "group_size": space.chains_per_setting}
        if not space.table_kernels and self.proposal == TABLE_PROPOSAL:
            derived["proposal"] = COEFFICIENT_PROPOSAL
        return dataclasses.replace(self, **derived)

    def check_run(self, space: search.RunSpace) -> None:
        """Refuse a kernel on tables where the run searches other coordinates, and a per-chain list of the wrong
        length."""
        if not space.table_kernels:
            moves = [n for n in self.mixture.names if n.endswith(("bump", "shift"))]
            if moves:
                raise ValueError(f"`proposal` kernel {moves[0]} changes the values of a table, but `controls` "
                                 f"{space.controls} searches other coordinates: use the values or function kernels.")
        self.check_per_chain(space.chains)


PAPER = AnnealConfig(step_size=0.1, min_step_size=1e-4, move_fraction=1.0, step_tails="gaussian", proposal="values",
                     schedule="accepts")
"""The paper's annealer: Gaussian steps of every coordinate of up to 10% of the box (down to 1e-4), 0.95 cooling per
10 accepts, the revert after a window of 99.8% rejections, every chain on its own."""
PER_CHAIN = AnnealConfig(proposal="de:0.5,values:0.5", schedule="accepts")
"""The general annealer before it learned from its population: the paper's cooling and revert per chain, half of the
proposals along the differences of the group's chains, half Cauchy steps on one coordinate at a time."""

TABLE_PROPOSAL = "bump:0.21,mirror-bump:0.14,tetrapod-bump:0.14,shift:0.07,values:0.14,de:0.3"
"""The annealer's proposals on control tables: smooth bumps on one function, on a leg and its mirror, on a tetrapod,
phase shifts, Gaussian steps on 5% of the values, and steps along the differences of the setting's chains
(docs/baselines.md measures the choice)."""
COEFFICIENT_PROPOSAL = "values:0.7,de:0.3"
"""The annealer's proposals on vectors that are not tables (``--controls fourier:K`` or ``posture``), where bumps and
shifts do not apply."""
PAPER_ANNEALING = dataclasses.replace(PAPER, move_fraction=0.05)
"""The paper's annealer on control tables (``--annealer paper``): Gaussian steps on 5% of the values, each chain on its
own."""
PER_CHAIN_ANNEALING = dataclasses.replace(PAPER_ANNEALING, proposal=TABLE_PROPOSAL, resampling="boltzmann")
"""The spiders' annealer before population annealing proper (``--annealer per-chain``): the paper's cooling and revert
per chain, the mixture of table kernels with population moves, and the chains resampled by the Boltzmann weights of
their mean cooling every 100 iterations."""
DEFAULT_ANNEALING = dataclasses.replace(PAPER_ANNEALING, proposal=TABLE_PROPOSAL, schedule="population",
                                        sweeps_per_temperature=50, target_ess=0.95)
"""The annealer's settings for the spiders, unless a run says otherwise: population annealing (a setting's chains
share one temperature, lowered every 50 iterations as far as an effective sample size of 95% allows, then resampled),
with the mixture of table kernels and population moves (docs/baselines.md measures the choice)."""
ANNEALERS = {"default": DEFAULT_ANNEALING, "per-chain": PER_CHAIN_ANNEALING, "paper": PAPER_ANNEALING}
"""The annealer presets of ``--annealer``."""


SHARED_ANNEALING = ("iterations", "chunk_size")
"""The fields of an ``AnnealConfig`` that every optimizer takes (its budget and chunking); the rest are the
annealer's own."""


def shared_settings(config: AnnealConfig) -> dict:
    """The budget and chunking of ``config`` that every optimizer takes (``SHARED_ANNEALING``)."""
    return {name: getattr(config, name) for name in SHARED_ANNEALING}
