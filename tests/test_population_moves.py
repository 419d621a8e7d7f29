"""The annealer's population: moves along the differences of a group's chains, resampling by Boltzmann weight, and
the acceptance-path schedule. Each keeps every chain's Metropolis rule; these tests check the distributions kept."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from spider_mjx import anneal, driver, functions, proposals
from spider_mjx.anneal import AnnealConfig

from test_anneal import constant, leaves_equal


def fixed_temperature(**settings):
    """A config whose chains never cool or revert: they sample exp(-E / T0)."""
    return AnnealConfig(**{"initial_temperature": 1.0, "cooling_factor": 1.0, "rejection_ratio": 1.0,
                           "schedule": "accepts", **settings})


LEARNED_MIXTURES = ["covariance:0.8,values:0.2", "de-whole:0.8,values:0.2"]
"""Mixtures of the kernels that learn from the group (a step with its covariance, along a whole difference)."""


@pytest.mark.parametrize("proposal", ["de:0.9,values:0.1", "de:0.5,values:0.5", *LEARNED_MIXTURES])
def test_population_moves_keep_the_uniform_distribution_of_the_box(proposal):
    """On a flat energy every proposal is accepted; a move clipped into the box, or reflected coordinate by coordinate
    instead of along its line, would pile values onto the bounds or off them (the learned covariance is refreshed
    every 25 iterations). 65,536 values (chains move along each
    other's differences, so they are not independent draws): a bin's 5% tolerance is over 4 of its binomial standard
    deviations."""
    x0 = jax.random.uniform(jax.random.key(0), (4096, 16))
    cfg = fixed_temperature(low=0.0, high=1.0, proposal=proposal, move_fraction=0.5, step_tails="gaussian",
                            step_size=0.05, iterations=300, chunk_size=300, group_size=256, covariance_interval=25)
    x = np.asarray(anneal.run(constant(0.0), x0, key=3, config=cfg).x)
    assert x.min() >= 0.0 and x.max() <= 1.0
    counts, _ = np.histogram(x, bins=10, range=(0, 1))
    expected = x.size / 10
    assert np.all(np.abs(counts - expected) < 0.05 * expected), counts / expected
    edge = np.mean((x < 0.01) | (x > 0.99))
    assert abs(edge - 0.02) < 0.005, edge


@pytest.mark.parametrize("resampling", ["off", "boltzmann"])
def test_population_moves_and_resampling_keep_the_boltzmann_distribution_at_a_fixed_temperature(resampling):
    """Chains of a 2-D quadratic at T = 1 started from the uniform box end distributed as the normal truncated to the
    box. At a fixed temperature the resampling weights are all one: copying chains keeps the distribution."""
    chains, bound = 4096, 3.0
    x0 = jax.random.uniform(jax.random.key(0), (chains, 2), minval=-bound, maxval=bound)
    cfg = fixed_temperature(low=-bound, high=bound, proposal="de:0.8,values:0.2", step_tails="gaussian",
                            move_fraction=1.0, step_size=0.3, min_step_size=0.01, iterations=400, chunk_size=400,
                            group_size=1024, resampling=resampling, resample_interval=50)
    result = anneal.run(lambda x: 0.5 * jnp.sum(x**2, axis=1), x0, key=7, config=cfg)
    x2 = np.asarray(result.x) ** 2
    phi, big_phi = math.exp(-bound**2 / 2) / math.sqrt(2 * math.pi), math.erf(bound / math.sqrt(2))
    expected = 1 - 2 * bound * phi / big_phi  # the second moment of a standard normal truncated to [-3, 3]
    # Copies share their solution, so resampled chains are not independent draws: a wider tolerance for them.
    spread = (4 if resampling == "off" else 10) * x2.std() / math.sqrt(x2.size)
    assert abs(x2.mean() - expected) < spread, (x2.mean(), expected)
    assert abs(np.mean(np.abs(np.asarray(result.x)) < 1.0) - math.erf(1 / math.sqrt(2)) / big_phi) < 0.03


def test_population_moves_stay_inside_a_group():
    """Two groups far apart in the box: in two iterations (each half of a group moves once) a chain stepping along
    the difference of chains of the other group would cross the gap, one of its own group moves by at most about a
    tenth of the box."""
    low_group = jax.random.uniform(jax.random.key(1), (32, 4), minval=0.0, maxval=0.1)
    x0 = jnp.concatenate([low_group, 0.9 + low_group])
    cfg = fixed_temperature(low=0.0, high=1.0, proposal="de:0.99,values:0.01", step_size=1e-4, min_step_size=1e-5,
                            move_fraction=1.0, iterations=2, chunk_size=2, group_size=32)
    x = np.asarray(anneal.run(constant(0.0), x0, key=2, config=cfg).x)
    assert np.all(x[:32] < 0.25) and np.all(x[32:] > 0.75)
    assert np.mean(np.any(x != np.asarray(x0), axis=1)) > 0.9  # and they did move


def test_a_population_step_moves_along_the_difference_within_the_box():
    kernel = proposals.differential_kernel(move_fraction=1.0)
    dim = 50
    x = jnp.full(dim, 0.5)
    difference = 0.05 * jax.random.normal(jax.random.key(0), (dim,))
    low, high = jnp.zeros(dim), jnp.ones(dim)
    steps = []
    for i in range(300):
        out = np.asarray(kernel(jax.random.key(i), x, 0.1, low, high, difference))
        assert np.all((out >= 0) & (out <= 1))
        t = (out - np.asarray(x)) / np.asarray(difference)
        np.testing.assert_allclose(t, t[0], atol=1e-4)  # one step along the line
        steps.append(t[0])
    steps = np.asarray(steps)
    gamma = 2.38 / math.sqrt(2 * dim)
    near_gamma, near_one = np.abs(np.abs(steps) - gamma) < 0.3 * gamma, np.abs(np.abs(steps) - 1.0) < 0.3
    assert 0.8 < np.mean(near_gamma) and 0.04 < np.mean(near_one) < 0.2  # ter Braak's length, one jump in ten
    assert abs(np.mean(steps > 0) - 0.5) < 0.1  # either sign
    np.testing.assert_array_equal(np.asarray(kernel(jax.random.key(0), x, 0.1, low, high, jnp.zeros(dim))), x)


def test_groups_too_small_for_partners_draw_from_the_other_kernels():
    """With groups of 2 (no two partners in the other half) the de kernel is never drawn: its adapted scale never
    moves, while the values kernel's does."""
    cfg = AnnealConfig(low=-5.0, high=5.0, proposal="de:0.9,values:0.1", step_adaptation="one-fifth",
                       step_size=0.5, iterations=60, chunk_size=60, group_size=2)
    result = anneal.run(functions.sphere, jax.random.uniform(jax.random.key(0), (8, 3), minval=-5, maxval=5), key=1,
                        config=cfg)
    scales = np.asarray(result.state.step_scale)
    assert np.all(scales[:, 0] == cfg.step_size) and np.all(scales[:, 1] != cfg.step_size)


def test_resampling_draws_each_chain_s_source_in_proportion_to_its_boltzmann_weight():
    """Chains that never move (the kernel returns the solution) hold four energies 0, 1, 2, 3 at T0 = 1; cooling to
    T = 0.5 at the first iteration and resampling then gives each energy exp(-(2 - 1) E) of the copies. Eight groups of
    1,024 chains, each resampled from its own chains (a resampling weighs chains x group size pairs)."""
    chains = 8192
    energy_of = jnp.tile(jnp.arange(4.0), chains // 4)[:, None]

    def stay(key, x, scale, low, high):
        return x

    cfg = AnnealConfig(low=0.0, high=4.0, initial_temperature=1.0, cooling_factor=0.5, accepts_per_temperature=1,
                       proposal=((stay, 1.0),), resampling="boltzmann", resample_interval=1, iterations=1,
                       group_size=1024, schedule="accepts")
    result = anneal.run(lambda x: x[:, 0], energy_of, key=4, config=cfg)
    counts = np.bincount(np.asarray(result.x[:, 0]).astype(int), minlength=4)
    weights = np.exp(-np.arange(4.0))
    expected = chains * weights / weights.sum()
    assert np.all(np.abs(counts - expected) < 5 * np.sqrt(expected)), (counts, expected)
    np.testing.assert_array_equal(np.asarray(result.energy), np.asarray(result.x[:, 0]))  # energies travel along
    np.testing.assert_allclose(np.asarray(result.state.resampled_beta), 2.0)


@pytest.mark.production_compiler
def test_resampling_and_population_moves_do_not_depend_on_chunks_or_interruption():
    def config(**settings):
        return dataclasses.replace(anneal.PER_CHAIN, **{
            "low": -5.12, "high": 5.12, "iterations": 120, "chunk_size": 40, "group_size": 8,
            "initial_temperature": 1.0, "resampling": "boltzmann", "resample_interval": 10, **settings})

    x0 = jax.random.uniform(jax.random.key(4), (16, 3), minval=-5, maxval=5)
    a = anneal.run(functions.rastrigin, x0, key=11, config=config())
    b = anneal.run(functions.rastrigin, x0, key=11, config=config(chunk_size=7))
    leaves_equal(a.state, b.state)
    first = anneal.run(functions.rastrigin, x0, key=11, config=config(iterations=45))
    resumed = driver.run(anneal, functions.rastrigin, x0, key=None, config=config(),
                         state=jax.device_get(first.state))
    leaves_equal(a.state, resumed.state)
    # The first group alone, with its chains' keys as in the population of two groups, ends the same.
    keys = jax.random.split(jax.random.key(11), 16)[:8]
    state = anneal.init(functions.rastrigin, x0[:8], key=jax.random.key(0), config=config())
    alone = driver.run(anneal, functions.rastrigin, x0[:8], key=None, config=config(), state=state._replace(key=keys))
    np.testing.assert_array_equal(np.asarray(alone.state.best_x), np.asarray(a.state.best_x)[:8])


def test_the_acceptance_schedule_holds_each_chain_on_its_target_path():
    cfg = AnnealConfig(low=-5.0, high=5.0, proposal="values", move_fraction=1.0, step_tails="gaussian",
                       step_size=0.05, min_step_size=0.05, schedule="acceptance", auto_acceptance=0.5,
                       final_acceptance=0.05, iterations=2000, chunk_size=200)
    x0 = jax.random.uniform(jax.random.key(0), (256, 4), minval=-5, maxval=5)
    result = anneal.run(functions.sphere, x0, key=1, config=cfg)
    acceptance = result.history["acceptance_ratio"].mean(axis=1)  # per chunk of 200 proposals
    middle = np.arange(10) * 200 + 100
    target = 0.5 * (0.05 / 0.5) ** (middle / 1999)
    # Steering log T by the last proposal's outcome tracks a falling path with a lag: above it, within a third.
    assert np.all(np.diff(acceptance) < 0)
    np.testing.assert_allclose(acceptance[2:], target[2:], rtol=0.35)
    assert float(np.median(np.asarray(result.state.temperature))) < 0.1 * float(
        np.median(np.asarray(result.state.initial_temperature)))


@pytest.mark.parametrize(
    "settings, said",
    [
        ({"resampling": "systematic"}, "resampling must be off or boltzmann"),
        ({"resample_interval": 0}, "resample_interval must be a positive integer"),
        ({"schedule": "linear"}, "schedule must be accepts, acceptance or population"),
        ({"final_acceptance": 1.5}, "final_acceptance must lie in (0, 1)"),
        ({"final_acceptance": float("nan")}, "final_acceptance must be a number"),
        ({"schedule_rate": 0.0}, "schedule_rate must lie in (0, 1]"),
        ({"proposal": "de"}, "has only population kernels"),
        ({"proposal": "de-whole"}, "has only population kernels"),
        ({"schedule": "population", "resampling": "boltzmann"}, "`resampling` must be off"),
        ({"target_ess": 1.0}, "target_ess must lie in (0, 1)"),
        ({"target_ess": float("nan")}, "target_ess must be a number"),
        ({"sweeps_per_temperature": 0}, "sweeps_per_temperature must be a positive integer"),
        ({"covariance_interval": -3}, "covariance_interval must be a positive integer"),
        ({"schedule": "population", "cooling_factor": (0.9, 0.95)}, "cooling_factor per chain needs `schedule` accepts"),
    ],
)
def test_bad_population_settings_are_one_sentence(settings, said):
    with pytest.raises(ValueError) as err:
        AnnealConfig(**settings)
    assert said in str(err.value) and str(err.value).endswith(".") and "\n" not in str(err.value)


def test_the_defaults_beat_the_paper_s_annealer_on_ackley():
    """AnnealConfig() is the general-purpose annealer; PAPER the paper's: 10-D Ackley, 16 chains, 4,000 evaluations."""
    x0 = jax.random.uniform(jax.random.key(0), (16, 10), minval=-32.768, maxval=32.768)
    runs = {}
    for name, settings in (("default", AnnealConfig()), ("paper", anneal.PAPER)):
        cfg = AnnealConfig(**{**settings.__dict__, "low": -32.768, "high": 32.768, "iterations": 4000,
                              "chunk_size": 4000})
        runs[name] = float(np.median(np.asarray(anneal.run(functions.ackley, x0, key=1, config=cfg).best_energy)))
    assert runs["default"] < 0.1 and runs["paper"] > 1.0, runs
