"""The ground a spider walks on: flat, a slope, steps, or rough ground, as one height function for both spiders.

A terrain is a spec string:

* ``flat``: the plane z = 0;
* ``slope:DEG``: a plane through the origin rising DEG degrees along +x (the start heading), so a
  spider walking forward climbs it; negative DEG walks downhill; |DEG| < 90;
* ``steps:HEIGHT_M``: flat ground, then ``STEP_COUNT`` steps of HEIGHT_M metres each rising along +x,
  one every ``STEP_TREAD_M`` from ``STEP_START_M`` ahead of the start (beyond the legs' reach),
  then flat again at the top; HEIGHT_M > 0;
* ``rough:AMPLITUDE_M,SEED``: a smooth random surface (a sum of ``ROUGH_WAVES`` plane waves of
  wavelengths ``ROUGH_WAVELENGTH_M``, their directions and phases from SEED), scaled so that its
  highest peak over the ``ROUGH_EXTENT_M`` square reaches AMPLITUDE_M (its lowest trough lies about
  as deep); AMPLITUDE_M > 0.

:class:`Terrain` gives the height and its slope at any points (numpy or jax arrays, ``xp``): the
point-mass spider pushes every point out of the ground along its normal; the rigid spider's MJCF
gets the same ground as MuJoCo geoms (a tilted plane, boxes, or a height field sampled from
:meth:`Terrain.height` on ``ROUGH_CELL_M`` cells), so MJX and MuJoCo C collide with one surface.
The same terrain holds for every candidate of a run.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re

import numpy as np

STEP_START_M = 0.25
STEP_TREAD_M = 0.25
STEP_COUNT = 12
STEP_RISER_M = 0.005
"""Horizontal run of each riser of the point-mass spider's steps: a steep ramp (a height function has no vertical
wall); the rigid spider's boxes have vertical risers."""
ROUGH_WAVES = 24
ROUGH_WAVELENGTH_M = (0.15, 0.6)
ROUGH_EXTENT_M = (-1.5, 6.5, -3.0, 3.0)
"""x from, x to, y from, y to: where rough ground is sampled (the rigid spider's height field covers it; the
point-mass spider's formula holds everywhere)."""
ROUGH_CELL_M = 0.02
KINDS = ("flat", "slope", "steps", "rough")


