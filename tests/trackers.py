"""Readers of the trackers' files for the tests of ``training.sb3.tracking`` (the SB3 path's in
``tests/training/sb3/test_training_tracking.py``, the RLlib path's in ``tests/rllib``):
TensorBoard's event files through its ``EventAccumulator``, W&B's offline ``.wandb`` log through
its own protobuf
messages, and the CSVs of a training folder."""

from __future__ import annotations

import csv
import json
import struct
import zlib
from pathlib import Path

import pytest


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def tensorboard_scalars(folder: Path, files: int = 1) -> dict[str, list[tuple[int, float]]]:
    """Every scalar series of the ``files`` event files in ``folder`` (one writer; a resumed run
    adds its purge marker's and its own), read with TensorBoard's reader as TensorBoard shows
    them."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    assert len(list(folder.glob("events.out.tfevents.*"))) == files
    acc = EventAccumulator(str(folder), size_guidance={"scalars": 0})  # 0: keep every event
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def assert_series_match_csv(series, rows, prefix: str, columns) -> None:
    """Each ``prefix/column`` series holds the CSV rows' values of that column at their steps
    (the empty cells left out)."""
    for column in columns:
        expected = [(int(r["timesteps"]), float(r[column])) for r in rows if r[column] != ""]
        got = series[f"{prefix}/{column}"]
        assert [s for s, _ in got] == [s for s, _ in expected], column
        assert [v for _, v in got] == pytest.approx([v for _, v in expected], rel=1e-6), column


def wandb_records(path: Path):
    """The records of a ``.wandb`` file, W&B's own protobuf messages (``wandb.proto``).

    The file is W&B's transaction log: a 7-byte header (``:W&B``, magic 0xBEE1, version 0)
    and then LevelDB's log format, 32 KiB blocks of chunks, each with a 7-byte header (CRC-32
    of type and data, length, type: 1 whole, 2 first, 3 middle, 4 last), a block's tail
    shorter than a header zero-padded. W&B ships no public reader of it, so this is one.
    """
    from wandb.proto import wandb_internal_pb2

    data, block = path.read_bytes(), 32768
    assert struct.unpack("<4sHB", data[:7]) == (b":W&B", 0xBEE1, 0)
    pos, parts = 7, b""
    while pos + 7 <= len(data):
        if block - pos % block < 7:
            pos += block - pos % block
            continue
        crc, length, kind = struct.unpack("<IHB", data[pos : pos + 7])
        chunk = data[pos + 7 : pos + 7 + length]
        assert kind in (1, 2, 3, 4) and zlib.crc32(chunk, zlib.crc32(bytes([kind]))) == crc
        pos, parts = pos + 7 + length, parts + chunk
        if kind in (1, 4):
            record = wandb_internal_pb2.Record()
            record.ParseFromString(parts)
            parts = b""
            yield record
    assert parts == b""


def wandb_offline(monkeypatch, folder: Path) -> None:
    """W&B in offline mode with every file it writes under ``folder``, no network."""
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_ERROR_REPORTING", "false")
    for name in ("WANDB_CONFIG_DIR", "WANDB_CACHE_DIR", "WANDB_DATA_DIR", "WANDB_ARTIFACT_DIR"):
        monkeypatch.setenv(name, str(folder / name.lower()))
    for name in ("WANDB_DIR", "WANDB_PROJECT", "WANDB_API_KEY", "WANDB_RUN_ID", "WANDB_RESUME"):
        monkeypatch.delenv(name, raising=False)


def wandb_history_rows(records) -> list[dict]:
    """The ``run.log`` rows of a W&B run's records, each ``{key: value}`` with ``_step``."""
    return [
        {(i.key or "/".join(i.nested_key)): json.loads(i.value_json) for i in r.history.item}
        for r in records
        if r.WhichOneof("record_type") == "history"
    ]


def wandb_series(records) -> dict[str, list[tuple[int, float]]]:
    """Each logged key's ``(step, value)`` points, in order (W&B's own ``_*`` keys left out)."""
    logged: dict[str, list] = {}
    for row in wandb_history_rows(records):
        for key, value in row.items():
            if not key.startswith("_"):
                logged.setdefault(key, []).append((row["_step"], value))
    return logged
