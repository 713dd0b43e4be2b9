"""Figures of the two-agent experiment, PNG via matplotlib's Agg canvas.

Each function takes the dict returned by ``baselines.experiments.two_agent.run_two_agent`` (or its
JSON), writes one PNG to ``path`` (atomically: a temporary file in the same folder, then renamed)
and returns the path. Distances are in units of ``V`` (the experiment has ``V = 1``), times in
rounds. No pyplot: figures are built on ``matplotlib.figure.Figure``, so no global backend is
touched.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from baselines.report.plot_defaults import matplotlib_defaults
from swarm_env.run.results import write_png

__all__ = ["plot_drift", "plot_hitting_times", "plot_occupancy"]

# Up to this many rounds the hitting-time histogram is drawn as bars, beyond it as one outline.
_MAX_BARS = 2000


def _save(fig: Figure, path: str | os.PathLike) -> Path:
    FigureCanvasAgg(fig)
    return write_png(path, fig)


@matplotlib_defaults()
def plot_drift(result: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """The drift lemma: Monte Carlo one-step gain ``E[D_1^2 - d^2]`` against ``(V - d)^2 / 2``.

    Top: the gain on a log scale, Monte Carlo with 2-SE error bars over the theory curve.
    Bottom: the deviation from theory in standard errors.
    """
    rows = result["drift"]
    d = np.array([r["d"] for r in rows], dtype=float)
    gain = np.array([r["mc_gain"] for r in rows], dtype=float)
    theory = np.array([r["theory_gain"] for r in rows], dtype=float)
    se = np.array([r.get("se") or np.nan for r in rows], dtype=float)

    fig = Figure(figsize=(6.4, 5.6))
    top, bottom = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1.3]})
    grid = np.linspace(0.0, 0.995, 400)
    top.plot(grid, (1.0 - grid) ** 2 / 2.0, color="C0", label=r"theory $(V - d)^2 / 2$")
    top.errorbar(
        d, gain, yerr=2.0 * se, fmt="o", color="C1", ms=4, capsize=3, label="Monte Carlo ± 2 SE"
    )
    top.set_yscale("log")
    top.set_ylabel(r"gain $E[D_1^2 - d^2]$  ($V^2$)")
    samples = rows[0].get("samples") if rows else None
    title = "Drift of the squared distance, two agents"
    top.set_title(title + (f" ({samples:,} samples per d)" if samples else ""))
    top.legend(loc="lower left")
    top.grid(True, which="both", alpha=0.3)

    bottom.axhspan(-2.0, 2.0, color="0.9")
    bottom.axhline(0.0, color="C0", lw=1)
    bottom.plot(d, (gain - theory) / se, "o", color="C1", ms=4)
    bottom.set_xlabel(r"distance $d = D_t$  (units of $V$)")
    bottom.set_ylabel("(MC - theory) / SE")
    bottom.grid(True, alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


@matplotlib_defaults()
def plot_occupancy(result: Mapping[str, Any], path: str | os.PathLike) -> Path:
    """Occupancy ``P(D_t >= b)`` against cumulative entry ``P(tau <= t)`` over the rounds.

    The mean distance ``E[D_t]`` is drawn on the same axis (units of V), with the target ``b`` and
    the first round whose mean exceeds it marked. The two fractions differ because ``D_t`` is not
    monotone: a run that has entered can leave again.
    """
    series = result["series"]
    t = np.array(series["round"], dtype=float)
    target = float(result["target"])
    fig = Figure(figsize=(7.0, 4.4))
    ax = fig.subplots()
    ax.plot(t, series["entered_fraction"], color="C0", label=r"entered: $P(\tau \leq t)$")
    ax.plot(t, series["occupancy_fraction"], color="C1", label=rf"inside: $P(D_t \geq {target:g})$")
    ax.plot(t, series["mean_distance"], color="C2", ls="--", label=r"mean distance $E[D_t]$ ($V$)")
    ax.axhline(target, color="0.4", ls=":", lw=1, label=f"target b = {target:g} V")
    exceeds = result.get("mean_exceeds_round")
    if exceeds is not None:
        occ = result["occupancy_at_mean_exceeds_round"]
        ent = result["entered_at_mean_exceeds_round"]
        ax.axvline(exceeds, color="0.3", lw=1)
        ax.plot([exceeds, exceeds], [occ, ent], "ko", ms=4)
        ax.annotate(
            f"round {exceeds}: mean > b\ninside {occ:.3f}, entered {ent:.3f}",
            xy=(exceeds, occ),
            xytext=(12, -40),
            textcoords="offset points",
            fontsize=8,
            arrowprops={"arrowstyle": "-", "color": "0.4"},
        )
    ax.set_xlim(0, t[-1] if t.size else 1)
    ax.set_ylim(0.0, 1.02)
    ax.set_xlabel("round t")
    ax.set_ylabel("fraction of runs  /  distance (units of V)")
    ax.set_title(f"Two agents from coincidence ({result['runs']:,} runs)")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


@matplotlib_defaults()
def plot_hitting_times(
    result: Mapping[str, Any], path: str | os.PathLike, bellman_h0: float | None = None
) -> Path:
    """Distribution of the hitting time ``tau`` of ``D_t >= b`` (runs that entered), log scale.

    The mean (with its standard error), the median and, if given, the Bellman value ``h_b(0)``
    are marked.
    """
    series = result["series"]
    t = np.array(series["round"], dtype=float)
    counts = np.array(series["hitting_time_count"], dtype=float)
    total = counts.sum()
    frac = counts / total if total else counts
    stats = result["hitting_time"]
    fig = Figure(figsize=(7.0, 4.4))
    ax = fig.subplots()
    label = r"$P(\tau = t \mid$ entered$)$"
    if t.size <= _MAX_BARS:
        ax.bar(t, frac, width=1.0, color="C0", alpha=0.7, label=label)
    else:  # one artist instead of a bar per round (a long run would take minutes and GBs)
        edges = np.append(t - 0.5, t[-1] + 0.5)
        ax.stairs(frac, edges, fill=True, color="C0", alpha=0.7, label=label)
    if stats["mean"] is not None:
        se = stats.get("se") or 0.0
        ax.axvline(
            stats["mean"], color="C1", lw=1.5, label=f"mean {stats['mean']:.3f} ± {se:.3f} (SE)"
        )
        ax.axvline(
            stats["median"], color="C2", lw=1.5, ls="--", label=f"median {stats['median']:g}"
        )
    if bellman_h0 is not None:
        ax.axvline(
            bellman_h0, color="k", lw=1, ls=":", label=f"Bellman $h_b(0)$ = {bellman_h0:.3f}"
        )
    if np.any(frac > 0):
        ax.set_yscale("log")
    ax.set_xlim(0.5, t[-1] + 0.5 if t.size else 1)
    ax.set_xlabel(r"hitting time $\tau$ (rounds)")
    ax.set_ylabel("fraction of runs that entered")
    not_entered = result.get("not_entered_fraction", 0.0)
    ax.set_title(
        f"First round with D >= {result['target']:g} V "
        f"({result['runs']:,} runs, not entered: {not_entered:.2g})"
    )
    ax.legend(loc="upper right", fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)
