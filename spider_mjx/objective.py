"""The paper's objective (eq. 4) with per-chain weights, and terms against gaits that do not walk; lower is better.

    E = v1 Em / Em_ref + v2 (-vx) / v_ref + v3 Eu / Eu_ref + v4 |y| / y_ref        (the paper's eq. 4)
      + v5 |dpsi| / psi_ref + v6 fallen + v7 sd(dx) / dx_ref                       (added here)
      + v8 (t_right / duration + 1 - upright_after + short)                        (righting)
      + v9 flight + v10 max(duty_walk - duty, 0)                                   (walking, not hopping)
      + v11 |turn_rate - target_turn| / (1 rad/s) + v12 |path_speed - target_speed| / v_ref   (behaviour targets)

* Em: energy spent by the muscles or motors (J) over the scored window;
* -vx: minus the forward speed (m/s: the body's displacement along its start heading over the
  window, divided by the window's duration), so with v2 >= 0 faster forward motion LOWERS E;
* Eu: roughness of the control table (the paper's sum of mean |first| and |second| differences);
* |y|: sideways drift (m), the lateral penalty the paper added in Experiment II;
* |dpsi|: heading change over the window (rad): turning and spinning in place;
* fallen: 1 when the body's up axis tilted more than 60 degrees from vertical at any scored tick,
  else 0 (a fixed penalty: a fall costs the same whenever it happens, so a gait that flips late
  in the window gains nothing from the distance it made before; docs/results.md measures it);
* sd(dx): the spread (standard deviation) of the forward displacement per control period over
  the window's whole periods (m): a gait that surges once and stalls loses to one that walks
  every period;
* t_right and upright_after: the first scored time (s) at which the body's up axis is within 60
  degrees of vertical (the window's duration if it never is), and the fraction of the scored
  ticks from then on at which it still is (0 if never): a spider that starts on its back or side
  is rewarded for righting itself soon and staying upright; ``short`` is how far the most
  upright moment of a body that never rights fell short of upright, (0.5 - up_max) / 1.5 (0 once it
  rights), so that the chains that do not right themselves are still ranked by how close they came;
* flight: the share of scored ticks with no foot on the ground (the model's ``airborne_fraction``; the rigid
  spider's body on the ground counts as support): a hop's flight phase;
* max(duty_walk - duty, 0): how far the mean duty factor (the share of scored ticks the average present foot is on
  the ground) falls short of ``WALKING_DUTY`` (0.5, the walk/run boundary of legged locomotion: a walk keeps each
  foot down at least half the time, a hop or a run less). Above it the term is 0, so that the search trades no
  speed for more support than a walk needs;
* |turn_rate - target_turn|: how far the turn rate (rad/s, the heading change over the window / its duration;
  positive turns left) misses the chain's target turn rate ``target_turn_rate_rad_s``, per rad/s;
* |path_speed - target_speed|: how far the speed along the body's own heading (the model's ``path_speed``: its
  displacement along the way it faces, tick by tick, so a turning gait's speed along its arc; negative walking
  backwards) misses the chain's target speed ``target_speed_bl_s`` (body lengths per second; negative: backwards),
  per body length per second. With v11 and v12 a population holds a grid of behaviours: each chain's targets are
  its own, like its weights (the ``repertoire`` command).

Each term is divided by a reference magnitude of its model (``Model.term_scales``: a reference
power times the scored duration, one body length per second, one unit of roughness per control
function, one body length, one radian, one, one body length per period; the shares are fractions; one radian per
second, one body length per second), so the weights are dimensionless and their ratios mean what the paper's do ("Eu 10x Ev, Ev 10x Em"). All weights
must be finite and >= 0; v5..v12 are 0 unless a preset or the user sets them. The targets are any finite numbers
(0 unless set), and are read only where their weight is positive.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from spider_mjx import batching

TERMS = ("energy", "velocity", "smoothness", "lateral", "heading", "upright", "steadiness", "righting", "flight",
         "support", "turning", "pace")
"""The objective's weights, in the order of a chain's weight row."""
TARGETS = ("target_turn_rate_rad_s", "target_speed_bl_s")
"""The behaviour targets of the tracking terms (``turning``, ``pace``), after the weights in a chain's row."""
COLUMNS = TERMS + TARGETS
"""A chain's row of objective parameters (``weight_matrix``): its weights, then its targets."""
LABELS = {"energy": "E", "velocity": "V", "smoothness": "S", "lateral": "L", "heading": "H", "upright": "U",
          "steadiness": "D", "righting": "R", "flight": "F", "support": "G", "turning": "T", "pace": "P"}
