"""The core's float64 range: huge requests, extreme V, the coordinate bound, frozen configurations
and strict input checks (the derivations are in ``swarm_env.sim.band``)."""

import math

import numpy as np
import pytest

import swarm_env as se
from swarm_env.sim import band, core, kernels
from swarm_env.sim.band import DEFAULT_BAND, ToleranceBand
from swarm_env.sim.metrics import (
    edge_count,
    is_absorbing,
    locked_agents,
    normalized_diameter,
    settled_agents,
)
from swarm_env.sim.reference import reference_step
from swarm_env.task.topologies import (
    Complete,
    Path,
    RandomConnected,
    custom_positions,
    initial_positions,
)
from tests.conftest import independent_edges

ZERO_BAND = ToleranceBand(margin=0.0, lock=0.0)

# ---------------------------------------------------------------------------------------------
# huge requests: projected onto the unit sphere, whatever their length


@pytest.mark.parametrize("length", [1e150, 1.4e154, 1e155, 1e200, 1e300, np.finfo(float).max])
@pytest.mark.parametrize("dim", [2, 3])
def test_a_huge_request_moves_the_full_radius_in_its_direction(length, dim):
    pos = np.zeros((1, 2, dim))
    pos[0, 1, 0] = 0.5
    radius = se.certified_radius(pos, 1.0)[0, 1]
    direction = np.array([0.6, -0.8, 0.0][:dim]) if dim == 2 else np.array([0.48, -0.64, 0.6])
    req = np.zeros((1, 2, dim))
    req[0, 1] = direction * length
    out = se.step(pos, req, 1.0)
    moved = out.positions[0, 1] - pos[0, 1]
    assert np.linalg.norm(moved) == pytest.approx(radius, rel=1e-15, abs=0)
    assert moved / np.linalg.norm(moved) == pytest.approx(direction, rel=1e-14, abs=1e-15)
    assert np.array_equal(out.positions[0, 0], pos[0, 0])


def test_kernel_and_reference_agree_bit_for_bit_on_huge_requests(rng):
    for dim in (2, 3):
        pos = initial_positions("dense", rng, 300, 8, dim)
        for _ in range(20):
            req = rng.standard_normal(pos.shape)
            # A third of the agents ask for lengths from 1e100 to the largest double.
            big = rng.random(pos.shape[:2]) < 0.33
            exponent = rng.uniform(100, 308, pos.shape[:2])
            req[big] *= (10.0 ** np.minimum(exponent, 307.5))[big][:, None]
            out = se.step(pos, req, 1.0)
            ref = reference_step(pos, req, 1.0)
            for key in ("positions", "radius", "farthest", "edges_gained", "edges_lost"):
                assert np.array_equal(getattr(out, key), ref[key]), key
            moved = np.linalg.norm(out.positions - pos, axis=-1)
            free = out.radius > 0
            assert np.allclose(moved[big & free], out.radius[big & free], rtol=1e-12, atol=1e-15)
            pos = out.positions


def test_requests_with_a_finite_squared_norm_use_the_plain_arithmetic(rng):
    """Bit for bit what ``r / sqrt(|q|^2) * q`` (or ``r * q`` inside the ball) gives: the
    scaled projection is taken only where the squared norm is not finite."""
    pos = initial_positions("sparse", rng, 200, 10)
    req = rng.standard_normal(pos.shape) * 10.0 ** rng.uniform(-300, 150, pos.shape[:2])[..., None]
    out = se.step(pos, req, 1.0)
    norm_sq = req[..., 0] * req[..., 0] + req[..., 1] * req[..., 1]
    assert np.isfinite(norm_sq).all()
    r = out.radius
    scale = np.where(norm_sq <= 1.0, r, r / np.sqrt(np.maximum(norm_sq, 1.0)))
    expected = np.where((r == 0.0)[..., None], pos, pos + scale[..., None] * req)
    assert np.array_equal(out.positions, expected)


