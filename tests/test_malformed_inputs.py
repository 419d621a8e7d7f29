"""Malformed or hostile files of a run directory, sweeps and studies: each is one sentence and exit status 2."""

import json
import os
import shutil

import numpy as np
import pytest
from test_runs import library_run

from spider_mjx import cli, runs


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished run of 4 point-mass chains (what every case below spoils a copy of)."""
    out = tmp_path_factory.mktemp("malformed") / "run"
    library_run(out, duration_s=0.2, iterations=4, chunk_size=2, seed=0, rerun="off")
    return out


def _config(edit):
    def spoil(run):
        saved = json.loads((run / "config.json").read_text())
        edit(saved)
        (run / "config.json").write_text(json.dumps(saved))
    return spoil


def _text(name, text):
    def spoil(run):
        (run / name).unlink()
        (run / name).write_text(text)
    return spoil


def _npz(name, **replace):
    def spoil(run):
        with np.load(run / name) as f:
            arrays = dict(f)
        arrays.update(replace)
        arrays = {k: v for k, v in arrays.items() if v is not None}
        np.savez(run / name, **arrays)
    return spoil


def _truncate(name):
    def spoil(run):
        data = (run / name).read_bytes()
        (run / name).write_bytes(data[: len(data) // 2])
    return spoil


def _symlink_out(name):
    def spoil(run):
        outside = run.parent / f"outside-{name}"
        shutil.copy(run / name, outside)
        (run / name).unlink()
        (run / name).symlink_to(outside)
    return spoil


def _pickled(name, key):
    def spoil(run):
        with np.load(run / name) as f:
            arrays = dict(f)
        arrays[key] = np.array([{"x": 1}], dtype=object)
        np.savez(run / name, **arrays)
    return spoil


def _both_checkpoints(spoil_one):
    def spoil(run):
        for name in (runs.CHECKPOINT, runs.PREVIOUS_CHECKPOINT):
            if (run / name).exists():
                spoil_one(name)(run)
    return spoil


REPLAY, RESUME = "replay", "resume"
CASES = {
    # config.json
    "config truncated": (REPLAY, _truncate("config.json")),
    "config a list": (REPLAY, _text("config.json", "[1, 2]")),
    "config without model": (REPLAY, _config(lambda c: c.pop("model"))),
    "config of an unknown model": (REPLAY, _config(lambda c: c.update(model="octopus"))),
    "config duration a string": (REPLAY, _config(lambda c: c["model_config"].update(duration_s="long"))),
    "config duration NaN": (REPLAY, _config(lambda c: c["model_config"].update(duration_s=float("nan")))),
    "config duration huge": (REPLAY, _config(lambda c: c["model_config"].update(duration_s=1e300))),
    "config model_config a list": (REPLAY, _config(lambda c: c.update(model_config=[1]))),
    "config unknown model setting": (REPLAY, _config(lambda c: c["model_config"].update(gravity=3))),
    "config weights of the wrong shape": (RESUME, _config(lambda c: c.update(chain_weights=[[1.0]]))),
    "config weights NaN": (RESUME, _config(lambda c: c["chain_weights"][0].__setitem__(0, float("nan")))),
    "config unknown optimizer": (RESUME, _config(lambda c: c.update(optimizer="magic"))),
    "config unknown optimizer setting": (RESUME, _config(lambda c: c["optimizer_config"].update(warp_speed=9))),
    "config negative temperature": (RESUME, _config(lambda c: c["optimizer_config"].update(initial_temperature=-1.0))),
    "config unknown controls": (RESUME, _config(lambda c: c.update(controls="splines"))),
    "config seed a string": (RESUME, _config(lambda c: c.update(seed="zero"))),
    "config labels of the wrong length": (RESUME, _config(lambda c: c.update(chain_labels=["x"]))),
    "config a symlink out of the directory": (REPLAY, _symlink_out("config.json")),
    # best_controls.npz
    "controls truncated": (REPLAY, _truncate("best_controls.npz")),
    "controls missing": (REPLAY, _npz("best_controls.npz", controls=None)),
    "controls of the wrong shape": (REPLAY, _npz("best_controls.npz", controls=np.zeros((4, 3, 3), np.float32))),
    "controls NaN": (REPLAY, _npz("best_controls.npz", controls=np.full((4, 32, 100), np.nan, np.float32))),
    "controls huge": (REPLAY, _npz("best_controls.npz", controls=np.full((4, 32, 100), 1e30, np.float32))),
    "controls pickled": (REPLAY, _pickled("best_controls.npz", "controls")),
    "energies missing": (REPLAY, _npz("best_controls.npz", best_energy=None)),
    "controls a symlink out of the directory": (REPLAY, _symlink_out("best_controls.npz")),
    # checkpoints
    "checkpoints truncated": (RESUME, _both_checkpoints(_truncate)),
    "checkpoints pickled": (RESUME, _both_checkpoints(lambda name: _pickled(name, "sha256"))),
    "checkpoints symlinks out of the directory": (RESUME, _both_checkpoints(_symlink_out)),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_malformed_run_directory_is_one_sentence(finished, tmp_path, capsys, case):
    command, spoil = CASES[case]
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    os.utime(run)
    spoil(run)
    args = ["replay", str(run), "--rerun", "off"] if command == REPLAY else ["anneal", "--resume", str(run),
                                                                            "--no-progress"]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("spider-mjx: error: ") and err.count("\n") == 1 and err.rstrip().endswith("."), err


SWEEP = 'model = "pointmass"\nchains_per_setting = 2\niterations = 4\n[[settings]]\nname = "a"\nvelocity = 1.0\n'
STUDY = ('study = "damage"\nmodel = "pointmass"\nchains = 4\niterations = 4\nbudgets = [2, 4]\n[annealing]\n'
         'chunk_size = 2\n[[cases]]\ndisabled_legs = ["L1"]\n')
TOML_CASES = {
    "sweep not TOML": ("sweep", "model = pointmass ]["),
    "sweep chains a string": ("sweep", SWEEP.replace("chains_per_setting = 2", 'chains_per_setting = "two"')),
    "sweep chains negative": ("sweep", SWEEP.replace("chains_per_setting = 2", "chains_per_setting = -2")),
    "sweep iterations huge": ("sweep", SWEEP.replace("iterations = 4", "iterations = 1000000000000000000000")),
    "sweep weight NaN": ("sweep", SWEEP.replace("velocity = 1.0", "velocity = nan")),
    "sweep settings not tables": ("sweep", SWEEP.split("[[settings]]")[0] + "settings = [1, 2]\n"),
    "sweep model settings a list": ("sweep", SWEEP + "model_settings = [1]\n"),
    "study cases not tables": ("study", STUDY.split("[[cases]]")[0] + "cases = 3\n"),
    "study budgets strings": ("study", STUDY.replace("budgets = [2, 4]", 'budgets = ["two"]')),
    "study controls unknown": ("study", STUDY.replace("chains = 4", 'chains = 4\ncontrols = "splines"')),
}


@pytest.mark.parametrize("case", list(TOML_CASES))
def test_a_malformed_sweep_or_study_config_is_one_sentence(tmp_path, capsys, case):
    command, text = TOML_CASES[case]
    path = tmp_path / "config.toml"
    path.write_text(text)
    assert cli.main([command, str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("spider-mjx: error: ") and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()  # nothing written
