"""Steering along a path with a repertoire of gaits: a state machine that switches gait at period boundaries.

``spider-mjx steer DIR --path square:SIDE_BL | figure-eight:R_BL | waypoints.csv`` walks the spider of a finished
repertoire (``spider_mjx.repertoire``, in ``DIR``) along a path. The gait set is that of the repertoire's condition
whose settings are the ones asked for (``--terrain``, ``--disabled-legs``, ...; the model's own: the first
condition that changes nothing). At every control-period boundary the state machine reads the body's pose and
picks the cell whose *measured* behaviour (its validated turn rate and speed along its heading) best follows a
pure-pursuit arc to a point ``lookahead_bl`` ahead on the path: the arc's curvature is 2 sin(alpha) / L for a
heading error alpha to a point L away, so the wanted turn rate at a cell's speed v is 2 v sin(alpha) / L; the pick
minimises the miss of that turn rate (rad/s) plus ``SPEED_PREFERENCE`` times the speed it gives up against the
fastest cell (BL/s). The next period plays that cell's table from the same phase (the tables concatenated,
``SpiderModel.sequenced``), and the walk is simulated from its start again with the sequence so far, so that every
pick sees the physics' own pose. The walk ends when the body is within ``arrive_bl`` of the path's end having passed
its every part, or after ``max_periods``.

Paths are in body lengths, starting at the body's start position along its start heading (+x): ``square:SIDE``
(counter-clockwise, the first side straight ahead), ``figure-eight:R`` (a circle of radius R to the left, then one
to the right, through the start), or a CSV of waypoints with the header ``x_bl,y_bl`` (the start is prepended).

What it writes (``--out``): ``steer.json`` (the summary: mean and largest distance to the path in body lengths,
time, switches, the straight gait's time for the same length, each period's pick), ``path.png`` (the planned and
followed path), ``timeline.png`` (the gait of every period), ``steer.rrd`` (a Rerun recording of the walk and the
path), with ``--mp4`` a video of the walk, and, where the model has a reference simulator (MJX's is MuJoCo C), the same sequence replayed there and
its largest distance from the walk.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from spider_mjx import experiment, files, finished, models, repertoire
from spider_mjx.models.contract import quaternion_yaw, settings_from_json
from spider_mjx.viz import plots, recording, video

SPEED_PREFERENCE = 0.2
"""rad/s of turn-rate miss worth one body length per second of speed given up (the pick's trade)."""
KINDS = ("square", "figure-eight")
"""The named path kinds (any other --path is a CSV file of waypoints)."""
CIRCLE_POINTS = 72
"""Points of each circle of a figure-eight."""


@dataclasses.dataclass(frozen=True)
class SteerConfig:
    """How the state machine follows a path."""

    path: str
    """The path: square:SIDE_BL (counter-clockwise), figure-eight:R_BL, or a CSV of waypoints (columns x_bl,y_bl)."""
    lookahead_bl: float = 2.0
    """How far ahead on the path the pursuit aims (body lengths)."""
    arrive_bl: float = 1.0
    """Within this distance of the path's end (body lengths) the walk has arrived."""
    max_periods: int | None = None
    """The most control periods walked (None: twice the straight gait's time for the path's length)."""

    def __post_init__(self):
        for name in ("lookahead_bl", "arrive_bl"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f"`{name}` must be a positive number of body lengths, got {value!r}.")
        if self.max_periods is not None and (isinstance(self.max_periods, bool) or not isinstance(self.max_periods, int)
                                             or self.max_periods < 1):
            raise ValueError(f"`max_periods` must be a positive integer, got {self.max_periods!r}.")


def _size(spec: str, kind: str) -> float:
    try:
        value = float(spec)
    except ValueError:
        value = float("nan")
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"`path` {kind}:{spec} needs a positive size in body lengths, e.g. {kind}:10.")
    return value


