"""Static figures of results (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path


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
