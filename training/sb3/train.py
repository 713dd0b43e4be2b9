"""Train a direction policy with Stable-Baselines3: one readable pipeline, top to bottom.

``swarm-env train --config FILE [--setting NAME] [--set key=value ...] --out DIR`` calls
``train(config, out)``. What it writes to ``DIR``:

==========================  ======================================================================
``model.zip``               the final model (SB3 zip; its ``swarm_env`` attribute holds ``algo``,
                            the resolved environment options and the actor's activation, layer
                            sizes and features extractor, so ``ModelPolicy.load`` and
                            ``swarm-env evaluate --policy DIR/model.zip`` need nothing else and
                            unpickle nothing), written after the final row of
                            ``progress.csv`` and before the final evaluation
``run.json``                the run's random id (made by its first ``train``), which every
                            signature of its zips carries
``config.yaml``             the resolved config (every field, defaults filled, overrides applied)
``imitation.csv``           with ``imitate``: a row per DAgger iteration before the first step
                            (``training.sb3.imitation``: the labels, the loss, the agreement with
                            the teacher)
``progress.csv``            a row every ``log_every`` agent steps: ``timesteps``, ``wall_s``,
                            ``steps_per_s`` (agent steps per second of training, learning
                            included), ``env_steps_per_s`` (agent steps per second spent in the
                            vector env), ``episodes``, ``episode_return`` (mean over the slots'
                            episodes that ended since the last row), ``final_diameter`` (their
                            mean final normalised diameter)
``evaluations.csv``         a row per evaluation: the policy and ``random`` on ``eval_runs``
                            fresh starts (the topology study's runner, ``eval_seed``), median
                            final diameter of each, the paired median difference and its 95%
                            bootstrap interval
``evaluation.json``         the final evaluation beside ``ballistic``, ``tumble``, ``centroid``
                            (``baselines.experiments.evaluate``: medians, intervals, the gap closed)
``checkpoints/``            ``step_<timesteps>.zip`` every ``checkpoint_every`` agent steps (at
                            the first rollout boundary after each multiple), and
                            ``interrupted_<timesteps>.zip`` on Ctrl-C (at the current rollout's
                            start: the part collected since is discarded); each written
                            atomically, so a killed run leaves its last checkpoint whole
``*.zip.sig``               beside every zip: its HMAC-SHA256 under this user's key, over its
                            bytes, the run id, its name and step (``training.policy.signing``),
                            which ``resume`` checks
``train.json``              wall time, steps, throughput, the command, the versions
``learning_curve.png``      training episodes' final diameter and the evaluations against steps
``tensorboard/``            with ``tensorboard: true``: SB3's scalars and the CSVs' columns
                            (``progress/*``, ``eval/*`` at their rows' steps) in ``run_1/``
                            (``training.sb3.tracking``: both folders opened once, never through a
                            link); ``tensorboard --logdir DIR/tensorboard``
``wandb/``                  with ``wandb: true``: the W&B run of the same scalars and the
                            config (unless ``WANDB_DIR`` is set; ``WANDB_MODE=offline``: on
                            disk only, ``wandb sync`` uploads it later)
==========================  ======================================================================

``resume=PATH`` (a checkpoint, or a training folder: its newest checkpoint, or its ``model.zip``
when that has at least as many steps, e.g. a finished run given a larger ``total_timesteps``)
continues a run to its ``total_timesteps``. Resuming uses SB3's ``load``, which unpickles the
file: a checkpoint is code as much as data, so ``resume`` refuses one that does not carry this
user's signature unless ``trust_checkpoint=True`` (``--trust-checkpoint``); it reads the file
once, checks those bytes and loads the model from them. ``out`` must be new or empty for a fresh
run, and the checkpoint's own run folder (or new or empty) for a resumed one; a resume refuses
a config that differs from the checkpoint's in anything but ``RESUME_MAY_CHANGE``. The CSVs in
``out`` are cut back to the checkpoint's step (rows logged after it are dropped, rewritten
atomically) and go on from there, ``wall_s`` and ``episodes`` continuing from the last row
kept, so their step columns are those of an uninterrupted run. The swarms' states are not in a
checkpoint: a resumed run starts fresh episodes, so it is not bit-identical to an uninterrupted
one. A run from scratch is: same config and seed, same model
(``tests/training/sb3/test_training.py``).

The run folder is opened once, when it is locked (``swarm_env.run.results.out_folder``: its own
name must not be a symbolic link), and so is ``checkpoints/`` (when it is there, or on the first
checkpoint): every file, checkpoint and signature is written relative to those descriptors
(``Folder.via`` paths), so a folder swapped for a link while the run trains receives nothing. A
link, a FIFO or a device at any name the run reads (``run.json``, ``*.sig``, the CSVs,
``checkpoints/*.zip``) is refused in one line or, where the run writes the name anew, replaced;
nothing is ever waited on or followed.
"""

