"""``spider-mjx``: anneal spiders, sweep objective weights, run studies, replay gaits, benchmark evaluators.

A thin layer: it parses flags into the library's settings and calls :mod:`spider_mjx.experiment`
(``anneal``, ``sweep``, ``replay``), :mod:`spider_mjx.studies` (``study``) or :mod:`spider_mjx.bench`. A problem with what was asked
for is one sentence on stderr and exit status 2.
"""

from __future__ import annotations

# MuJoCo fixes its OpenGL backend when first imported, which the modules below do.
from spider_mjx.viz import gl

gl.use_headless_gl()

import contextlib  # noqa: E402
import dataclasses  # noqa: E402
import io  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
from collections.abc import Collection  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Annotated, Literal, Union  # noqa: E402

import tyro  # noqa: E402

from spider_mjx import bench, experiment, files, models, population, sharding, studies, sweep, validation  # noqa: E402
from spider_mjx.anneal import AnnealConfig  # noqa: E402
from spider_mjx.experiment import RunOptions  # noqa: E402
from spider_mjx.models.contract import Conditions  # noqa: E402

ModelName = Literal["pointmass", "rigid"]
"""``models.NAMES`` (a test keeps them equal)."""
OptimizerName = Literal["sa", "cmaes", "sep-cmaes", "openes", "gradient"]
"""``optimizers.NAMES`` (a test keeps them equal)."""


@dataclasses.dataclass(frozen=True)
class AnnealFlags(AnnealConfig):
    """The annealer's settings as flags; its box comes from the model, so low and high are none."""

    low: Annotated[float | tuple[float, ...], tyro.conf.Suppress] = 0.0
    high: Annotated[float | tuple[float, ...], tyro.conf.Suppress] = 1.0
    proposal: str = "values"
    """Proposal kernels and their probabilities, "name:p,...": values (Gaussian steps on --move-fraction of the
    values), function, bump, shift (one control function: Gaussian steps, a smooth periodic bump, a phase shift),
    each of those on a leg and its mirror (mirror-bump, ...) or on a tetrapod (tetrapod-bump, ...), and de (a step
    along the difference of two other chains of the same objective setting)."""
    table_shape: Annotated[tuple[int, int] | None, tyro.conf.Suppress] = None
    group_size: Annotated[int | None, tyro.conf.Suppress] = None


@dataclasses.dataclass(frozen=True)
class RunFlags:
    """The flags that ``anneal`` and ``sweep`` share: simulator, reporting, checkpoints, several processes."""

    backend: Literal["auto", "mjx", "mujoco", "warp"] = "auto"
    """Simulator of the rigid model: MJX (GPU default), MuJoCo C on every CPU thread (CPU default), or MuJoCo Warp
    (the whole evaluation in Warp kernels; needs the [warp] extra)."""
    options: Annotated[RunOptions, tyro.conf.arg(name="")] = RunOptions()
    coordinator_address: str | None = None
    """Multi-process run: host:port of process 0 (else read from the environment, e.g. SLURM)."""
    num_processes: int | None = None
    """Multi-process run: how many processes take part."""
    process_id: int | None = None
    """Multi-process run: this process's rank (0 writes the run directory)."""

    def join_processes(self) -> None:
        sharding.initialize(self.coordinator_address, self.num_processes, self.process_id)


