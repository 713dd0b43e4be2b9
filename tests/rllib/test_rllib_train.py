"""The RLlib backend end to end, in the rllib extra's venv (``.ci/run`` runs this folder there;
the main test run does not collect it): a two-iteration run with two env runners, the numpy
export against RLlib's own module, ``swarm-env evaluate`` on the run folder, resume, and the
errors that come before any work."""

import csv
import json
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import ray.rllib  # noqa: F401  (this folder needs the rllib venv: .ci/run runs it there)
import torch
from gymnasium import spaces

from training.policy import numpy_policy
from training.sb3.run_logs import PROGRESS_FIELDS

ROOT = Path(__file__).resolve().parents[2]
YAML = str(ROOT / "training" / "configs" / "rllib_ppo.yaml")


MAIN = "import sys; from swarm_env.run.cli import main; sys.exit(main(sys.argv[1:]))"


def _swarm_env(*args):
    return subprocess.run(
        [sys.executable, "-c", MAIN, *args], capture_output=True, text=True, cwd=ROOT
    )


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


@pytest.fixture(scope="module")
def run(signing_key, tmp_path_factory):
    """The ``tiny`` setting: 2 iterations, 2 env runners, 6 agents, 200 env steps a batch."""
    out = tmp_path_factory.mktemp("rllib") / "run"
    proc = _swarm_env(
        "train", "--config", YAML, "--setting", "tiny", "--no-progress", "--out", str(out)
    )
    assert proc.returncode == 0, proc.stderr
    assert "trained tiny (rllib_ppo, 2 env runners): 2 iterations, 2,400 agent steps" in proc.stdout
    return out


def test_a_run_writes_progress_checkpoints_and_the_export(run):
    rows = _rows(run / "progress.csv")
    assert rows[0] == list(PROGRESS_FIELDS)
    # 200 env steps a batch, 6 agents: 1,200 agent steps an iteration; 20-round episodes.
    assert [int(r[0]) for r in rows[1:]] == [1200, 2400]
    assert [int(r[4]) for r in rows[1:]] == [10, 20]
    for r in rows[1:]:
        assert float(r[2]) > 0 and float(r[3]) > 0  # steps/s of the iteration and of sampling
        assert 0 < float(r[6]) < 6  # final normalised diameter of 6 agents: below n - 1
        assert -1 <= float(r[5]) <= 1  # one agent's local return telescopes within [-1, 1]
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["iter_000001", "iter_000002"]
    state = json.loads((run / "checkpoints" / "iter_000002" / "swarm_env.json").read_text())
    assert state["iteration"] == 2 and state["timesteps"] == 2400 and state["episodes"] == 20
    summary = json.loads((run / "train.json").read_text())
    assert summary["num_env_runners"] == 2 and summary["timesteps"] == 2400
    assert (run / "policy_numpy.npz").is_file() and (run / "evaluation.json").is_file()
    assert len(_rows(run / "evaluations.csv")) == 2


def _module(checkpoint: Path):
    from ray.rllib.core.rl_module.rl_module import RLModule

    return RLModule.from_checkpoint(
        str(checkpoint / "learner_group" / "learner" / "rl_module" / "shared")
    )


def _observations(n=200):
    import swarm_env

    env = swarm_env.parallel_env(n_agents=6, topology="sparse", max_cycles=20, history=1)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=1)
    seen = []
    for _ in range(5):
        seen += list(obs.values())
        obs, *_ = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
    x = np.concatenate([np.array(seen), rng.normal(0, 2, (n, len(seen[0])))]).astype(np.float32)
    return x


def _rllib_actions(module, x):
    """RLlib's deterministic action for the env: the distribution's mean, unsquashed into
    Box(-1, 1) (the env runner's normalize_actions, which clips)."""
    from ray.rllib.utils.spaces.space_utils import unsquash_action

    with torch.no_grad():
        out = module.forward_inference({"obs": torch.from_numpy(x)})
    dist = module.get_inference_action_dist_cls().from_logits(out["action_dist_inputs"])
    mean = dist.to_deterministic().sample().numpy()
    box = spaces.Box(-1.0, 1.0, (2,), np.float32)
    return unsquash_action(mean, box), out["action_dist_inputs"].numpy()


