"""Batched test energies with known minima, for checking optimisers: (B, D) -> (B,)."""

import jax.numpy as jnp


def sphere(x):
    """Sum of squares; minimum 0 at the origin."""
    return jnp.sum(x**2, axis=-1)


def rastrigin(x):
    """Rastrigin on [-5.12, 5.12]^D; minimum 0 at the origin, a local minimum near every integer point."""
    return 10.0 * x.shape[-1] + jnp.sum(x**2 - 10.0 * jnp.cos(2 * jnp.pi * x), axis=-1)


def rosenbrock(x):
    """Rosenbrock's banana valley; minimum 0 at (1, ..., 1)."""
    return jnp.sum(100.0 * (x[..., 1:] - x[..., :-1] ** 2) ** 2 + (1.0 - x[..., :-1]) ** 2, axis=-1)
