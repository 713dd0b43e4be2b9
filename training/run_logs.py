"""The logs of a training folder, written the same way by every backend (SB3 and RLlib).

==========================  ======================================================================
``progress.csv``            ``PROGRESS_FIELDS``: ``timesteps``, ``wall_s``, ``steps_per_s``,
                            ``env_steps_per_s``, ``episodes``, ``episode_return``,
                            ``final_diameter`` (what each column means is the backend's to say)
``evaluations.csv``         ``EVAL_FIELDS``: a row per evaluation of the policy against
                            ``random`` on fixed fresh starts (``Evaluator``), medians, the paired
                            difference and its 95% interval
==========================  ======================================================================

Each row goes to the trackers too (``training.tracking``), at the row's step:
``progress/<column>`` for the progress columns after ``wall_s``, ``eval/<column>`` for the
medians and the interval (``write_progress_row``, ``write_eval_rows``). Rows are appended and
flushed one at a time (``CsvLog``), so a killed run keeps every row it wrote; a resumed run
first cuts both files back to its checkpoint's step (``cut_logs``).
"""

from __future__ import annotations

import csv
import io
import os
import time
from pathlib import Path
from typing import Any

from swarm_env.run.results import write_csv, write_json, write_text
from training import signing, tracking
from training.config import ConfigError

__all__ = [
    "EVAL_FIELDS", "PROGRESS_FIELDS", "CsvLog", "Evaluator", "changed_keys", "check_out",
    "check_same_training",
    "cut_log", "cut_logs", "run_identity", "write_eval_rows", "write_progress_row",
]  # fmt: skip

PROGRESS_FIELDS = (
    "timesteps", "wall_s", "steps_per_s", "env_steps_per_s", "episodes", "episode_return",
    "final_diameter",
)  # fmt: skip
EVAL_FIELDS = (
    "timesteps", "wall_s", "group", "runs", "rounds", "policy_median", "random_median",
    "median_difference", "ci95_low", "ci95_high",
)  # fmt: skip


class CsvLog:
    """Rows appended and flushed one at a time (a killed run keeps every row written)."""

    def __init__(self, path: Path, fields: tuple[str, ...], append: bool):
        new = not (append and path.exists())
        if new:  # a fresh file by a temporary name, renamed into place: nothing planted is opened
            header = io.StringIO()
            csv.writer(header).writerow(fields)
            write_text(path, header.getvalue())
        try:  # the file now at ``path``, never through a link planted there
            fd = os.open(path, os.O_WRONLY | os.O_APPEND | getattr(os, "O_NOFOLLOW", 0))
        except OSError:
            if path.is_symlink():
                raise ConfigError(
                    f"{path} is a symbolic link, which swarm-env never writes through; remove it"
                ) from None
            raise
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
        log.write([
            timesteps, round(time.perf_counter() - start_wall, 3), group, result["runs"],
            result["rounds"], c["policy_median"], c["random_median"], c["median_difference"],
            c["ci95"][0], c["ci95"][1],
        ])  # fmt: skip
        tracking.log_scalars(logger, {
            "eval/policy_median": c["policy_median"], "eval/random_median": c["random_median"],
            "eval/median_difference": c["median_difference"],
            "eval/ci95_low": c["ci95"][0], "eval/ci95_high": c["ci95"][1],
        }, timesteps)  # fmt: skip


class Evaluator:
    """A policy against ``random`` on fixed fresh starts (``random``'s runs computed once).

    ``cfg`` holds ``eval_runs``, ``eval_rounds``, ``eval_group`` and ``eval_seed`` (both
    backends' configs do); ``meta["env"]`` the resolved environment options, in whose model
    (dynamics included) the policy is evaluated."""

    def __init__(self, cfg, meta: dict):
        from baselines.study import StudyConfig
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
        """``baselines.evaluate.evaluate`` of ``policy`` (a ``baselines`` policy), and of the
        baselines named in ``compare_with``, on this evaluator's runs."""
        from baselines.evaluate import evaluate
        from baselines.policies import RandomDirection
        from baselines.study import run_topology_study

        if self._random is None:
            self._random = run_topology_study(
                self.config, workers=1, progress=False, policy=RandomDirection()
            )
        return evaluate(
            policy, self.config, workers=1, progress=False, baseline_result=self._random,
            compare_with=compare_with,
        )  # fmt: skip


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


def cut_log(path: Path, fields: tuple[str, ...], steps: int) -> list[list[str]]:
    """Keep the rows of the CSV ``path`` logged at or before ``steps`` (rewritten atomically)."""
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    if rows and rows[0] != list(fields):
        raise ConfigError(
            f"{path} does not have the columns `swarm-env train` writes; move it aside to "
            f"resume into {path.parent}"
        )
    kept = [
        r for r in rows[1:]
        if (t := _row_steps(r, fields)) is not None and t <= steps
    ]  # fmt: skip
    write_csv(path, fields, kept)
    return kept


def cut_logs(out: Path, steps: int) -> tuple[float, int]:
    """Cut ``progress.csv`` and ``evaluations.csv`` back to ``steps``; the ``wall_s`` and
    ``episodes`` (swarm episodes) to continue from."""
    progress = cut_log(out / "progress.csv", PROGRESS_FIELDS, steps)
    evals = cut_log(out / "evaluations.csv", EVAL_FIELDS, steps)
    walls = [float(rows[-1][1]) for rows in (progress, evals) if rows]
    episodes = int(progress[-1][4]) if progress else 0
    return max(walls, default=0.0), episodes


# -- the run folder -----------------------------------------------------------------------------


def run_identity(out: Path) -> str:
    """The run id of ``out`` (``run.json``), made and written if it has none: what every
    signature of the run's checkpoints carries (``training.signing``)."""
    run_id = signing.read_run_id(out)
    if run_id is None:
        run_id = signing.new_run_id()
        write_json(out / signing.RUN_FILE, {"run_id": run_id})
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


def check_out(out: Path, checkpoint: Path | None) -> None:
    """ConfigError unless ``out`` may take this run: a fresh run an empty folder, a resumed one
    its checkpoint's own run folder or an empty one (never two runs mixed in one folder)."""
    for folder in ("checkpoints", "tensorboard", "wandb"):  # what a run writes into
        if (out / folder).is_symlink():
            raise ConfigError(
                f"{out / folder} is a symbolic link, which swarm-env never writes through; "
                "remove it (a run makes its own folder)"
            )
    try:
        entries = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    except OSError:
        return  # not there yet (train makes it) or unreadable (the first write says so)
    if not entries:
        return
    shown = ", ".join(entries[:4]) + (", ..." if len(entries) > 4 else "")
    if checkpoint is None:
        raise ConfigError(
            f"--out {out} is not empty (it holds {shown}): a fresh run never mixes with another; "
            f"continue the run there with --resume {out}, or choose a new --out"
        )
    if signing.run_folder(checkpoint).resolve() != out.resolve():
        raise ConfigError(
            f"--out {out} is not empty (it holds {shown}) and is not the run folder of the "
            f"checkpoint {checkpoint}: resume into {signing.run_folder(checkpoint)} or into a "
            "new --out"
        )
