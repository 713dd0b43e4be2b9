"""How the final diameter grows with the swarm size: a table and a figure from a size study.

    swarm-env topology --n-agents 100,1000,10000 --groups geometric,lattice,path \\
        --runs 10 --rounds 3000 --out runs/sizes_large
    python examples/size_scaling.py runs/sizes_large [--out runs/sizes_large/size_scaling.png]

Reads the study's ``topology*.json`` and ``topology*_runs.csv`` and prints, per size and group,
the median initial and final diameter (units of V), the final over ``sqrt(N)`` (the scale of a
2-D start of bounded density) and over ``N - 1`` (a path's), the runs that ended absorbing and the
edges lost; then whether the groups are ordered alike at every size. The figure draws the
medians (with their quartiles) against N on log-log axes, beside ``c sqrt(N)`` through the
smallest size and the path's bound ``(N - 1) V``.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np


def load(folder: Path) -> dict[int, dict]:
    """``{n_agents: {"json": topology.json, "runs": {group: {column: array}}}}``."""
    out = {}
    for path in sorted(folder.glob("topology*.json")):
        if path.name.startswith("topology_square"):
            continue
        data = json.loads(path.read_text())
        runs: dict[str, dict[str, list]] = {}
        with open(path.with_name(path.stem + "_runs.csv")) as f:
            for row in csv.DictReader(f):
                group = runs.setdefault(row["group"], {})
                for key, value in row.items():
                    if key not in ("group", "run"):
                        number = {"True": 1.0, "False": 0.0}.get(value)
                        group.setdefault(key, []).append(float(value) if number is None else number)
        out[data["n_agents"]] = {
            "json": data,
            "runs": {g: {k: np.array(v) for k, v in cols.items()} for g, cols in runs.items()},
        }
    return dict(sorted(out.items()))


def table(studies: dict[int, dict]) -> str:
    lines = [
        "| N | group | runs | median initial diameter / V | median final diameter / V [IQR] "
        "| final / sqrt(N) | final / (N - 1) | absorbed runs | edges lost |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for n, study in studies.items():
        for group, block in study["json"]["groups"].items():
            runs = study["runs"][group]
            d = block["final_diameter"]
            lines.append(
                f"| {n} | {group} | {block['runs']} | {np.median(runs['initial_diameter']):.3f} "
                f"| {d['median']:.3f} [{d['q25']:.3f}, {d['q75']:.3f}] "
                f"| {d['median'] / np.sqrt(n):.3f} | {d['median'] / (n - 1):.4f} "
                f"| {block['absorbed_runs']} / {block['runs']} | {block['edges_lost']} |"
            )
    orders = []
    for study in studies.values():
        groups = study["json"]["groups"]
        ranked = sorted(groups, key=lambda g: groups[g]["final_diameter"]["median"])
        orders.append(" < ".join(ranked))
    same = len(set(orders)) == 1
    lines.append("")
    lines.append(
        ("the same order at every size: " if same else "the order changes with the size: ")
        + "; ".join(f"N = {n}: {o}" for n, o in zip(studies, orders, strict=True))
    )
    return "\n".join(lines)


def plot(studies: dict[int, dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from baselines.experiments.figures_topology import COLORS

    sizes = np.array(list(studies))
    groups = list(next(iter(studies.values()))["json"]["groups"])
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for group in groups:
        blocks = [studies[n]["json"]["groups"][group]["final_diameter"] for n in sizes]
        med = np.array([b["median"] for b in blocks])
        spread = [med - [b["q25"] for b in blocks], [b["q75"] for b in blocks] - med]
        color = COLORS.get(group, {"geometric": "#1f78b4", "lattice": "#ff7f00"}.get(group, "grey"))
        ax.errorbar(sizes, med, yerr=spread, marker="o", capsize=3, color=color, label=group)
        if group != "path":
            ax.plot(
                sizes,
                med[0] * np.sqrt(sizes / sizes[0]),
                ls=":",
                color=color,
                label=f"{group}: c sqrt(N)",
            )
    ax.plot(
        sizes, sizes - 1.0, ls="--", color="black", alpha=0.6, label="(N - 1) V: a path's bound"
    )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("agents N")
    ax.set_ylabel("final diameter / V (median, IQR)")
    ax.set_title("Final diameter against swarm size (random rule)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    studies = load(args.folder)
    if not studies:
        raise SystemExit(f"{args.folder}: no topology*.json of a size study")
    print(table(studies))
    out = args.out or args.folder / "size_scaling.png"
    plot(studies, out)
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
