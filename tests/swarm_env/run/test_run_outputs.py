"""Output folders hold one run, whole (swarm_env.run.results); pool workers die with their parent.

The subprocess tests kill or interrupt a real ``swarm-env`` process at a point it announces (a
line it prints), never after a fixed delay, and check what is left on disk.
"""

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from swarm_env.run import results as results_module
from swarm_env.run.cli import main
from swarm_env.run.results import MANIFEST, STAGING_PREFIX, RunDir, read_run, write_json

CLI = [sys.executable, "-m", "swarm_env.run.cli"]
SMALL = ["--runs", "10", "--rounds", "50", "--groups", "complete,path", "--no-progress"]


def topology(out, seed, sizes="6,8", workers="1"):
    return main(
        [
            "topology",
            "--n-agents",
            sizes,
            "--seed",
            str(seed),
            "--out",
            str(out),
            *SMALL,
            "--workers",
            workers,
        ]
    )


def visible(out: Path) -> set[str]:
    return {p.name for p in out.iterdir() if not p.name.startswith(".")}


def seeds_on_disk(out: Path) -> set[int]:
    """The seed of every topology JSON in ``out`` (a mixed folder has more than one)."""
    return {json.loads(p.read_text())["seed"] for p in out.glob("topology*.json")}


# --------------------------------------------------------------------------- in process


@pytest.mark.slow
def test_a_rerun_replaces_the_previous_run_whole(tmp_path, capsys):
    assert topology(tmp_path, 1, "6,8") == 0
    first = read_run(tmp_path)
    assert first["seed"] == 1 and "topology_n8.json" in first["files"]
    assert visible(tmp_path) == set(first["files"]) | {MANIFEST}
    assert topology(tmp_path, 2, "6") == 0
    second = read_run(tmp_path)
    assert second["seed"] == 2 and second["run_id"] != first["run_id"]
    # The first run's second size and its comparison figure are gone with it.
    assert visible(tmp_path) == set(second["files"]) | {MANIFEST}
    assert not list(tmp_path.glob("topology_n8*"))
    assert not (tmp_path / "final_diameter_sizes.png").exists()
    assert seeds_on_disk(tmp_path) == {2}
    assert "manifest.json" in capsys.readouterr().out


@pytest.mark.slow
def test_read_run_detects_a_changed_or_missing_file(tmp_path):
    assert topology(tmp_path, 1, "6") == 0
    (tmp_path / "topology.json").write_text("{}")
    with pytest.raises(ValueError, match="not the file"):
        read_run(tmp_path)
    (tmp_path / "topology.json").unlink()
    with pytest.raises(ValueError, match="missing"):
        read_run(tmp_path)
    (tmp_path / MANIFEST).unlink()
    with pytest.raises(ValueError, match="no complete swarm-env run"):
        read_run(tmp_path)


class Crash(BaseException):
    """Stands for a kill in the middle of a commit: nothing after it runs."""


def test_a_commit_cut_short_is_completed_by_the_next_run(tmp_path, monkeypatch):
    with RunDir(tmp_path, command="old", seed=1) as run:
        for name in ("a.json", "b.json", "c.json"):
            write_json(run.path / name, {"run": "old"})
    real, moved = os.replace, []

    def crash_after_one(src, dst):
        if Path(dst).parent == tmp_path and Path(src).name != MANIFEST:
            if moved:
                raise Crash
            moved.append(dst)
        return real(src, dst)

    monkeypatch.setattr(results_module.os, "replace", crash_after_one)
    new = RunDir(tmp_path, command="new", seed=2)
    with pytest.raises(Crash):
        with new:
            for name in ("a.json", "b.json"):
                write_json(new.path / name, {"run": "new"})
    monkeypatch.setattr(results_module.os, "replace", real)
    # Cut short: no manifest, so the folder does not claim to hold a run...
    with pytest.raises(ValueError, match="no complete"):
        read_run(tmp_path)
    # ...and the next run into it completes the interrupted commit first.
    RunDir(tmp_path).open().close()
    manifest = read_run(tmp_path)
    assert manifest["run_id"] == new.run_id and set(manifest["files"]) == {"a.json", "b.json"}
    assert not (tmp_path / "c.json").exists()  # the old run's file the new one did not write
    assert {json.loads((tmp_path / n).read_text())["run"] for n in ("a.json", "b.json")} == {"new"}
    assert not list(tmp_path.glob(STAGING_PREFIX + "*"))


def test_leftovers_are_cleaned_and_other_files_kept(tmp_path):
    (tmp_path / ".topology.json.a1b2c3d4.tmp").write_text("")
    (tmp_path / ".two_agent.json.zz_9yy8x.tmp").write_text("")
    (tmp_path / f"{STAGING_PREFIX}abcdefgh").mkdir()
    (tmp_path / f"{STAGING_PREFIX}abcdefgh" / "topology.json").write_text("{}")
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / ".hidden").write_text("mine too")
    assert main(["bellman", "--cells", "40", "--quadrature", "16", "--out", str(tmp_path)]) == 0
    names = {p.name for p in tmp_path.iterdir()}
    assert names == {"bellman.json", MANIFEST, "notes.txt", ".hidden"}  # no lock file left
    assert list(read_run(tmp_path)["files"]) == ["bellman.json"]


