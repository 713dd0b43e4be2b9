"""The uniform-grid index (``swarm_env.sim.grid``): the same bits as the all-pairs kernels in every
output of the step and the range view, on spread, degenerate and far-apart configurations, with
and without the tolerance band; and, at N = 10^4, no edge lost by an independent count."""

import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarm_env as se
from swarm_env.run.bench import geometric_start
from swarm_env.sim import core, grid, kernels
from swarm_env.sim.band import DEFAULT_BAND, ToleranceBand
from tests.conftest import away_from_farthest, random_tree_configuration

ZERO_BAND = ToleranceBand(margin=0.0, lock=0.0)
FIELDS = (
    "positions",
    "radius",
    "farthest",
    "farthest_next",
    "edges_lost",
    "edges_gained",
    "reverted",
    "absorbing",
)


def bits(a: np.ndarray) -> np.ndarray:
    """The array's bytes as integers: equal iff equal bit for bit (0.0 and -0.0 differ)."""
    a = np.ascontiguousarray(a)
    return a.view(np.uint8) if a.dtype == np.bool_ else a.view(np.uint64)


def both_steps(pos, req, visibility=1.0, band=DEFAULT_BAND, active=None, moving=None):
    """Run the all-pairs and the grid step on the same input; assert every output equal bit for
    bit and return the outputs (a dict)."""
    batch, n = pos.shape[:2]
    active = np.ones(batch, dtype=bool) if active is None else active
    moving = kernels.shield.EVERYONE if moving is None else moving
    args = (
        pos,
        req,
        active,
        moving,
        visibility,
        core.range_sq_threshold(visibility),
        band.margin,
        band.boundary_range(visibility),
    )
    outs = []
    for _ in range(2):
        outs.append(
            {
                "positions": np.empty_like(pos),
                **{k: np.empty((batch, n)) for k in ("radius", "farthest", "farthest_next")},
                **{
                    k: np.empty(batch, dtype=np.int64)
                    for k in ("edges_lost", "edges_gained", "reverted")
                },
                "absorbing": np.empty(batch, dtype=bool),
            }
        )
        # farthest of an inactive swarm is read from farthest_next: the same input for both
        outs[-1]["farthest_next"][:] = 0.25
    kernels.shield.shielded_step(*args, *(outs[0][k] for k in FIELDS))
    grid.shielded_step(*args, grid.REACH, *(outs[1][k] for k in FIELDS))
    for k in FIELDS:
        assert np.array_equal(bits(outs[0][k]), bits(outs[1][k])), k
    return outs[1]


def grid_kind(pos, visibility=1.0):
    """``'dense'`` or ``'hashed'``: the kind of cells the grid takes for each swarm."""
    kinds = []
    for p in pos:
        g = grid._alloc(p.shape[1], p.shape[0])
        grid._build(np.ascontiguousarray(p.T), visibility * (1 + grid.SIDE_SLACK), *g)
        kinds.append("dense" if g[0][0] < 0 else "hashed")
    return kinds


def configuration(kind, rng, batch, n, dim, visibility=1.0):
    """Positions ``(batch, n, dim)`` of one of the kinds the grid must get right."""
    v = visibility
    if kind == "tree":  # connected, spread over many cells
        return random_tree_configuration(rng, batch, n, dim, v) * 0.9
    if kind == "uniform":  # mean degree about 6, not connected
        side = v * (n * np.pi / 6) ** (1 / dim) if dim == 2 else v * (n * 4.19 / 6) ** (1 / 3)
        return rng.random((batch, n, dim)) * side
    if kind == "one-cell":
        return rng.random((batch, n, dim)) * (0.5 * v)
    if kind == "lattice":  # on cell boundaries: pairs exactly V apart along the axes
        k = int(np.ceil(n ** (1 / dim)))
        axes = np.meshgrid(*[np.arange(k)] * dim, indexing="ij")
        lattice = np.stack([a.ravel() for a in axes], -1)[:n] * v
        return np.repeat(lattice[None], batch, 0) - rng.integers(0, 3, (batch, 1, dim)) * v
    if kind == "cell-edges":  # on the grid's own cell boundaries, lo + k * side
        side = v * (1 + grid.SIDE_SLACK)
        return rng.integers(-3, 4, (batch, n, dim)) * side
    if kind == "negative":
        return random_tree_configuration(rng, batch, n, dim, v) - 1234.5 * v
    if kind == "clusters":  # far apart: hashed cells
        pos = random_tree_configuration(rng, batch, n, dim, v) * 0.6
        centres = rng.uniform(-9e4, 9e4, (batch, 4, dim)) * v
        which = rng.integers(0, 4, (batch, n))
        return pos + np.take_along_axis(centres, which[..., None], 1)
    raise ValueError(kind)


KINDS = ("tree", "uniform", "one-cell", "lattice", "cell-edges", "negative", "clusters")


