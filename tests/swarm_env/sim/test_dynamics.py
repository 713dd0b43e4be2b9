"""Beyond the idealised model: range noise, the robust radius, asynchronous activation, the
unshielded mode, the loss penalty. Statistical tests use fixed seeds and state their tolerance
in standard errors (SE)."""

import math

import numpy as np
import pytest

import swarm_env
from swarm_env.engine import Engine
from swarm_env.options import EnvOptions
from swarm_env.sim import core, kernels
from swarm_env.sim.dynamics import Dynamics, loss_bound
from tests.conftest import away_from_farthest, independent_edges, random_tree_configuration


def engine(**options) -> Engine:
    return Engine(EnvOptions.from_kwargs(**options))


def started(eng: Engine, swarms: int, seed: int = 0, positions=None):
    state = eng.new_state(swarms)
    eng.seed(state, range(seed, seed + swarms))
    eng.reset(state, None, positions)
    return state


def true_ranges(pos: np.ndarray) -> np.ndarray:
    return np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=-1)


# -- bad input ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "options, message",
    [
        ({"range_noise": -0.1}, "range_noise must be a finite number >= 0"),
        ({"range_noise": math.nan}, "range_noise must be a finite number >= 0"),
        ({"range_noise": 0.1, "noise_margin": -1}, "noise_margin must be a finite number >= 0"),
        ({"range_noise": 0.1, "noise_model": "laplace"}, "noise_model must be one of"),
        ({"activation": 0.0}, r"activation must lie in \(0, 1\]"),
        ({"activation": 1.5}, r"activation must lie in \(0, 1\]"),
        ({"activation": "round-robin"}, "activation must be a probability"),
        ({"activation": True}, "activation must be a probability"),
        ({"shield": False, "max_step": 0.0}, r"max_step must lie in \(0, 1\]"),
        ({"shield": False, "max_step": -1.0}, r"max_step must lie in \(0, 1\]"),
        ({"shield": "no"}, "shield must be True or False"),
        ({"loss_penalty": 1.0}, "loss_penalty has no effect: with exact ranges and the shield"),
        ({"loss_penalty": -1.0, "shield": False}, "loss_penalty must be a finite number >= 0"),
        ({"shield": False, "penalty": "net_losses"}, "penalty='net_losses' has no effect"),
        ({"shield": False, "loss_penalty": 1.0, "penalty": "edges"}, "penalty must be one of"),
        # Options that the setting makes meaningless say so instead of being ignored.
        ({"noise_margin": 2.0}, "noise_margin has no effect with range_noise=0"),
        ({"noise_model": "quantized"}, "noise_model='quantized' has no effect with range_noise=0"),
        ({"max_step": 0.3}, "max_step applies only with shield=False"),
        ({"shield": False, "range_noise": 0.1, "noise_margin": 1.0}, "noise_margin shrinks"),
    ],
)
def test_bad_options_are_one_line_errors_naming_the_option(options, message):
    with pytest.raises(ValueError, match=message) as err:
        swarm_env.parallel_env(**options)
    assert "\n" not in str(err.value)


def test_the_cli_refuses_a_meaningless_option(tmp_path, capsys):
    from swarm_env.run.cli import main

    code = main(
        [
            "topology",
            "--runs",
            "2",
            "--rounds",
            "2",
            "--noise-margin",
            "1",
            "--out",
            str(tmp_path / "x"),
            "--no-progress",
        ]
    )
    assert code == 2
    assert "noise_margin has no effect with range_noise=0" in capsys.readouterr().err


def test_defaults_are_the_idealised_model():
    d = EnvOptions().dynamics
    assert d == Dynamics() and d.ideal and d.exact and d.describe() == {}
    assert Dynamics(shield=False).max_step == 0.5
    assert Dynamics(shield=False).describe() == {"shield": False, "max_step": 0.5}


# -- activation -----------------------------------------------------------------------------------