def test_manifest_names_cannot_reach_outside_the_folder(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    out = tmp_path / "out"
    out.mkdir()
    forged = {
        "format": "swarm-env-run/1",
        "run_id": "x",
        "command": "",
        "seed": None,
        "files": {"../victim.txt": {}, str(victim): {}, ".swarm-env.lock": {}},
    }
    (out / MANIFEST).write_text(json.dumps(forged))
    assert main(["bellman", "--cells", "40", "--quadrature", "16", "--out", str(out)]) == 0
    assert victim.read_text() == "keep"
    assert read_run(out)["files"].keys() == {"bellman.json"}


def _make_read_only(out: Path, monkeypatch):
    """What a read-only folder refuses: creating, renaming into and removing its entries (the
    staging folder inside it keeps its own permissions, as after a ``chmod a-w out``)."""
    real_replace, real_unlink, real_mkstemp = os.replace, os.unlink, tempfile.mkstemp

    def denied(path):
        return Path(path).parent == out

    def refuse(path):
        raise PermissionError(13, "Permission denied", str(path))

    def replace(src, dst):
        return refuse(dst) if denied(dst) else real_replace(src, dst)

    def unlink(path, *args, **kwargs):
        return refuse(path) if denied(path) else real_unlink(path, *args, **kwargs)

    def mkstemp(*args, dir=None, **kwargs):
        return (
            refuse(Path(dir) / "x")
            if dir and Path(dir) == out
            else real_mkstemp(*args, dir=dir, **kwargs)
        )

    monkeypatch.setattr(results_module.os, "replace", replace)
    monkeypatch.setattr(results_module.os, "unlink", unlink)
    monkeypatch.setattr(results_module.tempfile, "mkstemp", mkstemp)


def test_a_folder_made_read_only_mid_run_keeps_both_runs(tmp_path, monkeypatch, capsys):
    """As root a chmod does not stop writes, so the read-only folder is simulated: every move
    into it fails as it would (EACCES)."""
    assert main(["bellman", "--cells", "40", "--quadrature", "16", "--out", str(tmp_path)]) == 0
    before = read_run(tmp_path)
    capsys.readouterr()
    _make_read_only(tmp_path, monkeypatch)
    rc = main(["bellman", "--cells", "50", "--quadrature", "16", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and len(err.splitlines()) == 1
    assert "Permission denied" in err and "still holds its previous run" in err and "kept in" in err
    monkeypatch.undo()
    assert read_run(tmp_path)["run_id"] == before["run_id"]
    assert json.loads((tmp_path / "bellman.json").read_text())["cells"] == 40
    (staging,) = tmp_path.glob(STAGING_PREFIX + "*")  # the one the message names
    assert str(staging) in err
    assert json.loads((staging / "bellman.json").read_text())["cells"] == 50


def test_a_failed_write_during_the_run_keeps_the_previous_run(tmp_path, monkeypatch, capsys):
    assert main(["bellman", "--cells", "40", "--quadrature", "16", "--out", str(tmp_path)]) == 0
    before = read_run(tmp_path)
    capsys.readouterr()

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device", str(tmp_path / ".bellman.json.abcd1234.tmp"))

    monkeypatch.setattr("baselines.commands.two_agent.write_json", full)
    rc = main(["bellman", "--cells", "50", "--quadrature", "16", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and len(err.splitlines()) == 1
    assert "cannot write bellman.json" in err and "nothing of this run was kept" in err
    assert read_run(tmp_path)["run_id"] == before["run_id"]
    assert not list(tmp_path.glob(STAGING_PREFIX + "*"))


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_really_read_only_folder(tmp_path, capsys):
    tmp_path.chmod(0o555)
    try:
        rc = main(["bellman", "--cells", "40", "--quadrature", "16", "--out", str(tmp_path)])
    finally:
        tmp_path.chmod(0o755)
    assert rc == 2 and "cannot write to output folder" in capsys.readouterr().err


def test_an_empty_out_is_refused(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["bellman", "--out", ""]) == 2
    assert "output folder must be named" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_two_runs_into_one_folder_at_once_are_refused(tmp_path, capsys):
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys; from swarm_env.run.results import RunDir\n"
            f"r = RunDir({str(tmp_path)!r}).open(); print('locked', flush=True); sys.stdin.read()",
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        rc = main(["bellman", "--cells", "40", "--quadrature", "16", "--out", str(tmp_path)])
        err = capsys.readouterr().err
        assert rc == 2 and "in use by another swarm-env run" in err
        assert f"process {holder.pid}" in err
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
    # The holder was a run that never finished: its staging folder goes with the next run.
    assert main(["bellman", "--cells", "40", "--quadrature", "16", "--out", str(tmp_path)]) == 0
    assert not list(tmp_path.glob(STAGING_PREFIX + "*"))


# --------------------------------------------------------------------------- subprocesses


def _default_sigint() -> None:
    # A shell without job control starts background jobs with SIGINT ignored, and a child
    # inherits that (Python then never raises KeyboardInterrupt): give the CLI the default.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(args, **kwargs):
    return subprocess.Popen(
        CLI + args,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_default_sigint,
        **kwargs,
    )


def wait_for_line(proc, prefix: str) -> None:
    for line in proc.stdout:
        if line.startswith(prefix):
            return
    raise AssertionError(f"the process ended before printing {prefix!r}: {proc.stderr.read()}")


# The second run's N = 120 path study takes far longer than the kill (it runs for many
# seconds); the staging folder left behind proves the kill landed before the commit.
LONG_SECOND_SIZE = [
    "--n-agents",
    "6,120",
    "--runs",
    "50",
    "--rounds",
    "3000",
    "--groups",
    "path",
    "--no-progress",
    "--workers",
    "1",
]


@pytest.mark.slow
def test_kill_9_after_the_first_size_leaves_no_mix(tmp_path):
    out = tmp_path / "out"
    assert topology(out, 1, "6,10") == 0
    before = read_run(out)
    proc = start(["topology", "--seed", "2", "--out", str(out), *LONG_SECOND_SIZE])
    try:
        wait_for_line(proc, "topology study: N = 6")
        proc.kill()
    finally:
        proc.wait(timeout=60)
    # What the killed run wrote is in its staging folder (seed 2 for N = 6)...
    (staging,) = out.glob(STAGING_PREFIX + "*")
    assert json.loads((staging / "topology.json").read_text())["seed"] == 2
    # ...while the folder is the first run, whole: every file it lists, unchanged, nothing else.
    assert read_run(out)["run_id"] == before["run_id"]
    assert visible(out) == set(before["files"]) | {MANIFEST}
    assert seeds_on_disk(out) == {1}
    # The next run cleans the leftovers and replaces the first run as a whole.
    assert topology(out, 3, "6") == 0
    after = read_run(out)
    assert after["seed"] == 3 and visible(out) == set(after["files"]) | {MANIFEST}
    assert not [p for p in out.iterdir() if p.name.startswith(".")]
    assert seeds_on_disk(out) == {3}


@pytest.mark.slow
def test_ctrl_c_says_what_the_folder_holds(tmp_path):
    out = tmp_path / "out"
    assert topology(out, 1, "6") == 0
    before = read_run(out)
    proc = start(["topology", "--seed", "2", "--out", str(out), *LONG_SECOND_SIZE])
    try:
        wait_for_line(proc, "topology study: N = 6")
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 130
    assert "nothing of this run was written" in err and "still holds its previous run" in err
    assert "no partial results written" not in err
    assert read_run(out)["run_id"] == before["run_id"] and seeds_on_disk(out) == {1}
    assert not list(out.glob(STAGING_PREFIX + "*"))  # an interrupted run removes its staging


def _children(pid: int) -> list[int]:
    """Live (not zombie) processes whose parent is ``pid``, from /proc."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        if int(fields[1]) == pid and fields[0] != "Z":
            found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_pool_workers_exit_when_the_parent_is_killed(tmp_path):
    args = [
        "topology",
        "--n-agents",
        "40",
        "--runs",
        "400",
        "--rounds",
        "5000",
        "--groups",
        "path",
        "--workers",
        "2",
        "--no-progress",
        "--out",
        str(tmp_path / "out"),
    ]
    proc = subprocess.Popen(CLI + args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 120  # a liveness bound, not a timing assertion
        while len(workers) < 2 and proc.poll() is None and time.monotonic() < deadline:
            workers = _children(proc.pid)
            time.sleep(0.05)
        assert len(workers) == 2, "the pool never started"
        proc.kill()
        proc.wait(timeout=30)
        deadline = time.monotonic() + 30
        while any(map(_alive, workers)) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(map(_alive, workers)), "workers outlived their parent"
    finally:
        proc.kill()
        for pid in workers:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


@pytest.mark.slow
def test_a_worker_whose_parent_is_gone_exits_at_once():
    """The pool initializer with a parent pid that is not its parent's: it ends the process."""
    code = (
        "from swarm_env.run.workers import _exit_with_parent; _exit_with_parent(1); print('alive')"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 1 and "alive" not in done.stdout
    code = "import os; from swarm_env.run.workers import _exit_with_parent\n"
    code += "_exit_with_parent(os.getppid()); print('alive')"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0 and "alive" in done.stdout


def test_a_manifest_names_the_machine_of_its_timings(tmp_path):
    from swarm_env.run.results import SIMD_FEATURES

    with RunDir(tmp_path, command="run", seed=1) as run:
        write_json(run.path / "a.json", {})
    found = read_run(tmp_path)["machine"]
    assert found["cpus"] == os.cpu_count() and 1 <= found["usable_cpus"] <= found["cpus"]
    assert isinstance(found["cpu"], str) and found["cpu"]
    assert set(found["simd"]) <= set(SIMD_FEATURES)
