"""The two-agent experiment: the random policy from coincidence, a million times.

Two agents start at the same point (``D_0 = 0``) with ``V = 1``; every round each draws a uniform
direction and jumps its full certified radius. ``D_t = ||p_2(t) - p_1(t)||`` is recorded after
each round ``t = 1 .. rounds``. Agents move through the core's shielded step
(``swarm_env.sim.kernels.shield.shielded_step``, called exactly as ``swarm_env.sim.core.step``
calls it, on preallocated buffers): the certified radius and the tolerance band are the core's, not
re-implemented here, so ``D_t`` is the distance the core reports (``farthest_next``).

Directions: each agent's direction is a uniform point of the unit disk (two uniforms, rejected
outside the disk) scaled to unit length. That law is exactly uniform on the circle, the law of
``core.random_directions`` in 2-d, and avoids a cosine and a sine per agent (it is ~2.5x faster).

Speed: the default 1,000,000 runs x 100 rounds (plus the drift check, 8 x 1,000,000 one-step
samples) take about 9.5 s in one process on a 2-core machine, about 6-7 s with ``workers=2``.

Reproducibility: the runs are cut into chunks of ``CHUNK_RUNS``; chunk ``c`` draws from
``numpy.random.SeedSequence(seed, spawn_key=(0, c))``, and the ``k``-th drift chunk at grid point
``i`` from ``SeedSequence(seed, spawn_key=(1, i, k))``. Chunks return integer counts and float sums
that are combined in chunk order, so the result is a function of the arguments only, identical for
any number of workers.

Hitting time: ``tau = min{t >= 1 : D_t >= target}``. Runs that do not enter within ``rounds``
have no hitting time: the hitting-time statistics are conditioned on entry (the result says so in
``hitting_time_conditioned_on_entry``) and those runs are counted in ``not_entered_fraction``.
Against the unconditional ``E[tau]`` of the Bellman equation (``baselines.experiments.bellman``)
this biases the mean by at most ``p (rounds + max_z h(z))`` with ``p`` that fraction (after round
``rounds`` the expected remaining time is at most ``max h``, about 11.5): ~1e-3 rounds at the
defaults. Hitting times are integers kept as a histogram, so the mean, the standard deviation and
the quantiles are exact (quantiles are order statistics: the inverted empirical CDF, numpy's
``method="inverted_cdf"``; the median is the usual midpoint of the two middle order statistics).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np
from tqdm import tqdm

from baselines.experiments.study_config import PAPER_SEED  # the paper's base seed, defined once
from baselines.experiments.two_agent_kernels import fill_directions, record_round
from swarm_env import checks
from swarm_env.run.workers import imap_chunks, local_workers
from swarm_env.sim import kernels
from swarm_env.sim.band import DEFAULT_BAND
from swarm_env.sim.core import range_sq_threshold

__all__ = [
    "CHUNK_RUNS",
    "DEFAULT_DRIFT_GRID",
    "PAPER_SEED",
    "QUANTILE_KEYS",
    "run_two_agent",
    "two_agent_memory",
]

CHUNK_RUNS = 50_000
DEFAULT_DRIFT_GRID = (0.0, 0.2, 0.4, 0.6, 0.8, 0.9, 0.95, 0.99)
QUANTILE_KEYS = ("0.05", "0.25", "0.75", "0.95")
VISIBILITY = 1.0
_RUNS_STREAM, _DRIFT_STREAM = 0, 1


# --------------------------------------------------------------------------- simulation


class _ShieldedPairs:
    """A batch of two-agent swarms in the plane with preallocated buffers for the core's step."""

    def __init__(self, batch: int) -> None:
        self.batch = batch
        self.positions = np.zeros((batch, 2, 2))
        self._next = np.empty_like(self.positions)
        self._requests = np.empty_like(self.positions)
        self._flat_requests = self._requests.reshape(2 * batch, 2)
        # ~4/pi pairs of uniforms per direction; 1% spare so one draw nearly always suffices.
        self._uniform = np.empty((int(2 * batch * 4 / math.pi * 1.01) + 64, 2))
        self._active = np.ones(batch, dtype=np.bool_)
        self.radius = np.empty((batch, 2))
        self.farthest = np.empty((batch, 2))
        self.farthest_next = np.zeros((batch, 2))
        self.lost = np.empty(batch, dtype=np.int64)
        self.gained = np.empty(batch, dtype=np.int64)
        self.reverted = np.empty(batch, dtype=np.int64)
        self.absorbing = np.empty(batch, dtype=np.bool_)
        self._vis_sq = range_sq_threshold(VISIBILITY)
        self._boundary = DEFAULT_BAND.boundary_range(VISIBILITY)

    def draw_directions(self, rng: np.random.Generator) -> None:
        filled = 0
        while filled < self._flat_requests.shape[0]:
            rng.random(out=self._uniform)
            filled = fill_directions(self._uniform, self._flat_requests, filled)

    def step(self, rng: np.random.Generator) -> np.ndarray:
        """Move every swarm one shielded round; return ``D`` after the move, (batch,) view."""
        self.draw_directions(rng)
        kernels.shield.shielded_step(
            self.positions,
            self._requests,
            self._active,
            kernels.shield.EVERYONE,
            VISIBILITY,
            self._vis_sq,
            DEFAULT_BAND.margin,
            self._boundary,
            self._next,
            self.radius,
            self.farthest,
            self.farthest_next,
            self.lost,
            self.gained,
            self.reverted,
            self.absorbing,
        )
        self.positions, self._next = self._next, self.positions
        # The pair never loses its edge, so agent 0's farthest visible range is D itself.
        return self.farthest_next[:, 0]


