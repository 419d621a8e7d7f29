"""A repertoire of gaits: one population per condition over a grid of behaviour targets, every cell validated.

``spider-mjx repertoire CONFIG --out DIR`` anneals, for every condition (the ground, the body's legs), one
population whose chains are split into cells, one per pair of a target turn rate and a target speed
(``objective.Weights``' ``target_turn_rate_rad_s`` and ``target_speed_bl_s``, tracked by the ``turning`` and
``pace`` weights). Each condition is an ordinary sweep run in ``DIR/<condition>/`` (resumable: the same command
continues an interrupted condition from its last checkpoint and keeps the finished ones). Every cell's lowest-energy
chains are validated for ``validate_s`` (``spider_mjx.validation``), and the cell keeps the upright validated chain
whose turn rate and speed come closest to its targets. Then ``DIR`` gets:

* ``repertoire.npz``: per condition and cell its validated table (``tables``, (conditions, cells, *control shape))
  and what it measured over the validation: ``turn_rate_rad_s``, ``path_speed_bl_s`` (along the body's heading),
  ``speed_bl_s`` (along the start heading), ``lateral_drift_m``, ``duty_factor``, ``gait``, ``walks``,
  ``upright``, ``on_target`` (``ON_TARGET``), with the targets, the conditions' names and the chain of each pick;
* ``repertoire.json`` (the config, the rows, each condition's time, versions, device), ``repertoire.md`` (the
  table), ``repertoire.png`` (the behaviour map: targets and what each cell measured) and ``repertoire.rrd`` (a
  Rerun recording of every cell's gait over the validation).

A repertoire config is TOML::

    model = "pointmass"
    chains_per_cell = 8
    iterations = 300
    seed = 0
    preset = "walk"                       # the base weights; [weights] replaces any of them
    turn_rates_rad_s = [-1.0, -0.5, 0.0, 0.5, 1.0]
    speeds_bl_s = [1.0, 2.0]              # along the body's heading; negative: backwards
    validate_s = 20.0
    validate_chains = 4                   # lowest-energy chains of each cell validated

    [weights]                             # over the preset and TRACKING_WEIGHTS
    turning = 100.0
    [model_settings]                      # fields of the model's config shared by every condition
    [annealing]                           # AnnealConfig fields

    [[conditions]]                        # default: one condition, "flat"
    name = "flat"
    [[conditions]]
    name = "L1 amputated"
    disabled_legs = ["L1"]                # any model setting: terrain, disabled_legs, leg_loss, ...
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from spider_mjx import experiment, files, finished, objective, population, reading, results, runs, sweep, validation
from spider_mjx.anneal import AnnealConfig
from spider_mjx.controls import parse as parse_controls
from spider_mjx.models.contract import settings_from_json
from spider_mjx.models.settings import NamedSettings
from spider_mjx.tables import Column, format_table
from spider_mjx.viz import plots, recording

TOP_KEYS = {"model", "chains_per_cell", "iterations", "seed", "preset", "controls", "start", "turn_rates_rad_s",
            "speeds_bl_s", "validate_s", "validate_chains", "weights", "model_settings", "annealing", "conditions"}
RUN_KEYS = {"model": "model", "chains_per_cell": "chains", "seed": "seed", "preset": "preset", "controls": "controls",
            "start": "start"}
"""The top keys that are ``population.RunSpec`` fields (a cell's chains are a run's chains)."""
REPERTOIRE_RUN = population.RunSpec(chains=8, controls=population.Population.controls)
"""What the run keys keep unless given: 8 chains per cell searching the control tables; the rest RunSpec's."""
VALIDATION_KEYS = {"validate_s": "validate_s", "validate_chains": "validate_chains"}
REPERTOIRE_VALIDATION = validation.ValidationConfig(validate_chains=4, validate_perturbed=False)
"""How each cell's best chains are validated unless the config says otherwise: the 4 of lowest energy, 20 s from the
nominal start."""
TRACKING_WEIGHTS = {"velocity": 0.0, "lateral": 0.0, "heading": 0.0, "steadiness": 0.0, "turning": 100.0, "pace": 30.0}
"""What a repertoire changes of its preset's weights: no reward for speed along the start heading and no penalty for
turning, drifting sideways or uneven strides along it (a turning gait does all of them), but the tracking terms of its
targets instead (per rad/s and per body length per second)."""
FLAT = "flat"
"""The name of the default condition: the model's own settings."""
ON_TARGET_SHARE, ON_TARGET_RAD_S = 0.2, 0.05
"""A cell is on target when its validated turn rate is within 20% of its target turn rate, or within 0.05 rad/s."""


