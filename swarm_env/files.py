"""Reading and writing what a run or model folder holds: what each name really is, and never
more bytes than asked for.

A folder a user is handed (a model folder, a run to resume, a checkpoint, a config, a manifest)
is input from a stranger: any name in it may be a symbolic link, a FIFO, a device, a folder, or a
compressed member that inflates a thousandfold. Every reader and writer of such folders goes
through this module, under one rule each:

Files (``open_file``, ``read_bytes``)
    Opened with ``O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC``: a link is refused, not followed; a FIFO
    opens at once (and is then refused) instead of waiting for a writer forever; anything but a
    regular file is refused (``UnsafeFile``, a one-line ``ValueError`` naming what the name
    really is). Read with a byte bound: the size is checked before the read and again after it.

Folders (``Folder``)
    Opened once with ``O_DIRECTORY | O_NOFOLLOW`` and kept open; everything inside is created,
    read, listed, moved and removed relative to that descriptor (``dir_fd=``), so swapping the
    folder for a link after it was opened changes nothing: the writes still land in the folder
    that was checked. Names are listed with the dot-names (a folder that must be empty holds no
    hidden file either). ``Folder.via`` is a path that leads to that very folder
    (``/proc/self/fd/N`` on Linux) for code that only takes paths (Stable-Baselines3's
    TensorBoard writer, Ray's checkpoints).

Archives (``ZipReader``, ``npy_array``)
    A zip (a model, an npz, torch's ``policy.pth``) is read from bytes already read under a
    bound. Its central directory is bounded before it is parsed; only stored and deflate members
    are accepted (no bzip2, no LZMA, no encryption); each member is inflated in chunks of
    ``CHUNK`` bytes that count what it produced against its declared size, the per-member bound
    and the archive's total budget. A bomb is a one-line refusal at a few MB of memory.
    ``npy_array`` reads a ``.npy`` member's header and refuses an array whose shape claims other
    bytes than the member holds, or an object dtype, before any array is made.

Everything here is POSIX; on a system without ``O_NOFOLLOW`` or ``dir_fd`` support the folder
rules cannot hold and ``Folder`` says so when it opens.
"""

from __future__ import annotations

import contextlib
import errno
import io
import math
import os
import secrets
import stat
import struct
import sys
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

__all__ = [
    "CHUNK",
    "Folder",
    "Limits",
    "PickledArray",
    "UnsafeFile",
    "ZipReader",
    "describe",
    "npy_array",
    "open_file",
    "read_bytes",
]

CHUNK = 1 << 20
"""Bytes inflated (or read) per step: what one member costs in memory above its own size."""
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
_NONBLOCK = getattr(os, "O_NONBLOCK", 0)
_DIRECTORY = getattr(os, "O_DIRECTORY", 0)
_READ = os.O_RDONLY | _NOFOLLOW | _NONBLOCK | _CLOEXEC


class UnsafeFile(ValueError):
    """A name that is not what it must be (a link, a FIFO, a folder where a file was expected),
    or a file or member over its bound. The message is one line naming the path."""


class PickledArray(UnsafeFile):
    """An npy array of Python objects: reading it would unpickle (``npy_array`` refuses it)."""


def describe(mode: int) -> str:
    """What a ``st_mode`` is, in words: ``"a FIFO"``, ``"a symbolic link"``, ``"a folder"``..."""
    kinds = (
        (stat.S_ISREG, "a plain file"),
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISLNK, "a symbolic link"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISCHR, "a device"),
        (stat.S_ISBLK, "a device"),
    )
    return next((word for test, word in kinds if test(mode)), "not a plain file")


def _kind_of(name, dir_fd: int | None) -> str:
    try:
        return describe(os.lstat(name, dir_fd=dir_fd).st_mode)
    except OSError:
        return "gone"


def _refuse_kind(where: str, kind: str, wanted: str = "a plain file") -> UnsafeFile:
    if kind == "a symbolic link":
        return UnsafeFile(
            f"{where} is a symbolic link, which swarm-env never follows; remove it or name another"
        )
    return UnsafeFile(f"{where} is not {wanted}: it is {kind}; remove it or name another")


