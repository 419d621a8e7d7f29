"""A body's legs as its model declares them: their names and sides, and the two halves of its alternating gait.

A model's config names its legs (``Conditions.LEGS``) and the model offers them as ``model.legs``; gait
analysis, the annealer's leg-grouped proposals and the conditions (which legs are lost) read them from
there, so a body with another number of legs declares its own. Legs are listed left side first, front to
back, then the right side in the same order, and every per-leg array of the package (control rows,
foot contacts, feet, footfall diagrams) uses this order; leg ``i`` on the left mirrors leg
``i + count / 2`` on the right.

:data:`SPIDER` is the eight legs both spiders declare: L1..L4, R1..R4, with the alternating tetrapods
{L1, L3, R2, R4} and {L2, L4, R1, R3}. A hexapod would declare ``Legs(("L1", "L2", "L3", "R1", "R2",
"R3"), ((0, 2, 4), (1, 3, 5)), "alternating tripod")``.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Legs:
    """The legs of one body: ``names`` (left side, then right), and the two halves of ``alternating`` (leg
    indices, half a stride apart in the gait named ``alternating_gait``)."""

    names: tuple[str, ...]
    alternating: tuple[tuple[int, ...], tuple[int, ...]]
    alternating_gait: str

    def __post_init__(self):
        count = len(self.names)
        if count < 2 or count % 2 or len(set(self.names)) != count:
            raise ValueError(f"legs must be an even number of distinct names (left side, then right), got "
                             f"{self.names!r}.")
        halves = [sorted(half) for half in self.alternating]
        if len(halves) != 2 or sorted(halves[0] + halves[1]) != list(range(count)):
            raise ValueError(f"the alternating gait's two halves must share out legs 0..{count - 1} between them, "
                             f"got {self.alternating!r}.")

    @property
    def count(self) -> int:
        return len(self.names)

    def is_left(self, leg: int) -> bool:
        """Whether leg index ``leg`` is on the left side."""
        return leg < self.count // 2

    def mirrored(self) -> tuple[tuple[int, int], ...]:
        """Each left leg with its mirror leg on the right: (L1, R1), (L2, R2), ..."""
        half = self.count // 2
        return tuple((leg, leg + half) for leg in range(half))

    def stride_phases(self) -> tuple[float, ...]:
        """Each leg's stride phase in the alternating gait: 0 for the first half, 1/2 for the second."""
        return tuple(0.5 if leg in self.alternating[1] else 0.0 for leg in range(self.count))


SPIDER = Legs(("L1", "L2", "L3", "L4", "R1", "R2", "R3", "R4"), ((0, 2, 5, 7), (1, 3, 4, 6)), "alternating tetrapod")
"""The eight legs of both spiders, and their alternating tetrapods L1 L3 R2 R4 and L2 L4 R1 R3."""