Condition = NamedSettings
"""A repertoire's condition: its name and its model settings over the repertoire's ``model_settings``."""


@dataclasses.dataclass(frozen=True)
class RepertoireConfig:
    run: population.RunSpec
    """The model, the chains of each cell, the seed, the preset, controls and start (the top keys)."""
    annealing: AnnealConfig
    validation: validation.ValidationConfig
    turn_rates_rad_s: tuple[float, ...]
    speeds_bl_s: tuple[float, ...]
    weights: objective.Weights
    """The base weights of every cell (the preset, ``TRACKING_WEIGHTS`` and ``[weights]``); its targets are 0."""
    model_settings: dict
    conditions: tuple[Condition, ...]

    def cells(self) -> list[objective.Weights]:
        """Every cell's weights and targets, turn rates varying fastest within each speed."""
        return [dataclasses.replace(self.weights, target_turn_rate_rad_s=turn, target_speed_bl_s=speed)
                for speed in self.speeds_bl_s for turn in self.turn_rates_rad_s]

    def model_of(self, condition: Condition, backend: str = "auto"):
        """The model of ``condition`` (its settings over the repertoire's), with a posture column where the controls
        search one."""
        return condition_model(self.run.model, self.run.controls, {**self.model_settings, **condition.settings},
                               backend)

    def sweep_of(self, condition: Condition) -> sweep.SweepConfig:
        """The sweep that anneals ``condition``: one setting per cell."""
        settings = tuple(sweep.Setting(cell_name(w), w, {}) for w in self.cells())
        return sweep.SweepConfig(self.run, self.annealing, {**self.model_settings, **condition.settings}, settings)


def condition_model(name: str, controls: str, settings: dict, backend: str = "auto"):
    """The model ``name`` with a condition's ``settings``, with a posture column where ``controls`` search one."""
    return population.model_for_controls(population.load_model(name, backend, **settings), controls)


def cell_name(w: objective.Weights) -> str:
    return f"turn {w.target_turn_rate_rad_s:+.2f} rad/s, speed {w.target_speed_bl_s:g} BL/s"


def on_target(turn_rate_rad_s, target_rad_s):
    """Whether validated turn rates are within ``ON_TARGET_SHARE`` of their targets, or ``ON_TARGET_RAD_S``."""
    miss = np.abs(np.asarray(turn_rate_rad_s) - np.asarray(target_rad_s))
    return miss <= np.maximum(ON_TARGET_SHARE * np.abs(target_rad_s), ON_TARGET_RAD_S)


def _targets(raw: dict, key: str, default: list[float]) -> tuple[float, ...]:
    values = raw.get(key, default)
    if not isinstance(values, list) or not values:
        raise ValueError(f"repertoire config key {key!r} must be a non-empty list of numbers, got {values!r}.")
    values = tuple(reading.convert(float, v, f"repertoire config key {key!r}") for v in values)
    if not all(np.isfinite(values)) or len(set(values)) != len(values):
        raise ValueError(f"repertoire config key {key!r} must hold distinct finite numbers, got {list(values)}.")
    return values


def _condition(raw, i: int) -> Condition:
    where = f"conditions[{i}]"
    if not isinstance(raw, dict):
        raise ValueError(f"{where} must be a table.")
    name = raw.get("name")
    if not isinstance(name, str) or not name or "/" in name:
        raise ValueError(f"{where}.name must be a non-empty string without '/', got {name!r}.")
    return Condition(name, settings_from_json({k: v for k, v in raw.items() if k != "name"}))


