"""Run directories: every file, atomic checkpoints, exact resume after interruption, Rerun output."""

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest
from rerun.chunk import RrdReader

from spider_mjx import anneal, cli, driver, experiment, files, models, population, runs
from spider_mjx.annealing import DEFAULT_ANNEALING
from spider_mjx.viz import recording

RUN = ["--chains", "4", "--iterations", "12", "--chunk-size", "3", "--duration-s", "0.3", "--warmup-s", "0",
       "--no-progress", "--checkpoint-every", "1", "--seed", "3", "--validate-chains", "0", "--rerun", "off"]
QUIET = ["--no-progress", "--validate-chains", "0", "--rerun", "off"]
"""A resume's reporting flags where a test compares only the optimisation (a resume validates and records anew)."""


def entity_rows(path):
    rows = {}
    for chunk in RrdReader(path).store().stream().to_chunks():
        rows[str(chunk.entity_path)] = rows.get(str(chunk.entity_path), 0) + chunk.num_rows
    return rows


def final_state(out):
    state, history, used = runs.load_checkpoint(out)
    assert used.name == runs.CHECKPOINT
    return state, history


def assert_same_run(a, b, series=("energy", "best_energy", "temperature", "iteration")):
    sa, ha = final_state(a)
    sb, hb = final_state(b)
    for x, y in zip(jax.tree.leaves(sa), jax.tree.leaves(sb)):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x, y = jax.random.key_data(x), jax.random.key_data(y)
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    for name in series:
        np.testing.assert_array_equal(ha[name], hb[name])
    np.testing.assert_array_equal(np.load(a / "best_controls.npz")["controls"], np.load(b / "best_controls.npz")["controls"])


def library_run(out, duration_s, iterations, chunk_size, seed, **options) -> dict:
    """A run of 4 point-mass chains (the default annealer and weights, no warm-up) through the library, not the CLI."""
    model = models.load("pointmass", duration_s=duration_s, warmup_s=0.0)
    annealing = dataclasses.replace(DEFAULT_ANNEALING, iterations=iterations, chunk_size=chunk_size)
    chains = population.anneal_population(model, population.resolve_weights("pointmass"), 4, seed=seed,
                                          config=population.optimizer_config("sa", model, annealing))
    return experiment.run(chains, out, experiment.RunOptions(progress=False, validate_chains=0, **options))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The library's run of what RUN asks the command line for (the runs compared with it go through the CLI)."""
    out = tmp_path_factory.mktemp("runs") / "reference"
    summary = library_run(out, duration_s=0.3, iterations=12, chunk_size=3, seed=3, checkpoint_every=1)
    assert summary["evaluations"] == 4 * (1 + 8 + 12)
    return out


def test_a_run_optimised_in_stages_is_the_run_in_one(reference, tmp_path):
    # optimise(until=...) stops at an iteration (the comparison of optimizers scores every method at equal budgets);
    # the next call goes on from there, and the run is bitwise the one optimised in one go.
    model = models.load("pointmass", duration_s=0.3, warmup_s=0.0)
    annealing = dataclasses.replace(DEFAULT_ANNEALING, iterations=12, chunk_size=3)
    chains = population.anneal_population(model, population.resolve_weights("pointmass"), 4, seed=3,
                                          config=population.optimizer_config("sa", model, annealing))
    run = experiment.Run.start(chains, tmp_path / "staged", experiment.RunOptions(
        progress=False, validate_chains=0, checkpoint_every=1, rerun="off"), report=lambda _: None)
    try:
        assert int(run.optimise(until=5).state.iteration) == 5 and int(run.state.iteration) == 5
        summary = run.finish(run.optimise())
    finally:
        runs.release(run.out)
    assert summary["evaluations"] == 4 * (1 + 8 + 12)
    assert_same_run(reference, tmp_path / "staged", series=())  # the chunks fall elsewhere: the states are the same
    (_, whole), (_, staged) = final_state(reference), final_state(tmp_path / "staged")
    assert len(staged["energy"]) == len(whole["energy"]) + 1  # chunks of 3, 2 | 3, 3, 1 against four of 3
    for name in ("energy", "best_energy", "temperature"):
        np.testing.assert_array_equal(staged[name][-1], whole[name][-1])


