"""Initial configurations meet their definitions; metrics on known graphs."""

import copy
import dataclasses
import math

import numpy as np
import pytest

from swarm_env.sim import metrics
from swarm_env.task.topologies import (
    SAMPLINGS,
    TOPOLOGIES,
    Complete,
    RandomConnected,
    Topology,
    custom_positions,
    get_topology,
    initial_positions,
    with_sampling,
)
from swarm_env.task.topologies.base import _candidates
from tests.conftest import independent_edges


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
    topo = get_topology(name)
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
    if name not in ("path", "lattice"):  # the two that draw nothing
        c = initial_positions(name, np.random.default_rng(8), 20, 10)
        assert not np.array_equal(a, c)


# Drawn with rng 2024 (3 swarms of 10 in 2-D, V = 1) by the code before the sampling option
# existed: swarm 2's agent 9 and swarm 0's agent 0.
_DISK_BEFORE = {
    "complete": (
        [0.06845712875339004, -0.024055917158116846],
        [0.06745359364944212, 0.1076470498786646],
    ),
    "sparse": (
        [-1.307215891807052, 0.027872577816702205],
        [-0.4562764679986175, -0.6939111747578378],
    ),
    "medium": ([0.9102996901678785, -0.31988040302747156], [0.382100511334972, 0.6097820824210329]),
    "dense": ([0.24178462114241464, 0.2306262535501987], [0.2667333136508319, -0.437312046838363]),
}


@pytest.mark.parametrize("name", list(_DISK_BEFORE))
def test_disk_sampling_is_the_default_unchanged(name):
    """The named classes sample in the disk by default, draw what they drew before the option
    existed, and ``with_sampling(.., "disk")`` is the very same object."""
    topo = get_topology(name)
    assert topo.sampling == "disk"
    assert with_sampling(name, "disk") is topo
    assert get_topology(name, "disk") is topo and get_topology(topo) is topo
    pos = topo.sample(np.random.default_rng(2024), 3, 10, 2, 1.0)
    last, first = _DISK_BEFORE[name]
    np.testing.assert_allclose(pos[2, 9], last, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pos[0, 0], first, rtol=0, atol=1e-12)
    explicit = dataclasses.replace(topo, sampling="disk")
    assert np.array_equal(
        explicit.sample(np.random.default_rng(5), 4, 10, 3, 2.0),
        topo.sample(np.random.default_rng(5), 4, 10, 3, 2.0),
    )


@pytest.mark.parametrize(
    ("name", "n", "dim"),
    [(g, n, 2) for g in ("sparse", "medium", "dense") for n in (10, 20)]
    + [("medium", 10, 3), ("dense", 10, 3)],
)
def test_square_sampling_keeps_the_classes(name, n, dim, rng):
    """Every accepted square start is connected, has its density in the class window and lies
    in the square (cube) of half-side R; the square is not the disk: some agent lies outside
    the inscribed disk (ball)."""
    topo = get_topology(name, "square")
    assert (topo.name, topo.sampling, topo.radius) == (name, "square", get_topology(name).radius)
    pos = topo.sample(rng, 60, n, dim, 50.0)
    assert pos.shape == (60, n, dim)
    density = independent_edges(pos, 50.0).sum(axis=(1, 2)) / 2 / (n * (n - 1) / 2)
    lo, hi = topo.density
    assert ((density >= lo) & (density <= hi)).all()
    assert (metrics.n_components(pos, 50.0) == 1).all()
    assert (np.abs(pos) <= topo.radius * 50.0).all()
    assert (np.linalg.norm(pos, axis=-1) > topo.radius * 50.0).any()


