"""``swarm-env evaluate``: any policy on any topology group, paired against ``random``.

Both policies run through ``swarm_env.study`` on the same chunks and seeds, so run ``k`` of a group
starts from the same initial configuration under every policy; only the moves differ. The paired
comparison takes, per group, the run-wise differences of final diameter (policy minus random),
their median, and a percentile-bootstrap 95% interval of that median.
"""

from __future__ import annotations

import numpy as np

from swarm_env.study import StudyConfig, run_topology_study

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


def evaluate(
    policy,
    config: StudyConfig,
    workers: int = 1,
    progress: bool = True,
    baseline_result: dict | None = None,
) -> dict:
    """Run ``policy`` (a ``baselines.policies.Policy``) and ``random`` on ``config``; the
    ``evaluate.json`` contract: ``policy``, ``groups`` (as ``topology.json``), ``comparison``."""
    from baselines.policies import RandomDirection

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
    return result
