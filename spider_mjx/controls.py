"""Periodic control tables, and the vectors an optimizer searches to make them.

A table row is one control function (a muscle or a motor); its ``values`` entries are applied in
turn, each for an equal share of the cycle, and the table repeats (the paper's cycle is 1 s).

An optimizer searches flat vectors; :class:`Controls` says how a vector becomes a table:

* ``table``: the vector *is* the table (functions x values), as in the paper;
* ``fourier:K``: each function is K harmonics of the cycle, ``a0 + sum_k a_k cos(2 pi k t / V) +
  b_k sin(2 pi k t / V)`` at the table's V ticks t, clipped into the control bounds: (1 + 2K)
  coefficients per function, with ``a0`` in the bounds and every ``a_k``, ``b_k`` within half
  the control range either way. A low-dimensional, smooth search space, the same for every
  optimizer.
* ``zero-mean``: the vector is a table in the bounds; each function becomes its values minus their
  mean (plus the centre of the bounds), shrunk towards the centre by the one factor that brings its
  farthest value back into the bounds where it left them. Every function then averages to the
  centre of the bounds: for a velocity motor (the rigid spider's, bounds +-pi rad/s) each row sums to
  zero, so its set point returns to where it was at the end of every cycle. Every table in the bounds
  whose functions average to the centre is its own image, so the space is all of them; what it
  cannot express is any drift of a set point over a cycle.
* ``posture``: for a model whose controls carry a set-point angle per function before the table
  (``posture_limit`` given: the rigid spider's ``posture`` setting, (functions, 1 + V)): the angle,
  searched within +-``posture_limit`` (the joint's range), then a ``zero-mean`` table. The spider
  settles into its posture and oscillates about it: the set point starts each cycle at the posture
  angle.

``zero-mean`` and ``posture`` only scale a function, never clip a value: clipping would move its mean.
"""

from __future__ import annotations

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np

SPECS = ("table", "fourier:K", "zero-mean", "posture")
"""What ``parse`` reads."""


def smoothness(table, xp=jnp):
    """The paper's Eu: sum over control functions of mean |first| + mean |second| cyclic difference.

    ``table`` is (..., F, V); returns (...). Zero for constant functions. ``xp`` is the array
    module (jax.numpy, or numpy on the host).
    """
    ahead, behind = xp.roll(table, -1, axis=-1), xp.roll(table, 1, axis=-1)
    first = xp.mean(xp.abs(ahead - table), axis=-1)
    second = xp.mean(xp.abs(ahead - 2.0 * table + behind), axis=-1)
    return xp.sum(first + second, axis=-1)


def centred(values, low: float, high: float, xp=jnp):
    """(..., V) values -> each function's values about the centre of [low, high], averaging to it, scaled down
    (never clipped) just enough to lie in the bounds."""
    centre, half = (low + high) / 2, (high - low) / 2
    deviation = values - xp.mean(values, axis=-1, keepdims=True)
    widest = xp.max(xp.abs(deviation), axis=-1, keepdims=True)
    scaled = centre + deviation * xp.minimum(1.0, half / xp.maximum(widest, 1e-30))
    return xp.clip(scaled, low, high)  # moves a value by float rounding at most


