"""The torch round on a chosen device against the numba kernels: the same bits in float64 (the
round, its halvings and put-backs, the view, the free round, the measured ranges, many rounds
stepping on), and the float32 band losing no edge there.

The device is ``SWARM_ENV_TEST_DEVICE`` (``cpu`` by default; ``cuda`` on a GPU, as ``.ci/gpu-check``
runs it): every input is moved to it, every output checked to be on it. A device that is asked
for and missing fails the tests instead of skipping them, so that a GPU check cannot pass on the
CPU by accident."""

import os

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from swarm_env.sim import torch_round as tr  # noqa: E402
from swarm_env.sim import torch_view as tv  # noqa: E402
from swarm_env.sim.kernels import shield  # noqa: E402
from tests.conftest import (  # noqa: E402
    away_from_farthest,
    independent_edges,
    random_tree_configuration,
)
from tests.swarm_env.sim.test_torch_round import (  # noqa: E402
    ZERO_BAND,
    assert_same,
    kernel_args,
    numba_observed,
    numba_step,
    numba_view,
    raw_args,
    same_bits,
    ulp_chains,
)

DEVICE_VARIABLE = "SWARM_ENV_TEST_DEVICE"
# Some 0.1 s to 2 s each on the CPU, where test_torch_round covers the same ground: slow.
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def device():
    """The device under test; on the CPU one torch thread (``test_torch_round``)."""
    name = os.environ.get(DEVICE_VARIABLE, "cpu")
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        pytest.fail(f"{DEVICE_VARIABLE}={name}, and torch {torch.__version__} sees no CUDA device")
    threads = torch.get_num_threads()
    if dev.type == "cpu":
        torch.set_num_threads(1)
    yield dev
    torch.set_num_threads(threads)


def on(dev, *arrays):
    return [torch.from_numpy(np.ascontiguousarray(a)).to(dev) for a in arrays]


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("batch, n", [(1, 2), (7, 10), (64, 10), (16, 40)])
def test_rounds_on_the_device_equal_the_kernels(device, batch, n, dim):
    rng = np.random.default_rng(500 + 10 * n + batch + dim)
    pos = random_tree_configuration(rng, batch, n, dim, 1.0)
    args = kernel_args()
    everyone = np.ones(batch, dtype=bool)
    req = away_from_farthest(pos, 1.0)
    expected = numba_step(pos, req, everyone, shield.EVERYONE, args)
    got = tr.shielded_step(*on(device, pos, req), None, None, *args)
    assert got.positions.device.type == device.type
    assert_same(expected, got.numpy())
    moving, active, held = (
        rng.random((batch, n)) < 0.6,
        rng.random(batch) < 0.7,
        rng.random((batch, n)),
    )
    expected = numba_step(pos, req, active, moving, args, held)
    p, r, a, m, h = on(device, pos, req, active, moving, held)
    assert_same(expected, tr.shielded_step(p, r, a, m, *args, farthest_next=h).numpy())
    expected, view, diameter = numba_observed(pos, req, moving, args)
    got, t_view, t_diameter = tr.observed_shielded_step(p, r, m, *args)
    assert_same(expected, got.numpy())
    assert_same(view, t_view.numpy())
    same_bits(diameter, t_diameter, "diameter")
    assert_same(numba_view(pos, args), tv.range_view(p, args[1], args[0], *args[2:]).numpy())


@pytest.mark.parametrize("dim", [2, 3])
def test_halvings_and_put_backs_on_the_device_equal_the_kernels(device, dim):
    rng = np.random.default_rng(71 + dim)
    chains = ulp_chains(rng, 64, 10, dim)
    trees = random_tree_configuration(rng, 64, 10, dim, 1.0)
    cases = [
        (chains, away_from_farthest(chains, 1.0), kernel_args(band=ZERO_BAND)),
        (trees, rng.standard_normal(trees.shape), raw_args(-0.2)),
        (trees, away_from_farthest(trees, 1.0), raw_args(-1e20)),
    ]
    reverted = 0
    for pos, req, args in cases:
        expected = numba_step(pos, req, np.ones(64, dtype=bool), shield.EVERYONE, args)
        got = tr.shielded_step(*on(device, pos, req), None, None, *args)
        assert_same(expected, got.numpy())
        reverted += int(expected.reverted.sum())
    assert reverted > 0


def test_trajectories_on_the_device_stay_equal_to_the_kernels(device):
    rng = np.random.default_rng(9)
    args = kernel_args(band=ZERO_BAND)
    theirs = ulp_chains(rng, 32, 10, 2)
    (mine,) = on(device, theirs)
    for _ in range(20):
        req = away_from_farthest(theirs, 1.0)
        moving = rng.random((32, 10)) < 0.7
        expected, view, _ = numba_observed(theirs, req, moving, args)
        got, t_view, _ = tr.observed_shielded_step(mine, *on(device, req, moving), *args)
        assert_same(expected, got.numpy())
        assert_same(view, t_view.numpy())
        mine, theirs = got.positions, expected.positions
    assert mine.device.type == device.type


