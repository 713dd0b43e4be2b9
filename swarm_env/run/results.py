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

What the names are (``swarm_env.files``)
    ``OUT`` is opened once as a folder (``Folder``: its own name must not be a symbolic link;
    the folders above it are followed as the path says), and the lock, the leftovers, the
    manifests and the staging folder are handled relative to that descriptor. The staging
    folder is opened once too, and ``RunDir.path`` is ``Folder.via`` (``/proc/self/fd/N``): a
    path that leads to that very folder whatever its name leads to later, so a staging folder
    swapped for a link while the run computes receives every file and the link nothing. Every
    read (a manifest, ``.replaces.json``, a file hashed) opens without following a link and
    without waiting on a FIFO, under a byte bound: a manifest that is a FIFO, a link or too large
    is not one of ours (``read_run`` says what it is, in one line). ``_atomic`` opens the folder
    of the file once and writes and renames relative to it; below a ``via`` path no link is
    followed at all.

Failures while writing (a folder made read-only, a full disk) raise ``OutputError``, whose
one-line message says what ``OUT`` still holds and where this run's files were kept.
"""

from __future__ import annotations

import contextlib
import csv
import datetime
import errno
import hashlib
import importlib
import json
import os
import platform
import re
import secrets
import stat
import tempfile
import uuid
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from swarm_env.files import Folder, UnsafeFile, describe

fcntl: Any
try:
    import fcntl
except ImportError:  # pragma: no cover - not on POSIX: no locking
    fcntl = None

__all__ = [
    "MANIFEST",
    "OutputError",
    "RunDir",
    "check_out_path",
    "machine",
    "out_folder",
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
MAX_MANIFEST_BYTES = 4 * 2**20
"""The most a ``manifest.json`` or ``.replaces.json`` may weigh (a run's lists a few dozen
files in a few KB); one larger is not one of ours."""
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)


class OutputError(Exception):
    """Results could not be written; the message (one line) says what was kept and where."""


# --------------------------------------------------------------------------- single files


_PROC_FD = ("/", "proc", "self", "fd")


def _folder_of(path: Path) -> Folder:
    """The folder the file ``path`` goes into, opened once. Below a ``Folder.via`` path
    (``/proc/self/fd/N/...``): that very folder, the descriptor's, and no link followed in the
    names after it (``UnsafeFile``); otherwise the folder the path leads to (links in a path a
    user typed are theirs to follow)."""
    parent = path.parent
    parts = parent.parts
    if parts[:4] == _PROC_FD and len(parts) > 4 and parts[4].isdigit():
        fd = os.dup(int(parts[4]))
        if not stat.S_ISDIR(os.fstat(fd).st_mode):
            os.close(fd)
            raise NotADirectoryError(20, os.strerror(20), str(parent))
        folder = Folder(fd, parent)
        for name in parts[5:]:
            try:
                inner = folder.sub(name)
            finally:
                folder.close()
            folder = inner
        return folder
    fd = os.open(parent, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0) | _CLOEXEC)
    return Folder(fd, parent)


def _inside(folder: Folder, name: str) -> str:
    """A path to ``name`` in ``folder`` through its descriptor (``Folder.via``): for
    ``os.replace`` and ``os.unlink``, which never follow the last name."""
    return os.path.join(folder.via, name)


def _atomic(path: Path, write, binary: bool = False, private: bool = False) -> Path:
    """``write(handle)`` into a fresh temporary file beside ``path`` (``O_CREAT | O_EXCL |
    O_NOFOLLOW`` in the folder opened once, ``_folder_of``: no planted name or link is ever
    opened or followed), then renamed over ``path`` in that same folder (a link there is
    replaced, not followed). ``private``: mode 0600 and flushed to disk before the rename."""
    path = Path(path)
    suffix = ".partial" if private else ".tmp"
    with _folder_of(path) as folder:
        fd, tmp = folder.fresh(path.name, suffix, private=private)
        try:
            with os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="") as handle:
                write(handle)
                if private:
                    handle.flush()
                    os.fsync(handle.fileno())
            os.replace(_inside(folder, tmp), _inside(folder, path.name))
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp, dir_fd=folder.fd)
            raise
    return path


def write_json(path: str | os.PathLike, data) -> Path:
    """Write ``data`` as indented JSON, atomically."""

    def write(handle) -> None:
        json.dump(data, handle, indent=2)
        handle.write("\n")

    return _atomic(Path(path), write)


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
    """Create ``out`` (a single result file's folder, links in its path followed) and check
    that files can be written there (ValueError)."""
    try:
        if out.exists() and not out.is_dir():
            raise ValueError(f"cannot write to output folder {str(out)!r}: it is a file")
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=_WRITE_TEST):
            pass
    except OSError as err:
        raise ValueError(f"cannot write to output folder {str(out)!r}: {_why(err)}") from None


def _open_out(out: Path) -> Folder:
    """The run folder ``out``, created if needed and opened once (``Folder``: its own name not
    followed if it is a link), after checking that files can be made in it (ValueError)."""
    try:
        folder = Folder.open(out, create=True)
    except UnsafeFile:
        try:
            info = os.lstat(out)
        except OSError:
            info = None
        kind = describe(info.st_mode) if info is not None else "gone"
        if kind == "a symbolic link":
            target = ""
            with contextlib.suppress(OSError):
                target = f" (to {os.readlink(out)!r})"
            raise ValueError(
                f"output folder {str(out)!r} is a symbolic link{target}, which swarm-env never "
                "follows for a run folder; name the folder itself"
            ) from None
        kind = "a file" if kind == "a plain file" else kind
        raise ValueError(f"cannot write to output folder {str(out)!r}: it is {kind}") from None
    except OSError as err:
        raise ValueError(f"cannot write to output folder {str(out)!r}: {_why(err)}") from None
    try:
        fd, name = folder.fresh(_WRITE_TEST.strip("."), "", private=True)
        os.close(fd)
        os.unlink(name, dir_fd=folder.fd)
    except OSError as err:
        folder.close()
        raise ValueError(f"cannot write to output folder {str(out)!r}: {_why(err)}") from None
    return folder


# Locks this process holds: folder (resolved) -> [lock file descriptor, holders, the Folder].
_HELD: dict[str, list] = {}


def _open_lock(out: Path, folder: Folder) -> int:
    """The lock file's descriptor, never through a symlink and never truncating (ValueError)."""
    flags = os.O_RDWR | os.O_CREAT | _NOFOLLOW | _CLOEXEC | getattr(os, "O_NONBLOCK", 0)
    try:
        fd = os.open(LOCK_NAME, flags, 0o666, dir_fd=folder.fd)
    except OSError as err:
        if folder.kind(LOCK_NAME) == "a symbolic link":
            raise ValueError(
                f"output folder {str(out)!r} holds {LOCK_NAME} as a symbolic link, which swarm-env "
                "never follows; remove it (a swarm-env run makes a plain file)"
            ) from None
        if folder.kind(LOCK_NAME) not in (None, "a plain file"):
            raise ValueError(
                f"output folder {str(out)!r} holds {LOCK_NAME} but it is "
                f"{folder.kind(LOCK_NAME)}, not a plain file; remove it"
            ) from None
        raise ValueError(f"cannot write to output folder {str(out)!r}: {_why(err)}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise ValueError(
            f"output folder {str(out)!r} holds {LOCK_NAME} but it is not a plain file; remove it"
        )
    return fd


def _same_file(fd: int, folder: Folder, name: str = LOCK_NAME) -> bool:
    """Whether ``name`` in ``folder`` is (still) the file open as ``fd``: not removed or
    replaced since."""
    try:
        here, there = os.fstat(fd), os.lstat(name, dir_fd=folder.fd)
    except OSError:
        return False
    return (here.st_dev, here.st_ino) == (there.st_dev, there.st_ino)


def _acquire(out: Path) -> tuple[str, Folder]:
    """Lock the run folder ``out`` for this process (opened once, ``_open_out``; a second
    holder in this process shares the lock and the folder): its key and its ``Folder``."""
    key = str(out.resolve())
    if key in _HELD:
        held = _HELD[key]
        try:
            same = os.path.samestat(os.stat(out), os.fstat(held[2].fd))
        except OSError:
            same = False
        if not same:
            raise ValueError(
                f"output folder {str(out)!r} is not the folder this run opened (moved or replaced "
                "since); choose another --out"
            )
        held[1] += 1
        return key, held[2]
    folder = _open_out(out)
    try:
        for _ in range(100):
            fd = _open_lock(out, folder)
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
            # The run that held it removes the file before it lets go (``_release``): a lock
            # taken on a file no longer there locks nothing; open the file there now and lock it.
            if _same_file(fd, folder):
                break
            os.close(fd)
        else:  # pragma: no cover - a hundred runs ending one after another while this one starts
            raise ValueError(f"output folder {str(out)!r} is in use by other swarm-env runs; retry")
    except BaseException:
        folder.close()
        raise
    # The holder's PID, for the message above: written over the first 16 bytes, never
    # truncating, and only into a file that is nothing but a lock (no other name, no content).
    info = os.fstat(fd)
    if info.st_nlink == 1 and info.st_size <= 16:
        with contextlib.suppress(OSError):
            os.pwrite(fd, str(os.getpid()).encode().ljust(16), 0)
    _HELD[key] = [fd, 1, folder]
    return key, folder


def _release(key: str) -> None:
    entry = _HELD.get(key)
    if entry is None:
        return
    entry[1] -= 1
    if entry[1] == 0:
        del _HELD[key]
        fd, _, folder = entry
        # Removed while still locked, and only if it is still our file: a run that opened it
        # before the removal finds, once it has the lock, that the name no longer leads to it,
        # and starts over (``_acquire``); so the folder is never held twice, and a finished
        # folder keeps no lock file.
        if _same_file(fd, folder):
            with contextlib.suppress(OSError):
                os.unlink(LOCK_NAME, dir_fd=folder.fd)
        os.close(fd)  # closing the descriptor releases the flock
        folder.close()


def release_out_dir(path: str | os.PathLike) -> None:
    """Let go of the lock ``prepare_out_dir`` took on ``path`` (its lock file removed once the
    last holder in this process lets go); nothing if this process does not hold it."""
    with contextlib.suppress(OSError):
        _release(str(Path(path).resolve()))


def out_folder(path: str | os.PathLike) -> Folder:
    """The run folder ``path`` as this process opened it when it locked it (``prepare_out_dir``):
    a ``Folder`` to read and write inside, whatever its name leads to since. Valid until the
    last ``release_out_dir``; ValueError when this process does not hold ``path``."""
    entry = _HELD.get(str(Path(path).resolve()))
    if entry is None:
        raise ValueError(f"output folder {str(path)!r} is not locked by this process")
    return entry[2]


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


def _read_json(folder: Folder, name: str):
    """The JSON at ``name`` in ``folder``; None when it is missing, not a plain file (a link, a
    FIFO: never followed, never waited on), over ``MAX_MANIFEST_BYTES`` or not JSON."""
    try:
        return json.loads(folder.read_bytes(name, MAX_MANIFEST_BYTES, what="a manifest"))
    except (OSError, ValueError):
        return None


def _valid_manifest(data) -> bool:
    return (
        isinstance(data, dict)
        and data.get("format") == MANIFEST_FORMAT
        and isinstance(data.get("files"), dict)
        and isinstance(data.get("run_id"), str)
    )


def _load_manifest(folder: Folder) -> dict | None:
    """The manifest in ``folder`` if it is one of ours, else None (missing, unreadable, not a
    plain file, too large)."""
    data = _read_json(folder, MANIFEST)
    return data if _valid_manifest(data) else None


def _remove_staging(out: Folder, staging: Folder) -> None:
    """Empty the staging folder (by its descriptor, wherever it is now) and remove its name from
    ``out`` if that name still is this folder (a link put in its place is left alone)."""
    with contextlib.suppress(OSError):
        for name in staging.names():
            with contextlib.suppress(OSError):
                staging.remove(name)
    name = staging.path.name
    info = out.lstat(name)
    with contextlib.suppress(OSError):
        if info is not None and os.path.samestat(info, os.fstat(staging.fd)):
            out.remove(name)


def _check_same_folder(out: Path, folder: Folder) -> None:
    """OSError unless the path ``out`` still leads to the folder opened as ``folder``: the final
    moves go by the path, and must reach the folder every check was made in."""
    try:
        same = os.path.samestat(os.stat(out), os.fstat(folder.fd))
    except OSError:
        same = False
    if not same:
        raise OSError(errno.ESTALE, "the folder was moved or replaced during the run", str(out))


def _commit(out: Path, folder: Folder, staging: Folder, progress: list | None = None) -> None:
    """Move the finished run in ``staging`` into ``out`` (see the module docstring); idempotent.
    ``folder`` is ``out`` opened (the checks and removals are made relative to it); the moves go
    from the staging folder's descriptor to ``out / NAME``.

    ``progress`` (a list) gets ``True`` appended once ``out`` has been changed.
    """
    new = _load_manifest(staging)
    if new is None:
        raise ValueError(f"{staging.path} holds no manifest")
    replaces = _read_json(staging, _REPLACES)
    current = _load_manifest(folder)
    names = [n for n in new["files"] if _safe_name(n)]
    if current is not None and current["run_id"] == new["run_id"]:
        _remove_staging(folder, staging)  # committed before; only the folder is left
        return
    _check_same_folder(out, folder)
    if folder.lstat(MANIFEST) is not None:
        os.unlink(out / MANIFEST)
        if progress is not None:
            progress.append(True)
    for name in replaces if isinstance(replaces, list) else []:
        if _safe_name(name) and name not in new["files"]:
            info = folder.lstat(name)
            if info is not None and (stat.S_ISLNK(info.st_mode) or stat.S_ISREG(info.st_mode)):
                os.unlink(out / name)
    for name in names:
        if staging.is_file(name):
            os.replace(_inside(staging, name), out / name)
            if progress is not None:
                progress.append(True)
    folder.fsync()
    os.replace(_inside(staging, MANIFEST), out / MANIFEST)
    folder.fsync()
    _remove_staging(folder, staging)


def _clean_leftovers(folder: Folder, out: Path) -> None:
    """Complete or remove what interrupted runs left in ``out`` (opened as ``folder``; the
    caller holds the lock). Staging folders are opened without following a link (a link with
    their name is left alone), their manifests read without waiting on a FIFO."""
    try:
        names = folder.names()
    except OSError:
        return
    for name in names:
        info = folder.lstat(name)
        if info is None:
            continue
        if name.startswith(STAGING_PREFIX) and stat.S_ISDIR(info.st_mode):
            try:
                staging = folder.sub(name)
            except (OSError, ValueError):
                continue  # replaced meanwhile
            with staging:
                if _load_manifest(staging) is not None:
                    _commit(out, folder, staging)  # finished computing, cut short while moving in
                else:
                    _remove_staging(folder, staging)
        elif (_TEMP_FILE.match(name) or name.startswith(_WRITE_TEST)) and (
            stat.S_ISREG(info.st_mode) or stat.S_ISLNK(info.st_mode)
        ):
            with contextlib.suppress(OSError):
                folder.unlink(name)


def prepare_out_dir(path: str | os.PathLike) -> Path:
    """Create ``path`` if needed, check that files can be written there, clean what interrupted
    runs left, and lock it for the rest of this process (ValueError if any of it fails). The
    folder is opened once (``out_folder`` gives it): its own name must not be a link."""
    out = check_out_path(path)
    key, folder = _acquire(out)  # held until the process ends
    try:
        _clean_leftovers(folder, out)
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

    ``path`` is the staging folder to write into, as a path through its descriptor
    (``folder.via``: it leads to the folder made for this run whatever its name leads to since);
    ``staging`` its name (for messages); ``folder`` the staging ``Folder``; ``out`` the final
    folder. Leaving the block with an exception discards the staging folder and leaves ``out``
    as it was; an ``OSError`` raised inside becomes an ``OutputError`` saying so.
    """

    def __init__(self, out, command: str = "", seed=None, extra: dict | None = None):
        self.out = check_out_path(out)
        self.command = command
        self.seed = seed
        self.extra = dict(extra or {})
        self.run_id = uuid.uuid4().hex
        self.path: Path | None = None
        self.staging: Path | None = None
        self.folder: Folder | None = None
        self.files: list[str] = []
        self.committed = False
        self._kept = False  # the staging folder holds a finished run that could not move in
        self._key: str | None = None
        self._out: Folder | None = None
        self._started = ""

    # what the folder holds, for messages
    def previous(self) -> str:
        """A phrase naming what ``out`` holds now: its run (by command) or nothing."""
        current = None
        if self._out is not None:
            current = _load_manifest(self._out)
        else:
            with contextlib.suppress(OSError, ValueError), Folder.open(self.out) as folder:
                current = _load_manifest(folder)
        if current is None:
            return "no earlier run"
        return f"its previous run ({current.get('command') or current['run_id']})"

    def open(self) -> RunDir:
        """Check and lock ``out``, clean leftovers, make the staging folder (ValueError)."""
        self._key, self._out = _acquire(self.out)
        try:
            _clean_leftovers(self._out, self.out)
            for _ in range(100):
                name = STAGING_PREFIX + secrets.token_hex(4)
                try:
                    os.mkdir(name, 0o777, dir_fd=self._out.fd)
                    break
                except FileExistsError:
                    continue
            self.folder = self._out.sub(name)
            self.staging = self.out / name
            self.path = Path(self.folder.via)
        except (OSError, UnsafeFile) as err:
            self.close()
            why = _why(err) if isinstance(err, OSError) else str(err)
            raise ValueError(f"cannot write to output folder {str(self.out)!r}: {why}") from None
        self._started = _now()
        return self

    def close(self) -> None:
        """Release ``out``. A staging folder whose commit never started is removed; one whose
        commit started (it holds the manifest) is left for the next run to complete."""
        started = self.folder is not None and self.folder.lstat(MANIFEST) is not None
        if not (self.committed or self._kept or started):
            self.discard()
        if self.folder is not None:
            self.folder.close()
            self.folder = None
            self.path = self.staging  # the descriptor is gone: its number may be reused
        if self._key is not None:
            _release(self._key)
            self._key = None
            self._out = None

    def discard(self) -> None:
        """Remove the staging folder; ``out`` is left as it was."""
        if self.folder is not None and self._out is not None:
            _remove_staging(self._out, self.folder)

    def wrote(self) -> str:
        """The line a command prints once the run is in ``out``: the folder and its files."""
        return f"wrote {self.out}: {', '.join(self.files)} and manifest.json"

    def commit(self) -> list[str]:
        """Write the manifest and move this run's files into ``out``; the names of the files."""
        assert self.folder is not None and self._out is not None, "RunDir.commit before open"
        staging, folder = self.staging, self.folder
        try:
            files = sorted(n for n in folder.names() if _safe_name(n) and folder.is_file(n))
            old = _load_manifest(self._out)
            manifest = {
                "format": MANIFEST_FORMAT,
                "run_id": self.run_id,
                "command": self.command,
                "seed": self.seed,
                **self.extra,
                "machine": machine(),
                "started": self._started,
                "finished": _now(),
                "files": {name: _describe(folder, name) for name in files},
            }
            path = Path(folder.via)
            write_json(path / _REPLACES, sorted(old["files"]) if old else [])
            write_json(path / MANIFEST, manifest)
        except (OSError, UnsafeFile) as err:
            self.discard()
            why = _why(err) if isinstance(err, OSError) else str(err)
            culprit = _culprit(err) if isinstance(err, OSError) else "a file"
            raise OutputError(
                f"cannot write {culprit} in {self.out}: {why}; {self.out} still "
                f"holds {self.previous()}, unchanged; nothing of this run was kept"
            ) from None
        changed: list = []
        try:
            with _sigint_deferred():  # a Ctrl-C now lands once the files are in place
                _commit(self.out, self._out, folder, changed)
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
        return self if self.folder is not None else self.open()

    def __exit__(self, kind, err, tb) -> None:
        try:
            if kind is None:
                self.commit()
                return
            self.discard()
            if isinstance(err, OSError):
                raise OutputError(
                    f"cannot write {_culprit(err)} in {self.out}: {_why(err)}; {self.out} still "
                    f"holds {self.previous()}, unchanged; nothing of this run was kept"
                ) from None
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


SIMD_FEATURES = ("SSE42", "AVX", "AVX2", "FMA3", "AVX512F", "AVX512_SKX", "ASIMD", "SVE")
"""The SIMD extensions a manifest names, where numpy's dispatch finds them on the CPU."""


def machine() -> dict[str, Any]:
    """The machine a run ran on, as its manifest records it (``"machine"``): what a figure
    measured there depends on.

    Returns:
        ``{"cpus", "usable_cpus", "cpu", "simd", "system"}``: the logical CPUs, those this
        process may use, the processor's model name (``/proc/cpuinfo``'s, else the platform's),
        the SIMD extensions of ``SIMD_FEATURES`` it has, and the operating system.
    """
    features: dict = {}
    for module in ("numpy._core._multiarray_umath", "numpy.core._multiarray_umath"):  # 2.x, 1.x
        with contextlib.suppress(ImportError):
            features = getattr(importlib.import_module(module), "__cpu_features__", {})
            break
    model = platform.processor() or platform.machine()
    with contextlib.suppress(OSError, UnicodeDecodeError):
        with open("/proc/cpuinfo", "rb") as info:  # the system's, not a stranger's file
            for line in info.read(1 << 16).decode("utf-8").splitlines():
                if line.startswith("model name"):
                    model = line.partition(":")[2].strip()
                    break
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {
        "cpus": os.cpu_count(),
        "usable_cpus": usable,
        "cpu": model,
        "simd": [name for name in SIMD_FEATURES if features.get(name)],
        "system": f"{platform.system()} {platform.release()}",
    }


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def _describe(folder: Folder, name: str) -> dict:
    """Size and SHA-256 of the plain file ``name`` in ``folder`` (read by its descriptor, never
    through a link or from a FIFO: ``UnsafeFile``)."""
    digest, size = hashlib.sha256(), 0
    with os.fdopen(folder.open_file(name), "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
            size += len(block)
    return {"bytes": size, "sha256": digest.hexdigest()}


def _culprit(err: OSError) -> str:
    """The result file an OSError was about (its temporary name mapped back), or 'a file'."""
    name = Path(err.filename).name if err.filename else ""
    if name.isdigit() and str(err.filename).startswith("/proc/"):
        return "a file"  # a folder's descriptor path (Folder.via), not a file of the run
    match = re.match(r"^\.(.+)\.[A-Za-z0-9_]{8}\.(tmp|partial)$", name)
    name = match.group(1) if match else name
    return name if name and not name.startswith(STAGING_PREFIX) else "a file"


def read_run(path: str | os.PathLike) -> dict:
    """The manifest of the run in ``path``, after checking that every file it lists is there
    with its size and SHA-256; ValueError saying what is wrong otherwise (no complete run, a
    file missing or changed, a name that is a link or a FIFO: one line, never waiting)."""
    out = Path(path)
    none = f"{out} holds no complete swarm-env run (no valid {MANIFEST})"
    try:
        folder = Folder.open(out)
    except UnsafeFile:
        raise
    except OSError:
        raise ValueError(none) from None
    with folder:
        try:
            data = json.loads(folder.read_bytes(MANIFEST, MAX_MANIFEST_BYTES, what="a manifest"))
        except UnsafeFile:
            raise
        except (OSError, ValueError):
            data = None
        if not _valid_manifest(data):
            raise ValueError(none)
        for name, want in data["files"].items():
            if not _safe_name(name):
                raise ValueError(f"{out / MANIFEST} lists an invalid file name {name!r}")
            target = out / name
            info = folder.lstat(name)
            if info is None:
                raise ValueError(f"{target} is listed in {MANIFEST} but missing")
            if not stat.S_ISREG(info.st_mode):
                raise ValueError(
                    f"{target} is {describe(info.st_mode)}, not the file {MANIFEST} describes"
                )
            if not isinstance(want, dict) or info.st_size != want.get("bytes"):
                raise ValueError(f"{target} is not the file {MANIFEST} describes (changed since)")
            if _describe(folder, name) != want:
                raise ValueError(f"{target} is not the file {MANIFEST} describes (changed since)")
    return data
