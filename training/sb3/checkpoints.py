"""A training run's models in and out: checkpoints saved, signed and found, resumed, an init model.

A checkpoint is written atomically (a hidden partial, then renamed) beside its HMAC signature
(``training.policy.signing``); ``--resume`` finds one (``find_checkpoint``), reads its bytes once
and checks the signature before anything unpickles them (``read_resumable``); ``init`` names a
model whose policy weights start the run, read without unpickling (``load_init``).
"""

from __future__ import annotations

import fnmatch
import stat
import sys
from pathlib import Path
from typing import Any

from swarm_env.files import Folder, describe
from swarm_env.run.results import (
    write_private,
)
from training.policy import signing
from training.policy.actor import read_policy_weights
from training.policy.model_file import (
    read_bytes,
    read_data,
    read_meta,
)
from training.sb3.rules import ConfigError
from training.sb3.run_logs import (
    inside,
)

__all__ = [
    "Checkpoints",
    "atomic_save",
    "check_resumable",
    "find_checkpoint",
    "init_path",
    "load_init",
    "read_resumable",
    "remove_partials",
    "signing_key",
]


def atomic_save(model, path: Path, key: bytes | None, run_id: str) -> Path:
    """``model.save`` into memory, its signature (``key``: of those bytes, as this run's file
    ``path.name`` at the model's step) written, then the bytes written to a fresh temporary
    file beside ``path`` (``mkstemp``: no planted name or link is opened or followed) and
    renamed over it: never a half-written zip, never a signature of bytes read back from disk,
    and a new checkpoint's signature is in place before the checkpoint."""
    import io

    buffer = io.BytesIO()
    model.save(buffer)
    data = buffer.getvalue()
    if key is not None:
        signing.sign(data, key, path, run_id, model.num_timesteps)
    else:
        signing.signature_path(path).unlink(missing_ok=True)
    write_private(path, data)
    return path


# Hidden partial files a killed run left: ``write_private``'s ``.NAME.XXXXXXXX.partial``,
# and the fixed names earlier versions used (``.NAME.partial.zip``, ``.NAME.zip.sig.partial``).
PARTIALS = (".*.partial", ".*.partial.zip", ".*.sig.partial")


def remove_partials(run: Folder, checkpoints: Folder | None) -> None:
    """Remove the hidden partial files a killed run left in the run folder and its checkpoints
    (a link among them: the link only)."""
    for folder in (run, checkpoints):
        for name in folder.names() if folder is not None else ():
            if any(fnmatch.fnmatchcase(name, pattern) for pattern in PARTIALS):
                if folder.kind(name) in ("a plain file", "a symbolic link"):
                    folder.unlink(name)


class Checkpoints:
    """The run's ``checkpoints/`` folder: opened once, when the run starts if it is there,
    else made on the first checkpoint, never through a link (``UnsafeFile``); ``path(name)``
    is where to write ``name`` in it, through its descriptor."""

    def __init__(self, run: Folder):
        self.run = run
        there = run.lstat("checkpoints") is not None
        self.folder = run.sub("checkpoints") if there else None

    def path(self, name: str) -> Path:
        if self.folder is None:
            self.folder = self.run.sub("checkpoints", create=True)
        return inside(self.folder) / name

    def close(self) -> None:
        if self.folder is not None:
            self.folder.close()


def signing_key() -> bytes | None:
    """This user's signing key (made on first use); None, with a warning, if it cannot be."""
    try:
        return signing.load_key(create=True)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    except OSError as err:
        print(
            f"warning: checkpoints will not be signed ({signing.key_path()}: "
            f"{err.strerror or err}); resuming from them will need --trust-checkpoint",
            file=sys.stderr,
        )
        return None


def _not_a_checkpoint(where: Path, mode: int) -> ValueError:
    kind = describe(mode)
    why = "which swarm-env never follows" if kind == "a symbolic link" else "not a plain file"
    return ValueError(
        f"{where} is {kind}, {why}: no checkpoint swarm-env writes is one; remove it to resume"
    )


