"""The RLlib checkpoints against a writer of the run folder, without
training: a stand-in for the algorithm writes what ``save_to_path`` would. A save never writes
through a link planted in ``checkpoints/`` (nor removes what one leads to); a resume copies the
checkpoint by descriptors, refusing a link, a FIFO or a device in it, and refuses a checkpoint
over ``MAX_CHECKPOINT_BYTES`` (a 1 GiB sparse file) before anything lands in its private
copy."""

import os
import shutil
import stat
from pathlib import Path

import pytest
import ray.rllib  # noqa: F401  (this folder needs the rllib venv: .ci/run runs it there)

from swarm_env.files import Folder
from tests.hangs import deadline
from training.policy import signing
from training.rllib import checkpoints as rllib_checkpoints
from training.rllib.checkpoints import check_rllib_resumable, find_rllib_checkpoint
from training.sb3.run_logs import run_identity

pytestmark = pytest.mark.usefixtures("signing_key")


class Algo:
    """What ``save_to_path`` writes, in small: a folder, a pickle, a JSON."""

    def __init__(self, then=None):
        self.then = then  # called after the save (the attacker's move, in some tests)

    def save_to_path(self, path):
        path = Path(path)
        (path / "learner_group").mkdir(parents=True)
        (path / "learner_group" / "state.pkl").write_bytes(b"\x80\x04K\x01." * 100)
        (path / "rllib_checkpoint.json").write_text('{"type": "Algorithm"}\n')
        if self.then is not None:
            self.then()


def state(iteration=1):
    return {
        "iteration": iteration,
        "timesteps": 1200 * iteration,
        "episodes": 10,
        "env": {},
        "full_radius": False,
        "config": {},
    }


@pytest.fixture
def out(tmp_path):
    folder = tmp_path / "run"
    folder.mkdir()
    with Folder.open(folder) as run:
        run_identity(run)
    return folder


def signer(out):
    return signing.load_key(create=True), signing.read_run_id(out)


@pytest.fixture
def victim(tmp_path):
    root = tmp_path / "victim"
    (root / "folder").mkdir(parents=True)
    (root / "folder" / "swarm_env.json").write_text('{"the victim": "other run"}')
    (root / "victim.txt").write_bytes(b"the victim's own file\n")
    return root


def snapshot(root: Path) -> dict:
    return {
        str(p.relative_to(root)): (
            stat.S_IFMT(os.lstat(p).st_mode),
            p.read_bytes() if p.is_file() and not p.is_symlink() else None,
        )
        for p in sorted(root.rglob("*"))
    }


def plant(path: Path, kind: str, victim: Path) -> None:
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "link-to-file":
        path.symlink_to(victim / "victim.txt")
    elif kind == "link-to-folder":
        path.symlink_to(victim / "folder", target_is_directory=True)
    else:
        path.symlink_to(victim / "nowhere")


KINDS = ("fifo", "link-to-file", "link-to-folder", "dangling-link")


def within_seconds(call, seconds=20):
    """``call()``, failed once ``seconds`` have passed (``hangs.deadline``)."""
    with deadline(seconds):
        return call()


