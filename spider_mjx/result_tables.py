"""The documented tables of an experiment's outputs, made from its files alone (so the docs are made from data).

``entry_tables(entry_dir, steps)`` is what ``spider-mjx reproduce`` writes beside an entry (``tables.md``) and what
``experiments/tables.py`` puts into docs/: one section per step, by what the step wrote:

* a run directory (``summary.json``): its best chain and, validated, its speed, worst start, gait and walk;
* a sweep's run directory (``sweep.csv``): one row per setting, scored and validated;
* a study, a repertoire or a steered path (``study.md``, ``repertoire.md``, ``steer.json``): their own tables;
* an optimizer comparison (``final.csv``): one row per method and budget, the medians over replicas;
* a benchmark (a JSON of ``rows`` and ``functions``), a memory probe (``experiments/max_chains.py``'s JSON) or a
  Markdown file (the paper's findings, ``experiments/same_bits.py``'s tables): their rows, or as is.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from spider_mjx.tables import Column, markdown_table

RUN_COLUMNS = (Column("model"), Column("optimizer"), Column("chains", "chains", "{:d}"),
               Column("iterations", "iterations", "{:d}"), Column("evaluations", "evaluations", "{:d}"),
               Column("best_energy", "best E", "{:.2f}"), Column("scored", "scored BL/s", "{:.2f}"),
               Column("validated", "validated BL/s", "{:.2f}"), Column("worst", "worst start BL/s", "{:.2f}"),
               Column("gait"), Column("duty", "duty", "{:.2f}"), Column("flight", "flight", "{:.2f}"),
               Column("walks"), Column("wall_s", "wall (s)", "{:.0f}"))
SWEEP_COLUMNS = (Column("setting"), Column("best_E", "best E", "{:.2f}"),
                 Column("speed_body_lengths_per_s", "scored BL/s", "{:.2f}"),
                 Column("validated_speed_body_lengths_per_s", "validated BL/s", "{:.2f}"),
                 Column("validated_worst_speed_body_lengths_per_s", "worst start BL/s", "{:.2f}"),
                 Column("validated_heading_change_rad", "turn (rad)", "{:.2f}"), Column("validated_gait", "gait"),
                 Column("validated_duty_factor", "duty", "{:.2f}"), Column("validated_walks", "walks"))
STEER_COLUMNS = (Column("path"), Column("condition"), Column("arrived"), Column("periods", "periods", "{:d}"),
                 Column("time_over_straight", "time / straight", "{:.2f}"),
                 Column("mean_distance_bl", "mean error (BL)", "{:.2f}"),
                 Column("largest_distance_bl", "largest (BL)", "{:.2f}"), Column("switches", "switches", "{:d}"))
COMPARISON_COLUMNS = (Column("method"), Column("budget", "evaluations per chain", "{:d}"),
                      Column("replicas", "replicas", "{:d}"), Column("best_E", "median best E", "{:.2f}"),
                      Column("best_validated_speed", "median validated BL/s", "{:.2f}"),
                      Column("wall_time_s", "wall (s)", "{:.0f}"))
FUNCTION_COLUMNS = (Column("function"), Column("dim", "D", "{:d}"), Column("method"),
                    Column("median", "median best", "{:.3g}"), Column("best", "best", "{:.3g}"),
                    Column("worst", "worst", "{:.3g}"))
BENCH_COLUMNS = (Column("row"), Column("batch", "batch", "{:d}"),
                 Column("physics_steps_per_s", "physics steps/s", "{:.3g}"),
                 Column("evaluations_per_s", "evaluations/s", "{:.3g}"),
                 Column("ratio_to_mujoco_rollout", "x mujoco.rollout", "{:.2f}"),
                 Column("ratio_to_bare_evaluation", "x bare evaluation", "{:.2f}"),
                 Column("ours_over_evosax_evaluations_per_s", "x evosax SA", "{:.2f}"))

MAX_CHAINS_COLUMNS = (Column("model"), Column("scored_s", "scored s", "{:g}"),
                      Column("per_candidate", "bytes per candidate (one evaluation)"),
                      Column("largest", "largest evaluation (estimate)"), Column("checked"),
                      Column("chunk", "annealing chunk per chain: at once / micro-batches of 1,024"),
                      Column("chains", "chains: at once / micro-batches"))


def _number(text: str):
    """A CSV cell as a number or a bool where it is one."""
    if text in ("True", "False"):
        return text == "True"
    try:
        value = float(text)
    except ValueError:
        return text
    return int(value) if value.is_integer() and "." not in text and "e" not in text.lower() else value


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return [{k: _number(v) for k, v in row.items() if v != ""} for row in csv.DictReader(f)]


def run_row(summary: dict) -> dict:
    """The documented row of one run's ``summary.json``."""
    row = {"model": summary["model"], "optimizer": summary["optimizer"], "chains": summary["chains"],
           "iterations": summary["iterations"], "evaluations": summary["evaluations"],
           "best_energy": summary["best_energy"], "scored": summary["speed_body_lengths_per_s"],
           "wall_s": summary["wall_time_s"]}
    validation = summary.get("validation")
    if validation and validation.get("chains"):
        best = next(c for c in validation["chains"] if c["chain"] == validation["best_chain"])
        row.update({"validated": best["speed_body_lengths_per_s"], "worst": best["worst"]["speed_body_lengths_per_s"],
                    "gait": best["gait"], "duty": best["duty_factor"], "flight": best["flight_fraction"],
                    "walks": best["walks"]})
    return row


