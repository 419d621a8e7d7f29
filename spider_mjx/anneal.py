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
* **Proposals** (``spider_mjx.proposals``): each proposal draws one kernel of the ``proposal``
  mixture (default ``values``: a Gaussian, or with ``step_tails="cauchy"`` Cauchy, step on a
  random subset of coordinates, each moved with probability ``move_fraction``; the table kernels change one control function, a smooth
  bump on it, its phase, or the same on a leg's mirror or a tetrapod) and hands it a scale, a
  fraction of ``high - low``. Every kernel stays in the box and is symmetric, so the Metropolis
  rule needs no correction. The scale is either drawn log-uniformly from ``[min_step_size,
  step_size]`` for every proposal (``step_adaptation="off"``: a scale mixture that makes both
  basin-hopping moves and fine refinements at every temperature), or adapted per chain and per
  kernel (``"one-fifth"``): after each proposal of a kernel, its log-scale grows by
  ``adaptation_rate`` on an accept and shrinks by ``adaptation_rate * target / (1 - target)`` on a
  reject, so the chain's acceptance of that kernel settles at ``target_acceptance`` (the 1/5th
  success rule of evolution strategies with a target of 0.2), within ``[min_step_size, 1]`` (a
  phase shift: half a cycle). An adapted scale depends on the chain's history, so such a chain
  samples the Boltzmann distribution only approximately: a tool for optimisation, not for sampling.
* **Restart** (``restart``): ``"revert"`` is the paper's revert above; ``"population-best"``
  instead moves a chain whose window fired to the best solution found so far in its group of
  ``restart_group_size`` consecutive chains (a sweep's chains of one weight setting; None: all
  chains), with that solution's energy, so the chains of a setting search as one population.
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
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx import driver, proposals, search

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
    """Probability that a coordinate is perturbed by the ``values`` kernel (small local moves: < 1)."""
    step_tails: Literal["gaussian", "cauchy"] = "gaussian"
    """Distribution of the ``values`` kernel's steps: Gaussian, or Cauchy (heavy-tailed, for distant basins)."""
    proposal: str | tuple = "values"
    """The proposal kernels and their probabilities, "name:p,..." (``spider_mjx.proposals.NAMES``), or a tuple of
    (kernel, probability) pairs of the caller's own symmetric kernels ``(key, x, scale, low, high) -> x'``."""
    table_shape: tuple[int, int] | None = None
    """(functions, values per cycle) of a solution seen as a periodic control table (the table kernels need it)."""
    step_adaptation: Literal["off", "one-fifth"] = "off"
    """Proposal scales: drawn log-uniformly in [min_step_size, step_size] (off), or adapted per chain and kernel to
    ``target_acceptance`` (one-fifth)."""
    target_acceptance: float = 0.2
    """one-fifth: the acceptance ratio each chain's kernel scales are adapted to."""
    adaptation_rate: float = 0.2
    """one-fifth: change of a kernel's log-scale on an accept."""
    restart: Literal["revert", "population-best"] = "revert"
    """When a rejection window fires: revert to the previous solution (the paper's), or restart from the best
    solution of the chain's group of ``restart_group_size`` chains."""
    restart_group_size: int | None = None
    """population-best: consecutive chains that share their best (one weight setting; None: all chains)."""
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
            "target_acceptance": self.target_acceptance,
            "adaptation_rate": self.adaptation_rate,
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
        if not 0 < self.target_acceptance < 1:
            raise ValueError(f"target_acceptance must lie in (0, 1), got {self.target_acceptance!r}.")
        if not 0 < self.adaptation_rate <= 1:
            raise ValueError(f"adaptation_rate must lie in (0, 1], got {self.adaptation_rate!r}.")
        if self.step_tails not in ("gaussian", "cauchy"):
            raise ValueError(f"step_tails must be gaussian or cauchy, got {self.step_tails!r}.")
        if self.step_adaptation not in ("off", "one-fifth"):
            raise ValueError(f"step_adaptation must be off or one-fifth, got {self.step_adaptation!r}.")
        if self.restart not in ("revert", "population-best"):
            raise ValueError(f"restart must be revert or population-best, got {self.restart!r}.")
        if self.restart_group_size is not None:
            search.check_positive_integers(self, ("restart_group_size",))
        if self.table_shape is not None and (len(self.table_shape) != 2 or any(
                isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n <= 0 for n in self.table_shape)):
            raise ValueError(f"table_shape must be two positive integers (functions, values), got {self.table_shape!r}.")
        self.mixture  # refuses a bad proposal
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
            return proposals.kernels(self.mixture, self.table_shape, self.move_fraction, self.step_tails)
        return tuple(kernel for kernel, _ in self.proposal)

    def check_table_kernels(self) -> None:
        """Refuse (one sentence) a named table kernel that ``table_shape`` cannot take (or that has none)."""
        if isinstance(self.proposal, str):
            for name in self.mixture.names:
                proposals.check_table(name, self.table_shape)

    def check_chains(self, chains: int, dim: int) -> None:
        """Refuse settings that do not fit ``chains`` solutions of ``dim`` coordinates (one sentence)."""
        self.per_chain("cooling_factor", chains)
        if self.initial_temperature is not None:
            self.per_chain("initial_temperature", chains)
        self.check_table_kernels()
        if self.table_shape is not None and int(np.prod(self.table_shape)) != dim:
            raise ValueError(f"table_shape {tuple(self.table_shape)} does not hold the {dim} coordinates of a solution.")
        if self.restart == "population-best" and chains % (self.restart_group_size or chains):
            raise ValueError(f"{chains} chains do not split into restart groups of {self.restart_group_size}.")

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
    restarts: Array  # (chains,) rejection-ratio reverts (or restarts from the group's best)
    nonfinite: Array  # (chains,) proposals whose energy was NaN or inf
    step_scale: Array  # (chains, kernels) each kernel's adapted scale (its start, step_size, when not adapted)