"""The letter of each weight in a setting's label ("E1 V10 S100"; D for the spread of displacement, G for ground
support)."""
MEANINGS = {
    "energy": "v1: the energy spent, per reference energy",
    "velocity": "v2: minus the forward speed, per body length per second",
    "smoothness": "v3: the roughness Eu of the control table",
    "lateral": "v4: the sideways drift, per body length",
    "heading": "v5: turning, |heading change| per radian",
    "upright": "v6: the penalty for a fall, tilting more than 60 degrees",
    "steadiness": "v7: the spread of the forward displacement per control period, per body length",
    "righting": "v8: the time to right the body (per scored duration) plus the share of ticks not upright after it",
    "flight": "v9: the share of scored time with no foot on the ground, a hop's flight phase",
    "support": "v10: how far the mean duty factor (share of time a foot is down) falls short of a walk's 0.5",
    "turning": "v11: how far the turn rate misses the target turn rate, per rad/s",
    "pace": "v12: how far the speed along the body's heading misses the target speed, per body length per second",
    "target_turn_rate_rad_s": "the turn rate (rad/s, positive turns left) that v11 aims at",
    "target_speed_bl_s": "the speed along the body's heading (body lengths/s, negative: backwards) that v12 aims at",
}
"""What each weight weighs and each target is, in a phrase (the command line's help of its flag)."""
WALKING_DUTY = 0.5
"""The least mean duty factor of a walk; the support term counts the shortfall below it."""
UPRIGHT_MIN = 0.5
"""Lowest up-axis component (the cosine of the tilt from vertical, 60 degrees) at which the body counts as upright."""


@dataclasses.dataclass(frozen=True)
class Weights:
    """v1..v4 of eq. (4) (energy, forward velocity, smoothness Eu, lateral drift), v5..v10 (heading change,
    falling, spread of per-period displacement, righting, flight share, the duty factor's shortfall below a walk's),
    v11 and v12 (missing the target turn rate and speed) and those targets."""

    energy: float = 0.0
    velocity: float = 1.0
    smoothness: float = 0.0
    lateral: float = 0.0
    heading: float = 0.0
    upright: float = 0.0
    steadiness: float = 0.0
    righting: float = 0.0
    flight: float = 0.0
    support: float = 0.0
    turning: float = 0.0
    pace: float = 0.0
    target_turn_rate_rad_s: float = 0.0
    """The turn rate (rad/s, positive turns left) that ``turning`` aims at."""
    target_speed_bl_s: float = 0.0
    """The speed along the body's heading (body lengths/s, negative: backwards) that ``pace`` aims at."""

    def __post_init__(self):
        for name in COLUMNS:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                what = f"target `{name}` must be a finite number" if name in TARGETS else \
                    f"weight {name} must be a finite number >= 0"
                raise ValueError(f"{what}, got {value!r}.")
            if name in TERMS and value < 0:
                raise ValueError(f"weight {name} must be a finite number >= 0, got {value!r}.")
        if not any(getattr(self, name) for name in TERMS):
            raise ValueError("at least one objective weight must be positive.")

    def as_array(self) -> np.ndarray:
        """The chain's row of ``COLUMNS``: its weights, then its targets."""
        return np.array([getattr(self, name) for name in COLUMNS], np.float32)

    def label(self) -> str:
        """The weights that are set ("E1 V10 S100"), with the targets of those that track one ("T1 P1 @ 0.5 rad/s
        1 BL/s")."""
        label = " ".join(f"{LABELS[name]}{getattr(self, name):g}" for name in TERMS if getattr(self, name))
        aims = ([f"{self.target_turn_rate_rad_s:g} rad/s"] if self.turning else []) + (
            [f"{self.target_speed_bl_s:g} BL/s"] if self.pace else [])
        return f"{label} @ {' '.join(aims)}" if aims else label