def comparison_rows(final: list[dict]) -> list[dict]:
    """The medians over replicas of each method and budget of an optimizer comparison's ``final.csv``."""
    groups: dict[tuple, list[dict]] = {}
    for row in final:
        groups.setdefault((row["method"], row["budget"]), []).append(row)
    return [{"method": method, "budget": budget, "replicas": len(rows),
             **{key: float(np.median([r[key] for r in rows])) for key in ("best_E", "best_validated_speed",
                                                                           "wall_time_s")}}
            for (method, budget), rows in groups.items()]


def _bytes(n: float) -> str:
    return f"{n / 1e3:.3g} kB" if n < 1e6 else f"{n / 1e6:.3g} MB" if n < 1e9 else f"{n / 1e9:.3g} GB"


def _count(n: int) -> str:
    return f"{n:,}" if n < 100_000 else f"{n / 1e3:.3g} k" if n < 1e6 else f"{n / 1e6:.3g} M"


def _check(check: dict) -> str:
    """One probe of ``experiments/max_chains.py``: ran (its seconds), out of memory, or compiled and not run."""
    size = _count(check["batch"])
    if not check.get("ran"):
        return f"{size} compiled, not run" if check.get("compiled") else f"{size} not run"
    if not check.get("fits", True):
        return f"{size} out of memory"
    seconds = check.get("run_s", check.get("seconds_with_compile"))
    return f"{size} ran ({seconds:.2g} s{'' if 'run_s' in check else ' with its compile'})"


def max_chains_rows(result: dict) -> list[dict]:
    """``experiments/max_chains.py``'s rows in words: what one evaluation and an annealing chunk need per candidate
    and chain, and how many fit the device's memory (``-`` where the probe did not analyse a chunk)."""
    rows = []
    for row in result["rows"]:
        chunks = row.get("annealer", [])
        rows.append({"model": row["model"], "scored_s": row["scored_s"],
                     "per_candidate": _bytes(row["evaluation_bytes_per_candidate"]),
                     "largest": _count(row["max_chains_one_evaluation_estimate"]),
                     "checked": "; ".join(_check(c) for c in row["checks"]),
                     "chunk": " / ".join(_bytes(c["chunk_bytes_per_chain"]) for c in chunks) or "-",
                     "chains": " / ".join(_count(c["max_chains_estimate"]) for c in chunks) or "-"})
    return rows


def worded_table(rows: list[dict], columns) -> str:
    """``rows`` as a Markdown table of ``columns``, a yes or no for each flag."""
    worded = [{k: ("yes" if v is True else "no" if v is False else v) for k, v in row.items()} for row in rows]
    return markdown_table(worded, columns)


def fenced(text: str) -> str:
    return "```text\n" + text.rstrip("\n") + "\n```"


def step_table(path: Path) -> str:
    """The table (Markdown) of what one step wrote at ``path``; one sentence where it wrote nothing of a kind above."""
    if path.is_file() and path.suffix == ".md":
        return path.read_text().strip()
    if path.is_file() and path.suffix == ".json":
        result = json.loads(path.read_text())
        parts = [f"device: {result.get('device', 'unknown')}"]
        if result.get("rows") and "evaluation_bytes_per_candidate" in result["rows"][0]:
            parts.append(markdown_table(max_chains_rows(result), MAX_CHAINS_COLUMNS)
                         + f"\n\n(XLA's limit on the device: {_bytes(result['bytes_limit'])}.)")
        elif result.get("rows"):
            parts.append(worded_table(result["rows"], BENCH_COLUMNS))
        if result.get("functions"):
            parts.append(worded_table(result["functions"], FUNCTION_COLUMNS))
        return "\n\n".join(parts)
    for name, make in (("sweep.csv", lambda p: worded_table(read_csv(p), SWEEP_COLUMNS)),
                       ("summary.json", lambda p: worded_table([run_row(json.loads(p.read_text()))], RUN_COLUMNS)),
                       ("study.md", lambda p: fenced(p.read_text())),
                       ("repertoire.md", lambda p: fenced(p.read_text())),
                       ("steer.json", lambda p: worded_table([json.loads(p.read_text())], STEER_COLUMNS)),
                       ("final.csv", lambda p: worded_table(comparison_rows(read_csv(p)), COMPARISON_COLUMNS))):
        if (path / name).is_file():
            return make(path / name)
    return f"({path.name} holds no table.)"


def entry_tables(entry_dir: Path, steps: Sequence, heading: str = "####") -> str:
    """Every step's table of one entry (``steps``: its ``reproduce.Step``\\ s), each under the step's name as a
    ``heading`` of Markdown."""
    return "\n\n".join(f"{heading} {step.out}\n\n{step_table(Path(entry_dir) / step.out)}" for step in steps) + "\n"
