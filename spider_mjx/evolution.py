"""Evolution strategies from evosax (CMA-ES, separable CMA-ES, OpenES, LM-MA-ES, CR-FM-NES): the annealer's
baselines.

The population is cut into groups of ``population_size`` consecutive chains; each group is ONE
evosax strategy, and its chains are the slots of its population. Every iteration each strategy
asks for ``population_size`` candidates, all strategies' candidates are evaluated in ONE batched
call of ``energy_fn`` (exactly like the annealer's proposals, one per chain), and each strategy is
told its fitnesses. So an iteration costs one evaluation per chain, as for the annealer, and a
sweep's blocks of equal weights become blocks of strategies (a group must not mix weights).

* Search happens in box-normalised coordinates ``u = (x - low) / (high - low)`` so that
  ``std_init`` is a fraction of the box for every coordinate, as the annealer's step sizes are.
  Candidates outside ``[0, 1]`` are folded back by mirror reflection (the annealer's rule) and the
  repaired candidates are what the strategy is told (Lamarckian repair).
* A strategy's mean starts at the random start ``x0`` of its first chain; every chain's ``x0`` is
  evaluated once, so ``init`` costs one evaluation per chain.
* ``best_x``/``best_energy`` are per chain (per population slot): the best candidate ever
  evaluated in that slot. A group's best is the minimum over its slots.
* ``cmaes`` is full-covariance CMA-ES (an eigendecomposition of a D x D matrix per generation:
  fine for the rigid spider's 64 controls, heavy for the point-mass spider's 3200);
  ``sep-cmaes`` keeps a diagonal covariance; ``openes`` is OpenAI-ES with Adam on the mean; ``lm-ma-es``
  (Loshchilov, Glasmachers and Beyer 2019) and ``cr-fm-nes`` (Nomura and Ono 2022) are the large-scale strategies,
  their memory and time per generation linear in D (a few direction vectors in place of a covariance matrix).

Randomness is per strategy (``fold_in(strategy_key, iteration)``): results do not depend on the
chunk size.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import sys
from collections.abc import Callable
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx import driver, proposals, search
from spider_mjx.annealing import shared_settings

Array = jax.Array
ALGORITHMS = {"cmaes": "CMA_ES", "sep-cmaes": "Sep_CMA_ES", "openes": "Open_ES", "lm-ma-es": "LM_MA_ES",
              "cr-fm-nes": "CR_FM_NES"}
"""The strategies (as ``--optimizer`` names them) and their evosax classes."""
ANTITHETIC = ("openes", "cr-fm-nes")
"""Strategies that sample mirrored pairs: an even population."""
CONCRETE_PARAMS = ("lm-ma-es",)
"""Strategies whose default parameters need concrete numbers (LM-MA-ES sizes its memory with ``int``): built as
constants of the trace, not inside it."""


@dataclasses.dataclass(frozen=True)
class EvolutionConfig(search.Grouped, search.SearchConfig):
    """Settings of the evolution-strategy baselines (box, budget and chunking as for the annealer)."""

    algorithm: Literal[tuple(ALGORITHMS)] = "cmaes"
    """Which evosax strategy."""
    population_size: int = 16
    """Candidates per strategy and generation (consecutive chains form one strategy)."""
    std_init: float = 0.25
    """Initial search standard deviation as a fraction of (high - low)."""
    learning_rate: float = 0.05
    """OpenES only: Adam's learning rate on the mean, in fractions of (high - low)."""

    def __post_init__(self):
        super().__post_init__()
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}, got {self.algorithm!r}.")
        self.check_group_settings()
        search.check_numbers({"learning_rate": self.learning_rate})
        if self.algorithm in ANTITHETIC and self.population_size % 2:
            raise ValueError(f"{self.algorithm} samples antithetic pairs: population_size must be even, got "
                             f"{self.population_size}.")
        if not 0 < self.learning_rate < np.inf:
            raise ValueError(f"learning_rate must be positive and finite, got {self.learning_rate!r}.")


class EvolutionState(NamedTuple):
    key: Array  # (strategies,) PRNG keys
    iteration: Array  # () generations done
    strategy: dict  # the evosax states' leaves (search.as_leaf_dict), each with a leading strategy axis
    x: Array  # (chains, D) the candidate each slot evaluated last
    energy: Array
    aux: dict
    best_x: Array
    best_energy: Array
    best_aux: dict
    evaluations: Array  # (chains,)


State = EvolutionState
Config = EvolutionConfig
SERIES = ("energy", "best_energy", "search_std")
VERB = "optimising ({name})"
NEEDS_GRADIENTS = False


