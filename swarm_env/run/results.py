"""Writing experiment results: one run per output folder, replaced as a whole, never mixed.

Single files
    Every file is written to a temporary name in its folder and moved into place with
    ``os.replace``, so nobody ever sees a half-written JSON, CSV or PNG.

Runs (``RunDir``)
    A command that writes several files into ``--out`` (``topology``, ``two-agent``,
    ``bellman``, ``evaluate``, ``reproduce``) writes them into a fresh hidden staging folder
    inside it, ``OUT/.swarm-env-run-XXXXXXXX/``, while it computes; ``OUT`` itself is not touched
    until the run has finished. Then it commits:

    1. it writes ``manifest.json`` into the staging folder (the run id, the command, the seed,
       the start and end times, and every file with its size and SHA-256), after a list of the
       files of the run that ``OUT`` holds now (from ``OUT/manifest.json``);
    2. it removes ``OUT/manifest.json``, then the earlier run's files that this run does not
       write, and moves this run's files into ``OUT``;
    3. it moves ``manifest.json`` into ``OUT`` last and removes the staging folder.

    So ``OUT/manifest.json`` exists only when every file it lists is in ``OUT`` and is the one
    it describes (``read_run`` checks the sizes and hashes); files that it does not list are not
    part of the run. A run interrupted while it computes (Ctrl-C, ``kill -9``, a full disk)
    leaves ``OUT`` exactly as it was: the previous run, whole. The commit itself takes
    milliseconds and is idempotent: if it is cut short, ``OUT`` has no manifest, and the next
    run into ``OUT`` first completes the interrupted commit from the staging folder (which still
    holds the rest of the files and the manifest), then replaces it as a whole. Rerunning any
    command into the same folder replaces the previous run completely: no file of an earlier run
    is left beside the new run's under the new manifest.

Locking and leftovers
    A run holds ``OUT/.swarm-env.lock`` (``fcntl.flock``, released by the kernel even on
    ``kill -9``) while it runs, so two runs never write into one folder at once: the second
    stops at once with a one-line error. Holding the lock, a run first cleans what interrupted
    runs left behind: staging folders (completed as above if they hold a manifest, removed if
    not) and the temporary files of single-file writes (``.NAME.XXXXXXXX.tmp``).
    ``prepare_out_dir`` (used by ``train``, whose folder fills as it trains) does the same
    checks and cleaning and keeps the folder locked for the rest of the process.

Failures while writing (a folder made read-only, a full disk) raise ``OutputError``, whose
one-line message says what ``OUT`` still holds and where this run's files were kept.
"""

from __future__ import annotations

import contextlib
import csv
import datetime
import hashlib
import json
import os
import re
import shutil
import stat
import tempfile
import uuid
from collections.abc import Iterable, Sequence
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - not on POSIX: no locking
    fcntl = None

__all__ = [
    "MANIFEST",
    "OutputError",
    "RunDir",
    "check_out_path",
    "prepare_out_dir",
    "prepare_out_file",
    "read_run",
    "release_out_dir",
    "write_bytes",
    "write_csv",
    "write_json",
    "write_png",
    "write_private",
    "write_text",
]

MANIFEST = "manifest.json"
MANIFEST_FORMAT = "swarm-env-run/1"
STAGING_PREFIX = ".swarm-env-run-"
LOCK_NAME = ".swarm-env.lock"
_REPLACES = ".replaces.json"
# What _atomic leaves behind if killed between mkstemp and os.replace: ".NAME.XXXXXXXX.tmp"
# (".NAME.XXXXXXXX.partial" for a private file: the training run that wrote it cleans those).
_TEMP_FILE = re.compile(r"^\..+\.[A-Za-z0-9_]{8}\.tmp$")
_WRITE_TEST = ".write-test-"


class OutputError(Exception):
    """Results could not be written; the message (one line) says what was kept and where."""