@pytest.mark.parametrize("dim", [2, 3])
def test_square_candidates_are_uniform_in_the_square(dim):
    """Candidates of the square (cube) of half-side h: per coordinate mean 0 and variance
    h^2 / 3, and a share 1 - pi/4 (2-D) or 1 - pi/6 (3-D) outside the inscribed disk (ball),
    each within 4 standard errors (K points: SE of the mean h / sqrt(3K), of the variance
    h^2 sqrt(4/45) / sqrt(K), of the share sqrt(p (1 - p) / K)). Drawn through classes whose
    every candidate is accepted: ``complete`` (all pairs visible) and a random-connected class
    whose square has a diagonal below V and whose window is [0, 1]."""
    half = 0.3
    for topo in (
        Complete(radius=half, sampling="square"),
        RandomConnected("all", half, (0.0, 1.0), sampling="square"),
    ):
        pos = topo.sample(np.random.default_rng(99), 4000, 10, dim, 2.0) / 2.0  # units of V
        k = pos.shape[0] * pos.shape[1]
        flat = pos.reshape(k, dim)
        assert np.abs(flat).max() <= half
        se_mean = half / math.sqrt(3.0 * k)
        se_var = half**2 * math.sqrt(4.0 / 45.0) / math.sqrt(k)
        assert (np.abs(flat.mean(axis=0)) < 4.0 * se_mean).all()
        assert (np.abs((flat**2).mean(axis=0) - half**2 / 3.0) < 4.0 * se_var).all()
        p = 1.0 - (math.pi / 4.0 if dim == 2 else math.pi / 6.0)
        outside = np.mean(np.linalg.norm(flat, axis=1) > half)
        assert abs(outside - p) < 4.0 * math.sqrt(p * (1.0 - p) / k)


def test_complete_square_stays_complete(rng):
    for dim in (2, 3):
        pos = get_topology("complete", "square").sample(rng, 200, 12, dim, 50.0)
        assert independent_edges(pos, 50.0)[:, ~np.eye(12, dtype=bool)].all()
        assert (np.abs(pos) <= 10.0).all() and (np.linalg.norm(pos, axis=-1) > 10.0).any()


def test_path_ignores_the_sampling(rng):
    path = get_topology("path")
    assert with_sampling("path", "square") is path and with_sampling(path, "disk") is path
    with pytest.raises(ValueError, match="sampling must be one of disk, square"):
        with_sampling("path", "hexagon")


def test_square_and_back(rng):
    square = with_sampling("sparse", "square")
    assert square != get_topology("sparse") and with_sampling(square, "square") is square
    assert with_sampling(square, "disk") == get_topology("sparse")
    a = square.sample(np.random.default_rng(3), 5, 10)
    assert not np.array_equal(a, get_topology("sparse").sample(np.random.default_rng(3), 5, 10))
    assert np.array_equal(a, square.sample(np.random.default_rng(3), 5, 10))


def test_bad_sampling_is_a_clear_error():
    assert SAMPLINGS == ("disk", "square")
    msg = r"sampling must be one of disk, square, got "
    with pytest.raises(ValueError, match=msg + "'circle'"):
        with_sampling("sparse", "circle")
    with pytest.raises(ValueError, match=msg + "'Square'"):
        RandomConnected("x", 1.0, (0.1, 0.9), sampling="Square")
    with pytest.raises(ValueError, match=msg + "1"):
        get_topology("sparse", sampling=1)
    with pytest.raises(ValueError, match=msg + "None"):
        Complete(sampling=None)
    with pytest.raises(ValueError, match="unknown topology 'ring'"):
        with_sampling("ring", "square")

    @dataclasses.dataclass(frozen=True)
    class Ring(Topology):
        name: str = "ring"

    assert with_sampling(Ring(), "disk") == Ring()
    with pytest.raises(ValueError, match=r"'ring' \(Ring\) has no sampling option"):
        with_sampling(Ring(), "square")


def test_square_rejection_names_the_sampling(rng):
    """In 3-D the cube of the sparse class rarely gives a connected start (rate below 2.5e-5 at
    N = 10, module docstring): it gives up naming the class and its sampling."""
    hopeless = dataclasses.replace(get_topology("sparse", "square"), max_candidates=2000)
    with pytest.raises(RuntimeError, match=r"'sparse' \(square sampling\): only \d+ of 5"):
        hopeless.sample(rng, 5, 10, 3)