def parse(text: str, smoke: bool = False, backend: str = "auto", chains_per_cell: int | None = None,
          iterations: int | None = None) -> RepertoireConfig:
    """Validate a TOML repertoire config (building every condition's model, so that a bad setting is refused before
    anything compiles); any problem is one sentence naming the key. ``chains_per_cell`` and ``iterations`` replace
    the config's (a smaller repertoire within a device's time)."""
    raw = reading.read_toml(text, "repertoire config")
    reading.check_keys(raw, TOP_KEYS, "repertoire config")
    run = population.run_spec_from_table(raw, "repertoire config", REPERTOIRE_RUN, RUN_KEYS)
    annealing = population.annealing_from_table(raw, "repertoire config")
    run, annealing = population.resized(run, annealing, chains_per_cell, iterations, "chains_per_cell")
    turns = _targets(raw, "turn_rates_rad_s", [0.0])
    speeds = _targets(raw, "speeds_bl_s", [1.0])
    overrides = reading.convert(dict, raw.get("weights", {}), "repertoire config key 'weights'")
    reading.check_keys(overrides, objective.TERMS, "[weights]")
    overrides = {k: reading.convert(float, v, f"[weights] key {k!r}") for k, v in overrides.items()}
    try:
        weights = population.resolve_weights(run.model, run.preset, **{**TRACKING_WEIGHTS, **overrides})
    except ValueError as err:
        raise ValueError(f"repertoire config: {err}") from None
    checked = reading.read(validation.ValidationConfig, {k: raw[k] for k in VALIDATION_KEYS if k in raw},
                           "repertoire config", REPERTOIRE_VALIDATION, VALIDATION_KEYS)
    model_settings = settings_from_json(reading.convert(dict, raw.get("model_settings", {}),
                                                        "repertoire config key 'model_settings'"))
    listed = raw.get("conditions", [{"name": FLAT}])
    if not isinstance(listed, list) or not listed:
        raise ValueError("repertoire config key 'conditions' must be a non-empty array of tables ([[conditions]]).")
    conditions = tuple(_condition(entry, i) for i, entry in enumerate(listed))
    if len({c.name for c in conditions}) != len(conditions):
        raise ValueError("repertoire config: two conditions share a name.")
    if smoke:
        small = population.SMOKE
        run = dataclasses.replace(run, chains=small.chains_per_setting)
        annealing = dataclasses.replace(annealing, iterations=small.iterations, chunk_size=small.chunk_size)
        model_settings.update(small.model_settings)
        checked = dataclasses.replace(checked, validate_s=small.validate_s)
    checked = dataclasses.replace(checked, validate_chains=min(checked.count(run.chains), run.chains))
    config = RepertoireConfig(run, annealing, checked, turns, speeds, weights, model_settings, conditions)
    for condition in conditions:
        try:
            model = config.model_of(condition, backend)
            parse_controls(run.controls, model.control_shape, model.control_low, model.control_high,
                           model.posture_limit_rad)
        except (TypeError, ValueError) as err:
            raise ValueError(f"repertoire config condition {condition.name!r}: {err}") from None
        checked.check(model, run.chains)
    return config


def load(path: Path, smoke: bool = False, backend: str = "auto", chains_per_cell: int | None = None,
         iterations: int | None = None) -> RepertoireConfig:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"repertoire config {path} does not exist.")
    return parse(path.read_text(), smoke, backend, chains_per_cell, iterations)


def _jsonable(config: RepertoireConfig) -> dict:
    return json.loads(json.dumps(dataclasses.asdict(config), default=list))


def pick(rows: list[dict], target_turn_rad_s: float, target_speed_bl_s: float) -> dict:
    """The validated row of a cell closest to its targets (turn rate in rad/s plus path speed in BL/s), upright ones
    first."""
    miss = lambda r: (not r["upright"], abs(r["turn_rate_rad_s"] - target_turn_rad_s)
                      + abs(r["path_speed_body_lengths_per_s"] - target_speed_bl_s))
    return min(rows, key=miss)


ROW_KEYS = {"turn_rate_rad_s": "turn_rate_rad_s", "path_speed_bl_s": "path_speed_body_lengths_per_s",
            "speed_bl_s": "speed_body_lengths_per_s", "lateral_drift_m": "lateral_drift_m",
            "duty_factor": "duty_factor", "gait": "gait", "walks": "walks", "upright": "upright"}
"""A cell's measured figures (``repertoire.npz`` keys) from its validated row (``validation.validate``'s keys)."""
COLUMNS = (Column("condition"), Column("target_turn_rate_rad_s", "target turn (rad/s)", "{:+.2f}"),
           Column("target_speed_bl_s", "target speed (BL/s)", "{:g}"),
           Column("turn_rate_rad_s", "turn (rad/s)", "{:+.3f}"), Column("on_target", "on target"),
           Column("path_speed_bl_s", "speed along heading (BL/s)", "{:.2f}"), Column("lateral_drift_m", "drift (m)",
                                                                                     "{:.2f}"),
           Column("gait"), Column("duty_factor", "duty", "{:.2f}"), Column("walks"), Column("upright"))


