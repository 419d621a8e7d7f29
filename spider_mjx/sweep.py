"""Sweeps: a grid or list of settings -> one population (per-chain weights) -> a tidy table.

A sweep config is TOML::

    model = "pointmass"            # or "rigid"
    chains_per_setting = 16
    iterations = 2000              # default: the annealer's (300)
    seed = 0
    controls = "table"             # or "fourier:K": what the annealer searches (spider_mjx.controls)

    [model_settings]               # optional: fields of the model's config (duration_s, ...)
    duration_s = 3.0

    [annealing]                    # optional: AnnealConfig fields shared by every chain, over the
    move_fraction = 0.05           # defaults of `spider-mjx anneal` (population.DEFAULT_ANNEALING)
    proposal = "bump:0.5,values:0.3,de:0.2"
    resampling = "off"             # population moves and resampling stay inside a setting's chains

    [grid]                         # every combination of these lists ...
    energy = [0.0, 1.0]
    velocity = [1.0, 10.0]

    [[settings]]                   # ... and/or explicit settings, each with an optional name
    name = "paper-best"
    energy = 1.0
    velocity = 10.0
    smoothness = 100.0

A setting's keys are the objective weights (``objective.TERMS``: energy, velocity, smoothness, lateral,
heading, upright, steadiness, righting, flight, support; a missing one is 0) and the per-chain
annealing settings ``cooling_factor`` and ``initial_temperature``.
Every setting gets ``chains_per_setting`` chains of one population, annealed in one run.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import tomllib
from pathlib import Path

import numpy as np

from spider_mjx import controls, gait, models, objective, validation
from spider_mjx.anneal import AnnealConfig
from spider_mjx.population import DEFAULT_ANNEALING, SMOKE, Population, SweepBlocks, load_model, model_for_controls
from spider_mjx.tables import Column, format_table

TOP_KEYS = {"model", "chains_per_setting", "iterations", "seed", "controls", "model_settings", "annealing", "grid",
            "settings"}
DERIVED_ANNEALING = {"low", "high", "iterations", "table_shape", "group_size"}
"""AnnealConfig fields a sweep config does not give: the box and table shape come from the model and the controls,
the restart groups are the settings, the iterations a top key."""
SETTING_KEYS = set(objective.TERMS) | set(AnnealConfig.PER_CHAIN) | {"name"}


@dataclasses.dataclass(frozen=True)
class Setting:
    name: str
    weights: objective.Weights
    annealing: dict


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    model: str
    chains_per_setting: int
    iterations: int
    seed: int
    model_settings: dict
    annealing: dict
    settings: tuple[Setting, ...]
    controls: str = Population.controls


def _number(key: str, value, integer=False):
    ok = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok or (not integer and not math.isfinite(value)):
        raise ValueError(f"sweep config key {key!r} must be {'an integer' if integer else 'a finite number'}, got {value!r}.")
    return value


def _setting(raw: dict, where: str) -> Setting:
    unknown = set(raw) - SETTING_KEYS
    if unknown:
        raise ValueError(f"unknown key {sorted(unknown)[0]!r} in {where}; allowed: {', '.join(sorted(SETTING_KEYS))}.")
    weights = {k: float(_number(f"{where}.{k}", raw.get(k, 0.0))) for k in objective.TERMS}
    try:
        w = objective.Weights(**weights)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    annealing = {k: float(_number(f"{where}.{k}", raw[k])) for k in AnnealConfig.PER_CHAIN if k in raw}
    name = raw.get("name")
    if name is not None and not isinstance(name, str):
        raise ValueError(f"{where}.name must be a string, got {name!r}.")
    label = name or " ".join([w.label()] + [f"{k}={v:g}" for k, v in annealing.items()])
    return Setting(label, w, annealing)


def read_toml(text: str, allowed: set[str], what: str) -> dict:
    """The top-level table of a TOML config, or one sentence (``what`` names the config) for bad TOML or a key
    not in ``allowed``."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{what} is not valid TOML: {err}.") from None
    unknown = set(raw) - allowed
    if unknown:
        raise ValueError(f"unknown key {sorted(unknown)[0]!r} in {what}; allowed: {', '.join(sorted(allowed))}.")
    return raw