def test_impossible_class_is_a_clear_error(rng):
    with pytest.raises(ValueError, match="'sparse' needs n_agents >= 6"):
        initial_positions("sparse", rng, 1, 5)
    with pytest.raises(ValueError, match="unknown topology 'ring'"):
        get_topology("ring")


def test_rejection_sampling_gives_up_with_rate(rng):
    hopeless = RandomConnected("hopeless", radius=20.0, density=(0.9, 0.95), max_candidates=5000)
    with pytest.raises(RuntimeError, match=r"'hopeless'.*acceptance rate 0\.00e\+00"):
        hopeless.sample(rng, 10, 10)


@pytest.mark.parametrize(
    "name, sampling, n, dim",
    [
        (name, s, n, dim)
        for name in ("complete", "path", "sparse", "medium", "dense")
        for s in SAMPLINGS
        for n, dim in [(10, 2), (50, 2), (12, 3)]
        if s == "disk" or dim == 2
    ]
    + [("geometric", "disk", 10, 2)],
)
def test_sample_each_is_sample_per_generator(name, sampling, n, dim):
    # One start per generator, drawn together (the engine's resets) or one by one: the same
    # bits, and every generator left in the same state (square sampling in 2-D only: in 3-D
    # its classes accept too few candidates for a quick test; a large-swarm class for the
    # default, which calls sample per generator).
    topology = get_topology(name, sampling)
    together = [np.random.default_rng(s) for s in range(80)]
    alone = [np.random.default_rng(s) for s in range(80)]
    if name == "sparse" and (n, dim) == (10, 2):  # 5% (disk) or 1.4% (square) accepted
        # Some generators find no start in their first round and go on alone: that path too.
        probe = [copy.deepcopy(g) for g in together]
        size = topology._block_size(1, 0)
        first = topology._first_accepted(
            np.stack(
                [_candidates(g, (size, n), dim, topology.radius * 1.3, sampling) for g in probe]
            ),
            1.3,
        )
        assert (first < 0).any() and (first > 0).any()
    got = topology.sample_each(together, n, dim, 1.3)
    expect = np.stack([topology.sample(g, 1, n, dim, 1.3)[0] for g in alone])
    assert np.array_equal(got, expect)
    assert [g.random() for g in together] == [g.random() for g in alone]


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
    from swarm_env.sim import kernels

    comps = np.empty(50, dtype=np.int64)
    kernels.graph.components(tree_adj, comps)
    assert (comps == 1).all()
    # BFS: the tree's hop depth equals the graph's hop distance from agent 0.
    hops = np.empty((50, 12), dtype=np.int64)
    kernels.graph.bfs_hops(adj, 0, hops)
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


def test_the_env_option_sampling_draws_the_square_class():
    from gymnasium.utils import seeding

    import swarm_env
    from swarm_env.task.topologies import get_topology, with_sampling

    env = swarm_env.parallel_env(n_agents=8, topology="dense", sampling="square", compass=True)
    env.reset(seed=5)
    expect = with_sampling(get_topology("dense"), "square").sample(seeding.np_random(5)[0], 1, 8)
    np.testing.assert_array_equal(env.positions, expect[0])
    disk = swarm_env.parallel_env(n_agents=8, topology="dense", compass=True)
    disk.reset(seed=5)
    assert not np.array_equal(disk.positions, env.positions)
    mixed = swarm_env.parallel_env(n_agents=8, topology="mixed", sampling="square")
    assert {getattr(t, "sampling", "square") for t in mixed.engine.topologies} == {"square"}
    with pytest.raises(ValueError, match="sampling must be one of disk, square"):
        swarm_env.parallel_env(sampling="hexagonal")