def waypoints(path: str) -> np.ndarray:
    """(N, 2) points of the path in body lengths from its start at the origin (one sentence if it cannot be read)."""
    kind, _, size = path.partition(":")
    if kind == "square":
        side = _size(size, kind)
        return np.array([[0, 0], [side, 0], [side, side], [0, side], [0, 0]], float)
    if kind == "figure-eight":
        radius = _size(size, kind)
        turn = np.linspace(0, 2 * np.pi, CIRCLE_POINTS + 1)
        left = np.stack([radius * np.sin(turn), radius * (1 - np.cos(turn))], axis=-1)
        right = np.stack([radius * np.sin(turn), -radius * (1 - np.cos(turn))], axis=-1)
        return np.concatenate([left, right[1:]])
    file = Path(path)
    if not file.is_file() or file.suffix.lower() != ".csv":
        raise ValueError(f"`path` {path!r} is neither {' nor '.join(k + ':SIZE' for k in KINDS)} nor a CSV file of "
                         "waypoints.")
    with file.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    if not rows or set(rows[0]) != {"x_bl", "y_bl"}:
        raise ValueError(f"`path` {path}: a waypoints file needs the header x_bl,y_bl and at least one row.")
    try:
        points = np.array([[float(r["x_bl"]), float(r["y_bl"])] for r in rows])
    except (TypeError, ValueError):
        raise ValueError(f"`path` {path}: every waypoint must be two numbers (x_bl, y_bl).") from None
    if not np.all(np.isfinite(points)):
        raise ValueError(f"`path` {path}: every waypoint must be finite.")
    return np.concatenate([[[0.0, 0.0]], points])


