"""``swarm-env evaluate``: any policy on any topology group, paired against ``random``.

Both policies run through ``baselines.experiments.study`` on the same chunks and seeds, so run ``k``
of a group starts from the same initial configuration under every policy; only the moves differ. The
paired comparison takes, per group, the run-wise differences of final diameter (policy minus
random), their median, and a percentile-bootstrap 95% interval of that median.

A trained model (a policy with ``trained = True``, ``training.policy.model_policy.ModelPolicy``) is
also set beside ``ballistic``, ``tumble`` and ``centroid`` on the same runs (``compare_with``):
``comparison["policies"]`` gives, per group and policy, the median final diameter with its bootstrap
interval and the paired difference to ``random``; ``comparison["gap_closed"]`` the fraction of the
random-to-centroid gap of medians that the policy closes, ``(median(policy) - median(random)) /
(median(centroid) - median(random))``, with a bootstrap interval that resamples the runs jointly
(they are paired by their starts).
"""

from __future__ import annotations

import numpy as np

from baselines.experiments.study import run_topology_study
from baselines.experiments.study_config import StudyConfig

BOOTSTRAP_RESAMPLES = 4000
BOOTSTRAP_SEED = 20_261_213


def bootstrap_median_interval(
    values: np.ndarray,
    level: float = 0.95,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> tuple[float, float]:
    """Percentile-bootstrap interval of the median of ``values`` (fixed seed: reproducible)."""
    values = np.asarray(values, dtype=float)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(values), size=(resamples, len(values)))
    medians = np.median(values[idx], axis=1)
    tail = (1.0 - level) / 2.0 * 100.0
    lo, hi = np.percentile(medians, [tail, 100.0 - tail])
    return float(lo), float(hi)


def paired_comparison(policy_runs: dict, random_runs: dict) -> dict:
    """Median paired difference of final diameter (policy - random) with its 95% interval."""
    a = np.asarray(policy_runs["final_diameter"])
    b = np.asarray(random_runs["final_diameter"])
    diff = a - b
    lo, hi = bootstrap_median_interval(diff)
    return {
        "median_difference": float(np.median(diff)),
        "ci95": [lo, hi],
        "policy_median": float(np.median(a)),
        "random_median": float(np.median(b)),
        "fraction_better": float((diff > 0).mean()),
    }


COMPARED = ("ballistic", "tumble", "centroid")
"""The baselines a trained model is set beside (besides ``random``)."""


def median_with_interval(values: np.ndarray) -> dict:
    """``{"median", "ci95"}`` of ``values`` (percentile bootstrap, fixed seed)."""
    lo, hi = bootstrap_median_interval(values)
    return {"median": float(np.median(values)), "ci95": [lo, hi]}


def gap_closed(
    policy: np.ndarray,
    random: np.ndarray,
    centroid: np.ndarray,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> dict:
    """Fraction of the random-to-centroid gap of median final diameter that ``policy`` closes.

    Arrays are paired by run. Returns ``{"fraction", "ci95"}`` (the interval resamples runs
    jointly; resamples with no gap are dropped; None when the gap is not positive).
    """
    p, r, c = (np.asarray(a, dtype=float) for a in (policy, random, centroid))
    gap = np.median(c) - np.median(r)
    if not gap > 0:
        return {"fraction": None, "ci95": [None, None]}
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(p), size=(resamples, len(p)))
    mr = np.median(r[idx], axis=1)
    gaps = np.median(c[idx], axis=1) - mr
    ok = gaps > 0
    fractions = (np.median(p[idx], axis=1)[ok] - mr[ok]) / gaps[ok]
    lo, hi = np.percentile(fractions, [2.5, 97.5])
    return {"fraction": float((np.median(p) - np.median(r)) / gap), "ci95": [float(lo), float(hi)]}


def compare_policies(per_policy: dict[str, dict], groups) -> dict:
    """The table of a policy beside the baselines: ``{"policies": ..., "gap_closed": ...}``.

    ``per_policy`` maps a name to a study result (its ``per_run``); it must hold ``random``.
    """
    table: dict = {"policies": {}, "gap_closed": {}}
    for g in groups:
        runs = {k: np.asarray(v["per_run"][g]["final_diameter"]) for k, v in per_policy.items()}
        rows = {}
        for k, values in runs.items():
            row = median_with_interval(values)
            if k != "random":
                paired = paired_comparison(
                    {"final_diameter": values}, {"final_diameter": runs["random"]}
                )
                row["median_difference"] = paired["median_difference"]
                row["difference_ci95"] = paired["ci95"]
            rows[k] = row
        table["policies"][g] = rows
        if "centroid" in runs:
            table["gap_closed"][g] = {
                k: gap_closed(v, runs["random"], runs["centroid"])
                for k, v in runs.items()
                if k not in ("random", "centroid")
            }
    return table


def evaluate(
    policy,
    config: StudyConfig,
    workers: int = 1,
    progress: bool = True,
    baseline_result: dict | None = None,
    compare_with=None,
) -> dict:
    """Run ``policy`` and ``random`` on the same runs of ``config`` (``swarm-env evaluate``).

    Args:
        policy: a ``baselines.policies.Policy`` (a baseline or a loaded model).
        config: the topology study both run.
        workers: worker processes; the result does not depend on it.
        progress: show a progress bar over the runs, moved as their rounds go by (on stderr).
        baseline_result: a result of ``random`` on ``config`` computed before, reused instead
            of running it again.
        compare_with: more baselines to run on the same runs (names of
            ``baselines.policies``); None means ``COMPARED`` for a trained model and none
            otherwise. Their table goes to ``comparison["policies"]`` and
            ``comparison["gap_closed"]``.

    Returns:
        The ``evaluate.json`` contract, with ``policy``, ``groups`` (as ``topology.json``) and
        ``comparison`` (the paired comparison with ``random``), with ``per_run`` and
        ``series`` as ``run_topology_study``'s.
    """
    from baselines.policies import RandomDirection, make_policy

    if hasattr(policy, "check_setting"):  # a trained model: a clear error before any work
        policy.check_setting(config.n_agents, config.dim)
    if compare_with is None:
        compare_with = COMPARED if getattr(policy, "trained", False) else ()
    result = run_topology_study(config, workers=workers, progress=progress, policy=policy)
    if baseline_result is None:
        baseline_result = run_topology_study(
            config, workers=workers, progress=progress, policy=RandomDirection()
        )
    result["policy"] = policy.describe()
    result["comparison"] = {
        "baseline": "random",
        "metric": "final_diameter",
        "groups": {
            g: paired_comparison(result["per_run"][g], baseline_result["per_run"][g])
            for g in config.groups
        },
    }
    if compare_with:
        name = policy.describe()
        per_policy = {"random": baseline_result, name: result}
        for other in compare_with:
            per_policy[other] = run_topology_study(
                config, workers=workers, progress=progress, policy=make_policy(other)
            )
        result["comparison"].update(compare_policies(per_policy, config.groups))
    return result
