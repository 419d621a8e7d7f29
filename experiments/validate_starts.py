"""How far do the chains' stepping starts walk before any search? Validate a model's stepping gaits as a run's best
chains are validated.

Usage:
    python experiments/validate_starts.py --model rigid --count 32 --out data/walk/rigid_stepping_starts_cpu.json

Draws ``count`` stepping gaits (``model.stepping_gaits(jax.random.key(seed), count)``, the tables a run's
``stepping`` start is nearest to), validates every one over 20 s from the nominal and the perturbed starts in the
model's default backend, prints how many walk, how many of those are straight and the fastest, and writes the
validation object (``validation.validate``'s) as JSON.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax

from spider_mjx import files, models, validation


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", choices=models.NAMES, default="rigid")
    parser.add_argument("--count", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    model = models.load(args.model)
    tables = model.stepping_gaits(jax.random.key(args.seed), args.count)
    result = validation.validate(model, tables, list(range(args.count)), ["stepping"] * args.count,
                                 validation.ValidationConfig(validate_chains=args.count))
    chains = sorted(result["chains"], key=lambda c: -c["speed_body_lengths_per_s"])
    straight_walks = [c for c in chains if c["walks"] and c["straight"]]
    print(f"{args.count} stepping gaits of {args.model}: {sum(c['walks'] for c in chains)} walk, "
          f"{len(straight_walks)} of them straight; {sum(c['flight_fraction'] > 0 for c in chains)} have moments "
          f"with no foot down")
    print("fastest (BL/s over 20 s, walks, straight, duty, gait, worst start):")
    for c in chains[:5]:
        print(f"  {c['speed_body_lengths_per_s']:.2f}, {c['walks']}, {c['straight']}, {c['duty_factor']:.2f}, "
              f"{c['gait']}, {c['worst']['speed_body_lengths_per_s']:.2f}")
    if args.out is not None:
        files.atomic_write_json(args.out, result)
    return result


if __name__ == "__main__":
    main()
