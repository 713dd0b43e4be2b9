"""The metrics' large-swarm path (neighbour lists from the grid, the pruned widest pair) gives
the all-pairs path's values bit for bit, and needs no n x n array."""

import numpy as np
import pytest

from swarm_env.sim import core, metrics
from swarm_env.sim.band import ToleranceBand
from swarm_env.task.topologies import Geometric, Lattice, get_topology
from tests.conftest import random_tree_configuration

METRICS = (
    "normalized_diameter",
    "edge_count",
    "edge_density",
    "n_components",
    "hop_diameter",
    "boundary_edges",
)


def dense_and_grid(monkeypatch, name, pos, vis, *args):
    """The metric by each path: the grid's threshold moved below and above ``n``."""
    n, dim = pos.shape[1], pos.shape[2]
    out = []
    for threshold in (n + 1, 2):  # all pairs, then the grid
        monkeypatch.setitem(core.GRID_MIN_AGENTS, dim, threshold)
        out.append(getattr(metrics, name)(pos, vis, *args))
    return out


def configurations(rng, dim):
    vis = 1.7
    yield random_tree_configuration(rng, 3, 40, dim, vis, reach=0.999), vis
    yield get_topology("sparse").sample(rng, 3, 30, dim, vis), vis
    yield Geometric().sample(rng, 2, 300, dim, vis), vis
    yield Lattice(spacing=0.999).sample(rng, 2, 200, dim, vis), vis
    yield get_topology("path").sample(rng, 2, 50, dim, vis), vis
    two = rng.uniform(-1, 1, (2, 60, dim))  # two far-apart pieces: disconnected
    two[:, 30:] += 40.0
    yield two, 1.0


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", METRICS)
def test_every_metric_is_the_same_on_both_paths(monkeypatch, name, dim, rng):
    for pos, vis in configurations(rng, dim):
        dense, grid = dense_and_grid(monkeypatch, name, pos, vis)
        assert np.array_equal(np.asarray(dense).view(np.uint8), np.asarray(grid).view(np.uint8)), (
            name,
            dense,
            grid,
        )


@pytest.mark.parametrize("dim", [2, 3])
def test_boundary_edges_and_the_tree_agree_with_the_band_switched_off(monkeypatch, dim, rng):
    band = ToleranceBand(0.0, 0.0)
    pos = Lattice(spacing=0.999).sample(rng, 1, 150, dim)
    assert np.array_equal(*dense_and_grid(monkeypatch, "boundary_edges", pos, 1.0, band))
    for pos, vis in configurations(rng, dim):
        if (metrics.n_components(pos, vis) == 1).all():
            assert np.array_equal(*dense_and_grid(monkeypatch, "spanning_tree", pos, vis))


def test_the_widest_pair_is_the_all_pairs_maximum_on_hard_shapes(rng):
    from swarm_env.sim import kernels

    angle = rng.uniform(0, 2 * np.pi, (4, 400))
    shapes = [
        rng.uniform(-1, 1, (4, 500, 2)),  # a square: many near-ties at the corners
        np.stack([np.cos(angle), np.sin(angle)], axis=-1),  # a circle: every pair nearly ties
        np.zeros((2, 50, 3)),  # every agent at one point
        rng.standard_normal((3, 300, 3)) * [5.0, 0.01, 0.01],  # a needle
    ]
    for pos in shapes:
        got = np.empty(pos.shape[0])
        kernels.geometry.widest_pair(np.ascontiguousarray(pos), got)
        expect = (((pos[:, :, None] - pos[:, None]) ** 2).sum(-1)).max(axis=(1, 2))
        sq = np.empty_like(pos[:, :, :1].repeat(pos.shape[1], 2))
        kernels.geometry.pairwise_sq_ranges(np.ascontiguousarray(pos), sq)
        assert np.array_equal(got, sq.max(axis=(1, 2)))
        np.testing.assert_allclose(got, expect, rtol=1e-12, atol=0)


def test_a_large_swarm_needs_no_n_by_n_array():
    import tracemalloc

    pos = Geometric().sample(np.random.default_rng(0), 1, 20_000)
    metrics.n_components(pos, 1.0)  # compile outside the measurement
    tracemalloc.start()
    for name in ("normalized_diameter", "edge_count", "n_components", "boundary_edges"):
        getattr(metrics, name)(pos, 1.0)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 50 * 2**20, peak  # an n x n float64 array would be 3.2 GB


def _every_source_hop_diameter(lists, b):
    """The hop diameter of swarm ``b`` by a search from every agent (-1 if disconnected)."""
    from swarm_env.sim.kernels import graph

    n = lists.n_neighbors.shape[1]
    hops, parent, queue = (np.empty(n, dtype=np.int64) for _ in range(3))
    best = 0
    for source in range(n):
        best = max(
            best, graph.csr_bfs(lists.indptr, lists.neighbors, b, source, hops, parent, queue)
        )
        if (hops < 0).any():
            return -1
    return best


@pytest.mark.parametrize("dim", [2, 3])
def test_the_hop_diameter_is_exact_whatever_agent_it_starts_from(dim, rng):
    """iFUB's bound holds from any centre: the centroid's guess, the worst agent or a random one
    give the every-source diameter on crowded, sparse, geometric, path and broken swarms."""
    from swarm_env.sim.kernels import graph

    for pos, vis in configurations(rng, dim):
        lists = core.sparse_range_view(pos, vis)
        n = pos.shape[1]
        scratch = [np.empty(n, dtype=np.int64) for _ in range(4)]
        for b in range(pos.shape[0]):
            exact = _every_source_hop_diameter(lists, b)
            for centre in (0, n - 1, int(rng.integers(n))):
                found = graph.csr_hop_diameter(lists.indptr, lists.neighbors, b, centre, *scratch)
                assert found == exact, (b, centre, found, exact)
    crowded = rng.uniform(-2.0, 2.0, (2, 400, dim))  # mean degree in the hundreds, diameter ~4
    lists = core.sparse_range_view(crowded, 1.0)
    expected = [_every_source_hop_diameter(lists, b) for b in range(2)]
    assert list(metrics._csr_hop_diameter(lists, crowded)) == expected
