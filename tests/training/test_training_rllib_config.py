"""The RLlib backend's configs and dispatch, without Ray: ``swarm-env train`` sends an
``algo: rllib_ppo`` config to RLlib, and everything it can check before Ray starts is a one-line
error. (Training itself is tested in ``tests/rllib``, in the rllib extra's venv.)"""

import subprocess
import sys
from pathlib import Path

import pytest

from training.rllib.config import RllibConfig, config_algo, load_rllib_config
from training.sb3.rules import ConfigError

ROOT = Path(__file__).resolve().parents[2]
RLLIB_YAML = ROOT / "training" / "configs" / "rllib_ppo.yaml"
PPO_YAML = ROOT / "training" / "configs" / "ppo.yaml"


def test_the_shipped_settings_load_and_name_the_rllib_algo():
    for setting in ("sparse-n10", "tiny"):
        cfg, name = load_rllib_config(RLLIB_YAML, setting)
        assert name == setting and cfg.algo == "rllib_ppo"
        assert config_algo(RLLIB_YAML, setting) == "rllib_ppo"
    cfg, _ = load_rllib_config(RLLIB_YAML, "tiny", ["num_env_runners=1", "model.fcnet_hiddens=[4]"])
    assert cfg.num_env_runners == 1 and cfg.model["fcnet_hiddens"] == [4]
    assert cfg.env["n_agents"] == 6  # the rest of the setting is kept
    # The SB3 settings stay on the SB3 path, and --set algo reaches the dispatch.
    assert config_algo(PPO_YAML, "tiny") == "ppo"
    assert config_algo(PPO_YAML, "tiny", ["algo=rllib_ppo"]) == "rllib_ppo"
    assert config_algo(ROOT / "missing.yaml", None) is None


@pytest.mark.parametrize(
    "override, message",
    [
        ("iterations=0", "iterations must be an integer >= 1"),
        ("num_env_runners=-1", "num_env_runners must be an integer >= 0"),
        ("warp=1", "unknown config key 'warp'"),
        ("env.warp=1", "env.warp: not an option"),
        ("env.n_agents=1", "env:"),
        ("env.action_type=discrete", "continuous actions"),
        ("model.free_log_std=true", "model.free_log_std: not a key the numpy export runs"),
        ("model.fcnet_activation=softmax", "model.fcnet_activation must be one of"),
        ("model.fcnet_hiddens=[0]", "model.fcnet_hiddens must be a list of layer sizes"),
        ("hyperparams.model={}", "set the network under `model:`"),
        ("algo=ppo", "algo must be one of rllib_ppo"),
        ("eval_every=-1", "eval_every must be an integer >= 0"),
        ("tensorboard=yes please", "tensorboard must be true or false"),
        ("wandb=offline", "wandb must be true or false"),
    ],
)
def test_bad_values_name_their_key(override, message):
    with pytest.raises(ConfigError, match=message):
        load_rllib_config(RLLIB_YAML, "tiny", [override])


def test_wandb_without_the_package_is_an_error_naming_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "wandb", None)  # `import wandb` fails as if not installed
    with pytest.raises(ConfigError, match=r"wandb extra.*\.\[wandb\]"):
        load_rllib_config(RLLIB_YAML, "tiny", ["wandb=true"])
    cfg, _ = load_rllib_config(RLLIB_YAML, "tiny", ["tensorboard=true", "eval_every=2000"])
    assert cfg.tensorboard and cfg.eval_every == 2000 and not cfg.wandb


def test_defaults_are_a_valid_config():
    from training.rllib.config import validate

    cfg = validate(RllibConfig())
    assert cfg.num_env_runners == 2 and cfg.iterations == 10


def _cli(args, block=()):
    code = (
        "import sys\n"
        f"for name in {tuple(block)!r}:\n"
        "    sys.modules[name] = None  # `import name` now fails as if it were not installed\n"
        "from swarm_env.run.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    return subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=ROOT
    )


@pytest.mark.slow
def test_without_the_rllib_extra_rllib_training_is_a_one_line_error(tmp_path):
    args = ["train", "--config", str(RLLIB_YAML), "--setting", "tiny", "--out", str(tmp_path)]
    proc = _cli(args, block=("ray",))
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "rllib extra" in lines[0] and "[train,rllib]" in lines[0]
    assert not (tmp_path / "config.yaml").exists()


@pytest.mark.slow
def test_address_is_refused_for_an_sb3_config(tmp_path):
    args = [
        "train",
        "--config",
        str(PPO_YAML),
        "--setting",
        "tiny",
        "--address",
        "h:1",
        "--out",
        str(tmp_path),
    ]
    proc = _cli(args)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "swarm-env train: error: --address joins a Ray cluster: it applies to RLlib configs only"
    ]
