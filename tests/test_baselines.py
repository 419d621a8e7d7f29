"""The baselines (evosax strategies, Adam through the physics): they improve, count exactly, resume exactly."""

import csv
import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_runs import assert_same_run, interrupted_run

from spider_mjx import anneal, cli, driver, evolution, functions, gradient, models, objective, optimizers

BUDGET = 24  # evaluations per chain


def configs(low, high, budget=BUDGET, **evolution_settings):
    """One config per optimizer, each with iterations chosen so that every chain spends ``budget`` evaluations."""
    made = {"sa": anneal.AnnealConfig(low=low, high=high, iterations=1, chunk_size=5)}
    for name in ("cmaes", "sep-cmaes", "openes"):
        made[name] = evolution.EvolutionConfig(low=low, high=high, iterations=1, chunk_size=5, algorithm=name,
                                               **evolution_settings)
    made["gradient"] = gradient.GradientConfig(low=low, high=high, iterations=1, chunk_size=5)
    return {name: dataclasses.replace(c, iterations=budget - c.initial_evaluations) for name, c in made.items()}


def runs_on_the_pointmass_spider(names):
    """Optimizers on the point-mass spider (0.3 s scored) for the same budget, from the same start."""
    model = models.load("pointmass", duration_s=0.3, warmup_s=0.0)
    energy = objective.energy_function(model)
    chains = 8
    weights = objective.weight_matrix(models.presets("pointmass")["velocity-only"], chains)
    x0 = jax.random.uniform(jax.random.key(0), (chains, 3200))
    e0 = np.asarray(energy(x0, weights)[0])
    # One chunk each, so each optimizer compiles the physics once (chunking has its own tests).
    settings = {name: dataclasses.replace(c, chunk_size=c.iterations)
                for name, c in configs(0.0, 1.0, population_size=4).items()}
    results = {name: driver.run(optimizers.module(name), energy, x0, key=3, config=settings[name],
                                chain_params=weights) for name in names}
    return e0, results, chains


@pytest.fixture(scope="module")
def pointmass_runs():
    """The gradient-free optimizers (full CMA-ES's 3200 x 3200 eigendecomposition per generation is too slow for
    CI: see the rigid test; Adam, whose compile through the physics is slow, is the slow test below)."""
    return runs_on_the_pointmass_spider(["sa", "sep-cmaes", "openes"])


def improves(e0, result, name):
    best = np.asarray(result.best_energy)
    # e0 is evaluated op by op, the optimizer's first energies by its jitted program: float32 rounding parts them.
    assert np.all(best <= e0 + 1e-5)
    assert np.mean(e0 - best) > 0.05, f"{name}: mean improvement {np.mean(e0 - best):.4f}"


def spends_exactly_the_budget(result, chains, name):
    assert result.evaluations == chains * BUDGET, name
    np.testing.assert_array_equal(np.asarray(result.state.evaluations), BUDGET)


@pytest.mark.parametrize("name", ["sa", "sep-cmaes", "openes"])
def test_every_optimizer_improves_on_the_pointmass_spider(pointmass_runs, name):
    e0, results, _ = pointmass_runs
    improves(e0, results[name], name)


def test_equal_budgets_cost_exactly_equal_evaluations(pointmass_runs):
    _, results, chains = pointmass_runs
    for name, result in results.items():
        spends_exactly_the_budget(result, chains, name)


@pytest.mark.slow
def test_adam_improves_on_the_pointmass_spider_within_the_budget():
    e0, results, chains = runs_on_the_pointmass_spider(["gradient"])
    improves(e0, results["gradient"], "gradient")
    spends_exactly_the_budget(results["gradient"], chains, "gradient")


def test_cmaes_improves_on_the_rigid_spider():
    model = models.load("rigid", backend="mujoco", duration_s=0.3, warmup_s=0.0)
    energy = objective.energy_function(model)
    chains = 16
    weights = objective.weight_matrix(models.presets("rigid")["ev-only"], chains)
    x0 = jax.random.uniform(jax.random.key(1), (chains, 64), minval=model.control_low, maxval=model.control_high)
    config = evolution.EvolutionConfig(low=model.control_low, high=model.control_high, iterations=8, chunk_size=4,
                                       population_size=8)
    result = evolution.run(energy, x0, key=2, config=config, chain_params=weights)
    e0 = np.asarray(energy(x0, weights)[0])
    assert result.evaluations == chains * 9
    assert np.asarray(result.best_energy).min() < e0.min()
    x = np.asarray(result.state.x)
    assert np.all((x >= model.control_low) & (x <= model.control_high))


