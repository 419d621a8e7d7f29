"""Warm starts from a finished run, and the studies of the paper's future work (damage, righting, terrain)."""

import json
from pathlib import Path

import numpy as np
import pytest

from spider_mjx import cli, experiment, finished, models, objective, population, studies
from spider_mjx.anneal import AnnealConfig
from spider_mjx.experiment import RunOptions
from spider_mjx.population import Population

QUIET = RunOptions(progress=False, rerun="off", validate_chains=0)
TINY = dict(duration_s=0.2, settle_s=0.1, warmup_s=0.0)


@pytest.fixture(scope="module")
def source_run(tmp_path_factory):
    """A finished run of two objective settings ('fast' and 'frugal'), two chains each."""
    model = models.load("pointmass", **TINY)
    config = population.optimizer_config("sa", model, AnnealConfig(
        iterations=2, chunk_size=2, move_fraction=0.05))
    weights = [objective.Weights(velocity=1.0), objective.Weights(energy=1.0, velocity=0.1)]
    chains = Population("anneal", model, config, objective.weight_matrix(weights, 4), ["fast"] * 2 + ["frugal"] * 2, 0)
    out = tmp_path_factory.mktemp("source") / "run"
    experiment.run(chains, out, QUIET, report=lambda _: None)
    return out, chains


def test_a_warm_start_begins_every_chain_at_the_best_of_its_own_setting(source_run, tmp_path):
    out, source = source_run
    saved = np.load(out / "best_controls.npz")
    damaged = models.load("pointmass", disabled_legs=("L1",), **TINY)
    chains = population.anneal_population(damaged, objective.Weights(velocity=1.0), 3, seed=1,
                                          config=source.config)
    chains = Population("anneal", damaged, source.config, chains.chain_weights, ["frugal", "frugal", "other"], 1)
    warm = finished.warm_start(chains, out)
    energy = saved["best_energy"]
    frugal, best = 2 + int(np.argmin(energy[2:])), int(np.argmin(energy))
    np.testing.assert_array_equal(warm.initial[0], saved["controls"][frugal].ravel())
    np.testing.assert_array_equal(warm.initial[1], saved["controls"][frugal].ravel())
    np.testing.assert_array_equal(warm.initial[2], saved["controls"][best].ravel())  # no 'other': the run's best
    run = experiment.Run.start(warm, tmp_path / "warm", QUIET, report=lambda _: None)
    np.testing.assert_array_equal(np.asarray(run.state.x), warm.initial)
    assert json.loads((tmp_path / "warm" / "config.json").read_text())["init_from"] == str(out)
    # Resumed (before any iteration) it starts from the same tables, read back from its directory.
    again = experiment.Run.resume(tmp_path / "warm", QUIET, report=lambda _: None)
    np.testing.assert_array_equal(np.asarray(again.loop.x0), warm.initial)


def test_bad_warm_starts_are_one_sentence(source_run, tmp_path):
    out, source = source_run
    rigid = models.load("rigid", backend="mujoco", **TINY)
    with pytest.raises(ValueError, match="is a run of the pointmass spider; this run is of the rigid spider"):
        finished.warm_start(population.anneal_population(rigid, objective.Weights(), 2), out)
    model = models.load("pointmass", **TINY)
    fourier = population.anneal_population(model, objective.Weights(), 2, controls="fourier:2")
    with pytest.raises(ValueError, match="searched `controls` table; this run searches `controls` fourier:2"):
        finished.warm_start(fourier, out)
    with pytest.raises(ValueError, match="is .* a run directory"):
        finished.warm_start(population.anneal_population(model, objective.Weights(), 2), tmp_path)


STUDY = """
study = "{study}"
model = "{model}"
chains = 4
iterations = 4
budgets = [2, 4]
[annealing]
chunk_size = 2
[[cases]]
{case}
"""


@pytest.mark.parametrize("study, model, case, says", [
    ("damage", "pointmass", 'disabled_legs = ["L9"]', "case 'disabled_legs=L9': disabled_legs: unknown leg 'L9'"),
    ("damage", "pointmass", 'disabled_legs = ["L1", "L2", "L3", "L4", "R1", "R2", "R3", "R4"]', "every leg"),
    ("terrain", "pointmass", 'terrain = "slope:95"', "slope:95"),
    ("terrain", "pointmass", 'terrain = "steps:-0.02"', "steps:-0.02"),
    ("terrain", "pointmass", 'disabled_legs = ["L1"]', "gives none of terrain"),
    ("righting", "pointmass", 'start_pose = "upside-down"', "needs model = .rigid."),
    ("walking", "pointmass", 'terrain = "flat"', "'study' must be one of"),
])
def test_bad_study_configs_are_one_sentence(study, model, case, says):
    with pytest.raises(ValueError, match=says):
        studies.parse(STUDY.format(study=study, model=model, case=case))


def test_a_study_searches_the_controls_it_names():
    rigid = STUDY.format(study="damage", model="rigid", case='disabled_legs = ["L1"]').replace("chains = 4", "chains = 4\ncontrols = \"posture\"")
    config = studies.parse(rigid, backend="mujoco")
    assert config.run.controls == "posture" and config.model_for(config.cases[0], "mujoco").control_shape == (16, 5)
    assert studies.load("experiments/study_damage_rigid.toml").run.controls == "zero-mean"
    with pytest.raises(ValueError, match="set-point angle .* not pointmass"):
        studies.parse(rigid.replace('model = "rigid"', 'model = "pointmass"'))
    with pytest.raises(ValueError, match="'controls' must be a string"):
        studies.parse(rigid.replace('controls = "posture"', "controls = 3"))


