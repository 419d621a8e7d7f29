"""What every population optimizer shares: its config's box and budget, and the on-device helpers of a step.

An optimizer (``spider_mjx.anneal``, ``spider_mjx.evolution``, ``spider_mjx.gradient``) is a module with

* ``Config``: a frozen dataclass derived from :class:`SearchConfig`;
* ``init(energy_fn, x0, *, key, config, chain_params) -> state``: validates on the host, then
  evaluates ``x0`` (and whatever else it needs) in one jitted call;
* ``make_chunk(energy_fn, config) -> chunk``: a jitted ``(state, chain_params, length) ->
  (state, summary)`` running ``length`` iterations, ``summary`` a dict of ``(chains,)`` arrays
  (:func:`scan_chunk` builds it from a pure ``step``);
* ``State``: its state type, a NamedTuple whose fields are arrays or dicts of arrays (so that a
  checkpoint is rebuilt from field names alone), with at least ``key`` (unless it draws nothing),
  ``iteration``, ``x``, ``energy``, ``aux``, ``best_x``, ``best_energy``, ``best_aux`` and
  ``evaluations`` (per chain);
* ``SERIES``: the names of its per-chain summary series worth plotting;
* ``from_choice(name, shared, choice) -> Config``: its config for a run, from the budget and chunking every
  optimizer shares (``shared``) and the command line's common optimizer settings (``choice``: population size,
  initial spread, learning rate), the name as the registry knows it;
* ``run_figures(state) -> dict``: what a run's summary reports of its final state beyond the shared figures;
* ``VERB``: how a run's progress names what it does (``{name}``: the registry's name);
* ``NEEDS_GRADIENTS``: whether it differentiates the energy (only a differentiable model can be searched).

Its ``Config`` derives what a run gives it from the run's :class:`RunSpace` (``for_run``: the box, and the
annealer's table shape, proposals and groups) and refuses in one sentence what does not fit the run's chains
(``check_run``): the population never looks inside a config.

Every iteration of every optimizer costs exactly one evaluation per chain (one batched call of
``energy_fn`` over all chains), so equal iterations mean equal evaluation budgets.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx.legs import Legs


MAX_ITERATIONS = 2**31 - 1
"""The most iterations a run may have: the state's iteration counter is an int32."""


@dataclasses.dataclass(frozen=True)
class RunSpace:
    """What a run gives its optimizer: the searched vectors' box, the control table's shape and the body's legs,
    whether the vectors are a table's values (so that kernels on tables apply), and its chains in settings of
    consecutive chains."""

    low: np.ndarray  # (D,)
    high: np.ndarray  # (D,)
    table_shape: tuple[int, int]
    legs: Legs
    table_kernels: bool
    chains: int
    chains_per_setting: int
    chain_params: np.ndarray  # (chains, P) each chain's objective weights
    controls: str  # the searched space as the command line names it

    def box(self) -> dict:
        """``low`` and ``high`` as a config holds them: one number each where every coordinate has the same bounds."""
        uniform = bool(np.all(self.low == self.low[0]) and np.all(self.high == self.high[0]))
        return ({"low": float(self.low[0]), "high": float(self.high[0])} if uniform
                else {"low": tuple(map(float, self.low)), "high": tuple(map(float, self.high))})


