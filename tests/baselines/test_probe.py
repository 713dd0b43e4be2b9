"""The ``probe`` baseline: its schedule, its bearing estimate against a neighbour standing still
(in the plane and in space), and what the estimate buys at N = 10 ``sparse``."""

from __future__ import annotations

import re

import numpy as np
import pytest

from baselines.experiments.evaluate import compare_policies
from baselines.experiments.study import run_topology_study
from baselines.experiments.study_config import StudyConfig
from baselines.policies import Probe, ProbeCrowd, RandomDirection, Tumble, make_policy


def _frames(pos: np.ndarray) -> np.ndarray:
    """``sorted`` frames (V = 1) of agent 0 and its neighbours ``pos[1:]`` (all visible)."""
    ranges = np.sort(np.linalg.norm(pos[1:] - pos[0], axis=-1))[::-1]
    frame = np.concatenate([ranges, [len(ranges) / (len(pos) - 1)]])
    return np.broadcast_to(frame, (1, len(pos), len(frame))).copy()


def _drive(policy: Probe, pos: np.ndarray, rounds: int) -> list[np.ndarray]:
    """Agent 0 moves by its requests times its certified radius, the others stand still; its
    requests, round by round (the body frame is the world's)."""
    pos = pos.copy()
    policy.reset(1, len(pos), pos.shape[1], np.random.default_rng(0))
    out = []
    for _ in range(rounds):
        obs = _frames(pos)
        req = policy.act(obs, np.random.default_rng(1))[0, 0]
        pos[0] += req * (1.0 - obs[0, 0, 0]) / 2.0
        out.append(req)
    return out


def test_the_probes_walk_the_body_axes_and_the_fifth_round_goes_the_full_radius():
    pos = np.array([[0.0, 0.0], [0.6, 0.2]])
    reqs = _drive(Probe(), pos, 10)
    axes = [[1, 0], [0, 1], [-1, 0], [0, -1]]
    for cycle in (0, 5):
        np.testing.assert_array_equal(np.array(reqs[cycle : cycle + 4]), 0.05 * np.array(axes))
        assert np.linalg.norm(reqs[cycle + 4]) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_a_still_neighbour_s_bearing_is_found_by_one_cycle_of_probes(dim):
    # One neighbour at r = 0.6 V (probes of h = 0.05 x 0.2 V): the step of the cycle's last
    # round points straight away from it, to the error of the linear model. The probes carry the
    # agent at most h sqrt(dim) from where the cycle began, which turns the bearing by at most
    # h sqrt(dim) / r, and a probe's second-order term is h / 2r of its first-order one.
    h, r = 0.05 * 0.2, 0.6
    bound = np.degrees(h * (np.sqrt(dim) + 0.5) / r)  # 1.8 degrees in the plane, 2.1 in space
    rng = np.random.default_rng(7)
    for _ in range(5):
        bearing = rng.normal(size=dim)
        bearing /= np.linalg.norm(bearing)
        pos = np.array([np.zeros(dim), r * bearing])
        go = _drive(Probe(), pos, 2 * dim + 1)[-1]
        assert np.degrees(np.arccos(np.clip(go @ -bearing, -1, 1))) < bound


def test_the_nearest_neighbour_is_the_one_it_steps_away_from():
    # Two neighbours: at 0.4 V to the east and 0.7 V to the north; it goes west.
    pos = np.array([[0.0, 0.0], [0.4, 0.0], [0.0, 0.7]])
    go = _drive(Probe(), pos, 5)[-1]
    np.testing.assert_allclose(go, [-1.0, 0.0], atol=2e-2)


def test_with_nobody_in_view_it_probes_and_then_goes_a_random_direction():
    policy = Probe()
    policy.reset(3, 4, 2, np.random.default_rng(0))
    alone = np.full((3, 4, 4), -1.0)
    alone[..., -1] = 0.0
    rng = np.random.default_rng(5)
    reqs = [policy.act(alone, rng) for _ in range(5)]
    assert all(np.allclose(np.linalg.norm(r, axis=-1), 0.05) for r in reqs[:4])
    go = reqs[4]
    np.testing.assert_allclose(np.linalg.norm(go, axis=-1), 1.0)
    assert len({tuple(np.round(v, 6)) for v in go.reshape(-1, 2)}) == 12  # drawn per agent


def test_bad_parameters_and_the_observation_are_refused():
    with pytest.raises(ValueError, match="eps must lie"):
        Probe(eps=0.0)
    policy = make_policy("probe")
    policy.reset(1, 3, 2, np.random.default_rng(0))
    with pytest.raises(ValueError, match="needs the range observation"):
        policy.act(None, np.random.default_rng(0))


