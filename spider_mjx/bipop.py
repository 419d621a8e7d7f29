"""BIPOP-CMA-ES (Hansen 2009): CMA-ES restarted with ever larger populations and, interleaved by evaluation budget,
with small populations and small initial steps, on the fixed slots of a batched population.

A group of ``population_size`` consecutive chains (its slots) is one BIPOP run. Its slots hold ``slots / lambda``
CMA-ES instances of ``lambda`` candidates each, ``lambda`` one of the levels ``lambda_0 * 2**k`` that divide the slots
(``levels``: ``lambda_0`` the smallest of them at least CMA-ES's default 4 + 3 ln D), so that every iteration
evaluates one candidate per chain, as every optimizer of the package does: a small level runs many instances side
by side, the top level one.

* The first regime is level 0 at ``std_init``, each instance's mean at its first chain's start.
* A regime ends when every one of its instances has stopped: evosax's CMA-ES criteria (no effect of a step on the
  mean along an axis or a coordinate, a condition number over 1e14, a step that vanished or blew up), a
  generation whose fitness spread is below 1e-12, or a best that has not improved for ``10 + ceil(30 D / lambda)``
  generations. A stopped instance samples its last distribution until the regime ends (the price of fixed-shape
  batches).
* The next regime is small where the small regimes have spent fewer evaluations than the large ones, else large
  (the level after the last large one, kept at the top). A small regime takes level ``floor((L - 1) U**2)`` (``L`` the last large level: Hansen's ``lambda_def (lambda_L / 2 lambda_def)**(U**2)``
  on the levels' grid) and a step of ``std_init * 10**(-2 U')`` (``U``, ``U'`` uniform in [0, 1)); every restart
  draws every instance's mean uniformly in the box.

Search happens in the box's unit coordinates with the mirror repair of ``spider_mjx.evolution``; ``best_x`` and
``best_energy`` are per chain (slot), as there.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx import driver, proposals, search
from spider_mjx.annealing import shared_settings
from spider_mjx.evolution import EvolutionConfig

Array = jax.Array
SPREAD_TOLERANCE = 1e-12
"""A generation whose fitnesses lie within this of each other stops its instance."""


@dataclasses.dataclass(frozen=True)
class BipopConfig(search.Grouped, search.SearchConfig):
    """Settings of BIPOP-CMA-ES (box, budget and chunking as for the annealer)."""

    population_size: int = 64
    """Slots of one BIPOP run (consecutive chains): the largest population of its large regimes."""
    std_init: float = EvolutionConfig.std_init
    """The large regimes' initial standard deviation, as a fraction of (high - low)."""

    GROUP = "BIPOP run"
    GROUPS = "BIPOP runs"

    def __post_init__(self):
        super().__post_init__()
        self.check_group_settings()