def condition_rows(config: RepertoireConfig, condition: Condition, summary: dict) -> list[dict]:
    """One row per cell of a finished condition's run: its targets and its pick's validated figures."""
    validated = summary["validation"]["chains"]
    n = config.run.chains
    rows = []
    for k, cell in enumerate(config.cells()):
        mine = [r for r in validated if k * n <= r["chain"] < (k + 1) * n]
        best = pick(mine, cell.target_turn_rate_rad_s, cell.target_speed_bl_s)
        row = {"condition": condition.name, "cell": k, "chain": best["chain"],
               "target_turn_rate_rad_s": cell.target_turn_rate_rad_s, "target_speed_bl_s": cell.target_speed_bl_s,
               **{key: best[source] for key, source in ROW_KEYS.items()}}
        row["on_target"] = bool(on_target(row["turn_rate_rad_s"], row["target_turn_rate_rad_s"]))
        rows.append(row)
    return rows


class Repertoire:
    """One repertoire into its directory: a run per condition, then the repertoire's files."""

    def __init__(self, config: RepertoireConfig, out: Path, backend: str = "auto", progress: bool = True,
                 overwrite: bool = False, report: Callable[[str], None] = print):
        self.config, self.out, self.backend, self.progress, self.report = config, Path(out), backend, progress, report
        runs.prepare_collection(self.out, "repertoire", _jsonable(config), overwrite)

    def run(self, condition: Condition) -> dict:
        """The summary of ``condition``'s run: kept if finished, resumed from its checkpoint if interrupted."""
        out = self.out / condition.name
        options = experiment.RunOptions(progress=self.progress, rerun="off",
                                        validate_chains=self.config.validation.validate_chains,
                                        validate_s=self.config.validation.validate_s, validate_perturbed=False)
        if (out / "summary.json").is_file():
            self.report(f"{condition.name}: finished before, kept ({out})")
            return json.loads((out / "summary.json").read_text())
        if runs.has_checkpoint(out):
            self.report(f"{condition.name}: resuming from its last checkpoint ({out})")
            return experiment.resume(out, options, self.report)
        if out.exists():
            shutil.rmtree(out)
        chains = sweep.population(self.config.sweep_of(condition), self.backend)
        self.report(f"{condition.name}: {len(self.config.cells())} cells x {self.config.run.chains} chains, "
                    f"{self.config.annealing.iterations} iterations")
        return experiment.run(chains, out, options, report=self.report)

    def tables(self, rows: list[dict]) -> np.ndarray:
        """(conditions, cells, *control shape) validated tables of the picks."""
        by_condition = []
        for condition in self.config.conditions:
            saved = np.load(self.out / condition.name / "best_controls.npz")
            by_condition.append(saved["controls"][[r["chain"] for r in rows if r["condition"] == condition.name]])
        return np.stack(by_condition)


def arrays(config: RepertoireConfig, rows: list[dict], tables: np.ndarray) -> dict:
    """``repertoire.npz``'s arrays from the rows of every condition (in order) and their tables."""
    shape = (len(config.conditions), len(config.cells()))
    column = lambda key: np.array([r[key] for r in rows]).reshape(shape)
    cells = config.cells()
    return {"condition": np.array([c.name for c in config.conditions]), "tables": tables.astype(np.float32),
            "target_turn_rate_rad_s": np.array([w.target_turn_rate_rad_s for w in cells], np.float32),
            "target_speed_bl_s": np.array([w.target_speed_bl_s for w in cells], np.float32),
            "chain": column("chain"), "on_target": column("on_target"),
            **{key: column(key) for key in ROW_KEYS}}