@dataclasses.dataclass(frozen=True)
class Anneal:
    """Anneal (or optimise) a population of spiders and write a run directory (summary.json, best controls, histories)."""

    model: ModelName = "pointmass"
    """Which spider: the point-mass Experiment I or the rigid-body Experiment II."""
    preset: str | None = None
    """Named objective weights: the paper's settings, and walk (default: straight, upright, steady gaits).
    pointmass: velocity-only, energy-heavy, velocity-heavy, paper-best, walk (default).
    rigid: ev-only, ev-lateral, em-ev, with-eu, walk (default)."""
    energy_weight: float | None = None
    """v1 (overrides the preset)."""
    velocity_weight: float | None = None
    """v2 (overrides the preset)."""
    smoothness_weight: float | None = None
    """v3 (overrides the preset)."""
    lateral_weight: float | None = None
    """v4 (overrides the preset)."""
    heading_weight: float | None = None
    """v5: turning, |heading change| per radian (overrides the preset)."""
    upright_weight: float | None = None
    """v6: the penalty for a fall, tilting more than 60 degrees (overrides the preset)."""
    steadiness_weight: float | None = None
    """v7: spread of the forward displacement per control period, per body length (overrides the preset)."""
    righting_weight: float | None = None
    """v8: time to right the body (per scored duration) plus the share of ticks not upright after it (overrides the
    preset; the rigid preset righting sets it)."""
    flight_weight: float | None = None
    """v9: the share of scored time with no foot on the ground, a hop's flight phase (overrides the preset)."""
    support_weight: float | None = None
    """v10: how far the mean duty factor (share of time a foot is down) falls short of a walk's 0.5 (overrides the
    preset)."""
    annealer: Literal["default", "paper"] = "default"
    """sa: the annealer's settings, the measured best (population moves and resampling, docs/baselines.md) or the
    paper's (Gaussian steps on 5% of the values, each chain on its own); annealing flags given beside it change them."""
    optimizer: OptimizerName = "sa"
    """Search method: sa (the paper's simulated annealing), cmaes, sep-cmaes, openes (evosax), gradient (Adam).
    gradient differentiates through the physics (pointmass only). Each spends one evaluation per chain and iteration."""
    population_size: int = 16
    """cmaes, sep-cmaes, openes: chains per strategy (consecutive chains form one strategy)."""
    std_init: float = 0.25
    """cmaes, sep-cmaes, openes: initial search standard deviation, as a fraction of the control range."""
    learning_rate: float | None = None
    """gradient, openes: Adam's learning rate as a fraction of the control range (default 0.01 and 0.05)."""
    chains: int = 32
    """Independent chains (the population; one batched evaluation of every chain per iteration)."""
    controls: str | None = None
    """What the optimizer searches: the control table's values (table), the table with every function's mean
    removed (zero-mean), a posture angle per motor and a zero-mean table (posture, rigid only), or K Fourier harmonics
    of every control function (fourier:K); default: the model's (docs/results.md)."""
    seed: int = 0
    """PRNG seed of the initial controls and of the annealer."""
    out: Path = Path("runs/anneal")
    """Run directory to write (refused if it exists and is not empty, unless --overwrite)."""
    overwrite: bool = False
    """Allow writing into an existing, non-empty run directory."""
    duration_s: float | None = None
    """Scored simulated seconds per candidate (default: the model's, 3 control periods)."""
    settle_s: float | None = None
    """Seconds a candidate is held still at the start while it drops onto the ground (default: the model's, 0.5)."""
    warmup_s: float | None = None
    """Seconds the control table runs unscored after the settle phase (default: the model's, 1 period; 0: the paper's)."""
    disabled_legs: str | None = None
    """Legs the spider has lost, by name (L1..L4 left, R1..R4 right, front to back), comma-separated: L1,R3."""
    leg_loss: Literal["amputated", "limp"] = "amputated"
    """How --disabled-legs are lost: amputated (gone: no mass, no contact) or limp (present, no muscle or motor force)."""
    terrain: str = "flat"
    """Ground: flat, slope:DEG (rising along the start heading; negative: downhill), steps:HEIGHT_M (steps rising
    ahead), rough:AMPLITUDE_M,SEED (random smooth bumps of that peak height)."""
    start_pose: Literal["upright", "upside-down", "on-side", "random"] = "upright"
    """How the body lies at the start (rigid only: the point-mass body cannot pitch or roll); random is drawn from
    --start-pose-seed. With --preset righting: learn to right itself."""
    start_pose_seed: int = 0
    """Seed of --start-pose random."""
    whole_legs_collide: bool = False
    """rigid: every leg capsule touches the ground, not only the tarsi and the body (needed to right from the back)."""
    solver_iterations: int | None = None
    """rigid: Newton iterations per physics step (default: the MJCF's 4; 8 reaches converged physics,
    docs/performance.md)."""
    foot_tips: Literal["capsule", "sphere"] = "capsule"
    """rigid: what of a tarsus touches the ground, the whole capsule (the MJCF's) or a sphere at its tip (one
    contact per foot instead of two)."""
    cone: Literal["elliptic", "pyramidal"] = "elliptic"
    """rigid: the friction cone, elliptic (the MJCF's) or pyramidal (other physics, about twice the speed on MuJoCo
    Warp: docs/performance.md)."""
    init_from: Path | None = None
    """Warm start: every chain starts from the best controls of this finished run (of the same model and --controls):
    the best of the chains with its own objective setting where the run has one, else its best chain."""
    resume: Path | None = None
    """Continue the run in this directory from its last checkpoint (all settings come from it)."""
    run: Annotated[RunFlags, tyro.conf.arg(name="")] = RunFlags()
    annealing: Annotated[AnnealFlags, tyro.conf.arg(name="")] = AnnealFlags(
        **dataclasses.asdict(population.DEFAULT_ANNEALING))


