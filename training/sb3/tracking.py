"""Experiment tracking for ``swarm-env train``: TensorBoard and W&B, through SB3's logger.

Both trackers see the same scalars, the ones that pass through the model's SB3 logger:

- SB3's own (``rollout/ep_rew_mean``, ``rollout/ep_len_mean``, ``time/fps``, ``train/loss`` and
  the algorithm's other ``train/*`` values), at the steps where SB3 writes them: for PPO and
  A2C the end of each rollout (a rollout's ``train/*`` values, recorded by the update after it,
  are written with the next rollout's);
- the pipeline's, at the very steps of their CSV rows: ``progress/<column>`` for the columns of
  ``progress.csv`` (``steps_per_s``, ``env_steps_per_s``, ``episodes``, ``episode_return``,
  ``final_diameter``; the last two only when an episode ended since the row before) and
  ``eval/<column>`` for those of ``evaluations.csv`` (``policy_median``, ``random_median``,
  ``median_difference``, ``ci95_low``, ``ci95_high``).

``tensorboard: true`` writes ``DIR/tensorboard/run_1/`` (a resumed run goes on in it, and what
it had logged past the checkpoint is hidden first, as the CSVs are cut back to it:
``purge_tensorboard``). Both folders are made and opened by ``tensorboard_run`` as
``swarm_env.files.Folder``s (a link at either name is refused, not followed), and SB3's writer is
given a logger on the run folder's descriptor (``tensorboard_logger``: ``Folder.via``), so a
folder swapped for a link while the run trains receives every event and the link nothing;
``wandb: true`` adds a W&B output to the same logger (``wandb_output.WandbOutput``) and logs the
resolved config with the run (``wandb_session``: ``start_wandb`` before training,
``finish_wandb`` after it, marked failed when training raised).

The RLlib backend has no SB3 model, so ``trackers_logger`` gives it an SB3 logger of its own with
the same two outputs (TensorBoard's in ``DIR/tensorboard/run_<k>/``, named as SB3 names them):
its scalars then go through ``log_scalars`` exactly as the SB3 path's do.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = [
    "WANDB_PROJECT",
    "finish_wandb",
    "log_scalars",
    "purge_tensorboard",
    "start_wandb",
    "latest_tensorboard_run",
    "tensorboard_dir",
    "tensorboard_logger",
    "tensorboard_run",
    "trackers_logger",
    "wandb_session",
]

WANDB_PROJECT = "swarm-env"
"""The W&B project of a run when ``WANDB_PROJECT`` is not set."""


def tensorboard_dir(enabled: bool, out: Path) -> str | None:
    """SB3's ``tensorboard_log`` for a run into ``out``: ``out/tensorboard`` when ``enabled``
    and tensorboard imports; None otherwise (with a one-line note on stderr when it does not)."""
    if not enabled:
        return None
    try:
        import tensorboard as _  # noqa: F401
    except ImportError:
        from swarm_env.install import extra_hint

        print(
            "tensorboard: true, but tensorboard is not installed (it is in the train extra: "
            f"{extra_hint('train')}); training without it",
            file=sys.stderr,
        )
        return None
    return str(out / "tensorboard")


def log_scalars(logger, values: dict[str, Any], step: int) -> None:
    """Write ``values`` through the SB3 ``logger``'s outputs at ``step``, now (nothing when
    ``logger`` is None: a run without trackers).

    What SB3 has recorded since its last dump (a finished update's ``train/*`` values, say) is
    set aside and put back, so SB3's scalars keep the steps SB3 writes them at and ours get the
    steps of our CSV rows. Values that are None or "" (no episode ended) are left out.
    """
    kept = {k: v for k, v in values.items() if v is not None and v != ""}
    if logger is None or not kept:
        return
    pending = (
        dict(logger.name_to_value),
        dict(logger.name_to_count),
        dict(logger.name_to_excluded),
    )
    for table in (logger.name_to_value, logger.name_to_count, logger.name_to_excluded):
        table.clear()
    for key, value in kept.items():
        logger.record(key, value)
    logger.dump(step=step)  # clears the tables
    for table, saved in zip(
        (logger.name_to_value, logger.name_to_count, logger.name_to_excluded), pending, strict=True
    ):
        table.update(saved)


def start_wandb(config: dict[str, Any], name: str, out: Path):
    """A W&B run for a training run into ``out``, ``config`` (the resolved config) its config.

    The mode (``online``, ``offline``, ``disabled``) and the rest are W&B's environment variables
    (``WANDB_MODE``, ``WANDB_ENTITY``...). The run's files go in ``out/wandb/`` unless
    ``WANDB_DIR`` is set; its project is ``WANDB_PROJECT`` or ``swarm-env``. A ValueError with
    W&B's message when it cannot start (no API key for an online run, say).
    """
    import wandb

    options: dict[str, Any] = {}
    if not os.environ.get("WANDB_DIR"):
        options["dir"] = str(out)
    if not os.environ.get("WANDB_PROJECT"):
        options["project"] = WANDB_PROJECT
    try:
        return wandb.init(name=name, job_type="train", config=config, **options)
    except wandb.Error as err:
        raise ValueError(f"wandb: {err}".splitlines()[0]) from None


def finish_wandb(run, exit_code: int = 0) -> None:
    """Finish the W&B ``run`` and wait until its files are complete (``wandb.teardown``: an
    offline run's ``.wandb`` file is still being written when ``run.finish`` returns). The next
    run in this process starts a fresh W&B session, which reads the ``WANDB_*`` variables anew."""
    import wandb

    run.finish(exit_code=exit_code)
    wandb.teardown(exit_code=exit_code)


@contextmanager
def wandb_session(enabled: bool, config: dict[str, Any], name: str, out: Path) -> Iterator:
    """The W&B run of a training run (``start_wandb``), or None when not ``enabled``; finished
    on leaving, with exit code 1 when the body raised (Ctrl-C included), so its files are
    complete either way. A ``training.sb3.rules.ConfigError`` when it cannot start."""
    if not enabled:
        yield None
        return
    from training.sb3.rules import ConfigError

    try:
        run = start_wandb(config, name, out)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    try:
        yield run
    except BaseException:
        finish_wandb(run, exit_code=1)
        raise
    finish_wandb(run)


def _latest_run(folder) -> int:
    """The greatest ``k`` of the names ``run_<k>`` in the ``tensorboard`` Folder (any kind of
    name counts, as SB3's ``get_latest_run_id`` counts them); 0 when there is none."""
    numbers = [int(n[4:]) for n in folder.names() if n.startswith("run_") and n[4:].isdigit()]
    return max(numbers, default=0)


def tensorboard_run(run, resumed: bool):
    """``tensorboard/run_<k>`` of the run folder ``run`` (a ``swarm_env.files.Folder``), made if
    needed and opened as a Folder, never through a link (``UnsafeFile``, a one-line
    ValueError): ``k`` as SB3 picks it for ``tb_log_name="run"``, the next free one for a fresh
    run, the latest (1 when there is none) for a resumed one."""
    with run.sub("tensorboard", create=True) as board:
        latest = _latest_run(board)
        number = max(latest, 1) if resumed else latest + 1
        return board.sub(f"run_{number}", create=True)


def latest_tensorboard_run(run):
    """The latest ``tensorboard/run_<k>`` already in the run folder ``run`` (a Folder), opened
    as a Folder (a link refused, ``UnsafeFile``); None when there is none: what a resumed run
    purges (``purge_tensorboard``), whether or not it logs to TensorBoard itself."""
    if run.lstat("tensorboard") is None:
        return None
    with run.sub("tensorboard") as board:  # a link or a file: refused, never followed
        latest = _latest_run(board)
        return board.sub(f"run_{latest}") if latest else None


def tensorboard_logger(folder):
    """An SB3 logger writing TensorBoard events (SB3's ``configure(..., ["tensorboard"])``, the
    outputs SB3 gives itself at ``verbose=0``) into the Folder ``folder`` through its descriptor
    (``Folder.via``); the folder is kept open with the logger."""
    from stable_baselines3.common.logger import configure

    logger = configure(folder.via, ["tensorboard"])
    logger.swarm_env_folder = folder  # the descriptor the writer's path goes through
    return logger


def purge_tensorboard(folder, steps: int) -> None:
    """Hide from TensorBoard what the run folder ``folder`` (``tensorboard/run_<k>`` opened by
    ``tensorboard_run``, where a resumed run goes on; None: nothing to do) holds past agent step
    ``steps``, the checkpoint a run resumes from: the scalars its CSVs no longer hold once cut
    back to it. A small event file of its own holds a START marker at ``steps + 1`` (torch's
    ``SummaryWriter(purge_step=...)``), and TensorBoard's reader drops every event read before
    it at or past that step. Call it before the resumed run opens its writer, so that the
    marker's file sorts before the new events'. Nothing to do in a folder without events, or
    without TensorBoard."""
    if folder is None or not folder.names():
        return
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return
    SummaryWriter(log_dir=folder.via, purge_step=steps + 1).close()


def trackers_logger(tensorboard: bool, wandb_run, out: Path, resumed: bool, board=None):
    """An SB3 logger writing to the trackers of a run into ``out``, for a backend without an
    SB3 model of its own; None when there is no tracker (``tensorboard`` off or not installed,
    no ``wandb_run``). TensorBoard's folder is ``board`` (``tensorboard_run`` of the run folder,
    opened by the caller) or else ``out/tensorboard/run_<k>`` opened here the same way: the
    next free ``k`` for a fresh run, the latest (1 when there is none) for a resumed one."""
    from stable_baselines3.common.logger import Logger, TensorBoardOutputFormat

    from swarm_env.files import Folder

    outputs = []
    if board is None and tensorboard_dir(tensorboard, out) is not None:
        with Folder.open(out) as run:
            board = tensorboard_run(run, resumed)
    if board is not None:
        outputs.append(TensorBoardOutputFormat(board.via))
    if wandb_run is not None:
        from training.sb3.wandb_output import WandbOutput

        outputs.append(WandbOutput(wandb_run))
    if not outputs:
        return None
    logger = Logger(folder=None, output_formats=outputs)
    logger.swarm_env_folder = board  # the descriptor the writer's path goes through
    return logger
