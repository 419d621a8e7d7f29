"""How the annealer's chains propose: its mixture of kernels, the population moves along the differences of two
other chains of the group, and the steps of the covariance learned from the group.

``propose`` draws every chain's kernel from the mixture (``AnnealConfig.proposal``) and its step scale (log-uniform
in [``min_step_size``, ``step_size``], or the kernel's adapted scale), and applies it: a kernel of ``proposals`` on
the chain alone, a population kernel (``de``, ``de-whole``) with the difference of two chains of the other half of
its group (``partner_differences``: a group's halves move with the population at alternate iterations), or the learned kernel (``covariance``) with a step of the group's covariance
(``learn_covariance``) scaled to the chain's temperature. A group of fewer than ``MIN_POPULATION_GROUP`` chains
draws from the other kernels only.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from spider_mjx import proposals
from spider_mjx.annealing import MIN_POPULATION_GROUP, AnnealConfig

Array = jax.Array


def group_shape(chains: int, config: AnnealConfig) -> tuple[int, int]:
    """(groups, chains per group)."""
    size = config.group_size or chains
    return chains // size, size



def propose(keys: Array, x: Array, step_scale: Array, config: AnnealConfig, iteration: Array,
             learned: tuple[Array, Array, Array]) -> tuple[Array, Array]:
    """(candidates, kernel index of each chain's proposal); ``learned`` is the group's learned covariance (factor,
    diagonal) and each chain's temperature over the group's at the estimate."""
    low, high = config.bounds(x.shape[1])
    mixture = config.mixture
    log_p = jnp.log(jnp.asarray(mixture.probabilities, jnp.float32))
    log_range = math.log(config.min_step_size / config.step_size)
    population, learned_kernels = mixture.population, mixture.learned
    big_enough = group_shape(x.shape[0], config)[1] >= MIN_POPULATION_GROUP
    if population.any() and big_enough:
        moves_with_group, difference = partner_differences(keys, x, config, iteration)
    else:  # no population kernel, or too few chains to draw two partners from the other half: the others only
        moves_with_group, difference = jnp.zeros(x.shape[0], bool), jnp.zeros_like(x)
    if learned_kernels.any() and big_enough:
        factor, diagonal, ratio = learned
        direction = proposals.covariance_steps(keys, factor, diagonal, 2.38 / math.sqrt(x.shape[1]) * jnp.sqrt(ratio))
    else:
        direction = jnp.zeros_like(x)
    # The half that gives the differences (and a group too small to give them) draws from the other kernels only.
    log_p_alone = jnp.where(jnp.asarray(population | (learned_kernels & (not big_enough))), -jnp.inf, log_p)
    if not big_enough:
        log_p = log_p_alone
    adapted = config.step_adaptation != "off"

    def with_direction(kernel):
        # A learned kernel's step has its own length; an adapted scale stretches it from its start (step_size).
        return lambda key, xi, scale, lo, hi, d, dl: kernel(
            key, xi, scale, lo, hi, dl * (scale / config.step_size if adapted else 1.0))

    kernels = tuple((lambda key, xi, scale, lo, hi, d, dl, k=k: k(key, xi, scale, lo, hi, d)) if is_population
                    else with_direction(k) if is_learned
                    else (lambda key, xi, scale, lo, hi, d, dl, k=k: k(key, xi, scale, lo, hi))
                    for k, is_population, is_learned in zip(config.kernels(), population, learned_kernels))

    def one(key, xi, scales, with_group, di, dli):
        k_kernel, k_scale, k_move = jax.random.split(key, 3)
        if len(kernels) == 1:
            which = jnp.zeros((), jnp.int32)
        elif population.any():
            which = jax.random.categorical(k_kernel, jnp.where(with_group, log_p, log_p_alone))
        else:
            which = jax.random.categorical(k_kernel, log_p)
        if config.step_adaptation == "off":
            scale = config.step_size * jnp.exp(jax.random.uniform(k_scale) * log_range)
        else:
            scale = scales[which]
        if len(kernels) == 1:
            return kernels[0](k_move, xi, scale, low, high, di, dli), which
        return jax.lax.switch(which, kernels, k_move, xi, scale, low, high, di, dli), which

    return jax.vmap(one)(keys, x, step_scale, moves_with_group, difference, direction)


def learn_covariance(x: Array, temperature: Array, config: AnnealConfig) -> tuple[Array, Array, Array]:
    """The groups' learned covariance (``proposals.learn_covariance``; empty without the kernel) and their mean
    temperature."""
    groups, size = group_shape(x.shape[0], config)
    mean_temperature = jnp.mean(temperature.reshape(groups, size), axis=1)
    if not config.mixture.learned.any():
        return jnp.zeros((groups, x.shape[1], 0), x.dtype), jnp.zeros((groups, 0), x.dtype), mean_temperature
    return (*proposals.learn_covariance(x, groups), mean_temperature)


def learned_covariance(state, config: AnnealConfig) -> tuple[Array, Array, Array]:
    """The learned covariance of ``state`` and each chain's temperature over its group's at the estimate."""
    size = group_shape(state.x.shape[0], config)[1]
    ratio = state.temperature / jnp.repeat(state.learned_temperature, size)
    return state.learned_factor, state.learned_diagonal, jnp.where(jnp.isfinite(ratio) & (ratio > 0), ratio, 1.0)


def partner_differences(keys: Array, x: Array, config: AnnealConfig, iteration: Array) -> tuple[Array, Array]:
    """((chains,) whether a chain's half may move with the population at this iteration, (chains, D) x_a - x_b of two
    distinct chains drawn from the other half of its group).

    A group's first half (local index < size // 2) moves with the population at even iterations, its second half at
    odd ones; the draws come from each chain's own key, so they do not depend on how the chains are laid out.
    """
    chains = x.shape[0]
    size = config.group_size or chains
    local = jnp.arange(chains) % size
    first = size // 2
    in_second = local >= first
    other_start = jnp.where(in_second, 0, first) + (jnp.arange(chains) - local)
    other_size = jnp.where(in_second, first, size - first)

    def partners(key, n):
        k_a, k_b = jax.random.split(jax.random.fold_in(key, 1))
        a = jax.random.randint(k_a, (), 0, n)
        b = jax.random.randint(k_b, (), 0, n - 1)
        return a, b + (b >= a)

    a, b = jax.vmap(partners)(keys, other_size)
    moves_with_group = in_second == (iteration % 2 == 1)
    return moves_with_group, x[other_start + a] - x[other_start + b]


def iteration_keys(state_key: Array, iteration: Array) -> tuple[Array, Array]:
    """Per-chain (proposal key, acceptance key) for one iteration."""
    keys = jax.vmap(lambda k: jax.random.split(jax.random.fold_in(k, iteration)))(state_key)
    return keys[:, 0], keys[:, 1]