@dataclasses.dataclass(frozen=True)
class Terrain:
    """One parsed terrain (see the module docstring); ``parse`` builds it from its spec."""

    kind: str = "flat"
    slope_deg: float = 0.0
    step_height_m: float = 0.0
    amplitude_m: float = 0.0
    seed: int = 0

    @property
    def spec(self) -> str:
        if self.kind == "slope":
            return f"slope:{self.slope_deg:g}"
        if self.kind == "steps":
            return f"steps:{self.step_height_m:g}"
        if self.kind == "rough":
            return f"rough:{self.amplitude_m:g},{self.seed}"
        return "flat"

    @property
    def flat(self) -> bool:
        return self.kind == "flat"

    def waves(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Rough ground's wave vectors kx, ky (rad/m), phases (rad), and the scale that makes its peak the amplitude."""
        kx, ky, phase, peak = _waves(self.seed)
        return kx, ky, phase, self.amplitude_m / peak

    def height(self, x, y, xp=np):
        """Ground height (m) under points at (x, y) (m), arrays of any one shape."""
        return self.height_and_slope(x, y, xp)[0]

    def height_and_slope(self, x, y, xp=np):
        """(height, dh/dx, dh/dy) under points at (x, y): metres and metres per metre, each of the points' shape."""
        zero = xp.zeros_like(x)
        if self.kind == "slope":
            rise = math.tan(math.radians(self.slope_deg))
            return rise * x, zero + rise, zero
        if self.kind == "steps":
            run = xp.clip(x - STEP_START_M, 0.0, STEP_COUNT * STEP_TREAD_M)
            done = xp.floor(run / STEP_TREAD_M)
            riser = xp.clip((run - done * STEP_TREAD_M) / STEP_RISER_M, 0.0, 1.0)
            climbing = (riser < 1.0) & (run > 0.0) & (run < STEP_COUNT * STEP_TREAD_M)
            height = self.step_height_m * xp.minimum(done + riser, STEP_COUNT)
            return height, xp.where(climbing, self.step_height_m / STEP_RISER_M, 0.0), zero
        if self.kind == "rough":
            dtype = np.float64 if xp is np else xp.float32  # float32 inside the jitted physics
            kx, ky, phase, scale = (xp.asarray(a, dtype=dtype) if i < 3 else a for i, a in enumerate(self.waves()))
            argument = kx * x[..., None] + ky * y[..., None] + phase
            height = scale * xp.sum(xp.cos(argument), axis=-1)
            sine = xp.sin(argument)
            return height, -scale * xp.sum(kx * sine, axis=-1), -scale * xp.sum(ky * sine, axis=-1)
        return zero, zero, zero


@functools.lru_cache(maxsize=None)
def _waves(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The waves of rough ground of ``seed`` and their sum's highest peak over the sampled extent."""
    rng = np.random.default_rng(seed)
    wavelength = rng.uniform(*ROUGH_WAVELENGTH_M, ROUGH_WAVES)
    direction = rng.uniform(0.0, 2 * np.pi, ROUGH_WAVES)
    phase = rng.uniform(0.0, 2 * np.pi, ROUGH_WAVES)
    k = 2 * np.pi / wavelength
    kx, ky = k * np.cos(direction), k * np.sin(direction)
    x, y = grid()
    peak = max(float(np.max(np.cos(kx * x[..., None] + ky * y[..., None] + phase).sum(axis=-1))) for x, y in
               zip(np.array_split(x, 8), np.array_split(y, 8)))
    return kx, ky, phase, peak


def grid() -> tuple[np.ndarray, np.ndarray]:
    """(x, y) of rough ground's samples, (rows along y, columns along x), ``ROUGH_CELL_M`` apart over ``ROUGH_EXTENT_M``."""
    x0, x1, y0, y1 = ROUGH_EXTENT_M
    columns, rows = int(round((x1 - x0) / ROUGH_CELL_M)) + 1, int(round((y1 - y0) / ROUGH_CELL_M)) + 1
    return np.meshgrid(np.linspace(x0, x1, columns), np.linspace(y0, y1, rows))


def parse(spec: str, setting: str = "terrain") -> Terrain:
    """``flat``, ``slope:DEG``, ``steps:HEIGHT_M`` or ``rough:AMPLITUDE_M,SEED``; one sentence for anything else."""
    text = str(spec).strip()
    number = r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)"
    if text == "flat":
        return Terrain()
    if match := re.fullmatch(rf"slope:{number}", text):
        degrees = float(match.group(1))
        if not abs(degrees) < 90:
            raise ValueError(f"{setting} slope:{match.group(1)}: a slope must lie strictly between -90 and 90 degrees.")
        return Terrain("slope", slope_deg=degrees)
    if match := re.fullmatch(rf"steps:{number}", text):
        height = float(match.group(1))
        if not height > 0:
            raise ValueError(f"{setting} steps:{match.group(1)}: the step height must be a positive number of metres.")
        return Terrain("steps", step_height_m=height)
    if match := re.fullmatch(rf"rough:{number},(\d+)", text):
        amplitude = float(match.group(1))
        if not amplitude > 0:
            raise ValueError(f"{setting} rough:{match.group(1)},...: the amplitude must be a positive number of metres.")
        return Terrain("rough", amplitude_m=amplitude, seed=int(match.group(2)))
    raise ValueError(f"{setting} must be flat, slope:DEG, steps:HEIGHT_M or rough:AMPLITUDE_M,SEED, got {text!r}.")
