"""What an agent would need to know to close the random-to-centroid gap: local rules side by side.

    python examples/bearing_ceiling.py --n-agents 10 --group sparse --runs 200 \
        --seed 31415927 --out runs/bearing-ceiling

The shipped policies close about a third of the gap between ``random`` and the privileged
``centroid`` rule at N = 10 ``sparse`` (README, "One policy for every swarm size"). This runs
simple rules that are told more than a range-only agent senses, and range-only rules that try
to estimate what those are told, on the same starts of the leaderboard's kind (1000 rounds,
the study's runner), and prints each rule's median final diameter, its paired difference to
``random`` and the gap it closes, with 95% bootstrap intervals:

- privileged, world frame (they read positions, like ``centroid``):
  - ``away-nearest``: straight away from the nearest visible neighbour;
  - ``hops-K``: straight away from the centroid of the agents within K hops of the visibility
    graph (K = 1: the visible neighbours and the agent itself); with K at least the graph's
    hop diameter it is ``centroid``'s rule;
- range-only, body frame (they read the ``sorted`` frame, like ``tumble``):
  - ``tumble``: the shipped baseline (keep the heading while the mean range grew);
  - ``tumble-nearest``: the same on the nearest range;
  - ``nearest-bearing``: a least-squares estimate of the nearest neighbour's bearing from the
    agent's own steps and how the nearest range changed after each (a step ``s`` along ``u``
    changes the range of a still neighbour at bearing ``b`` by about ``-s u.b``), old steps
    weighed down by ``--forget`` each round, then a step away from it, turned by
    ``+-`` ``--dither`` degrees in turn so that the steps keep spanning the plane;
  - ``probe``: the baseline (``baselines.policies.Probe``) that measures the same equations with
    small probes while the swarm stands nearly still, then steps away from the nearest.

It writes ``bearing_ceiling.json`` (every rule's numbers and the options) to ``--out``.
Measured numbers: ``docs/any-size.md``, "How far local rules go".
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from baselines.experiments.evaluate import compare_policies
from baselines.experiments.study import run_topology_study
from baselines.experiments.study_config import StudyConfig
from baselines.policies import (
    Centroid,
    Policy,
    Probe,
    RandomDirection,
    Tumble,
    frame_radius,
    nearest_visible_range,
)
from swarm_env.sim.core import random_directions


def _unit(v: np.ndarray) -> np.ndarray:
    norm = np.sqrt((v * v).sum(axis=-1, keepdims=True))
    return np.divide(v, norm, out=np.zeros_like(v), where=norm > 0)


def _offsets(positions) -> tuple[np.ndarray, np.ndarray]:
    """``(offsets, ranges)``: ``p_j - p_i`` ``(b, n, n, dim)`` and ``|p_j - p_i|`` ``(b, n, n)``."""
    pos = np.asarray(positions, dtype=np.float64)
    offsets = pos[:, None, :, :] - pos[:, :, None, :]
    return offsets, np.sqrt((offsets * offsets).sum(axis=-1))


class _Privileged(Policy):
    privileged = True
    body_frame = False

    def __init__(self, visibility: float):
        self.visibility = float(visibility)


class AwayFromNearest(_Privileged):
    """Privileged: straight away from the nearest visible neighbour (no neighbour: stay)."""

    name = "away-nearest"

    def act(self, obs, rng, positions=None):
        offsets, ranges = _offsets(positions)
        ranges = np.where((ranges > 0) & (ranges <= self.visibility), ranges, np.inf)
        nearest = ranges.argmin(axis=-1)  # (b, n)
        towards = np.take_along_axis(offsets, nearest[..., None, None], axis=2)[:, :, 0]
        seen = np.isfinite(ranges.min(axis=-1))[..., None]
        return np.where(seen, _unit(-towards), 0.0)


class AwayFromHops(_Privileged):
    """Privileged: straight away from the centroid of the agents within ``hops`` hops."""

    def __init__(self, visibility: float, hops: int):
        super().__init__(visibility)
        self.hops = int(hops)
        self.name = f"hops-{self.hops}"

    def act(self, obs, rng, positions=None):
        pos = np.asarray(positions, dtype=np.float64)
        adjacent = (_offsets(pos)[1] <= self.visibility).astype(np.int64)  # self included
        within = adjacent
        for _ in range(self.hops - 1):
            within = np.minimum(within @ adjacent, 1)
        centre = (within @ pos) / within.sum(axis=-1, keepdims=True)
        return _unit(pos - centre)


class NearestTumble(Tumble):
    """Range-only run-and-tumble on the nearest range: keep the heading while it grew."""

    name = "tumble-nearest"

    def statistic(self, obs):
        return nearest_visible_range(obs)


class NearestBearing(Policy):
    """Range-only, in the plane: estimate the nearest neighbour's bearing by least squares over
    the agent's own steps, step away from it turned by ``+-dither`` (radians) in turn. Every
    step is the whole certified radius, ``(1 - d_max / V) / 2`` in V, which the frame gives."""

    name = "nearest-bearing"
    observes = True

    def __init__(self, forget: float = 0.3, dither: float = np.pi / 4):
        if not 0.0 <= forget < 1.0:
            raise ValueError(f"forget must be in [0, 1), got {forget}")
        self.forget, self.dither = float(forget), float(dither)

    def reset(self, batch, n, dim, rng):
        if dim != 2:
            raise ValueError("nearest-bearing runs in the plane (dim 2)")
        super().reset(batch, n, dim, rng)
        self.normal = np.zeros((batch, n, 2, 2))  # sum of s^2 u u^T, forgotten geometrically
        self.moment = np.zeros((batch, n, 2))  # sum of -s (change of the nearest range) u
        self.last = self.step = self.heading = None
        self.turn = 1.0

    def bearing(self) -> tuple[np.ndarray, np.ndarray]:
        """``(b, solved)``: the least-squares bearing vector ``(batch, n, 2)`` (its length
        about 1 when the model holds) and where the steps so far span the plane."""
        a, m = self.normal, self.moment
        det = a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]
        trace = a[..., 0, 0] + a[..., 1, 1]
        solved = det > 1e-3 * trace * trace + 1e-300
        safe = np.where(solved, det, 1.0)
        b = np.stack(
            [
                a[..., 1, 1] * m[..., 0] - a[..., 0, 1] * m[..., 1],
                a[..., 0, 0] * m[..., 1] - a[..., 1, 0] * m[..., 0],
            ],
            axis=-1,
        )
        return b / safe[..., None], solved

    def act(self, obs, rng, positions=None):
        obs = np.asarray(obs, dtype=np.float64)
        nearest = nearest_visible_range(obs)
        step = frame_radius(obs)
        if self.last is not None:
            change = nearest - self.last
            seen = np.isfinite(change)
            u, s = self.heading, self.step[..., None]
            outer = (s * s)[..., None] * u[..., :, None] * u[..., None, :]
            self.normal = self.forget * self.normal + np.where(seen[..., None, None], outer, 0.0)
            moment = -s * np.where(seen, change, 0.0)[..., None] * u
            self.moment = self.forget * self.moment + moment
        b, solved = self.bearing()
        away = _unit(-b)
        self.turn = -self.turn
        c, s = np.cos(self.turn * self.dither), np.sin(self.turn * self.dither)
        turned = np.stack(
            [c * away[..., 0] - s * away[..., 1], s * away[..., 0] + c * away[..., 1]], axis=-1
        )
        use = solved & (np.abs(away).sum(axis=-1) > 0)
        heading = np.where(use[..., None], turned, random_directions(rng, *self.shape))
        self.heading, self.step, self.last = heading, step, nearest
        return heading.copy()


def rules(visibility: float, forget: float, dither_deg: float) -> list[Policy]:
    """The rules this compares, privileged first."""
    return [
        AwayFromNearest(visibility),
        *(AwayFromHops(visibility, k) for k in (1, 2, 3, 4)),
        Tumble(),
        NearestTumble(),
        NearestBearing(forget, np.deg2rad(dither_deg)),
        Probe(),
    ]


def compare(config: StudyConfig, forget: float = 0.3, dither_deg: float = 45.0) -> list[dict]:
    """One row per rule: median, paired difference to random and gap closed, with intervals;
    ``random`` and ``centroid`` run once, on the same starts as every rule."""
    group = config.groups[0]
    policies = [RandomDirection(), Centroid(), *rules(config.visibility, forget, dither_deg)]
    studies = {p.name: run_topology_study(config, progress=False, policy=p) for p in policies}
    table = compare_policies(studies, config.groups)
    cells, gaps = table["policies"][group], table["gap_closed"][group]
    return [
        {
            "rule": p.name,
            "privileged": p.privileged,
            "median": cells[p.name]["median"],
            "random_median": cells["random"]["median"],
            "median_difference": cells[p.name]["median_difference"],
            "difference_ci95": cells[p.name]["difference_ci95"],
            "gap_closed": gaps[p.name]["fraction"],
            "gap_closed_ci95": gaps[p.name]["ci95"],
        }
        for p in policies[2:]
    ]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-agents", type=int, default=10)
    parser.add_argument("--group", default="sparse")
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=31415927)
    parser.add_argument("--forget", type=float, default=0.3)
    parser.add_argument("--dither", type=float, default=45.0, help="degrees")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    config = StudyConfig(
        n_agents=args.n_agents,
        runs=args.runs,
        rounds=args.rounds,
        groups=(args.group,),
        seed=args.seed,
    )
    rows = compare(config, args.forget, args.dither)
    print(
        f"N = {args.n_agents} {args.group}, {args.runs} runs of {args.rounds} rounds, seed "
        f"{args.seed}; random's median {rows[0]['random_median']:.3f}"
    )
    print("| rule | reads | median | paired difference to random | gap closed |")
    print("|---|---|---|---|---|")
    for r in rows:
        lo, hi = r["difference_ci95"]
        glo, ghi = r["gap_closed_ci95"]
        reads = "positions" if r["privileged"] else "ranges"
        print(
            f"| `{r['rule']}` | {reads} | {r['median']:.3f} | {r['median_difference']:+.3f} "
            f"[{lo:+.3f}, {hi:+.3f}] | {r['gap_closed']:.0%} [{glo:.0%}, {ghi:.0%}] |"
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bearing_ceiling.json").write_text(
        json.dumps({"options": vars(args), "rules": rows}, indent=2)
    )
    print(f"wrote {out / 'bearing_ceiling.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
