"""The annealer as a general tool: standard test functions at equal evaluations, against its peers.

For each function of ``functions.BENCHMARKS`` and each dimension, and each of ``functions.CORRELATED``
(rotated, shifted and ill-conditioned problems) in 30 dimensions, every method gets the same
budget of evaluations per run, and a run's result is the lowest value it evaluated:

* ``sa``: this package's annealer with its defaults (``anneal.AnnealConfig()``), 64 chains from
  uniformly random starts, one group (each chain one run of ``evaluations``, its automatic T0
  included); ``sa (per-chain)``: the same with ``anneal.PER_CHAIN``, the general annealer before
  it learned from its population; ``sa (paper)``: the paper's settings (``anneal.PAPER``), every
  chain on its own;
* ``dual_annealing``: ``scipy.optimize.dual_annealing`` without its local search
  (``no_local_search=True``), ``maxfun=evaluations``, one run per seed (16 seeds);
* ``evosax SA``: evosax's SimulatedAnnealing, 64 independent single-candidate strategies, its
  own default schedule, a step of 10% of the box, candidates clipped into the box;
* ``CMA-ES``, ``sep-CMA-ES``, ``LM-MA-ES`` and ``CR-FM-NES``: ``spider_mjx.evolution`` (evosax), 64 chains as 4 strategies of
  16 candidates, an initial standard deviation of a quarter of the box (a run: one strategy, the
  best of its 16 slots); ``BIPOP-CMA-ES``: ``spider_mjx.bipop``, 4 runs of 64 slots (256 chains, each with the same
  evaluations), a run's result the best of its slots.

The annealer and evosax evaluate in float32; their best points are re-evaluated in float64 so
that every figure is the float64 value of the point found (float32 rounding alone is ~1e-4
around Schwefel's 419 D). The table reports the median and best over runs, and wall time.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx import anneal, bipop, evolution, functions
from spider_mjx.tables import Column, format_table

CHUNK = 2000
"""Iterations per compiled chunk of the annealer's runs (a test function costs nothing: long chunks)."""
COLUMNS = (Column("function"), Column("dim", "D", "{:d}"), Column("method"), Column("runs", "runs", "{:d}"),
           Column("median", "median best", "{:.3g}"), Column("best", "best", "{:.3g}"),
           Column("worst", "worst", "{:.3g}"), Column("seconds", "wall s", "{:.1f}"))


def float64_values(name: str, x) -> np.ndarray:
    return np.asarray(functions.ALL[name][0](np.asarray(x, np.float64), np), np.float64)


def ours(name: str, dim: int, evaluations: int, chains: int, seed: int,
         settings: anneal.AnnealConfig = anneal.AnnealConfig()) -> tuple[np.ndarray, float]:
    """The float64 best values of ``chains`` chains of the annealer (``settings`` in the function's box) and the wall
    time."""
    fn, half = functions.ALL[name]
    config = dataclasses.replace(settings, low=-half, high=half, chunk_size=CHUNK)
    config = dataclasses.replace(config, iterations=evaluations - config.initial_evaluations)
    x0 = jax.random.uniform(jax.random.key(seed), (chains, dim), minval=-half, maxval=half)
    started = time.perf_counter()
    result = anneal.run(fn, x0, key=seed + 1, config=config)
    return float64_values(name, result.best_x), time.perf_counter() - started


def dual_annealing(name: str, dim: int, evaluations: int, seeds: int) -> tuple[np.ndarray, float]:
    from scipy import optimize

    fn, half = functions.ALL[name]
    started = time.perf_counter()
    best = [optimize.dual_annealing(lambda x: float(fn(x, np)), [(-half, half)] * dim, maxfun=evaluations,
                                    no_local_search=True, seed=seed).fun for seed in range(seeds)]
    return np.asarray(best), time.perf_counter() - started


def evosax_annealing(name: str, dim: int, evaluations: int, chains: int, seed: int) -> tuple[np.ndarray, float]:
    import optax
    from evosax.algorithms import SimulatedAnnealing

    fn, half = functions.ALL[name]
    strategy = SimulatedAnnealing(population_size=1, solution=jnp.zeros(dim),
                                  std_schedule=optax.constant_schedule(0.1 * 2 * half))
    params = strategy.default_params
    keys = jax.random.split(jax.random.key(seed), chains)
    starts = jax.random.uniform(jax.random.key(seed), (chains, dim), minval=-half, maxval=half)
    states = jax.vmap(lambda k, m: strategy.init(k, m, params))(keys, starts)

    def generation(carry, key):
        states, best_x, best_f = carry
        keys = jax.random.split(key, (chains, 2))
        asked, states = jax.vmap(lambda k, s: strategy.ask(k, s, params))(keys[:, 0], states)
        x = jnp.clip(asked, -half, half)
        f = fn(x[:, 0])
        states, _ = jax.vmap(lambda k, p, v, s: strategy.tell(k, p, v, s, params))(keys[:, 1], asked, f[:, None],
                                                                                   states)
        better = f < best_f
        return (states, jnp.where(better[:, None], x[:, 0], best_x), jnp.where(better, f, best_f)), None

    run = jax.jit(lambda s: jax.lax.scan(generation, (s, starts, jnp.full(chains, jnp.inf)),
                                         jax.random.split(jax.random.key(seed + 1), evaluations))[0])
    started = time.perf_counter()
    _, best_x, _ = jax.block_until_ready(run(states))
    return float64_values(name, best_x), time.perf_counter() - started


