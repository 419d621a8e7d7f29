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
    ``time_s`` (T,) and ``legs`` (``spider_mjx.legs.Legs``), laid out in ``columns`` columns (filled column by column) and each cut to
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
        gait.footfall_diagram(ax, contact, time_s, panel["legs"])
        flight = float(np.mean(~np.any(contact, axis=1)))
        ax.set_title(f"{panel['title']}: {gait.classify(contact, panel['legs'])}, no foot down {flight:.0%}, "
                     f"duty factor {gait.duty_factors(contact).mean():.2f}", fontsize=8)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    return png_bytes(fig)


def png_bytes(fig) -> bytes:
    """A matplotlib figure as PNG bytes (to be written whole by ``files``); the figure is closed."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buffer.getvalue()


def study_axes(title: str):
    """A study's figure and its axes, titled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.set_title(title)
    return fig, ax


def finish_study(fig, ax) -> bytes:
    ax.legend(fontsize=7)
    fig.tight_layout()
    return png_bytes(fig)


def recovery_png(title: str, curves: list[dict], target: float, target_label: str, ylabel: str) -> bytes:
    """Validated speed against evaluations: one line per dict of ``evaluations``, ``speed``, ``label``, ``colour``
    and ``line`` (a matplotlib format: "o-", "o--"), and the target speed dotted (a damage study)."""
    fig, ax = study_axes(title)
    for curve in curves:
        ax.plot(curve["evaluations"], curve["speed"], curve["line"], color=curve["colour"],
                label=curve["label"])
    ax.axhline(target, color="k", ls=":", lw=1, label=target_label)
    ax.set_xlabel("evaluations (all chains)")
    ax.set_ylabel(ylabel)
    return finish_study(fig, ax)


def righting_png(title: str, cases: list[str], highest_up: list, upright_min: float) -> bytes:
    """Every chain's most upright moment (up-axis component) per start pose, the upright threshold dashed (a righting
    study)."""
    fig, ax = study_axes(title)
    for i, up in enumerate(highest_up):
        up = np.asarray(up)
        jitter = np.random.default_rng(i).uniform(-0.25, 0.25, len(up))
        ax.plot(i + jitter, up, ".", alpha=0.5, label="each chain's best table" if i == 0 else None)
    ax.axhline(upright_min, color="k", ls="--", lw=1, label="upright (righted above)")
    ax.set_xticks(np.arange(len(cases)), cases)
    ax.set_ylabel("most upright moment: up-axis component")
    ax.set_ylim(-1.05, 1.05)
    return finish_study(fig, ax)


def paired_bars_png(title: str, cases: list[str], first: list[float], second: list[float], labels: tuple[str, str],
                    ylabel: str) -> bytes:
    """Two bars per case (a terrain study: the gait learned on flat ground and the one learned on that terrain)."""
    fig, ax = study_axes(title)
    where = np.arange(len(cases))
    ax.bar(where - 0.2, first, 0.4, label=labels[0])
    ax.bar(where + 0.2, second, 0.4, label=labels[1])
    ax.set_xticks(where, cases, fontsize=8)
    ax.set_ylabel(ylabel)
    return finish_study(fig, ax)


def behaviour_map_png(conditions: list[str], target_turn, target_speed, turn, speed, on_target) -> bytes:
    """A repertoire's behaviour space, one panel per condition: every cell's target (turn rate, speed along the
    heading; an open square), what its validated gait measured (a dot coloured by its speed, ringed green when its
    turn rate is on target) and a line between them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    turn, speed, on_target = np.asarray(turn), np.asarray(speed), np.asarray(on_target, bool)
    fig, axes = plt.subplots(1, len(conditions), figsize=(4.6 * len(conditions), 4.2), squeeze=False)
    low, high = float(min(np.min(speed), np.min(target_speed), 0.0)), float(max(np.max(speed), np.max(target_speed)))
    for c, (ax, name) in enumerate(zip(axes[0], conditions)):
        for k in range(len(target_turn)):
            ax.plot([target_turn[k], turn[c, k]], [target_speed[k], speed[c, k]], color="0.6", lw=0.8)
        ax.plot(target_turn, target_speed, "s", mfc="none", mec="k", label="target")
        dots = ax.scatter(turn[c], speed[c], c=speed[c], cmap="viridis", vmin=low, vmax=high, zorder=3,
                          edgecolors=np.where(on_target[c], "tab:green", "tab:red"), linewidths=1.5,
                          label="validated (ring: turn on target, green)")
        ax.set_title(f"{name}: {int(on_target[c].sum())} of {len(target_turn)} on target", fontsize=9)
        ax.set_xlabel("turn rate (rad/s, + left)")
        ax.set_ylabel("speed along the heading (BL/s)")
        ax.legend(fontsize=7, loc="best")
    fig.colorbar(dots, ax=axes[0].tolist(), label="validated speed (BL/s)")
    return png_bytes(fig)


def path_png(planned_bl: np.ndarray, followed_bl: np.ndarray, title: str, summary: dict) -> bytes:
    """A steered walk: the planned path (dashed) and the body's path (body lengths), with its distances to it."""
    fig, ax = study_axes(f"{title}: mean {summary['mean_distance_bl']:.2f}, largest "
                         f"{summary['largest_distance_bl']:.2f} BL from the path; {summary['time_s']:g} s")
    ax.plot(planned_bl[:, 0], planned_bl[:, 1], "k--", lw=1, label="planned")
    ax.plot(followed_bl[:, 0], followed_bl[:, 1], color="tab:blue", lw=1.5, label="followed (cephalothorax)")
    ax.plot(followed_bl[:1, 0], followed_bl[:1, 1], "o", color="tab:green", label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (body lengths)")
    ax.set_ylabel("y (body lengths)")
    return finish_study(fig, ax)


def timeline_png(picks: list[int], labels: list[str], period_s: float) -> bytes:
    """Which gait of the repertoire ran in every control period of a steered walk."""
    fig, ax = study_axes("gait of every period")
    used = sorted(set(picks)) or [0]
    rows = {cell: i for i, cell in enumerate(used)}
    for k, cell in enumerate(picks):
        ax.barh(rows[cell], period_s, left=k * period_s, color=f"C{rows[cell] % 10}")
    ax.set_yticks(range(len(used)), [labels[c] for c in used], fontsize=7)
    ax.set_xlabel("time (s)")
    fig.tight_layout()
    return png_bytes(fig)
