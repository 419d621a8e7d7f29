"""Paths a steered spider follows, in body lengths from its start at the origin along its start heading (+x).

``square:SIDE`` (counter-clockwise, the first side straight ahead), ``figure-eight:R`` (a circle of radius R to the
left, then one to the right, through the start), or a CSV of waypoints with the header ``x_bl,y_bl`` (the start is
prepended); :class:`Polyline` gives the distance of points to a path and the point at an arc length along it.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

KINDS = ("square", "figure-eight")
"""The named path kinds (any other path is a CSV file of waypoints)."""
CIRCLE_POINTS = 72
"""Points of each circle of a figure-eight."""


def size_of(spec: str, kind: str) -> float:
    """The positive size (body lengths) of a named path ``kind:spec``, or one sentence."""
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
        side = size_of(size, kind)
        return np.array([[0, 0], [side, 0], [side, side], [0, side], [0, 0]], float)
    if kind == "figure-eight":
        radius = size_of(size, kind)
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
