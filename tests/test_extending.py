"""The recipes of docs/extending.md (examples/extending.py): each registered extension works."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import swarm_env
from swarm_env.envs.batch import SwarmBatch

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "extending.py"


@pytest.fixture(scope="module")
def ext():
    spec = importlib.util.spec_from_file_location("extending_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)
    module.register_all()
    yield module
    # Leave the registries as other tests expect them ("mixed" draws from every topology).
    from baselines.policies import POLICIES
    from swarm_env.task.actions import ACTIONS
    from swarm_env.task.observations import OBSERVATIONS
    from swarm_env.task.rewards import REWARDS
    from swarm_env.task.topologies import TOPOLOGIES
    from training.policy.model_file import ALGORITHMS

    for registry, name in (
        (REWARDS, "mean_degree"),
        (REWARDS, "displacement"),
        (OBSERVATIONS, "nearest"),
        (ACTIONS, "throttle"),
        (TOPOLOGIES, "ring"),
        (POLICIES, "circling"),
        (ALGORITHMS, "counting_ppo"),
    ):
        registry.pop(name, None)


@pytest.mark.slow
def test_the_example_runs_and_keeps_every_edge():
    out = subprocess.run(
        [sys.executable, str(EXAMPLE)], capture_output=True, text=True, check=True
    ).stdout
    assert "edges lost: 0, connected: True" in out


def test_a_registered_reward_is_the_change_of_its_measure(ext):
    env = swarm_env.parallel_env(n_agents=8, topology="sparse", reward="mean_degree")
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    degree = lambda: env.engine.range_view(env.positions[None]).n_neighbors.mean()  # noqa: E731
    before = degree()
    _, rewards, _, _, _ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
    assert rewards["agent_0"] == pytest.approx(degree() - before, abs=1e-12)


def test_a_registered_encoding_observes_what_it_says(ext):
    env = swarm_env.parallel_env(n_agents=6, topology="dense", obs_mode="nearest", history=1)
    obs, _ = env.reset(seed=1)
    assert env.observation_space("agent_0").shape == (2 * 2 + 2,)  # two frames, one request
    pos = env.positions
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    np.fill_diagonal(dist, np.inf)
    assert obs["agent_2"][0] == pytest.approx(dist[2].min(), rel=1e-6)
    assert all(env.observation_space(a).contains(o) for a, o in obs.items())


def test_an_encoding_with_its_own_parameter_is_an_instance(ext):
    env = swarm_env.parallel_env(n_agents=6, topology="dense", obs_mode=ext.Nearest(k=3))
    obs, _ = env.reset(seed=1)
    assert env.observation_space("agent_0").shape == (4,)
    pos = env.positions
    dist = np.sort(np.linalg.norm(pos[:, None] - pos[None], axis=-1), axis=1)[:, 1:]
    np.testing.assert_allclose(obs["agent_2"][:3], dist[2, :3], rtol=1e-6)
    assert all(env.observation_space(a).contains(o) for a, o in obs.items())
    # Named, it is built by Nearest.from_options: the default k = 1.
    named = swarm_env.parallel_env(n_agents=6, topology="dense", obs_mode="nearest")
    assert named.observation_space("agent_0").shape == (2,)


def test_a_reward_with_its_own_state_is_one_class(ext):
    env = swarm_env.parallel_env(n_agents=8, topology="sparse", reward=ext.Displacement())
    env.reset(seed=2)
    start = env.positions.copy()
    rng = np.random.default_rng(0)
    total = np.zeros(8)
    for _ in range(5):
        _, rewards, _, _, _ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
        total += [rewards[a] for a in env.possible_agents]
    # The return telescopes: each agent's distance from its own start, kept by the reward.
    np.testing.assert_allclose(total, np.linalg.norm(env.positions - start, axis=1), atol=1e-12)
    assert env.engine.reward.new_state(3, env.options).shape == (3, 8, 2)
    env.reset(seed=3)  # a new episode restarts the reward's state
    _, rewards, _, _, _ = env.step({a: np.zeros(2) for a in env.agents})
    assert all(r == 0.0 for r in rewards.values())


def test_the_new_components_run_in_the_vector_env(ext):
    pytest.importorskip("stable_baselines3")
    returns = ext.vec_env_returns(num_swarms=3, rounds=6)
    assert returns.shape == (24,) and np.all(returns > 0)  # every agent moved off its start
    from swarm_env.envs.sb3 import make_vec_env

    vec = make_vec_env(2, n_agents=8, **ext.instances())
    assert vec.observation_space.shape == (4,)
    vec.seed(0)
    obs = vec.reset()
    assert obs.shape == (16, 4)
    np.testing.assert_allclose(obs[:, :2], 0.6, rtol=1e-6)  # Ring(spacing=0.6): two at 0.6 V


def test_components_given_as_instances_equal_their_names(ext):
    """The built-in classes as instances give the bits of their names (the same rules)."""
    from swarm_env.task.actions import DiscreteAction
    from swarm_env.task.observations import RangeHistogram
    from swarm_env.task.rewards import TreeStretch
    from swarm_env.task.topologies import TOPOLOGIES

    named = swarm_env.parallel_env(
        n_agents=7,
        topology="medium",
        obs_mode="histogram",
        bins=5,
        action_type="discrete",
        n_directions=6,
        reward="tree_stretch",
    )
    given = swarm_env.parallel_env(
        n_agents=7,
        topology=TOPOLOGIES["medium"](),
        obs_mode=RangeHistogram(5),
        action_type=DiscreteAction(2, 6),
        reward=TreeStretch(),
    )
    a, _ = named.reset(seed=4)
    b, _ = given.reset(seed=4)
    rng = np.random.default_rng(1)
    for _ in range(8):
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
        act = {k: int(rng.integers(7)) for k in a}
        a, ra, *_ = named.step(act)
        b, rb, *_ = given.step(act)
        assert ra == rb


def test_a_registered_action_type_and_topology_drive_the_vector_batch(ext):
    batch = SwarmBatch(3, n_agents=8, topology="ring", action_type="throttle", compass=True)
    batch.seed([0, 1, 2])
    batch.reset_swarms()
    start = batch.positions.copy()
    batch.step(np.full((24, 1), 0.5))
    moved = batch.positions - start
    assert np.all(moved[..., 1] == 0) and np.all(moved[..., 0] > 0)  # along the world x axis
    with pytest.raises(ValueError, match=r"slot 4 .* must be a number in \[0, 1\]"):
        batch.step(np.where(np.arange(24)[:, None] == 4, 2.0, 0.5))


def test_names_are_registered_once(ext):
    from swarm_env.task.rewards import register_reward
    from swarm_env.task.topologies import register_topology

    with pytest.raises(ValueError, match="already registered"):
        register_reward(ext.MeanDegree)
    with pytest.raises(ValueError, match="already registered"):
        register_topology(ext.Ring)
    # A registry holds classes: an instance is an option value, not a registration.
    with pytest.raises(ValueError, match="takes a Reward subclass, got an instance of MeanDegree"):
        register_reward(ext.MeanDegree())
    with pytest.raises(ValueError, match="takes a Topology subclass, got an instance of Ring"):
        register_topology(ext.Ring(spacing=0.6))


def test_a_registered_policy_runs_in_the_studies(ext):
    from baselines.experiments.evaluate import evaluate
    from baselines.experiments.study_config import StudyConfig
    from baselines.policies import make_policy

    policy = make_policy("circling")
    policy.reset(2, 6, 2, np.random.default_rng(0))
    first, second = policy.act(None, None), policy.act(None, None)
    np.testing.assert_allclose(np.linalg.norm(first, axis=-1), 1.0)
    assert not np.allclose(first, second)  # it turns
    result = evaluate(
        policy, StudyConfig(n_agents=6, runs=20, rounds=100, groups=("sparse",)), progress=False
    )
    assert result["policy"] == "circling" and result["groups"]["sparse"]["edges_lost"] == 0


def test_an_experiment_added_as_a_subcommand_writes_one_run(ext, tmp_path, capsys):
    from swarm_env.run import cli
    from swarm_env.run.results import read_run

    parser = cli._Parser(prog="swarm-env")
    ext.add_spread(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(
        ["spread", "--sizes", "6,8", "--runs", "4", "--rounds", "30", "--out", str(tmp_path)]
    )
    args.argv = ["spread", "--sizes", "6,8"]
    assert args.func(args) == 0
    result = json.loads((tmp_path / "spread.json").read_text())
    assert set(result["median"]) == {"6", "8"} and all(v >= 1.0 for v in result["median"].values())
    assert "spread.json" in read_run(tmp_path)["files"]
    assert "N = 6:" in capsys.readouterr().out


@pytest.mark.slow
def test_a_registered_algorithm_trains_and_its_model_evaluates(ext, tmp_path, signing_key):
    pytest.importorskip("stable_baselines3")
    from training.policy.model_policy import ModelPolicy
    from training.sb3.config_file import load_config
    from training.sb3.train import train

    cfg, _ = load_config(
        "training/configs/ppo.yaml",
        "tiny",
        [
            "algo=counting_ppo",
            "total_timesteps=640",
            "num_swarms=2",
            "checkpoint_every=0",
            "eval_runs=4",
            "env.n_agents=6",
            "hyperparams.batch_size=64",
        ],
    )
    ext.CountingPPO.updates = 0
    train(cfg, tmp_path, setting="tiny", progress=False)
    assert ext.CountingPPO.updates >= 1
    policy = ModelPolicy.load(tmp_path / "model.zip")
    assert policy.meta["algo"] == "counting_ppo"


def test_the_built_in_groups_keep_their_seed_offsets():
    from baselines.experiments.study_config import group_seed_offset

    # What every committed result (swarm-env reproduce, the leaderboard) was drawn with.
    table = {
        "complete": 0,
        "dense": 1_000,
        "medium": 2_000,
        "sparse": 3_000,
        "path": 4_000,
        "geometric": 5_000,
        "lattice": 6_000,
        "blob": 7_000,
    }
    assert {g: group_seed_offset(g) for g in table} == table


def test_a_registered_topology_is_a_group_of_the_studies_evaluate_and_the_leaderboard(ext):
    # The Ring of the example is a study group like a built-in one.
    import zlib

    from baselines.experiments.evaluate import evaluate
    from baselines.experiments.leaderboard import LeaderboardConfig, run_leaderboard
    from baselines.experiments.leaderboard_entries import leaderboard_entries
    from baselines.experiments.study import run_topology_study
    from baselines.experiments.study_config import StudyConfig, group_seed_offset
    from baselines.policies import make_policy

    offset = group_seed_offset("ring")
    assert offset == 10_000 + 1_000 * (zlib.crc32(b"ring") % 1_000_000)  # stable, from its name
    config = StudyConfig(n_agents=6, runs=4, rounds=20, groups=("ring", "sparse"))
    study = run_topology_study(config, progress=False)
    assert study["groups"]["ring"]["edges_lost"] == 0
    again = run_topology_study(config, progress=False)  # the same seed, the same starts
    assert study["per_run"]["ring"]["final_diameter"] == again["per_run"]["ring"]["final_diameter"]
    result = evaluate(make_policy("tumble"), config, progress=False)
    assert set(result["comparison"]["groups"]) == {"ring", "sparse"}
    board = run_leaderboard(
        leaderboard_entries(["tumble"]),
        LeaderboardConfig(sizes=(6,), groups=("ring", "sparse"), runs=2, rounds=10),
        workers=1,
        progress=False,
    )
    assert board["seeds"]["group_offsets"]["ring"] == offset
    assert {c["group"] for c in board["cells"]} == {"ring", "sparse"}
    env = swarm_env.parallel_env(n_agents=6, topology="ring", max_cycles=5)
    _, infos = env.reset(seed=0)
    assert infos["agent_0"]["connected"]


def test_a_topology_may_choose_its_seed_offset_and_groups_never_share_one(ext):
    from dataclasses import dataclass

    from baselines.experiments.study_config import StudyConfig, group_seed_offset
    from swarm_env.task.topologies import TOPOLOGIES, register_topology

    @dataclass(frozen=True)
    class Fixed(ext.Ring):
        name: str = "ring-fixed"
        seed_offset: int = 3_000  # sparse's

    register_topology(Fixed)
    try:
        assert group_seed_offset("ring-fixed") == 3_000
        StudyConfig(n_agents=6, groups=("ring-fixed", "path"))
        with pytest.raises(ValueError, match="'sparse' and 'ring-fixed' have the same seed offset"):
            StudyConfig(n_agents=6, groups=("sparse", "ring-fixed"))
    finally:
        TOPOLOGIES.pop("ring-fixed", None)
