"""Is simulated annealing the right tool? Every optimizer on both spiders, equal evaluation budgets, several seeds.

Usage (one GPU; a few minutes per model):
    python experiments/compare_optimizers.py --model rigid --out data/optimizers/rigid
    python experiments/compare_optimizers.py --model pointmass --out data/optimizers/pointmass
    python experiments/compare_optimizers.py --report data/optimizers/rigid data/optimizers/pointmass \
        --figure docs/figures/optimizers.png

For each (optimizer, seed) the same population size, the same objective (the model's default
weights), the same random start ``x0`` (per seed) and the same budget of evaluations per chain
are used; ``iterations`` differ only by what each optimizer spends in ``init`` (the annealer's
automatic T0 costs 8 evaluations), so ``evaluations`` are exactly equal at the end. After every
chunk the script records evaluations, wall time since the run started (the compiled functions
come from JAX's persistent cache after a warm-up run of each optimizer, so compilation is not
counted; tracing is) and the best energy and its chain's forward speed. Writes ``curves.csv``
and ``final.csv`` into ``--out``; ``--report`` prints the markdown table and draws the figure.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

# Full CMA-ES needs a 3200 x 3200 eigendecomposition per generation on the point-mass spider; gradients exist on
# the point-mass spider only (see spider_mjx/gradient.py).
OPTIMIZERS = {"pointmass": ("sa", "sep-cmaes", "openes", "gradient"), "rigid": ("sa", "cmaes", "openes")}
TITLES = {"pointmass": "point-mass spider", "rigid": "rigid spider", "mjx": "rigid spider"}  # "mjx": its former name
CHUNKS = 8  # budgets of 8k + 1 evaluations give every optimizer 8 whole chunks (SA's init takes 9, the others' 1)


def config_for(name: str, model, budget: int, population_size: int):
    from spider_mjx import anneal, evolution, gradient

    box = {"low": model.control_low, "high": model.control_high}
    if name == "sa":
        config = anneal.AnnealConfig(**box, move_fraction=0.05)
    elif name == "gradient":
        config = gradient.GradientConfig(**box)
    else:
        config = evolution.EvolutionConfig(**box, algorithm=name, population_size=population_size)
    iterations = budget - config.initial_evaluations
    return dataclasses.replace(config, iterations=iterations, chunk_size=iterations // CHUNKS)


def run_one(name, energy, weights, x0, seed, config):
    import jax

    from spider_mjx import driver, optimizers

    rows = []
    started = time.perf_counter()

    def record(state, summary):
        best = np.asarray(state.best_energy)
        i = int(np.argmin(best))
        rows.append({"optimizer": name, "seed": seed, "iteration": int(state.iteration),
                     "evaluations": int(np.sum(np.asarray(state.evaluations))),
                     "wall_time_s": time.perf_counter() - started, "best_energy": float(best[i]),
                     "best_forward_velocity_m_per_s": float(np.asarray(state.best_aux["forward_velocity"])[i])})

    result = driver.run(optimizers.module(name), energy, x0, key=jax.random.key(seed + 1000), config=config,
                        chain_params=weights, callback=record)
    jax.block_until_ready(result.best_energy)
    extra = {}
    if name == "gradient":
        extra["nonfinite_gradient_fraction"] = float(np.mean(np.asarray(result.state.nonfinite_gradients))
                                                     / int(np.asarray(result.state.evaluations)[0]))
        extra["median_final_gradient_norm"] = float(np.median(result.history["gradient_norm"][-1]))
    return rows, {**rows[-1], "chains": x0.shape[0], **extra}


def measure(args) -> None:
    import jax

    from spider_mjx import models, objective
    from spider_mjx.population import initial_controls

    jax.config.update("jax_compilation_cache_dir", str(args.cache))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    overrides = {"duration_s": args.duration_s} if args.duration_s else {}
    if args.model == "rigid":
        overrides["backend"] = args.backend
    model = models.load(args.model, **overrides)
    energy = objective.energy_function(model)
    weights = objective.weight_matrix(model.presets[model.default_preset], args.chains)
    meta = {"model": args.model, "chains": args.chains, "budget_per_chain": args.budget, "seeds": args.seeds,
            "population_size": args.population_size, "device": device_name(),
            "duration_s": model.config.duration_s, "preset": model.default_preset}
    curves, finals = [], []
    for name in args.optimizers or OPTIMIZERS[args.model]:
        config = config_for(name, model, args.budget, args.population_size)
        warm = dataclasses.replace(config, iterations=config.chunk_size)
        t = time.perf_counter()
        x_warm = initial_controls(model, args.chains, jax.random.key(999))
        run_one(name, energy, weights, x_warm, -1, warm)  # compiles into the persistent cache
        print(f"{name}: warm-up (compilation) {time.perf_counter() - t:.1f} s", flush=True)
        for seed in range(args.seeds):
            x0 = initial_controls(model, args.chains, jax.random.key(seed))
            rows, final = run_one(name, energy, weights, x0, seed, config)
            curves += rows
            finals.append(final)
            print(json.dumps(final), flush=True)
        write(Path(args.out), meta, curves, finals)  # after every optimizer: a cut-off run keeps what it measured
    print(f"wrote {args.out}")


def device_name() -> str:
    import os

    import jax

    device = jax.devices()[0]
    return device.device_kind if device.platform != "cpu" else f"CPU, {os.cpu_count()} threads"


def write(out: Path, meta: dict, curves: list[dict], finals: list[dict]) -> None:
    from spider_mjx import runs

    out.mkdir(parents=True, exist_ok=True)
    runs.atomic_write_csv(out / "curves.csv", curves)
    runs.atomic_write_csv(out / "final.csv", finals)
    runs.atomic_write_json(out / "meta.json", meta)


def read_rows(path: Path) -> list[dict]:
    with open(path) as f:
        return [{k: (v if k == "optimizer" else float(v)) for k, v in row.items() if v != ""} for row in csv.DictReader(f)]


def report(dirs: list[Path], figure: Path | None) -> str:
    lines = []
    panels = []
    for d in dirs:
        meta = json.loads((d / "meta.json").read_text())
        finals, curves = read_rows(d / "final.csv"), read_rows(d / "curves.csv")
        lines.append(f"\n{TITLES[meta['model']]} ({meta['preset']} weights, {meta['chains']} chains, "
                     f"{meta['budget_per_chain']} evaluations per chain, {meta['device']}):\n")
        lines.append("| optimizer | seeds | best E (mean ± sd) | best E (min) | forward m/s of best (mean) | wall s (mean) |")
        lines.append("|---|---|---|---|---|---|")
        for name in dict.fromkeys(r["optimizer"] for r in finals):
            rows = [r for r in finals if r["optimizer"] == name]
            e = np.array([r["best_energy"] for r in rows])
            v = np.array([r["best_forward_velocity_m_per_s"] for r in rows])
            w = np.array([r["wall_time_s"] for r in rows])
            note = ""
            if "nonfinite_gradient_fraction" in rows[0]:
                note = f" (non-finite gradients {100 * np.mean([r['nonfinite_gradient_fraction'] for r in rows]):.1f}%)"
            spread = f" ± {e.std(ddof=1):.2g}" if len(e) > 1 else ""
            lines.append(f"| {name}{note} | {len(e)} | {e.mean():.4g}{spread} | {e.min():.4g} "
                         f"| {v.mean():.4f} | {w.mean():.1f} |")
        means = {name: (np.mean([r["best_energy"] for r in finals if r["optimizer"] == name]),
                        np.mean([r["best_forward_velocity_m_per_s"] for r in finals if r["optimizer"] == name]))
                 for name in dict.fromkeys(r["optimizer"] for r in finals)}
        rivals = [name for name in means if name != "sa"]
        if "sa" in means and rivals:
            rival = min(rivals, key=lambda name: means[name][0])
            verdict = "at least as good as" if means["sa"][0] <= means[rival][0] else "worse than"
            lines.append(f"\nSA is {verdict} the best rival ({rival}) at equal evaluations: mean best E "
                         f"{means['sa'][0]:.4g} vs {means[rival][0]:.4g} (difference {means['sa'][0] - means[rival][0]:+.3g}); "
                         f"forward speed of the best chain {means['sa'][1]:.3f} vs {means[rival][1]:.3f} m/s.")
        panels.append((meta, curves))
    if figure is not None:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(len(panels), 2, figsize=(10, 3.6 * len(panels)), squeeze=False)
        for (meta, curves), row in zip(panels, axes):
            for name in dict.fromkeys(r["optimizer"] for r in curves):
                for seed in sorted({r["seed"] for r in curves if r["optimizer"] == name}):
                    pts = [r for r in curves if r["optimizer"] == name and r["seed"] == seed]
                    style = {"color": f"C{list(OPTIMIZERS[meta['model']]).index(name) if name in OPTIMIZERS[meta['model']] else 5}",
                             "label": name if seed == 0 else None, "alpha": 0.8, "marker": "o", "markersize": 3}
                    row[0].plot([p["evaluations"] / meta["chains"] for p in pts], [p["best_energy"] for p in pts], **style)
                    row[1].plot([p["wall_time_s"] for p in pts], [p["best_energy"] for p in pts], **style)
            row[0].set(xlabel="evaluations per chain", ylabel="best energy E", title=f"{TITLES[meta['model']]}: against evaluations")
            row[1].set(xlabel="wall time (s)", ylabel="best energy E", xscale="log", title=f"{TITLES[meta['model']]}: against wall time")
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
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", choices=("pointmass", "rigid"), default="rigid")
    parser.add_argument("--backend", choices=("mjx", "mujoco"), default="mjx", help="simulator of the rigid model")
    parser.add_argument("--optimizers", nargs="*", help="default: every optimizer that applies to the model")
    parser.add_argument("--chains", type=int, default=256)
    parser.add_argument("--budget", type=int, default=201, help="evaluations per chain (8k + 1)")
    parser.add_argument("--population-size", type=int, default=16, help="chains per evolution strategy")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--duration-s", type=float, default=None, help="scored seconds (default: the model's)")
    parser.add_argument("--cache", type=Path, default=Path("/tmp/spider_mjx_xla_cache"))
    parser.add_argument("--out", type=Path, default=Path("runs/optimizers"))
    parser.add_argument("--report", type=Path, nargs="*", help="result directories to tabulate instead of measuring")
    parser.add_argument("--figure", type=Path, default=None)
    args = parser.parse_args()
    if args.report:
        print(report(args.report, args.figure))
        return
    if args.chains <= 0 or args.budget < 17 or args.budget % CHUNKS != 1 or args.seeds <= 0:
        parser.error(f"--chains and --seeds must be positive and --budget one of 17, 25, 33, ... ({CHUNKS}k + 1).")
    if args.chains % args.population_size:
        parser.error(f"--chains {args.chains} must be a multiple of --population-size {args.population_size}.")
    measure(args)


if __name__ == "__main__":
    main()
