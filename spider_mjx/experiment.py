"""One run, from start to finish, into its run directory: the library call behind ``anneal`` and ``sweep``.

A :class:`Run` goes through three stages, each a method:

* :meth:`Run.start` (a new population into an empty directory: ``config.json`` and a first
  checkpoint) or :meth:`Run.resume` (the population and last checkpoint of an interrupted run);
* :meth:`Run.optimise`: the optimizer's chunks on the device, a checkpoint every
  ``checkpoint_every`` chunks, live Rerun series, and Ctrl-C (the first press stops after the
  running chunk and saves its state, raising :class:`RunInterrupted`);
* :meth:`Run.finish`: the validation of the best chains of each objective setting over a longer
  window and from perturbed starts (``spider_mjx.validation``), every result file (best controls,
  histories, the sweep table of a sweep, the Rerun recording with the validated replays), then
  ``summary.json``, and the summary as a printed table.

:func:`run` and :func:`resume` do all three (``spider_mjx.finished`` replays, validates and warm-starts from a finished
run). The command line, sweeps, experiments and tests all call these.
"""

from __future__ import annotations

import dataclasses
import json
import platform
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import jax
import mujoco
import numpy as np

import spider_mjx
from spider_mjx import batching, driver, files, objective, optimizers, runs, sharding, sweep, validation
from spider_mjx.models import SpiderModel
from spider_mjx.models.contract import TERM_NAMES
from spider_mjx.population import Population, from_run_dir
from spider_mjx.tables import Column, format_table
from spider_mjx.viz import recording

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
    "lowest_up": "",
    "fallen": "",
    "steadiness": "m",
    "righting_time": "s",
    "upright_after": "",
    "highest_up": "",
    "turn_rate": "rad/s",
    "path_speed": "m/s",
}
SUMMARY_COLUMNS = (Column("chain", "chain", "{:d}"), Column("E", "E"), Column("energy_J", "Em (J)"),
                   Column("forward_velocity_m_per_s", "vx (m/s)", "{:.4f}"),
                   Column("speed_body_lengths_per_s", "BL/s", "{:.3f}"), Column("smoothness", "Eu", "{:.3g}"),
                   Column("lateral_drift_m", "y (m)", "{:.4f}"), Column("height_mean_m", "height (m)", "{:.4f}"))
VALIDATED_COLUMNS = (Column("validated_speed", "valid. BL/s", "{:.3f}"),
                     Column("validated_turn", "valid. turn (rad)", "{:.2f}"),
                     Column("validated_drift", "valid. y (m)", "{:.3f}"), Column("validated_upright", "upright"),
                     Column("validated_straight", "straight"), Column("validated_worst", "worst BL/s", "{:.3f}"),
                     Column("validated_gait", "gait"), Column("validated_flight", "flight", "{:.1%}"),
                     Column("validated_duty", "duty", "{:.2f}"))
"""The cells of ``validated_cells`` in the printed tables."""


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


class RunInterrupted(Exception):
    """Ctrl-C stopped a run; the message says which checkpoint is kept, ``run_dir`` which run resumes from it."""

    def __init__(self, message: str, run_dir: Path):
        super().__init__(message)
        self.run_dir = Path(run_dir)


def check_micro_batch(micro_batch: int | None, chains: int) -> None:
    share, devices = sharding.device_share(chains), jax.device_count()
    if micro_batch and share % micro_batch:
        each = f" each of the {devices} devices evaluates" if devices > 1 else ""
        raise ValueError(f"`micro_batch` {micro_batch} does not divide the {share} chains{each}.")


def validated_cells(row: dict) -> dict:
    """A validated chain's cells of the printed summary table."""
    return {"validated_speed": row["speed_body_lengths_per_s"], "validated_turn": row["heading_change_rad"],
            "validated_drift": row["lateral_drift_m"], "validated_upright": "yes" if row["upright"] else "no",
            "validated_straight": "yes" if row["straight"] else "no",
            "validated_worst": row["worst"]["speed_body_lengths_per_s"], "validated_gait": row["gait"],
            "validated_flight": row["flight_fraction"], "validated_duty": row["duty_factor"]}


def validate_best(population: Population, best_energy, controls, config: validation.ValidationConfig,
                  report: Callable[[str], None], scored_speed=None) -> dict | None:
    """``validation.validate`` of the lowest-energy chains of each setting (``controls``: every chain's table);
    None when ``config`` validates none."""
    count = config.count(population.chains_per_setting)
    if not count:
        return None
    chains = validation.best_chains(best_energy, population.setting_chains(), count)
    where = " and from perturbed starts" if config.validate_perturbed else ""
    report(f"validating chains {', '.join(map(str, chains))} (the best {count} of each setting) over "
           f"{config.validate_s:g} s{where} ...")
    scored = None if scored_speed is None else np.asarray(scored_speed)[chains]
    return validation.validate(population.model, controls[chains], chains,
                               [population.chain_labels[c] for c in chains], config, scored)