def test_a_run_writes_every_file(reference):
    for name in ("config.json", "summary.json", "best_controls.npz", "history.npz", "recording.rrd", runs.CHECKPOINT):
        assert (reference / name).is_file(), name
    summary = json.loads((reference / "summary.json").read_text())
    assert summary["iterations"] == 12 and summary["chains"] == 4
    history = np.load(reference / "history.npz")
    assert history["energy"].shape == (4, 4)  # 4 chunks x 4 chains
    np.testing.assert_array_equal(history["iteration"][:, 0], [3, 6, 9, 12])
    assert not [p for p in reference.iterdir() if p.name.startswith(".") and p.name != runs.LOCK_FILE]  # no temporary files left


def test_recording_holds_chain_series_and_replays(reference):
    rows = entity_rows(reference / "recording.rrd")
    for chain in range(4):
        for series in anneal.SERIES:
            assert rows[f"/chains/c{chain:03d}/{series}"] == 4 + 1  # 4 chunks + the static series name
    ticks = 50 + 30  # settle 0.5 s + scored 0.3 s at 10 ms
    replayed = [p for p in rows if p.startswith("/replay/c") and p.endswith("/points")]
    assert len(replayed) == 3
    for path in replayed:
        assert rows[path] == ticks + 1  # frames + static style
        assert rows[path.replace("/points", "/segments")] == ticks + 1
        assert rows[path.replace("/points", "/body")] == ticks + 1  # the cephalothorax's frame, and its axes


def interrupted_run(out, monkeypatch, at_iteration, args=RUN, presses=1):
    """Run ``args`` into ``out`` and press Ctrl-C ``presses`` times once the chunk ending at ``at_iteration`` is done.

    One press comes after the chunk's callback, as if during the chunk: the run stops after it. Two come
    before the callback, as when both land inside a chunk: the second one interrupts at once.
    """
    real_run = driver.run

    def run_then_interrupt(*args, callback, **kwargs):
        def stop(state, summary):
            if int(state.iteration) == at_iteration and presses == 2:
                signal.raise_signal(signal.SIGINT)
                signal.raise_signal(signal.SIGINT)
            callback(state, summary)
            if int(state.iteration) == at_iteration:
                signal.raise_signal(signal.SIGINT)

        return real_run(*args, callback=stop, **kwargs)

    with monkeypatch.context() as patch:
        patch.setattr(driver, "run", run_then_interrupt)
        assert cli.main(["anneal", "--out", str(out), *args]) == 130


def test_resume_after_interrupt_at_a_chunk_boundary_is_exact(reference, tmp_path, monkeypatch):
    out = tmp_path / "interrupted"
    interrupted_run(out, monkeypatch, at_iteration=6)
    state, history, _ = runs.load_checkpoint(out)
    assert int(state.iteration) == 6
    assert not (out / "summary.json").exists()
    first_session_s = float(history["elapsed_s"][-1, 0])
    assert cli.main(["anneal", "--resume", str(out), *QUIET]) == 0
    assert_same_run(reference, out)
    # The summary's wall time counts both sessions.
    summary = json.loads((out / "summary.json").read_text())
    assert summary["wall_time_s"] == pytest.approx(first_session_s + summary["wall_time_this_session_s"])
    elapsed = np.load(out / "history.npz")["elapsed_s"][:, 0]
    assert np.all(np.diff(elapsed) > 0) and elapsed[1] == pytest.approx(first_session_s)


