"""Experiment tracking: ``tensorboard: true`` and ``wandb: true`` runs, read back with each
tracker's own reader and checked against the run's CSVs (``training.sb3.tracking``)."""

import json
import subprocess
import sys

import pytest

from tests.trackers import (
    assert_series_match_csv,
    read_csv,
    tensorboard_scalars,
    wandb_history_rows,
    wandb_offline,
    wandb_records,
    wandb_series,
)

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

from swarm_env.run.cli import main  # noqa: E402
from training.sb3.config import TrainConfig, validate  # noqa: E402
from training.sb3.config_file import load_config  # noqa: E402
from training.sb3.rules import ConfigError  # noqa: E402
from training.sb3.run_logs import PROGRESS_FIELDS  # noqa: E402
from training.sb3.train import train  # noqa: E402

CONFIGS = "training/configs"
pytestmark = pytest.mark.usefixtures("signing_key")

# 8 swarms of 6 agents: 48 slots; PPO's rollouts are 16 rounds, 768 agent steps; episodes of 20
# rounds end together at every 960 agent steps.
ROLLOUT, EPISODE = 768, 960
SB3_SCALARS = {
    "time/fps",
    "rollout/ep_rew_mean",
    "rollout/ep_len_mean",
    "train/loss",
    "train/value_loss",
    "train/policy_gradient_loss",
    "train/entropy_loss",
    "train/approx_kl",
    "train/learning_rate",
}
EVAL_COLUMNS = ("policy_median", "random_median", "median_difference", "ci95_low", "ci95_high")
OURS = {f"progress/{c}" for c in PROGRESS_FIELDS[2:]} | {f"eval/{c}" for c in EVAL_COLUMNS}


def tiny(**changes) -> TrainConfig:
    """Four rollouts (3072 agent steps), a progress row every 1000 steps, an evaluation at the
    first rollout step past 2000 and a final one."""
    fields = {
        "algo": "ppo",
        "num_swarms": 8,
        "total_timesteps": 3000,
        "seed": 0,
        "env": {"n_agents": 6, "topology": "sparse", "max_cycles": 20, "history": 1},
        "hyperparams": {
            "n_steps": 16,
            "batch_size": 384,
            "n_epochs": 2,
            "policy_kwargs": {"net_arch": [16, 16]},
        },
        "log_every": 1000,
        "checkpoint_every": 0,
        "eval_every": 2000,
        "eval_runs": 4,
    }
    fields.update(changes)
    return validate(TrainConfig(**fields))


# -- TensorBoard --------------------------------------------------------------------------------


@pytest.mark.slow
def test_tensorboard_holds_sb3s_scalars_and_the_csv_columns_at_their_steps(tmp_path):
    summary = train(tiny(tensorboard=True), tmp_path, setting="tiny", progress=False)
    assert summary["timesteps"] == 4 * ROLLOUT
    series = tensorboard_scalars(tmp_path / "tensorboard" / "run_1")
    assert SB3_SCALARS | OURS <= set(series)

    # SB3 writes at the end of every rollout; an update's train/* values with the next rollout's
    # (the first rollout has none before it, the last update's are never written).
    rollouts = [ROLLOUT * k for k in range(1, 5)]
    assert [s for s, _ in series["time/fps"]] == rollouts
    assert [s for s, _ in series["train/loss"]] == rollouts[1:]
    # Episode statistics from the first rollout end that follows an episode end; every episode
    # lasts max_cycles rounds.
    assert [s for s, _ in series["rollout/ep_len_mean"]] == rollouts[1:]
    assert all(v == 20 for _, v in series["rollout/ep_len_mean"])

    progress = read_csv(tmp_path / "progress.csv")
    assert int(progress[-1]["timesteps"]) == summary["timesteps"]
    assert_series_match_csv(series, progress, "progress", PROGRESS_FIELDS[2:])
    assert [s for s, _ in series["progress/episode_return"]] == [1008, 2016, 3024]
    evals = read_csv(tmp_path / "evaluations.csv")
    assert [int(r["timesteps"]) for r in evals] == [2016, 4 * ROLLOUT]
    assert_series_match_csv(series, evals, "eval", EVAL_COLUMNS)

    # SB3's episode return (the env's Monitor-style infos) at step 1536 averages the 48 slot
    # episodes that ended at step 960: the very episodes of progress.csv's first row.
    assert series["rollout/ep_rew_mean"][0][0] == 2 * ROLLOUT
    assert EPISODE < int(progress[0]["timesteps"]) < 2 * EPISODE
    assert series["rollout/ep_rew_mean"][0][1] == pytest.approx(
        float(progress[0]["episode_return"]), rel=1e-5
    )