def parse(text: str, smoke: bool = False) -> SweepConfig:
    """Validate a TOML sweep config; any problem is a ValueError naming the key."""
    raw = read_toml(text, TOP_KEYS, "sweep config")
    if raw.get("model") in models.RENAMED:
        raise ValueError(f"sweep config key 'model': {raw['model']!r} is now called {models.RENAMED[raw['model']]!r}.")
    if raw.get("model") not in models.NAMES:
        raise ValueError(f"sweep config key 'model' must be one of {', '.join(models.NAMES)}, got {raw.get('model')!r}.")
    chains = _number("chains_per_setting", raw.get("chains_per_setting", 8), integer=True)
    iterations = _number("iterations", raw.get("iterations", DEFAULT_ANNEALING.iterations), integer=True)
    seed = _number("seed", raw.get("seed", 0), integer=True)
    if chains <= 0 or iterations <= 0:
        raise ValueError("sweep config keys 'chains_per_setting' and 'iterations' must be positive.")
    for table in ("model_settings", "annealing", "grid"):
        if not isinstance(raw.get(table, {}), dict):
            raise ValueError(f"sweep config key {table!r} must be a table.")
    annealing = dict(raw.get("annealing", {}))
    allowed_annealing = {f.name for f in dataclasses.fields(AnnealConfig)} - DERIVED_ANNEALING
    bad = set(annealing) - allowed_annealing
    if bad:
        raise ValueError(f"unknown key {sorted(bad)[0]!r} in [annealing].")
    settings = []
    grid = raw.get("grid", {})
    if grid:
        for key, values in grid.items():
            if key not in SETTING_KEYS - {"name"}:
                raise ValueError(f"unknown key {key!r} in [grid]; allowed: {', '.join(sorted(SETTING_KEYS - {'name'}))}.")
            if not isinstance(values, list) or not values:
                raise ValueError(f"[grid].{key} must be a non-empty list.")
        for combo in itertools.product(*grid.values()):
            settings.append(_setting(dict(zip(grid, combo)), f"[grid] {dict(zip(grid, combo))}"))
    listed = raw.get("settings", [])
    if not isinstance(listed, list):
        raise ValueError("sweep config key 'settings' must be an array of tables ([[settings]]).")
    for i, entry in enumerate(listed):
        if not isinstance(entry, dict):
            raise ValueError(f"settings[{i}] must be a table.")
        settings.append(_setting(entry, f"settings[{i}]"))
    if not settings:
        raise ValueError("sweep config has an empty grid: give [grid] lists or [[settings]] tables.")
    model_settings = dict(raw.get("model_settings", {}))
    if smoke:
        chains, iterations = SMOKE.chains_per_setting, SMOKE.iterations
        model_settings.update(SMOKE.model_settings)
        annealing["chunk_size"] = SMOKE.chunk_size
    controls = raw.get("controls", SweepConfig.controls)
    if not isinstance(controls, str):
        raise ValueError(f"sweep config key 'controls' must be a string (table, zero-mean, posture or fourier:K), got {controls!r}.")
    return SweepConfig(raw["model"], chains, iterations, seed, model_settings, annealing, tuple(settings), controls)