def term_row(terms: dict, i: int, body_length_m: float) -> dict:
    """One chain's terms, keyed with units, plus speed in body lengths per second."""
    row = {}
    for name, unit in TERM_UNITS.items():
        if name in terms:
            row[f"{name}_{unit.replace('/', '_per_')}" if unit else name] = float(np.asarray(terms[name])[i])
    row["speed_body_lengths_per_s"] = row["forward_velocity_m_per_s"] / body_length_m
    return row


def versions() -> dict:
    return {"spider_mjx": spider_mjx.__version__, "jax": jax.__version__, "mujoco": mujoco.__version__,
            "python": platform.python_version()}


def stacked(history: dict) -> dict:
    return {k: np.stack(v) for k, v in history.items()}


def write_recording(path: Path, model: SpiderModel, history, logged, labels, tables, replayed,
                    series: tuple[str, ...] = (), seconds: float | None = None) -> None:
    """Chain series (the optimizer's ``series`` of ``history``) and replays (``seconds`` long, default the scored
    window) into an .rrd, written beside the target and moved into place."""
    def fill(rec):
        recording.label_chains(rec, logged, labels, series)
        if history:
            recording.log_chain_history(rec, history, logged, series)
        recording.log_replays(rec, model, tables, replayed, seconds)

    recording.write_file(path, fill, series)


