"""Population-parallel simulated annealing (Alshurafa & Harmon 2006, Algorithms 1 and 2).

Every chain is an independent annealer with its own solution, energy, temperature and counters.
Each iteration every chain proposes one perturbed candidate, the whole batch of proposals is
evaluated in ONE call of the user's batched energy function, and each chain runs its own
Metropolis test. Nothing here knows about spiders: ``energy_fn`` maps ``(chains, D)`` candidates to
``(chains,)`` energies (lower is better), optionally with a dict of per-candidate ``aux`` arrays and
optionally receiving per-chain parameters (e.g. objective weights, so one population holds a sweep).

The rules, per chain:

* **Metropolis** (paper eq. 5): accept if ``E' < E``, else with probability ``exp(-(E' - E) / T)``.
  Non-finite energies count as ``+inf``: never accepted, counted in ``nonfinite``.
* **Cooling**: after ``accepts_per_temperature`` accepts at one temperature the chain takes one
  *annealing step*; ``T = T0 * cooling_factor ** annealing_steps`` (derived from the count, so
  it is exact, never an accumulated product).
* **Rejection-ratio revert** (Algorithm 2): proposals are counted in tumbling windows of
  ``rejection_window`` proposals. When a window closes with ``rejections / window >
  rejection_ratio`` (strictly), the chain reverts its current solution to the solution it had
  accepted before the current one, and carries on annealing (temperature and counters kept).
* **Proposals**: a Gaussian step on a random subset of coordinates (each coordinate moved with
  probability ``move_fraction``) whose standard deviation, as a fraction of ``high - low``, is
  drawn log-uniformly from ``[min_step_size, step_size]`` for every proposal. This scale mixture
  makes both basin-hopping moves and fine refinements at every temperature, with no step size to
  tune per problem (the reason: steps that shrink with T, or adapt to an acceptance target, freeze
  chains in local minima of Rastrigin's function; the mixture finds the global basin in all 64
  chains of the test). Out-of-bounds values are *reflected* back into ``[low, high]``: the
  reflected kernel stays symmetric, so the chain samples the Boltzmann distribution inside the box
  without the pile-up on the boundary that clipping causes.
* **Automatic initial temperature** (``initial_temperature=None``): each chain makes
  ``auto_temperature_rounds`` proposals from ``x0``; ``T0`` is set so
  that the mean uphill move would be accepted with probability ``auto_acceptance`` (Kirkpatrick
  et al. 1983): ``T0 = -mean(dE+) / ln(auto_acceptance)``. A chain that saw no finite uphill move
  falls back to the mean |E| of its samples (or 1). These evaluations are counted.

The pure functions ``init`` and ``step`` work on an explicit :class:`AnnealState` pytree; ``run``
drives them (through :func:`spider_mjx.driver.run`) in ``lax.scan`` chunks of ``chunk_size`` iterations.
Randomness is per chain (``fold_in(chain_key, iteration)``), so results are bitwise independent of
the chunk size, and every chain draws the same numbers however the chains are laid out over
devices; the energies themselves are bitwise the same over devices only where the energy function
compiles to the same arithmetic there (see ``spider_mjx.sharding``).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx import driver, search

Array = jax.Array
EnergyFn = Callable[..., Any]


@dataclasses.dataclass(frozen=True)
class AnnealConfig(search.SearchConfig):
    """Hyper-parameters of the annealer. Defaults follow the paper where it gives a number."""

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
    step_size: float = 0.1
    """Largest proposal standard deviation, as a fraction of (high - low)."""
    min_step_size: float = 1e-4
    """Smallest proposal standard deviation, as a fraction of (high - low)."""
    move_fraction: float = 1.0
    """Probability that a coordinate is perturbed in a proposal (small local moves: < 1)."""
    auto_temperature_rounds: int = 8
    """Proposals per chain used to pick T0 when initial_temperature is None."""
    auto_acceptance: float = 0.8
    """Acceptance probability of the mean uphill move at T0 when it is picked automatically."""

    def __post_init__(self):
        super().__post_init__()
        floats = {
            "rejection_ratio": self.rejection_ratio,
            "step_size": self.step_size,
            "min_step_size": self.min_step_size,
            "move_fraction": self.move_fraction,
            "auto_acceptance": self.auto_acceptance,
        }
        search.check_numbers(floats)
        search.check_positive_integers(self, ("accepts_per_temperature", "rejection_window", "auto_temperature_rounds"))
        per_chain = {"cooling_factor": self.cooling_factor}
        if self.initial_temperature is not None:
            per_chain["initial_temperature"] = self.initial_temperature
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
        if not 0 < self.rejection_ratio <= 1:
            raise ValueError(f"rejection_ratio must lie in (0, 1], got {self.rejection_ratio!r}.")
        if not 0 < self.step_size < math.inf:
            raise ValueError(f"step_size must be a positive finite number, got {self.step_size!r}.")
        if not 0 < self.min_step_size <= self.step_size:
            raise ValueError(f"min_step_size must lie in (0, step_size], got {self.min_step_size!r}.")
        if not 0 < self.move_fraction <= 1:
            raise ValueError(f"move_fraction must lie in (0, 1], got {self.move_fraction!r}.")
        if not 0 < self.auto_acceptance < 1:
            raise ValueError(f"auto_acceptance must lie in (0, 1), got {self.auto_acceptance!r}.")

    @property
    def max_window_rejections(self) -> int:
        """Largest rejection count a closed window may hold without a revert (exact integer test)."""
        return math.floor(self.rejection_ratio * self.rejection_window + 1e-9)

    def per_chain(self, name: str, chains: int) -> Array:
        """A per-chain setting broadcast to (chains,) float32, refusing a list of the wrong length."""
        value = np.asarray(getattr(self, name), np.float32)
        if value.ndim == 1 and value.shape[0] != chains:
            raise ValueError(f"{name} has {value.shape[0]} entries but there are {chains} chains.")
        return jnp.broadcast_to(jnp.asarray(value), (chains,))

    @property
    def initial_evaluations(self) -> int:
        """Evaluations per chain spent by ``init``: x0, plus the proposals that pick an automatic T0."""
        return 1 + (self.auto_temperature_rounds if self.initial_temperature is None else 0)


class AnnealState(NamedTuple):
    """Everything a chain is, as arrays with a leading chain axis (counters are int32)."""

    key: Array  # (chains,) PRNG keys, one stream per chain
    iteration: Array  # () iterations done
    x: Array  # (chains, D) current solution
    energy: Array  # (chains,)
    aux: dict  # per-chain aux of the current solution
    previous_x: Array  # (chains, D) solution accepted before the current one (for the revert)
    previous_energy: Array
    previous_aux: dict
    best_x: Array
    best_energy: Array
    best_aux: dict
    initial_temperature: Array  # (chains,) T0
    temperature: Array  # (chains,) T0 * cooling ** annealing_steps
    annealing_steps: Array  # (chains,)
    accepts_at_temperature: Array  # (chains,)
    window_proposals: Array  # (chains,) proposals in the open rejection window
    window_rejections: Array  # (chains,)
    evaluations: Array  # (chains,) energy evaluations spent on this chain
    accepted: Array  # (chains,) accepted proposals in total
    restarts: Array  # (chains,) rejection-ratio reverts
    nonfinite: Array  # (chains,) proposals whose energy was NaN or inf


def _propose(keys: Array, x: Array, config: AnnealConfig) -> Array:
    low, high = config.bounds(x.shape[1])
    log_range = math.log(config.min_step_size / config.step_size)

    def one(key, xi):
        k_scale, k_move, k_mask = jax.random.split(key, 3)
        frac = config.step_size * jnp.exp(jax.random.uniform(k_scale) * log_range)
        noise = jax.random.normal(k_move, xi.shape, xi.dtype) * frac * (high - low)
        if config.move_fraction < 1.0:
            noise = jnp.where(jax.random.uniform(k_mask, xi.shape) < config.move_fraction, noise, 0.0)
        return search.reflect(xi + noise, low, high)

    return jax.vmap(one)(keys, x)


def _iteration_keys(state_key: Array, iteration: Array) -> tuple[Array, Array]:
    """Per-chain (proposal key, acceptance key) for one iteration."""
    keys = jax.vmap(lambda k: jax.random.split(jax.random.fold_in(k, iteration)))(state_key)
    return keys[:, 0], keys[:, 1]


def init(energy_fn: EnergyFn, x0: Array, *, key: Array, config: AnnealConfig, chain_params=None) -> AnnealState:
    """Evaluate x0 (and, for an automatic T0, a few proposals from it) and build the state."""
    x0 = search.check_start(x0, config)
    config.per_chain("cooling_factor", x0.shape[0])
    if config.initial_temperature is not None:
        config.per_chain("initial_temperature", x0.shape[0])
    key = jax.random.key(key) if isinstance(key, int) else key
    return jax.jit(lambda x, k, p: initial_state(energy_fn, x, k, config, p))(x0, key, chain_params)


def initial_state(energy_fn, x0, key, config, chain_params) -> AnnealState:
    chains = x0.shape[0]
    chain_keys = jax.random.split(key, chains)
    energy, aux = search.evaluate(energy_fn, x0, chain_params)
    evaluations = jnp.ones((chains,), jnp.int32)
    if config.initial_temperature is None:
        t0 = _auto_temperature(energy_fn, x0, energy, chain_keys, config, chain_params)
        evaluations = evaluations + config.auto_temperature_rounds
    else:
        t0 = config.per_chain("initial_temperature", chains)
    zeros = jnp.zeros((chains,), jnp.int32)
    return AnnealState(
        key=chain_keys, iteration=jnp.zeros((), jnp.int32),
        x=x0, energy=energy, aux=aux,
        previous_x=x0, previous_energy=energy, previous_aux=aux,
        best_x=x0, best_energy=energy, best_aux=aux,
        initial_temperature=t0, temperature=t0, annealing_steps=zeros, accepts_at_temperature=zeros,
        window_proposals=zeros, window_rejections=zeros, evaluations=evaluations,
        accepted=zeros, restarts=zeros, nonfinite=zeros,
    )


def _auto_temperature(energy_fn, x0, energy, chain_keys, config, chain_params) -> Array:
    def sample(r):
        # Negative iteration indices keep these streams apart from the annealing iterations.
        keys, _ = _iteration_keys(chain_keys, -1 - r)
        return search.evaluate(energy_fn, _propose(keys, x0, config), chain_params)[0]

    e = jax.lax.map(sample, jnp.arange(config.auto_temperature_rounds, dtype=jnp.int32)).T  # (chains, rounds)
    de = e - energy[:, None]
    uphill = jnp.isfinite(de) & (de > 0)
    mean_up = jnp.sum(jnp.where(uphill, de, 0.0), axis=1) / jnp.maximum(jnp.sum(uphill, axis=1), 1)
    finite = jnp.isfinite(e)
    scale = jnp.sum(jnp.where(finite, jnp.abs(e), 0.0), axis=1) / jnp.maximum(jnp.sum(finite, axis=1), 1)
    fallback = jnp.where(scale > 0, scale, 1.0)
    t0 = jnp.where(jnp.any(uphill, axis=1), -mean_up / math.log(config.auto_acceptance), fallback)
    return t0.astype(jnp.float32)


def step(state: AnnealState, energy_fn: EnergyFn, config: AnnealConfig, chain_params=None) -> tuple[AnnealState, dict]:
    """One proposal round for every chain. Returns the new state and per-chain metrics."""
    k_prop, k_acc = _iteration_keys(state.key, state.iteration)
    candidate = _propose(k_prop, state.x, config)
    cand_energy, cand_aux = search.evaluate(energy_fn, candidate, chain_params)

    finite = jnp.isfinite(cand_energy)
    u = jax.vmap(jax.random.uniform)(k_acc)
    # exp(-dE/T) > u; written as -dE/T > log(u) to avoid underflow and 0 * inf.
    uphill_ok = (state.energy - cand_energy) / state.temperature > jnp.log(u)
    accept = finite & ((cand_energy < state.energy) | uphill_ok)

    pick = search.pick
    x = pick(accept, candidate, state.x)
    energy = pick(accept, cand_energy, state.energy)
    aux = pick(accept, cand_aux, state.aux)
    previous_x = pick(accept, state.x, state.previous_x)
    previous_energy = pick(accept, state.energy, state.previous_energy)
    previous_aux = pick(accept, state.aux, state.previous_aux)

    accepts = state.accepts_at_temperature + accept
    cool = accepts >= config.accepts_per_temperature
    annealing_steps = state.annealing_steps + cool
    accepts = jnp.where(cool, 0, accepts)
    cooling = config.per_chain("cooling_factor", state.energy.shape[0])
    temperature = state.initial_temperature * cooling ** annealing_steps.astype(jnp.float32)

    window_proposals = state.window_proposals + 1
    window_rejections = state.window_rejections + (~accept)
    window_closed = window_proposals >= config.rejection_window
    revert = window_closed & (window_rejections > config.max_window_rejections)
    window_proposals = jnp.where(window_closed, 0, window_proposals)
    window_rejections = jnp.where(window_closed, 0, window_rejections)
    x = pick(revert, previous_x, x)
    energy = pick(revert, previous_energy, energy)
    aux = pick(revert, previous_aux, aux)

    new_state = AnnealState(
        key=state.key, iteration=state.iteration + 1,
        x=x, energy=energy, aux=aux,
        previous_x=previous_x, previous_energy=previous_energy, previous_aux=previous_aux,
        **search.keep_best(state, x, energy, aux),
        initial_temperature=state.initial_temperature, temperature=temperature,
        annealing_steps=annealing_steps, accepts_at_temperature=accepts,
        window_proposals=window_proposals, window_rejections=window_rejections,
        evaluations=state.evaluations + 1, accepted=state.accepted + accept,
        restarts=state.restarts + revert, nonfinite=state.nonfinite + (~finite),
    )
    metrics = {"accepted": accept, "reverted": revert, "nonfinite": ~finite, "candidate_energy": cand_energy}
    return new_state, metrics


def make_chunk(energy_fn: EnergyFn, config: AnnealConfig) -> Callable:
    """A jitted ``(state, chain_params, length) -> (state, chunk_summary)`` running ``length`` steps."""

    def summarise(state, metrics):
        accepted = jnp.mean(metrics["accepted"], axis=0)
        return {"temperature": state.temperature, "acceptance_ratio": accepted, "rejection_ratio": 1.0 - accepted,
                "restarts": state.restarts, "reverts_in_chunk": jnp.sum(metrics["reverted"], axis=0),
                "nonfinite": state.nonfinite, "annealing_steps": state.annealing_steps}

    return search.scan_chunk(step, energy_fn, config, summarise)


def run(energy_fn: EnergyFn, x0: Array, **kwargs) -> driver.Result:
    """Anneal every chain for ``config.iterations`` iterations: :func:`spider_mjx.driver.run` of this module."""
    return driver.run(sys.modules[__name__], energy_fn, x0, **kwargs)


State = AnnealState
Config = AnnealConfig
SERIES = ("energy", "best_energy", "temperature", "acceptance_ratio", "rejection_ratio", "restarts")