# ---------------------------------------------------------------------------------------------
# extreme V: an accepted range, exact at both ends


@pytest.mark.parametrize("v", [1e200, 1e-200, 1e101, 9e-101, 1e308, 5e-324])
def test_visibility_outside_its_range_is_refused(v):
    pos = np.array([[[0.0, 0.0], [0.5 * v, 0.0]]])
    for call in (
        lambda: se.step(pos, np.zeros_like(pos), v),
        lambda: se.visibility_graph(pos, v),
        lambda: core.range_view(pos, v),
        lambda: custom_positions(pos, v),
        lambda: initial_positions("complete", np.random.default_rng(0), 1, 3, 2, v),
    ):
        with pytest.raises(ValueError, match=r"visibility must lie in \[1e-100, 1e\+100\]"):
            call()


@pytest.mark.parametrize("v", [1e-100, 1e-50, 1.0, 1e50, 1e100])
def test_visibility_at_the_ends_of_its_range_is_exact(v):
    """Pairs 0.99 V, V and 1e-40 V apart are visible, 1.0000001 V and 1.5 V apart are not, at
    either end of the range (the issue: 1e160 apart at V = 1e200 was not visible, 1.5e-200 apart
    at V = 1e-200 was), and the core agrees with numpy's norm near the coordinate bound too."""
    ranges = np.array([0.99, 1.0, 1.0000001, 1.5, 1e-40, 0.0])
    expected = [True, True, False, False, True, True]
    for offset in (0.0, 0.999e5):
        pos = np.zeros((len(ranges), 2, 2))
        pos[:, :, 0] = offset * v
        pos[:, 1, 0] += ranges * v
        seen = se.visibility_graph(pos, v)[:, 0, 1]
        exact = np.linalg.norm(pos[:, 1] - pos[:, 0], axis=1) <= v
        assert seen.tolist() == exact.tolist()
        if offset == 0.0:
            assert seen.tolist() == expected
    # And a step at the far end keeps the edge of two agents pushed straight apart.
    pos = np.array([[[0.0, 0.0], [0.9 * v, 0.0]]])
    out = se.step(pos, np.array([[[-1.0, 0.0], [1.0, 0.0]]]), v)
    assert out.edges_lost[0] == 0 and se.visibility_graph(out.positions, v)[0, 0, 1]
    assert out.positions[0, 1, 0] - out.positions[0, 0, 0] == pytest.approx(v, rel=1e-9)


# ---------------------------------------------------------------------------------------------
# the coordinate bound, wherever positions enter


def test_the_bound_is_the_bands_rounding_argument():
    u = 2.0**-53
    assert core.COORDINATE_BOUND == band.COORDINATE_BOUND == 1e5
    assert band.MARGIN_FLOOR == u * (16 + math.sqrt(3) * (1e5 + 0.5))
    assert band.LOCK_FLOOR == u * (21 + 2e5)
    assert DEFAULT_BAND.above_floors and DEFAULT_BAND.margin > 5 * band.MARGIN_FLOOR
    assert not ZERO_BAND.above_floors
    # at 1e6 V the default margin would no longer cover the rounding
    assert u * (16 + math.sqrt(3) * (1e6 + 0.5)) > DEFAULT_BAND.margin
    assert kernels.shield._SETTLE_COORDINATE == band.SETTLE_COORDINATE
    assert kernels.shield._SETTLE_VISIBILITY == band.SETTLE_VISIBILITY


