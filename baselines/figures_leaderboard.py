"""The leaderboard's figure: per group, the paired difference to ``random`` and the gap closed
against the swarm size (PNG, matplotlib's Agg backend, lengths in units of V)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from swarm_env.results import write_png  # noqa: E402

LINEAR_BELOW = 0.01
"""The symmetric-log y axis of the differences is linear within this (units of V): differences
run from thousandths of V (dense starts) to a hundred (paths of 1000 agents)."""
GAP_SHOWN = (-100.0, 150.0)
"""The gap-closed axis (%): a policy that stays put can lose many times the gap, with intervals
to match, which would flatten every other line; what lies beyond is cut at the frame."""


def plot_leaderboard(result: dict, path) -> Path:
    """A column per group: on top the median paired difference to ``random`` with its 95%
    interval, below the gap closed with its interval; x is N (log scale), one line per policy
    (privileged ones dashed, n/a sizes left out)."""
    groups = result["options"]["groups"]
    sizes = result["options"]["n_agents"]
    policies = result["policies"]
    cells = {(c["n_agents"], c["group"], c["policy"]): c for c in result["cells"]}
    fig, axes = plt.subplots(
        2, len(groups), figsize=(3.2 * len(groups) + 2.4, 6.4), sharex=True, squeeze=False
    )
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, p in enumerate(policies):
        name = p["name"]
        style = {
            "color": "black" if name == "random" else colors[k % len(colors)],
            "ls": "--" if p["privileged"] else "-",
            "marker": "s" if p["kind"] == "model" else "o",
            "ms": 4,
            "capsize": 2,
            "lw": 1.2,
            "label": name + (" (privileged)" if p["privileged"] else ""),
        }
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
            axes[0, j].errorbar(x, diff, yerr=[dlo, dhi], **style)
            gap = [c for c in ok if c["gap_closed"] is not None]
            if gap:
                gx = np.array([c["n_agents"] for c in gap], dtype=float)
                gv = np.array([c["gap_closed"] for c in gap])
                glo = gv - [c["gap_closed_ci95"][0] for c in gap]
                ghi = [c["gap_closed_ci95"][1] for c in gap] - gv
                axes[1, j].errorbar(gx, 100 * gv, yerr=[100 * glo, 100 * ghi], **style)
    for j, g in enumerate(groups):
        top, bottom = axes[0, j], axes[1, j]
        top.set_title(g)
        top.set_yscale("symlog", linthresh=LINEAR_BELOW)
        for ax in (top, bottom):
            ax.set_xscale("log")
            ax.set_xticks(sizes, [str(n) for n in sizes])
            ax.minorticks_off()
            ax.grid(alpha=0.3, which="both")
            ax.axhline(0.0, color="black", lw=0.6)
        bottom.set_xlabel("N (agents)")
        low, high = bottom.get_ylim()
        bottom.set_ylim(max(low, GAP_SHOWN[0]), min(high, GAP_SHOWN[1]))
    axes[0, 0].set_ylabel("paired difference to random / V\n(median, 95% CI; symlog)")
    axes[1, 0].set_ylabel("gap closed, random to centroid (%)")
    labels: dict = {}
    for ax in axes.flat:  # every policy once, also one that runs in no cell of the first panel
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            labels.setdefault(label, handle)
    fig.legend(labels.values(), labels.keys(), loc="center right", fontsize=8, frameon=False)
    o = result["options"]
    fig.suptitle(f"Leaderboard: final diameter against random, {o['rounds']} rounds, seed "
                 f"{o['seed']}")  # fmt: skip
    fig.tight_layout(rect=(0, 0, 1 - 2.2 / fig.get_figwidth(), 1))
    try:
        return write_png(path, fig)
    finally:
        plt.close(fig)
