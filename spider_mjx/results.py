"""The results of a run: its best chains validated, every result file, ``summary.json`` (last) and the printed table.

:func:`finish` is the last stage of ``experiment.Run``: it validates the best chains of each objective setting over
a longer window and from perturbed starts (``spider_mjx.validation``), writes the best controls, the histories,
the table of a run of several objective settings (``sweep.csv``: one row per setting), the Rerun recording with
the validated replays, then ``summary.json``, and prints the summary. The units, tables and sentences of a summary
are here too (``spider_mjx.finished`` reports a finished run's chains with them).
"""

from __future__ import annotations

import dataclasses
import platform
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

import jax
import mujoco
import numpy as np

import spider_mjx
from spider_mjx import driver, files, gait, objective, optimizers, validation
from spider_mjx.models import SpiderModel
from spider_mjx.population import Population
from spider_mjx.tables import Column, format_table
from spider_mjx.viz import recording


class ResultOptions(Protocol):
    """What ``finish`` reads of a run's options (``experiment.RunOptions``)."""

    validation: validation.ValidationConfig
    rerun: str
    replays: int
    top: int


@dataclasses.dataclass(frozen=True)
class Session:
    """How long a run has optimised and how much it evaluated before this session (``summary.json``'s timings)."""

    elapsed_before_s: float
    """Seconds of optimisation in earlier sessions."""
    wall_time_s: float
    """Seconds of optimisation in this session."""
    evaluations_before: int
    """Evaluations of the state this session started from."""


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
            **{f"w_{k}" if k in objective.TERMS else k: float(population.chain_weights[best][i])
               for i, k in enumerate(objective.COLUMNS)},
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
            "gait": gait.classify(contact, model.legs),
        }
        row.update({key: values[best] for key, values in population.config.chain_settings().items()})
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


@dataclasses.dataclass(frozen=True)
class Best:
    """A finished run's best chains: every chain's best table and searched vector, the order of their energies, and
    one summary row per chain (lowest energy first, validated figures where validated)."""

    energy: np.ndarray
    order: np.ndarray
    searched: np.ndarray
    controls: np.ndarray
    rows: list[dict]
    validated: dict | None


def best_of(population: Population, result: driver.Result, options: ResultOptions, report) -> Best:
    """The best chains of ``result``, their tables rendered and the best of each setting validated."""
    model, chains = population.model, population.chains
    energy = np.asarray(result.best_energy)
    order = np.argsort(energy)
    terms = jax.device_get(result.best_aux)
    rows = [{"chain": int(i), "E": float(energy[i]), **term_row(terms, i, model.body_length_m)} for i in order]
    searched = np.asarray(result.best_x)
    controls = np.asarray(population.search_space.render(searched, np)).reshape((chains,) + model.control_shape)
    validated = validate_best(population, energy, controls, options.validation, report,
                              np.asarray(terms["forward_velocity"]) / model.body_length_m)
    by_chain = {r["chain"]: r for r in validated["chains"]} if validated else {}
    for row in rows:
        if row["chain"] in by_chain:
            row.update(validated_cells(by_chain[row["chain"]]))
    return Best(energy, order, searched, controls, rows, validated)


