"""A component of every kind, from a module outside the package (tests/plugins/kinds.py),
registered by class: each works by name in the environment, and the topology in a study."""

import importlib.util
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

import swarm_env

PLUGINS = Path(__file__).resolve().parent / "plugins" / "kinds.py"


@pytest.fixture(scope="module")
def kinds():
    from swarm_env.task.actions import ACTIONS
    from swarm_env.task.observations import OBSERVATIONS
    from swarm_env.task.penalties import PENALTIES
    from swarm_env.task.rewards import REWARDS
    from swarm_env.task.topologies import TOPOLOGIES

    spec = importlib.util.spec_from_file_location("plugin_kinds", PLUGINS)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
    spec.loader.exec_module(module)  # registers every class (the decorators)
    yield module
    for registry, name in (
        (REWARDS, "plugin_mean_farthest"),
        (OBSERVATIONS, "plugin_count_farthest"),
        (TOPOLOGIES, "plugin_cluster"),
        (PENALTIES, "plugin_isolated"),
        (ACTIONS, "plugin_raw"),
    ):
        registry.pop(name, None)
    sys.modules.pop(spec.name, None)


def test_every_registry_holds_the_classes(kinds):
    from swarm_env.task.actions import ACTIONS
    from swarm_env.task.observations import OBSERVATIONS
    from swarm_env.task.penalties import PENALTIES
    from swarm_env.task.rewards import REWARDS
    from swarm_env.task.topologies import TOPOLOGIES

    assert REWARDS["plugin_mean_farthest"] is kinds.MeanFarthest
    assert OBSERVATIONS["plugin_count_farthest"] is kinds.CountAndFarthest
    assert TOPOLOGIES["plugin_cluster"] is kinds.Cluster
    assert PENALTIES["plugin_isolated"] is kinds.Isolated
    assert ACTIONS["plugin_raw"] is kinds.Raw
    # The options' choices and help are read from the registries.
    assert "plugin_isolated" in swarm_env.EnvOptions.help("penalty")


def test_a_plugin_reward_encoding_and_topology_run_by_name(kinds):
    env = swarm_env.parallel_env(
        n_agents=6,
        topology="plugin_cluster",
        obs_mode="plugin_count_farthest",
        reward="plugin_mean_farthest",
        max_cycles=5,
    )
    obs, infos = env.reset(seed=2)
    assert env.observation_space("agent_0").shape == (2,)
    pos = env.positions
    assert np.abs(pos).max() <= 0.3  # the cluster's square, at its default half-side
    assert all(info["n_neighbors"] == 5 for info in infos.values())  # complete
    np.testing.assert_allclose(obs["agent_1"], [1.0, infos["agent_1"]["farthest_range"]], rtol=1e-6)
    before = np.mean([infos[a]["farthest_range"] for a in env.possible_agents])
    rng = np.random.default_rng(0)
    _, rewards, _, _, infos = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
    after = np.mean([infos[a]["farthest_range"] for a in env.possible_agents])
    assert rewards["agent_0"] == pytest.approx(after - before, abs=1e-12)
    assert after != before


def test_an_encoding_instance_keeps_its_parameters(kinds):
    env = swarm_env.parallel_env(
        n_agents=6, topology="plugin_cluster", obs_mode=kinds.CountAndFarthest(2.0)
    )
    obs, _ = env.reset(seed=2)
    assert obs["agent_0"][0] == pytest.approx(2.0)  # scaled: five neighbours of five
    assert env.observation_space("agent_0").high.tolist() == [2.0, 2.0]


def test_a_plugin_penalty_charges_what_it_says(kinds):
    common = dict(n_agents=8, topology="sparse", shield=False, max_step=1.0, max_cycles=30)
    charged = swarm_env.parallel_env(loss_penalty=0.5, penalty="plugin_isolated", **common)
    free = swarm_env.parallel_env(**common)
    charged.reset(seed=4)
    free.reset(seed=4)
    rng = np.random.default_rng(1)
    alone_total = 0
    for _ in range(30):
        if not charged.agents:
            break
        act = {a: rng.uniform(-1, 1, 2) for a in charged.agents}
        _, paid, *_, infos = charged.step(act)
        _, plain, *_ = free.step(act)
        alone = sum(infos[a]["n_neighbors"] == 0 for a in charged.possible_agents)
        alone_total += alone
        assert paid["agent_0"] == pytest.approx(plain["agent_0"] - 0.5 * alone, abs=1e-12)
    assert alone_total > 0  # the charge was tested, not only its absence


