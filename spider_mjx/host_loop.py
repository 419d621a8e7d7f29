"""A run's host loop: the optimizer's chunks on the device, with progress, live Rerun series, checkpoints and Ctrl-C.

:class:`HostLoop` holds what the host keeps of a run between chunks (the optimizer's state, the history rows, the
seconds of optimisation so far) and runs ``driver.run`` over it: after every chunk it records the chunk's series,
checkpoints every ``checkpoint_every`` chunks, streams the series to a spawned viewer, and on Ctrl-C saves the
state after the running chunk and raises :class:`RunInterrupted`. ``experiment.Run`` starts, resumes and finishes
the run around it.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import jax
import numpy as np

from spider_mjx import driver, optimizers, runs, sharding
from spider_mjx.population import Population
from spider_mjx.viz import recording


class LoopOptions(Protocol):
    """What the loop reads of a run's options (``experiment.RunOptions``)."""

    progress: bool
    checkpoint_every: int
    rerun: str
    rerun_chains: int


class RunInterrupted(Exception):
    """Ctrl-C stopped a run; the message says which checkpoint is kept, ``run_dir`` which run resumes from it."""

    def __init__(self, message: str, run_dir: Path):
        super().__init__(message)
        self.run_dir = Path(run_dir)


def stacked(history: dict) -> dict:
    """History rows (lists of per-chain arrays) as arrays, one row per chunk."""
    return {k: np.stack(v) for k, v in history.items()}


@dataclasses.dataclass
class HostLoop:
    """One run's optimisation on the host: its optimizer's state, history rows and timings."""

    population: Population
    out: Path
    options: LoopOptions
    energy_fn: Callable
    x0: Any
    key: Any
    micro_batch: int
    state: Any
    history: dict
    """Per-chain series, one list entry per chunk (``stacked`` makes arrays of them)."""
    report: Callable[[str], None] = print
    elapsed_before_s: float = 0.0
    """Seconds of optimisation in earlier sessions, up to the checkpoint resumed from."""
    wall_time_s: float = 0.0
    """Seconds of optimisation in this session."""
    evaluations_before: int | None = None
    """Evaluations of the state this session started from."""
    live: Any = None
    """A spawned Rerun viewer, while the loop streams to it."""

    @property
    def method(self) -> optimizers.Optimizer:
        return optimizers.module(self.population.optimizer)

    @property
    def logged(self) -> list[int]:
        """The chains whose series go into the recording."""
        return list(range(min(self.options.rerun_chains, self.population.chains)))

    def checkpoint(self, state) -> None:
        runs.save_checkpoint(self.out, state, stacked(self.history), self.population.optimizer)

    def announce(self, iterations: int) -> None:
        """What the loop is about to do, in one line, and the spawned viewer's chain labels."""
        population, series = self.population, self.method.SERIES
        model, chains = population.model, population.chains
        where = f"{model.backend} backend" if hasattr(model, "backend") else jax.devices()[0].platform
        split = (f", {self.micro_batch} candidates at a time" + (" per device" if jax.device_count() > 1 else "")
                 if self.micro_batch and self.micro_batch < sharding.device_share(chains) else "")
        self.report(f"{optimizers.verb(population.optimizer)} {chains} chains of the {model.name} spider for "
                    f"{iterations} iterations on {where}{split}")
        self.live = recording.open_recording("spawn", None, series) if self.options.rerun == "spawn" else None
        if self.live is not None:
            recording.label_chains(self.live, self.logged, [population.chain_labels[i] for i in self.logged], series)

    def optimise(self, on_chunk: Callable[[object, float], None] | None = None,
                 until: int | None = None) -> driver.Result:
        """Every remaining iteration (or those up to iteration ``until``), checkpointing as it goes; Ctrl-C raises
        RunInterrupted after saving. ``on_chunk(state, elapsed_s)`` runs after every chunk (``experiment.Run``)."""
        population = self.population
        iterations = population.config.iterations if until is None else min(until, population.config.iterations)
        self.announce(iterations)
        last = {"state": self.state, "chunks": 0}

        def after_chunk(new_state, summary):
            for name, value in summary.items():
                self.history.setdefault(name, []).append(np.asarray(value))
            elapsed = self.elapsed_before_s + self.wall_time_s + time.perf_counter() - started
            self.history.setdefault("elapsed_s", []).append(np.full(population.chains, elapsed, np.float64))
            last["state"], last["chunks"] = new_state, last["chunks"] + 1
            if on_chunk is not None:
                on_chunk(new_state, elapsed)
            if last["chunks"] % self.options.checkpoint_every == 0:
                self.checkpoint(new_state)
            if self.live is not None:
                recording.log_chain_history(self.live, {k: np.asarray(v)[None] for k, v in summary.items()},
                                            self.logged, self.method.SERIES)

        if self.evaluations_before is None:  # the run donates the state
            self.evaluations_before = int(np.sum(np.asarray(self.state.evaluations)))
        if int(self.state.iteration) < iterations:
            self.report("compiling the optimizer's chunk (the first one waits for it) ...")
        started = time.perf_counter()
        config = dataclasses.replace(population.config, iterations=iterations)
        try:
            result = driver.run(self.method, self.energy_fn, self.x0, key=self.key, config=config,
                                chain_params=population.chain_weights, state=self.state, callback=after_chunk,
                                progress=self.options.progress and jax.process_index() == 0)
        except KeyboardInterrupt:
            raise self.interrupted(last["state"]) from None
        self.checkpoint(result.state)
        self.wall_time_s += time.perf_counter() - started
        self.state = result.state
        return result

    def interrupted(self, state) -> RunInterrupted:
        """What Ctrl-C leaves: the state after the last chunk saved, unless it stopped inside a chunk (whose input
        state was donated to it: the last periodic checkpoint stays)."""
        if any(leaf.is_deleted() for leaf in jax.tree.leaves(state) if isinstance(leaf, jax.Array)):
            return RunInterrupted(f"interrupted inside a chunk; the last periodic checkpoint (`checkpoint_every` "
                                  f"{self.options.checkpoint_every}) is kept", self.out)
        self.checkpoint(state)
        return RunInterrupted(f"interrupted at iteration {int(state.iteration)}; the checkpoint is saved", self.out)
