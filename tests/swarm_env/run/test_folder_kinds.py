"""Someone who can write a run folder plants, at every name a command reads or writes there, each
kind of file that name must not be: a FIFO, a symbolic link
to a file, to a folder, a dangling link, an oversized file or field. Each command ends within
seconds (an alarm fails the test instead of letting it hang) in a one-line refusal or in its
correct behaviour, and nothing outside the run folder (the victim's file and folder) is written,
changed or gains a file. Then the swaps the checks cannot see: a folder the run already opened
(``checkpoints/``, ``tensorboard/run_1``, a staging folder) replaced by a link while it runs.

The tables name a path inside the run folder, the kinds planted there, the command, and what it
must end in: ``refused`` (rc 2, one line, naming the name) or ``ok`` (rc 0, the name a plain
file or folder of the run again)."""

import json
import os
import shutil
import stat
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

from swarm_env.run.cli import main  # noqa: E402
from swarm_env.run.results import MANIFEST, STAGING_PREFIX, read_run  # noqa: E402
from tests.hangs import deadline  # noqa: E402
from tests.training.sb3.test_training_resume import tiny  # noqa: E402
from training.policy import signing  # noqa: E402
from training.sb3.train import train  # noqa: E402

pytestmark = pytest.mark.usefixtures("signing_key")

STEP = "checkpoints/step_0000002304.zip"
KINDS = ("fifo", "link-to-file", "link-to-folder", "dangling-link")
BELLMAN = ["bellman", "--cells", "40", "--quadrature", "16"]
EVALUATE = [
    "evaluate",
    "--policy",
    "random",
    "--n-agents",
    "6",
    "--runs",
    "4",
    "--rounds",
    "20",
    "--topology",
    "sparse",
    "--no-progress",
]


def cli(capsys, *args) -> tuple[int, str]:
    """``swarm-env ARGS`` in this process under a ``deadline``: ``(exit code, stderr)``."""
    with deadline():
        code = main([str(a) for a in args])
    return code, capsys.readouterr().err.strip()


def refused(code: int, err: str, *words: str) -> None:
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, (code, err)
    for word in words:
        assert word in err, err


class Victim:
    """A file and a folder of the victim's outside the run folder, and their snapshot."""

    def __init__(self, root: Path):
        self.root = root
        self.folder = root / "folder"
        self.folder.mkdir(parents=True)
        (self.folder / "inside.txt").write_bytes(b"the victim's other run\n")
        self.file = root / "victim.txt"
        self.file.write_bytes(b"the victim's own file\n" * 64)
        self.before = self.snapshot()

    def snapshot(self) -> dict:
        """Every name under the victim's folder: its kind and, for a file, its bytes."""
        found = {}
        for path in sorted(self.root.rglob("*")):
            info = os.lstat(path)
            blob = path.read_bytes() if stat.S_ISREG(info.st_mode) else None
            found[str(path.relative_to(self.root))] = (stat.S_IFMT(info.st_mode), blob)
        return found

    def unchanged(self) -> bool:
        return self.snapshot() == self.before


@pytest.fixture
def victim(tmp_path):
    return Victim(tmp_path / "victim")


def clear(path: Path) -> None:
    if path.is_symlink() or (path.exists() and not path.is_dir()):
        path.unlink()
    elif path.is_dir():
        shutil.rmtree(path)


