"""Edge preservation and connectivity: the shield under every kind of request."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarm_env as se
from swarm_env.sim.band import ToleranceBand
from swarm_env.sim.metrics import n_components
from swarm_env.sim.reference import reference_step
from swarm_env.task.topologies import initial_positions
from tests.conftest import away_from_farthest, independent_edges, random_tree_configuration


def run_and_check(pos, visibility, rounds, request_fn, band=se.DEFAULT_BAND):
    """Step ``rounds`` times; after each round assert E(t) subset of E(t+1), recomputed by numpy."""
    adj = independent_edges(pos, visibility)
    total_reverted = 0
    for _ in range(rounds):
        out = se.step(pos, request_fn(pos), visibility, band)
        new_adj = independent_edges(out.positions, visibility)
        lost = adj & ~new_adj
        assert not lost.any(), f"{lost.sum() // 2} edges lost"
        assert (out.edges_lost == 0).all()
        assert np.array_equal(out.edges_gained, (new_adj & ~adj).sum(axis=(1, 2)) // 2)
        total_reverted += int(out.reverted.sum())
        pos, adj = out.positions, new_adj
    return pos, total_reverted


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("topology", ["complete", "dense", "medium", "sparse", "path"])
def test_random_directions_never_lose_an_edge(topology, dim, rng):
    pos = initial_positions(topology, rng, 64, 10, dim, 2.5)
    final, reverted = run_and_check(
        pos, 2.5, 300, lambda p: se.random_directions(rng, p.shape[0], p.shape[1], dim)
    )
    assert (n_components(final, 2.5) == 1).all()
    assert reverted == 0


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("topology", ["complete", "dense", "sparse"])
@pytest.mark.slow
def test_worst_case_away_from_farthest_neighbour(topology, dim, rng):
    pos = initial_positions(topology, rng, 64, 12, dim, 1.0)
    final, reverted = run_and_check(pos, 1.0, 1500, lambda p: away_from_farthest(p, 1.0))
    assert (n_components(final, 1.0) == 1).all()
    assert reverted == 0


def ulp_pairs(rng, batch, ulps_max=64, centre_scale=1e3, visibility=1.0):
    """Two agents a few ulps below V apart, far from the origin, with requests straight apart."""
    theta = rng.random(batch) * 2 * np.pi
    u = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    centre = (rng.random((batch, 2)) - 0.5) * centre_scale
    d = visibility * (1.0 - rng.integers(1, ulps_max, batch) * 2.0**-53)
    pos = np.stack([centre - 0.5 * d[:, None] * u, centre + 0.5 * d[:, None] * u], axis=1)
    keep = independent_edges(pos, visibility)[:, 0, 1]  # rounding may put a few just above V
    assert keep.mean() > 0.5
    return pos[keep], np.stack([-u, u], axis=1)[keep]


def test_pairs_ulps_below_visibility_pushed_apart(rng):
    pos, req = ulp_pairs(rng, 50_000)
    assert independent_edges(pos, 1.0)[:, 0, 1].all()
    out = se.step(pos, req, 1.0)
    assert independent_edges(out.positions, 1.0)[:, 0, 1].all()
    assert out.reverted.sum() == 0


def test_without_band_rounding_would_lose_edges_and_the_exact_check_prevents_it(rng):
    """With margin = lock = 0 the naive rule loses edges in float64; the core's check does not."""
    pos, req = ulp_pairs(rng, 50_000)
    band = ToleranceBand(margin=0.0, lock=0.0)
    naive = reference_step(pos, req, 1.0, band)
    naive_lost = int(naive["edges_lost"].sum())
    assert naive_lost > 1000  # the problem is real
    out = se.step(pos, req, 1.0, band)
    assert independent_edges(out.positions, 1.0)[:, 0, 1].all()
    assert out.edges_lost.sum() == 0
    assert 0 < out.reverted.sum() <= 2 * naive_lost


def test_default_band_large_coordinates_no_reverts(rng):
    """Far from the origin (1e4 V) rounding grows with the coordinates; the margin covers it."""
    pos, req = ulp_pairs(rng, 50_000, centre_scale=2e4)
    out = se.step(pos, req, 1.0)
    assert out.reverted.sum() == 0 and out.edges_lost.sum() == 0


def test_kernel_matches_numpy_reference_bit_for_bit(rng):
    for dim in (2, 3):
        pos = initial_positions("sparse", rng, 200, 10, dim)
        for _ in range(200):
            req = rng.standard_normal(pos.shape) * 0.8  # inside and outside the unit ball
            out = se.step(pos, req, 1.0)
            ref = reference_step(pos, req, 1.0)
            for key in ("positions", "radius", "farthest", "edges_gained", "edges_lost"):
                assert np.array_equal(getattr(out, key), ref[key]), key
            pos = out.positions


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 16),
    dim=st.sampled_from([2, 3]),
    visibility=st.floats(1e-3, 1e3),
    policy=st.sampled_from(["random", "adversarial", "long", "fraction", "stay-some"]),
    offset=st.floats(-1e4, 1e4),
)
def test_property_no_edge_lost(seed, n, dim, visibility, policy, offset):
    rng = np.random.default_rng(seed)
    pos = random_tree_configuration(rng, 8, n, dim, visibility) + offset * visibility

    def requests(p):
        if policy == "adversarial":
            return away_from_farthest(p, visibility)
        if policy == "long":
            return rng.standard_normal(p.shape) * 1e6
        if policy == "fraction":
            return se.random_directions(rng, *p.shape) * rng.random(p.shape[:2])[..., None]
        if policy == "stay-some":
            return se.random_directions(rng, *p.shape) * (rng.random(p.shape[:2]) < 0.5)[..., None]
        return se.random_directions(rng, *p.shape)

    final, _ = run_and_check(pos, visibility, 60, requests)
    assert (n_components(final, visibility) == 1).all()


def test_request_projection_and_fraction(rng):
    """A request of length L moves min(L, 1) times the certified radius."""
    pos = np.array([[[0.0, 0.0], [0.5, 0.0]]])
    radius = se.certified_radius(pos, 1.0)
    for length in (0.0, 0.3, 1.0, 7.0):
        req = np.array([[[0.0, length], [0.0, 0.0]]])
        out = se.step(pos, req, 1.0)
        moved = np.linalg.norm(out.positions[0, 0] - pos[0, 0])
        assert moved == pytest.approx(min(length, 1.0) * radius[0, 0], rel=1e-15, abs=0)
        assert np.array_equal(out.positions[0, 1], pos[0, 1])