@dataclasses.dataclass(frozen=True)
class Sweep:
    """Sweep objective weights and annealing settings as one population (a TOML config: spider_mjx/sweep.py documents the format)."""

    config: tyro.conf.Positional[Path]
    """TOML sweep config (experiments/*.toml are the paper's)."""
    out: Path = Path("runs/sweep")
    """Run directory to write (refused if it exists and is not empty, unless --overwrite)."""
    overwrite: bool = False
    """Allow writing into an existing, non-empty run directory."""
    smoke: bool = False
    """Shrink the sweep to seconds (2 chains per setting, 4 iterations, 0.2 s rollouts without warm-up, 1 s
    validations) for tests."""
    run: Annotated[RunFlags, tyro.conf.arg(name="")] = RunFlags()


@dataclasses.dataclass(frozen=True)
class Study:
    """Run a study of the paper's future work (damage recovery, righting, terrain) from a TOML config
    (spider_mjx/studies.py documents the format; experiments/study_*.toml are ours)."""

    config: tyro.conf.Positional[Path]
    """TOML study config."""
    out: Path = Path("runs/study")
    """Study directory: one run directory per run, and study.json, study.md, study.png (finished runs are kept and
    skipped when the same study is run into it again)."""
    overwrite: bool = False
    """Start the study again in a directory that holds another study (or this one), removing what it holds."""
    smoke: bool = False
    """Shrink the study to seconds for tests: its first case only, 4 chains, 4 iterations, 0.3 s rollouts, 0.5 s
    validations."""
    backend: Literal["auto", "mjx", "mujoco", "warp"] = "auto"
    """Simulator of the rigid model: MJX (GPU default), MuJoCo C on every CPU thread (CPU default), or MuJoCo Warp
    (the whole evaluation in Warp kernels; needs the [warp] extra)."""
    chains: int | None = None
    """Chains of every run, replacing the config's (a smaller study for a CPU)."""
    iterations: int | None = None
    """Iterations of every run, replacing the config's (budgets beyond them are dropped)."""
    progress: bool = True
    """Show a progress bar for every run."""


@dataclasses.dataclass(frozen=True)
class Replay:
    """Re-simulate the saved best controls of a run directory and print their terms."""

    run: tyro.conf.Positional[Path]
    """Run directory written by `spider-mjx anneal` or `spider-mjx sweep`."""
    chain: int | None = None
    """Chain to replay (default: the best one)."""
    seconds: float | None = None
    """Scored seconds to simulate (default: the run's)."""
    rerun: Literal["save", "spawn", "off"] = "save"
    """Record the replay into DIR/replay.rrd, stream it to a spawned viewer, or neither."""
    mp4: Path | None = None
    """Also render the replay (settle phase included) into this H.264 video.
    Needs PyAV (the `video` extra) and MuJoCo's offscreen renderer (EGL on a Linux machine without a display)."""
    width: int = 640
    """Video width in pixels (even)."""
    height: int = 480
    """Video height in pixels (even)."""
    fps: int = 30
    """Video frames per simulated second (real time when played)."""
    footfall: Path | None = None
    """Also draw the chain's footfall (Hildebrand) diagram over the scored window into this PNG: when each foot is
    on the ground, with the gait class, flight share and duty factor."""
    validate: bool = False
    """Instead of one chain: validate the best chains of each setting (DIR/validation.json)."""
    validate_chains: int | None = None
    """With --validate: best chains of each objective setting to validate (default 8, or all when fewer)."""
    validate_s: float = 20.0
    """With --validate: simulated seconds of each validation."""
    straight_rad: float = 0.5
    """With --validate: largest heading change (rad) of a straight gait."""
    validate_perturbed: bool = True
    """With --validate: also from perturbed starts (turned, raised, phase-shifted; MJX gaits also in MuJoCo C)."""


