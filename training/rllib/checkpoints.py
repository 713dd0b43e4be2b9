"""An RLlib run's checkpoints: saved with a signed manifest, found, and copied for a resume.

RLlib's checkpoints are folders that hold pickles, so ``--resume`` trusts one only when the
manifest of its files' SHA-256 (``MANIFEST``) carries this user's signature
(``training.policy.signing``) and every file matches it; the folder is copied privately first,
never through a link, within ``MAX_CHECKPOINT_BYTES`` and ``MAX_CHECKPOINT_FILES``, and the copy
is what RLlib restores from (``private_checkpoint``).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
import stat
from pathlib import Path
from typing import Any

from swarm_env.files import Folder, UnsafeFile, describe
from training.policy import signing

__all__ = [
    "MANIFEST",
    "META_FILE",
    "check_rllib_resumable",
    "find_rllib_checkpoint",
    "private_checkpoint",
    "save_checkpoint",
]

META_FILE = "swarm_env.json"
MANIFEST = "swarm_env_manifest.json"
MAX_CHECKPOINT_BYTES = 256 * 2**20
"""The most a checkpoint folder may weigh in all to be copied for a resume: one of the shipped
``sparse-n10`` setting (a 64-64 MLP) weighs about 270 KB in 36 files and folders; the bound
leaves room for modules of tens of millions of weights (with their optimiser state)."""
MAX_CHECKPOINT_FILES = 10_000
"""The most names (files and folders) a checkpoint folder may hold to be copied (36 in one of
the shipped settings)."""


def _hashes(path: Path) -> dict[str, str]:
    out = {}
    for f in sorted(p for p in path.rglob("*") if p.is_file()):
        rel = f.relative_to(path).as_posix()
        if rel in (MANIFEST, signing.signature_path(Path(MANIFEST)).name):
            continue
        h = hashlib.sha256()
        with f.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        out[rel] = h.hexdigest()
    return out


def _copy_tree(
    source: Folder, target: Folder, where: Path, budget: list, private: bool = True
) -> None:
    """Copy everything in ``source`` into the empty ``target`` by descriptors: every name read
    without following a link or waiting on a FIFO (``UnsafeFile`` for a link, a FIFO, a
    device: no checkpoint holds one), every byte counted against ``budget`` (``[bytes,
    names]`` left; ``UnsafeFile`` past it, before writing past it). ``where`` names ``source``
    in messages; ``private``: files 0600 and folders 0700 (else the usual modes)."""
    for name in source.names():
        budget[1] -= 1
        if budget[1] < 0:
            raise UnsafeFile(
                f"{where} holds more than {MAX_CHECKPOINT_FILES:,} files, more than a checkpoint "
                "swarm-env writes; refused"
            )
        info = source.lstat(name)
        if info is None:
            continue
        if stat.S_ISDIR(info.st_mode):
            os.mkdir(name, 0o700 if private else 0o777, dir_fd=target.fd)
            with source.sub(name) as inner, target.sub(name) as copy:
                _copy_tree(inner, copy, where / name, budget, private)
            continue
        if not stat.S_ISREG(info.st_mode):
            raise UnsafeFile(
                f"{where / name} is {describe(info.st_mode)}, which no checkpoint swarm-env "
                "writes holds; refused"
            )
        if info.st_size > budget[0]:
            raise _over_bound(where)
        with (
            os.fdopen(source.open_file(name), "rb") as src,
            os.fdopen(target.create(name, private=private), "wb") as dst,
        ):
            for block in iter(lambda: src.read(1 << 20), b""):
                budget[0] -= len(block)
                if budget[0] < 0:
                    raise _over_bound(where)
                dst.write(block)


def _over_bound(where: Path) -> UnsafeFile:
    return UnsafeFile(
        f"{where}: the checkpoint holds more than {MAX_CHECKPOINT_BYTES:,} bytes, over the bound "
        "for a checkpoint swarm-env writes; refused before copying it"
    )


def _tree_size(folder: Folder, where: Path, budget: list[int]) -> None:
    """Count the names and the bytes ``folder`` holds (``lstat``, no link followed) against
    ``budget`` (``[bytes, names]`` left); ``UnsafeFile`` past it: the check before the copy."""
    for name in folder.names():
        budget[1] -= 1
        info = folder.lstat(name)
        if budget[1] < 0:
            raise UnsafeFile(
                f"{where} holds more than {MAX_CHECKPOINT_FILES:,} files, more than a checkpoint "
                "swarm-env writes; refused"
            )
        if info is None:
            continue
        if stat.S_ISDIR(info.st_mode):
            with folder.sub(name) as inner:
                _tree_size(inner, where / name, budget)
        elif stat.S_ISREG(info.st_mode):
            budget[0] -= info.st_size
            if budget[0] < 0:
                raise _over_bound(where)
        else:
            raise UnsafeFile(
                f"{where / name} is {describe(info.st_mode)}, which no checkpoint swarm-env "
                "writes holds; refused"
            )


def save_checkpoint(algo, out: Path, state: dict, signer: tuple, run: Folder | None = None):
    """``algo.save_to_path`` into a private temporary folder outside the run (``mkdtemp``), the
    step counts beside it, every file's hash in a manifest signed from memory (``signer``:
    ``(key or None, run_id)``; as ``iter_<K>/swarm_env_manifest.json`` of this run at iteration
    K); then copied by descriptors into a fresh hidden folder of ``checkpoints/`` (opened once
    from ``run``, ``out`` opened, never through a link; the hidden name made with ``mkdir``: no
    planted name is written through) and renamed into place over an older one (removed by
    descriptors first). So what is signed is what RLlib wrote, never something put into the run
    folder meanwhile; the path of the checkpoint in ``out``."""
    import shutil
    import tempfile

    key, run_id = signer
    name = f"iter_{state['iteration']:06d}"
    own = run is None
    run = Folder.open(out) if own else run
    private = Path(tempfile.mkdtemp(prefix="swarm-env-rllib-"))
    try:
        saved = private / "checkpoint"
        algo.save_to_path(str(saved))
        (saved / META_FILE).write_text(json.dumps(state, indent=1) + "\n")
        manifest = (json.dumps({"sha256": _hashes(saved)}, indent=1) + "\n").encode()
        (saved / MANIFEST).write_bytes(manifest)
        if key is not None:
            signed = f"{name}/{MANIFEST}"
            signing.sign(manifest, key, saved / MANIFEST, run_id, state["iteration"], name=signed)
        with run.sub("checkpoints", create=True) as checkpoints:
            for _ in range(100):
                tmp = f".{name}.{secrets.token_hex(4)}.partial"
                try:
                    os.mkdir(tmp, 0o777, dir_fd=checkpoints.fd)
                    break
                except FileExistsError:
                    continue
            try:
                with Folder.open(saved) as source, checkpoints.sub(tmp) as copy:
                    budget = [float("inf"), float("inf")]  # our own save: no bound
                    _copy_tree(source, copy, saved, budget, private=False)
                checkpoints.remove(name)  # an older one (a link there: the link only)
                os.replace(tmp, name, src_dir_fd=checkpoints.fd, dst_dir_fd=checkpoints.fd)
            except BaseException:
                with contextlib.suppress(OSError):
                    checkpoints.remove(tmp)
                raise
    finally:
        shutil.rmtree(private, ignore_errors=True)
        if own:
            run.close()
    return out / "checkpoints" / name


def find_rllib_checkpoint(spec: str | Path) -> Path:
    """The newest ``checkpoints/iter_<K>`` of a training folder (or ``spec`` itself when it is
    one); ValueError when there is none, and (one line) when the folder or ``checkpoints/`` is a
    symbolic link or ``checkpoints/`` holds one at an ``iter_*`` name: none is followed."""
    path = Path(spec)
    if os.path.lexists(path / META_FILE):
        return path
    found = []
    with contextlib.ExitStack() as stack:
        try:
            run = stack.enter_context(Folder.open(path))
            checkpoints = stack.enter_context(run.sub("checkpoints"))
        except FileNotFoundError:
            checkpoints = None
        for name in checkpoints.names() if checkpoints is not None else ():
            if not name.startswith("iter_"):
                continue
            info = checkpoints.lstat(name)
            if info is not None and stat.S_ISLNK(info.st_mode):
                raise ValueError(
                    f"{path / 'checkpoints' / name} is a symbolic link, which swarm-env never "
                    "follows: no checkpoint swarm-env writes is one; remove it to resume"
                )
            if info is not None and not stat.S_ISDIR(info.st_mode):
                raise ValueError(
                    f"{path / 'checkpoints' / name} is {describe(info.st_mode)}, not a checkpoint "
                    "folder; remove it to resume"
                )
            if info is not None:
                with checkpoints.sub(name) as folder:
                    if folder.lstat(META_FILE) is not None:
                        found.append(name)
    if not found:
        raise ValueError(f"no RLlib checkpoint to resume from in {path / 'checkpoints'}")
    return path / "checkpoints" / sorted(found)[-1]


def _open_checkpoint(checkpoint: Path) -> Folder:
    """The checkpoint folder, opened without following a link at its own name nor, when it is
    ``DIR/checkpoints/iter_<K>``, at ``checkpoints`` (UnsafeFile, a one-line ValueError)."""
    if checkpoint.parent.name == "checkpoints":
        with Folder.open(checkpoint.parent) as checkpoints:
            return checkpoints.sub(checkpoint.name)
    return Folder.open(checkpoint)


def private_checkpoint(checkpoint: Path, trust: bool = False) -> tuple[Path, dict[str, Any]]:
    """``(copy, state)``: ``checkpoint`` copied into a private temporary folder outside the run
    (``mkdtemp``, the caller removes it), and its ``swarm_env.json``, once the copy may be
    restored: its manifest signed by this user's ``swarm-env train`` as this checkpoint of its
    run folder's run at its iteration, and every file of the copy matching it (or ``trust``);
    ValueError otherwise. Restore from the copy: what was checked is what RLlib reads, whatever
    happens to the run folder meanwhile. The copy goes by descriptors (no link followed, no
    FIFO waited on, no device read: each refused) under ``MAX_CHECKPOINT_BYTES`` and
    ``MAX_CHECKPOINT_FILES``, counted from the sizes before anything is copied and from the
    bytes while they are."""
    import shutil
    import tempfile

    checkpoint = Path(checkpoint)
    private = Path(tempfile.mkdtemp(prefix="swarm-env-rllib-"))
    copy = private / "checkpoint"
    try:
        try:
            with _open_checkpoint(checkpoint) as source:
                _tree_size(source, checkpoint, [MAX_CHECKPOINT_BYTES, MAX_CHECKPOINT_FILES])
                os.mkdir(copy, 0o700)
                with Folder.open(copy) as target:
                    budget = [MAX_CHECKPOINT_BYTES, MAX_CHECKPOINT_FILES]
                    _copy_tree(source, target, checkpoint, budget)
        except UnsafeFile:
            raise
        except OSError as err:
            raise ValueError(f"{checkpoint} could not be read: {err}") from None
        state = _read_state(checkpoint, copy)
        if not trust:
            manifest = (copy / MANIFEST).read_bytes() if (copy / MANIFEST).is_file() else b""
            signing.verify(
                manifest,
                checkpoint / MANIFEST,
                state["iteration"],
                run_id=signing.read_run_id(checkpoint.parent.parent),
                name=f"{checkpoint.name}/{MANIFEST}",
                sidecar=signing.signature_path(copy / MANIFEST),
            )  # UntrustedCheckpoint (a ValueError) names --trust-checkpoint
            recorded = json.loads(manifest).get("sha256")
            if recorded != _hashes(copy):
                raise signing.UntrustedCheckpoint(
                    f"{checkpoint}: its files do not match its signed manifest (changed since "
                    "`swarm-env train` wrote it); resume with --trust-checkpoint if you trust it"
                )
    except BaseException:
        shutil.rmtree(private, ignore_errors=True)
        raise
    return copy, state


def _read_state(checkpoint: Path, copy: Path) -> dict[str, Any]:
    try:
        state = json.loads((copy / META_FILE).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{checkpoint / META_FILE} is not readable: {err}") from None
    if not isinstance(state, dict) or not {"iteration", "timesteps", "env"} <= set(state):
        raise ValueError(f"{checkpoint / META_FILE} is not a swarm-env RLlib checkpoint state")
    if isinstance(state["iteration"], bool) or not isinstance(state["iteration"], int):
        raise ValueError(f"{checkpoint / META_FILE} holds no iteration count")
    return state


def check_rllib_resumable(checkpoint: Path, trust: bool = False) -> dict[str, Any]:
    """The checkpoint's ``swarm_env.json`` once it may be restored (``private_checkpoint``; the
    copy it checked is removed)."""
    import shutil

    copy, state = private_checkpoint(checkpoint, trust)
    shutil.rmtree(copy.parent, ignore_errors=True)
    return state