@dataclasses.dataclass(frozen=True)
class SearchConfig:
    """What every optimizer's config has: the box, the iteration budget and the chunk length."""

    low: float | tuple[float, ...] = 0.0
    """Lower bound of every coordinate (scalar or (D,); numpy arrays are accepted)."""
    high: float | tuple[float, ...] = 1.0
    """Upper bound of every coordinate (scalar or (D,); numpy arrays are accepted)."""
    iterations: int = 300
    """Iterations per chain (each is one batched evaluation of every chain's candidate)."""
    chunk_size: int = 25
    """Iterations per jitted lax.scan chunk; the host logs/checkpoints between chunks."""

    def __post_init__(self):
        low = np.asarray(self.low, dtype=np.float64)
        high = np.asarray(self.high, dtype=np.float64)
        if low.ndim > 1 or high.ndim > 1:
            raise ValueError(f"low and high must be scalars or 1-D arrays, got shapes {low.shape} and {high.shape}.")
        if low.ndim == 1 and high.ndim == 1 and low.shape != high.shape:
            raise ValueError(f"low and high must have the same shape, got {low.shape} and {high.shape}.")
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
            raise ValueError("low and high must be finite numbers (no NaN or inf).")
        if not np.all(low < high):
            raise ValueError("low must be strictly below high in every coordinate.")
        check_positive_integers(self, ("iterations", "chunk_size"))
        if self.iterations > MAX_ITERATIONS:
            raise ValueError(f"iterations must be at most {MAX_ITERATIONS:,} (the iteration counter is a 32-bit "
                             f"integer on the device), got {self.iterations}.")

    @property
    def initial_evaluations(self) -> int:
        """Evaluations per chain spent by ``init`` (x0 only, unless an optimizer says otherwise)."""
        return 1

    def chain_settings(self) -> dict[str, tuple]:
        """The settings given one value per chain (a sweep's table lists each setting's; none by default)."""
        return {}

    def for_run(self, space: RunSpace) -> "SearchConfig":
        """This config with what ``space`` gives it (the box; an optimizer may derive more)."""
        return dataclasses.replace(self, **space.box())

    def check_run(self, space: RunSpace) -> None:
        """Refuse, in one sentence, a config that does not fit the run's chains (nothing to refuse by default)."""

    def bounds(self, dim: int) -> tuple[jax.Array, jax.Array]:
        """(low, high) broadcast to (dim,) float32, refusing a bound of the wrong length."""
        low, high = np.asarray(self.low), np.asarray(self.high)
        for name, b in (("low", low), ("high", high)):
            if b.ndim == 1 and b.shape[0] != dim:
                raise ValueError(f"{name} has {b.shape[0]} entries but candidates have {dim} coordinates.")
        return (jnp.broadcast_to(jnp.asarray(low, jnp.float32), (dim,)),
                jnp.broadcast_to(jnp.asarray(high, jnp.float32), (dim,)))


class Grouped:
    """What a config whose chains form groups of ``population_size`` consecutive chains (one strategy each) checks:
    its population and initial spread, the run's chains split into whole groups, a group's chains sharing their
    weights. ``GROUP`` and ``GROUPS`` name a group in sentences."""

    GROUP = "strategy"
    GROUPS = "strategies"

    def check_group_settings(self) -> None:
        check_positive_integers(self, ("population_size",))
        check_numbers({"std_init": self.std_init})
        if self.population_size < 4:
            raise ValueError(f"population_size must be at least 4, got {self.population_size}.")
        if not 0 < self.std_init < np.inf:
            raise ValueError(f"std_init must be a positive finite fraction of the box, got {self.std_init!r}.")

    def for_run(self, space: RunSpace):
        """The box; the run's chains must split into groups of ``population_size`` consecutive chains."""
        if space.chains % self.population_size:
            raise ValueError(f"`chains` {space.chains} must be a multiple of `population_size` {self.population_size} "
                             f"(consecutive chains form one {self.GROUP}).")
        return super().for_run(space)

    def check_run(self, space: RunSpace) -> None:
        """A group's chains must share their objective weights."""
        check_groups(space.chains, self.population_size, space.chain_params, f"{self.GROUPS} (population_size)")

    def started(self, initial_state: Callable, energy_fn: Callable, x0, key, chain_params):
        """``initial_state(energy_fn, x0, key, config, chain_params)`` in one jitted call, after x0 and the groups
        are checked on the host (an optimizer's ``init``)."""
        x0 = check_start(x0, self)
        check_groups(x0.shape[0], self.population_size, chain_params, f"{self.GROUPS} (population_size)")
        key = jax.random.key(key) if isinstance(key, int) else key
        return jax.jit(lambda x, k, p: initial_state(energy_fn, x, k, self, p))(x0, key, chain_params)


def check_positive_integers(config, names) -> None:
    for name in names:
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            raise ValueError(f"{name} must be a positive integer, got {value!r}.")


def check_numbers(values: dict) -> None:
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
            raise ValueError(f"{name} must be a number, got {value!r}.")


def evaluate(energy_fn: Callable, x, chain_params) -> tuple[jax.Array, dict]:
    """Energies (chains,) float32 with every non-finite value as +inf, and the aux dict."""
    out = energy_fn(x) if chain_params is None else energy_fn(x, chain_params)
    energies, aux = out if isinstance(out, tuple) else (out, {})
    energies = jnp.asarray(energies, jnp.float32)
    if energies.shape != x.shape[:1]:
        raise ValueError(f"energy_fn must return energies of shape {x.shape[:1]}, got {energies.shape}.")
    energies = jnp.where(jnp.isfinite(energies), energies, jnp.inf)
    return energies, dict(aux)


