"""The training pipeline: PPO learns, save/load/evaluate, repeatability, bad input."""

import csv
import json
import zipfile

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

import swarm_env  # noqa: E402
import swarm_env.envs.sb3  # noqa: E402
from baselines.experiments.evaluate import evaluate  # noqa: E402
from baselines.experiments.study import run_topology_study
from baselines.experiments.study_config import StudyConfig  # noqa: E402
from baselines.policies import load_policy, make_policy  # noqa: E402
from swarm_env.run.cli import main  # noqa: E402
from training.policy.model_file import env_options  # noqa: E402
from training.policy.model_policy import ModelPolicy, load_model  # noqa: E402
from training.sb3.config import TrainConfig, validate  # noqa: E402
from training.sb3.config_file import load_config  # noqa: E402
from training.sb3.rules import ConfigError  # noqa: E402
from training.sb3.train import train  # noqa: E402

CONFIGS = "training/configs"


# Checkpoints are signed with a key of this test module, not the user's (conftest.py).
pytestmark = pytest.mark.usefixtures("signing_key")


def tiny(**changes) -> TrainConfig:
    """A config that trains in about a second: 8 swarms of 6, short episodes, a small net."""
    fields = {
        "algo": "ppo",
        "num_swarms": 8,
        "total_timesteps": 6000,
        "seed": 0,
        "env": {"n_agents": 6, "topology": "sparse", "max_cycles": 20, "history": 1},
        "hyperparams": {
            "n_steps": 16,
            "batch_size": 384,
            "n_epochs": 2,
            "policy_kwargs": {"net_arch": [16, 16]},
        },
        "log_every": 1000,
        "checkpoint_every": 2000,
        "eval_runs": 10,
    }
    fields.update(changes)
    return validate(TrainConfig(**fields))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    summary = train(tiny(), out, setting="tiny", progress=False)
    return out, summary


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_ppo_learns_to_move_apart_and_beats_stay(tmp_path):
    """The trivially learnable setting: two agents start within V/5 (``complete``), the
    ``diameter`` reward pays for every bit of distance gained, so the policy must learn to use
    its whole certified radius (``stay`` earns nothing; the best return reaches V)."""
    cfg = validate(
        TrainConfig(
            num_swarms=16,
            total_timesteps=20_000,
            seed=0,
            env={"n_agents": 2, "topology": "complete", "max_cycles": 8},
            hyperparams={
                "n_steps": 32,
                "batch_size": 256,
                "n_epochs": 4,
                "learning_rate": 1e-3,
                "policy_kwargs": {"net_arch": [16]},
            },
            checkpoint_every=0,
            eval_runs=20,
        )
    )
    train(cfg, tmp_path, progress=False)
    study = StudyConfig(n_agents=2, runs=100, rounds=8, groups=("complete",), seed=5)
    learned, stay = (
        np.median(
            run_topology_study(study, progress=False, policy=p)["per_run"]["complete"][
                "final_diameter"
            ]
        )
        for p in (ModelPolicy.load(tmp_path / "model.zip"), make_policy("stay"))
    )
    assert stay < 0.25 and learned > 0.95


@pytest.mark.slow
def test_train_writes_every_file(trained):
    out, summary = trained
    for name in (
        "model.zip",
        "config.yaml",
        "progress.csv",
        "evaluations.csv",
        "train.json",
        "evaluation.json",
    ):
        assert (out / name).is_file(), name
    rows = read_csv(out / "progress.csv")
    assert list(rows[0]) == [
        "timesteps",
        "wall_s",
        "steps_per_s",
        "env_steps_per_s",
        "episodes",
        "episode_return",
        "final_diameter",
    ]
    assert int(rows[-1]["timesteps"]) == summary["timesteps"] >= 6000
    assert any(r["final_diameter"] for r in rows) and float(rows[0]["steps_per_s"]) > 0
    checkpoints = sorted(p.name for p in (out / "checkpoints").glob("*.zip"))
    # At the first rollout boundary (768 agent steps) after each 2000.
    assert checkpoints == ["step_0000002304.zip", "step_0000004608.zip"]
    evals = read_csv(out / "evaluations.csv")
    assert evals[-1]["group"] == "sparse" and evals[-1]["runs"] == "10"
    evaluation = json.loads((out / "evaluation.json").read_text())
    assert set(evaluation["comparison"]["policies"]["sparse"]) == {
        "random",
        "model",
        "ballistic",
        "tumble",
        "centroid",
    }
    assert "model" in evaluation["comparison"]["gap_closed"]["sparse"]
    import yaml

    resolved = yaml.safe_load((out / "config.yaml").read_text())
    assert resolved["setting"] == "tiny" and resolved["env"]["history"] == 1
    assert resolved["eval_seed"] == 72_010_001