@pytest.mark.parametrize("algorithm", ["cmaes", "sep-cmaes"])
def test_cma_converges_on_the_sphere(algorithm):
    config = evolution.EvolutionConfig(low=-5.0, high=5.0, iterations=300, chunk_size=100, algorithm=algorithm,
                                       population_size=12)
    x0 = jax.random.uniform(jax.random.key(0), (24, 8), minval=-5.0, maxval=5.0)
    result = evolution.run(functions.sphere, x0, key=0, config=config)
    assert float(jnp.max(result.best_energy.reshape(2, 12).min(axis=1))) < 1e-6


def test_adam_converges_on_the_sphere_and_respects_the_box():
    config = gradient.GradientConfig(low=-5.0, high=5.0, iterations=400, chunk_size=100, learning_rate=0.01)
    x0 = jax.random.uniform(jax.random.key(0), (6, 8), minval=-5.0, maxval=5.0)
    result = gradient.run(functions.sphere, x0, key=0, config=config)
    assert float(jnp.max(result.best_energy)) < 1e-3
    # A minimum outside the box: projected Adam ends on the boundary, never beyond it.
    shifted = gradient.run(lambda x: jnp.sum((x - 7.0) ** 2, axis=1), x0, key=0, config=config)
    np.testing.assert_allclose(np.asarray(shifted.x), 5.0, atol=1e-5)


@pytest.mark.parametrize("name", ["sa", "gradient"])  # evolution: test_evolution_results_do_not_depend_on_the_chunk_size
def test_a_shorter_last_chunk_is_the_same_program_and_summarises_only_its_own_steps(name):
    method = optimizers.module(name)
    config = dataclasses.replace(configs(-5.12, 5.12, population_size=4)[name], iterations=5, chunk_size=3)
    x0 = jax.random.uniform(jax.random.key(2), (8, 3), minval=-5.0, maxval=5.0)
    state = method.init(functions.rastrigin, x0, key=0, config=config)
    chunk = method.make_chunk(functions.rastrigin, config)
    # The length of a chunk is an input of one compiled program (a run of 3 + 2 iterations compiles once).
    assert chunk.lower(state, None, 3).as_text() == chunk.lower(state, None, 2).as_text()
    chunked, stepwise = (driver.run(method, functions.rastrigin, x0, key=0, config=dataclasses.replace(config,
                         chunk_size=size)).history for size in (3, 1))
    over_chunk = {"acceptance_ratio": np.mean, "rejection_ratio": np.mean, "reverts_in_chunk": np.sum}
    for series, last in chunked.items():
        # The last chunk ran iterations 4 and 5: its summary is theirs, step by step.
        of_steps = over_chunk.get(series, lambda rows, axis: rows[-1])(stepwise[series][3:], axis=0)
        np.testing.assert_allclose(last[-1], of_steps, rtol=1e-6, err_msg=series)
    assert np.ptp(stepwise["energy"][-1]) > 0 and chunked.keys() == stepwise.keys()


@pytest.mark.parametrize("name", ["sa", "cmaes", "openes", "gradient"])
def test_the_stored_controls_are_the_evaluated_ones(name):
    # The energy function hands back what it was given: the best (and current) controls must be exactly the
    # points whose energies are stored, also where the box normalisation does not round-trip in float32.
    def rastrigin_seeing(x):
        return functions.rastrigin(x), {"seen": x}

    config = configs((-5.3,) * 8, (2.9,) * 8, budget=41, population_size=4)[name]
    x0 = jax.random.uniform(jax.random.key(1), (8, 8), minval=-5.3, maxval=2.9)
    result = driver.run(optimizers.module(name), rastrigin_seeing, x0, key=0, config=config)
    np.testing.assert_array_equal(np.asarray(result.best_aux["seen"]), np.asarray(result.best_x))
    np.testing.assert_array_equal(np.asarray(result.aux["seen"]), np.asarray(result.x))


def test_evolution_results_do_not_depend_on_the_chunk_size():
    x0 = jax.random.uniform(jax.random.key(4), (16, 5), minval=-5.12, maxval=5.12)
    runs = [evolution.run(functions.rastrigin, x0, key=5, config=evolution.EvolutionConfig(
        low=-5.12, high=5.12, iterations=30, chunk_size=size, population_size=8)) for size in (30, 7)]
    for a, b in zip(jax.tree.leaves(runs[0].state), jax.tree.leaves(runs[1].state)):
        if jax.dtypes.issubdtype(a.dtype, jax.dtypes.prng_key):
            a, b = jax.random.key_data(a), jax.random.key_data(b)
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # 30 = 4 x 7 + 2: the last chunk's spread is that of its second generation, as in one chunk.
    np.testing.assert_array_equal(runs[1].history["search_std"][-1], runs[0].history["search_std"][-1])


