"""Gradient descent through the physics (optax Adam): the baseline a differentiable simulator invites.

Every chain is an independent projected-Adam run on its control table, in box-normalised
coordinates ``u = (x - low) / (high - low)`` (so the learning rate is a fraction of the box per
step, for every coordinate) and clipped back into ``[0, 1]`` after every update.

One iteration = one update from the gradient held in the state, then ONE batched
``value_and_grad`` of the energy at the new controls (one evaluation per chain, like the
annealer's one proposal per chain; a reverse pass costs a few forward passes, which the
wall-clock comparison shows). ``init`` evaluates ``x0`` with its gradient: one evaluation.

The objective is the annealer's, unchanged: its ``|.|`` terms (lateral drift, the roughness Eu)
are differentiated by their subgradients. Where gradients can fail is contact: the point-mass
ground's stick-slip switch makes the energy piecewise smooth with jumps, so a gradient can be
tiny (a leg not touching moves nothing) or huge (a touchdown moved in time). That shows in the
histories: ``gradient_norm`` (per chain, of the last step) and ``nonfinite_gradients`` (steps whose
gradient had a NaN or inf, which are then skipped).

Only the point-mass spider is differentiable. The rigid spider is not: MuJoCo C has no gradients,
and MJX 3.17's constraint solver runs a ``lax.while_loop`` that reverse mode cannot cross unless
the solver makes exactly one iteration; with one iteration the line search takes the norm of a
zero search direction (in MJX's line search) and every gradient is NaN, in the air as on the
ground.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from spider_mjx import driver, search
from spider_mjx.annealing import shared_settings

Array = jax.Array


@dataclasses.dataclass(frozen=True)
class GradientConfig(search.SearchConfig):
    """Settings of the gradient baseline (box, budget and chunking as for the annealer)."""

    learning_rate: float = 0.01
    """Adam's learning rate, as a fraction of (high - low) per step."""

    def __post_init__(self):
        super().__post_init__()
        search.check_numbers({"learning_rate": self.learning_rate})
        if not 0 < self.learning_rate < np.inf:
            raise ValueError(f"learning_rate must be positive and finite, got {self.learning_rate!r}.")

    def optimizer(self):
        import optax

        return optax.adam(self.learning_rate)


class GradientState(NamedTuple):
    iteration: Array  # () updates done
    x: Array  # (chains, D) current controls
    energy: Array
    aux: dict
    gradient: Array  # (chains, D) dE/du at x (zero where it was not finite)
    optimizer: dict  # optax state leaves (search.as_leaf_dict)
    best_x: Array
    best_energy: Array
    best_aux: dict
    evaluations: Array  # (chains,)
    nonfinite_gradients: Array  # (chains,) evaluations whose gradient had a NaN or inf


State = GradientState
Config = GradientConfig
SERIES = ("energy", "best_energy", "gradient_norm", "nonfinite_gradients")
VERB = "optimising ({name})"
NEEDS_GRADIENTS = True


def from_choice(name: str, annealing, learning_rate: float | None = None, **_) -> GradientConfig:
    """The search contract's ``from_choice``: Adam with ``annealing``'s budget and chunking; ``learning_rate`` None
    keeps its default."""
    return GradientConfig(**shared_settings(annealing), **({} if learning_rate is None else
                                                           {"learning_rate": learning_rate}))


def run_figures(state: GradientState) -> dict:
    """No restarts: every chain descends from its start."""
    return {"restarts": 0}


def _value_and_gradient(energy_fn, x, config, chain_params):
    """Energies and aux at exactly ``x``, per-chain gradients dE/du in box-normalised coordinates (non-finite ones
    zeroed) and which were finite."""

    def total(v):
        energy, aux = search.evaluate(energy_fn, v, chain_params)
        # Chains are independent, so the gradient of the sum is every chain's own gradient.
        return jnp.sum(jnp.where(jnp.isfinite(energy), energy, 0.0)), (energy, aux)

    (_, (energy, aux)), gradient = jax.value_and_grad(total, has_aux=True)(x)
    low, high = config.bounds(x.shape[-1])
    gradient = gradient * (high - low)  # dE/du = dE/dx dx/du
    finite = jnp.all(jnp.isfinite(gradient), axis=1) & jnp.isfinite(energy)
    return energy, aux, jnp.where(finite[:, None], gradient, 0.0), finite


def init(energy_fn: Callable, x0, *, key=None, config: GradientConfig, chain_params=None) -> GradientState:
    """Evaluate x0 and its gradient (``key`` is accepted for a uniform call and not used: Adam is deterministic)."""
    x0 = search.check_start(x0, config)
    return jax.jit(lambda x, p: initial_state(energy_fn, x, config, p))(x0, chain_params)


def initial_state(energy_fn, x0, config: GradientConfig, chain_params) -> GradientState:
    u = search.to_unit(x0, config)
    energy, aux, gradient, finite = _value_and_gradient(energy_fn, x0, config, chain_params)
    return GradientState(
        iteration=jnp.zeros((), jnp.int32), x=x0, energy=energy, aux=aux, gradient=gradient,
        optimizer=search.as_leaf_dict(config.optimizer().init(u)),
        best_x=x0, best_energy=energy, best_aux=aux,
        evaluations=jnp.ones(x0.shape[:1], jnp.int32), nonfinite_gradients=(~finite).astype(jnp.int32),
    )


def step(state: GradientState, energy_fn, config: GradientConfig, chain_params=None):
    optimizer = config.optimizer()
    u = search.to_unit(state.x, config)
    opt_state = search.from_leaf_dict(state.optimizer, jax.eval_shape(optimizer.init, u))
    updates, opt_state = optimizer.update(state.gradient, opt_state, u)
    x = search.from_unit(jnp.clip(u + updates, 0.0, 1.0), config)
    energy, aux, gradient, finite = _value_and_gradient(energy_fn, x, config, chain_params)
    new_state = state._replace(
        iteration=state.iteration + 1, x=x, energy=energy, aux=aux, gradient=gradient,
        optimizer=search.as_leaf_dict(opt_state), **search.keep_best(state, x, energy, aux),
        evaluations=state.evaluations + 1, nonfinite_gradients=state.nonfinite_gradients + (~finite),
    )
    return new_state, jnp.sqrt(jnp.sum(gradient**2, axis=1))


def make_chunk(energy_fn: Callable, config: GradientConfig) -> Callable:
    """A jitted ``(state, chain_params, length) -> (state, chunk_summary)`` running ``length`` updates."""
    return search.scan_chunk(step, energy_fn, config, lambda state, norms, length: {
        "gradient_norm": norms[length - 1], "nonfinite_gradients": state.nonfinite_gradients})


def run(energy_fn: Callable, x0, **kwargs) -> driver.Result:
    """Adam on every chain for ``config.iterations`` steps: :func:`spider_mjx.driver.run` of this module."""
    return driver.run(sys.modules[__name__], energy_fn, x0, **kwargs)
