"""``swarm-env leaderboard``: every baseline and every shipped model on a grid of sizes and starts.

The grid is swarm sizes ``N`` (``SIZES``) by topology groups (``GROUPS``). In each cell every
policy runs the topology study (``baselines.experiments.study``) on the same starts: run ``k`` of a
cell starts from the same configuration under every policy, drawn from ``LEADERBOARD_SEED``; only
the moves differ. A cell's numbers are ``baselines.experiments.evaluate``'s, computed by the same
functions:

- the median final diameter (units of V) with its 95% percentile-bootstrap interval
  (``median_with_interval``);
- the median paired difference to ``random`` (policy minus random, run by run) with its interval
  (``paired_comparison``);
- the median paired difference to the cell's best baseline (``best_baseline``: the baseline
  policy that is not privileged with the largest paired difference to ``random``, chosen as
  ``best`` is) with its interval, by the same ``paired_comparison``;
- the fraction of the random-to-centroid gap of medians the policy closes, with its interval
  (``gap_closed``): 0 is ``random``, 1 the privileged ``centroid``; None where the cell has no
  resolved gap (``gap_resolved``: the interval of ``centroid``'s paired difference to ``random``
  reaches below ``GAP_TOLERANCE``, 0.001 V), where a fraction of it would be noise over noise.

So a leaderboard cell equals ``swarm-env evaluate --n-agents N --topology GROUP --seed SEED`` of
the same policy with the same runs and rounds (tested), the gap closed where the gap is
resolved.

Policies: every baseline of the registry (``baselines.policies.POLICIES``, privileged ones
labelled), and every shipped model, found at run time in the installed package
(``baselines.policies.shipped_models``: each folder under ``training/models/`` holding a
``model.zip`` or a ``policy_numpy.npz``, a wheel's as a checkout's), or in the folder
``models_dir``, loaded with ``load_policy`` (so this layer imports nothing of ``training``). A
model whose setting does not fit a size (``check_setting`` raises ValueError, e.g. a ``sorted``
observation with ``N - 1`` slots) gets ``n/a`` in that size's cells, with the reason. ``random``
and ``centroid`` always run: they are the pairing and the gap.

Runs: ``runs`` per cell below ``LARGE_N`` agents and ``runs_large`` from it on, where a run of
1000 agents costs 50 to 110 times one of 100. Rounds: ``ROUNDS`` (1000), by which ``random``
has reached an absorbing configuration in every run of the default grid (the paired reference
is final); each cell records how many runs of each policy had (``absorbed_runs``).

The chunks of the whole grid (every size, group and policy) go through one pool, the costliest
first, with the BLAS thread pool held to one thread per process (threadpoolctl): the models'
small matrix products run 10-20x slower when OpenBLAS threads compete with the workers for the
cores. Results do not depend on the number of workers (each chunk draws from its own seeds).
"""

from __future__ import annotations

import platform
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baselines.experiments.evaluate import (
    BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED,
    gap_closed,
    median_with_interval,
    paired_comparison,
)
from baselines.experiments.leaderboard_entries import REFERENCES, Entry
from baselines.experiments.study import (
    CHUNK_RUNS,
    collect_study,
    run_bar,
    simulate_chunk,
    study_chunks,
    study_memory,
)
from baselines.experiments.study_config import StudyConfig, group_seed_offset

__all__ = [
    "FORMAT",
    "GAP_TOLERANCE",
    "GROUPS",
    "LARGE_N",
    "LEADERBOARD_SEED",
    "ROUNDS",
    "RUNS",
    "RUNS_LARGE",
    "SIZES",
    "LeaderboardConfig",
    "best_policies",
    "gap_resolved",
    "run_leaderboard",
]

FORMAT = "swarm-env-leaderboard/2"
"""The version of ``leaderboard.json``'s layout: 2 added the paired difference to the best
baseline (``best_baseline``, ``baseline_difference``) and the gap rule (``gap_resolved``)."""