def test_a_strategy_must_not_mix_objective_weights():
    config = evolution.EvolutionConfig(low=0.0, high=1.0, iterations=2, population_size=4)
    weights = np.repeat(np.eye(4, dtype=np.float32)[:2], [3, 5], axis=0)  # 3 chains of one, 5 of another
    with pytest.raises(ValueError, match="share their objective weights"):
        evolution.init(lambda x, w: jnp.sum(x, axis=1), jnp.zeros((8, 2)), key=0, config=config, chain_params=weights)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--optimizer", "cmaes", "--chains", "10"], "multiple of --population-size"),
        (["--optimizer", "cmaes", "--population-size", "2"], "population_size must be at least 4"),
        (["--optimizer", "openes", "--population-size", "5", "--chains", "10"], "must be even"),
        (["--optimizer", "sep-cmaes", "--std-init", "-1"], "std_init"),
        (["--optimizer", "gradient", "--learning-rate", "nan"], "learning_rate"),
        (["--optimizer", "gradient", "--model", "rigid", "--backend", "mujoco"], "only the pointmass"),
        (["--optimizer", "gradient", "--model", "rigid", "--backend", "mjx"], "only the pointmass"),
    ],
)
def test_bad_optimizer_settings_are_one_sentence(args, message, tmp_path, capsys):
    assert cli.main(["anneal", "--out", str(tmp_path / "run"), "--no-progress", *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "run" / "config.json").exists()


BASELINE_RUN = ["--optimizer", "sep-cmaes", "--population-size", "4", "--chains", "8", "--iterations", "12",
                "--chunk-size", "3", "--duration-s", "0.3", "--warmup-s", "0", "--no-progress", "--checkpoint-every", "1",
                "--seed", "3", "--validate-chains", "0"]


@pytest.mark.slow
def test_a_baseline_run_resumes_exactly(tmp_path, monkeypatch):
    reference = tmp_path / "reference"
    assert cli.main(["anneal", "--out", str(reference), *BASELINE_RUN]) == 0
    summary = json.loads((reference / "summary.json").read_text())
    assert summary["optimizer"] == "sep-cmaes" and summary["evaluations"] == 8 * 13
    assert set(np.load(reference / "history.npz").files) >= {"energy", "best_energy", "search_std"}
    out = tmp_path / "interrupted"
    interrupted_run(out, monkeypatch, at_iteration=6, args=BASELINE_RUN)
    assert cli.main(["anneal", "--resume", str(out), "--no-progress"]) == 0
    assert_same_run(reference, out, series=("energy", "best_energy", "search_std", "iteration"))


@pytest.mark.slow
def test_the_comparison_script_measures_and_reports(tmp_path):
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[1] / "experiments" / "compare_optimizers.py"
    out = tmp_path / "cmp"
    measure = subprocess.run([sys.executable, str(script), "--model", "pointmass", "--chains", "8", "--population-size",
                              "4", "--budgets", "17", "30", "--replicas", "2", "--duration-s", "0.1", "--warmup-s", "0",
                              "--validate-s", "0.5", "--methods", "sa", "sep-cmaes@fourier:2", "--out", str(out)],
                             capture_output=True, text=True, timeout=900)
    assert measure.returncode == 0, measure.stderr[-2000:]
    finals = list(csv.DictReader(open(out / "final.csv")))
    assert [(r["method"], int(r["budget"]), int(r["replica"])) for r in finals] == [
        ("sa", 17, 0), ("sa", 17, 1), ("sa", 30, 0), ("sa", 30, 1),
        ("sep-cmaes@fourier:2", 17, 0), ("sep-cmaes@fourier:2", 17, 1), ("sep-cmaes@fourier:2", 30, 0),
        ("sep-cmaes@fourier:2", 30, 1)]
    curves = list(csv.DictReader(open(out / "curves.csv")))
    assert {int(r["evaluations_per_chain"]) for r in curves} == {17, 30}
    report = subprocess.run([sys.executable, str(script), "--report", str(out), "--figure", str(tmp_path / "f.png")],
                            capture_output=True, text=True, timeout=300)
    assert report.returncode == 0 and "| sep-cmaes@fourier:2 | 30 |" in report.stdout
    assert (tmp_path / "f.png").stat().st_size > 0
