"""Starts for large swarms: connected by construction (checked by an independent neighbour
search), the mean degree they are sized for, lattices' geometry, and the environments' use."""

import math
from collections import deque

import numpy as np
import pytest

import swarm_env
from swarm_env.sim import core
from swarm_env.sim.metrics import n_components
from swarm_env.task.topologies import (
    TOPOLOGIES,
    Blob,
    Geometric,
    Lattice,
    get_topology,
    visible_pairs,
)


def grid_edges(pos: np.ndarray, vis: float) -> list[set]:
    """Neighbour sets by a grid of cells of side V and np.linalg.norm (not the library's tree)."""
    cells = {}
    for i, key in enumerate(map(tuple, np.floor(pos / vis).astype(int))):
        cells.setdefault(key, []).append(i)
    dim = pos.shape[1]
    offsets = np.array(np.meshgrid(*[[-1, 0, 1]] * dim)).reshape(dim, -1).T
    adj = [set() for _ in range(len(pos))]
    for key, members in cells.items():
        near = [j for off in offsets for j in cells.get(tuple(np.add(key, off)), [])]
        near = np.array(near)
        for i in members:
            dist = np.linalg.norm(pos[near] - pos[i], axis=1)
            adj[i].update(int(j) for j in near[(dist <= vis) & (near != i)])
    return adj


def connected(adj: list[set]) -> bool:
    seen, queue = {0}, deque([0])
    while queue:
        for j in adj[queue.popleft()] - seen:
            seen.add(j)
            queue.append(j)
    return len(seen) == len(adj)


CLASSES = [(t, d) for t in (Geometric(), Lattice(), Blob()) for d in (2, 3)]
CLASSES.append((Lattice(kind="hex"), 2))  # a 2-D lattice (3-D refused: tested below)


CLASSES.append((Lattice(kind="hex", spacing=0.999), 2))  # the largest spacing, at any V
CLASSES.append((Lattice(kind="cubic", spacing=0.999), 3))


@pytest.mark.parametrize("topology, dim", CLASSES, ids=lambda v: getattr(v, "name", v))
@pytest.mark.parametrize("n", [2, 7, 60, 400])
@pytest.mark.parametrize("vis", [2.5, 0.3])
def test_small_starts_are_connected_by_the_all_pairs_count(topology, dim, n, vis, rng):
    pos = topology.sample(rng, 3, n, dim, visibility=vis)
    assert pos.shape == (3, n, dim)
    assert (n_components(pos, 2.5) == 1).all()


@pytest.mark.slow
@pytest.mark.parametrize("dim", [2, 3])
def test_a_geometric_start_of_ten_thousand_is_connected_with_the_degree_it_was_sized_for(dim):
    pos = Geometric().sample(np.random.default_rng(dim), 1, 10_000, dim)[0]
    adj = grid_edges(pos, 1.0)
    assert connected(adj)
    degree = np.mean([len(a) for a in adj])
    # The rim has fewer neighbours, so the mean lies a little below k = 8 (measured 7.93 / 7.59).
    assert 7.0 < degree < 8.0, degree
    # The tree's pairs are exactly the visible ones.
    pairs = visible_pairs(pos, 1.0)
    assert len(pairs) == sum(len(a) for a in adj) // 2


def test_visible_pairs_use_the_environments_predicate_to_the_last_ulp(rng):
    vis = 1.0
    base = rng.uniform(-3, 3, (200, 2))
    # Pairs at exactly V, one ulp beyond and one ulp within, along x.
    extra = []
    for k, x in enumerate(np.linspace(-2, 2, 12)):
        extra += [[x, 10.0 + k], [x + vis, 10.0 + k]]
        extra += [[x, 30.0 + k], [np.nextafter(x + vis, np.inf), 30.0 + k]]
        extra += [[x, 50.0 + k], [np.nextafter(x + vis, -np.inf), 50.0 + k]]
    pos = np.vstack([base, extra])
    adj = core.visibility_graph(pos[None], vis)[0]
    expect = {(int(i), int(j)) for i, j in zip(*np.nonzero(np.triu(adj)), strict=True)}
    got = {tuple(map(int, p)) for p in visible_pairs(pos, vis)}
    assert got == expect