LEADERBOARD_SEED = 31_415_927
"""The base seed of the leaderboard's starts, held out: no training or tuning uses it. Training
seeds its swarms with small integers (``seed + i`` for swarm ``i``: below 100 in the shipped
configs), its periodic evaluations and ``evaluate``'s default use
``baselines.experiments.study_config.PAPER_SEED`` (72010001), and the shipped model's fresh-start
evaluations 20260101; a study offsets the seed by at most 7000 per built-in group
(each topology's ``seed_offset``), and this one is over 10^7 from each."""

SIZES = (10, 20, 50, 100, 1000)
GROUPS = ("sparse", "medium", "dense", "path", "geometric")
RUNS = 200
"""Runs per cell below ``LARGE_N`` agents: enough that the intervals of the paired difference
decide most cells (with 40 many straddle 0); ``docs/leaderboard.md`` says what the grid costs."""
RUNS_LARGE = 8
"""Runs per cell from ``LARGE_N`` agents on: a run of 1000 agents costs 50 to 110 times one of
100, and ``tumble`` and ``any-n`` some 150 CPU-seconds a run each over the five groups. Every
policy there is within 0.01 V of ``random`` on ``sparse``, ``medium`` and ``dense``: with 2 runs
a cell the paired difference is a coin toss, with 8 its interval says something."""
LARGE_N = 1000
ROUNDS = 1000


@dataclass(frozen=True)
class LeaderboardConfig:
    """The grid: sizes, groups, runs per cell (``runs`` below ``LARGE_N`` agents,
    ``runs_large`` from it on), rounds, seed and dimension; every other setting is the
    topology study's default (the idealised model, disk sampling, V = 50)."""

    sizes: Sequence[int] = SIZES
    groups: Sequence[str] = GROUPS
    runs: int = RUNS
    runs_large: int = RUNS_LARGE
    rounds: int = ROUNDS
    seed: int = LEADERBOARD_SEED
    dim: int = 2
    studies: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.sizes or len(set(self.sizes)) != len(self.sizes):
            raise ValueError(f"sizes must be distinct and at least one, got {list(self.sizes)}")
        # StudyConfig checks everything else (groups at each size, counts, the seed, dim).
        studies = tuple(
            StudyConfig(
                n_agents=n,
                runs=self.runs_at(n),
                rounds=self.rounds,
                groups=tuple(self.groups),
                seed=self.seed,
                dim=self.dim,
            )
            for n in self.sizes
        )
        object.__setattr__(self, "studies", studies)

    def runs_at(self, n_agents: int) -> int:
        return self.runs_large if n_agents >= LARGE_N else self.runs


def leaderboard_memory(config: LeaderboardConfig, entries: Sequence[Entry], workers: int) -> int:
    """Estimated peak bytes: every study's results are held until the grid is done."""
    return sum(study_memory(s, workers, len(entries)) for s in config.studies)


def _cost(chunk) -> float:
    """A rough cost of a chunk, to hand out the costliest first (rounds are the same for all)."""
    from swarm_env.task.topologies import get_topology

    cfg = chunk.config
    degree = get_topology(chunk.group).degree_bound(cfg.n_agents, cfg.dim)
    observes = getattr(chunk.policy, "observes", False)
    return chunk.size * cfg.n_agents * (1.0 + min(degree, 64.0)) * (4.0 if observes else 1.0)


def _blas_one_thread():
    """One BLAS thread per process while the grid runs (the workers fork inside, so they
    inherit it); a no-op without threadpoolctl."""
    import contextlib

    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - a dependency
        return contextlib.nullcontext()
    return threadpool_limits(limits=1)


def _timed_chunk(chunk) -> tuple[dict, float]:
    """``simulate_chunk`` and the seconds it took (each cell reports what its runs cost)."""
    start = time.perf_counter()
    result = simulate_chunk(chunk)
    return result, time.perf_counter() - start