def test_the_export_acts_as_rllibs_module(run):
    module = _module(run / "checkpoints" / "iter_000002")  # the module the run ended with
    policy = numpy_policy.load(run)
    x = _observations()
    want, logits = _rllib_actions(module, x)
    got = policy._act(x.astype(np.float64), None)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-6)
    # and the log-std head, which sampling uses
    from training.policy.model_policy import _forward

    latent = _forward(policy.actor["body"], x.astype(np.float64))
    np.testing.assert_allclose(
        _forward(policy.actor["log_std"], latent), logits[:, 2:], rtol=0, atol=1e-6
    )


@pytest.mark.parametrize(
    "model",
    [
        {"fcnet_hiddens": [8, 8], "fcnet_activation": "relu", "head_fcnet_hiddens": [5]},
        {"fcnet_hiddens": [7], "fcnet_activation": "silu", "vf_share_layers": True},
        {
            "fcnet_hiddens": [6, 6],
            "fcnet_activation": "elu",
            "head_fcnet_activation": "tanh",
            "head_fcnet_hiddens": [4, 3],
        },
    ],
)
def test_the_export_runs_the_model_configs_it_accepts(tmp_path, model):
    # A module built directly (no Ray cluster), its weights scaled up so the clip is reached.
    from ray.rllib.algorithms.ppo.torch.default_ppo_torch_rl_module import (
        DefaultPPOTorchRLModule,
    )

    from training.policy.model_file import env_options
    from training.rllib.algorithm import export_actor

    x = _observations()
    module = DefaultPPOTorchRLModule(
        observation_space=spaces.Box(-np.inf, np.inf, (x.shape[1],), np.float32),
        action_space=spaces.Box(-1.0, 1.0, (2,), np.float32),
        model_config={"fcnet_hiddens": [64, 64], "fcnet_activation": "tanh", **model},
        inference_only=True,
    )
    with torch.no_grad():
        for p in module.parameters():
            p.mul_(3.0)
    options = env_options({"n_agents": 6, "topology": "sparse", "max_cycles": 20, "history": 1})
    export_actor(module, {"algo": "rllib_ppo", "env": options, "full_radius": False}, tmp_path)
    # In float64 the two agree to rounding: the same layers, in the same order.
    want, logits = _rllib_actions(module.double(), x.astype(np.float64))
    assert (np.abs(logits[:, :2]) > 1).any()  # the clip is exercised
    got = numpy_policy.load(tmp_path)._act(x.astype(np.float64), None)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def test_evaluate_runs_the_study_on_the_run_folder(run, tmp_path):
    proc = _swarm_env(
        "evaluate",
        "--policy",
        str(run),
        "--n-agents",
        "6",
        "--rounds",
        "20",
        "--topology",
        "sparse",
        "--runs",
        "10",
        "--no-progress",
        "--out",
        str(tmp_path),
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads((tmp_path / "evaluate.json").read_text())
    trained = json.loads((run / "evaluation.json").read_text())
    # The same starts and seed as the run's final evaluation: the same policy, the same medians.
    got = result["comparison"]["groups"]["sparse"]
    want = trained["comparison"]["groups"]["sparse"]
    assert got["policy_median"] == want["policy_median"]
    assert got["random_median"] == want["random_median"]


def test_resume_continues_to_the_new_target(run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(run, out)
    before = _rows(out / "progress.csv")
    proc = _swarm_env(
        "train",
        "--config",
        YAML,
        "--setting",
        "tiny",
        "--set",
        "iterations=3",
        "--resume",
        str(out),
        "--no-progress",
        "--out",
        str(out),
    )
    assert proc.returncode == 0, proc.stderr
    assert "3 iterations, 1,200 agent steps" in proc.stdout  # one more iteration trained
    rows = _rows(out / "progress.csv")
    assert rows[:3] == before  # the rows before the checkpoint are kept as they were
    assert int(rows[3][0]) == 3600 and int(rows[3][4]) == 30
    state = json.loads((out / "checkpoints" / "iter_000003" / "swarm_env.json").read_text())
    assert state["iteration"] == 3 and state["timesteps"] == 3600


def test_a_changed_checkpoint_is_refused_before_any_work(run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(run, out)
    with open(out / "checkpoints" / "iter_000002" / "algorithm_state.pkl", "ab") as f:
        f.write(b"\x00")
    args = (
        "train",
        "--config",
        YAML,
        "--setting",
        "tiny",
        "--set",
        "iterations=3",
        "--resume",
        str(out),
        "--out",
        str(out),
    )
    proc = _swarm_env(*args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "do not match its signed manifest" in lines[0]
    assert "--trust-checkpoint" in lines[0]
    assert not (out / "checkpoints" / "iter_000003").exists()
    # --trust-checkpoint is the explicit switch: the same checkpoint is then restored.
    proc = _swarm_env(*args[:-2], "--trust-checkpoint", "--no-progress", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert (out / "checkpoints" / "iter_000003").is_dir()


def test_an_unreachable_address_is_a_one_line_error(tmp_path):
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = _swarm_env(
        "train",
        "--config",
        YAML,
        "--setting",
        "tiny",
        "--address",
        f"127.0.0.1:{port}",
        "--out",
        str(tmp_path / "o"),
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f"--address 127.0.0.1:{port}: no Ray cluster reachable" in lines[0]
    assert not (tmp_path / "o" / "config.yaml").exists()


def test_a_checkpoint_renamed_or_of_another_run_is_refused(run, tmp_path):
    """A writer of the run folder renames a signed checkpoint to be the newest, or copies in one
    of another run: its manifest's signature names the run and the folder, so both are refused
    before Ray starts, and the logs stay as they were."""
    from training.policy import signing
    from training.rllib.checkpoints import check_rllib_resumable, find_rllib_checkpoint

    renamed = tmp_path / "renamed"
    shutil.copytree(run, renamed)
    (renamed / "checkpoints" / "iter_000002").rename(renamed / "checkpoints" / "iter_000099")
    assert find_rllib_checkpoint(renamed).name == "iter_000099"
    with pytest.raises(signing.UntrustedCheckpoint, match="renamed since"):
        check_rllib_resumable(find_rllib_checkpoint(renamed))
    other = tmp_path / "other"
    shutil.copytree(run, other)
    (other / signing.RUN_FILE).write_text(json.dumps({"run_id": signing.new_run_id()}))
    with pytest.raises(signing.UntrustedCheckpoint, match="of another run"):
        check_rllib_resumable(find_rllib_checkpoint(other))
    before = (renamed / "progress.csv").read_bytes()
    proc = _swarm_env(
        "train",
        "--config",
        YAML,
        "--setting",
        "tiny",
        "--set",
        "iterations=3",
        "--resume",
        str(renamed),
        "--no-progress",
        "--out",
        str(renamed),
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "renamed since" in lines[0], proc.stderr
    assert (renamed / "progress.csv").read_bytes() == before


def test_the_restored_copy_is_the_checked_one_whatever_the_folder_does(run, tmp_path):
    """``private_checkpoint`` checks a copy outside the run folder, and the resume restores that
    copy: a file changed in the folder after the check does not reach it."""
    from training.rllib.checkpoints import MANIFEST, _hashes, private_checkpoint

    out = tmp_path / "run"
    shutil.copytree(run, out)
    checkpoint = out / "checkpoints" / "iter_000002"
    copy, state = private_checkpoint(checkpoint)
    try:
        assert state["iteration"] == 2 and not copy.is_relative_to(out)
        with open(checkpoint / "algorithm_state.pkl", "ab") as f:  # the swap, after the check
            f.write(b"attacker")
        recorded = json.loads((copy / MANIFEST).read_text())["sha256"]
        assert _hashes(copy) == recorded != _hashes(checkpoint)
    finally:
        shutil.rmtree(copy.parent)


def test_a_fresh_run_into_a_used_folder_is_refused_before_ray_starts(run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(run, out)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    proc = _swarm_env(
        "train", "--config", YAML, "--setting", "tiny", "--no-progress", "--out", str(out)
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "is not empty" in lines[0], proc.stderr
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    # ...nor may a resume change what the module trains with.
    proc = _swarm_env(
        "train",
        "--config",
        YAML,
        "--setting",
        "tiny",
        "--set",
        "iterations=3",
        "--set",
        "hyperparams.lr=0.01",
        "--resume",
        str(out),
        "--no-progress",
        "--out",
        str(out),
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert "other values of hyperparams.lr" in lines[0], lines[0]
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
