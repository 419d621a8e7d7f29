"""A finished run directory read back: its results (``finished_run``), a warm start of a new run from its best
chains (``warm_start``), the validation of its best chains (``validate_run``) and the replay of one chain
(``replay``: its terms, a Rerun recording, a video, a footfall diagram)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from spider_mjx import files, models, runs, validation
from spider_mjx.experiment import Rerun, RunOptions
from spider_mjx.results import (VALIDATED_COLUMNS, term_row, validate_best, validated_cells, validation_sentence,
                                write_recording)
from spider_mjx.population import Population, from_run_dir
from spider_mjx.tables import Column, format_table
from spider_mjx.viz import plots, recording, video


@dataclasses.dataclass(frozen=True)
class VideoRequest:
    """An mp4 of a replay: where (None: no video), and its size and frame rate."""

    mp4: Path | None = None
    """Also render the replay (settle phase included) into this H.264 video.
    Needs PyAV (the `video` extra) and MuJoCo's offscreen renderer (EGL on a Linux machine without a display)."""
    width: int = 640
    """Video width in pixels (even)."""
    height: int = 480
    """Video height in pixels (even)."""
    fps: int = 30
    """Video frames per simulated second (real time when played)."""

    def check(self) -> None:
        """One sentence for a video that cannot be written, before anything is simulated."""
        mp4 = Path(self.mp4)
        if mp4.suffix.lower() != ".mp4":
            raise ValueError(f"`mp4` must name a .mp4 file, got {mp4}.")
        if not mp4.parent.is_dir():
            raise ValueError(f"the folder of `mp4` does not exist: {mp4.parent}.")
        files.check_writable(mp4, "`mp4`")
        for name, value in (("`width`", self.width), ("`height`", self.height)):
            if not (16 <= value <= 4096 and value % 2 == 0):
                raise ValueError(f"{name} must be an even number of pixels in [16, 4096], got {value}.")
        if not 1 <= self.fps <= 240:
            raise ValueError(f"`fps` must lie in [1, 240], got {self.fps}.")
        try:
            video.check_available(self.width, self.height)
        except video.VideoUnavailable as err:
            raise ValueError(str(err)) from None


@dataclasses.dataclass(frozen=True)
class ReplayRequest:
    """What the replay of one chain of a finished run shows and writes."""

    chain: int | None = None
    """Chain to replay (default: the best one)."""
    seconds: float | None = None
    """Scored seconds to simulate (default: the run's)."""
    rerun: Rerun = RunOptions.rerun
    """Record the replay into DIR/replay.rrd, stream it to a spawned viewer, or neither."""
    video: VideoRequest = VideoRequest()
    footfall: Path | None = None
    """Also draw the chain's footfall (Hildebrand) diagram over the scored window into this PNG: when each foot is
    on the ground, with the gait class, flight share and duty factor."""


def finished_run(run_dir: Path) -> tuple[dict, np.lib.npyio.NpzFile]:
    """(config.json, best_controls.npz) of a run directory with results, or one sentence why it has none."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.json").is_file():
        raise FileNotFoundError(f"{run_dir / 'config.json'} does not exist; is {run_dir} a run directory?")
    if not (run_dir / "best_controls.npz").is_file():
        raise FileNotFoundError(f"{run_dir} has no results yet (no best_controls.npz): finish it (`resume` "
                                f"{run_dir}), then replay it.")
    saved = runs.read_npz(run_dir / "best_controls.npz", run_dir, ("controls", "best_energy"))
    controls, energy = saved["controls"], saved["best_energy"]
    if controls.ndim < 2 or energy.shape != controls.shape[:1] or not np.issubdtype(controls.dtype, np.floating):
        raise ValueError(f"{run_dir / 'best_controls.npz'} holds controls of shape {controls.shape} and energies of "
                         f"shape {energy.shape}: not one table and one energy per chain.")
    config = runs.read_json_object(run_dir / "config.json", run_dir)
    from_run_dir(run_dir, config)  # every setting of the run checked, in one sentence
    return config, saved


def in_box(population: Population, searched: np.ndarray, source: Path) -> np.ndarray:
    """``searched`` (k, dim) vectors of a warm start from ``source``, refused in one sentence unless they lie in the
    population's box."""
    low, high = population.search_space.bounds()
    if searched.shape[1] != len(low) or np.any(searched < low) or np.any(searched > high):
        raise ValueError(f"`init_from` {source}: its controls do not lie in this run's box of {population.controls}.")
    return searched


