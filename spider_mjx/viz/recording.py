"""Rerun recordings of annealing runs: per-chain time series and 3-D replays of the best gaits.

Timelines: ``iteration`` (chain scalars, one row per annealing chunk) and ``sim_time`` (replays).
Entities: ``chains/cNNN/<series>`` for every series of the run's history (the annealer's: energy,
best_energy, temperature, acceptance_ratio, rejection_ratio, restarts, ...)
and ``replay/cNNN/...`` (the model's :class:`~spider_mjx.models.Drawing`: spheres at its points
and capsules between them, the cephalothorax's frame and path, and the feet on the ground; ``replay/path``: a
steered walk's planned path). Sizes and colours are logged once as static; trajectories are sent as columns.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from spider_mjx import files
from spider_mjx.models import SpiderModel, Trajectory

APPLICATION = "spider_mjx"


def mj_to_rerun_quat(quat_wxyz) -> np.ndarray:
    """MuJoCo quaternions are (w, x, y, z); Rerun's are (x, y, z, w)."""
    q = np.asarray(quat_wxyz)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def blueprint(series: tuple[str, ...]) -> rrb.Blueprint:
    """Open on the 3-D replay beside one time-series view per chain series (an optimizer's ``SERIES``)."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/replay", name="best gaits"),
            rrb.Vertical(*(rrb.TimeSeriesView(origin="/chains", contents=f"/chains/*/{name}", name=name.replace("_", " "))
                           for name in series)),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def open_recording(mode: str, path: Path | None, series: tuple[str, ...] = ()) -> rr.RecordingStream | None:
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


def write_file(path: Path, fill: Callable[[rr.RecordingStream], None], series: tuple[str, ...] = ()) -> None:
    """A recording that ``fill`` logs into, saved beside ``path`` and moved into place (whole or not at all)."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        rec = open_recording("save", tmp, series)
        fill(rec)
        rec.flush()
        rec.disconnect()
        tmp.replace(path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise files.WriteFailed(path, err) from None


def log_path(rec: rr.RecordingStream, points_m: np.ndarray) -> None:
    """A planned path ((N, 2) points on the ground, m) as a line strip under ``replay/path``."""
    strip = np.concatenate([points_m, np.full((len(points_m), 1), 0.002)], axis=-1)
    rec.log("replay/path", rr.LineStrips3D([strip], colors=[[230, 90, 40]], radii=[0.004]), static=True)


def chain_path(chain: int) -> str:
    return f"chains/c{chain:03d}"


def label_chains(rec: rr.RecordingStream, chains: list[int], labels: list[str], series: tuple[str, ...]) -> None:
    for chain, label in zip(chains, labels):
        for name in series:
            rec.log(f"{chain_path(chain)}/{name}", rr.SeriesLines(names=f"c{chain:03d} {label}"), static=True)


def log_chain_history(rec: rr.RecordingStream, history: dict, chains: list[int], series: tuple[str, ...]) -> None:
    """Send (rows, chains) history arrays as columns on the ``iteration`` timeline."""
    iterations = np.asarray(history["iteration"])[:, 0]
    index = [rr.TimeColumn("iteration", sequence=iterations)]
    for chain in chains:
        for name in (name for name in series if name in history):
            values = np.asarray(history[name])[:, chain].astype(np.float64)
            rec.send_columns(f"{chain_path(chain)}/{name}", indexes=index, columns=rr.Scalars.columns(scalars=values))


def _time_index(time_s) -> list:
    return [rr.TimeColumn("sim_time", duration=np.asarray(time_s, np.float64))]


def _rgb(rgba) -> np.ndarray:
    return (np.asarray(rgba)[..., :3] * 255).astype(np.uint8)


def log_replay(rec, root: str, model: SpiderModel, trajectory: Trajectory, offset) -> None:
    """One replay under ``root``: the model's drawing over ``sim_time``, its path and the feet on the ground."""
    drawing = model.drawing
    offset = np.asarray(offset)
    points = np.asarray(trajectory.points_m) + offset  # (T, P, 3)
    frames = points.shape[0]
    index = _time_index(trajectory.time_s)
    shown = np.flatnonzero(drawing.point_radii_m > 0)
    rec.log(f"{root}/points", rr.Points3D.from_fields(radii=drawing.point_radii_m[shown],
                                                      colors=_rgb(drawing.point_rgba[shown])), static=True)
    rec.send_columns(f"{root}/points", indexes=index, columns=rr.Points3D.columns(
        positions=points[:, shown].reshape(-1, 3)).partition(lengths=[len(shown)] * frames))
    segments = points[:, drawing.segments]  # (T, S, 2, 3)
    rec.log(f"{root}/segments", rr.LineStrips3D.from_fields(radii=drawing.segment_radii_m,
                                                            colors=_rgb(drawing.segment_rgba)), static=True)
    rec.send_columns(f"{root}/segments", indexes=index, columns=rr.LineStrips3D.columns(
        strips=list(segments.reshape(-1, 2, 3))).partition(lengths=[len(drawing.segments)] * frames))
    body = np.asarray(trajectory.body_position_m) + offset
    # The cephalothorax's frame over time: its orientation shows whether the spider stays upright.
    rec.send_columns(f"{root}/body", indexes=index, columns=rr.Transform3D.columns(
        translation=body, quaternion=mj_to_rerun_quat(trajectory.body_quaternion)))
    rec.log(f"{root}/body", rr.TransformAxes3D(axis_length=0.05), static=True)
    rec.log(f"{root}/path", rr.LineStrips3D([body], radii=0.002, colors=[[230, 120, 30]]), static=True)
    feet, contact = np.asarray(trajectory.feet_m) + offset, np.asarray(trajectory.foot_contact)
    on_ground = [feet[t][contact[t]] for t in range(frames)]
    lengths = [len(p) for p in on_ground]
    positions = np.concatenate(on_ground) if sum(lengths) else np.zeros((0, 3))
    rec.send_columns(f"{root}/feet_on_ground", indexes=index,
                     columns=rr.Points3D.columns(positions=positions).partition(lengths=lengths))


def log_replays(rec, model: SpiderModel, tables: list, chains: list[int], seconds: float | None = None,
                spacing_m: float = 0.6):
    """Re-simulate each table and log it side by side under ``replay/cNNN``."""
    # Room for a 20-s validation's walk: 10 m ahead, 2 m behind.
    rec.log("replay/floor", rr.Boxes3D(half_sizes=[[6.0, 3.0, 0.0005]], centers=[[4.0, 0.0, -0.0005]],
                                       colors=[[200, 205, 210]], fill_mode="solid"), static=True)
    for rank, (table, chain) in enumerate(zip(tables, chains)):
        trajectory = model.trajectory(np.asarray(table), seconds)
        log_replay(rec, f"replay/c{chain:03d}", model, trajectory, offset=(0.0, rank * spacing_m, 0.0))
