"""The paper's findings as numbers: read the two sweeps' tables and validations, write markdown.

Usage:
    spider-mjx sweep experiments/exp1_pointmass.toml --out runs/exp1
    spider-mjx sweep experiments/exp2_rigid.toml --out runs/exp2
    python experiments/paper_findings.py runs/exp1 runs/exp2 --out data/findings.md

Each finding of the paper is turned into a measurable claim on the best chain of each setting;
the table says whether it holds, and gives beside it the validated figures (spider_mjx.validation:
speed over the validation, heading change, upright) of the settings it is about. "How good is the
best gait" gives the best validated chain of paper-best and walk (Experiment I) and of ev-lateral
and walk (Experiment II): its scored speed, its speed, heading change, drift and uprightness over
the validation, its worst start, cost of transport and gait class.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from spider_mjx import controls, files, models

RANDOM_TABLE_SEED = 0


def read_table(run: Path) -> dict[str, dict]:
    with open(run / "sweep.csv") as f:
        return {row["setting"]: {k: _value(v) for k, v in row.items()} for row in csv.DictReader(f)}


def _value(text: str):
    try:
        return float(text)
    except ValueError:
        return text


def random_roughness(model) -> float:
    """Eu of uniformly random tables: the roughness the annealer starts from."""
    rng = np.random.default_rng(RANDOM_TABLE_SEED)
    tables = rng.uniform(model.control_low, model.control_high, (256,) + model.control_shape)
    return float(np.mean(controls.smoothness(tables, np)))


def claim(finding, measure, numbers, holds, rows: dict) -> dict:
    """One finding; ``rows`` are the sweep-table rows of the settings it is about (their validated figures)."""
    validated = "; ".join(f"{name}: {r['validated_speed_body_lengths_per_s']:.3g}, {r['validated_heading_change_rad']:.2g}, "
                          f"{yes(r['validated_upright'])}" for name, r in rows.items())
    return {"finding": finding, "measure": measure, "numbers": numbers, "holds": "yes" if holds else "no",
            "validated": validated}


def experiment_one(t: dict, model) -> list[dict]:
    rough0 = random_roughness(model)
    v, e, s, best = t["velocity-only"], t["energy-heavy"], t["velocity-heavy"], t["paper-best"]
    speed = lambda r: r["speed_body_lengths_per_s"]
    return [
        claim("I. no Eu: jerky, unrealistic movement", "roughness of velocity-only >= 0.8 x a random table's",
              f"{v['roughness']:.3g} vs random {rough0:.3g}", v["roughness"] >= 0.8 * rough0, {"velocity-only": v}),
        claim("I. Em emphasised: little movement", "speed of energy-heavy < 0.5 x velocity-heavy",
              f"{speed(e):.3g} vs {speed(s):.3g} BL/s", speed(e) < 0.5 * speed(s),
              {"energy-heavy": e, "velocity-heavy": s}),
        claim("I. Ev emphasised: random-looking legs that still propel", "velocity-heavy moves forward, table stays rough",
              f"{speed(s):.3g} BL/s, roughness {s['roughness']:.3g}", speed(s) > 0 and s["roughness"] >= 0.5 * rough0,
              {"velocity-heavy": s}),
        claim("I. Eu 10x Ev, Ev 10x Em: fluid, gait-like", "roughness of paper-best < 0.5 x velocity-only's, still moving",
              f"{best['roughness']:.3g} vs {v['roughness']:.3g}; {speed(best):.3g} BL/s, gait: {best['gait']}",
              best["roughness"] < 0.5 * v["roughness"] and speed(best) > 0, {"paper-best": best}),
    ]


def experiment_two(t: dict, model) -> list[dict]:
    ev, lat, emev, eu = t["ev-only"], t["ev-lateral"], t["em-ev"], t["with-eu"]
    return [
        claim("II. Ev only: frog-like hopping", "airborne fraction of ev-only >= 0.1",
              f"{ev['airborne_fraction']:.3g} ({ev['gait']})", ev["airborne_fraction"] >= 0.1, {"ev-only": ev}),
        claim("II. Ev only: veers left or right", "abs(heading change) > 0.2 rad or abs(drift) > 1 body length",
              f"{ev['heading_change_rad']:.3g} rad, drift {ev['lateral_drift_m']:.3g} m",
              abs(ev["heading_change_rad"]) > 0.2 or abs(ev["lateral_drift_m"]) > model.body_length_m, {"ev-only": ev}),
        claim("II. lateral penalty: straighter", "abs(drift) and abs(heading change) of ev-lateral below ev-only's",
              f"drift {lat['lateral_drift_m']:.3g} vs {ev['lateral_drift_m']:.3g} m; heading "
              f"{lat['heading_change_rad']:.3g} vs {ev['heading_change_rad']:.3g} rad",
              abs(lat["lateral_drift_m"]) < abs(ev["lateral_drift_m"])
              and abs(lat["heading_change_rad"]) < abs(ev["heading_change_rad"]), {"ev-lateral": lat, "ev-only": ev}),
        claim("II. Em + Ev: sinks to the ground and crawls", "body height of em-ev below ev-lateral's",
              f"{emev['height_mean_m']:.4g} vs {lat['height_mean_m']:.4g} m", emev["height_mean_m"] < lat["height_mean_m"],
              {"em-ev": emev}),
        claim("II. + Eu: smoother, only slightly", "roughness of with-eu below ev-lateral's",
              f"{eu['roughness']:.3g} vs {lat['roughness']:.3g}", eu["roughness"] < lat["roughness"], {"with-eu": eu}),
    ]


def best_gait(run: Path, setting: str) -> dict:
    """A setting's best validated chain (the fastest straight one of its validated chains), scored and validated."""
    row = read_table(run)[setting]
    summary = json.loads((run / "summary.json").read_text())
    validated = summary["validation"]
    chain = next(c for c in validated["chains"] if c["chain"] == int(row["validated_chain"]))
    return {
        "model": summary["model"], "setting": setting, "chain": chain["chain"], "seconds": validated["seconds"],
        "scored_speed_body_lengths_per_s": chain["scored_speed_body_lengths_per_s"],
        **{k: chain[k] for k in ("speed_body_lengths_per_s", "heading_change_rad", "lateral_drift_m", "upright",
                                 "straight", "cost_of_transport", "gait")},
        "worst_speed_body_lengths_per_s": chain["worst"]["speed_body_lengths_per_s"],
        "evaluations": summary["evaluations"], "wall_time_s": summary["wall_time_s"], "device": summary["device"],
    }