from __future__ import annotations

import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env.files import Folder, UnsafeFile
from swarm_env.run.results import (
    OutputError,
    _culprit,
    out_folder,
    prepare_out_dir,
    release_out_dir,
    write_json,
    write_text,
)
from training.policy import signing
from training.policy.model_file import (
    META_KEY,
    algorithm_class,
    env_options,
)
from training.policy.model_policy import ModelPolicy, describe_actor, load_model
from training.sb3 import tracking
from training.sb3.checkpoints import (
    Checkpoints,
    atomic_save,
    find_checkpoint,
    load_init,
    read_resumable,
    remove_partials,
    signing_key,
)
from training.sb3.config import TrainConfig
from training.sb3.envs import make_training_env
from training.sb3.monitor import TrainingMonitor
from training.sb3.rules import ConfigError
from training.sb3.run_logs import (
    EVAL_FIELDS,
    CsvLog,
    Evaluator,
    check_out,
    check_same_training,
    cut_log,
    cut_logs,
    inside,
    run_identity,
    write_eval_rows,
)

__all__ = ["train"]

# -- the pipeline -------------------------------------------------------------------------------


RESUME_MAY_CHANGE = (
    "total_timesteps",
    "checkpoint_every",
    "log_every",
    "eval_every",
    "eval_runs",
    "eval_rounds",
    "eval_group",
    "eval_seed",
    "tensorboard",
    "wandb",
    "torch_threads",
)
"""The config keys a resumed run may change (they are applied as they are recorded); every
other key is what the model trains with, so ``--resume`` refuses a change to it."""


def _training_config(resolved: dict) -> dict:
    """The part of a resolved config a resumed run keeps (stored in every checkpoint), in the
    form the zip's JSON gives back."""
    import json

    kept = {k: v for k, v in resolved.items() if k not in (*RESUME_MAY_CHANGE, "setting")}
    return json.loads(json.dumps(kept))


def _resume_point(resume, meta: dict, trust_checkpoint: bool, config: dict):
    """``(checkpoint, its bytes)`` to resume from: read once, signed (or trusted), of this
    config's algo and options, and trained with this config's hyperparameters (ValueError /
    ConfigError naming the difference)."""
    checkpoint = find_checkpoint(resume)
    blob, saved = read_resumable(checkpoint, trust_checkpoint)  # ValueError if not
    same = saved.get("full_radius", False) == meta["full_radius"]
    if saved["algo"] != meta["algo"] or saved["env"] != meta["env"] or not same:
        raise ConfigError(
            f"checkpoint {checkpoint} was trained with algo {saved['algo']!r} and env "
            f"{saved['env']}; this config has algo {meta['algo']!r} and env {meta['env']}"
        )
    check_same_training(checkpoint, saved.get("config"), config, RESUME_MAY_CHANGE)
    return checkpoint, blob


