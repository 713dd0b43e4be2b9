"""Checkpoints signed by the user who trained them, so ``--resume`` refuses one from elsewhere.

Resuming needs Stable-Baselines3's ``load`` (the optimiser state and the schedules), and that
unpickles the zip: **a checkpoint is code as much as data**; resuming from one runs whatever it
holds, so trust it like a script. (Evaluation never does this: ``ModelPolicy.load`` reads the
weights and the options without unpickling anything.)

``swarm-env train`` therefore signs every zip it writes (``checkpoints/*.zip`` and ``model.zip``)
in a sidecar ``<name>.zip.sig``: an HMAC-SHA256, keyed by a per-user secret, over the file's
bytes *and* what it is: its run (the random ``run_id`` of the run folder's ``run.json``, made by
the run's first ``train``), its name and its step. The signature is computed over the bytes in
memory before they are written, and ``--resume`` reads a checkpoint into memory once, checks the
signature over those bytes and loads the model from the same bytes; so a file swapped on disk
after the check, or rewritten through a temporary name, is never what runs. A checkpoint copied
in from another run, or renamed, is refused like an unsigned one, with a one-line error naming
``--trust-checkpoint`` (the explicit "I trust this file" switch). Signatures of earlier versions
(``hmac-sha256 <digest>``, of the bytes alone) are refused the same way.

The key: 32 random bytes (hex), created on first use with mode 0600 at
``$SWARM_ENV_KEY_FILE`` if set, else ``$XDG_CONFIG_HOME/swarm-env/checkpoint.key``, else
``~/.config/swarm-env/checkpoint.key``. A key file that other users can read or write is
refused (``chmod 600`` it).

What this protects against: a zip you downloaded, were sent, or found in a shared folder being
resumed by mistake (no valid signature without your key), and a signed checkpoint that was
changed afterwards (the HMAC covers every byte), or moved between runs or names. What it does
not: someone who can write the run folder can still delete or truncate files, copy another of
your runs' folders over it whole (its ``run.json`` included), or put back an older checkpoint
of the same run with its signature (a replay: the resume then goes on from that step); anyone
who can read your key file (your account, root, a backup of your home) can sign anything; a
file you pass with ``--trust-checkpoint`` is not checked at all; and a signature says only that
your own ``swarm-env train`` wrote those bytes, not that the code that ran then was benign.
Checkpoints copied to another machine or account need ``--trust-checkpoint`` there (or the
same key).
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import re
import secrets
import stat
import tempfile
from pathlib import Path

from swarm_env import files
from swarm_env.files import Folder, UnsafeFile
from swarm_env.run.results import write_private

__all__ = [
    "KEY_ENV",
    "RUN_FILE",
    "UntrustedCheckpoint",
    "key_path",
    "load_key",
    "new_run_id",
    "read_run_id",
    "run_folder",
    "sign",
    "signature_path",
    "verify",
]

KEY_ENV = "SWARM_ENV_KEY_FILE"
SCHEME = "hmac-sha256"  # the earlier signature, of the bytes alone: refused now (see `verify`)


class UntrustedCheckpoint(ValueError):
    """A checkpoint with no valid signature of this user's key (resume refuses it)."""


def key_path() -> Path:
    """Where the signing key lives (see the module docstring)."""
    override = os.environ.get(KEY_ENV)
    if override:
        return Path(override).expanduser()
    base = os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config"
    return Path(base) / "swarm-env" / "checkpoint.key"


def signature_path(path: str | Path) -> Path:
    """The sidecar of ``path``: ``<name>.sig`` beside it."""
    path = Path(path)
    return path.with_name(path.name + ".sig")


def _check_private(path: Path) -> None:
    if os.name == "nt":
        return
    mode = path.stat().st_mode
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ValueError(
            f"the checkpoint signing key {path} is accessible to other users "
            f"(mode {stat.S_IMODE(mode):o}); run `chmod 600 {path}`"
        )


def load_key(create: bool = False) -> bytes | None:
    """The signing key; created (mode 0600) when missing and ``create``, else None if missing.

    ValueError for a key file that is empty, too short, or readable by other users; OSError when
    it cannot be read or created.
    """
    path = key_path()
    if not path.exists():
        if not create:
            return None
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        # A fresh name (mkstemp: O_CREAT | O_EXCL, mode 0600): no planted file or link opened.
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".partial")
        with os.fdopen(fd, "w") as f:
            f.write(secrets.token_hex(32) + "\n")
        try:
            os.link(tmp, path)  # atomic, and never replaces a key another run just made
        except FileExistsError:
            pass
        finally:
            os.unlink(tmp)
    _check_private(path)
    key = path.read_bytes().strip()
    if len(key) < 32:
        raise ValueError(
            f"the checkpoint signing key {path} is empty or too short; delete it and a new one "
            "is made on the next `swarm-env train` (checkpoints signed with the old key then "
            "need --trust-checkpoint)"
        )
    return key


SCHEME_V2 = "swarm-env-sig/2"
"""The signature of a file as one run's file of that name at that step (``sign``)."""
MAX_SIDECAR_BYTES = 4096
RUN_FILE = "run.json"
"""The run folder's identity: ``{"run_id": <32 hex digits>}``, made by the run's first ``train``."""
_RUN_ID = re.compile(r"[0-9a-f]{32}")


def run_folder(path: str | Path) -> Path:
    """The run folder a checkpoint belongs to: ``DIR`` for ``DIR/checkpoints/NAME`` and for
    ``DIR/NAME`` (``model.zip``)."""
    path = Path(path)
    return path.parent.parent if path.parent.name == "checkpoints" else path.parent


