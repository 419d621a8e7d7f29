"""What the CLI subcommands do, on validated arguments (imports jax; cli.py stays light)."""

from __future__ import annotations

import dataclasses
import json
import platform
import time
from pathlib import Path

import jax
import numpy as np

from spider_mjx import anneal as annealer
from spider_mjx import models, objective, runs
from spider_mjx.cli import Anneal, Replay, UserError
from spider_mjx.viz import recording as viz_recording

# Per-term units, for summaries and tables.
TERM_UNITS = {
    "energy": "J",
    "forward_velocity": "m/s",
    "lateral_drift": "m",
    "heading_change": "rad",
    "smoothness": "",
    "height_mean": "m",
    "airborne_fraction": "",
    "duty_factor": "",
}


def resolve_weights(args: Anneal) -> objective.Weights:
    presets = objective.PRESETS[args.model]
    name = args.preset or objective.DEFAULT_PRESET[args.model]
    if name not in presets:
        raise UserError(f"unknown preset {name!r} for model {args.model}; choose one of: {', '.join(presets)}.")
    overrides = {
        field: value
        for field, value in (("energy", args.energy_weight), ("velocity", args.velocity_weight),
                             ("smoothness", args.smoothness_weight), ("lateral", args.lateral_weight))
        if value is not None
    }
    return dataclasses.replace(presets[name], **overrides)


def load_model(name: str, duration_s: float | None, backend: str = "auto"):
    overrides = {} if duration_s is None else {"duration_s": duration_s}
    if backend != "auto":
        if name != "mjx":
            raise UserError(f"--backend applies to the mjx model only, not {name}.")
        overrides["backend"] = backend
    return models.load(name, **overrides)


def initial_controls(model, chains: int, key) -> jax.Array:
    """Uniformly random control tables, as in the paper: (chains, prod(control_shape))."""
    dim = int(np.prod(model.control_shape))
    return jax.random.uniform(key, (chains, dim), minval=model.control_low, maxval=model.control_high)


def term_row(terms: dict, i: int, body_length_m: float) -> dict:
    """One chain's terms, keyed with units, plus speed in body lengths per second."""
    row = {}
    for name, unit in TERM_UNITS.items():
        if name in terms:
            row[f"{name}_{unit.replace('/', '_per_')}" if unit else name] = float(np.asarray(terms[name])[i])
    row["speed_body_lengths_per_s"] = row["forward_velocity_m_per_s"] / body_length_m
    return row


def versions() -> dict:
    import mujoco

    import spider_mjx

    return {"spider_mjx": spider_mjx.__version__, "jax": jax.__version__, "mujoco": mujoco.__version__,
            "python": platform.python_version()}


def _resolved_config(args: Anneal, model, weights, config) -> dict:
    return {
        "command": "anneal", "model": model.name, "model_config": dataclasses.asdict(model.config),
        "weights": dataclasses.asdict(weights), "chains": args.chains, "seed": args.seed,
        "annealing": {k: (np.asarray(v).tolist() if k in ("low", "high") else v)
                      for k, v in dataclasses.asdict(config).items()},
    }


def _start(args: Anneal):
    """Validate, build the model and the initial state (or the resumed one) before any compile."""
    if args.checkpoint_every <= 0 or args.replays < 0 or args.rerun_chains < 0:
        raise UserError("--checkpoint-every must be positive; --replays and --rerun-chains must be >= 0.")
    if args.resume is not None:
        out = Path(args.resume)
        if not (out / "config.json").is_file():
            raise FileNotFoundError(f"{out / 'config.json'} does not exist; is {out} a run directory?")
        saved = json.loads((out / "config.json").read_text())
        weights = objective.Weights(**saved["weights"])
        model = models.load(saved["model"], **saved["model_config"])
        annealing = {k: tuple(v) if isinstance(v, list) else v for k, v in saved["annealing"].items()}
        config = annealer.AnnealConfig(**annealing)
        args = dataclasses.replace(args, chains=saved["chains"], seed=saved["seed"], model=saved["model"])
        state, history, used = runs.load_checkpoint(out)
        print(f"resuming {out} from {used.name} at iteration {int(state.iteration)} of {config.iterations}")
        return args, model, weights, config, out, state, history
    if args.chains <= 0 or args.top <= 0:
        raise UserError("--chains and --top must be positive.")
    if args.duration_s is not None and not args.duration_s > 0:
        raise UserError("--duration-s must be positive.")
    weights = resolve_weights(args)
    model = load_model(args.model, args.duration_s, args.backend)
    config = dataclasses.replace(args.annealing, low=model.control_low, high=model.control_high)
    out = runs.prepare(args.out, args.overwrite)
    runs.atomic_write_json(out / "config.json", _resolved_config(args, model, weights, config))
    return args, model, weights, config, out, None, {}


