"""The point-mass spider's settings (``PointMassConfig``: every physical constant, in SI units) and its layout of
legs, muscles and points."""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np

from spider_mjx.legs import SPIDER, Legs
from spider_mjx.models.contract import Conditions, ScoredWindow

LEGS = SPIDER
"""The legs this model's body has (``spider_mjx.legs``)."""
LEG_AZIMUTH_DEG = (20.0, 60.0, 100.0, 140.0, -20.0, -60.0, -100.0, -140.0)
MUSCLE_NAMES = ("vertical_hip", "horizontal_hip", "upper_leg", "lower_leg")
N_MUSCLES_PER_LEG, N_POINTS = 4, 33
CONDITION_FIELDS = {f.name for f in dataclasses.fields(Conditions)}
# Per leg, the points from the cephalothorax to the foot (indices into the (33, 3) positions of ``stacked_positions``).
LEG_POINT_CHAINS = np.stack([np.zeros(LEGS.count, int)] + [1 + LEGS.count * j + np.arange(LEGS.count)
                                                         for j in range(4)], axis=1)


@dataclasses.dataclass(frozen=True)
class PointMassConfig(ScoredWindow, Conditions):
    """Every physical constant of the point-mass spider, in SI units, in one place (and the shared ``Conditions``:
    lost legs, terrain; its body cannot pitch or roll, so it only starts upright)."""

    LEGS: ClassVar[Legs] = LEGS

    # Geometry (m) and rest pose (deg, elevation of each segment in the leg plane).
    hip_radius_m: float = 0.05
    body_above_hips_m: float = 0.01
    femur_m: float = 0.08
    tibia_m: float = 0.10
    tarsus_m: float = 0.05
    femur_elevation_deg: float = 35.0
    tibia_elevation_deg: float = -60.0
    tarsus_elevation_deg: float = -80.0
    # Masses (kg).
    body_mass_kg: float = 0.3
    joint_mass_kg: float = 0.02
    # Joint limits (deg, symmetric about rest): the paper's 60 degree hip arc is +-30.
    hip_limit_deg: float = 30.0
    knee_limit_deg: float = 45.0
    ankle_limit_deg: float = 45.0
    # Muscle geometry of eq. (2) per muscle type (vertical hip, horizontal hip, upper, lower), m.
    joint_radius_m: tuple[float, float, float, float] = (0.010, 0.010, 0.008, 0.006)
    anchor_gap_m: tuple[float, float, float, float] = (0.020, 0.020, 0.020, 0.015)
    muscle_stiffness_n_per_m: tuple[float, float, float, float] = (2.0e4, 2.0e4, 2.0e4, 2.0e4)
    muscle_damping_ns_per_m: tuple[float, float, float, float] = (400.0, 400.0, 400.0, 400.0)
    # Joint stops beyond the limits (N m / rad).
    limit_stiffness_nm_per_rad: float = 20.0
    # Ground.
    gravity_m_per_s2: float = 9.8
    ground_stiffness_n_per_m: float = 1500.0
    ground_damping_ns_per_m: float = 3.0
    friction_coefficient: float = 0.8
    # Objective reference: muscle energy of about a random control table, per scored second (J/s).
    reference_power_w: float = 50.0
    # Time (the scored window and the start: ScoredWindow).
    substeps: int = 5
    values_per_cycle: int = 100
    drop_height_m: float = 0.001
    """Height of the lowest point above the ground at the start."""
    # Computation.
    slice_candidates: int = 32768
    """Most candidates one evaluation simulates at once (on several devices the driver gives each its own
    chains to evaluate): larger batches run in slices of at most this many, one slice after another, which
    keeps a GPU's working set small enough to run faster than all at once (docs/performance.md)."""

    def __post_init__(self):
        self.check_conditions()
        if self.start_pose != "upright":
            raise ValueError(f"start_pose {self.start_pose}: the point-mass spider's body cannot pitch or roll (its "
                             "orientation is its heading alone), so it only starts upright; righting is a study of "
                             "the rigid spider.")
        for f in dataclasses.fields(self):
            if f.name in CONDITION_FIELDS:
                continue
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            for v in values:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ValueError(f"{f.name} must be a finite number, got {value!r}.")
            if isinstance(value, tuple) and len(value) != N_MUSCLES_PER_LEG:
                raise ValueError(f"{f.name} needs one value per muscle type ({N_MUSCLES_PER_LEG}), got {len(value)}.")
        if self.substeps < 1 or self.values_per_cycle < 1 or int(self.substeps) != self.substeps:
            raise ValueError("substeps and values_per_cycle must be positive integers.")
        if self.slice_candidates < 1 or int(self.slice_candidates) != self.slice_candidates:
            raise ValueError(f"slice_candidates must be a positive integer, got {self.slice_candidates!r}.")
        self.check_window()
        positive = ("hip_radius_m", "femur_m", "tibia_m", "tarsus_m", "body_mass_kg", "joint_mass_kg",
                    "ground_stiffness_n_per_m", "gravity_m_per_s2")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}.")
        if not 0 <= self.friction_coefficient:
            raise ValueError("friction_coefficient must be >= 0.")
        for name in ("hip_limit_deg", "knee_limit_deg", "ankle_limit_deg"):
            if not 0 < getattr(self, name) < 90:
                raise ValueError(f"{name} must lie in (0, 90) degrees (eq. 2 is monotonic there).")

    @property
    def body_length_m(self) -> float:
        """Carapace diameter (the hip ring), the unit of 'body lengths per second'."""
        return 2.0 * self.hip_radius_m
