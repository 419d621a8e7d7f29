"""What every model shares: the scored time window and the validation of control tables."""

from __future__ import annotations

import numpy as np


class ScoredWindow:
    """Ticks of the settle phase and of the scored window, for configs with settle_s, duration_s, tick_s."""

    @property
    def settle_ticks(self) -> int:
        return int(round(self.settle_s / self.tick_s))

    @property
    def score_ticks(self) -> int:
        return int(round(self.duration_s / self.tick_s))


def check_controls(model, controls, batched: bool = True, unit: str = "") -> np.ndarray:
    """``controls`` as float32 if it is (B, *control_shape) (or one table) within the bounds, else ValueError."""
    arr = np.asarray(controls, np.float32)
    shape = arr.shape[1:] if batched else arr.shape
    if arr.ndim != len(model.control_shape) + batched or shape != model.control_shape:
        want = ("(B, " if batched else "(") + ", ".join(map(str, model.control_shape)) + ")"
        raise ValueError(f"controls must have shape {want}, got {arr.shape}.")
    if not np.all(np.isfinite(arr)) or arr.min() < model.control_low or arr.max() > model.control_high:
        raise ValueError(f"controls must be finite and lie in [{model.control_low:.4g}, {model.control_high:.4g}]{unit}.")
    return arr