@dataclass
class _RunsChunk:
    sum_d: np.ndarray  # (rounds,) sum of D_t
    sum_d2: np.ndarray  # (rounds,) sum of D_t^2
    occupied: np.ndarray  # (rounds,) runs with D_t >= target
    entries: np.ndarray  # (rounds,) runs whose hitting time is t
    sum_d1_4: float  # sum of D_1^4 (for the standard error of E[D_1^2])
    edges_lost: int


@dataclass
class _DriftChunk:
    sum_gain: float  # sum of D_1^2 - d^2
    sum_gain2: float
    samples: int
    edges_lost: int


def _runs_chunk(seed: int, chunk: int, size: int, rounds: int, target: float) -> _RunsChunk:
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_RUNS_STREAM, chunk)))
    pairs = _ShieldedPairs(size)
    hit = np.zeros(size, dtype=np.int64)
    out = _RunsChunk(
        sum_d=np.empty(rounds),
        sum_d2=np.empty(rounds),
        occupied=np.empty(rounds, dtype=np.int64),
        entries=np.empty(rounds, dtype=np.int64),
        sum_d1_4=0.0,
        edges_lost=0,
    )
    for t in range(1, rounds + 1):
        dist = pairs.step(rng)
        out.edges_lost += int(pairs.lost.sum())
        if t == 1:
            out.sum_d1_4 = float(np.sum(dist**4))
        record_round(dist, t, target, hit, out.sum_d, out.sum_d2, out.occupied, out.entries)
    return out


def _drift_chunk(seed: int, index: int, d: float, chunk: int, size: int) -> _DriftChunk:
    rng = np.random.default_rng(
        np.random.SeedSequence(seed, spawn_key=(_DRIFT_STREAM, index, chunk))
    )
    pairs = _ShieldedPairs(size)
    pairs.positions[:, 1, 0] = d
    dist = pairs.step(rng)
    gain = dist * dist - d * d
    return _DriftChunk(
        sum_gain=float(gain.sum()),
        sum_gain2=float(np.dot(gain, gain)),
        samples=size,
        edges_lost=int(pairs.lost.sum()),
    )


def _run_task(task: tuple) -> _RunsChunk | _DriftChunk:
    if task[0] == "runs":
        return _runs_chunk(*task[1:])
    return _drift_chunk(*task[1:])


def _warm_up() -> None:
    """Compile (or load) the kernels once in this process, before any worker is forked."""
    pairs = _ShieldedPairs(2)
    dist = pairs.step(np.random.default_rng(0))
    hit = np.zeros(2, dtype=np.int64)
    record_round(dist, 1, 0.5, hit, np.empty(1), np.empty(1), np.empty(1, np.int64), hit.copy())


