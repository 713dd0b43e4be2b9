"""``swarm-env activation``: the random rule under asynchronous activation.

Each round each agent moves with probability ``p`` (``activation = p``), or one agent drawn
uniformly moves (``"sequential"``); the shield stays exact, so no edge is lost
(``swarm_env.sim.dynamics``). For each activation the topology study is run on the same starts (the
seed decides them, not the activation), and per run:

* the final diameter (over V), and
* the rounds to 95 % of it: the first round whose diameter is at least 0.95 times the run's
  final diameter (every round is recorded); times the expected share of agents
  that move per round (``p``, or ``1 / N`` for sequential) it is the number of moves each agent
  made by then (its "activations").

Writes ``activation.json`` (per activation and group: medians and quartiles of both, the runs
that reached an absorbing configuration) and ``activation.png`` (both against ``p``).
"""

from __future__ import annotations

import time

import numpy as np

from baselines.experiments.study import run_topology_study, stats
from baselines.experiments.study_config import PAPER_SEED, StudyConfig
from baselines.report.plot_defaults import matplotlib_defaults
from swarm_env.sim.dynamics import SEQUENTIAL, Dynamics

__all__ = ["ACTIVATIONS", "rounds_to_fraction", "run_activation_study"]

ACTIVATIONS = (1.0, 0.5, 0.25, 0.1, SEQUENTIAL)
DEFAULT_GROUPS = ("complete", "sparse")
FRACTION = 0.95


def rounds_to_fraction(diameters: np.ndarray, final: np.ndarray, every: int, fraction=FRACTION):
    """``(runs,)``: the first recorded round at which each run's diameter (``diameters``,
    ``(records, runs)``, recorded every ``every`` rounds) is at least ``fraction`` times its
    ``final`` diameter."""
    reached = diameters >= fraction * np.asarray(final)[None, :]
    return reached.argmax(axis=0) * every  # the final record always qualifies


def share_moving(activation, n_agents: int) -> float:
    """The expected share of a swarm's agents that move in a round."""
    return 1.0 / n_agents if activation == SEQUENTIAL else float(activation)


def run_activation_study(
    n_agents: int = 10,
    runs: int = 200,
    rounds: int = 5000,
    groups=DEFAULT_GROUPS,
    seed: int = PAPER_SEED,
    activations=ACTIVATIONS,
    workers: int = 1,
    progress: bool = True,
) -> dict:
    """The random rule's topology study under each activation (``swarm-env activation``).

    Args:
        n_agents: agents per swarm.
        runs: runs per group and activation.
        rounds: rounds per run (every round recorded).
        groups: the topology groups.
        seed: base seed; every activation runs the same starts.
        activations: probabilities in (0, 1] and/or ``"sequential"``.
        workers: worker processes; the result does not depend on it.
        progress: show a progress bar over the runs, moved as their rounds go by (on stderr).

    Returns:
        The ``activation.json`` contract, with per activation the share of agents moving each round
        and, per group, the final diameter and the rounds to reach ``FRACTION`` of it.

    Raises:
        ValueError: for a bad size, group or activation (``StudyConfig``, ``Dynamics``).
    """
    start = time.perf_counter()
    out = {
        "n_agents": n_agents,
        "runs": runs,
        "rounds": rounds,
        "seed": seed,
        "fraction": FRACTION,
        "activations": [],
    }
    for activation in activations:
        config = StudyConfig(
            n_agents=n_agents,
            runs=runs,
            rounds=rounds,
            groups=tuple(groups),
            seed=seed,
            dynamics=Dynamics(activation=activation),
            record_every=1,
        )
        result = run_topology_study(config, workers=workers, progress=progress, run_series=True)
        share = share_moving(activation, n_agents)
        entry = {"activation": activation, "share_moving": share, "groups": {}}
        for group in groups:
            final = np.asarray(result["per_run"][group]["final_diameter"])
            settle = rounds_to_fraction(
                result["run_series"][group]["diameter"], final, config.record_every
            )
            g = result["groups"][group]
            entry["groups"][group] = {
                "final_diameter": g["final_diameter"],
                "rounds_to_95": stats(settle),
                "activations_to_95": stats(settle * share),
                "absorbed_runs": g["absorbed_runs"],
                "edges_lost": g["edges_lost"],
            }
        out["activations"].append(entry)
    out["seconds"] = round(time.perf_counter() - start, 3)
    return out


