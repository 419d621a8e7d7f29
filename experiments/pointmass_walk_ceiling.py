"""How fast can the point-mass spider walk without a flight phase? Designed alternating tetrapods, validated.

Usage:
    python experiments/pointmass_walk_ceiling.py --out data/pointmass_walk_ceiling.json

A grid of hand-designed alternating-tetrapod tables: ``steps`` strides per 1-s table (the stride
frequency), the swing's ``amplitude`` (fraction of each hip's range) and the ``swing`` share of a
stride (the foot lifted and carried forward; stance sweeps it back over the rest, so the duty
factor is about 1 - swing). Each is validated as a run's best chains are (``spider_mjx.validation``,
20 s from the nominal and perturbed starts); prints one line per table, the fastest that walks
(``gait.walks``) and the fastest of all, and writes them as JSON.
"""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

import numpy as np

from spider_mjx import files, models, validation
from spider_mjx.models.pointmass import stepping


def tetrapod_table(model, steps: int, amplitude: float, swing: float) -> np.ndarray:
    """(32, 100) commands of an alternating tetrapod: each foot lifted and swung forward over ``swing`` of each of
    ``steps`` strides per table, then lowered and swept back over the rest (the other tetrapod half a stride later)."""
    return stepping.stepping_tables(model, steps, amplitude, swing, stepping.tetrapod_phases())


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, nargs="+", default=[1, 2, 3, 4])
    parser.add_argument("--amplitudes", type=float, nargs="+", default=[0.4, 0.6, 0.8, 1.0])
    parser.add_argument("--swings", type=float, nargs="+", default=[0.2, 0.3, 0.4, 0.5])
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    model = models.load("pointmass")
    grid = list(itertools.product(args.steps, args.amplitudes, args.swings))
    tables = np.stack([tetrapod_table(model, *point) for point in grid])
    validated = validation.validate(model, tables, list(range(len(grid))), [str(p) for p in grid],
                                    validation.ValidationConfig())
    results = []
    for (steps, amplitude, swing), row in zip(grid, validated["chains"]):
        results.append({"steps_per_s": steps, "amplitude": amplitude, "swing": swing, **row})
        print(f"{steps} strides/s, amplitude {amplitude:.1f}, swing {swing:.1f}: {row['speed_body_lengths_per_s']:6.2f} "
              f"BL/s (worst start {row['worst']['speed_body_lengths_per_s']:6.2f}), {row['gait']}, flight "
              f"{row['flight_fraction']:.3f}, duty {row['duty_factor']:.2f}, walks {row['walks']}, straight "
              f"{row['straight']}", flush=True)
    walking = [r for r in results if r["walks"] and r["straight"]]
    for name, pool in (("fastest straight walk", walking), ("fastest straight", [r for r in results if r["straight"]])):
        if pool:
            best = max(pool, key=lambda r: r["speed_body_lengths_per_s"])
            print(f"{name}: {best['steps_per_s']} strides/s, amplitude {best['amplitude']}, swing {best['swing']}: "
                  f"{best['speed_body_lengths_per_s']:.2f} BL/s, flight {best['flight_fraction']:.3f}, duty "
                  f"{best['duty_factor']:.2f}, {best['gait']}")
    if args.out is not None:
        files.atomic_write_json(args.out, results)
    return results


if __name__ == "__main__":
    main()