def summary_of(population: Population, result: driver.Result, best: Best, session: Session, history: dict) -> dict:
    """``summary.json``: the best chain, its terms and weights, the run's size and timings, the optimizer's own
    figures (``run_figures``), the families of each setting (an optimizer that counts them) and the validation."""
    model, chain = population.model, int(best.order[0])
    top = best.rows[0]
    summary = {
        "command": population.command, "model": model.name, "optimizer": population.optimizer,
        "controls": population.controls, "best_chain": chain, "best_label": population.chain_labels[chain],
        "best_energy": float(best.energy[chain]), "evaluations": result.evaluations,
        "forward_velocity_m_per_s": top["forward_velocity_m_per_s"],
        "speed_body_lengths_per_s": top["speed_body_lengths_per_s"], "best_terms": top,
        "weights_of_best": dict(zip(objective.COLUMNS, map(float, population.chain_weights[chain]))),
        "term_scales": model.term_scales, "body_length_m": model.body_length_m, "chains": population.chains,
        "iterations": population.config.iterations, "seed": population.seed,
        "wall_time_s": session.elapsed_before_s + session.wall_time_s,
        "wall_time_this_session_s": session.wall_time_s,
        "evaluations_per_s": (result.evaluations - session.evaluations_before) / session.wall_time_s,
        **optimizers.module(population.optimizer).run_figures(result.state),
        "device": str(jax.devices()[0]), "versions": versions(),
    }
    if "families" in history:  # an optimizer that counts them (the annealer): each setting's at the last chunk
        summary["families"] = [int(history["families"][-1][chains[0]]) for chains in population.setting_chains()]
    if best.validated:
        summary["validation"] = best.validated
    return summary


def finish(population: Population, result: driver.Result, out: Path, options: ResultOptions, session: Session,
           history: dict, logged: list[int], live, report: Callable[[str], None]) -> dict:
    """Every result file and ``summary.json`` (last) of a run into ``out``, the best chains printed; returns the
    summary. ``logged`` are the chains whose series the recording holds, ``live`` a spawned viewer (or None)."""
    best = best_of(population, result, options, report)
    summary = summary_of(population, result, best, session, history)
    coefficients = {} if population.search_space.searches_table else {"coefficients": best.searched}
    files.atomic_write_npz(out / "best_controls.npz", controls=best.controls, best_energy=best.energy,
                           weights=population.chain_weights, **coefficients)
    files.atomic_write_npz(out / "history.npz", **history)
    if population.sweep is not None:
        table = settings_table(population, result, best.controls, best.validated["chains"] if best.validated else [])
        files.atomic_write_csv(out / "sweep.csv", table)
        summary["settings"] = len(table)
        report(format_settings(table))
    write_replays(population, best, out, options, history, logged, live)
    files.atomic_write_json(out / "summary.json", summary)
    report_summary(population, summary, best, options, session, result, out, report)
    return summary


def write_replays(population: Population, best: Best, out: Path, options: ResultOptions, history: dict,
                  logged: list[int], live) -> None:
    """The validated best chain, then the lowest energies, replayed for the validation's seconds: into the run's
    recording, or the spawned viewer."""
    model, validated = population.model, best.validated
    first = [validated["best_chain"]] if validated else []
    replayed = list(dict.fromkeys(first + [int(i) for i in best.order]))[: options.replays]
    seconds = validated["seconds"] if validated else None
    tables = [best.controls[i] for i in replayed]
    if options.rerun == "save" and jax.process_index() == 0:
        labels = [population.chain_labels[i] for i in logged]
        write_recording(out / "recording.rrd", model, history, logged, labels, tables, replayed,
                        optimizers.module(population.optimizer).SERIES, seconds)
    elif live is not None:
        recording.log_replays(live, model, tables, replayed, seconds)
        live.flush()


def report_summary(population: Population, summary: dict, best: Best, options: ResultOptions, session: Session,
                   result: driver.Result, out: Path, report: Callable[[str], None]) -> None:
    """The best chains' table and the sentences of the best chain, its families and its validation."""
    report(format_table(best.rows[: options.top], SUMMARY_COLUMNS + VALIDATED_COLUMNS))
    report(f"best chain {summary['best_chain']} ({summary['best_label']}): E = {summary['best_energy']:.4g}, forward "
           f"{summary['forward_velocity_m_per_s']:.4f} m/s ({summary['speed_body_lengths_per_s']:.3f} body "
           f"lengths/s); {result.evaluations} evaluations, {session.wall_time_s:.1f} s this session; wrote {out}")
    if "families" in summary:
        report(families_sentence(summary["families"], population.chains_per_setting, population.setting_chains(),
                                 population.chain_labels))
    if best.validated:
        report(validation_sentence(best.validated))
