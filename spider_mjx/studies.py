"""The paper's future work as studies: damage recovery, righting and terrain, each one TOML config and one command.

``spider-mjx study CONFIG --out DIR`` runs every run of a study into ``DIR/<run>/`` (ordinary run
directories, each annealed by ``spider_mjx.experiment.Run``), then writes ``DIR/study.json`` (the
config, every run's figures, the table), ``DIR/study.md`` (the table) and ``DIR/study.png``.
A study config is TOML::

    study = "damage"               # damage | righting | terrain
    model = "pointmass"            # or "rigid"
    chains = 256                   # chains of every run
    iterations = 300
    budgets = [50, 100, 200, 300]  # iterations at which a run's best chains are validated (multiples of
                                   # [annealing].chunk_size)
    seed = 0
    preset = "walk"                # the model's objective preset (righting: "righting")
    validate_s = 20.0              # simulated seconds of every validation
    validate_chains = 4            # lowest-energy chains validated at each budget
    recovery_fraction = 0.8        # damage: the share of the intact validated speed to regain
    repertoire = "runs/rep"        # damage: also start each case from this repertoire's best gait for it

    [model_settings]               # fields of the model's config shared by every run
    [annealing]                    # AnnealConfig fields shared by every run

    [[cases]]                      # damage: disabled_legs and leg_loss; righting: start_pose (and
    name = "L1 amputated"          # start_pose_seed); terrain: terrain; any other model setting too
    disabled_legs = ["L1"]

The studies, one class each (``DamageStudy``, ``RightingStudy``, ``TerrainStudy``, whose docstrings say what they
run and measure; their figures are drawn by ``viz.plots``): **damage** (recovery from lost legs, from scratch,
warm-started from the intact gait, ``finished.warm_start``, and with ``repertoire`` from the repertoire's gait that
suits the damaged body best, ``repertoire.warm_start``), **righting** (rigid: from every start pose) and
**terrain** (the flat gait and each terrain's own). At every budget a run's best chains are validated for
``validate_s`` (``spider_mjx.validation``; the fastest straight one counts).

The top keys model, chains, seed, preset, controls and start are a ``population.RunSpec`` (``STUDY_RUN`` gives what is
left out), ``iterations`` and ``[annealing]`` an ``AnnealConfig``, ``validate_s`` and ``validate_chains`` a
``validation.ValidationConfig`` (``STUDY_VALIDATION``), each read by ``spider_mjx.reading``.

Finished runs are kept: running the same study into the same directory again skips them (an
unfinished run is started again from the beginning).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from spider_mjx import (experiment, files, finished, models, optimizers, population, reading, repertoire, results,
                        runs, validation)
from spider_mjx.controls import parse as parse_controls
from spider_mjx.anneal import AnnealConfig
from spider_mjx.experiment import RunOptions
from spider_mjx.models.contract import settings_from_json
from spider_mjx.models.settings import NamedSettings
from spider_mjx.study_kinds import KINDS, RESERVED_NAMES, STUDIES
from spider_mjx.tables import format_table

TOP_KEYS = {"study", "model", "chains", "iterations", "budgets", "seed", "preset", "validate_s", "validate_chains",
            "recovery_fraction", "repertoire", "controls", "start", "model_settings", "annealing", "cases"}
RUN_KEYS = {key: key for key in ("model", "chains", "seed", "preset", "controls", "start")}
"""The top keys that are ``population.RunSpec`` fields."""
STUDY_RUN = population.RunSpec(chains=64, controls=population.Population.controls)
"""What a study's run keys keep unless given: 64 chains searching the control tables; the rest RunSpec's."""
VALIDATION_KEYS = {key: key for key in ("validate_s", "validate_chains")}
STUDY_VALIDATION = validation.ValidationConfig(validate_chains=4, validate_perturbed=False)
"""How a study validates each budget's best chains unless its config says otherwise: the 4 of lowest energy, from the
one start."""
RESULT_FILE = "study_run.json"
"""Each finished run's figures, in its run directory (written last: a run without it is unfinished)."""


Case = NamedSettings
"""A study's case: its name and the model settings that make it."""


