"""Is simulated annealing the right tool? The optimizers on a spider at equal evaluations, scored by validated speed.

Usage (one GPU; a few minutes per method at 5,000 evaluations per chain):
    python experiments/compare_optimizers.py --model pointmass --budgets 100 1000 5000 \
        --methods sa-paper sa sep-cmaes openes --out data/optimizers/pointmass
    python experiments/compare_optimizers.py --report data/optimizers/pointmass --figure docs/figures/optimizers.png

A method is ``NAME[@CONTROLS]``: ``sa-paper`` (the paper's annealer on control tables,
``spider_mjx.annealing.PAPER_ANNEALING``: Gaussian steps on 5% of the values, revert; rows measured before
this label was mended were the Cauchy-stepping annealer with ``de``), ``sa`` (the project's
default annealer, ``spider_mjx.annealing.DEFAULT_ANNEALING``), ``sa-per-chain`` (the spiders' annealer
before it learned the covariance, ``spider_mjx.annealing.PER_CHAIN_ANNEALING``), ``sa-alone`` (the
same table kernels without population moves or resampling, each chain on its own: the default
before them), ``sa-restart`` and ``sa-adaptive`` (the default with restarts from the
population's best, or with steps adapted to 20% acceptance), ``sa-cauchy`` (the paper's with
heavy-tailed steps), each with ``+MODIFIER``s of ``SA_MODIFIERS`` (``sa+de+pa``: population moves
and resampling; ``sa+pop``: population annealing proper),
``cmaes``, ``sep-cmaes``, ``openes`` (evosax) and ``gradient`` (Adam through the physics,
point-mass only); ``@fourier:K`` searches K Fourier harmonics per control function instead of
the table. Every method gets the same objective (the model's default weights), the same
evaluations per chain, and ``--replicas`` independent replicas of ``--chains`` chains each
(their own random starts and streams), packed into one population: on a GPU a population of a
few thousand candidates costs what one of a few hundred does. Every method starts from the
same random stepping gaits of ``--seed`` (``--start``, default the model's, as ``spider-mjx
anneal`` does).

Each method is one run (``spider_mjx.experiment.Run``) in ``OUT/runs/METHOD``, its replicas the
settings of one population; ``Run.optimise(until=...)`` stops it at every budget (evaluations per
chain, the automatic T0's included), where the best chain of each replica (lowest E) and its median
chain are validated (``spider_mjx.validation``: 20 s from the nominal start, without perturbed
starts). A call cut off resumes each run from its last checkpoint. Writes ``curves.csv`` (per
chunk: evaluations, wall time, best E per replica), ``final.csv`` (per method, budget and replica:
best and median E, validated speed of both chains, wall time) and ``meta.json``; ``--report``
prints the tables. (The figures in docs/baselines.md were measured before the runs went through
``experiment.Run``, whose seeds give the chains other random starts and streams.)
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
from pathlib import Path

import numpy as np

CHUNK = 50


FORMER_TABLE_PROPOSAL = "bump:0.3,mirror-bump:0.2,tetrapod-bump:0.2,shift:0.1,values:0.2"
"""The table kernels of the default annealer before it had population moves."""
SA_MODIFIERS = {
    "de": {"population_share": 0.3},
    "de50": {"population_share": 0.5},
    "pa": {"resampling": "boltzmann", "resample_interval": 100},
    "pa500": {"resampling": "boltzmann", "resample_interval": 500},
    "acc": {"schedule": "acceptance"},
    "rb": {"restart": "population-best"},
    "one5": {"step_adaptation": "one-fifth"},
    "cov": {"learned_share": 0.2},
    "pop": {"schedule": "population", "resampling": "off", "sweeps_per_temperature": 25, "covariance_interval": 25,
            "target_ess": 0.9},
    "nors": {"resampling": "off"},
}
"""``sa+MOD+MOD...``: settings on top of an annealer (de: a 30% share of the de kernel in the mixture, de50: 50%;
cov: a 20% share of the learned covariance; pop: population annealing, 25 iterations per temperature at an effective
sample size of 90%; nors: no resampling)."""


def with_share(config, kernel: str, share: float, controls: str):
    """The annealer with ``kernel`` taking ``share`` of its proposals, the others scaled down."""
    from spider_mjx import proposals
    from spider_mjx.annealing import COEFFICIENT_PROPOSAL

    base = COEFFICIENT_PROPOSAL if controls.startswith("fourier") else config.proposal
    mixture = proposals.parse_mixture(base)
    others = {n: p for n, p in zip(mixture.names, mixture.probabilities) if n != kernel}
    parts = [f"{n}:{p / sum(others.values()) * (1 - share):.4g}" for n, p in others.items()]
    return dataclasses.replace(config, proposal=",".join(parts + [f"{kernel}:{share:g}"]))


def method_config(method: str, model, chains: int, population_size: int):
    """(optimizer name, its config, controls spec) of a method name."""
    from spider_mjx import optimizers, population
    from spider_mjx.annealing import ANNEALERS, DEFAULT_ANNEALING, PAPER_ANNEALING

    name, _, controls = method.partition("@")
    controls = controls or "table"
    base, *modifiers = name.split("+")
    annealer = optimizers.ANNEALER
    annealing = {annealer if preset == "default" else f"{annealer}-{preset}": config
                 for preset, config in ANNEALERS.items()}  # sa, sa-per-chain, sa-paper: the annealer's own presets
    annealing.update({
        f"{annealer}-alone": dataclasses.replace(PAPER_ANNEALING, proposal=FORMER_TABLE_PROPOSAL),
        f"{annealer}-restart": dataclasses.replace(DEFAULT_ANNEALING, restart="population-best"),
        f"{annealer}-adaptive": dataclasses.replace(DEFAULT_ANNEALING, step_adaptation="one-fifth"),
        f"{annealer}-cauchy": dataclasses.replace(PAPER_ANNEALING, step_tails="cauchy"),
    })
    optimizer = annealer if base in annealing else base
    if (base not in annealing and base not in optimizers.NAMES) or (modifiers and optimizer != annealer) or any(
            m not in SA_MODIFIERS for m in modifiers):
        raise SystemExit(f"unknown method {method!r}; methods: {', '.join(annealing)}, "
                         f"{', '.join(n for n in optimizers.NAMES if n != annealer)}")
    settings = annealing.get(base, DEFAULT_ANNEALING)
    for modifier in modifiers:
        changes = dict(SA_MODIFIERS[modifier])
        if "population_share" in changes:
            settings = with_share(settings, "de", changes.pop("population_share"), controls)
        if "learned_share" in changes:
            settings = with_share(settings, "covariance", changes.pop("learned_share"), controls)
        settings = dataclasses.replace(settings, **changes)
    config = population.optimizer_config(optimizer, model, settings, population_size=population_size)
    return optimizer, dataclasses.replace(config, chunk_size=CHUNK), controls


def measure(args) -> None:
    import jax

    from spider_mjx import experiment, models, objective, runs, validation
    from spider_mjx.population import Population, SweepBlocks

    overrides = {"backend": args.backend} if models.capabilities(args.model).simulators else {}
    overrides.update({k: v for k, v in (("duration_s", args.duration_s), ("warmup_s", args.warmup_s)) if v is not None})
    model = models.load(args.model, **overrides)
    weights = model.presets[model.default_preset]
    chains = args.chains * args.replicas
    replicas = tuple(f"replica {r}" for r in range(args.replicas))
    check = validation.ValidationConfig(validate_chains=1, validate_s=args.validate_s, validate_perturbed=False)
    options = experiment.RunOptions(progress=False, rerun="off", validate_chains=0, checkpoint_every=1)
    meta = {"model": args.model, "chains_per_replica": args.chains, "replicas": args.replicas, "budgets": args.budgets,
            "preset": model.default_preset, "device": device_name(), "validate_s": args.validate_s,
            "window_s": [model.config.settle_s, model.config.warmup_s, model.config.duration_s]}
    out = Path(args.out)
    curves, finals = [], []
    if (out / "final.csv").exists():  # a call cut off earlier: keep what it measured, go on with the rest
        curves, finals = read_rows(out / "curves.csv"), read_rows(out / "final.csv")
    for method in args.methods:
        done = {r["budget"] for r in finals if r["method"] == method}
        run_dir = out / "runs" / method.replace("/", "_")
        if set(args.budgets) <= done and (run_dir / "summary.json").is_file():
            print(f"{method}: already measured in {out}", flush=True)
            continue
        optimizer, config, controls = method_config(method, model, chains, args.population_size)
        config = dataclasses.replace(config, iterations=max(args.budgets) - config.initial_evaluations)
        if (run_dir / "config.json").is_file():  # its run, interrupted: resumed from its last checkpoint
            run = experiment.Run.resume(run_dir, options)
        else:
            # The replicas are the settings of one population: each its own group of chains (population moves,
            # resampling and evolution strategies stay within a replica), all evaluated as one batch.
            population = Population("sweep", model, config, objective.weight_matrix(weights, chains),
                                    [label for label in replicas for _ in range(args.chains)], args.seed, optimizer,
                                    SweepBlocks(replicas, args.chains), controls,
                                    start=args.start or model.default_start)
            run = experiment.Run.start(population, run_dir, options, overwrite=True)
        space = run.population.search_space

        def record(state, elapsed_s):
            best = np.asarray(state.best_energy).reshape(args.replicas, args.chains)
            curves.append({"method": method, "evaluations_per_chain": int(np.asarray(state.evaluations)[0]),
                           "wall_time_s": elapsed_s,
                           **{f"best_E_{r}": float(best[r].min()) for r in range(args.replicas)}})

        try:
            for budget in args.budgets:
                if budget in done:
                    continue
                if run.elapsed_s > args.time_limit_s:
                    print(f"{method}: stopped before {budget} evaluations (--time-limit-s)", flush=True)
                    break
                # Every method stops at the same evaluations per chain, its own initial ones (an automatic T0's)
                # included.
                until = budget - config.initial_evaluations
                if int(run.state.iteration) > until:  # cut off after this budget's chunks, before its figures
                    print(f"{method}: its run is past {budget} evaluations; that budget stays unmeasured", flush=True)
                    continue
                result = run.optimise(record, until=until)
                state = jax.device_get(result.state)
                wall = run.elapsed_s
                best_energy = np.asarray(state.best_energy).reshape(args.replicas, args.chains)
                tables = np.asarray(space.render(np.asarray(state.best_x), np)).reshape((chains,) + model.control_shape)
                picked = []
                for r in range(args.replicas):
                    order = np.argsort(best_energy[r])
                    picked += [r * args.chains + order[0], r * args.chains + order[len(order) // 2]]
                validated = validation.validate(model, tables[picked], picked, ["" for _ in picked], check)["chains"]
                for r in range(args.replicas):
                    best, median = validated[2 * r], validated[2 * r + 1]
                    finals.append({"method": method, "budget": budget, "replica": r, "wall_time_s": wall,
                                   "best_E": float(best_energy[r].min()), "median_E": float(np.median(best_energy[r])),
                                   "best_validated_speed": best["speed_body_lengths_per_s"],
                                   "best_straight": int(best["straight"]), "best_upright": int(best["upright"]),
                                   "best_turn_rad": best["heading_change_rad"],
                                   "median_validated_speed": median["speed_body_lengths_per_s"],
                                   "best_smoothness": float(np.asarray(state.best_aux["smoothness"])[picked[2 * r]])})
                print(json.dumps(finals[-1]), flush=True)
                write(out, meta, curves, finals)
            else:
                run.finish(run.optimise())  # the run directory's results: replay and validate it as any run
        finally:
            runs.release(run.out)
    print(f"wrote {out}")


def device_name() -> str:
    import os

    import jax

    device = jax.devices()[0]
    return device.device_kind if device.platform != "cpu" else f"CPU, {os.cpu_count()} threads"


def write(out: Path, meta: dict, curves: list[dict], finals: list[dict]) -> None:
    from spider_mjx import files

    out.mkdir(parents=True, exist_ok=True)
    files.atomic_write_csv(out / "curves.csv", curves)
    files.atomic_write_csv(out / "final.csv", finals)
    files.atomic_write_json(out / "meta.json", meta)


def read_rows(path: Path) -> list[dict]:
    """The rows of a CSV this script wrote: whole numbers as int (budgets, replicas, counts), others as float."""
    def number(text: str):
        value = float(text)
        return int(value) if value.is_integer() and "." not in text and "e" not in text.lower() else value

    with open(path) as f:
        return [{k: (v if k == "method" else number(v)) for k, v in row.items() if v != ""} for row in csv.DictReader(f)]


def report(dirs: list[Path], figure: Path | None) -> str:
    from spider_mjx import models

    lines, panels = [], []
    for d in dirs:
        meta = json.loads((d / "meta.json").read_text())
        finals, curves = read_rows(d / "final.csv"), read_rows(d / "curves.csv")
        lines.append(f"\n{models.capabilities(meta['model']).noun} ({meta['preset']} weights, {meta['replicas']} replicas of "
                     f"{meta['chains_per_replica']} chains, {meta['device']}; mean over replicas, validated over "
                     f"{meta['validate_s']:g} s):\n")
        lines.append("| method | evaluations per chain | best E | median E | validated BL/s of best | straight | "
                     "validated BL/s of median | Eu of best | wall s |")
        lines.append("|---|---|---|---|---|---|---|---|---|")
        for method in dict.fromkeys(r["method"] for r in finals):
            for budget in sorted({r["budget"] for r in finals if r["method"] == method}):
                rows = [r for r in finals if r["method"] == method and r["budget"] == budget]

                def mean(key):
                    return float(np.mean([r[key] for r in rows]))

                lines.append(f"| {method} | {budget:.0f} | {mean('best_E'):.4g} | {mean('median_E'):.4g} | "
                             f"{mean('best_validated_speed'):.2f} | {sum(r['best_straight'] for r in rows):.0f}/"
                             f"{len(rows)} | {mean('median_validated_speed'):.2f} | {mean('best_smoothness'):.3g} | "
                             f"{mean('wall_time_s'):.0f} |")
        panels.append((meta, curves))
    if figure is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(len(panels), 2, figsize=(10, 3.6 * len(panels)), squeeze=False)
        for (meta, curves), row in zip(panels, axes):
            for i, method in enumerate(dict.fromkeys(r["method"] for r in curves)):
                pts = [r for r in curves if r["method"] == method]
                best = [np.mean([p[f"best_E_{k}"] for k in range(meta["replicas"])]) for p in pts]
                style = {"color": f"C{i}", "label": method}
                row[0].plot([p["evaluations_per_chain"] for p in pts], best, **style)
                row[1].plot([p["wall_time_s"] for p in pts], best, **style)
            row[0].set(xlabel="evaluations per chain", ylabel="best E (mean over replicas)", xscale="log",
                       title=f"{models.capabilities(meta['model']).noun}: against evaluations")
            row[1].set(xlabel="wall time (s)", ylabel="best E (mean over replicas)", xscale="log",
                       title=f"{models.capabilities(meta['model']).noun}: against wall time")
            for ax in row:
                ax.grid(alpha=0.3)
                ax.legend(fontsize=8)
        fig.suptitle(panels[0][0]["device"], fontsize=9)
        fig.tight_layout()
        fig.savefig(figure, dpi=110)
        plt.close(fig)
        lines.append(f"\n![optimizers]({figure})")
    return "\n".join(lines)


def main() -> None:
    from spider_mjx import models, validation

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", choices=models.NAMES, default="pointmass")
    parser.add_argument("--backend", choices=("mjx", "mujoco"), default="mjx", help="simulator of the rigid model")
    parser.add_argument("--methods", nargs="+", default=["sa-paper", "sa", "sep-cmaes", "openes"])
    parser.add_argument("--chains", type=int, default=256, help="chains per replica")
    parser.add_argument("--replicas", type=int, default=3)
    parser.add_argument("--budgets", type=int, nargs="+", default=[100, 1000, 5000],
                        help="evaluations per chain at which to score (increasing)")
    parser.add_argument("--population-size", type=int, default=16, help="chains per evolution strategy")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--start", choices=("uniform", "stepping"), default=None,
                        help="where every method's chains start (default: the model's, as spider-mjx anneal)")
    parser.add_argument("--validate-s", type=float, default=validation.ValidationConfig.validate_s)
    parser.add_argument("--duration-s", type=float, default=None, help="scored seconds (default: the model's)")
    parser.add_argument("--warmup-s", type=float, default=None, help="unscored warm-up (default: the model's)")
    parser.add_argument("--time-limit-s", type=float, default=float("inf"), help="no new budget of a method after this")
    parser.add_argument("--out", type=Path, default=Path("runs/optimizers"))
    parser.add_argument("--report", type=Path, nargs="*", help="result directories to tabulate instead of measuring")
    parser.add_argument("--figure", type=Path, default=None)
    args = parser.parse_args()
    if args.report:
        print(report(args.report, args.figure))
        return
    if args.chains <= 0 or args.replicas <= 0 or args.budgets != sorted(args.budgets) or min(args.budgets) < 17:
        parser.error("--chains and --replicas must be positive and --budgets increasing, each at least 17.")
    if args.chains % args.population_size:
        parser.error(f"--chains {args.chains} must be a multiple of --population-size {args.population_size}.")
    measure(args)


if __name__ == "__main__":
    main()
