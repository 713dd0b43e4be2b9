"""The engine: its fused round equals the core's, its state is explicit, its sizes are checked."""

import resource

import numpy as np
import pytest

import swarm_env
from swarm_env.engine import Engine
from swarm_env.envs.batch import SwarmBatch
from swarm_env.options import EnvOptions
from swarm_env.sim import core, kernels, metrics
from swarm_env.sim.band import ToleranceBand
from tests.conftest import away_from_farthest, independent_edges, random_tree_configuration


def engine(**options) -> Engine:
    return Engine(EnvOptions.from_kwargs(**options))


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("band", [ToleranceBand(), ToleranceBand(0.0, 0.0)])
def test_the_observed_round_is_the_core_step_and_range_view_bit_for_bit(dim, band, rng):
    vis = 1.7
    eng = engine(
        n_agents=9,
        dim=dim,
        visibility=vis,
        topology="complete",
        compass=True,
        band_margin=band.margin,
        band_lock=band.lock,
    )
    pos = random_tree_configuration(rng, 40, 9, dim, vis, reach=0.999)
    state = eng.new_state(40)
    eng.reset(state, None, dict(enumerate(pos)))
    for t in range(30):
        # Worst case half of the time: everybody straight away from its farthest neighbour.
        req = away_from_farthest(state.positions, vis) if t % 2 else rng.uniform(-1, 1, pos.shape)
        expect = core.step(state.positions, req, vis, band)
        view = core.range_view(expect.positions, vis, band)
        got = eng.advance(state, req, observe=True)
        assert np.array_equal(state.positions, expect.positions)
        for name in ("radius", "farthest", "edges_lost", "edges_gained", "reverted", "absorbing"):
            assert np.array_equal(getattr(got, name), getattr(expect, name)), name
        for name in ("ranges", "visible", "n_neighbors", "farthest", "radius"):
            assert np.array_equal(getattr(state.view, name), getattr(view, name)), name
        assert np.array_equal(state.diameter, metrics.normalized_diameter(expect.positions, vis))
        assert not got.edges_lost.any()
        assert (independent_edges(state.positions, vis) >= independent_edges(pos, vis)).all()
        pos = state.positions.copy()


def test_inactive_swarms_stay_and_a_copy_is_independent(rng):
    eng = engine(n_agents=6, topology="dense")
    state = eng.new_state(4)
    eng.seed(state, [1, 2, 3, 4])
    eng.reset(state)
    snapshot = state.copy()
    active = np.array([True, False, True, False])
    before = state.positions.copy()
    eng.advance(state, rng.uniform(-1, 1, (4, 6, 2)), active=active)
    assert np.array_equal(state.positions[~active], before[~active])
    assert not np.array_equal(state.positions[active], before[active])
    assert np.array_equal(snapshot.positions, before)  # the copy did not move
    assert (state.cycle == 1).all() and (snapshot.cycle == 0).all()


def test_edges_and_components_agree_with_the_graph(rng):
    vis = 1.0
    cand = rng.uniform(-1.5, 1.5, (300, 8, 2))
    edges = np.empty(300, dtype=np.int64)
    comps = np.empty(300, dtype=np.int64)
    kernels.graph.edges_and_components(cand, core.range_sq_threshold(vis), edges, comps)
    assert np.array_equal(edges, metrics.edge_count(cand, vis))
    assert np.array_equal(comps, metrics.n_components(cand, vis))
    connected = np.empty(300, dtype=bool)
    kernels.graph.is_connected(cand, core.range_sq_threshold(vis), connected)
    assert np.array_equal(connected, comps == 1)
    # The rejection sampler's test: a density in the window, and connected.
    density = edges / (8 * 7 / 2.0)
    for lo, hi in [(0.05, 0.35), (0.3, 0.6), (0.0, 1.0)]:
        ok = np.empty(300, dtype=bool)
        kernels.sampling.accepted(cand, core.range_sq_threshold(vis), lo, hi, ok)
        assert np.array_equal(ok, (density >= lo) & (density <= hi) & (comps == 1))
        first = np.empty(60, dtype=np.int64)
        kernels.sampling.first_accepted(cand, 5, core.range_sq_threshold(vis), lo, hi, first)
        rows = ok.reshape(60, 5)
        assert np.array_equal(first, np.where(rows.any(axis=1), rows.argmax(axis=1), -1))
    assert len(set(comps.tolist())) > 2  # the sample has connected and split configurations