@dataclasses.dataclass(frozen=True)
class StudyConfig:
    study: str
    run: population.RunSpec
    """The model, the chains of every run, the seed, the objective preset and the controls (the top keys)."""
    annealing: AnnealConfig
    """Every run's annealer (``iterations`` and ``[annealing]``)."""
    validation: validation.ValidationConfig
    """How the best chains of every budget are validated (``validate_s``, ``validate_chains``)."""
    budgets: tuple[int, ...]
    recovery_fraction: float
    model_settings: dict
    """``[model_settings]``: fields of the model's config shared by every run (read by ``models.load``)."""
    cases: tuple[Case, ...]
    repertoire: str | None = None
    """A damage study's third start: the directory of a finished repertoire (``spider_mjx.repertoire``)."""

    def model_for(self, case: Case | None = None, backend: str = "auto"):
        """The model of a case (None: the baseline), its settings over the study's (and a posture column where the
        controls search one)."""
        settings = {**self.model_settings, **({} if case is None else case.settings)}
        model = population.load_model(self.run.model, backend, **settings)
        return population.model_for_controls(model, self.run.controls)


def _integer(key: str, value, least: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise ValueError(f"study config key {key!r} must be an integer >= {least}, got {value!r}.")
    return value


def _case(raw, i: int, kind) -> Case:
    where = f"cases[{i}]"
    if not isinstance(raw, dict):
        raise ValueError(f"{where} must be a table.")
    settings = settings_from_json({k: v for k, v in raw.items() if k != "name"})
    if not set(settings) & kind.case_keys:
        raise ValueError(f"{where} gives none of {', '.join(sorted(kind.case_keys))}: a {kind.name} case needs one.")
    shown = lambda v: ",".join(map(str, v)) if isinstance(v, tuple) else v
    name = raw.get("name", " ".join(f"{k}={shown(v)}" for k, v in settings.items()))
    if not isinstance(name, str) or not name or "/" in name or name in RESERVED_NAMES:
        raise ValueError(f"{where}.name must be a non-empty string without '/', other than "
                         f"{' or '.join(sorted(RESERVED_NAMES))}, got {name!r}.")
    return Case(name, settings)


def parse(text: str, smoke: bool = False, backend: str = "auto", chains: int | None = None,
          iterations: int | None = None) -> StudyConfig:
    """Validate a TOML study config (building every case's model, so a bad setting is refused here, before anything
    compiles); any problem is one sentence naming the key. ``chains`` and ``iterations`` replace the config's (a
    smaller study on a CPU): budgets beyond the iterations are dropped, and the last iteration is always one."""
    raw = reading.read_toml(text, "study config")
    reading.check_keys(raw, TOP_KEYS, "study config")
    kind, run = kind_and_run(raw)
    annealing = population.annealing_from_table(raw, "study config")
    run, annealing = population.resized(run, annealing, chains, iterations)
    budgets = budgets_of(raw, annealing, iterations)
    checked = reading.read(validation.ValidationConfig, {k: raw[k] for k in VALIDATION_KEYS if k in raw},
                           "study config", STUDY_VALIDATION, VALIDATION_KEYS)
    recovery_fraction = reading.convert(float, raw.get("recovery_fraction", 0.8), "study config key 'recovery_fraction'")
    if recovery_fraction <= 0:
        raise ValueError(f"study config key 'recovery_fraction' must be a positive number, got {recovery_fraction!r}.")
    model_settings = settings_from_json(reading.convert(dict, raw.get("model_settings", {}),
                                                        "study config key 'model_settings'"))
    cases = cases_of(raw, kind)
    if smoke:
        small = population.SMOKE
        cases, run, budgets = cases[:1], dataclasses.replace(run, chains=small.chains), (small.chunk_size,
                                                                                          small.iterations)
        annealing = dataclasses.replace(annealing, iterations=small.iterations, chunk_size=small.chunk_size)
        model_settings.update(small.model_settings)
        checked = dataclasses.replace(checked, validate_s=small.validate_s)
    checked = dataclasses.replace(checked, validate_chains=min(checked.count(run.chains), run.chains))
    if checked.validate_chains < 1:
        raise ValueError(f"study config key 'validate_chains' must be an integer >= 1, got {checked.validate_chains}.")
    config = StudyConfig(kind.name, run, annealing, checked, tuple(sorted(set(budgets))), recovery_fraction,
                         model_settings, cases, repertoire_source(raw, kind))
    if config.budgets[-1] > annealing.iterations or any(b % annealing.chunk_size for b in config.budgets):
        raise ValueError(f"study config key 'budgets' must be multiples of the chunk size "
                         f"({annealing.chunk_size}) up to the iterations ({annealing.iterations}), got {list(budgets)}.")
    check_models(config, backend)
    return config


def kind_and_run(raw: dict) -> tuple:
    """The study's kind and its run (the top keys over ``STUDY_RUN`` with the kind's preset), refusing a kind that
    needs start poses its model lacks and a preset the model lacks."""
    study = raw.get("study")
    if study not in STUDIES:
        raise ValueError(f"study config key 'study' must be one of {', '.join(STUDIES)}, got {study!r}.")
    kind = KINDS[study]
    run = population.run_spec_from_table(raw, "study config", dataclasses.replace(STUDY_RUN, preset=kind.default_preset),
                                         RUN_KEYS)
    if kind.needs_start_poses and set(models.capabilities(run.model).start_poses) == {"upright"}:
        can = [name for name in models.NAMES if set(models.capabilities(name).start_poses) != {"upright"}]
        raise ValueError(f"a righting study needs model = {' or '.join(map(repr, can))}: "
                         f"{models.capabilities(run.model).missing['start_pose']}.")
    run = dataclasses.replace(run, preset=run.preset or models.default_preset(run.model))
    try:
        population.resolve_weights(run.model, run.preset)
    except ValueError as err:
        raise ValueError(f"study config key 'preset': {err}") from None
    return kind, run


def budgets_of(raw: dict, annealing, iterations: int | None) -> tuple[int, ...]:
    """The ``budgets`` key (default: the iterations), those beyond ``iterations`` dropped where it is given."""
    budgets = raw.get("budgets", [annealing.iterations])
    if not isinstance(budgets, list) or not budgets:
        raise ValueError("study config key 'budgets' must be a non-empty list of iterations.")
    budgets = tuple(_integer("budgets", b) for b in budgets)
    if iterations is not None:
        budgets = tuple(b for b in budgets if b < iterations) + (iterations,)
    return budgets


def cases_of(raw: dict, kind) -> tuple:
    """The ``[[cases]]`` of the config, each read by the kind, their names distinct."""
    listed = raw.get("cases", [])
    if not isinstance(listed, list) or not listed:
        raise ValueError("study config key 'cases' must be a non-empty array of tables ([[cases]]).")
    cases = tuple(_case(entry, i, kind) for i, entry in enumerate(listed))
    if len({c.name for c in cases}) != len(cases):
        raise ValueError("study config: two cases share a name.")
    return cases


def repertoire_source(raw: dict, kind) -> str | None:
    """The ``repertoire`` key: a directory holding a repertoire.npz, for a kind that takes one."""
    source = reading.convert(str | None, raw.get("repertoire"), "study config key 'repertoire'")
    if source is not None and not kind.takes_repertoire:
        takers = " or ".join(k.name for k in KINDS.values() if k.takes_repertoire)
        raise ValueError(f"study config key 'repertoire' starts a {takers} study's third arm; this is a {kind.name} "
                         "study.")
    if source is not None and not (Path(source) / "repertoire.npz").is_file():
        raise ValueError(f"study config key 'repertoire': {source} holds no repertoire.npz.")
    return source


def check_models(config: StudyConfig, backend: str) -> None:
    """Build the model of the config's settings and of every case, refusing one the controls or the validation
    cannot take."""
    run = config.run
    for case in (None, *config.cases):
        try:
            model_of = config.model_for(case, backend)
            parse_controls(run.controls, model_of.control_shape, model_of.control_low, model_of.control_high,
                           model_of.posture_limit_rad)
        except (TypeError, ValueError) as err:
            where = "[model_settings]" if case is None else f"case {case.name!r}"
            raise ValueError(f"study config {where}: {err}") from None
        config.validation.check(model_of, run.chains)


def load(path: Path, smoke: bool = False, backend: str = "auto", chains: int | None = None,
         iterations: int | None = None) -> StudyConfig:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"study config {path} does not exist.")
    return parse(path.read_text(), smoke, backend, chains, iterations)


