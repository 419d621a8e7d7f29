"""How the rigid spider is drawn: its points (body, hips, knees, ankles, foot tips) at every tick and the MJCF's own
shapes and colours between them."""

from __future__ import annotations

import mujoco
import numpy as np

from spider_mjx.models.contract import Conditions, Drawing, disabled_look
from spider_mjx.models.rigid.config import LEGS, LEG_SEGMENTS, ROOT_BODY
from spider_mjx.models.rigid.mjcf import capsule_ends

def leg_points(m: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    """(T, 33, 3) positions from (T, nq) qpos: the cephalothorax's centre, then the hips, knees, ankles and foot
    tips of every leg (each group in leg order), found from the capsules' ends by name."""
    d = mujoco.MjData(m)
    body = m.body(ROOT_BODY).id
    geoms = [[m.geom(f"{leg}_{segment}").id for leg in LEGS.names] for segment in LEG_SEGMENTS]
    points = np.empty((len(qpos), 1 + LEGS.count * (len(LEG_SEGMENTS) + 1), 3))
    for t, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        points[t, 0] = d.xpos[body]
        for leg in range(LEGS.count):
            hip, _ = capsule_ends(m, d, geoms[0][leg])
            points[t, 1 + leg] = hip
            for j, segment in enumerate(geoms):
                points[t, 1 + LEGS.count * (j + 1) + leg] = capsule_ends(m, d, segment[leg])[1]
    return points


def drawing(m: mujoco.MjModel, conditions: Conditions) -> Drawing:
    """The MJCF's own shapes and colours: the cephalothorax sphere and every leg capsule between its ends (amputated
    legs left out, limp ones grey)."""
    legs = LEGS.count
    radii = np.zeros(1 + legs * (len(LEG_SEGMENTS) + 1), np.float32)
    rgba = np.zeros((len(radii), 4), np.float32)
    body = m.geom(ROOT_BODY)
    radii[0], rgba[0] = body.size[0], body.rgba
    segments, segment_radii, segment_rgba = [], [], []
    for j, segment in enumerate(LEG_SEGMENTS):
        for leg, name in enumerate(LEGS.names):
            geom = m.geom(f"{name}_{segment}")
            start = 1 + leg if j == 0 else 1 + legs * j + leg
            segments.append((start, 1 + legs * (j + 1) + leg))
            segment_radii.append(geom.size[0])
            segment_rgba.append(geom.rgba)
    feet = 1 + legs * len(LEG_SEGMENTS) + np.arange(legs)
    radii[feet] = m.geom(f"{LEGS.names[0]}_{LEG_SEGMENTS[-1]}").size[0]
    rgba[feet] = m.geom(f"{LEGS.names[0]}_{LEG_SEGMENTS[-1]}").rgba
    shapes = Drawing(point_radii_m=radii, point_rgba=rgba, segments=np.asarray(segments),
                    segment_radii_m=np.asarray(segment_radii, np.float32),
                    segment_rgba=np.asarray(segment_rgba, np.float32), foot_points=feet)
    leg_of_point = np.r_[-1, np.tile(np.arange(legs), len(LEG_SEGMENTS) + 1)]
    return disabled_look(shapes, conditions, leg_of_point, np.tile(np.arange(legs), len(LEG_SEGMENTS)))
