"""Baseline policies, evaluate, reproduce and the experiment commands."""

import json

import numpy as np
import pytest

import swarm_env
from baselines.experiments.evaluate import bootstrap_median_interval, evaluate
from baselines.experiments.study import run_topology_study
from baselines.experiments.study_config import StudyConfig
from baselines.policies import (
    POLICIES,
    Ballistic,
    Centroid,
    RandomDirection,
    Tumble,
    act_in_env,
    make_policy,
    run_env_episode,
)
from swarm_env.run.cli import main
from swarm_env.run.results import read_run, write_json
from tests.conftest import independent_edges

PNG = b"\x89PNG\r\n\x1a\n"
RUN_OWN = {"manifest.json"}  # what a run adds besides its result files (the lock goes)


@pytest.fixture(scope="module")
def config():
    return StudyConfig(n_agents=8, runs=50, rounds=300, seed=17)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(POLICIES))
def test_every_policy_is_safe_on_every_topology(name, config):
    result = run_topology_study(config, progress=False, policy=make_policy(name))
    for group, block in result["groups"].items():
        assert block["edges_lost"] == 0 and block["connectivity_lost_runs"] == 0, group
        assert block["reverted_moves"] == 0


@pytest.mark.parametrize(
    "name, fraction",
    [
        ("random", 1.0),
        ("alpha", 0.5),
        ("ballistic", 1.0),
        ("tumble", 1.0),
        ("probe", 0.05),
        ("stay", 0.0),
    ],
)
def test_range_only_policies_in_the_environment(name, fraction):
    # Each policy's own rule, seen through the PettingZoo env: its step is the stated fraction of
    # the certified radius, and a moving swarm spreads out (stay keeps its diameter exactly).
    env = swarm_env.parallel_env(n_agents=8, topology="dense", max_cycles=150)
    rng = np.random.default_rng(3)
    obs, infos = env.reset(seed=3)
    policy = make_policy(name)
    policy.reset(1, env.options.n_agents, env.options.dim, rng)
    start, diameter = env.positions, infos["agent_0"]["diameter"]
    radius = np.array([infos[a]["certified_radius"] for a in env.agents])  # V = 1
    obs, _, _, _, infos = env.step(act_in_env(policy, env, obs, rng))
    moved = np.linalg.norm(env.positions - start, axis=1)
    # Actions are float32 (the action space): a unit request is unit to float32 precision.
    np.testing.assert_allclose(moved, fraction * radius, rtol=1e-6, atol=1e-15)
    while env.agents:
        obs, _, _, _, infos = env.step(act_in_env(policy, env, obs, rng))
    swarm = infos["agent_0"]
    assert swarm["edges_lost"] == 0 and swarm["connected"]
    if fraction:
        assert swarm["diameter"] > diameter + 0.05
    else:
        assert swarm["diameter"] == diameter


def test_centroid_needs_positions_and_a_compass(rng):
    with pytest.raises(ValueError, match="privileged"):
        Centroid().act(None, rng, positions=None)
    env = swarm_env.parallel_env(n_agents=8, topology="dense", compass=False)
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="compass=True"):
        act_in_env(Centroid(), env, obs, rng)
    env = swarm_env.parallel_env(n_agents=8, topology="dense", compass=True, max_cycles=200)
    infos = run_env_episode(Centroid(), env, seed=0)
    assert infos["agent_0"]["edges_lost"] == 0


@pytest.mark.slow
def test_centroid_beats_random_and_stay_does_nothing(config):
    random = run_topology_study(config, progress=False, policy=RandomDirection())
    centroid = run_topology_study(config, progress=False, policy=Centroid())
    stay = run_topology_study(config, progress=False, policy=make_policy("stay"))
    for g in ("dense", "medium", "sparse"):
        assert (
            centroid["groups"][g]["final_diameter"]["median"]
            > random["groups"][g]["final_diameter"]["median"]
        )
        assert stay["per_run"][g]["final_diameter"] == stay["per_run"][g]["initial_diameter"]


