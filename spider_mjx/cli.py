"""``spider-mjx``: anneal spiders, sweep objective weights, run studies, replay gaits, benchmark evaluators.

A thin layer: it parses flags into the library's settings and calls :mod:`spider_mjx.experiment`
(``anneal``, ``sweep``, ``replay``), :mod:`spider_mjx.studies` (``study``) or :mod:`spider_mjx.bench`. A problem with what was asked
for is one sentence on stderr and exit status 2.
"""

from __future__ import annotations

# MuJoCo fixes its OpenGL backend when first imported, which the modules below do.
from spider_mjx.viz import gl

gl.use_headless_gl()

import ast  # noqa: E402
import contextlib  # noqa: E402
import dataclasses  # noqa: E402
import inspect  # noqa: E402
import io  # noqa: E402
import re  # noqa: E402
import sys  # noqa: E402
import textwrap  # noqa: E402
import typing  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Annotated, Literal, Union  # noqa: E402

import tyro  # noqa: E402

from spider_mjx import (bench, experiment, files, finished, models, objective, population, sharding,  # noqa: E402
                        studies, sweep, validation)
from spider_mjx.anneal import AnnealConfig  # noqa: E402
from spider_mjx.experiment import RunOptions  # noqa: E402
from spider_mjx.models import rigid  # noqa: E402
from spider_mjx.models.rigid import RigidConfig  # noqa: E402
from spider_mjx.models.settings import ModelSettings, RigidLevers  # noqa: E402
from spider_mjx.population import RunSpec  # noqa: E402

Backend = Literal[("auto",) + rigid.BACKENDS]


def field_docs(cls) -> dict[str, str]:
    """The docstring under each field of a dataclass and of its bases (what tyro shows as a flag's help)."""
    docs = {}
    for klass in reversed(cls.__mro__[:-1]):
        body = ast.parse(textwrap.dedent(inspect.getsource(klass))).body[0].body
        for node, after in zip(body, body[1:]):
            if (isinstance(node, ast.AnnAssign) and isinstance(after, ast.Expr)
                    and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)):
                docs[node.target.id] = inspect.cleandoc(after.value.value)
    return docs


ANNEALING_FROM_RUN = ("low", "high", "table_shape", "group_size")
"""AnnealConfig fields that are no flags: the box and the table shape come from the model and the controls, the
groups from the population."""
PROPOSAL_HELP = """Proposal kernels and their probabilities, "name:p,...": values (Gaussian steps on --move-fraction of
the values), function, bump, shift (one control function: Gaussian steps, a smooth periodic bump, a phase shift), each
of those on a leg and its mirror (mirror-bump, ...) or on a tetrapod (tetrapod-bump, ...), and de (a step along the
difference of two other chains of the same objective setting)."""


def annealing_flags():
    """One flag per AnnealConfig field (but ``ANNEALING_FROM_RUN``), None keeping the ``--annealer`` preset's value."""
    types, docs = typing.get_type_hints(AnnealConfig), field_docs(AnnealConfig)
    flags = []
    for field in dataclasses.fields(AnnealConfig):
        if field.name in ANNEALING_FROM_RUN:
            continue
        kind = str if field.name == "proposal" else types[field.name]
        help_text = PROPOSAL_HELP if field.name == "proposal" else docs.get(field.name, "")
        flags.append((field.name, Annotated[kind | None, tyro.conf.arg(
            help=help_text, help_behavior_hint="(default: the --annealer preset's)")], None))
    return dataclasses.make_dataclass("AnnealFlags", flags, frozen=True)


AnnealFlags = annealing_flags()


@dataclasses.dataclass(frozen=True)
class SimulatorFlag:
    """Which simulator runs the rigid model."""

    backend: Backend = RigidConfig.backend
    """Simulator of the rigid model: MJX (GPU default), MuJoCo C on every CPU thread (CPU default), or MuJoCo Warp
    (the whole evaluation in Warp kernels; needs the [warp] extra)."""


