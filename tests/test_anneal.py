"""The annealer's rules, statistics and guarantees, on energies whose answers are known."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from spider_mjx import anneal, functions
from spider_mjx.anneal import AnnealConfig


def paper(**settings):
    """The paper's annealer (Gaussian steps of every coordinate up to 10% of the box) with ``settings``."""
    return dataclasses.replace(anneal.PAPER, **settings)


def constant(value):
    return lambda x: jnp.full((x.shape[0],), value, jnp.float32)


def leaves_equal(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    for u, v in zip(la, lb):
        if jnp.issubdtype(u.dtype, jax.dtypes.prng_key):
            u, v = jax.random.key_data(u), jax.random.key_data(v)
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))


@pytest.mark.parametrize("delta_over_t", [0.1, 0.7, 2.0])
def test_uphill_acceptance_matches_exp_minus_delta_over_t(delta_over_t):
    chains, temperature = 20000, 0.5
    cfg = AnnealConfig(low=-1.0, high=1.0, initial_temperature=temperature, iterations=1)
    state = anneal.init(constant(0.0), jnp.zeros((chains, 3)), key=jax.random.key(3), config=cfg)
    _, metrics = anneal.step(state, constant(delta_over_t * temperature), cfg)
    p = math.exp(-delta_over_t)
    measured = float(jnp.mean(metrics["accepted"]))
    assert abs(measured - p) < 4 * math.sqrt(p * (1 - p) / chains)


def test_downhill_always_accepted():
    cfg = AnnealConfig(low=-1.0, high=1.0, initial_temperature=1e-6, iterations=1)
    state = anneal.init(constant(0.0), jnp.zeros((5000, 2)), key=jax.random.key(0), config=cfg)
    _, metrics = anneal.step(state, constant(-1e-3), cfg)
    assert bool(jnp.all(metrics["accepted"]))