def _make_model(cfg: TrainConfig, venv, meta: dict, resumed: tuple | None, tensorboard):
    """The model to train: loaded from the checkpoint's bytes (``resumed``: ``(path, bytes)``,
    read and checked before; the file is not opened again), seeded for its step, or a new one
    (with ``init``, its weights; ``policy_kwargs.log_std_init``, when set, replaces the initial
    model's ``log_std``)."""
    import torch

    if resumed is not None:
        checkpoint, blob = resumed
        model = load_model(checkpoint, env=venv, blob=blob, tensorboard_log=tensorboard)
        model.set_random_seed(cfg.seed + model.num_timesteps)
        return model
    try:
        model = algorithm_class(cfg.algo)(
            cfg.policy,
            venv,
            seed=cfg.seed,
            device="cpu",
            verbose=0,
            tensorboard_log=tensorboard,
            **_resolve_hyperparams(cfg, meta["env"]),
        )
    except (TypeError, ValueError, AssertionError, KeyError) as err:
        raise ConfigError(f"hyperparams: {cfg.algo.upper()} rejects them: {err}") from None
    if cfg.init:
        load_init(model, cfg.init, cfg.algo)
        log_std = (cfg.hyperparams.get("policy_kwargs") or {}).get("log_std_init")
        if log_std is not None and hasattr(model.policy, "log_std"):  # the config's noise wins
            with torch.no_grad():
                model.policy.log_std.fill_(float(log_std))
    return model


def _summary(cfg, setting, model, venv, done, train_seconds, checkpoint, command, final) -> dict:
    """The ``train.json`` summary."""
    steps = model.num_timesteps - done
    return {
        "setting": setting,
        "algo": cfg.algo,
        "vec_env": cfg.vec_env,
        "num_envs": venv.num_envs,
        "timesteps": int(model.num_timesteps),
        "trained_timesteps": int(steps),
        "train_seconds": round(train_seconds, 2),
        "steps_per_s": round(steps / max(train_seconds, 1e-9), 1),
        "env_seconds": round(venv.env_seconds, 2),
        "env_steps_per_s": round(steps / max(venv.env_seconds, 1e-9), 1),
        "resumed_from": str(checkpoint) if checkpoint else None,
        "command": command,
        "seed": cfg.seed,
        "final_evaluation": final["comparison"]["groups"],
        "gap_closed": final["comparison"].get("gap_closed"),
        "versions": _versions(),
    }


def train(
    cfg: TrainConfig,
    out: str | Path,
    setting: str = "",
    resume: str | Path | None = None,
    progress: bool = True,
    command: str | None = None,
    trust_checkpoint: bool = False,
) -> dict[str, Any]:
    """Train ``cfg`` into the run folder ``out`` (what ``swarm-env train`` runs; the module
    docstring says what the folder holds).

    Args:
        cfg: a validated config (``training.sb3.config_file.load_config`` or ``validate``).
        out: the run folder: created, or an empty one (or the resumed run's own folder).
        setting: the name of the config's setting, recorded in ``train.json``.
        resume: a checkpoint zip to go on from, or a run folder (its newest checkpoint, or its
            ``model.zip`` when that has at least as many steps); None to start afresh.
        progress: whether to show a progress bar on stderr.
        command: the command line recorded in the run's manifest, or None.
        trust_checkpoint: resume from a checkpoint this user's ``swarm-env train`` did not
            sign (resuming unpickles it: only for a file you trust).

    Returns:
        The ``train.json`` summary: the config, the timings, the final evaluation.

    Raises:
        ValueError: a missing or corrupt checkpoint, one not signed by this user (unless
            ``trust_checkpoint``), or one trained on other options than ``cfg``.
        ConfigError: ``out`` is not a folder a run may use (another's, a link, a FIFO), or
            ``cfg.wandb`` is on and the W&B run cannot start.
        OutputError: writing in ``out`` failed midway (a full disk, a folder made read-only);
            what the run wrote so far stays, and ``resume`` goes on from it.
    """
    import torch
    import yaml

    out = Path(out)
    resolved = {"setting": setting, **cfg.to_dict()}
    meta = {
        "algo": cfg.algo,
        "env": env_options(cfg.env),
        "full_radius": cfg.full_radius,
        "setting": setting,
        "format": 2,
        **({"sizes": cfg.sizes} if cfg.sizes else {}),
        "config": _training_config(resolved),
    }
    resumed = None
    if resume is not None:
        resumed = _resume_point(resume, meta, trust_checkpoint, meta["config"])
    try:
        prepare_out_dir(out)  # locked (again, under the CLI) until this run ends
    except ValueError as err:
        raise ConfigError(str(err)) from None
    checkpoints = None
    try:
        run = out_folder(out)  # opened once, when locked: every name below goes through it
        check_out(out, None if resumed is None else resumed[0], run)
        checkpoints = Checkpoints(run)  # UnsafeFile (a ValueError) for a link
        key = signing_key()
        remove_partials(run, checkpoints.folder)
        fresh = resumed is None and run.lstat(signing.RUN_FILE) is None
        run_id = run_identity(run)
        torch.set_num_threads(cfg.torch_threads)
        write_text(inside(run) / "config.yaml", yaml.safe_dump(resolved, sort_keys=False))
        try:
            with tracking.wandb_session(cfg.wandb, resolved, setting or out.name, out) as wb:
                return _train(
                    cfg,
                    (out, run, checkpoints),
                    setting,
                    meta,
                    resumed,
                    (key, run_id),
                    progress,
                    command,
                    wb,
                )
        except ConfigError:  # refused before any step (the model or init): the folder stays free
            if fresh:
                for name in (signing.RUN_FILE, "config.yaml"):
                    run.unlink(name)
            raise
    except UnsafeFile as err:  # a link or a FIFO where the run writes: one line
        raise ConfigError(str(err)) from None
    except OSError as err:  # a full disk, a folder made read-only: one line, no traceback
        raise OutputError(
            f"cannot write {_culprit(err)} in {out}: {err.strerror or err}; what the run wrote "
            f"so far is there (resume with --resume {out})"
        ) from None
    finally:
        if checkpoints is not None:
            checkpoints.close()
        release_out_dir(out)


