"""What the CLI subcommands do, on validated arguments (imports jax; cli.py stays light)."""

from __future__ import annotations

import dataclasses
import json
import platform
import time
from pathlib import Path

import jax
import numpy as np

from spider_mjx import driver, models, objective, runs
from spider_mjx.cli import Anneal, Replay, Sweep, UserError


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


@dataclasses.dataclass
class Population:
    """Everything that defines a run: the model, the optimizer and its config, each chain's objective weights."""

    command: str
    model: object
    config: driver.SearchConfig  # the optimizer's own config class
    chain_weights: np.ndarray  # (chains, 4)
    chain_labels: list[str]
    seed: int
    optimizer: str = "sa"
    extra: dict = dataclasses.field(default_factory=dict)  # e.g. a sweep's settings

    @property
    def chains(self) -> int:
        return self.chain_weights.shape[0]

    def resolved(self) -> dict:
        return {
            "command": self.command, "model": self.model.name, "model_config": dataclasses.asdict(self.model.config),
            "seed": self.seed, "chains": self.chains, "chain_weights": self.chain_weights.tolist(),
            "chain_labels": self.chain_labels, "optimizer": self.optimizer,
            "optimizer_config": {k: (np.asarray(v).tolist() if isinstance(v, (tuple, np.ndarray)) else v)
                                 for k, v in dataclasses.asdict(self.config).items()},
            **self.extra,
        }

    @classmethod
    def from_resolved(cls, saved: dict) -> "Population":
        model = models.load(saved["model"], **saved["model_config"])
        settings = {k: tuple(v) if isinstance(v, list) else v for k, v in saved["optimizer_config"].items()}
        extra = {k: v for k, v in saved.items() if k not in {"command", "model", "model_config", "seed", "chains",
                                                              "chain_weights", "chain_labels", "optimizer",
                                                              "optimizer_config"}}
        return cls(saved["command"], model, driver.module(saved["optimizer"]).Config(**settings),
                   np.asarray(saved["chain_weights"], np.float32), list(saved["chain_labels"]), saved["seed"],
                   saved["optimizer"], extra)


@dataclasses.dataclass(frozen=True)
class RunOptions:
    progress: bool = True
    checkpoint_every: int = 4
    rerun: str = "save"
    replays: int = 3
    rerun_chains: int = 64
    top: int = 5
    micro_batch: int = 0

    def __post_init__(self):
        if self.checkpoint_every <= 0 or self.replays < 0 or self.rerun_chains < 0 or self.top <= 0:
            raise UserError("--checkpoint-every and --top must be positive; --replays and --rerun-chains >= 0.")
        if self.micro_batch < 0:
            raise UserError("--micro-batch must be >= 0 (0 chooses automatically).")


def check_micro_batch(micro_batch: int | None, chains: int) -> None:
    if micro_batch and chains % micro_batch:
        raise UserError(f"--micro-batch {micro_batch} does not divide the {chains} chains.")


def resume_population(out: Path):
    """(population, state, history) of an interrupted run directory."""
    out = Path(out)
    if not (out / "config.json").is_file():
        raise FileNotFoundError(f"{out / 'config.json'} does not exist; is {out} a run directory?")
    population = Population.from_resolved(json.loads((out / "config.json").read_text()))
    state, history, used = runs.load_checkpoint(out)
    print(f"resuming {out} from {used.name} at iteration {int(state.iteration)} of {population.config.iterations}")
    return population, state, history


def anneal(args: Anneal) -> dict:
    from spider_mjx import sharding

    sharding.initialize(args.coordinator_address, args.num_processes, args.process_id)
    options = RunOptions(args.progress, args.checkpoint_every, args.rerun, args.replays, args.rerun_chains, args.top,
                         args.micro_batch)
    if args.resume is not None:
        population, state, history = resume_population(args.resume)
        return run_population(population, Path(args.resume), options, state, history)
    if args.chains <= 0:
        raise UserError("--chains must be positive.")
    if args.duration_s is not None and not args.duration_s > 0:
        raise UserError("--duration-s must be positive.")
    weights = resolve_weights(args)
    model = load_model(args.model, args.duration_s, args.backend)
    config = optimizer_config(args, model)
    population = Population("anneal", model, config, objective.weight_matrix(weights, args.chains),
                            [weights.label()] * args.chains, args.seed, args.optimizer)
    check_micro_batch(options.micro_batch, args.chains)
    return run_population(population, runs.prepare(args.out, args.overwrite), options)


