"""Chains sharded over 4 forced host devices give the results of one device."""

import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

SCRIPT = r'''
import sys, jax, numpy as np
from spider_mjx import anneal, functions, models, objective
assert len(jax.devices()) == DEVICES, jax.devices()
cfg = anneal.AnnealConfig(low=-5.12, high=5.12, iterations=60, chunk_size=20)
x0 = jax.random.uniform(jax.random.key(4), (8, 3), minval=-5, maxval=5)
r = anneal.run(functions.rastrigin, x0, key=11, config=cfg)
model = models.load("pointmass", duration_s=0.2, settle_s=0.1, warmup_s=0.0)
weights = objective.weight_matrix(objective.Weights(velocity=1.0), 8)
cfg = anneal.AnnealConfig(low=0.0, high=1.0, iterations=6, chunk_size=3, move_fraction=0.05)
p = anneal.run(objective.energy_function(model), jax.random.uniform(jax.random.key(0), (8, 3200)), key=1,
               config=cfg, chain_params=weights)
try:
    anneal.run(functions.rastrigin, x0[:6], key=11, config=anneal.AnnealConfig(low=-5.12, high=5.12, iterations=2))
    message = "accepted"
except ValueError as err:
    message = str(err)
np.savez(sys.argv[1], rastrigin_x=np.asarray(r.state.x), rastrigin_best=np.asarray(r.best_energy),
         pointmass_x=np.asarray(p.state.x), pointmass_best=np.asarray(p.best_energy), message=np.asarray(message))
'''


def run_with_devices(devices, out):
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}"}
    code = SCRIPT.replace("DEVICES", str(devices))
    done = subprocess.run([sys.executable, "-c", code, str(out)], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    return np.load(out)


@pytest.mark.slow
def test_four_devices_match_one(tmp_path):
    one = run_with_devices(1, tmp_path / "one.npz")
    four = run_with_devices(4, tmp_path / "four.npz")
    for name in ("rastrigin_x", "rastrigin_best", "pointmass_x"):
        np.testing.assert_array_equal(four[name], one[name])
    # The chains decide alike (same x), but the partitioned program's point-mass arithmetic rounds apart from the
    # one-device program's, so the energies agree to float32 rounding only (docs/devices.md).
    np.testing.assert_allclose(four["pointmass_best"], one["pointmass_best"], rtol=1e-5, atol=1e-5)
    assert str(one["message"]) == "accepted"
    assert "6 chains do not divide over 4 devices" in str(four["message"])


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


@pytest.mark.slow
def test_two_processes_match_one_and_resume(tmp_path, monkeypatch):
    from test_runs import interrupted_run

    from spider_mjx import cli, runs

    reference, distributed = tmp_path / "one", tmp_path / "two"
    assert cli.main(["anneal", "--out", str(reference), *RUN]) == 0
    two_processes("--out", str(distributed), *RUN)
    one, _, _ = runs.load_checkpoint(reference)
    two, _, _ = runs.load_checkpoint(distributed)
    np.testing.assert_array_equal(np.asarray(two.x), np.asarray(one.x))
    np.testing.assert_array_equal(np.asarray(two.accepted), np.asarray(one.accepted))
    np.testing.assert_allclose(np.asarray(two.best_energy), np.asarray(one.best_energy), rtol=1e-5, atol=1e-5)
    # A run interrupted after its first chunk, resumed by two processes, ends where one process does.
    interrupted = tmp_path / "interrupted"
    interrupted_run(interrupted, monkeypatch, at_iteration=3, args=RUN)
    two_processes("--resume", str(interrupted), "--no-progress")
    resumed, _, _ = runs.load_checkpoint(interrupted)
    np.testing.assert_array_equal(np.asarray(resumed.x), np.asarray(one.x))
    assert (interrupted / "summary.json").is_file()