@dataclasses.dataclass(frozen=True)
class Controls:
    """How a searched vector becomes a control table of ``table_shape`` within ``[low, high]``."""

    table_shape: tuple[int, int]
    low: float
    high: float
    harmonics: int | None = None
    """K Fourier harmonics per function (``fourier:K``); None for the other kinds."""
    kind: str = "table"
    """'table', 'fourier', 'zero-mean' or 'posture'."""
    posture_limit: float | None = None
    """The largest posture angle (``posture``: the table's first column is searched within +-this)."""

    @property
    def spec(self) -> str:
        return f"fourier:{self.harmonics}" if self.kind == "fourier" else self.kind

    @property
    def searches_table(self) -> bool:
        """Whether the searched vector is the table itself (``table``): no searched coordinates to keep besides it."""
        return self.kind == "table"

    @property
    def table_kernels(self) -> bool:
        """Whether a searched vector's rows are functions over the cycle, the shape the annealer's table kernels
        (bumps, shifts) move."""
        return self.kind in ("table", "zero-mean")

    @property
    def shape(self) -> tuple[int, int]:
        """(functions, coordinates per function) of a searched vector."""
        functions, values = self.table_shape
        return (functions, 1 + 2 * self.harmonics) if self.kind == "fourier" else (functions, values)

    @property
    def dim(self) -> int:
        return int(np.prod(self.shape))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of every searched coordinate, (dim,) each."""
        functions, per_function = self.shape
        low, high = np.full(per_function, self.low), np.full(per_function, self.high)
        if self.kind == "fourier":
            half = (self.high - self.low) / 2
            low[1:], high[1:] = -half, half
        elif self.kind == "posture":
            low[0], high[0] = -self.posture_limit, self.posture_limit
        return np.tile(low, functions).astype(np.float32), np.tile(high, functions).astype(np.float32)

    def basis(self) -> np.ndarray:
        """(1 + 2K, V): the constant, then cos and sin of each harmonic at the table's ticks."""
        values = self.table_shape[1]
        t = 2 * np.pi * np.arange(values) / values
        k = np.arange(1, self.harmonics + 1)[:, None]
        return np.concatenate([np.ones((1, values)), np.cos(k * t), np.sin(k * t)]).astype(np.float32)

    def render(self, x, xp=jnp):
        """(B, dim) searched vectors -> (B, functions, values) tables within the bounds."""
        searched = x.reshape((x.shape[0],) + self.shape)
        if self.kind == "table":
            return searched
        if self.kind == "fourier":
            # A sum of products rather than a matrix product: XLA's matrix products round by the batch's size and
            # layout, so one device and several would render the same harmonics to other bits.
            return xp.clip(xp.sum(searched[..., None] * xp.asarray(self.basis()), axis=-2), self.low, self.high)
        if self.kind == "zero-mean":
            return centred(searched, self.low, self.high, xp)
        return xp.concatenate([searched[..., :1], centred(searched[..., 1:], self.low, self.high, xp)], axis=-1)

    def encode(self, tables) -> np.ndarray:
        """(B, functions, values) tables in the bounds -> (B, dim) searched vectors whose ``render`` is nearest to
        them: the table itself (``table``; ``zero-mean`` and ``posture``, whose render then centres each function's
        values, after the posture angle of its first column) or each function's least-squares harmonics, clipped into
        their box (``fourier``)."""
        tables = np.asarray(tables, np.float32)
        if self.kind == "fourier":
            basis = self.basis()
            coefficients = np.linalg.lstsq(basis.T, tables.reshape(-1, basis.shape[1]).T, rcond=None)[0].T
            low, high = self.bounds()
            return np.clip(coefficients.reshape(len(tables), -1), low, high).astype(np.float32)
        return tables.reshape(len(tables), -1)

    def initial(self, key, chains: int) -> jax.Array:
        """Uniformly random vectors in the box: (chains, dim) (random tables for ``table``, as in the paper)."""
        low, high = self.bounds()
        return jax.random.uniform(key, (chains, self.dim), minval=jnp.asarray(low), maxval=jnp.asarray(high))


def parse(spec: str, table_shape: tuple[int, int], low: float, high: float,
          posture_limit: float | None = None) -> Controls:
    """``table``, ``fourier:K``, ``zero-mean`` or ``posture`` for tables of ``table_shape``; one sentence for anything
    else. ``posture_limit`` is the model's largest posture angle (None: it has no posture column)."""
    spec = str(spec).strip()
    table_shape, low, high = tuple(table_shape), float(low), float(high)
    if spec in ("table", "zero-mean"):
        return Controls(table_shape, low, high, kind=spec)
    if spec == "posture":
        if posture_limit is None:
            raise ValueError("`controls` posture needs a spider whose motors hold a set-point angle (the rigid "
                             "spider's posture setting).")
        if table_shape[1] < 3:
            raise ValueError(f"`controls` posture needs a posture column and at least 2 values per cycle, "
                             f"got tables of {table_shape[1]} columns.")
        return Controls(table_shape, low, high, kind="posture", posture_limit=float(posture_limit))
    match = re.fullmatch(r"fourier:(\d+)", spec)
    if not match:
        raise ValueError(f"`controls` must be table, zero-mean, posture or fourier:K (K harmonics per control "
                         f"function), got {spec!r}.")
    harmonics, values = int(match.group(1)), table_shape[1]
    if not 1 <= harmonics or 2 * harmonics + 1 > values:
        raise ValueError(f"`controls` fourier:{harmonics} needs 1 <= K and 2K + 1 <= {values} (the table's values per "
                         f"cycle), so K <= {(values - 1) // 2}.")
    return Controls(table_shape, low, high, harmonics, kind="fourier")


def needs_posture(spec: str) -> bool:
    """Whether the controls ``spec`` searches a posture column (the model must then have one)."""
    return str(spec).strip() == "posture"
