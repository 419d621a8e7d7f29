"""One loop for every population optimizer: ``lax.scan`` chunks on the device, the host in between.

An optimizer is a module with

* ``init(energy_fn, x0, *, key, config, chain_params) -> state``: validates on the host, then
  evaluates ``x0`` (and whatever else it needs) in one jitted call;
* ``make_chunk(energy_fn, config) -> chunk``: a jitted ``(state, chain_params, length) ->
  (state, summary)`` running ``length`` iterations, ``summary`` a dict of ``(chains,)`` arrays;
* ``State``: its state type, a NamedTuple whose fields are arrays or dicts of arrays (so that a
  checkpoint is rebuilt from field names alone), with at least ``key``, ``iteration``, ``x``,
  ``energy``, ``aux``, ``best_x``, ``best_energy``, ``best_aux`` and ``evaluations`` (per chain).

Every iteration of every optimizer costs exactly one evaluation per chain (one batched call of
``energy_fn`` over all chains), so equal iterations mean equal evaluation budgets.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import math
import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Annotated, Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import tyro

OPTIMIZERS = {
    "sa": "spider_mjx.anneal",
    "cmaes": "spider_mjx.evolution",
    "sep-cmaes": "spider_mjx.evolution",
    "openes": "spider_mjx.evolution",
    "gradient": "spider_mjx.gradient",
}


def module(optimizer: str):
    """The module implementing ``optimizer`` (one of ``OPTIMIZERS``)."""
    if optimizer not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {optimizer!r}; choose one of: {', '.join(OPTIMIZERS)}.")
    return importlib.import_module(OPTIMIZERS[optimizer])


@dataclasses.dataclass(frozen=True)
class SearchConfig:
    """What every optimizer's config has: the box, the iteration budget and the chunk length."""

    # The bounds come from the model on the command line, so they are not flags there.
    low: Annotated[float | tuple[float, ...], tyro.conf.Suppress] = 0.0
    """Lower bound of every coordinate (scalar or (D,); numpy arrays are accepted)."""
    high: Annotated[float | tuple[float, ...], tyro.conf.Suppress] = 1.0
    """Upper bound of every coordinate (scalar or (D,); numpy arrays are accepted)."""
    iterations: int = 2000
    """Iterations per chain (each is one batched evaluation of every chain's candidate)."""
    chunk_size: int = 100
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

    @property
    def initial_evaluations(self) -> int:
        """Evaluations per chain spent by ``init`` (x0 only, unless an optimizer says otherwise)."""
        return 1

    def bounds(self, dim: int) -> tuple[jax.Array, jax.Array]:
        """(low, high) broadcast to (dim,) float32, refusing a bound of the wrong length."""
        low, high = np.asarray(self.low), np.asarray(self.high)
        for name, b in (("low", low), ("high", high)):
            if b.ndim == 1 and b.shape[0] != dim:
                raise ValueError(f"{name} has {b.shape[0]} entries but candidates have {dim} coordinates.")
        return (jnp.broadcast_to(jnp.asarray(low, jnp.float32), (dim,)),
                jnp.broadcast_to(jnp.asarray(high, jnp.float32), (dim,)))


def check_positive_integers(config, names) -> None:
    for name in names:
        value = getattr(config, name)
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
            raise ValueError(f"{name} must be a positive integer, got {value!r}.")


def check_numbers(values: dict) -> None:
    for name, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value):
            raise ValueError(f"{name} must be a number, got {value!r}.")


class Result(NamedTuple):
    best_x: Any
    best_energy: Any
    best_aux: dict
    x: Any
    energy: Any
    aux: dict
    evaluations: int
    history: dict  # name -> (chunks, chains) array, one row per lax.scan chunk
    state: Any
    wall_time_s: float


