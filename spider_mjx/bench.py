"""``spider-mjx bench``: throughput of the evaluators and the annealer against their peers.

Every row is timed after a warm-up call (compile time reported apart), with
``block_until_ready``, as the median of ``repeats`` runs; every ratio compares two things measured
in the same process on the same machine. Nothing here is asserted: these are measurements.
"""

from __future__ import annotations

import importlib.util
import os
import statistics
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout

from spider_mjx import anneal, files, function_benchmark, models, objective
from spider_mjx.models.rigid import RigidConfig
from spider_mjx.tables import format_table
from spider_mjx.viz.plots import throughput_plot

GROUPS = ("rigid", "warp", "pointmass", "annealer", "functions")
"""The rows a bench can run: the rigid spider's on MJX, on MuJoCo Warp (where NVIDIA Warp is installed; with MuJoCo
Warp's own step as the ceiling), either with its peers (mujoco.rollout and our mujoco backend), the point-mass spider's, the annealer's
throughput, and the annealer's results on standard test functions against dual_annealing, evosax's SA, CMA-ES and
sep-CMA-ES."""
DEFAULT_GROUPS = GROUPS[:4]
"""What ``spider-mjx bench`` runs unless told: the throughput rows."""

# Peak memory bandwidth (bytes/s) by device kind, for the point-mass row's fraction.
PEAK_BANDWIDTH = {"H100": 3.35e12, "H200": 4.8e12, "A100": 2.0e12}


def timed(fn, *args, repeats: int = 3) -> tuple[float, float]:
    """(first call incl. compile, median of later calls) in seconds."""
    t = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t)
    return first, statistics.median(times)


