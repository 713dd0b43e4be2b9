"""The learning curve of a training run: ``progress.csv`` and ``evaluations.csv`` in one PNG."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from baselines.report.plot_defaults import matplotlib_defaults
from swarm_env.run.results import write_png

__all__ = ["plot_learning_curve"]


_MAX_LOG_BYTES = 64 * 2**20  # training.sb3.run_logs.MAX_LOG_BYTES


def _rows(path: Path) -> list[dict]:
    """The rows of the log ``path``; none when it is not a plain file (a link is not followed,
    a FIFO not waited on: ``swarm_env.files``). ValueError (one line) for one over the bound or
    that is not a CSV."""
    import os
    import stat

    from swarm_env import files

    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return []
        text = files.read_bytes(path, _MAX_LOG_BYTES, what="a training log").decode()
    except FileNotFoundError:
        return []
    try:
        return list(csv.DictReader(text.splitlines()))
    except csv.Error as err:
        raise ValueError(f"{path} is not a CSV swarm-env writes: {err}") from None


@matplotlib_defaults()
def plot_learning_curve(run: str | Path, out: str | Path | None = None) -> Path:
    """``run/learning_curve.png`` (or ``out``): the mean final diameter of the training episodes
    and each evaluation's median (policy and ``random``) against agent steps, with the final
    evaluation's ``tumble`` and ``centroid`` medians as reference lines; a run that imitated
    (``imitation.csv``) gets a panel before it: by DAgger iteration, the share of the actor's
    requests within 10% of the teacher's and their median error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = Path(run)
    out = Path(out) if out else run / "learning_curve.png"
    progress = [r for r in _rows(run / "progress.csv") if r["final_diameter"]]
    evals = _rows(run / "evaluations.csv")
    imitation = _rows(run / "imitation.csv")
    if imitation:
        fig, (left, ax) = plt.subplots(
            1, 2, figsize=(11.0, 4.2), dpi=120, gridspec_kw={"width_ratios": [2, 3]}
        )
        _plot_imitation(left, imitation)
    else:
        fig, ax = plt.subplots(figsize=(7.0, 4.2), dpi=120)
    if progress:
        t = [int(r["timesteps"]) / 1e6 for r in progress]
        ax.plot(
            t,
            [float(r["final_diameter"]) for r in progress],
            color="0.7",
            lw=1,
            label="training episodes (mean)",
        )
    if evals:
        t = [int(r["timesteps"]) / 1e6 for r in evals]
        ax.plot(
            t,
            [float(r["policy_median"]) for r in evals],
            "o-",
            color="C0",
            label="learned, evaluation median",
        )
        ax.fill_between(
            t,
            [float(r["random_median"]) + float(r["ci95_low"]) for r in evals],
            [float(r["random_median"]) + float(r["ci95_high"]) for r in evals],
            color="C0",
            alpha=0.15,
            label="random + paired difference, 95% CI",
        )
        ax.axhline(float(evals[-1]["random_median"]), color="C3", ls="--", label="random")
    evaluation = run / "evaluation.json"
    if evaluation.is_file() and not evaluation.is_symlink():
        from swarm_env import files

        blob = files.read_bytes(evaluation, _MAX_LOG_BYTES, what="an evaluation")
        table = json.loads(blob)["comparison"].get("policies", {})
        for group_rows in table.values():
            for name, color in (("tumble", "C2"), ("centroid", "C4")):
                if name in group_rows:
                    ax.axhline(group_rows[name]["median"], color=color, ls=":", label=name)
    ax.set_xlabel("agent steps (millions)")
    ax.set_ylabel("final diameter / V")
    ax.set_title(f"learning curve: {run.name}")
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    try:
        return write_png(out, fig)
    finally:
        plt.close(fig)


def _plot_imitation(ax, rows: list[dict]) -> None:
    it = [int(r["iteration"]) for r in rows]
    ax.plot(
        it,
        [float(r["agreement"]) for r in rows],
        "o-",
        color="C0",
        label="requests within 10% of the teacher's",
    )
    ax.plot(
        it,
        [float(r["median_error"]) for r in rows],
        "s--",
        color="C1",
        label="median error / teacher's length",
    )
    ax.set_xlabel("DAgger iteration")
    ax.set_ylim(0.0, 1.0)
    ax.set_xticks(it)
    ax.set_title("imitation")
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
