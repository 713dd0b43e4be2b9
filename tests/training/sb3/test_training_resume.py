"""Resuming a training run: only signed checkpoints, the logs cut
back to the checkpoint's step, a finished run's model.zip, and kills at any point."""

import csv
import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
import zipfile

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

from swarm_env.run.cli import main  # noqa: E402
from training.policy.signing import UntrustedCheckpoint, key_path, signature_path  # noqa: E402
from training.sb3.checkpoints import check_resumable, find_checkpoint  # noqa: E402
from training.sb3.config import TrainConfig, validate  # noqa: E402
from training.sb3.config_file import load_config  # noqa: E402
from training.sb3.train import train  # noqa: E402

CONFIG = "training/configs/ppo.yaml"


# Checkpoints are signed with a key of this test module, not the user's (conftest.py).
pytestmark = pytest.mark.usefixtures("signing_key")


def tiny(**changes) -> TrainConfig:
    """48 slots, 768 agent steps a rollout; a row every 1000 steps, a checkpoint every 2000."""
    fields = {
        "algo": "ppo",
        "num_swarms": 8,
        "total_timesteps": 6000,
        "seed": 0,
        "env": {"n_agents": 6, "topology": "sparse", "max_cycles": 20, "history": 1},
        "hyperparams": {
            "n_steps": 16,
            "batch_size": 384,
            "n_epochs": 1,
            "policy_kwargs": {"net_arch": [16]},
        },
        "log_every": 1000,
        "checkpoint_every": 2000,
        "eval_every": 2000,
        "eval_runs": 4,
    }
    fields.update(changes)
    return validate(TrainConfig(**fields))


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def column(path, name, kind=int):
    return [kind(r[name]) for r in read_csv(path)]


def non_decreasing(values) -> bool:
    return all(a <= b for a, b in zip(values, values[1:], strict=False))


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """An uninterrupted run: checkpoints at 2304 and 4608 (the rollout boundaries after 2000 and
    4000), evaluations at 2016, 4032, 6000 and the end; model.zip at 6144."""
    out = tmp_path_factory.mktemp("finished")
    train(tiny(), out, progress=False)
    return out


def test_every_zip_is_signed_with_a_private_key(finished, signing_key):
    zips = sorted(finished.glob("checkpoints/*.zip")) + [finished / "model.zip"]
    assert [p.name for p in zips] == ["step_0000002304.zip", "step_0000004608.zip", "model.zip"]
    for path in zips:
        assert signature_path(path).read_text().startswith("swarm-env-sig/2 run=")
        check_resumable(path)  # no error
    assert key_path() == signing_key and stat.S_IMODE(signing_key.stat().st_mode) == 0o600
    assert not list(finished.rglob(".*partial*"))