def plant(path: Path, kind: str, victim: Victim) -> None:
    """Put a ``kind`` at ``path`` in place of what is there."""
    clear(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "link-to-file":
        path.symlink_to(victim.file)
    elif kind == "link-to-folder":
        path.symlink_to(victim.folder, target_is_directory=True)
    elif kind == "dangling-link":
        path.symlink_to(victim.root / "nowhere")
    else:
        raise AssertionError(kind)


def oversized(path: Path, size: int) -> None:
    """A sparse file of ``size`` bytes at ``path`` (costs the attacker nothing)."""
    clear(path)
    with open(path, "wb") as f:
        f.truncate(size)


# -- a training run: what --resume reads and what it writes --------------------------------------


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """The resume tests' run, with TensorBoard: checkpoints at 2304 and 4608, model.zip at
    6144 (past total_timesteps: resumed, it has nothing left to learn), tensorboard/run_1."""
    out = tmp_path_factory.mktemp("finished") / "run"
    train(tiny(tensorboard=True), out, progress=False)
    return out


@pytest.fixture
def run(finished, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(finished, out, symlinks=True)
    return out


def config_file(folder: Path, **changes) -> Path:
    import yaml

    path = folder / "tiny.yaml"
    path.write_text(yaml.safe_dump(tiny(**{"tensorboard": True, **changes}).to_dict()))
    return path


def resume(capsys, run: Path, spec: Path | None = None) -> tuple[int, str]:
    config = config_file(run.parent)
    return cli(
        capsys, "train", "--config", config, "--no-progress", "--resume", spec or run, "--out", run
    )


def _sig_too_large(path: Path) -> None:
    line = path.read_bytes()
    path.write_bytes(line + b" " * (signing.MAX_SIDECAR_BYTES + 1 - len(line)))


def _run_json_too_large(path: Path) -> None:
    data = json.loads(path.read_text())
    path.write_text(json.dumps({**data, "pad": "x" * signing.MAX_SIDECAR_BYTES}))


def _field_too_large(path: Path) -> None:
    with open(path, "a") as f:
        f.write('1,2,3,4,5,6,"' + "9" * (200 * 1024) + '"\n')


def _log_too_large(path: Path) -> None:
    from training.sb3.run_logs import MAX_LOG_BYTES

    oversized(path, MAX_LOG_BYTES + 1)


# name in the run folder -> (kinds, the resume spec (None: the folder), expected, a word the
# refusal names). The names a resume reads: refused. The names it writes anew: replaced.
RESUME_READS = {
    "run.json": (KINDS, None, "refused", "run.json"),
    f"{STEP}.sig": (KINDS, STEP, "refused", "step_0000002304.zip.sig"),
    "checkpoints": (KINDS, None, "refused", "checkpoints"),
    "checkpoints/step_0000009999.zip": (KINDS, None, "refused", "step_0000009999.zip"),
    "tensorboard/run_1": (KINDS, None, "refused", "run_1"),
    "tensorboard": (KINDS, None, "refused", "tensorboard"),
    "progress.csv": (("fifo",), None, "refused", "progress.csv"),
    "evaluations.csv": (("fifo",), None, "refused", "evaluations.csv"),
}
RESUME_REPLACES = {  # written anew by the rename of a fresh file: a link is replaced, not followed
    "config.yaml": KINDS,
    "progress.csv": ("link-to-file", "link-to-folder", "dangling-link"),
    "evaluations.csv": ("link-to-file", "link-to-folder", "dangling-link"),
}
OVERSIZED = {  # name -> (make it too large, the resume spec, a word the refusal names)
    "run.json": (_run_json_too_large, None, "run.json"),
    f"{STEP}.sig": (_sig_too_large, STEP, "step_0000002304.zip.sig"),
    "progress.csv (a field over 128 KiB)": (_field_too_large, None, "progress.csv"),
    "progress.csv (over the bound)": (_log_too_large, None, "progress.csv"),
}


def _cases(table):
    return [(name, kind) for name, row in table.items() for kind in row[0]]


@pytest.mark.parametrize(("name", "kind"), _cases(RESUME_READS))
def test_resume_refuses_what_it_reads_when_it_is_not_a_plain_name(run, victim, capsys, name, kind):
    _, spec, _, word = RESUME_READS[name]
    plant(run / name, kind, victim)
    code, err = resume(capsys, run, spec and run / spec)
    refused(code, err, word)
    assert victim.unchanged()
    assert not (victim.root / "nowhere").exists()


@pytest.mark.parametrize(("name", "kind"), _cases({k: (v,) for k, v in RESUME_REPLACES.items()}))
def test_resume_replaces_what_it_writes_and_never_writes_through_it(
    run, victim, capsys, name, kind
):
    plant(run / name, kind, victim)
    code, err = resume(capsys, run)  # model.zip has every step: it evaluates and ends
    assert code == 0, err
    assert victim.unchanged() and not (victim.root / "nowhere").exists()
    assert stat.S_ISREG(os.lstat(run / name).st_mode)
    assert not [p for p in run.rglob("*") if p.is_symlink()]


@pytest.mark.parametrize("name", list(OVERSIZED))
def test_resume_refuses_an_oversized_file_or_field_in_one_line(run, victim, capsys, name):
    grow, spec, word = OVERSIZED[name]
    grow(run / name.split(" ")[0])
    code, err = resume(capsys, run, spec and run / spec)
    refused(code, err, word)


def test_a_fresh_run_counts_hidden_names_and_never_waits_on_a_planted_manifest(
    tmp_path, victim, capsys
):
    """A hidden ``.swarm-env-run-*/manifest.json`` FIFO hung even a fresh ``train`` (the leftover
    cleaning read it); hidden names now count when the folder must be empty."""
    config = config_file(
        tmp_path, total_timesteps=800, checkpoint_every=0, eval_every=0, tensorboard=False
    )
    out = tmp_path / "out"
    out.mkdir()
    (out / ".notes").write_text("mine")
    code, err = cli(capsys, "train", "--config", config, "--no-progress", "--out", out)
    refused(code, err, "is not empty", ".notes")
    (out / ".notes").unlink()
    staging = out / f"{STAGING_PREFIX}abcd1234"
    staging.mkdir()
    os.mkfifo(staging / MANIFEST)
    code, err = cli(capsys, "train", "--config", config, "--no-progress", "--out", out)
    assert code == 0, err  # an unfinished run's staging folder: removed, not waited on
    assert not staging.exists() and (out / "model.zip").is_file()


# -- the run folder itself, for train and for the commands that write a run ------------------------


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("command", ["train", "bellman"])
def test_an_out_that_is_not_a_folder_is_refused_and_nothing_lands_behind_it(
    tmp_path, victim, capsys, kind, command
):
    out = tmp_path / "out"
    plant(out, kind, victim)
    if command == "train":
        args = ["train", "--config", config_file(tmp_path), "--no-progress", "--out", out]
    else:
        args = [*BELLMAN, "--out", out]
    code, err = cli(capsys, *args)
    refused(code, err, str(out))
    assert victim.unchanged() and not (victim.root / "nowhere").exists()


# -- OUT/manifest.json and the staging folders of a run's commit ---------------------------------


@pytest.fixture
def out(tmp_path, capsys):
    """A folder holding a committed bellman run."""
    folder = tmp_path / "out"
    assert main([*BELLMAN, "--out", str(folder)]) == 0
    capsys.readouterr()
    return folder


LEFTOVER = f"{STAGING_PREFIX}abcd1234"
RUN_NAMES = {  # name in OUT -> kinds; each time the run writes OUT whole and leaves the name
    MANIFEST: (*KINDS, "oversized"),
    f"{LEFTOVER}/{MANIFEST}": (*KINDS, "oversized"),
    LEFTOVER: KINDS,
}


@pytest.mark.parametrize(("name", "kind"), [(n, k) for n, ks in RUN_NAMES.items() for k in ks])
def test_a_run_into_out_never_waits_on_nor_follows_a_planted_name(out, victim, capsys, name, kind):
    if kind == "oversized":
        (out / name).parent.mkdir(exist_ok=True)
        oversized(out / name, 5 * 2**20)  # past MAX_MANIFEST_BYTES: not a manifest of ours
    else:
        plant(out / name, kind, victim)
    code, err = cli(capsys, *BELLMAN, "--out", out)
    assert code == 0, err
    assert victim.unchanged() and not (victim.root / "nowhere").exists()
    manifest = read_run(out)
    assert set(manifest["files"]) == {"bellman.json"}
    assert stat.S_ISREG(os.lstat(out / MANIFEST).st_mode)
    if name != LEFTOVER:  # a leftover staging folder (not a link) is cleaned
        assert not (out / LEFTOVER).exists()


@pytest.mark.parametrize("kind", [*KINDS, "oversized"])
def test_read_run_says_what_the_manifest_is_in_one_line(out, victim, kind):
    if kind == "oversized":
        oversized(out / MANIFEST, 5 * 2**20)
    else:
        plant(out / MANIFEST, kind, victim)
    with deadline(), pytest.raises(ValueError) as caught:
        read_run(out)
    assert len(str(caught.value).splitlines()) == 1
    assert victim.unchanged()


@pytest.mark.parametrize("kind", KINDS)
def test_a_staging_folder_swapped_during_evaluate_sends_nothing_through_the_swap(
    out, victim, capsys, monkeypatch, kind
):
    """The attacker moves the staging folder away while the study computes and plants a ``kind``
    at its name: the results are written into the staging folder the run made (by its
    descriptor), and committed from it; the planted name receives nothing."""
    import baselines.experiments.evaluate as evaluate_module

    real = evaluate_module.evaluate
    swapped = []

    def swap_then_evaluate(*args, **kwargs):
        (staging,) = out.glob(f"{STAGING_PREFIX}*")
        staging.rename(out / "moved")
        plant(staging, kind, victim)
        swapped.append(staging)
        return real(*args, **kwargs)

    monkeypatch.setattr(evaluate_module, "evaluate", swap_then_evaluate)
    code, err = cli(capsys, *EVALUATE, "--out", out)
    assert code == 0 and swapped, err
    assert victim.unchanged() and not (victim.root / "nowhere").exists()
    manifest = read_run(out)
    assert "evaluate.json" in manifest["files"] and "bellman.json" not in manifest["files"]
    assert list((out / "moved").iterdir()) == []  # emptied by its descriptor once committed


# -- folders swapped for links after the run opened them -------------------------------------------


def test_checkpoints_swapped_for_a_link_once_the_config_appears_receive_nothing(
    run, victim, monkeypatch
):
    """Issue 32, M1: ``checkpoints/`` replaced by a link to the victim's other run once
    ``config.yaml`` appears. Every checkpoint and signature goes to the folder the run opened;
    the victim's run is untouched (its checkpoint not overwritten)."""
    import training.sb3.train as pipeline

    other = victim.folder
    real = pipeline.make_training_env

    def swap_then_build(cfg):
        assert (run / "config.yaml").is_file()
        (run / "checkpoints").rename(run / "moved")
        (run / "checkpoints").symlink_to(other, target_is_directory=True)
        return real(cfg)

    monkeypatch.setattr(pipeline, "make_training_env", swap_then_build)
    (run / "checkpoints" / "step_0000004608.zip").unlink()
    train(tiny(tensorboard=True, total_timesteps=4700), run, resume=run / STEP, progress=False)
    assert victim.unchanged()
    assert (run / "moved" / "step_0000004608.zip").is_file()
    assert (run / "moved" / "step_0000004608.zip.sig").is_file()


def test_a_checkpoints_link_planted_before_the_first_checkpoint_is_refused(
    tmp_path, victim, monkeypatch
):
    import training.sb3.train as pipeline

    out = tmp_path / "fresh"
    real = pipeline.make_training_env

    def plant_then_build(cfg):
        (out / "checkpoints").symlink_to(victim.folder, target_is_directory=True)
        return real(cfg)

    monkeypatch.setattr(pipeline, "make_training_env", plant_then_build)
    with pytest.raises(ValueError, match="checkpoints is a symbolic link"):
        train(tiny(total_timesteps=2400, eval_every=0), out, progress=False)
    assert victim.unchanged()


def test_tensorboard_run_1_swapped_after_the_writer_opened_receives_nothing(
    run, victim, monkeypatch
):
    from training.sb3 import tracking

    real = tracking.tensorboard_logger

    def open_then_swap(folder):
        logger = real(folder)
        board = run / "tensorboard"
        (board / "run_1").rename(board / "moved")
        (board / "run_1").symlink_to(victim.folder, target_is_directory=True)
        return logger

    monkeypatch.setattr(tracking, "tensorboard_logger", open_then_swap)
    events = len(list((run / "tensorboard" / "run_1").iterdir()))
    train(tiny(tensorboard=True, total_timesteps=3000), run, resume=run / STEP, progress=False)
    assert victim.unchanged()
    assert len(list((run / "tensorboard" / "moved").iterdir())) > events  # marker and events