def levels(slots: int, dim: int) -> tuple[int, ...]:
    """The populations a run of ``slots`` slots in ``dim`` dimensions takes: ``slots / 2**k`` for every ``k`` that
    leaves a whole number at least CMA-ES's default population (4 + floor(3 ln D)), smallest first; ``(slots,)``
    where even that is smaller than the default."""
    default = 4 + int(math.floor(3 * math.log(dim)))
    sizes = [slots]
    while sizes[-1] % 2 == 0 and sizes[-1] // 2 >= max(default, 4):
        sizes.append(sizes[-1] // 2)
    return tuple(reversed(sizes))


class BipopState(NamedTuple):
    key: Array  # (groups,) PRNG keys
    iteration: Array  # () generations done
    strategy: dict  # the CMA-ES instances' leaves (search.as_leaf_dict), (groups, instances of level 0, ...)
    level: Array  # (groups,) int32: the current regime's level
    large_level: Array  # (groups,) int32: the last large regime's level
    small: Array  # (groups,) bool: the current regime is small
    large_generations: Array  # (groups,) generations spent in large regimes (each costs every slot one evaluation)
    small_generations: Array  # (groups,)
    stopped: Array  # (groups, instances) bool
    stall: Array  # (groups, instances) generations since the instance's best improved
    instance_best: Array  # (groups, instances) the instance's best fitness in this regime
    restarts: Array  # (groups,) regimes begun after the first
    x: Array  # (chains, D) the candidate each slot evaluated last
    energy: Array
    aux: dict
    best_x: Array
    best_energy: Array
    best_aux: dict
    evaluations: Array  # (chains,)


State = BipopState
Config = BipopConfig
SERIES = ("energy", "best_energy", "search_std", "population", "restarts")
VERB = "optimising ({name})"
NEEDS_GRADIENTS = False


@functools.lru_cache(maxsize=None)
def _strategies(slots: int, dim: int) -> tuple:
    """One evosax CMA-ES per level (built once, with concrete arrays)."""
    from evosax import algorithms

    with jax.ensure_compile_time_eval():
        return tuple(algorithms.CMA_ES(population_size=size, solution=jnp.zeros(dim)) for size in levels(slots, dim))


def _params(strategy, std: Array):
    return strategy.default_params.replace(std_init=jnp.asarray(std, jnp.float32))


def _instances(config: BipopConfig, dim: int) -> int:
    return config.population_size // levels(config.population_size, dim)[0]


def _like(config: BipopConfig, dim: int, groups: int):
    """The shape of the instances' states (the same for every level)."""
    strategy = _strategies(config.population_size, dim)[0]
    one = lambda k: strategy.init(k, jnp.zeros(dim), _params(strategy, config.std_init))
    return jax.eval_shape(lambda: jax.vmap(jax.vmap(one))(
        jax.random.split(jax.random.key(0), groups * _instances(config, dim)).reshape(groups, -1)))


def init(energy_fn: Callable, x0, *, key, config: BipopConfig, chain_params=None) -> BipopState:
    """Evaluate every chain's x0 and start each run's level-0 instances at their first chains' x0."""
    return config.started(initial_state, energy_fn, x0, key, chain_params)


def initial_state(energy_fn, x0, key, config: BipopConfig, chain_params) -> BipopState:
    chains, dim = x0.shape
    groups, m = chains // config.population_size, _instances(config, dim)
    strategy = _strategies(config.population_size, dim)[0]
    lam = levels(config.population_size, dim)[0]
    means = search.to_unit(x0[::lam], config).reshape(groups, m, dim)
    keys = jax.random.split(key, groups)
    params = _params(strategy, config.std_init)
    states = jax.vmap(lambda k, ms: jax.vmap(lambda kk, mm: strategy.init(kk, mm, params))(jax.random.split(k, m), ms))(
        keys, means)
    energy, aux = search.evaluate(energy_fn, x0, chain_params)
    zeros = jnp.zeros((groups,), jnp.int32)
    return BipopState(
        key=keys, iteration=jnp.zeros((), jnp.int32), strategy=search.as_leaf_dict(states), level=zeros,
        large_level=zeros, small=jnp.zeros((groups,), bool), large_generations=zeros, small_generations=zeros,
        stopped=jnp.zeros((groups, m), bool), stall=jnp.zeros((groups, m), jnp.int32),
        instance_best=jnp.full((groups, m), jnp.inf, jnp.float32), restarts=zeros,
        x=x0, energy=energy, aux=aux, best_x=x0, best_energy=energy, best_aux=aux,
        evaluations=jnp.ones((chains,), jnp.int32))


def _level_branches(config: BipopConfig, dim: int) -> list[tuple]:
    """(strategy, population, instances) of every level."""
    slots = config.population_size
    return [(s, size, slots // size) for s, size in zip(_strategies(slots, dim), levels(slots, dim))]


def _ask(states, key, level, config: BipopConfig, dim: int):
    """One group's candidates (slots, D) in unit coordinates from its instances of ``level``, and the states."""
    m0 = _instances(config, dim)

    def branch(strategy, size, count):
        def ask(states):
            part = jax.tree.map(lambda leaf: leaf[:count], states)
            params = _params(strategy, config.std_init)
            asked, part = jax.vmap(lambda k, s: strategy.ask(k, s, params))(jax.random.split(key, count), part)
            merged = jax.tree.map(lambda full, new: full.at[:count].set(new), states, part) if count < m0 else part
            return asked.reshape(count * size, dim), merged
        return ask

    return jax.lax.switch(level, [branch(*b) for b in _level_branches(config, dim)], states)


def _tell(states, key, unit, fitness, level, config: BipopConfig, dim: int):
    """One group's instances of ``level`` told their fitnesses; each instance's stop criterion and best this
    generation ((instances,) each, instances beyond the level's stopped)."""
    from evosax.core.restart import RestartParams, cma_cond

    m0 = _instances(config, dim)

    def branch(strategy, size, count):
        def tell(states):
            part = jax.tree.map(lambda leaf: leaf[:count], states)
            params = _params(strategy, config.std_init)
            f = fitness.reshape(count, size)
            part, _ = jax.vmap(lambda k, u, fi, s: strategy.tell(k, u, fi, s, params))(
                jax.random.split(key, count), unit.reshape(count, size, dim), f, part)
            done = jax.vmap(lambda s: cma_cond(None, None, s, None, None, RestartParams()))(part)
            done = done | (jnp.max(f, axis=1) - jnp.min(f, axis=1) < SPREAD_TOLERANCE)
            best = jnp.min(f, axis=1)
            pad = m0 - count
            merged = jax.tree.map(lambda full, new: full.at[:count].set(new), states, part) if pad else part
            return merged, jnp.pad(done, (0, pad), constant_values=True), jnp.pad(best, (0, pad),
                                                                                   constant_values=jnp.inf)
        return tell

    return jax.lax.switch(level, [branch(*b) for b in _level_branches(config, dim)], states)


def restart(group: dict, key, config: BipopConfig, dim: int) -> dict:
    """A group's next regime (module docstring): its level, regime and every instance restarted."""
    top = len(levels(config.population_size, dim)) - 1
    k_level, k_std, k_init = jax.random.split(key, 3)
    small = group["small_generations"] < group["large_generations"]
    u = jax.random.uniform(k_level)
    small_level = jnp.clip(jnp.floor((group["large_level"] - 1) * u**2), 0, top).astype(jnp.int32)
    large_level = jnp.where(small, group["large_level"], jnp.minimum(group["large_level"] + 1, top))
    level = jnp.where(small, small_level, large_level)
    std = config.std_init * jnp.where(small, 10.0 ** (-2.0 * jax.random.uniform(k_std)), 1.0)
    m0 = _instances(config, dim)
    strategy = _strategies(config.population_size, dim)[0]
    keys = jax.random.split(k_init, 2 * m0)
    means = jax.vmap(lambda k: jax.random.uniform(k, (dim,)))(keys[:m0])
    states = jax.vmap(lambda k, mean: strategy.init(k, mean, _params(strategy, std)))(keys[m0:], means)
    active = jnp.arange(m0) < jnp.asarray([c for _, _, c in _level_branches(config, dim)])[level]
    return {**group, "states": states, "level": level, "large_level": large_level, "small": small,
            "stopped": ~active, "stall": jnp.zeros_like(group["stall"]),
            "instance_best": jnp.full_like(group["instance_best"], jnp.inf), "restarts": group["restarts"] + 1}


def step(state: BipopState, energy_fn, config: BipopConfig, chain_params=None):
    chains, dim = state.x.shape
    groups = chains // config.population_size
    like = _like(config, dim, groups)
    states = search.from_leaf_dict(state.strategy, like)
    keys = jax.vmap(lambda k: jax.random.split(jax.random.fold_in(k, state.iteration), 3))(state.key)
    # One group after another (lax.map, not vmap): a level's switch and a restart's cond then run one branch.
    unit, states = jax.lax.map(lambda a: _ask(*a, config, dim), (states, keys[:, 0], state.level))
    unit = proposals.reflect(unit, 0.0, 1.0)  # (groups, slots, D)
    candidate = search.from_unit(unit.reshape(chains, dim), config)
    energy, aux = search.evaluate(energy_fn, candidate, chain_params)
    states, done, best = jax.lax.map(lambda a: _tell(*a, config, dim),
                                     (states, keys[:, 1], unit, energy.reshape(groups, config.population_size),
                                      state.level))
    improved = best < state.instance_best
    stall = jnp.where(improved, 0, state.stall + 1)
    sizes = jnp.asarray(levels(config.population_size, dim))[state.level]
    stalled = stall >= 10 + jnp.ceil(30 * dim / sizes)[:, None].astype(jnp.int32)
    group = {"states": states, "level": state.level, "large_level": state.large_level, "small": state.small,
             "large_generations": state.large_generations + ~state.small,
             "small_generations": state.small_generations + state.small, "stopped": state.stopped | done | stalled,
             "stall": stall, "instance_best": jnp.minimum(best, state.instance_best), "restarts": state.restarts}
    group = jax.lax.map(lambda a: jax.lax.cond(jnp.all(a[0]["stopped"]), lambda: restart(*a, config, dim),
                                               lambda: a[0]), (group, keys[:, 2]))
    restarted = group.pop("states")
    new_state = state._replace(
        iteration=state.iteration + 1, strategy=search.as_leaf_dict(restarted), **group,
        x=candidate, energy=energy, aux=aux, **search.keep_best(state, candidate, energy, aux),
        evaluations=state.evaluations + 1)
    active = jnp.arange(state.stopped.shape[1]) < (config.population_size // sizes)[:, None]
    std = jnp.sum(jnp.where(active, states.std, 0.0), axis=1) / jnp.sum(active, axis=1)
    return new_state, {"std": std, "sizes": sizes}


def make_chunk(energy_fn: Callable, config: BipopConfig) -> Callable:
    """A jitted ``(state, chain_params, length) -> (state, chunk_summary)`` running ``length`` generations."""
    def summarise(state, metrics, length):
        slots = config.population_size
        std = metrics["std"][length - 1]  # the last generation's instances, before a restart
        return {"search_std": jnp.repeat(std, slots), "population": jnp.repeat(metrics["sizes"][length - 1], slots),
                "restarts": jnp.repeat(state.restarts, slots)}

    return search.scan_chunk(step, energy_fn, config, summarise)


def from_choice(name: str, annealing, population_size: int = BipopConfig.population_size,
                std_init: float = BipopConfig.std_init, **_) -> BipopConfig:
    """The search contract's ``from_choice``: BIPOP runs of ``population_size`` slots with ``annealing``'s budget and
    chunking."""
    return BipopConfig(**shared_settings(annealing), population_size=population_size, std_init=std_init)


def run_figures(state: BipopState) -> dict:
    """The regimes begun after each run's first, over every BIPOP run."""
    return {"restarts": int(np.sum(np.asarray(state.restarts)))}


def run(energy_fn: Callable, x0, **kwargs) -> driver.Result:
    """Run BIPOP-CMA-ES for ``config.iterations`` generations: :func:`spider_mjx.driver.run` of this module."""
    return driver.run(sys.modules[__name__], energy_fn, x0, **kwargs)
