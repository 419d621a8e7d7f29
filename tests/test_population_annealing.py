"""Moves that learn the landscape (the learned covariance, whole-vector differences) and population annealing proper
(one temperature per group, steps chosen by the effective sample size, systematic resampling, families)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from spider_mjx import anneal, driver, functions, proposals, resampling
from spider_mjx.anneal import AnnealConfig

from test_anneal import leaves_equal
from test_population_moves import LEARNED_MIXTURES, fixed_temperature


@pytest.mark.parametrize("proposal", LEARNED_MIXTURES)
def test_learned_moves_keep_the_boltzmann_distribution_at_a_fixed_temperature(proposal):
    """Chains of a correlated 2-D quadratic (x^T A x / 2, correlation 0.9) at T = 1 started from the uniform box end
    distributed as the normal of covariance A^-1 (the box at 6 standard deviations cuts nothing that counts): its
    second moments, the cross moment included, within 4 standard errors."""
    chains, bound = 4096, 6.0
    covariance = np.array([[1.0, 0.9], [0.9, 1.0]])
    precision = jnp.asarray(np.linalg.inv(covariance), jnp.float32)
    x0 = jax.random.uniform(jax.random.key(0), (chains, 2), minval=-bound, maxval=bound)
    cfg = fixed_temperature(low=-bound, high=bound, proposal=proposal, step_tails="gaussian", move_fraction=1.0,
                            step_size=0.3, min_step_size=0.01, iterations=400, chunk_size=400, group_size=1024,
                            covariance_interval=20)
    result = anneal.run(lambda x: 0.5 * jnp.einsum("bi,ij,bj->b", x, precision, x), x0, key=7, config=cfg)
    x = np.asarray(result.x, np.float64)
    for i, j in ((0, 0), (1, 1), (0, 1)):
        product = x[:, i] * x[:, j]
        assert abs(product.mean() - covariance[i, j]) < 4 * product.std() / math.sqrt(chains), (i, j, product.mean())


def test_the_learned_covariance_is_the_group_s_and_its_steps_have_its_covariance():
    """A group's factor F gives F F^T = the sample covariance of its chains (both representations: fewer chains than
    coordinates, and more), the floor COVARIANCE_FLOOR of each variance; a step drawn with them has covariance
    length^2 (F F^T + floor)."""
    rng = np.random.default_rng(0)
    for chains, dim in ((8, 16), (64, 3)):
        x = jnp.asarray(rng.normal(size=(chains, dim)) * np.arange(1, dim + 1), jnp.float32)
        factor, diagonal = proposals.learn_covariance(x, 2)
        for g in range(2):
            expected = np.cov(np.asarray(x[g * chains // 2:(g + 1) * chains // 2]), rowvar=False)
            np.testing.assert_allclose(np.asarray(factor[g] @ factor[g].T), expected, rtol=1e-3, atol=1e-3)
            np.testing.assert_allclose(np.asarray(diagonal[g]) ** 2, proposals.COVARIANCE_FLOOR * np.diag(expected),
                                       rtol=1e-4)
    x = jnp.asarray(rng.multivariate_normal([0, 0, 0], [[1.0, 0.8, 0.0], [0.8, 4.0, 0.0], [0.0, 0.0, 9.0]], size=512),
                    jnp.float32)
    factor, diagonal = proposals.learn_covariance(x, 1)
    steps = np.asarray(proposals.covariance_steps(jax.random.split(jax.random.key(1), 20000), factor, diagonal,
                                                  jnp.full(20000, 2.0)))
    sample = np.cov(np.asarray(x), rowvar=False)
    expected = 4.0 * (sample + proposals.COVARIANCE_FLOOR * np.diag(np.diag(sample)))
    np.testing.assert_allclose(np.cov(steps, rowvar=False), expected, atol=0.05 * expected.max())


def test_a_temperature_step_keeps_the_target_effective_sample_size():
    """The next inverse temperature is the largest whose reweighting keeps target_ess of the group (within the
    bisection's tolerance), never more than halving T, and a group of no finite energy keeps its own."""
    energy = jnp.asarray(np.random.default_rng(2).normal(size=(3, 256)) * np.array([[1.0], [10.0], [0.0]]),
                         jnp.float32)
    energy = energy.at[2].set(jnp.inf)
    beta = jnp.asarray([1.0, 1.0, 1.0])
    new = np.asarray(resampling.next_beta(energy, beta, 0.5))
    for g in range(2):
        w = np.exp(-(new[g] - 1.0) * (np.asarray(energy[g]) - np.asarray(energy[g]).min()))
        assert abs(w.sum() ** 2 / (w**2).sum() / 256 - 0.5) < 1e-3
        assert abs(float(resampling.effective_fraction(energy[g:g + 1], jnp.asarray([new[g] - 1.0]))[0]) - 0.5) < 1e-3
    assert new[1] < new[0] <= 2.0 and new[2] == 1.0
    flat = np.asarray(resampling.next_beta(jnp.zeros((1, 8)), jnp.asarray([3.0]), 0.5))
    np.testing.assert_allclose(flat, 6.0)  # equal energies: the largest step, T halved


def test_systematic_resampling_gives_each_chain_the_floor_or_ceiling_of_its_expected_copies():
    """Systematic resampling of N chains by weights w gives chain i floor(N w_i) or ceil(N w_i) copies (the property
    that makes its variance the smallest), group by group."""
    chains, size = 512, 128
    energy = jnp.asarray(np.random.default_rng(3).exponential(size=chains), jnp.float32)
    keys = jax.random.split(jax.random.key(5), chains)
    change = jnp.asarray([0.5, 1.0, 2.0, 4.0])
    source = np.asarray(resampling.systematic_sources(keys, energy, change, size))
    for g in range(4):
        local = source[g * size:(g + 1) * size]
        assert np.all((local >= g * size) & (local < (g + 1) * size))
        e = np.asarray(energy[g * size:(g + 1) * size], np.float64)
        w = np.exp(-float(change[g]) * (e - e.min()))
        expected = size * w / w.sum()
        counts = np.bincount(local - g * size, minlength=size)
        assert np.all((counts >= np.floor(expected - 1e-4)) & (counts <= np.ceil(expected + 1e-4))), g


def population_schedule(**settings):
    return AnnealConfig(**{"low": -3.0, "high": 3.0, "proposal": "covariance:0.6,values:0.4", "step_tails": "gaussian",
                           "move_fraction": 1.0, "schedule": "population", "sweeps_per_temperature": 25,
                           "covariance_interval": 25, "initial_temperature": 4.0, **settings})


def test_population_annealing_samples_the_boltzmann_distribution_of_each_temperature():
    """A 4-D quadratic (E = |x|^2 / 2): after each temperature step and its sweeps, a group's mean energy is that of
    the Boltzmann distribution at the group's temperature, D T / 2 (of the normal truncated to the box at 3). Eight
    groups of 512 chains, each its own temperature path, all cooling at every step; no reverts."""
    from scipy import stats

    x0 = jax.random.uniform(jax.random.key(0), (4096, 4), minval=-3, maxval=3)
    cfg = population_schedule(iterations=200, chunk_size=25, group_size=512)
    result = anneal.run(lambda x: 0.5 * jnp.sum(x**2, axis=1), x0, key=2, config=cfg)
    # (chunks, groups, chains of a group), each chunk's row taken just after its temperature step
    temperature = result.history["temperature"].reshape(-1, 8, 512)
    energy = result.history["energy"].reshape(-1, 8, 512)
    assert np.all(temperature == temperature[:, :, :1]) and np.all(np.diff(temperature[:, :, 0], axis=0) < 0)
    for chunk in range(3, 8):
        for group in range(8):
            t, t_next = float(temperature[chunk - 1, group, 0]), float(temperature[chunk, group, 0])
            # The chunk's sweeps ran at t; its energies were then resampled to t_next, which the mean follows.
            a = 3.0 / math.sqrt(t_next)
            expected = 4 * t_next / 2 * stats.truncnorm(-a, a).moment(2)
            e = energy[chunk, group]
            assert abs(e.mean() - expected) < 0.2 * expected, (chunk, group, e.mean(), expected, t)
    assert np.all(np.asarray(result.state.annealing_steps) == 200 // 25)
    assert np.all(np.asarray(result.state.restarts) == 0)


def test_population_annealing_never_moves_or_resamples_into_a_nan_region():
    """Energies are NaN where x_0 > 0: a chain started there has no weight at the first temperature step, so it takes a
    finite chain's solution; no proposal into the region is accepted."""
    def poisoned(x):
        return jnp.where(x[:, 0] > 0, jnp.nan, 0.5 * jnp.sum(x**2, axis=1))

    x0 = jax.random.uniform(jax.random.key(3), (64, 3), minval=-3, maxval=3)
    result = anneal.run(poisoned, x0, key=4, config=population_schedule(iterations=50, chunk_size=50, group_size=32))
    assert np.any(np.asarray(x0)[:, 0] > 0) and np.all(np.asarray(result.x)[:, 0] <= 0)
    assert np.all(np.isfinite(np.asarray(result.energy))) and np.all(np.asarray(result.state.nonfinite) > 0)


def test_families_count_the_starts_that_still_have_descendants():
    """At the start every chain is its own family (rho 1); resampling copies families with the solutions, so the
    count falls and rho = size * sum n_i^2 rises; a chain's family always lies in its own group."""
    x0 = jax.random.uniform(jax.random.key(1), (64, 4), minval=-3, maxval=3)
    result = anneal.run(lambda x: 0.5 * jnp.sum(x**2, axis=1), x0, key=3,
                        config=population_schedule(iterations=100, chunk_size=25, group_size=16))
    families, rho = result.history["families"], result.history["family_rho"]
    family = np.asarray(result.state.family)
    for g in range(4):
        members = family[g * 16:(g + 1) * 16]
        assert np.all((members >= g * 16) & (members < (g + 1) * 16))
        counts = np.bincount(members - g * 16, minlength=16)
        assert families[-1, g * 16] == np.sum(counts > 0)
        np.testing.assert_allclose(rho[-1, g * 16], np.sum(counts**2) / 16, rtol=1e-6)
    assert np.all(np.diff(families[:, 0]) <= 0) and families[-1, 0] < 16 and rho[-1, 0] > 1
    start = resampling.family_statistics(jnp.arange(64, dtype=jnp.int32), 16)
    assert np.all(np.asarray(start["families"]) == 16) and np.all(np.asarray(start["family_rho"]) == 1.0)


@pytest.mark.production_compiler
@pytest.mark.parametrize("settings", [{"proposal": "de-whole:0.5,values:0.5"},
                                      {"schedule": "accepts", "proposal": "covariance:0.4,de-whole:0.3,values:0.3",
                                       "resampling": "boltzmann", "resample_interval": 10}, {}])
def test_learned_moves_and_population_annealing_do_not_depend_on_chunks_or_interruption(settings):
    """Bitwise the same state whatever the chunks, and after a resume; a group annealed alone ends as it does among
    others, but where it learns a covariance (computed for every group in one batched product, which rounds with the
    number of groups)."""
    def config(**more):
        return population_schedule(**{"low": -5.12, "high": 5.12, "iterations": 120, "chunk_size": 40,
                                      "group_size": 8, "sweeps_per_temperature": 10, "covariance_interval": 15,
                                      **settings, **more})

    x0 = jax.random.uniform(jax.random.key(4), (16, 3), minval=-5, maxval=5)
    a = anneal.run(functions.rastrigin, x0, key=11, config=config())
    b = anneal.run(functions.rastrigin, x0, key=11, config=config(chunk_size=7))
    leaves_equal(a.state, b.state)
    first = anneal.run(functions.rastrigin, x0, key=11, config=config(iterations=45))
    resumed = driver.run(anneal, functions.rastrigin, x0, key=None, config=config(), state=jax.device_get(first.state))
    leaves_equal(a.state, resumed.state)
    if "covariance" in config().proposal:
        return
    keys = jax.random.split(jax.random.key(11), 16)[:8]
    state = anneal.init(functions.rastrigin, x0[:8], key=jax.random.key(0), config=config())
    alone = driver.run(anneal, functions.rastrigin, x0[:8], key=None, config=config(), state=state._replace(key=keys))
    np.testing.assert_array_equal(np.asarray(alone.state.best_x), np.asarray(a.state.best_x)[:8])


def test_learned_moves_follow_a_rotated_valley_that_coordinate_moves_cannot():
    """A 10-D rotated ellipsoid of condition 1e4, 32 chains, 20,000 evaluations: the defaults (which learn the
    covariance) reach 1e-6 where the same schedule with coordinate steps alone stays above 1e-2."""
    x0 = jax.random.uniform(jax.random.key(0), (32, 10), minval=-5, maxval=5)
    medians = {}
    for name, settings in (("default", {}), ("coordinates", {"proposal": "values"})):
        cfg = AnnealConfig(**{"low": -5.0, "high": 5.0, "iterations": 20000, "chunk_size": 5000, **settings})
        result = anneal.run(functions.rotated_ellipsoid, x0, key=1, config=cfg)
        medians[name] = float(np.median(np.asarray(result.best_energy)))
    assert medians["default"] < 1e-6 and medians["coordinates"] > 1e-2, medians


def test_a_group_too_small_to_learn_from_is_refused_before_compiling():
    with pytest.raises(ValueError, match="needs at least 4 chains, not 2"):
        anneal.init(functions.sphere, jnp.zeros((4, 3)), key=0,
                    config=AnnealConfig(low=-1.0, high=1.0, proposal="covariance", group_size=2))