def run(
    method,
    energy_fn: Callable,
    x0,
    *,
    key,
    config,
    chain_params=None,
    state=None,
    callback: Callable[[Any, dict], None] | None = None,
    progress: bool = False,
) -> Result:
    """Run ``method`` for ``config.iterations`` iterations (or what is left of a given state).

    ``callback(state, summary)`` runs on the host after every chunk with the chunk's per-chain
    summary (numpy arrays); ``progress`` shows a tqdm bar. Passing ``state`` resumes from it (its
    buffers are donated to the first chunk, so keep a host copy if it is needed afterwards).
    With several devices the chain axis is sharded over all of them. Ctrl-C stops the run after
    the chunk in flight and its callback, with KeyboardInterrupt (a second Ctrl-C stops at once):
    the chunk's input state is already donated, so the callback's state is the one to save.
    """
    from spider_mjx import sharding

    started = time.perf_counter()
    if state is None:
        state = method.init(energy_fn, x0, key=key, config=config, chain_params=chain_params)
    if len(jax.devices()) > 1:
        mesh = sharding.chain_mesh()
        chains = state.energy.shape[0]
        sharding.check_divisible(chains, mesh)
        state, chain_params = sharding.shard_chains((state, chain_params), mesh, chains)
    chunk = method.make_chunk(energy_fn, config)
    history: dict[str, list] = {}
    done = int(state.iteration)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=config.iterations, initial=done, unit="it", dynamic_ncols=True)
    with interrupt_after_chunk() as interrupted:
        while done < config.iterations:
            length = min(config.chunk_size, config.iterations - done)
            t = time.perf_counter()
            state, summary = chunk(state, chain_params, length)
            summary = sharding.to_host(jax.block_until_ready(summary))  # a wait that lets Ctrl-C in
            done += length
            for name, value in summary.items():
                history.setdefault(name, []).append(np.asarray(value))
            if bar is not None:
                rate = length * state.energy.shape[0] / max(time.perf_counter() - t, 1e-9)
                bar.set_postfix(best=f"{float(np.min(summary['best_energy'])):.4g}", evals_per_s=f"{rate:.3g}")
                bar.update(length)
            if callback is not None:
                callback(state, summary)
            if interrupted():
                raise KeyboardInterrupt
    if bar is not None:
        bar.close()
    if jax.process_count() > 1:
        state = sharding.to_host(state)
    return Result(
        best_x=state.best_x, best_energy=state.best_energy, best_aux=state.best_aux,
        x=state.x, energy=state.energy, aux=state.aux,
        evaluations=int(jnp.sum(state.evaluations)),
        history={k: np.stack(v) for k, v in history.items()},
        state=state, wall_time_s=time.perf_counter() - started,
    )


@contextlib.contextmanager
def interrupt_after_chunk():
    """Within it, a first Ctrl-C only sets the flag it yields (a callable); a second one interrupts at once.

    Outside the main thread, where signal handlers cannot be set, Ctrl-C behaves as usual.
    """
    pressed = []
    if threading.current_thread() is not threading.main_thread():
        yield lambda: False
        return

    def on_interrupt(signum, frame):
        if pressed:
            raise KeyboardInterrupt
        pressed.append(signum)
        print("\nstopping after the running chunk (press Ctrl-C again to stop at once, losing it)", file=sys.stderr)

    previous = signal.signal(signal.SIGINT, on_interrupt)
    try:
        yield lambda: bool(pressed)
    finally:
        signal.signal(signal.SIGINT, previous)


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


def reflect(x, low, high):
    """Fold x into [low, high] by mirror reflection at both bounds (a triangle wave)."""
    span = high - low
    t = jnp.mod(x - low, 2.0 * span)
    return low + jnp.where(t > span, 2.0 * span - t, t)


def to_unit(x, config):
    """Box-normalised coordinates: (x - low) / (high - low)."""
    low, high = config.bounds(x.shape[-1])
    return (x - low) / (high - low)


def from_unit(u, config):
    low, high = config.bounds(u.shape[-1])
    return low + u * (high - low)


def scan_chunk(step: Callable, energy_fn: Callable, config, summarise: Callable) -> Callable:
    """A jitted ``(state, chain_params, length) -> (state, summary)`` scanning ``step`` ``length`` times.

    ``step(state, energy_fn, config, chain_params) -> (state, per_step)``; the summary holds the
    iteration, energy, best energy and evaluations of every chain, and ``summarise(state, per_step)``.
    The state passed in is donated: XLA writes the new state into its buffers (one state in device
    memory instead of two), so the old one cannot be read after the call.
    """

    def chunk(state, chain_params, length):
        state, per_step = jax.lax.scan(lambda s, _: step(s, energy_fn, config, chain_params), state, None,
                                       length=length)
        return state, {"iteration": jnp.broadcast_to(state.iteration, state.energy.shape), "energy": state.energy,
                       "best_energy": state.best_energy, **summarise(state, per_step),
                       "evaluations": state.evaluations}

    return jax.jit(chunk, static_argnums=2, donate_argnums=0)


def as_leaf_dict(tree) -> dict:
    """A pytree as {"000": leaf, "001": ...}: a checkpoint stores it by name, ``from_leaf_dict`` restores it."""
    return {f"{i:03d}": leaf for i, leaf in enumerate(jax.tree.leaves(tree))}


def from_leaf_dict(leaves: dict, like):
    """Rebuild the pytree of ``like``'s structure from ``as_leaf_dict`` output."""
    return jax.tree.unflatten(jax.tree.structure(like), [leaves[k] for k in sorted(leaves)])
