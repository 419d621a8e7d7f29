"""Can the rigid spider lever itself over from its back? A quasi-static analysis of rolling over its legs.

Usage:
    python experiments/righting_statics.py --out data/studies/righting_statics.json
    python experiments/righting_statics.py --hip-pitch-range-deg 60 --motor-torque-n-m 1.2   # another robot
    python experiments/righting_statics.py --right 0   # the left legs push, the right ones stay at rest

The spider lies on its back (every leg capsule touching the ground, as the righting study simulates it). The legs
of one side (L1..L4) pitch together to an angle q, those of the other side (R1..R4) to ``right x q`` (-1: the two
sides turn the legs as one star about the body's forward axis; 0: the left legs push alone), every yaw at 0; for each q
the body rests, rolled about the forward axis, where its centre of mass is lowest with its lowest point on the
ground (MuJoCo kinematics of the model, rolls in 0.5-degree steps). Moving q slowly, the body follows its nearest
resting roll; where that rest disappears, it tips into another. The torque the eight pitch motors must give together
to hold q there is the derivative of the potential energy along the path, dU/dq (virtual work), against their limit,
8 x ``motor_torque_n_m``. The robot rights itself statically if some q within the hip range tips it into the upright
basin (up-axis component above 0.5) with the torque needed on the way within the limit.

Prints the table of the path (q, resting roll, up-axis component, centre-of-mass height, torque needed, limit) and
whether it rights; writes it as JSON.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import mujoco
import numpy as np

from spider_mjx import files, terrain
from spider_mjx.legs import SPIDER
from spider_mjx.models import rigid
from spider_mjx.models.rigid.config import MORPHOLOGY_LIMITS

GRAVITY_M_S2 = 9.81
ROLLS_DEG = np.arange(0.0, 360.0, 0.5)
"""Rolls of the body about its forward axis: 0 upright, 180 on its back."""
UPRIGHT_UP = 0.5
"""The body counts as righted once its up axis is within 60 degrees of vertical (``objective.UPRIGHT_MIN``)."""


def potential(model, q: float, right: float) -> np.ndarray:
    """(rolls,) the spider's potential energy (J) at every roll with the left pitches at q and the right at
    ``right x q``, each configuration lowered onto the ground."""
    m, d = model.mj_model, mujoco.MjData(model.mj_model)
    qpos = model.layout.home_qpos.copy()
    for leg in SPIDER.names:
        qpos[m.jnt_qposadr[m.joint(f"{leg}_hip_pitch").id]] = q if SPIDER.is_left(SPIDER.names.index(leg)) else right * q
    mass = float(m.body_subtreemass[m.body(rigid.ROOT_BODY).id])
    energy = np.zeros(len(ROLLS_DEG))
    for i, roll in enumerate(np.radians(ROLLS_DEG)):
        qpos[3:7] = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
        qpos[2] = 0.5
        clearance = rigid.ground_clearance(m, qpos, terrain.Terrain())
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        height = float(d.subtree_com[m.body(rigid.ROOT_BODY).id][2]) - clearance
        energy[i] = mass * GRAVITY_M_S2 * height
    return energy


def rest_from(energy: np.ndarray, start: int) -> int:
    """The roll index of the local minimum of ``energy`` (periodic) reached by descending from ``start``."""
    i, n = start, len(energy)
    while True:
        better = min(((i - 1) % n, (i + 1) % n), key=lambda j: energy[j])
        if energy[better] >= energy[i]:
            return i
        i = better


def path(model, right: float, steps: int = 61) -> list[dict]:
    """The quasi-static path from q = -range to +range, the body resting on its back at the start."""
    limit = model.config.hip_limits_rad[1]
    qs = np.linspace(-limit, limit, steps)
    energies = [potential(model, q, right) for q in qs]
    rest = rest_from(energies[0], int(np.searchsorted(ROLLS_DEG, 180.0)))
    rows = []
    for k, (q, energy) in enumerate(zip(qs, energies)):
        rest = rest_from(energy, rest)
        rows.append({"pitch_deg": math.degrees(q), "roll_deg": float(ROLLS_DEG[rest]),
                     "up": math.cos(math.radians(ROLLS_DEG[rest])), "energy_j": float(energy[rest])})
    for k, row in enumerate(rows):
        lo, hi = max(k - 1, 0), min(k + 1, len(rows) - 1)
        row["torque_needed_n_m"] = (rows[hi]["energy_j"] - rows[lo]["energy_j"]) / (qs[hi] - qs[lo])
        row["torque_limit_n_m"] = SPIDER.count * model.config.motor_torque_n_m  # the eight pitch motors
    return rows


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for name in MORPHOLOGY_LIMITS:
        parser.add_argument("--" + name.replace("_", "-"), type=float, default=None)
    parser.add_argument("--right", type=float, default=-1.0, help="the right legs' pitch per unit of the left's")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    morphology = {name: getattr(args, name) for name in MORPHOLOGY_LIMITS if getattr(args, name) is not None}
    model = rigid.load(backend="mujoco", whole_legs_collide=True, **morphology)
    rows = path(model, args.right)
    mass = model.total_mass_kg
    print(f"robot {morphology or 'of the paper'}: {mass:.3f} kg, weight {mass * GRAVITY_M_S2:.2f} N; right legs at "
          f"{args.right:g} x the left's pitch")
    print("pitch deg | resting roll deg | up axis | COM height m | torque needed N m | limit N m")
    for row in rows[::5]:
        height = row["energy_j"] / (mass * GRAVITY_M_S2)
        print(f"{row['pitch_deg']:9.1f} | {row['roll_deg']:16.1f} | {row['up']:7.2f} | {height:12.4f} | "
              f"{row['torque_needed_n_m']:17.3f} | {row['torque_limit_n_m']:9.2f}")
    within = [r for r in rows if abs(r["torque_needed_n_m"]) <= r["torque_limit_n_m"]]
    righted = next((r for r in rows if r["up"] >= UPRIGHT_UP), None)
    reachable = righted is not None and all(abs(r["torque_needed_n_m"]) <= r["torque_limit_n_m"]
                                            for r in rows if r["pitch_deg"] <= righted["pitch_deg"])
    most = max(rows, key=lambda r: r["up"])
    print(f"most upright on the path: up {most['up']:.2f} (roll {most['roll_deg']:.1f} deg) at pitch "
          f"{most['pitch_deg']:.1f} deg; largest torque needed {max(abs(r['torque_needed_n_m']) for r in rows):.2f} "
          f"N m of {rows[0]['torque_limit_n_m']:.2f}; rights itself statically: {'yes' if reachable else 'no'}")
    result = {"morphology": morphology, "right": args.right, "mass_kg": mass, "rights": reachable, "within_limit": len(within),
              "most_upright": most, "path": rows}
    if args.out is not None:
        files.atomic_write_json(args.out, result)
    return result


if __name__ == "__main__":
    main()