@dataclasses.dataclass(frozen=True)
class Bench:
    """Benchmark the evaluators and the annealer against their peers (prints a table, writes JSON)."""

    smoke: bool = False
    """Every row at a tiny size (seconds on a CPU): for tests, not for numbers."""
    out: Path | None = Path("runs/bench.json")
    """Where the JSON of every row goes (None: print only)."""
    groups: tuple[Literal["rigid", "warp", "pointmass", "annealer", "functions"], ...] = bench.DEFAULT_GROUPS
    """Which rows to run: the rigid spider's on MJX, on MuJoCo Warp (with its own step alone as the ceiling; needs
    the [warp] extra), either with its peers (mujoco.rollout, our mujoco backend), the point-mass spider's, the
    annealer's throughput;
    functions: the annealer against scipy's dual_annealing and evosax's SA on standard test functions (64 chains,
    20,000 evaluations each, 10 and 30 dimensions; minutes on a CPU)."""
    solver_iterations: int | None = None
    """The rigid spider's Newton iterations in the rigid and warp rows and their peers (default: the MJCF's 4)."""
    foot_tips: Literal["capsule", "sphere"] = "capsule"
    """The rigid spider's foot tips in the rigid and warp rows and their peers (default: the MJCF's capsules)."""
    cone: Literal["elliptic", "pyramidal"] = "elliptic"
    """The rigid spider's friction cone in the rigid and warp rows and their peers (default: the MJCF's elliptic)."""


Command = Union[
    Annotated[Anneal, tyro.conf.subcommand("anneal")],
    Annotated[Sweep, tyro.conf.subcommand("sweep")],
    Annotated[Study, tyro.conf.subcommand("study")],
    Annotated[Replay, tyro.conf.subcommand("replay")],
    Annotated[Bench, tyro.conf.subcommand("bench")],
]


def settings_given(args: Anneal) -> list[str]:
    """The flags of ``args`` that differ from their defaults and would change what a run computes."""
    default = Anneal()
    given = [f.name for f in dataclasses.fields(Anneal)
             if f.name not in ("resume", "run", "annealing") and getattr(args, f.name) != getattr(default, f.name)]
    given += ["backend"] if args.run.backend != default.run.backend else []
    given += [f.name for f in dataclasses.fields(AnnealConfig)
              if getattr(args.annealing, f.name) != getattr(default.annealing, f.name)]
    return [flag(name) for name in given]


def anneal(args: Anneal, typed: Collection[str] = ()) -> dict:
    if args.resume is not None:
        given = settings_given(args)
        if given:
            raise ValueError(f"{', '.join(given)} cannot be given with --resume: a resumed run keeps the settings of "
                             f"{args.resume / 'config.json'} (only reporting, checkpoint and process flags may change).")
        args.run.join_processes()
        return experiment.resume(args.resume, args.run.options)
    args.run.join_processes()
    if args.chains <= 0:
        raise ValueError("--chains must be positive.")
    if args.duration_s is not None and not args.duration_s > 0:
        raise ValueError("--duration-s must be positive.")
    for option, value in (("--settle-s", args.settle_s), ("--warmup-s", args.warmup_s)):
        if value is not None and not value >= 0:
            raise ValueError(f"{option} must be a number of seconds >= 0, got {value:g}.")
    weights = population.resolve_weights(args.model, args.preset, energy=args.energy_weight,
                                         velocity=args.velocity_weight, smoothness=args.smoothness_weight,
                                         lateral=args.lateral_weight, heading=args.heading_weight,
                                         upright=args.upright_weight, steadiness=args.steadiness_weight,
                                         righting=args.righting_weight, flight=args.flight_weight,
                                         support=args.support_weight)
    window = {"duration_s": args.duration_s, "settle_s": args.settle_s, "warmup_s": args.warmup_s}
    settings = {k: v for k, v in window.items() if v is not None}
    settings.update(condition_settings(args))
    settings.update(physics_settings(args))
    model = population.load_model(args.model, args.run.backend, **settings)
    config = population.optimizer_config(args.optimizer, model, args.chains, annealing_config(args, typed),
                                         args.learning_rate, args.population_size, args.std_init)
    chains = population.anneal_population(model, weights, args.chains, args.seed, args.optimizer, config, args.controls)
    if args.init_from is not None:
        chains = experiment.warm_start(chains, args.init_from)
    return experiment.run(chains, args.out, args.run.options, args.overwrite)


