"""Does the walk objective keep a walk? The main job's annealer started from designed walking tetrapods.

Usage:
    python experiments/walk_from_designed.py --out data/walk/from_designed_cpu

Every chain starts from one of the designed alternating tetrapods of ``pointmass_walk_ceiling`` that walk
(raw tables, ``--controls table``: three Fourier harmonics cannot hold their swing), with the main job's
weights (the point-mass ``walk`` preset), chain count, iterations and annealer, and its validation over 20 s.
If the validated best still walks, faster than where it started, the objective keeps walks and the search's
start is what the main job lacks; if it leaves walking for a hop, the weights rank hops above walks.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from pointmass_walk_ceiling import tetrapod_table
from spider_mjx import experiment, models, optimizers, population
from spider_mjx.annealing import DEFAULT_ANNEALING

DESIGNS = ((4, 1.0, 0.2), (4, 0.8, 0.2), (3, 1.0, 0.2), (3, 1.0, 0.3), (2, 1.0, 0.2), (2, 0.8, 0.3),
           (3, 0.8, 0.2), (4, 1.0, 0.3))
"""(strides per second, amplitude, swing share) of the designed starts: walks of 1.1 to 3.96 BL/s
(data/pointmass_walk_ceiling.json)."""


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--chains", type=int, default=population.RunSpec.chains)
    parser.add_argument("--iterations", type=int, default=DEFAULT_ANNEALING.iterations)
    parser.add_argument("--seed", type=int, default=population.RunSpec.seed)
    parser.add_argument("--overwrite", action="store_true")
    args = parser.parse_args(argv)
    model = models.load("pointmass")
    weights = population.resolve_weights("pointmass")
    config = dataclasses.replace(DEFAULT_ANNEALING, iterations=args.iterations)
    chains = population.anneal_population(model, weights, args.chains, args.seed, optimizers.ANNEALER, config, controls="table")
    starts = np.stack([tetrapod_table(model, *DESIGNS[i % len(DESIGNS)]) for i in range(args.chains)])
    chains = dataclasses.replace(chains, initial=starts.reshape(args.chains, -1), init_from="designed alternating "
                                 "tetrapods: " + ", ".join(f"{s}/s {a} {w}" for s, a, w in DESIGNS))
    return experiment.run(chains, args.out, experiment.RunOptions(rerun="off"), args.overwrite)


if __name__ == "__main__":
    main()