def pick(mask, new, old):
    """Per-chain select between two pytrees whose leaves lead with the chain axis."""
    return jax.tree.map(lambda n, o: jnp.where(mask.reshape(mask.shape + (1,) * (n.ndim - 1)), n, o), new, old)


def keep_best(state, x, energy, aux) -> dict:
    """best_x/best_energy/best_aux updated with newly evaluated candidates (strictly better only)."""
    better = energy < state.best_energy
    return {"best_x": pick(better, x, state.best_x), "best_energy": pick(better, energy, state.best_energy),
            "best_aux": pick(better, aux, state.best_aux)}


def check_groups(chains: int, group_size: int, chain_params, what: str) -> int:
    """The number of groups of ``group_size`` consecutive chains; refuses a remainder or a group mixing weights."""
    if chains % group_size:
        raise ValueError(f"{chains} chains do not split into {what} of {group_size}; use a multiple of it.")
    groups = chains // group_size
    for leaf in jax.tree.leaves(chain_params):
        block = np.asarray(leaf).reshape((groups, group_size, -1))
        if np.any(block != block[:, :1]):
            raise ValueError(f"the chains of one of the {what} must share their objective weights: give each setting "
                             f"a multiple of {group_size} chains.")
    return groups


def check_start(x0, config) -> jax.Array:
    """x0 as float32 (chains, D), refused (one sentence) if misshapen, non-finite or out of bounds."""
    x0 = jnp.asarray(x0, jnp.float32)
    if x0.ndim != 2:
        raise ValueError(f"x0 must have shape (chains, D), got {x0.shape}.")
    low, high = config.bounds(x0.shape[1])
    if not bool(jnp.all(jnp.isfinite(x0))):
        raise ValueError("x0 contains NaN or inf.")
    if not bool(jnp.all((x0 >= low) & (x0 <= high))):
        raise ValueError("x0 lies outside [low, high].")
    return x0


def to_unit(x, config):
    """Box-normalised coordinates: (x - low) / (high - low)."""
    low, high = config.bounds(x.shape[-1])
    return (x - low) / (high - low)


def from_unit(u, config):
    low, high = config.bounds(u.shape[-1])
    return low + u * (high - low)


def scan_chunk(step: Callable, energy_fn: Callable, config, summarise: Callable) -> Callable:
    """A jitted ``(state, chain_params, length) -> (state, summary)`` running ``step`` ``length`` times.

    ``step(state, energy_fn, config, chain_params) -> (state, per_step)``; the summary holds the
    iteration, energy, best energy and evaluations of every chain, and ``summarise(state, per_step,
    length)``, where ``per_step`` stacks the steps' outputs in rows of ``min(chunk_size, iterations)``
    and the rows from ``length`` on are zeros. ``length`` is an argument of the compiled program, not
    part of it: a run whose last chunk is shorter compiles once. The state passed in is donated: XLA
    writes the new state into its buffers (one state in device memory instead of two), so the old one
    cannot be read after the call.
    """
    rows = min(config.chunk_size, config.iterations)

    def chunk(state, chain_params, length):
        # The step is traced once (its trace is cached by jit): for the rows' shapes below and for the loop's body;
        # inlined, it compiles into the same program as the step written in the body.
        one = jax.jit(lambda s, p: step(s, energy_fn, config, p), inline=True)

        def body(carry):
            i, s, stacked = carry
            s, per_step = one(s, chain_params)
            return i + 1, s, jax.tree.map(lambda rows_of, row: rows_of.at[i].set(row), stacked, per_step)

        empty = jax.tree.map(lambda row: jnp.zeros((rows, *row.shape), row.dtype),
                             jax.eval_shape(one, state, chain_params)[1])
        _, state, per_step = jax.lax.while_loop(lambda carry: carry[0] < length, body, (0, state, empty))
        return state, {"iteration": jnp.broadcast_to(state.iteration, state.energy.shape), "energy": state.energy,
                       "best_energy": state.best_energy, **summarise(state, per_step, length),
                       "evaluations": state.evaluations}

    return jax.jit(chunk, donate_argnums=0)


def as_leaf_dict(tree) -> dict:
    """A pytree as {"000": leaf, "001": ...}: a checkpoint stores it by name, ``from_leaf_dict`` restores it."""
    return {f"{i:03d}": leaf for i, leaf in enumerate(jax.tree.leaves(tree))}


def from_leaf_dict(leaves: dict, like):
    """Rebuild the pytree of ``like``'s structure from ``as_leaf_dict`` output."""
    return jax.tree.unflatten(jax.tree.structure(like), [leaves[k] for k in sorted(leaves)])