def test_free_round_and_measured_ranges_on_the_device_equal_the_kernels(device):
    rng = np.random.default_rng(13)
    pos = random_tree_configuration(rng, 16, 10, 2, 1.0)
    req = rng.standard_normal(pos.shape)
    radius = rng.random((16, 10)) * 0.3
    vis_sq = kernel_args()[1]
    new = np.empty_like(pos)
    lost, gained = np.empty(16, dtype=np.int64), np.empty(16, dtype=np.int64)
    by_agent = np.empty((16, 10), dtype=np.int64)
    shield.free_step(pos, req, radius, vis_sq, new, lost, gained, by_agent)
    t_new, t_lost, t_gained, t_by_agent = tr.free_step(*on(device, pos, req, radius), vis_sq)
    same_bits(new, t_new, "positions")
    same_bits(lost, t_lost, "lost")
    same_bits(gained, t_gained, "gained")
    same_bits(by_agent, t_by_agent, "lost_by_agent")
    view = numba_view(pos, kernel_args())
    noise = rng.standard_normal(view.ranges.shape)
    args = (0.05, 1.0, 0.01, 0.02, 0.9)
    for model in (0, 1, 2):
        m = view.ranges.copy()
        far, rad = np.empty((16, 10)), np.empty((16, 10))
        shield.measure_ranges(m, view.visible, noise, model, *args, far, rad)
        got = tr.measure_ranges(*on(device, view.ranges, view.visible, noise), model, *args)
        for name, a, b in zip(("measured", "far", "radius"), (m, far, rad), got, strict=True):
            same_bits(a, b, f"model {model} {name}")


@pytest.mark.parametrize("offset", [0.0, 5e4])
def test_float32_with_its_band_loses_no_edge_on_the_device(device, offset):
    """float32 under ``FLOAT32_BAND`` on the device, also far from the origin: no edge lost in
    float64's predicate (recomputed by numpy from the float32 coordinates), no move cut."""
    rng = np.random.default_rng(17)
    start = random_tree_configuration(rng, 256, 10, 2, 1.0) + offset
    pos = torch.from_numpy(start).to(device, torch.float32)
    args = tv.shield_args(1.0, tv.FLOAT32_BAND, torch.float32)
    adj = independent_edges(pos.cpu().numpy(), 1.0)
    reverted = 0
    for k in range(30):
        here = pos.cpu().numpy().astype(np.float64)
        req = away_from_farthest(here, 1.0) if k % 2 else rng.standard_normal(here.shape)
        out = tr.shielded_step(pos, *on(device, req.astype(np.float32)), None, None, *args)
        assert out.positions.dtype == torch.float32 and out.positions.device.type == device.type
        new_adj = independent_edges(out.positions.cpu().numpy(), 1.0)
        assert not (adj & ~new_adj).any()
        reverted += int(out.reverted.sum())
        pos, adj = out.positions, new_adj
    assert reverted == 0


@pytest.mark.parametrize(
    "options",
    [
        {"n_agents": 10},
        {"n_agents": 8, "dim": 3, "action_type": "discrete", "obs_mode": "histogram"},
        {"n_agents": 12, "history": 2, "compass": True, "max_cycles": 7},
    ],
    ids=["vector-sorted", "3d-discrete-histogram", "history-restarts"],
)
def test_swarms_resident_on_the_device_equal_the_numpy_engine(device, options):
    """``TorchSwarms`` on the device: positions, observations, rewards and ends of every round
    equal the numpy engine's bit for bit, through restarts, every tensor on the device."""
    from swarm_env.envs.batch import SwarmBatch
    from swarm_env.envs.torch_swarms import TorchSwarms

    b = 32
    host, resident = SwarmBatch(b, **options), TorchSwarms(b, device, **options)
    host.seed(list(range(b)))
    resident.seed(list(range(b)))
    assert np.array_equal(host.reset_swarms(), resident.reset_swarms().cpu().numpy())
    rng = np.random.default_rng(8)
    n, space = host.options.n_agents, host.action_space
    for _ in range(20):
        if hasattr(space, "n"):
            act = rng.integers(0, space.n, size=(b, n))
        else:
            act = rng.uniform(-1.5, 1.5, size=(b, n, *space.shape))
        want = host.step(act.reshape(b * n, *act.shape[2:]))
        got = resident.step(torch.as_tensor(act, device=device))
        assert all(t.device.type == device.type for t in got)
        assert resident.positions.device.type == device.type
        assert np.array_equal(host.swarms.positions, resident.positions.cpu().numpy())
        for w, g in zip(want, got, strict=True):
            assert np.array_equal(np.asarray(w), g.cpu().numpy())
        done = want[2] | want[3]
        if done.any():
            obs = resident.reset_swarms(torch.as_tensor(done, device=device))
            assert np.array_equal(host.reset_swarms(np.flatnonzero(done)), obs.cpu().numpy())
