"""BIPOP-CMA-ES: its levels, its regimes by budget, its restarts, its exact budget and its resume."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_runs import assert_same_run, interrupted_run

from spider_mjx import bipop, cli, evolution, functions, optimizers


def test_the_levels_halve_the_slots_down_to_cma_es_s_default_population():
    assert bipop.levels(64, 30) == (16, 32, 64)  # default 4 + floor(3 ln 30) = 14
    assert bipop.levels(128, 64) == (16, 32, 64, 128)  # default 16: 16 is kept
    assert bipop.levels(96, 2) == (6, 12, 24, 48, 96)  # default 6
    assert bipop.levels(16, 3200) == (16,)  # fewer slots than the default: one level
    assert bipop.levels(20, 2) == (10, 20)  # 5 is below the default


@pytest.fixture(scope="module")
def sphere_run():
    """Two BIPOP runs of 24 slots on a 2-D sphere, long enough for many regimes (a sphere stops them fast)."""
    config = bipop.BipopConfig(low=-5.0, high=5.0, iterations=600, chunk_size=200, population_size=24)
    x0 = jax.random.uniform(jax.random.key(0), (48, 2), minval=-5.0, maxval=5.0)
    return bipop.run(functions.sphere, x0, key=1, config=config), config


def test_bipop_converges_restarts_and_spends_exactly_its_budget(sphere_run):
    result, config = sphere_run
    assert float(jnp.max(result.best_energy.reshape(2, 24).min(axis=1))) < 1e-10
    assert result.evaluations == 48 * (config.iterations + 1)
    np.testing.assert_array_equal(np.asarray(result.state.evaluations), config.iterations + 1)
    restarts = np.asarray(result.state.restarts)
    assert np.all(restarts >= 3), restarts  # a converged sphere stops every instance: many regimes
    assert set(np.unique(result.history["population"])) >= {6, 24}  # small and top levels both ran


def test_the_regimes_share_the_budget_as_bipop_does(sphere_run):
    result, config = sphere_run
    large, small = np.asarray(result.state.large_generations), np.asarray(result.state.small_generations)
    assert np.all(large + small == config.iterations) and np.all(small > 0) and np.all(large > 0)
    # The choice itself: small while the small regimes have spent less than the large ones, else the next large
    # level (kept at the top); a small one below the last large level, at a smaller step.
    dim, slots = 2, 24
    top = len(bipop.levels(slots, dim)) - 1
    m0 = slots // bipop.levels(slots, dim)[0]
    group = {"states": None, "level": jnp.int32(1), "large_level": jnp.int32(2), "small": jnp.bool_(False),
             "large_generations": jnp.int32(50), "small_generations": jnp.int32(20),
             "stopped": jnp.ones(m0, bool), "stall": jnp.zeros(m0, jnp.int32),
             "instance_best": jnp.zeros(m0, jnp.float32), "restarts": jnp.int32(4)}
    for seed in range(20):
        chosen = bipop.restart(group, jax.random.key(seed), config, dim)
        assert bool(chosen["small"]) and 0 <= int(chosen["level"]) <= 1 and int(chosen["restarts"]) == 5
        assert float(jnp.max(chosen["states"].std)) <= config.std_init
        active = slots // bipop.levels(slots, dim)[int(chosen["level"])]
        np.testing.assert_array_equal(np.asarray(chosen["stopped"]), np.arange(m0) >= active)
    large = bipop.restart({**group, "large_level": jnp.int32(0), "small_generations": jnp.int32(50)},
                           jax.random.key(0), config, dim)
    assert not bool(large["small"]) and int(large["level"]) == int(large["large_level"]) == 1 < top
    at_top = bipop.restart({**group, "large_level": jnp.int32(top), "small_generations": jnp.int32(60)},
                            jax.random.key(0), config, dim)
    assert int(at_top["level"]) == top and float(jnp.max(at_top["states"].std)) == pytest.approx(config.std_init)


def test_bipop_beats_one_cma_es_on_rotated_rastrigin_at_equal_evaluations():
    fn, half = functions.ALL["rotated-rastrigin"]
    x0 = jax.random.uniform(jax.random.key(0), (32, 10), minval=-half, maxval=half)
    restarted = bipop.run(fn, x0, key=1, config=bipop.BipopConfig(low=-half, high=half, iterations=1500,
                                                                  chunk_size=500, population_size=32))
    once = evolution.run(fn, x0, key=1, config=evolution.EvolutionConfig(low=-half, high=half, iterations=1500,
                                                                         chunk_size=500, population_size=32))
    assert float(np.min(restarted.best_energy)) < float(np.min(once.best_energy))


def test_bipop_is_in_the_registry_and_refuses_what_does_not_fit():
    assert optimizers.module("bipop-cmaes") is bipop and "bipop-cmaes" in optimizers.NAMES
    with pytest.raises(ValueError, match="population_size must be at least 4"):
        bipop.BipopConfig(population_size=2)
    with pytest.raises(ValueError, match="share their objective weights"):
        weights = np.repeat(np.eye(4, dtype=np.float32)[:2], [3, 5], axis=0)
        bipop.init(lambda x, w: jnp.sum(x, axis=1), jnp.zeros((8, 2)), key=0,
                   config=bipop.BipopConfig(iterations=2, population_size=4), chain_params=weights)


BIPOP_RUN = ["--optimizer", "bipop-cmaes", "--population-size", "8", "--chains", "8", "--iterations", "12",
             "--chunk-size", "3", "--duration-s", "0.2", "--warmup-s", "0", "--no-progress", "--checkpoint-every", "1",
             "--seed", "3", "--validate-chains", "0", "--rerun", "off"]


@pytest.mark.slow
def test_a_bipop_run_on_the_spider_resumes_exactly(tmp_path, monkeypatch):
    reference = tmp_path / "reference"
    assert cli.main(["anneal", "--out", str(reference), *BIPOP_RUN]) == 0
    summary = json.loads((reference / "summary.json").read_text())
    assert summary["optimizer"] == "bipop-cmaes" and summary["evaluations"] == 8 * 13 and "restarts" in summary
    out = tmp_path / "interrupted"
    interrupted_run(out, monkeypatch, at_iteration=6, args=BIPOP_RUN)
    assert cli.main(["anneal", "--resume", str(out), "--no-progress"]) == 0
    assert_same_run(reference, out, series=("energy", "best_energy", "search_std", "population", "iteration"))
