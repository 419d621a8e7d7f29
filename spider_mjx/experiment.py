"""One run, from start to finish, into its run directory: the library call behind ``anneal`` and ``sweep``.

A :class:`Run` is the run's lifecycle, in three stages:

* :meth:`Run.start` (a new population into an empty directory: ``config.json`` and a first
  checkpoint) or :meth:`Run.resume` (the population and last checkpoint of an interrupted run, its directory
  locked against a second process);
* :meth:`Run.optimise`: the host loop (``spider_mjx.host_loop``: the optimizer's chunks on the device, a checkpoint
  every ``checkpoint_every`` chunks, live Rerun series, and Ctrl-C, which stops after the running chunk and saves
  its state, raising ``host_loop.RunInterrupted``);
* :meth:`Run.finish`: the results (``spider_mjx.results``: the validated best chains, every result file, then
  ``summary.json``, and the printed summary), the lock given up.

:func:`run` and :func:`resume` do all three (``spider_mjx.finished`` replays, validates and warm-starts from a finished
run). The command line, sweeps, experiments and tests all call these.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import jax
import numpy as np

from spider_mjx import batching, driver, files, objective, optimizers, results, runs, sharding, validation
from spider_mjx.host_loop import HostLoop, stacked
from spider_mjx.models.contract import TERM_NAMES
from spider_mjx.population import Population, from_run_dir

Rerun = Literal["save", "spawn", "off"]
"""Where a run's Rerun recording goes: saved into the run directory, streamed to a spawned viewer, or nowhere."""


@dataclasses.dataclass(frozen=True)
class RunOptions(validation.ValidationConfig):
    """How a run is carried out, reported and its best gaits validated (none of it changes what the chains compute;
    the validation settings are ``validation.ValidationConfig``'s)."""

    progress: bool = True
    """Show a progress bar."""
    checkpoint_every: int = 4
    """Chunks between checkpoints of the full optimizer state (resume with `spider-mjx anneal --resume DIR`)."""
    rerun: Rerun = "save"
    """Rerun recording: saved into the run directory, streamed to a spawned viewer, or none."""
    replays: int = 3
    """Best chains replayed in 3-D in the recording."""
    rerun_chains: int = 64
    """Chains whose time series go into the recording (the first ones)."""
    top: int = 5
    """Chains listed in the printed table."""
    micro_batch: int = 0
    """Candidates each device simulates at a time, of the chains it evaluates (0: all of them, split automatically
    if they would not fit). Given, a rigid MJX run has the same bits on any device count whose share it divides."""

    def __post_init__(self):
        super().__post_init__()
        if self.checkpoint_every <= 0 or self.replays < 0 or self.rerun_chains < 0 or self.top <= 0:
            raise ValueError("`checkpoint_every` and `top` must be positive; `replays` and `rerun_chains` >= 0.")
        if self.micro_batch < 0:
            raise ValueError("`micro_batch` must be >= 0 (0 chooses automatically).")

    @property
    def validation(self) -> validation.ValidationConfig:
        return validation.ValidationConfig(**{f.name: getattr(self, f.name)
                                              for f in dataclasses.fields(validation.ValidationConfig)})


INITIAL_CONTROLS = "initial_controls.npz"
"""A warm-started run's start: the searched vectors of every chain (``searched``)."""


def check_micro_batch(micro_batch: int | None, chains: int) -> None:
    share, devices = sharding.device_share(chains), jax.device_count()
    if micro_batch and share % micro_batch:
        each = f" each of the {devices} devices evaluates" if devices > 1 else ""
        raise ValueError(f"`micro_batch` {micro_batch} does not divide the {share} chains{each}.")


