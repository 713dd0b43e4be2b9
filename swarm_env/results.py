"""Writing experiment results: an output folder checked up front, files replaced atomically.

Every file is written to a temporary name in the same folder and moved into place with
``os.replace``, so an interrupted run (Ctrl-C) never leaves a half-written JSON or CSV behind.
"""

from __future__ import annotations

import csv
import json
import os
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path


def prepare_out_dir(path: str | os.PathLike) -> Path:
    """Create ``path`` if needed and check that files can be written there (ValueError if not)."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".write-test-"):
            pass
    except OSError as err:
        raise ValueError(
            f"cannot write to output folder {str(out)!r}: {err.strerror or err}"
        ) from None
    return out


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _atomic(path: Path, write, binary: bool = False) -> Path:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual permissions
        with os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="") as handle:
            write(handle)
        os.replace(tmp, path)
    except BaseException:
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


def write_png(path: str | os.PathLike, fig, dpi: int = 120) -> Path:
    """Save the matplotlib figure ``fig`` as a PNG, atomically."""
    return _atomic(Path(path), lambda f: fig.savefig(f, format="png", dpi=dpi), binary=True)