def test_ballistic_is_deterministic_given_frames():
    def trajectory():
        env = swarm_env.parallel_env(n_agents=6, topology="medium", max_cycles=20)
        obs, _ = env.reset(seed=5)
        policy = Ballistic()
        policy.reset(1, 6, 2, np.random.default_rng(0))
        out = []
        for _ in range(20):
            rng = np.random.default_rng()  # ballistic never uses randomness
            obs, *_ = env.step(act_in_env(policy, env, obs, rng))
            out.append(env.positions.copy())
        return np.array(out), env.body_frames

    (a, fa), (b, fb) = trajectory(), trajectory()
    assert np.array_equal(a, b) and np.array_equal(fa, fb)
    # Each agent moves along its own body x axis: displacement parallel to frames[:, :, 0].
    env = swarm_env.parallel_env(n_agents=6, topology="medium", max_cycles=5)
    obs, _ = env.reset(seed=9)
    before = env.positions
    policy = Ballistic()
    policy.reset(1, 6, 2, np.random.default_rng(0))
    env.step(act_in_env(policy, env, obs, np.random.default_rng(0)))
    move = env.positions - before
    axis = env.body_frames[:, :, 0]
    cross = move[:, 0] * axis[:, 1] - move[:, 1] * axis[:, 0]
    assert np.allclose(cross, 0.0, atol=1e-12) and ((move * axis).sum(axis=1) >= 0).all()


def test_tumble_keeps_heading_only_while_mean_range_grows(rng):
    policy = Tumble()
    policy.reset(1, 3, 2, rng)
    first = policy.act(np.array([[[0.5, -1.0, 0.5]] * 3]), rng)
    # Agent 0 improves, agent 1 stays equal (tumbles), agent 2 gets worse (tumbles).
    obs = np.array([[[0.6, -1.0, 0.5], [0.5, -1.0, 0.5], [0.4, -1.0, 0.5]]])
    second = policy.act(obs, rng)
    assert np.array_equal(second[0, 0], first[0, 0])
    assert not np.array_equal(second[0, 1], first[0, 1])
    assert not np.array_equal(second[0, 2], first[0, 2])
    with pytest.raises(ValueError, match="range observation"):
        policy.act(None, rng)


@pytest.mark.slow
def test_tumble_uses_ranges_only(config):
    """In the batched runner tumble gets range observations and never positions (that the
    observations themselves are range-only is tested on the environment:
    tests/swarm_env/envs/test_env.py)."""

    class Spy(Tumble):
        def act(self, obs, rng, positions=None):
            assert positions is None and obs is not None
            return super().act(obs, rng, positions)

    result = run_topology_study(config, progress=False, policy=Spy())
    assert result["groups"]["sparse"]["edges_lost"] == 0


@pytest.mark.slow
def test_evaluate_contract_and_random_equals_the_topology_study(config, tmp_path):
    plain = run_topology_study(config, progress=False)
    result = evaluate(RandomDirection(), config, progress=False, baseline_result=plain)
    assert result["groups"] == plain["groups"]  # the same runs, bit for bit
    for block in result["comparison"]["groups"].values():
        assert block["median_difference"] == 0.0 and block["ci95"] == [0.0, 0.0]
    tumble = evaluate(Tumble(), config, progress=False)
    assert tumble["policy"] == "tumble"
    assert set(tumble["comparison"]["groups"]) == set(config.groups)
    two = evaluate(Tumble(), config, workers=2, progress=False)
    assert two["groups"] == tumble["groups"] and two["comparison"] == tumble["comparison"]


def test_bootstrap_interval_covers_a_known_median():
    rng = np.random.default_rng(1)
    covered = 0
    for _ in range(60):
        lo, hi = bootstrap_median_interval(rng.normal(1.0, 1.0, 200), resamples=500)
        covered += lo <= 1.0 <= hi
    # Nominal 95%: with 60 trials, fewer than 50 covered would be a 4-SE failure.
    assert covered >= 50