def weight_matrix(weights: list[Weights] | Weights, chains: int) -> np.ndarray:
    """(chains, len(COLUMNS)) weights and targets: one setting for all chains, or settings repeated in equal
    blocks."""
    weights = [weights] if isinstance(weights, Weights) else list(weights)
    if chains % len(weights):
        raise ValueError(f"{chains} chains cannot be split evenly over {len(weights)} weight settings.")
    return np.repeat(np.stack([w.as_array() for w in weights]), chains // len(weights), axis=0)


def padded(chain_weights) -> np.ndarray:
    """(chains, len(COLUMNS)) weights and targets from a saved (chains, k) array of the first k COLUMNS (older runs
    have fewer terms and no targets; the missing weights and targets are 0)."""
    w = np.asarray(chain_weights, np.float32)
    return np.pad(w, ((0, 0), (0, len(COLUMNS) - w.shape[1])))


def combine(terms: dict, weights, scales: dict):
    """E (B,) from a model's terms (dict of (B,)) and per-candidate weights and targets (B, len(COLUMNS))."""
    w = jnp.asarray(weights)
    if w.shape[-1] != len(COLUMNS):
        raise ValueError(f"weights must have one column per objective weight and target ({len(COLUMNS)}: "
                         f"objective.COLUMNS), got {w.shape[-1]}.")
    target = {name: w[:, len(TERMS) + i] for i, name in enumerate(TARGETS)}
    parts = (
        terms["energy"] / scales["energy"],
        -terms["forward_velocity"] / scales["forward_velocity"],
        terms["smoothness"] / scales["smoothness"],
        jnp.abs(terms["lateral_drift"]) / scales["lateral_drift"],
        jnp.abs(terms["heading_change"]) / scales["heading_change"],
        terms["fallen"],
        terms["steadiness"] / scales["steadiness"],
        terms["righting_time"] / scales["righting_time"] + 1.0 - terms["upright_after"]
        + jnp.maximum(UPRIGHT_MIN - terms["highest_up"], 0.0) / (1.0 + UPRIGHT_MIN),
        terms["airborne_fraction"],
        jnp.maximum(WALKING_DUTY - terms["duty_factor"], 0.0),
        jnp.abs(terms["turn_rate"] - target["target_turn_rate_rad_s"]),
        jnp.abs(terms["path_speed"] / scales["forward_velocity"] - target["target_speed_bl_s"]),
    )
    # A zero weight must not let a NaN term through (0 * NaN): select instead of multiplying.
    return sum(jnp.where(w[:, i] > 0, w[:, i] * part, 0.0) for i, part in enumerate(parts))


def energy_function(model, micro_batch: int | None = None, controls=None):
    """The annealer's batched energy: (B, D) searched vectors and (B, len(COLUMNS)) weights and targets -> (E,
    terms).

    ``controls`` (a ``spider_mjx.controls.Controls``) renders the vectors into tables (None: they are the flat
    tables). With ``micro_batch`` the population is simulated ``micro_batch`` candidates at a time (a
    ``lax.map`` over equal slices, one slice too where it is the whole batch), so populations larger than device
    memory still run in one call, and every device of a run simulates its share by the same program whatever the
    device count (the same bits: docs/devices.md).
    """

    def simulate(tables):
        batch = tables.shape[0]
        if micro_batch is None or micro_batch > batch:
            return model.terms(tables)
        if batch % micro_batch:
            raise ValueError(f"a population of {batch} does not split into micro-batches of {micro_batch}.")
        return batching.in_slices(model.terms, tables, micro_batch, loop_always=True)

    def fn(x, weights):
        tables = x.reshape((x.shape[0],) + model.control_shape) if controls is None else controls.render(x)
        terms = simulate(tables)
        e = combine(terms, weights, model.term_scales)
        # A blown-up simulation may leave finite-looking terms beside NaN ones: any NaN -> +inf.
        bad = jnp.zeros_like(e, dtype=bool)
        for value in terms.values():
            bad = bad | ~jnp.isfinite(value)
        return jnp.where(bad, jnp.inf, e), terms

    return fn