def requests(policy, rng, pos, visibility):
    if policy == "adversarial":
        return away_from_farthest(pos, visibility)
    if policy == "long":
        return rng.standard_normal(pos.shape) * 1e6
    if policy == "normal":
        return rng.standard_normal(pos.shape) * 0.8  # inside and outside the unit ball
    return se.random_directions(rng, *pos.shape)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("band", [DEFAULT_BAND, ZERO_BAND], ids=["band", "no-band"])
def test_grid_step_equals_all_pairs_step_bit_for_bit(kind, dim, band, rng):
    for n in (2, 3, 17, 120, 300):
        pos = configuration(kind, rng, 3, n, dim)
        for policy in ("random", "adversarial", "normal"):
            for _ in range(4):
                pos = both_steps(pos, requests(policy, rng, pos, 1.0), 1.0, band)["positions"]


def test_the_cell_kinds_are_both_exercised(rng):
    assert set(grid_kind(configuration("clusters", rng, 4, 100, 2))) == {"hashed"}
    assert set(grid_kind(configuration("clusters", rng, 4, 100, 3))) == {"hashed"}
    assert set(grid_kind(configuration("tree", rng, 4, 300, 2))) == {"dense"}
    assert set(grid_kind(configuration("one-cell", rng, 4, 300, 3))) == {"dense"}


def pairs_just_below_visibility(rng, n_pairs, dim, ulps_max=64):
    """``n_pairs`` pairs, each a few ulps below V apart and far from the others (so each is a
    separate edge), with requests straight apart: where the band matters."""
    u = rng.standard_normal((n_pairs, dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    centre = np.zeros((n_pairs, dim))
    centre[:, 0] = 3.0 * np.arange(n_pairs)
    centre += rng.uniform(-1e3, 1e3, (1, dim))
    d = 1.0 - rng.integers(1, ulps_max, n_pairs) * 2.0**-53
    pos = np.concatenate([centre - 0.5 * d[:, None] * u, centre + 0.5 * d[:, None] * u])
    req = np.concatenate([-u, u])
    return pos[None], req[None]


@pytest.mark.parametrize("dim", [2, 3])
def test_the_halving_loop_gives_the_same_bits(dim, rng):
    """Without the band rounding pushes pairs across V; the exact check halves their moves, and
    the grid's check marks and halves the same agents (reverted > 0, same bits)."""
    reverted = 0
    for _ in range(10):
        pos, req = pairs_just_below_visibility(rng, 150, dim)
        # plus a crowd around them, so the check also runs among unaffected neighbours
        crowd = configuration("tree", rng, 1, 100, dim) + pos[:, :1]
        pos = np.concatenate([pos, crowd], 1)
        req = np.concatenate([req, se.random_directions(rng, 1, 100, dim)], 1)
        out = both_steps(pos, req, 1.0, ZERO_BAND)
        assert out["edges_lost"].sum() == 0
        reverted += int(out["reverted"].sum())
    assert reverted > 20


def test_the_halving_loop_on_hashed_cells(rng):
    pos, req = pairs_just_below_visibility(rng, 120, 2)
    pos = pos.copy()
    pos[0, 60:120, 0] += 9e4  # half of the pairs far away: the box needs hashed cells
    pos[0, 180:, 0] += 9e4
    assert grid_kind(pos) == ["hashed"]
    out = both_steps(pos, req, 1.0, ZERO_BAND)
    assert out["reverted"].sum() > 0 and out["edges_lost"].sum() == 0


@pytest.mark.parametrize("dim", [2, 3])
def test_inactive_swarms_and_agents_that_stay(dim, rng):
    pos = configuration("tree", rng, 6, 150, dim)
    active = np.array([True, False, True, True, False, True])
    moving = rng.random((6, 150)) < 0.5
    for band in (DEFAULT_BAND, ZERO_BAND):
        out = both_steps(pos, away_from_farthest(pos, 1.0), 1.0, band, active, moving)
        assert np.array_equal(out["positions"][~active], pos[~active])
        assert (out["radius"][active][~moving[active]] == 0).all()


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 300),
    dim=st.sampled_from([2, 3]),
    kind=st.sampled_from(KINDS),
    visibility=st.floats(1e-3, 1e3),
    offset=st.floats(-1e4, 1e4),
    band=st.sampled_from([DEFAULT_BAND, ZERO_BAND]),
    policy=st.sampled_from(["random", "adversarial", "long", "normal"]),
)
def test_property_grid_step_equals_all_pairs(seed, n, dim, kind, visibility, offset, band, policy):
    rng = np.random.default_rng(seed)
    pos = configuration(kind, rng, 2, n, dim, visibility) + offset * visibility
    for _ in range(5):
        out = both_steps(pos, requests(policy, rng, pos, visibility), visibility, band)
        assert (out["edges_lost"] == 0).all()
        pos = out["positions"]


