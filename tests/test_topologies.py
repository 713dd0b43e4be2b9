"""Initial configurations meet their definitions; metrics on known graphs."""

import numpy as np
import pytest
from conftest import independent_edges

from swarm_env import metrics
from swarm_env.topologies import (
    TOPOLOGIES,
    RandomConnected,
    custom_positions,
    get_topology,
    initial_positions,
)


@pytest.mark.parametrize("dim", [2, 3])
def test_complete_every_pair_visible(dim, rng):
    pos = initial_positions("complete", rng, 100, 12, dim, 50.0)
    assert independent_edges(pos, 50.0)[:, ~np.eye(12, dtype=bool)].all()
    assert (np.linalg.norm(pos, axis=-1) <= 10.0).all()


@pytest.mark.parametrize("n", [2, 5, 20])
def test_path_has_exactly_the_consecutive_edges(n, rng):
    pos = initial_positions("path", rng, 3, n, 2, 50.0)
    expected = np.zeros((n, n), dtype=bool)
    idx = np.arange(n - 1)
    expected[idx, idx + 1] = expected[idx + 1, idx] = True
    assert (independent_edges(pos, 50.0) == expected).all()
    assert np.allclose(np.diff(pos[0, :, 0]), 45.0)
    assert (metrics.hop_diameter(pos, 50.0) == n - 1).all()


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("name", ["sparse", "medium", "dense"])
@pytest.mark.parametrize("n", [10, 20])
def test_random_classes_connected_and_inside_window(name, n, dim, rng):
    topo = TOPOLOGIES[name]
    pos = initial_positions(name, rng, 60, n, dim, 50.0)
    assert pos.shape == (60, n, dim)
    adj = independent_edges(pos, 50.0)
    density = adj.sum(axis=(1, 2)) / 2 / (n * (n - 1) / 2)
    lo, hi = topo.density
    assert ((density >= lo) & (density <= hi)).all()
    assert (metrics.n_components(pos, 50.0) == 1).all()
    assert (np.linalg.norm(pos, axis=-1) <= topo.radius * 50.0 * (1 + 1e-12)).all()


@pytest.mark.parametrize("name", list(TOPOLOGIES))
def test_determinism_under_a_seed(name):
    a = initial_positions(name, np.random.default_rng(7), 20, 10)
    b = initial_positions(name, np.random.default_rng(7), 20, 10)
    assert np.array_equal(a, b)
    if name != "path":
        c = initial_positions(name, np.random.default_rng(8), 20, 10)
        assert not np.array_equal(a, c)


def test_impossible_class_is_a_clear_error(rng):
    with pytest.raises(ValueError, match="'sparse' needs n_agents >= 6"):
        initial_positions("sparse", rng, 1, 5)
    with pytest.raises(ValueError, match="unknown topology 'ring'"):
        get_topology("ring")


def test_rejection_sampling_gives_up_with_rate(rng):
    hopeless = RandomConnected("hopeless", radius=20.0, density=(0.9, 0.95), max_candidates=5000)
    with pytest.raises(RuntimeError, match=r"'hopeless'.*acceptance rate 0\.00e\+00"):
        hopeless.sample(rng, 10, 10)


def test_custom_positions_validated():
    ok = custom_positions(np.array([[0.0, 0.0], [0.9, 0.0], [1.8, 0.0]]), 1.0)
    assert ok.shape == (1, 3, 2)
    with pytest.raises(ValueError, match="not connected"):
        custom_positions(np.array([[0.0, 0.0], [1.1, 0.0]]), 1.0)
    with pytest.raises(ValueError, match="finite"):
        custom_positions(np.array([[0.0, 0.0], [np.nan, 0.0]]), 1.0)
    with pytest.raises(ValueError, match="shape"):
        custom_positions(np.zeros(4), 1.0)
    with pytest.raises(ValueError, match="n >= 2"):
        custom_positions(np.zeros((1, 2)), 1.0)


def test_spanning_tree_is_bfs_tree_of_visible_edges(rng):
    pos = initial_positions("sparse", rng, 50, 12)
    tree = metrics.spanning_tree(pos, 1.0)
    adj = independent_edges(pos, 1.0)
    rows = np.arange(50)[:, None]
    assert adj[rows, tree[..., 0], tree[..., 1]].all()  # tree edges are visibility edges
    assert (tree[..., 1] == np.arange(1, 12)).all()
    # n - 1 edges on n vertices reaching every vertex: a spanning tree.
    tree_adj = np.zeros_like(adj)
    tree_adj[rows, tree[..., 0], tree[..., 1]] = True
    tree_adj |= tree_adj.transpose(0, 2, 1)
    from swarm_env import _kernels

    comps = np.empty(50, dtype=np.int64)
    _kernels.components(tree_adj, comps)
    assert (comps == 1).all()
    # BFS: the tree's hop depth equals the graph's hop distance from agent 0.
    hops = np.empty((50, 12), dtype=np.int64)
    _kernels.bfs_hops(adj, 0, hops)
    depth = np.zeros((50, 12), dtype=np.int64)
    for _ in range(12):
        depth[:, 1:] = depth[rows, tree[..., 0]] + 1
    assert np.array_equal(depth, hops)
    assert np.allclose(metrics.tree_stretch(pos, pos, tree), 1.0)
    with pytest.raises(ValueError, match="not connected"):
        metrics.spanning_tree(np.array([[[0.0, 0.0], [2.0, 0.0]]]), 1.0)


def test_metrics_on_a_known_configuration():
    # A unit square of side 0.8 plus a far agent: V = 1.
    pos = np.array([[[0, 0], [0.8, 0], [0.8, 0.8], [0, 0.8], [3, 0]]], dtype=float)
    assert metrics.edge_count(pos, 1.0)[0] == 4
    assert metrics.edge_density(pos, 1.0)[0] == pytest.approx(4 / 10)
    assert metrics.n_components(pos, 1.0)[0] == 2
    assert metrics.hop_diameter(pos, 1.0)[0] == -1
    assert metrics.normalized_diameter(pos, 2.0)[0] == pytest.approx(np.hypot(3, 0.8) / 2)
    assert metrics.hop_diameter(pos[:, :4], 1.0)[0] == 2