def _open_regular(path, flags: int, where: str, dir_fd: int | None, mode: int = 0o666) -> int:
    """``os.open(path, flags)`` (flags holding ``O_NOFOLLOW | O_NONBLOCK``), refused unless what
    opened is a regular file (``UnsafeFile`` naming what it is); other OSErrors pass through."""
    try:
        fd = os.open(path, flags, mode, dir_fd=dir_fd)
    except OSError as err:
        if err.errno in (errno.ELOOP, errno.EMLINK, errno.ENXIO, errno.EISDIR):
            raise _refuse_kind(where, _kind_of(path, dir_fd)) from None
        raise
    kind = os.fstat(fd).st_mode
    if not stat.S_ISREG(kind):
        os.close(fd)
        raise _refuse_kind(where, describe(kind))
    return fd


def open_file(path: str | os.PathLike, *, dir_fd: int | None = None, where: str = "") -> int:
    """A read-only descriptor of the regular file ``path`` (relative to ``dir_fd`` if given),
    never through a link and never waiting on a FIFO. ``UnsafeFile`` for a link, a FIFO, a
    folder or a device; ``FileNotFoundError`` (an ``OSError``) when nothing is there."""
    return _open_regular(path, _READ, where or str(path), dir_fd)


def _too_large(where: str, size: int | str, limit: int, what: str) -> UnsafeFile:
    size = f"{size:,} bytes" if isinstance(size, int) else size
    return UnsafeFile(
        f"{where} is {size}, over {limit:,} bytes, the bound for {what}; refused before reading it"
    )


def _read_fd(fd: int, limit: int, where: str, what: str) -> bytes:
    with os.fdopen(fd, "rb") as handle:
        size = os.fstat(handle.fileno()).st_size
        if size > limit:
            raise _too_large(where, size, limit, what)
        data = handle.read(limit + 1)
    if len(data) > limit:  # grew while read
        raise _too_large(where, "more", limit, what)
    return data


def read_bytes(
    path: str | os.PathLike, limit: int, *, what: str = "this file", dir_fd: int | None = None
) -> bytes:
    """The whole regular file ``path``, at most ``limit`` bytes (``UnsafeFile`` past it, before
    reading when its size says so); the kind rules of ``open_file``. ``what`` names the file in
    the refusal ("a config", "a model file")."""
    return _read_fd(open_file(path, dir_fd=dir_fd), limit, str(path), what)


# --------------------------------------------------------------------------- folders