def assert_views_equal(pos, visibility=1.0, band=DEFAULT_BAND):
    dense = core.range_view(pos, visibility, band)
    sparse = core.sparse_range_view(pos, visibility, band)
    batch, n = pos.shape[:2]
    for k in ("n_neighbors", "farthest", "radius"):
        assert np.array_equal(bits(getattr(sparse, k)), bits(getattr(dense, k))), k
    ip = sparse.indptr
    assert ip.shape == (batch, n + 1) and ip.dtype == np.int64
    assert ip[0, 0] == 0 and ip[-1, -1] == len(sparse.neighbors) == len(sparse.ranges)
    assert np.array_equal(ip[1:, 0], ip[:-1, n])
    assert np.array_equal(np.diff(ip, axis=1), sparse.n_neighbors)
    for b in range(batch):
        for i in range(n):
            nb, r = sparse.neighbors_of(b, i)
            assert np.array_equal(nb, np.flatnonzero(dense.visible[b, i]))  # ascending
            assert np.array_equal(bits(r), bits(dense.ranges[b, i, nb]))
    return sparse


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kind", KINDS)
def test_sparse_range_view_equals_range_view(kind, dim, rng):
    for n in (2, 5, 64, 300):
        assert_views_equal(configuration(kind, rng, 3, n, dim))
    assert_views_equal(configuration(kind, rng, 2, 80, dim) * 7.0, 7.0, ZERO_BAND)


def test_sparse_range_view_of_an_edgeless_swarm(rng):
    pos = np.arange(2 * 10 * 2, dtype=float).reshape(2, 10, 2) * 10.0
    view = assert_views_equal(pos)
    assert len(view.neighbors) == 0 and (view.indptr == 0).all() and (view.farthest == 0).all()


@pytest.mark.parametrize(
    "positions",
    [np.zeros((1, 1, 2)), np.full((1, 3, 2), np.nan), np.zeros((1, 3, 4)), np.full((1, 3, 2), 2e5)],
    ids=["one-agent", "nan", "dim-4", "out-of-bound"],
)
def test_sparse_range_view_checks_its_input_as_range_view_does(positions):
    for view in (core.range_view, core.sparse_range_view):
        with pytest.raises(ValueError):
            view(positions, 1.0)


@pytest.mark.parametrize("dim", [2, 3])
def test_core_step_picks_the_grid_from_the_crossover_with_the_same_bits(dim, rng):
    """core.step: the grid path at and above GRID_MIN_AGENTS, the all-pairs one below; the
    caller cannot tell them apart."""
    m = core.GRID_MIN_AGENTS[dim]
    assert not core.uses_grid(m - 1, dim) and core.uses_grid(m, dim)
    for n in (m - 1, m, 2 * m):
        pos = configuration("tree", rng, 2, n, dim)
        req = away_from_farthest(pos, 1.0)
        out = se.step(pos, req, 1.0)
        ref = both_steps(pos, req)
        for k in FIELDS:
            assert np.array_equal(bits(getattr(out, k)), bits(ref[k])), k


def independent_pairs(pos, visibility):
    """Visible pairs ``i < j`` as ``i * n + j``, sorted, by scipy's k-d tree for candidates and
    the literal predicate ``np.linalg.norm(p_i - p_j) <= V`` on them (not the core's code)."""
    from scipy.spatial import cKDTree

    p = pos[0]
    cand = cKDTree(p).query_pairs(visibility * (1 + 1e-9), output_type="ndarray")
    keep = np.linalg.norm(p[cand[:, 0]] - p[cand[:, 1]], axis=1) <= visibility
    i, j = cand[keep].min(axis=1), cand[keep].max(axis=1)
    return np.sort(i * p.shape[0] + j), cand[keep]


def away_from_farthest_sparse(pos, pairs):
    """The adversary from a pair list: each agent's unit request straight away from its
    farthest visible neighbour (0 without one)."""
    p = pos[0]
    a = np.concatenate([pairs[:, 0], pairs[:, 1]])
    b = np.concatenate([pairs[:, 1], pairs[:, 0]])
    d = np.linalg.norm(p[a] - p[b], axis=1)
    order = np.lexsort((d, a))  # by agent, then range: the last of each agent is its farthest
    last = np.ones(len(order), dtype=bool)
    last[:-1] = a[order][1:] != a[order][:-1]
    far = np.full(p.shape[0], -1)
    far[a[order][last]] = b[order][last]
    away = np.where(far[:, None] >= 0, p - p[far], 0.0)
    norm = np.linalg.norm(away, axis=1, keepdims=True)
    return np.where(norm > 0, away / np.where(norm > 0, norm, 1.0), 0.0)[None]


