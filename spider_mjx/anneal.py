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
* **Groups**: the chains of one objective setting are a group of ``group_size`` consecutive chains
  (a sweep's block; None: all chains). Whatever the chains share stays inside a group.
* **Population moves** (the ``de`` and ``de-whole`` kernels, ter Braak's differential-evolution Monte
  Carlo): a chain steps along the difference of two other chains of its group. Each group is split into two
  halves; at even iterations the first half may draw them and takes its two partners from the
  second half, at odd iterations the other way round, and the half that gives the differences
  draws from the mixture's other kernels. A chain's move is then symmetric given chains that do
  not move with the population in the same iteration, so every chain's Metropolis rule keeps the
  product of the chains' Boltzmann distributions (a move of both halves at once would not).
* **Learned covariance** (the ``covariance`` kernel, adaptive Metropolis): every ``covariance_interval``
  iterations each group's covariance is estimated from its chains' solutions (``F F^T`` of its centred
  solutions where it has no more chains than coordinates, a Cholesky factor of the full covariance
  otherwise, and a diagonal floor; ``proposals.learn_covariance``), together with the group's
  mean temperature; in between it is held fixed, so a step drawn from it (``2.38 / sqrt(D)`` long,
  times the square root of the chain's temperature over that mean) is symmetric for every chain at every
  iteration. A group of fewer than ``MIN_POPULATION_GROUP`` chains learns nothing and draws the other
  kernels.
* **Restart** (``restart``): ``"revert"`` is the paper's revert above; ``"population-best"``
  instead moves a chain whose window fired to the best solution found so far in its group,
  with that solution's energy, so the chains of a setting search as one population.
* **Resampling** (``resampling="boltzmann"``, population annealing after Hukushima & Iba and
  Machta): every ``resample_interval`` iterations each chain takes the current solution (with
  its energy, aux and previous solution) of a chain of its group drawn in proportion to
  ``exp(-(beta - beta_last) * E)``, ``beta`` the group's mean inverse temperature now and
  ``beta_last`` at the last resampling: the Boltzmann weight by which the cooling since then
  reweights the group. A chain keeps its own temperature, counters and best, so this approximates
  population annealing; the ``population`` schedule is its exact form.
* **Schedule** (``schedule``): ``"accepts"`` is the paper's cooling above; ``"acceptance"``
  steers every chain's temperature after each proposal so that its acceptance follows a path
  that falls geometrically from ``auto_acceptance`` at the first iteration to
  ``final_acceptance`` at the last (``iterations``): ``log T`` shrinks by ``schedule_rate * (1 -
  target)`` on an accept and grows by ``schedule_rate * target`` on a reject, which settles the
  acceptance at the target. ``"population"`` is population annealing proper (Hukushima & Iba 2003;
  Machta 2010; adaptive steps as in Barash, Weigel et al. 2017): a group shares one temperature (its
  chains' mean T0 at the start); after every ``sweeps_per_temperature`` iterations of Metropolis
  proposals at it, the group's next inverse temperature is the largest whose reweighting
  ``exp(-(beta' - beta) E)`` keeps an effective sample size of ``target_ess`` of the group (bisection,
  ``spider_mjx.resampling``; T at most halved, never below ``MIN_TEMPERATURE``), and the group is
  resampled to it systematically (each chain copied floor or ceil of its expected number of times). There are no reverts;
  ``annealing_steps`` counts the temperature steps.
* **Families**: every chain carries the index of the start its solution descends from; resampling
  copies it. Each chunk's summary holds each group's surviving ``families`` and ``family_rho``
  (``size * sum n_i^2`` over the shares ``n_i`` of the group descending from each start; Wang, Machta &
  Katzgraber 2015).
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
compiles to the same arithmetic there (see ``spider_mjx.sharding``). The learned covariance is
computed for every group in one batched product, whose rounding depends on the number of groups: a
group that learns one ends otherwise alone than among others.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx import driver, moves, resampling, search
from spider_mjx.annealing import MIN_POPULATION_GROUP, PAPER, PER_CHAIN, AnnealConfig

__all__ = ["MIN_POPULATION_GROUP", "MIN_TEMPERATURE", "PAPER", "PER_CHAIN", "SERIES", "AnnealConfig", "AnnealState",
           "Config", "State", "init", "initial_state", "make_chunk", "run", "step"]

Array = jax.Array
EnergyFn = Callable[..., Any]
MIN_TEMPERATURE = 1e-30
"""The population schedule never cools below this (float32's 1/T stays finite)."""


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
    resampled_beta: Array  # (chains,) the group's mean 1/T at its last resampling (at the start: 1/T0)
    family: Array  # (chains,) int32: the chain whose start this chain's solution descends from (resampling copies it)
    learned_factor: Array  # (groups, D, k) the learned covariance's factor F (F F^T; k = 0 without the kernel)
    learned_diagonal: Array  # (groups, D) its diagonal floor's standard deviations ((groups, 0) without the kernel)
    learned_temperature: Array  # (groups,) the group's mean temperature when its covariance was learned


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
    factor, diagonal, _ = moves.learn_covariance(x0, jnp.ones(chains, x0.dtype), config)
    if config.initial_temperature is None:
        energy, aux, t0 = _evaluate_with_auto_temperature(energy_fn, x0, chain_keys, step_scale, config, chain_params,
                                                          (factor, diagonal, jnp.ones(chains, x0.dtype)))
    else:
        energy, aux = search.evaluate(energy_fn, x0, chain_params)
        t0 = config.per_chain("initial_temperature", chains)
    if config.schedule == "population":  # a group shares one temperature
        t0 = _group_mean(t0, config)
    evaluations = jnp.full((chains,), config.initial_evaluations, jnp.int32)
    zeros = jnp.zeros((chains,), jnp.int32)
    learned_temperature = jnp.mean(t0.reshape(moves.group_shape(chains, config)), axis=1)  # x0's covariance is of T0
    return AnnealState(
        key=chain_keys, iteration=jnp.zeros((), jnp.int32),
        x=x0, energy=energy, aux=aux,
        previous_x=x0, previous_energy=energy, previous_aux=aux,
        best_x=x0, best_energy=energy, best_aux=aux,
        initial_temperature=t0, temperature=t0, annealing_steps=zeros, accepts_at_temperature=zeros,
        window_proposals=zeros, window_rejections=zeros, evaluations=evaluations,
        accepted=zeros, restarts=zeros, nonfinite=zeros, step_scale=step_scale,
        resampled_beta=_group_mean(1.0 / t0, config), family=jnp.arange(chains, dtype=jnp.int32),
        learned_factor=factor, learned_diagonal=diagonal, learned_temperature=learned_temperature,
    )


def _evaluate_with_auto_temperature(energy_fn, x0, chain_keys, step_scale, config, chain_params, learned):
    """x0's energy and aux, and T0 from ``auto_temperature_rounds`` proposals from x0 (``learned``: x0's covariance,
    every chain at the temperature of its estimate).

    x0 is round 0 of the same loop as the proposals, so the energy function (the physics) is compiled once.
    """
    def evaluate_round(r):
        # Round r >= 1 proposes with iteration index -r: negative indices keep these streams apart from the
        # annealing iterations. Round 0's proposal is discarded (x0 is evaluated instead).
        keys, _ = moves.iteration_keys(chain_keys, -r)
        x = jnp.where(r == 0, x0, moves.propose(keys, x0, step_scale, config, -r, learned)[0])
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


def _group_mean(values: Array, config: AnnealConfig) -> Array:
    """Each chain's group's mean of ``values`` (chains,)."""
    groups, size = moves.group_shape(values.shape[0], config)
    return jnp.repeat(jnp.mean(values.reshape(groups, size), axis=1), size)


def _group_best(best: dict, config: AnnealConfig) -> dict:
    """For every chain, the best solution (x, energy, aux) of its group."""
    groups, size = moves.group_shape(best["best_energy"].shape[0], config)
    source = (jnp.argmin(best["best_energy"].reshape(groups, size), axis=1) + jnp.arange(groups) * size).repeat(size)
    return {name: jax.tree.map(lambda leaf: leaf[source], best[f"best_{name}"]) for name in ("x", "energy", "aux")}


def _temperature(state: AnnealState, accept: Array, annealing_steps: Array, config: AnnealConfig) -> Array:
    """Every chain's temperature after a proposal, by the config's schedule (the population schedule's changes only
    at its temperature steps)."""
    if config.schedule == "population":
        return state.temperature
    if config.schedule == "accepts":
        cooling = config.per_chain("cooling_factor", state.energy.shape[0])
        return state.initial_temperature * cooling ** annealing_steps.astype(jnp.float32)
    progress = state.iteration.astype(jnp.float32) / max(config.iterations - 1, 1)
    target = config.auto_acceptance * (config.final_acceptance / config.auto_acceptance) ** jnp.minimum(progress, 1.0)
    change = jnp.where(accept, -config.schedule_rate * (1.0 - target), config.schedule_rate * target)
    return state.temperature * jnp.exp(change)


def step(state: AnnealState, energy_fn: EnergyFn, config: AnnealConfig, chain_params=None) -> tuple[AnnealState, dict]:
    """One proposal round for every chain. Returns the new state and per-chain metrics."""
    k_prop, k_acc = moves.iteration_keys(state.key, state.iteration)
    candidate, which = moves.propose(k_prop, state.x, state.step_scale, config, state.iteration,
                                     moves.learned_covariance(state, config))
    cand_energy, cand_aux = search.evaluate(energy_fn, candidate, chain_params)
    finite = jnp.isfinite(cand_energy)
    u = jax.vmap(jax.random.uniform)(k_acc)
    # exp(-dE/T) > u; written as -dE/T > log(u) to avoid underflow and 0 * inf.
    uphill_ok = (state.energy - cand_energy) / state.temperature > jnp.log(u)
    accept = finite & ((cand_energy < state.energy) | uphill_ok)

    pick = search.pick
    x, energy, aux = pick(accept, candidate, state.x), pick(accept, cand_energy, state.energy), pick(accept, cand_aux,
                                                                                                      state.aux)
    previous = (pick(accept, state.x, state.previous_x), pick(accept, state.energy, state.previous_energy),
                pick(accept, state.aux, state.previous_aux))
    best = search.keep_best(state, x, energy, aux)

    accepts = state.accepts_at_temperature + accept
    cool = accepts >= config.accepts_per_temperature
    annealing_steps = state.annealing_steps + cool
    accepts = jnp.where(cool, 0, accepts)
    temperature = _temperature(state, accept, annealing_steps, config)
    window_proposals, window_rejections, revert = _rejection_window(state, accept, config)
    restart_from = (_group_best(best, config) if config.restart == "population-best"
                    else {"x": previous[0], "energy": previous[1], "aux": previous[2]})
    x, energy, aux = (pick(revert, restart_from[k], v) for k, v in (("x", x), ("energy", energy), ("aux", aux)))

    carried = (x, energy, aux, *previous, state.family)
    carried, temperature, annealing_steps, resampled_beta = _resampled(state, carried, temperature, annealing_steps,
                                                                       k_acc, config)
    x, energy, aux, previous_x, previous_energy, previous_aux, family = carried
    learned = (state.learned_factor, state.learned_diagonal, state.learned_temperature)
    if config.mixture.learned.any():
        learned = jax.lax.cond((state.iteration + 1) % config.covariance_interval == 0,
                               lambda: moves.learn_covariance(x, temperature, config), lambda: learned)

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
        step_scale=_adapted_scales(state, which, accept, config), resampled_beta=resampled_beta, family=family,
        learned_factor=learned[0], learned_diagonal=learned[1], learned_temperature=learned[2],
    )
    metrics = {"accepted": accept, "reverted": revert, "nonfinite": ~finite, "candidate_energy": cand_energy}
    return new_state, metrics


def _rejection_window(state: AnnealState, accept: Array, config: AnnealConfig) -> tuple[Array, Array, Array]:
    """The rejection window after a proposal (its proposals and rejections, reset where it closes) and which chains
    revert: those whose window closed with more than ``max_window_rejections`` (never under the population
    schedule)."""
    window_proposals = state.window_proposals + 1
    window_rejections = state.window_rejections + (~accept)
    window_closed = window_proposals >= config.rejection_window
    revert = window_closed & (window_rejections > config.max_window_rejections) & (config.schedule != "population")
    return jnp.where(window_closed, 0, window_proposals), jnp.where(window_closed, 0, window_rejections), revert


def _resampled(state: AnnealState, carried: tuple, temperature: Array, annealing_steps: Array, key: Array,
               config: AnnealConfig) -> tuple[tuple, Array, Array, Array]:
    """The chains (``carried``: current and previous solutions and families) after this iteration's resampling, with
    the temperature, annealing steps and resampled 1/T: the population schedule's temperature step every
    ``sweeps_per_temperature`` iterations, or the Boltzmann resampling every ``resample_interval``."""
    resampled_beta = state.resampled_beta
    if config.schedule == "population":
        def temperature_step(carried_and_temperature):
            carried, temperature = carried_and_temperature
            groups, size = moves.group_shape(temperature.shape[0], config)
            beta = 1.0 / temperature.reshape(groups, size)[:, 0]
            new_beta = jnp.minimum(resampling.next_beta(carried[1].reshape(groups, size), beta, config.target_ess),
                                   1.0 / MIN_TEMPERATURE)
            source = resampling.systematic_sources(key, carried[1], new_beta - beta, size)
            return jax.tree.map(lambda leaf: leaf[source], carried), jnp.repeat(1.0 / new_beta, size)

        due = (state.iteration + 1) % config.sweeps_per_temperature == 0
        carried, temperature = jax.lax.cond(due, temperature_step, lambda c: c, (carried, temperature))
        annealing_steps = state.annealing_steps + due
    elif config.resampling == "boltzmann":
        def resample(carried_and_beta):
            carried, _ = carried_and_beta
            beta = _group_mean(1.0 / temperature, config)
            source = resampling.boltzmann_sources(key, carried[1], jnp.maximum(beta - state.resampled_beta, 0.0),
                                                  moves.group_shape(beta.shape[0], config)[1])
            return jax.tree.map(lambda leaf: leaf[source], carried), beta

        due = (state.iteration + 1) % config.resample_interval == 0
        carried, resampled_beta = jax.lax.cond(due, resample, lambda c: c, (carried, resampled_beta))
    return carried, temperature, annealing_steps, resampled_beta


def make_chunk(energy_fn: EnergyFn, config: AnnealConfig) -> Callable:
    """A jitted ``(state, chain_params, length) -> (state, chunk_summary)`` running ``length`` steps."""

    def summarise(state, metrics, length):
        accepted = jnp.sum(metrics["accepted"], axis=0) / length
        return {"temperature": state.temperature, "acceptance_ratio": accepted, "rejection_ratio": 1.0 - accepted,
                "restarts": state.restarts, "reverts_in_chunk": jnp.sum(metrics["reverted"], axis=0),
                "nonfinite": state.nonfinite, "annealing_steps": state.annealing_steps,
                "step_scale": jnp.exp(jnp.mean(jnp.log(state.step_scale), axis=1)),
                **resampling.family_statistics(state.family, moves.group_shape(state.family.shape[0], config)[1])}

    return search.scan_chunk(step, energy_fn, config, summarise)


def run(energy_fn: EnergyFn, x0: Array, **kwargs) -> driver.Result:
    """Anneal every chain for ``config.iterations`` iterations: :func:`spider_mjx.driver.run` of this module."""
    return driver.run(sys.modules[__name__], energy_fn, x0, **kwargs)


State = AnnealState
Config = AnnealConfig
SERIES = ("energy", "best_energy", "temperature", "acceptance_ratio", "rejection_ratio", "restarts", "step_scale",
          "families")
VERB = "annealing"
NEEDS_GRADIENTS = False


def from_choice(name: str, annealing: AnnealConfig, **_) -> AnnealConfig:
    """The search contract's ``from_choice``: the annealer's config is the whole ``annealing``."""
    return annealing


def run_figures(state: AnnealState) -> dict:
    """The restarts (reverts to a chain's best) of every chain together."""
    return {"restarts": int(np.sum(np.asarray(state.restarts)))}