def from_choice(name: str, annealing, population_size: int = EvolutionConfig.population_size,
                std_init: float = EvolutionConfig.std_init, learning_rate: float | None = None) -> EvolutionConfig:
    """The search contract's ``from_choice``: strategy ``name`` (``ALGORITHMS``) with ``annealing``'s budget and
    chunking; ``learning_rate`` is OpenES's (None: its default)."""
    rate = {} if learning_rate is None else {"learning_rate": learning_rate}
    return EvolutionConfig(**shared_settings(annealing), **rate, algorithm=name, population_size=population_size,
                           std_init=std_init)


def run_figures(state: EvolutionState) -> dict:
    """No restarts: a strategy runs on from its start."""
    return {"restarts": 0}


@functools.lru_cache(maxsize=None)
def _strategy(config: EvolutionConfig, dim: int):
    import optax
    from evosax import algorithms

    cls = getattr(algorithms, ALGORITHMS[config.algorithm])
    extra = {}
    if config.algorithm == "openes":  # its std comes from a schedule, not from its parameters
        extra = {"optimizer": optax.adam(config.learning_rate), "std_schedule": optax.constant_schedule(config.std_init)}
    # The constructor makes arrays: concrete ones, even when first called inside a trace.
    with jax.ensure_compile_time_eval():
        return cls(population_size=config.population_size, solution=jnp.zeros(dim), **extra)


def _strategy_and_params(config: EvolutionConfig, dim: int):
    """The strategy (built once) and its parameters (built inside each trace: they are arrays)."""
    strategy = _strategy(config, dim)
    with jax.ensure_compile_time_eval() if config.algorithm in CONCRETE_PARAMS else contextlib.nullcontext():
        params = strategy.default_params
    if config.algorithm != "openes":
        params = params.replace(std_init=jnp.asarray(config.std_init, jnp.float32))
    return strategy, params


def init(energy_fn: Callable, x0, *, key, config: EvolutionConfig, chain_params=None) -> EvolutionState:
    """Evaluate every chain's x0 and start one strategy per group at its first chain's x0."""
    return config.started(initial_state, energy_fn, x0, key, chain_params)


def initial_state(energy_fn, x0, key, config: EvolutionConfig, chain_params) -> EvolutionState:
    chains, dim = x0.shape
    groups = chains // config.population_size
    strategy, params = _strategy_and_params(config, dim)
    keys = jax.random.split(key, groups)
    means = search.to_unit(x0[:: config.population_size], config)
    states = jax.vmap(lambda k, m: strategy.init(k, m, params))(keys, means)
    energy, aux = search.evaluate(energy_fn, x0, chain_params)
    return EvolutionState(
        key=keys, iteration=jnp.zeros((), jnp.int32), strategy=search.as_leaf_dict(states),
        x=x0, energy=energy, aux=aux, best_x=x0, best_energy=energy, best_aux=aux,
        evaluations=jnp.ones((chains,), jnp.int32),
    )


def step(state: EvolutionState, energy_fn, config: EvolutionConfig, chain_params=None):
    chains, dim = state.x.shape
    groups = chains // config.population_size
    strategy, params = _strategy_and_params(config, dim)
    like = jax.eval_shape(jax.vmap(lambda k: strategy.init(k, jnp.zeros(dim), params)), state.key)
    states = search.from_leaf_dict(state.strategy, like)
    keys = jax.vmap(lambda k: jax.random.split(jax.random.fold_in(k, state.iteration)))(state.key)
    asked, states = jax.vmap(lambda k, s: strategy.ask(k, s, params))(keys[:, 0], states)
    unit = proposals.reflect(asked, 0.0, 1.0)  # (groups, population_size, D)
    candidate = search.from_unit(unit.reshape(chains, dim), config)
    energy, aux = search.evaluate(energy_fn, candidate, chain_params)
    states, _ = jax.vmap(lambda k, u, f, s: strategy.tell(k, u, f, s, params))(
        keys[:, 1], unit, energy.reshape(groups, config.population_size), states)
    new_state = state._replace(
        iteration=state.iteration + 1, strategy=search.as_leaf_dict(states),
        x=candidate, energy=energy, aux=aux, **search.keep_best(state, candidate, energy, aux),
        evaluations=state.evaluations + 1,
    )
    return new_state, jnp.repeat(jnp.mean(jnp.reshape(states.std, (groups, -1)), axis=1), config.population_size)


def make_chunk(energy_fn: Callable, config: EvolutionConfig) -> Callable:
    """A jitted ``(state, chain_params, length) -> (state, chunk_summary)`` running ``length`` generations."""
    return search.scan_chunk(step, energy_fn, config, lambda state, std, length: {"search_std": std[length - 1]})


def run(energy_fn: Callable, x0, **kwargs) -> driver.Result:
    """Run the strategies for ``config.iterations`` generations: :func:`spider_mjx.driver.run` of this module."""
    return driver.run(sys.modules[__name__], energy_fn, x0, **kwargs)