def build(config: RepertoireConfig, out: Path, backend: str = "auto", progress: bool = True, overwrite: bool = False,
          report: Callable[[str], None] = print) -> dict:
    """Every condition's run, then ``repertoire.npz``, ``.json``, ``.md``, ``.png`` and ``.rrd`` in ``out``; returns
    repertoire.json's record."""
    repertoire = Repertoire(config, out, backend, progress, overwrite, report)
    started = time.perf_counter()
    rows, times = [], {}
    for condition in config.conditions:
        summary = repertoire.run(condition)
        times[condition.name] = summary["wall_time_s"]
        rows += condition_rows(config, condition, summary)
    tables = repertoire.tables(rows)
    saved = arrays(config, rows, tables)
    files.atomic_write_npz(Path(out) / "repertoire.npz", **saved)
    table = format_table(rows, COLUMNS)
    files.atomic_write_bytes(Path(out) / "repertoire.md", (table + "\n").encode())
    files.atomic_write_bytes(Path(out) / "repertoire.png", plots.behaviour_map_png(
        [c.name for c in config.conditions], saved["target_turn_rate_rad_s"], saved["target_speed_bl_s"],
        saved["turn_rate_rad_s"], saved["path_speed_bl_s"], saved["on_target"]))
    write_recording(config, Path(out) / "repertoire.rrd", tables, backend)
    on = [r for r in rows if r["on_target"]]
    record = {"config": _jsonable(config), "versions": results.versions(), "device": str(jax.devices()[0]),
              "annealing_wall_time_s": times, "wall_time_this_session_s": time.perf_counter() - started,
              "cells": len(rows), "on_target": len(on), "rows": rows}
    files.atomic_write_json(Path(out) / "repertoire.json", record)
    report(table)
    report(f"{len(on)} of {len(rows)} cells on target (turn rate within {ON_TARGET_SHARE:.0%} or {ON_TARGET_RAD_S:g} "
           f"rad/s); wrote {Path(out) / 'repertoire.npz'}, repertoire.json, .md, .png and .rrd")
    return record


def write_recording(config: RepertoireConfig, path: Path, tables: np.ndarray, backend: str = "auto") -> None:
    """Every cell's gait replayed over the validation, side by side, condition after condition (chain number:
    condition x cells + cell)."""
    cells = tables.shape[1]

    def fill(rec):
        for c, condition in enumerate(config.conditions):
            recording.log_replays(rec, config.model_of(condition, backend), list(tables[c]),
                                  [c * cells + k for k in range(cells)], config.validation.validate_s)

    recording.write_file(path, fill)


def saved_model(config: dict, condition: int, backend: str = "auto"):
    """The model of condition number ``condition`` of a repertoire's saved ``repertoire_config.json`` (``config``)."""
    settings = settings_from_json({**config["model_settings"], **config["conditions"][condition]["settings"]})
    return condition_model(config["run"]["model"], config["run"]["controls"], settings, backend)


def warm_start(chains: population.Population, out: Path) -> tuple[population.Population, dict]:
    """``chains`` with every chain starting from the repertoire gait that suits its model best: every gait of the
    repertoire in ``out`` (all conditions, all cells) evaluated on that model in one batched call and scored with the
    chains' own objective (their first setting's weights); the lowest energy is picked. Returns the population and
    the pick (its condition, cell, energy, scored speed in BL/s and heading change in rad, and the evaluations spent).
    One sentence where the repertoire's tables do not fit the chains' model or search space."""
    saved = read(out)
    model = chains.model
    tables = saved["tables"].reshape((-1,) + saved["tables"].shape[2:])
    if tables.shape[1:] != model.control_shape or not chains.search_space.searches_table:
        raise ValueError(f"`init_from` {out}: its tables of shape {tables.shape[1:]} do not start chains that search "
                         f"`controls` {chains.controls} of the {model.name} spider.")
    flat = finished.in_box(chains, tables.reshape(len(tables), -1), out)
    terms = {k: np.asarray(v) for k, v in model.evaluate(tables).items()}
    weights = np.repeat(chains.chain_weights[:1], len(tables), axis=0)
    energy = np.asarray(objective.combine(terms, weights, model.term_scales))
    if not np.isfinite(energy).any():
        raise ValueError(f"`init_from` {out}: no gait of the repertoire stays finite on this spider.")
    best = int(np.argmin(np.where(np.isfinite(energy), energy, np.inf)))
    cells = saved["tables"].shape[1]
    pick = {"condition": str(saved["condition"][best // cells]), "cell": best % cells, "energy": float(energy[best]),
            "speed_bl_s": float(terms["forward_velocity"][best] / model.body_length_m),
            "heading_change_rad": float(terms["heading_change"][best]), "evaluations": len(tables)}
    return dataclasses.replace(chains, initial=np.repeat(flat[best][None], chains.chains, axis=0),
                               init_from=str(out)), pick


def read(out: Path) -> dict:
    """A finished repertoire's ``repertoire.npz`` (one sentence if ``out`` holds none)."""
    path = Path(out) / "repertoire.npz"
    if not path.is_file():
        raise FileNotFoundError(f"{out} holds no repertoire.npz: build a repertoire into it first.")
    with np.load(path) as saved:
        return {k: saved[k] for k in saved.files}
