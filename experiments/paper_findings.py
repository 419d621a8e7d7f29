"""The paper's findings as numbers: read the two sweeps' tables, replay the best gaits, write markdown.

Usage:
    spider-mjx sweep experiments/exp1_pointmass.toml --out runs/exp1
    spider-mjx sweep experiments/exp2_rigid.toml --out runs/exp2
    python experiments/paper_findings.py runs/exp1 runs/exp2 --out data/findings.md

Each finding of the paper is turned into a measurable claim on the best chain of each setting;
the table says whether it holds. "How good is the best gait" replays the best chain of the
paper-best setting (Experiment I) and of ev-lateral (Experiment II, the straight-gait goal) for 20 s (MuJoCo C for the rigid spider) and reports speed, straightness, whether it
stays upright, and cost of transport.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from spider_mjx import controls, gait, models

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


def claim(finding, measure, numbers, holds) -> dict:
    return {"finding": finding, "measure": measure, "numbers": numbers, "holds": "yes" if holds else "no"}


def experiment_one(t: dict, model) -> list[dict]:
    rough0 = random_roughness(model)
    v, e, s, best = t["velocity-only"], t["energy-heavy"], t["velocity-heavy"], t["paper-best"]
    speed = lambda r: r["speed_body_lengths_per_s"]
    return [
        claim("I. no Eu: jerky, unrealistic movement", "roughness of velocity-only >= 0.8 x a random table's",
              f"{v['roughness']:.3g} vs random {rough0:.3g}", v["roughness"] >= 0.8 * rough0),
        claim("I. Em emphasised: little movement", "speed of energy-heavy < 0.5 x velocity-heavy",
              f"{speed(e):.3g} vs {speed(s):.3g} BL/s", speed(e) < 0.5 * speed(s)),
        claim("I. Ev emphasised: random-looking legs that still propel", "velocity-heavy moves forward, table stays rough",
              f"{speed(s):.3g} BL/s, roughness {s['roughness']:.3g}", speed(s) > 0 and s["roughness"] >= 0.5 * rough0),
        claim("I. Eu 10x Ev, Ev 10x Em: fluid, gait-like", "roughness of paper-best < 0.5 x velocity-only's, still moving",
              f"{best['roughness']:.3g} vs {v['roughness']:.3g}; {speed(best):.3g} BL/s, gait: {best['gait']}",
              best["roughness"] < 0.5 * v["roughness"] and speed(best) > 0),
    ]


def experiment_two(t: dict, model) -> list[dict]:
    ev, lat, emev, eu = t["ev-only"], t["ev-lateral"], t["em-ev"], t["with-eu"]
    return [
        claim("II. Ev only: frog-like hopping", "airborne fraction of ev-only >= 0.1",
              f"{ev['airborne_fraction']:.3g} ({ev['gait']})", ev["airborne_fraction"] >= 0.1),
        claim("II. Ev only: veers left or right", "abs(heading change) > 0.2 rad or abs(drift) > 1 body length",
              f"{ev['heading_change_rad']:.3g} rad, drift {ev['lateral_drift_m']:.3g} m",
              abs(ev["heading_change_rad"]) > 0.2 or abs(ev["lateral_drift_m"]) > model.body_length_m),
        claim("II. lateral penalty: straighter", "abs(drift) and abs(heading change) of ev-lateral below ev-only's",
              f"drift {lat['lateral_drift_m']:.3g} vs {ev['lateral_drift_m']:.3g} m; heading "
              f"{lat['heading_change_rad']:.3g} vs {ev['heading_change_rad']:.3g} rad",
              abs(lat["lateral_drift_m"]) < abs(ev["lateral_drift_m"])
              and abs(lat["heading_change_rad"]) < abs(ev["heading_change_rad"])),
        claim("II. Em + Ev: sinks to the ground and crawls", "body height of em-ev below ev-lateral's",
              f"{emev['height_mean_m']:.4g} vs {lat['height_mean_m']:.4g} m", emev["height_mean_m"] < lat["height_mean_m"]),
        claim("II. + Eu: smoother, only slightly", "roughness of with-eu below ev-lateral's",
              f"{eu['roughness']:.3g} vs {lat['roughness']:.3g}", eu["roughness"] < lat["roughness"]),
    ]


def best_gait(run: Path, setting: str, seconds: float = 20.0) -> dict:
    """Replay the lowest-energy chain of one setting of a run for ``seconds`` and measure it."""
    config = json.loads((run / "config.json").read_text())
    summary = json.loads((run / "summary.json").read_text())
    saved = np.load(run / "best_controls.npz")
    labels = np.asarray(config["chain_labels"])
    chains = np.flatnonzero(labels == setting)
    best_chain = int(chains[np.argmin(saved["best_energy"][chains])])
    replay_on_the_cpu = {"backend": "mujoco"} if "backend" in config["model_config"] else {}
    model = models.load_saved(config, duration_s=seconds, **replay_on_the_cpu)
    name = model.name
    terms = {k: float(np.asarray(v)[0]) for k, v in model.evaluate(saved["controls"][best_chain][None]).items()}
    record = model.trajectory(saved["controls"][best_chain])
    scored = record.scored
    quat = record.body_quaternion[scored]
    up_z = 1 - 2 * (quat[:, 1] ** 2 + quat[:, 2] ** 2)  # body z-axis . world z
    # The point-mass body cannot tilt (its up axis is always vertical): it has fallen when it lies on the ground.
    upright = bool(np.all(up_z > 0.5) and np.all(record.body_position_m[scored, 2] > 0.02))
    distance = terms["forward_velocity"] * seconds
    return {
        "model": name, "setting": setting,
        "speed_body_lengths_per_s": terms["forward_velocity"] / model.body_length_m,
        "heading_change_over_20_s_rad": terms["heading_change"],
        "lateral_drift_over_20_s_m": terms["lateral_drift"],
        "upright_and_finite_for_20_s": upright and all(np.isfinite(list(terms.values()))),
        "cost_of_transport": float(gait.cost_of_transport(terms["energy"], model.total_mass_kg, distance)),
        "gait": gait.classify(record.foot_contact[scored]),
        "evaluations": summary["evaluations"], "wall_time_s": summary["wall_time_s"], "device": summary["device"],
    }


def markdown(claims: list[dict], gaits: list[dict]) -> str:
    lines = ["| finding (paper) | measured as | our numbers | holds |", "|---|---|---|---|"]
    lines += [f"| {c['finding']} | {c['measure']} | {c['numbers']} | {c['holds']} |" for c in claims]
    lines += ["", "| best gait | setting | speed (BL/s) | heading change in 20 s (rad) | drift in 20 s (m) | upright 20 s |"
              " cost of transport | gait | evaluations | wall time (s) | device |", "|---" * 11 + "|"]
    for g in gaits:
        lines.append(f"| {g['model']} | {g['setting']} | {g['speed_body_lengths_per_s']:.3g} | "
                     f"{g['heading_change_over_20_s_rad']:.3g} | {g['lateral_drift_over_20_s_m']:.3g} | "
                     f"{'yes' if g['upright_and_finite_for_20_s'] else 'no'} | {g['cost_of_transport']:.3g} | "
                     f"{g['gait']} | {g['evaluations']} | {g['wall_time_s']:.0f} | {g['device']} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> str:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("exp1", type=Path, help="run directory of experiments/exp1_pointmass.toml")
    parser.add_argument("exp2", type=Path, help="run directory of experiments/exp2_rigid.toml")
    parser.add_argument("--out", type=Path, default=None, help="markdown file to write")
    parser.add_argument("--seconds", type=float, default=20.0, help="replay length of the best gaits")
    args = parser.parse_args(argv)
    for run in (args.exp1, args.exp2):
        if not (run / "sweep.csv").is_file():
            parser.error(f"{run / 'sweep.csv'} does not exist; run the sweep first.")
    claims = experiment_one(read_table(args.exp1), models.load("pointmass"))
    claims += experiment_two(read_table(args.exp2), models.load("rigid", backend="mujoco"))
    gaits = [best_gait(args.exp1, "paper-best", args.seconds), best_gait(args.exp2, "ev-lateral", args.seconds)]
    text = markdown(claims, gaits)
    if args.out is not None:
        from spider_mjx import runs

        runs.atomic_write_bytes(args.out, text.encode())
    print(text)
    return text


if __name__ == "__main__":
    main()