class Run:
    """One run directory: its population, the optimizer's state so far and its history rows."""

    def __init__(self, population: Population, out: Path, options: RunOptions, state, history: dict,
                 report: Callable[[str], None] = print):
        self.population, self.out, self.options, self.report = population, Path(out), options, report
        self.method = optimizers.module(population.optimizer)
        model, chains = population.model, population.chains
        key_controls, self.key = jax.random.split(jax.random.key(population.seed))
        self.space = population.search_space
        warm = population.initial is not None
        self.x0 = jax.numpy.asarray(population.first_vectors(key_controls))
        self.micro_batch = options.micro_batch or batching.auto_micro_batch(model.terms, model.control_shape, chains)
        check_micro_batch(self.micro_batch, chains)
        self.energy_fn = objective.energy_function(model, self.micro_batch or None, self.space)
        if len(jax.devices()) > 1:
            sharding.check_divisible(chains, sharding.chain_mesh())  # before anything compiles
        if state is None:
            if warm:
                files.atomic_write_npz(self.out / INITIAL_CONTROLS, searched=population.initial)
            files.atomic_write_json(self.out / "config.json", population.resolved())
            report("compiling and evaluating the initial population ...")
            state = self.method.init(self.energy_fn, self.x0, key=self.key, config=population.config,
                                     chain_params=population.chain_weights)
            runs.save_checkpoint(self.out, state, {}, population.optimizer)
        self.state = state
        self.history = {k: list(v) for k, v in history.items()}
        # Seconds of optimisation in earlier sessions, up to the checkpoint resumed from.
        self.elapsed_before_s = float(np.asarray(self.history["elapsed_s"][-1])[0]) if "elapsed_s" in history else 0.0
        self.live = None  # a spawned Rerun viewer, while optimise streams to it
        self.wall_time_s = 0.0  # seconds of optimisation in this session
        self.evaluations_before = None  # evaluations of the state this session started from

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
        missing = [name for name, value in state._asdict().items() if isinstance(value, dict) and not value]
        if set(state.best_aux) != set(TERM_NAMES) or missing:
            what = "objective had other terms" if set(state.best_aux) != set(TERM_NAMES) else \
                f"optimizer state had no {missing[0]}"
            raise ValueError(f"{out} was made by an earlier spider_mjx whose {what}: it can be replayed and validated "
                             f"(`validate`), not resumed.")
        report(f"resuming {out} from {used.name} at iteration {int(state.iteration)} of {population.config.iterations}")
        return cls(population, out, options, state, history, report)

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
        population, options, out = self.population, self.options, self.out
        iterations = population.config.iterations if until is None else min(until, population.config.iterations)
        model, chains, series = population.model, population.chains, self.method.SERIES
        where = f"{model.backend} backend" if hasattr(model, "backend") else jax.devices()[0].platform
        split = (f", {self.micro_batch} candidates at a time" + (" per device" if jax.device_count() > 1 else "")
                 if self.micro_batch and self.micro_batch < sharding.device_share(chains) else "")
        verb = "annealing" if population.optimizer == "sa" else f"optimising ({population.optimizer})"
        self.report(f"{verb} {chains} chains of the {model.name} spider for {iterations} iterations on {where}{split}")
        live = self.live = recording.open_recording("spawn", None, series) if options.rerun == "spawn" else None
        if live is not None:
            recording.label_chains(live, self.logged, self.logged_labels, series)
        last = {"state": self.state, "chunks": 0}

        def after_chunk(new_state, summary):
            for name, value in summary.items():
                self.history.setdefault(name, []).append(np.asarray(value))
            elapsed = self.elapsed_before_s + self.wall_time_s + time.perf_counter() - started
            self.history.setdefault("elapsed_s", []).append(np.full(chains, elapsed, np.float64))
            last["state"], last["chunks"] = new_state, last["chunks"] + 1
            if on_chunk is not None:
                on_chunk(new_state, elapsed)
            if last["chunks"] % options.checkpoint_every == 0:
                runs.save_checkpoint(out, new_state, stacked(self.history), population.optimizer)
            if live is not None:
                recording.log_chain_history(live, {k: np.asarray(v)[None] for k, v in summary.items()}, self.logged,
                                            series)

        if self.evaluations_before is None:  # the run donates the state
            self.evaluations_before = int(np.sum(np.asarray(self.state.evaluations)))
        if int(self.state.iteration) < iterations:
            self.report("compiling the optimizer's chunk (the first one waits for it) ...")
        started = time.perf_counter()
        config = dataclasses.replace(population.config, iterations=iterations)
        try:
            result = driver.run(self.method, self.energy_fn, self.x0, key=self.key, config=config,
                                chain_params=population.chain_weights, state=self.state, callback=after_chunk,
                                progress=options.progress and jax.process_index() == 0)
        except KeyboardInterrupt:
            if any(leaf.is_deleted() for leaf in jax.tree.leaves(last["state"]) if isinstance(leaf, jax.Array)):
                # Stopped inside a chunk, whose input state was donated to it: the checkpoint on disk stays.
                raise RunInterrupted(f"interrupted inside a chunk; the last periodic checkpoint (`checkpoint_every` "
                                     f"{options.checkpoint_every}) is kept", out) from None
            runs.save_checkpoint(out, last["state"], stacked(self.history), population.optimizer)
            raise RunInterrupted(f"interrupted at iteration {int(last['state'].iteration)}; the checkpoint is saved",
                                 out) from None
        runs.save_checkpoint(out, result.state, stacked(self.history), population.optimizer)
        self.wall_time_s += time.perf_counter() - started
        self.state = result.state
        return result

    @property
    def logged(self) -> list[int]:
        """The chains whose series go into the recording."""
        return list(range(min(self.options.rerun_chains, self.population.chains)))

    @property
    def logged_labels(self) -> list[str]:
        return [self.population.chain_labels[i] for i in self.logged]

    def finish(self, result: driver.Result) -> dict:
        """Write every result file and ``summary.json`` (last), print the best chains; returns the summary."""
        population, options, out = self.population, self.options, self.out
        model, config, chains = population.model, population.config, population.chains
        chain_weights, history = population.chain_weights, stacked(self.history)
        best_energy = np.asarray(result.best_energy)
        order = np.argsort(best_energy)
        best = int(order[0])
        terms = jax.device_get(result.best_aux)
        rows = [{"chain": int(i), "E": float(best_energy[i]), **term_row(terms, i, model.body_length_m)} for i in order]
        searched = np.asarray(result.best_x)
        controls_out = np.asarray(self.space.render(searched, np)).reshape((chains,) + model.control_shape)
        validated = validate_best(population, best_energy, controls_out, options.validation, self.report,
                                  np.asarray(terms["forward_velocity"]) / model.body_length_m)
        by_chain = {r["chain"]: r for r in validated["chains"]} if validated else {}
        for row in rows:
            if row["chain"] in by_chain:
                row.update(validated_cells(by_chain[row["chain"]]))
        summary = {
            "command": population.command,
            "model": model.name,
            "optimizer": population.optimizer,
            "controls": population.controls,
            "best_chain": best,
            "best_label": population.chain_labels[best],
            "best_energy": float(best_energy[best]),
            "evaluations": result.evaluations,
            "forward_velocity_m_per_s": rows[0]["forward_velocity_m_per_s"],
            "speed_body_lengths_per_s": rows[0]["speed_body_lengths_per_s"],
            "best_terms": rows[0],
            "weights_of_best": dict(zip(objective.COLUMNS, map(float, chain_weights[best]))),
            "term_scales": model.term_scales,
            "body_length_m": model.body_length_m,
            "chains": chains,
            "iterations": config.iterations,
            "seed": population.seed,
            "wall_time_s": self.elapsed_before_s + self.wall_time_s,
            "wall_time_this_session_s": self.wall_time_s,
            "evaluations_per_s": (result.evaluations - self.evaluations_before) / self.wall_time_s,
            "restarts": int(np.sum(np.asarray(result.state.restarts))) if population.optimizer == "sa" else 0,
            "device": str(jax.devices()[0]),
            "versions": versions(),
        }
        if "families" in history:  # an optimizer that counts them (the annealer): each setting's at the last chunk
            summary["families"] = [int(history["families"][-1][chains[0]]) for chains in population.setting_chains()]
        if validated:
            summary["validation"] = validated
        coefficients = {} if self.space.searches_table else {"coefficients": searched}
        files.atomic_write_npz(out / "best_controls.npz", controls=controls_out, best_energy=best_energy,
                              weights=chain_weights, **coefficients)
        files.atomic_write_npz(out / "history.npz", **history)
        if population.sweep is not None:
            table = sweep.settings_table(population, result, controls_out, validated["chains"] if validated else [])
            files.atomic_write_csv(out / "sweep.csv", table)
            summary["settings"] = len(table)
            self.report(sweep.format_settings(table))
        # The validated best chain first, then the lowest energies; replayed for the validation's seconds.
        first = [validated["best_chain"]] if validated else []
        replayed = list(dict.fromkeys(first + [int(i) for i in order]))[: options.replays]
        seconds = validated["seconds"] if validated else None
        series = self.method.SERIES
        if options.rerun == "save" and jax.process_index() == 0:
            write_recording(out / "recording.rrd", model, history, self.logged, self.logged_labels,
                            [controls_out[i] for i in replayed], replayed, series, seconds)
        elif self.live is not None:
            recording.log_replays(self.live, model, [controls_out[i] for i in replayed], replayed, seconds)
            self.live.flush()
        files.atomic_write_json(out / "summary.json", summary)
        self.report(format_table(rows[: options.top], SUMMARY_COLUMNS + VALIDATED_COLUMNS))
        self.report(f"best chain {best} ({summary['best_label']}): E = {summary['best_energy']:.4g}, forward "
                    f"{summary['forward_velocity_m_per_s']:.4f} m/s ({summary['speed_body_lengths_per_s']:.3f} body "
                    f"lengths/s); {result.evaluations} evaluations, {self.wall_time_s:.1f} s this session; wrote {out}")
        if "families" in summary:
            self.report(families_sentence(summary["families"], population.chains_per_setting,
                                          population.setting_chains(), population.chain_labels))
        if validated:
            self.report(validation_sentence(validated))
        return summary

    def complete(self, on_chunk: Callable[[object, float], None] | None = None) -> dict:
        """Optimise what is left (``on_chunk`` as for ``optimise``), then finish; returns the summary. The lock is
        given up however it ends (the results written, an interrupt, a failed write), so that this process, or
        another, can replay, resume or study the directory."""
        try:
            return self.finish(self.optimise(on_chunk))
        finally:
            runs.release(self.out)


