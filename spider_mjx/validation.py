"""Validation of gaits: do a run's best control tables walk for longer than they were scored, and from other starts?

A gait scored over a few seconds can exploit its window: surge and stall, turn, drift or flip
after it. :func:`validate` re-simulates tables for ``seconds`` (default 20) after the same settle
phase and warm-up, from the nominal start and from a few perturbed ones (:data:`PERTURBATIONS`:
the body turned, raised, the table's phase shifted), and reports per table the figures below.
A model with a reference simulator (``SpiderModel.reference_simulator``: MuJoCo C for the rigid
spider in MJX) replays the nominal start in it too, and the perturbed starts and the replay
that classifies the gait run there (an independent check, and no compilation per start):

* ``speed_body_lengths_per_s``: forward displacement along the start heading over the whole
  validation / its duration, in body lengths per second;
* ``heading_change_rad``, ``lateral_drift_m`` (signed, to the left of the start heading);
* ``turn_rate_rad_s`` (the heading change / the duration, positive to the left) and
  ``path_speed_body_lengths_per_s`` (the speed along the body's own heading, the model's ``path_speed``: a turning
  gait's speed along its arc, negative backwards), in body lengths per second;
* ``upright`` (the body's up axis stayed within 60 degrees of vertical at every tick,
  ``objective.UPRIGHT_MIN``) and ``lowest_up`` (the least vertical component of the up axis);
* ``straight``: upright, heading change within ``straight_rad`` and lateral drift at most a
  quarter of the forward distance (which must be positive);
* ``cost_of_transport``, ``flight_fraction`` (share of ticks with no foot down; the rigid spider's body on
  the ground counts as support), ``duty_factor`` (mean share of ticks a present foot is down), ``gait``
  (class of the footfall pattern, ``spider_mjx.gait``) and ``walks`` (``gait.walks`` of the three);
* ``worst``: the worst speed, heading change, drift and uprightness over every start.

The best chain of a set (:func:`best_of`) is the fastest straight one, else the fastest upright
one, else the fastest.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np

from spider_mjx import gait, models, objective
from spider_mjx.models import SpiderModel

PERTURBATIONS = (
    ("turned 0.1 rad", {"start_heading_rad": 0.1}),
    ("raised 5 mm", {"start_raise_m": 0.005}),
    ("phase +0.05 s", {"phase_offset_s": 0.05}),
)
"""Perturbed starts of every validated table: (name, model settings)."""
REFERENCE_START = "reference simulator"
"""The name of the nominal start re-simulated in the model's reference simulator (MuJoCo C for MJX)."""
MEASURES = ("speed_body_lengths_per_s", "heading_change_rad", "lateral_drift_m", "upright", "lowest_up")
DEFAULT_CHAINS = 8
"""Chains of each setting validated unless a run says otherwise."""
STRAIGHT_DRIFT_PER_DISTANCE = 0.25
"""A straight gait drifts sideways at most this fraction of its forward distance."""


@dataclasses.dataclass(frozen=True)
class ValidationConfig:
    """Which chains are validated, for how long, and what counts as straight."""

    validate_chains: int | None = None
    """Best chains of each objective setting re-simulated for the validation (default 8, or all of a setting's when
    it has fewer; 0: none)."""
    validate_s: float = 20.0
    """Simulated seconds of each validation, after the settle phase and warm-up."""
    straight_rad: float = 0.5
    """Largest heading change (rad) over the validation of a gait that counts as straight."""
    validate_perturbed: bool = True
    """Also validate from perturbed starts (turned, raised, phase-shifted; gaits of MJX or MuJoCo Warp also in
    MuJoCo C, the reference simulator)."""

    def __post_init__(self):
        if self.validate_chains is not None and (isinstance(self.validate_chains, bool) or not isinstance(self.validate_chains, int)
                                        or self.validate_chains < 0):
            raise ValueError(f"`validate_chains` must be an integer >= 0, got {self.validate_chains!r}.")
        if not (isinstance(self.validate_s, (int, float)) and math.isfinite(self.validate_s) and self.validate_s > 0):
            raise ValueError(f"`validate_s` must be a positive number of seconds, got {self.validate_s!r}.")
        if not (isinstance(self.straight_rad, (int, float)) and math.isfinite(self.straight_rad)
                and self.straight_rad > 0):
            raise ValueError(f"`straight_rad` must be a positive angle in radians, got {self.straight_rad!r}.")

    def count(self, chains_per_setting: int) -> int:
        """How many chains of each setting are validated."""
        return min(DEFAULT_CHAINS, chains_per_setting) if self.validate_chains is None else self.validate_chains

    def check(self, model: SpiderModel, chains_per_setting: int) -> None:
        """One sentence if this validation does not fit the run (before anything is simulated)."""
        if self.validate_chains is not None and self.validate_chains > chains_per_setting:
            raise ValueError(f"`validate_chains` {self.validate_chains} is more than the {chains_per_setting} chains of each "
                             "objective setting.")
        lead_s = model.config.lead_ticks * model.config.tick_s
        if self.count(chains_per_setting) and lead_s >= self.validate_s:
            raise ValueError(f"the settle phase and warm-up ({lead_s:g} s) are longer than `validate_s` "
                             f"{self.validate_s:g}: validate for longer than the start takes.")


