"""What does a repertoire give a damaged spider before any search? The pick of ``repertoire.warm_start`` per leg loss.

Usage:
    python experiments/repertoire_picks.py data/repertoire/pointmass_flat_cpu --out data/repertoire/picks_cpu.json

For every single-leg loss (each of the 8 legs amputated, and limp with ``--leg-loss limp``) the repertoire's gaits
(all conditions, all cells) are evaluated on the damaged spider in one batched call and scored with the model's
default preset (``repertoire.warm_start``); the pick is validated over 20 s from the nominal start as a run's best
chains are. Prints one row per loss (the pick, its scored and validated speed, whether it walks and is straight,
and its turn) and writes them as JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from spider_mjx import files, models, population, repertoire, validation
from spider_mjx.legs import SPIDER


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("repertoire", type=Path)
    parser.add_argument("--leg-loss", choices=("amputated", "limp"), default="amputated")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    config = json.loads((args.repertoire / "repertoire_config.json").read_text())
    name = config["run"]["model"]
    weights = population.resolve_weights(name, models.default_preset(name))
    check = validation.ValidationConfig(validate_perturbed=False)
    rows = []
    for leg in SPIDER.names:
        model = population.model_for_controls(models.load(name, disabled_legs=(leg,), leg_loss=args.leg_loss),
                                              config["run"]["controls"])
        chains = population.anneal_population(model, weights, 1, controls=config["run"]["controls"])
        started, pick = repertoire.warm_start(chains, args.repertoire)
        table = started.initial.reshape((1,) + model.control_shape)
        validated = validation.validate(model, table, [0], [f"{leg} {args.leg_loss}"], check)
        row = {"loss": f"{leg} {args.leg_loss}", **pick, "validated_speed_bl_s": validated["speed_body_lengths_per_s"],
               "walks": validated["walks"], "straight": validated["straight"],
               "heading_change_rad": validated["heading_change_rad"], "gait": validated["gait"]}
        rows.append(row)
        print(f"{row['loss']}: pick {pick['condition']} cell {pick['cell']}, scored {pick['speed_bl_s']:.2f} BL/s, "
              f"validated {row['validated_speed_bl_s']:.2f} BL/s over 20 s, walks {row['walks']}, straight "
              f"{row['straight']}, turns {row['heading_change_rad']:.2f} rad ({pick['evaluations']} evaluations)",
              flush=True)
    if args.out is not None:
        files.atomic_write_json(args.out, rows)
    return rows


if __name__ == "__main__":
    main()
