"""The same seed gives the same bits on 1, 2 and 4 forced host devices and in two processes."""

import os
import subprocess
import sys

import numpy as np
import pytest

SCRIPT = r'''
import sys, jax, numpy as np
from pathlib import Path
from spider_mjx import anneal, cli, evolution, functions
assert len(jax.devices()) == DEVICES, jax.devices()
out, results = Path(sys.argv[1]), {}
cfg = anneal.AnnealConfig(low=-5.12, high=5.12, iterations=60, chunk_size=20, resampling="boltzmann", resample_interval=7,
                          schedule="accepts", proposal="de:0.5,values:0.5")
x0 = jax.random.uniform(jax.random.key(4), (8, 3), minval=-5, maxval=5)
r = anneal.run(functions.rastrigin, x0, key=11, config=cfg)
results.update(rastrigin_x=r.state.x, rastrigin_best=r.best_energy)
cfg = anneal.AnnealConfig(low=-5.12, high=5.12, iterations=60, chunk_size=20, sweeps_per_temperature=10,
                          covariance_interval=10)  # population annealing with the learned covariance
r = anneal.run(functions.rastrigin, x0, key=11, config=cfg)
results.update(learned_x=r.state.x, learned_best=r.best_energy, learned_factor=r.state.learned_factor)
for algorithm in ("cmaes", "sep-cmaes", "openes"):
    es = evolution.run(functions.rastrigin, x0, key=11, config=evolution.EvolutionConfig(
        low=-5.12, high=5.12, iterations=30, chunk_size=10, algorithm=algorithm, population_size=4))
    results.update({f"{algorithm}_x": es.state.x, f"{algorithm}_best": es.best_energy})
RUN = ["--chains", "8", "--iterations", "6", "--chunk-size", "3", "--duration-s", "0.2", "--warmup-s", "0", "--seed", "5",
       "--no-progress", "--rerun", "off", "--validate-chains", "0"]
assert cli.main(["anneal", "--out", str(out / "sa"), *RUN]) == 0
assert cli.main(["anneal", "--out", str(out / "es"), "--optimizer", "sep-cmaes", "--population-size", "4", *RUN]) == 0
assert cli.main(["sweep", str(out.parent / "sweep.toml"), "--out", str(out / "sweep"), "--no-progress", "--rerun", "off",
                 "--validate-chains", "0"]) == 0
for run in ("sa", "es", "sweep"):
    best = np.load(out / run / "best_controls.npz")
    results.update({f"{run}_controls": best["controls"], f"{run}_energy": best["best_energy"]})
try:
    anneal.run(functions.rastrigin, x0[:5], key=11, config=anneal.AnnealConfig(low=-5.12, high=5.12, iterations=2))
    results["message"] = "accepted"
except ValueError as err:
    results["message"] = str(err)
np.savez(out / "results.npz", **{k: np.asarray(v) for k, v in results.items()})
'''

SWEEP = """
model = "pointmass"
chains_per_setting = 4
iterations = 6
seed = 2
[model_settings]
duration_s = 0.2
warmup_s = 0.0
[annealing]
chunk_size = 3
[[settings]]
name = "velocity-only"
velocity = 1.0
[[settings]]
name = "paper-best"
energy = 1.0
velocity = 10.0
smoothness = 100.0
"""