def test_model_policy_acts_as_model_predict_and_reencodes_like_the_env(trained):
    out, _ = trained
    policy = load_policy(str(out / "model.zip"))
    model = load_model(out / "model.zip")
    assert isinstance(policy, ModelPolicy) and policy.body_frame and not policy.privileged
    env = swarm_env.parallel_env(n_agents=6, topology="sparse", max_cycles=20, history=1)
    obs, _ = env.reset(seed=4)
    rng = np.random.default_rng(0)
    policy.reset(1, 6, 2, rng)
    while env.agents:
        requests = policy.act(policy.observe(env.range_view(), env.options.visibility), rng)[0]
        stacked = np.stack([obs[a] for a in env.possible_agents])
        # The policy's own encoding of the range view is the env's observation.
        np.testing.assert_array_equal(policy.observation[0], stacked)
        predicted, _ = model.predict(stacked, deterministic=True)
        np.testing.assert_allclose(requests, predicted, atol=1e-5)
        obs, *_ = env.step(dict(zip(env.possible_agents, requests, strict=True)))


@pytest.mark.slow
def test_histogram_model_observes_as_the_env(tmp_path):
    cfg = tiny(
        total_timesteps=800,
        checkpoint_every=0,
        eval_runs=2,
        env={
            "n_agents": 6,
            "max_cycles": 10,
            "obs_mode": "histogram",
            "bins": 7,
            "history": 2,
            "action_type": "discrete",
            "n_directions": 5,
            "compass": True,
        },
    )
    train(cfg, tmp_path, progress=False)
    policy = ModelPolicy.load(tmp_path)  # a training folder works too
    assert not policy.body_frame  # compass: world frame
    env = swarm_env.parallel_env(**cfg.env)
    obs, _ = env.reset(seed=2)
    rng = np.random.default_rng(1)
    policy.reset(1, 6, 2, rng)
    while env.agents:
        requests = policy.act(policy.observe(env.range_view(), 1.0), rng)[0]
        np.testing.assert_array_equal(
            policy.observation[0], np.stack([obs[a] for a in env.possible_agents])
        )
        actions = {
            a: int(np.argmax(np.all(np.isclose(env.engine.action.table, r), 1)))
            for a, r in zip(env.possible_agents, requests, strict=True)
        }
        obs, *_ = env.step(actions)