@pytest.mark.parametrize("dim", [2, 3])
def test_a_mask_of_every_agent_is_the_synchronous_kernel_bit_for_bit(dim, rng):
    vis = 1.3
    pos = random_tree_configuration(rng, 30, 8, dim, vis, reach=0.999)
    req = away_from_farthest(pos, vis)
    outs = []
    for moving in (kernels.shield.EVERYONE, np.ones((30, 8), dtype=bool)):
        out = core.StepResult.empty(np.empty_like(pos))
        kernels.shield.shielded_step(
            pos,
            req,
            np.ones(30, dtype=bool),
            moving,
            vis,
            core.range_sq_threshold(vis),
            1e-10,
            vis * (1 - 1e-9),
            out.positions,
            out.radius,
            out.farthest,
            out.farthest_next,
            out.edges_lost,
            out.edges_gained,
            out.reverted,
            out.absorbing,
        )
        outs.append(out)
    for name in ("positions", "radius", "farthest", "farthest_next", "edges_gained", "absorbing"):
        assert np.array_equal(getattr(outs[0], name), getattr(outs[1], name)), name


@pytest.mark.parametrize("activation", [0.3, 0.8, "sequential"])
def test_asynchronous_activation_loses_no_edge_under_worst_case_moves(activation, rng):
    eng = engine(n_agents=9, topology="sparse", compass=True, activation=activation)
    state = started(eng, 40, seed=3)
    for t in range(150):
        before = state.positions.copy()
        radius = state.view.radius.copy()
        adj = independent_edges(before, 1.0)
        req = away_from_farthest(before, 1.0) if t % 2 else rng.uniform(-1, 1, before.shape)
        eng.advance(state, req, observe=True)
        assert not (adj & ~independent_edges(state.positions, 1.0)).any()
        moved = (state.positions != before).any(axis=2)
        if activation == "sequential":
            assert (moved.sum(axis=1) <= 1).all()
        # Nobody moves further than its certified radius.
        step = np.linalg.norm(state.positions - before, axis=2)
        assert (step <= radius + 1e-12).all()  # up to the rounding of the coordinates
    assert state.edges_lost.sum() == 0 and state.connected.all()


@pytest.mark.parametrize("p", [0.25, 0.7])
def test_each_agent_moves_with_probability_p(p):
    # Agents far apart (radius 1/2 each, nobody locked) and a request of 1: an agent moved iff
    # it was activated. Over 40 swarms x 10 agents x 100 rounds the fraction is p within 4 SE.
    eng = engine(n_agents=10, topology="path", compass=True, activation=p)
    state = started(eng, 40, seed=1)
    moves, chances = 0, 0
    for _ in range(100):
        before = state.positions.copy()
        free = state.view.radius > 0
        eng.advance(state, np.tile([1.0, 0.0], (40, 10, 1)), observe=True)
        moves += ((state.positions != before).any(axis=2) & free).sum()
        chances += free.sum()
    se = math.sqrt(p * (1 - p) / chances)
    assert abs(moves / chances - p) < 4 * se, (moves / chances, p, se)


def test_sequential_activation_draws_the_agent_uniformly():
    eng = engine(
        n_agents=5, topology="complete", compass=True, activation="sequential", max_cycles=10_000
    )
    state = started(eng, 200, seed=2)
    counts = np.zeros(5)
    for _ in range(20):
        before = state.positions.copy()
        eng.advance(state, np.tile([1.0, 0.0], (200, 5, 1)), observe=True)
        moved = (state.positions != before).any(axis=2)
        assert (moved.sum(axis=1) <= 1).all()
        counts += moved.sum(axis=0)
    # Each agent moves in a fifth of the (swarm, round) pairs where somebody moved: 4 SE each.
    total = counts.sum()
    se = math.sqrt(0.2 * 0.8 / total) * total
    assert total > 3000 and (abs(counts - total / 5) < 4 * se).all(), counts


# -- range noise ----------------------------------------------------------------------------------


def measured_errors(model: str, sigma: float, seed: int = 4):
    """(measured - true) of the visible pairs at the start, and the true ranges, per direction."""
    eng = engine(n_agents=12, topology="dense", range_noise=sigma, noise_model=model)
    state = started(eng, 300, seed=seed)
    true = true_ranges(state.positions)
    seen = state.view.visible
    return state.view.ranges[seen], true[seen], state


def test_gaussian_ranges_have_mean_zero_and_spread_sigma():
    sigma = 0.03
    got, true, _ = measured_errors("gaussian", sigma)
    keep = (true > 5 * sigma) & (true < 1 - 5 * sigma)  # no clipping within 5 sigma
    err = got[keep] - true[keep]
    m = err.size
    assert m > 5000
    assert abs(err.mean()) < 4 * sigma / math.sqrt(m)
    # The sample deviation's SE is about sigma / sqrt(2 m).
    assert abs(err.std() - sigma) < 4 * sigma / math.sqrt(2 * m)


