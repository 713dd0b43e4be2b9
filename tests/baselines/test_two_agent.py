"""The two-agent Monte Carlo: statistics against theory, determinism, the contract.

Statistical checks use fixed seeds and a tolerance of 4 standard errors (a false alarm about once
in 16,000 checks), plus, against the Bellman value, a bound on its discretisation error.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from baselines.experiments import figures_two_agent, two_agent
from baselines.experiments.bellman import solve_bellman
from baselines.experiments.two_agent import run_two_agent
from swarm_env.sim import core
from swarm_env.sim.band import DEFAULT_BAND

CONTRACT = {
    "runs",
    "rounds",
    "target",
    "seed",
    "mean_d1",
    "mean_d1_sq",
    "hitting_time",
    "not_entered_fraction",
    "mean_exceeds_round",
    "occupancy_at_mean_exceeds_round",
    "entered_at_mean_exceeds_round",
    "drift",
    "seconds",
}
HITTING_TIME_KEYS = {"mean", "se", "std", "median", "quantiles"}
QUANTILES = {"0.05", "0.25", "0.75", "0.95"}
DRIFT_KEYS = {"d", "mc_gain", "theory_gain"}


@pytest.fixture(scope="module")
def result() -> dict:
    """100,000 runs of 100 rounds (two chunks) and 100,000 drift samples per grid distance."""
    return run_two_agent(runs=100_000, rounds=100, target=0.97, seed=12_345, progress=False)


# --------------------------------------------------------------------------- the core is used


def test_step_is_the_cores_step():
    """The preallocated stepper moves agents exactly (bit for bit) as ``core.step`` does."""
    batch = 1_000
    init = np.random.default_rng(1).uniform(-0.3, 0.3, size=(batch, 2, 2))
    pairs = two_agent._ShieldedPairs(batch)
    pairs.positions[:] = init
    dist = pairs.step(np.random.default_rng(2)).copy()

    replay = two_agent._ShieldedPairs(batch)
    replay.draw_directions(np.random.default_rng(2))
    expected = core.step(init, replay._requests, 1.0)
    assert np.array_equal(pairs.positions, expected.positions)
    assert np.array_equal(dist, expected.farthest_next[:, 0])
    assert np.array_equal(pairs.radius, expected.radius)


def test_directions_are_uniform_unit_vectors():
    pairs = two_agent._ShieldedPairs(50_000)
    pairs.draw_directions(np.random.default_rng(3))
    u = pairs._requests.reshape(-1, 2)
    np.testing.assert_allclose(np.hypot(u[:, 0], u[:, 1]), 1.0, rtol=0, atol=1e-15)
    angle = np.arctan2(u[:, 1], u[:, 0])
    n = angle.size
    for k in (1, 2, 3, 4):  # E[cos k th] = E[sin k th] = 0, each with variance 1/2
        for moment in (np.cos(k * angle), np.sin(k * angle)):
            assert abs(moment.mean()) < 4.0 * math.sqrt(0.5 / n)


# --------------------------------------------------------------------------- statistics


@pytest.mark.slow
def test_first_round_moments(result):
    assert result["edges_lost"] == 0
    assert abs(result["mean_d1"] - 2.0 / math.pi) < 4.0 * result["mean_d1_se"]
    assert abs(result["mean_d1_sq"] - 0.5) < 4.0 * result["mean_d1_sq_se"]
    assert result["theory"] == {"mean_d1": 2.0 / math.pi, "mean_d1_sq": 0.5}


@pytest.mark.slow
def test_drift_lemma(result):
    grid = [row["d"] for row in result["drift"]]
    assert grid == list(two_agent.DEFAULT_DRIFT_GRID)
    for row in result["drift"]:
        assert row["theory_gain"] == pytest.approx((1.0 - row["d"]) ** 2 / 2.0)
        assert row["samples"] == 100_000
        assert abs(row["mc_gain"] - row["theory_gain"]) < 4.0 * row["se"], row


@pytest.mark.slow
def test_hitting_time_matches_bellman(result):
    """MC mean hitting time from coincidence against ``h_b(0)`` of the Bellman equation.

    Tolerance: 4 SE of the MC, plus the Bellman discretisation error at (400, 256), at most its
    change from (200, 128) for first-order convergence or better (see test_bellman; we allow
    twice that), plus
    the bias of conditioning on entry within the horizon: ``p (T + max h)`` with ``p`` the
    not-entered fraction (after round T the expected remaining time is at most ``max h``).
    """
    coarse = solve_bellman(cells=200, quadrature=128, target=0.97)
    bellman = solve_bellman(cells=400, quadrature=256, target=0.97)
    discretisation = 2.0 * abs(bellman["h0"] - coarse["h0"])
    p = result["not_entered_fraction"]
    truncation = p * (result["rounds"] + bellman["h_max"])
    ht = result["hitting_time"]
    assert abs(ht["mean"] - bellman["h0"]) < 4.0 * ht["se"] + discretisation + truncation
    assert 9.3 < ht["mean"] < 9.7


@pytest.mark.slow
def test_series_are_consistent(result):
    s = result["series"]
    rounds = result["rounds"]
    for key in ("mean_distance", "mean_distance_se", "occupancy_fraction", "entered_fraction"):
        assert len(s[key]) == rounds
    assert s["round"] == list(range(1, rounds + 1))
    counts = np.array(s["hitting_time_count"])
    assert counts.sum() == result["entered_runs"]
    entered = np.array(s["entered_fraction"])
    occupancy = np.array(s["occupancy_fraction"])
    assert np.all(np.diff(entered) >= 0)
    assert np.all(occupancy <= entered)  # inside now implies entered by now
    assert entered[-1] == pytest.approx(1.0 - result["not_entered_fraction"])
    assert s["mean_distance"][0] == result["mean_d1"]
    assert occupancy[0] == entered[0]  # in round 1 entering and being inside coincide

    t = result["mean_exceeds_round"]
    mean = np.array(s["mean_distance"])
    assert mean[t - 1] > result["target"] >= mean[: t - 1].max()
    assert result["occupancy_at_mean_exceeds_round"] == occupancy[t - 1]
    assert result["entered_at_mean_exceeds_round"] == entered[t - 1]
    assert result["occupancy_at_mean_exceeds_round"] < result["entered_at_mean_exceeds_round"]


@pytest.mark.parametrize("n", [1, 2, 7, 1_000, 99_999])
def test_hitting_time_stats_are_exact_order_statistics(n):
    rng = np.random.default_rng(n)
    rounds = 60
    times = np.minimum(rng.geometric(0.12, size=n), rounds)
    entries = np.bincount(times, minlength=rounds + 1)[1:]
    stats = two_agent._hitting_time_stats(entries)
    assert stats["mean"] == pytest.approx(times.mean(), rel=1e-13)
    assert stats["median"] == np.median(times)
    for key, value in stats["quantiles"].items():
        assert value == np.quantile(times, float(key), method="inverted_cdf")
    if n > 1:
        assert stats["std"] == pytest.approx(times.std(ddof=1), rel=1e-12)
        assert stats["se"] == pytest.approx(times.std(ddof=1) / math.sqrt(n), rel=1e-12)
    else:
        assert stats["std"] is None and stats["se"] is None


# --------------------------------------------------------------------------- determinism


def test_workers_do_not_change_the_result(monkeypatch):
    monkeypatch.setattr(two_agent, "CHUNK_RUNS", 1_000)  # several chunks at a small size
    kwargs = dict(runs=4_500, rounds=25, seed=7, progress=False, drift_samples=2_500)
    one = run_two_agent(workers=1, **kwargs)
    two = run_two_agent(workers=2, **kwargs)
    one.pop("seconds")
    two.pop("seconds")
    assert one == two
    assert one["chunk_runs"] == 1_000
    again = run_two_agent(workers=1, **kwargs)
    again.pop("seconds")
    assert again == one
    other = run_two_agent(workers=1, **{**kwargs, "seed": 8})
    assert other["mean_d1"] != one["mean_d1"]


# --------------------------------------------------------------------------- the contract


@pytest.mark.slow
def test_json_contract(result):
    assert CONTRACT <= set(result)
    assert set(result["hitting_time"]) == HITTING_TIME_KEYS
    assert set(result["hitting_time"]["quantiles"]) == QUANTILES
    assert result["drift"] and all(DRIFT_KEYS <= set(row) for row in result["drift"])
    assert result["hitting_time_conditioned_on_entry"] is True
    assert (result["runs"], result["rounds"], result["target"], result["seed"]) == (
        100_000,
        100,
        0.97,
        12_345,
    )
    assert isinstance(result["mean_exceeds_round"], int)
    assert result["seconds"] > 0
    text = json.dumps(result, allow_nan=False)  # plain JSON: no NaN, no numpy types
    assert json.loads(text) == result


def test_no_entry_gives_nulls():
    """A target beyond one round's reach (``D_1 <= 2 r = V - 2 margin``): nulls, valid JSON."""
    target = 1.0 - DEFAULT_BAND.margin
    out = run_two_agent(runs=200, rounds=1, target=target, seed=1, progress=False, drift_grid=[0.5])
    assert out["entered_runs"] == 0 and out["not_entered_fraction"] == 1.0
    ht = out["hitting_time"]
    assert ht["mean"] is None and ht["median"] is None and ht["quantiles"]["0.05"] is None
    assert out["mean_exceeds_round"] is None
    assert out["occupancy_at_mean_exceeds_round"] is None
    assert out["entered_at_mean_exceeds_round"] is None
    json.dumps(out, allow_nan=False)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"runs": 0}, "runs"),
        ({"runs": -5}, "runs"),
        ({"runs": 10.0}, "runs"),
        ({"runs": True}, "runs"),
        ({"rounds": 0}, "rounds"),
        ({"rounds": "100"}, "rounds"),
        ({"target": 0.0}, "target"),
        ({"target": 1.0}, "target"),
        ({"target": 1.5}, "target"),
        ({"target": float("nan")}, "target"),
        ({"target": "0.97"}, "target"),
        ({"seed": -1}, "seed"),
        ({"workers": 0}, "workers"),
        ({"drift_grid": [0.5, 1.0]}, "drift_grid"),
        ({"drift_grid": ["x"]}, "drift_grid"),
        ({"drift_samples": 0}, "drift_samples"),
    ],
)
def test_bad_inputs_raise_before_any_work(kwargs, name):
    # A huge size makes any work before validation obvious (it would not return at once).
    args = {"runs": 10**12, "rounds": 10**6, "progress": False, **kwargs}
    with pytest.raises(ValueError, match=name):
        run_two_agent(**args)