def test_cli_evaluate_a_trained_model_beside_the_baselines(trained, tmp_path, capsys):
    out, _ = trained
    code = main(
        [
            "evaluate",
            "--policy",
            str(out / "model.zip"),
            "--topology",
            "sparse",
            "--n-agents",
            "6",
            "--runs",
            "20",
            "--rounds",
            "20",
            "--workers",
            "2",
            "--no-progress",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    data = json.loads((tmp_path / "evaluate.json").read_text())
    rows = data["comparison"]["policies"]["sparse"]
    assert set(rows) == {"random", str(out / "model.zip"), "ballistic", "tumble", "centroid"}
    assert rows["centroid"]["median"] > rows["random"]["median"]
    gap = data["comparison"]["gap_closed"]["sparse"]["tumble"]
    assert gap["ci95"][0] <= gap["fraction"] <= gap["ci95"][1]
    # The same runs as a direct evaluation in one process.
    direct = evaluate(
        ModelPolicy.load(out / "model.zip"),
        StudyConfig(n_agents=6, runs=20, rounds=20, groups=("sparse",)),
        progress=False,
        compare_with=(),
    )
    assert direct["per_run"]["sparse"]["final_diameter"] == pytest.approx(
        [float(r["final_diameter"]) for r in read_csv(tmp_path / "evaluate_runs.csv")],
        rel=1e-12,
    )


def test_a_model_under_other_observations_gets_a_clear_error(trained):
    out, _ = trained
    policy = ModelPolicy.load(out / "model.zip")
    with pytest.raises(ValueError, match=r"expects observations of shape \(14,\).*n_agents=10"):
        evaluate(policy, StudyConfig(n_agents=10, runs=5, rounds=5, groups=("sparse",)))
    with pytest.raises(ValueError, match="trained in dim 2"):
        policy.check_setting(6, 3)


def test_cli_evaluate_under_other_observations_is_a_one_line_error(trained, tmp_path, capsys):
    out, _ = trained
    code = main(
        [
            "evaluate",
            "--policy",
            str(out / "model.zip"),
            "--n-agents",
            "10",
            "--out",
            str(tmp_path / "o"),
            "--no-progress",
        ]
    )
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert "expects observations of shape" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "o").exists()  # nothing ran, nothing was written


@pytest.mark.slow
def test_seeded_training_is_repeatable(tmp_path, trained):
    out, _ = trained
    again = tmp_path / "again"
    train(tiny(), again, setting="tiny", progress=False)
    first, second = load_model(out / "model.zip"), load_model(again / "model.zip")
    second_params = second.policy.state_dict()
    for name, a in first.policy.state_dict().items():
        assert (a == second_params[name]).all(), name
    cols = ("timesteps", "episodes", "episode_return", "final_diameter")
    assert [[r[c] for c in cols] for r in read_csv(out / "progress.csv")] == [
        [r[c] for c in cols] for r in read_csv(again / "progress.csv")
    ]


@pytest.mark.slow
def test_cli_train_smoke_run(tmp_path, capsys):
    code = main(
        [
            "train",
            "--config",
            f"{CONFIGS}/ppo.yaml",
            "--setting",
            "tiny",
            "--set",
            "total_timesteps=1000",
            "--set",
            "env.n_agents=6",
            "--set",
            "eval_runs=4",
            "--set",
            "hyperparams.n_steps=16",
            "--set",
            "hyperparams.batch_size=384",
            "--no-progress",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    assert "trained tiny (ppo, native vec env, 48 slots)" in text
    wrote = next(line for line in text.splitlines() if line.startswith("wrote "))
    for name in (
        "model.zip",
        "config.yaml",
        "progress.csv",
        "evaluations.csv",
        "evaluation.json",
        "train.json",
        "learning_curve.png",
    ):
        assert name in wrote and (tmp_path / name).is_file(), name
    summary = json.loads((tmp_path / "train.json").read_text())
    assert summary["command"].startswith("swarm-env train --config training/configs/ppo.yaml")
    assert summary["timesteps"] >= 1000 and (tmp_path / "model.zip").is_file()


def test_cli_train_interrupt_message_starts_its_own_line(tmp_path, capsys, monkeypatch):
    from stable_baselines3 import PPO

    calls = {"n": 0}
    original = PPO.train

    def interrupting(self):
        calls["n"] += 1
        if calls["n"] == 2:  # Ctrl-C while the progress bar is drawn
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(PPO, "train", interrupting)
    code = main(
        [
            "train",
            "--config",
            f"{CONFIGS}/ppo.yaml",
            "--setting",
            "tiny",
            "--set",
            "env.n_agents=6",
            "--set",
            "hyperparams.n_steps=16",
            "--set",
            "hyperparams.batch_size=384",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 130
    err = capsys.readouterr().err
    assert "train ppo:" in err  # the bar was drawn, and ended before the message
    message = f"swarm-env train: interrupted; the model so far is in {tmp_path / 'checkpoints'}"
    assert "\n" + message in err
    assert (tmp_path / "checkpoints" / "interrupted_0000001536.zip").is_file()


@pytest.mark.parametrize(
    "config",
    [
        f"{CONFIGS}/ppo.yaml:sparse-n10",
        f"{CONFIGS}/ppo.yaml:sparse-n10-unshielded",
        f"{CONFIGS}/ppo.yaml:any-n",
        f"{CONFIGS}/ppo.yaml:any-n-ppo",
        f"{CONFIGS}/sac.yaml:sparse-n10",
        f"{CONFIGS}/sac.yaml:tiny",
    ],
)
def test_shipped_configs_build_their_env_and_algorithm(config):
    # Each shipped setting makes its vector env and an untrained model of its algorithm with its
    # hyperparameters (a broken key or value fails here), on the environment's own spaces.
    import dataclasses

    from training.policy.model_file import algorithm_class
    from training.sb3.envs import make_training_env
    from training.sb3.train import _resolve_hyperparams

    path, setting = config.split(":")
    cfg, name = load_config(path, setting)
    assert name == setting
    cfg = dataclasses.replace(cfg, num_swarms=2)
    venv = make_training_env(cfg)
    model = algorithm_class(cfg.algo)(
        cfg.policy, venv, seed=0, device="cpu", **_resolve_hyperparams(cfg, env_options(cfg.env))
    )
    env = swarm_env.parallel_env(**cfg.env)
    assert model.observation_space == env.observation_space("agent_0")
    assert model.action_space == env.action_space("agent_0")
    assert venv.num_envs == 2 * sum(cfg.sizes or [env.options.n_agents])


@pytest.mark.parametrize("setting", ["sparse-n10", "sparse-n10-unshielded", "any-n"])
def test_the_shipped_model_was_trained_on_its_shipped_setting(setting):
    import yaml

    cfg, _ = load_config(f"{CONFIGS}/ppo.yaml", setting)
    shipped = yaml.safe_load(open(f"training/models/{setting}/config.yaml"))
    assert shipped["setting"] == setting
    assert env_options(shipped["env"]) == env_options(cfg.env)
    assert shipped["hyperparams"] == cfg.hyperparams and shipped["algo"] == cfg.algo
    assert shipped["full_radius"] == cfg.full_radius
    assert (shipped["total_timesteps"], shipped["seed"]) == (cfg.total_timesteps, cfg.seed)
    assert shipped.get("sizes", []) == cfg.sizes
    assert shipped.get("imitate", {}) == cfg.imitate


@pytest.mark.slow
def test_sac_trains_briefly(tmp_path):
    cfg, _ = load_config(
        f"{CONFIGS}/sac.yaml",
        "tiny",
        ["total_timesteps=600", "hyperparams.learning_starts=200", "eval_runs=2"],
    )
    summary = train(cfg, tmp_path, progress=False)
    assert summary["algo"] == "sac" and (tmp_path / "model.zip").is_file()
    policy = ModelPolicy.load(tmp_path / "model.zip")
    model = load_model(tmp_path / "model.zip")
    venv_obs = np.random.default_rng(0).uniform(-1, 1, (7, model.observation_space.shape[0]))
    policy.reset(1, 10, 2, np.random.default_rng(0))
    np.testing.assert_allclose(
        policy._act(venv_obs, None),
        model.predict(venv_obs.astype(np.float32), deterministic=True)[0],
        atol=1e-5,
    )


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["lerning_rate=0.1"], "unknown config key 'lerning_rate'"),
        (["num_swarms=0"], "num_swarms must be an integer >= 1"),
        (["seed=abc"], "seed must be an integer"),
        (["env.n_agents=1"], "n_agents must be an integer >= 2"),
        (["env.reward=area"], "reward must be one of"),
        (["env.colour=1"], "env.colour: unknown environment option"),
        (["hyperparams.n_stepz=8"], "hyperparams.n_stepz: not a parameter of PPO"),
        (["hyperparams.seed=8"], "hyperparams.seed is set by the pipeline"),
        (["algo=dqn"], "algo must be one of"),
        (["vec_env=gym"], "vec_env must be one of"),
        (["tensorboard=maybe"], "tensorboard must be true or false"),
        (["novalue"], "--set expects key=value"),
    ],
)
def test_bad_config_names_the_key(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_config(f"{CONFIGS}/ppo.yaml", "tiny", overrides)


def test_bad_config_files_and_settings(tmp_path, capsys):
    with pytest.raises(ConfigError, match="choose one with --setting"):
        load_config(f"{CONFIGS}/ppo.yaml")
    with pytest.raises(ConfigError, match="has no setting 'huge'"):
        load_config(f"{CONFIGS}/ppo.yaml", "huge")
    single = tmp_path / "one.yaml"
    single.write_text("algo: ppo\nenv: {n_agents: 4, topology: complete}\nbogus: 1\n")
    with pytest.raises(ConfigError, match="unknown config key 'bogus'"):
        load_config(single)
    single.write_text("algo: sac\nenv: {action_type: discrete}\n")
    with pytest.raises(ConfigError, match="needs continuous actions"):
        load_config(single)
    code = main(
        [
            "train",
            "--config",
            f"{CONFIGS}/ppo.yaml",
            "--setting",
            "tiny",
            "--set",
            "env.max_cycles=0",
            "--out",
            str(tmp_path / "x"),
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "max_cycles must be an integer >= 1" in err and "Traceback" not in err


def test_resume_from_missing_or_corrupt_checkpoint_says_so(tmp_path, capsys):
    base = [
        "train",
        "--config",
        f"{CONFIGS}/ppo.yaml",
        "--setting",
        "tiny",
        "--out",
        str(tmp_path / "out"),
    ]
    assert main(base + ["--resume", str(tmp_path / "nothing.zip")]) == 2
    assert "no checkpoint at" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(base + ["--resume", str(tmp_path / "empty")]) == 2
    assert "no checkpoint to resume from" in capsys.readouterr().err
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(b"PK\x03\x04 this is not a model")
    assert main(base + ["--resume", str(corrupt)]) == 2
    assert "not a readable Stable-Baselines3 model" in capsys.readouterr().err
    with pytest.raises(ValueError, match="corrupt or truncated"):
        ModelPolicy.load(corrupt)
    foreign = tmp_path / "foreign.zip"
    with zipfile.ZipFile(foreign, "w") as z:
        z.writestr("data", json.dumps({"policy_class": "x"}))
    with pytest.raises(ValueError, match="was not saved by `swarm-env train`"):
        ModelPolicy.load(foreign)


@pytest.mark.slow
def test_interrupted_run_keeps_its_last_checkpoint_usable(tmp_path, monkeypatch):
    from stable_baselines3 import PPO

    calls = {"n": 0}
    original = PPO.train

    def interrupting(self):
        calls["n"] += 1
        if calls["n"] == 4:  # after a checkpoint at 2016 agent steps: Ctrl-C
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(PPO, "train", interrupting)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        train(tiny(), out, progress=False)
    monkeypatch.setattr(PPO, "train", original)
    names = sorted(p.name for p in (out / "checkpoints").glob("*.zip"))
    assert names[0] == "interrupted_0000003072.zip" and "step_0000002304.zip" in names
    assert not (out / "model.zip").exists()
    # A save killed half-way leaves only a hidden partial file, which resuming ignores.
    (out / "checkpoints" / ".step_0000009999.partial.zip").write_bytes(b"half")
    for name in names:
        ModelPolicy.load(out / "checkpoints" / name)
    rows_before = len(read_csv(out / "progress.csv"))
    summary = train(tiny(), out, resume=out, progress=False)
    assert summary["resumed_from"].endswith("interrupted_0000003072.zip")
    assert summary["timesteps"] >= 6000 and summary["trained_timesteps"] < 6000
    assert len(read_csv(out / "progress.csv")) > rows_before
    with pytest.raises(ValueError, match="trained with algo 'ppo' and env"):
        train(tiny(env={"n_agents": 7, "topology": "sparse"}), out, resume=out, progress=False)


@pytest.mark.slow
def test_range_change_features_model_round_trip(tmp_path):
    from training.inputs import range_change_features

    cfg = tiny(
        total_timesteps=800,
        checkpoint_every=0,
        eval_runs=2,
        hyperparams={
            "n_steps": 16,
            "batch_size": 384,
            "n_epochs": 1,
            "policy_kwargs": {"net_arch": [16], "features_extractor_class": "RangeChanges"},
        },
    )
    train(cfg, tmp_path, progress=False)
    model = load_model(tmp_path / "model.zip")
    assert type(model.policy.features_extractor).__name__ == "RangeChanges"
    policy = ModelPolicy.load(tmp_path / "model.zip")
    policy.reset(1, 6, 2, np.random.default_rng(0))
    venv = swarm_env.envs.sb3.make_vec_env(2, **cfg.env)
    venv.seed(0)
    obs = venv.reset()
    for _ in range(4):
        obs, *_ = venv.step(model.predict(obs, deterministic=True)[0])
    np.testing.assert_allclose(
        policy._act(obs.astype(np.float64), None),
        model.predict(obs, deterministic=True)[0],
        atol=1e-5,
    )
    # Hand-checked: agent 0's first slot grew by 0.1 V while its radius was 0.25 V.
    frame_old = np.array([0.5, 0.2, -1.0, -1.0, -1.0, 0.4])
    frame_new = np.array([0.6, 0.2, 0.3, -1.0, -1.0, 0.6])
    feats = range_change_features(np.concatenate([frame_new, frame_old, [1.0, 0.0]]), 6, 1)
    np.testing.assert_allclose(
        feats,
        np.r_[frame_new, 0.4, 0.0, 0.0, 0.0, 0.0, (1.1 / 3 - 0.35) / 0.25, 0.2, 1.0, 0.0],
        rtol=1e-6,
    )


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["hyperparams.policy_kwargs.features_extractor_class=Conv"], "must be one of Range"),
        (
            ["env.history=0", "hyperparams.policy_kwargs.features_extractor_class=RangeChanges"],
            "needs env.obs_mode 'sorted' and env.history >= 1",
        ),
    ],
)
def test_bad_features_extractor_names_the_key(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_config(f"{CONFIGS}/ppo.yaml", "tiny", overrides)


@pytest.mark.slow
def test_full_radius_models_always_use_the_whole_radius(tmp_path):
    cfg = tiny(total_timesteps=800, checkpoint_every=0, eval_runs=2, full_radius=True)
    train(cfg, tmp_path, progress=False)
    policy = ModelPolicy.load(tmp_path / "model.zip")
    env = swarm_env.parallel_env(**cfg.env)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    policy.reset(1, 6, 2, rng)
    for _ in range(5):
        requests = policy.act(policy.observe(env.range_view(), 1.0), rng)[0]
        np.testing.assert_array_equal(
            policy.observation[0], np.stack([obs[a] for a in env.possible_agents])
        )
        np.testing.assert_allclose(np.linalg.norm(requests, axis=1), 1.0)
        obs, *_ = env.step(dict(zip(env.possible_agents, requests, strict=True)))
    with pytest.raises(ConfigError, match="full_radius applies to env.action_type 'vector'"):
        tiny(full_radius=True, env={"n_agents": 6, "action_type": "angle"})


@pytest.mark.slow
def test_example_train_tiny_runs(tmp_path):
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "examples/train_tiny.py", "--timesteps", "2000", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "tiny PPO" in done.stdout and "centroid" in done.stdout
    assert (tmp_path / "model.zip").is_file()


def test_the_shipped_model_loads_with_its_options():
    policy = ModelPolicy.load("training/models/sparse-n10/model.zip")
    assert policy.options["history"] == 1 and policy.options["reward"] == "local"
    assert policy.full_radius and policy.actor["features"] == {
        "name": "RangeChanges",
        "frame_size": 10,
        "history": 1,
        "dim": 2,
    }
    result = evaluate(
        policy,
        StudyConfig(n_agents=10, runs=10, rounds=20, groups=("sparse",)),
        progress=False,
        compare_with=(),
    )
    assert result["groups"]["sparse"]["edges_lost"] == 0
    with pytest.raises(ValueError, match=r"expects observations of shape \(22,\)"):
        policy.check_setting(20, 2)


def test_the_shipped_unshielded_model_loads_with_its_options_and_counts_its_losses():
    # The safe-RL comparison's model (docs/training-sb3.md, "Safe RL"), through the safe
    # loader: trained without the shield, with its loss penalty, picking its step length; on a
    # tiny unshielded study every lost edge is counted, and the rates agree with the counts.
    import dataclasses

    from swarm_env.sim.dynamics import Dynamics

    policy = ModelPolicy.load("training/models/sparse-n10-unshielded/model.zip")
    opts = policy.options
    assert opts["shield"] is False and opts["max_step"] == 0.5 and opts["loss_penalty"] == 1.0
    assert opts["reward"] == "local" and opts["history"] == 1
    assert not policy.full_radius and policy.actor["features"] == {
        "name": "RangeChanges",
        "frame_size": 10,
        "history": 1,
        "dim": 2,
    }
    dynamics = Dynamics.from_options(opts)
    assert not dynamics.shield and dynamics.max_step == 0.5
    config = StudyConfig(
        n_agents=10, runs=6, rounds=20, groups=("sparse",), seed=20260101, dynamics=dynamics
    )
    result = evaluate(policy, config, progress=False, compare_with=())
    group, runs = result["groups"]["sparse"], result["per_run"]["sparse"]
    assert group["runs"] == 6 and "edge_rounds" in group
    assert group["edges_lost"] == int(np.sum(runs["edges_lost"])) > 0
    assert group["losses_per_million_edge_rounds"] == pytest.approx(
        1e6 * group["edges_lost"] / group["edge_rounds"]
    )
    assert 0 <= group["connectivity_lost_runs"] <= 6
    # The same policy under the shield (its requests capped at the certified radius) loses none.
    shielded = evaluate(
        policy, dataclasses.replace(config, dynamics=Dynamics()), progress=False, compare_with=()
    )
    assert shielded["groups"]["sparse"]["edges_lost"] == 0


# -- init: a run that starts from another model's weights -----------------------------------------


def test_init_starts_the_network_from_the_models_weights(trained, tmp_path):
    """``init`` loads every weight of the named model (read without unpickling) into the new
    network before the first step: equal to the saved ones, where a fresh network is not."""
    import torch

    from training.policy.actor import read_policy_weights
    from training.sb3.envs import make_training_env
    from training.sb3.train import _make_model

    source, _ = trained
    saved = read_policy_weights(source / "model.zip")
    for init in (str(source), str(source / "model.zip")):
        cfg = tiny(init=init, seed=5)
        venv = make_training_env(cfg)
        meta = {"env": env_options(cfg.env)}
        model, fresh = (
            _make_model(cfg, venv, meta, None, None),
            _make_model(tiny(seed=5), venv, meta, None, None),
        )
        state = model.policy.state_dict()
        assert set(state) == set(saved)
        for name, value in state.items():
            assert torch.equal(value, torch.as_tensor(saved[name])), name
        assert any(not torch.equal(state[k], v) for k, v in fresh.policy.state_dict().items())
        venv.close()


def test_init_from_another_network_is_refused_and_leaves_the_folder_free(trained, tmp_path):
    source, _ = trained
    out = tmp_path / "run"
    wider = tiny(
        init=str(source),
        hyperparams={
            "n_steps": 16,
            "batch_size": 384,
            "n_epochs": 2,
            "policy_kwargs": {"net_arch": [32, 32]},
        },
    )
    with pytest.raises(ConfigError, match=r"network is not this config's \(weights that differ"):
        train(wider, out, setting="tiny", progress=False)
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == []
    with pytest.raises(ConfigError, match="init: no model at"):
        train(tiny(init=str(tmp_path / "nothing")), out, setting="tiny", progress=False)
    train(tiny(total_timesteps=800), out, setting="tiny", progress=False)  # the folder is free
    assert (out / "model.zip").is_file()


def test_init_refuses_a_pickle_that_would_run_code(trained, tmp_path):
    """A model whose ``policy.pth`` pickles a call is refused by the restricted reader, and the
    call never runs."""
    source, _ = trained
    marker = tmp_path / "ran"
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(source / "model.zip") as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "policy.pth":
                import pickle

                class Boom:
                    def __reduce__(self):
                        import os

                        return (os.system, (f"touch {marker}",))

                data = pickle.dumps(Boom())
            dst.writestr(item, data)
    with pytest.raises(ConfigError, match="init: "):
        train(tiny(init=str(bad)), tmp_path / "run", setting="tiny", progress=False)
    assert not marker.exists()
