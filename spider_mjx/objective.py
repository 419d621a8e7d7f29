"""The paper's objective (eq. 4) with per-chain weights, lower is better.

    E = v1 * Em / Em_ref  +  v2 * (-vx) / v_ref  +  v3 * Eu / Eu_ref  +  v4 * |y| / y_ref

* Em: energy spent by the muscles or motors (J) over the scored window;
* -vx: minus the mean forward velocity (m/s), so with v2 >= 0 faster forward motion LOWERS E;
* Eu: roughness of the control table (the paper's sum of mean |first| and |second| differences);
* |y|: sideways drift (m), the lateral penalty the paper added in Experiment II.

Each term is divided by a reference magnitude of its model (``Model.term_scales``: a reference
power times the scored duration, one body length per second, one unit of roughness per control
function, one body length), so the weights are dimensionless and their ratios mean what the
paper's do ("Eu 10x Ev, Ev 10x Em"). All weights must be finite and >= 0.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx import batching

TERMS = ("energy", "velocity", "smoothness", "lateral")


@dataclasses.dataclass(frozen=True)
class Weights:
    """v1..v4 of eq. (4): energy, forward velocity, smoothness (Eu), lateral drift."""

    energy: float = 0.0
    velocity: float = 1.0
    smoothness: float = 0.0
    lateral: float = 0.0

    def __post_init__(self):
        for name in TERMS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
                raise ValueError(f"weight {name} must be a finite number >= 0, got {value!r}.")
        if not any(getattr(self, name) for name in TERMS):
            raise ValueError("at least one objective weight must be positive.")

    def as_array(self) -> np.ndarray:
        return np.array([getattr(self, name) for name in TERMS], np.float32)

    def label(self) -> str:
        return " ".join(f"{name[0].upper()}{getattr(self, name):g}" for name in TERMS if getattr(self, name))


def weight_matrix(weights: list[Weights] | Weights, chains: int) -> np.ndarray:
    """(chains, 4) weights: one setting for all chains, or settings repeated in equal blocks."""
    weights = [weights] if isinstance(weights, Weights) else list(weights)
    if chains % len(weights):
        raise ValueError(f"{chains} chains cannot be split evenly over {len(weights)} weight settings.")
    return np.repeat(np.stack([w.as_array() for w in weights]), chains // len(weights), axis=0)


def combine(terms: dict, weights, scales: dict):
    """E (B,) from a model's terms (dict of (B,)) and per-candidate weights (B, 4)."""
    w = jnp.asarray(weights)
    parts = (
        terms["energy"] / scales["energy"],
        -terms["forward_velocity"] / scales["forward_velocity"],
        terms["smoothness"] / scales["smoothness"],
        jnp.abs(terms["lateral_drift"]) / scales["lateral_drift"],
    )
    # A zero weight must not let a NaN term through (0 * NaN): select instead of multiplying.
    return sum(jnp.where(w[:, i] > 0, w[:, i] * part, 0.0) for i, part in enumerate(parts))


def energy_function(model, micro_batch: int | None = None):
    """The annealer's batched energy: (B, D) flat controls and (B, 4) weights -> (E, terms).

    With ``micro_batch`` the population is simulated ``micro_batch`` candidates at a time (a
    ``lax.map`` over equal slices), so populations larger than device memory still run in one call.
    """

    def simulate(tables):
        batch = tables.shape[0]
        if micro_batch is None or micro_batch >= batch:
            return model.terms(tables)
        if batch % micro_batch:
            raise ValueError(f"a population of {batch} does not split into micro-batches of {micro_batch}.")
        return batching.in_slices(model.terms, tables, micro_batch)

    def fn(x, weights):
        terms = simulate(x.reshape((x.shape[0],) + model.control_shape))
        e = combine(terms, weights, model.term_scales)
        # A blown-up simulation may leave finite-looking terms beside NaN ones: any NaN -> +inf.
        bad = jnp.zeros_like(e, dtype=bool)
        for value in terms.values():
            bad = bad | ~jnp.isfinite(value)
        return jnp.where(bad, jnp.inf, e), terms

    return fn