def population(sweep: SweepConfig, backend: str = "auto") -> Population:
    """The one population holding every setting, as blocks of chains_per_setting chains."""
    model = load_model(sweep.model, backend, **sweep.model_settings)
    n = sweep.chains_per_setting
    per_chain = {}
    for key in AnnealConfig.PER_CHAIN:
        if any(key in s.annealing for s in sweep.settings):
            default = sweep.annealing.get(key, getattr(DEFAULT_ANNEALING, key))
            if default is None:
                raise ValueError(f"settings give {key} for some chains: give [annealing].{key} for the others.")
            per_chain[key] = tuple(float(s.annealing.get(key, default)) for s in sweep.settings for _ in range(n))
    config = dataclasses.replace(DEFAULT_ANNEALING, **{**sweep.annealing, **per_chain, "iterations": sweep.iterations})
    weights = objective.weight_matrix([s.weights for s in sweep.settings], n * len(sweep.settings))
    labels = [s.name for s in sweep.settings for _ in range(n)]
    blocks = SweepBlocks(tuple(s.name for s in sweep.settings), n)
    try:
        model = model_for_controls(model, sweep.controls)
        space = controls.parse(sweep.controls, model.control_shape, model.control_low, model.control_high,
                               model.posture_limit_rad)
    except ValueError as err:
        raise ValueError(f"sweep config key 'controls': {str(err).removeprefix('`controls` ')}") from None
    return Population("sweep", model, config, weights, labels, sweep.seed, sweep=blocks, controls=space.spec)


def settings_table(population: Population, result, controls, validated: list[dict] = ()) -> list[dict]:
    """One row per setting: weights, best and median energy, terms and gait metrics of its best chain, and the
    ``validated_*`` figures of its best validated chain (``validated``: rows of ``validation.validate``)."""
    model = population.model
    best_energy = np.asarray(result.best_energy)
    aux = {k: np.asarray(v) for k, v in result.best_aux.items()}
    rows = []
    for name, block in zip(population.sweep.settings, population.setting_chains()):
        best = int(block[np.argmin(best_energy[block])])
        trajectory = model.trajectory(controls[best])
        contact = trajectory.foot_contact[trajectory.scored]
        distance = aux["forward_velocity"][best] * model.config.duration_s
        energy = aux["energy"][best]
        row = {
            "setting": name,
            **{f"w_{k}": float(population.chain_weights[best][i]) for i, k in enumerate(objective.TERMS)},
            "best_chain": best,
            "best_E": float(best_energy[best]),
            "median_E": float(np.median(best_energy[block])),
            "energy_J": float(energy),
            "forward_velocity_m_per_s": float(aux["forward_velocity"][best]),
            "speed_body_lengths_per_s": float(aux["forward_velocity"][best] / model.body_length_m),
            # Per metre travelled, whichever way (the speed's sign says which).
            "energy_per_metre_J_per_m": float(energy / abs(distance)) if distance != 0 else float("inf"),
            "cost_of_transport": float(gait.cost_of_transport(energy, model.total_mass_kg, distance)),
            "height_mean_m": float(aux["height_mean"][best]),
            "lateral_drift_m": float(aux["lateral_drift"][best]),
            "heading_change_rad": float(aux["heading_change"][best]),
            "airborne_fraction": float(aux["airborne_fraction"][best]),
            "roughness": float(aux["smoothness"][best]),
            "duty_factor": float(gait.duty_factors(contact).mean()),
            "gait": gait.classify(contact),
        }
        for key in AnnealConfig.PER_CHAIN:
            value = getattr(population.config, key, None)  # the annealer's only
            if isinstance(value, tuple):
                row[key] = value[best]
        mine = [r for r in validated if r["chain"] in block]
        if mine:
            row.update(validation.csv_columns(mine))
        rows.append(row)
    return rows


TABLE_COLUMNS = ("setting", "best_E", "forward_velocity_m_per_s", "speed_body_lengths_per_s", "energy_J", "roughness",
                 "height_mean_m", "lateral_drift_m", "heading_change_rad", "airborne_fraction", "duty_factor", "gait",
                 "validated_speed_body_lengths_per_s", "validated_heading_change_rad", "validated_upright")


def format_settings(rows: list[dict]) -> str:
    """The settings table as printed at the end of a sweep."""
    return format_table(rows, [Column(c) for c in TABLE_COLUMNS])


def load(path: Path, smoke: bool = False) -> SweepConfig:
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"sweep config {path} is a directory, not a TOML file.")
    if not path.is_file():
        raise FileNotFoundError(f"sweep config {path} does not exist.")
    return parse(path.read_text(), smoke)
