"""Behaviour of the PettingZoo environment: determinism, range-only observations, the shield
under an adversary, parity with the core, rewards, infos, episode end and bad inputs."""

import numpy as np
import pytest

import swarm_env
from swarm_env.sim import core, metrics
from swarm_env.sim.band import DEFAULT_BAND
from swarm_env.task.observations import SENTINEL
from swarm_env.task.topologies import get_topology
from tests.conftest import independent_edges


def random_actions(env, rng):
    """Seeded random actions in the action space (any action type)."""
    space = env.action_space(env.possible_agents[0])
    if hasattr(space, "n"):
        return {a: int(rng.integers(space.n)) for a in env.agents}
    return {a: rng.uniform(-1, 1, space.shape).astype(np.float32) for a in env.agents}


def rollout(env, seed, steps, action_seed):
    rng = np.random.default_rng(action_seed)
    obs, infos = env.reset(seed=seed)
    trace = [(obs, None, None, None, infos)]
    for _ in range(steps):
        if not env.agents:
            break
        trace.append(env.step(random_actions(env, rng)))
    return trace


def same_trace(a, b):
    if len(a) != len(b):
        return False
    for (o1, r1, t1, u1, i1), (o2, r2, t2, u2, i2) in zip(a, b, strict=True):
        if o1.keys() != o2.keys() or any(not np.array_equal(o1[k], o2[k]) for k in o1):
            return False
        if (r1, t1, u1, i1) != (r2, t2, u2, i2):
            return False
    return True


DETERMINISM_OPTIONS = [
    {},
    {"action_type": "discrete", "history": 2, "reward": "local"},
    {"dim": 3, "obs_mode": "histogram", "reward": "tree_stretch"},
    {"topology": "mixed", "action_type": "angle"},
]


@pytest.mark.parametrize("options", DETERMINISM_OPTIONS)
def test_same_seed_same_200_steps_different_seed_differs(options):
    env_a = swarm_env.parallel_env(max_cycles=200, **options)
    env_b = swarm_env.parallel_env(max_cycles=200, **options)
    first = rollout(env_a, seed=7, steps=200, action_seed=1)
    assert len(first) == 201  # 200 steps: the random policy neither absorbs nor stops early
    assert all(first[-1][3].values())  # truncated at max_cycles
    assert same_trace(first, rollout(env_b, seed=7, steps=200, action_seed=1))
    # Resetting the same instance with the seed again replays the episode too.
    assert same_trace(first, rollout(env_a, seed=7, steps=200, action_seed=1))
    assert not same_trace(first, rollout(env_b, seed=8, steps=200, action_seed=1))


def test_reset_without_seed_continues_the_stream():
    env = swarm_env.parallel_env()
    env.reset(seed=3)
    first = env.positions
    env.reset()
    assert not np.array_equal(first, env.positions)
    env.reset(seed=3)
    assert np.array_equal(first, env.positions)


# -- what the agents observe ------------------------------------------------------------------


def expected_sorted(pos, visibility, slots):
    """The sorted encoding, recomputed with numpy from positions."""
    n = len(pos)
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    out = np.full((n, slots + 1), SENTINEL)
    for i in range(n):
        ranges = np.sort(dist[i][(dist[i] <= visibility) & (np.arange(n) != i)])[::-1]
        k = min(len(ranges), slots)
        out[i, :k] = ranges[:k] / visibility
        out[i, slots] = len(ranges) / (n - 1)
    return out.astype(np.float32)


@pytest.mark.parametrize("slots", [9, 4, 1])
@pytest.mark.parametrize("dim", [2, 3])
def test_sorted_observation_is_the_range_multiset(slots, dim):
    env = swarm_env.parallel_env(topology="dense", dim=dim, max_neighbors=slots, visibility=2.0)
    obs, _ = env.reset(seed=11)
    rng = np.random.default_rng(0)
    for _ in range(20):
        want = expected_sorted(env.positions, 2.0, slots)
        got = np.stack([obs[a] for a in env.possible_agents])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-7)
        # The farthest range, which sets the shield, is always the first entry.
        np.testing.assert_allclose(
            got[:, 0], core.farthest_range(env.positions[None], 2.0)[0] / 2.0, atol=1e-7
        )
        obs, *_ = env.step(random_actions(env, rng))