@pytest.mark.parametrize("v", [1e-100, 2.5, 1e100])
def test_coordinates_outside_the_bound_are_refused_everywhere(v):
    limit = 1e5 * v
    inside = np.array([[[limit, -limit], [limit - 0.5 * v, -limit]]])
    se.step(inside, np.zeros_like(inside), v)  # the bound itself is accepted
    core.check_coordinates(inside, v)
    outside = inside.copy()
    outside[0, 1, 1] = -np.nextafter(limit, np.inf)
    match = r"positions must lie within \|x\| <= 100000 V .* at index \(0, 1, 1\)"
    for call in (
        lambda: se.step(outside, np.zeros_like(outside), v),
        lambda: core.observed_step(outside, np.zeros_like(outside), v),
        lambda: se.visibility_graph(outside, v),
        lambda: se.farthest_range(outside, v),
        lambda: se.certified_radius(outside, v),
        lambda: core.range_view(outside, v),
        lambda: core.check_coordinates(outside, v),
        lambda: custom_positions(outside[0], v),
        lambda: edge_count(outside, v),
        lambda: normalized_diameter(outside, v),
        lambda: is_absorbing(outside, v),
    ):
        with pytest.raises(ValueError, match=match):
            call()


def test_a_step_refuses_positions_that_drifted_out_of_the_bound():
    """A step moves an agent by at most V / 2: from the bound, the result may lie just beyond it,
    and the next step names the bound instead of computing with rounding the band cannot
    cover."""
    limit = core.coordinate_limit(1.0)
    pos = np.array([[[limit - 0.1, 0.0], [limit - 0.6, 0.0]]])
    out = se.step(pos, np.array([[[1.0, 0.0], [1.0, 0.0]]]), 1.0)
    assert out.positions[0, 0, 0] > limit
    with pytest.raises(ValueError, match=r"COORDINATE_BOUND times the visibility 1\)"):
        core.check_coordinates(out.positions, 1.0)
    with pytest.raises(ValueError, match="must lie within"):
        se.step(out.positions, np.zeros_like(pos), 1.0)


def test_topologies_cannot_draw_outside_the_bound(rng):
    with pytest.raises(ValueError, match="topology 'complete' must lie within"):
        Complete(radius=2e5).sample(rng, 4, 3)
    with pytest.raises(ValueError, match="topology 'wide' must lie within"):
        RandomConnected("wide", radius=2e5, density=(0.0, 1.0)).sample(rng, 4, 3)
    with pytest.raises(ValueError, match="topology 'path' must lie within"):
        Path(spacing=0.9).sample(rng, 1, 300_000)
    assert np.abs(Complete(radius=0.9e5).sample(rng, 4, 3)).max() <= 1e5


def test_the_issue_cases_of_frozen_but_not_absorbing_are_refused():
    """At 1e12 V the certified radius is below half an ulp of a coordinate: refused."""
    pos = np.array([[[1e12, 0.0], [1e12 + 0.9, 0.0], [1e12 + 0.45, 0.5]]])
    with pytest.raises(ValueError, match="must lie within"):
        se.step(pos, np.zeros_like(pos), 1.0)
    with pytest.raises(ValueError, match="must lie within"):
        custom_positions(pos[0], 1.0)


# ---------------------------------------------------------------------------------------------
# inside the bound: a configuration that cannot change is absorbing


