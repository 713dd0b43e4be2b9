"""The logs of a training folder, written the same way by every backend (SB3 and RLlib).

==========================  ======================================================================
``progress.csv``            ``PROGRESS_FIELDS``: ``timesteps``, ``wall_s``, ``steps_per_s``,
                            ``env_steps_per_s``, ``episodes``, ``episode_return``,
                            ``final_diameter`` (what each column means is the backend's to say)
``evaluations.csv``         ``EVAL_FIELDS``: a row per evaluation of the policy against
                            ``random`` on fixed fresh starts (``Evaluator``), medians, the paired
                            difference and its 95% interval
==========================  ======================================================================

Both are read back on ``--resume`` (``cut_logs``) without following a link and without waiting
on a FIFO, line by line under ``MAX_LOG_BYTES``: a log that is a FIFO, a device or a folder, one
over the bound, and one whose rows the ``csv`` module refuses (a field over 128 KiB, a NUL) are
one-line ``ConfigError`` refusals; a symbolic link at a log's name is not followed: the log
starts anew there (a note says so).

Each row goes to the trackers too (``training.sb3.tracking``), at the row's step:
``progress/<column>`` for the progress columns after ``wall_s``, ``eval/<column>`` for the
medians and the interval (``write_progress_row``, ``write_eval_rows``). Rows are appended and
flushed one at a time (``CsvLog``), so a killed run keeps every row it wrote; a resumed run
first cuts both files back to its checkpoint's step (``cut_logs``).
"""

from __future__ import annotations

import csv
import errno
import io
import os
import stat
import sys
import time
from pathlib import Path
from typing import Any, NamedTuple

from swarm_env import files
from swarm_env.files import Folder, UnsafeFile
from swarm_env.run.results import LOCK_NAME, write_csv, write_json, write_text
from training.policy import signing
from training.sb3 import tracking
from training.sb3.rules import ConfigError

__all__ = [
    "EVAL_FIELDS",
    "MAX_LOG_BYTES",
    "PROGRESS_FIELDS",
    "Cut",
    "CsvLog",
    "Evaluator",
    "changed_keys",
    "check_out",
    "check_same_training",
    "cut_log",
    "cut_logs",
    "inside",
    "run_identity",
    "write_eval_rows",
    "write_progress_row",
]

PROGRESS_FIELDS = (
    "timesteps",
    "wall_s",
    "steps_per_s",
    "env_steps_per_s",
    "episodes",
    "episode_return",
    "final_diameter",
)
EVAL_FIELDS = (
    "timesteps",
    "wall_s",
    "group",
    "runs",
    "rounds",
    "policy_median",
    "random_median",
    "median_difference",
    "ci95_low",
    "ci95_high",
)


MAX_LOG_BYTES = 64 * 2**20
"""The most a ``progress.csv`` or ``evaluations.csv`` read back on ``--resume`` may weigh: a
shipped run logs about a hundred rows of under 100 bytes; a run logging every agent step for
hundreds of millions of steps is past it (and refused in one line, not read)."""
_LINE_BYTES = 2**20  # a line read at a time at most; a row of ours is under 200 bytes


def inside(folder: Folder | str | Path) -> Path:
    """The path to write into for ``folder``: a ``Folder``'s ``via`` (its descriptor, whatever
    its name leads to now), or the path itself."""
    return Path(folder.via) if isinstance(folder, Folder) else Path(folder)