def test_cli_evaluate_writes_contract(tmp_path, capsys):
    rc = main(
        [
            "evaluate",
            "--policy",
            "tumble",
            "--topology",
            "dense,path",
            "--n-agents",
            "6",
            "--runs",
            "10",
            "--rounds",
            "100",
            "--seed",
            "2",
            "--out",
            str(tmp_path),
            "--no-progress",
            "--workers",
            "1",
        ]
    )
    assert rc == 0
    data = json.loads((tmp_path / "evaluate.json").read_text())
    assert data["policy"] == "tumble" and set(data["groups"]) == {"dense", "path"}
    for block in data["groups"].values():
        assert {"runs", "final_diameter", "tree_stretch", "edges_lost", "edges_gained"} <= set(
            block
        )
    assert "paired diff" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["evaluate", "--policy", "wander"], "unknown policy 'wander'"),
        (["evaluate", "--policy", "random", "--topology", "ring"], "unknown group 'ring'"),
        (["two-agent", "--target", "1.0"], "(0, 1)"),
        (["two-agent", "--runs", "0"], "positive integer"),
        (["bellman", "--target", "0"], "(0, 1)"),
        (["bellman", "--cells", "-3"], "positive integer"),
        (["two-agent", "--out", "/proc/forbidden"], "cannot write to output folder"),
        (["reproduce", "--out", "/proc/forbidden"], "cannot write to output folder"),
    ],
)
def test_cli_bad_input_one_line_nonzero(args, message, tmp_path, capsys):
    if "--out" not in args:
        args = args + ["--out", str(tmp_path / "o")]
    try:
        rc = main(args)
    except SystemExit as exc:  # argparse's own checks
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not list((tmp_path / "o").glob("*.json"))


def test_interrupted_write_leaves_no_half_json(tmp_path):
    class Boom:
        pass

    def explode(obj):
        raise KeyboardInterrupt

    import json as _json

    real = _json.dump
    try:
        _json.dump = lambda data, f, **kw: real(data, f, default=explode, **kw)
        with pytest.raises(KeyboardInterrupt):
            write_json(tmp_path / "r.json", {"a": list(range(10_000)), "b": Boom()})
    finally:
        _json.dump = real
    assert list(tmp_path.iterdir()) == []
    write_json(tmp_path / "r.json", {"a": 1})
    assert json.loads((tmp_path / "r.json").read_text()) == {"a": 1}


