"""Range noise against the robust radius's margin: measured edge losses beside the bound.

    python examples/noise_margin.py [--sigma 0.02] [--runs 100] [--rounds 1000] [--workers 2]

For N = 10 and 50 and kappa = 0, 1, 2, 3, 4, 6 it runs the topology study (every group, random
directions, Gaussian ranges of sigma V) with the robust radius ``(V - d_max_measured - kappa sigma
V) / 2`` and prints a Markdown table: the worst-case loss bound per edge and round
(``swarm_env.sim.dynamics.loss_bound``), the measured losses per 10^6 edge-rounds over all groups,
the disconnected runs, and the median final diameter of the sparse group. Each row is the same as::

    swarm-env topology --n-agents N --range-noise SIGMA --noise-margin K --runs R --rounds T \\
        --out runs/noise-N-K

(which also writes the figures and per-run CSVs). With noise nothing is absorbing, so every run
lasts all ``--rounds``.
"""

from __future__ import annotations

import argparse
import time

from baselines.experiments.study import run_topology_study
from baselines.experiments.study_config import StudyConfig
from swarm_env.sim.dynamics import Dynamics, loss_bound

KAPPAS = (0.0, 1.0, 2.0, 3.0, 4.0, 6.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sigma", type=float, default=0.02)
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--rounds", type=int, default=1000)
    parser.add_argument("--sizes", default="10,50")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()

    start = time.perf_counter()
    print(
        f"sigma = {args.sigma} V, {args.runs} runs per group x 5 groups, {args.rounds} rounds\n"
        "\n| N | kappa | bound per 10^6 edge-rounds | measured per 10^6 | edges lost | "
        "disconnected runs | median final diameter (sparse) |\n|---|---|---|---|---|---|---|"
    )
    for n in (int(s) for s in args.sizes.split(",")):
        for kappa in KAPPAS:
            dynamics = Dynamics(range_noise=args.sigma, noise_margin=kappa)
            config = StudyConfig(n_agents=n, runs=args.runs, rounds=args.rounds, dynamics=dynamics)
            result = run_topology_study(config, workers=args.workers, progress=False)
            groups = result["groups"].values()
            lost = sum(g["edges_lost"] for g in groups)
            edge_rounds = sum(g["edge_rounds"] for g in groups)
            runs = sum(g["runs"] for g in groups)
            disconnected = sum(g["connectivity_lost_runs"] for g in groups)
            diameter = result["groups"]["sparse"]["final_diameter"]["median"]
            print(
                f"| {n} | {kappa:g} | {1e6 * loss_bound(kappa):.3g} | "
                f"{1e6 * lost / edge_rounds:.3g} | {lost} | {disconnected} / {runs} | "
                f"{diameter:.3f} |",
                flush=True,
            )
    print(f"\n{time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