def warm_start(population: Population, run_dir: Path) -> Population:
    """``population`` with every chain starting from the best controls of the finished run in ``run_dir``: of the
    chains of the same objective setting (label) where that run has them, else of its best chain.

    Refused in one sentence when ``run_dir`` is not a finished run, or was a run of another model or searched
    other controls (``--controls``) or tables of another shape.
    """
    try:
        saved_config, saved = finished_run(run_dir)
    except FileNotFoundError as err:
        raise ValueError(f"`init_from` {run_dir}: {err}") from None
    model = population.model
    source = models.RENAMED.get(saved_config["model"], saved_config["model"])
    if source != model.name:
        raise ValueError(f"`init_from` {run_dir} is a run of the {source} spider; this run is of the {model.name} spider.")
    controls = saved_config.get("controls", Population.controls)
    if controls != population.controls:
        raise ValueError(f"`init_from` {run_dir} searched `controls` {controls}; this run searches `controls` "
                         f"{population.controls}: give the same.")
    if population.search_space.searches_table:
        searched = np.asarray(saved["controls"], np.float32)
        if searched.shape[1:] != model.control_shape:
            raise ValueError(f"`init_from` {run_dir} has control tables of shape {searched.shape[1:]}; this run's are "
                             f"{model.control_shape}.")
        searched = searched.reshape(len(searched), -1)
    else:
        searched = np.asarray(saved["coefficients"], np.float32)
    searched = in_box(population, searched, run_dir)
    energy, labels = np.asarray(saved["best_energy"]), list(saved_config["chain_labels"])
    overall = int(np.argmin(energy))

    def best_of(label: str) -> int:
        mine = [i for i, other in enumerate(labels) if other == label]
        return mine[int(np.argmin(energy[mine]))] if mine else overall

    starts = {label: best_of(label) for label in dict.fromkeys(population.chain_labels)}
    initial = searched[[starts[label] for label in population.chain_labels]]
    return dataclasses.replace(population, initial=initial, init_from=str(run_dir))


def validate_run(run_dir: Path, config: validation.ValidationConfig = validation.ValidationConfig(),
                 report: Callable[[str], None] = print) -> dict:
    """Validate the best chains of each setting of a finished run into ``run_dir/validation.json``; returns it."""
    run_dir = Path(run_dir)
    saved_config, saved = finished_run(run_dir)
    population = Population.from_resolved(saved_config)
    config.check(population.model, population.chains_per_setting)
    if not config.count(population.chains_per_setting):
        raise ValueError("`validate_chains` 0 validates nothing.")
    files.check_writable(run_dir / "validation.json", "`validate` (into the run directory)")
    validated = validate_best(population, saved["best_energy"], saved["controls"], config, report)
    rows = [{"chain": r["chain"], **validated_cells(r)} for r in validated["chains"]]
    report(format_table(rows, [Column("chain", "chain", "{:d}"), *VALIDATED_COLUMNS]))
    report(validation_sentence(validated))
    files.atomic_write_json(run_dir / "validation.json", validated)
    report(f"wrote {run_dir / 'validation.json'}")
    return validated


def replay(run_dir: Path, request: ReplayRequest = ReplayRequest(), report: Callable[[str], None] = print) -> dict:
    """Re-simulate a saved chain of a run directory (default: the best), report its terms; returns them. The request
    can also record it, render it into a video and draw its footfall diagram over the scored window into a PNG."""
    run_dir = Path(run_dir)
    chain, seconds, rerun, footfall = request.chain, request.seconds, request.rerun, request.footfall
    movie = request.video if request.video.mp4 is not None else None
    if seconds is not None and not seconds > 0:
        raise ValueError(f"`seconds` must be positive, got {seconds:g}.")
    saved_config, saved = finished_run(run_dir)
    controls, best_energy = saved["controls"], saved["best_energy"]
    chain = int(np.argmin(best_energy)) if chain is None else chain
    if not 0 <= chain < controls.shape[0]:
        raise ValueError(f"`chain` must lie in [0, {controls.shape[0] - 1}], got {chain}.")
    if movie is not None:
        movie.check()
    if footfall is not None:
        files.check_writable(footfall, "`footfall`")
    if rerun == "save":
        files.check_writable(run_dir / "replay.rrd", "`rerun` save (into the run directory)")
    model = models.load_saved(saved_config, **({} if seconds is None else {"duration_s": seconds}))
    report(f"chain {chain} of {run_dir} ({saved_config['chain_labels'][chain]}), {model.config.duration_s:g} s scored "
           f"after {model.config.settle_s:g} s settling and {model.config.warmup_s:g} s warm-up:")
    terms = jax.device_get(model.evaluate(controls[chain][None]))
    row = term_row(terms, 0, model.body_length_m)
    for key, value in row.items():
        report(f"{key:>28}: {value:.6g}")
    if rerun == "save":
        write_recording(run_dir / "replay.rrd", model, {}, [], [], [controls[chain]], [chain])
        report(f"wrote {run_dir / 'replay.rrd'} (open it with `rerun {run_dir / 'replay.rrd'}`)")
    elif rerun == "spawn":
        rec = recording.open_recording("spawn", None)
        recording.log_replays(rec, model, [controls[chain]], [chain])
        rec.flush()
    record = model.trajectory(controls[chain]) if movie is not None or footfall is not None else None
    if movie is not None:
        frames = video.write_mp4(movie.mp4, model, record, movie.width, movie.height, movie.fps)
        report(f"wrote {movie.mp4} ({frames} frames at {movie.fps} fps, {movie.width}x{movie.height})")
    if footfall is not None:
        panel = {"title": f"chain {chain} ({saved_config['chain_labels'][chain]})", "legs": model.legs,
                 "contact": record.foot_contact[record.scored], "time_s": record.time_s[record.scored]}
        files.atomic_write_bytes(footfall, plots.footfall_png([panel]))
        report(f"wrote {footfall} (footfall diagram of the {model.config.duration_s:g} s scored)")
    return row
