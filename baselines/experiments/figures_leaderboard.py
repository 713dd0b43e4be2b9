"""The leaderboard's figure: per group, the paired difference to ``random`` and the gap closed
against the swarm size (PNG, matplotlib's Agg backend, lengths in units of V)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from baselines.report.plot_defaults import matplotlib_defaults  # noqa: E402
from swarm_env.run.results import write_png  # noqa: E402

LINEAR_BELOW = 0.01
"""The symmetric-log y axis of the differences is linear within this (units of V): differences
run from thousandths of V (dense starts) to a hundred (paths of 1000 agents)."""
GAP_SHOWN = (-100.0, 150.0)
"""The gap-closed axis (%): a policy that stays put can lose many times the gap, with intervals
to match, which would flatten every other line; what lies beyond is cut at the frame."""


MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "*", "h", "p")
"""One marker per policy, beside its colour, so that lines stay apart in print and for readers
who do not tell the colours apart."""


def _styles(policies: list[dict]) -> dict[str, dict]:
    """A distinct colour and marker per policy: ``random`` black (the reference line at 0),
    privileged ones dashed, models with hollow markers."""
    colors = plt.get_cmap("tab10").colors
    out, k = {}, 0
    for p in policies:
        name = p["name"]
        if name == "random":
            color, marker = "black", "."
        else:
            color, marker = colors[k % len(colors)], MARKERS[k % len(MARKERS)]
            k += 1
        out[name] = {
            "color": color,
            "marker": marker,
            "ls": "--" if p["privileged"] else "-",
            "ms": 5,
            "capsize": 2,
            "lw": 1.3,
            "mfc": "white" if p["kind"] == "model" else color,
            "label": name
            + (" (privileged)" if p["privileged"] else "")
            + (" (model)" if p["kind"] == "model" else ""),
        }
    return out


@matplotlib_defaults()
def plot_leaderboard(result: dict, path) -> Path:
    """A row per group: left the median paired difference to ``random`` with its 95%
    interval, right the gap closed with its interval; x is N (log scale), one line per policy,
    each with its own colour and marker (privileged ones dashed, models hollow, n/a sizes left
    out), the legend under the panels. Tall rather than wide, so that it reads at the width of
    a page's column."""
    groups = result["options"]["groups"]
    sizes = result["options"]["n_agents"]
    policies = result["policies"]
    cells = {(c["n_agents"], c["group"], c["policy"]): c for c in result["cells"]}
    fig, axes = plt.subplots(
        len(groups), 2, figsize=(8.0, 2.3 * len(groups) + 1.6), sharex=True, squeeze=False
    )
    styles = _styles(policies)
    for p in policies:
        name = p["name"]
        style = styles[name]
        for j, g in enumerate(groups):
            ok = [cells[(n, g, name)] for n in sizes if cells[(n, g, name)]["status"] == "ok"]
            if not ok:
                continue
            x = np.array([c["n_agents"] for c in ok], dtype=float)
            if name == "random":
                diff = np.zeros(len(ok))
                dlo = dhi = diff
            else:
                diff = np.array([c["median_difference"] for c in ok])
                dlo = diff - [c["difference_ci95"][0] for c in ok]
                dhi = [c["difference_ci95"][1] for c in ok] - diff
            axes[j, 0].errorbar(x, diff, yerr=[dlo, dhi], **style)
            gap = [c for c in ok if c["gap_closed"] is not None]
            if gap:
                gx = np.array([c["n_agents"] for c in gap], dtype=float)
                gv = np.array([c["gap_closed"] for c in gap])
                glo = gv - [c["gap_closed_ci95"][0] for c in gap]
                ghi = [c["gap_closed_ci95"][1] for c in gap] - gv
                axes[j, 1].errorbar(gx, 100 * gv, yerr=[100 * glo, 100 * ghi], **style)
    for j, g in enumerate(groups):
        left, right = axes[j, 0], axes[j, 1]
        left.set_yscale("symlog", linthresh=LINEAR_BELOW)
        left.set_ylabel(f"{g}\ndifference / V")
        right.set_ylabel("gap closed (%)")
        for ax in (left, right):
            ax.set_xscale("log")
            ax.set_xticks(sizes, [str(n) for n in sizes])
            ax.minorticks_off()
            ax.grid(alpha=0.3, which="both")
            ax.axhline(0.0, color="black", lw=0.6)
        low, high = right.get_ylim()
        right.set_ylim(max(low, GAP_SHOWN[0]), min(high, GAP_SHOWN[1]))
    axes[0, 0].set_title("paired difference to random\n(median, 95% CI; symlog)", fontsize=10)
    axes[0, 1].set_title("gap closed, random to centroid\n(median, 95% CI)", fontsize=10)
    for ax in axes[-1]:
        ax.set_xlabel("N (agents)")
    labels: dict = {}
    for ax in axes.flat:  # every policy once, also one that runs in no cell of the first panel
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            labels.setdefault(label, handle)
    fig.legend(
        labels.values(), labels.keys(), loc="lower center", ncol=3, fontsize=8, frameon=False
    )
    o = result["options"]
    fig.suptitle(
        f"Leaderboard: final diameter against random, {o['rounds']} rounds, seed {o['seed']}",
        fontsize=11,
    )
    rows = -(-len(labels) // 3)
    fig.tight_layout(rect=(0, (0.25 * rows + 0.2) / fig.get_figheight(), 1, 1))
    try:
        return write_png(path, fig)
    finally:
        plt.close(fig)
