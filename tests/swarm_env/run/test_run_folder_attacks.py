"""Someone who can write a run folder but cannot read the signing key:
planted links at every temporary and lock name, a swap between the signature check and the
load, a signed file copied from another run or renamed, a fresh run into a used folder, a
resume with other hyperparameters. Each attack is played, and what it must not reach is
checked: a file outside the run stays unchanged, the code in a swapped-in pickle never runs."""

import base64
import json
import os
import pickle
import shutil
import zipfile

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

from swarm_env.run import results  # noqa: E402
from swarm_env.run.cli import main  # noqa: E402
from tests.training.sb3.test_training_resume import column, tiny  # noqa: E402
from training.policy import signing  # noqa: E402
from training.policy.signing import UntrustedCheckpoint, signature_path  # noqa: E402
from training.sb3.checkpoints import check_resumable  # noqa: E402
from training.sb3.train import train  # noqa: E402

pytestmark = pytest.mark.usefixtures("signing_key")

STEP = "step_0000002304.zip"


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """The resume tests' uninterrupted run (checkpoints at 2304 and 4608, model.zip at 6144)."""
    out = tmp_path_factory.mktemp("finished")
    train(tiny(), out, progress=False)
    return out


@pytest.fixture
def victim(tmp_path):
    """A file of the victim's outside the run folder, which no attack may change."""
    path = tmp_path / "victim.txt"
    path.write_bytes(b"the victim's own file\n" * 64)
    return path


def copy_run(finished, tmp_path, name="run"):
    run = tmp_path / name
    shutil.copytree(finished, run)
    return run


def cli_train(out, *extra, capsys):
    """``swarm-env train`` of ``tiny()``'s config (the resume tests' run) into ``out``."""
    import yaml

    config = out.parent / "tiny.yaml"
    if not config.exists():
        config.write_text(yaml.safe_dump(tiny().to_dict()))
    code = main(["train", "--config", str(config), "--no-progress", *extra, "--out", str(out)])
    err = capsys.readouterr().err.strip()
    return code, err


