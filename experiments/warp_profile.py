"""Where the time of one evaluation goes in the rigid spider's warp backend: a kernel profile.

Usage (on the GPU):
    python experiments/warp_profile.py --batch 65536 --out data/warp_profile_h100.json

One evaluation of ``--batch`` random tables with the kernels launched one by one (no CUDA graph, so that Warp's
activity timer sees each kernel), after one warm-up evaluation; the kernels are summed by name and printed by total
device time, with their launches per physics step. The same evaluation timed with graphs is printed beside it
(the graph removes launch overhead, not kernel time).
"""

from __future__ import annotations

import argparse
import collections
import json
import time
from pathlib import Path


def main() -> None:
    import warp as wp

    from spider_mjx import bench, files, models

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--batch", type=int, default=65536)
    parser.add_argument("--duration-s", type=float, default=1.0, help="scored seconds (0.5 s settle, 1 s warm-up)")
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--settings", type=json.loads, default={}, help='rigid settings as JSON, e.g. \'{"solver_iterations": 30}\'')
    parser.add_argument("--out", type=Path, default=Path("runs/warp_profile.json"))
    args = parser.parse_args()
    model = models.load("rigid", backend="warp", duration_s=args.duration_s, **args.settings)
    tables = bench.random_tables(model, args.batch)
    rollout = model.warp_rollout()
    _, graphed = bench.timed(lambda: rollout.sums(tables), repeats=1)
    rollout.use_graphs = False
    rollout.sums(tables)  # warm-up without graphs
    start = time.perf_counter()
    wp.timing_begin(cuda_filter=wp.TIMING_KERNEL)
    rollout.sums(tables)
    results = wp.timing_end()
    ungraphed = time.perf_counter() - start
    kernels = collections.defaultdict(lambda: [0, 0.0])
    for r in results:
        kernels[r.name][0] += 1
        kernels[r.name][1] += r.elapsed
    device_ms = sum(total for _, total in kernels.values())
    steps = model.config.simulated_ticks * model.substeps
    rows = [{"kernel": name, "launches": n, "total_ms": total, "share": total / device_ms,
             "launches_per_step": n / steps, "mean_us": 1e3 * total / n}
            for name, (n, total) in sorted(kernels.items(), key=lambda kv: -kv[1][1])]
    result = {"device": wp.get_device().name, "batch": args.batch, "settings": args.settings,
              "physics_steps": steps, "seconds_with_graphs": graphed, "seconds_kernel_by_kernel": ungraphed,
              "device_time_ms": device_ms, "kernel_launches": sum(n for n, _ in kernels.values()),
              "kernels": rows[: args.top]}
    print(json.dumps({k: v for k, v in result.items() if k != "kernels"}))
    for row in rows[: args.top]:
        print(f"{row['share']:6.1%} {row['total_ms']:9.1f} ms {row['launches_per_step']:5.1f}/step "
              f"{row['mean_us']:8.1f} us  {row['kernel']}")
    files.atomic_write_json(args.out, result)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