class Run:
    """One run directory: its population, and its host loop (the optimizer's state so far and its history rows)."""

    def __init__(self, population: Population, out: Path, options: RunOptions, state, history: dict,
                 report: Callable[[str], None] = print):
        self.population, self.out, self.options, self.report = population, Path(out), options, report
        model, chains = population.model, population.chains
        key_controls, key = jax.random.split(jax.random.key(population.seed))
        x0 = jax.numpy.asarray(population.first_vectors(key_controls))
        micro_batch = options.micro_batch or batching.auto_micro_batch(model.terms, model.control_shape, chains)
        check_micro_batch(micro_batch, chains)
        energy_fn = objective.energy_function(model, micro_batch or None, population.search_space)
        if state is None:
            if population.initial is not None:
                files.atomic_write_npz(self.out / INITIAL_CONTROLS, searched=population.initial)
            files.atomic_write_json(self.out / "config.json", population.resolved())
            report("compiling and evaluating the initial population ...")
            state = optimizers.module(population.optimizer).init(energy_fn, x0, key=key, config=population.config,
                                                                 chain_params=population.chain_weights)
            runs.save_checkpoint(self.out, state, {}, population.optimizer)
        elapsed = float(np.asarray(history["elapsed_s"][-1])[0]) if "elapsed_s" in history else 0.0
        self.loop = HostLoop(population, self.out, options, energy_fn, x0, key, micro_batch, state,
                             {k: list(v) for k, v in history.items()}, report, elapsed_before_s=elapsed)

    @classmethod
    def start(cls, population: Population, out: Path, options: RunOptions = RunOptions(), overwrite: bool = False,
              report: Callable[[str], None] = print) -> "Run":
        """A new run directory (refused if ``out`` is not empty, unless ``overwrite``) with the initial state.

        A run that cannot start (a setting refused, an evaluation that fails) leaves nothing behind:
        a directory it created is removed again, and in one that existed the files it wrote.
        """
        check_micro_batch(options.micro_batch, population.chains)
        population.check()
        options.validation.check(population.model, population.chains_per_setting)
        existed = Path(out).exists()
        out = runs.prepare(out, overwrite, report)
        try:
            return cls(population, out, options, None, {}, report)
        except Exception:
            runs.release(out)
            if not existed:
                shutil.rmtree(out, ignore_errors=True)
            else:
                for name in ("config.json", runs.CHECKPOINT, INITIAL_CONTROLS):
                    (out / name).unlink(missing_ok=True)
            raise

    @classmethod
    def resume(cls, out: Path, options: RunOptions = RunOptions(), report: Callable[[str], None] = print) -> "Run":
        """The run in ``out`` from its newest readable checkpoint."""
        out = Path(out)
        if not (out / "config.json").is_file():
            raise FileNotFoundError(f"{out / 'config.json'} does not exist; is {out} a run directory?")
        population = from_run_dir(out)
        if population.init_from is not None:
            population.initial = np.load(out / INITIAL_CONTROLS)["searched"]
        population.check()  # this process's devices may not be the ones it started on
        options.validation.check(population.model, population.chains_per_setting)
        runs.lock(out, report)  # before anything of a process that may still write here is touched
        unfinished = runs.remove_unfinished_writes(out)
        if unfinished:
            report(f"removed {len(unfinished)} unfinished write(s) of a stopped process: {', '.join(unfinished)}")
        if not runs.has_checkpoint(out):
            # Stopped before its first checkpoint: config.json holds everything, the seed included.
            report(f"{out} has no checkpoint yet: starting its run from the beginning")
            return cls(population, out, options, None, {}, report)
        state, history, used = runs.load_checkpoint(out, report)
        check_resumable(out, state)
        report(f"resuming {out} from {used.name} at iteration {int(state.iteration)} of {population.config.iterations}")
        return cls(population, out, options, state, history, report)

    @property
    def state(self):
        """The optimizer's state after the last chunk."""
        return self.loop.state

    @property
    def elapsed_s(self) -> float:
        """Seconds of optimisation over every session so far."""
        return self.loop.elapsed_before_s + self.loop.wall_time_s

    @property
    def finished(self) -> bool:
        """Whether every iteration is done and the results are written."""
        done = int(self.state.iteration) >= self.population.config.iterations
        return done and (self.out / "summary.json").is_file()

    def optimise(self, on_chunk: Callable[[object, float], None] | None = None,
                 until: int | None = None) -> driver.Result:
        """Every remaining iteration (or those up to iteration ``until``; a later call goes on from there),
        checkpointing as it goes; Ctrl-C raises RunInterrupted after saving.

        ``on_chunk(state, elapsed_s)`` runs after every chunk with the optimizer's state (read what is needed at
        once: the next chunk takes its buffers) and the seconds of optimisation so far.
        """
        return self.loop.optimise(on_chunk, until)

    def finish(self, result: driver.Result) -> dict:
        """Write every result file and ``summary.json`` (last), print the best chains; returns the summary."""
        loop = self.loop
        session = results.Session(loop.elapsed_before_s, loop.wall_time_s, loop.evaluations_before)
        return results.finish(self.population, result, self.out, self.options, session, stacked(loop.history),
                              loop.logged, loop.live, self.report)

    def complete(self, on_chunk: Callable[[object, float], None] | None = None) -> dict:
        """Optimise what is left (``on_chunk`` as for ``optimise``), then finish; returns the summary. The lock is
        given up however it ends (the results written, an interrupt, a failed write), so that this process, or
        another, can replay, resume or study the directory."""
        try:
            return self.finish(self.optimise(on_chunk))
        finally:
            runs.release(self.out)


def check_resumable(out: Path, state) -> None:
    """Refuse, in one sentence, a checkpoint of an earlier spider_mjx whose objective or optimizer state differed."""
    missing = [name for name, value in state._asdict().items() if isinstance(value, dict) and not value]
    if set(state.best_aux) != set(TERM_NAMES) or missing:
        what = "objective had other terms" if set(state.best_aux) != set(TERM_NAMES) else \
            f"optimizer state had no {missing[0]}"
        raise ValueError(f"{out} was made by an earlier spider_mjx whose {what}: it can be replayed and validated "
                         f"(`validate`), not resumed.")


def run(population: Population, out: Path, options: RunOptions = RunOptions(), overwrite: bool = False,
        report: Callable[[str], None] = print) -> dict:
    """Optimise ``population`` into the run directory ``out``: every stage; returns the summary."""
    return Run.start(population, out, options, overwrite, report).complete()


def resume(out: Path, options: RunOptions = RunOptions(), report: Callable[[str], None] = print) -> dict:
    """Continue the interrupted run in ``out`` to its end; returns the summary.

    A finished run is left as it is (its summary is returned): there is nothing to continue.
    """
    run = Run.resume(out, options, report)
    if run.finished:
        report(f"{out} is finished (iteration {int(run.state.iteration)} of {run.population.config.iterations}): "
               "nothing to do; its results stand")
        runs.release(out)
        return json.loads((Path(out) / "summary.json").read_text())
    return run.complete()