def test_study_budgets_must_fall_on_chunks():
    text = STUDY.format(study="terrain", model="pointmass", case='terrain = "slope:5"').replace("[2, 4]", "[3]")
    with pytest.raises(ValueError, match="multiples of the chunk size"):
        studies.parse(text)


def test_the_righting_study_runs_from_one_command(tmp_path, capsys):
    out = tmp_path / "righting"
    assert cli.main(["study", "experiments/study_righting.toml", "--smoke", "--out", str(out), "--no-progress"]) == 0
    record = json.loads((out / "study.json").read_text())
    assert [row["case"] for row in record["rows"]] == ["upside down"]  # a smoke study runs its first case
    for row, run in zip(record["rows"], record["runs"]):
        assert 0.0 <= row["righted_fraction"] <= 1.0
        # The share of chains that right themselves is that of the saved best tables, re-simulated.
        model = models.load_saved(json.loads((out / run["name"] / "config.json").read_text()))
        terms = model.evaluate(np.load(out / run["name"] / "best_controls.npz")["controls"])
        assert row["righted_fraction"] == pytest.approx(np.mean(terms["righting_time"] < model.config.duration_s))
    assert (out / "study.png").stat().st_size > 0 and (out / "study.md").read_text().startswith(" ")
    # Run again into the same directory: every finished run is kept, nothing is annealed again.
    capsys.readouterr()
    assert cli.main(["study", "experiments/study_righting.toml", "--smoke", "--out", str(out), "--no-progress"]) == 0
    assert capsys.readouterr().out.count("finished before, kept") == 1


def test_a_righting_study_of_another_robot_says_how_far_it_departs_and_keeps_it_in_config_json(tmp_path):
    text = Path("experiments/study_righting_morphology.toml").read_text()
    first = text.index("[[cases]]")
    config = tmp_path / "morphology.toml"  # the config without its first case (the paper's robot)
    config.write_text(text[:first] + text[text.index("[[cases]]", first + 1):])
    out = tmp_path / "righting"
    assert cli.main(["study", str(config), "--smoke", "--out", str(out), "--no-progress"]) == 0
    record = json.loads((out / "study.json").read_text())
    (row,), (run,) = record["rows"], record["runs"]
    assert row["case"] == "hip pitch 90" and row["departure"] == "hip_pitch_range_deg 90"
    assert row["largest_change"] == pytest.approx(2.0)  # 90 degrees against the paper's 30
    assert 0 <= row["starts_righted"] <= 4 == run["righting"]["starts"]
    # The run's config.json holds the robot, and replays it: its hips pitch within +-90 degrees.
    model = models.load_saved(json.loads((out / run["name"] / "config.json").read_text()))
    pitch = model.mj_model.joint("L1_hip_pitch")
    np.testing.assert_allclose(model.mj_model.jnt_range[pitch.id], np.radians([-90.0, 90.0]), rtol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["damage", "terrain"])
def test_the_damage_and_terrain_studies_run_from_one_command(name, tmp_path):
    out = tmp_path / name
    assert cli.main(["study", f"experiments/study_{name}.toml", "--smoke", "--out", str(out), "--no-progress"]) == 0
    record = json.loads((out / "study.json").read_text())
    config = studies.load(f"experiments/study_{name}.toml")
    assert len(record["rows"]) == 1 + (name == "terrain") and len(config.cases) > 1
    for run in record["runs"]:
        assert [b["iteration"] for b in run["budgets"]] == [0, 2, 4]
        evaluations = [b["evaluations"] for b in run["budgets"]]
        assert evaluations == sorted(evaluations) and evaluations[-1] == run["summary"]["evaluations"]
    if name == "damage":
        intact = record["runs"][0]["budgets"][-1]["validated_speed_body_lengths_per_s"]
        for row in record["rows"]:
            assert row["target_speed_body_lengths_per_s"] == pytest.approx(0.8 * intact)
            warm = json.loads((out / f"case{record['rows'].index(row)}-warm" / "config.json").read_text())
            assert warm["init_from"] == str(out / "intact")


def test_a_study_refuses_a_directory_that_holds_another(tmp_path):
    first = studies.parse(STUDY.format(study="terrain", model="pointmass", case='terrain = "slope:5"'))
    second = studies.parse(STUDY.format(study="terrain", model="pointmass", case='terrain = "slope:6"'))
    studies.Study(first, tmp_path, report=lambda _: None)
    with pytest.raises(ValueError, match="holds another study"):
        studies.Study(second, tmp_path, report=lambda _: None)


def test_a_sweep_gives_lost_legs_and_terrain_as_model_settings_and_saves_them():
    from spider_mjx import sweep

    config = sweep.parse('model = "pointmass"\n[model_settings]\nterrain = "rough:0.005,2"\ndisabled_legs = ["R4"]\n'
                         'leg_loss = "limp"\n[[settings]]\nvelocity = 1.0\n')
    chains = sweep.population(config)
    saved = json.loads(json.dumps(chains.resolved()))  # as config.json holds it
    model = saved["model_config"]
    assert (model["terrain"], model["disabled_legs"], model["leg_loss"]) == ("rough:0.005,2", ["R4"], "limp")
    assert Population.from_resolved(saved).model.config == chains.model.config
    bad = 'model = "pointmass"\n[model_settings]\nterrain = "slope:90"\n[[settings]]\nvelocity = 1.0\n'
    with pytest.raises(ValueError, match="terrain slope:90"):
        sweep.population(sweep.parse(bad))