@pytest.mark.parametrize("bins", [1, 5, 16])
def test_histogram_observation_counts_ranges_per_bin(bins):
    env = swarm_env.parallel_env(topology="medium", obs_mode="histogram", bins=bins, n_agents=12)
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(1)
    for _ in range(20):
        pos = env.positions
        dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
        for i, agent in enumerate(env.possible_agents):
            ranges = dist[i][(dist[i] <= 1.0) & (np.arange(12) != i)]
            hist, _ = np.histogram(ranges, bins=bins, range=(0.0, 1.0))
            np.testing.assert_allclose(obs[agent][:bins], hist / 11, atol=1e-7)
            assert obs[agent][bins] == np.float32(len(ranges) / 11)
            np.testing.assert_allclose(obs[agent][bins + 1], ranges.max(), atol=1e-7)
        obs, *_ = env.step(random_actions(env, rng))


def rotation(rng, dim):
    q, r = np.linalg.qr(rng.standard_normal((dim, dim)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


@pytest.mark.parametrize("obs_mode", ["sorted", "histogram"])
@pytest.mark.parametrize("dim", [2, 3])
def test_observations_are_range_only(obs_mode, dim):
    """Rotating, translating or relabelling the swarm leaves every agent's observation alone."""
    rng = np.random.default_rng(dim)
    base = get_topology("medium").sample(rng, 1, 10, dim, 1.5)[0]
    env = swarm_env.parallel_env(dim=dim, visibility=1.5, obs_mode=obs_mode, topology="medium")
    agents = env.possible_agents

    def observe(pos):
        obs, infos = env.reset(seed=0, options={"positions": pos})
        return np.stack([obs[a] for a in agents]), infos[agents[0]]["diameter"]

    reference, diameter = observe(base)
    for _ in range(5):
        moved = base @ rotation(rng, dim).T + rng.uniform(-50, 50, dim)
        got, d = observe(moved)
        # Rotation and translation change the ranges by rounding only (ulps of float64).
        np.testing.assert_allclose(got, reference, rtol=0, atol=1e-6)
        assert d == pytest.approx(diameter, abs=1e-9)
        perm = rng.permutation(10)
        got, d = observe(base[perm])
        assert np.array_equal(got, reference[perm])  # exactly: the same pairs, relabelled
        assert d == diameter


# -- the shield under an adversary ------------------------------------------------------------


def away_from_farthest_in_state(env):
    """Each agent's unit direction straight away from its farthest neighbour, from ``state()``."""
    s = env.state().reshape(env.options.n_agents, env.options.dim).astype(np.float64)
    diff = s[:, None, :] - s[None, :, :]
    dist = np.linalg.norm(diff, axis=-1)
    visible = (dist <= 1.0) & ~np.eye(env.options.n_agents, dtype=bool)
    far = np.where(visible, dist, -1.0).argmax(axis=1)
    away = diff[np.arange(env.options.n_agents), far]
    norm = np.linalg.norm(away, axis=1, keepdims=True)
    return np.where(norm > 0, away / np.where(norm > 0, norm, 1.0), 0.0)


@pytest.mark.slow
@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("topology", ["complete", "dense"])
def test_adversary_from_state_never_breaks_an_edge(topology, dim):
    env = swarm_env.parallel_env(topology=topology, dim=dim, compass=True, max_cycles=400)
    steps = episodes = absorbed = 0
    while steps < 4000:
        env.reset(seed=100 + episodes)
        episodes += 1
        initial = independent_edges(env.positions[None], 1.0)[0]
        edges = initial
        while env.agents:
            directions = away_from_farthest_in_state(env)
            _, _, term, trunc, infos = env.step(
                {a: directions[i] for i, a in enumerate(env.agents)}
            )
            steps += 1
            now = independent_edges(env.positions[None], 1.0)[0]
            assert not (edges & ~now).any(), f"edge lost at step {steps}"
            edges = now
            info = infos["agent_0"]
            assert info["edges_lost"] == 0 and info["connected"]
            absorbed += all(term.values())
        # Read from state(), every initial edge is still within V (float32 rounding aside).
        s = env.state().reshape(env.options.n_agents, dim).astype(np.float64)
        dist = np.linalg.norm(s[:, None] - s[None], axis=-1)
        assert (dist[initial] <= 1.0 + 1e-6).all()
        assert metrics.n_components(env.positions[None], 1.0)[0] == 1
    # The adversary drives the swarm onto the boundary: episodes end by absorption.
    assert absorbed >= episodes // 2


def test_adversary_with_body_frames():
    """Without a compass the same adversary must undo each agent's frame: the shield still holds."""
    env = swarm_env.parallel_env(topology="dense", max_cycles=300)
    env.reset(seed=1)
    frames = env.body_frames
    edges = independent_edges(env.positions[None], 1.0)[0]
    while env.agents:
        world = away_from_farthest_in_state(env)
        body = np.einsum("nji,nj->ni", frames, world)  # R^T w: world to body
        before = env.positions
        radius = core.certified_radius(before[None], 1.0)[0]
        env.step({a: body[i] for i, a in enumerate(env.agents)})
        # Each agent moved its full radius in the world direction it meant.
        np.testing.assert_allclose(env.positions - before, radius[:, None] * world, atol=1e-12)
        now = independent_edges(env.positions[None], 1.0)[0]
        assert not (edges & ~now).any()
        edges = now
    assert core.farthest_range(env.positions[None], 1.0).min() > 0.999


# -- parity with the core -----------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("compass", [True, False])
def test_env_and_core_give_the_same_trajectory(compass, dim):
    seed, n, vis = 21, 12, 3.0
    env = swarm_env.parallel_env(
        n_agents=n, dim=dim, topology="dense", visibility=vis, compass=compass, max_cycles=300
    )
    env.reset(seed=seed)
    pos = get_topology("dense").sample(np.random.default_rng(seed), 1, n, dim, vis)
    assert np.array_equal(env.positions, pos[0])
    frames = env.body_frames
    rng = np.random.default_rng(5)
    diameter = metrics.normalized_diameter(pos, vis)[0]
    for _ in range(300):
        body = rng.uniform(-1, 1, (n, dim)) * rng.uniform(0.5, 1.5)  # some longer than 1
        _, rewards, *_ = env.step({a: body[i] for i, a in enumerate(env.agents)})
        # Body to world as documented (swarm_env.task.actions.to_world): the sum over j in order.
        world = body
        if not compass:
            world = frames[:, :, 0] * body[:, 0, None]
            for j in range(1, dim):
                world = world + frames[:, :, j] * body[:, j, None]
        pos = core.step(pos, world[None], vis).positions
        assert np.array_equal(env.positions, pos[0])
        new_diameter = metrics.normalized_diameter(pos, vis)[0]
        assert rewards["agent_0"] == new_diameter - diameter
        diameter = new_diameter


def test_body_frames_are_random_rotations_or_the_world_frame():
    for dim in (2, 3):
        env = swarm_env.parallel_env(dim=dim, topology="dense")
        env.reset(seed=4)
        frames = env.body_frames
        eye = np.eye(dim)
        np.testing.assert_allclose(
            frames @ frames.transpose(0, 2, 1), np.broadcast_to(eye, frames.shape), atol=1e-12
        )
        np.testing.assert_allclose(np.linalg.det(frames), 1.0, atol=1e-12)
        assert len({tuple(np.round(f.ravel(), 6)) for f in frames}) == env.options.n_agents
        env.reset(seed=4)
        assert np.array_equal(frames, env.body_frames)
        compass = swarm_env.parallel_env(dim=dim, topology="dense", compass=True)
        compass.reset(seed=4)
        assert np.array_equal(compass.body_frames, np.broadcast_to(eye, frames.shape))


def test_action_types_map_to_the_documented_requests():
    pos = np.array([[0.0, 0.0], [0.3, 0.0], [0.0, 0.4]])
    radius = core.certified_radius(pos[None], 1.0)[0]

    def moved(action_type, actions, **kw):
        env = swarm_env.parallel_env(
            n_agents=3, topology="complete", compass=True, action_type=action_type, **kw
        )
        env.reset(seed=0, options={"positions": pos})
        env.step(dict(zip(env.agents, actions, strict=True)))
        return env.positions - pos

    zero = moved("vector", [np.zeros(2)] * 3)
    assert np.array_equal(zero, np.zeros_like(pos))  # a zero action means stay, bit for bit
    assert np.array_equal(moved("discrete", [0, 0, 0]), np.zeros_like(pos))
    half = moved("vector", [np.array([0.5, 0.0]), np.array([0.0, -0.5]), np.array([0.3, 0.4])])
    np.testing.assert_allclose(half, radius[:, None] * [[0.5, 0], [0, -0.5], [0.3, 0.4]])
    long = moved("vector", [np.array([1.0, 1.0])] * 3)  # projected onto the unit ball
    np.testing.assert_allclose(long, radius[:, None] * np.full((3, 2), np.sqrt(0.5)))
    angle = moved("angle", [np.array([0.5]), np.array([-1.0]), np.array([0.25])])
    heading = np.pi * np.array([0.5, -1.0, 0.25])
    np.testing.assert_allclose(angle, radius[:, None] * np.c_[np.cos(heading), np.sin(heading)])
    disc = moved("discrete", [1, 3, 4], n_directions=4)  # headings 0, pi, 3 pi / 2
    np.testing.assert_allclose(disc, radius[:, None] * [[1, 0], [-1, 0], [0, -1]], atol=1e-15)


def test_discrete_headings_in_3d_are_unit_and_spread():
    env = swarm_env.parallel_env(dim=3, action_type="discrete", n_directions=12)
    table = env.engine.action.table
    assert np.array_equal(table[0], np.zeros(3))
    np.testing.assert_allclose(np.linalg.norm(table[1:], axis=1), 1.0)
    np.testing.assert_allclose(table[1:].mean(axis=0), 0.0, atol=0.1)
    cos = table[1:] @ table[1:].T
    assert (cos[~np.eye(12, dtype=bool)] < 0.8).all()  # no two headings within ~37 degrees


# -- rewards, infos, state, episode end -------------------------------------------------------


def test_diameter_and_tree_stretch_returns_telescope():
    for reward in ("diameter", "tree_stretch"):
        env = swarm_env.parallel_env(reward=reward, topology="dense", max_cycles=150)
        env.reset(seed=2)
        initial = env.positions[None]
        tree = metrics.spanning_tree(initial, 1.0)
        total = 0.0
        rng = np.random.default_rng(3)
        while env.agents:
            _, rewards, *_ = env.step(random_actions(env, rng))
            assert len(set(rewards.values())) == 1  # a team reward
            total += rewards["agent_0"]
        final = env.positions[None]
        if reward == "diameter":
            want = metrics.normalized_diameter(final, 1.0) - metrics.normalized_diameter(
                initial, 1.0
            )
        else:
            want = (
                metrics.tree_lengths(final, tree).mean()
                - metrics.tree_lengths(initial, tree).mean()
            )
        assert total == pytest.approx(float(np.squeeze(want)), abs=1e-9)
        assert abs(total) > 1e-3  # not trivially zero


def test_local_reward_is_each_agents_change_of_mean_neighbour_range():
    env = swarm_env.parallel_env(reward="local", topology="medium", visibility=2.0)
    env.reset(seed=9)
    rng = np.random.default_rng(4)

    def mean_range(pos):
        dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
        visible = (dist <= 2.0) & ~np.eye(len(pos), dtype=bool)
        return (dist * visible).sum(axis=1) / visible.sum(axis=1) / 2.0

    before = mean_range(env.positions)
    for _ in range(30):
        _, rewards, *_ = env.step(random_actions(env, rng))
        after = mean_range(env.positions)
        got = np.array([rewards[a] for a in env.possible_agents])
        np.testing.assert_allclose(got, after - before, atol=1e-12)
        before = after
    assert len(set(rewards.values())) > 1  # per agent


def test_infos_agree_with_the_core_and_metrics():
    env = swarm_env.parallel_env(topology="dense", visibility=2.0, max_cycles=60)
    _, infos = env.reset(seed=3)
    rng = np.random.default_rng(6)
    gained = 0
    edges = independent_edges(env.positions[None], 2.0)
    while True:
        pos = env.positions[None]
        radius = core.certified_radius(pos, 2.0)[0] / 2.0
        far = core.farthest_range(pos, 2.0)[0] / 2.0
        locked = metrics.locked_agents(pos, 2.0)[0]
        degree = core.visibility_graph(pos, 2.0)[0].sum(axis=1)
        for i, agent in enumerate(env.possible_agents):
            info = infos[agent]
            assert set(info) == {
                "certified_radius",
                "farthest_range",
                "n_neighbors",
                "locked",
                "diameter",
                "edges_lost",
                "edges_gained",
                "connected",
            }
            assert info["certified_radius"] == radius[i]
            assert info["farthest_range"] == far[i]
            assert info["n_neighbors"] == degree[i] and isinstance(info["n_neighbors"], int)
            assert info["locked"] is bool(locked[i])
            assert info["diameter"] == metrics.normalized_diameter(pos, 2.0)[0]
            assert info["edges_lost"] == 0 and info["connected"] is True
            assert info["edges_gained"] == gained
        if not env.agents:
            break
        _, _, _, _, infos = env.step(random_actions(env, rng))
        now = independent_edges(env.positions[None], 2.0)
        gained += int((now & ~edges).sum() // 2)
        edges = now
    assert gained > 0


def test_state_is_positions_about_the_centroid_in_units_of_v():
    env = swarm_env.parallel_env(dim=3, visibility=4.0, topology="sparse")
    env.reset(seed=1)
    for _ in range(10):
        state = env.state()
        assert state.dtype == np.float32 and state.shape == (30,)
        assert env.state_space.contains(state)
        pos = env.positions
        np.testing.assert_allclose(state.reshape(10, 3), (pos - pos.mean(0)) / 4.0, atol=1e-6)
        env.step(random_actions(env, np.random.default_rng(0)))


def test_truncation_at_max_cycles():
    env = swarm_env.parallel_env(max_cycles=17)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for t in range(17):
        _, _, term, trunc, _ = env.step(random_actions(env, rng))
        assert all(v == (t == 16) for v in trunc.values()) and not any(term.values())
    assert env.agents == []
    with pytest.raises(RuntimeError, match="call reset"):
        env.step({})
    env.reset()
    assert env.agents == env.possible_agents


def test_termination_when_absorbing():
    # A path at spacing exactly V: every agent is on a boundary edge, nothing can move.
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    env = swarm_env.parallel_env(n_agents=3, topology="path")
    _, infos = env.reset(options={"positions": pos})
    assert all(info["locked"] and info["certified_radius"] == 0 for info in infos.values())
    _, _, term, trunc, _ = env.step({a: np.ones(2, np.float32) for a in env.agents})
    assert all(term.values()) and not any(trunc.values())
    assert np.array_equal(env.positions, pos) and env.agents == []


def test_history_holds_past_frames_and_own_requests():
    k = 2
    env = swarm_env.parallel_env(history=k, topology="dense")
    plain = swarm_env.parallel_env(topology="dense")
    obs, _ = env.reset(seed=1)
    ref, _ = plain.reset(seed=1)
    f = 10  # frame size: 9 slots and a count
    o = obs["agent_3"]
    assert o.shape == (f * (k + 1) + 2 * k,)
    for j in range(k + 1):  # at reset the past is the first frame, repeated
        assert np.array_equal(o[j * f : (j + 1) * f], ref["agent_3"])
    assert np.array_equal(o[f * (k + 1) :], np.zeros(2 * k))
    frames = [ref["agent_3"]] * (k + 1)
    requests = [np.zeros(2)] * k
    rng = np.random.default_rng(2)
    for _ in range(5):
        actions = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
        obs, *_ = env.step(actions)
        ref, *_ = plain.step(actions)
        a = actions["agent_3"].astype(np.float64)
        frames = [ref["agent_3"]] + frames[:k]
        requests = [a / max(1.0, np.linalg.norm(a))] + requests[: k - 1]
        want = np.concatenate(frames + [r.astype(np.float32) for r in requests])
        assert np.array_equal(obs["agent_3"], want)
        assert env.observation_space("agent_3").contains(obs["agent_3"])


@pytest.mark.parametrize("obs_mode", ["sorted", "histogram"])
def test_observations_stay_in_their_space_on_the_boundary(obs_mode):
    env = swarm_env.parallel_env(
        topology="complete", compass=True, obs_mode=obs_mode, history=1, max_neighbors=4
    )
    obs, _ = env.reset(seed=0)
    while env.agents:  # the adversary puts ranges on V itself
        for agent, o in obs.items():
            assert o.dtype == np.float32 and env.observation_space(agent).contains(o)
        d = away_from_farthest_in_state(env)
        obs, *_ = env.step({a: d[i] for i, a in enumerate(env.agents)})
    top = np.stack(list(obs.values()))[:, -1 - 2 if obs_mode == "histogram" else 0]
    assert top.max() >= np.float32(DEFAULT_BAND.boundary_range(1.0))


# -- bad inputs ---------------------------------------------------------------------------------


def twin_envs(**options):
    a, b = swarm_env.parallel_env(**options), swarm_env.parallel_env(**options)
    a.reset(seed=5)
    b.reset(seed=5)
    return a, b


def good(env, value=0.3):
    space = env.action_space(env.possible_agents[0])
    if hasattr(space, "n"):
        return dict.fromkeys(env.agents, 1)
    return {a: np.full(space.shape, value, np.float32) for a in env.agents}


BAD_ACTIONS = [
    ("vector", {"agent_4": np.array([np.nan, 0.0])}, r"agent 'agent_4' must be finite"),
    ("vector", {"agent_2": np.array([0.0, np.inf])}, r"agent 'agent_2' must be finite"),
    ("vector", {"agent_1": np.zeros(3)}, r"agent 'agent_1' must be a real array of shape \(2,\)"),
    ("vector", {"agent_1": "left"}, r"agent 'agent_1' must be a real array"),
    ("vector", {"agent_0": None}, r"agent 'agent_0' must be a real array"),
    ("angle", {"agent_6": np.array([np.nan])}, r"agent 'agent_6' must be finite"),
    ("angle", {"agent_6": np.zeros(2)}, r"agent 'agent_6' must be a real array of shape \(1,\)"),
    ("discrete", {"agent_3": 9}, r"agent 'agent_3' must be an integer in \[0, 8\]"),
    ("discrete", {"agent_3": -1}, r"agent 'agent_3' must be an integer in \[0, 8\]"),
    ("discrete", {"agent_5": 1.5}, r"agent 'agent_5' must be an integer"),
    ("discrete", {"agent_5": np.array([1, 2])}, r"agent 'agent_5' must be an integer"),
]


@pytest.mark.parametrize("action_type, patch, message", BAD_ACTIONS)
def test_bad_actions_name_the_agent_and_leave_the_env_usable(action_type, patch, message):
    env, twin = twin_envs(action_type=action_type, compass=action_type == "vector")
    before = env.positions
    with pytest.raises(ValueError, match=message):
        env.step({**good(env), **patch})
    assert np.array_equal(env.positions, before)
    # The failed call changed nothing: the next steps are the twin's.
    for _ in range(3):
        out, ref = env.step(good(env)), twin.step(good(twin))
        assert np.array_equal(env.positions, twin.positions)
        assert out[1] == ref[1] and out[4] == ref[4]


@pytest.mark.parametrize(
    "make_actions, message",
    [
        (lambda env: {a: v for a, v in good(env).items() if a != "agent_7"}, "agent 'agent_7'"),
        (
            lambda env: {**good(env), "agent_99": np.zeros(2)},
            "unknown or finished agents: agent_99",
        ),
        (lambda env: list(good(env).values()), "actions must be a dict"),
    ],
)
def test_bad_action_dicts(make_actions, message):
    env, twin = twin_envs()
    with pytest.raises(ValueError, match=message):
        env.step(make_actions(env))
    env.step(good(env))
    twin.step(good(twin))
    assert np.array_equal(env.positions, twin.positions)


@pytest.mark.parametrize(
    "positions, message",
    [
        (np.zeros((9, 2)), r"must have shape \(n_agents, dim\) = \(10, 2\)"),
        (np.zeros((10, 3)), r"must have shape \(n_agents, dim\) = \(10, 2\)"),
        (np.arange(20.0).reshape(10, 2) * 5, r"not connected"),
        (np.full((10, 2), np.nan), r"finite"),
        ("here", r"real numbers|shape"),
    ],
)
def test_bad_reset_positions(positions, message):
    env, twin = twin_envs()
    before = env.positions
    with pytest.raises(ValueError, match=message):
        env.reset(seed=1, options={"positions": positions})
    assert np.array_equal(env.positions, before)
    env.step(good(env))
    twin.step(good(twin))
    assert np.array_equal(env.positions, twin.positions)


def test_bad_seed_and_calls_out_of_order():
    env = swarm_env.parallel_env()
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    with pytest.raises(RuntimeError, match="reset"):
        env.state()
    for seed in (-1, 1.5, "7", True):
        with pytest.raises(ValueError, match="seed must be None or an integer >= 0"):
            env.reset(seed=seed)
    with pytest.raises(ValueError, match="options must be a dict"):
        env.reset(options=[1])
    env.reset(seed=np.int64(3), options={"something_else": 1})  # unknown option keys: ignored
    assert env.agents == env.possible_agents


def test_aec_refuses_a_bad_action_at_its_own_turn():
    aec, twin = swarm_env.env(), swarm_env.env()
    aec.reset(seed=3)
    twin.reset(seed=3)
    good_action = np.full(2, 0.5, np.float32)
    for agent in ["agent_0", "agent_1"]:
        assert aec.agent_selection == agent
        aec.step(good_action)
    assert aec.agent_selection == "agent_2"
    with pytest.raises(ValueError, match="agent 'agent_2' must be finite"):
        aec.step(np.array([np.nan, 0.0], np.float32))
    assert aec.agent_selection == "agent_2"  # not queued: agent_2 acts again
    for _ in range(8):
        aec.step(good_action)
    for _ in range(10):
        twin.step(good_action)
    assert np.array_equal(aec.unwrapped.positions, twin.unwrapped.positions)
    assert aec.unwrapped.cycle == 1


def test_batched_encodings_are_the_environments_observations():
    from swarm_env.task.observations import histogram_observations, sorted_observations

    pos = get_topology("medium").sample(np.random.default_rng(8), 6, 10, 2, 1.5)
    sorted_batch = sorted_observations(pos, 1.5)
    hist_batch = histogram_observations(pos, 1.5, bins=7)
    assert sorted_batch.shape == (6, 10, 10) and hist_batch.shape == (6, 10, 9)
    assert sorted_observations(pos, 1.5, max_neighbors=3).shape == (6, 10, 4)
    envs = {
        "sorted": (swarm_env.parallel_env(visibility=1.5, topology="medium"), sorted_batch),
        "histogram": (
            swarm_env.parallel_env(visibility=1.5, topology="medium", obs_mode="histogram", bins=7),
            hist_batch,
        ),
    }
    for env, batch in envs.values():
        for b in range(6):
            obs, _ = env.reset(options={"positions": pos[b]})
            assert np.array_equal(np.stack([obs[a] for a in env.possible_agents]), batch[b])