def _propose(keys: Array, x: Array, step_scale: Array, config: AnnealConfig) -> tuple[Array, Array]:
    """(candidates, kernel index of each chain's proposal)."""
    low, high = config.bounds(x.shape[1])
    kernels = config.kernels()
    log_p = jnp.log(jnp.asarray(config.mixture.probabilities, jnp.float32))
    log_range = math.log(config.min_step_size / config.step_size)

    def one(key, xi, scales):
        k_kernel, k_scale, k_move = jax.random.split(key, 3)
        which = jax.random.categorical(k_kernel, log_p) if len(kernels) > 1 else jnp.zeros((), jnp.int32)
        if config.step_adaptation == "off":
            scale = config.step_size * jnp.exp(jax.random.uniform(k_scale) * log_range)
        else:
            scale = scales[which]
        if len(kernels) == 1:
            return kernels[0](k_move, xi, scale, low, high), which
        return jax.lax.switch(which, kernels, k_move, xi, scale, low, high), which

    return jax.vmap(one)(keys, x, step_scale)


def _iteration_keys(state_key: Array, iteration: Array) -> tuple[Array, Array]:
    """Per-chain (proposal key, acceptance key) for one iteration."""
    keys = jax.vmap(lambda k: jax.random.split(jax.random.fold_in(k, iteration)))(state_key)
    return keys[:, 0], keys[:, 1]


def init(energy_fn: EnergyFn, x0: Array, *, key: Array, config: AnnealConfig, chain_params=None) -> AnnealState:
    """Evaluate x0 (and, for an automatic T0, a few proposals from it) and build the state."""
    x0 = search.check_start(x0, config)
    config.check_chains(*x0.shape)
    key = jax.random.key(key) if isinstance(key, int) else key
    return jax.jit(lambda x, k, p: initial_state(energy_fn, x, k, config, p))(x0, key, chain_params)


def initial_state(energy_fn, x0, key, config, chain_params) -> AnnealState:
    chains = x0.shape[0]
    chain_keys = jax.random.split(key, chains)
    step_scale = jnp.full((chains, len(config.mixture.names)), config.step_size, jnp.float32)
    if config.initial_temperature is None:
        energy, aux, t0 = _evaluate_with_auto_temperature(energy_fn, x0, chain_keys, step_scale, config, chain_params)
    else:
        energy, aux = search.evaluate(energy_fn, x0, chain_params)
        t0 = config.per_chain("initial_temperature", chains)
    evaluations = jnp.full((chains,), config.initial_evaluations, jnp.int32)
    zeros = jnp.zeros((chains,), jnp.int32)
    return AnnealState(
        key=chain_keys, iteration=jnp.zeros((), jnp.int32),
        x=x0, energy=energy, aux=aux,
        previous_x=x0, previous_energy=energy, previous_aux=aux,
        best_x=x0, best_energy=energy, best_aux=aux,
        initial_temperature=t0, temperature=t0, annealing_steps=zeros, accepts_at_temperature=zeros,
        window_proposals=zeros, window_rejections=zeros, evaluations=evaluations,
        accepted=zeros, restarts=zeros, nonfinite=zeros, step_scale=step_scale,
    )


def _evaluate_with_auto_temperature(energy_fn, x0, chain_keys, step_scale, config, chain_params):
    """x0's energy and aux, and T0 from ``auto_temperature_rounds`` proposals from x0.

    x0 is round 0 of the same loop as the proposals, so the energy function (the physics) is compiled once.
    """
    def evaluate_round(r):
        # Round r >= 1 proposes with iteration index -r: negative indices keep these streams apart from the
        # annealing iterations. Round 0's proposal is discarded (x0 is evaluated instead).
        keys, _ = _iteration_keys(chain_keys, -r)
        x = jnp.where(r == 0, x0, _propose(keys, x0, step_scale, config)[0])
        return search.evaluate(energy_fn, x, chain_params)

    energies, auxes = jax.lax.map(evaluate_round, jnp.arange(1 + config.auto_temperature_rounds, dtype=jnp.int32))
    energy, aux = energies[0], jax.tree.map(lambda a: a[0], auxes)
    e = energies[1:].T  # (chains, rounds)
    de = e - energy[:, None]
    uphill = jnp.isfinite(de) & (de > 0)
    mean_up = jnp.sum(jnp.where(uphill, de, 0.0), axis=1) / jnp.maximum(jnp.sum(uphill, axis=1), 1)
    finite = jnp.isfinite(e)
    scale = jnp.sum(jnp.where(finite, jnp.abs(e), 0.0), axis=1) / jnp.maximum(jnp.sum(finite, axis=1), 1)
    fallback = jnp.where(scale > 0, scale, 1.0)
    t0 = jnp.where(jnp.any(uphill, axis=1), -mean_up / math.log(config.auto_acceptance), fallback)
    return energy, aux, t0.astype(jnp.float32)