def _jsonable(config: StudyConfig) -> dict:
    record = json.loads(json.dumps(dataclasses.asdict(config), default=list))
    if record["repertoire"] is None:  # as study_config.json was before studies had a repertoire arm
        del record["repertoire"]
    return record


class Study:
    """One study into its directory: its runs, each validated at its budgets."""

    def __init__(self, config: StudyConfig, out: Path, backend: str = "auto", progress: bool = True,
                 overwrite: bool = False, report: Callable[[str], None] = print):
        self.config, self.out, self.backend, self.progress, self.report = config, Path(out), backend, progress, report
        self.kind = KINDS[config.study]
        runs.prepare_collection(self.out, "study", _jsonable(config), overwrite)
        self.validation = config.validation

    def options(self) -> RunOptions:
        validate = self.validation.validate_chains if self.kind.validates_budgets else 0
        return RunOptions(progress=self.progress, rerun="off", validate_chains=validate,
                          validate_s=self.validation.validate_s, validate_perturbed=self.validation.validate_perturbed)

    def run(self, name: str, case: Case | None, init_from: Path | None = None, from_repertoire: bool = False) -> dict:
        """One run of the study (kept if already finished): its summary, wall time and validated budgets; warm-started
        from the finished run ``init_from``, or (``from_repertoire``) from the config's repertoire."""
        out = self.out / name
        if (out / RESULT_FILE).is_file():
            self.report(f"{name}: finished before, kept ({out})")
            return json.loads((out / RESULT_FILE).read_text())
        if out.exists():
            shutil.rmtree(out)
        config = self.config
        model = config.model_for(case, self.backend)
        run = config.run
        weights = population.resolve_weights(run.model, run.preset)
        chains = population.anneal_population(model, weights, run.chains, run.seed, optimizers.ANNEALER, config.annealing,
                                              run.controls, run.start)
        pick = None
        if init_from is not None:
            chains = finished.warm_start(chains, init_from)
        elif from_repertoire:
            chains, pick = repertoire.warm_start(chains, Path(config.repertoire))
        started = chains.init_from
        self.report(f"{name}: {run.chains} chains, {config.annealing.iterations} iterations"
                    + (f", warm-started from {started}" if started is not None else ""))
        run = experiment.Run.start(chains, out, self.options(), report=self.report)
        snapshots = [self._snapshot(run.state, 0.0)]

        def at_budget(state, elapsed_s):
            if int(state.iteration) in config.budgets:
                snapshots.append(self._snapshot(state, elapsed_s))

        summary = run.complete(at_budget)
        space = chains.search_space
        budgets = []
        for snap in snapshots:
            best_x = snap.pop("best_x")
            if not self.kind.validates_budgets:  # righting is judged from the run's best tables (``righting``)
                budgets.append(snap)
            elif snap["iteration"] == config.annealing.iterations:  # the run's own validation: the same chains and settings
                budgets.append({**snap, **_walking(summary["validation"])})
            else:
                tables = np.asarray(space.render(best_x, np)).reshape((-1,) + model.control_shape)
                budgets.append({**snap, **self._validated(model, tables)})
        result = {"name": name, "case": None if case is None else case.settings, "init_from": started,
                  "repertoire_pick": pick, "summary": {k: summary[k] for k in ("best_energy", "evaluations", "wall_time_s")},
                  "budgets": budgets}
        files.atomic_write_json(out / RESULT_FILE, result)
        return result

    def _snapshot(self, state, elapsed_s: float) -> dict:
        """The lowest-energy chains' solutions at this point of a run, with its iteration, evaluations and time."""
        energy = np.asarray(state.best_energy)
        best = validation.best_chains(energy, [np.arange(len(energy))], self.validation.validate_chains)
        return {"iteration": int(state.iteration), "evaluations": int(np.sum(np.asarray(state.evaluations))),
                "wall_time_s": float(elapsed_s), "best_x": np.asarray(state.best_x)[best]}

    def _validated(self, model, tables) -> dict:
        """Validated speed (BL/s) of the fastest straight (else upright, else any) of ``tables`` over validate_s."""
        return _walking(validation.validate(model, tables, list(range(len(tables))), [""] * len(tables),
                                            self.validation))

    def righting(self, result: dict, case: Case) -> dict:
        """Righting figures of every chain's best table of a finished run, over the scored window and over
        validate_s (re-simulated from its best_controls.npz); how many of the validation's starts (the nominal and
        ``validation.PERTURBATIONS``) the lowest-energy table rights from within the scored window in the reference
        simulator (MuJoCo C); and how far the case's robot departs from the paper's (``RigidConfig.morphology``: each
        changed setting, and the largest relative change)."""
        model = self.config.model_for(case, self.backend)
        saved = np.load(self.out / result["name"] / "best_controls.npz")
        tables = saved["controls"]
        scored = {k: np.asarray(v) for k, v in model.evaluate(tables).items()}
        long = models.variant(model, duration_s=self.validation.validate_s)
        validated = {k: np.asarray(v) for k, v in long.evaluate(tables).items()}

        def figures(terms, seconds):
            righted = terms["righting_time"] < seconds
            times = terms["righting_time"][righted]
            return {"righted_fraction": float(righted.mean()),
                    "median_time_to_right_s": float(np.median(times)) if righted.any() else None,
                    "stays_upright_fraction": float((righted & (terms["upright_after"] >= 0.99)).mean()),
                    "most_upright": float(terms["highest_up"].max())}

        reference = models.variant(model, **model.reference_simulator)
        best = tables[int(np.argmin(saved["best_energy"]))][None]
        starts = [reference] + [models.variant(reference, **settings) for _, settings in validation.PERTURBATIONS]
        righted_starts = sum(bool(start.evaluate(best)["righting_time"][0] < model.config.duration_s)
                             for start in starts)
        morphology = model.config.morphology
        paper = {name: getattr(type(model.config), name) for name in morphology}
        return {"scored": figures(scored, model.config.duration_s),
                "validated": figures(validated, self.validation.validate_s),
                "starts_righted": righted_starts, "starts": len(starts),
                "departure": ", ".join(f"{name} {value:g}" for name, value in morphology.items()) or "none",
                "largest_change": max((abs(value / paper[name] - 1) for name, value in morphology.items()), default=0.0),
                "highest_up": scored["highest_up"].tolist()}

    def validated_elsewhere(self, source: dict, model) -> dict:
        """The validated speed on ``model`` of the best tables of the run in ``source`` (a run's result)."""
        out = self.out / source["name"]
        saved = np.load(out / "best_controls.npz")
        energy = saved["best_energy"]
        best = validation.best_chains(energy, [np.arange(len(energy))], self.validation.validate_chains)
        return self._validated(model, saved["controls"][best])


def _walking(validated: dict) -> dict:
    """What a study keeps of a ``validation.validate`` result: its best chain's speed, straightness, uprightness."""
    return {"validated_speed_body_lengths_per_s": validated["speed_body_lengths_per_s"],
            "straight": validated["straight"], "upright": validated["upright"]}


def run_study(config: StudyConfig, out: Path, backend: str = "auto", progress: bool = True, overwrite: bool = False,
              report: Callable[[str], None] = print) -> dict:
    """Every run of the study, then ``study.json``, ``study.md`` and ``study.png`` in ``out``; returns study.json."""
    study = Study(config, out, backend, progress, overwrite, report)
    summaries, rows = study.kind.runs(study)
    table = format_table(rows, study.kind.columns_of(config))
    record = {"config": _jsonable(config), "versions": results.versions(), "device": str(jax.devices()[0]),
              "rows": rows, "runs": summaries}
    files.atomic_write_json(Path(out) / "study.json", record)
    files.atomic_write_bytes(Path(out) / "study.md", (table + "\n").encode())
    files.atomic_write_bytes(Path(out) / "study.png", study.kind.figure(config, summaries, rows))
    report(table)
    report(f"wrote {Path(out) / 'study.json'}, study.md and study.png")
    return record
