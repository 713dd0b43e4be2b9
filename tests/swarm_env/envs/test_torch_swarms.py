"""``TorchSwarms``, the swarms whose state stays on a torch device: every round equal to the numpy
engine's (``SwarmBatch``) bit for bit in float64 on the CPU, over the options it covers and
through restarts; the same refusals; no edge lost under adversarial and huge requests; and the
options it does not cover named."""

import itertools

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from swarm_env.envs.batch import SwarmBatch  # noqa: E402
from swarm_env.envs.torch_swarms import TorchSwarms, resident_gaps  # noqa: E402
from swarm_env.options import EnvOptions  # noqa: E402
from swarm_env.sim import metrics  # noqa: E402
from swarm_env.task import torch_task  # noqa: E402

COVERED = [
    dict(dim=dim, action_type=a, obs_mode=o, history=h, compass=c, reward=r)
    for dim, a, o, h, c, r in itertools.product(
        [2, 3],
        ["vector", "angle", "discrete"],
        ["sorted", "histogram"],
        [0, 2],
        [False, True],
        ["diameter", "local"],
    )
    if not (dim == 3 and a == "angle") and (h == 0 or c)  # history with body frames: enough
]


def pair(num_swarms, seed=100, **options):
    """A numpy batch and a device-resident one of the same options, seeded alike and reset."""
    numpy_batch, resident = SwarmBatch(num_swarms, **options), TorchSwarms(num_swarms, **options)
    seeds = list(range(seed, seed + num_swarms))
    numpy_batch.seed(seeds)
    resident.seed(seeds)
    assert np.array_equal(numpy_batch.reset_swarms(), resident.reset_swarms().numpy())
    return numpy_batch, resident


def actions_of(space, rng, b, n, scale=1.5):
    if hasattr(space, "n"):
        return rng.integers(0, space.n, size=(b, n))
    return rng.uniform(-scale, scale, size=(b, n, *space.shape))


def step_both(numpy_batch, resident, act):
    b, n = act.shape[:2]
    want = numpy_batch.step(act.reshape(b * n, *act.shape[2:]))
    got = resident.step(torch.as_tensor(act))
    assert np.array_equal(numpy_batch.swarms.positions, resident.positions.numpy())
    for name, w, g in zip(("obs", "rewards", "terminated", "truncated"), want, got, strict=True):
        assert np.array_equal(np.asarray(w), g.numpy()), name
    assert np.array_equal(numpy_batch.state(), resident.state().numpy())
    return want[2] | want[3]


@pytest.mark.parametrize("options", COVERED, ids=lambda o: "-".join(map(str, o.values())))
def test_every_round_equals_the_numpy_engine_through_restarts(options):
    """40 rounds with ``max_cycles`` 15 (every swarm restarted twice, some absorbed sooner)."""
    numpy_batch, resident = pair(12, n_agents=8, max_cycles=15, **options)
    rng = np.random.default_rng(0)
    restarts = 0
    for _ in range(40):
        done = step_both(numpy_batch, resident, actions_of(numpy_batch.action_space, rng, 12, 8))
        if done.any():
            restarts += int(done.sum())
            want = numpy_batch.reset_swarms(np.flatnonzero(done))
            assert np.array_equal(want, resident.reset_swarms(torch.as_tensor(done)).numpy())
    assert restarts >= 24


@pytest.mark.parametrize("n, topology", [(3, "complete"), (30, "dense"), (40, "sparse")])
def test_other_sizes_and_starts_are_the_same_too(n, topology):
    numpy_batch, resident = pair(5, n_agents=n, topology=topology, max_neighbors=12)
    rng = np.random.default_rng(n)
    for _ in range(10):
        step_both(numpy_batch, resident, actions_of(numpy_batch.action_space, rng, 5, n))


def test_huge_and_tiny_requests_are_the_numpy_engines():
    numpy_batch, resident = pair(6, n_agents=6, dim=3)
    rng = np.random.default_rng(1)
    for scale in (1e300, 1e160, 1e-300, 0.0):
        act = rng.standard_normal((6, 6, 3)) * scale
        act[0, 0] = [1e308, -1e308, 5.0] if scale else act[0, 0]
        step_both(numpy_batch, resident, act)


