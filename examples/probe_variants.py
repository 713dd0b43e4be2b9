"""Variants of the ``probe`` rule on the same starts: fewer probes a cycle, and a step away from
the two nearest neighbours, always or where three or more are in view (``probe-crowd``).

    python examples/probe_variants.py --n-agents 50 --runs 200 --rounds 1000 --out runs/pv50

Runs ``random``, ``probe``, ``probe(probes=2)`` and ``probe(probes=3)`` (a cycle of three or four
rounds instead of five) and ``probe(away=2)`` (the bearings of the two nearest ranks, the step away
from their sum weighted by ``(r_1 / r_j)^2``; ``baselines.policies.Probe``) and ``probe-crowd``
(the same where the agent sees at least three neighbours, else the nearest alone:
``probe(away=2, crowd=3)``, ``baselines.policies.ProbeCrowd``) on the same ``sparse``
starts with the runner ``swarm-env evaluate`` uses (``run_topology_study``), and prints each
one's median final diameter and its median paired difference to ``random`` and to ``probe`` with
95% bootstrap intervals. The seed defaults to a validation seed; the leaderboard's held-out seed
is refused. Writes ``OUT/probe_variants.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

VALIDATION_SEED = 72_030_001


def variants() -> dict:
    from baselines.policies import Probe, ProbeCrowd, RandomDirection

    return {
        "random": RandomDirection(),
        "probe": Probe(),
        "probe(probes=2)": Probe(probes=2),
        "probe(probes=3)": Probe(probes=3),
        "probe(away=2)": Probe(away=2),
        "probe-crowd": ProbeCrowd(),
    }


def compare(n_agents: int, runs: int, rounds: int, seed: int) -> dict:
    """Each variant's median and paired differences (to ``random``, to ``probe``) on one set of
    ``sparse`` starts."""
    from baselines.experiments.evaluate import bootstrap_median_interval
    from baselines.experiments.leaderboard import LEADERBOARD_SEED
    from baselines.experiments.study import run_topology_study
    from baselines.experiments.study_config import StudyConfig

    if seed == LEADERBOARD_SEED:
        raise ValueError(f"seed {seed} is the leaderboard's held-out seed; use a validation seed")
    config = StudyConfig(n_agents=n_agents, runs=runs, rounds=rounds, groups=("sparse",), seed=seed)
    final = {
        name: np.asarray(
            run_topology_study(config, progress=False, policy=policy)["per_run"]["sparse"][
                "final_diameter"
            ]
        )
        for name, policy in variants().items()
    }
    rows = {}
    for name, values in final.items():
        row: dict = {"median": float(np.median(values))}
        for ref in ("random", "probe"):
            if ref != name:
                diff = values - final[ref]
                row[f"vs_{ref}"] = [float(np.median(diff)), *bootstrap_median_interval(diff)]
        rows[name] = row
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n-agents", type=int, default=10)
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=VALIDATION_SEED)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    rows = compare(args.n_agents, args.runs, args.rounds, args.seed)
    print(f"N = {args.n_agents} sparse, {args.runs} runs of {args.rounds} rounds, seed {args.seed}")
    for name, row in rows.items():
        diffs = "  ".join(
            f"{key} {row[key][0]:+.4f} [{row[key][1]:+.4f}, {row[key][2]:+.4f}]"
            for key in row
            if key.startswith("vs_")
        )
        print(f"{name:16s} median {row['median']:.4f}  {diffs}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "probe_variants.json").write_text(
        json.dumps({"options": vars(args), "rows": rows}, indent=2) + "\n"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