def _simulate(config: LeaderboardConfig, entries: Sequence[Entry], workers: int, progress: bool):
    """Every runnable (size, policy) study: ``{(n, name): study result}``, and the reasons of the
    ones that cannot run ``{(n, name): reason}``."""
    from swarm_env.run.workers import map_all_chunks

    studies, skipped = [], {}
    for study in config.studies:
        for entry in entries:
            reason = entry.check(study.n_agents, study.dim)
            if reason is None:
                studies.append((study, entry, study_chunks(study, entry.policy)))
            else:
                skipped[(study.n_agents, entry.name)] = reason
    chunks = [c for _, _, cs in studies for c in cs]
    order = sorted(range(len(chunks)), key=lambda i: -_cost(chunks[i]))
    start = time.perf_counter()
    with (
        _blas_one_thread(),
        run_bar(sum(c.size for c in chunks), "leaderboard", progress) as bar,
    ):
        ordered = [chunks[i] for i in order]
        done = map_all_chunks(_timed_chunk, ordered, workers, bar.update, [c.size for c in ordered])
    seconds = time.perf_counter() - start
    results = [None] * len(chunks)
    for i, result in zip(order, done, strict=True):
        results[i] = result
    out, k = {}, 0
    for study, entry, cs in studies:
        part = results[k : k + len(cs)]
        k += len(cs)
        result = collect_study(study, cs, [r for r, _ in part], 0.0, workers)
        result["chunk_seconds"] = {
            g: sum(t for c, (_, t) in zip(cs, part, strict=True) if c.group == g)
            for g in study.groups
        }
        out[(study.n_agents, entry.name)] = result
    return out, skipped, seconds


def _interval(pair) -> list[float]:
    return [float(pair[0]), float(pair[1])]


GAP_TOLERANCE = 0.001
"""The smallest random-to-centroid gap (units of V) the leaderboard divides by: the resolution
its tables print differences at. On ``complete`` starts both end within 1e-8 V of V after 1000
rounds (a gap of 3e-10 V, its interval above 0 all the same), and a fraction of it is any
number."""


def gap_resolved(random, centroid, tolerance: float = GAP_TOLERANCE) -> bool:
    """Whether a cell has a random-to-centroid gap to close: the 95% interval of ``centroid``'s
    median paired difference to ``random`` (``paired_comparison``: the interval of
    ``centroid``'s row) lies at or above ``tolerance``. Where it does not, the leaderboard stores
    no gap closed (None, ``n/a (no gap)``): the fraction of a gap that may be 0, or too small
    to print, can come out as any number, of either sign.

    Args:
        random: the final diameters of ``random``, run by run.
        centroid: those of ``centroid`` on the same starts.
        tolerance: the smallest gap resolved (units of V).
    """
    paired = paired_comparison({"final_diameter": centroid}, {"final_diameter": random})
    return bool(paired["ci95"][0] >= tolerance)


def _cell(values, random, centroid, runs: dict, gap: bool) -> dict:
    """One ok cell: ``evaluate``'s statistics of ``values`` against ``random`` (paired by run)
    and ``centroid`` (the gap closed only where ``gap``, else None), and how many runs absorbed
    and what edges were lost (``runs``)."""
    cell = {"status": "ok", **_median(values)}
    paired = paired_comparison({"final_diameter": values}, {"final_diameter": random})
    cell["median_difference"] = paired["median_difference"]
    cell["difference_ci95"] = _interval(paired["ci95"])
    cell["fraction_better"] = paired["fraction_better"]
    closed = (
        gap_closed(values, random, centroid) if gap else {"fraction": None, "ci95": [None, None]}
    )
    cell["gap_closed"] = closed["fraction"]
    cell["gap_closed_ci95"] = closed["ci95"]
    cell["absorbed_runs"] = int((np.asarray(runs["absorbed_round"]) >= 0).sum())
    cell["edges_lost"] = int(np.sum(runs["edges_lost"]))
    return cell


def _versus(values, baseline) -> dict:
    """The paired difference of ``values`` to the best baseline's (same starts), as the one to
    ``random`` (``paired_comparison``)."""
    paired = paired_comparison({"final_diameter": values}, {"final_diameter": baseline})
    return {
        "baseline_difference": paired["median_difference"],
        "baseline_difference_ci95": _interval(paired["ci95"]),
    }


def best_policies(row: Sequence[tuple[Entry, dict]], baselines_only: bool = False) -> list[str]:
    """The best of one cell (size, group): the names, in the policies' order, of the ok cells
    of policies that are not privileged with the largest ``median_difference`` to ``random``
    (``random`` itself at 0 among them, so never empty); with ``baselines_only`` only
    the baselines (kind ``"baseline"``) compete: the cell's best hand-written rule.

    Args:
        row: the cell's policies and their cells, ``(entry, cell)``.
        baselines_only: leave the models out.
    """
    ranked = [
        (c["median_difference"], e.name)
        for e, c in row
        if c["status"] == "ok" and not e.privileged and (not baselines_only or e.kind == "baseline")
    ]
    top = max(d for d, _ in ranked)
    return [name for d, name in ranked if d == top]


