"""Sweep configs, the one-population sweep run and its table."""

import csv
import json
import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from spider_mjx import cli, runs, sweep

GRID = """
model = "pointmass"
chains_per_setting = 2
iterations = 4
[model_settings]
duration_s = 0.2
warmup_s = 0.0
[annealing]
chunk_size = 2
schedule = "accepts"
[grid]
energy = [0.0, 1.0]
velocity = [1.0, 10.0]
[[settings]]
name = "cool-fast"
velocity = 1.0
cooling_factor = 0.5
"""


def test_grid_and_list_expand_to_settings():
    config = sweep.parse(GRID)
    assert [s.name for s in config.settings][-1] == "cool-fast"
    assert len(config.settings) == 5
    assert {(s.weights.energy, s.weights.velocity) for s in config.settings[:4]} == {(0, 1), (0, 10), (1, 1), (1, 10)}
    population = sweep.population(config)
    assert population.chains == 10
    np.testing.assert_array_equal(population.chain_weights[8:, 1], 1.0)
    assert population.config.cooling_factor == (0.95,) * 8 + (0.5, 0.5)


@pytest.mark.parametrize(
    "text, key",
    [
        ('model = "pointmass"\nbogus = 1\n[grid]\nvelocity = [1.0]', "bogus"),
        ('model = "hexapod"\n[grid]\nvelocity = [1.0]', "model"),
        ('model = "mjx"\n[grid]\nvelocity = [1.0]', "now called 'rigid'"),
        ('model = "pointmass"\nchains_per_setting = "many"\n[grid]\nvelocity = [1.0]', "chains_per_setting"),
        ('model = "pointmass"\n[grid]\nspeed = [1.0]', "speed"),
        ('model = "pointmass"\n[grid]\nvelocity = []', "velocity"),
        ('model = "pointmass"\n[[settings]]\nvelocity = "fast"', "velocity"),
        ('model = "pointmass"\n[[settings]]\nvelocity = -1.0', "velocity"),
        ('model = "pointmass"\n[annealing]\ntemperature = 1.0\n[grid]\nvelocity = [1.0]', "temperature"),
        ('model = "pointmass"', "empty grid"),
        ('model = "pointmass"\ncontrols = 3\n[grid]\nvelocity = [1.0]', "controls"),
        ('model = "pointmass"\n[annealing]\ntable_shape = [2, 3]\n[grid]\nvelocity = [1.0]', "table_shape"),
        ('model = "pointmass"\n[annealing]\ngroup_size = 2\n[grid]\nvelocity = [1.0]', "group_size"),
        ('model = "pointmass"\n[grid', "TOML"),
    ],
)
def test_config_errors_name_the_key(text, key):
    with pytest.raises(ValueError, match=key):
        sweep.parse(text)


def test_a_sweep_of_fourier_controls_restarts_within_each_setting():
    text = GRID.replace("iterations = 4", 'iterations = 4\ncontrols = "fourier:2"').replace(
        "chunk_size = 2", 'chunk_size = 2\nproposal = "function:0.5,values:0.5"\nrestart = "population-best"')
    population = sweep.population(sweep.parse(text))
    assert population.controls == "fourier:2" and population.config.table_shape == (32, 5)
    assert population.config.group_size == 2  # the chains of one setting
    assert len(population.config.low) == 160 and population.config.low[:2] == (0.0, -0.5)
    with pytest.raises(ValueError, match="sweep config key 'controls': fourier:60 needs"):
        sweep.population(sweep.parse(text.replace("fourier:2", "fourier:60")))