# --------------------------------------------------------------------------- statistics


def _mean_se(total: float, total_sq: float, count: int) -> tuple[float, float | None]:
    """Sample mean and its standard error (None for one sample) from a sum and sum of squares."""
    mean = total / count
    if count < 2:
        return mean, None
    var = max(total_sq - total * mean, 0.0) / (count - 1)
    return mean, math.sqrt(var / count)


def _order_statistic(cumulative: np.ndarray, rank: int) -> int:
    """The ``rank``-th smallest (1-based) hitting time, from cumulative counts indexed by t - 1."""
    return int(np.searchsorted(cumulative, rank, side="left")) + 1


def _hitting_time_stats(entries: np.ndarray) -> dict[str, Any]:
    """Exact statistics of the integer hitting times whose histogram is ``entries[t - 1]``."""
    count = int(entries.sum())
    if count == 0:
        return {
            "mean": None,
            "se": None,
            "std": None,
            "median": None,
            "quantiles": {key: None for key in QUANTILE_KEYS},
        }
    t = np.arange(1, entries.size + 1, dtype=object)
    counts = entries.astype(object)
    s1 = int(np.dot(t, counts))  # exact integer sums
    s2 = int(np.dot(t * t, counts))
    mean = s1 / count
    if count > 1:
        std = math.sqrt(float(Fraction(count * s2 - s1 * s1, count * (count - 1))))
        se = std / math.sqrt(count)
    else:
        std = se = None
    cumulative = np.cumsum(entries)
    median = 0.5 * (
        _order_statistic(cumulative, (count + 1) // 2)
        + _order_statistic(cumulative, count // 2 + 1)
    )
    quantiles = {
        key: _order_statistic(cumulative, max(1, math.ceil(Fraction(key) * count)))
        for key in QUANTILE_KEYS
    }
    return {"mean": mean, "se": se, "std": std, "median": median, "quantiles": quantiles}


# --------------------------------------------------------------------------- validation


def _validate(
    runs: Any,
    rounds: Any,
    target: Any,
    seed: Any,
    workers: Any,
    drift_grid: Any,
    drift_samples: Any,
) -> tuple[int, int, float, int, int, tuple[float, ...], int]:
    runs = checks.integer("runs", runs, 1)
    rounds = checks.integer("rounds", rounds, 1)
    target = checks.open_fraction("target", target)
    seed = checks.integer("seed", seed, 0)
    workers = checks.integer("workers", workers, 1)
    grid = DEFAULT_DRIFT_GRID if drift_grid is None else drift_grid
    try:
        grid = tuple(float(d) for d in grid)
    except (TypeError, ValueError):
        raise ValueError(f"drift_grid must be a sequence of numbers, got {drift_grid!r}") from None
    if not all(0.0 <= d < 1.0 for d in grid):
        raise ValueError(f"drift_grid values must lie in [0, 1) (units of V), got {drift_grid!r}")
    samples = runs if drift_samples is None else checks.integer("drift_samples", drift_samples, 1)
    return runs, rounds, float(target), int(seed), workers, grid, samples


def two_agent_memory(
    runs: int, rounds: int, workers: int = 1, drift_points: int = len(DEFAULT_DRIFT_GRID)
) -> int:
    """Estimated peak bytes of ``run_two_agent`` (and of writing its JSON and figures).

    Per round the parent holds four float64/int64 accumulators, up to ``4 * workers`` finished
    chunks (four per-round arrays each), the per-round series as Python floats and as JSON text,
    the exact integer sums of the hitting-time histogram and the three plotted lines (about 200
    bytes per point as matplotlib draws them); each worker holds one chunk's buffers (about 200
    bytes per run) and its per-round arrays. ``runs`` only adds the task list (about 200 bytes
    per chunk): results are folded in as they come, so a billion runs fit in memory (and take
    hours: about 9.5 s per million runs of 100 rounds on one core). On a cluster the workers'
    memory is on its nodes (``local_workers``): one chunk's is counted.
    """
    workers = max(1, local_workers(workers))
    per_round = 4 * 8 * (1 + 4 * workers) + 6 * (32 + 2 * 24) + 3 * 40 + 3 * 200
    chunks = math.ceil(runs / CHUNK_RUNS) * (1 + drift_points)
    worker = min(runs, CHUNK_RUNS) * 200 + 4 * 8 * rounds
    return int(rounds * per_round + workers * worker + chunks * 200)


def _chunk_sizes(total: int) -> list[int]:
    full, rest = divmod(total, CHUNK_RUNS)
    return [CHUNK_RUNS] * full + ([rest] if rest else [])


# --------------------------------------------------------------------------- the experiment


@dataclass
class _Sums:
    """What the chunks add up to: per-round sums over runs, and per drift distance."""

    sum_d: np.ndarray
    sum_d2: np.ndarray
    occupied: np.ndarray
    entries: np.ndarray
    sum_d1_4: float
    edges_lost: int
    drift: list


def _fold(tasks: list, workers: int, rounds: int, n_grid: int, progress: bool) -> _Sums:
    """Run the tasks and fold each chunk in as it comes, in task order: memory does not grow
    with the number of runs, and the sums are the same for any number of workers."""
    sums = _Sums(
        np.zeros(rounds),
        np.zeros(rounds),
        np.zeros(rounds, dtype=np.int64),
        np.zeros(rounds, dtype=np.int64),
        0.0,
        0,
        [[0.0, 0.0, 0] for _ in range(n_grid)],
    )
    with tqdm(total=len(tasks), desc="two-agent", unit="chunk", disable=not progress) as bar:
        results = imap_chunks(_run_task, tasks, workers, bar.update)
        for task, result in zip(tasks, results, strict=True):
            sums.edges_lost += result.edges_lost
            if isinstance(result, _RunsChunk):
                sums.sum_d += result.sum_d
                sums.sum_d2 += result.sum_d2
                sums.occupied += result.occupied
                sums.entries += result.entries
                sums.sum_d1_4 += result.sum_d1_4
            else:
                acc = sums.drift[task[2]]
                acc[0] += result.sum_gain
                acc[1] += result.sum_gain2
                acc[2] += result.samples
    return sums


def _drift_rows(grid, drift_sums) -> list[dict]:
    """The drift check per distance: Monte Carlo gain with its standard error, and the lemma's."""
    rows = []
    for d, (total, total_sq, count) in zip(grid, drift_sums, strict=True):
        gain, se = _mean_se(total, total_sq, count)
        rows.append(
            {
                "d": d,
                "mc_gain": gain,
                "theory_gain": (VISIBILITY - d) ** 2 / 2.0,
                "se": se,
                "samples": count,
            }
        )
    return rows


def run_two_agent(
    runs: int = 1_000_000,
    rounds: int = 100,
    target: float = 0.97,
    seed: int = PAPER_SEED,
    workers: int = 1,
    progress: bool = True,
    drift_grid: Sequence[float] | None = None,
    drift_samples: int | None = None,
) -> dict[str, Any]:
    """Monte Carlo of two agents under the random policy from ``D_0 = 0``, with ``V = 1``.

    Args:
        runs: independent runs (> 0).
        rounds: rounds per run (> 0).
        target: the region ``D_t >= target`` whose first-hitting time is measured, in (0, 1).
        seed: base seed (>= 0); see the module docstring for the streams it spawns.
        workers: worker processes (>= 1); the result does not depend on it.
        progress: show a progress bar over chunks (on stderr).
        drift_grid: distances ``d`` (units of V, in [0, 1)) of the one-step drift check; default
            ``DEFAULT_DRIFT_GRID``.
        drift_samples: one-step samples per grid distance; default ``runs``.

    Returns:
        A JSON-serialisable dict with the keys of ``two_agent.json`` (``runs``, ``rounds``,
        ``target``, ``seed``, ``mean_d1``, ``mean_d1_sq``, ``hitting_time`` {``mean``, ``se``,
        ``std``, ``median``, ``quantiles``}, ``not_entered_fraction``, ``mean_exceeds_round``,
        ``occupancy_at_mean_exceeds_round``, ``entered_at_mean_exceeds_round``, ``drift`` (list of
        {``d``, ``mc_gain``, ``theory_gain``, plus ``se`` and ``samples``}), ``seconds``), and
        extras: ``visibility``, ``mean_d1_se``, ``mean_d1_sq_se``, ``theory`` (2/pi and 1/2),
        ``hitting_time_conditioned_on_entry`` (True), ``entered_runs``, ``edges_lost`` (0),
        ``chunk_runs``, and ``series``: per-round lists indexed by ``round`` (1 .. rounds) of
        ``mean_distance``, ``mean_distance_se``, ``occupancy_fraction`` (runs with
        ``D_t >= target``), ``entered_fraction`` (runs with ``tau <= t``) and
        ``hitting_time_count`` (runs with ``tau = t``). Distances are in units of V, times in
        rounds. ``mean_exceeds_round`` is the first round whose mean ``D_t`` exceeds ``target``
        (None if none does; then the two fractions at it are None too).

    Raises:
        ValueError: naming the argument, for a non-positive size, a target outside (0, 1), a
            negative seed, ``workers < 1`` or a drift distance outside [0, 1); or, naming what
            it would need and what is available, for sizes whose estimate
            (``two_agent_memory``) exceeds the memory available; before any work.
    """
    runs, rounds, target, seed, workers, grid, samples = _validate(
        runs, rounds, target, seed, workers, drift_grid, drift_samples
    )
    from swarm_env.memory import check_fits

    check_fits(
        two_agent_memory(runs, rounds, workers, len(grid)),
        f"the two-agent run ({runs} runs x {rounds} rounds)",
    )
    start = time.perf_counter()
    _warm_up()
    tasks: list[tuple] = [
        ("runs", seed, c, size, rounds, target) for c, size in enumerate(_chunk_sizes(runs))
    ]
    for i, d in enumerate(grid):
        tasks += [("drift", seed, i, d, c, size) for c, size in enumerate(_chunk_sizes(samples))]
    workers = min(workers, len(tasks))

    sums = _fold(tasks, workers, rounds, len(grid), progress)
    sum_d, sum_d2, occupied, entries = sums.sum_d, sums.sum_d2, sums.occupied, sums.entries

    mean_d1, mean_d1_se = _mean_se(float(sum_d[0]), float(sum_d2[0]), runs)
    mean_d1_sq, mean_d1_sq_se = _mean_se(float(sum_d2[0]), sums.sum_d1_4, runs)
    mean_distance = sum_d / runs
    mean_distance_se = [
        _mean_se(float(a), float(b), runs)[1] for a, b in zip(sum_d, sum_d2, strict=True)
    ]
    entered = np.cumsum(entries)
    above = np.flatnonzero(mean_distance > target)
    exceeds = int(above[0]) + 1 if above.size else None

    return {
        "runs": runs,
        "rounds": rounds,
        "target": target,
        "seed": seed,
        "mean_d1": mean_d1,
        "mean_d1_sq": mean_d1_sq,
        "hitting_time": _hitting_time_stats(entries),
        "not_entered_fraction": (runs - int(entered[-1])) / runs,
        "mean_exceeds_round": exceeds,
        "occupancy_at_mean_exceeds_round": (
            None if exceeds is None else int(occupied[exceeds - 1]) / runs
        ),
        "entered_at_mean_exceeds_round": (
            None if exceeds is None else int(entered[exceeds - 1]) / runs
        ),
        "drift": _drift_rows(grid, sums.drift),
        "seconds": time.perf_counter() - start,
        "visibility": VISIBILITY,
        "mean_d1_se": mean_d1_se,
        "mean_d1_sq_se": mean_d1_sq_se,
        "theory": {"mean_d1": 2.0 / math.pi, "mean_d1_sq": 0.5},
        "hitting_time_conditioned_on_entry": True,
        "entered_runs": int(entered[-1]),
        "edges_lost": sums.edges_lost,
        "chunk_runs": CHUNK_RUNS,
        "series": {
            "round": list(range(1, rounds + 1)),
            "mean_distance": mean_distance.tolist(),
            "mean_distance_se": mean_distance_se,
            "occupancy_fraction": (occupied / runs).tolist(),
            "entered_fraction": (entered / runs).tolist(),
            "hitting_time_count": entries.tolist(),
        },
    }