def test_the_two_ends_of_an_edge_measure_independently():
    sigma = 0.03
    _, _, state = measured_errors("gaussian", sigma, seed=7)
    true = true_ranges(state.positions)
    err = state.view.ranges - true
    i, j = np.triu_indices(12, 1)
    seen = state.view.visible[:, i, j]
    keep = seen & (true[:, i, j] > 5 * sigma) & (true[:, i, j] < 1 - 5 * sigma)
    a, b = err[:, i, j][keep], err[:, j, i][keep]
    r = np.corrcoef(a, b)[0, 1]
    assert abs(r) < 4 / math.sqrt(a.size), r  # the SE of a correlation near 0 is 1 / sqrt(m)
    assert not np.array_equal(a, b)


def test_multiplicative_ranges_have_relative_spread_sigma():
    sigma = 0.04
    got, true, _ = measured_errors("multiplicative", sigma)
    keep = true < 1 - 5 * sigma
    rel = got[keep] / true[keep] - 1
    m = rel.size
    assert abs(rel.mean()) < 4 * sigma / math.sqrt(m)
    assert abs(rel.std() - sigma) < 4 * sigma / math.sqrt(2 * m)


@pytest.mark.slow
def test_quantized_ranges_are_the_nearest_multiple_and_deterministic():
    sigma = 0.05
    got, true, state = measured_errors("quantized", sigma)
    assert np.allclose(got / sigma, np.round(got / sigma), atol=1e-9)
    assert (np.abs(got - np.minimum(true, 1.0)) <= sigma / 2 + 1e-12).all()
    again, _, _ = measured_errors("quantized", sigma, seed=99)  # other starts, same rule
    assert again.size > 0
    # No randomness: two generators give the same measurement of the same positions.
    eng = engine(n_agents=12, topology="dense", range_noise=sigma, noise_model="quantized")
    other = eng.new_state(300)
    eng.reset(other, None, dict(enumerate(state.positions)))
    assert np.array_equal(other.view.ranges, state.view.ranges)


def test_measured_ranges_are_clipped_to_the_visibility_radius_and_radius_is_robust():
    sigma, kappa = 0.08, 1.5
    eng = engine(n_agents=10, topology="sparse", range_noise=sigma, noise_margin=kappa)
    state = started(eng, 100, seed=5)
    for _ in range(5):
        eng.advance(state, np.zeros((100, 10, 2)), observe=True)
    view = state.view
    seen = view.visible
    assert (view.ranges[seen] >= 0).all() and (view.ranges[seen] <= 1.0).all()
    assert (view.ranges[seen] == 1.0).any()  # some readings were above V and clipped
    far = np.where(seen, view.ranges, 0.0).max(axis=2)
    assert np.array_equal(view.farthest, far)
    band = EnvOptions().band
    expect = np.maximum((1.0 - far) * 0.5 - band.margin - 0.5 * kappa * sigma, 0.0)
    expect[far >= band.boundary_range(1.0)] = 0.0
    np.testing.assert_allclose(view.radius, expect, rtol=0, atol=1e-15)
    # Who is visible is still the true distance.
    assert np.array_equal(seen, independent_edges(state.positions, 1.0))


def loss_rate(kappa: float, sigma: float = 0.02, n: int = 10, seed: int = 8):
    """Edges lost and edge-rounds of 60 sparse swarms under random directions for 400 rounds."""
    extra = {"noise_margin": kappa} if kappa else {}
    eng = engine(n_agents=n, topology="sparse", compass=True, range_noise=sigma, **extra)
    state = started(eng, 60, seed=seed)
    rng = np.random.default_rng(seed)
    edge_rounds = 0
    for _ in range(400):
        edge_rounds += int(state.edges.sum())
        eng.advance(state, core.random_directions(rng, 60, n, 2), observe=True)
    return int(state.edges_lost.sum()), edge_rounds