class Polyline:
    """A path as segments, with the distance of points to it and the point at an arc length along it."""

    def __init__(self, points: np.ndarray):
        keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9])
        self.points = points[keep]
        if len(self.points) < 2:
            raise ValueError("`path` must leave its start: give waypoints other than the start (0, 0).")
        self.steps = np.diff(self.points, axis=0)
        self.lengths = np.linalg.norm(self.steps, axis=1)
        self.starts = np.concatenate([[0.0], np.cumsum(self.lengths)])
        self.length = float(self.starts[-1])

    def closest(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For (..., 2) points: the distance to the path and the arc length of the closest point, per segment
        (..., segments)."""
        rel = xy[..., None, :] - self.points[:-1]
        along = np.clip(np.sum(rel * self.steps, axis=-1) / self.lengths ** 2, 0.0, 1.0)
        gap = np.linalg.norm(rel - along[..., None] * self.steps, axis=-1)
        return gap, self.starts[:-1] + along * self.lengths

    def distance(self, xy: np.ndarray) -> np.ndarray:
        return self.closest(xy)[0].min(axis=-1)

    def at(self, s: float) -> np.ndarray:
        s = float(np.clip(s, 0.0, self.length))
        k = int(np.clip(np.searchsorted(self.starts, s, side="right") - 1, 0, len(self.lengths) - 1))
        return self.points[k] + (s - self.starts[k]) / self.lengths[k] * self.steps[k]

    def progress(self, xy: np.ndarray, last: float, window: float) -> float:
        """The arc length of the point closest to ``xy`` within ``window`` ahead of ``last`` (never back: a
        figure-eight crosses itself), a tenth of a body length of distance charged per body length of advance so that
        a closed path's end does not pass for its start."""
        gap, s = self.closest(xy)
        reachable = (s >= last - 1e-9) & (s <= last + window)
        if not reachable.any():
            return last
        cost = gap[reachable] + 0.1 * (s[reachable] - last)
        return float(max(last, s[reachable][np.argmin(cost)]))


def pursuit_pick(pose: tuple[float, float, float], aim: np.ndarray, turn: np.ndarray, speed: np.ndarray) -> int:
    """The cell (index into the measured ``turn`` rad/s and ``speed`` BL/s) that best follows the pure-pursuit arc
    from ``pose`` (x, y in body lengths, heading in rad) to ``aim``."""
    x, y, heading = pose
    alpha = math.atan2(aim[1] - y, aim[0] - x) - heading
    alpha = math.atan2(math.sin(alpha), math.cos(alpha))
    distance = max(math.hypot(aim[0] - x, aim[1] - y), 1e-6)
    wanted = 2.0 * speed * math.sin(alpha) / distance
    cost = np.abs(turn - wanted) + SPEED_PREFERENCE * (np.max(speed) - speed)
    cost = np.where(speed > 0, cost, np.inf)  # a gait that does not move forward along its heading cannot pursue
    return int(np.argmin(cost))


def condition_index(saved: dict, config: dict, asked: dict) -> int:
    """The repertoire's condition whose settings are ``asked`` (model settings; {} the model's own), or one sentence
    naming those it has."""
    conditions = config["conditions"]
    for i, condition in enumerate(conditions):
        if settings_from_json(condition["settings"]) == asked:
            return i
    said = ", ".join(f"{k}={v}" for k, v in asked.items()) or "the model's own settings"
    raise ValueError(f"the repertoire has no condition with {said}; it has: "
                     f"{', '.join(repr(str(c)) for c in saved['condition'])}.")


def steer(rep_dir: Path, steering: SteerConfig, out: Path, settings: dict | None = None, backend: str = "auto",
          overwrite: bool = False, movie: finished.VideoRequest = finished.VideoRequest(),
          report: Callable[[str], None] = print) -> dict:
    """Walk the repertoire's spider along ``steering.path``; writes ``out`` (module docstring) and, where ``movie``
    names one, an mp4 of the walk; returns the summary. ``settings`` are the model settings of the condition to steer
    in (None: the model's own)."""
    polyline = Polyline(waypoints(steering.path))
    if movie.mp4 is not None:
        movie.check()
    saved = repertoire.read(rep_dir)
    config = json.loads((Path(rep_dir) / "repertoire_config.json").read_text())
    c = condition_index(saved, config, dict(settings or {}))
    name = str(saved["condition"][c])
    model = repertoire.saved_model(config, c, backend)
    if model.posture_limit_rad is not None:
        raise ValueError("steering plays tables one after another: a repertoire of posture tables cannot be steered.")
    turn, speed, tables = saved["turn_rate_rad_s"][c], saved["path_speed_bl_s"][c], saved["tables"][c]
    moving = speed > 0
    if not moving.any():
        raise ValueError(f"no gait of condition {name!r} moves forward along its heading: nothing can steer.")
    kind, _, size = steering.path.partition(":")
    if kind == "figure-eight":
        need = np.min(speed[moving]) / _size(size, kind)
        if need > np.max(np.abs(turn)):
            raise ValueError(f"`path` {steering.path} needs a turn rate of {need:.2f} rad/s at the slowest gait's "
                             f"speed; the repertoire turns at most {np.max(np.abs(turn)):.2f} rad/s.")
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not overwrite:
        raise ValueError(f"`out` {out} is not an empty directory: choose another, or give `overwrite`.")
    files.check_writable(out / "steer.json", "`out`", create_folder=True)
    period_s = model.period_ticks * model.config.tick_s
    level = moving & repertoire.on_target(turn, 0.0)
    straight = int(np.argmax(np.where(level, speed, -np.inf))) if level.any() else int(
        np.argmin(np.where(moving, np.abs(turn), np.inf)))
    straight_s = polyline.length / speed[straight]
    periods = steering.max_periods or max(2, int(math.ceil(2.0 * straight_s / period_s)))
    long = model.sequenced(periods)
    bl = model.body_length_m
    ends = model.config.settle_ticks + model.period_ticks * np.arange(periods + 1) - 1
    picks, s = [], 0.0
    trajectory = long.trajectory(played(tables, [straight], periods))
    report(f"steering {model.name} ({name}) along {steering.path} ({polyline.length:.1f} body lengths) "
           f"with {len(turn)} gaits, {period_s:g} s a period, at most {periods} periods")
    for k in range(periods):
        xy = trajectory.body_position_m[ends[k], :2] / bl
        heading = float(quaternion_yaw(trajectory.body_quaternion[ends[k]]))
        s = polyline.progress(xy, s, window=steering.lookahead_bl + 1.5 * speed.max() * period_s)
        if s >= polyline.length - steering.arrive_bl and np.linalg.norm(xy - polyline.points[-1]) <= steering.arrive_bl:
            break
        pick = pursuit_pick((xy[0], xy[1], heading), polyline.at(s + steering.lookahead_bl), turn, speed)
        picks.append(pick)
        trajectory = long.trajectory(played(tables, picks, periods))
    walked = len(picks)
    walk = slice(model.config.settle_ticks - 1, ends[walked] + 1)  # from the start pose to the last period's end
    body = trajectory.body_position_m[walk, :2] / bl
    gap = polyline.distance(body)
    arrived = walked < periods
    summary = {
        "repertoire": str(rep_dir), "condition": name, "path": steering.path,
        "path_length_bl": polyline.length, "steering": dataclasses.asdict(steering), "model": model.name,
        "arrived": bool(arrived), "periods": walked, "time_s": walked * period_s,
        "straight_gait": {"cell": straight, "turn_rate_rad_s": float(turn[straight]),
                          "path_speed_bl_s": float(speed[straight]), "time_s": float(straight_s)},
        "time_over_straight": walked * period_s / straight_s,
        "mean_distance_bl": float(gap.mean()), "largest_distance_bl": float(gap.max()),
        "switches": int(sum(a != b for a, b in zip(picks, picks[1:]))), "picks": picks,
        "pick_targets": [[float(saved["target_turn_rate_rad_s"][i]), float(saved["target_speed_bl_s"][i])]
                         for i in picks],
        "versions": experiment.versions(),
    }
    if model.reference_simulator and walked:
        reference = models.variant(long, **model.reference_simulator)
        replayed = reference.trajectory(played(tables, picks, periods))
        apart = np.linalg.norm(replayed.body_position_m[walk, :2] / bl - body, axis=-1)
        summary["reference_largest_distance_bl"] = float(apart.max())
        summary["reference_simulator"] = model.reference_simulator
    files.atomic_write_json(out / "steer.json", summary)
    files.atomic_write_bytes(out / "path.png", plots.path_png(polyline.points, body, steering.path, summary))
    files.atomic_write_bytes(out / "timeline.png", plots.timeline_png(
        picks, [f"{t:+.2f} rad/s, {v:g} BL/s" for t, v in zip(saved["target_turn_rate_rad_s"],
                                                             saved["target_speed_bl_s"])], period_s))
    write_recording(out / "steer.rrd", long, picks, tables, periods, polyline.points * bl, walked * period_s)
    report(f"{'arrived' if arrived else 'did not arrive'} after {walked} periods ({walked * period_s:g} s, "
           f"{summary['time_over_straight']:.2f}x the straight gait's {straight_s:.1f} s); distance to the path: mean "
           f"{summary['mean_distance_bl']:.2f}, largest {summary['largest_distance_bl']:.2f} body lengths; "
           f"{summary['switches']} switches; wrote {out / 'steer.json'}, path.png, timeline.png, steer.rrd")
    if movie.mp4 is not None:
        frames = video.write_mp4(movie.mp4, long, played(tables, picks, periods),
                                 max(walked * period_s, model.config.tick_s), movie.width, movie.height, movie.fps)
        report(f"wrote {movie.mp4} ({frames} frames at {movie.fps} fps)")
    return summary


def played(tables: np.ndarray, picks: list[int], periods: int) -> np.ndarray:
    """The table of a gait sequence ``periods`` long: the picked cells' tables one after another, the last repeated to
    the end (``SpiderModel.sequenced``'s table)."""
    sequence = picks + [picks[-1] if picks else 0] * (periods - len(picks))
    return np.concatenate([tables[i] for i in sequence], axis=-1)


def write_recording(path: Path, model, picks: list[int], tables: np.ndarray, periods: int, path_m: np.ndarray,
                    seconds: float) -> None:
    """The walk (its sequence replayed for ``seconds``) and the path as a line on the ground, into an .rrd."""

    def fill(rec):
        recording.log_path(rec, path_m)
        recording.log_replays(rec, model, [played(tables, picks, periods)], [0], max(seconds, model.config.tick_s))

    recording.write_file(path, fill)