def find_checkpoint(spec: str | Path) -> Path:
    """A checkpoint zip; for a training folder, its newest ``checkpoints/*.zip``, or its
    ``model.zip`` when that has at least as many agent steps (or there is no checkpoint).
    ValueError when there is neither, and (one line) when the folder, ``checkpoints/`` or a zip
    in it is a symbolic link (dangling or not), a FIFO or a device: none is followed."""
    path = Path(spec)
    if path.is_dir():
        with Folder.open(path) as run:  # UnsafeFile (a ValueError) for a link
            found: list[tuple[int, float, str]] = []
            if run.lstat("checkpoints") is not None:
                with run.sub("checkpoints") as checkpoints:
                    for name in checkpoints.names():
                        info = checkpoints.lstat(name)
                        if name.startswith(".") or not name.endswith(".zip") or info is None:
                            continue
                        if not stat.S_ISREG(info.st_mode):
                            raise _not_a_checkpoint(path / "checkpoints" / name, info.st_mode)
                        found.append((_timesteps_of(Path(name)), info.st_mtime, name))
            found.sort()
            final = path / "model.zip"
            info = run.lstat("model.zip")
            if info is not None and not stat.S_ISREG(info.st_mode):
                raise _not_a_checkpoint(final, info.st_mode)
        newest = path / "checkpoints" / found[-1][2] if found else None
        if info is not None:
            steps = read_data(final).get("num_timesteps")  # ValueError if unreadable
            if not found or (isinstance(steps, int) and steps >= found[-1][0]):
                return final
        if newest is None:
            raise ValueError(
                f"no checkpoint to resume from in {path / 'checkpoints'} and no {final}"
            )
        return newest
    if not path.is_file():
        raise ValueError(f"no checkpoint at {path}")
    return path


def read_resumable(checkpoint: Path, trust: bool = False) -> tuple[bytes, dict[str, Any]]:
    """``(bytes, swarm_env block)`` of ``checkpoint`` once it may be resumed from: read into
    memory once (the caller loads the model from these bytes, never from the file again),
    readable without unpickling, and signed by this user's ``swarm-env train`` as this file of
    its run folder's run at its step (``training.policy.signing``), or ``trust``. ValueError (an
    ``UntrustedCheckpoint`` for the signature) otherwise."""
    checkpoint = Path(checkpoint)
    blob = read_bytes(checkpoint)
    data = read_data(checkpoint, blob)
    meta = read_meta(checkpoint, blob)
    if not trust:
        steps = data.get("num_timesteps")
        if isinstance(steps, bool) or not isinstance(steps, int):
            raise ValueError(f"{checkpoint} holds no step count (num_timesteps)")
        signing.verify(blob, checkpoint, steps)
    return blob, meta


def check_resumable(checkpoint: Path, trust: bool = False) -> dict[str, Any]:
    """The ``swarm_env`` block of ``checkpoint`` once it may be resumed (``read_resumable``)."""
    return read_resumable(checkpoint, trust)[1]


def _timesteps_of(path: Path) -> int:
    digits = "".join(c for c in path.stem.rsplit("_", 1)[-1] if c.isdigit())
    return int(digits) if digits else -1


def init_path(spec: str) -> Path:
    """The ``model.zip`` that ``init`` names: a shipped model's name, a zip or a training
    folder (ConfigError if there is none)."""
    from baselines.policies import shipped_models

    shipped = shipped_models()
    path = Path(shipped[spec] if spec in shipped else spec)
    if path.is_dir():
        path = path / "model.zip"
    if not path.is_file():
        names = ", ".join(shipped) or "none installed"
        raise ConfigError(
            f"init: no model at {spec!r} (a model.zip, a training folder, or a shipped model: "
            f"{names})"
        )
    return path


def load_init(model, spec: str, algo: str) -> Path:
    """Set ``model``'s policy weights to those of the model ``init`` names (``init_path``):
    read once, bounded, without unpickling (``training.policy.model_file``); ConfigError unless it
    was trained with ``algo`` and each of its weights matches one of ``model``'s by name and
    shape, and the other way round."""
    import torch

    path = init_path(spec)
    try:
        blob = read_bytes(path)
        saved_algo = read_meta(path, blob)["algo"]
        weights = read_policy_weights(path, blob)
    except ValueError as err:
        raise ConfigError(f"init: {err}") from None
    if saved_algo != algo:
        raise ConfigError(f"init: {path} was trained with {saved_algo!r}, this config is {algo!r}")
    own = model.policy.state_dict()
    wrong = sorted(set(own) ^ set(weights))
    wrong += [k for k in sorted(set(own) & set(weights)) if tuple(own[k].shape) != weights[k].shape]
    if wrong:
        shown = ", ".join(wrong[:4]) + (f" and {len(wrong) - 4} more" if len(wrong) > 4 else "")
        raise ConfigError(
            f"init: {path}'s network is not this config's (weights that differ in name or shape: "
            f"{shown})"
        )
    model.policy.load_state_dict({k: torch.as_tensor(weights[k], dtype=own[k].dtype) for k in own})
    return path