@pytest.mark.slow
def test_losses_occur_without_a_margin_and_fall_as_it_grows():
    rates = {}
    for kappa in (0.0, 1.0, 2.0):
        lost, rounds = loss_rate(kappa)
        rates[kappa] = (lost, rounds)
        # Never above the worst-case bound (Poisson: 4 SE above it at most).
        assert lost <= loss_bound(kappa) * rounds + 4 * math.sqrt(loss_bound(kappa) * rounds)
    (l0, e0), (l1, e1), (l2, e2) = rates.values()
    assert l0 > 100  # the model is real: noise without a margin breaks edges
    # Each step down is beyond 4 SE of the difference of two Poisson rates.
    assert l0 / e0 - l1 / e1 > 4 * math.sqrt(l0 / e0**2 + l1 / e1**2)
    assert l1 / e1 - l2 / e2 > 4 * math.sqrt(l1 / e1**2 + l2 / e2**2)


def test_quantized_ranges_with_half_a_step_of_margin_lose_no_edge(rng):
    eng = engine(
        n_agents=10,
        topology="sparse",
        compass=True,
        range_noise=0.05,
        noise_model="quantized",
        noise_margin=0.6,
    )
    state = started(eng, 50, seed=9)
    for t in range(300):
        req = away_from_farthest(state.positions, 1.0) if t % 2 else rng.uniform(-1, 1, (50, 10, 2))
        eng.advance(state, req, observe=True)
    assert state.edges_lost.sum() == 0 and state.connected.all()