class Folder:
    """A directory opened once (``O_DIRECTORY | O_NOFOLLOW``); names inside it are handled
    relative to its descriptor. Use as a context manager, or ``close()`` it.

    ::

        with Folder.open(out, create=True) as run:
            run.write("run.json", data)                 # atomic, never through a planted link
            with run.sub("checkpoints", create=True) as checkpoints:
                blob = checkpoints.read_bytes(name, 2**28, what="a checkpoint")

    ``path`` is the name it was opened by (for messages); the folder itself is the descriptor's.
    """

    def __init__(self, fd: int, path: Path):
        self.fd = fd
        self.path = path

    # opening
    @classmethod
    def open(
        cls,
        path: str | os.PathLike,
        *,
        create: bool = False,
        dir_fd: int | None = None,
        where: Path | None = None,
    ) -> Folder:
        """The folder ``path``: its last name opened without following a link (the folders
        above it are the caller's choice); ``create`` makes it (and, without ``dir_fd``, the
        folders above it) first; ``where`` is its name in messages (``path`` by default).
        ``UnsafeFile`` when the name is a link, a file, a FIFO...; ``FileNotFoundError`` when
        it is missing and not to be created."""
        path = Path(path)
        where = path if where is None else where
        if not (_NOFOLLOW and _DIRECTORY) or os.open not in os.supports_dir_fd:
            raise OSError("this system cannot open folders without following links")
        if create:
            if dir_fd is None and str(path.parent) not in ("", "."):
                path.parent.mkdir(parents=True, exist_ok=True)
            with contextlib.suppress(FileExistsError):
                os.mkdir(path, 0o777, dir_fd=dir_fd)
        try:
            fd = os.open(path, os.O_RDONLY | _DIRECTORY | _NOFOLLOW | _CLOEXEC, dir_fd=dir_fd)
        except OSError as err:
            if err.errno in (errno.ELOOP, errno.ENOTDIR, errno.EMLINK):
                raise _refuse_kind(str(where), _kind_of(path, dir_fd), "a folder") from None
            raise
        return cls(fd, where)

    def sub(self, name: str, *, create: bool = False) -> Folder:
        """The folder ``name`` inside this one, by the same rules (``create``: made if absent)."""
        _check_name(name)
        return Folder.open(name, create=create, dir_fd=self.fd, where=self.path / name)

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1

    def __enter__(self) -> Folder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        with contextlib.suppress(Exception):
            self.close()

    # looking
    @property
    def via(self) -> str:
        """A path leading to this very folder, whatever its name leads to now: for code that
        only takes paths. ``/proc/self/fd/N`` where the system has it, else ``path``."""
        proc = f"/proc/self/fd/{self.fd}"
        with contextlib.suppress(OSError):
            if os.path.samestat(os.stat(proc), os.fstat(self.fd)):
                return proc
        return str(self.path)

    def names(self) -> list[str]:
        """Every name inside, dot-names included, sorted."""
        return sorted(os.listdir(self.fd))

    def lstat(self, name: str) -> os.stat_result | None:
        """``lstat`` of ``name`` inside (a link is not followed); None when nothing is there."""
        try:
            return os.lstat(name, dir_fd=self.fd)
        except FileNotFoundError:
            return None

    def kind(self, name: str) -> str | None:
        """What ``name`` is (``describe``), or None when nothing is there."""
        info = self.lstat(name)
        return None if info is None else describe(info.st_mode)

    def is_file(self, name: str) -> bool:
        """Whether ``name`` is a regular file (a link to one is not)."""
        info = self.lstat(name)
        return info is not None and stat.S_ISREG(info.st_mode)

    def is_dir(self, name: str) -> bool:
        """Whether ``name`` is a folder (a link to one is not)."""
        info = self.lstat(name)
        return info is not None and stat.S_ISDIR(info.st_mode)

    # reading
    def open_file(self, name: str) -> int:
        """``open_file`` of ``name`` inside this folder."""
        _check_name(name)
        return open_file(name, dir_fd=self.fd, where=str(self.path / name))

    def read_bytes(self, name: str, limit: int, *, what: str = "this file") -> bytes:
        """``read_bytes`` of ``name`` inside this folder."""
        return _read_fd(self.open_file(name), limit, str(self.path / name), what)

    # writing
    def write(
        self,
        name: str,
        data: bytes | str | Callable[[IO[Any]], object],
        *,
        private: bool = False,
        text: bool | None = None,
    ) -> Path:
        """Write ``name`` atomically: into a fresh hidden name made here with ``O_CREAT |
        O_EXCL | O_NOFOLLOW`` (nothing planted is opened), renamed over ``name`` (a link there is
        replaced, not followed). ``data``: bytes, a str, or ``write(handle)`` (text mode when
        ``text``, default binary). ``private``: mode 0600 and flushed to disk before the rename.
        The path written, for messages."""
        _check_name(name)
        fd, tmp = self.fresh(name, ".partial" if private else ".tmp", private=private)
        try:
            as_text = isinstance(data, str) if text is None else text
            opened: IO[Any] = os.fdopen(fd, "w", newline="") if as_text else os.fdopen(fd, "wb")
            with opened as handle:  # text or binary, as ``data`` is
                if callable(data):
                    data(handle)
                else:
                    handle.write(data)
                if private:
                    handle.flush()
                    os.fsync(handle.fileno())
            os.replace(tmp, name, src_dir_fd=self.fd, dst_dir_fd=self.fd)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp, dir_fd=self.fd)
            raise
        return self.path / name

    def fresh(self, name: str, suffix: str, *, private: bool = False) -> tuple[int, str]:
        """A new hidden file ``.NAME.XXXXXXXX<suffix>`` here (``create``: nothing planted is
        opened) and its name: where an atomic write goes before it takes ``name``."""
        for _ in range(100):
            tmp = f".{name}.{secrets.token_hex(4)}{suffix}"
            try:
                return self.create(tmp, private=private), tmp
            except FileExistsError:
                continue
        raise FileExistsError(  # pragma: no cover - a hundred random names all taken
            errno.EEXIST, "no free temporary name", str(self.path / name)
        )

    def create(self, name: str, *, private: bool = False) -> int:
        """A descriptor of the new file ``name`` (``O_CREAT | O_EXCL | O_NOFOLLOW``: fails with
        ``FileExistsError`` if anything, a link included, is there)."""
        _check_name(name)
        flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW | _CLOEXEC
        return os.open(name, flags, 0o600 if private else 0o666, dir_fd=self.fd)

    def append(self, name: str) -> int:
        """A descriptor appending to the regular file ``name`` (created if absent); never
        through a link, never a FIFO (``UnsafeFile``)."""
        _check_name(name)
        flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT | _NOFOLLOW | _NONBLOCK | _CLOEXEC
        return _open_regular(name, flags, str(self.path / name), self.fd)

    def unlink(self, name: str, *, missing_ok: bool = True) -> None:
        """Remove the file or link ``name`` (never what a link leads to)."""
        _check_name(name)
        try:
            os.unlink(name, dir_fd=self.fd)
        except FileNotFoundError:
            if not missing_ok:
                raise

    def move(self, name: str, to: Folder, new_name: str | None = None) -> None:
        """Rename ``name`` into the folder ``to`` (``os.replace``, both relative to their
        descriptors)."""
        _check_name(name)
        _check_name(new_name or name)
        os.replace(name, new_name or name, src_dir_fd=self.fd, dst_dir_fd=to.fd)

    def remove(self, name: str) -> None:
        """Remove ``name`` whatever it is: a file or a link is unlinked, a folder removed with
        everything in it (``shutil.rmtree`` by descriptors, which follows no link)."""
        import shutil

        info = self.lstat(name)
        if info is None:
            return
        if not stat.S_ISDIR(info.st_mode):
            self.unlink(name)
        elif sys.version_info >= (3, 11):
            shutil.rmtree(name, dir_fd=self.fd)
        else:  # Python 3.10's rmtree takes no dir_fd: the same walk by descriptors
            with self.sub(name) as inside:
                for entry in inside.names():
                    inside.remove(entry)
            os.rmdir(name, dir_fd=self.fd)

    def fsync(self) -> None:
        """Flush the folder's entries (renames, removals) to disk, where the system allows."""
        with contextlib.suppress(OSError):
            os.fsync(self.fd)