# --------------------------------------------------------------------------- single files


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic(path: Path, write, binary: bool = False, private: bool = False) -> Path:
    """``write(handle)`` into a fresh temporary file beside ``path`` (``mkstemp``: ``O_CREAT |
    O_EXCL``, so no planted name or link is ever opened or followed), then renamed over ``path``
    (a link there is replaced, not followed). ``private``: kept at mkstemp's 0600 and flushed
    to disk before the rename."""
    suffix = ".partial" if private else ".tmp"
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=suffix)
    try:
        if not private:
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        with os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="") as handle:
            write(handle)
            if private:
                handle.flush()
                os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def write_json(path: str | os.PathLike, data) -> Path:
    """Write ``data`` as indented JSON, atomically."""
    return _atomic(Path(path), lambda f: (json.dump(data, f, indent=2), f.write("\n")))


def write_csv(path: str | os.PathLike, header: Sequence[str], rows: Iterable[Sequence]) -> Path:
    """Write a CSV with ``header`` and ``rows``, atomically."""

    def write(handle):
        writer = csv.writer(handle)
        writer.writerow(header)
        writer.writerows(rows)

    return _atomic(Path(path), write)


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text``, atomically."""
    return _atomic(Path(path), lambda f: f.write(text))


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data``, atomically."""
    return _atomic(Path(path), lambda f: f.write(data), binary=True)


