"""The view backends (``swarm_env.sim.backend``): chosen once, the same bits either way, and
nobody outside them and the view classes asks which one is in use."""

import pathlib
import re

import numpy as np
import pytest

from swarm_env.engine import Engine
from swarm_env.options import EnvOptions
from swarm_env.sim import core, kernels
from swarm_env.sim.backend import DenseBackend, GridBackend, choose_backend
from swarm_env.sim.band import DEFAULT_BAND
from swarm_env.task.topologies import Geometric

ROOT = pathlib.Path(__file__).resolve().parents[3]


def test_the_grid_from_the_crossover_under_the_exact_shield_all_pairs_otherwise():
    n = core.GRID_MIN_AGENTS[2]
    assert choose_backend(n - 1, 2, 1.0, DEFAULT_BAND).name == "dense"
    assert choose_backend(n, 2, 1.0, DEFAULT_BAND).name == "grid"
    assert choose_backend(n, 2, 1.0, DEFAULT_BAND, exact=False).name == "dense"
    assert Engine(EnvOptions(n_agents=n)).backend.name == "grid"
    assert Engine(EnvOptions(n_agents=n, range_noise=0.01)).backend.name == "dense"


def starts(n=200, seed=1):
    return Geometric().sample(np.random.default_rng(seed), 3, n)


def test_both_views_offer_the_same_pairs_and_sums():
    pos = starts()
    dense, lists = core.range_view(pos, 1.0), core.sparse_range_view(pos, 1.0)
    for b in range(pos.shape[0]):
        for got, want in zip(lists.edge_list(b), dense.edge_list(b), strict=True):
            assert np.array_equal(got, want)
    np.testing.assert_allclose(lists.range_sums(), dense.range_sums(), rtol=1e-14)
    picked = [v.apply(lambda _: "all pairs", lambda _: "lists") for v in (dense, lists)]
    assert picked == ["all pairs", "lists"]


def run_round(backend, pos, req, observe):
    view = backend.view(pos)
    out = core.StepResult.empty(np.empty_like(pos))
    diameter = np.zeros(pos.shape[0])
    active = np.ones(pos.shape[0], dtype=bool)
    held = backend.shielded_round(
        view, pos, req, active, kernels.shield.EVERYONE, observe, out, diameter
    )
    return out, held, diameter


@pytest.mark.parametrize("observe", [False, True])
def test_the_backends_shielded_rounds_agree_bit_for_bit(observe):
    pos = starts()
    req = np.random.default_rng(2).uniform(-1, 1, pos.shape)
    n, dim = pos.shape[1:]
    dense = run_round(DenseBackend(n, dim, 1.0, DEFAULT_BAND), pos, req, observe)
    grid = run_round(GridBackend(n, dim, 1.0, DEFAULT_BAND), pos, req, observe)
    for field in (
        "positions",
        "radius",
        "farthest",
        "farthest_next",
        "edges_lost",
        "edges_gained",
        "reverted",
        "absorbing",
    ):
        assert np.array_equal(getattr(dense[0], field), getattr(grid[0], field)), field
    for field in ("n_neighbors", "farthest", "radius"):
        assert np.array_equal(getattr(dense[1], field), getattr(grid[1], field)), field
    assert np.array_equal(dense[2], grid[2])
    if observe:
        assert (dense[2] > 0).all()


def test_the_backends_start_statistics_agree():
    pos = starts()
    n, dim = pos.shape[1:]
    stats = []
    for cls in (DenseBackend, GridBackend):
        backend = cls(n, dim, 1.0, DEFAULT_BAND)
        stats.append(backend.start_stats(pos, backend.view(pos)))
    for got, want in zip(*stats, strict=True):
        assert np.array_equal(got, want)


def test_the_pairs_estimate_is_quadratic_for_all_pairs_and_linear_for_lists():
    dense = DenseBackend(1000, 2, 1.0, DEFAULT_BAND)
    grid = GridBackend(1000, 2, 1.0, DEFAULT_BAND)
    assert dense.pair_bytes(16.0) == 2 * 9 * 1000 * 1000
    assert grid.pair_bytes(16.0) == 2 * 16 * 1000 * 16.0


def test_nobody_outside_the_backend_asks_which_view_it_has():
    asks = re.compile(r"isinstance\([^)]*(SparseView|RangeView)|\.large\b|\buses_grid\(")
    # The simulator's own functions pick their layout from the positions' shape; the options
    # cap a large swarm's default max_neighbors and size their own estimate by n (the options'
    # module, not a path taken).
    allowed = {"swarm_env/options.py"}
    found = []
    for folder in ("swarm_env", "baselines", "training"):
        for path in (ROOT / folder).rglob("*.py"):
            rel = path.relative_to(ROOT).as_posix()
            if rel.startswith("swarm_env/sim/") or rel in allowed:
                continue
            for k, line in enumerate(path.read_text().splitlines(), 1):
                if asks.search(line) and "args.large" not in line:
                    found.append(f"{rel}:{k}: {line.strip()}")
    assert not found, "\n".join(found)