@pytest.mark.slow
@pytest.mark.parametrize("dim", [2, 3])
def test_ten_thousand_agents_lose_no_edge(dim, rng):
    """N = 10^4 from a geometric start (mean degree about 8), 200 rounds of random and 100 of
    adversarial directions through core.step (the grid path): every edge kept, by an independent
    count, and edges_gained equal to that count's."""
    n = 10_000
    assert core.uses_grid(n, dim)
    pos = geometric_start(rng, n, dim)
    before, pairs = independent_pairs(pos, 1.0)
    assert 3.0 * n < len(before) < 4.0 * n  # mean degree 2 E / n between 6 and 8
    for t in range(300):
        if t < 200:
            req = se.random_directions(rng, 1, n, dim)
        else:
            req = away_from_farthest_sparse(pos, pairs)
        out = se.step(pos, req, 1.0)
        after, pairs = independent_pairs(out.positions, 1.0)
        assert np.isin(before, after, assume_unique=True).all(), f"round {t}: an edge was lost"
        assert out.edges_lost[0] == 0
        assert out.edges_gained[0] == len(after) - len(before)
        pos, before = out.positions, after
    view = core.sparse_range_view(pos, 1.0)
    assert view.n_neighbors.sum() == 2 * len(before)


MEMORY_SCRIPT = """
import json, resource, sys
import numpy as np
import swarm_env as se
from swarm_env.sim import core
n, dim = int(sys.argv[1]), int(sys.argv[2])
rng = np.random.default_rng(0)
radius = (n / 8.0) ** (1 / dim)
u = rng.standard_normal((n, dim))
u /= np.linalg.norm(u, axis=1, keepdims=True)
pos = (u * (radius * rng.random((n, 1)) ** (1 / dim)))[None]
for _ in range(3):
    pos = se.step(pos, se.random_directions(rng, 1, n, dim), 1.0).positions
view = core.sparse_range_view(pos, 1.0)
print(json.dumps({"maxrss_kib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
                  "pairs": int(view.n_neighbors.sum())}))
"""


@pytest.mark.slow
@pytest.mark.parametrize("dim", [2, 3])
def test_memory_stays_linear_at_a_hundred_thousand_agents(dim):
    """A fresh process steps N = 10^5 agents and takes their sparse view with a peak RSS under
    1 GiB (an n x n float64 array alone would be 80 GB)."""
    run = subprocess.run(
        [sys.executable, "-c", MEMORY_SCRIPT, "100000", str(dim)],
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    got = json.loads(run.stdout.strip().splitlines()[-1])
    assert got["pairs"] > 5 * 100_000
    assert got["maxrss_kib"] < 1024 * 1024


def test_bench_large_rows(tmp_path, monkeypatch, capsys):
    """``swarm-env bench --large``: its rows and their format at small sizes (numbers not
    asserted, but no edge lost and the start's mean degree near 8 where the rim matters little)."""
    from swarm_env.run import bench
    from swarm_env.run.cli import main

    monkeypatch.setattr(bench, "LARGE_SIZES", (60, 2000))
    monkeypatch.setattr(bench, "LARGE_ENV_SETTINGS", ((150, 2),))
    target = tmp_path / "large.json"
    assert main(["bench", "--large", "--seconds", "0.02", "--json", str(target)]) == 0
    rows = json.loads(target.read_text())
    envs = [r for r in rows if r["component"] in ("parallel_env", "vec_env")]
    assert [(r["component"], r["n_agents"], r["batch"]) for r in envs] == [
        ("parallel_env", 150, 1),
        ("vec_env", 150, 2),
    ]
    assert all(r["agent_steps_per_s"] == pytest.approx(r["env_steps_per_s"] * 150) for r in envs)
    assert all(r["agent_steps_per_s"] > 0 for r in envs)
    rows = [r for r in rows if r not in envs]
    got = {(r["component"], r["dim"], r["n_agents"]) for r in rows}
    want = {("grid", d, n) for d in (2, 3) for n in (60, 2000)} | {
        ("all_pairs", 2, 60),
        ("all_pairs", 3, 60),
    }
    assert got == want  # all-pairs beside it up to N = 1000 only
    for r in rows:
        assert r["edges_lost"] == 0 and r["steps"] >= 3 and r["peak_rss_mib"] is None
        assert r["ms_per_step"] >= r["best_ms_per_step"] > 0
        if r["n_agents"] == 2000:
            assert 6.5 < r["mean_degree"] < 8.0
    assert "peak RSS MiB" in capsys.readouterr().out


def test_geometric_start_radius():
    pos = geometric_start(np.random.default_rng(0), 5000, 2)
    assert np.linalg.norm(pos[0], axis=1).max() <= np.sqrt(5000 / 8.0)
    assert np.linalg.norm(pos[0], axis=1).max() > 0.99 * np.sqrt(5000 / 8.0)