@pytest.mark.slow
def test_a_resumed_run_goes_on_in_its_tensorboard_folder_without_what_it_cut(tmp_path):
    # A run killed after its checkpoint at 1536 steps, its CSVs and TensorBoard gone on to 3072.
    # Resumed, TensorBoard shows what the cut-back CSVs hold: nothing twice, nothing stale.
    out = tmp_path / "run"
    train(tiny(tensorboard=True, checkpoint_every=1500), out, setting="tiny", progress=False)
    (out / "checkpoints" / "step_0000003072.zip").unlink(missing_ok=True)
    (out / "model.zip").unlink()
    first = read_csv(out / "progress.csv")
    train(
        tiny(tensorboard=True, checkpoint_every=1500),
        out,
        setting="tiny",
        progress=False,
        resume=out,
    )
    assert not (out / "tensorboard" / "run_2").exists()
    series = tensorboard_scalars(out / "tensorboard" / "run_1", files=3)  # old, marker, new
    assert [s for s, _ in series["time/fps"]] == [ROLLOUT * k for k in range(1, 5)]
    progress, evals = read_csv(out / "progress.csv"), read_csv(out / "evaluations.csv")
    kept = [r for r in first if int(r["timesteps"]) <= 1536]
    assert kept and progress[: len(kept)] == kept  # then the resumed run's own rows
    assert [r["timesteps"] for r in progress] == [r["timesteps"] for r in first]
    assert progress[len(kept)]["wall_s"] != first[len(kept)]["wall_s"]
    assert_series_match_csv(series, progress, "progress", PROGRESS_FIELDS[2:])
    assert_series_match_csv(series, evals, "eval", EVAL_COLUMNS)


@pytest.mark.slow
def test_tensorboard_not_installed_is_a_one_line_note_and_the_run_trains(tmp_path):
    # A fresh interpreter in which `import tensorboard` fails (SB3 then has no SummaryWriter and
    # raises if it is given a tensorboard folder): the run trains, without a tensorboard/.
    code = (
        "import sys\n"
        "sys.modules['tensorboard'] = None  # `import tensorboard` fails as if not installed\n"
        "from swarm_env.run.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    args = [
        "train",
        "--config",
        f"{CONFIGS}/ppo.yaml",
        "--setting",
        "tiny",
        "--no-progress",
        "--set",
        "total_timesteps=800",
        "--set",
        "env.n_agents=6",
        "--set",
        "eval_runs=2",
        "--set",
        "hyperparams.n_steps=16",
        "--set",
        "hyperparams.batch_size=384",
        "--set",
        "tensorboard=true",
        "--out",
        str(tmp_path),
    ]
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    notes = [line for line in proc.stderr.splitlines() if "tensorboard" in line]
    assert len(notes) == 1 and "not installed" in notes[0] and "train extra" in notes[0]
    assert (tmp_path / "model.zip").is_file() and not (tmp_path / "tensorboard").exists()
    assert "tensorboard/" not in proc.stdout


# -- Weights & Biases ---------------------------------------------------------------------------