def read_run_id(folder: str | Path | Folder) -> str | None:
    """The run id recorded in ``folder/run.json`` (a ``Folder``: read through it); None when
    there is none, or it is malformed, over ``MAX_SIDECAR_BYTES``, or not a plain file (a link
    is not followed, a FIFO not waited on)."""
    try:
        if isinstance(folder, Folder):
            blob = folder.read_bytes(RUN_FILE, MAX_SIDECAR_BYTES, what="a run.json")
        else:
            blob = files.read_bytes(Path(folder) / RUN_FILE, MAX_SIDECAR_BYTES, what="a run.json")
        data = json.loads(blob)
    except (OSError, ValueError):
        return None
    run_id = data.get("run_id") if isinstance(data, dict) else None
    return run_id if isinstance(run_id, str) and _RUN_ID.fullmatch(run_id) else None


def new_run_id() -> str:
    return secrets.token_hex(16)


def _digest(key: bytes, data: bytes, run_id: str, name: str, step: int) -> str:
    """HMAC-SHA256 of the file's SHA-256 with everything it is signed as."""
    message = "\n".join((SCHEME_V2, run_id, name, str(int(step)), hashlib.sha256(data).hexdigest()))
    return hmac.new(key, message.encode(), hashlib.sha256).hexdigest()


def sign(
    data: bytes, key: bytes, target: str | Path, run_id: str, step: int, name: str | None = None
) -> Path:
    """Write the sidecar of ``target`` (``<name>.sig``, atomically): the signature of ``data``
    as the file ``name`` (default ``target.name``; no spaces) of the run ``run_id`` at agent
    step (or iteration) ``step``. Sign the bytes you are about to write, from memory, never a
    file read back from disk."""
    target = Path(target)
    name = target.name if name is None else name
    digest = _digest(key, data, run_id, name, step)
    line = f"{SCHEME_V2} run={run_id} name={name} step={int(step)} {digest}\n"
    return write_private(signature_path(target), line.encode())


def _read_sidecar(sig: Path) -> str:
    """The signature file ``sig`` (``swarm_env.files.read_bytes``: never through a link, never
    waiting on a FIFO, at most ``MAX_SIDECAR_BYTES``: ``UnsafeFile`` otherwise)."""
    return files.read_bytes(sig, MAX_SIDECAR_BYTES, what="a signature").decode()


def verify(
    data: bytes,
    path: str | Path,
    step: int,
    run_id: str | None = None,
    name: str | None = None,
    sidecar: str | Path | None = None,
) -> None:
    """UntrustedCheckpoint unless ``data`` (the bytes read from ``path``, once, by the caller,
    who then uses those same bytes) carries a valid signature of this user's key as the file
    ``name`` (default ``path.name``) of its run folder's run (``run_id``, default:
    ``read_run_id(run_folder(path))``) at ``step``. ``sidecar``: where the signature is read
    (default: beside ``path``)."""
    path = Path(path)
    name = path.name if name is None else name
    hint = (
        "a checkpoint is code as much as data (resuming unpickles it); if you trust this file "
        "like a script, resume with --trust-checkpoint"
    )
    sig = signature_path(path) if sidecar is None else Path(sidecar)
    try:
        key = load_key(create=False)
    except (OSError, ValueError) as err:
        raise UntrustedCheckpoint(f"cannot check {path}: {err}; {hint}") from None
    if key is None:
        raise UntrustedCheckpoint(
            f"{path} was not signed by this user's `swarm-env train` (no signing key at "
            f"{key_path()}); {hint}"
        )
    try:
        fields = _read_sidecar(sig).split()
    except UnsafeFile as err:
        raise UntrustedCheckpoint(f"cannot check {path}: {err}; {hint}") from None
    except (OSError, UnicodeDecodeError):
        raise UntrustedCheckpoint(
            f"{path} was not signed by this user's `swarm-env train` (no {sig.name}); {hint}"
        ) from None
    if fields[:1] == [SCHEME]:
        raise UntrustedCheckpoint(
            f"{path} carries a signature of an earlier swarm-env, which did not bind a file to "
            f"its run, name and step; {hint}"
        )
    claims = dict(f.split("=", 1) for f in fields[1:-1] if "=" in f)
    if fields[:1] != [SCHEME_V2] or len(fields) != 5 or set(claims) != {"run", "name", "step"}:
        raise UntrustedCheckpoint(f"{path}: {sig.name} is not a swarm-env signature; {hint}")
    run_id = read_run_id(run_folder(path)) if run_id is None else run_id
    if run_id is None:
        raise UntrustedCheckpoint(
            f"{path} is not in a swarm-env training folder (no valid {RUN_FILE} in "
            f"{run_folder(path)}), so it cannot be checked as one of its run's files; {hint}"
        )
    if claims["run"] != run_id:
        raise UntrustedCheckpoint(
            f"{path} was signed as a file of another run (run {claims['run']}; this folder's "
            f"{RUN_FILE} says run {run_id}): copied in from elsewhere; {hint}"
        )
    if claims["name"] != name:
        raise UntrustedCheckpoint(
            f"{path} was signed as {claims['name']!r} (renamed since); {hint}"
        )
    if claims["step"] != str(int(step)):
        raise UntrustedCheckpoint(
            f"{path} was signed at step {claims['step']} but holds step {int(step)}; {hint}"
        )
    expected = _digest(key, data, run_id, name, step)
    if not hmac.compare_digest(fields[-1].encode(), expected.encode()):
        raise UntrustedCheckpoint(
            f"{path} does not match its signature {sig.name} (changed since `swarm-env train` "
            f"wrote it, or signed with another key); {hint}"
        )