@pytest.mark.slow
def test_a_second_ctrl_c_stops_at_once_and_keeps_the_last_checkpoint(reference, tmp_path, monkeypatch, capsys):
    out = tmp_path / "twice"
    args = list(RUN)
    args[args.index("--checkpoint-every") + 1] = "2"  # checkpoints after iterations 6 and 12
    interrupted_run(out, monkeypatch, at_iteration=9, args=args, presses=2)
    assert "interrupted inside a chunk" in capsys.readouterr().err
    # The chunk ending at 9 was in flight: its input state (iteration 6) was donated to it, so the
    # checkpoint written after iteration 6 is what remains, and resuming from it is exact.
    assert int(runs.load_checkpoint(out)[0].iteration) == 6
    assert cli.main(["anneal", "--resume", str(out), *QUIET]) == 0
    assert_same_run(reference, out)


@pytest.mark.slow
def test_resume_after_a_kill_inside_a_chunk_is_exact(reference, tmp_path):
    out = tmp_path / "killed"
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    # Kill as soon as the first checkpoint after a chunk exists: the process is inside the next chunk.
    proc = subprocess.Popen([sys.executable, "-m", "spider_mjx.cli", "anneal", "--out", str(out), *RUN],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while time.time() < deadline:
        try:
            if int(runs.load_checkpoint(out)[0].iteration) >= 3:
                break
        except FileNotFoundError:
            pass
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = int(runs.load_checkpoint(out)[0].iteration)
    assert done < 12, "the run finished before it could be killed"
    assert cli.main(["anneal", "--resume", str(out), *QUIET]) == 0
    assert_same_run(reference, out)


def test_torn_checkpoint_falls_back_to_the_previous_one(reference, tmp_path, monkeypatch):
    out = tmp_path / "torn"
    interrupted_run(out, monkeypatch, at_iteration=6)
    latest = out / runs.CHECKPOINT
    torn = latest.read_bytes()[: latest.stat().st_size // 2]
    latest.write_bytes(torn)
    said = []
    state, _, used = runs.load_checkpoint(out, said.append)
    # The previous checkpoint is the one written after the same chunk, before Ctrl-C saved again.
    assert used.name == runs.PREVIOUS_CHECKPOINT and int(state.iteration) == 6
    # The fallback is announced, and the torn file is kept aside, where no later write rotates it over the good one.
    assert said == [f"{runs.CHECKPOINT} is not a readable checkpoint file: kept aside as {runs.CORRUPT_CHECKPOINT}; "
                    f"using {runs.PREVIOUS_CHECKPOINT} instead."]
    assert (out / runs.CORRUPT_CHECKPOINT).read_bytes() == torn and not latest.exists()
    assert cli.main(["anneal", "--resume", str(out), *QUIET]) == 0
    assert_same_run(reference, out)
    assert (out / runs.CORRUPT_CHECKPOINT).read_bytes() == torn


@pytest.mark.slow
def test_a_kill_during_a_checkpoint_write_resumes_exactly(reference, tmp_path, monkeypatch, capsys):
    out = tmp_path / "torn-write"
    interrupted_run(out, monkeypatch, at_iteration=6)
    # What kill -9 inside the next checkpoint's write leaves: the newest rotated to the previous, the new one's
    # bytes half in the writer's temporary file, no checkpoint.npz.
    latest = out / runs.CHECKPOINT
    half = latest.read_bytes()[: latest.stat().st_size // 2]
    os.replace(latest, out / runs.PREVIOUS_CHECKPOINT)
    (out / f".{runs.CHECKPOINT}.k1ll3d.tmp").write_bytes(half)
    capsys.readouterr()
    assert cli.main(["anneal", "--resume", str(out), *QUIET]) == 0
    assert "removed 1 unfinished write(s)" in capsys.readouterr().out
    assert_same_run(reference, out)
    assert not list(out.glob(".*.tmp"))


def test_two_unreadable_checkpoints_are_one_sentence_without_the_reader_s_advice(tmp_path, capsys):
    (tmp_path / "config.json").write_text("{}")
    (tmp_path / runs.CHECKPOINT).write_bytes(b"not a checkpoint")
    (tmp_path / runs.PREVIOUS_CHECKPOINT).write_bytes(b"PK\x03\x04 torn")
    with pytest.raises(FileNotFoundError) as err:
        runs.load_checkpoint(tmp_path)
    message = str(err.value)
    assert "pickle" not in message and message.count(".") <= 6
    assert f"{runs.CHECKPOINT} is not a readable checkpoint file" in message


@pytest.mark.slow
def test_a_run_stopped_before_its_first_checkpoint_resumes_from_the_beginning(reference, tmp_path, monkeypatch):
    out = tmp_path / "early"
    interrupted_run(out, monkeypatch, at_iteration=3)
    for name in (runs.CHECKPOINT, runs.PREVIOUS_CHECKPOINT):  # as if killed before any checkpoint was written
        (out / name).unlink(missing_ok=True)
    assert sorted(p.name for p in out.iterdir() if p.name != runs.LOCK_FILE) == ["config.json"]
    assert (out / runs.LOCK_FILE).read_text() == ""  # the interrupted run gave its lock up
    assert cli.main(["anneal", "--resume", str(out), *QUIET]) == 0
    assert_same_run(reference, out)


def test_resuming_a_finished_run_changes_nothing(reference, capsys):
    before = {p.name: p.read_bytes() for p in reference.iterdir()}
    assert cli.main(["anneal", "--resume", str(reference), "--no-progress"]) == 0
    assert "is finished (iteration 12 of 12): nothing to do" in capsys.readouterr().out
    assert {p.name: p.read_bytes() for p in reference.iterdir()} == before


@pytest.mark.parametrize("flags, named", [(["--chains", "8"], "--chains"), (["--seed", "4", "--iterations", "20"],
                                                                             "--seed, --iterations"),
                                          (["--model", "rigid"], "--model"), (["--backend", "mujoco"], "--backend")])
def test_settings_given_with_resume_are_refused(reference, capsys, flags, named):
    before = (reference / "summary.json").read_bytes()
    assert cli.main(["anneal", "--resume", str(reference), *flags]) == 2
    err = capsys.readouterr().err
    assert f"{named} cannot be given with --resume" in err and err.count("\n") == 1
    assert (reference / "summary.json").read_bytes() == before


def test_a_corrupted_checkpoint_fails_its_checksum(tmp_path, reference):
    state, history, _ = runs.load_checkpoint(reference)
    runs.save_checkpoint(tmp_path, state, history)
    path = tmp_path / runs.CHECKPOINT
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["state/energy"] = arrays["state/energy"] + 1.0
    np.savez(path, **arrays)
    with pytest.raises(FileNotFoundError, match="checksum"):
        runs.load_checkpoint(tmp_path)


def test_rigid_run_records_its_drawing(tmp_path):
    out = tmp_path / "rigid"
    args = ["anneal", "--model", "rigid", "--out", str(out), "--chains", "2", "--iterations", "2", "--chunk-size", "2",
            "--duration-s", "0.2", "--warmup-s", "0", "--replays", "1", "--no-progress", "--validate-chains", "0"]
    assert cli.main(args) == 0
    rows = entity_rows(out / "recording.rrd")
    best = json.loads((out / "summary.json").read_text())["best_chain"]
    root = f"/replay/c{best:03d}"
    assert rows[f"{root}/points"] == 70 + 1  # 0.5 s settle + 0.2 s at 10 ms, and the static sizes and colours
    assert rows[f"{root}/segments"] == 70 + 1
    assert rows[f"{root}/feet_on_ground"] == 70


def test_quaternion_order():
    np.testing.assert_array_equal(recording.mj_to_rerun_quat([1.0, 2.0, 3.0, 4.0]), [2.0, 3.0, 4.0, 1.0])
    q = np.array([[0.5, 0.5, 0.5, 0.5], [1.0, 0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(recording.mj_to_rerun_quat(q), [[0.5, 0.5, 0.5, 0.5], [0.0, 0.0, 0.0, 1.0]])


def test_resume_of_a_missing_run_is_one_sentence(tmp_path, capsys):
    assert cli.main(["anneal", "--resume", str(tmp_path / "nothing")]) == 2
    assert "does not exist" in capsys.readouterr().err


HOLD_LOCK = "import sys, time; from spider_mjx import runs; runs.lock(sys.argv[1]); print('locked', flush=True); time.sleep(120)"


def _holder(out):
    """A second process holding ``out``'s lock (it says so on stdout first)."""
    proc = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(out)], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "JAX_PLATFORMS": "cpu"})
    assert proc.stdout.readline().strip() == "locked"
    return proc


def _contents(out):
    return {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.name != runs.LOCK_FILE}


def test_a_run_directory_in_use_by_another_process_is_refused_and_left_as_it_is(reference, tmp_path, capsys):
    out = tmp_path / "busy"
    shutil.copytree(reference, out)
    before = _contents(out)
    proc = _holder(out)
    try:
        for args in (["--resume", str(out), "--no-progress"], ["--out", str(out), "--overwrite", *RUN]):
            assert cli.main(["anneal", *args]) == 2
            err = capsys.readouterr().err
            assert f"is in use by another spider-mjx process (pid {proc.pid})" in err and err.count("\n") == 1
        assert _contents(out) == before  # the running one's files are untouched
    finally:
        proc.kill()
        proc.wait()


def test_the_lock_of_a_killed_process_is_taken_over_with_a_sentence(tmp_path):
    out = tmp_path / "crashed"
    out.mkdir()
    proc = _holder(out)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    said = []
    runs.lock(out, said.append)
    try:
        assert said == [f"{out}: took over the lock of process {proc.pid}, which ended without releasing it"]
        assert (out / runs.LOCK_FILE).read_text().strip() == str(os.getpid())
    finally:
        runs.release(out)
    assert (out / runs.LOCK_FILE).read_text() == ""
    runs.lock(out, said.append)  # a released lock is taken without a word
    runs.release(out)
    assert len(said) == 1


def test_writability_is_checked_by_writing(tmp_path, monkeypatch):
    def refuse(*args, dir=None, **kwargs):
        raise OSError(30, "Read-only file system")

    monkeypatch.setattr(files.tempfile, "mkstemp", refuse)  # a filesystem that grants permission but takes no file
    with pytest.raises(ValueError, match=r"--out .*: no file can be written in .*: read-only file system\.$"):
        files.check_writable(tmp_path / "bench.json", "--out")
    with pytest.raises(ValueError, match="no file can be written"):
        runs.prepare(tmp_path / "run", overwrite=False)


@pytest.mark.parametrize("name, at_write", [("checkpoint.npz", 3), pytest.param("history.npz", 1, marks=pytest.mark.slow),
                                            pytest.param("summary.json", 1, marks=pytest.mark.slow)])
def test_a_full_disk_stops_the_run_with_a_sentence_and_it_resumes_exactly(reference, tmp_path, monkeypatch, capsys,
                                                                       name, at_write):
    out = tmp_path / "full"
    mkstemp = files.tempfile.mkstemp
    count = {"writes": 0}

    def disk_fills(*args, prefix="", **kwargs):  # the temporary file of the at_write-th write of ``name``
        if prefix == f".{name}.":
            count["writes"] += 1
            if count["writes"] == at_write:
                raise OSError(28, "No space left on device")
        return mkstemp(*args, prefix=prefix, **kwargs)

    monkeypatch.setattr(files.tempfile, "mkstemp", disk_fills)
    assert cli.main(["anneal", "--out", str(out), *RUN]) == 1
    err = capsys.readouterr().err
    assert f"could not write {out / name}: no space left on device" in err and err.count("\n") == 1
    assert "--resume" in err and not list(out.glob(".*.tmp"))
    state, _, used = runs.load_checkpoint(out)  # the good checkpoint stays, readable
    assert used.name == runs.CHECKPOINT and not (out / "summary.json").exists()
    monkeypatch.setattr(files.tempfile, "mkstemp", mkstemp)  # space is back
    assert cli.main(["anneal", "--resume", str(out), *QUIET]) == 0
    assert_same_run(reference, out)