@pytest.mark.parametrize(
    "options, what",
    [
        ({"n_agents": 100_000, "topology": "complete", "max_neighbors": 99_999}, "n_agents=100000"),
        ({"n_agents": 100_000, "range_noise": 0.01}, "n_agents=100000"),  # all pairs off the shield
        ({"n_agents": 10, "history": 10**7}, "history=10000000"),
    ],
)
def test_a_state_too_large_for_memory_is_refused_before_allocating(options, what):
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    with pytest.raises(ValueError, match=rf"{what}.*would need about .* GiB.*available"):
        swarm_env.parallel_env(**options)
    # Refused from the estimate: the process's peak memory did not grow by 100 MiB.
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak < 100 * 1024


def test_options_are_strict_about_types():
    for bad, message in [
        ({"dim": 2.0}, "dim must be 2 or 3"),
        ({"visibility": "1"}, "visibility must be a real number"),
        ({"visibility": True}, "visibility must be a real number"),
        ({"compass": 1}, "compass must be True or False"),
    ]:
        with pytest.raises(ValueError, match=message):
            EnvOptions.from_kwargs(**bad)
    with pytest.raises(TypeError, match="n_agent"):
        EnvOptions.from_kwargs(n_agent=3)
    opts = EnvOptions.from_kwargs(n_agents=np.int64(5), topology="complete")
    assert opts.n_agents == 5 and type(opts.n_agents) is int and opts.max_neighbors == 4
    assert EnvOptions.from_kwargs(**opts.as_dict()) == opts
    assert opts.replace(n_agents=7).max_neighbors == 6


@pytest.mark.parametrize(
    "action_type, action, message",
    [
        ("vector", np.array([True, False]), "agent 'agent_1' must be a real array"),
        ("vector", np.array([1 + 1j, 0]), "agent 'agent_1' must be a real array"),
        ("discrete", True, "agent 'agent_1' must be an integer"),
        ("discrete", np.bool_(True), "agent 'agent_1' must be an integer"),
    ],
)
def test_bool_and_complex_actions_are_refused(action_type, action, message):
    env = swarm_env.parallel_env(n_agents=4, topology="complete", action_type=action_type)
    env.reset(seed=0)
    good = 1 if action_type == "discrete" else np.zeros(2, np.float32)
    actions = {a: good for a in env.agents}
    actions["agent_1"] = action
    with pytest.raises(ValueError, match=message):
        env.step(actions)
    with pytest.raises(ValueError, match="bool|complex"):
        env.engine.action.decode(
            np.array([[True, False]] * 4) if action_type == "vector" else np.array([True] * 4)
        )


def test_an_episode_is_truncated_where_the_coordinate_bound_ends():
    from swarm_env.sim.core import COORDINATE_BOUND

    env = swarm_env.parallel_env(n_agents=3, topology="complete", compass=True, max_cycles=50)
    edge = COORDINATE_BOUND - 0.3  # a round moves at most V / 2: the next one crosses the bound
    start = np.array([[edge, 0.0], [edge - 0.1, 0.0], [edge - 0.05, 0.05]])
    env.reset(options={"positions": start})
    _, _, terms, truncs, _ = env.step({a: np.array([1.0, 0.0], np.float32) for a in env.agents})
    assert env.positions[:, 0].max() > COORDINATE_BOUND  # past it, not refused mid-episode
    assert all(truncs.values()) and not any(terms.values()) and not env.agents
    batch = SwarmBatch(1, n_agents=3, topology="complete", compass=True)
    batch.reset_swarms(None, {0: start})
    batch.step(np.tile([1.0, 0.0], (3, 1)))
    with pytest.raises(ValueError, match="must lie within"):  # going on past the end: refused
        batch.step(np.tile([1.0, 0.0], (3, 1)))


@pytest.mark.parametrize("dim", [2, 3])
def test_uniform_in_ball_is_numpys_formula_bit_for_bit(dim):
    # The starts of every study depend on these bits: the compiled placement must not move them.
    from swarm_env.task.topologies import uniform_in_ball

    rng = np.random.default_rng(5)
    direction = rng.standard_normal((3000, 12, dim))
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    expect = direction * (1.8 * rng.random((3000, 12)) ** (1.0 / dim))[..., None]
    assert np.array_equal(uniform_in_ball(np.random.default_rng(5), (3000, 12), dim, 1.8), expect)


