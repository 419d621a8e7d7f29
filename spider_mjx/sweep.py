"""Sweeps: a grid or list of settings -> one population (per-chain weights), whose run writes a tidy table of one
row per setting (``sweep.csv``, ``results.settings_table``).

A sweep config is TOML::

    model = "pointmass"            # or "rigid"
    chains_per_setting = 16
    iterations = 2000              # default: the annealer's (300)
    seed = 0
    controls = "table"             # or "fourier:K": what the annealer searches (spider_mjx.controls)

    [model_settings]               # optional: fields of the model's config (duration_s, ...)
    duration_s = 3.0

    [annealing]                    # optional: AnnealConfig fields shared by every chain, over the
    move_fraction = 0.05           # defaults of `spider-mjx anneal` (annealing.DEFAULT_ANNEALING)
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
heading, upright, steadiness, righting, flight, support, turning, pace; a missing one is 0), the behaviour targets of
turning and pace (``objective.TARGETS``: target_turn_rate_rad_s, target_speed_bl_s; 0 if missing) and the per-chain
annealing settings ``cooling_factor`` (with ``schedule = "accepts"`` in ``[annealing]``: the population schedule
cools each setting by its effective sample size) and ``initial_temperature``.
Every setting gets ``chains_per_setting`` chains of one population, annealed in one run.
The top keys model, chains_per_setting, seed, controls and start are a ``population.RunSpec`` (``SWEEP_RUN`` gives
what is left out), ``iterations`` and ``[annealing]`` an ``AnnealConfig`` (over ``annealing.DEFAULT_ANNEALING``),
read by ``spider_mjx.reading`` as every settings file is.
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

from spider_mjx import controls, objective, reading
from spider_mjx.anneal import AnnealConfig
from spider_mjx.population import (SMOKE, Population, RunSpec, SweepBlocks, annealing_from_table, load_model,
                                   model_for_controls, resized, run_spec_from_table)

TOP_KEYS = {"model", "chains_per_setting", "iterations", "seed", "controls", "start", "model_settings", "annealing",
            "grid", "settings"}
RUN_KEYS = {"model": "model", "chains_per_setting": "chains", "seed": "seed", "controls": "controls", "start": "start"}
"""The top keys that are ``population.RunSpec`` fields (a setting's chains are a run's chains)."""
SWEEP_RUN = RunSpec(chains=8, controls=Population.controls)
"""What a sweep's run keys keep unless given: 8 chains per setting searching the control tables; the rest RunSpec's."""
SETTING_KEYS = set(objective.COLUMNS) | set(AnnealConfig.PER_CHAIN) | {"name"}


@dataclasses.dataclass(frozen=True)
class Setting:
    name: str
    weights: objective.Weights
    annealing: dict


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    run: RunSpec
    """The model, the chains of each setting, the seed and the controls (the top keys)."""
    annealing: AnnealConfig
    """The annealer every chain shares (``iterations`` and ``[annealing]``), but for the settings' per-chain keys."""
    model_settings: dict
    """``[model_settings]``: fields of the model's config (read by ``models.load``)."""
    settings: tuple[Setting, ...]


def _setting(raw: dict, where: str) -> Setting:
    reading.check_keys(raw, SETTING_KEYS, where)
    weights = {k: reading.convert(float, raw.get(k, 0.0), f"{where} key {k!r}") for k in objective.COLUMNS}
    try:
        w = objective.Weights(**weights)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    annealing = {k: reading.convert(float, raw[k], f"{where} key {k!r}") for k in AnnealConfig.PER_CHAIN if k in raw}
    name = reading.convert(str | None, raw.get("name"), f"{where} key 'name'")
    label = name or " ".join([w.label()] + [f"{k}={v:g}" for k, v in annealing.items()])
    return Setting(label, w, annealing)


def parse(text: str, smoke: bool = False, chains_per_setting: int | None = None,
          iterations: int | None = None) -> SweepConfig:
    """Validate a TOML sweep config; any problem is a ValueError naming the key. ``chains_per_setting`` and
    ``iterations`` replace the config's (a smaller sweep on a CPU, a larger one on a GPU)."""
    raw = reading.read_toml(text, "sweep config")
    reading.check_keys(raw, TOP_KEYS, "sweep config")
    if "model" not in raw:
        raise ValueError("sweep config has no 'model': give model = \"pointmass\" or another spider.")
    run = run_spec_from_table(raw, "sweep config", SWEEP_RUN, RUN_KEYS)
    annealing = annealing_from_table(raw, "sweep config")
    run, annealing = resized(run, annealing, chains_per_setting, iterations, "chains_per_setting")
    model_settings = reading.convert(dict, raw.get("model_settings", {}), "sweep config key 'model_settings'")
    settings = []
    grid = reading.convert(dict, raw.get("grid", {}), "sweep config key 'grid'")
    if grid:
        reading.check_keys(grid, SETTING_KEYS - {"name"}, "[grid]")
        for key, values in grid.items():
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
    if smoke:
        run = dataclasses.replace(run, chains=SMOKE.chains_per_setting)
        annealing = dataclasses.replace(annealing, iterations=SMOKE.iterations, chunk_size=SMOKE.chunk_size)
        model_settings.update(SMOKE.model_settings)
    return SweepConfig(run, annealing, model_settings, tuple(settings))


def population(sweep: SweepConfig, backend: str = "auto") -> Population:
    """The one population holding every setting, as blocks of chains_per_setting chains."""
    model = load_model(sweep.run.model, backend, **sweep.model_settings)
    n = sweep.run.chains
    per_chain = {}
    for key in AnnealConfig.PER_CHAIN:
        if any(key in s.annealing for s in sweep.settings):
            default = getattr(sweep.annealing, key)
            if default is None:
                raise ValueError(f"settings give {key} for some chains: give [annealing].{key} for the others.")
            per_chain[key] = tuple(float(s.annealing.get(key, default)) for s in sweep.settings for _ in range(n))
    config = dataclasses.replace(sweep.annealing, **per_chain)
    weights = objective.weight_matrix([s.weights for s in sweep.settings], n * len(sweep.settings))
    labels = [s.name for s in sweep.settings for _ in range(n)]
    blocks = SweepBlocks(tuple(s.name for s in sweep.settings), n)
    try:
        model = model_for_controls(model, sweep.run.controls)
        space = controls.parse(sweep.run.controls, model.control_shape, model.control_low, model.control_high,
                               model.posture_limit_rad)
    except ValueError as err:
        raise ValueError(f"sweep config key 'controls': {str(err).removeprefix('`controls` ')}") from None
    start = sweep.run.start if sweep.run.start is not None else model.default_start
    return Population("sweep", model, config, weights, labels, sweep.run.seed, sweep=blocks, controls=space.spec,
                      start=start)


def load(path: Path, smoke: bool = False, chains_per_setting: int | None = None,
         iterations: int | None = None) -> SweepConfig:
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"sweep config {path} is a directory, not a TOML file.")
    if not path.is_file():
        raise FileNotFoundError(f"sweep config {path} does not exist.")
    return parse(path.read_text(), smoke, chains_per_setting, iterations)