def anneal(args: Anneal) -> dict:
    args, model, weights, config, out, state, history = _start(args)
    key_controls, key_anneal = jax.random.split(jax.random.key(args.seed))
    x0 = initial_controls(model, args.chains, key_controls)
    chain_weights = objective.weight_matrix(weights, args.chains)
    energy_fn = objective.energy_function(model)
    if state is None:
        state = annealer.init(energy_fn, x0, key=key_anneal, config=config, chain_params=chain_weights)
        runs.save_checkpoint(out, state, history)
    where = f"{model.backend} backend" if hasattr(model, "backend") else jax.devices()[0].platform
    print(f"annealing {args.chains} chains of the {model.name} spider for {config.iterations} iterations "
          f"({weights.label()}) on {where}")

    live = viz_recording.open_recording("spawn", None) if args.rerun == "spawn" else None
    logged = list(range(min(args.rerun_chains, args.chains)))
    if live is not None:
        viz_recording.label_chains(live, logged, [weights.label()] * len(logged))
    history = {k: list(v) for k, v in history.items()}
    last = {"state": state, "chunks": 0}

    def after_chunk(new_state, summary):
        for name, value in summary.items():
            history.setdefault(name, []).append(np.asarray(value))
        last["state"], last["chunks"] = new_state, last["chunks"] + 1
        if last["chunks"] % args.checkpoint_every == 0:
            runs.save_checkpoint(out, new_state, stacked(history))
        if live is not None:
            viz_recording.log_chain_history(live, {k: np.asarray(v)[None] for k, v in summary.items()}, logged)

    started = time.perf_counter()
    try:
        result = annealer.run(energy_fn, x0, key=key_anneal, config=config, chain_params=chain_weights,
                              state=state, callback=after_chunk, progress=args.progress)
    except KeyboardInterrupt:
        runs.save_checkpoint(out, last["state"], stacked(history))
        raise UserError(f"interrupted at iteration {int(last['state'].iteration)}; the checkpoint is saved: "
                        f"continue with `spider-mjx anneal --resume {out}`.") from None
    history = stacked(history)
    runs.save_checkpoint(out, result.state, history)
    wall_time_s = time.perf_counter() - started

    best_energy = np.asarray(result.best_energy)
    order = np.argsort(best_energy)
    best = int(order[0])
    terms = jax.device_get(result.best_aux)
    rows = [{"chain": int(i), "E": float(best_energy[i]), **term_row(terms, i, model.body_length_m)} for i in order]
    summary = {
        "model": model.name,
        "best_chain": best,
        "best_energy": float(best_energy[best]),
        "evaluations": result.evaluations,
        "forward_velocity_m_per_s": rows[0]["forward_velocity_m_per_s"],
        "speed_body_lengths_per_s": rows[0]["speed_body_lengths_per_s"],
        "best_terms": rows[0],
        "weights": dataclasses.asdict(weights),
        "term_scales": model.term_scales,
        "body_length_m": model.body_length_m,
        "chains": args.chains,
        "iterations": config.iterations,
        "seed": args.seed,
        "wall_time_s": wall_time_s,
        "evaluations_per_s": result.evaluations / wall_time_s,
        "restarts": int(np.sum(np.asarray(result.state.restarts))),
        "device": str(jax.devices()[0]),
        "versions": versions(),
    }
    controls_out = np.asarray(result.best_x).reshape((args.chains,) + model.control_shape)
    runs.atomic_write_npz(out / "best_controls.npz", controls=controls_out, best_energy=best_energy,
                          weights=chain_weights)
    runs.atomic_write_npz(out / "history.npz", **history)
    replayed = [int(i) for i in order[: args.replays]]
    if args.rerun == "save":
        write_recording(out / "recording.rrd", model, history, logged, [weights.label()] * len(logged),
                        [controls_out[i] for i in replayed], replayed)
    elif live is not None:
        viz_recording.log_replays(live, model, [controls_out[i] for i in replayed], replayed)
        live.flush()
    runs.atomic_write_json(out / "summary.json", summary)
    print_table(rows[: args.top])
    print(f"best chain {best}: E = {summary['best_energy']:.4g}, forward {summary['forward_velocity_m_per_s']:.4f} m/s "
          f"({summary['speed_body_lengths_per_s']:.3f} body lengths/s); {result.evaluations} evaluations, "
          f"{wall_time_s:.1f} s this session; wrote {out}")
    return summary


