"""A model folder whose files are not what their names say: at ``model.zip``,
``policy_numpy.npz`` and ``policy_numpy.json``, a FIFO, a link to a file, a link to a folder, a
dangling link. ``evaluate --policy DIR`` and ``leaderboard --models`` refuse each in one line
within seconds (a FIFO is never waited on: ``hangs.deadline`` fails the test instead of
hanging it), and write nothing."""

import os
import shutil
from pathlib import Path

import pytest

from swarm_env.run.cli import main
from tests.hangs import deadline
from training.policy import numpy_policy

ROOT = Path(__file__).resolve().parents[3]
SHIPPED = ROOT / "training" / "models" / "sparse-n10"


def plant(path: Path, kind: str, elsewhere: Path) -> None:
    """Put ``kind`` at ``path`` (whatever was there removed); ``elsewhere`` a real file of the
    same name outside the folder, which a link leads to."""
    if path.exists() or path.is_symlink():
        path.unlink()
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "link to a file":
        path.symlink_to(elsewhere)
    elif kind == "link to a folder":
        path.symlink_to(elsewhere.parent, target_is_directory=True)
    else:  # dangling
        path.symlink_to(elsewhere.parent / "nothing-here")


@pytest.fixture
def alarm():
    with deadline():
        yield


def sb3_model(tmp_path: Path) -> tuple[Path, Path]:
    folder, outside = tmp_path / "models" / "planted", tmp_path / "outside"
    shutil.copytree(SHIPPED, folder)
    outside.mkdir()
    shutil.copy(SHIPPED / "model.zip", outside / "model.zip")
    return folder, outside / "model.zip"


def numpy_export(tmp_path: Path) -> tuple[Path, Path]:
    from tests.training.policy.test_training_numpy_policy import _export

    folder, outside = tmp_path / "models" / "planted", tmp_path / "outside"
    _export(folder)
    shutil.copytree(folder, outside)
    return folder, outside


KINDS = ["fifo", "link to a file", "link to a folder", "dangling link"]


def refused(capsys, *args) -> str:
    code = main([*args, "--no-progress"])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    return err


@pytest.mark.parametrize("kind", KINDS)
def test_a_planted_model_zip_is_refused_in_one_line(tmp_path, capsys, alarm, kind):
    folder, outside = sb3_model(tmp_path)
    plant(folder / "model.zip", kind, outside)
    out = tmp_path / "out"
    err = refused(
        capsys,
        "evaluate",
        "--policy",
        str(folder),
        "--runs",
        "2",
        "--rounds",
        "5",
        "--out",
        str(out),
    )
    assert "model.zip" in err or "planted" in err
    assert not (out / "manifest.json").exists()


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("name", [numpy_policy.NPZ_NAME, numpy_policy.JSON_NAME])
def test_a_planted_numpy_export_is_refused_in_one_line(tmp_path, capsys, alarm, kind, name):
    folder, outside = numpy_export(tmp_path)
    plant(folder / name, kind, outside / name)
    out = tmp_path / "out"
    refused(
        capsys,
        "evaluate",
        "--policy",
        str(folder),
        "--runs",
        "2",
        "--rounds",
        "5",
        "--out",
        str(out),
    )
    assert not (out / "manifest.json").exists()


@pytest.mark.parametrize("kind", ["fifo", "link to a file"])
def test_a_fifo_or_link_named_as_the_policy_file_is_refused(tmp_path, capsys, alarm, kind):
    """``--policy …/policy_numpy.npz`` naming a FIFO hung before: it is opened without waiting."""
    folder, outside = numpy_export(tmp_path)
    plant(folder / numpy_policy.NPZ_NAME, kind, outside / numpy_policy.NPZ_NAME)
    refused(
        capsys,
        "evaluate",
        "--policy",
        str(folder / numpy_policy.NPZ_NAME),
        "--runs",
        "2",
        "--rounds",
        "5",
        "--out",
        str(tmp_path / "out"),
    )


@pytest.mark.parametrize("kind", ["fifo", "link to a file"])
def test_leaderboard_models_refuse_a_planted_file(tmp_path, capsys, alarm, kind):
    folder, outside = sb3_model(tmp_path)
    plant(folder / "model.zip", kind, outside)
    refused(
        capsys,
        "leaderboard",
        "--models",
        str(folder.parent),
        "--n-agents",
        "10",
        "--groups",
        "sparse",
        "--runs",
        "2",
        "--rounds",
        "5",
        "--out",
        str(tmp_path / "out"),
    )