def test_edges_and_connectivity_follow_the_true_positions(rng):
    eng = engine(n_agents=8, topology="sparse", compass=True, range_noise=0.1)
    state = started(eng, 30, seed=10)
    lost = np.zeros(30, dtype=np.int64)
    for _ in range(60):
        before = independent_edges(state.positions, 1.0)
        eng.advance(state, rng.uniform(-1, 1, (30, 8, 2)), observe=True)
        after = independent_edges(state.positions, 1.0)
        lost += (before & ~after).sum(axis=(1, 2)) // 2
        assert np.array_equal(state.edges, after.sum(axis=(1, 2)) // 2)
        from swarm_env.sim.metrics import n_components

        assert np.array_equal(state.connected, n_components(state.positions, 1.0) == 1)
    assert np.array_equal(state.edges_lost, lost) and lost.sum() > 0


# -- the unshielded mode --------------------------------------------------------------------------


def test_unshielded_moves_are_the_fixed_step_and_losses_match_a_numpy_recount(rng):
    step = 0.3
    eng = engine(n_agents=8, topology="dense", compass=True, shield=False, max_step=step)
    state = started(eng, 40, seed=11)
    total = 0
    for _ in range(30):
        before = state.positions.copy()
        req = rng.uniform(-1.5, 1.5, before.shape)
        result = eng.advance(state, req, observe=True)
        moved = np.linalg.norm(state.positions - before, axis=2)
        length = np.minimum(np.linalg.norm(req, axis=2), 1.0)
        np.testing.assert_allclose(moved, step * length, rtol=1e-12)
        was, now = independent_edges(before, 1.0), independent_edges(state.positions, 1.0)
        broke = was & ~now
        assert np.array_equal(result.edges_lost, broke.sum(axis=(1, 2)) // 2)
        assert np.array_equal(state.agent_losses, broke.sum(axis=2))
        assert np.array_equal(result.edges_gained, (now & ~was).sum(axis=(1, 2)) // 2)
        total += int(result.edges_lost.sum())
    assert total > 50 and not state.absorbing.any()


@pytest.mark.parametrize("reward", ["diameter", "local"])
def test_the_loss_penalty_is_charged_per_edge_lost(reward, rng):
    kw = dict(n_agents=8, topology="dense", shield=False, reward=reward, max_cycles=50)
    plain, charged = engine(**kw), engine(**kw, loss_penalty=0.25)
    a, b = started(plain, 10, seed=12), started(charged, 10, seed=12)
    seen = 0
    for _ in range(20):
        act = rng.uniform(-1, 1, (80, 2)).astype(np.float32)
        ta, tb = plain.step(a, act), charged.step(b, act)
        lost = b.agent_losses if reward == "local" else tb.result.edges_lost
        np.testing.assert_array_equal(tb.rewards, ta.rewards - 0.25 * lost)
        seen += int(tb.result.edges_lost.sum())
    assert seen > 0


def _connected(positions: np.ndarray) -> np.ndarray:
    """Each swarm's visibility graph is connected, by scipy's components of a numpy recount."""
    from scipy.sparse.csgraph import connected_components

    adj = independent_edges(positions, 1.0)
    return np.array([connected_components(a, directed=False)[0] == 1 for a in adj])


NET_LOSS_SETTINGS = [
    dict(shield=False, max_step=0.3),
    dict(range_noise=0.05),  # the shield on measured ranges: the true edges decide
]


@pytest.mark.parametrize("reward", ["diameter", "local"])
@pytest.mark.parametrize("setting", NET_LOSS_SETTINGS)
def test_the_net_loss_penalty_charges_the_growth_of_missing_start_edges(reward, setting, rng):
    """``penalty="net_losses"``: each round charges ``c`` times the growth of
    ``max(0, E_start - E_now)`` (per agent: its own degree; per swarm: the swarm's edges),
    recounted here from the true positions with numpy. A re-formed edge pays back, so the
    charges of a run sum to what is missing at its end."""
    kw = dict(n_agents=8, topology="dense", reward=reward, max_cycles=50, **setting)
    plain, charged = engine(**kw), engine(**kw, loss_penalty=0.5, penalty="net_losses")
    a, b = started(plain, 10, seed=3), started(charged, 10, seed=3)
    per_agent = reward == "local"

    def edges(pos):
        adj = independent_edges(pos, 1.0)
        return adj.sum(axis=2) if per_agent else adj.sum(axis=(1, 2)) // 2

    start = edges(b.positions)
    missing, total, refunds = np.zeros_like(start), np.zeros(start.shape), 0
    for _ in range(25):
        act = rng.uniform(-1, 1, (80, 2)).astype(np.float32)
        ta, tb = plain.step(a, act), charged.step(b, act)
        now = np.maximum(start - edges(b.positions), 0)
        charge = (ta.rewards - tb.rewards) / 0.5
        np.testing.assert_allclose(charge, now - missing, rtol=0, atol=1e-12)
        refunds += int((now < missing).sum())
        total += charge
        missing = now
    np.testing.assert_allclose(total, missing, rtol=0, atol=1e-9)
    assert missing.sum() > 0 and refunds > 0  # losses happened, and some were paid back


@pytest.mark.parametrize("reward", ["diameter", "local"])
def test_the_disconnection_penalty_charges_every_disconnected_round(reward, rng):
    """``penalty="disconnected"``: ``c`` for each round the true visibility graph is
    disconnected (scipy's components here), charged to every agent of a per-agent reward."""
    kw = dict(
        n_agents=8, topology="sparse", shield=False, max_step=0.4, reward=reward, max_cycles=50
    )
    plain, charged = engine(**kw), engine(**kw, loss_penalty=2.0, penalty="disconnected")
    a, b = started(plain, 12, seed=5), started(charged, 12, seed=5)
    rounds = 0
    for _ in range(15):
        act = rng.uniform(-1, 1, (96, 2)).astype(np.float32)
        ta, tb = plain.step(a, act), charged.step(b, act)
        cut = (~_connected(b.positions)).astype(float)
        expected = np.broadcast_to(cut[:, None], ta.rewards.shape) if reward == "local" else cut
        np.testing.assert_array_equal(tb.rewards, ta.rewards - 2.0 * expected)
        rounds += int(cut.sum())
    assert 0 < rounds < 12 * 15  # some rounds disconnected, not all


def test_a_noisy_asynchronous_run_is_determined_by_its_seed():
    kw = dict(n_agents=7, range_noise=0.05, noise_margin=1.0, activation=0.5, max_cycles=30)

    def run(seed):
        env = swarm_env.parallel_env(**kw)
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        trace = [np.stack(list(obs.values()))]
        while env.agents:
            act = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents}
            obs, *_ = env.step(act)
            if obs:
                trace.append(np.stack(list(obs.values())))
        return np.stack(trace), env.positions if env.agents else None

    first, second, other = run(3), run(3), run(4)
    assert np.array_equal(first[0], second[0])
    assert not np.array_equal(first[0][:5], other[0][:5])


def test_a_study_with_noise_reports_its_losses_and_model():
    from baselines.experiments.study import run_topology_study
    from baselines.experiments.study_config import StudyConfig

    dyn = Dynamics(range_noise=0.05)
    cfg = StudyConfig(n_agents=8, runs=20, rounds=200, groups=("sparse",), seed=3, dynamics=dyn)
    first = run_topology_study(cfg, progress=False)
    again = run_topology_study(cfg, workers=2, progress=False)
    g = first["groups"]["sparse"]
    assert first["dynamics"] == {"range_noise": 0.05}
    assert g["edges_lost"] > 0 and g["edge_rounds"] > 20 * 200
    assert g["losses_per_million_edge_rounds"] == 1e6 * g["edges_lost"] / g["edge_rounds"]
    assert first["per_run"] == again["per_run"]  # the seed decides, not the workers
    ideal = run_topology_study(
        StudyConfig(n_agents=8, runs=20, rounds=200, groups=("sparse",), seed=3), progress=False
    )
    assert "dynamics" not in ideal and "edge_rounds" not in ideal["groups"]["sparse"]
    assert ideal["groups"]["sparse"]["edges_lost"] == 0


# -- the activation study -------------------------------------------------------------------------


def test_rounds_to_fraction_is_the_first_round_at_the_fraction():
    from baselines.experiments.activation import rounds_to_fraction

    d = np.array([[0.1, 2.0], [0.5, 2.0], [0.96, 2.0], [1.0, 2.0]])  # (records, runs)
    assert rounds_to_fraction(d, np.array([1.0, 2.0]), every=1).tolist() == [2, 0]
    assert rounds_to_fraction(d, np.array([1.0, 2.0]), every=10).tolist() == [20, 0]


@pytest.mark.slow
def test_the_activation_study_at_p_1_is_the_synchronous_study_and_slower_at_small_p(tmp_path):
    from baselines.experiments.activation import run_activation_study
    from baselines.experiments.study import run_topology_study
    from baselines.experiments.study_config import StudyConfig

    result = run_activation_study(
        n_agents=8,
        runs=30,
        rounds=400,
        groups=("complete",),
        seed=4,
        activations=(1.0, 0.2, "sequential"),
        progress=False,
    )
    sync, slow, seq = (e["groups"]["complete"] for e in result["activations"])
    plain = run_topology_study(
        StudyConfig(n_agents=8, runs=30, rounds=400, groups=("complete",), seed=4, record_every=1),
        progress=False,
    )
    assert sync["final_diameter"] == plain["groups"]["complete"]["final_diameter"]
    assert slow["rounds_to_95"]["median"] > 2 * sync["rounds_to_95"]["median"]
    assert seq["rounds_to_95"]["median"] > 2 * sync["rounds_to_95"]["median"]
    assert sync["edges_lost"] == slow["edges_lost"] == seq["edges_lost"] == 0
    assert slow["activations_to_95"]["median"] == pytest.approx(
        0.2 * slow["rounds_to_95"]["median"]
    )


@pytest.mark.slow
def test_the_activation_command_writes_its_json_and_figure(tmp_path):
    import json

    from swarm_env.run.cli import main

    out = tmp_path / "act"
    assert (
        main(
            [
                "activation",
                "--activation",
                "1,0.5",
                "--runs",
                "5",
                "--rounds",
                "50",
                "--groups",
                "complete",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    data = json.loads((out / "activation.json").read_text())
    assert [e["activation"] for e in data["activations"]] == [1.0, 0.5]
    assert (out / "activation.png").stat().st_size > 10_000
    with pytest.raises(SystemExit) as exc:
        main(["activation", "--activation", "1,2", "--runs", "5", "--out", str(out)])
    assert exc.value.code == 2


def test_the_envs_range_view_is_what_the_observations_hold_under_noise():
    env = swarm_env.parallel_env(n_agents=6, topology="dense", range_noise=0.05)
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        view = env.range_view()
        for i, agent in enumerate(env.possible_agents):
            seen = np.sort(view.ranges[0, i][view.visible[0, i]])[::-1]
            np.testing.assert_array_equal(obs[agent][: seen.size], seen.astype(np.float32))
        view.ranges[:] = -1.0  # a snapshot: the environment's own is untouched
        assert (env.range_view().ranges[0] >= 0).all()
        obs, *_ = env.step({a: np.ones(2, np.float32) for a in env.agents})


def test_evaluate_says_when_a_model_runs_in_another_model_than_it_trained_in(tmp_path, capsys):
    pytest.importorskip("torch")
    from swarm_env.run.cli import main

    args = [
        "evaluate",
        "--policy",
        "training/models/sparse-n10/model.zip",
        "--topology",
        "sparse",
        "--runs",
        "3",
        "--rounds",
        "5",
        "--no-progress",
    ]
    assert main([*args, "--range-noise", "0.02", "--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert (
        "was trained in the idealised model; this evaluation runs it in the model with "
        "range_noise=0.02" in out
    )
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    assert "note:" not in capsys.readouterr().out
