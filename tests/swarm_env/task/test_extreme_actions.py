"""Huge, tiny and mixed finite actions in every action type, frame, mode and adapter.

A finite action is always projected onto the unit ball (or refused with the state untouched):
the step returns, positions stay finite, no edge is lost where the shield is exact, every agent
moves at most its radius. Ordinary actions (finite squared norms) keep their bits. The kernels
terminate on requests that are not finite (an agent given one stays), and a refused step, in
every adapter, changes nothing.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import swarm_env
from swarm_env.envs.batch import SwarmBatch
from swarm_env.sim import core, grid, kernels
from swarm_env.sim.band import DEFAULT_BAND
from swarm_env.task.actions import (
    AngleAction,
    DiscreteAction,
    VectorAction,
    draw_body_frames,
    shorten_huge,
    to_world,
)
from tests.conftest import independent_edges, random_tree_configuration

BIG = np.finfo(np.float64).max  # 1.7976931348623157e308
TINY = 5e-324  # the smallest subnormal

SPECIAL = [
    BIG,
    -BIG,
    1.7e308,
    -1.7e308,
    1e308,
    1.3e154,
    -1.4e154,
    1e200,
    TINY,
    -TINY,
    2.2e-308,
    1.0,
    -1.0,
    0.0,
    -0.0,
]
"""Values at the edges of float64: the largest, squares that just overflow, subnormals."""

extreme = st.one_of(
    st.sampled_from(SPECIAL),
    st.floats(allow_nan=False, allow_infinity=False),  # the whole range, subnormals included
)


def extreme_actions(rows: int, width: int):
    return hnp.arrays(np.float64, (rows, width), elements=extreme)


FIXED = settings(derandomize=True, max_examples=25, deadline=None)


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint64)


# -- the decoders and the rotation: projected, finite, the same bits for ordinary rows ----------


def direction(v: np.ndarray) -> np.ndarray:
    """Unit rows (zero rows stay zero), scaled by the largest component first (no overflow)."""
    big = np.abs(v).max(axis=-1, keepdims=True)
    v = np.divide(v, big, out=np.zeros_like(v), where=big > 0)
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, norm, out=np.zeros_like(v), where=norm > 0)


@FIXED
@given(extreme_actions(6, 2), st.integers(0, 2**32 - 1))
def test_to_world_of_finite_vectors_is_finite_and_keeps_the_direction(body, seed):
    frames = draw_body_frames(np.random.default_rng(seed), 6, 2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warning either
        out = to_world(frames, body)  # compiled
        broadcast = to_world(frames[:1], body)  # numpy, broadcasting one frame
    assert np.isfinite(out).all() and np.isfinite(broadcast).all()
    for got, f in ((out, frames), (broadcast, np.broadcast_to(frames[:1], frames.shape))):
        want = direction(np.einsum("...ij,...j->...i", f, direction(body)))
        # A component below the other's precision (relative 1e-300) may vanish on the way.
        keep = np.abs(body).max(axis=1) > 1e-290
        assert np.allclose(direction(got)[keep], want[keep], rtol=0, atol=1e-12)


def in_order(frames, body):
    """``frames @ body`` with the products summed over the body axes in order (x, y, z)."""
    x, y, z = (frames[..., :, k] * body[..., k, None] for k in range(3))
    return (x + y) + z


@FIXED
@given(extreme_actions(5, 3), st.integers(0, 2**32 - 1))
def test_to_world_in_3d_is_finite(body, seed):
    frames = draw_body_frames(np.random.default_rng(seed), 5, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = to_world(frames, body)
    assert np.isfinite(out).all()
    # Rows far from overflow keep the bits of the products summed in order.
    calm = np.abs(body).max(axis=1) < 1e150
    assert np.array_equal(bits(out[calm]), bits(in_order(frames, body)[calm]))


@FIXED
@given(
    hnp.arrays(np.float64, (8, 2), elements=st.floats(-1e150, 1e150)),
    hnp.arrays(np.float64, (4, 3), elements=st.floats(-1e150, 1e150)),
    st.integers(0, 2**32 - 1),
)
def test_ordinary_requests_keep_their_bits(body2, body3, seed):
    """Squared norms finite: the decoders return the actions themselves, and the rotation is the
    formula it always was (the compiled 2-D path and numpy's)."""
    rng = np.random.default_rng(seed)
    for body in (body2, body3):
        assert VectorAction(body.shape[1]).decode(body) is body or np.array_equal(
            bits(VectorAction(body.shape[1]).decode(body)), bits(body)
        )
        assert shorten_huge(body) is body
    f2 = draw_body_frames(rng, 8, 2)
    expect = f2[..., :, 0] * body2[..., 0, None] + f2[..., :, 1] * body2[..., 1, None]
    assert np.array_equal(bits(to_world(f2, body2)), bits(expect))
    f3 = draw_body_frames(rng, 4, 3)
    assert np.array_equal(bits(to_world(f3, body3)), bits(in_order(f3, body3)))
    # The same value as einsum's, whose order of the three products is its loops' own.
    assert np.allclose(to_world(f3, body3), np.einsum("...ij,...j->...i", f3, body3), rtol=1e-15)


@FIXED
@given(extreme_actions(6, 2), extreme_actions(6, 3))
def test_shortening_a_huge_request_moves_the_agent_by_the_same_bits(req2, req3):
    """``shorten_huge`` divides a row whose squared norm overflows by its largest component, as
    the step itself does: the core's step of the shortened requests equals that of the raw ones
    bit for bit (so the compass frame's results are those it had)."""
    rng = np.random.default_rng(3)
    for req in (req2, req3):
        dim = req.shape[1]
        pos = random_tree_configuration(rng, 1, 6, dim, 1.0)
        short = shorten_huge(req)
        assert np.isfinite((short * short).sum(axis=1)).all()
        assert (np.abs(short).max(axis=1) <= np.maximum(np.abs(req).max(axis=1), 1.0)).all()
        a = core.step(pos, req[None])
        b = core.step(pos, short[None])
        assert np.array_equal(bits(a.positions), bits(b.positions))
        assert np.array_equal(bits(a.radius), bits(b.radius))


def test_a_shortened_request_is_a_copy_and_spares_the_callers_array():
    req = np.array([[1.7e308, -1.7e308], [0.5, 0.25]])
    kept = req.copy()
    out = VectorAction(2).decode(req)
    assert np.array_equal(req, kept)
    assert np.array_equal(out, [[1.0, -1.0], [0.5, 0.25]])


def test_angle_actions_far_beyond_the_box_head_along_zero():
    """Every float with ``|a| >= 2**53`` is an even integer: ``pi a`` is a whole number of
    turns. Without that rule ``pi * 1.7e308`` overflows and its cosine is NaN."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = AngleAction(2).decode(np.array([[1.7e308], [-BIG], [2.0**53], [0.5], [TINY]]))
    assert np.array_equal(out[:3], [[1.0, 0.0]] * 3)
    angle = np.array([0.5, TINY]) * math.pi
    assert np.array_equal(out[3:], np.stack([np.cos(angle), np.sin(angle)], -1))


@pytest.mark.parametrize("value", [1e308, -1e308, 1e19, 9.5, 2.5])
def test_discrete_floats_out_of_the_table_are_refused_without_an_overflowing_cast(value):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=r"action of slot 1 must be an integer in \[0, 8\]"):
            DiscreteAction(2).decode(np.array([1.0, value]))


def test_the_history_records_a_huge_request_projected():
    """``history`` holds the request the shield used: unit length along the action, not zero
    (``1.7e308 ** 2`` overflows)."""
    env = swarm_env.parallel_env(n_agents=6, topology="complete", history=1, compass=True)
    env.reset(seed=0)
    actions = {a: np.array([1.7e308, -1.7e308]) for a in env.agents}
    obs, *_ = env.step(actions)
    past = obs["agent_0"][-2:]
    assert np.allclose(past, [math.sqrt(0.5), -math.sqrt(0.5)], atol=1e-7)


# -- the kernels terminate on requests that are not finite ---------------------------------------


def _outs(batch, n, dim):
    return (
        np.empty((batch, n, dim)),
        np.empty((batch, n)),
        np.empty((batch, n)),
        np.zeros((batch, n)),
        np.empty(batch, dtype=np.int64),
        np.empty(batch, dtype=np.int64),
        np.empty(batch, dtype=np.int64),
        np.empty(batch, dtype=bool),
    )


@pytest.mark.parametrize("n", [12, 200])  # the all-pairs kernel, then the grid
@pytest.mark.parametrize("dim", [2, 3])
def test_the_shielded_kernels_keep_an_agent_with_a_request_that_is_not_finite(n, dim, rng):
    pos = random_tree_configuration(rng, 1, n, dim, 1.0, reach=0.6)
    req = rng.normal(size=(1, n, dim))
    req[0, 0] = np.nan
    req[0, 1] = np.inf
    req[0, 2, 0] = -np.inf
    req[0, 3] = [BIG] * dim  # finite: projected
    vis_sq = core.range_sq_threshold(1.0)
    args = (
        pos,
        req,
        np.ones(1, dtype=bool),
        kernels.shield.EVERYONE,
        1.0,
        vis_sq,
        DEFAULT_BAND.margin,
        DEFAULT_BAND.boundary_range(1.0),
    )
    for kernel in (kernels.shield.shielded_step, grid.shielded_step):
        outs = _outs(1, n, dim)
        if kernel is grid.shielded_step:
            kernel(*args, grid.REACH, *outs)
        else:
            kernel(*args, *outs)
        new, radius, lost = outs[0], outs[1], outs[4]
        assert np.isfinite(new).all()
        assert np.array_equal(new[0, :3], pos[0, :3])  # stayed
        assert lost[0] == 0
        assert not (independent_edges(pos, 1.0) & ~independent_edges(new, 1.0)).any()
        step = np.linalg.norm(new - pos, axis=-1)
        assert (step <= radius * (1 + 1e-12) + 1e-15).all()
        if radius[0, 3] > 0:
            assert step[0, 3] > 0.5 * radius[0, 3]  # the huge finite one moved


def test_the_unshielded_kernel_keeps_an_agent_with_a_request_that_is_not_finite(rng):
    pos = random_tree_configuration(rng, 1, 8, 2, 1.0)
    req = rng.normal(size=(1, 8, 2))
    req[0, 0] = [np.nan, 0.0]
    req[0, 1] = [np.inf, np.inf]
    req[0, 2] = [BIG, -BIG]
    new = np.empty_like(pos)
    lost, gained = np.empty(1, dtype=np.int64), np.empty(1, dtype=np.int64)
    by_agent = np.empty((1, 8), dtype=np.int64)
    radius = np.full((1, 8), 0.3)
    kernels.shield.free_step(
        pos, req, radius, core.range_sq_threshold(1.0), new, lost, gained, by_agent
    )
    assert np.isfinite(new).all()
    assert np.array_equal(new[0, :2], pos[0, :2])
    assert np.linalg.norm(new[0, 2] - pos[0, 2]) == pytest.approx(0.3, rel=1e-12)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_the_grid_index_refuses_a_coordinate_that_is_not_finite(bad, rng):
    pos = rng.normal(size=(2, 40))
    pos[1, 7] = bad
    g = grid._alloc(2, 40)
    with pytest.raises(ValueError, match="grid index: coordinates must be finite"):
        grid._build(pos, 1.0 + grid.SIDE_SLACK, *g)


def test_the_rotation_kernel_rotates_an_overflowing_row_at_a_quarter(rng):
    frames = draw_body_frames(rng, 3, 2)
    body = np.array([[BIG, BIG], [BIG, -BIG], [0.25, 0.5]])
    out = np.empty((3, 2))
    kernels.geometry.rotate_2d(frames, body, out)
    quarter = frames[:, :, 0] * (body[:, 0, None] * 0.25) + frames[:, :, 1] * (
        body[:, 1, None] * 0.25
    )
    with np.errstate(over="ignore"):
        plain = frames[:, :, 0] * body[:, 0, None] + frames[:, :, 1] * body[:, 1, None]
    assert np.isfinite(out).all()
    assert np.array_equal(bits(out[:2]), bits(quarter[:2]))
    assert np.array_equal(bits(out[2]), bits(plain[2]))


# -- every mode: huge actions projected, nothing lost, state consistent --------------------------

MODES = {
    "default": {},
    "dim3": {"dim": 3},
    "compass": {"compass": True},
    "angle": {"action_type": "angle"},
    "range_noise": {"range_noise": 0.05},
    "quantized": {"range_noise": 0.1, "noise_model": "quantized", "noise_margin": 0.6},
    "no_shield": {"shield": False, "max_step": 0.5},
    "no_shield_3d": {"shield": False, "dim": 3},
    "asynchrony": {"activation": 0.5},
    "sequential": {"activation": "sequential", "dim": 3},
    "band": {"band_margin": 0.0},
    "history": {"history": 2, "dim": 3},
    "grid": {"n_agents": 200, "topology": "geometric"},
    "grid3d": {"n_agents": 200, "topology": "geometric", "dim": 3},
    "grid_async": {"n_agents": 200, "topology": "geometric", "activation": 0.5},
}
SLOW_MODES = {"grid", "grid3d", "grid_async"}
_BATCHES: dict[str, SwarmBatch] = {}


def batch_of(mode: str) -> SwarmBatch:
    if mode not in _BATCHES:
        kw = {"n_agents": 8, "topology": "sparse", "max_cycles": 50, **MODES[mode]}
        _BATCHES[mode] = SwarmBatch(2, **kw)
    return _BATCHES[mode]


def check_round(batch: SwarmBatch, actions: np.ndarray, seed: int) -> None:
    """Reset both swarms with ``seed``, step once with ``actions`` and check everything."""
    batch.seed([seed + k for k in range(batch.num_swarms)])
    batch.reset_swarms()
    state, engine = batch.swarms, batch.engine
    before = state.positions.copy()
    if engine.dynamics.exact:
        bound = engine.range_view(before).radius.copy()
    elif engine.dynamics.shield:
        bound = state.view.radius.copy()  # the robust radius of the measured ranges
    else:
        bound = np.full(before.shape[:2], engine.dynamics.max_step * engine.visibility)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow or invalid-value warning on the way
        obs, rewards, terminated, truncated = batch.step(actions)
    after = state.positions
    assert np.isfinite(after).all()
    assert np.isfinite(obs).all() and np.isfinite(rewards).all()
    assert np.isfinite(state.diameter).all()
    assert (state.cycle == 1).all()
    step = np.linalg.norm(after - before, axis=-1)
    slack = 4 * np.finfo(float).eps * np.abs(before).max()
    assert (step <= bound * (1 + 1e-12) + slack).all()
    adj0, adj1 = independent_edges(before, 1.0), independent_edges(after, 1.0)
    assert (state.edges == adj1.sum(axis=(1, 2)) // 2).all()
    lost = (adj0 & ~adj1).sum(axis=(1, 2)) // 2
    assert (state.edges_lost == lost).all()
    if engine.dynamics.exact:
        assert (lost == 0).all() and state.connected.all()


def mode_actions(mode: str):
    batch = batch_of(mode)
    rows = batch.num_swarms * batch.options.n_agents
    return extreme_actions(
        rows, 1 if MODES[mode].get("action_type") == "angle" else batch.options.dim
    )


def _mode_test(mode: str, examples: int):
    @settings(derandomize=True, max_examples=examples, deadline=None)
    @given(actions=mode_actions(mode), seed=st.integers(0, 2**16))
    def run(actions, seed):
        check_round(batch_of(mode), actions, seed)

    return run


@pytest.mark.parametrize("mode", sorted(set(MODES) - SLOW_MODES))
def test_huge_actions_in_every_small_mode(mode):
    _mode_test(mode, 12)()


@pytest.mark.slow
@pytest.mark.parametrize("mode", sorted(MODES))
def test_huge_actions_in_every_mode_many_examples(mode):
    _mode_test(mode, 15 if mode in SLOW_MODES else 60)()


@pytest.mark.slow
@pytest.mark.parametrize("mode", sorted(SLOW_MODES))
def test_huge_actions_on_the_grid_the_issues_example(mode):
    """The reported case: ``[1.7e308, 1.7e308]`` for every agent (it segfaulted or raised)."""
    batch = batch_of(mode)
    actions = np.full((batch.num_swarms * batch.options.n_agents, batch.options.dim), 1.7e308)
    for seed in (0, 1):
        check_round(batch, actions, seed)


@pytest.mark.parametrize("mode", ["default", "dim3", "range_noise", "no_shield"])
def test_the_issues_example_in_the_small_modes(mode):
    batch = batch_of(mode)
    check_round(
        batch, np.full((batch.num_swarms * batch.options.n_agents, batch.options.dim), 1.7e308), 0
    )


def test_discrete_actions_in_every_frame():
    for kw in ({}, {"dim": 3}, {"compass": True}):
        batch = SwarmBatch(2, n_agents=8, topology="sparse", action_type="discrete", **kw)
        check_round(batch, np.arange(16) % 9, 0)


# -- every adapter ---------------------------------------------------------------------------

ROWS_2D = np.array(
    [
        [1.7e308, 1.7e308],
        [-BIG, BIG],
        [BIG, TINY],
        [TINY, -TINY],
        [0.0, -0.0],
        [1.3e154, 1.3e154],
        [-1e200, 3.0],
        [0.6, 0.8],
        [BIG, -BIG],
        [2.0, 0.0],
    ]
)


def test_parallel_env_projects_huge_actions():
    env = swarm_env.parallel_env(n_agents=10, topology="sparse")
    _, infos = env.reset(seed=1)
    radius = np.array([infos[a]["certified_radius"] for a in env.agents])
    before = env.positions.copy()
    obs, rewards, _, _, infos = env.step(dict(zip(env.agents, ROWS_2D, strict=True)))
    assert np.isfinite(env.positions).all()
    step = np.linalg.norm(env.positions - before, axis=-1)
    assert (step <= radius * (1 + 1e-12) + 1e-15).all()
    assert (step[[0, 1, 2, 5, 6, 8]] >= 0.999 * radius[[0, 1, 2, 5, 6, 8]]).all()  # full radius
    assert infos["agent_0"]["edges_lost"] == 0 and infos["agent_0"]["connected"]
    assert all(np.isfinite(o).all() for o in obs.values())


def test_aec_env_projects_huge_actions():
    env = swarm_env.env(n_agents=10, topology="sparse", dim=3)
    env.reset(seed=2)
    rows = iter(np.concatenate([ROWS_2D, ROWS_2D[:, :1]], axis=1))
    for _ in range(10):
        env.step(next(rows))
    positions = env.unwrapped.positions
    assert np.isfinite(positions).all()
    assert env.unwrapped.cycle == 1
    assert env.infos["agent_0"]["edges_lost"] == 0


def test_vector_envs_project_huge_actions():
    pytest.importorskip("stable_baselines3")
    from swarm_env.envs.sb3 import MixedSizeVecEnv, SwarmVecEnv

    venv = SwarmVecEnv(2, n_agents=5, topology="complete")
    venv.reset()
    obs, rewards, dones, infos = venv.step(ROWS_2D)
    assert np.isfinite(obs).all() and np.isfinite(venv.batch.positions).all()
    assert (venv.batch.edges_lost == 0).all()
    mixed = MixedSizeVecEnv(
        [4, 6], num_swarms=1, topology="complete", obs_mode="sorted", max_neighbors=5
    )
    mixed.reset()
    obs, *_ = mixed.step(ROWS_2D)
    assert np.isfinite(obs).all()
    for part in mixed.parts:
        assert np.isfinite(part.batch.positions).all() and (part.batch.cycle == 1).all()


# -- a refused step changes nothing ------------------------------------------------------------


def snapshot(state) -> dict:
    return {
        "positions": state.positions.copy(),
        "cycle": state.cycle.copy(),
        "edges": state.edges.copy(),
        "diameter": state.diameter.copy(),
        "observations": state.history.observations(),
        "rngs": [g.bit_generator.state for g in state.rngs],
    }


def assert_unchanged(state, snap) -> None:
    now = snapshot(state)
    for key in ("positions", "cycle", "edges", "diameter", "observations"):
        assert np.array_equal(
            bits(now[key].astype(np.float64)), bits(snap[key].astype(np.float64))
        ), key
    assert now["rngs"] == snap["rngs"]


@pytest.mark.parametrize(
    "mode", ["default", "range_noise", "no_shield", "asynchrony", "grid_async", "angle"]
)
def test_a_refused_batch_step_changes_nothing(mode):
    batch = batch_of(mode)
    batch.seed([4, 5])
    batch.reset_swarms()
    rows, width = (
        batch.num_swarms * batch.options.n_agents,
        1 if mode == "angle" else batch.options.dim,
    )
    batch.step(np.zeros((rows, width)))
    snap = snapshot(batch.swarms)
    bad = np.zeros((rows, width))
    bad[3, 0] = np.nan
    for actions, message in (
        (bad, "must be finite"),
        (np.zeros((rows - 1, width)), rf"actions must have shape \({rows}, {width}\)"),
        (np.zeros((rows + 1, width)), rf"actions must have shape \({rows}, {width}\)"),
    ):
        with pytest.raises(ValueError, match=message):
            batch.step(actions)
        assert_unchanged(batch.swarms, snap)
    with pytest.raises(ValueError, match="requests must be finite"):
        world = np.zeros(batch.positions.shape)
        world[1, 2, 0] = np.inf
        batch.engine.advance(batch.swarms, world)
    assert_unchanged(batch.swarms, snap)


def test_a_refused_parallel_or_aec_step_changes_nothing():
    env = swarm_env.parallel_env(n_agents=8, topology="sparse", range_noise=0.05)
    env.reset(seed=3)
    snap, agents = snapshot(env.swarms), list(env.agents)
    actions = {a: np.zeros(2) for a in env.agents}
    actions["agent_5"] = np.array([np.inf, 1.0])
    with pytest.raises(ValueError, match="agent 'agent_5' must be finite"):
        env.step(actions)
    assert_unchanged(env.swarms, snap)
    assert env.agents == agents
    aec = swarm_env.env(n_agents=8, topology="sparse", shield=False)
    aec.reset(seed=3)
    inner = aec.unwrapped
    snap = snapshot(inner.swarms)
    aec.step(np.array([BIG, BIG]))
    with pytest.raises(ValueError, match="agent 'agent_1' must be finite"):
        aec.step(np.array([np.nan, 0.0]))
    assert aec.agent_selection == "agent_1"
    assert_unchanged(inner.swarms, snap)


def test_the_vector_env_names_the_shape_it_expects():
    """The issue's case: a ``(7, 2)`` array for 8 slots was numpy's reshape error."""
    pytest.importorskip("stable_baselines3")
    from swarm_env.envs.sb3 import MixedSizeVecEnv, SwarmVecEnv

    venv = SwarmVecEnv(2, n_agents=4, topology="complete")
    venv.reset()
    snap = snapshot(venv.batch.swarms)
    with pytest.raises(ValueError) as err:
        venv.step(np.zeros((7, 2)))
    assert str(err.value) == (
        "actions must have shape (8, 2), one row per agent of 2 swarm(s) "
        "of 4 agents; got shape (7, 2)"
    )
    assert_unchanged(venv.batch.swarms, snap)
    discrete = SwarmVecEnv(1, n_agents=4, topology="complete", action_type="discrete")
    discrete.reset()
    with pytest.raises(ValueError, match=r"actions must have shape \(4,\), one row per agent"):
        discrete.step(np.zeros(3, dtype=np.int64))
    mixed = MixedSizeVecEnv(
        [3, 4], num_swarms=1, topology="complete", obs_mode="sorted", max_neighbors=3
    )
    mixed.reset()
    snaps = [snapshot(p.batch.swarms) for p in mixed.parts]
    with pytest.raises(ValueError, match=r"actions must have shape \(7, 2\)"):
        mixed.step(np.zeros((6, 2)))
    bad = np.zeros((7, 2))
    bad[5] = np.nan  # in the second part: the first must not have moved either
    with pytest.raises(ValueError, match=r"action of slot 5 .* must be finite"):
        mixed.step(bad)
    for part, snap in zip(mixed.parts, snaps, strict=True):
        assert_unchanged(part.batch.swarms, snap)
    obs, *_ = mixed.step(np.zeros((7, 2)))  # and it goes on
    assert all((p.batch.cycle == 1).all() for p in mixed.parts)


def test_a_registered_action_type_that_decodes_to_nan_is_refused():
    from swarm_env.task.actions import ACTIONS, register_action

    class Broken(VectorAction):
        name = "broken-for-test"
        poison = True

        def decode(self, actions, name=None):
            out = super().decode(actions, name).copy()
            if Broken.poison:
                out[2] = np.nan
            out[3] = [BIG, BIG]  # finite: shortened by the engine
            return out

    register_action(Broken)
    try:
        batch = SwarmBatch(1, n_agents=8, topology="sparse", action_type="broken-for-test")
        batch.reset_swarms()
        snap = snapshot(batch.swarms)
        with pytest.raises(
            ValueError,
            match=r"'broken-for-test' decoded the action of slot 2 "
            r"\(swarm 0, agent_2\) to \[nan nan\]",
        ):
            batch.step(np.zeros((8, 2)))
        assert_unchanged(batch.swarms, snap)
        Broken.poison = False
        requests = batch.engine.requests(np.zeros((8, 2)))
        assert np.array_equal(requests[3], [1.0, 1.0])
        check_round(batch, np.zeros((8, 2)), 0)
    finally:
        del ACTIONS["broken-for-test"]
