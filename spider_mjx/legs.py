"""The eight legs, named once for both spiders: names, sides, and the two alternating tetrapods.

Legs are L1..L4 (left, front to back) then R1..R4; every per-leg array of the package (control
rows, foot contacts, feet, footfall diagrams) uses this order.
"""

from __future__ import annotations

LEG_NAMES = ("L1", "L2", "L3", "L4", "R1", "R2", "R3", "R4")
N_LEGS = len(LEG_NAMES)
TETRAPOD_A = (0, 2, 5, 7)
"""L1 L3 R2 R4: one half of the alternating tetrapod gait."""
TETRAPOD_B = (1, 3, 4, 6)
"""L2 L4 R1 R3: the other half, half a cycle apart."""


def is_left(leg: int) -> bool:
    """Whether leg index ``leg`` is on the left side (L1..L4)."""
    return leg < N_LEGS // 2