WeightFlags = dataclasses.make_dataclass("WeightFlags", [
    (f"{term}_weight", Annotated[float | None, tyro.conf.arg(help=f"{objective.MEANINGS[term]} (overrides the preset).")],
     None) for term in objective.TERMS], frozen=True)
"""One flag per objective weight (``objective.TERMS``), None keeping the preset's."""


@dataclasses.dataclass(frozen=True)
class RunFlags:
    """The flags that ``anneal`` and ``sweep`` share: simulator, reporting, checkpoints, several processes."""

    simulator: Annotated[SimulatorFlag, tyro.conf.arg(name="")] = SimulatorFlag()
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
class Anneal(RunSpec):
    """Anneal (or optimise) a population of spiders and write a run directory (summary.json, best controls, histories)."""

    weights: Annotated[WeightFlags, tyro.conf.arg(name="")] = WeightFlags()
    annealer: Literal[tuple(population.ANNEALERS)] = "default"
    """sa: the annealer's settings, the measured best (population moves and resampling, docs/baselines.md) or the
    paper's (Gaussian steps on 5% of the values, each chain on its own); annealing flags given beside it change them."""
    out: Path = Path("runs/anneal")
    """Run directory to write (refused if it exists and is not empty, unless --overwrite)."""
    overwrite: bool = False
    """Allow writing into an existing, non-empty run directory."""
    init_from: Path | None = None
    """Warm start: every chain starts from the best controls of this finished run (of the same model and --controls):
    the best of the chains with its own objective setting where the run has one, else its best chain."""
    resume: Path | None = None
    """Continue the run in this directory from its last checkpoint (all settings come from it)."""
    run: Annotated[RunFlags, tyro.conf.arg(name="")] = RunFlags()
    annealing: Annotated[AnnealFlags, tyro.conf.arg(name="")] = AnnealFlags()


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
    """Shrink the sweep to seconds for tests (population.SMOKE: 2 chains per setting, 4 iterations, 0.3 s rollouts
    after 0.1 s settling without warm-up, 0.5 s validations)."""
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
    """Shrink the study to seconds for tests (population.SMOKE): its first case only, 4 chains, 4 iterations, 0.3 s
    rollouts, 0.5 s validations."""
    simulator: Annotated[SimulatorFlag, tyro.conf.arg(name="")] = SimulatorFlag()
    chains: int | None = None
    """Chains of every run, replacing the config's (a smaller study for a CPU)."""
    iterations: int | None = None
    """Iterations of every run, replacing the config's (budgets beyond them are dropped)."""
    progress: bool = RunOptions.progress
    """Show a progress bar for every run."""


@dataclasses.dataclass(frozen=True)
class Replay:
    """Re-simulate the saved best controls of a run directory and print their terms."""

    run: tyro.conf.Positional[Path]
    """Run directory written by `spider-mjx anneal` or `spider-mjx sweep`."""
    request: Annotated[finished.ReplayRequest, tyro.conf.arg(name="")] = finished.ReplayRequest()
    validate: bool = False
    """Instead of one chain: validate the best chains of each setting (DIR/validation.json)."""
    validation: Annotated[validation.ValidationConfig, tyro.conf.arg(name="")] = validation.ValidationConfig()


@dataclasses.dataclass(frozen=True)
class Bench:
    """Benchmark the evaluators and the annealer against their peers (prints a table, writes JSON)."""

    smoke: bool = False
    """Every row at a tiny size (seconds on a CPU): for tests, not for numbers."""
    out: Path | None = Path("runs/bench.json")
    """Where the JSON of every row goes (None: print only)."""
    groups: tuple[Literal[bench.GROUPS], ...] = bench.DEFAULT_GROUPS
    """Which rows to run: the rigid spider's on MJX, on MuJoCo Warp (with its own step alone as the ceiling; needs
    the [warp] extra), either with its peers (mujoco.rollout, our mujoco backend), the point-mass spider's, the
    annealer's throughput;
    functions: the annealer against scipy's dual_annealing and evosax's SA on standard test functions (64 chains,
    20,000 evaluations each, 10 and 30 dimensions; minutes on a CPU)."""
    levers: Annotated[RigidLevers, tyro.conf.arg(name="")] = RigidLevers()
    """The rigid spider's physics in the rigid and warp rows and their peers (default: the MJCF's)."""


