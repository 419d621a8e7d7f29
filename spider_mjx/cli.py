"""``spider-mjx``: anneal spiders, sweep objective weights, replay gaits, benchmark evaluators."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path
from typing import Annotated, Literal, Union

import tyro

from spider_mjx.anneal import AnnealConfig

ModelName = Literal["pointmass", "mjx"]

# Annealing defaults of the main job: a couple of minutes on a 2-core laptop CPU.
DEFAULT_ANNEALING = AnnealConfig(iterations=300, chunk_size=25, move_fraction=0.05)


@dataclasses.dataclass(frozen=True)
class Anneal:
    """Anneal (or optimise) a population of spiders and write a run directory (summary.json, best controls, histories)."""

    model: ModelName = "pointmass"
    """Which spider: the point-mass Experiment I or the rigid-body MJX Experiment II."""
    backend: Literal["auto", "mjx", "mujoco"] = "auto"
    """Simulator of the mjx model: MJX (GPU default) or MuJoCo C on every CPU thread (CPU default)."""
    preset: str | None = None
    """Named objective weights of the paper's settings (see README); default: the model's own."""
    energy_weight: float | None = None
    """v1 (overrides the preset)."""
    velocity_weight: float | None = None
    """v2 (overrides the preset)."""
    smoothness_weight: float | None = None
    """v3 (overrides the preset)."""
    lateral_weight: float | None = None
    """v4 (overrides the preset)."""
    optimizer: Literal["sa", "cmaes", "sep-cmaes", "openes", "gradient"] = "sa"
    """Search method: the paper's simulated annealing, evosax CMA-ES / separable CMA-ES / OpenES, or Adam on
    gradients through the physics (pointmass only). Same budget: one evaluation per chain and iteration."""
    population_size: int = 16
    """cmaes, sep-cmaes, openes: chains per strategy (consecutive chains form one strategy)."""
    std_init: float = 0.25
    """cmaes, sep-cmaes, openes: initial search standard deviation, as a fraction of the control range."""
    learning_rate: float | None = None
    """gradient, openes: Adam's learning rate as a fraction of the control range (default 0.01 and 0.05)."""
    chains: int = 32
    """Independent chains (the population; one batched evaluation of every chain per iteration)."""
    seed: int = 0
    """PRNG seed of the initial controls and of the annealer."""
    out: Path = Path("runs/anneal")
    """Run directory to write (refused if it exists and is not empty, unless --overwrite)."""
    overwrite: bool = False
    """Allow writing into an existing, non-empty run directory."""
    duration_s: float | None = None
    """Scored simulated seconds per candidate (default: the model's)."""
    top: int = 5
    """Chains listed in the printed table."""
    progress: bool = True
    """Show a progress bar."""
    resume: Path | None = None
    """Continue the run in this directory from its last checkpoint (all settings come from it)."""
    checkpoint_every: int = 4
    """Chunks between checkpoints of the full annealer state."""
    rerun: Literal["save", "spawn", "off"] = "save"
    """Rerun recording: saved into the run directory, streamed to a spawned viewer, or none."""
    replays: int = 3
    """Best chains replayed in 3-D in the recording."""
    rerun_chains: int = 64
    """Chains whose time series go into the recording (the first ones)."""
    micro_batch: int = 0
    """Candidates simulated at a time (0: the whole population, split automatically if it would not fit)."""
    coordinator_address: str | None = None
    """Multi-process run: host:port of process 0 (else read from the environment, e.g. SLURM)."""
    num_processes: int | None = None
    """Multi-process run: how many processes take part."""
    process_id: int | None = None
    """Multi-process run: this process's rank (0 writes the run directory)."""
    annealing: Annotated[AnnealConfig, tyro.conf.arg(name="")] = DEFAULT_ANNEALING