def test_the_shield_loses_no_edge_under_attack():
    """Every agent heads straight away from its farthest neighbour (the move that would cut an
    edge first) at a whole step, 150 rounds of 64 swarms: no edge of the round before is lost."""
    resident = TorchSwarms(64, n_agents=10, topology="sparse", compass=True, max_cycles=10**6)
    resident.seed(list(range(64)))
    resident.reset_swarms()
    vis = resident.options.visibility
    for _ in range(150):
        pos = resident.positions.numpy().copy()
        d = pos[:, :, None, :] - pos[:, None, :, :]
        r = np.sqrt((d * d).sum(-1))
        seen = r <= vis
        far = np.where(seen, r, -1.0).argmax(axis=2)
        away = pos - np.take_along_axis(pos, far[:, :, None], axis=1)
        away /= np.maximum(np.linalg.norm(away, axis=2, keepdims=True), 1e-300)
        resident.step(torch.as_tensor(away * 1e6))
        now = resident.positions.numpy()
        d = now[:, :, None, :] - now[:, None, :, :]
        assert (np.sqrt((d * d).sum(-1))[seen] <= vis).all()
    assert (metrics.n_components(resident.positions.numpy(), vis) == 1).all()


def test_bad_actions_are_refused_before_anything_moves():
    resident = TorchSwarms(2, n_agents=4, topology="complete")
    with pytest.raises(RuntimeError, match="reset"):
        resident.step(torch.zeros((2, 4, 2)))
    resident.reset_swarms()
    before = resident.positions.clone()
    bad = torch.zeros((2, 4, 2), dtype=torch.float64)
    bad[1, 2, 0] = float("nan")
    with pytest.raises(ValueError, match="swarm 1's agent 2 must be finite"):
        resident.step(bad)
    with pytest.raises(ValueError, match=r"shape \(2, 4, \.\.\.\)"):
        resident.step(torch.zeros((4, 2, 2)))
    discrete = TorchSwarms(2, n_agents=4, topology="complete", action_type="discrete")
    discrete.reset_swarms()
    with pytest.raises(ValueError, match="swarm 0's agent 3 must be an integer in"):
        discrete.step(torch.tensor([[0, 1, 2, 99], [0, 0, 0, 0]]))
    with pytest.raises(ValueError, match="mask of shape"):
        discrete.reset_swarms(torch.ones(3, dtype=torch.bool))
    assert torch.equal(resident.positions, before)


def test_what_it_does_not_cover_is_named():
    assert resident_gaps(EnvOptions.from_kwargs()) == []
    options = EnvOptions.from_kwargs(range_noise=0.01, reward="tree_stretch", loss_penalty=1.0)
    assert resident_gaps(options) == [
        "range noise, asynchronous activation or the unshielded mode",
        "the reward 'tree_stretch'",
    ]
    assert resident_gaps(EnvOptions.from_kwargs(activation=0.5)) != []
    with pytest.raises(ValueError, match="do not cover the observation encoding"):
        TorchSwarms(2, obs_mode=torch_task_free_encoding())


def torch_task_free_encoding():
    """A registered-style encoding without a torch form (a subclass of a built-in one)."""
    from swarm_env.task.observations import SortedRanges

    class Mine(SortedRanges):
        name = "mine"

    return Mine(8)


@pytest.mark.parametrize("n", [1, 2, 7, 8, 9, 10, 16, 25, 128, 129, 300, 1000])
def test_row_sums_are_numpys_pairwise_sums(n):
    rows = np.random.default_rng(n).random((40, n)) * np.exp(np.linspace(-30, 30, n))
    assert np.array_equal(torch_task._numpy_sum(torch.as_tensor(rows)).numpy(), rows.sum(axis=1))


def test_unit_requests_is_the_numpy_rule():
    from swarm_env.task.actions import unit_requests

    rows = (
        np.random.default_rng(2).standard_normal((50, 3))
        * np.exp(np.linspace(-20, 20, 50))[:, None]
    )
    rows[3] = 0.0
    got = torch_task.unit_requests(torch.as_tensor(rows)).numpy()
    assert np.array_equal(got, unit_requests(rows))