@pytest.mark.slow
def test_cli_bellman_and_two_agent_small(tmp_path, capsys):
    assert main(["bellman", "--cells", "100", "--quadrature", "64", "--out", str(tmp_path)]) == 0
    bell = json.loads((tmp_path / "bellman.json").read_text())
    assert set(bell) >= {"cells", "quadrature", "target", "h0", "residual", "seconds"}
    rc = main(
        [
            "two-agent",
            "--runs",
            "20000",
            "--rounds",
            "60",
            "--out",
            str(tmp_path),
            "--no-progress",
            "--workers",
            "1",
        ]
    )
    assert rc == 0
    two = json.loads((tmp_path / "two_agent.json").read_text())
    assert two["runs"] == 20000 and two["rounds"] == 60
    for name in ("drift.png", "two_agent_occupancy.png", "hitting_times.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG
    out = capsys.readouterr().out
    assert "h(0) =" in out and "E[D_1]" in out


@pytest.mark.slow
def test_reproduce_quick_writes_everything(tmp_path, capsys):
    assert main(["reproduce", "--quick", "--out", str(tmp_path), "--no-progress"]) == 0
    # The terminal summary covers every part of the report, not only the two-agent half.
    printed = capsys.readouterr().out
    for part in (
        "two agents, 100,000 runs",
        "Bellman h_b(0): ",
        "(M, Q) = (400, 256)",
        "topology study, 1000 rounds",
        "0 edges lost, 0 disconnected runs",
    ):
        assert part in printed, part
    table = [line.split() for line in printed.splitlines() if line.strip()[:3] in ("10 ", "20 ")]
    assert [row[0] for row in table] == ["10", "20"] and "  50  " in printed
    assert set(read_run(tmp_path)["files"]) == {p.name for p in tmp_path.iterdir()} - RUN_OWN
    for name in (
        "two_agent.json",
        "bellman.json",
        "topology.json",
        "topology_n20.json",
        "topology_n50.json",
        "topology_runs.csv",
        "REPORT.md",
        "bellman_sizes_cells.json",
        "topology_square.json",
        "topology_square_runs.csv",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    pngs = sorted(tmp_path.glob("*.png"))
    assert len(pngs) == 7 and all(p.read_bytes()[:8] == PNG for p in pngs)
    report = (tmp_path / "REPORT.md").read_text()
    for png in pngs:
        assert f"({png.name})" in report
    assert "9.51" in report and "0 edges lost" in report
    assert not list(tmp_path.glob(".*.tmp"))
    # The paper's protocols beside the defaults: both Bellman schemes at each size, and the
    # N = 10 study with square sampling, each number in REPORT.md read from its JSON.
    linear = json.loads((tmp_path / "bellman_sizes.json").read_text())
    cells = json.loads((tmp_path / "bellman_sizes_cells.json").read_text())
    assert {b["scheme"] for b in linear} == {"linear"} and {b["scheme"] for b in cells} == {"cells"}
    assert len(linear) == len(cells) == 2
    for lin, cel in zip(linear, cells, strict=True):
        row = (
            f"| ({lin['cells']}, {lin['quadrature']}) | {lin['h0']:.4f} | "
            f"{lin['residual']:.1e} | {cel['h0']:.4f} | {cel['residual']:.1e} | about 9.50 |"
        )
        assert row in report
    disk = json.loads((tmp_path / "topology.json").read_text())
    square = json.loads((tmp_path / "topology_square.json").read_text())
    assert disk["sampling"] == "disk" and square["sampling"] == "square"
    assert square["runs"] == disk["runs"] and square["rounds"] == disk["rounds"]
    for g in disk["groups"]:
        medians = [f"{r['groups'][g]['final_diameter']['median']:.3f}" for r in (disk, square)]
        line = next(x for x in report.splitlines() if x.startswith(f"| {g} | {medians[0]} ["))
        assert f"| {medians[1]} [" in line
    assert "ordering (complete < dense < medium < sparse < path) holds under disk" in report
    assert 'the paper\'s "cells" scheme' in printed and "square sampling:" in printed


@pytest.mark.slow
def test_reproduce_quick_twice_into_one_folder_gives_the_same_numbers(tmp_path):
    """The README's first command, run twice: the second run replaces the first, same numbers."""

    def numbers():
        data = json.loads((tmp_path / "topology.json").read_text())
        two = json.loads((tmp_path / "two_agent.json").read_text())
        return data["groups"], {k: v for k, v in two.items() if k != "seconds"}

    assert main(["reproduce", "--quick", "--out", str(tmp_path), "--no-progress"]) == 0
    first, first_id = numbers(), read_run(tmp_path)["run_id"]
    assert main(["reproduce", "--quick", "--out", str(tmp_path), "--no-progress"]) == 0
    second = read_run(tmp_path)
    assert second["run_id"] != first_id and numbers() == first
    assert {p.name for p in tmp_path.iterdir()} == set(second["files"]) | RUN_OWN


def test_policies_respect_the_unit_ball(rng):
    obs = np.full((4, 6, 6), -1.0)
    obs[..., 0] = 0.7
    obs[..., -1] = 0.2
    pos = rng.random((4, 6, 2))
    for name in POLICIES:
        policy = make_policy(name)
        policy.reset(4, 6, 2, rng)
        req = policy.act(obs, rng, positions=pos)
        assert req.shape == (4, 6, 2)
        assert (np.linalg.norm(req, axis=-1) <= 1.0 + 1e-12).all()
    assert make_policy("alpha=0.25").alpha == 0.25
    with pytest.raises(ValueError, match="alpha must lie"):
        make_policy("alpha=2")


def test_independent_check_of_a_policy_run(config):
    """A centroid run replayed through core.step: edges recomputed with numpy never shrink."""
    import swarm_env.sim.core as core
    from swarm_env.task.topologies import initial_positions

    rng = np.random.default_rng(4)
    pos = initial_positions("dense", rng, 20, 8)
    adj = independent_edges(pos, 1.0)
    policy = Centroid()
    policy.reset(20, 8, 2, rng)
    for _ in range(400):
        pos = core.step(pos, policy.act(None, rng, positions=pos), 1.0).positions
        new = independent_edges(pos, 1.0)
        assert not (adj & ~new).any()
        adj = new
