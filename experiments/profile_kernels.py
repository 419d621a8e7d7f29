"""Where an evaluator's device time goes: its GPU kernels ranked by total time, from a jax.profiler trace.

Usage (on the GPU):
    python experiments/profile_kernels.py --model pointmass --batch 65536 --out data/profile_pointmass_h100.json
    python experiments/profile_kernels.py --trace perfetto_trace.json.gz --device "NVIDIA H100 80GB HBM3" \
        --batch 65536 --substeps 750 --out ...   # summarise a saved trace (its settings recorded as given)

One batched evaluation of random tables is compiled, run once to warm up, then run once under
``jax.profiler.trace`` (with its Perfetto export). Each kernel's launches are counted and their
durations summed; the table names XLA's fusions, which ``jax.jit(...).lower(...).compile().as_text()``
shows in full. Per sub-step figures divide by the sub-steps of one evaluation.
"""

from __future__ import annotations

import argparse
import collections
import gzip
import json
import tempfile
import time
from pathlib import Path


def kernel_times(trace_path: Path) -> dict:
    """{kernel name: (launches, total microseconds)} of the device tracks of a Perfetto JSON trace."""
    with gzip.open(trace_path) as f:
        trace = json.load(f)
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    processes = {e["pid"]: e["args"]["name"] for e in events if e.get("ph") == "M" and e.get("name") == "process_name"}
    totals = collections.defaultdict(lambda: [0, 0.0])
    for e in events:
        if e.get("ph") == "X" and "/device:" in processes.get(e.get("pid"), ""):
            totals[e["name"]][0] += 1
            totals[e["name"]][1] += float(e["dur"])
    return {name: tuple(v) for name, v in totals.items()}


def profile(model_name: str, batch: int, duration_s: float, out_dir: Path) -> tuple[Path, dict]:
    import jax
    import jax.numpy as jnp

    from spider_mjx import bench, models

    model = models.load(model_name, duration_s=duration_s)
    tables = jnp.asarray(bench.random_tables(model, batch))
    compiled = jax.jit(model.terms).lower(tables).compile()
    jax.block_until_ready(compiled(tables))
    t = time.perf_counter()
    jax.block_until_ready(compiled(tables))
    seconds = time.perf_counter() - t
    with jax.profiler.trace(str(out_dir), create_perfetto_trace=True):
        jax.block_until_ready(compiled(tables))
    trace = next(out_dir.rglob("perfetto_trace.json.gz"))
    device = jax.devices()[0]
    cfg = model.config
    substeps = cfg.simulated_ticks * getattr(cfg, "substeps", getattr(model, "substeps", 1))
    return trace, {"device": device.device_kind, "model": model_name, "batch": batch, "duration_s": duration_s,
                   "substeps_per_evaluation": substeps, "evaluation_s": seconds}


def summary(kernels: dict, meta: dict, top: int) -> dict:
    total_us = sum(us for _, us in kernels.values())
    ranked = sorted(kernels.items(), key=lambda kv: -kv[1][1])
    substeps = meta.get("substeps_per_evaluation")
    rows = [{"kernel": name, "launches": n, "total_ms": us / 1e3, "mean_us": us / n, "share": us / total_us,
             "launches_per_substep": n / substeps if substeps else None} for name, (n, us) in ranked[:top]]
    return {**meta, "device_time_ms": total_us / 1e3, "kernel_launches": sum(n for n, _ in kernels.values()),
            "kernels": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", choices=("pointmass", "rigid"), default="pointmass")
    parser.add_argument("--batch", type=int, default=65536)
    parser.add_argument("--duration-s", type=float, default=1.0, help="scored seconds (after the settle phase)")
    parser.add_argument("--trace", type=Path, help="summarise this saved perfetto_trace.json.gz instead")
    parser.add_argument("--substeps", type=int, help="sub-steps of one evaluation, for a saved trace")
    parser.add_argument("--device", help="the device a saved trace ran on, recorded as given")
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--out", type=Path, default=Path("runs/profile_kernels.json"))
    args = parser.parse_args()
    if args.trace is not None and not args.trace.is_file():
        parser.error(f"--trace {args.trace} is not a file.")
    if args.batch <= 0 or args.duration_s <= 0 or args.top <= 0:
        parser.error("--batch, --duration-s and --top must be positive.")

    from spider_mjx import files

    if args.trace is not None:
        meta = {"trace": args.trace.name, "device": args.device, "model": args.model, "batch": args.batch,
                "duration_s": args.duration_s, "substeps_per_evaluation": args.substeps}
        result = summary(kernel_times(args.trace), meta, args.top)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            trace, meta = profile(args.model, args.batch, args.duration_s, Path(tmp))
            result = summary(kernel_times(trace), meta, args.top)
    if not result["kernel_launches"]:
        raise SystemExit("The trace holds no device kernels (a CPU has none to trace): run this on a GPU.")
    print(f"device time {result['device_time_ms']:.1f} ms in {result['kernel_launches']} kernel launches")
    for row in result["kernels"]:
        per_substep = f"{row['launches_per_substep']:.1f}/sub-step" if row["launches_per_substep"] else ""
        print(f"{row['total_ms']:9.2f} ms {100 * row['share']:5.1f}% {row['launches']:6d} x {row['mean_us']:8.2f} us "
              f"{per_substep:>14}  {row['kernel']}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    files.atomic_write_json(args.out, result)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
