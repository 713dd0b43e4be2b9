"""The engine's large-swarm path (grid index, neighbour lists) against its all-pairs path: the
same episode bit for bit, in memory linear in n."""

import resource

import numpy as np
import pytest

import swarm_env
from swarm_env.engine import Engine
from swarm_env.options import LARGE_SWARM_SLOTS, EnvOptions
from swarm_env.sim import core


def run(monkeypatch, large: bool, steps: int = 12, **options):
    dim = options.get("dim", 2)
    # The crossover moved so that the same swarm takes one path or the other.
    monkeypatch.setitem(core.GRID_MIN_AGENTS, dim, 2 if large else 10**9)
    eng = Engine(EnvOptions.from_kwargs(**options))
    assert eng.backend.name == ("grid" if large else "dense")
    state = eng.new_state(3)
    eng.seed(state, [1, 2, 3])
    trace = [eng.reset(state)]
    rng = np.random.default_rng(0)
    n = eng.n_agents
    for t in range(steps):
        out = eng.step(state, rng.uniform(-1.2, 1.2, (3 * n, dim)))
        infos = np.array([eng.agent_infos(state, b) for b in range(3)], dtype=object)
        trace += [out.observations, out.rewards, state.positions.copy(), out.terminated, infos]
        if t == 5:
            trace.append(eng.reset(state, [1]))  # one swarm anew, the others go on
    return trace


@pytest.mark.parametrize(
    "options",
    [
        {"n_agents": 40, "topology": "sparse", "max_neighbors": 39},
        {"n_agents": 40, "topology": "dense", "obs_mode": "histogram", "reward": "tree_stretch"},
        {"n_agents": 30, "dim": 3, "topology": "medium", "history": 2, "activation": 0.5},
        {"n_agents": 60, "topology": "geometric", "max_neighbors": 8, "compass": True},
    ],
)
def test_the_large_path_replays_the_all_pairs_path_bit_for_bit(monkeypatch, options):
    dense, large = run(monkeypatch, False, **options), run(monkeypatch, True, **options)
    assert len(dense) == len(large)
    for a, b in zip(dense, large, strict=True):
        if a.dtype == object:
            assert a.tolist() == b.tolist()
        else:
            assert np.array_equal(a, b)


def test_the_local_reward_sums_in_neighbour_order(monkeypatch):
    options = {"n_agents": 40, "topology": "sparse", "reward": "local"}
    dense, large = run(monkeypatch, False, **options), run(monkeypatch, True, **options)
    for a, b in zip(dense, large, strict=True):
        if a.dtype != object:
            np.testing.assert_allclose(a, b, rtol=1e-14, atol=1e-15)  # the last bits may differ


def test_large_swarms_cap_the_sorted_observation_and_keep_every_neighbour_below():
    small = EnvOptions(n_agents=core.GRID_MIN_AGENTS[2] - 1)
    large = EnvOptions(n_agents=core.GRID_MIN_AGENTS[2])
    assert small.max_neighbors == small.n_agents - 1
    assert large.max_neighbors == LARGE_SWARM_SLOTS
    assert EnvOptions(n_agents=1000, max_neighbors=500).max_neighbors == 500


@pytest.mark.slow
def test_ten_thousand_agents_in_the_pettingzoo_env_in_linear_memory():
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB
    env = swarm_env.parallel_env(n_agents=10_000, topology="geometric", max_cycles=60)
    obs, infos = env.reset(seed=3)
    assert obs["agent_0"].shape == (LARGE_SWARM_SLOTS + 1,)
    rng = np.random.default_rng(0)
    start = env.positions
    from swarm_env.task.topologies import visible_pairs

    kept = {tuple(p) for p in visible_pairs(start, 1.0).tolist()}
    for _ in range(30):
        act = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        obs, rew, term, trunc, infos = env.step(act)
    now = {tuple(p) for p in visible_pairs(env.positions, 1.0).tolist()}
    assert kept <= now  # every edge of the start is still there
    info = infos["agent_0"]
    assert info["edges_lost"] == 0 and info["connected"]
    assert info["edges_gained"] == len(now) - len(kept)
    # Far below the 3.2 GB the all-pairs path took at this size.
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 600 * 1024


def test_a_large_swarm_is_drawn_from_its_neighbour_lists_as_from_all_pairs(monkeypatch):
    from swarm_env.envs.rendering import draw_swarm
    from swarm_env.task.topologies import Geometric

    pos = Geometric().sample(np.random.default_rng(1), 1, 300)[0]
    frames = []
    for threshold in (2, 10**9):  # the grid's lists, then all pairs
        monkeypatch.setitem(core.GRID_MIN_AGENTS, 2, threshold)
        frames.append(draw_swarm(pos, 1.0, size=256))
    assert np.array_equal(*frames)
    assert (frames[0] != frames[0][0, 0]).any()  # something was drawn


def test_observing_baselines_see_the_farthest_64_of_a_large_swarm_without_an_n_by_n_array():
    from baselines.policies import make_policy
    from swarm_env.task.observations import encode_frames
    from swarm_env.task.topologies import Geometric

    pos = Geometric(mean_degree=90.0).sample(np.random.default_rng(2), 1, 400)
    lists, dense = core.sparse_range_view(pos, 1.0), core.range_view(pos, 1.0)
    got = make_policy("tumble").observe(lists, 1.0)
    assert got.shape == (1, 400, LARGE_SWARM_SLOTS + 1)
    assert np.array_equal(got, encode_frames(dense, 1.0, "sorted", LARGE_SWARM_SLOTS))
    assert (lists.n_neighbors > LARGE_SWARM_SLOTS).any()  # the cap did cut some agents' lists


def test_the_memory_estimate_follows_the_starts_neighbours():
    # Neighbour lists are linear in n only at a bounded degree: a complete start of 10^5 agents
    # lists every pair and is refused; a geometric one (degree about 8) fits.
    with pytest.raises(ValueError, match=r"n_agents=100000 .* would need about .* GiB"):
        swarm_env.parallel_env(n_agents=100_000, topology="complete")
    engine = Engine(EnvOptions(n_agents=100_000, topology="geometric"))
    assert engine.backend.name == "grid" and engine.degree_bound() == 24.0  # twice 1.5 x 8
    assert engine.bytes_per_swarm() < 200 * 2**20
    from baselines.experiments.study import study_memory
    from baselines.experiments.study_config import StudyConfig

    fits = StudyConfig(n_agents=10_000, runs=10, rounds=3000, groups=("geometric", "path"))
    assert study_memory(fits, workers=2) < 2 * 2**30
    crowded = StudyConfig(n_agents=10_000, runs=10, rounds=3000, groups=("complete",))
    assert study_memory(crowded, workers=2) > 50 * 2**30  # 10 swarms of 10^4 agents, n - 1 each
