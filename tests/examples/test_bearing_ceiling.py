"""The local rules of examples/bearing_ceiling.py: each rule's requests by hand, the range-only
bearing estimate against a neighbour standing still, and a smoke test of the script."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from baselines.policies import Centroid

_spec = importlib.util.spec_from_file_location(
    "bearing_ceiling", Path(__file__).resolve().parents[2] / "examples" / "bearing_ceiling.py"
)
bc = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bc)

V = 50.0


def test_away_nearest_steps_straight_away_from_the_nearest_visible_neighbour():
    # 0 and 1 are 10 apart, 2 is 30 above 0 (and 31.6 from 1), 3 sees nobody.
    pos = np.array([[[0.0, 0.0], [10.0, 0.0], [0.0, 30.0], [200.0, 0.0]]])
    policy = bc.AwayFromNearest(V)
    policy.reset(1, 4, 2, np.random.default_rng(0))
    np.testing.assert_allclose(
        policy.act(None, None, positions=pos)[0], [[-1, 0], [1, 0], [0, 1], [0, 0]], atol=1e-12
    )


def test_hops_steps_away_from_the_centroid_of_the_agents_within_k_hops():
    pos = np.array([[[0.0, 0.0], [40.0, 0.0], [80.0, 0.0]]])  # a path: 0 - 1 - 2
    one, two = bc.AwayFromHops(V, 1), bc.AwayFromHops(V, 2)
    assert (one.name, two.name) == ("hops-1", "hops-2")
    # One hop: 0 sees {0, 1} (centroid 20), 1 sees all three (its own place: no direction).
    np.testing.assert_allclose(
        one.act(None, None, positions=pos)[0], [[-1, 0], [0, 0], [1, 0]], atol=1e-12
    )
    # Enough hops to reach every agent of a connected swarm: centroid's rule.
    rng = np.random.default_rng(3)
    pos = np.cumsum(rng.uniform(-20, 20, (4, 7, 2)), axis=1)  # steps under V: connected chains
    centroid = Centroid()
    centroid.reset(4, 7, 2, rng)
    np.testing.assert_allclose(
        bc.AwayFromHops(V, 6).act(None, None, positions=pos),
        centroid.act(None, None, positions=pos),
        atol=1e-12,
    )


def _frames(pos: np.ndarray) -> np.ndarray:
    """``sorted`` frames (V = 1) of two agents: ``[range, count / (n - 1)]`` each."""
    r = float(np.linalg.norm(pos[1] - pos[0]))
    return np.array([[[r, 1.0], [r, 1.0]]])


def test_the_nearest_bearing_of_a_still_neighbour_is_found_in_two_steps():
    # Agent 0 at range 0.9 V (steps of about 0.05 V) moves by its own requests, agent 1 never
    # moves: once two steps span the plane the estimate points at agent 1 (within the model's
    # error, the second-order term s^2 / 2r and the bearing's turn over the remembered steps),
    # and the agent steps away from it, turned by the dither.
    pos = np.array([[0.0, 0.0], 0.9 * np.array([np.cos(2.0), np.sin(2.0)])])
    policy = bc.NearestBearing(forget=0.3, dither=np.pi / 4)
    policy.reset(1, 2, 2, np.random.default_rng(5))
    errors, rng = [], np.random.default_rng(6)
    for _ in range(8):
        frames = _frames(pos)
        step = (1.0 - frames[0, 0, 0]) / 2.0
        heading = policy.act(frames, rng)[0, 0]
        b, solved = policy.bearing()
        if solved[0, 0]:
            truth = (pos[1] - pos[0]) / np.linalg.norm(pos[1] - pos[0])
            assert abs(np.linalg.norm(b[0, 0]) - 1.0) < 0.05  # -change / step = u.b, b a unit
            errors.append(np.degrees(np.arccos(b[0, 0] @ truth / np.linalg.norm(b[0, 0]))))
            turned = np.degrees(np.arccos(-heading @ truth))  # from straight away
            assert abs(turned - 45.0) < errors[-1] + 1e-6
        pos[0] += step * heading
    assert len(errors) == 6 and max(errors) < 4.0 and errors[-1] < 0.5


def test_tumble_nearest_keeps_its_heading_while_the_nearest_range_grows():
    policy = bc.NearestTumble()
    policy.reset(1, 1, 2, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    first = policy.act(np.array([[[0.8, 0.3, 1.0]]]), rng)
    grew = policy.act(np.array([[[0.7, 0.4, 1.0]]]), rng)  # nearest 0.3 -> 0.4, mean fell
    np.testing.assert_array_equal(grew, first)
    shrank = policy.act(np.array([[[0.9, 0.35, 1.0]]]), rng)  # nearest fell, mean grew
    assert not np.allclose(shrank, first)


@pytest.mark.parametrize("forget", [-0.1, 1.0])
def test_nearest_bearing_refuses_a_forgetting_factor_outside_0_1(forget):
    with pytest.raises(ValueError, match="forget must be in"):
        bc.NearestBearing(forget=forget)


def test_smoke_the_script_writes_every_rule(tmp_path, capsys):
    # A smoke test: the rules' numbers are checked above, by hand.
    assert bc.main(["--runs", "4", "--rounds", "20", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "bearing_ceiling.json").read_text())["rules"]
    assert [r["rule"] for r in rows] == [
        "away-nearest",
        "hops-1",
        "hops-2",
        "hops-3",
        "hops-4",
        "tumble",
        "tumble-nearest",
        "nearest-bearing",
        "probe",
    ]
    assert "| `nearest-bearing` | ranges |" in capsys.readouterr().out