def ulp_pairs(rng, batch, centre_scale, dim=2, gap_exponents=(-17, -8)):
    """Two visible agents ``V (1 - gap)`` apart, the gap from 1e-17 to 1e-8, anywhere within
    ``centre_scale`` of the origin; the requests push them straight apart."""
    u = rng.standard_normal((batch, dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    centre = (rng.random((batch, dim)) - 0.5) * 2 * centre_scale
    d = 1.0 - 10.0 ** rng.uniform(*gap_exponents, batch)
    pos = np.stack([centre - 0.5 * d[:, None] * u, centre + 0.5 * d[:, None] * u], axis=1)
    keep = independent_edges(pos, 1.0)[:, 0, 1]
    return pos[keep], np.stack([-u, u], axis=1)[keep]


@pytest.mark.parametrize("dim", [2, 3])
def test_default_band_at_the_bound_never_shortens_a_move(rng, dim):
    """The margin argument at its edge: pairs ulps below V pushed straight apart at coordinates
    up to 1e5 V (five times the rounding the margin covers there)."""
    pos, req = ulp_pairs(rng, 50_000, 0.999e5, dim, (-17, -9))
    out = se.step(pos, req, 1.0)
    assert out.reverted.sum() == 0 and out.edges_lost.sum() == 0
    assert independent_edges(out.positions, 1.0)[:, 0, 1].all()


@pytest.mark.parametrize("dim", [2, 3])
def test_default_band_free_agents_can_always_move(rng, dim):
    """With the default band no free agent is settled inside the bound: one just below the lock
    threshold, at coordinates near the bound, still moves alone along every axis, unreverted."""
    edge = DEFAULT_BAND.boundary_range(1.0)
    batch = 2000
    u = rng.standard_normal((batch, dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    centre = (rng.random((batch, dim)) - 0.5) * 2 * 0.999e5
    d = edge * (1.0 - 10.0 ** rng.uniform(-10.5, -9.5, batch))
    pos = np.stack([centre - 0.5 * d[:, None] * u, centre + 0.5 * d[:, None] * u], axis=1)
    free = ~locked_agents(pos, 1.0).any(axis=1)
    assert free.mean() > 0.9
    pos = pos[free]
    assert not settled_agents(pos, 1.0).any() and not is_absorbing(pos, 1.0).any()
    for k in range(dim):
        for sign in (1.0, -1.0):
            req = np.zeros_like(pos)
            req[:, 0, k] = sign
            out = se.step(pos, req, 1.0)
            assert (out.positions[:, 0, k] != pos[:, 0, k]).all()
            assert out.reverted.sum() == 0


@pytest.mark.parametrize("dim", [2, 3])
def test_any_band_a_free_agent_not_settled_can_move_alone(rng, dim):
    """The claim behind ``settled`` (band 0, the hardest case): a free agent whose radius is above
    its settle bound moves alone along each axis, and no edge is lost without any correction."""
    failures = tested = 0
    for scale in (1.0, 1e3, 0.999e5):
        pos, _ = ulp_pairs(rng, 20_000, scale, dim)
        candidates = ~settled_agents(pos, 1.0, ZERO_BAND) & ~locked_agents(pos, 1.0, ZERO_BAND)
        movable = candidates[:, 0]
        for k in range(dim):
            for sign in (1.0, -1.0):
                req = np.zeros_like(pos)
                req[:, 0, k] = sign
                out = se.step(pos, req, 1.0, ZERO_BAND)
                ok = (out.positions[:, 0, k] != pos[:, 0, k]) & (out.reverted == 0)
                failures += int((movable & ~ok).sum())
                tested += int(movable.sum())
    assert tested > 10_000 and failures == 0


def test_zero_band_frozen_configuration_is_absorbing(rng):
    """Band 0, near the bound (coordinates in [65536, 131072), ulp 2**-36): pairs whose radius is
    below half an ulp cannot move whatever they request, and being less than V apart they never
    lock; they are reported absorbing (today's rule said never)."""
    batch = 20_000
    u = rng.standard_normal((batch, 2))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    centre = 0.9e5 + rng.random((batch, 2)) * 100.0
    d = 1.0 - 10.0 ** rng.uniform(-16, -11.5, batch)
    pos = np.stack([centre - 0.5 * d[:, None] * u, centre + 0.5 * d[:, None] * u], axis=1)
    radius = se.certified_radius(pos, 1.0, ZERO_BAND)
    frozen = ((radius > 0) & (radius < 0.49 * 2.0**-36)).all(axis=1)
    pos = pos[frozen]
    assert len(pos) > 100
    assert not locked_agents(pos, 1.0, ZERO_BAND).any()
    assert is_absorbing(pos, 1.0, ZERO_BAND).all()
    for _ in range(5):
        out = se.step(pos, se.random_directions(rng, len(pos), 2, 2), 1.0, ZERO_BAND)
        assert np.array_equal(out.positions, pos) and out.absorbing.all()
    # With the default band the same pairs are locked: absorbing, and frozen.
    assert locked_agents(pos, 1.0).all()


@pytest.mark.parametrize("dim", [2, 3])
def test_zero_band_push_apart_is_not_reverted_for_ever(rng, dim):
    """Band 0: a pair pushed straight apart at the full radius lands on V up to rounding; an undo
    reverted about a quarter of such pushes every round, for ever. The halving lets the pair
    approach V, and every pair is absorbing within 80 rounds, no edge lost."""
    batch = 5000
    u = rng.standard_normal((batch, dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    centre = (rng.random((batch, dim)) - 0.5) * 20
    d = 0.3 + 0.6 * rng.random(batch)
    pos = np.stack([centre - 0.5 * d[:, None] * u, centre + 0.5 * d[:, None] * u], axis=1)
    first = None
    for _ in range(80):
        away = pos[:, 1] - pos[:, 0]
        away /= np.linalg.norm(away, axis=1, keepdims=True)
        out = se.step(pos, np.stack([-away, away], axis=1), 1.0, ZERO_BAND)
        first = out.reverted if first is None else first
        assert out.edges_lost.sum() == 0
        assert independent_edges(out.positions, 1.0)[:, 0, 1].all()
        assert np.array_equal(out.absorbing, is_absorbing(out.positions, 1.0, ZERO_BAND))
        pos = out.positions
    assert (first > 0).mean() > 0.1  # the push does cross V by rounding
    assert out.absorbing.all()


def test_zero_band_absorbing_flag_agrees_with_the_metric_on_simulations(rng):
    pos = initial_positions("dense", rng, 200, 6)
    seen = 0
    for _ in range(600):
        out = se.step(pos, se.random_directions(rng, 200, 6, 2), 1.0, ZERO_BAND)
        assert np.array_equal(out.absorbing, is_absorbing(out.positions, 1.0, ZERO_BAND))
        assert out.edges_lost.sum() == 0
        pos = out.positions
        seen += int(out.absorbing.sum())
    assert seen > 0


# ---------------------------------------------------------------------------------------------
# strict checks and plain messages


@pytest.mark.parametrize("v", ["1", True, False, np.True_, None, [1.0], np.array(1.0), 1j])
def test_visibility_must_be_a_real_number(v):
    with pytest.raises(ValueError, match="visibility must be a real number"):
        core.validate_visibility(v)
    with pytest.raises(ValueError, match="visibility must be a real number"):
        se.step(np.zeros((1, 2, 2)), np.zeros((1, 2, 2)), v)


@pytest.mark.parametrize("v", [1, 2.5, np.float32(0.5), np.int64(3), np.float64(1e-3)])
def test_real_visibilities_are_accepted_as_floats(v):
    value = core.validate_visibility(v)
    assert type(value) is float and value == float(v)


def test_messages_name_indices_as_plain_ints():
    pos = np.zeros((2, 3, 2))
    pos[1, 2, 1] = np.nan
    with pytest.raises(ValueError) as err:
        se.step(pos, np.zeros_like(pos), 1.0)
    assert "positions must be finite; found nan at index (1, 2, 1)" in str(err.value)
    for bad in (np.inf, 1e7):
        pos = np.zeros((2, 3, 2))
        pos[1, 0, 0] = bad
        for call, index in (
            (lambda p=pos: se.step(p, np.zeros_like(p), 1.0), "(1, 0, 0)"),
            (lambda p=pos: se.pairwise_ranges(p * 1e100), "(1, 0, 0)"),
            (lambda p=pos: custom_positions(p[1], 1.0), "(0, 0, 0)"),
        ):
            with pytest.raises(ValueError) as err:
                call()
            assert f"at index {index}" in str(err.value) and "np." not in str(err.value)
    req = np.zeros((2, 3, 2))
    req[1, 1, 0] = np.nan
    with pytest.raises(ValueError) as err:
        se.step(np.zeros((2, 3, 2)), req, 1.0)
    assert "swarm 1, agent 1" in str(err.value) and "np." not in str(err.value)