def test_probe_beats_tumble_and_random_at_n10_sparse():
    # 200 runs of 1000 rounds (seed 72010001): the paired difference's 95% bootstrap interval
    # (about 2 standard errors) lies above 0 against random, and probe's median lies above
    # tumble's: their 95% intervals do not overlap.
    config = StudyConfig(n_agents=10, runs=200, rounds=1000, groups=("sparse",))
    policies = [RandomDirection(), Tumble(), Probe()]
    studies = {p.name: run_topology_study(config, progress=False, policy=p) for p in policies}
    cells = compare_policies(studies, ("sparse",))["policies"]["sparse"]
    assert cells["probe"]["difference_ci95"][0] > 0.0
    assert cells["probe"]["ci95"][0] > cells["tumble"]["ci95"][1]


def test_two_probes_a_cycle_find_the_bearing_in_three_rounds():
    pos = np.array([[0.0, 0.0], [0.6, 0.2]])
    reqs = _drive(Probe(probes=2), pos, 6)
    for cycle in (0, 3):
        np.testing.assert_allclose(reqs[cycle], [0.05, 0.0])
        np.testing.assert_allclose(reqs[cycle + 1], [0.0, 0.05])
        away = -pos[1] / np.linalg.norm(pos[1])
        assert np.dot(reqs[cycle + 2], away) > 0.99
    with pytest.raises(ValueError, match="probes must lie"):
        _drive(Probe(probes=1), pos, 1)
    assert Probe(probes=2).describe() == "probe(probes=2)"


def test_away_from_two_steps_away_from_both_and_equals_away_one_with_one_neighbour():
    one = np.array([[0.0, 0.0], [0.6, 0.2]])
    np.testing.assert_allclose(_drive(Probe(away=2), one, 5)[4], _drive(Probe(), one, 5)[4])
    two = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5]])  # at equal range: the diagonal
    step = _drive(Probe(away=2), two, 5)[4]
    np.testing.assert_allclose(step, -np.ones(2) / np.sqrt(2), atol=0.05)
    with pytest.raises(ValueError, match="away"):
        Probe(away=0)
    with pytest.raises(ValueError, match="crowd"):
        Probe(crowd=3)  # a crowd switches the second nearest on: it needs away >= 2


def test_probe_crowd_steps_away_from_the_nearest_alone_unless_it_sees_three():
    # Two neighbours on opposite sides (inside a chain): away from the nearest, as probe goes.
    chain = np.array([[0.0, 0.0], [0.4, 0.0], [-0.45, 0.1]])
    np.testing.assert_allclose(
        _drive(ProbeCrowd(), chain, 5)[4], _drive(Probe(), chain, 5)[4], rtol=0, atol=1e-15
    )
    assert _drive(Probe(away=2), chain, 5)[4][1] < -0.3  # the sum turns it across the chain
    # A third neighbour, farther: away from the two nearest as Probe(away=2) goes.
    crowd = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5], [-0.8, -0.1]])
    step = _drive(ProbeCrowd(), crowd, 5)[4]
    np.testing.assert_array_equal(step, _drive(Probe(away=2), crowd, 5)[4])
    np.testing.assert_allclose(step, -np.ones(2) / np.sqrt(2), atol=0.05)
    assert ProbeCrowd().describe() == "probe-crowd"
    assert make_policy("probe(away=2, crowd=3)").describe() == "probe(away=2, crowd=3)"
    assert make_policy("probe-crowd(crowd=4)").crowd == 4


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("probe(away=x)", "'x' is not a finite number"),
        ("probe(eps=nan)", "'nan' is not a finite number"),
        ("probe(away=inf)", "'inf' is not a finite number"),
        ("probe(away=2.5)", "away must be an integer in [1, 16]"),
        ("probe(away=100000)", "away must be an integer in [1, 16]"),
        ("probe(probes=0)", "probes must be an integer"),
        ("probe(away)", "key=value"),
        ("probe(away=2, away=3)", "once each"),
        ("probe(foo=1)", "takes eps, probes, away, crowd"),
        ("random(alpha=1)", "takes no parameter"),
        ("tumble=3", "takes no parameter"),
        ("probe(crowd=3)", "crowd must be 0 with away 1"),
        ("probe(__import__('os'))", "key=value"),
    ],
)
def test_a_policy_spec_with_bad_parameters_is_refused(spec, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        make_policy(spec)