def run_with_devices(devices, tmp_path):
    (tmp_path / "sweep.toml").write_text(SWEEP)
    out = tmp_path / f"devices{devices}"
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}"}
    code = SCRIPT.replace("DEVICES", str(devices))
    done = subprocess.run([sys.executable, "-c", code, str(out)], env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
    return np.load(out / "results.npz")


@pytest.mark.slow
def test_two_and_four_devices_give_the_bits_of_one(tmp_path):
    # The annealer (per chain with a group's resampling, and population annealing with the learned covariance), the
    # three evolution strategies, and the point-mass spider's anneal, baseline and sweep through the command line: the
    # same best controls and energies, bit for bit.
    one = run_with_devices(1, tmp_path)
    assert str(one["message"]) == "accepted"
    for devices in (2, 4):
        other = run_with_devices(devices, tmp_path)
        for name in one.files:
            if name != "message":
                np.testing.assert_array_equal(other[name], one[name], err_msg=f"{name} on {devices} devices")
        assert f"5 chains do not divide over {devices} devices" in str(other["message"])


MJX_RUN = ["--model", "rigid", "--backend", "mjx", "--chains", "8", "--iterations", "4", "--chunk-size", "2",
           "--duration-s", "0.3", "--warmup-s", "0", "--settle-s", "0.2", "--seed", "5", "--validate-chains", "0",
           "--micro-batch", "2", "--rerun", "off", "--no-progress"]


@pytest.mark.slow
def test_mjx_gives_the_bits_of_one_device_where_every_device_simulates_batches_of_one_size(tmp_path):
    # MJX's bits depend on how many candidates one program simulates at once, not on the device count: with
    # --micro-batch 2 one device simulates its 8 candidates 2 at a time, each of 2 (4) devices its 4 (2) the same way.
    best = []
    for devices in (1, 2, 4):
        env = {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}"}
        out = tmp_path / f"mjx{devices}"
        done = subprocess.run([sys.executable, "-m", "spider_mjx.cli", "anneal", *MJX_RUN, "--out", str(out)], env=env,
                              capture_output=True, text=True, timeout=900)
        assert done.returncode == 0, done.stderr[-2000:]
        best.append(np.load(out / "best_controls.npz"))
    for devices, other in zip((2, 4), best[1:]):
        for name in ("controls", "best_energy"):
            np.testing.assert_array_equal(other[name], best[0][name], err_msg=f"{name} on {devices} devices")


def free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


RUN = ["--chains", "4", "--iterations", "6", "--chunk-size", "3", "--duration-s", "0.2", "--warmup-s", "0",
       "--no-progress", "--checkpoint-every", "1", "--seed", "3", "--rerun", "off", "--validate-chains", "0"]


def two_processes(*args):
    """Run `spider-mjx anneal ARGS` as a 2-process jax.distributed job on this machine's CPU."""
    port = free_port()
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    procs = [subprocess.Popen([sys.executable, "-m", "spider_mjx.cli", "anneal", *args, "--coordinator-address",
                               f"127.0.0.1:{port}", "--num-processes", "2", "--process-id", str(rank)],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for rank in (0, 1)]
    outputs = [p.communicate(timeout=600)[0] for p in procs]
    for p, out in zip(procs, outputs):
        assert p.returncode == 0, out[-3000:]


@pytest.mark.production_compiler
@pytest.mark.slow
def test_two_processes_match_one_and_resume(tmp_path, monkeypatch):
    from test_runs import interrupted_run

    from spider_mjx import cli, runs

    reference, distributed = tmp_path / "one", tmp_path / "two"
    assert cli.main(["anneal", "--out", str(reference), *RUN]) == 0
    two_processes("--out", str(distributed), *RUN)
    one, _, _ = runs.load_checkpoint(reference)
    two, _, _ = runs.load_checkpoint(distributed)
    for field in ("x", "accepted", "best_x", "best_energy", "energy"):
        np.testing.assert_array_equal(np.asarray(getattr(two, field)), np.asarray(getattr(one, field)), err_msg=field)
    # A run interrupted after its first chunk, resumed by two processes, ends where one process does.
    interrupted = tmp_path / "interrupted"
    interrupted_run(interrupted, monkeypatch, at_iteration=3, args=RUN)
    two_processes("--resume", str(interrupted), "--no-progress")
    resumed, _, _ = runs.load_checkpoint(interrupted)
    np.testing.assert_array_equal(np.asarray(resumed.x), np.asarray(one.x))
    assert (interrupted / "summary.json").is_file()
