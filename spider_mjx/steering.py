"""Steering along a path with a repertoire of gaits: a state machine that switches gait at period boundaries.

``spider-mjx steer DIR --path square:SIDE_BL | figure-eight:R_BL | waypoints.csv`` walks the spider of a finished
repertoire (``spider_mjx.repertoire``, in ``DIR``) along a path. The world walked in is the repertoire's condition
whose settings are the ones asked for (``--terrain``, ``--disabled-legs``, ...; the model's own: the first
condition that changes nothing). Its gait sets are the conditions with the same body (legs and every setting but the
ground): at every control-period boundary the state machine senses the ground within a body length of the
cephalothorax (``sense_ground``: flat, a slope of so many degrees along the heading, or the world's own steps or
rough ground) and takes the set of the condition with that ground (``sensed_condition``: on flat ground or a slope
the flat or sloping condition of the nearest grade; the world's where the repertoire holds none), so a walk onto steps switches from the flat set to the steps set where they begin. Then
it reads the body's pose and picks the cell of that set whose *measured* behaviour (its validated turn rate and speed along its heading) best follows a
pure-pursuit arc to a point ``lookahead_bl`` ahead on the path: the arc's curvature is 2 sin(alpha) / L for a
heading error alpha to a point L away, so the wanted turn rate at a cell's speed v is 2 v sin(alpha) / L; the pick
minimises the miss of that turn rate (rad/s) plus ``SPEED_PREFERENCE`` times the speed it gives up against the
fastest cell (BL/s). The next period plays that cell's table from the same phase (the tables concatenated,
``SpiderModel.sequenced``), simulated on from the physics state where the last period ended
(``SpiderModel.continued``), so that every pick sees the physics' own pose and a walk costs the periods it walks. The walk ends when the body is within ``arrive_bl`` of the path's end having passed
its every part, or after ``max_periods``.

Paths (``spider_mjx.paths``) are in body lengths, from the body's start position along its start heading (+x):
``square:SIDE``, ``figure-eight:R`` or a CSV of waypoints.

What it writes (``--out``): ``steer.json`` (the summary: mean and largest distance to the path in body lengths,
time, switches, the straight gait's time for the same length, each period's pick and sensed condition), ``path.png`` (the planned and
followed path), ``timeline.png`` (the gait of every period), ``steer.rrd`` (a Rerun recording of the walk and the
path), with ``--mp4`` a video of the walk, and, where the model has a reference simulator (MJX's is MuJoCo C), the same parts replayed there and
their largest distance from the walk.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from spider_mjx import files, finished, models, repertoire, results, terrain
from spider_mjx.models.contract import Conditions, Trajectory, quaternion_yaw, settings_from_json
from spider_mjx.paths import Polyline, size_of, waypoints
from spider_mjx.viz import plots, recording, video

SPEED_PREFERENCE = 0.2
"""rad/s of turn-rate miss worth one body length per second of speed given up (the pick's trade)."""
FLAT_M = 0.001
"""Ground whose height (or whose distance from a fitted plane) varies by at most this within the sensed disc (m) is
sensed as flat (or as a slope)."""
SENSED_POINTS = 5
"""Points per side of the square grid the ground is sensed on, around the cephalothorax."""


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


def sense_ground(ground: terrain.Terrain, xy_m: np.ndarray, heading: float, radius_m: float) -> tuple[str, float]:
    """What the ground within ``radius_m`` of ``xy_m`` is: ``("flat", 0)`` where its height varies by at most
    ``FLAT_M``, ``("slope", DEG)`` where a plane fits it to ``FLAT_M`` (DEG rising along ``heading``), else the
    ground's own kind (steps, rough) with its slope along ``heading``."""
    u = np.linspace(-radius_m, radius_m, SENSED_POINTS)
    dx, dy = (a.ravel() for a in np.meshgrid(u, u))
    height = ground.height(xy_m[0] + dx, xy_m[1] + dy)
    plane = np.stack([dx, dy, np.ones_like(dx)], axis=1)
    fit, *_ = np.linalg.lstsq(plane, height, rcond=None)
    along = math.degrees(math.atan(fit[0] * math.cos(heading) + fit[1] * math.sin(heading)))
    if np.ptp(height) <= FLAT_M:
        return "flat", 0.0
    if np.max(np.abs(height - plane @ fit)) <= FLAT_M:
        return "slope", along
    return ground.kind, along


def sensed_condition(terrains: dict[int, terrain.Terrain], world: int, kind: str, slope_deg: float) -> int:
    """The condition (of ``terrains``, those with the body's legs) whose ground is what was sensed: for flat ground or
    a slope, the flat or sloping condition whose grade is nearest ``slope_deg`` (flat counting as 0 degrees, so a walk
    across a slope takes the flat set), for other ground the world's own condition ``world``; ``world`` where the
    repertoire holds none of that kind."""
    if kind in ("flat", "slope"):
        grades = {c: 0.0 if ground.flat else ground.slope_deg for c, ground in terrains.items()
                  if ground.flat or ground.kind == "slope"}
        return min(grades, key=lambda c: abs(grades[c] - slope_deg)) if grades else world
    return world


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
    world = condition_index(saved, config, dict(settings or {}))
    model = repertoire.saved_model(config, world, backend)
    out = check_steerable(model, saved, world, steering.path, Path(out), overwrite)
    sets = GaitSets.of(saved, config, world)
    period_s = model.period_ticks * model.config.tick_s
    straight = sets.straight()
    straight_s = polyline.length / sets.speed[world, straight]
    periods = steering.max_periods or max(2, int(math.ceil(2.0 * straight_s / period_s)))
    long = model.sequenced(periods)
    report(f"steering {model.name} ({sets.names[world]}) along {steering.path} ({polyline.length:.1f} body lengths) "
           f"with {sets.cells} gaits{sets.described()}, {period_s:g} s a period, at most {periods} periods")
    picks, parts, trajectory = walk(long, model, polyline, steering, sets, straight, periods)
    walked = len(picks)
    walk_ticks = slice(model.config.settle_ticks - 1, None)  # from the start pose to the last period's end
    bl = model.body_length_m
    body = trajectory.body_position_m[walk_ticks, :2] / bl
    gap = polyline.distance(body)
    arrived = walked < periods
    summary = {
        "repertoire": str(rep_dir), "condition": sets.names[world], "path": steering.path,
        "path_length_bl": polyline.length, "steering": dataclasses.asdict(steering), "model": model.name,
        "arrived": bool(arrived), "periods": walked, "time_s": walked * period_s,
        "straight_gait": {"cell": straight, "turn_rate_rad_s": float(sets.turn[world, straight]),
                          "path_speed_bl_s": float(sets.speed[world, straight]), "time_s": float(straight_s)},
        "time_over_straight": walked * period_s / straight_s,
        "mean_distance_bl": float(gap.mean()), "largest_distance_bl": float(gap.max()), **sets.picked(picks, saved),
        "versions": results.versions(),
    }
    if model.reference_simulator and walked:
        reference = replayed(models.variant(long, **model.reference_simulator), parts)
        apart = np.linalg.norm(reference.body_position_m[walk_ticks, :2] / bl - body, axis=-1)
        summary.update(reference_largest_distance_bl=float(apart.max()), reference_simulator=model.reference_simulator)
    files.atomic_write_json(out / "steer.json", summary)
    files.atomic_write_bytes(out / "path.png", plots.path_png(polyline.points, body, steering.path, summary))
    files.atomic_write_bytes(out / "timeline.png", plots.timeline_png(picks, sets.labels(saved), period_s))
    write_recording(out / "steer.rrd", long, trajectory, polyline.points * bl)
    report(f"{'arrived' if arrived else 'did not arrive'} after {walked} periods ({walked * period_s:g} s, "
           f"{summary['time_over_straight']:.2f}x the straight gait's {straight_s:.1f} s); distance to the path: mean "
           f"{summary['mean_distance_bl']:.2f}, largest {summary['largest_distance_bl']:.2f} body lengths; "
           f"{summary['switches']} switches{sets.switched(summary['condition_switches'])}; wrote "
           f"{out / 'steer.json'}, path.png, timeline.png, steer.rrd")
    if movie.mp4 is not None:
        frames = video.write_mp4(movie.mp4, long, trajectory, movie.width, movie.height, movie.fps)
        report(f"wrote {movie.mp4} ({frames} frames at {movie.fps} fps)")
    return summary


def check_steerable(model, saved: dict, condition: int, path: str, out: Path, overwrite: bool) -> Path:
    """``out``, or one sentence where the repertoire holds posture tables, where no gait of ``condition`` moves
    forward, where a figure-eight turns tighter than its gaits, or where ``out`` holds something else."""
    if model.posture_limit_rad is not None:
        raise ValueError("steering plays tables one after another: a repertoire of posture tables cannot be steered.")
    turn, speed = saved["turn_rate_rad_s"][condition], saved["path_speed_bl_s"][condition]
    moving = speed > 0
    if not moving.any():
        raise ValueError(f"no gait of condition {str(saved['condition'][condition])!r} moves forward along its "
                         "heading: nothing can steer.")
    kind, _, size = path.partition(":")
    if kind == "figure-eight":
        need = np.min(speed[moving]) / size_of(size, kind)
        if need > np.max(np.abs(turn)):
            raise ValueError(f"`path` {path} needs a turn rate of {need:.2f} rad/s at the slowest gait's "
                             f"speed; the repertoire turns at most {np.max(np.abs(turn)):.2f} rad/s.")
    if out.exists() and (not out.is_dir() or any(out.iterdir())) and not overwrite:
        raise ValueError(f"`out` {out} is not an empty directory: choose another, or give `overwrite`.")
    files.check_writable(out / "steer.json", "`out`", create_folder=True)
    return out


@dataclasses.dataclass(frozen=True)
class GaitSets:
    """The gaits a walk may play: every cell of every condition, tables flattened (a pick is condition x cells +
    cell); the conditions with the walking body's legs are the sets the state machine switches between, by the
    ground it senses."""

    names: list[str]
    world: int
    """The condition of the ground and body walked on (the asked settings)."""
    grounds: dict[int, terrain.Terrain]
    """The ground of each condition with the world's legs and every other setting."""
    turn: np.ndarray
    """(conditions, cells) validated turn rate, rad/s."""
    speed: np.ndarray
    """(conditions, cells) validated speed along the heading, BL/s."""
    tables: np.ndarray
    """(conditions x cells, *control shape)."""

    @classmethod
    def of(cls, saved: dict, config: dict, world: int) -> "GaitSets":
        def settings(condition):
            return settings_from_json({**config["model_settings"], **condition["settings"]})

        body = lambda c: {k: v for k, v in settings(c).items() if k != "terrain"}
        conditions = config["conditions"]
        grounds = {i: terrain.parse(settings(c).get("terrain", Conditions.terrain)) for i, c in enumerate(conditions)
                   if body(c) == body(conditions[world])}
        tables = saved["tables"]
        return cls([str(n) for n in saved["condition"]], world, grounds, saved["turn_rate_rad_s"],
                   saved["path_speed_bl_s"], tables.reshape(-1, *tables.shape[2:]))

    @property
    def cells(self) -> int:
        return self.turn.shape[1]

    @property
    def switching(self) -> bool:
        """Whether the walk has several gait sets to switch between."""
        return len(self.grounds) > 1

    def straight(self) -> int:
        """The world condition's fastest on-target straight cell (else its least turning one that moves)."""
        turn, speed = self.turn[self.world], self.speed[self.world]
        moving = speed > 0
        level = moving & repertoire.on_target(turn, 0.0)
        if level.any():
            return int(np.argmax(np.where(level, speed, -np.inf)))
        return int(np.argmin(np.where(moving, np.abs(turn), np.inf)))

    def sensed(self, ground: terrain.Terrain, xy_m: np.ndarray, heading: float, radius_m: float) -> int:
        """The condition whose gait set fits the ground sensed around ``xy_m`` (the world's where none does, or
        where none of its gaits moves forward)."""
        c = sensed_condition(self.grounds, self.world, *sense_ground(ground, xy_m, heading, radius_m))
        return c if (self.speed[c] > 0).any() else self.world

    def picked(self, picks: list[int], saved: dict) -> dict:
        """What a walk's picks were: each period's cell, its targets and its sensed condition, and the switches."""
        conditions = [pick // self.cells for pick in picks]
        cells = [pick % self.cells for pick in picks]
        return {"switches": int(sum(a != b for a, b in zip(picks, picks[1:]))), "picks": cells,
                "pick_targets": [[float(saved["target_turn_rate_rad_s"][c]), float(saved["target_speed_bl_s"][c])]
                                 for c in cells],
                "sensed_conditions": [self.names[c] for c in conditions],
                "condition_switches": int(sum(a != b for a, b in zip(conditions, conditions[1:])))}

    def described(self) -> str:
        return "" if not self.switching else (
            f" in {len(self.grounds)} sets by the ground sensed ({', '.join(self.names[c] for c in self.grounds)})")

    def switched(self, count: int) -> str:
        return "" if not self.switching else f", {count} between gait sets"

    def labels(self, saved: dict) -> list[str]:
        """A label for every pick: its targets, after its condition's name where the walk has several sets."""
        cell = [f"{t:+.2f} rad/s, {v:g} BL/s" for t, v in zip(saved["target_turn_rate_rad_s"],
                                                              saved["target_speed_bl_s"])]
        if not self.switching:
            return cell * len(self.names)
        return [f"{name}: {label}" for name in self.names for label in cell]


def walk(long, model, polyline: Polyline, steering: SteerConfig, sets: GaitSets, straight: int, periods: int):
    """The state machine: at every period boundary (at most ``periods``) the pose where the walk got to and the
    ground sensed under it pick the next gait, and the model walks on one period from its physics state
    (``continued``; the settle phase plays the world's ``straight`` cell). Returns the picks, each part's table and ticks (``replayed``) and the
    trajectory walked."""
    bl = model.body_length_m
    ground = model.config.ground
    period_s = model.period_ticks * model.config.tick_s
    picks, s = [], 0.0
    parts = [(played(sets.tables, [sets.world * sets.cells + straight], periods), model.config.settle_ticks)]
    part, state = long.continued(*parts[0])
    walked = [part]
    for _ in range(periods):
        xy = part.body_position_m[-1, :2] / bl
        heading = float(quaternion_yaw(part.body_quaternion[-1]))
        s = polyline.progress(xy, s, window=steering.lookahead_bl + 1.5 * sets.speed.max() * period_s)
        if s >= polyline.length - steering.arrive_bl and np.linalg.norm(xy - polyline.points[-1]) <= steering.arrive_bl:
            break
        c = sets.sensed(ground, xy * bl, heading, bl)
        cell = pursuit_pick((xy[0], xy[1], heading), polyline.at(s + steering.lookahead_bl), sets.turn[c],
                            sets.speed[c])
        picks.append(c * sets.cells + cell)
        parts.append((played(sets.tables, picks, periods), model.period_ticks))
        part, state = long.continued(*parts[-1], state)
        walked.append(part)
    return picks, parts, Trajectory.joined(walked)


def replayed(model, parts: list[tuple[np.ndarray, int]]) -> Trajectory:
    """A walk of ``parts`` (each a table and the ticks it plays, one after another from the start) simulated by
    ``model`` part by part."""
    trajectories, state = [], None
    for table, ticks in parts:
        trajectory, state = model.continued(table, ticks, state)
        trajectories.append(trajectory)
    return Trajectory.joined(trajectories)


def played(tables: np.ndarray, picks: list[int], periods: int) -> np.ndarray:
    """The table of a gait sequence ``periods`` long: the picked cells' tables one after another, the last repeated to
    the end (``SpiderModel.sequenced``'s table)."""
    sequence = picks + [picks[-1] if picks else 0] * (periods - len(picks))
    return np.concatenate([tables[i] for i in sequence], axis=-1)


def write_recording(path: Path, model, trajectory: Trajectory, path_m: np.ndarray) -> None:
    """The walk and the path as a line on the ground, into an .rrd."""

    def fill(rec):
        recording.log_path(rec, path_m)
        recording.log_replay(rec, "replay/c000", model, trajectory, offset=(0.0, 0.0, 0.0))

    recording.write_file(path, fill)