def _train(cfg, where, setting, meta, resumed, signer, progress, command, wandb_run) -> dict:
    """``train`` from the environment on, with the W&B run (or None) started; ``where``: the
    run folder's path, its ``Folder`` and its ``Checkpoints``."""
    out, run, checkpoints = where
    key, run_id = signer
    checkpoint = None if resumed is None else resumed[0]
    venv = make_training_env(cfg)
    wall, episodes = 0.0, 0
    board_path = tracking.tensorboard_dir(cfg.tensorboard, out)  # SB3's tensorboard_log, as before
    model = _make_model(cfg, venv, meta, resumed, board_path)
    done = model.num_timesteps
    remaining = max(cfg.total_timesteps - done, 0)
    # tensorboard/run_<k>, opened once (a link there refused): the one a resume purges, and the
    # one SB3 writes into, through its descriptor
    board = tracking.latest_tensorboard_run(run) if checkpoint is not None else None
    if board_path is not None and remaining and board is None:
        board = tracking.tensorboard_run(run, resumed=checkpoint is not None)
    try:
        logs = board if board_path is not None and remaining else None  # SB3's events go here
        state = (checkpoint, model, venv, board, logs, done, remaining)
        return _learn(
            cfg,
            where,
            setting,
            meta,
            state,
            (key, run_id),
            progress,
            command,
            wandb_run,
            (wall, episodes),
        )
    finally:
        if board is not None:
            board.close()