def yes(value) -> str:
    return "yes" if value in (True, "True") else "no"


def markdown(claims: list[dict], gaits: list[dict]) -> str:
    lines = ["| finding (paper) | measured as | our numbers | holds | validated: speed (BL/s), turn (rad), upright |",
             "|---|---|---|---|---|"]
    lines += [f"| {c['finding']} | {c['measure']} | {c['numbers']} | {c['holds']} | {c['validated']} |" for c in claims]
    seconds = f"{gaits[0]['seconds']:g} s"
    lines += ["", f"| best gait | setting | chain | scored speed (BL/s) | speed over {seconds} (BL/s) | heading change "
              f"(rad) | drift (m) | upright | straight | worst start (BL/s) | cost of transport | gait | evaluations |"
              " wall time (s) | device |", "|---" * 15 + "|"]
    for g in gaits:
        lines.append(f"| {g['model']} | {g['setting']} | {g['chain']} | {g['scored_speed_body_lengths_per_s']:.3g} | "
                     f"{g['speed_body_lengths_per_s']:.3g} | {g['heading_change_rad']:.3g} | "
                     f"{g['lateral_drift_m']:.3g} | {yes(g['upright'])} | {yes(g['straight'])} | "
                     f"{g['worst_speed_body_lengths_per_s']:.3g} | {g['cost_of_transport']:.3g} | {g['gait']} | "
                     f"{g['evaluations']} | {g['wall_time_s']:.0f} | {g['device']} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("exp1", type=Path, help="run directory of experiments/exp1_pointmass.toml")
    parser.add_argument("exp2", type=Path, help="run directory of experiments/exp2_rigid.toml")
    parser.add_argument("--out", type=Path, default=None, help="markdown file to write")
    args = parser.parse_args(argv)
    for run in (args.exp1, args.exp2):
        if not (run / "sweep.csv").is_file():
            parser.error(f"{run / 'sweep.csv'} does not exist; run the sweep first.")
    claims = experiment_one(read_table(args.exp1), models.load("pointmass"))
    claims += experiment_two(read_table(args.exp2), models.load("rigid", backend="mujoco"))
    gaits = [best_gait(args.exp1, "paper-best"), best_gait(args.exp1, "walk"), best_gait(args.exp2, "ev-lateral"),
             best_gait(args.exp2, "walk")]
    text = markdown(claims, gaits)
    if args.out is not None:
        files.atomic_write_bytes(args.out, text.encode())
    print(text)
    return text


if __name__ == "__main__":
    main()