class CsvLog:
    """Rows appended and flushed one at a time (a killed run keeps every row written).
    ``where``: the name for messages when ``path`` is a ``Folder.via`` path."""

    def __init__(self, path: Path, fields: tuple[str, ...], append: bool, where=None):
        where = Path(where) if where is not None else Path(path)
        new = not (append and path.exists())
        if new:  # a fresh file by a temporary name, renamed into place: nothing planted is opened
            header = io.StringIO()
            csv.writer(header).writerow(fields)
            write_text(path, header.getvalue())
        flags = os.O_WRONLY | os.O_APPEND | getattr(os, "O_NOFOLLOW", 0)
        flags |= getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
        try:  # the file now at ``path``, never through a link planted there, never a FIFO
            fd = os.open(path, flags)
        except OSError as err:
            if os.path.islink(path):
                raise ConfigError(
                    f"{where} is a symbolic link, which swarm-env never writes through; remove it"
                ) from None
            if err.errno in (errno.ENXIO, errno.EISDIR):
                raise ConfigError(f"{where} is not a plain file; remove it") from None
            raise
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise ConfigError(f"{where} is not a plain file; remove it")
        self.file = os.fdopen(fd, "a", newline="")
        self.writer = csv.writer(self.file)

    def write(self, row: list) -> None:
        self.writer.writerow(row)
        self.file.flush()

    def close(self) -> None:
        self.file.close()


def write_progress_row(log: CsvLog, logger, row: list) -> None:
    """Append a ``progress.csv`` row and log its columns after ``wall_s`` to the trackers'
    ``logger`` (None: no tracker) as ``progress/<column>`` at the row's ``timesteps``."""
    log.write(row)
    scalars = dict(zip(PROGRESS_FIELDS[2:], row[2:], strict=True))
    tracking.log_scalars(logger, {f"progress/{k}": v for k, v in scalars.items()}, int(row[0]))


def write_eval_rows(log: CsvLog, logger, timesteps: int, start_wall: float, result: dict) -> None:
    """Append the ``evaluations.csv`` rows of an evaluation (``Evaluator``'s result, one row per
    group) and log each group's medians and interval as ``eval/<column>`` at ``timesteps``."""
    for group, c in result["comparison"]["groups"].items():
        log.write(
            [
                timesteps,
                round(time.perf_counter() - start_wall, 3),
                group,
                result["runs"],
                result["rounds"],
                c["policy_median"],
                c["random_median"],
                c["median_difference"],
                c["ci95"][0],
                c["ci95"][1],
            ]
        )
        tracking.log_scalars(
            logger,
            {
                "eval/policy_median": c["policy_median"],
                "eval/random_median": c["random_median"],
                "eval/median_difference": c["median_difference"],
                "eval/ci95_low": c["ci95"][0],
                "eval/ci95_high": c["ci95"][1],
            },
            timesteps,
        )


class Evaluator:
    """A policy against ``random`` on fixed fresh starts (``random``'s runs computed once).

    ``cfg`` holds ``eval_runs``, ``eval_rounds``, ``eval_group`` and ``eval_seed`` (both
    backends' configs do); ``meta["env"]`` the resolved environment options, in whose model
    (dynamics included) the policy is evaluated."""

    def __init__(self, cfg, meta: dict):
        from baselines.experiments.study_config import StudyConfig
        from swarm_env.sim.dynamics import Dynamics

        opts = meta["env"]
        self.meta = meta
        self.config = StudyConfig(
            n_agents=opts["n_agents"],
            runs=cfg.eval_runs,
            rounds=cfg.eval_rounds or opts["max_cycles"],
            groups=(cfg.eval_group or opts["topology"],),
            seed=cfg.eval_seed,
            dim=opts["dim"],
            dynamics=Dynamics.from_options(opts),  # evaluated in the model it trains in
        )
        self._random = None

    def __call__(self, policy, compare_with=()) -> dict:
        """``baselines.experiments.evaluate.evaluate`` of ``policy`` (a ``baselines`` policy), and
        of the baselines named in ``compare_with``, on this evaluator's runs."""
        from baselines.experiments.evaluate import evaluate
        from baselines.experiments.study import run_topology_study
        from baselines.policies import RandomDirection

        if self._random is None:
            self._random = run_topology_study(
                self.config, workers=1, progress=False, policy=RandomDirection()
            )
        return evaluate(
            policy,
            self.config,
            workers=1,
            progress=False,
            baseline_result=self._random,
            compare_with=compare_with,
        )


