"""How many chains fit on one GPU, per model: one evaluation at a time, and with micro-batches.

Usage (on the GPU):
    python experiments/max_chains.py --out data/max_chains_h100.json

For each model: XLA's memory analysis of one batched evaluation at two probe batches gives the
bytes per candidate (the slope) and the fixed part; with the device's ``bytes_limit`` that gives
the largest population one evaluation can hold. Then it is checked for real: one evaluation at
90% of that size, and one at the next power of two above it, are run (or only compiled where a
run would take longer than ``--max-run-s``): a fit, or the out-of-memory error. The annealer needs
more: XLA's analysis of a whole annealing chunk (state, proposals, evaluation, with the state
donated) gives its bytes per chain and the chains that fit, with the population evaluated at once
and in micro-batches of 1,024 candidates (``--micro-batch``), where the state bounds it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

MICRO_BATCH = 1024  # candidates per slice of the micro-batched annealer row


def try_batch(model, batch: int, run: bool) -> dict:
    """Run one evaluation of ``batch`` candidates (or, when ``run`` is False, only compile it)."""
    import jax
    import jax.numpy as jnp

    shape = jax.ShapeDtypeStruct((batch,) + model.control_shape, jnp.float32)
    t = time.perf_counter()
    try:
        compiled = jax.jit(model.terms).lower(shape).compile()
        if not run:
            return {"batch": batch, "compiled": True, "ran": False}
        tables = jnp.full(shape.shape, 0.5 * (model.control_low + model.control_high), jnp.float32)
        compile_s = time.perf_counter() - t
        t = time.perf_counter()
        jax.block_until_ready(compiled(tables))
        return {"batch": batch, "ran": True, "fits": True, "compile_s": compile_s, "run_s": time.perf_counter() - t}
    except Exception as err:  # XLA reports running out of memory as a runtime error
        return {"batch": batch, "ran": run, "fits": False, "error": str(err).splitlines()[0][:200]}


def _annealer(model, chains: int, micro_batch: int | None):
    """The energy, config, abstract state and weights of an annealer over ``chains`` chains."""
    import jax

    from spider_mjx import anneal, objective

    dim = int(np.prod(model.control_shape))
    energy = objective.energy_function(model, micro_batch)
    config = anneal.AnnealConfig(low=model.control_low, high=model.control_high, iterations=2, chunk_size=2,
                                 initial_temperature=1.0)
    weights = jax.ShapeDtypeStruct((chains, len(objective.COLUMNS)), np.float32)
    x0 = jax.ShapeDtypeStruct((chains, dim), np.float32)
    state = jax.eval_shape(lambda x, w: anneal.initial_state(energy, x, jax.random.key(0), config, w), x0, weights)
    return energy, config, state, weights


def state_bytes_per_chain(model) -> float:
    """Bytes of the annealer's state per chain (x, previous, best, their aux, counters), by abstract evaluation."""
    import jax

    chains = 64
    _, _, state, _ = _annealer(model, chains, None)
    total = sum(np.prod(leaf.shape) * (8 if "key" in str(leaf.dtype) else leaf.dtype.itemsize)
                for leaf in jax.tree.leaves(state))
    return float(total) / chains


def chunk_bytes(model, chains: int, micro_batch: int | None) -> int:
    """Device memory of one annealing chunk over ``chains`` chains, by XLA's analysis.

    The chunk writes its new state into the state it is given (donated), so aliased bytes count once.
    """
    from spider_mjx import anneal

    energy, config, state, weights = _annealer(model, chains, micro_batch)
    analysis = anneal.make_chunk(energy, config).lower(state, weights, 2).compile().memory_analysis()
    return (analysis.argument_size_in_bytes + analysis.output_size_in_bytes + analysis.temp_size_in_bytes
            - analysis.alias_size_in_bytes)


def annealer_limit(model, limit: int, micro_batch: int | None, small: int, large: int) -> dict:
    """Bytes per chain of an annealing chunk (slope between two chain counts) and the chains that fit."""
    b_small, b_large = chunk_bytes(model, small, micro_batch), chunk_bytes(model, large, micro_batch)
    per_chain = (b_large - b_small) / (large - small)
    return {"micro_batch": micro_batch, "chunk_bytes_per_chain": per_chain,
            "max_chains_estimate": int((limit - (b_small - per_chain * small)) / per_chain)}


def probe_batches(model) -> tuple[int, int]:
    """Two batch sizes whose memory gives the slope: above the slice size of a model that evaluates in slices,
    where a smaller batch would be evaluated at once and its slope would not be the sliced evaluation's."""
    slice_candidates = getattr(model.config, "slice_candidates", None)
    return (2 * slice_candidates, 8 * slice_candidates) if slice_candidates else (1024, 8192)


def main() -> None:
    import jax

    from spider_mjx import files, models
    from spider_mjx.batching import evaluation_bytes

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/max_chains.json"))
    parser.add_argument("--duration-s", type=float, default=None, help="scored seconds (default: the model's)")
    parser.add_argument("--max-run-s", type=float, default=60.0, help="only compile sizes that would run longer")
    parser.add_argument("--models", nargs="*", choices=("pointmass", "rigid"), default=["pointmass", "rigid"])
    args = parser.parse_args()
    device = jax.local_devices()[0]
    limit = device.memory_stats()["bytes_limit"]
    rows = []
    for name in args.models:
        overrides = {}  # the rigid spider runs on MJX, its default on a GPU
        if args.duration_s:
            overrides["duration_s"] = args.duration_s
        model = models.load(name, **overrides)
        small, large = probe_batches(model)
        b_small, b_large = evaluation_bytes(model.terms, model.control_shape, small), evaluation_bytes(model.terms, model.control_shape, large)
        per_candidate = (b_large - b_small) / (large - small)
        fixed = b_small - per_candidate * small
        estimate = int((limit - fixed) / per_candidate)
        # A real run only where it would take at most --max-run-s at the throughput of the largest probe.
        probe = try_batch(model, large, run=True)
        seconds = probe["run_s"] * estimate / large
        run = seconds < args.max_run_s
        checks = [probe, try_batch(model, int(0.9 * estimate), run),
                  try_batch(model, 1 << int(np.ceil(np.log2(estimate))), run)]
        row = {"model": name, "scored_s": model.config.duration_s, "settle_s": model.config.settle_s,
               "evaluation_bytes_per_candidate": per_candidate, "fixed_bytes": fixed,
               "max_chains_one_evaluation_estimate": estimate, "checks": checks,
               "annealer_state_bytes_per_chain": state_bytes_per_chain(model),
               "annealer": [annealer_limit(model, limit, None, 2 * small, 2 * large),
                            annealer_limit(model, limit, MICRO_BATCH, 2 * small, 2 * large)]}
        print(json.dumps(row), flush=True)
        rows.append(row)
    result = {"device": device.device_kind, "bytes_limit": limit, "rows": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    files.atomic_write_json(args.out, result)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