# --------------------------------------------------------------------------- figures

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
@pytest.mark.parametrize("plot", ["plot_drift", "plot_occupancy", "plot_hitting_times"])
def test_figures_are_png(result, tmp_path, plot):
    path = tmp_path / f"{plot}.png"
    returned = getattr(figures_two_agent, plot)(result, path)
    assert returned == path
    data = path.read_bytes()
    assert data.startswith(PNG_SIGNATURE) and len(data) > 1_000
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left behind


@pytest.mark.slow
def test_hitting_time_figure_marks_bellman(result, tmp_path):
    path = figures_two_agent.plot_hitting_times(result, tmp_path / "h.png", bellman_h0=9.5)
    assert path.read_bytes().startswith(PNG_SIGNATURE)


# --------------------------------------------------------------------------- the command line


@pytest.mark.slow
def test_cli_one_run_has_no_standard_errors(tmp_path, capsys):
    from swarm_env.run.cli import main

    assert (
        main(
            [
                "two-agent",
                "--runs",
                "1",
                "--rounds",
                "5",
                "--out",
                str(tmp_path),
                "--no-progress",
                "--workers",
                "1",
            ]
        )
        == 0
    )
    out = json.loads((tmp_path / "two_agent.json").read_text())
    assert out["runs"] == 1 and out["mean_d1_se"] is None and out["hitting_time"]["se"] is None
    text = capsys.readouterr().out
    assert "+- n/a" in text and "no standard error (one sample)" in text