@dataclasses.dataclass(frozen=True)
class Replay:
    """Re-simulate the saved best controls of a run directory and print their terms."""

    run: tyro.conf.Positional[Path]
    """Run directory written by `spider-mjx anneal`."""
    chain: int | None = None
    """Chain to replay (default: the best one)."""
    seconds: float | None = None
    """Scored seconds to simulate (default: the run's)."""
    rerun: Literal["save", "spawn", "off"] = "save"
    """Record the replay into DIR/replay.rrd, stream it to a spawned viewer, or neither."""
    mp4: Path | None = None
    """Also render the replay (settle phase included) into this H.264 video; needs PyAV (the `video` extra) and
    MuJoCo's offscreen renderer (EGL is used on a Linux machine without a display unless MUJOCO_GL is set)."""
    width: int = 640
    """Video width in pixels (even)."""
    height: int = 480
    """Video height in pixels (even)."""
    fps: int = 30
    """Video frames per simulated second (real time when played)."""


@dataclasses.dataclass(frozen=True)
class Sweep:
    """Sweep objective weights and annealing settings as one population (TOML config, see README)."""

    config: tyro.conf.Positional[Path]
    """TOML sweep config (experiments/*.toml are the paper's)."""
    out: Path = Path("runs/sweep")
    """Run directory to write (refused if it exists and is not empty, unless --overwrite)."""
    overwrite: bool = False
    """Allow writing into an existing, non-empty run directory."""
    smoke: bool = False
    """Shrink the sweep to seconds (2 chains per setting, 4 iterations, 0.2 s rollouts) for tests."""
    backend: Literal["auto", "mjx", "mujoco"] = "auto"
    """Simulator of the mjx model."""
    progress: bool = True
    """Show a progress bar."""
    checkpoint_every: int = 4
    """Chunks between checkpoints (resume with `spider-mjx anneal --resume DIR`)."""
    rerun: Literal["save", "spawn", "off"] = "save"
    """Rerun recording of the chains and the best gaits."""
    replays: int = 3
    """Best chains replayed in 3-D in the recording."""
    micro_batch: int = 0
    """Candidates simulated at a time (0: the whole population, split automatically if it would not fit)."""
    coordinator_address: str | None = None
    """Multi-process run: host:port of process 0 (else read from the environment, e.g. SLURM)."""
    num_processes: int | None = None
    """Multi-process run: how many processes take part."""
    process_id: int | None = None
    """Multi-process run: this process's rank (0 writes the run directory)."""


@dataclasses.dataclass(frozen=True)
class Bench:
    """Benchmark the evaluators and the annealer against their peers (prints a table, writes JSON)."""

    smoke: bool = False
    """Every row at a tiny size (seconds on a CPU): for tests, not for numbers."""
    out: Path | None = Path("runs/bench.json")
    """Where the JSON of every row goes (None: print only)."""
    groups: tuple[Literal["rigid", "pointmass", "annealer"], ...] = ("rigid", "pointmass", "annealer")
    """Which rows to run: the rigid spider's (mjx and its peers), the point-mass spider's, the annealer's."""


Command = Union[
    Annotated[Anneal, tyro.conf.subcommand("anneal")],
    Annotated[Sweep, tyro.conf.subcommand("sweep")],
    Annotated[Replay, tyro.conf.subcommand("replay")],
    Annotated[Bench, tyro.conf.subcommand("bench")],
]


def main(argv: list[str] | None = None) -> int:
    try:
        # Config dataclasses validate themselves while tyro builds them.
        command = tyro.cli(Command, args=argv, prog="spider-mjx", config=(tyro.conf.OmitArgPrefixes,))
    except ValueError as err:
        print(f"spider-mjx: error: {err}", file=sys.stderr)
        return 2
    if isinstance(command, Replay) and command.mp4 is not None:
        from spider_mjx.viz import video

        video.use_headless_gl()  # before anything imports mujoco
    from spider_mjx import commands

    try:
        if isinstance(command, Anneal):
            commands.anneal(command)
        elif isinstance(command, Replay):
            commands.replay(command)
        elif isinstance(command, Sweep):
            commands.sweep(command)
        elif isinstance(command, Bench):
            from spider_mjx import bench

            bench.run(command.smoke, command.out, command.groups)
    except (UserError, ValueError, FileNotFoundError) as err:
        print(f"spider-mjx: error: {err}", file=sys.stderr)
        return 2
    return 0


class UserError(Exception):
    """A problem with what the user asked for, reported as one sentence and exit status 2."""


if __name__ == "__main__":
    sys.exit(main())