def random_tables(model, batch: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(model.control_low, model.control_high, (batch,) + model.control_shape).astype(np.float32)


def simulated_seconds(model) -> float:
    return model.config.simulated_ticks * model.config.tick_s


def rigid_rows(model, batches, repeats) -> list[dict]:
    """The rigid spider's evaluation on its backend ('mjx' or 'warp') by batch size, up to the first that fails."""
    backend = model.backend
    steps = model.config.simulated_ticks * model.substeps
    rows = []
    for batch in batches:
        tables = random_tables(model, batch)
        tables = model.batch_input(tables)
        try:
            first, median = timed(lambda t: model.evaluate(t, validate=False), tables, repeats=repeats)
        except Exception as err:  # out of device memory: the largest batch is reached
            rows.append({"row": f"rigid {backend}", "batch": batch, "error": type(err).__name__})
            break
        rows.append({"row": f"rigid {backend}", "batch": batch, "compile_s": first - median, "seconds": median,
                     "candidate_sim_s_per_s": batch * simulated_seconds(model) / median,
                     "physics_steps_per_s": batch * steps / median})
    return rows


def warp_step_rows(model, batches, repeats) -> list[dict]:
    """MuJoCo Warp's own step alone for the warp-backend ``model`` (one graph-captured ``step`` of every world, no
    commands or scoring: the ceiling of its rows), as many steps as its evaluation simulates."""
    steps = model.config.simulated_ticks * model.substeps
    rollout = model.warp_rollout()
    rows = []
    for batch in batches:
        first, median = timed(lambda: rollout.bare_steps(batch, steps), repeats=repeats)
        rows.append({"row": "MuJoCo Warp step alone", "batch": batch, "compile_s": first - median, "seconds": median,
                     "physics_steps_per_s": batch * steps / median})
    return rows


def bare_rollout(model, tables: np.ndarray, threads: int):
    """The peer: mujoco.rollout of the same MJCF, start and commands, nothing else."""
    ctrl = model.actuator_controls(tables)
    initial = np.tile(model.initial_state(), (len(tables), 1))
    datas = [mujoco.MjData(model.mj_model) for _ in range(threads)]
    with rollout.Rollout(nthread=threads) as pool:
        return timed(lambda: pool.rollout(model.mj_model, datas, initial, ctrl), repeats=3)


def rigid_peer_rows(batch, duration_s, threads, **settings) -> list[dict]:
    """mujoco.rollout and the mujoco backend on ``threads`` host threads, of the rigid spider with ``settings``."""
    model = models.load("rigid", backend="mujoco", duration_s=duration_s, threads=threads, **settings)
    steps = model.config.simulated_ticks * model.substeps
    tables = random_tables(model, batch)
    _, bare = bare_rollout(model, tables, threads)
    _, ours = timed(lambda t: model.evaluate(t, validate=False), tables)
    return [
        {"row": f"mujoco.rollout ({threads} threads)", "batch": batch, "seconds": bare,
         "candidate_sim_s_per_s": batch * simulated_seconds(model) / bare, "physics_steps_per_s": batch * steps / bare},
        {"row": f"rigid mujoco backend ({threads} threads)", "batch": batch, "seconds": ours,
         "candidate_sim_s_per_s": batch * simulated_seconds(model) / ours, "physics_steps_per_s": batch * steps / ours,
         "overhead_vs_bare_rollout": ours / bare},
    ]


def pointmass_rows(batches, duration_s, repeats, **settings) -> list[dict]:
    """Point-mass throughput by batch size; ``settings`` override fields of the model's config."""
    model = models.load("pointmass", duration_s=duration_s, **settings)
    cfg = model.config
    substeps = cfg.simulated_ticks * cfg.substeps
    # Bytes each sub-step must read and write per candidate: coordinates, rates (36 each) and
    # friction anchors (33 x 2), float32.
    state_bytes = 2 * (36 + 36 + 66) * 4
    device = jax.devices()[0]
    peak = next((v for k, v in PEAK_BANDWIDTH.items() if k in device.device_kind), None)
    rows = []
    for batch in batches:
        tables = jnp.asarray(random_tables(model, batch))
        try:
            first, median = timed(lambda t: model.evaluate(t, validate=False), tables, repeats=repeats)
        except Exception as err:
            rows.append({"row": "pointmass", "batch": batch, "error": type(err).__name__})
            break
        bandwidth = batch * substeps * state_bytes / median
        rows.append({"row": "pointmass", "batch": batch, "compile_s": first - median, "seconds": median,
                     "candidate_sim_s_per_s": batch * simulated_seconds(model) / median,
                     "state_bytes_per_s": bandwidth, "fraction_of_peak_bandwidth": bandwidth / peak if peak else None})
    return rows


def annealer_rows(model, batch, iterations) -> list[dict]:
    """One annealing iteration (proposal, evaluation, Metropolis, bookkeeping) against the bare evaluation."""
    energy = objective.energy_function(model)
    weights = jnp.asarray(objective.weight_matrix(objective.Weights(velocity=1.0), batch))
    x0 = jnp.asarray(random_tables(model, batch).reshape(batch, -1))
    config = anneal.AnnealConfig(low=model.control_low, high=model.control_high, iterations=iterations,
                                 chunk_size=iterations, initial_temperature=1.0)
    state = anneal.init(energy, x0, key=jax.random.key(0), config=config, chain_params=weights)
    chunk = anneal.make_chunk(energy, config)
    latest = {"state": state}

    def iterations_from_latest():  # a chunk consumes (donates) the state it is given
        latest["state"], summary = chunk(latest["state"], weights, iterations)
        return summary

    _, bare = timed(jax.jit(energy), x0, weights)
    _, ours = timed(iterations_from_latest)
    rows = [{"row": f"annealer iteration ({model.name})", "batch": batch, "seconds": ours / iterations,
             "evaluations_per_s": batch * iterations / ours, "ratio_to_bare_evaluation": ours / iterations / bare}]
    rows.append(evosax_row(model, energy, weights, x0, iterations, ours))
    return rows


def evosax_row(model, energy, weights, x0, iterations, ours_s) -> dict:
    """evosax's SimulatedAnnealing, one strategy per chain (vmapped), on the same energy function."""
    # Imported here: importing evosax starts JAX's backend, which a multi-process run must start only after
    # jax.distributed.initialize (the command line imports this module before it joins the processes).
    from evosax.algorithms import SimulatedAnnealing

    chains, dim = x0.shape
    strategy = SimulatedAnnealing(population_size=1, solution=jnp.zeros(dim))
    params = strategy.default_params
    keys = jax.random.split(jax.random.key(1), chains)
    states = jax.vmap(strategy.init, in_axes=(0, 0, None))(keys, x0, params)

    def generation(states, key):
        keys = jax.random.split(key, chains)
        population, states = jax.vmap(strategy.ask, in_axes=(0, 0, None))(keys, states, params)
        candidates = jnp.clip(population.reshape(chains, dim), model.control_low, model.control_high)
        fitness, _ = energy(candidates, weights)
        states, _ = jax.vmap(strategy.tell, in_axes=(0, 0, 0, 0, None))(keys, population, fitness[:, None], states,
                                                                       params)
        return states, None

    run = jax.jit(lambda s: jax.lax.scan(generation, s, jax.random.split(jax.random.key(2), iterations))[0])
    _, theirs = timed(run, states)
    return {"row": f"evosax SimulatedAnnealing ({model.name})", "batch": chains, "seconds": theirs / iterations,
            "evaluations_per_s": chains * iterations / theirs, "ours_over_evosax_evaluations_per_s": theirs / ours_s}


def rigid_group_rows(groups: tuple[str, ...], mjx_batches: list[int], warp_batches: list[int], peer_batch: int,
                     duration: float, repeats: int, threads: int, rigid_settings: dict) -> list[dict]:
    """The rows of the rigid and warp groups, and of their peers (``mujoco.rollout``, the mujoco backend) with every
    row's ratio to ``mujoco.rollout``."""
    rows = []
    if "rigid" in groups:
        print(f"timing the rigid spider on MJX at {mjx_batches} candidates ...", flush=True)
        rows += rigid_rows(models.load("rigid", backend="mjx", duration_s=duration, **rigid_settings), mjx_batches,
                           repeats)
    if "warp" in groups:
        if importlib.util.find_spec("warp") is not None:
            print(f"timing the rigid spider in MuJoCo Warp at {warp_batches} candidates ...", flush=True)
            warp = models.load("rigid", backend="warp", duration_s=duration, **rigid_settings)
            rows += rigid_rows(warp, warp_batches, repeats) + warp_step_rows(warp, warp_batches, repeats)
        else:
            print("no MuJoCo Warp rows: NVIDIA Warp is not installed (pip install -e '.[warp]')", flush=True)
    if "rigid" in groups or "warp" in groups:
        print(f"timing mujoco.rollout and the mujoco backend at {peer_batch} candidates ...", flush=True)
        rows += rigid_peer_rows(peer_batch, duration, threads, **rigid_settings)
        peer = next(row for row in rows if row["row"].startswith("mujoco.rollout"))["physics_steps_per_s"]
        for row in rows:
            if row["row"] in ("rigid mjx", "rigid warp", "MuJoCo Warp step alone") and "physics_steps_per_s" in row:
                row["ratio_to_mujoco_rollout"] = row["physics_steps_per_s"] / peer
    return rows


def run(smoke: bool = False, out: Path | None = None, groups: tuple[str, ...] = DEFAULT_GROUPS,
        rigid_settings: dict | None = None,
        function_methods: tuple[str, ...] = function_benchmark.METHODS) -> list[dict]:
    """Time the ``groups``' rows (``smoke``: tiny sizes), print them, and write them to ``out`` (JSON and a plot);
    the functions group runs ``function_methods``.

    ``rigid_settings`` (``solver_iterations``, ``foot_tips``, ...) set the rigid spider of the rigid and warp rows and
    of their peers alike, so that every ratio compares one model."""
    rigid_settings = dict(rigid_settings or {})
    RigidConfig(**rigid_settings)  # a bad setting is one sentence before anything is written or compiled
    function_benchmark.check_methods(function_methods)
    if out is not None:
        files.check_writable(Path(out), "`out`", create_folder=True)  # before any row runs
    gpu = any(d.platform == "gpu" for d in jax.devices())
    threads = os.cpu_count() or 1
    if smoke:
        mjx_batches, pm_batches, duration, repeats, peer_batch, anneal_batch, iterations = [2], [1, 4], 0.05, 1, 4, 4, 2
        warp_batches = [2]
    else:
        mjx_batches = [1, 1024, 4096, 16384, 65536]
        warp_batches = mjx_batches[1:]
        pm_batches = [1, 4096, 16384, 65536] + ([262144] if gpu else [])
        duration, repeats, peer_batch, anneal_batch, iterations = 1.0, 3, 1024, 4096 if gpu else 64, 10
    rows = rigid_group_rows(groups, mjx_batches, warp_batches, peer_batch, duration, repeats, threads, rigid_settings)
    if "pointmass" in groups:
        print(f"timing the point-mass spider at {pm_batches} candidates ...", flush=True)
        rows += pointmass_rows(pm_batches, duration, repeats)
    if "annealer" in groups:
        model = models.load("rigid" if gpu else "pointmass", duration_s=duration)
        print(f"timing the annealer and evosax's SA on the {model.name} spider at {anneal_batch} chains ...", flush=True)
        rows += annealer_rows(model, anneal_batch, iterations)
    device = jax.devices()[0]
    result = {"device": device.device_kind, "host_threads": threads, "smoke": smoke,
              "groups": list(groups), "rigid_settings": rigid_settings, "rows": rows}
    if rows:
        print(format_rows(result))
    if "functions" in groups:
        sizes = ({"dims": (2,), "evaluations": 200, "chains": 2 * function_benchmark.STRATEGY_SIZE, "seeds": 2,
                  "names": ("ackley", "rotated-ellipsoid"), "correlated_dims": (2,)} if smoke else {})
        print(f"device: {result['device']}; the annealer against dual_annealing (no local search), evosax's SA, "
              "and the evolution strategies on standard test functions at equal evaluations:", flush=True)
        result["functions"] = function_benchmark.run(**sizes, methods=function_methods)
    if out is not None:
        files.atomic_write_json(Path(out), result)
        if rows:
            throughput_plot(result, Path(out).with_suffix(".png"))
        print(f"wrote {out}" + (f" and {Path(out).with_suffix('.png')}" if rows else ""))
    return rows


COLUMNS = ("row", "batch", "seconds", "compile_s", "candidate_sim_s_per_s", "physics_steps_per_s", "evaluations_per_s",
           "ratio_to_mujoco_rollout", "overhead_vs_bare_rollout", "ratio_to_bare_evaluation",
           "ours_over_evosax_evaluations_per_s", "fraction_of_peak_bandwidth", "error")


def format_rows(result: dict) -> str:
    """The device line (with the rigid spider's settings where set), then every row as a table (a row's missing
    measurements left blank)."""
    settings = ", ".join(f"{k}={v}" for k, v in result.get("rigid_settings", {}).items())
    return (f"device: {result['device']}, host threads: {result['host_threads']}"
            + (f", rigid spider: {settings}" if settings else "") + "\n" + format_table(result["rows"], COLUMNS))
