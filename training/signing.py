"""Checkpoints signed by the user who trained them, so ``--resume`` refuses one from elsewhere.

Resuming needs Stable-Baselines3's ``load`` (the optimiser state and the schedules), and that
unpickles the zip: **a checkpoint is code as much as data**; resuming from one runs whatever it
holds, so trust it like a script. (Evaluation never does this: ``ModelPolicy.load`` reads the
weights and the options without unpickling anything.)

``swarm-env train`` therefore signs every zip it writes (``checkpoints/*.zip`` and ``model.zip``)
with an HMAC-SHA256 of its bytes, keyed by a per-user secret, in a sidecar ``<name>.zip.sig``;
``--resume`` checks it before SB3 opens the file and otherwise refuses with a one-line error
naming ``--trust-checkpoint`` (the explicit "I trust this file" switch).

The key: 32 random bytes (hex), created on first use with mode 0600 at
``$SWARM_ENV_KEY_FILE`` if set, else ``$XDG_CONFIG_HOME/swarm-env/checkpoint.key``, else
``~/.config/swarm-env/checkpoint.key``. A key file that other users can read or write is
refused (``chmod 600`` it).

What this protects against: a zip you downloaded, were sent, or found in a shared folder being
resumed by mistake (no valid signature without your key), and a signed checkpoint that was
changed afterwards (the HMAC covers every byte). What it does not: anyone who can read your key
file (your account, root, a backup of your home) can sign anything; a file you pass with
``--trust-checkpoint`` is not checked at all; and a signature says only that your own
``swarm-env train`` wrote those bytes, not that the code that ran then was benign. Checkpoints
copied to another machine or account need ``--trust-checkpoint`` there (or the same key).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
from pathlib import Path

__all__ = [
    "KEY_ENV",
    "UntrustedCheckpoint",
    "key_path",
    "load_key",
    "sign",
    "signature_path",
    "verify",
]

KEY_ENV = "SWARM_ENV_KEY_FILE"
SCHEME = "hmac-sha256"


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
        tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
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


def _digest(path: Path, key: bytes) -> str:
    mac = hmac.new(key, digestmod=hashlib.sha256)
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            mac.update(block)
    return mac.hexdigest()


def sign(path: str | Path, key: bytes, name: str | None = None) -> Path:
    """Write the signature of the file ``path`` as the sidecar of ``name`` (default: ``path``),
    atomically. ``name`` lets a writer sign its temporary file before renaming it into place."""
    path = Path(path)
    target = signature_path(path.with_name(name) if name else path)
    tmp = target.with_name(f".{target.name}.partial")
    tmp.write_text(f"{SCHEME} {_digest(path, key)}\n")
    os.replace(tmp, target)
    return target


def verify(path: str | Path) -> None:
    """UntrustedCheckpoint unless ``path`` carries a valid signature of this user's key."""
    path = Path(path)
    hint = (
        "a checkpoint is code as much as data (resuming unpickles it); if you trust this file "
        "like a script, resume with --trust-checkpoint"
    )
    sig = signature_path(path)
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
        scheme, _, digest = sig.read_text().strip().partition(" ")
    except (OSError, UnicodeDecodeError):
        raise UntrustedCheckpoint(
            f"{path} was not signed by this user's `swarm-env train` (no {sig.name}); {hint}"
        ) from None
    if scheme != SCHEME or not hmac.compare_digest(digest.encode(), _digest(path, key).encode()):
        raise UntrustedCheckpoint(
            f"{path} does not match its signature {sig.name} (changed since `swarm-env train` "
            f"wrote it, or signed with another key); {hint}"
        )
