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
"""

from __future__ import annotations

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np


def smoothness(table, xp=jnp):
    """The paper's Eu: sum over control functions of mean |first| + mean |second| cyclic difference.

    ``table`` is (..., F, V); returns (...). Zero for constant functions. ``xp`` is the array
    module (jax.numpy, or numpy on the host).
    """
    ahead, behind = xp.roll(table, -1, axis=-1), xp.roll(table, 1, axis=-1)
    first = xp.mean(xp.abs(ahead - table), axis=-1)
    second = xp.mean(xp.abs(ahead - 2.0 * table + behind), axis=-1)
    return xp.sum(first + second, axis=-1)


@dataclasses.dataclass(frozen=True)
class Controls:
    """How a searched vector becomes a control table of ``table_shape`` within ``[low, high]``."""

    table_shape: tuple[int, int]
    low: float
    high: float
    harmonics: int | None = None
    """None: the vector is the table; K: K Fourier harmonics per function."""

    @property
    def spec(self) -> str:
        return "table" if self.harmonics is None else f"fourier:{self.harmonics}"

    @property
    def shape(self) -> tuple[int, int]:
        """(functions, coordinates per function) of a searched vector."""
        functions, values = self.table_shape
        return (functions, values) if self.harmonics is None else (functions, 1 + 2 * self.harmonics)

    @property
    def dim(self) -> int:
        return int(np.prod(self.shape))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of every searched coordinate, (dim,) each."""
        if self.harmonics is None:
            return np.full(self.dim, self.low, np.float32), np.full(self.dim, self.high, np.float32)
        half = (self.high - self.low) / 2
        low = np.tile(np.r_[self.low, np.full(2 * self.harmonics, -half)], self.shape[0])
        high = np.tile(np.r_[self.high, np.full(2 * self.harmonics, half)], self.shape[0])
        return low.astype(np.float32), high.astype(np.float32)

    def basis(self) -> np.ndarray:
        """(1 + 2K, V): the constant, then cos and sin of each harmonic at the table's ticks."""
        values = self.table_shape[1]
        t = 2 * np.pi * np.arange(values) / values
        k = np.arange(1, self.harmonics + 1)[:, None]
        return np.concatenate([np.ones((1, values)), np.cos(k * t), np.sin(k * t)]).astype(np.float32)

    def render(self, x, xp=jnp):
        """(B, dim) searched vectors -> (B, functions, values) tables within the bounds."""
        if self.harmonics is None:
            return x.reshape((x.shape[0],) + self.table_shape)
        coefficients = x.reshape((x.shape[0],) + self.shape)
        return xp.clip(coefficients @ xp.asarray(self.basis()), self.low, self.high)

    def initial(self, key, chains: int) -> jax.Array:
        """Uniformly random vectors in the box: (chains, dim) (random tables for ``table``, as in the paper)."""
        if self.harmonics is None:
            return jax.random.uniform(key, (chains, self.dim), minval=self.low, maxval=self.high)
        low, high = self.bounds()
        return jax.random.uniform(key, (chains, self.dim), minval=jnp.asarray(low), maxval=jnp.asarray(high))


def parse(spec: str, table_shape: tuple[int, int], low: float, high: float) -> Controls:
    """``table`` or ``fourier:K`` for tables of ``table_shape``; one sentence for anything else."""
    spec = str(spec).strip()
    if spec == "table":
        return Controls(tuple(table_shape), float(low), float(high))
    match = re.fullmatch(r"fourier:(\d+)", spec)
    if not match:
        raise ValueError(f"--controls must be table or fourier:K (K harmonics per control function), got {spec!r}.")
    harmonics, values = int(match.group(1)), table_shape[1]
    if not 1 <= harmonics or 2 * harmonics + 1 > values:
        raise ValueError(f"--controls fourier:{harmonics} needs 1 <= K and 2K + 1 <= {values} (the table's values per "
                         f"cycle), so K <= {(values - 1) // 2}.")
    return Controls(tuple(table_shape), float(low), float(high), harmonics)