STRATEGY_SIZE = 16
"""Candidates per CMA-ES strategy: 64 chains are 4 strategies."""


def evolution_strategy(name: str, dim: int, evaluations: int, chains: int, seed: int,
                       algorithm: str) -> tuple[np.ndarray, float]:
    """The float64 best values of ``chains // STRATEGY_SIZE`` strategies of ``algorithm`` (``STRATEGIES``) and the
    wall time."""
    fn, half = functions.ALL[name]
    config = evolution.EvolutionConfig(low=-half, high=half, iterations=evaluations - 1, chunk_size=CHUNK,
                                       algorithm=algorithm, population_size=STRATEGY_SIZE)
    x0 = jax.random.uniform(jax.random.key(seed), (chains, dim), minval=-half, maxval=half)
    started = time.perf_counter()
    result = evolution.run(fn, x0, key=seed + 1, config=config)
    values = float64_values(name, result.best_x).reshape(-1, STRATEGY_SIZE).min(axis=1)
    return values, time.perf_counter() - started


BIPOP_SLOTS = 64
"""Slots of one BIPOP-CMA-ES run of the table (its levels from CMA-ES's default population up to these)."""
BIPOP_RUNS = 4
"""BIPOP-CMA-ES runs per function: their chains are ``BIPOP_RUNS`` x its slots, each spending the same evaluations
as every other method's chains."""


def bipop_runs(name: str, dim: int, evaluations: int, chains: int, seed: int) -> tuple[np.ndarray, float]:
    """The float64 best values of ``BIPOP_RUNS`` BIPOP-CMA-ES runs of ``BIPOP_SLOTS`` slots (at most ``chains``) and
    the wall time."""
    fn, half = functions.ALL[name]
    slots = min(BIPOP_SLOTS, chains)
    config = bipop.BipopConfig(low=-half, high=half, iterations=evaluations - 1, chunk_size=CHUNK,
                               population_size=slots)
    x0 = jax.random.uniform(jax.random.key(seed), (BIPOP_RUNS * slots, dim), minval=-half, maxval=half)
    started = time.perf_counter()
    result = bipop.run(fn, x0, key=seed + 1, config=config)
    values = float64_values(name, result.best_x).reshape(-1, slots).min(axis=1)
    return values, time.perf_counter() - started


STRATEGIES = {"CMA-ES": functools.partial(evolution_strategy, algorithm="cmaes"),
              "sep-CMA-ES": functools.partial(evolution_strategy, algorithm="sep-cmaes"),
              "LM-MA-ES": functools.partial(evolution_strategy, algorithm="lm-ma-es"),
              "CR-FM-NES": functools.partial(evolution_strategy, algorithm="cr-fm-nes"), "BIPOP-CMA-ES": bipop_runs}
"""The evolution strategies of the table, by their labels: ``(function, dim, evaluations, chains, seed) -> (values,
seconds)``."""


def pairs(dims: tuple[int, ...], names: tuple[str, ...], correlated_dims: tuple[int, ...]) -> list[tuple[str, int]]:
    """(function, dimension) of every row: ``names`` of ``functions.BENCHMARKS`` at ``dims``, and those of
    ``functions.CORRELATED`` at ``correlated_dims``."""
    return [(name, dim) for name in names for dim in (correlated_dims if name in functions.CORRELATED else dims)]


ANNEALERS = {"sa (ours)": ours, "sa (per-chain)": functools.partial(ours, settings=anneal.PER_CHAIN),
             "sa (paper)": functools.partial(ours, settings=anneal.PAPER), "evosax SA": evosax_annealing}
"""The population annealers of the table, by their labels: ``(function, dim, evaluations, chains, seed) -> (values,
seconds)``."""
METHODS = ("sa (ours)", "sa (per-chain)", "sa (paper)", "dual_annealing", "evosax SA") + tuple(STRATEGIES)
"""Every method of the table, in its order (dual_annealing: one run per seed, ``run``'s ``seeds``)."""


def check_methods(methods: tuple[str, ...]) -> None:
    """One sentence for a method label not in ``METHODS``."""
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise ValueError(f"`function_methods` names an unknown method {unknown[0]!r}; the methods are "
                         f"{', '.join(repr(m) for m in METHODS)}.")


def run(dims: tuple[int, ...] = (10, 30), evaluations: int = 20000, chains: int = 64, seeds: int = 16,
        names: tuple[str, ...] = tuple(functions.ALL), correlated_dims: tuple[int, ...] = (30,),
        methods: tuple[str, ...] = METHODS, report=print) -> list[dict]:
    """The ``methods`` (labels of ``METHODS``, in its order) on every function and dimension; prints the table and
    returns its rows."""
    check_methods(methods)
    rows = []
    for name, dim in pairs(dims, names, correlated_dims):
        report(f"{name}, {dim} dimensions, {evaluations} evaluations per run ...")
        for method in (m for m in METHODS if m in methods):
            if method == "dual_annealing":
                values, seconds = dual_annealing(name, dim, evaluations, seeds)
            else:
                values, seconds = {**ANNEALERS, **STRATEGIES}[method](name, dim, evaluations, chains, 0)
            rows.append({"function": name, "dim": dim, "method": method, "runs": len(values),
                         "median": float(np.median(values)), "best": float(np.min(values)),
                         "worst": float(np.max(values)), "seconds": seconds})
    report(format_table(rows, COLUMNS))
    return rows