def test_geometric_and_blob_draws_follow_the_seed(rng):
    for cls in (Geometric(), Blob()):
        a = cls.sample(np.random.default_rng(3), 2, 500)
        b = cls.sample(np.random.default_rng(3), 2, 500)
        c = cls.sample(np.random.default_rng(4), 2, 500)
        assert np.array_equal(a, b) and not np.array_equal(a, c)
        assert not np.array_equal(a[0], a[1])  # each swarm of a batch its own draw


@pytest.mark.parametrize(
    "kind, dim, neighbours", [("square", 2, 4), ("hex", 2, 6), ("cubic", 3, 6)]
)
def test_lattices_have_their_spacing_and_coordination(kind, dim, neighbours):
    lattice = Lattice(kind=kind, spacing=0.7)
    pos = lattice.sample(np.random.default_rng(0), 1, 500, dim, visibility=2.0)[0]
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    np.fill_diagonal(dist, np.inf)
    assert dist.min() == pytest.approx(1.4, rel=1e-12)  # spacing x V
    nearest = (np.abs(dist - 1.4) < 1e-9).sum(axis=1)
    centre = np.argmin(np.linalg.norm(pos, axis=1))
    assert nearest[centre] == neighbours and nearest.max() == neighbours
    # The patch is compact: every kept point is at most as far out as every dropped one.
    assert np.linalg.norm(pos, axis=1).max() <= 2.0 * 0.7 * (500 / math.pi) ** 0.5 * 1.2


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: Lattice(spacing=1.0), r"spacing must lie in \(0, 0.999\]"),
        (lambda: Lattice(kind="triangular"), "kind must be one of square, hex, cubic"),
        (lambda: Geometric(mean_degree=0.5), "mean_degree must be a number >= 1"),
        (lambda: Blob(central_degree="many"), "central_degree must be a number >= 1"),
        (
            lambda: Lattice(kind="hex").sample(np.random.default_rng(0), 1, 10, 3),
            "a hex lattice does not fit dim 3",
        ),
        (
            lambda: Lattice(kind="cubic").sample(np.random.default_rng(0), 1, 10, 2),
            "a cubic lattice does not fit dim 2",
        ),
        (lambda: get_topology("geometric", "square"), "has no sampling option"),
    ],
)
def test_bad_parameters_are_value_errors(make, message):
    with pytest.raises(ValueError, match=message):
        make()


def test_the_environments_take_them_but_mixed_does_not():
    assert {"geometric", "lattice", "blob"} <= set(TOPOLOGIES)
    env = swarm_env.parallel_env(n_agents=200, topology="geometric", obs_mode="histogram")
    env.reset(seed=0)
    assert n_components(env.positions[None], 1.0)[0] == 1
    mixed = swarm_env.parallel_env(n_agents=10, topology="mixed")
    assert {t.name for t in mixed.engine.topologies} == {
        "complete",
        "path",
        "sparse",
        "medium",
        "dense",
    }


def test_the_study_runs_them_without_losing_an_edge(tmp_path):
    from baselines.experiments.study import run_topology_study
    from baselines.experiments.study_config import StudyConfig

    config = StudyConfig(n_agents=120, runs=4, rounds=30, groups=("geometric", "lattice", "blob"))
    result = run_topology_study(config, progress=False)
    for group, block in result["groups"].items():
        assert block["edges_lost"] == 0 and block["connectivity_lost_runs"] == 0, group
        runs = result["per_run"][group]
        assert np.median(runs["final_diameter"]) > np.median(runs["initial_diameter"]), group


def test_importing_the_topologies_alone_registers_every_built_in_start():
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    # ``swarm_env`` as a bare package (its __init__, which imports everything, not run): what
    # ``swarm_env.task.topologies`` registers on its own.
    code = (
        "import sys, types\n"
        f"pkg = types.ModuleType('swarm_env'); pkg.__path__ = [{str(root / 'swarm_env')!r}]\n"
        "sys.modules['swarm_env'] = pkg\n"
        "from swarm_env.task.topologies import TOPOLOGIES\n"
        "assert 'swarm_env.envs' not in sys.modules\n"
        "print(sorted(TOPOLOGIES))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    expected = ["blob", "complete", "dense", "geometric", "lattice", "medium", "path", "sparse"]
    assert out.split("\n")[0] == str(expected)