COLLAPSED_SHARE = 1 / 8
"""A setting whose chains descend from at most this share of its starts has collapsed onto few families."""


def families_sentence(families: list[int], chains_per_setting: int, setting_chains, labels) -> str:
    """How many starts every setting's chains descend from, in one sentence that names the settings whose chains have
    collapsed onto few of them (``COLLAPSED_SHARE``)."""
    spread = f"{min(families)}" if min(families) == max(families) else f"{min(families)}-{max(families)}"
    whose = "the" if len(families) == 1 else "each setting's"
    sentence = f"families: {whose} {chains_per_setting} chains descend from {spread} of their starts"
    collapsed = [i for i, n in enumerate(families) if n <= max(1.0, COLLAPSED_SHARE * chains_per_setting)]
    if collapsed and chains_per_setting > 1:
        named = "" if len(families) == 1 else " in " + ", ".join(
            repr(labels[setting_chains[i][0]]) for i in collapsed[:3]) + (" and more" if len(collapsed) > 3 else "")
        sentence += (f"; collapsed{named}: chains there descend from at most {max(families[i] for i in collapsed)} "
                     "starts and search few places (more chains keep more)")
    return sentence


def validation_sentence(validated: dict) -> str:
    """The validated best chain in one sentence."""
    v = validated
    kind = "straight and upright" if v["straight"] else "upright, not straight" if v["upright"] else "not upright"
    return (f"validated over {v['seconds']:g} s: best chain {v['best_chain']} ({kind}) walks "
            f"{v['speed_body_lengths_per_s']:.3f} body lengths/s, turns {v['heading_change_rad']:.2f} rad, drifts "
            f"{v['lateral_drift_m']:.3f} m; {'walking' if v['walks'] else 'not walking'}: {v['gait']}, no foot down "
            f"{v['flight_fraction']:.1%} of the time, duty factor {v['duty_factor']:.2f}; from its worst start "
            f"{v['worst']['speed_body_lengths_per_s']:.3f} body lengths/s")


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