def test_a_signed_save_is_copied_checked_and_restorable(out):
    path = rllib_checkpoints.save_checkpoint(Algo(), out, state(), signer(out))
    assert path == out / "checkpoints" / "iter_000001" and path.is_dir()
    copy, saved = rllib_checkpoints.private_checkpoint(path)
    try:
        assert saved["iteration"] == 1 and (copy / "learner_group" / "state.pkl").is_file()
        assert not copy.is_relative_to(out)
    finally:
        shutil.rmtree(copy.parent)
    assert not [p for p in (out / "checkpoints").iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("kind", KINDS)
def test_a_save_replaces_a_planted_checkpoint_name_and_never_follows_it(out, victim, kind):
    (out / "checkpoints").mkdir()
    before = snapshot(victim)
    plant(out / "checkpoints" / "iter_000001", kind, victim)
    within_seconds(lambda: rllib_checkpoints.save_checkpoint(Algo(), out, state(), signer(out)))
    assert snapshot(victim) == before  # an old checkpoint's removal never reaches a link's target
    assert (out / "checkpoints" / "iter_000001").is_dir()
    assert not (out / "checkpoints" / "iter_000001").is_symlink()


@pytest.mark.parametrize("kind", KINDS)
def test_checkpoints_swapped_for_a_link_during_a_save_receive_nothing(out, victim, kind):
    (out / "checkpoints").mkdir()
    before = snapshot(victim)

    def swap():
        (out / "checkpoints").rename(out / "moved")
        plant(out / "checkpoints", kind, victim)

    with pytest.raises(ValueError, match="checkpoints is") as caught:
        within_seconds(
            lambda: rllib_checkpoints.save_checkpoint(Algo(then=swap), out, state(), signer(out))
        )
    assert len(str(caught.value).splitlines()) == 1
    assert snapshot(victim) == before


@pytest.mark.parametrize("kind", KINDS)
def test_a_link_or_fifo_inside_a_checkpoint_is_refused_before_it_is_read(out, victim, kind):
    path = rllib_checkpoints.save_checkpoint(Algo(), out, state(), signer(out))
    before = snapshot(victim)
    plant(path / "learner_group" / "extra.pkl", kind, victim)
    with pytest.raises(ValueError) as caught:
        within_seconds(lambda: rllib_checkpoints.private_checkpoint(path))
    assert len(str(caught.value).splitlines()) == 1 and "extra.pkl" in str(caught.value)
    assert snapshot(victim) == before


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("name", ["checkpoints", "checkpoints/iter_000009"])
def test_a_planted_checkpoint_folder_is_refused_in_one_line(out, victim, kind, name):
    rllib_checkpoints.save_checkpoint(Algo(), out, state(), signer(out))
    if name == "checkpoints":
        shutil.rmtree(out / "checkpoints")
    plant(out / name, kind, victim)
    with pytest.raises(ValueError) as caught:
        within_seconds(lambda: check_rllib_resumable(find_rllib_checkpoint(out)))
    assert len(str(caught.value).splitlines()) == 1


def test_a_checkpoint_over_the_bound_is_refused_before_it_is_copied(out, monkeypatch):
    """Issue 32, M3: a 1 GiB sparse file (no cost to the attacker) put 1.1 GiB into the
    victim's temporary folder before the refusal. It is refused from its size, before any copy;
    and a file that grows past the bound as it is copied stops the copy at the bound."""
    path = rllib_checkpoints.save_checkpoint(Algo(), out, state(), signer(out))
    with open(path / "learner_group" / "huge.bin", "wb") as f:
        f.truncate(2**30)
    copied = []
    real_rmtree = shutil.rmtree

    def measure_then_remove(folder, *args, **kwargs):  # the private copy, as it is removed
        copied.append(sum(p.stat().st_size for p in Path(folder).rglob("*") if p.is_file()))
        return real_rmtree(folder, *args, **kwargs)

    monkeypatch.setattr(shutil, "rmtree", measure_then_remove)
    with pytest.raises(ValueError, match="over the bound") as caught:
        within_seconds(lambda: rllib_checkpoints.private_checkpoint(path))
    assert len(str(caught.value).splitlines()) == 1
    assert copied == [0]  # refused from the sizes: nothing was copied
    # The bound is counted while copying too (a file grown after the sizes were read).
    (path / "learner_group" / "huge.bin").unlink()
    (path / "learner_group" / "big.bin").write_bytes(b"x" * (3 << 20))
    monkeypatch.setattr(rllib_checkpoints, "_tree_size", lambda *args: None)
    monkeypatch.setattr(rllib_checkpoints, "MAX_CHECKPOINT_BYTES", 2 << 20)
    copied.clear()
    with pytest.raises(ValueError, match="over the bound"):
        rllib_checkpoints.private_checkpoint(path)
    assert copied and copied[0] <= 2 << 20
