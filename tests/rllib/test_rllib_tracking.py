"""The RLlib backend's trackers and periodic evaluations: one ``tiny`` run with
``tensorboard: true``, ``wandb: true`` (offline) and ``eval_every``, its event file read back with
TensorBoard's ``EventAccumulator`` and its ``.wandb`` log with W&B's own messages, each checked
against the run's CSVs (``training.sb3.tracking``, ``training.sb3.run_logs``)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import ray.rllib  # noqa: F401  (this folder needs the rllib venv: .ci/run runs it there)
import yaml

from tests.trackers import (
    assert_series_match_csv,
    read_csv,
    tensorboard_scalars,
    wandb_offline,
    wandb_records,
    wandb_series,
)
from training.rllib.train import RLLIB_SCALARS
from training.sb3.run_logs import PROGRESS_FIELDS

ROOT = Path(__file__).resolve().parents[2]
YAML = str(ROOT / "training" / "configs" / "rllib_ppo.yaml")
MAIN = "import sys; from swarm_env.run.cli import main; sys.exit(main(sys.argv[1:]))"
# tiny: 200 env steps of 6 agents an iteration, 1,200 agent steps; three iterations.
ITERATION = 1200
EVAL_COLUMNS = ("policy_median", "random_median", "median_difference", "ci95_low", "ci95_high")


@pytest.fixture(scope="module")
def run(signing_key, tmp_path_factory):
    """Three iterations, an evaluation every 2,000 agent steps: after iteration 2 (the first to
    reach 2,000) and the final one after iteration 3 (4,000 is never reached)."""
    home = tmp_path_factory.mktemp("wandb")
    out = tmp_path_factory.mktemp("rllib-tracking") / "run"
    with pytest.MonkeyPatch.context() as mp:
        wandb_offline(mp, home)  # the subprocess inherits the environment
        proc = subprocess.run(
            [
                sys.executable,
                "-c",
                MAIN,
                "train",
                "--config",
                YAML,
                "--setting",
                "tiny",
                "--set",
                "iterations=3",
                "--set",
                "eval_every=2000",
                "--set",
                "eval_runs=4",
                "--set",
                "tensorboard=true",
                "--set",
                "wandb=true",
                "--no-progress",
                "--out",
                str(out),
            ],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
    assert proc.returncode == 0, proc.stderr
    assert "tensorboard/, wandb/" in proc.stdout
    return out


def test_evaluations_csv_has_a_row_at_eval_every_and_the_final_one(run):
    evals = read_csv(run / "evaluations.csv")
    assert [int(r["timesteps"]) for r in evals] == [2 * ITERATION, 3 * ITERATION]
    assert all(r["group"] == "sparse" and int(r["runs"]) == 4 for r in evals)
    final = json.loads((run / "evaluation.json").read_text())["comparison"]["groups"]["sparse"]
    assert float(evals[-1]["policy_median"]) == final["policy_median"]
    # random's runs are the same starts and seed at every evaluation
    assert evals[0]["random_median"] == evals[1]["random_median"]


def test_tensorboard_holds_rllibs_scalars_and_the_csv_columns_at_their_steps(run):
    series = tensorboard_scalars(run / "tensorboard" / "run_1")
    ours = {f"progress/{c}" for c in PROGRESS_FIELDS[2:]} | {f"eval/{c}" for c in EVAL_COLUMNS}
    assert set(RLLIB_SCALARS) | ours <= set(series)
    steps = [ITERATION * k for k in (1, 2, 3)]
    for tag in RLLIB_SCALARS:  # every iteration, at its agent steps
        assert [s for s, _ in series[tag]] == steps, tag
    assert all(v == 20 for _, v in series["env_runners/episode_len_mean"])  # max_cycles
    progress = read_csv(run / "progress.csv")
    assert [int(r["timesteps"]) for r in progress] == steps
    assert_series_match_csv(series, progress, "progress", PROGRESS_FIELDS[2:])
    assert_series_match_csv(series, read_csv(run / "evaluations.csv"), "eval", EVAL_COLUMNS)


def test_the_offline_wandb_run_holds_the_config_and_the_tensorboard_scalars(run):
    (run_dir,) = (run / "wandb").glob("offline-run-*")
    (log,) = run_dir.glob("run-*.wandb")
    records = list(wandb_records(log))
    kinds = [r.WhichOneof("record_type") for r in records]
    assert kinds.count("run") == 1 and kinds[-1] == "exit" and records[-1].exit.exit_code == 0
    (info,) = (r.run for r in records if r.WhichOneof("record_type") == "run")
    assert info.project == "swarm-env" and info.display_name == "tiny"
    config = {u.key: json.loads(u.value_json) for u in info.config.update if u.key != "_wandb"}
    assert config == yaml.safe_load((run / "config.yaml").read_text())
    logged = wandb_series(records)
    series = tensorboard_scalars(run / "tensorboard" / "run_1")
    assert set(logged) == set(series)
    for tag, points in series.items():  # W&B keeps float64, TensorBoard float32
        assert [s for s, _ in logged[tag]] == [s for s, _ in points], tag
        assert [v for _, v in logged[tag]] == pytest.approx([v for _, v in points], rel=1e-6)
    last = dict(logged["eval/policy_median"])[3 * ITERATION]
    assert last == float(read_csv(run / "evaluations.csv")[-1]["policy_median"])


def test_a_resumed_run_goes_on_in_its_tensorboard_folder_without_what_it_cut(run, tmp_path):
    # Resumed from iteration 2 (its later checkpoint gone) to 4: the CSVs are cut back to 2,400
    # steps and go on, and TensorBoard shows just what they hold, nothing twice, nothing stale.
    out = tmp_path / "run"
    shutil.copytree(run, out)
    shutil.rmtree(out / "checkpoints" / "iter_000003")
    before = read_csv(out / "progress.csv")
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            MAIN,
            "train",
            "--config",
            YAML,
            "--setting",
            "tiny",
            "--set",
            "iterations=4",
            "--set",
            "eval_every=2000",
            "--set",
            "eval_runs=4",
            "--set",
            "tensorboard=true",
            "--resume",
            str(out),
            "--no-progress",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    progress, evals = read_csv(out / "progress.csv"), read_csv(out / "evaluations.csv")
    steps = [ITERATION * k for k in (1, 2, 3, 4)]
    assert [int(r["timesteps"]) for r in progress] == steps and progress[:2] == before[:2]
    # The first run's evaluation at 3,600 steps is cut; the resumed run's at 4,000 and the final
    # one are the same row, after iteration 4.
    assert [int(r["timesteps"]) for r in evals] == [2 * ITERATION, 4 * ITERATION]
    assert not (out / "tensorboard" / "run_2").exists()
    series = tensorboard_scalars(out / "tensorboard" / "run_1", files=3)  # old, marker, new
    for tag in RLLIB_SCALARS:
        assert [s for s, _ in series[tag]] == steps, tag
    assert_series_match_csv(series, progress, "progress", PROGRESS_FIELDS[2:])
    assert_series_match_csv(series, evals, "eval", EVAL_COLUMNS)