def annealing_config(args: Anneal, typed: Collection[str] = ()) -> AnnealConfig:
    """The annealer of ``--annealer`` with the annealing flags given beside it: those typed (``typed``, the options
    of the command line, as ``typed_options`` lists them) and those whose value is not the default preset's."""
    default = Anneal().annealing
    given = {f.name: getattr(args.annealing, f.name) for f in dataclasses.fields(AnnealConfig)
             if flag(f.name) in typed or getattr(args.annealing, f.name) != getattr(default, f.name)}
    return dataclasses.replace(population.ANNEALERS[args.annealer], **given)


def typed_options(argv: list[str]) -> set[str]:
    """The ``--options`` of a command line (``--name=value`` as ``--name``)."""
    return {arg.partition("=")[0] for arg in argv if arg.startswith("--")}


def condition_settings(args: Anneal) -> dict:
    """The model settings of the lost legs, terrain and start pose flags that differ from an intact spider's."""
    settings = {}
    if args.disabled_legs is not None:
        settings["disabled_legs"] = tuple(leg.strip() for leg in args.disabled_legs.split(",") if leg.strip())
    default = Anneal()
    for name in ("leg_loss", "terrain", "start_pose", "start_pose_seed", "whole_legs_collide"):
        if getattr(args, name) != getattr(default, name):
            settings[name] = getattr(args, name)
    return settings


PHYSICS_FLAGS = ("solver_iterations", "foot_tips", "cone")
"""The rigid spider's settings that ``anneal`` and ``bench`` take as flags of the same names."""


def physics_settings(args: Anneal | Bench) -> dict:
    """The rigid spider's solver, foot-tip and friction-cone flags that differ from the MJCF's."""
    default = type(args)()
    return {name: getattr(args, name) for name in PHYSICS_FLAGS
            if getattr(args, name) != getattr(default, name)}


def run_bench(args: Bench) -> list[dict]:
    settings = physics_settings(args)
    if settings and not {"rigid", "warp"} & set(args.groups):
        raise ValueError(f"{flag(next(iter(settings)))} applies to the rigid and warp groups only; --groups is "
                         f"{' '.join(args.groups)}.")
    return bench.run(args.smoke, args.out, args.groups, settings)


def run_sweep(args: Sweep) -> dict:
    args.run.join_processes()
    config = sweep.load(args.config, smoke=args.smoke)
    options = args.run.options
    if args.smoke:
        options = dataclasses.replace(options, validate_s=sweep.SMOKE["validate_s"])
    return experiment.run(sweep.population(config, args.run.backend), args.out, options, args.overwrite)


def replay(args: Replay) -> dict:
    if args.validate:
        config = validation.ValidationConfig(args.validate_chains, args.validate_s, args.straight_rad,
                                             args.validate_perturbed)
        return experiment.validate_run(args.run, config)
    video = None if args.mp4 is None else experiment.VideoRequest(args.mp4, args.width, args.height, args.fps)
    return experiment.replay(args.run, args.chain, args.seconds, args.rerun, video, args.footfall)


def renamed_value(argv: list[str]) -> str | None:
    """The sentence for a ``--model`` value that names a model by its former name, if one does."""
    for i, arg in enumerate(argv):
        option, _, value = arg.partition("=")
        if option == "--model":
            value = value or (argv[i + 1] if i + 1 < len(argv) else "")
            if value in models.RENAMED:
                return f"--model {value} is now --model {models.RENAMED[value]} (--backend mjx|mujoco|warp picks its simulator)."
    return None


SUBCOMMANDS = ("anneal", "sweep", "study", "replay", "bench")