def test_wandb_without_the_package_is_a_one_line_error_naming_the_extra(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.setitem(sys.modules, "wandb", None)  # `import wandb` fails as if not installed
    with pytest.raises(ConfigError, match=r"wandb extra.*\.\[wandb\]"):
        load_config(f"{CONFIGS}/ppo.yaml", "tiny", ["wandb=true"])
    code = main(
        [
            "train",
            "--config",
            f"{CONFIGS}/ppo.yaml",
            "--setting",
            "tiny",
            "--set",
            "wandb=true",
            "--out",
            str(tmp_path / "run"),
        ]
    )
    assert code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "wandb extra" in lines[0]
    assert not (tmp_path / "run" / "model.zip").exists()


def test_wandb_must_be_a_boolean():
    with pytest.raises(ConfigError, match="wandb must be true or false"):
        load_config(f"{CONFIGS}/ppo.yaml", "tiny", ["wandb=offline"])


@pytest.mark.slow
def test_wandb_offline_run_holds_the_config_and_the_tensorboard_scalars(tmp_path, monkeypatch):
    pytest.importorskip("wandb", reason="the wandb extra: pip install -e '.[wandb]'")
    import yaml

    wandb_offline(monkeypatch, tmp_path / "home")
    monkeypatch.setenv("WANDB_DIR", str(tmp_path / "wandb-dir"))
    out = tmp_path / "run"
    summary = train(tiny(tensorboard=True, wandb=True), out, setting="tiny", progress=False)
    (run_dir,) = (tmp_path / "wandb-dir" / "wandb").glob("offline-run-*")
    assert not (out / "wandb").exists()  # WANDB_DIR set: the run goes there
    (log,) = run_dir.glob("run-*.wandb")
    records = list(wandb_records(log))
    kinds = [r.WhichOneof("record_type") for r in records]
    assert kinds.count("run") == 1 and kinds[-1] == "exit" and records[-1].exit.exit_code == 0

    (run,) = (r.run for r in records if r.WhichOneof("record_type") == "run")
    assert run.project == "swarm-env" and run.display_name == "tiny"
    config = {u.key: json.loads(u.value_json) for u in run.config.update if u.key != "_wandb"}
    assert config == yaml.safe_load((out / "config.yaml").read_text())

    steps = [row["_step"] for row in wandb_history_rows(records)]
    assert steps == sorted(set(steps)) and steps[-1] == summary["timesteps"] == 4 * ROLLOUT
    logged = wandb_series(records)
    # The same scalars as TensorBoard, at the same steps (W&B keeps float64, TensorBoard float32).
    series = tensorboard_scalars(out / "tensorboard" / "run_1")
    assert set(logged) == set(series) and SB3_SCALARS | OURS <= set(logged)
    for tag, points in series.items():
        assert [s for s, _ in logged[tag]] == [s for s, _ in points], tag
        assert [v for _, v in logged[tag]] == pytest.approx([v for _, v in points], rel=1e-6)
    progress, evals = read_csv(out / "progress.csv"), read_csv(out / "evaluations.csv")
    assert_series_match_csv(logged, progress, "progress", PROGRESS_FIELDS[2:])
    last = {k: v for k, v in logged["eval/policy_median"]}[summary["timesteps"]]
    assert last == float(evals[-1]["policy_median"])  # float64 through JSON: exactly


@pytest.mark.slow
def test_wandb_run_files_go_in_the_training_folder_by_default(tmp_path, monkeypatch):
    pytest.importorskip("wandb", reason="the wandb extra: pip install -e '.[wandb]'")
    from training.sb3.tracking import finish_wandb, start_wandb

    wandb_offline(monkeypatch, tmp_path / "home")
    run = start_wandb({"seed": 3}, "probe", tmp_path / "run")
    run.log({"progress/episodes": 7}, step=12)
    finish_wandb(run)
    (run_dir,) = (tmp_path / "run" / "wandb").glob("offline-run-*")
    records = list(wandb_records(next(run_dir.glob("run-*.wandb"))))
    (info,) = (r.run for r in records if r.WhichOneof("record_type") == "run")
    assert (info.project, info.display_name, info.job_type) == ("swarm-env", "probe", "train")
    (row,) = wandb_history_rows(records)
    assert row["_step"] == 12 and row["progress/episodes"] == 7
