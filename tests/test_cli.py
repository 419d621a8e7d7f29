"""The command line as a user meets it: help, bad input, and a tiny main job."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from spider_mjx import cli, models, objective
from spider_mjx.annealing import DEFAULT_ANNEALING, PAPER_ANNEALING

ROOT = Path(__file__).resolve().parents[1]

def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "spider_mjx.cli", *args], capture_output=True, text=True, timeout=300)


def test_help_lists_subcommands():
    out = run_cli("--help")
    assert out.returncode == 0
    for name in ("anneal", "sweep", "replay", "bench"):
        assert name in out.stdout


def test_bad_flag_exits_2_without_traceback():
    out = run_cli("anneal", "--chainz", "3")
    assert out.returncode == 2
    assert "Traceback" not in out.stderr + out.stdout
    assert "--chainz" in out.stderr + out.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["--chains", "0"], "positive"),
        (["--preset", "nope"], "unknown preset"),
        (["--velocity-weight", "-1"], "--velocity-weight must be a finite number >= 0"),
        (["--target-speed-bl-s", "nan"], "target --target-speed-bl-s must be a finite number"),
        (["--cooling-factor", "1.5"], "--cooling-factor must lie in (0, 1]"),
        (["--initial-temperature", "-2"], "--initial-temperature must be positive"),
        (["--proposal", "wobble"], "--proposal names an unknown kernel 'wobble'"),
        (["--proposal", "bump:0"], "--proposal gives kernel 'bump' a probability that is not a positive number"),
        (["--proposal", "bump", "--controls", "fourier:3"], "--proposal kernel bump changes the values of a table"),
        (["--controls", "fourier:60"], "--controls fourier:60 needs"),
        (["--controls", "sines"], "--controls must be table, zero-mean, posture or fourier:K"),
        (["--start", "grid"], "invalid choice 'grid' for argument '--start'"),
        (["--start", "stepping", "--controls", "posture"], "--controls posture needs a spider whose motors hold"),
        (["--start", "uniform", "--init-from", "runs/none"], "--start and --init-from both say where the chains start"),
        (["--step-tails", "laplace"], "invalid choice 'laplace' for argument '--step-tails'"),
        (["--target-acceptance", "1.5"], "--target-acceptance must lie in (0, 1)"),
        (["--adaptation-rate", "0"], "--adaptation-rate must lie in (0, 1]"),
        (["--duration-s", "0"], "duration"),
        (["--chains", "4", "--micro-batch", "3"], "does not divide"),
        (["--micro-batch", "-1"], "micro-batch"),
        (["--cooling-factor", "0.9", "0.8", "0.7", "--chains", "8", "--annealer", "per-chain"],
         "--cooling-factor gives 3 values for 8 chains"),
        (["--cooling-factor", "0.9", "0.8"], "--cooling-factor per chain needs --schedule accepts"),
        (["--initial-temperature", "1", "2", "--chains", "4"], "--initial-temperature gives 2 values for 4 chains"),
        (["--optimizer", "cmaes", "--chains", "20"], "multiple of --population-size"),
        (["--foot-tips", "sphere"], "--foot-tips applies to the rigid model only"),
        (["--model", "rigid", "--solver-iterations", "0"], "--solver-iterations must be a positive integer, got 0."),
        (["--model", "rigid", "--foot-tips", "ball"], "invalid choice 'ball' for argument '--foot-tips'"),
        (["--cone", "pyramidal"], "--cone applies to the rigid model only"),
        (["--model", "rigid", "--cone", "round"], "invalid choice 'round' for argument '--cone'"),
        (["--resample-interval", "0"], "--resample-interval must be a positive integer"),
        (["--resampling", "often"], "invalid choice 'often' for argument '--resampling'"),
        (["--final-acceptance", "1"], "--final-acceptance must lie in (0, 1)"),
        (["--annealer", "fast"], "invalid choice 'fast' for argument '--annealer'"),
        (["--proposal", "de"], "--proposal 'de' has only population kernels"),
        (["--target-ess", "1.5"], "--target-ess must lie in (0, 1)"),
        (["--sweeps-per-temperature", "0"], "--sweeps-per-temperature must be a positive integer"),
        (["--covariance-interval", "-1"], "--covariance-interval must be a positive integer"),
        (["--schedule", "population", "--resampling", "boltzmann"],
         "--schedule population resamples at every temperature step: --resampling must be off"),
        (["--schedule", "quench"], "invalid choice 'quench' for argument '--schedule'"),
        (["--proposal", "bump:0.5,values:0.5", "--controls", "fourier:3"],
         "--controls fourier:3 searches other coordinates"),
    ],
)
def test_bad_values_refused_before_anything_is_written(tmp_path, capsys, args, message):
    out = tmp_path / "run"
    assert cli.main(["anneal", "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not out.exists()


def test_main_job_writes_a_run_directory_and_replays(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["anneal", "--out", str(out), "--chains", "4", "--iterations", "6", "--chunk-size", "3",
            "--duration-s", "0.2", "--warmup-s", "0", "--no-progress", "--validate-s", "1"]
    assert cli.main(args) == 0
    printed = capsys.readouterr().out
    assert "compiling" in printed  # said before the first chunk's wait
    assert "valid. BL/s" in printed and "validated over 1 s" in printed and "flight" in printed
    assert "no foot down" in printed and "duty factor" in printed
    summary = json.loads((out / "summary.json").read_text())
    for key in ("gait", "flight_fraction", "duty_factor", "walks"):
        assert key in summary["validation"] and key in summary["validation"]["chains"][0]
    for key in ("best_energy", "evaluations", "forward_velocity_m_per_s", "best_terms", "wall_time_s", "device",
                "versions"):
        assert key in summary
    assert summary["evaluations"] == 4 * (1 + 8 + 6)
    saved = np.load(out / "best_controls.npz")
    assert saved["controls"].shape == (4, 32, 100)
    assert np.argmin(saved["best_energy"]) == summary["best_chain"]
    # A second run into the same directory is refused and leaves it untouched.
    before = (out / "summary.json").read_bytes()
    assert cli.main(args) == 2
    assert "already exists" in capsys.readouterr().err
    assert (out / "summary.json").read_bytes() == before
    # Replaying the saved best controls reproduces the saved terms.
    capsys.readouterr()
    assert cli.main(["replay", str(out)]) == 0
    # The curves script draws the run's best energy against evaluations and wall time.
    curves = subprocess.run([sys.executable, str(ROOT / "experiments" / "run_curves.py"), f"tiny={out}", "--figure",
                             str(tmp_path / "curves.png")], capture_output=True, text=True, timeout=300)
    assert curves.returncode == 0, curves.stderr[-2000:]
    assert "tiny: 1 runs, final best E" in curves.stdout and (tmp_path / "curves.png").stat().st_size > 0
    printed = capsys.readouterr().out
    vx = float(next(line for line in printed.splitlines() if "forward_velocity_m_per_s" in line).split(":")[1])
    np.testing.assert_allclose(vx, summary["forward_velocity_m_per_s"], rtol=1e-4, atol=1e-6)
    # The footfall diagram of a replay, into a PNG; a folder that does not exist is one sentence.
    assert cli.main(["replay", str(out), "--rerun", "off", "--footfall", str(tmp_path / "feet.png")]) == 0
    assert (tmp_path / "feet.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    capsys.readouterr()
    assert cli.main(["replay", str(out), "--rerun", "off", "--footfall", str(tmp_path / "no" / "feet.png")]) == 2
    err = capsys.readouterr().err
    assert "--footfall" in err and err.count("\n") == 1 and not (tmp_path / "no").exists()
    # The validation of a chain is a replay of it for the validation's seconds.
    validated = summary["validation"]
    assert validated["seconds"] == 1.0 and len(validated["chains"]) == 4
    assert validated["starts"] == ["nominal", "turned 0.1 rad", "raised 5 mm", "phase +0.05 s"]
    chain = validated["chains"][-1]
    assert cli.main(["replay", str(out), "--chain", str(chain["chain"]), "--seconds", "1", "--rerun", "off"]) == 0
    printed = capsys.readouterr().out
    speed = float(next(line for line in printed.splitlines() if "speed_body_lengths_per_s" in line).split(":")[1])
    np.testing.assert_allclose(speed, chain["speed_body_lengths_per_s"], rtol=1e-4, atol=1e-6)
    # On demand, replay validates again into validation.json, with the same numbers.
    assert cli.main(["replay", str(out), "--validate", "--validate-s", "1"]) == 0
    again = json.loads((out / "validation.json").read_text())
    assert [c["speed_body_lengths_per_s"] for c in again["chains"]] == [c["speed_body_lengths_per_s"]
                                                                          for c in validated["chains"]]


def test_a_rigid_run_keeps_its_solver_foot_tips_and_cone_for_replays(tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["anneal", "--model", "rigid", "--backend", "mujoco", "--foot-tips", "sphere",
                     "--cone", "pyramidal", "--solver-iterations", "8", "--out", str(out), "--chains", "2",
                     "--iterations", "2", "--duration-s", "0.2", "--warmup-s", "0", "--validate-chains", "0",
                     "--rerun", "off", "--no-progress"]) == 0
    saved = models.load_saved(json.loads((out / "config.json").read_text()))
    assert saved.config.foot_tips == "sphere" and saved.mj_model.opt.iterations == 8
    assert saved.mj_model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    best = np.load(out / "best_controls.npz")["controls"]
    summary = json.loads((out / "summary.json").read_text())
    vx, chain = summary["forward_velocity_m_per_s"], int(summary["best_chain"])
    kw = dict(backend="mujoco", duration_s=0.2, warmup_s=0.0)
    ours = models.load("rigid", foot_tips="sphere", cone="pyramidal", solver_iterations=8, **kw)
    ours = ours.evaluate(best[chain:chain + 1])
    capsules = models.load("rigid", **kw).evaluate(best[chain:chain + 1])
    np.testing.assert_allclose(float(ours["forward_velocity"][0]), vx, rtol=1e-5, atol=1e-7)
    assert float(capsules["forward_velocity"][0]) != vx  # the settings changed the physics the run scored


def test_replay_of_a_missing_directory_is_one_sentence(tmp_path, capsys):
    assert cli.main(["replay", str(tmp_path / "nothing")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_replay_refuses_a_replay_of_no_seconds(tmp_path, capsys):
    (tmp_path / "config.json").write_text("{}")
    np.savez(tmp_path / "best_controls.npz", controls=np.zeros((1, 32, 100)), best_energy=np.zeros(1))
    assert cli.main(["replay", str(tmp_path), "--seconds", "0"]) == 2
    err = capsys.readouterr().err
    assert "--seconds must be positive" in err and err.count("\n") == 1


def test_model_flags_are_the_settings_spec_and_pass_only_what_was_given():
    command = cli.parse(["anneal", "--terrain", "slope:5", "--disabled-legs", "L1, R3", "--solver-iterations", "8",
                         "--whole-legs-collide", "--duration-s", "0.4", "--flight-weight", "2"])
    assert command.model_settings.given() == {"terrain": "slope:5", "disabled_legs": ("L1", "R3"), "duration_s": 0.4,
                                              "solver_iterations": 8, "whole_legs_collide": True}
    assert command.weights.flight_weight == 2.0 and command.weights.energy_weight is None
    assert cli.parse(["anneal"]).model_settings.given() == {}  # every default is the model's own
    assert [f"{term}_weight" for term in objective.TERMS] + list(objective.TARGETS) == [
        f.name for f in dataclasses.fields(cli.WeightFlags)]


@pytest.mark.parametrize("args, message", [(["--duration-s", "0"], "--duration-s must be at least one tick (0.01 s)"),
                                           (["--settle-s", "-1"], "--settle-s must be a number of seconds >= 0")])
def test_a_bad_window_is_the_models_sentence_in_flags(tmp_path, capsys, args, message):
    assert cli.main(["anneal", "--out", str(tmp_path / "run"), *args]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not (tmp_path / "run").exists()


@pytest.mark.parametrize("args", [["--model", "mjx"], ["--model=mjx", "--backend", "mujoco"]])
def test_the_former_model_name_is_one_sentence_naming_the_new_one(tmp_path, capsys, args):
    assert cli.main(["anneal", "--out", str(tmp_path / "run"), *args]) == 2
    err = capsys.readouterr().err
    assert "--model rigid" in err and err.count("\n") == 1
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("where, message", [("file/run", "which is a file"), ("/proc/spider_mjx/run", "cannot be created")])
def test_an_output_that_cannot_be_made_is_one_sentence(tmp_path, capsys, where, message):
    (tmp_path / "file").write_text("a file")
    out = tmp_path / where if not where.startswith("/") else where
    assert cli.main(["anneal", "--out", str(out), "--chains", "2"]) == 2
    err = capsys.readouterr().err
    assert message in err and f"--out {out}" in err and err.count("\n") == 1 and "Traceback" not in err
    assert (tmp_path / "file").read_text() == "a file"


def test_bench_refuses_an_output_below_a_file_before_any_row(tmp_path, capsys):
    (tmp_path / "file").write_text("a file")
    assert cli.main(["bench", "--smoke", "--out", str(tmp_path / "file" / "bench.json")]) == 2
    captured = capsys.readouterr()
    assert "--out" in captured.err and "which is a file" in captured.err and captured.out == ""


def test_help_lists_every_preset():
    out = run_cli("anneal", "--help")
    for name in models.NAMES:
        for preset in models.presets(name):
            assert preset in out.stdout, preset


def test_replay_of_a_run_without_results_says_how_to_finish_it(tmp_path, capsys):
    (tmp_path / "config.json").write_text("{}")
    assert cli.main(["replay", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "has no results yet" in err and f"--resume {tmp_path}" in err and err.count("\n") == 1


@pytest.mark.parametrize("args, said", [
    (["anneal", "--chains", "x"], "--chains"), (["anneal", "--chainz", "3"], "--chainz"),
    (["anneal", "--model", "hexapod"], "hexapod"), (["annel"], "unknown command 'annel'; the commands are anneal, sweep"),
    (["NOSUCH", "--help"], "unknown command 'NOSUCH'"),
    (["sweep"], "missing"), (["replay", "somewhere", "--fps", "x"], "--fps"),
])
def test_a_command_line_that_cannot_be_read_is_one_sentence_pointing_at_the_subcommand_s_help(capsys, args, said):
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and said in err and "│" not in err
    help_of = args[0] if args[0] in cli.SUBCOMMANDS else None
    assert (f"spider-mjx {help_of} --help" if help_of else "spider-mjx --help") in err


@pytest.mark.parametrize("args, said", [
    (["--optimizer", "cmaes", "--annealer", "paper"], "--annealer sets the annealer's settings"),
    (["--optimizer", "openes", "--cooling-factor", "0.9", "--proposal", "de"],
     "--cooling-factor, --proposal set the annealer's settings, and --optimizer openes is not the annealer"),
])
def test_the_annealer_s_flags_beside_another_optimizer_are_one_sentence(capsys, tmp_path, args, said):
    out = tmp_path / "run"
    assert cli.main(["anneal", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and said in err and not out.exists()


def test_the_annealer_presets_and_the_flags_given_beside_them():
    paper = cli.parse(["anneal", "--annealer", "paper"])
    assert cli.annealing_config(paper) == PAPER_ANNEALING
    argv = ["anneal", "--annealer", "paper", "--resampling", "boltzmann"]  # the default's value, typed: kept
    changed = cli.annealing_config(cli.parse(argv))
    assert changed.resampling == "boltzmann" and changed.proposal == PAPER_ANNEALING.proposal
    assert cli.annealing_config(cli.parse(["anneal"])) == DEFAULT_ANNEALING


@pytest.mark.parametrize("said, shown", [
    ("`micro_batch` 3 does not divide the 8 chains.", "--micro-batch 3 does not divide the 8 chains."),
    ("solver_iterations applies to the rigid model only, not pointmass.",
     "--solver-iterations applies to the rigid model only, not pointmass."),
    ("run directory runs/x already exists; pass `overwrite` or choose another `out`.",
     "run directory runs/x already exists; pass --overwrite or choose another --out."),
    ("chains form one strategy", "chains form one strategy"),  # a plain word stays a word
])
def test_the_command_line_says_a_library_sentence_s_settings_as_flags(said, shown):
    assert cli.as_flags(said) == shown


def test_gpu_autotuning_is_pinned_unless_the_user_sets_its_level():
    environ = {"XLA_FLAGS": "--xla_dump_to=/tmp/x"}
    cli.pin_gpu_autotuning(environ)
    assert environ["XLA_FLAGS"] == "--xla_dump_to=/tmp/x --xla_gpu_autotune_level=0"
    mine = {"XLA_FLAGS": "--xla_gpu_autotune_level=4"}
    cli.pin_gpu_autotuning(mine)
    assert mine["XLA_FLAGS"] == "--xla_gpu_autotune_level=4"
    empty = {}
    cli.pin_gpu_autotuning(empty)
    assert empty["XLA_FLAGS"] == "--xla_gpu_autotune_level=0"
