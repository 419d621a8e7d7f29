"""Rerun recordings of annealing runs: per-chain time series and 3-D replays of the best gaits.

Timelines: ``iteration`` (chain scalars, one row per annealing chunk) and ``sim_time`` (replays).
Entities: ``chains/cNNN/<series>`` for every series of the run's history (the annealer's: energy,
best_energy, temperature, acceptance_ratio, rejection_ratio, restarts, ...)
and ``replay/cNNN/...`` (point masses and legs for the point-mass spider; one transform per rigid
body with its sphere and capsules for the rigid spider; the cephalothorax path and the feet on
the ground for both). Geometry is logged once as static; trajectories are sent as columns.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from spider_mjx.anneal import SERIES as CHAIN_SERIES  # the annealer's; other optimizers pass their own
from spider_mjx.models.pointmass import LEG_POINT_CHAINS
APPLICATION = "spider_mjx"


def mj_to_rerun_quat(quat_wxyz) -> np.ndarray:
    """MuJoCo quaternions are (w, x, y, z); Rerun's are (x, y, z, w)."""
    q = np.asarray(quat_wxyz)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def blueprint(series=CHAIN_SERIES) -> rrb.Blueprint:
    """Open on the 3-D replay beside one time-series view per chain series."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/replay", name="best gaits"),
            rrb.Vertical(*(rrb.TimeSeriesView(origin="/chains", contents=f"/chains/*/{name}", name=name.replace("_", " "))
                           for name in series)),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def open_recording(mode: str, path: Path | None, series=CHAIN_SERIES) -> rr.RecordingStream | None:
    """A recording stream that saves to ``path`` (mode 'save') or feeds a viewer ('spawn')."""
    if mode == "off":
        return None
    rec = rr.RecordingStream(APPLICATION)
    if mode == "save":
        rec.save(path, default_blueprint=blueprint(series))
    elif mode == "spawn":
        rec.spawn(default_blueprint=blueprint(series))
    else:
        raise ValueError(f"rerun mode must be save, spawn or off, got {mode!r}.")
    rec.log("replay", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    return rec


def chain_path(chain: int) -> str:
    return f"chains/c{chain:03d}"


def label_chains(rec: rr.RecordingStream, chains: list[int], labels: list[str], series=CHAIN_SERIES) -> None:
    for chain, label in zip(chains, labels):
        for name in series:
            rec.log(f"{chain_path(chain)}/{name}", rr.SeriesLines(names=f"c{chain:03d} {label}"), static=True)


def log_chain_history(rec: rr.RecordingStream, history: dict, chains: list[int], series=CHAIN_SERIES) -> None:
    """Send (rows, chains) history arrays as columns on the ``iteration`` timeline."""
    iterations = np.asarray(history["iteration"])[:, 0]
    index = [rr.TimeColumn("iteration", sequence=iterations)]
    for chain in chains:
        for name in (name for name in series if name in history):
            values = np.asarray(history[name])[:, chain].astype(np.float64)
            rec.send_columns(f"{chain_path(chain)}/{name}", indexes=index, columns=rr.Scalars.columns(scalars=values))


def _time_index(time_s) -> list:
    return [rr.TimeColumn("sim_time", duration=np.asarray(time_s, np.float64))]


def _log_path_and_contacts(rec, root: str, time_s, body_xyz, feet_xyz, contact) -> None:
    rec.log(f"{root}/path", rr.LineStrips3D([body_xyz], radii=0.002, colors=[[230, 120, 30]]), static=True)
    on_ground = [feet_xyz[t][contact[t]] for t in range(len(time_s))]
    lengths = [len(p) for p in on_ground]
    positions = np.concatenate(on_ground) if sum(lengths) else np.zeros((0, 3))
    rec.send_columns(f"{root}/feet_on_ground", indexes=_time_index(time_s),
                     columns=rr.Points3D.columns(positions=positions).partition(lengths=lengths))


def log_pointmass_replay(rec, root: str, model, record: dict, offset) -> None:
    """Point masses and legs (body-hip-knee-ankle-foot strips) of one point-mass replay."""
    positions = np.asarray(record["positions"]) + np.asarray(offset)  # (T, 33, 3)
    time_s, frames = record["time_s"], positions.shape[0]
    radii = np.where(np.arange(33) == 0, 0.012, 0.005).astype(np.float32)
    rec.log(f"{root}/points", rr.Points3D.from_fields(radii=radii, colors=[[90, 60, 40]]), static=True)
    rec.send_columns(f"{root}/points", indexes=_time_index(time_s),
                     columns=rr.Points3D.columns(positions=positions.reshape(-1, 3)).partition(lengths=[33] * frames))
    strips = positions[:, LEG_POINT_CHAINS]  # (T, 8 legs, 5, 3)
    rec.log(f"{root}/legs", rr.LineStrips3D.from_fields(radii=0.002, colors=[[120, 80, 50]]), static=True)
    rec.send_columns(f"{root}/legs", indexes=_time_index(time_s),
                     columns=rr.LineStrips3D.columns(strips=list(strips.reshape(-1, 5, 3))).partition(lengths=[8] * frames))
    _log_path_and_contacts(rec, root, time_s, positions[:, 0], positions[:, 25:33], np.asarray(record["foot_contact"]))


def log_rigid_replay(rec, root: str, model, record: dict, offset) -> None:
    """One transform per body over time, with its sphere and capsules logged once as static."""
    import mujoco

    m = model.mj_model
    d = mujoco.MjData(m)
    qpos = np.asarray(record["qpos"])
    frames = qpos.shape[0]
    xpos = np.empty((frames, m.nbody, 3))
    xquat = np.empty((frames, m.nbody, 4))
    for t in range(frames):
        d.qpos[:] = qpos[t]
        mujoco.mj_kinematics(m, d)
        xpos[t], xquat[t] = d.xpos, d.xquat
    xpos += np.asarray(offset)
    time_s = record["time_s"]
    for b in range(1, m.nbody):
        body = f"{root}/bodies/{m.body(b).name}"
        rec.send_columns(body, indexes=_time_index(time_s), columns=rr.Transform3D.columns(
            translation=xpos[:, b], quaternion=mj_to_rerun_quat(xquat[:, b])))
        for g in np.flatnonzero(m.geom_bodyid == b):
            geom = m.geom(g)
            color = (np.asarray(geom.rgba[:3]) * 255).astype(np.uint8)
            if geom.type == mujoco.mjtGeom.mjGEOM_SPHERE:
                shape = rr.Ellipsoids3D(half_sizes=[[geom.size[0]] * 3], centers=[geom.pos], colors=[color],
                                        fill_mode="solid")
            elif geom.type == mujoco.mjtGeom.mjGEOM_CAPSULE:
                # A MuJoCo capsule is centred on its frame; a Rerun capsule starts at its origin along +Z.
                rotation = np.empty(9)
                mujoco.mju_quat2Mat(rotation, geom.quat)
                start = geom.pos - rotation.reshape(3, 3)[:, 2] * geom.size[1]
                shape = rr.Capsules3D(lengths=[2 * geom.size[1]], radii=[geom.size[0]], translations=[start],
                                      quaternions=[mj_to_rerun_quat(geom.quat)], colors=[color])
            else:
                continue
            rec.log(f"{body}/{geom.name}", shape, static=True)
    body_xyz = np.asarray(record["body"]) + np.asarray(offset)
    foot_sites = [m.site(f"{leg}_foot").id for leg in model.leg_names]
    feet = np.empty((frames, len(foot_sites), 3))
    for t in range(frames):
        d.qpos[:] = qpos[t]
        mujoco.mj_kinematics(m, d)
        feet[t] = d.site_xpos[foot_sites]
    _log_path_and_contacts(rec, root, time_s, body_xyz, feet + np.asarray(offset), np.asarray(record["foot_contact"]))


def log_replays(rec, model, tables: list, chains: list[int], seconds: float | None = None, spacing_m: float = 0.6):
    """Re-simulate each table and log it side by side under ``replay/cNNN``."""
    log = log_pointmass_replay if model.name == "pointmass" else log_rigid_replay
    rec.log("replay/floor", rr.Boxes3D(half_sizes=[[3.0, 3.0, 0.0005]], centers=[[1.0, 0.0, -0.0005]],
                                       colors=[[200, 205, 210]], fill_mode="solid"), static=True)
    for rank, (table, chain) in enumerate(zip(tables, chains)):
        record = model.trajectory(np.asarray(table), seconds)
        log(rec, f"replay/c{chain:03d}", model, record, offset=(0.0, rank * spacing_m, 0.0))
