"""The command line's flags: one dataclass per command, made of the library's own specs (``population.RunSpec``,
``models.settings.ModelSettings``, ``experiment.RunOptions``, ``validation.ValidationConfig``,
``finished.ReplayRequest``), with the annealer's and the objective's flags made from ``AnnealConfig``'s fields and
``objective.TERMS``. tyro reads them: a field's docstring is its flag's help."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import textwrap
import typing
from pathlib import Path
from typing import Annotated, Literal, Union

import tyro

from spider_mjx import bench, finished, function_benchmark, models, objective, sharding, validation
from spider_mjx.annealing import ANNEALERS
from spider_mjx.annealing import AnnealConfig
from spider_mjx.experiment import RunOptions
from spider_mjx.models import rigid
from spider_mjx.models.rigid import RigidConfig
from spider_mjx.models.settings import ModelSettings, RigidLevers
from spider_mjx.population import RunSpec
from spider_mjx.steering import SteerConfig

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


PROPOSAL_HELP = """Proposal kernels and their probabilities, "name:p,...": values (Gaussian steps on --move-fraction of
the values), function, bump, shift (one control function: Gaussian steps, a smooth periodic bump, a phase shift), each
of those on a leg and its mirror (mirror-bump, ...) or on a tetrapod (tetrapod-bump, ...), and de (a step along the
difference of two other chains of the same objective setting)."""


def annealing_flags():
    """One flag per AnnealConfig field (but ``AnnealConfig.FROM_RUN``), None keeping the ``--annealer`` preset's value."""
    types, docs = typing.get_type_hints(AnnealConfig), field_docs(AnnealConfig)
    flags = []
    for field in dataclasses.fields(AnnealConfig):
        if field.name in AnnealConfig.FROM_RUN:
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
     None) for term in objective.TERMS] + [
    (target, Annotated[float | None, tyro.conf.arg(help=f"{objective.MEANINGS[target]} (default 0).")], None)
    for target in objective.TARGETS], frozen=True)
"""One flag per objective weight (``objective.TERMS``) and behaviour target (``objective.TARGETS``), None keeping
the preset's."""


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


PRESET_HELP = "Named objective weights: the paper's settings, and walk (straight, upright, steady gaits). " + "; ".join(
    f"{name}: {', '.join(models.presets(name))} (default {models.default_preset(name)})" for name in models.NAMES) + "."


@dataclasses.dataclass(frozen=True)
class Anneal(RunSpec):
    """Anneal (or optimise) a population of spiders and write a run directory (summary.json, best controls, histories)."""

    preset: Annotated[str | None, tyro.conf.arg(help=PRESET_HELP)] = None
    weights: Annotated[WeightFlags, tyro.conf.arg(name="")] = WeightFlags()
    annealer: Literal[tuple(ANNEALERS)] = "default"
    """sa: the annealer's settings: the measured best (population annealing with population moves, docs/baselines.md),
    the former default (per-chain: the paper's cooling per chain, with population moves and Boltzmann resampling) or
    the paper's (Gaussian steps on 5% of the values, each chain on its own); annealing flags given beside it change
    them."""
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
    chains_per_setting: int | None = None
    """Chains of every setting, replacing the config's (a smaller sweep for a CPU)."""
    iterations: int | None = None
    """Iterations of every chain, replacing the config's."""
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
class Repertoire:
    """Build a repertoire of gaits: one population per condition over a grid of target turn rates and speeds, every
    cell's gait validated (a TOML config: spider_mjx/repertoire.py documents the format)."""

    config: tyro.conf.Positional[Path]
    """TOML repertoire config (experiments/repertoire_*.toml are ours)."""
    out: Path = Path("runs/repertoire")
    """Repertoire directory: one run directory per condition, and repertoire.npz, .json, .md, .png, .rrd (finished
    conditions are kept, and an interrupted one resumed, when the same repertoire is built into it again)."""
    overwrite: bool = False
    """Start again in a directory that holds another repertoire (or this one), removing what it holds."""
    smoke: bool = False
    """Shrink the repertoire to seconds for tests (population.SMOKE: 2 chains per cell, 4 iterations, 0.3 s
    rollouts, 0.5 s validations)."""
    simulator: Annotated[SimulatorFlag, tyro.conf.arg(name="")] = SimulatorFlag()
    chains_per_cell: int | None = None
    """Chains of every cell, replacing the config's."""
    iterations: int | None = None
    """Iterations of every condition's run, replacing the config's (a smaller repertoire within a device's time)."""
    progress: bool = RunOptions.progress
    """Show a progress bar for every condition's run."""


@dataclasses.dataclass(frozen=True)
class Steer:
    """Steer a repertoire's spider along a path: at every period boundary a state machine picks the gait whose
    measured turn rate and speed best pursue the path (spider_mjx/steering.py)."""

    repertoire: tyro.conf.Positional[Path]
    """Directory of a finished `spider-mjx repertoire`."""
    steering: Annotated[SteerConfig, tyro.conf.arg(name="")]
    out: Path = Path("runs/steer")
    """Where steer.json, path.png, timeline.png and steer.rrd go (refused if not empty, unless --overwrite)."""
    overwrite: bool = False
    """Allow writing into an existing, non-empty directory."""
    condition: Annotated[ModelSettings, tyro.conf.arg(name="")] = ModelSettings()
    """The condition steered in (--terrain, --disabled-legs, --leg-loss, ...): the repertoire's condition with these
    settings (none given: the model's own)."""
    simulator: Annotated[SimulatorFlag, tyro.conf.arg(name="")] = SimulatorFlag()
    video: Annotated[finished.VideoRequest, tyro.conf.arg(name="")] = finished.VideoRequest()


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
    function_methods: tuple[str, ...] = function_benchmark.METHODS
    """The methods of the functions group, by their labels (default: all of them; BIPOP-CMA-ES takes about 8 minutes
    a row on 2 CPU cores)."""
    levers: Annotated[RigidLevers, tyro.conf.arg(name="")] = RigidLevers()
    """The rigid spider's physics in the rigid and warp rows and their peers (default: the MJCF's)."""


@dataclasses.dataclass(frozen=True)
class Reproduce:
    """Run every documented experiment (the catalogue's entries) at one scale into one directory, entry by entry:
    run again, it goes on where it stopped (spider_mjx/reproduce.py); OUT/summary.md says what ran where."""

    scale: Literal["cpu", "gpu"] = "cpu"
    """The sizes: cpu (2 cores, an hour in all) or gpu (one GPU, in calls of minutes: each goes on from the last)."""
    only: tuple[str, ...] = ()
    """The entries to run (default: all of them, in the catalogue's order)."""
    out: Path = Path("runs/reproduce")
    """One directory per entry, and reproduce.json (the state) and summary.md; refused if it holds another scale or
    the results of other code, unless --overwrite."""
    overwrite: bool = False
    """Start again in a directory that holds another scale or other code's results, removing what it holds."""
    catalogue: Path = Path("experiments/reproduce.toml")
    """The entries and their commands at each scale."""
    entries: bool = False
    """Print the entries and their commands at --scale, and run nothing."""


COMMANDS = {"anneal": Anneal, "sweep": Sweep, "study": Study, "repertoire": Repertoire, "steer": Steer,
            "replay": Replay, "bench": Bench, "reproduce": Reproduce}
"""Every subcommand and its flags."""
SUBCOMMANDS = tuple(COMMANDS)
Command = Union[tuple(Annotated[flags, tyro.conf.subcommand(name)] for name, flags in COMMANDS.items())]