def _median(values) -> dict:
    row = median_with_interval(values)
    return {"median": row["median"], "median_ci95": _interval(row["ci95"])}


def versions() -> dict[str, str]:
    """The versions the numbers were computed with."""
    import numba
    import scipy

    import swarm_env

    return {
        "python": platform.python_version(),
        "swarm_env": swarm_env.__version__,
        "numpy": np.__version__,
        "numba": numba.__version__,
        "scipy": scipy.__version__,
    }


def run_leaderboard(
    entries: Sequence[Entry], config: LeaderboardConfig, workers: int = 1, progress: bool = True
) -> dict:
    """Run the grid of the leaderboard (``swarm-env leaderboard``).

    Args:
        entries: the policies (``leaderboard_entries``); must hold ``random`` and ``centroid``.
        config: the grid (sizes, groups, runs, rounds, seed, dimension).
        workers: worker processes; the result does not depend on it.
        progress: show a progress bar over the runs, moved as their rounds go by (on stderr).

    Returns:
        The ``leaderboard.json`` contract (see the module docstring and
        ``docs/leaderboard.md``).

    Raises:
        ValueError: if ``entries`` lacks ``random`` or ``centroid``.
    """
    names = [e.name for e in entries]
    for ref in REFERENCES:
        if ref not in names:
            raise ValueError(f"the leaderboard needs {ref!r} among its policies")
    studies, skipped, seconds = _simulate(config, entries, workers, progress)
    cells, best, baselines, cpu = [], {}, {}, {}
    for n in config.sizes:
        best[str(n)], baselines[str(n)] = {}, {}
        for group in config.groups:
            final = {
                e.name: np.asarray(studies[(n, e.name)]["per_run"][group]["final_diameter"])
                for e in entries
                if (n, e.name) in studies
            }
            gap = gap_resolved(final["random"], final["centroid"])
            row = []
            for e in entries:
                cell = {
                    "n_agents": n,
                    "group": group,
                    "policy": e.name,
                    "runs": config.runs_at(n),
                    "rounds": config.rounds,
                }
                if e.name in final:
                    study = studies[(n, e.name)]
                    runs = study["per_run"][group]
                    cell.update(_cell(final[e.name], final["random"], final["centroid"], runs, gap))
                    cost = cpu.setdefault(str(n), {}).setdefault(group, {})
                    cost[e.name] = round(study["chunk_seconds"][group], 2)
                else:
                    cell.update(status="n/a", reason=skipped[(n, e.name)])
                row.append((e, cell))
            best[str(n)][group] = best_policies(row)
            baseline = best_policies(row, baselines_only=True)[0]
            baselines[str(n)][group] = baseline
            for e, cell in row:
                cell["best"] = e.name in best[str(n)][group]
                cell["best_baseline"] = baseline
                if cell["status"] == "ok":
                    cell.update(_versus(final[e.name], final[baseline]))
                cells.append(cell)
    study = config.studies[0]
    return {
        "format": FORMAT,
        "metric": "final_diameter",
        "units": "V",
        "baseline": "random",
        "gap": {
            "from": "random",
            "to": "centroid",
            "fraction": "(median(policy) - median(random)) / (median(centroid) - median(random))",
            "resolved": "only where the 95% interval of centroid's median paired difference to "
            "random lies at or above the tolerance; elsewhere gap_closed is null",
            "tolerance": GAP_TOLERANCE,
        },
        "best_by": "median_difference, among policies that are not privileged (random included)",
        "best_baseline_by": "best_by among the baselines (kind baseline; random included), the "
        "first in the policies' order on a tie; baseline_difference: policy minus it, run by run",
        "options": {
            "n_agents": [int(n) for n in config.sizes],
            "groups": list(config.groups),
            "runs": int(config.runs),
            "runs_large": int(config.runs_large),
            "large_from": LARGE_N,
            "runs_per_size": {str(n): config.runs_at(n) for n in config.sizes},
            "rounds": int(config.rounds),
            "seed": int(config.seed),
            "dim": int(config.dim),
            "visibility": float(study.visibility),
            "band": {"margin": study.band.margin, "lock": study.band.lock},
            "sampling": study.sampling,
            "dynamics": study.dynamics.describe() or "idealised",
            "workers": int(workers),
            "policies": names,
        },
        "seeds": {
            "leaderboard": int(config.seed),
            "starts": "chunk c of a group draws from SeedSequence(seed + group_offsets[group], "
            f"spawn_key=(N, c)); chunks of {CHUNK_RUNS} runs",
            "group_offsets": {g: group_seed_offset(g) for g in config.groups},
            "bootstrap_seed": BOOTSTRAP_SEED,
            "bootstrap_resamples": BOOTSTRAP_RESAMPLES,
        },
        "versions": versions(),
        "policies": [e.describe() for e in entries],
        "cells": cells,
        "best": best,
        "best_baseline": baselines,
        "seconds": round(seconds, 1),
        "cell_seconds": cpu,
    }