def test_sweep_runs_as_one_population_and_writes_a_table(tmp_path, capsys):
    config = tmp_path / "sweep.toml"
    config.write_text(GRID)
    out = tmp_path / "run"
    assert cli.main(["sweep", str(config), "--out", str(out), "--no-progress", "--rerun", "off", "--validate-s", "1",
                     "--no-validate-perturbed"]) == 0
    with open(out / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 5
    for column in ("setting", "w_energy", "w_velocity", "best_E", "median_E", "energy_J", "forward_velocity_m_per_s",
                   "speed_body_lengths_per_s", "energy_per_metre_J_per_m", "height_mean_m", "lateral_drift_m",
                   "heading_change_rad", "airborne_fraction", "roughness", "duty_factor", "gait", "cooling_factor",
                   "w_heading", "w_upright", "w_steadiness", "validated_chain", "validated_speed_body_lengths_per_s",
                   "validated_heading_change_rad", "validated_lateral_drift_m", "validated_upright"):
        assert column in rows[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["chains"] == 10 and summary["settings"] == 5
    # Both chains of every setting (fewer than 8) are validated, over 1 s; each setting's validated best is its own.
    validated = summary["validation"]
    assert validated["seconds"] == 1.0 and len(validated["chains"]) == 10 and validated["starts"] == ["nominal"]
    by_chain = {c["chain"]: c for c in validated["chains"]}
    for i, row in enumerate(rows):
        assert 2 * i <= int(row["validated_chain"]) < 2 * i + 2
        chain = by_chain[int(row["validated_chain"])]
        assert float(row["validated_speed_body_lengths_per_s"]) == pytest.approx(chain["speed_body_lengths_per_s"])
    assert summary["evaluations"] == 10 * (1 + 8 + 4)
    # The best chain of each setting lies in that setting's block of chains.
    for i, row in enumerate(rows):
        assert 2 * i <= int(row["best_chain"]) < 2 * i + 2


def test_smoke_shrinks_the_paper_sweeps():
    for path in ("experiments/exp1_pointmass.toml", "experiments/exp2_rigid.toml", "experiments/exp2_rigid_cpu.toml",
                 "experiments/exp2_rigid_paper.toml"):
        config = sweep.load(path, smoke=True)
        assert config.run.chains == 2 and config.annealing.iterations == 4
        assert len(config.settings) == 5  # the paper's four and walk


def test_the_command_line_resizes_a_sweep_and_refuses_a_size_that_is_none(capsys):
    config = sweep.load("experiments/exp1_pointmass.toml", chains_per_setting=3, iterations=7)
    assert config.run.chains == 3 and config.annealing.iterations == 7 and len(config.settings) == 5
    assert sweep.population(config).chains == 15
    with pytest.raises(ValueError, match="`chains_per_setting` must be a positive integer, got 0"):
        sweep.load("experiments/exp1_pointmass.toml", chains_per_setting=0)
    assert cli.main(["sweep", "experiments/exp1_pointmass.toml", "--iterations", "-1"]) == 2
    assert "--iterations must be a positive integer, got -1." in capsys.readouterr().err


def test_missing_config_is_one_sentence(tmp_path, capsys):
    assert cli.main(["sweep", str(tmp_path / "none.toml")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert cli.main(["sweep", str(tmp_path)]) == 2
    assert "is a directory, not a TOML file" in capsys.readouterr().err


@pytest.mark.slow
def test_a_sweep_killed_at_a_random_moment_resumes_bitwise(tmp_path):
    config = tmp_path / "sweep.toml"
    config.write_text(GRID.replace("iterations = 4", "iterations = 8"))
    flags = ["--no-progress", "--rerun", "off", "--validate-chains", "0", "--checkpoint-every", "1"]
    reference, killed = tmp_path / "reference", tmp_path / "killed"
    assert cli.main(["sweep", str(config), "--out", str(reference), *flags]) == 0
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    proc = subprocess.Popen([sys.executable, "-m", "spider_mjx.cli", "sweep", str(config), "--out", str(killed),
                             *flags], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while time.time() < deadline and not (killed / runs.CHECKPOINT).exists():
        time.sleep(0.02)
    time.sleep(random.Random(0).uniform(0.0, 1.0))  # somewhere after the first checkpoint: a chunk or a write
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (killed / "summary.json").exists(), "the sweep finished before it could be killed"
    assert cli.main(["anneal", "--resume", str(killed), *flags]) == 0
    for name in ("controls", "best_energy"):
        np.testing.assert_array_equal(np.load(killed / "best_controls.npz")[name],
                                      np.load(reference / "best_controls.npz")[name])
    assert (killed / "sweep.csv").read_text() == (reference / "sweep.csv").read_text()