def _row_steps(row: list[str], fields: tuple[str, ...]) -> int | None:
    """The ``timesteps`` of a whole, well-formed row (None for a torn or garbled one)."""
    if len(row) != len(fields):
        return None
    try:
        float(row[1])  # wall_s
        if fields is PROGRESS_FIELDS:
            int(row[4])  # episodes
        return int(row[0])
    except ValueError:
        return None


class Cut(NamedTuple):
    """What ``cut_log`` kept: the number of rows, and the last of them (None: none)."""

    rows: int
    last: list[str] | None


def cut_log(path: Path, fields: tuple[str, ...], steps: int, where=None) -> Cut:
    """Keep the rows of the CSV ``path`` logged at or before ``steps`` (rewritten atomically,
    streamed: read a line at a time, never through a link, never waiting on a FIFO, under
    ``MAX_LOG_BYTES``); ConfigError, one line, for a log that is not a plain file, is too large
    or is not a CSV (``where``: its name in messages, when ``path`` is a ``Folder.via`` path)."""
    where = Path(where) if where is not None else Path(path)
    hint = f"move it aside to resume into {where.parent}"
    try:
        fd = files.open_file(path, where=str(where))
    except FileNotFoundError:
        return Cut(0, None)
    except UnsafeFile as err:
        if os.path.islink(path):  # not followed: a fresh log replaces the link
            print(
                f"note: {where} is a symbolic link, which swarm-env never follows; the log starts "
                "anew from the checkpoint's step",
                file=sys.stderr,
            )
            write_csv(path, fields, [])
            return Cut(0, None)
        raise ConfigError(f"{err}; {hint}") from None
    kept, last = 0, None
    with os.fdopen(fd, "rb") as raw:
        size = os.fstat(raw.fileno()).st_size
        if size > MAX_LOG_BYTES:
            raise ConfigError(
                f"{where} is {size:,} bytes, over the bound of {MAX_LOG_BYTES:,} for a training "
                f"log; {hint}"
            )
        text = io.TextIOWrapper(raw, encoding="utf-8", newline="")
        read = 0

        def lines():
            nonlocal read
            for line in iter(lambda: text.readline(_LINE_BYTES), ""):
                read += len(line)
                if read > MAX_LOG_BYTES:
                    raise ConfigError(f"{where} grew past {MAX_LOG_BYTES:,} bytes as it was read")
                yield line

        def rows(reader):
            nonlocal kept, last
            for row in reader:
                t = _row_steps(row, fields)
                if t is not None and t <= steps:
                    kept, last = kept + 1, row
                    yield row

        reader = csv.reader(lines())
        try:
            header = next(reader, None)
            if header is not None and header != list(fields):
                raise ConfigError(
                    f"{where} does not have the columns `swarm-env train` writes; {hint}"
                )
            write_csv(path, fields, rows(reader))
        except (csv.Error, UnicodeDecodeError) as err:
            why = " ".join(str(err).split())
            raise ConfigError(
                f"{where} is not a log `swarm-env train` writes (line {reader.line_num}: {why}); "
                f"{hint}"
            ) from None
    return Cut(kept, last)


def cut_logs(out: Path, steps: int, folder: Folder | None = None) -> tuple[float, int]:
    """Cut ``progress.csv`` and ``evaluations.csv`` back to ``steps``; the ``wall_s`` and
    ``episodes`` (swarm episodes) to continue from. ``folder``: ``out`` opened (the logs read
    and written through it)."""
    at = inside(folder if folder is not None else out)
    progress = cut_log(at / "progress.csv", PROGRESS_FIELDS, steps, out / "progress.csv")
    evals = cut_log(at / "evaluations.csv", EVAL_FIELDS, steps, out / "evaluations.csv")
    walls = [float(cut.last[1]) for cut in (progress, evals) if cut.last]
    episodes = int(progress.last[4]) if progress.last else 0
    return max(walls, default=0.0), episodes