# ---------------------------------------------------------------------------------------------
# the files

CSV_FIELDS = (
    "n_agents",
    "group",
    "policy",
    "kind",
    "privileged",
    "status",
    "runs",
    "rounds",
    "median",
    "median_lo",
    "median_hi",
    "median_difference",
    "difference_lo",
    "difference_hi",
    "fraction_better",
    "gap_closed",
    "gap_closed_lo",
    "gap_closed_hi",
    "absorbed_runs",
    "edges_lost",
    "best",
    "best_baseline",
    "baseline_difference",
    "baseline_difference_lo",
    "baseline_difference_hi",
    "seconds",
    "reason",
)


def csv_rows(result: dict) -> list[list]:
    """One row per policy x size x group (``CSV_FIELDS``); n/a cells leave the numbers empty, and
    so does a cell without a resolved gap its ``gap_closed`` (``gap_resolved``).
    ``seconds``: what the cell's runs of that policy took, summed over the chunks (CPU time of
    one worker each, on a shared machine)."""
    kinds = {p["name"]: p for p in result["policies"]}
    cpu = result.get("cell_seconds", {})
    rows = []
    for c in result["cells"]:
        ok = c["status"] == "ok"
        seconds = cpu.get(str(c["n_agents"]), {}).get(c["group"], {}).get(c["policy"], "")

        def get(key, i=None, c=c, ok=ok):
            if not ok:
                return ""
            value = c[key] if i is None else c[key][i]
            return "" if value is None else value

        rows.append(
            [
                c["n_agents"],
                c["group"],
                c["policy"],
                kinds[c["policy"]]["kind"],
                kinds[c["policy"]]["privileged"],
                c["status"],
                c["runs"],
                c["rounds"],
                get("median"),
                get("median_ci95", 0),
                get("median_ci95", 1),
                get("median_difference"),
                get("difference_ci95", 0),
                get("difference_ci95", 1),
                get("fraction_better"),
                get("gap_closed"),
                get("gap_closed_ci95", 0),
                get("gap_closed_ci95", 1),
                get("absorbed_runs"),
                get("edges_lost"),
                c["best"],
                c["best_baseline"],
                get("baseline_difference"),
                get("baseline_difference_ci95", 0),
                get("baseline_difference_ci95", 1),
                seconds,
                c.get("reason", ""),
            ]
        )
    return rows


def write_leaderboard(out: Path, result: dict, command: str = "") -> None:
    """``leaderboard.json``, ``leaderboard.csv``, ``LEADERBOARD.md`` and ``leaderboard.png``."""
    from baselines.experiments.figures_leaderboard import plot_leaderboard
    from baselines.report.leaderboard_markdown import markdown
    from swarm_env.run.results import write_csv, write_json, write_text

    out = Path(out)
    write_json(out / "leaderboard.json", dict(result, command=command))
    write_csv(out / "leaderboard.csv", CSV_FIELDS, csv_rows(result))
    write_text(out / "LEADERBOARD.md", markdown(result, command))
    plot_leaderboard(result, out / "leaderboard.png")