class Payload:
    """Unpickled, creates the file ``marker`` (what an attacker's code would do)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def payload_zip(source, target, marker):
    """``source`` (an SB3 zip) with a pickle in its data that runs ``Payload`` when SB3 loads it."""
    with zipfile.ZipFile(source) as z:
        contents = {name: z.read(name) for name in z.namelist()}
    data = json.loads(contents["data"])
    evil = base64.b64encode(pickle.dumps(Payload(marker))).decode()
    data["policy_class"] = {":type:": "<class 'abc.ABCMeta'>", ":serialized:": evil}
    contents["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(target, "w") as z:
        for name, blob in contents.items():
            z.writestr(name, blob)
    return target


# -- C1: a swap between the check and the load --------------------------------------------------


@pytest.mark.slow
def test_a_checkpoint_swapped_after_its_check_is_not_what_loads(finished, tmp_path, monkeypatch):
    import training.sb3.train as pipeline
    from training.policy.model_policy import load_model

    run = copy_run(finished, tmp_path)
    target = run / "checkpoints" / STEP
    marker = tmp_path / "payload-ran"
    evil = payload_zip(target, tmp_path / "evil.zip", marker)
    # The payload is live: SB3 loading the file by its path runs it.
    with pytest.raises(ValueError):
        load_model(evil)
    assert marker.exists()
    marker.unlink()
    # The attacker swaps it in between the signature check and the load (here: as the
    # training env is built, the step the attacker used, after config.yaml is written).
    built = pipeline.make_training_env
    loaded = []

    def swap_then_build(cfg):
        os.replace(shutil.copy(evil, tmp_path / "evil-copy.zip"), target)
        return built(cfg)

    def record(*args, **kwargs):
        model = load_model(*args, **kwargs)
        loaded.append(model.num_timesteps)
        return model

    monkeypatch.setattr(pipeline, "make_training_env", swap_then_build)
    monkeypatch.setattr(pipeline, "load_model", record)
    summary = train(tiny(total_timesteps=3000), run, resume=target, progress=False)
    assert not marker.exists()  # the swapped-in pickle never ran
    assert loaded == [2304] and summary["resumed_from"] == str(target)  # the verified bytes
    assert max(column(run / "progress.csv", "timesteps")) == summary["timesteps"]


# -- C2 and C3: planted links -------------------------------------------------------------------


@pytest.mark.slow
def test_a_planted_lock_link_is_refused_and_its_target_kept(tmp_path, victim, capsys):
    out = tmp_path / "out"
    out.mkdir()
    before = victim.read_bytes()
    (out / results.LOCK_NAME).symlink_to(victim)
    with pytest.raises(ValueError, match="symbolic link, which swarm-env never follows"):
        results.prepare_out_dir(out)
    code, err = cli_train(out, capsys=capsys)
    assert code == 2 and len(err.splitlines()) == 1 and "symbolic link" in err, err
    assert main(["bellman", "--cells", "40", "--quadrature", "16", "--out", str(out)]) == 2
    assert victim.read_bytes() == before and (out / results.LOCK_NAME).is_symlink()


def test_a_lock_file_is_never_truncated(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / results.LOCK_NAME).write_bytes(b"x" * 100)  # not a lock swarm-env made: kept as is
    results.prepare_out_dir(out)
    results.release_out_dir(out)
    assert not (out / results.LOCK_NAME).exists()  # removed at the end, never rewritten
    other = tmp_path / "linked"
    other.mkdir()
    outside = tmp_path / "outside.txt"
    outside.write_bytes(b"12")
    os.link(outside, other / results.LOCK_NAME)  # a hard link: a second name, left unwritten
    results.prepare_out_dir(other)
    assert outside.read_bytes() == b"12"
    results.release_out_dir(other)


def test_a_lock_removed_by_its_last_holder_is_taken_again(tmp_path, monkeypatch):
    """The race of removing a flock'ed file: a run opens the lock file, the holder removes it
    and lets go, the run gets the flock on the removed file. It must notice and lock the file
    that is there now, or two runs would hold one folder."""
    out = tmp_path / "out"
    out.mkdir()
    lock = out / results.LOCK_NAME
    lock.write_text("")
    real = results.fcntl.flock
    calls = []

    def holder_lets_go_first(fd, op):
        if not calls:  # the previous holder removes the file after this run opened it
            os.unlink(lock)
        calls.append(fd)
        return real(fd, op)

    monkeypatch.setattr(results.fcntl, "flock", holder_lets_go_first)
    results.prepare_out_dir(out)
    try:
        fd = results._HELD[str(out.resolve())][0]
        assert len(calls) == 2 and lock.exists()
        assert os.fstat(fd).st_ino == os.lstat(lock).st_ino  # it holds the file at the name
    finally:
        results.release_out_dir(out)
    assert not lock.exists()


@pytest.mark.slow
def test_links_planted_at_every_name_a_run_writes_change_nothing_outside(
    finished, tmp_path, victim
):
    """Links at the fixed temporary names earlier versions used and at every file a resumed
    run writes: each is replaced or refused, never written through."""
    before = victim.read_bytes()
    run = copy_run(finished, tmp_path)
    for name in (
        "checkpoints/step_0000004608.zip",
        "checkpoints/step_0000004608.zip.sig",
        "model.zip",
        "model.zip.sig",
    ):
        (run / name).unlink()
    names = [
        "checkpoints/.step_0000004608.partial.zip",
        "checkpoints/.step_0000004608.zip.sig.partial",
        ".model.partial.zip",
        ".model.zip.sig.partial",
        "checkpoints/step_0000004608.zip",
        "checkpoints/step_0000004608.zip.sig",
        "model.zip",
        "model.zip.sig",
        "train.json",
        "evaluation.json",
        "config.yaml",
        "learning_curve.png",
    ]
    for name in names:
        (run / name).unlink(missing_ok=True)
        (run / name).symlink_to(victim)
    train(tiny(), run, resume=run / "checkpoints" / STEP, progress=False)
    assert victim.read_bytes() == before
    assert not [p for p in run.rglob("*") if p.is_symlink()]
    check_resumable(run / "checkpoints" / "step_0000004608.zip")
    check_resumable(run / "model.zip")
    # The logs as links: cut back by a rename over the link, then appended to the new file.
    run2 = copy_run(finished, tmp_path, "run2")
    for name in ("progress.csv", "evaluations.csv"):
        shutil.copy(run2 / name, tmp_path / f"{name}.outside")
        (run2 / name).unlink()
        (run2 / name).symlink_to(tmp_path / f"{name}.outside")
    kept = {
        n: (tmp_path / f"{n}.outside").read_bytes() for n in ("progress.csv", "evaluations.csv")
    }
    train(tiny(total_timesteps=3000), run2, resume=run2 / "checkpoints" / STEP, progress=False)
    for name, blob in kept.items():
        assert (tmp_path / f"{name}.outside").read_bytes() == blob
        assert not (run2 / name).is_symlink() and max(column(run2 / name, "timesteps")) >= 3000
    # A folder the run writes into, planted as a link to one outside: refused before any work.
    run3 = copy_run(finished, tmp_path, "run3")
    elsewhere = tmp_path / "elsewhere"
    (run3 / "checkpoints").rename(elsewhere)
    (run3 / "checkpoints").symlink_to(elsewhere)
    kept = {p.name: p.read_bytes() for p in elsewhere.iterdir()}
    with pytest.raises(ValueError, match="checkpoints is a symbolic link"):
        train(tiny(total_timesteps=7000), run3, resume=run3, progress=False)
    assert {p.name: p.read_bytes() for p in elsewhere.iterdir()} == kept


def test_a_log_link_planted_after_the_cut_is_refused(tmp_path, victim):
    from training.sb3.run_logs import PROGRESS_FIELDS, CsvLog

    before = victim.read_bytes()
    (tmp_path / "progress.csv").symlink_to(victim)
    with pytest.raises(ValueError, match="symbolic link"):
        CsvLog(tmp_path / "progress.csv", PROGRESS_FIELDS, append=True)
    CsvLog(tmp_path / "progress.csv", PROGRESS_FIELDS, append=False).close()  # replaces it
    assert victim.read_bytes() == before and not (tmp_path / "progress.csv").is_symlink()


# -- H1: a signed file moved between runs or names ----------------------------------------------


@pytest.fixture(scope="module")
def other_run(tmp_path_factory):
    """A second run of the same user (the same key): one checkpoint, at 2304."""
    out = tmp_path_factory.mktemp("other")
    train(tiny(total_timesteps=2400, seed=1), out, progress=False)
    return out


@pytest.mark.slow
def test_a_signed_checkpoint_of_another_run_or_renamed_is_refused(
    finished, other_run, tmp_path, capsys
):
    assert signing.read_run_id(other_run) != signing.read_run_id(finished)
    cases = {
        "copied": ("step_9999999999.zip", other_run / "checkpoints" / STEP, "of another run"),
        "same-name": (STEP, other_run / "checkpoints" / STEP, "of another run"),
        "renamed": ("step_9999999999.zip", finished / "checkpoints" / STEP, "renamed since"),
    }
    for label, (name, source, message) in cases.items():
        run = copy_run(finished, tmp_path, label)
        target = run / "checkpoints" / name
        shutil.copy(source, target)
        shutil.copy(signature_path(source), signature_path(target))
        logs = {n: (run / n).read_bytes() for n in ("progress.csv", "evaluations.csv")}
        with pytest.raises(UntrustedCheckpoint, match=message):
            check_resumable(target)
        resume = run if name == "step_9999999999.zip" else target  # the newest: a plain resume
        code, err = cli_train(run, "--resume", str(resume), capsys=capsys)
        assert code == 2 and len(err.splitlines()) == 1, err
        assert message in err and "--trust-checkpoint" in err, err
        assert {n: (run / n).read_bytes() for n in logs} == logs  # nothing cut
    # A signature of an earlier swarm-env (the bytes alone) is refused the same way.
    run = copy_run(finished, tmp_path, "legacy")
    signature_path(run / "checkpoints" / STEP).write_text("hmac-sha256 " + "0" * 64 + "\n")
    with pytest.raises(UntrustedCheckpoint, match="earlier swarm-env"):
        check_resumable(run / "checkpoints" / STEP)


@pytest.mark.slow
def test_an_sb3_failure_after_a_valid_signature_is_one_line(
    finished, tmp_path, signing_key, capsys
):
    run = copy_run(finished, tmp_path)
    target = run / "checkpoints" / STEP
    with zipfile.ZipFile(target) as z:
        contents = {name: z.read(name) for name in z.namelist()}
    contents["policy.optimizer.pth"] = b"not torch's format"
    with zipfile.ZipFile(target, "w") as z:
        for name, blob in contents.items():
            z.writestr(name, blob)
    key = signing.load_key()
    signing.sign(target.read_bytes(), key, target, signing.read_run_id(run), 2304)
    check_resumable(target)  # signed: SB3 is what fails
    code, err = cli_train(run, "--resume", str(target), capsys=capsys)
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "could not be loaded as a ppo model" in err and "Traceback" not in err, err


# -- H2 and H3: runs never mixed ----------------------------------------------------------------


@pytest.mark.slow
def test_a_fresh_run_into_a_used_folder_is_refused(finished, tmp_path, capsys):
    run = copy_run(finished, tmp_path)
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    code, err = cli_train(run, capsys=capsys)
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "is not empty" in err and f"--resume {run}" in err and "new --out" in err, err
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before
    # Nor may a resume mix another run into it.
    code, err = cli_train(run, "--resume", str(finished), capsys=capsys)
    assert code == 2 and "is not the run folder of the checkpoint" in err, err
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before


@pytest.mark.slow
def test_a_resume_with_other_hyperparameters_is_refused(finished, tmp_path, capsys):
    run = copy_run(finished, tmp_path)
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    changed = tiny(hyperparams={**tiny().hyperparams, "n_epochs": 2, "learning_rate": 1e-3})
    with pytest.raises(ValueError, match="hyperparams.learning_rate, hyperparams.n_epochs than"):
        train(changed, run, resume=run, progress=False)
    with pytest.raises(ValueError, match=r"values of seed than .*config\.yaml lists them"):
        train(tiny(seed=3), run, resume=run, progress=False)
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before


# -- the end of a run ---------------------------------------------------------------------------


@pytest.mark.slow
def test_one_evaluation_a_step_and_the_model_saved_before_the_final_one(tmp_path, monkeypatch):
    # 768 agent steps a rollout: the run ends at 6144 = total_timesteps, a multiple of
    # eval_every, where an evaluation ran before the last update.
    out = tmp_path / "even"
    cfg = tiny(total_timesteps=6144, eval_every=3072, checkpoint_every=0)
    train(cfg, out, progress=False)
    steps = column(out / "evaluations.csv", "timesteps")
    assert steps == [3072, 6144]
    final = json.loads((out / "evaluation.json").read_text())["comparison"]["groups"]
    (row,) = [r for r in column(out / "evaluations.csv", "policy_median", float)][-1:]
    assert row == pytest.approx(next(iter(final.values()))["policy_median"], abs=1e-6)
    assert not (out / results.LOCK_NAME).exists()  # a finished folder keeps no lock file
    # An evaluation that fails leaves the trained model saved (and signed).
    from training.sb3 import run_logs

    def fail(self, policy, compare_with=()):
        raise ValueError("evaluation failed")

    small = tiny(total_timesteps=800, eval_every=0, checkpoint_every=0)
    monkeypatch.setattr(run_logs.Evaluator, "__call__", fail)
    with pytest.raises(ValueError, match="evaluation failed"):
        train(small, tmp_path / "f", progress=False)
    assert check_resumable(tmp_path / "f" / "model.zip")["algo"] == "ppo"
    assert column(tmp_path / "f" / "evaluations.csv", "timesteps") == []
    # Resumed, it has nothing left to learn: it evaluates and writes the missing final row, once.
    monkeypatch.undo()
    for _ in range(2):
        train(small, tmp_path / "f", resume=tmp_path / "f", progress=False)
        assert column(tmp_path / "f" / "evaluations.csv", "timesteps") == [1536]


def test_a_full_disk_is_one_line(tmp_path, monkeypatch, capsys):
    import errno

    def full(path, write, binary=False):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(results, "_atomic", full)  # every result file: the first write fails
    code, err = cli_train(tmp_path / "out", capsys=capsys)
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "No space left on device" in err and "run.json" in err, err


def test_a_fifo_planted_as_the_newest_checkpoint_is_refused_not_waited_on(finished, tmp_path):
    """A FIFO opens only when a writer comes: read plainly, the resume would wait for ever. It
    is opened without blocking and refused as not a plain file (an alarm fails the test instead
    of hanging it)."""
    import signal

    from training.policy.model_file import read_bytes

    out = tmp_path / "run"
    shutil.copytree(finished, out)
    fifo = out / "checkpoints" / "step_9999999999.zip"
    os.mkfifo(fifo)

    def hung(signum, frame):
        raise AssertionError("opening the FIFO blocked")

    previous = signal.signal(signal.SIGALRM, hung)
    signal.alarm(10)
    try:
        with pytest.raises(ValueError, match="is not a plain file"):
            read_bytes(fifo)
        with pytest.raises(ValueError, match="is not a plain file"):
            check_resumable(fifo)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