# -- the run folder -----------------------------------------------------------------------------


def run_identity(out: Path | Folder) -> str:
    """The run id of ``out`` (``run.json``; a ``Folder``: read and written through it), made and
    written if it has none: what every signature of the run's checkpoints carries
    (``training.policy.signing``)."""
    run_id = signing.read_run_id(out)
    if run_id is None:
        run_id = signing.new_run_id()
        write_json(inside(out) / signing.RUN_FILE, {"run_id": run_id})
    return run_id


def check_same_training(checkpoint: Path, saved: Any, now: dict, may_change) -> None:
    """ConfigError listing the keys where ``now`` (the part of the config a model trains with)
    differs from ``saved`` (what the checkpoint stored; nothing to check when it stored none):
    a resumed run trains on with the checkpoint's values, so a changed one would be a lie."""
    changed = changed_keys(saved, now) if isinstance(saved, dict) else []
    if changed:
        raise ConfigError(
            f"--resume: checkpoint {checkpoint} was trained with other values of "
            f"{', '.join(changed)} than this config's; a resumed run trains on with the "
            f"checkpoint's, so resume with the run's own values (its config.yaml lists them), "
            f"or train from scratch into a new --out (only {', '.join(may_change)} may change)"
        )


def changed_keys(saved: Any, now: dict, prefix: str = "") -> list[str]:
    """The dotted keys where ``now`` differs from ``saved``."""
    if not isinstance(saved, dict) or not isinstance(now, dict):
        return [prefix.rstrip(".")] if saved != now else []
    out = []
    for key in sorted(set(saved) | set(now), key=str):
        out += changed_keys(saved.get(key), now.get(key), f"{prefix}{key}.")
    return out


def check_out(out: Path, checkpoint: Path | None, folder: Folder | None = None) -> None:
    """ConfigError unless ``out`` may take this run: a fresh run an empty folder (dot-names
    count; the lock of this run aside), a resumed one its checkpoint's own run folder or an
    empty one (never two runs mixed in one folder); and the folders a run writes into, where
    they are, real folders (never a link). ``folder``: ``out`` as the run opened it."""
    own = folder is None
    if own:
        try:
            folder = Folder.open(out)
        except FileNotFoundError:
            return  # not there yet (train makes it)
        except (OSError, UnsafeFile) as err:
            raise ConfigError(str(err)) from None
    try:
        _check_out(out, checkpoint, folder)
    finally:
        if own:
            folder.close()


def _check_out(out: Path, checkpoint: Path | None, folder: Folder) -> None:
    for name in ("checkpoints", "tensorboard", "wandb"):  # what a run writes into
        kind = folder.kind(name)
        if kind == "a symbolic link":
            raise ConfigError(
                f"{out / name} is a symbolic link, which swarm-env never writes through; "
                "remove it (a run makes its own folder)"
            )
        if kind not in (None, "a folder"):
            raise ConfigError(f"{out / name} is {kind}, not a folder; remove it")
    entries = [name for name in folder.names() if name != LOCK_NAME]
    if not entries:
        return
    shown = ", ".join(entries[:4]) + (", ..." if len(entries) > 4 else "")
    if checkpoint is None:
        raise ConfigError(
            f"--out {out} is not empty (it holds {shown}): a fresh run never mixes with another; "
            f"continue the run there with --resume {out}, or choose a new --out"
        )
    try:
        same = os.path.samestat(os.stat(signing.run_folder(checkpoint)), os.fstat(folder.fd))
    except OSError:
        same = False
    if not same:
        raise ConfigError(
            f"--out {out} is not empty (it holds {shown}) and is not the run folder of the "
            f"checkpoint {checkpoint}: resume into {signing.run_folder(checkpoint)} or into a "
            "new --out"
        )
