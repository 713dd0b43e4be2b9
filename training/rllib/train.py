"""Train a direction policy with Ray RLlib: PPO on the new API stack, one policy for all agents.

``swarm-env train --config training/configs/rllib_ppo.yaml --setting S --out DIR`` comes here
(``training.commands`` dispatches on ``algo: rllib_ppo``) and calls ``train_rllib(config, out)``.
The environment is ``swarm_env.parallel_env(**config.env)`` behind RLlib's
``ParallelPettingZooEnv``; every agent maps to the module ``"shared"``; ``num_env_runners`` Ray
actors step it (``address``: join a running Ray cluster, else a local Ray is started). What it
writes to ``DIR``:

==========================  ======================================================================
``config.yaml``             the resolved config
``progress.csv``            a row per iteration, the SB3 path's columns from RLlib's results:
                            ``timesteps`` (agent steps sampled so far: the sum over agents of
                            ``env_runners/num_agent_steps_sampled``), ``wall_s``, ``steps_per_s``
                            (the iteration's agent steps over ``time_this_iter_s``: sampling and
                            learning), ``env_steps_per_s`` (the same steps over
                            ``timers/env_runner_sampling_timer``: the wall time of sampling, the
                            runners in parallel, inference included), ``episodes`` (episodes
                            ended so far, ``env_runners/num_episodes`` summed), ``episode_return``
                            (the mean over agents of ``env_runners/agent_episode_returns_mean``:
                            one agent's return, as the SB3 column; RLlib smooths it over the
                            last 100 episodes), ``final_diameter`` (the mean normalised diameter
                            at the end of the episodes of the iteration, logged by this module's
                            callback; empty when none ended)
``checkpoints/iter_<K>``    ``algo.save_to_path`` every ``checkpoint_every`` iterations and at the
                            end (and on Ctrl-C), each with ``swarm_env.json`` (steps, options)
                            and ``swarm_env_manifest.json`` (every file's SHA-256), the manifest
                            signed like the SB3 zips (``training.policy.signing``): RLlib's
                            checkpoints hold pickles, so ``--resume`` refuses an unsigned or
                            changed one unless ``--trust-checkpoint``
``policy_numpy.npz/.json``  the shared actor as numpy arrays (``training.policy.numpy_policy``):
                            what ``swarm-env evaluate --policy DIR`` runs, without Ray or torch;
                            written at each evaluation and at the end
``evaluations.csv``         a row per evaluation against ``random`` (``training.sb3.run_logs``, the
                            SB3 path's columns): every ``eval_every`` agent steps, after the
                            first iteration that reaches a multiple, and the final one
``evaluation.json``         the final evaluation beside ``ballistic``, ``tumble``, ``centroid``
``train.json``              wall time, steps, throughput, the command, the versions
``tensorboard/``            with ``tensorboard: true``: in ``run_1/`` (a resumed run goes on in
                            it), at each iteration's agent steps, the ``RLLIB_SCALARS`` of its
                            result and the CSVs' columns (``progress/*``, ``eval/*`` at their
                            rows' steps; ``training.sb3.tracking``)
``wandb/``                  with ``wandb: true``: the W&B run of the same scalars and the config
                            (unless ``WANDB_DIR`` is set)
==========================  ======================================================================

``resume=DIR`` restores the newest ``checkpoints/iter_<K>`` (``algo.restore_from_path``: the
module, the optimiser and the env runners' connector states) and trains on to ``iterations``;
``progress.csv`` and ``evaluations.csv`` are cut back to the checkpoint's steps first. Needs the
``rllib`` extra.

Checkpoints never pass through a path of the run folder that a link could redirect. A save goes
into a private temporary folder outside the run (Ray writes it), then is copied by descriptors
into a fresh hidden folder of ``checkpoints/`` (opened once, never through a link) and renamed
into place; an older folder of that name is removed by descriptors (``rmtree`` with ``dir_fd``).
A resume copies the checkpoint into a private temporary folder the same way, reading every name
without following a link or waiting on a FIFO and counting the bytes against
``MAX_CHECKPOINT_BYTES`` (and ``MAX_CHECKPOINT_FILES``) before and while it copies: a checkpoint
over the bound (a 1 GiB sparse file) is refused before anything is copied; the copy is what is
checked and what RLlib restores.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import ray

from swarm_env.files import UnsafeFile
from swarm_env.run.cluster import check_address
from swarm_env.run.results import (
    OutputError,
    _culprit,
    out_folder,
    prepare_out_dir,
    release_out_dir,
    write_json,
    write_text,
)
from training.policy import numpy_policy, signing
from training.policy.model_file import env_options
from training.rllib.algorithm import (
    MODULE_ID,
    build_config,
    check_hyperparams,
    export_actor,
    start_ray,
)
from training.rllib.checkpoints import (
    find_rllib_checkpoint,
    private_checkpoint,
    save_checkpoint,
)
from training.rllib.config import RllibConfig
from training.sb3 import tracking
from training.sb3.rules import ConfigError
from training.sb3.run_logs import (
    EVAL_FIELDS,
    PROGRESS_FIELDS,
    CsvLog,
    Evaluator,
    check_out,
    check_same_training,
    cut_logs,
    inside,
    run_identity,
    write_eval_rows,
    write_progress_row,
)

__all__ = ["RLLIB_SCALARS", "train_rllib"]

RESUME_MAY_CHANGE = (
    "iterations",
    "total_timesteps",
    "checkpoint_every",
    "eval_every",
    "eval_runs",
    "eval_rounds",
    "eval_group",
    "eval_seed",
    "tensorboard",
    "wandb",
    "torch_threads",
    "num_env_runners",
)
"""The config keys a resumed run may change (applied as recorded); ``--resume`` refuses a
change to any other (what the module trains with)."""


def _training_config(resolved: dict) -> dict:
    """The part of a resolved config a resumed run keeps (in every checkpoint's state)."""
    kept = {k: v for k, v in resolved.items() if k not in (*RESUME_MAY_CHANGE, "setting")}
    return json.loads(json.dumps(kept))


# -- the pipeline -------------------------------------------------------------------------------


def _row(result: dict, state: dict, start_wall: float) -> tuple[list, int]:
    """The ``progress.csv`` row of one ``algo.train()`` result; and the iteration's agent steps."""
    runners = result.get("env_runners", {})
    steps = int(sum((runners.get("num_agent_steps_sampled") or {}).values()))
    episodes = int(runners.get("num_episodes", 0) or 0)
    state["timesteps"] += steps
    state["episodes"] += episodes
    iter_s = float(result.get("time_this_iter_s") or 0.0)
    sample_s = float((result.get("timers") or {}).get("env_runner_sampling_timer") or 0.0)
    returns = list((runners.get("agent_episode_returns_mean") or {}).values())
    diameter = runners.get("final_diameter") if episodes else None

    def num(x):
        return "" if x is None or not np.isfinite(x) else round(float(x), 6)

    row = [
        state["timesteps"],
        round(time.perf_counter() - start_wall, 3),
        round(steps / iter_s, 1) if iter_s else "",
        round(steps / sample_s, 1) if sample_s else "",
        state["episodes"],
        num(float(np.mean(returns)) if returns else None),
        num(diameter),
    ]
    return row, steps


def train_rllib(
    cfg: RllibConfig,
    out: str | Path,
    setting: str = "",
    resume: str | Path | None = None,
    progress: bool = True,
    command: str | None = None,
    address: str | None = None,
    trust_checkpoint: bool = False,
) -> dict[str, Any]:
    """Train ``cfg`` (validated: ``training.rllib.config.load_rllib_config``) into ``out``;
    returns the ``train.json`` summary. See the module docstring.

    ValueError before any work for an unreachable ``address``, a checkpoint that is missing,
    unsigned (unless ``trust_checkpoint``) or of other options, and ConfigError for
    hyperparameters ``PPOConfig.training`` does not take, or when ``cfg.wandb`` is on and the
    W&B run cannot start."""
    import shutil

    out = Path(out)
    meta = {
        "algo": cfg.algo,
        "env": env_options(cfg.env),
        "full_radius": cfg.full_radius,
        "setting": setting,
    }
    check_hyperparams(cfg)
    resolved = {"setting": setting, **cfg.to_dict()}
    checkpoint, saved, restore = None, None, None
    if resume is not None:
        checkpoint = find_rllib_checkpoint(resume)
        restore, saved = private_checkpoint(checkpoint, trust_checkpoint)
    try:
        if saved is not None:
            _check_saved(checkpoint, saved, meta, cfg, _training_config(resolved))
        if address:
            check_address(address)
        config = build_config(cfg)
        try:
            prepare_out_dir(out)  # locked (again, under the CLI) until this run ends
        except ValueError as err:
            raise ConfigError(str(err)) from None
        try:
            run = out_folder(out)  # opened once, when locked: every name below goes through it
            check_out(out, checkpoint, run)
            resumed = None if checkpoint is None else (checkpoint, saved, restore)
            return _run(
                cfg,
                (out, run),
                setting,
                config,
                meta,
                resolved,
                resumed,
                progress,
                command,
                address,
            )
        except UnsafeFile as err:  # a link or a FIFO where the run writes: one line
            raise ConfigError(str(err)) from None
        except OSError as err:  # a full disk, a folder made read-only: one line
            raise OutputError(
                f"cannot write {_culprit(err)} in {out}: {err.strerror or err}; what the run "
                f"wrote so far is there (resume with --resume {out})"
            ) from None
        finally:
            release_out_dir(out)
    finally:
        if restore is not None:
            shutil.rmtree(restore.parent, ignore_errors=True)


def _check_saved(checkpoint: Path, saved: dict, meta: dict, cfg, fixed: dict) -> None:
    """ConfigError unless the checkpoint's state was trained on this config's options and
    hyperparameters (those a resume may not change)."""
    if saved["env"] != meta["env"] or saved.get("full_radius") != cfg.full_radius:
        raise ConfigError(
            f"checkpoint {checkpoint} was trained with env {saved['env']}; "
            f"this config has env {meta['env']}"
        )
    check_same_training(checkpoint, saved.get("config"), fixed, RESUME_MAY_CHANGE)


def _run(cfg, where, setting, config, meta, resolved, resumed, progress, command, address):
    """``train_rllib`` once ``out`` is locked and may take the run (``where``: ``(out, its
    Folder)``): ``resumed`` is ``(checkpoint, its state, the checked private copy to restore)``
    or None."""
    import torch
    import yaml

    out, run = where

    try:
        key = signing.load_key(create=True)
    except (OSError, ValueError) as err:
        print(f"warning: checkpoints will not be signed ({err})", file=sys.stderr)
        key = None
    run_id = run_identity(run)
    if run.lstat("checkpoints") is not None:
        with run.sub("checkpoints") as checkpoints:
            for name in checkpoints.names():  # of a killed save: removed by descriptors
                if name.startswith(".iter_") and name.endswith(".partial"):
                    checkpoints.remove(name)
    write_text(inside(run) / "config.yaml", yaml.safe_dump(resolved, sort_keys=False))
    torch.set_num_threads(cfg.torch_threads)
    state = {
        "iteration": 0,
        "timesteps": 0,
        "episodes": 0,
        "env": meta["env"],
        "full_radius": cfg.full_radius,
        "config": _training_config(resolved),
    }
    checkpoint, restore = None, None
    board = None  # tensorboard/run_<k>, opened once (a link there refused)
    if resumed is not None:
        checkpoint, saved, restore = resumed
        state.update({k: saved[k] for k in ("iteration", "timesteps", "episodes")})
        board = tracking.latest_tensorboard_run(run)
        tracking.purge_tensorboard(board, state["timesteps"])  # before the logger opens its writer
    if tracking.tensorboard_dir(cfg.tensorboard, out) is None:  # off, or not installed
        if board is not None:
            board.close()
            board = None
    elif board is None:
        board = tracking.tensorboard_run(run, resumed is not None)
    try:
        with tracking.wandb_session(cfg.wandb, resolved, setting or out.name, out) as wandb_run:
            logger = tracking.trackers_logger(
                board is not None, wandb_run, out, resumed is not None, board=board
            )
            try:
                done = _train(
                    cfg,
                    (out, run),
                    config,
                    meta,
                    state,
                    restore,
                    (key, run_id),
                    progress,
                    address,
                    logger,
                )
            finally:
                if logger is not None:
                    logger.close()
    finally:
        if board is not None:
            board.close()
    trained, train_seconds, final = done
    write_json(
        inside(run) / "evaluation.json",
        {k: v for k, v in final.items() if k not in ("per_run", "series")},
    )
    summary = {
        "setting": setting,
        "algo": cfg.algo,
        "backend": "rllib",
        "num_env_runners": cfg.num_env_runners,
        "address": address,
        "iterations": state["iteration"],
        "timesteps": state["timesteps"],
        "trained_timesteps": trained,
        "train_seconds": round(train_seconds, 2),
        "steps_per_s": round(trained / max(train_seconds, 1e-9), 1),
        "resumed_from": str(checkpoint) if checkpoint else None,
        "command": command,
        "seed": cfg.seed,
        "final_evaluation": final["comparison"]["groups"],
        "gap_closed": final["comparison"].get("gap_closed"),
        "versions": _versions(),
    }
    write_json(inside(run) / "train.json", summary)
    return summary


def _train(cfg, where, config, meta, state, restore, signer, progress, address, logger):
    """``train_rllib`` from Ray's start to the final evaluation: ``(agent steps trained,
    seconds of training, the final evaluation)``. ``where``: ``(out, its Folder)``; ``state``
    (the checkpoint's counts, or zeros) goes on; ``restore``: the checked private copy of the
    checkpoint to restore (or None); ``signer``: ``(key, run_id)``; ``logger``: the trackers'
    (None: none)."""
    from tqdm.auto import tqdm

    from baselines.experiments.evaluate import COMPARED

    out, run = where
    at = inside(run)
    resumed = restore is not None
    wall = cut_logs(out, state["timesteps"], run)[0] if resumed else 0.0
    evaluator = Evaluator(cfg, meta)
    log = CsvLog(at / "progress.csv", PROGRESS_FIELDS, resumed, out / "progress.csv")
    evals = CsvLog(at / "evaluations.csv", EVAL_FIELDS, resumed, out / "evaluations.csv")

    def finished() -> bool:
        return state["iteration"] >= cfg.iterations or bool(
            cfg.total_timesteps and state["timesteps"] >= cfg.total_timesteps
        )

    def evaluate_now(compare_with=()) -> dict:
        """The actor as exported now (``policy_numpy.npz``, what ``evaluate`` would run)
        against ``random``; its rows to ``evaluations.csv`` and the trackers."""
        result = evaluator(numpy_policy.load(out), compare_with)
        write_eval_rows(evals, logger, state["timesteps"], start_wall, result)
        return result

    every = cfg.eval_every
    next_eval = (state["timesteps"] // every + 1) * every if every else None
    start_ray(cfg, address)
    algo = None
    try:
        algo = config.build_algo()
        if resumed:
            algo.restore_from_path(str(restore.resolve()))  # the copy checked, not the folder
        start = time.perf_counter()
        start_wall = start - wall  # the CSVs' clock: a resumed run goes on from its last row
        bar = tqdm(
            total=cfg.iterations,
            initial=state["iteration"],
            unit="iter",
            disable=not progress,
            desc="rllib_ppo",
            dynamic_ncols=True,
        )
        trained, last_saved = 0, state["iteration"]
        try:
            while not finished():
                result = algo.train()
                state["iteration"] += 1
                row, steps = _row(result, state, start_wall)
                trained += steps
                write_progress_row(log, logger, row)
                tracking.log_scalars(logger, _tracked(result), state["timesteps"])
                bar.update(1)
                bar.set_postfix(steps=f"{state['timesteps']:,}", ret=row[5], diam=row[6])
                if cfg.checkpoint_every and state["iteration"] % cfg.checkpoint_every == 0:
                    save_checkpoint(algo, out, state, signer, run)
                    last_saved = state["iteration"]
                # The last iteration's evaluation is the final one, below.
                if next_eval is not None and state["timesteps"] >= next_eval and not finished():
                    export_actor(algo.get_module(MODULE_ID), meta, at)
                    evaluate_now()
                    next_eval = (state["timesteps"] // every + 1) * every
        except KeyboardInterrupt:
            bar.close()
            save_checkpoint(algo, out, state, signer, run)
            raise
        bar.close()
        train_seconds = time.perf_counter() - start
        if last_saved != state["iteration"]:  # the final state, unless just saved
            save_checkpoint(algo, out, state, signer, run)
        export_actor(algo.get_module(MODULE_ID), meta, at)
    finally:
        if algo is not None:
            algo.stop()
        ray.shutdown()
        log.close()
    try:
        final = evaluate_now(COMPARED)
    finally:
        evals.close()
    return trained, train_seconds, final


RLLIB_SCALARS = (
    "env_runners/episode_return_mean",
    "env_runners/episode_len_mean",
    f"learners/{MODULE_ID}/total_loss",
    f"learners/{MODULE_ID}/policy_loss",
    f"learners/{MODULE_ID}/vf_loss",
    f"learners/{MODULE_ID}/vf_explained_var",
    f"learners/{MODULE_ID}/entropy",
    f"learners/{MODULE_ID}/mean_kl_loss",
    f"learners/{MODULE_ID}/default_optimizer_learning_rate",
)
"""RLlib's results logged to the trackers each iteration, under their keys in ``algo.train()``'s
result: the episodes' return (summed over agents) and length, and the shared module's losses,
entropy, KL and learning rate."""


def _tracked(result: dict) -> dict[str, float]:
    """The ``RLLIB_SCALARS`` of one ``algo.train()`` result that it holds as finite numbers."""
    out = {}
    for name in RLLIB_SCALARS:
        node: Any = result
        for part in name.split("/"):
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, int | float | np.number) and np.isfinite(node):
            out[name] = float(node)
    return out


def _versions() -> dict[str, str]:
    from training.sb3.train import versions

    return versions(ray=ray.__version__)
