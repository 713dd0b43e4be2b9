"""Figures of the topology study: PNG, matplotlib's Agg backend, lengths in units of V.

Each function takes the dict returned by ``baselines.experiments.study.run_topology_study`` (with
its ``per_run`` and ``series`` parts) and a path, and returns the path written.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from baselines.report.plot_defaults import matplotlib_defaults  # noqa: E402
from swarm_env.run.results import write_png  # noqa: E402

COLORS = {
    "complete": "#1b9e77",
    "dense": "#d95f02",
    "medium": "#7570b3",
    "sparse": "#e7298a",
    "path": "#66a61e",
}
RANDOM_CLASSES = ("dense", "medium", "sparse")


def _save(fig, path) -> Path:
    fig.tight_layout()
    try:
        return write_png(path, fig)
    finally:
        plt.close(fig)


LOG_TICKS = (1, 1.5, 2, 3, 5, 7)
"""The labelled ticks of a decade on a log axis (1, 1.5, 2, 3, 5, 7, 10, 15, 20, 30...), so
that a value such as 17 or 44 can be read between two labels; the other integers are ticks
without labels."""


def _log_axis(ax) -> None:
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    ax.set_yscale("log")
    ax.yaxis.set_major_locator(LogLocator(base=10, subs=LOG_TICKS))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.yaxis.set_minor_locator(LogLocator(base=10, subs=tuple(range(1, 10))))
    ax.yaxis.set_minor_formatter(NullFormatter())


def _final_diameter_axes(ax, result: dict, title: str, log: bool = False) -> None:
    groups = list(result["groups"])
    data = [result["per_run"][g]["final_diameter"] for g in groups]
    parts = ax.violinplot(data, showextrema=False)
    for body, g in zip(parts["bodies"], groups, strict=True):
        body.set_facecolor(COLORS.get(g, "grey"))
        body.set_alpha(0.45)
    ax.boxplot(data, widths=0.15, showfliers=False, medianprops={"color": "black"})
    ax.set_xticks(range(1, len(groups) + 1), groups)
    ax.set_ylabel("final diameter / V" + (" (log scale)" if log else ""))
    if log:
        _log_axis(ax)
        for k, d in enumerate(data, start=1):  # the median, readable whatever the ticks
            median = float(np.median(d))
            ax.annotate(f"{median:.3g}", (k + 0.12, median), fontsize=7, va="center")
    ax.set_title(title)
    ax.grid(axis="y", which="both", alpha=0.3)


@matplotlib_defaults()
def plot_final_diameter(result: dict, path) -> Path:
    """Final normalised diameter per group: violins with box plots (medians, IQR, 5-95%)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    _final_diameter_axes(
        ax, result, f"Final diameter, N = {result['n_agents']}, {result['rounds']} rounds"
    )
    return _save(fig, path)


@matplotlib_defaults()
def plot_final_diameter_sizes(results: list[dict], path) -> Path:
    """Final diameter per group, one panel per swarm size (the size sensitivity study); log
    scale, since paths at N = 50 reach tens of V while complete graphs stay at 1."""
    fig, axes = plt.subplots(1, len(results), figsize=(5.2 * len(results), 4.2), squeeze=False)
    for ax, result in zip(axes[0], results, strict=True):
        _final_diameter_axes(ax, result, f"N = {result['n_agents']}, {result['runs']} runs", True)
    return _save(fig, path)


@matplotlib_defaults()
def plot_density_scatter(result: dict, path) -> Path:
    """Initial edge density against final diameter and against tree stretch (random classes)."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4.2))
    present = [g for g in RANDOM_CLASSES if g in result["per_run"]]
    for g in present:
        runs = result["per_run"][g]
        kw = {"s": 10, "alpha": 0.6, "color": COLORS[g], "label": g}
        left.scatter(runs["initial_density"], runs["final_diameter"], **kw)
        right.scatter(runs["initial_density"], runs["tree_stretch"], **kw)
    left.set_ylabel("final diameter / V")
    right.set_ylabel("tree stretch (final / initial mean tree-edge length)")
    for ax in (left, right):
        ax.set_xlabel("initial edge density")
        ax.grid(alpha=0.3)
        if present:
            ax.legend()
        else:
            ax.text(
                0.5,
                0.5,
                "no random-connected group in this run",
                ha="center",
                transform=ax.transAxes,
            )
    fig.suptitle(f"Random-connected starts, N = {result['n_agents']}")
    return _save(fig, path)


@matplotlib_defaults()
def plot_diameter_over_time(result: dict, path) -> Path:
    """Median normalised diameter over rounds per group, with IQR and 5-95% bands."""
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for g, series in result["series"].items():
        rounds = np.asarray(series["round"])
        d = series["diameter"]
        color = COLORS.get(g, "grey")
        ax.fill_between(rounds, d["p05"], d["p95"], color=color, alpha=0.12, lw=0)
        ax.fill_between(rounds, d["q25"], d["q75"], color=color, alpha=0.3, lw=0)
        ax.plot(rounds, d["median"], color=color, label=g)
    ax.set_xscale("symlog", linthresh=10)
    ax.set_xlabel("round")
    ax.set_ylabel("diameter / V")
    ax.set_title(f"Diameter over time, N = {result['n_agents']} (median, IQR, 5-95%)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return _save(fig, path)


def topology_figures(out, results: list[dict]) -> list:
    """The topology figures of the first size, and the size comparison if there are several."""
    first = results[0]
    paths = [
        plot_final_diameter(first, out / "final_diameter.png"),
        plot_density_scatter(first, out / "density_vs_final.png"),
        plot_diameter_over_time(first, out / "diameter_over_time.png"),
    ]
    if len(results) > 1:
        paths.append(plot_final_diameter_sizes(results[1:], out / "final_diameter_sizes.png"))
    return paths