@pytest.mark.slow
def test_cli_target_no_run_reaches_is_reported_honestly(tmp_path, capsys):
    from swarm_env.run.cli import main

    assert (
        main(
            [
                "two-agent",
                "--runs",
                "100",
                "--rounds",
                "1",
                "--target",
                "0.999999",
                "--out",
                str(tmp_path),
                "--no-progress",
                "--workers",
                "1",
            ]
        )
        == 0
    )
    out = json.loads((tmp_path / "two_agent.json").read_text())
    assert out["entered_runs"] == 0 and out["hitting_time"]["mean"] is None
    text = capsys.readouterr().out
    assert "no run entered the target within 1 round(s)" in text
    assert "mean distance never exceeds the target" in text
    for name in ("drift.png", "two_agent_occupancy.png", "hitting_times.png"):
        assert (tmp_path / name).read_bytes().startswith(PNG_SIGNATURE)


def test_rounds_that_cannot_fit_are_refused_before_any_work():
    with pytest.raises(ValueError, match=r"two-agent run .* would need about .* available"):
        run_two_agent(runs=10**12, rounds=10**12, progress=False)


@pytest.mark.slow
def test_long_runs_draw_the_hitting_times_as_one_outline(tmp_path, monkeypatch):
    """More than 2000 rounds: no bar per round (300,000 bars took minutes and GBs)."""
    from matplotlib.axes import Axes

    def no_bars(*args, **kwargs):
        raise AssertionError("one bar per round")

    long = run_two_agent(runs=20, rounds=2500, seed=1, progress=False, drift_samples=20)
    monkeypatch.setattr(Axes, "bar", no_bars)
    path = figures_two_agent.plot_hitting_times(long, tmp_path / "h.png")
    assert path.read_bytes().startswith(PNG_SIGNATURE)