def _learn(cfg, where, setting, meta, state, signer, progress, command, wandb_run, clock):
    """``_train`` once the model is made and the TensorBoard folder (or None) is open."""
    out, run, checkpoints = where
    checkpoint, model, venv, board, logs, done, remaining = state
    key, run_id = signer
    wall, episodes = clock
    if checkpoint is not None:
        wall, episodes = cut_logs(out, done, run)
        tracking.purge_tensorboard(board, done)  # before learn() opens SB3's writer
    if logs is not None:
        model.set_logger(tracking.tensorboard_logger(logs))
    meta["actor"] = describe_actor(model)
    setattr(model, META_KEY, meta)
    evaluator = Evaluator(cfg, meta)
    imitation = None
    if cfg.imitate and checkpoint is None:  # a resumed model has imitated already
        from training.sb3.imitation import imitate

        imitation = imitate(model, venv, cfg, inside(run), progress)
    start = time.perf_counter()
    # The CSVs' clock: a resumed run goes on from the last row it kept.
    monitor = TrainingMonitor(
        cfg,
        out,
        run,
        checkpoints,
        evaluator,
        checkpoint is not None,
        progress,
        start - wall,
        key,
        run_id,
        episodes,
        wandb_run,
    )
    from baselines.experiments.evaluate import COMPARED

    train_seconds = None
    try:
        if remaining:
            callback: Any = monitor
            if cfg.guide:
                from training.sb3.guide import guide_callback

                callback = [monitor, guide_callback(cfg, meta["env"])]
            model.learn(
                total_timesteps=remaining,
                callback=callback,
                reset_num_timesteps=checkpoint is None,
                tb_log_name="run",
            )
        train_seconds = time.perf_counter() - start
        learned = hasattr(monitor, "progress")
        if learned and model.num_timesteps > monitor.last[0]:  # the final row
            monitor.log_row()
        # The model before its final evaluation: an evaluation that fails leaves it saved.
        atomic_save(model, inside(run) / "model.zip", key, run_id)
        if learned:
            final = monitor.evaluate_now(COMPARED, final=True)
        else:  # nothing left to learn
            final = evaluator(ModelPolicy.from_model(model, meta, label="model"), COMPARED)
            _final_rows_if_missing(out, run, done, start - wall, final)
    except KeyboardInterrupt:
        monitor.close()  # ends the progress bar's line first
        if hasattr(monitor, "collecting"):
            model.num_timesteps = monitor.resume_point()  # the collected part is discarded
        steps = model.num_timesteps
        atomic_save(model, checkpoints.path(f"interrupted_{steps:010d}.zip"), key, run_id)
        raise
    finally:
        if remaining and hasattr(model, "_logger"):  # `learn` configured it: close its files
            model.logger.close()
    monitor.close()
    evaluation = {k: v for k, v in final.items() if k not in ("per_run", "series")}
    write_json(inside(run) / "evaluation.json", evaluation)
    summary = _summary(cfg, setting, model, venv, done, train_seconds, checkpoint, command, final)
    if imitation is not None:
        summary["imitation"] = imitation
    write_json(inside(run) / "train.json", summary)
    from training.sb3.figures import plot_learning_curve

    plot_learning_curve(out, inside(run) / "learning_curve.png")
    venv.close()
    return summary


def _final_rows_if_missing(out: Path, run: Folder, steps: int, start_wall: float, final: dict):
    """The final evaluation's rows, for a resume with nothing left to learn whose
    ``evaluations.csv`` has none at ``steps`` (a run stopped between saving ``model.zip`` and
    writing them); nothing when they are there (a finished run evaluated again)."""
    at, shown = inside(run) / "evaluations.csv", out / "evaluations.csv"
    cut = cut_log(at, EVAL_FIELDS, steps, shown)
    if cut.last and cut.last[0] == str(steps):
        return
    log = CsvLog(at, EVAL_FIELDS, True, shown)
    try:
        write_eval_rows(log, None, steps, start_wall, final)
    finally:
        log.close()


def _resolve_hyperparams(cfg: TrainConfig, env: dict) -> dict[str, Any]:
    """``cfg.hyperparams`` with a features extractor's name replaced by the class, its
    arguments filled in from the environment options."""
    hyper = dict(cfg.hyperparams)
    kwargs = dict(hyper.get("policy_kwargs") or {})
    name = kwargs.get("features_extractor_class")
    if isinstance(name, str):
        import training.features as features
        from swarm_env.task.observations import make_encoding

        frame = make_encoding(env["obs_mode"], env["n_agents"], max_neighbors=env["max_neighbors"])
        kwargs["features_extractor_class"] = getattr(features, name)
        kwargs["features_extractor_kwargs"] = {  # the network's own (NeighbourSet's hidden) kept
            **(kwargs.get("features_extractor_kwargs") or {}),
            "frame_size": frame.frame_size,
            "history": env["history"],
            "dim": env["dim"],
        }
        hyper["policy_kwargs"] = kwargs
    return hyper


def versions(**backend: str) -> dict[str, str]:
    """The versions ``train.json`` records: Python, swarm_env, the backend's (given, e.g.
    ``stable_baselines3=...``), torch, gymnasium and numpy."""
    import gymnasium
    import torch

    import swarm_env

    return {
        "python": platform.python_version(),
        "swarm_env": swarm_env.__version__,
        **backend,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
    }


def _versions() -> dict[str, str]:
    import stable_baselines3

    return versions(stable_baselines3=stable_baselines3.__version__)