def measures(model: SpiderModel, terms: dict, seconds: float, straight_rad: float) -> dict:
    """Per-table validation figures (arrays) from the terms of a ``seconds``-long window."""
    terms = {k: np.asarray(v, np.float64) for k, v in jax.device_get(terms).items()}
    distance = terms["forward_velocity"] * seconds
    upright = terms["lowest_up"] >= objective.UPRIGHT_MIN
    heading, drift = terms["heading_change"], terms["lateral_drift"]
    straight = (upright & (np.abs(heading) <= straight_rad) & (distance > 0)
                & (np.abs(drift) <= STRAIGHT_DRIFT_PER_DISTANCE * distance))
    return {"speed_body_lengths_per_s": terms["forward_velocity"] / model.body_length_m, "heading_change_rad": heading,
            "turn_rate_rad_s": terms["turn_rate"], "path_speed_body_lengths_per_s": terms["path_speed"] / model.body_length_m,
            "lateral_drift_m": drift, "upright": upright, "lowest_up": terms["lowest_up"], "straight": straight,
            "cost_of_transport": gait.cost_of_transport(terms["energy"], model.total_mass_kg, distance),
            "flight_fraction": terms["airborne_fraction"], "duty_factor": terms["duty_factor"]}


def _worst(by_start: list[dict]) -> dict:
    """The worst of each measure over the starts (dicts of per-table arrays): the least speed, the largest
    heading change and drift (signed), upright and straight only if from every start."""
    stack = lambda key: np.stack([m[key] for m in by_start])
    largest = lambda a: np.take_along_axis(a, np.argmax(np.abs(a), axis=0)[None], axis=0)[0]
    return {"speed_body_lengths_per_s": stack("speed_body_lengths_per_s").min(axis=0),
            "heading_change_rad": largest(stack("heading_change_rad")),
            "lateral_drift_m": largest(stack("lateral_drift_m")), "upright": stack("upright").all(axis=0),
            "lowest_up": stack("lowest_up").min(axis=0), "straight": stack("straight").all(axis=0)}


def _value(v):
    return bool(v) if isinstance(v, (bool, np.bool_)) else float(v)


def validate(model: SpiderModel, tables, chains: list[int], labels: list[str], config: ValidationConfig,
             scored_speed=None) -> dict:
    """Validate ``tables`` (K, *control_shape), the chains ``chains`` of a run (``labels`` their settings); returns
    the ``validation`` object of a run's summary (the module docstring lists its keys)."""
    tables = np.asarray(tables, np.float32)
    long = models.variant(model, duration_s=config.validate_s)
    nominal = measures(long, long.evaluate(tables), config.validate_s, config.straight_rad)
    starts = {"nominal": nominal}
    reference = models.variant(long, **model.reference_simulator) if model.reference_simulator else long
    if config.validate_perturbed:
        if model.reference_simulator:
            starts[REFERENCE_START] = measures(reference, reference.evaluate(tables), config.validate_s,
                                               config.straight_rad)
        for name, settings in PERTURBATIONS:
            perturbed = models.variant(reference, **settings)
            starts[name] = measures(perturbed, perturbed.evaluate(tables), config.validate_s, config.straight_rad)
    worst = _worst(list(starts.values()))
    rows = []
    for i, (chain, table) in enumerate(zip(chains, tables)):
        trajectory = reference.trajectory(table)
        row = {"chain": int(chain), "label": labels[i]}
        if scored_speed is not None:
            row["scored_speed_body_lengths_per_s"] = float(scored_speed[i])
        row.update({k: _value(v[i]) for k, v in nominal.items()})
        row["gait"] = gait.classify(trajectory.foot_contact[trajectory.scored], reference.legs, long.period_ticks)
        row["walks"] = gait.walks(row["gait"], row["flight_fraction"], row["duty_factor"])
        row["worst"] = {k: _value(v[i]) for k, v in worst.items()}
        row["starts"] = {name: {k: _value(m[k][i]) for k in MEASURES} for name, m in starts.items()}
        rows.append(row)
    best = best_of(rows)
    return {"seconds": float(config.validate_s), "straight_rad": float(config.straight_rad), "starts": list(starts),
            **{k: v for k, v in best.items() if k != "starts"}, "best_chain": best["chain"], "chains": rows}


def best_of(rows: list[dict]) -> dict:
    """The fastest straight chain of validated ``rows``, else the fastest upright one, else the fastest."""
    for keep in ("straight", "upright", None):
        candidates = [r for r in rows if keep is None or r[keep]]
        if candidates:
            return max(candidates, key=lambda r: r["speed_body_lengths_per_s"])
    raise ValueError("no validated chains.")


def best_chains(best_energy, groups: list[np.ndarray], count: int) -> list[int]:
    """The ``count`` lowest-energy chains of each group of chain indices (each group one objective setting)."""
    energy = np.asarray(best_energy)
    return [int(c) for group in groups for c in group[np.argsort(energy[group], kind="stable")[:count]]]


CSV_KEYS = ("chain", "speed_body_lengths_per_s", "heading_change_rad", "lateral_drift_m", "upright", "straight",
            "lowest_up", "gait", "flight_fraction", "duty_factor", "walks")


def csv_columns(rows: list[dict]) -> dict:
    """A setting's columns of sweep.csv: its best validated chain (``validated_*``) and that chain's worst speed."""
    best = best_of(rows)
    return {**{f"validated_{k}": best[k] for k in CSV_KEYS},
            "validated_worst_speed_body_lengths_per_s": best["worst"]["speed_body_lengths_per_s"]}