def _check_name(name) -> None:
    if not isinstance(name, str) or name in ("", ".", "..") or "/" in name or "\0" in name:
        raise ValueError(f"{name!r} is not a plain name inside a folder")


# --------------------------------------------------------------------------- archives


@dataclass(frozen=True)
class Limits:
    """The bounds of an archive: members, bytes per member (inflated), bytes in all (inflated),
    and the size of its central directory (parsed before any member is looked at)."""

    members: int = 64
    member_bytes: int = 64 * 2**20
    total_bytes: int = 256 * 2**20
    directory_bytes: int = 2**20


_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflate"}
_OTHER_METHODS = {zipfile.ZIP_BZIP2: "bzip2", zipfile.ZIP_LZMA: "LZMA"}
_EOCD = b"PK\x05\x06"
_EOCD64_LOCATOR = b"PK\x06\x07"


def _directory_size(data: bytes) -> int:
    """The size of a zip's central directory from its end records, without parsing it
    (``zipfile.BadZipFile`` when there is no end record)."""
    start = data.rfind(_EOCD, max(0, len(data) - 22 - 0xFFFF))
    if start < 0 or len(data) - start < 22:
        raise zipfile.BadZipFile("no end of central directory record")
    entries, size = struct.unpack_from("<HI", data, start + 10)
    locator = start - 20
    if (entries == 0xFFFF or size == 0xFFFFFFFF) and locator >= 0:
        if data[locator : locator + 4] == _EOCD64_LOCATOR:
            (offset,) = struct.unpack_from("<Q", data, locator + 8)
            if offset + 56 <= len(data) and data[offset : offset + 4] == b"PK\x06\x06":
                (size,) = struct.unpack_from("<Q", data, offset + 40)
    return size