def _adapted_scales(state: AnnealState, which: Array, accept: Array, config: AnnealConfig) -> Array:
    """Per-chain kernel scales after one proposal: the proposing kernel's log-scale up on an accept, down on a reject."""
    if config.step_adaptation == "off":
        return state.step_scale
    target, rate = config.target_acceptance, config.adaptation_rate
    change = jnp.where(accept, rate, -rate * target / (1.0 - target))
    chosen = jax.nn.one_hot(which, state.step_scale.shape[1], dtype=bool)
    scaled = state.step_scale * jnp.exp(jnp.where(chosen, change[:, None], 0.0))
    return jnp.clip(scaled, config.min_step_size, jnp.asarray(config.mixture.max_scales()))


def _group_best(best: dict, config: AnnealConfig) -> dict:
    """For every chain, the best solution (x, energy, aux) of its group of ``restart_group_size`` chains."""
    chains = best["best_energy"].shape[0]
    size = config.restart_group_size or chains
    groups = best["best_energy"].reshape(chains // size, size)
    source = (jnp.argmin(groups, axis=1) + jnp.arange(chains // size) * size).repeat(size)
    return {name: jax.tree.map(lambda leaf: leaf[source], best[f"best_{name}"]) for name in ("x", "energy", "aux")}


def step(state: AnnealState, energy_fn: EnergyFn, config: AnnealConfig, chain_params=None) -> tuple[AnnealState, dict]:
    """One proposal round for every chain. Returns the new state and per-chain metrics."""
    k_prop, k_acc = _iteration_keys(state.key, state.iteration)
    candidate, which = _propose(k_prop, state.x, state.step_scale, config)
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
    best = search.keep_best(state, x, energy, aux)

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
    if config.restart == "population-best":
        restart_from = _group_best(best, config)
    else:
        restart_from = {"x": previous_x, "energy": previous_energy, "aux": previous_aux}
    x = pick(revert, restart_from["x"], x)
    energy = pick(revert, restart_from["energy"], energy)
    aux = pick(revert, restart_from["aux"], aux)

    new_state = AnnealState(
        key=state.key, iteration=state.iteration + 1,
        x=x, energy=energy, aux=aux,
        previous_x=previous_x, previous_energy=previous_energy, previous_aux=previous_aux,
        **best,
        initial_temperature=state.initial_temperature, temperature=temperature,
        annealing_steps=annealing_steps, accepts_at_temperature=accepts,
        window_proposals=window_proposals, window_rejections=window_rejections,
        evaluations=state.evaluations + 1, accepted=state.accepted + accept,
        restarts=state.restarts + revert, nonfinite=state.nonfinite + (~finite),
        step_scale=_adapted_scales(state, which, accept, config),
    )
    metrics = {"accepted": accept, "reverted": revert, "nonfinite": ~finite, "candidate_energy": cand_energy}
    return new_state, metrics


def make_chunk(energy_fn: EnergyFn, config: AnnealConfig) -> Callable:
    """A jitted ``(state, chain_params, length) -> (state, chunk_summary)`` running ``length`` steps."""

    def summarise(state, metrics, length):
        accepted = jnp.sum(metrics["accepted"], axis=0) / length
        return {"temperature": state.temperature, "acceptance_ratio": accepted, "rejection_ratio": 1.0 - accepted,
                "restarts": state.restarts, "reverts_in_chunk": jnp.sum(metrics["reverted"], axis=0),
                "nonfinite": state.nonfinite, "annealing_steps": state.annealing_steps,
                "step_scale": jnp.exp(jnp.mean(jnp.log(state.step_scale), axis=1))}

    return search.scan_chunk(step, energy_fn, config, summarise)


def run(energy_fn: EnergyFn, x0: Array, **kwargs) -> driver.Result:
    """Anneal every chain for ``config.iterations`` iterations: :func:`spider_mjx.driver.run` of this module."""
    return driver.run(sys.modules[__name__], energy_fn, x0, **kwargs)


State = AnnealState
Config = AnnealConfig
SERIES = ("energy", "best_energy", "temperature", "acceptance_ratio", "rejection_ratio", "restarts", "step_scale")