def summary(result: dict) -> str:
    """The printed table: one row per activation and group."""
    from swarm_env.run.cli import table

    rows = []
    for entry in result["activations"]:
        for group, g in entry["groups"].items():
            d, r, a = g["final_diameter"], g["rounds_to_95"], g["activations_to_95"]
            rows.append(
                [
                    entry["activation"],
                    group,
                    f"{d['median']:.3f}",
                    f"[{d['q25']:.3f}, {d['q75']:.3f}]",
                    f"{r['median']:g}",
                    f"[{r['q25']:g}, {r['q75']:g}]",
                    f"{a['median']:.3g}",
                    f"{g['absorbed_runs']}/{result['runs']}",
                    g["edges_lost"],
                ]
            )
    head = [
        "activation",
        "group",
        "diam/V",
        "IQR",
        "rounds to 95%",
        "IQR",
        "moves/agent",
        "absorbed",
        "lost",
    ]
    return (
        f"activation study: N = {result['n_agents']}, {result['runs']} runs, "
        f"{result['rounds']} rounds, seed {result['seed']}, {result['seconds']:.1f} s\n"
        + table(head, rows)
    )


@matplotlib_defaults()
def plot(result: dict, path):
    """Final diameter and rounds to 95 % of it against the share of agents moving."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from baselines.experiments.figures_topology import COLORS
    from swarm_env.run.results import write_png

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    acts = [e["activation"] for e in result["activations"]]
    share = np.array([e["share_moving"] for e in result["activations"]])
    line = np.array([a != SEQUENTIAL for a in acts])  # p-activation on a line, sequential apart
    for group in result["activations"][0]["groups"]:
        rows = [e["groups"][group] for e in result["activations"]]
        color = COLORS.get(group, "grey")
        for ax, key in ((left, "final_diameter"), (right, "rounds_to_95")):
            med = np.array([r[key]["median"] for r in rows])
            spread = np.array(
                [med - [r[key]["q25"] for r in rows], [r[key]["q75"] for r in rows] - med]
            )
            ax.errorbar(
                share[line],
                med[line],
                yerr=spread[:, line],
                marker="o",
                capsize=3,
                color=color,
                label=group,
            )
            if (~line).any():
                ax.errorbar(
                    share[~line],
                    med[~line],
                    yerr=spread[:, ~line],
                    marker="s",
                    mfc="none",
                    ls="none",
                    capsize=3,
                    color=color,
                    label=f"{group}, sequential",
                )
        if 1.0 in acts:  # the synchronous time, stretched by 1 / p
            base = rows[acts.index(1.0)]["rounds_to_95"]["median"]
            right.plot(
                share[line],
                base / share[line],
                ls=":",
                color=color,
                alpha=0.7,
                label=f"{group}: synchronous x 1/p",
            )
    for ax in (left, right):
        ax.set_xscale("log")
        ax.set_xlabel("share of agents moving per round (p; sequential: 1/N)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    left.set_ylabel("final diameter / V (median, IQR)")
    right.set_ylabel(f"rounds to {FRACTION:.0%} of final diameter")
    fig.suptitle(
        f"Asynchronous activation, random rule: N = {result['n_agents']}, {result['runs']} runs, "
        f"{result['rounds']} rounds"
    )
    fig.tight_layout()
    try:
        return write_png(path, fig)
    finally:
        plt.close(fig)