def test_cooling_is_t0_times_factor_to_the_annealing_steps():
    cfg = AnnealConfig(low=0.0, high=1.0, initial_temperature=2.0, iterations=137, chunk_size=50, schedule="accepts")
    # Equal energies are always accepted, so every proposal counts towards cooling.
    result = anneal.run(constant(1.0), jnp.full((4, 2), 0.5), key=0, config=cfg)
    steps = np.asarray(result.state.annealing_steps)
    np.testing.assert_array_equal(steps, 137 // 10)
    np.testing.assert_allclose(np.asarray(result.state.temperature), 2.0 * 0.95**13, rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(result.state.accepts_at_temperature), 137 % 10)


def test_per_chain_cooling_and_initial_temperature():
    cfg = AnnealConfig(low=0.0, high=1.0, initial_temperature=(1.0, 2.0, 4.0), cooling_factor=(0.9, 0.95, 1.0),
                       iterations=40, chunk_size=40, schedule="accepts")
    result = anneal.run(constant(0.0), jnp.full((3, 2), 0.5), key=0, config=cfg)
    np.testing.assert_allclose(np.asarray(result.state.temperature), [0.9**4, 2 * 0.95**4, 4.0], rtol=1e-6)
    with pytest.raises(ValueError, match="cooling_factor gives 3 values for 4 chains"):
        anneal.init(constant(0.0), jnp.zeros((4, 2)), key=jax.random.key(0), config=cfg)


def _accept_then_reject(n_rejections, window, ratio):
    """Accept twice (x0 -> x1 -> x2), then reject n times; return (state, x1, x2)."""
    cfg = AnnealConfig(low=-1.0, high=1.0, initial_temperature=1.0, rejection_window=window, rejection_ratio=ratio,
                       schedule="accepts")
    state = anneal.init(constant(0.0), jnp.zeros((3, 4)), key=jax.random.key(1), config=cfg)
    state, _ = anneal.step(state, constant(-1.0), cfg)
    x1 = state.x
    state, _ = anneal.step(state, constant(-2.0), cfg)
    x2 = state.x
    for _ in range(n_rejections):
        state, m = anneal.step(state, constant(jnp.inf), cfg)
    return state, x1, x2, m


def test_revert_fires_only_above_the_threshold():
    # Window of 10 holding 2 accepts and 8 rejections: ratio 0.8 is not above 0.8.
    state, _, x2, m = _accept_then_reject(8, window=10, ratio=0.8)
    assert not bool(jnp.any(m["reverted"]))
    np.testing.assert_array_equal(np.asarray(state.x), np.asarray(x2))
    # Threshold 0.7: the same window (0.8 > 0.7) reverts to the solution accepted before x2.
    state, x1, _, m = _accept_then_reject(8, window=10, ratio=0.7)
    assert bool(jnp.all(m["reverted"]))
    np.testing.assert_array_equal(np.asarray(state.x), np.asarray(x1))
    np.testing.assert_array_equal(np.asarray(state.energy), -1.0)
    np.testing.assert_array_equal(np.asarray(state.restarts), 1)
    assert np.asarray(state.best_energy).tolist() == [-2.0] * 3


def test_paper_threshold_counts_exactly():
    cfg = AnnealConfig()
    assert cfg.max_window_rejections == 998  # 999 of 1000 rejected is > 99.8%, 998 is not


def test_flat_energy_samples_the_box_uniformly_without_boundary_pileup():
    chains = 4096
    cfg = AnnealConfig(low=0.0, high=1.0, initial_temperature=1.0, cooling_factor=1.0, rejection_ratio=1.0,
                       step_size=0.5, iterations=200, chunk_size=200)
    x0 = jnp.full((chains, 1), 0.999)
    result = anneal.run(constant(0.0), x0, key=5, config=cfg)
    x = np.asarray(result.x[:, 0])
    counts, _ = np.histogram(x, bins=10, range=(0, 1))
    expected = chains / 10
    assert np.all(np.abs(counts - expected) < 4 * math.sqrt(expected * 0.9)), counts
    # Clipping would put a finite mass exactly on the bounds.
    assert np.mean((x == 0.0) | (x == 1.0)) < 1e-3


def test_fixed_temperature_samples_the_boltzmann_distribution():
    chains, temperature, bound = 4096, 1.0, 3.0
    cfg = AnnealConfig(low=-bound, high=bound, initial_temperature=temperature, cooling_factor=1.0,
                       rejection_ratio=1.0, iterations=400, chunk_size=400, schedule="accepts")
    x0 = jax.random.uniform(jax.random.key(0), (chains, 1), minval=-bound, maxval=bound)
    result = anneal.run(lambda x: 0.5 * jnp.sum(x**2, axis=1), x0, key=7, config=cfg)
    x2 = np.asarray(result.x[:, 0]) ** 2
    # Second moment of a standard normal truncated to [-3, 3].
    phi, big_phi = math.exp(-bound**2 / 2) / math.sqrt(2 * math.pi), math.erf(bound / math.sqrt(2))
    expected = 1 - 2 * bound * phi / big_phi
    assert abs(x2.mean() - expected) < 4 * x2.std() / math.sqrt(chains)


def test_nan_region_never_accepted_and_other_chains_untouched():
    chains = 16
    bad = jnp.arange(chains) % 3 == 0

    def poisoned(x, params):
        return jnp.where(params["bad"], jnp.nan, functions.rastrigin(x))

    # Each chain on its own (no population moves, whose partners would see the poisoned chains' solutions).
    cfg = AnnealConfig(low=-5.12, high=5.12, iterations=300, chunk_size=100, initial_temperature=5.0, proposal="values",
                       schedule="accepts")
    x0 = jax.random.uniform(jax.random.key(2), (chains, 2), minval=-5, maxval=5)
    clean = anneal.run(lambda x, p: functions.rastrigin(x), x0, key=9, config=cfg, chain_params={"bad": bad})
    dirty = anneal.run(poisoned, x0, key=9, config=cfg, chain_params={"bad": bad})
    good = ~np.asarray(bad)
    for name in ("x", "energy", "best_x", "best_energy", "temperature"):
        np.testing.assert_array_equal(np.asarray(getattr(dirty.state, name))[good], np.asarray(getattr(clean.state, name))[good])
    assert np.all(np.asarray(dirty.state.accepted)[~good] == 0)
    assert np.all(np.asarray(dirty.state.nonfinite)[~good] == 300)
    assert np.all(np.isinf(np.asarray(dirty.best_energy)[~good]))
    np.testing.assert_array_equal(np.asarray(dirty.x)[~good], np.asarray(x0)[~good])


def test_same_key_same_result_whatever_the_chunk_size():
    cfg = AnnealConfig(low=-5.12, high=5.12, iterations=230, chunk_size=23)
    x0 = jax.random.uniform(jax.random.key(4), (8, 3), minval=-5, maxval=5)
    a = anneal.run(functions.rastrigin, x0, key=11, config=cfg)
    b = anneal.run(functions.rastrigin, x0, key=11, config=AnnealConfig(**{**cfg.__dict__, "chunk_size": 100}))
    c = anneal.run(functions.rastrigin, x0, key=12, config=cfg)
    leaves_equal(a.state, b.state)
    assert not np.array_equal(np.asarray(a.x), np.asarray(c.x))
    assert a.history["energy"].shape == (10, 8) and b.history["energy"].shape == (3, 8)


def test_aux_follows_current_and_best_solutions():
    def with_aux(x):
        return functions.sphere(x), {"first": x[:, 0]}

    cfg = AnnealConfig(low=-1.0, high=1.0, iterations=200)
    x0 = jax.random.uniform(jax.random.key(0), (6, 2), minval=-1, maxval=1)
    r = anneal.run(with_aux, x0, key=1, config=cfg)
    np.testing.assert_array_equal(np.asarray(r.best_aux["first"]), np.asarray(r.best_x[:, 0]))
    np.testing.assert_array_equal(np.asarray(r.aux["first"]), np.asarray(r.x[:, 0]))


def test_evaluations_are_counted_exactly():
    cfg = AnnealConfig(low=-1.0, high=1.0, iterations=50, auto_temperature_rounds=4)
    r = anneal.run(functions.sphere, jnp.zeros((5, 2)), key=0, config=cfg)
    assert r.evaluations == 5 * (1 + 4 + 50)


def test_automatic_temperature_accepts_mean_uphill_move_with_target_probability():
    cfg = AnnealConfig(low=-1.0, high=1.0, auto_temperature_rounds=64, auto_acceptance=0.8)
    x0 = jnp.zeros((3, 2))
    state = anneal.init(functions.sphere, x0, key=jax.random.key(0), config=cfg)
    # From the origin every move is uphill, so T0 = -mean(E') / ln 0.8 > 0.
    assert np.all(np.asarray(state.initial_temperature) > 0)
    assert np.all(np.asarray(state.evaluations) == 65)


def test_rastrigin_2d_global_minimum():
    cfg = AnnealConfig(low=-5.12, high=5.12, iterations=5000, chunk_size=5000)
    x0 = jax.random.uniform(jax.random.key(1), (64, 2), minval=-5.12, maxval=5.12)
    r = anneal.run(functions.rastrigin, x0, key=0, config=cfg)
    assert np.mean(np.asarray(r.best_energy) < 1e-2) >= 0.9


def test_rosenbrock_2d_valley_floor():
    cfg = AnnealConfig(low=-2.0, high=2.0, iterations=20000, chunk_size=5000)
    x0 = jax.random.uniform(jax.random.key(1), (16, 2), minval=-2, maxval=2)
    r = anneal.run(functions.rosenbrock, x0, key=0, config=cfg)
    best = np.asarray(r.best_x)[np.argmin(np.asarray(r.best_energy))]
    assert np.max(np.abs(best - 1.0)) < 0.1
    assert np.median(np.max(np.abs(np.asarray(r.best_x) - 1.0), axis=1)) < 0.1


@pytest.mark.parametrize(
    "kwargs",
    [
        {"low": 1.0, "high": 1.0},
        {"low": 2.0, "high": 1.0},
        {"low": (0.0, 0.0), "high": (1.0, 1.0, 1.0)},
        {"low": [[0.0]], "high": 1.0},
        {"low": float("nan")},
        {"high": float("inf")},
        {"initial_temperature": 0.0},
        {"initial_temperature": -1.0},
        {"initial_temperature": float("nan")},
        {"cooling_factor": 0.0},
        {"cooling_factor": 1.5},
        {"cooling_factor": float("nan")},
        {"cooling_factor": (0.9, 1.2)},
        {"initial_temperature": (1.0, -1.0)},
        {"cooling_factor": [[0.9]]},
        {"iterations": 0},
        {"iterations": -5},
        {"iterations": 2.5},
        {"accepts_per_temperature": 0},
        {"rejection_window": 0},
        {"chunk_size": 0},
        {"rejection_ratio": 0.0},
        {"rejection_ratio": 1.2},
        {"step_size": -0.1},
        {"min_step_size": 0.5, "step_size": 0.1},
        {"move_fraction": 0.0},
        {"auto_acceptance": 1.0},
    ],
)
def test_invalid_config_refused_with_one_sentence(kwargs):
    with pytest.raises(ValueError) as err:
        AnnealConfig(**kwargs)
    message = str(err.value)
    assert message.endswith(".") and "\n" not in message


def test_bad_shapes_refused_before_compiling():
    cfg = AnnealConfig(low=(0.0, 0.0), high=(1.0, 1.0))
    with pytest.raises(ValueError, match="coordinates"):
        anneal.init(functions.sphere, jnp.zeros((4, 3)), key=jax.random.key(0), config=cfg)
    with pytest.raises(ValueError, match="shape"):
        anneal.init(functions.sphere, jnp.zeros((4,)), key=jax.random.key(0), config=AnnealConfig())
    with pytest.raises(ValueError, match="outside"):
        anneal.init(functions.sphere, jnp.full((4, 2), 2.0), key=jax.random.key(0), config=cfg)
    with pytest.raises(ValueError, match="NaN"):
        anneal.init(functions.sphere, jnp.full((4, 2), jnp.nan), key=jax.random.key(0), config=cfg)
    with pytest.raises(ValueError, match="energies of shape"):
        anneal.init(lambda x: jnp.zeros((1,)), jnp.zeros((4, 2)), key=jax.random.key(0), config=cfg)


def test_a_chunk_writes_its_new_state_into_the_state_it_is_given():
    cfg = AnnealConfig(low=-5.12, high=5.12, iterations=6, chunk_size=3)
    state = anneal.init(functions.rastrigin, jnp.zeros((64, 50)), key=jax.random.key(0), config=cfg)
    chunk = anneal.make_chunk(functions.rastrigin, cfg)
    state_bytes = sum(leaf.nbytes if not jnp.issubdtype(leaf.dtype, jax.dtypes.prng_key)
                      else jax.random.key_data(leaf).nbytes for leaf in jax.tree.leaves(state))
    analysis = chunk.lower(state, None, 3).compile().memory_analysis()
    # Every buffer of the state is reused for the new one (not a second copy in device memory) ...
    assert analysis.alias_size_in_bytes == state_bytes
    new, _ = chunk(state, None, 3)
    # ... so the given state is gone, and the new one is the one to keep.
    assert all(leaf.is_deleted() for leaf in jax.tree.leaves(state))
    assert int(new.iteration) == 3


@pytest.mark.parametrize("name", sorted(functions.BENCHMARKS))
def test_benchmark_functions_have_their_minimum_where_documented(name):
    fn, half = functions.BENCHMARKS[name]
    at = {"ackley": 0.0, "griewank": 0.0, "schwefel": 420.968746, "levy": 1.0}[name]
    x = np.full((1, 7), at)
    assert abs(float(fn(x, np)[0])) < 1e-4
    rng = np.random.default_rng(0)
    others = rng.uniform(-half, half, (2000, 7))
    assert np.all(fn(others, np) > float(fn(x, np)[0]))
    np.testing.assert_allclose(np.asarray(fn(jnp.asarray(others, jnp.float32))), fn(others, np), rtol=1e-3, atol=1e-2)