@pytest.mark.slow
def test_resume_refuses_an_unsigned_or_changed_checkpoint(finished, tmp_path, capsys):
    unsigned = tmp_path / "unsigned.zip"
    shutil.copy(finished / "checkpoints" / "step_0000002304.zip", unsigned)
    shutil.copytree(finished, tmp_path / "run")  # changed in place: its name, run and step hold
    changed = tmp_path / "run" / "checkpoints" / "step_0000002304.zip"
    with zipfile.ZipFile(finished / "checkpoints" / "step_0000002304.zip") as z:
        contents = {name: z.read(name) for name in z.namelist()}
    data = json.loads(contents["data"])
    data["ent_coef"] = 0.5
    contents["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(changed, "w") as z:
        for name, blob in contents.items():
            z.writestr(name, blob)
    for path, message in [
        (unsigned, "was not signed by this user's `swarm-env train`"),
        (changed, "does not match its signature"),
    ]:
        with pytest.raises(UntrustedCheckpoint, match=message):
            train(tiny(), tmp_path / "api", resume=path, progress=False)
        out = tmp_path / f"out_{path.parent.name}"
        code = main(
            [
                "train",
                "--config",
                CONFIG,
                "--setting",
                "tiny",
                "--resume",
                str(path),
                "--no-progress",
                "--out",
                str(out),
            ]
        )
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1, err
        assert message in err and "--trust-checkpoint" in err and "code as much as data" in err
        assert not out.exists()  # refused before any work
    # The shipped model was not signed by this user: it needs --trust-checkpoint too.
    code = main(
        [
            "train",
            "--config",
            CONFIG,
            "--setting",
            "sparse-n10",
            "--resume",
            "training/models/sparse-n10",
            "--out",
            str(tmp_path / "shipped"),
        ]
    )
    assert code == 2 and "--trust-checkpoint" in capsys.readouterr().err
    # Trusted explicitly, it resumes (and the copy it writes is signed).
    summary = train(
        tiny(total_timesteps=3000),
        tmp_path / "trusted",
        resume=unsigned,
        trust_checkpoint=True,
        progress=False,
    )
    assert summary["resumed_from"] == str(unsigned) and summary["timesteps"] >= 3000
    check_resumable(tmp_path / "trusted" / "model.zip")


def test_a_key_other_users_can_read_is_refused(finished, signing_key):
    os.chmod(signing_key, 0o644)
    try:
        with pytest.raises(ValueError, match="accessible to other users.*chmod 600"):
            check_resumable(finished / "model.zip")
    finally:
        os.chmod(signing_key, 0o600)


@pytest.mark.slow
def test_resume_cuts_the_logs_back_to_the_checkpoint_and_continues_them(finished, tmp_path):
    """A run killed after its 2304-step checkpoint while the CSVs ran on to the end."""
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    (run / "checkpoints" / "step_0000004608.zip").unlink()
    (run / "model.zip").unlink()
    assert max(column(run / "progress.csv", "timesteps")) == 6144  # rows after the checkpoint
    summary = train(tiny(), run, resume=run, progress=False)
    assert summary["resumed_from"].endswith("step_0000002304.zip")
    for name in ("progress.csv", "evaluations.csv"):
        assert column(run / name, "timesteps") == column(finished / name, "timesteps"), name
        assert non_decreasing(column(run / name, "wall_s", float)), name
    assert column(finished / "evaluations.csv", "timesteps") == [2016, 4032, 6000, 6144]
    episodes = column(run / "progress.csv", "episodes")
    assert (
        non_decreasing(episodes) and episodes[1] == column(finished / "progress.csv", "episodes")[1]
    )
    # The rows up to the checkpoint are kept as they were.
    assert read_csv(run / "progress.csv")[:2] == read_csv(finished / "progress.csv")[:2]


@pytest.mark.slow
def test_ctrl_c_mid_rollout_resumes_from_the_rollouts_start(finished, tmp_path, monkeypatch):
    import training.sb3.train as pipeline

    build = pipeline.make_training_env
    calls = {"n": 0}

    def interrupting_env(cfg):
        venv = build(cfg)
        step_wait = venv.step_wait

        def step():
            calls["n"] += 1
            if calls["n"] == 70:  # 3360 agent steps: in the rollout that started at 3072
                raise KeyboardInterrupt
            return step_wait()

        venv.step_wait = step
        return venv

    monkeypatch.setattr(pipeline, "make_training_env", interrupting_env)
    run = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        train(tiny(), run, progress=False)
    monkeypatch.setattr(pipeline, "make_training_env", build)
    assert (run / "checkpoints" / "interrupted_0000003072.zip").is_file()
    assert max(column(run / "progress.csv", "timesteps")) == 3024
    train(tiny(), run, resume=run, progress=False)
    for name in ("progress.csv", "evaluations.csv"):
        assert column(run / name, "timesteps") == column(finished / name, "timesteps"), name


@pytest.mark.slow
def test_resume_a_folder_with_no_checkpoint_from_its_model_zip(tmp_path, capsys):
    import yaml

    cfg = tiny(total_timesteps=1500, checkpoint_every=0, eval_every=0)
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(cfg.to_dict()))
    out = tmp_path / "run"
    train(cfg, out, progress=False)
    (out / "checkpoints").mkdir()
    assert find_checkpoint(out) == out / "model.zip"
    code = main(
        [
            "train",
            "--config",
            str(config),
            "--resume",
            str(out),
            "--set",
            "total_timesteps=3000",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    captured = capsys.readouterr()
    assert code == 0, captured.err
    summary = json.loads((out / "train.json").read_text())
    assert summary["resumed_from"] == str(out / "model.zip")
    assert summary["timesteps"] >= 3000 and summary["trained_timesteps"] < 3000
    steps = column(out / "progress.csv", "timesteps")
    assert steps == sorted(set(steps)) and steps[:2] == [1008, 1536]
    # A folder with neither says so.
    (tmp_path / "empty" / "checkpoints").mkdir(parents=True)
    with pytest.raises(ValueError, match="no checkpoint to resume from in .* and no .*model.zip"):
        find_checkpoint(tmp_path / "empty")


# -- killed runs (subprocesses) -----------------------------------------------------------------

KILL_RUN = [
    "--set",
    "total_timesteps=12000",
    "--set",
    "num_swarms=8",
    "--set",
    "env.n_agents=6",
    "--set",
    "env.max_cycles=20",
    "--set",
    "full_radius=false",
    "--set",
    "log_every=1000",
    "--set",
    "checkpoint_every=2000",
    "--set",
    "eval_every=4000",
    "--set",
    "eval_runs=4",
    "--set",
    "hyperparams.n_steps=16",
    "--set",
    "hyperparams.batch_size=384",
    "--set",
    "hyperparams.n_epochs=1",
    "--set",
    "hyperparams.policy_kwargs.net_arch=[16]",
]


def start_train(out, resume: bool):
    command = [
        sys.executable,
        "-c",
        "from swarm_env.run.cli import main; raise SystemExit(main())",
        "train",
        "--config",
        CONFIG,
        "--setting",
        "tiny",
        *KILL_RUN,
        "--no-progress",
        "--out",
        str(out),
    ] + (["--resume", str(out)] if resume else [])
    return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def steps_now(out) -> tuple[int, int]:
    """(newest checkpoint's step, last progress row's step) of a running training folder."""
    names = [p.name for p in (out / "checkpoints").glob("step_*.zip")]
    newest = max((int(n[5:15]) for n in names), default=-1)
    try:
        rows = (out / "progress.csv").read_text().splitlines()[1:]
        last = int(rows[-1].split(",")[0]) if rows else -1
    except (OSError, ValueError):
        last = -1
    return newest, last


def kill_past_checkpoint(proc, out, steps: int) -> bool:
    """SIGKILL ``proc`` once it has a checkpoint of at least ``steps`` agent steps and has
    logged rows past it; whether the logs ran past the newest checkpoint at the kill."""
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and proc.poll() is None:
        newest, last = steps_now(out)
        if newest >= steps and last > newest:
            break
        time.sleep(0.01)
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    newest, last = steps_now(out)
    return proc.returncode == -signal.SIGKILL and last > newest


@pytest.mark.slow
def test_runs_killed_at_several_points_resume_to_the_uninterrupted_logs(tmp_path):
    cfg, _ = load_config(CONFIG, "tiny", KILL_RUN[1::2])
    reference = tmp_path / "reference"
    train(cfg, reference, setting="tiny", progress=False)

    out = tmp_path / "killed"
    ran_past = [kill_past_checkpoint(start_train(out, resume=False), out, 2000)]
    for steps in (6000, 8000):  # resumed, killed again, twice
        ran_past.append(kill_past_checkpoint(start_train(out, resume=True), out, steps))
    assert any(ran_past)  # the logs held rows past the checkpoint that was resumed from
    last = start_train(out, resume=True)
    _, err = last.communicate(timeout=300)
    assert last.returncode == 0, err.decode()
    for name in ("progress.csv", "evaluations.csv"):
        assert column(out / name, "timesteps") == column(reference / name, "timesteps"), name
        assert non_decreasing(column(out / name, "wall_s", float)), name
    assert non_decreasing(column(out / "progress.csv", "episodes"))
    assert column(reference / "evaluations.csv", "timesteps") == [4032, 8016, 12000, 12288]
    summary = json.loads((out / "train.json").read_text())
    assert summary["timesteps"] == 12288 and summary["resumed_from"]
