"""Which weights of the new terms make gaits that walk: the main job's run under candidate weightings, validated.

Usage:
    python experiments/walk_weights.py pointmass heading-30 heading-100 heading-300 [--chains 32] [--iterations 300]
    python experiments/walk_weights.py pointmass straight flight-100-support-0 flight-100-support-40
    python experiments/walk_weights.py rigid hand-written walk no-upright --backend mujoco

Each weighting anneals the model's population (seed 0, the default window) and validates its best 8
chains over 20 s (spider_mjx.validation); prints one line per weighting (the validated best chain)
and one per validated chain, and writes them as JSON (--out). ``hand-written`` validates the rigid
spider's hand-written alternating gait (``rigid.alternating_gait``) the same way: the yardstick.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import jax
import numpy as np

from spider_mjx import experiment, files, models, optimizers, population, validation
from spider_mjx.annealing import DEFAULT_ANNEALING
from spider_mjx.models import rigid
from spider_mjx.objective import Weights

PAPER_BEST = Weights(energy=1.0, velocity=10.0, smoothness=100.0)
STRAIGHT = dataclasses.replace(PAPER_BEST, lateral=10.0, heading=100.0, steadiness=10.0)
"""The point-mass walk preset before the flight and support terms: straight, steady, and hopping."""
GROUNDED = {f"flight-{f:g}-support-{g:g}": dataclasses.replace(STRAIGHT, flight=float(f), support=float(g))
            for f, g in ((100, 0), (100, 40), (300, 100), (1000, 300), (0, 100))}
"""Candidate weightings of the flight share and of the duty factor's shortfall below 0.5 on top of ``STRAIGHT``."""
RIGID_STRAIGHT = Weights(velocity=1.0, lateral=1.0, heading=3.0, upright=10.0, steadiness=1.0)
"""The rigid walk preset before the flight and support terms."""
CANDIDATES = {
    "pointmass": {
        "straight": STRAIGHT,
        **GROUNDED,
        "paper-best": PAPER_BEST,
        "heading-30": dataclasses.replace(PAPER_BEST, lateral=10.0, heading=30.0, steadiness=10.0),
        "heading-100": dataclasses.replace(PAPER_BEST, lateral=10.0, heading=100.0, steadiness=10.0),
        "heading-300": dataclasses.replace(PAPER_BEST, lateral=30.0, heading=300.0, steadiness=30.0),
    },
    "rigid": {
        "ev-lateral": Weights(velocity=1.0, lateral=1.0),
        "walk": models.presets("rigid")["walk"],
        "no-upright": dataclasses.replace(models.presets("rigid")["walk"], upright=0.0),
        "heading-10": dataclasses.replace(models.presets("rigid")["walk"], heading=10.0),
        **{f"flight-{f:g}-support-{g:g}": dataclasses.replace(RIGID_STRAIGHT, flight=float(f), support=float(g))
           for f, g in ((10, 1), (10, 3), (10, 10))},
    },
}
HAND_WRITTEN = "hand-written"
HAND_WRITTEN_GAITS = {"rigid": rigid.alternating_gait}
"""The models with a hand-written gait to validate beside the learned ones."""


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", choices=list(CANDIDATES))
    parser.add_argument("weightings", nargs="+")
    parser.add_argument("--chains", type=int, default=32)
    parser.add_argument("--iterations", type=int, default=300)
    parser.add_argument("--backend", default="auto")
    parser.add_argument("--initial-harmonics", type=float, default=None,
                        help="fourier controls: start every chain with its harmonics' coefficients scaled by this "
                             "(uniform in the box otherwise)")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--runs", type=Path, default=Path("runs/walk_weights"), help="where the runs go")
    args = parser.parse_args(argv)
    unknown = set(args.weightings) - set(CANDIDATES[args.model]) - ({HAND_WRITTEN} if args.model in HAND_WRITTEN_GAITS else set())
    if unknown:
        parser.error(f"unknown weighting {sorted(unknown)[0]}; choose from {', '.join(CANDIDATES[args.model])}")
    results = []
    for name in args.weightings:
        model = population.load_model(args.model, args.backend)
        if name == HAND_WRITTEN:
            v = validation.validate(model, HAND_WRITTEN_GAITS[args.model]()[None], [0], [HAND_WRITTEN],
                                    validation.ValidationConfig())
            results.append({"model": args.model, "weighting": name, "validation": v})
            print(f"{name}: {v['speed_body_lengths_per_s']:.3f} BL/s, turn {v['heading_change_rad']:.2f} rad, drift "
                  f"{v['lateral_drift_m']:.3f} m, upright {v['upright']}, straight {v['straight']}, worst start "
                  f"{v['worst']['speed_body_lengths_per_s']:.3f} BL/s, {v['gait']}", flush=True)
            continue
        config = population.optimizer_config(optimizers.ANNEALER, model, dataclasses.replace(
            DEFAULT_ANNEALING, iterations=args.iterations))
        chains = population.anneal_population(model, CANDIDATES[args.model][name], args.chains, 0, config=config)
        if args.initial_harmonics is not None:
            space = chains.search_space
            x = np.array(space.initial(jax.random.key(0), args.chains)).reshape((args.chains,) + space.shape)
            x[..., 1:] *= args.initial_harmonics
            chains.initial = x.reshape(args.chains, -1)
        started = time.perf_counter()
        summary = experiment.run(chains, args.runs / f"{args.model}-{name}", experiment.RunOptions(
            progress=False, rerun="off"), overwrite=True, report=lambda line: None)
        v = summary["validation"]
        results.append({"model": args.model, "weighting": name, "weights": CANDIDATES[args.model][name].label(),
                        "wall_time_s": time.perf_counter() - started, "best_energy": summary["best_energy"],
                        "device": summary["device"], "validation": v})
        straight = sum(c["straight"] for c in v["chains"])
        upright = sum(c["upright"] for c in v["chains"])
        walking = sum(c["walks"] for c in v["chains"])
        print(f"{name} ({CANDIDATES[args.model][name].label()}): {straight}/{len(v['chains'])} straight, {upright} "
              f"upright, {walking} walk; best chain {v['best_chain']} {v['speed_body_lengths_per_s']:.3f} BL/s, turn "
              f"{v['heading_change_rad']:.2f} rad, drift {v['lateral_drift_m']:.3f} m, worst start "
              f"{v['worst']['speed_body_lengths_per_s']:.3f} BL/s, {v['gait']}, flight {v['flight_fraction']:.3f}, duty "
              f"{v['duty_factor']:.2f}; {time.perf_counter() - started:.0f} s", flush=True)
        for c in v["chains"]:
            print(f"    chain {c['chain']:3d}: scored {c['scored_speed_body_lengths_per_s']:6.2f} validated "
                  f"{c['speed_body_lengths_per_s']:6.2f} BL/s, turn {c['heading_change_rad']:6.2f} rad, drift "
                  f"{c['lateral_drift_m']:6.2f} m, upright {c['upright']}, straight {c['straight']}, worst "
                  f"{c['worst']['speed_body_lengths_per_s']:6.2f}, {c['gait']}, flight {c['flight_fraction']:.3f}, "
                  f"duty {c['duty_factor']:.2f}", flush=True)
    if args.out is not None:
        files.atomic_write_json(args.out, results)
    return results


if __name__ == "__main__":
    main()