def optimizer_config(args: Anneal, model) -> driver.SearchConfig:
    """The chosen optimizer's config: the budget and chunking of --iterations/--chunk-size, the model's box."""
    shared = {"low": model.control_low, "high": model.control_high, "iterations": args.annealing.iterations,
              "chunk_size": args.annealing.chunk_size}
    if args.learning_rate is not None:
        shared["learning_rate"] = args.learning_rate
    if args.optimizer == "sa":
        return dataclasses.replace(args.annealing, low=model.control_low, high=model.control_high)
    if args.optimizer == "gradient":
        if model.name == "mjx":
            raise UserError("--optimizer gradient needs gradients through the physics, which only the pointmass "
                            "model gives: MuJoCo C has none, and MJX's constraint solver blocks reverse mode "
                            "(a while_loop; with one iteration its line search returns NaN gradients).")
        from spider_mjx.gradient import GradientConfig

        return GradientConfig(**shared)
    from spider_mjx.evolution import EvolutionConfig

    if args.chains % args.population_size:
        raise UserError(f"--chains {args.chains} must be a multiple of --population-size {args.population_size} "
                        "(consecutive chains form one strategy).")
    return EvolutionConfig(**shared, algorithm=args.optimizer, population_size=args.population_size,
                           std_init=args.std_init)


def run_population(population: Population, out: Path, options: RunOptions, state=None, history=None) -> dict:
    """Optimise a population into ``out``: checkpoints as it goes, then every result file."""
    model, config, chains = population.model, population.config, population.chains
    method = driver.module(population.optimizer)
    key_controls, key_anneal = jax.random.split(jax.random.key(population.seed))
    x0 = initial_controls(model, chains, key_controls)
    micro_batch = options.micro_batch or objective.auto_micro_batch(model, chains)
    check_micro_batch(micro_batch, chains)
    energy_fn = objective.energy_function(model, micro_batch if micro_batch and micro_batch < chains else None)
    chain_weights = population.chain_weights
    if len(jax.devices()) > 1:
        from spider_mjx import sharding

        sharding.check_divisible(chains, sharding.chain_mesh())  # before anything compiles
    if state is None:
        runs.atomic_write_json(out / "config.json", population.resolved())
        state = method.init(energy_fn, x0, key=key_anneal, config=config, chain_params=chain_weights)
        runs.save_checkpoint(out, state, {}, population.optimizer)
    where = f"{model.backend} backend" if hasattr(model, "backend") else jax.devices()[0].platform
    split = f", {micro_batch} candidates at a time" if micro_batch and micro_batch < chains else ""
    verb = "annealing" if population.optimizer == "sa" else f"optimising ({population.optimizer})"
    print(f"{verb} {chains} chains of the {model.name} spider for {config.iterations} iterations on {where}{split}")

    live = _viz().open_recording("spawn", None, method.SERIES) if options.rerun == "spawn" else None
    logged = list(range(min(options.rerun_chains, chains)))
    labels = [population.chain_labels[i] for i in logged]
    if live is not None:
        _viz().label_chains(live, logged, labels, method.SERIES)
    rows_so_far = {k: list(v) for k, v in (history or {}).items()}
    last = {"state": state, "chunks": 0}

    def after_chunk(new_state, summary):
        for name, value in summary.items():
            rows_so_far.setdefault(name, []).append(np.asarray(value))
        last["state"], last["chunks"] = new_state, last["chunks"] + 1
        if last["chunks"] % options.checkpoint_every == 0:
            runs.save_checkpoint(out, new_state, stacked(rows_so_far), population.optimizer)
        if live is not None:
            _viz().log_chain_history(live, {k: np.asarray(v)[None] for k, v in summary.items()}, logged, method.SERIES)

    evaluations_before = int(np.sum(np.asarray(state.evaluations)))  # the run donates ``state``'s buffers
    started = time.perf_counter()
    try:
        result = driver.run(method, energy_fn, x0, key=key_anneal, config=config, chain_params=chain_weights,
                            state=state, callback=after_chunk, progress=options.progress and jax.process_index() == 0)
    except KeyboardInterrupt:
        if any(leaf.is_deleted() for leaf in jax.tree.leaves(last["state"]) if isinstance(leaf, jax.Array)):
            # Stopped inside a chunk, whose input state was donated to it: the checkpoint on disk stays.
            raise UserError(f"interrupted inside a chunk; the last periodic checkpoint (--checkpoint-every "
                            f"{options.checkpoint_every}) is kept: continue with "
                            f"`spider-mjx anneal --resume {out}`.") from None
        runs.save_checkpoint(out, last["state"], stacked(rows_so_far), population.optimizer)
        raise UserError(f"interrupted at iteration {int(last['state'].iteration)}; the checkpoint is saved: "
                        f"continue with `spider-mjx anneal --resume {out}`.") from None
    history = stacked(rows_so_far)
    runs.save_checkpoint(out, result.state, history, population.optimizer)
    wall_time_s = time.perf_counter() - started

    best_energy = np.asarray(result.best_energy)
    order = np.argsort(best_energy)
    best = int(order[0])
    terms = jax.device_get(result.best_aux)
    rows = [{"chain": int(i), "E": float(best_energy[i]), **term_row(terms, i, model.body_length_m)} for i in order]
    controls_out = np.asarray(result.best_x).reshape((chains,) + model.control_shape)
    summary = {
        "command": population.command,
        "model": model.name,
        "optimizer": population.optimizer,
        "best_chain": best,
        "best_label": population.chain_labels[best],
        "best_energy": float(best_energy[best]),
        "evaluations": result.evaluations,
        "forward_velocity_m_per_s": rows[0]["forward_velocity_m_per_s"],
        "speed_body_lengths_per_s": rows[0]["speed_body_lengths_per_s"],
        "best_terms": rows[0],
        "weights_of_best": dict(zip(objective.TERMS, map(float, chain_weights[best]))),
        "term_scales": model.term_scales,
        "body_length_m": model.body_length_m,
        "chains": chains,
        "iterations": config.iterations,
        "seed": population.seed,
        "wall_time_s": wall_time_s,
        "evaluations_per_s": (result.evaluations - evaluations_before) / wall_time_s,
        "restarts": int(np.sum(np.asarray(result.state.restarts))) if population.optimizer == "sa" else 0,
        "device": str(jax.devices()[0]),
        "versions": versions(),
    }
    runs.atomic_write_npz(out / "best_controls.npz", controls=controls_out, best_energy=best_energy,
                          weights=chain_weights)
    runs.atomic_write_npz(out / "history.npz", **history)
    if population.command == "sweep":
        from spider_mjx import sweep

        table = sweep.settings_table(population, result, controls_out)
        runs.atomic_write_csv(out / "sweep.csv", table)
        summary["settings"] = len(table)
        print(sweep.format_table(table))
    replayed = [int(i) for i in order[: options.replays]]
    if options.rerun == "save" and jax.process_index() == 0:
        write_recording(out / "recording.rrd", model, history, logged, labels,
                        [controls_out[i] for i in replayed], replayed, method.SERIES)
    elif live is not None:
        _viz().log_replays(live, model, [controls_out[i] for i in replayed], replayed)
        live.flush()
    runs.atomic_write_json(out / "summary.json", summary)
    print_table(rows[: options.top])
    print(f"best chain {best} ({summary['best_label']}): E = {summary['best_energy']:.4g}, forward "
          f"{summary['forward_velocity_m_per_s']:.4f} m/s ({summary['speed_body_lengths_per_s']:.3f} body lengths/s); "
          f"{result.evaluations} evaluations, {wall_time_s:.1f} s this session; wrote {out}")
    return summary


