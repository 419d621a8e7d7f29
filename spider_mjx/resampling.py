"""How a population annealer reweights and copies the chains of a group, and how it counts their families.

A group is ``size`` consecutive chains (chain ``i`` is in group ``i // size``); every draw here stays in
the chain's group and comes from the chains' own keys, so it does not depend on how the chains are laid
out. Energies that are not finite get no weight; a group of none finite keeps every chain alike.

* ``next_beta``: the next inverse temperature of population annealing, chosen so that the reweighting
  ``exp(-(beta' - beta) E)`` keeps a target effective sample size ``(sum w)^2 / sum w^2`` of the group
  (the adaptive step of Barash, Weigel et al. 2017), by bisection.
* ``systematic_sources``: systematic resampling (one uniform draw per group): each chain is copied the
  floor or the ceiling of its expected number of times, the resampling of least variance.
* ``boltzmann_sources``: multinomial resampling, every chain drawing its source on its own.
* ``family_statistics``: how many starts still have descendants, and ``rho`` (Wang, Machta & Katzgraber
  2015).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jax.Array
MAX_TEMPERATURE_DROP = 0.5
"""The most one step of ``next_beta`` lowers the temperature (T' >= 0.5 T), where the energies alone would allow more
(a group of equal energies)."""
BISECTIONS = 40
"""Halvings of ``next_beta``'s bracket: the step it finds is within 2^-40 of the bracket's width below the largest
that keeps the target."""


def _gaps(energy: Array) -> tuple[Array, Array]:
    """(finite (groups, size), energy above the group's lowest finite energy, 0 where not finite)."""
    finite = jnp.isfinite(energy)
    lowest = jnp.min(jnp.where(finite, energy, jnp.inf), axis=1, keepdims=True)
    return finite, jnp.where(finite, energy - jnp.where(jnp.isfinite(lowest), lowest, 0.0), 0.0)


def _log_weights(energy: Array, beta_change: Array) -> Array:
    """(groups, size) the log-reweighting -beta_change * (E - the group's lowest E) of ``energy`` (groups, size),
    -inf where not finite; 0 for every chain of a group of none finite."""
    finite, gap = _gaps(energy)
    log_w = jnp.where(finite, -beta_change[:, None] * gap, -jnp.inf)
    return jnp.where(jnp.any(finite, axis=1, keepdims=True), log_w, 0.0)


def _weights(energy: Array, beta_change: Array) -> Array:
    """(groups, size) the reweighting ``exp(_log_weights)``, its largest 1."""
    log_w = _log_weights(energy, beta_change)
    return jnp.exp(log_w - jnp.max(log_w, axis=1, keepdims=True))


def effective_fraction(energy: Array, beta_change: Array) -> Array:
    """(groups,) the effective sample size over the group's size of the reweighting by ``exp(-beta_change E)``."""
    w = _weights(energy, beta_change)
    return jnp.sum(w, axis=1) ** 2 / jnp.sum(w**2, axis=1) / energy.shape[1]


def next_beta(energy: Array, beta: Array, target: float) -> Array:
    """(groups,) each group's next inverse temperature from ``energy`` (groups, size) at ``beta`` (groups,): the largest
    whose reweighting keeps an effective sample size of ``target`` of the group, cooling by at most
    ``MAX_TEMPERATURE_DROP``; a group of no finite energy keeps its own."""
    highest = beta * (1.0 / MAX_TEMPERATURE_DROP - 1.0)

    def bisect(_, bracket):
        low, high = bracket
        middle = 0.5 * (low + high)
        ok = effective_fraction(energy, middle) >= target
        return jnp.where(ok, middle, low), jnp.where(ok, high, middle)

    low, _ = jax.lax.fori_loop(0, BISECTIONS, bisect, (jnp.zeros_like(beta), highest))
    change = jnp.where(effective_fraction(energy, highest) >= target, highest, low)
    return beta + jnp.where(jnp.any(jnp.isfinite(energy), axis=1), change, 0.0)


def systematic_sources(keys: Array, energy: Array, beta_change: Array, size: int) -> Array:
    """(chains,) the chain whose solution each chain takes: each group of ``size`` chains resampled systematically by
    the weights ``exp(-beta_change * E)`` (``beta_change`` (groups,)), its one uniform draw from its first chain's
    key; chain ``j`` of a group takes the group's ``j``-th copy, so copies of a chain are neighbours."""
    groups = energy.shape[0] // size
    w = _weights(energy.reshape(groups, size), beta_change)
    cumulative = jnp.cumsum(w / jnp.sum(w, axis=1, keepdims=True), axis=1)
    start = jax.vmap(lambda k: jax.random.uniform(jax.random.fold_in(k, 4)))(keys.reshape(groups, size)[:, 0])
    points = (start[:, None] + jnp.arange(size)) / size
    local = jax.vmap(lambda c, u: jnp.searchsorted(c, u, side="right"))(cumulative, points)
    return (jnp.minimum(local, size - 1) + jnp.arange(groups)[:, None] * size).reshape(-1)


def boltzmann_sources(keys: Array, energy: Array, beta_change: Array, size: int) -> Array:
    """(chains,) the chain whose solution each chain takes: one of its group's, drawn by its own key in proportion to
    ``exp(-beta_change * E)`` (``beta_change`` (chains,), one value per group).

    Every chain draws from its group's (size,) log-weights: a resampling holds (chains, group size) of them, 1 GiB
    for one group of 16,384 chains.
    """
    groups = energy.shape[0] // size
    log_w = _log_weights(energy.reshape(groups, size), beta_change.reshape(groups, size)[:, 0])
    log_w = jnp.repeat(log_w, size, axis=0)  # (chains, size): each chain's weights over its group
    local = jax.vmap(lambda k, w: jax.random.categorical(jax.random.fold_in(k, 2), w))(keys, log_w)
    return local + (jnp.arange(energy.shape[0]) // size) * size


def family_statistics(family: Array, size: int) -> dict:
    """Each chain's group's ``families`` (how many of its starting chains still have descendants; ``family`` holds
    each chain's start) and ``family_rho`` (``size * sum_i n_i^2`` of the shares n_i of the group descending from
    each start: 1 when every chain has its own family, ``size`` when one family holds all), as (chains,) arrays."""
    chains = family.shape[0]
    groups = chains // size
    counts = jnp.zeros(chains, jnp.float32).at[family].add(1.0).reshape(groups, size)
    return {"families": jnp.repeat(jnp.sum(counts > 0, axis=1).astype(jnp.int32), size),
            "family_rho": jnp.repeat(jnp.sum(counts**2, axis=1) / size, size)}
