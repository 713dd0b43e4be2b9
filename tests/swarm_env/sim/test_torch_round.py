"""The torch round against the numba kernels: the same bits in float64 (view, shielded round with
its halvings and put-backs, free round), no edge lost over long runs, and the float32 rule."""

import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from swarm_env.sim import core  # noqa: E402
from swarm_env.sim import torch_round as tr  # noqa: E402
from swarm_env.sim import torch_view as tv  # noqa: E402
from swarm_env.sim.band import DEFAULT_BAND, ToleranceBand  # noqa: E402
from swarm_env.sim.core import RangeView, StepResult, range_sq_threshold  # noqa: E402
from swarm_env.sim.kernels import geometry, shield  # noqa: E402
from tests.conftest import (  # noqa: E402
    away_from_farthest,
    independent_edges,
    random_tree_configuration,
)

ZERO_BAND = ToleranceBand(margin=0.0, lock=0.0)


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """One torch thread: on a shared 2-core machine a second OpenMP thread waits on a busy core
    at every operation (a round of 64 swarms of 40 took 0.2 s with two threads, 3 ms with one)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    pos = np.array([[[0.0, 0.0], [0.5, 0.0]]])  # load the compiled kernels once, here
    numba_view(pos, kernel_args())
    tv.range_view(pos, *kernel_args()[1::-1], *kernel_args()[2:])
    yield
    torch.set_num_threads(threads)


def kernel_args(visibility=1.0, band=DEFAULT_BAND):
    return visibility, range_sq_threshold(visibility), band.margin, band.boundary_range(visibility)


def raw_args(margin, visibility=1.0):
    """Kernel arguments with any margin, a negative one included (outside ``ToleranceBand``):
    radii beyond the certificate, so that the exact check must cut real crossings."""
    return visibility, range_sq_threshold(visibility), margin, visibility


def numba_step(pos, req, active, moving, args, held=None):
    out = StepResult.empty(np.empty_like(pos))
    out.farthest_next[:] = 0.0 if held is None else held
    outs = (out.positions, out.radius, out.farthest, out.farthest_next)
    outs += (out.edges_lost, out.edges_gained, out.reverted, out.absorbing)
    shield.shielded_step(pos, req, active, moving, *args, *outs)
    return out


def numba_observed(pos, req, moving, args):
    batch, n = pos.shape[:2]
    out = StepResult.empty(np.empty_like(pos))
    view = RangeView(
        np.empty((batch, n, n)),
        np.empty((batch, n, n), dtype=bool),
        np.empty((batch, n), dtype=np.int64),
        np.empty((batch, n)),
        np.empty((batch, n)),
    )
    diameter = np.empty(batch)
    outs = (out.positions, out.radius, out.farthest, out.farthest_next)
    outs += (out.edges_lost, out.edges_gained, out.reverted, out.absorbing)
    views = (view.ranges, view.visible, view.n_neighbors, view.radius, diameter)
    shield.observed_shielded_step(pos, req, moving, *args, *outs, *views)
    view.farthest[:] = out.farthest_next
    return out, view, diameter


def numba_view(pos, args):
    visibility, vis_sq, margin, boundary = args
    batch, n = pos.shape[:2]
    view = RangeView(
        np.empty((batch, n, n)),
        np.empty((batch, n, n), dtype=bool),
        np.empty((batch, n), dtype=np.int64),
        np.empty((batch, n)),
        np.empty((batch, n)),
    )
    fields = (view.ranges, view.visible, view.n_neighbors, view.farthest, view.radius)
    shield.range_view(pos, vis_sq, visibility, margin, boundary, *fields)
    return view


def same_bits(expected, got, what=""):
    """Equal shapes, dtypes and bits (a float's sign of zero included)."""
    a = np.asarray(expected)
    b = got.cpu().numpy() if isinstance(got, torch.Tensor) else np.asarray(got)
    assert a.shape == b.shape and a.dtype == b.dtype, (what, a.shape, b.shape, a.dtype, b.dtype)
    if a.dtype.kind == "f":
        bits = np.int64 if a.itemsize == 8 else np.int32
        a, b = np.ascontiguousarray(a).view(bits), np.ascontiguousarray(b).view(bits)
    assert np.array_equal(a, b), what


def assert_same(expected, got):
    for name in expected.__dataclass_fields__:
        same_bits(getattr(expected, name), getattr(got, name), name)


def requests(kind, rng, pos, visibility=1.0):
    if kind == "worst":  # away from the farthest neighbour, at full radius
        return away_from_farthest(pos, visibility)
    return rng.standard_normal(pos.shape) * 0.8  # inside and outside the unit ball


def ulp_chains(rng, batch, n, dim, centre_scale=2e4, ulps_max=64):
    """Agents on a line far from the origin, neighbours a few ulps below V apart: under the zero
    band their moves round across V, and the exact check must halve them."""
    u = rng.standard_normal((batch, dim))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    centre = (rng.random((batch, dim)) - 0.5) * centre_scale
    gaps = 1.0 - rng.integers(1, ulps_max, (batch, n - 1)) * 2.0**-53
    along = np.concatenate([np.zeros((batch, 1)), np.cumsum(gaps, axis=1)], axis=1)
    along -= along.mean(axis=1, keepdims=True)
    return centre[:, None, :] + along[..., None] * u[:, None, :]


SIZES = [
    pytest.param(b, n, marks=pytest.mark.slow) if (b, n) == (64, 40) else (b, n)
    for b in (1, 7, 64)
    for n in (2, 10, 40)
]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("batch, n", SIZES)
def test_range_view_and_radius_equal_the_kernels_bit_for_bit(batch, n, dim):
    rng = np.random.default_rng(100 * n + batch + dim)
    pos = random_tree_configuration(rng, batch, n, dim, 2.5) + 1e3 * rng.standard_normal()
    args = kernel_args(2.5)
    expected = numba_view(pos, args)
    got = tv.range_view(pos, args[1], args[0], args[2], args[3])
    assert_same(expected, got.numpy())
    sq = np.empty((batch, n, n))
    geometry.pairwise_sq_ranges(pos, sq)
    same_bits(sq, tv.pairwise_sq_ranges(pos), "pairwise_sq_ranges")
    far_sq = np.empty((batch, n))
    geometry.farthest_sq(pos, args[1], far_sq)
    far, radius = np.empty_like(far_sq), np.empty_like(far_sq)
    shield.certified_radius(far_sq, args[0], args[2], args[3], far, radius)
    t_far, t_radius = tv.certified_radius(far_sq, args[0], args[2], args[3])
    same_bits(far, t_far, "far")
    same_bits(radius, t_radius, "radius")


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("batch, n", SIZES)
def test_shielded_step_equals_the_kernel_bit_for_bit(batch, n, dim):
    rng = np.random.default_rng(1000 * n + batch + dim)
    pos = random_tree_configuration(rng, batch, n, dim, 1.0)
    args = kernel_args()
    everyone = np.ones(batch, dtype=bool)
    for kind in ("random", "worst"):
        req = requests(kind, rng, pos)
        expected = numba_step(pos, req, everyone, shield.EVERYONE, args)
        assert_same(expected, tr.shielded_step(pos, req, None, None, *args).numpy())
        assert_same(expected, tr.shielded_step(pos, req, everyone, shield.EVERYONE, *args).numpy())
        # Asynchronous activation and inactive swarms, the held d_max of the inactive ones read.
        moving = rng.random((batch, n)) < 0.6
        active = rng.random(batch) < 0.7
        held = rng.random((batch, n))
        expected = numba_step(pos, req, active, moving, args, held)
        got = tr.shielded_step(pos, req, active, moving, *args, farthest_next=held)
        assert_same(expected, got.numpy())
        pos = expected.positions


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("batch, n", SIZES)
def test_observed_step_equals_the_kernel_bit_for_bit(batch, n, dim):
    rng = np.random.default_rng(7 * n + batch + dim)
    pos = random_tree_configuration(rng, batch, n, dim, 1.0)
    args = kernel_args()
    for moving in (shield.EVERYONE, rng.random((batch, n)) < 0.5):
        req = requests("worst", rng, pos)
        expected, view, diameter = numba_observed(pos, req, moving, args)
        got, t_view, t_diameter = tr.observed_shielded_step(pos, req, moving, *args)
        assert_same(expected, got.numpy())
        assert_same(view, t_view.numpy())
        same_bits(diameter, t_diameter, "diameter")
        assert_same(numba_view(expected.positions, args), t_view.numpy())
        # The same view written into held buffers (as an engine keeps them) is the same view,
        # every entry written (the buffers start as garbage).
        held = tv.empty_view(batch, n, torch.float64, torch.device("cpu"))
        for buf in (held.ranges, held.farthest, held.radius):
            buf.fill_(np.nan)
        held.visible.fill_(True)
        _, into, _ = tr.observed_shielded_step(pos, req, moving, *args, view_out=held)
        assert into.ranges.data_ptr() == held.ranges.data_ptr()
        assert_same(view, into.numpy())
        pos = expected.positions


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("batch, n", SIZES)
def test_halvings_equal_the_kernels_bit_for_bit(batch, n, dim):
    """Under the zero band ulp-close pairs round across V and get halved; with a negative margin
    (radii beyond the certificate) moves really cross, and cut many times or put back."""
    rng = np.random.default_rng(31 * n + batch + dim)
    chains = ulp_chains(rng, batch, n, dim)
    trees = random_tree_configuration(rng, batch, n, dim, 1.0)
    cases = [
        (chains, away_from_farthest(chains, 1.0), kernel_args(band=ZERO_BAND)),
        (chains, rng.standard_normal(chains.shape), kernel_args(band=ZERO_BAND)),
        (trees, rng.standard_normal(trees.shape), raw_args(-0.2)),
        (trees, away_from_farthest(trees, 1.0), raw_args(-1e20)),
    ]
    everyone = np.ones(batch, dtype=bool)
    for pos, req, args in cases:
        expected = numba_step(pos, req, everyone, shield.EVERYONE, args)
        assert_same(expected, tr.shielded_step(pos, req, None, None, *args).numpy())
        moving = rng.random((batch, n)) < 0.5
        expected, view, diameter = numba_observed(pos, req, moving, args)
        got, t_view, t_diameter = tr.observed_shielded_step(pos, req, moving, *args)
        assert_same(expected, got.numpy())
        assert_same(view, t_view.numpy())
        same_bits(diameter, t_diameter, "diameter")


@pytest.mark.parametrize("dim", [2, 3])
def test_trajectories_stay_equal_to_the_kernels_over_many_rounds(dim):
    """Each implementation stepping on from its own output, 40 rounds under the zero band
    (halvings on the way) with asynchronous activation: the same bits every round."""
    rng = np.random.default_rng(47 + dim)
    args = kernel_args(band=ZERO_BAND)
    mine = theirs = ulp_chains(rng, 32, 10, dim)
    reverted = 0
    for _ in range(40):
        req = away_from_farthest(theirs, 1.0)
        moving = rng.random((32, 10)) < 0.7
        expected, view, diameter = numba_observed(theirs, req, moving, args)
        got, t_view, t_diameter = tr.observed_shielded_step(
            torch.from_numpy(mine), req, moving, *args
        )
        assert_same(expected, got.numpy())
        assert_same(view, t_view.numpy())
        same_bits(diameter, t_diameter, "diameter")
        reverted += int(expected.reverted.sum())
        mine, theirs = got.positions.numpy(), expected.positions
    assert reverted > 0


def test_the_halving_cases_exercise_cuts_and_put_backs():
    """The cases above do reach the check: cuts under the zero band, put-backs (an agent with a
    radius and a request that ends where it was) with the huge radii of margin -1e20."""
    rng = np.random.default_rng(5)
    chains = ulp_chains(rng, 64, 10, 2)
    out = tr.shielded_step(
        chains, away_from_farthest(chains, 1.0), None, None, *kernel_args(band=ZERO_BAND)
    )
    assert int(out.reverted.sum()) > 0 and int(out.edges_lost.sum()) == 0
    assert not (independent_edges(chains, 1.0) & ~independent_edges(out.positions, 1.0)).any()
    trees = random_tree_configuration(rng, 64, 10, 2, 1.0)
    req = away_from_farthest(trees, 1.0)
    out = tr.shielded_step(trees, req, None, None, *raw_args(-1e20))
    stayed = (out.positions == torch.from_numpy(trees)).all(dim=2)
    put_back = stayed & (out.radius > 0) & torch.from_numpy(np.abs(req).sum(axis=2) > 0)
    assert int(put_back.sum()) > 0
    assert not (independent_edges(trees, 1.0) & ~independent_edges(out.positions, 1.0)).any()


@pytest.mark.parametrize("dim", [2, 3])
def test_odd_requests_and_signed_zeros_equal_the_kernel(dim):
    """Requests too long to square (divided by their largest component), not finite (the agent
    stays), zero; coordinates -0.0 (an agent that stays keeps the sign of its zeros)."""
    rng = np.random.default_rng(11)
    pos = random_tree_configuration(rng, 16, 6, dim, 1.0)
    pos[:, 0] = -0.0
    req = rng.standard_normal(pos.shape)
    req[0, 1] = 1e200
    req[1, 2] = -1e300
    req[2, 3, 0] = np.nan
    req[3, 4, -1] = np.inf
    req[4, 0] = 0.0
    req[5, 5] = 1e-320  # subnormal
    for args in (kernel_args(), raw_args(-0.2)):
        moving = rng.random((16, 6)) < 0.5
        for mask in (shield.EVERYONE, moving):
            expected = numba_step(pos, req, np.ones(16, dtype=bool), mask, args)
            assert_same(expected, tr.shielded_step(pos, req, None, mask, *args).numpy())


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("batch, n", SIZES)
def test_free_step_equals_the_kernel_bit_for_bit(batch, n, dim):
    rng = np.random.default_rng(3 * n + batch + dim)
    pos = random_tree_configuration(rng, batch, n, dim, 1.0)
    req = rng.standard_normal(pos.shape)
    radius = rng.random((batch, n)) * 0.6 * (rng.random((batch, n)) < 0.8)
    new = np.empty_like(pos)
    lost, gained = np.empty(batch, dtype=np.int64), np.empty(batch, dtype=np.int64)
    by_agent = np.empty((batch, n), dtype=np.int64)
    shield.free_step(pos, req, radius, range_sq_threshold(1.0), new, lost, gained, by_agent)
    got = tr.free_step(pos, req, radius, range_sq_threshold(1.0))
    for e, g, what in zip(
        (new, lost, gained, by_agent), got, ("pos", "lost", "gained", "agent"), strict=True
    ):
        same_bits(e, g, what)


@pytest.mark.parametrize("model", [0, 1, 2])
def test_measured_ranges_equal_the_kernel_bit_for_bit(model):
    rng = np.random.default_rng(43 + model)
    pos = random_tree_configuration(rng, 16, 10, 2, 1.5)
    view = numba_view(pos, kernel_args(1.5))
    noise = rng.standard_normal(view.ranges.shape)
    args = (model, 0.05, 1.5, DEFAULT_BAND.margin, 0.01, DEFAULT_BAND.boundary_range(1.5))
    got = tr.measure_ranges(view.ranges, view.visible, noise, *args)
    far, radius = np.empty_like(view.farthest), np.empty_like(view.radius)
    shield.measure_ranges(view.ranges, view.visible, noise, *args[:5], args[5], far, radius)
    for expected, g, what in zip(
        (view.ranges, far, radius), got, ("ranges", "far", "radius"), strict=True
    ):
        same_bits(expected, g, what)


def test_inactive_swarms_stay_and_keep_their_farthest():
    rng = np.random.default_rng(2)
    pos = random_tree_configuration(rng, 8, 10, 2, 1.0)
    req = away_from_farthest(pos, 1.0)
    active = np.arange(8) % 2 == 0
    out = tr.shielded_step(pos, req, active, None, *kernel_args())
    off = torch.from_numpy(~active)
    assert torch.equal(out.positions[off], torch.from_numpy(pos)[off])
    assert bool(out.absorbing[off].all()) and int(out.edges_gained[off].sum()) == 0
    assert bool((out.radius[off] == 0).all())
    far = torch.from_numpy(core.farthest_range(pos, 1.0))
    assert torch.equal(out.farthest[off], far[off]) and torch.equal(
        out.farthest_next[off], far[off]
    )


def run_and_check(pos, rounds, request_fn, args, dtype=torch.float64):
    """Step ``rounds`` times in torch; after each round assert E(t) subset of E(t+1), recomputed
    by numpy in float64 from the (float32 or float64) positions."""
    visibility = args[0]
    p = torch.as_tensor(pos, dtype=dtype)
    adj = independent_edges(p.numpy(), visibility)
    reverted = 0
    for _ in range(rounds):
        req = torch.as_tensor(request_fn(p.numpy().astype(np.float64)), dtype=dtype)
        out = tr.shielded_step(p, req, None, None, *args)
        assert out.positions.dtype == dtype
        new_adj = independent_edges(out.positions.numpy(), visibility)
        lost = adj & ~new_adj
        assert not lost.any(), f"{lost.sum() // 2} edges lost"
        assert int(out.edges_lost.sum()) == 0
        reverted += int(out.reverted.sum())
        p, adj = out.positions, new_adj
    return p, reverted


@pytest.mark.slow
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kind", ["random", "worst"])
def test_long_runs_lose_no_edge(kind, dim):
    rng = np.random.default_rng(17 + dim)
    pos = random_tree_configuration(rng, 32, 12, dim, 1.0)

    def request_fn(p):
        if kind == "worst":
            return away_from_farthest(p, 1.0)
        return core.random_directions(rng, *p.shape)

    _, reverted = run_and_check(pos, 200, request_fn, kernel_args())
    assert reverted == 0  # the default band: never shortened


@pytest.mark.slow
def test_long_run_under_the_zero_band_loses_no_edge():
    rng = np.random.default_rng(23)
    pos = ulp_chains(rng, 32, 12, 2)
    _, reverted = run_and_check(
        pos, 200, lambda p: away_from_farthest(p, 1.0), kernel_args(band=ZERO_BAND)
    )
    assert reverted > 0


def test_float32_margin_floor_and_band():
    u = 2.0**-24
    assert tv.FLOAT32_MARGIN_FLOOR == pytest.approx(u * (32 + np.sqrt(3) * (1e5 + 0.5)))
    assert 0.0103 < tv.FLOAT32_MARGIN_FLOOR < 0.0104
    assert tv.FLOAT32_BAND.margin >= tv.FLOAT32_MARGIN_FLOOR
    assert tv.FLOAT32_BAND.lock >= u * (21 + 2e5)  # float32's LOCK_FLOOR
    s = tv.float32_sq_threshold(1.0)
    assert s == float(np.float32(s)) and s >= 1.0 + 8 * u


def test_float32_is_refused_without_its_margin():
    pos = torch.zeros((1, 2, 2), dtype=torch.float32)
    pos[0, 1, 0] = 0.5
    with pytest.raises(ValueError, match="FLOAT32_MARGIN_FLOOR"):
        tv.shield_args(1.0, DEFAULT_BAND, torch.float32)
    with pytest.raises(ValueError, match="FLOAT32_MARGIN_FLOOR"):
        tr.shielded_step(pos, torch.zeros_like(pos), None, None, *kernel_args())
    with pytest.raises(ValueError, match="FLOAT32_MARGIN_FLOOR"):
        tv.range_view(pos, *kernel_args()[1::-1], *kernel_args()[2:])
    # The float32 band with float64's threshold: a pair just inside V could go unseen.
    float64_args = kernel_args(band=tv.FLOAT32_BAND)
    with pytest.raises(ValueError, match="float32_sq_threshold"):
        tr.shielded_step(pos, torch.zeros_like(pos), None, None, *float64_args)
    with pytest.raises(ValueError, match="visibility in"):
        tv.shield_args(1e20, tv.FLOAT32_BAND, torch.float32)
    with pytest.raises(ValueError, match="float32 or float64"):
        tr.shielded_step(pos.half(), pos.half(), None, None, *kernel_args())
    with pytest.raises(ValueError, match="float32 or float64"):
        tr.free_step(pos.half(), pos.half(), torch.ones((1, 2)), 1.0)
    args = tv.shield_args(1.0, tv.FLOAT32_BAND, torch.float32)
    out = tr.shielded_step(pos, torch.ones_like(pos), None, None, *args)
    assert out.positions.dtype == torch.float32 and out.radius.dtype == torch.float32


@pytest.mark.slow
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("offset", [0.0, 5e4])
def test_float32_with_its_band_loses_no_edge(offset, dim):
    """float32 under ``FLOAT32_BAND``, also far from the origin (5e4 V, where a float32
    coordinate's ulp is 0.004 V): no edge lost in float64's predicate, and no move shortened."""
    rng = np.random.default_rng(29 + dim)
    visibility = 2.0
    pos = random_tree_configuration(rng, 32, 12, dim, visibility) + offset * visibility
    args = tv.shield_args(visibility, tv.FLOAT32_BAND, torch.float32)
    adversarial = [True]

    def request_fn(p):
        adversarial[0] = not adversarial[0]
        if adversarial[0]:
            return away_from_farthest(p, visibility)
        return core.random_directions(rng, *p.shape)

    _, reverted = run_and_check(pos, 200, request_fn, args, torch.float32)
    assert reverted == 0


@pytest.mark.slow
def test_float32_below_its_floor_needs_the_exact_check(monkeypatch):
    """Why the floor: with a float64-sized margin, far from the origin float32 rounding crosses
    the threshold and the exact check must cut moves (which the floor rules out)."""
    monkeypatch.setattr(tv, "FLOAT32_MARGIN_FLOOR", 0.0)
    rng = np.random.default_rng(37)
    pos = random_tree_configuration(rng, 32, 12, 2, 1.0) + 5e4
    args = tv.shield_args(1.0, ToleranceBand(margin=1e-6, lock=1e-6), torch.float32)
    _, reverted = run_and_check(pos, 60, lambda p: away_from_farthest(p, 1.0), args, torch.float32)
    assert reverted > 0


def test_tensors_in_keep_their_device_and_dtype():
    rng = np.random.default_rng(3)
    pos = random_tree_configuration(rng, 4, 5, 3, 1.0)
    req = away_from_farthest(pos, 1.0)
    out = tr.shielded_step(torch.from_numpy(pos), torch.from_numpy(req), None, None, *kernel_args())
    assert out.positions.device.type == "cpu" and out.positions.dtype == torch.float64
    expected = numba_step(pos, req, np.ones(4, dtype=bool), shield.EVERYONE, kernel_args())
    assert_same(expected, out)
    # Arrays in any layout, reversed ones included; the inputs are left as they were.
    flipped, before = pos[::-1], pos.copy()
    out = tr.shielded_step(flipped, req[::-1], None, None, *kernel_args())
    assert_same(
        numba_step(
            flipped.copy(), req[::-1].copy(), np.ones(4, dtype=bool), shield.EVERYONE, kernel_args()
        ),
        out,
    )
    assert np.array_equal(pos, before)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("dim", [2, 3])
def test_on_cuda_the_bits_are_the_kernels(dim):
    rng = np.random.default_rng(41)
    args = kernel_args(band=ZERO_BAND)
    pos = ulp_chains(rng, 64, 10, dim)
    req = away_from_farthest(pos, 1.0)
    moving = rng.random((64, 10)) < 0.5
    expected, view, diameter = numba_observed(pos, req, moving, args)
    cuda = torch.device("cuda")
    p, r = torch.from_numpy(pos).to(cuda), torch.from_numpy(req).to(cuda)
    got, t_view, t_diameter = tr.observed_shielded_step(p, r, torch.from_numpy(moving), *args)
    assert got.positions.device.type == "cuda"
    assert_same(expected, got.numpy())
    assert_same(view, t_view.numpy())
    same_bits(diameter, t_diameter, "diameter")


def test_sqrt_is_correctly_rounded():
    x = np.random.default_rng(0).random(100_000) * 10.0
    same_bits(np.sqrt(x), tv.sqrt(torch.from_numpy(x)), "float64")
    same_bits(np.sqrt(x.astype(np.float32)), tv.sqrt(torch.from_numpy(x.astype(np.float32))))


@pytest.mark.slow
def test_import_swarm_env_imports_no_torch():
    code = (
        "import sys, swarm_env, swarm_env.sim.core, swarm_env.sim.backend, swarm_env.sim.band\n"
        "assert 'torch' not in sys.modules\n"
        "import swarm_env.sim.torch_round\n"
        "assert 'torch' in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