Command = Union[
    Annotated[Anneal, tyro.conf.subcommand("anneal")],
    Annotated[Sweep, tyro.conf.subcommand("sweep")],
    Annotated[Study, tyro.conf.subcommand("study")],
    Annotated[Replay, tyro.conf.subcommand("replay")],
    Annotated[Bench, tyro.conf.subcommand("bench")],
]


RESUMABLE = frozenset({"resume", "coordinator_address", "num_processes", "process_id",
                       *(f.name for f in dataclasses.fields(RunOptions))})
"""The ``anneal`` flags that a resumed run may be given: reporting, checkpoints, processes (none changes what the
chains compute)."""


def settings_given(typed: list[str]) -> list[str]:
    """The typed options (``typed_options``) that would change what a run computes."""
    return [option for option in typed if option.removeprefix("--").removeprefix("no-").replace("-", "_")
            not in RESUMABLE]


def anneal(args: Anneal, typed: list[str] = ()) -> dict:
    if args.resume is not None:
        given = settings_given(typed)
        if given:
            raise ValueError(f"{', '.join(given)} cannot be given with --resume: a resumed run keeps the settings of "
                             f"{args.resume / 'config.json'} (only reporting, checkpoint and process flags may change).")
        args.run.join_processes()
        return experiment.resume(args.resume, args.run.options)
    args.run.join_processes()
    weights = {term: getattr(args.weights, f"{term}_weight") for term in objective.TERMS}
    chains = args.population(weights, annealing_config(args), args.run.simulator.backend)
    if args.init_from is not None:
        chains = finished.warm_start(chains, args.init_from)
    return experiment.run(chains, args.out, args.run.options, args.overwrite)


def annealing_config(args: Anneal) -> AnnealConfig:
    """The annealer of ``--annealer`` with the annealing flags given beside it."""
    given = {f.name: getattr(args.annealing, f.name) for f in dataclasses.fields(args.annealing)
             if getattr(args.annealing, f.name) is not None}
    return dataclasses.replace(population.ANNEALERS[args.annealer], **given)


def typed_options(argv: list[str]) -> list[str]:
    """The ``--options`` of a command line in the order typed, each once (``--name=value`` as ``--name``)."""
    return list(dict.fromkeys(arg.partition("=")[0] for arg in argv if arg.startswith("--")))


def run_bench(args: Bench) -> list[dict]:
    settings = args.levers.given()
    if settings and not {"rigid", "warp"} & set(args.groups):
        raise ValueError(f"{flag(next(iter(settings)))} applies to the rigid and warp groups only; --groups is "
                         f"{' '.join(args.groups)}.")
    return bench.run(args.smoke, args.out, args.groups, settings)


def run_sweep(args: Sweep) -> dict:
    args.run.join_processes()
    config = sweep.load(args.config, smoke=args.smoke)
    options = args.run.options
    if args.smoke:
        options = dataclasses.replace(options, validate_s=population.SMOKE.validate_s)
    return experiment.run(sweep.population(config, args.run.simulator.backend), args.out, options, args.overwrite)


def replay(args: Replay) -> dict:
    if args.validate:
        return finished.validate_run(args.run, args.validation)
    return finished.replay(args.run, args.request)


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


FLAG_FIELDS = tuple(f.name for spec in (ModelSettings, RigidLevers, AnnealConfig, SimulatorFlag)
                    for f in dataclasses.fields(spec) if not dataclasses.is_dataclass(f.default))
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
            backend = command.simulator.backend
            config = studies.load(command.config, command.smoke, backend, command.chains, command.iterations)
            studies.run_study(config, command.out, backend, command.progress, command.overwrite)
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