def write_private(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` atomically, readable by this user alone (0600) and flushed to disk before
    it takes the name: checkpoints and their signatures."""
    return _atomic(Path(path), lambda f: f.write(data), binary=True, private=True)


def write_png(path: str | os.PathLike, fig, dpi: int = 120) -> Path:
    """Save the matplotlib figure ``fig`` as a PNG, atomically."""
    return _atomic(Path(path), lambda f: fig.savefig(f, format="png", dpi=dpi), binary=True)


# --------------------------------------------------------------------------- folders


def check_out_path(path) -> Path:
    """``path`` as a Path; ValueError for an empty name (which would mean the current folder)."""
    if path is None or not str(os.fspath(path)).strip():
        raise ValueError("the output folder must be named (got an empty --out)")
    return Path(path)


def _why(err: OSError) -> str:
    return err.strerror or str(err)


def _make_dir(out: Path) -> None:
    try:
        if out.exists() and not out.is_dir():
            raise ValueError(f"cannot write to output folder {str(out)!r}: it is a file")
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=_WRITE_TEST):
            pass
    except OSError as err:
        raise ValueError(f"cannot write to output folder {str(out)!r}: {_why(err)}") from None


# Locks this process holds: folder (resolved) -> [file descriptor, holders, lock file path].
_HELD: dict[str, list] = {}


def _open_lock(out: Path) -> int:
    """The lock file's descriptor, never through a symlink and never truncating (ValueError)."""
    path = out / LOCK_NAME
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags, 0o666 & ~_umask())
    except OSError as err:
        if os.path.islink(path):
            raise ValueError(
                f"output folder {str(out)!r} holds {LOCK_NAME} as a symbolic link, which swarm-env "
                "never follows; remove it (a swarm-env run makes a plain file)"
            ) from None
        raise ValueError(f"cannot write to output folder {str(out)!r}: {_why(err)}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise ValueError(
            f"output folder {str(out)!r} holds {LOCK_NAME} but it is not a plain file; remove it"
        )
    return fd


def _same_file(fd: int, path: Path) -> bool:
    """Whether ``path`` is (still) the file open as ``fd``: not removed or replaced since."""
    try:
        here, there = os.fstat(fd), os.lstat(path)
    except OSError:
        return False
    return (here.st_dev, here.st_ino) == (there.st_dev, there.st_ino)


def _acquire(out: Path) -> str:
    key = str(out.resolve())
    if key in _HELD:
        _HELD[key][1] += 1
        return key
    path = out / LOCK_NAME
    for _ in range(100):
        fd = _open_lock(out)
        if fcntl is None:
            break
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip()
            os.close(fd)
            raise ValueError(
                f"output folder {str(out)!r} is in use by another swarm-env run"
                + (f" (process {holder})" if holder.isdigit() else "")
                + "; wait for it or choose another --out"
            ) from None
        # The run that held it removes the file before it lets go (``_release``): a lock taken
        # on a file no longer at ``path`` locks nothing; open the file there now and lock that.
        if _same_file(fd, path):
            break
        os.close(fd)
    else:  # pragma: no cover - a hundred runs ending one after another while this one starts
        raise ValueError(f"output folder {str(out)!r} is in use by other swarm-env runs; retry")
    # The holder's PID, for the message above: written over the first 16 bytes, never
    # truncating, and only into a file that is nothing but a lock (no other name, no content).
    info = os.fstat(fd)
    if info.st_nlink == 1 and info.st_size <= 16:
        with contextlib.suppress(OSError):
            os.pwrite(fd, str(os.getpid()).encode().ljust(16), 0)
    _HELD[key] = [fd, 1, str(path)]
    return key


def _release(key: str) -> None:
    entry = _HELD.get(key)
    if entry is None:
        return
    entry[1] -= 1
    if entry[1] == 0:
        del _HELD[key]
        fd, _, path = entry
        # Removed while still locked, and only if it is still our file: a run that opened it
        # before the removal finds, once it has the lock, that the name no longer leads to it,
        # and starts over (``_acquire``); so the folder is never held twice, and a finished
        # folder keeps no lock file.
        if _same_file(fd, Path(path)):
            with contextlib.suppress(OSError):
                os.unlink(path)
        os.close(fd)  # closing the descriptor releases the flock


def release_out_dir(path: str | os.PathLike) -> None:
    """Let go of the lock ``prepare_out_dir`` took on ``path`` (its lock file removed once the
    last holder in this process lets go); nothing if this process does not hold it."""
    with contextlib.suppress(OSError):
        _release(str(Path(path).resolve()))


def _safe_name(name) -> bool:
    """A plain file name inside the folder (no separators, not hidden, not the manifest)."""
    return (
        isinstance(name, str)
        and name not in ("", ".", "..", MANIFEST)
        and not name.startswith(".")
        and "/" not in name
        and "\\" not in name
        and "\0" not in name
    )


def _load_manifest(path: Path) -> dict | None:
    """The manifest at ``path`` if it is one of ours, else None (missing or unreadable)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        return None
    if not isinstance(data.get("files"), dict) or not isinstance(data.get("run_id"), str):
        return None
    return data


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError, AttributeError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _commit(out: Path, staging: Path, progress: list | None = None) -> None:
    """Move the finished run in ``staging`` into ``out`` (see the module docstring); idempotent.

    ``progress`` (a list) gets ``True`` appended once ``out`` has been changed.
    """
    new = _load_manifest(staging / MANIFEST)
    if new is None:
        raise ValueError(f"{staging} holds no manifest")
    try:
        replaces = json.loads((staging / _REPLACES).read_text())
    except (OSError, ValueError):
        replaces = []
    current = _load_manifest(out / MANIFEST)
    names = [n for n in new["files"] if _safe_name(n)]
    if current is not None and current["run_id"] == new["run_id"]:
        shutil.rmtree(staging, ignore_errors=True)  # committed before; only the folder is left
        return
    if (out / MANIFEST).exists():
        os.unlink(out / MANIFEST)
        if progress is not None:
            progress.append(True)
    for name in replaces if isinstance(replaces, list) else []:
        if _safe_name(name) and name not in new["files"]:
            target = out / name
            if target.is_symlink() or target.is_file():
                os.unlink(target)
    for name in names:
        source = staging / name
        if source.exists():
            os.replace(source, out / name)
            if progress is not None:
                progress.append(True)
    _fsync_dir(out)
    os.replace(staging / MANIFEST, out / MANIFEST)
    _fsync_dir(out)
    shutil.rmtree(staging, ignore_errors=True)


def _clean_leftovers(out: Path) -> None:
    """Complete or remove what interrupted runs left in ``out`` (the caller holds the lock)."""
    try:
        entries = list(out.iterdir())
    except OSError:
        return
    for entry in sorted(entries):
        name = entry.name
        if name.startswith(STAGING_PREFIX) and entry.is_dir() and not entry.is_symlink():
            if _load_manifest(entry / MANIFEST) is not None:
                _commit(out, entry)  # finished computing, cut short while moving in
            else:
                shutil.rmtree(entry, ignore_errors=True)
        elif (_TEMP_FILE.match(name) or name.startswith(_WRITE_TEST)) and entry.is_file():
            with contextlib.suppress(OSError):
                entry.unlink()


def prepare_out_dir(path: str | os.PathLike) -> Path:
    """Create ``path`` if needed, check that files can be written there, clean what interrupted
    runs left, and lock it for the rest of this process (ValueError if any of it fails)."""
    out = check_out_path(path)
    _make_dir(out)
    _acquire(out)  # held until the process ends
    try:
        _clean_leftovers(out)
    except OSError as err:
        raise ValueError(f"cannot write to output folder {str(out)!r}: {_why(err)}") from None
    return out


def prepare_out_file(path: str | os.PathLike) -> Path:
    """Check before any work that a single result file can be written at ``path``."""
    target = check_out_path(path)
    if target.is_dir() or str(os.fspath(path)).endswith(("/", os.sep)):
        raise ValueError(f"{str(path)!r} is a folder; name a file to write")
    _make_dir(target.parent)
    return target


class RunDir:
    """One run's output folder, written whole or not at all (see the module docstring).

    ::

        with RunDir("runs/x", command="swarm-env bellman ...", seed=1) as run:
            write_json(run.path / "bellman.json", result)   # into the staging folder
        # here runs/x holds exactly this run's files and its manifest.json

    ``path`` is the staging folder to write into; ``out`` the final folder. Leaving the block
    with an exception discards the staging folder and leaves ``out`` as it was; an ``OSError``
    raised inside becomes an ``OutputError`` saying so.
    """

    def __init__(self, out, command: str = "", seed=None, extra: dict | None = None):
        self.out = check_out_path(out)
        self.command = command
        self.seed = seed
        self.extra = dict(extra or {})
        self.run_id = uuid.uuid4().hex
        self.path: Path | None = None
        self.files: list[str] = []
        self.committed = False
        self._kept = False  # the staging folder holds a finished run that could not move in
        self._key: str | None = None
        self._started = ""

    # what the folder holds, for messages
    def previous(self) -> str:
        """A phrase naming what ``out`` holds now: its run (by command) or nothing."""
        current = _load_manifest(self.out / MANIFEST)
        if current is None:
            return "no earlier run"
        return f"its previous run ({current.get('command') or current['run_id']})"

    def open(self) -> RunDir:
        """Check and lock ``out``, clean leftovers, make the staging folder (ValueError)."""
        _make_dir(self.out)
        self._key = _acquire(self.out)
        try:
            _clean_leftovers(self.out)
            self.path = Path(tempfile.mkdtemp(dir=self.out, prefix=STAGING_PREFIX))
            os.chmod(self.path, 0o777 & ~_umask())
        except OSError as err:
            self.close()
            raise ValueError(
                f"cannot write to output folder {str(self.out)!r}: {_why(err)}"
            ) from None
        self._started = _now()
        return self

    def close(self) -> None:
        """Release ``out``. A staging folder whose commit never started is removed; one whose
        commit started (it holds the manifest) is left for the next run to complete."""
        started = self.path is not None and (self.path / MANIFEST).exists()
        if not (self.committed or self._kept or started):
            self.discard()
        if self._key is not None:
            _release(self._key)
            self._key = None

    def discard(self) -> None:
        """Remove the staging folder; ``out`` is left as it was."""
        if self.path is not None:
            shutil.rmtree(self.path, ignore_errors=True)

    def commit(self) -> list[str]:
        """Write the manifest and move this run's files into ``out``; the names of the files."""
        assert self.path is not None, "RunDir.commit before open"
        staging = self.path
        try:
            files = sorted(p.name for p in staging.iterdir() if p.is_file() and _safe_name(p.name))
            old = _load_manifest(self.out / MANIFEST)
            manifest = {
                "format": MANIFEST_FORMAT,
                "run_id": self.run_id,
                "command": self.command,
                "seed": self.seed,
                **self.extra,
                "started": self._started,
                "finished": _now(),
                "files": {name: _describe(staging / name) for name in files},
            }
            write_json(staging / _REPLACES, sorted(old["files"]) if old else [])
            write_json(staging / MANIFEST, manifest)
        except OSError as err:
            self.discard()
            raise OutputError(
                f"cannot write {_culprit(err)} in {self.out}: {_why(err)}; {self.out} still "
                f"holds {self.previous()}, unchanged; nothing of this run was kept"
            ) from None
        changed: list = []
        try:
            with _sigint_deferred():  # a Ctrl-C now lands once the files are in place
                _commit(self.out, staging, changed)
        except OSError as err:
            self._kept = True
            if changed:
                raise OutputError(
                    f"cannot move the results into {self.out}: {_why(err)}; it holds no complete "
                    f"run now; the rest of this run's files are in {staging}, and the next "
                    f"swarm-env run into {self.out} moves them in"
                ) from None
            raise OutputError(
                f"cannot move the results into {self.out}: {_why(err)}; it still holds "
                f"{self.previous()}, unchanged; this run's {len(files)} files are kept in "
                f"{staging}"
            ) from None
        self.files = files
        self.committed = True
        return files

    def __enter__(self) -> RunDir:
        return self if self.path is not None else self.open()

    def __exit__(self, kind, err, tb) -> bool:
        try:
            if kind is None:
                self.commit()
                return False
            self.discard()
            if isinstance(err, OSError):
                raise OutputError(
                    f"cannot write {_culprit(err)} in {self.out}: {_why(err)}; {self.out} still "
                    f"holds {self.previous()}, unchanged; nothing of this run was kept"
                ) from None
            return False
        finally:
            self.close()


@contextlib.contextmanager
def _sigint_deferred():
    """Hold a SIGINT that arrives inside the block until it ends (main thread only)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list = []
    previous = signal.signal(signal.SIGINT, lambda *_: caught.append(True))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if caught:
        raise KeyboardInterrupt


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _describe(path: Path) -> dict:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return {"bytes": path.stat().st_size, "sha256": digest.hexdigest()}


def _culprit(err: OSError) -> str:
    """The result file an OSError was about (its temporary name mapped back), or 'a file'."""
    name = Path(err.filename).name if err.filename else ""
    match = re.match(r"^\.(.+)\.[A-Za-z0-9_]{8}\.tmp$", name)
    name = match.group(1) if match else name
    return name if name and not name.startswith(STAGING_PREFIX) else "a file"


def read_run(path: str | os.PathLike) -> dict:
    """The manifest of the run in ``path``, after checking that every file it lists is there
    with its size and SHA-256; ValueError saying what is wrong otherwise (no complete run, a
    file missing or changed)."""
    out = Path(path)
    manifest = _load_manifest(out / MANIFEST)
    if manifest is None:
        raise ValueError(f"{out} holds no complete swarm-env run (no valid {MANIFEST})")
    for name, want in manifest["files"].items():
        if not _safe_name(name):
            raise ValueError(f"{out / MANIFEST} lists an invalid file name {name!r}")
        target = out / name
        if not target.is_file():
            raise ValueError(f"{target} is listed in {MANIFEST} but missing")
        if _describe(target) != want:
            raise ValueError(f"{target} is not the file {MANIFEST} describes (changed since)")
    return manifest