def test_a_plugin_action_type_is_checked_by_the_engine(kinds):
    assert not kinds.Raw.decodes_checked and swarm_env.ACTIONS["vector"].decodes_checked
    env = swarm_env.parallel_env(n_agents=6, topology="plugin_cluster", action_type="plugin_raw")
    env.reset(seed=0)
    with pytest.raises(
        ValueError, match=r"decoded the action of agent 'agent_3' to .*requests must be finite"
    ):
        env.step(
            {a: np.array([np.nan, 0.0]) if a == "agent_3" else np.zeros(2) for a in env.agents}
        )
    _, _, _, _, infos = env.step({a: np.array([1.0, 0.0]) for a in env.agents})
    assert infos["agent_0"]["connected"]


def test_a_plugin_topology_is_a_study_group(kinds):
    from baselines.experiments.study import run_topology_study
    from baselines.experiments.study_config import StudyConfig, group_seed_offset

    offset = group_seed_offset("plugin_cluster")
    assert offset == 10_000 + 1_000 * (zlib.crc32(b"plugin_cluster") % 1_000_000)
    config = StudyConfig(n_agents=6, runs=4, rounds=20, groups=("plugin_cluster",))
    study = run_topology_study(config, progress=False)
    group = study["groups"]["plugin_cluster"]
    assert group["edges_lost"] == 0 and group["final_diameter"]["median"] > 0.85
    again = run_topology_study(config, progress=False)
    assert study["per_run"]["plugin_cluster"] == again["per_run"]["plugin_cluster"]


@pytest.mark.slow
def test_plugins_train_and_the_model_runs_in_evaluate_and_the_leaderboard(
    kinds, tmp_path, signing_key
):
    # Every kind of the plugin file at once in one training run, by name: its reward, encoding,
    # start and action type, and its penalty where edges can break (no shield); the model then
    # runs in evaluate and the leaderboard on the plugin's start as a group of its own.
    pytest.importorskip("stable_baselines3")
    from baselines.experiments.evaluate import evaluate
    from baselines.experiments.leaderboard import LeaderboardConfig, run_leaderboard
    from baselines.experiments.leaderboard_entries import leaderboard_entries
    from baselines.experiments.study_config import StudyConfig
    from training.policy.model_policy import ModelPolicy
    from training.sb3.config_file import load_config
    from training.sb3.train import train

    plugin_env = {
        "reward": "plugin_mean_farthest",
        "obs_mode": "plugin_count_farthest",
        "topology": "plugin_cluster",
        "action_type": "plugin_raw",
        "shield": False,
        "loss_penalty": 0.5,
        "penalty": "plugin_isolated",
    }
    cfg, _ = load_config(
        "training/configs/ppo.yaml",
        "tiny",
        [
            "total_timesteps=640",
            "num_swarms=2",
            "checkpoint_every=0",
            "eval_runs=4",
            "env.n_agents=6",
            "env.history=0",
            "full_radius=false",
            "hyperparams.batch_size=64",
            "hyperparams.policy_kwargs={net_arch: [16]}",
            *(
                f"env.{k}={str(v).lower() if isinstance(v, bool) else v}"
                for k, v in plugin_env.items()
            ),
        ],
    )
    out = tmp_path / "plugin_model"
    summary = train(cfg, out, setting="tiny", progress=False)
    assert summary["trained_timesteps"] >= 640
    policy = ModelPolicy.load(out / "model.zip")
    assert {k: policy.meta["env"][k] for k in plugin_env} == plugin_env
    config = StudyConfig(n_agents=6, runs=4, rounds=10, groups=("plugin_cluster",), shield=False)
    result = evaluate(policy, config, progress=False)
    assert set(result["comparison"]["groups"]) == {"plugin_cluster"}
    board = run_leaderboard(
        leaderboard_entries(["random", "plugin_model"], tmp_path),
        LeaderboardConfig(sizes=(6,), groups=("plugin_cluster",), runs=2, rounds=10),
        workers=1,
        progress=False,
    )
    assert {c["group"] for c in board["cells"]} == {"plugin_cluster"}
    cells = {c["policy"]: c for c in board["cells"]}
    assert set(cells) == {"random", "centroid", "plugin_model"}
    model = cells["plugin_model"]
    assert model["status"] == "ok" and model["edges_lost"] == 0  # the leaderboard's shield
    assert model["median"] != cells["random"]["median"]  # its own actions, not random's