def parse_error_sentence(box: str, argv: list[str]) -> str:
    """tyro's boxed parse error as one sentence: its first section (and the subcommands, if it lists them), then
    where the help is. The box is drawn with Unicode or ASCII lines, depending on the terminal."""
    lines = [line.strip() for line in box.splitlines() if line.strip()][1:-1]  # inside the top and bottom borders
    sections, current = [], []
    for line in lines:
        text = line.strip("│|").strip()
        if set(text) <= set("─-━= "):  # a rule between sections
            if current:
                sections.append(" ".join(current))
            current = []
        elif not text.startswith("For full helptext") and not re.fullmatch(r"spider-mjx.*--help", text):
            current.append(re.sub(r"\s+", " ", text))
    if current:
        sections.append(" ".join(current))
    said = sections[:1] or ["the command line could not be read"]
    said += [s for s in sections[1:] if s.startswith("Available subcommands")]
    sub = next((a for a in argv if a in SUBCOMMANDS), None)
    where = f"spider-mjx {sub} --help" if sub else "spider-mjx --help"
    sentence = "; ".join(s.rstrip(".:") for s in said)
    return f"{sentence[:1].lower()}{sentence[1:]} (see `{where}`)."


def parse(argv: list[str]) -> Command | str:
    """The command that ``argv`` asks for, or the sentence that says why it cannot be read."""
    box = io.StringIO()
    try:
        with contextlib.redirect_stderr(box):
            # Config dataclasses validate themselves while tyro builds them.
            return tyro.cli(Command, args=argv, prog="spider-mjx", config=(tyro.conf.OmitArgPrefixes,))
    except SystemExit as stop:
        if not stop.code:
            sys.stderr.write(box.getvalue())
            raise
        return parse_error_sentence(box.getvalue(), argv)
    except ValueError as err:
        return str(err)


FLAG_FIELDS = tuple(f.name for f in dataclasses.fields(AnnealConfig)) + tuple(
    f.name for f in dataclasses.fields(Conditions)) + ("whole_legs_collide", "backend") + PHYSICS_FLAGS
"""Settings whose messages start with their field name; the command line says their flag instead."""


def flag(name: str) -> str:
    """The command-line flag of a setting's field name: ``solver_iterations`` -> ``--solver-iterations``."""
    return "--" + name.replace("_", "-")


def as_flags(message: str) -> str:
    """A library sentence in the command line's words: a setting's field name in backticks (```micro_batch```), or
    one that starts the sentence (``step_tails must ...``), becomes its flag."""
    message = re.sub(r"`([a-z][a-z0-9_]*)`", lambda m: flag(m.group(1)), message)
    for name in FLAG_FIELDS:
        if re.match(rf"{name}\b(?!-)", message):
            return flag(name) + message[len(name):]
    return message


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = renamed_value(argv) or parse(argv)
    if isinstance(command, str):
        print(f"spider-mjx: error: {as_flags(command)}", file=sys.stderr)
        return 2
    try:
        if isinstance(command, Anneal):
            anneal(command, typed_options(argv))
        elif isinstance(command, Replay):
            replay(command)
        elif isinstance(command, Sweep):
            run_sweep(command)
        elif isinstance(command, Study):
            config = studies.load(command.config, command.smoke, command.backend, command.chains, command.iterations)
            studies.run_study(config, command.out, command.backend, command.progress, command.overwrite)
        elif isinstance(command, Bench):
            run_bench(command)
    except experiment.RunInterrupted as err:
        again = "the same command" if isinstance(command, Study) else f"`spider-mjx anneal --resume {err.run_dir}`"
        print(f"spider-mjx: {as_flags(str(err))}: continue with {again}.", file=sys.stderr)
        return 130  # the shell's code for a command stopped by Ctrl-C (128 + SIGINT)
    except files.WriteFailed as err:
        print(f"spider-mjx: error: {err}; the run stopped with its last good checkpoint and results kept: once the "
              f"disk has room, `spider-mjx anneal --resume {err.path.parent}` continues it (a study: the same command).",
              file=sys.stderr)
        return 1
    except (ValueError, FileNotFoundError) as err:
        print(f"spider-mjx: error: {as_flags(str(err))}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