class ZipReader:
    """The members of a zip held in memory (``data``: bytes read under a bound), read with
    bounded output. Opening checks the directory: its size, the number of members, each
    member's method (stored or deflate), encryption and declared size, the declared total.
    ``read`` inflates one member in ``CHUNK`` steps, counting every byte produced against its
    declared size and the budget left of ``limits.total_bytes``. Refusals are ``UnsafeFile``
    naming ``where``; a zip that is merely broken raises ``zipfile.BadZipFile``."""

    def __init__(self, data: bytes, where: str, limits: Limits = Limits()):
        self.where, self.limits = where, limits
        directory = _directory_size(data)
        if directory > limits.directory_bytes:
            raise UnsafeFile(
                f"{where}: its zip directory is {directory:,} bytes, over the bound of "
                f"{limits.directory_bytes:,}; refused before reading it"
            )
        self.archive = zipfile.ZipFile(io.BytesIO(data))
        infos = self.archive.infolist()
        if len(infos) > limits.members:
            raise UnsafeFile(
                f"{where} has {len(infos)} members, more than it may hold ({limits.members})"
            )
        total = 0
        for info in infos:
            if info.compress_type not in _METHODS:
                raise UnsafeFile(
                    f"{where}: member {info.filename!r} is compressed with "
                    f"{_OTHER_METHODS.get(info.compress_type, f'method {info.compress_type}')}; "
                    "only stored and deflate members are read"
                )
            if info.flag_bits & 0x1:
                raise UnsafeFile(f"{where}: member {info.filename!r} is encrypted")
            if info.file_size > limits.member_bytes:
                raise UnsafeFile(
                    f"{where}: member {info.filename!r} unpacks to {info.file_size:,} bytes, "
                    f"over the bound of {limits.member_bytes:,} per member; refused before "
                    "reading it"
                )
            total += info.file_size
        if total > limits.total_bytes:
            raise UnsafeFile(
                f"{where}: its members unpack to {total:,} bytes, over the bound of "
                f"{limits.total_bytes:,} in all; refused before reading them"
            )
        self.budget = limits.total_bytes

    def names(self) -> list[str]:
        """The members' names, in the directory's order."""
        return self.archive.namelist()

    def __contains__(self, name: str) -> bool:
        return name in self.archive.NameToInfo

    def chunks(self, name: str) -> Iterator[bytes]:
        """The member ``name`` inflated ``CHUNK`` bytes at a time (``KeyError`` when absent);
        the bounds counted as the bytes come."""
        info = self.archive.getinfo(name)
        bound = min(info.file_size, self.limits.member_bytes, self.budget)
        produced = 0
        with self.archive.open(info) as member:
            while True:
                block = member.read(CHUNK)
                if not block:
                    break
                produced += len(block)
                if produced > bound:  # zipfile stops at the declared size; this is the belt
                    raise UnsafeFile(f"{self.where}: member {name!r} unpacks past its bound")
                self.budget -= len(block)
                yield block

    def read(self, name: str) -> bytes:
        """The whole member ``name`` (``KeyError`` when absent), bounded as ``chunks``."""
        return b"".join(self.chunks(name))

    def close(self) -> None:
        self.archive.close()

    def __enter__(self) -> ZipReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def npy_array(data: bytes, where: str) -> np.ndarray:
    """The array of a ``.npy`` file's bytes (a member of an npz), read-only; ``where`` names it
    in refusals (``"x.npz: array 'w.npy'"``). ``UnsafeFile`` when its header is not npy 1.0 or
    2.0, its dtype holds objects (``PickledArray``: reading those would unpickle), or its shape
    claims other bytes than follow the header; nothing is allocated before these checks."""
    fmt = np.lib.format
    handle = io.BytesIO(data)
    readers = {(1, 0): fmt.read_array_header_1_0, (2, 0): fmt.read_array_header_2_0}
    try:
        version = fmt.read_magic(handle)
        header = readers[version](handle) if version in readers else None
    except (ValueError, EOFError) as err:
        reason = " ".join(str(err).split())
        raise UnsafeFile(f"{where} has no readable npy header ({reason})") from None
    if header is None:
        raise UnsafeFile(f"{where} is npy version {version}, which is not read")
    shape, fortran, dtype = header
    if dtype.hasobject:
        raise PickledArray(
            f"{where} holds Python objects, which cannot be read without unpickling them "
            "(numpy's allow_pickle); refused"
        )
    count = math.prod(shape)
    claimed, held = count * dtype.itemsize, len(data) - handle.tell()
    if claimed != held:
        raise UnsafeFile(f"{where} claims {claimed:,} bytes (shape {shape}) but holds {held:,}")
    array = np.frombuffer(data, dtype=dtype, count=count, offset=handle.tell())
    return array.reshape(shape, order="F" if fortran else "C")