def stacked(history: dict) -> dict:
    return {k: np.stack(v) for k, v in history.items()}


def write_recording(path: Path, model, history, logged, labels, tables, replayed) -> None:
    """Chain series and replays into an .rrd, written beside the target and moved into place."""
    tmp = path.with_name(f".{path.name}.tmp")
    rec = viz_recording.open_recording("save", tmp)
    viz_recording.label_chains(rec, logged, labels)
    if history:
        viz_recording.log_chain_history(rec, history, logged)
    viz_recording.log_replays(rec, model, tables, replayed)
    rec.flush()
    rec.disconnect()
    tmp.replace(path)


def print_table(rows: list[dict]) -> None:
    columns = [("chain", "chain", "{:d}"), ("E", "E", "{:.4g}"), ("energy_J", "Em (J)", "{:.4g}"),
               ("forward_velocity_m_per_s", "vx (m/s)", "{:.4f}"), ("speed_body_lengths_per_s", "BL/s", "{:.3f}"),
               ("smoothness", "Eu", "{:.3g}"), ("lateral_drift_m", "y (m)", "{:.4f}"),
               ("height_mean_m", "height (m)", "{:.4f}")]
    cells = [[fmt.format(row[key]) for key, _, fmt in columns] for row in rows]
    widths = [max(len(title), *(len(c[i]) for c in cells)) for i, (_, title, _) in enumerate(columns)]
    print("  ".join(title.rjust(w) for (_, title, _), w in zip(columns, widths)))
    for c in cells:
        print("  ".join(v.rjust(w) for v, w in zip(c, widths)))


def replay(args: Replay) -> dict:
    run = Path(args.run)
    for name in ("config.json", "best_controls.npz"):
        if not (run / name).is_file():
            raise FileNotFoundError(f"{run / name} does not exist; is {run} a run directory?")
    config = json.loads((run / "config.json").read_text())
    saved = np.load(run / "best_controls.npz")
    controls, best_energy = saved["controls"], saved["best_energy"]
    chain = int(np.argmin(best_energy)) if args.chain is None else args.chain
    if not 0 <= chain < controls.shape[0]:
        raise UserError(f"--chain must lie in [0, {controls.shape[0] - 1}], got {chain}.")
    model = models.load(config["model"], **config["model_config"])
    if args.seconds is not None:
        model = models.load(config["model"], **{**config["model_config"], "duration_s": args.seconds})
    terms = jax.device_get(model.evaluate(controls[chain][None]))
    row = term_row(terms, 0, model.body_length_m)
    for key, value in row.items():
        print(f"{key:>28}: {value:.6g}")
    if args.rerun == "save":
        write_recording(run / "replay.rrd", model, {}, [], [], [controls[chain]], [chain])
        print(f"wrote {run / 'replay.rrd'} (open it with `rerun {run / 'replay.rrd'}`)")
    elif args.rerun == "spawn":
        rec = viz_recording.open_recording("spawn", None)
        viz_recording.log_replays(rec, model, [controls[chain]], [chain])
        rec.flush()
    return row
