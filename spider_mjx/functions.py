"""Batched test energies with known minima, for checking and benchmarking optimisers: (B, D) -> (B,).

The benchmark functions (``BENCHMARKS``) are the standard ones of the global-optimisation literature (the SFU
library of Surjanovic and Bingham), minimum 0; they take numpy arrays too (``xp=numpy``), for scipy's optimizers.
Those are axis-aligned: a coordinate move can follow them. ``CORRELATED`` are the problems on which it cannot: an
ill-conditioned ellipsoid and Rastrigin, both rotated and shifted, and Rosenbrock's diagonal valley (the BBOB
functions f10, f15 and f8 of Hansen et al. 2009, on [-5, 5]^D).
"""

import functools

import jax.numpy as jnp
import numpy as np

ROTATION_SEED = 0
"""The seed of the rotation of the rotated functions: ``rotation(dim)`` is the same orthogonal matrix on every
machine for a dimension."""
SHIFT = 1.5
"""Where the rotated functions have their minimum: every coordinate 1.5 (off the box's centre and diagonal)."""
CONDITION = 1e4
"""The rotated ellipsoid's condition number: its axes' curvatures run from 1 to 1e4."""


def sphere(x):
    """Sum of squares; minimum 0 at the origin."""
    return jnp.sum(x**2, axis=-1)


def rastrigin(x):
    """Rastrigin on [-5.12, 5.12]^D; minimum 0 at the origin, a local minimum near every integer point."""
    return 10.0 * x.shape[-1] + jnp.sum(x**2 - 10.0 * jnp.cos(2 * jnp.pi * x), axis=-1)


def rosenbrock(x, xp=jnp):
    """Rosenbrock's banana valley; minimum 0 at (1, ..., 1), along a curved diagonal."""
    return xp.sum(100.0 * (x[..., 1:] - x[..., :-1] ** 2) ** 2 + (1.0 - x[..., :-1]) ** 2, axis=-1)


def ackley(x, xp=jnp):
    """Ackley on [-32.768, 32.768]^D; minimum 0 at the origin, a sea of shallow local minima around a deep funnel."""
    d = x.shape[-1]
    return (-20.0 * xp.exp(-0.2 * xp.sqrt(xp.sum(x**2, axis=-1) / d))
            - xp.exp(xp.sum(xp.cos(2 * xp.pi * x), axis=-1) / d) + 20.0 + xp.e)


def griewank(x, xp=jnp):
    """Griewank on [-600, 600]^D; minimum 0 at the origin, a bowl rippled by a product of cosines."""
    i = xp.arange(1, x.shape[-1] + 1, dtype=x.dtype)
    return 1.0 + xp.sum(x**2, axis=-1) / 4000.0 - xp.prod(xp.cos(x / xp.sqrt(i)), axis=-1)


def schwefel(x, xp=jnp):
    """Schwefel (2.26) on [-500, 500]^D; minimum 0 at x_i = 420.9687, near the box's corner, far from the second-best
    minima."""
    # Summed per coordinate, each term near 0 at the minimum: float32 keeps ~1e-4 instead of the ~1e-3 of 418.98 D.
    return xp.sum(418.9828872724338 - x * xp.sin(xp.sqrt(xp.abs(x))), axis=-1)


def levy(x, xp=jnp):
    """Levy on [-10, 10]^D; minimum 0 at (1, ..., 1)."""
    w = 1.0 + (x - 1.0) / 4.0
    head = xp.sin(xp.pi * w[..., 0]) ** 2
    body = xp.sum((w[..., :-1] - 1.0) ** 2 * (1.0 + 10.0 * xp.sin(xp.pi * w[..., :-1] + 1.0) ** 2), axis=-1)
    tail = (w[..., -1] - 1.0) ** 2 * (1.0 + xp.sin(2 * xp.pi * w[..., -1]) ** 2)
    return head + body + tail


@functools.lru_cache(maxsize=None)
def rotation(dim: int) -> np.ndarray:
    """A (dim, dim) orthogonal matrix drawn from ``ROTATION_SEED``: the QR factor of a standard normal matrix with the
    signs of R's diagonal taken out (a uniform draw from the orthogonal group, Mezzadri 2007)."""
    q, r = np.linalg.qr(np.random.default_rng(ROTATION_SEED).standard_normal((dim, dim)))
    return q * np.sign(np.diag(r))


def _rotated(x, xp):
    """``R (x - SHIFT)`` of every row of x (..., D)."""
    return (x - SHIFT) @ xp.asarray(rotation(x.shape[-1]).T, dtype=x.dtype)


def rotated_ellipsoid(x, xp=jnp):
    """sum_i CONDITION^((i - 1) / (D - 1)) y_i^2, y = R (x - SHIFT): minimum 0 at x = SHIFT, a valley whose axes are
    neither the coordinates' nor of one length (BBOB f10)."""
    d = x.shape[-1]
    weights = xp.asarray(CONDITION ** (np.arange(d) / max(d - 1, 1)), dtype=x.dtype)
    return xp.sum(weights * _rotated(x, xp) ** 2, axis=-1)


def rotated_rastrigin(x, xp=jnp):
    """Rastrigin of y = R (x - SHIFT): minimum 0 at x = SHIFT, its grid of local minima turned off the axes (BBOB
    f15 without its asymmetry and conditioning)."""
    y = _rotated(x, xp)
    return 10.0 * x.shape[-1] + xp.sum(y**2 - 10.0 * xp.cos(2 * xp.pi * y), axis=-1)


BENCHMARKS = {"ackley": (ackley, 32.768), "griewank": (griewank, 600.0), "schwefel": (schwefel, 500.0),
              "levy": (levy, 10.0)}
"""The standard test functions of the annealer's benchmark: name -> (function, half-width of the box [-h, h]^D)."""
CORRELATED = {"rotated-ellipsoid": (rotated_ellipsoid, 5.0), "rosenbrock": (rosenbrock, 5.0),
              "rotated-rastrigin": (rotated_rastrigin, 5.0)}
"""Problems no coordinate move can follow, on [-5, 5]^D: name -> (function, half-width of the box)."""
ALL = {**BENCHMARKS, **CORRELATED}
"""Every named test function: name -> (function, half-width of the box)."""