def sweep(args: Sweep) -> dict:
    from spider_mjx import sharding
    from spider_mjx import sweep as sweeps

    sharding.initialize(args.coordinator_address, args.num_processes, args.process_id)

    config = sweeps.load(args.config, smoke=args.smoke)
    if args.backend != "auto" and config.model != "mjx":
        raise UserError("--backend applies to the mjx model only.")
    population = sweeps.population(config, args.backend)
    options = RunOptions(args.progress, args.checkpoint_every, args.rerun, args.replays, 64, 5, args.micro_batch)
    check_micro_batch(options.micro_batch, population.chains)
    return run_population(population, runs.prepare(args.out, args.overwrite), options)


def _viz():
    """The Rerun module, imported only when a recording is asked for."""
    from spider_mjx.viz import recording

    return recording


def stacked(history: dict) -> dict:
    return {k: np.stack(v) for k, v in history.items()}


def write_recording(path: Path, model, history, logged, labels, tables, replayed, series=None) -> None:
    """Chain series and replays into an .rrd, written beside the target and moved into place."""
    series = series or driver.module("sa").SERIES
    tmp = path.with_name(f".{path.name}.tmp")
    rec = _viz().open_recording("save", tmp, series)
    _viz().label_chains(rec, logged, labels, series)
    if history:
        _viz().log_chain_history(rec, history, logged, series)
    _viz().log_replays(rec, model, tables, replayed)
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
    if args.mp4 is not None:
        check_video_request(args)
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
        rec = _viz().open_recording("spawn", None)
        _viz().log_replays(rec, model, [controls[chain]], [chain])
        rec.flush()
    if args.mp4 is not None:
        from spider_mjx.viz import video

        frames = video.write_mp4(args.mp4, model, controls[chain], None, args.width, args.height, args.fps)
        print(f"wrote {args.mp4} ({frames} frames at {args.fps} fps, {args.width}x{args.height})")
    return row


def check_video_request(args: Replay) -> None:
    """One sentence for a video that cannot be written, before anything is simulated."""
    from spider_mjx.viz import video

    mp4 = Path(args.mp4)
    if mp4.suffix.lower() != ".mp4":
        raise UserError(f"--mp4 must name a .mp4 file, got {mp4}.")
    if not mp4.parent.is_dir():
        raise UserError(f"the folder of --mp4 does not exist: {mp4.parent}.")
    for name, value in (("--width", args.width), ("--height", args.height)):
        if not (16 <= value <= 4096 and value % 2 == 0):
            raise UserError(f"{name} must be an even number of pixels in [16, 4096], got {value}.")
    if not 1 <= args.fps <= 240:
        raise UserError(f"--fps must lie in [1, 240], got {args.fps}.")
    try:
        video.check_available(args.width, args.height)
    except video.VideoUnavailable as err:
        raise UserError(str(err)) from None
