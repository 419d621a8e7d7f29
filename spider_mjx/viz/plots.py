"""Static figures of results (matplotlib, no display needed)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from spider_mjx import gait


def throughput_plot(result: dict, path: Path) -> Path:
    """Candidate-simulated-seconds per second against batch size for each evaluator row of a bench."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    series: dict[str, list] = {}
    for row in result["rows"]:
        if "candidate_sim_s_per_s" in row:
            series.setdefault(row["row"], []).append((row["batch"], row["candidate_sim_s_per_s"]))
    for name, points in series.items():
        batch, rate = zip(*sorted(points))
        ax.loglog(batch, rate, "o-" if len(points) > 1 else "s", label=name)
    ax.set(xlabel="candidates per batch", ylabel="candidate-simulated seconds / s", title=result["device"])
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return Path(path)


def footfall_png(panels: list[dict | None], columns: int = 1, last_s: float | None = None) -> bytes:
    """A PNG of Hildebrand footfall diagrams side by side: one panel per dict of ``title``, ``contact`` ((T, 8) bool),
    ``time_s`` (T,) and ``leg_names``, laid out in ``columns`` columns (filled column by column) and each cut to
    its last ``last_s`` seconds (None: whole); a None panel, and every place after the last, is left empty. Each
    panel's title gets the gait class, flight share and mean duty factor of what it shows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = -(-len(panels) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(6.5 * columns, 1.9 * rows), squeeze=False)
    for k, panel in enumerate(list(panels) + [None] * (rows * columns - len(panels))):
        ax = axes[k % rows, k // rows]
        if panel is None:
            ax.set_visible(False)
            continue
        contact, time_s = np.asarray(panel["contact"], bool), np.asarray(panel["time_s"], float)
        if last_s is not None:
            shown = time_s >= time_s[-1] - last_s
            contact, time_s = contact[shown], time_s[shown]
        gait.footfall_diagram(ax, contact, time_s, panel["leg_names"])
        flight = float(np.mean(~np.any(contact, axis=1)))
        ax.set_title(f"{panel['title']}: {gait.classify(contact)}, no foot down {flight:.0%}, duty factor "
                     f"{gait.duty_factors(contact).mean():.2f}", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buffer.getvalue()