def test_outrank_is_the_stable_descending_rank_and_ignores_what_lies_past_the_row(rng):
    from numba import njit

    from swarm_env.sim.simd import LANES, outrank

    @njit
    def ranks(row, m):
        out = np.empty(m, dtype=np.int64)
        for j in range(m):
            out[j] = 0
            for c in range((m + LANES - 1) // LANES):
                out[j] += outrank(row, c * LANES, row[j], j, m)
        return out

    for m in range(70):
        row = np.full(m + LANES, 9.0, dtype=np.float32)  # larger than any value: never counted
        row[:m] = rng.choice([0.1, 0.2, 0.3, 0.5], m)
        expect = np.empty(m, dtype=np.int64)
        expect[np.argsort(-row[:m], kind="stable")] = np.arange(m)
        assert np.array_equal(ranks(row, m), expect), m


def test_sorted_frames_rank_ties_and_every_row_length_like_a_sort(rng):
    # Hand-made views: rows of every length from 0 to 80 visible ranges (one chunk of 16
    # compares, several, and past the ranking limit), with many exact ties, and ranges that are
    # distinct in float64 but equal in float32; fewer slots than neighbours for some.
    from swarm_env.sim.kernels.frames import _RANK_UP_TO, SENTINEL, _sorted_frames

    n = 82
    assert n - 1 > _RANK_UP_TO
    ranges = rng.choice([0.25, 0.5, 0.75, 0.5 + 2.0**-40], (3, n, n)) * 1.3
    ranges[1] = rng.random((n, n)) * 1.3
    visible = np.zeros((3, n, n), dtype=bool)
    for b in range(3):
        for i in range(n):
            m = (i + 27 * b) % n
            visible[b, i, rng.permutation(n)[:m]] = True
    counts = visible.sum(axis=2)
    for slots in (n - 1, 20):
        out = np.empty((3, n, slots + 1), dtype=np.float32)
        _sorted_frames(ranges, visible, counts, 1.3, n - 1.0, out)
        for b in range(3):
            for i in range(n):
                seen = np.sort(ranges[b, i][visible[b, i]] / 1.3)[::-1][:slots]
                expect = np.full(slots, SENTINEL, dtype=np.float32)
                expect[: seen.size] = seen.astype(np.float32)
                assert np.array_equal(out[b, i, :slots], expect), (b, i, slots)
                assert out[b, i, slots] == np.float32(counts[b, i] / (n - 1.0))


@pytest.mark.parametrize("n, reach", [(10, 0.9), (30, 0.9), (30, 0.01), (70, 0.01)])
def test_sorted_frames_are_the_sorted_visible_ranges(n, reach, rng):
    # Few neighbours are placed at their rank (one chunk of 16 compares, or several: 30 agents
    # within V have 29 each), many (70 agents within V: 69 each) are sorted: each gives the
    # descending multiset.
    from swarm_env.sim.kernels.frames import _RANK_UP_TO, SENTINEL
    from swarm_env.task.observations import encode_frames

    pos = random_tree_configuration(rng, 20, n, 2, 1.0, reach=reach)
    view = core.range_view(pos, 1.0)
    if reach < 0.1:  # every agent sees every other: the path named above is the one tested
        assert (view.n_neighbors == n - 1).all()
        assert (n - 1 > _RANK_UP_TO) == (n == 70)
    frames = encode_frames(view, 1.0, "sorted", max_neighbors=n // 2)
    adj = independent_edges(pos, 1.0)
    dist = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)
    for b in range(20):
        for i in range(n):
            seen = np.sort(dist[b, i][adj[b, i]])[::-1][: n // 2].astype(np.float32)
            row = frames[b, i, : n // 2]
            assert np.array_equal(row[: seen.size], seen)
            assert (row[seen.size :] == SENTINEL).all()


def test_to_world_compiled_is_numpy_bit_for_bit(rng):
    from swarm_env.task.actions import draw_body_frames, to_world

    frames = draw_body_frames(rng, 600, 2).reshape(20, 30, 2, 2)
    body = rng.uniform(-1, 1, (20, 30, 2)) * np.exp(rng.uniform(-30, 30, (20, 30, 1)))
    expect = frames[..., :, 0] * body[..., 0, None] + frames[..., :, 1] * body[..., 1, None]
    assert np.array_equal(to_world(frames, body), expect)
    assert np.array_equal(to_world(frames, body), np.einsum("...ij,...j->...i", frames, body))
    # Strided inputs (made contiguous) and broadcasting (numpy's own path) give it too.
    assert np.array_equal(to_world(frames[:, ::2], body[:, ::2]), expect[:, ::2])
    assert np.array_equal(
        to_world(frames[:1], body),
        frames[:1, ..., :, 0] * body[..., 0, None] + frames[:1, ..., :, 1] * body[..., 1, None],
    )
