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

import contextlib
import hashlib
import json
import logging
import os
import secrets
import stat
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import ray
from ray.rllib.algorithms.ppo import PPOConfig
from ray.rllib.callbacks.callbacks import RLlibCallback
from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv
from ray.tune.registry import register_env

from swarm_env.files import Folder, UnsafeFile, describe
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

__all__ = [
    "ENV_NAME",
    "MODULE_ID",
    "SwarmMultiAgentEnv",
    "build_config",
    "export_actor",
    "find_rllib_checkpoint",
    "numpy_actor",
    "train_rllib",
]

ENV_NAME = "swarm_env"
MODULE_ID = "shared"
META_FILE = "swarm_env.json"
MANIFEST = "swarm_env_manifest.json"
RESUME_MAY_CHANGE = (
    "iterations", "total_timesteps", "checkpoint_every", "eval_every", "eval_runs",
    "eval_rounds", "eval_group", "eval_seed", "tensorboard", "wandb", "torch_threads",
    "num_env_runners",
)  # fmt: skip
"""The config keys a resumed run may change (applied as recorded); ``--resume`` refuses a
change to any other (what the module trains with)."""
MAX_CHECKPOINT_BYTES = 256 * 2**20
"""The most a checkpoint folder may weigh in all to be copied for a resume: one of the shipped
``sparse-n10`` setting (a 64-64 MLP) weighs about 270 KB in 36 files and folders; the bound
leaves room for modules of tens of millions of weights (with their optimiser state)."""
MAX_CHECKPOINT_FILES = 10_000
"""The most names (files and folders) a checkpoint folder may hold to be copied (36 in one of
the shipped settings)."""


def _training_config(resolved: dict) -> dict:
    """The part of a resolved config a resumed run keeps (in every checkpoint's state)."""
    kept = {k: v for k, v in resolved.items() if k not in (*RESUME_MAY_CHANGE, "setting")}
    return json.loads(json.dumps(kept))


# -- the environment ----------------------------------------------------------------------------


class SwarmMultiAgentEnv(ParallelPettingZooEnv):
    """``swarm_env.parallel_env(**env_config["env"])`` as an RLlib ``MultiAgentEnv``; with
    ``env_config["full_radius"]`` each ``vector`` action is scaled to unit length first."""

    def __init__(self, env_config: dict):
        import swarm_env

        self.full_radius = bool(env_config.get("full_radius", False))
        super().__init__(swarm_env.parallel_env(**env_config["env"]))

    def step(self, action_dict):
        if self.full_radius:
            from training.policy.model_policy import unit_requests

            action_dict = {a: unit_requests(np.asarray(v)) for a, v in action_dict.items()}
        return super().step(action_dict)


class SwarmCallbacks(RLlibCallback):
    """Logs each ended episode's final normalised diameter as ``env_runners/final_diameter``."""

    def on_episode_end(self, *, episode, metrics_logger=None, **kwargs) -> None:
        infos = episode.get_infos(-1)
        diameters = [
            i["diameter"] for i in infos.values() if isinstance(i, dict) and "diameter" in i
        ]
        if diameters and metrics_logger is not None:
            metrics_logger.log_value(
                "final_diameter", float(diameters[0]), reduce="mean", window=10_000
            )


def _policy_mapping(agent_id, *args, **kwargs) -> str:
    return MODULE_ID


# -- the algorithm ------------------------------------------------------------------------------


def check_hyperparams(cfg: RllibConfig) -> None:
    """ConfigError for a ``hyperparams`` key that ``PPOConfig.training`` does not take."""
    import inspect

    from ray.rllib.algorithms.algorithm_config import AlgorithmConfig

    params = []
    for method in (PPOConfig.training, AlgorithmConfig.training):  # PPO's passes **kwargs on
        params += [p for p in inspect.signature(method).parameters if p not in ("self", *params)]
    for key in cfg.hyperparams:
        if key not in params:
            raise ConfigError(
                f"hyperparams.{key}: not a parameter of PPOConfig.training; known: "
                f"{', '.join(p for p in params if p not in ('model', 'kwargs'))}"
            )


def build_config(cfg: RllibConfig) -> PPOConfig:
    """The ``PPOConfig`` of ``cfg``: new API stack, the swarm env, a shared module."""
    register_env(ENV_NAME, SwarmMultiAgentEnv)
    for name in ("ray", "ray.rllib"):  # warnings such as "running PPO on the new API stack"
        logging.getLogger(name).setLevel(logging.ERROR)
    model = {"fcnet_hiddens": [64, 64], "fcnet_activation": "tanh", **cfg.model}
    config = (
        PPOConfig()
        .api_stack(enable_rl_module_and_learner=True, enable_env_runner_and_connector_v2=True)
        .environment(
            ENV_NAME, env_config={"env": env_options(cfg.env), "full_radius": cfg.full_radius}
        )
        .env_runners(
            num_env_runners=cfg.num_env_runners, num_envs_per_env_runner=cfg.num_envs_per_env_runner
        )
        .multi_agent(policies={MODULE_ID}, policy_mapping_fn=_policy_mapping)
        .rl_module(model_config=model)
        .callbacks(SwarmCallbacks)
        .debugging(seed=cfg.seed, log_level="ERROR")
        .reporting(metrics_num_episodes_for_smoothing=100)
    )
    try:
        return config.training(**cfg.hyperparams)
    except (TypeError, ValueError) as err:
        raise ConfigError(f"hyperparams: PPOConfig.training rejects them: {err}") from None


def _start_ray(cfg: RllibConfig, address: str | None) -> None:
    quiet = {"logging_level": logging.ERROR, "log_to_driver": False}
    if address:
        ray.init(address=address, **quiet)
    else:
        # Logical CPUs: one per env runner and one for the driver's learner, even on a smaller
        # machine (the processes then share the cores, as any other jobs do).
        cpus = max(os.cpu_count() or 1, cfg.num_env_runners + 1)
        ray.init(num_cpus=cpus, include_dashboard=False, **quiet)


# -- the numpy export ---------------------------------------------------------------------------


def numpy_actor(module) -> tuple[list, tuple, tuple, float]:
    """``(body, mean, log_std, log_std_clip)`` of RLlib's default PPO torch RLModule: the actor
    encoder's MLP and the pi head's hidden layers as ``ModelPolicy`` layers, the pi head's last
    linear layer split into the mean and log-std rows (RLlib's diagonal Gaussian reads
    ``action_dist_inputs`` as ``[mean, log_std]``), and the head's log-std clip."""
    import torch.nn as nn

    from training.policy.model_policy import _layers

    encoder = module.encoder  # actor_encoder (and critic_encoder), or one shared encoder
    actor = encoder.actor_encoder if hasattr(encoder, "actor_encoder") else encoder.encoder
    body = _layers(actor.net.mlp)
    head = _layers(module.pi.net.mlp)
    if not head or not isinstance(head[-1], tuple) or isinstance(head[-1][0], str):
        raise ValueError("the pi head does not end in a linear layer")
    if any(isinstance(m, nn.LayerNorm) for m in module.modules()):
        raise ValueError("the numpy export does not run layer norms")
    w, b = head[-1]
    if w.shape[0] % 2:
        raise ValueError("the pi head's output is not [mean, log_std] (free_log_std?)")
    half = w.shape[0] // 2
    clip = getattr(module.pi, "log_std_clip_param", 20.0)
    return body + head[:-1], (w[:half], b[:half]), (w[half:], b[half:]), float(clip)


def export_actor(module, meta: dict, folder: Path) -> Path:
    """Write the shared module's actor to ``folder/policy_numpy.npz`` (``numpy_policy``)."""
    body, mean, log_std, clip = numpy_actor(module)
    heads = {"mean": mean, "log_std": log_std}
    return numpy_policy.write(folder, body, heads, meta, "gaussian", log_std_clip=clip)


# -- checkpoints --------------------------------------------------------------------------------


def _hashes(path: Path) -> dict[str, str]:
    out = {}
    for f in sorted(p for p in path.rglob("*") if p.is_file()):
        rel = f.relative_to(path).as_posix()
        if rel in (MANIFEST, signing.signature_path(Path(MANIFEST)).name):
            continue
        h = hashlib.sha256()
        with f.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        out[rel] = h.hexdigest()
    return out


def _copy_tree(
    source: Folder, target: Folder, where: Path, budget: list, private: bool = True
) -> None:
    """Copy everything in ``source`` into the empty ``target`` by descriptors: every name read
    without following a link or waiting on a FIFO (``UnsafeFile`` for a link, a FIFO, a
    device: no checkpoint holds one), every byte counted against ``budget`` (``[bytes,
    names]`` left; ``UnsafeFile`` past it, before writing past it). ``where`` names ``source``
    in messages; ``private``: files 0600 and folders 0700 (else the usual modes)."""
    for name in source.names():
        budget[1] -= 1
        if budget[1] < 0:
            raise UnsafeFile(
                f"{where} holds more than {MAX_CHECKPOINT_FILES:,} files, more than a checkpoint "
                "swarm-env writes; refused"
            )
        info = source.lstat(name)
        if info is None:
            continue
        if stat.S_ISDIR(info.st_mode):
            os.mkdir(name, 0o700 if private else 0o777, dir_fd=target.fd)
            with source.sub(name) as inner, target.sub(name) as copy:
                _copy_tree(inner, copy, where / name, budget, private)
            continue
        if not stat.S_ISREG(info.st_mode):
            raise UnsafeFile(
                f"{where / name} is {describe(info.st_mode)}, which no checkpoint swarm-env "
                "writes holds; refused"
            )
        if info.st_size > budget[0]:
            raise _over_bound(where)
        with (
            os.fdopen(source.open_file(name), "rb") as src,
            os.fdopen(target.create(name, private=private), "wb") as dst,
        ):
            for block in iter(lambda: src.read(1 << 20), b""):
                budget[0] -= len(block)
                if budget[0] < 0:
                    raise _over_bound(where)
                dst.write(block)


def _over_bound(where: Path) -> UnsafeFile:
    return UnsafeFile(
        f"{where}: the checkpoint holds more than {MAX_CHECKPOINT_BYTES:,} bytes, over the bound "
        "for a checkpoint swarm-env writes; refused before copying it"
    )


def _tree_size(folder: Folder, where: Path, budget: list[int]) -> None:
    """Count the names and the bytes ``folder`` holds (``lstat``, no link followed) against
    ``budget`` (``[bytes, names]`` left); ``UnsafeFile`` past it: the check before the copy."""
    for name in folder.names():
        budget[1] -= 1
        info = folder.lstat(name)
        if budget[1] < 0:
            raise UnsafeFile(
                f"{where} holds more than {MAX_CHECKPOINT_FILES:,} files, more than a checkpoint "
                "swarm-env writes; refused"
            )
        if info is None:
            continue
        if stat.S_ISDIR(info.st_mode):
            with folder.sub(name) as inner:
                _tree_size(inner, where / name, budget)
        elif stat.S_ISREG(info.st_mode):
            budget[0] -= info.st_size
            if budget[0] < 0:
                raise _over_bound(where)
        else:
            raise UnsafeFile(
                f"{where / name} is {describe(info.st_mode)}, which no checkpoint swarm-env "
                "writes holds; refused"
            )


def _save_checkpoint(algo, out: Path, state: dict, signer: tuple, run: Folder | None = None):
    """``algo.save_to_path`` into a private temporary folder outside the run (``mkdtemp``), the
    step counts beside it, every file's hash in a manifest signed from memory (``signer``:
    ``(key or None, run_id)``; as ``iter_<K>/swarm_env_manifest.json`` of this run at iteration
    K); then copied by descriptors into a fresh hidden folder of ``checkpoints/`` (opened once
    from ``run``, ``out`` opened, never through a link; the hidden name made with ``mkdir``: no
    planted name is written through) and renamed into place over an older one (removed by
    descriptors first). So what is signed is what RLlib wrote, never something put into the run
    folder meanwhile; the path of the checkpoint in ``out``."""
    import shutil
    import tempfile

    key, run_id = signer
    name = f"iter_{state['iteration']:06d}"
    own = run is None
    run = Folder.open(out) if own else run
    private = Path(tempfile.mkdtemp(prefix="swarm-env-rllib-"))
    try:
        saved = private / "checkpoint"
        algo.save_to_path(str(saved))
        (saved / META_FILE).write_text(json.dumps(state, indent=1) + "\n")
        manifest = (json.dumps({"sha256": _hashes(saved)}, indent=1) + "\n").encode()
        (saved / MANIFEST).write_bytes(manifest)
        if key is not None:
            signed = f"{name}/{MANIFEST}"
            signing.sign(manifest, key, saved / MANIFEST, run_id, state["iteration"], name=signed)
        with run.sub("checkpoints", create=True) as checkpoints:
            for _ in range(100):
                tmp = f".{name}.{secrets.token_hex(4)}.partial"
                try:
                    os.mkdir(tmp, 0o777, dir_fd=checkpoints.fd)
                    break
                except FileExistsError:
                    continue
            try:
                with Folder.open(saved) as source, checkpoints.sub(tmp) as copy:
                    budget = [float("inf"), float("inf")]  # our own save: no bound
                    _copy_tree(source, copy, saved, budget, private=False)
                checkpoints.remove(name)  # an older one (a link there: the link only)
                os.replace(tmp, name, src_dir_fd=checkpoints.fd, dst_dir_fd=checkpoints.fd)
            except BaseException:
                with contextlib.suppress(OSError):
                    checkpoints.remove(tmp)
                raise
    finally:
        shutil.rmtree(private, ignore_errors=True)
        if own:
            run.close()
    return out / "checkpoints" / name


def find_rllib_checkpoint(spec: str | Path) -> Path:
    """The newest ``checkpoints/iter_<K>`` of a training folder (or ``spec`` itself when it is
    one); ValueError when there is none, and (one line) when the folder or ``checkpoints/`` is a
    symbolic link or ``checkpoints/`` holds one at an ``iter_*`` name: none is followed."""
    path = Path(spec)
    if os.path.lexists(path / META_FILE):
        return path
    found = []
    with contextlib.ExitStack() as stack:
        try:
            run = stack.enter_context(Folder.open(path))
            checkpoints = stack.enter_context(run.sub("checkpoints"))
        except FileNotFoundError:
            checkpoints = None
        for name in checkpoints.names() if checkpoints is not None else ():
            if not name.startswith("iter_"):
                continue
            info = checkpoints.lstat(name)
            if info is not None and stat.S_ISLNK(info.st_mode):
                raise ValueError(
                    f"{path / 'checkpoints' / name} is a symbolic link, which swarm-env never "
                    "follows: no checkpoint swarm-env writes is one; remove it to resume"
                )
            if info is not None and not stat.S_ISDIR(info.st_mode):
                raise ValueError(
                    f"{path / 'checkpoints' / name} is {describe(info.st_mode)}, not a checkpoint "
                    "folder; remove it to resume"
                )
            if info is not None:
                with checkpoints.sub(name) as folder:
                    if folder.lstat(META_FILE) is not None:
                        found.append(name)
    if not found:
        raise ValueError(f"no RLlib checkpoint to resume from in {path / 'checkpoints'}")
    return path / "checkpoints" / sorted(found)[-1]


def _open_checkpoint(checkpoint: Path) -> Folder:
    """The checkpoint folder, opened without following a link at its own name nor, when it is
    ``DIR/checkpoints/iter_<K>``, at ``checkpoints`` (UnsafeFile, a one-line ValueError)."""
    if checkpoint.parent.name == "checkpoints":
        with Folder.open(checkpoint.parent) as checkpoints:
            return checkpoints.sub(checkpoint.name)
    return Folder.open(checkpoint)


def private_checkpoint(checkpoint: Path, trust: bool = False) -> tuple[Path, dict[str, Any]]:
    """``(copy, state)``: ``checkpoint`` copied into a private temporary folder outside the run
    (``mkdtemp``, the caller removes it), and its ``swarm_env.json``, once the copy may be
    restored: its manifest signed by this user's ``swarm-env train`` as this checkpoint of its
    run folder's run at its iteration, and every file of the copy matching it (or ``trust``);
    ValueError otherwise. Restore from the copy: what was checked is what RLlib reads, whatever
    happens to the run folder meanwhile. The copy goes by descriptors (no link followed, no
    FIFO waited on, no device read: each refused) under ``MAX_CHECKPOINT_BYTES`` and
    ``MAX_CHECKPOINT_FILES``, counted from the sizes before anything is copied and from the
    bytes while they are."""
    import shutil
    import tempfile

    checkpoint = Path(checkpoint)
    private = Path(tempfile.mkdtemp(prefix="swarm-env-rllib-"))
    copy = private / "checkpoint"
    try:
        try:
            with _open_checkpoint(checkpoint) as source:
                _tree_size(source, checkpoint, [MAX_CHECKPOINT_BYTES, MAX_CHECKPOINT_FILES])
                os.mkdir(copy, 0o700)
                with Folder.open(copy) as target:
                    budget = [MAX_CHECKPOINT_BYTES, MAX_CHECKPOINT_FILES]
                    _copy_tree(source, target, checkpoint, budget)
        except UnsafeFile:
            raise
        except OSError as err:
            raise ValueError(f"{checkpoint} could not be read: {err}") from None
        state = _read_state(checkpoint, copy)
        if not trust:
            manifest = (copy / MANIFEST).read_bytes() if (copy / MANIFEST).is_file() else b""
            signing.verify(
                manifest, checkpoint / MANIFEST, state["iteration"],
                run_id=signing.read_run_id(checkpoint.parent.parent),
                name=f"{checkpoint.name}/{MANIFEST}",
                sidecar=signing.signature_path(copy / MANIFEST),
            )  # fmt: skip  # UntrustedCheckpoint (a ValueError) names --trust-checkpoint
            recorded = json.loads(manifest).get("sha256")
            if recorded != _hashes(copy):
                raise signing.UntrustedCheckpoint(
                    f"{checkpoint}: its files do not match its signed manifest (changed since "
                    "`swarm-env train` wrote it); resume with --trust-checkpoint if you trust it"
                )
    except BaseException:
        shutil.rmtree(private, ignore_errors=True)
        raise
    return copy, state


def _read_state(checkpoint: Path, copy: Path) -> dict[str, Any]:
    try:
        state = json.loads((copy / META_FILE).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{checkpoint / META_FILE} is not readable: {err}") from None
    if not isinstance(state, dict) or not {"iteration", "timesteps", "env"} <= set(state):
        raise ValueError(f"{checkpoint / META_FILE} is not a swarm-env RLlib checkpoint state")
    if isinstance(state["iteration"], bool) or not isinstance(state["iteration"], int):
        raise ValueError(f"{checkpoint / META_FILE} holds no iteration count")
    return state


def check_rllib_resumable(checkpoint: Path, trust: bool = False) -> dict[str, Any]:
    """The checkpoint's ``swarm_env.json`` once it may be restored (``private_checkpoint``; the
    copy it checked is removed)."""
    import shutil

    copy, state = private_checkpoint(checkpoint, trust)
    shutil.rmtree(copy.parent, ignore_errors=True)
    return state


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
            return _run(cfg, (out, run), setting, config, meta, resolved, resumed, progress,
                        command, address)  # fmt: skip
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
                done = _train(cfg, (out, run), config, meta, state, restore, (key, run_id),
                              progress, address, logger)  # fmt: skip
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

    from baselines.evaluate import COMPARED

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
    _start_ray(cfg, address)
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
                    _save_checkpoint(algo, out, state, signer, run)
                    last_saved = state["iteration"]
                # The last iteration's evaluation is the final one, below.
                if next_eval is not None and state["timesteps"] >= next_eval and not finished():
                    export_actor(algo.get_module(MODULE_ID), meta, at)
                    evaluate_now()
                    next_eval = (state["timesteps"] // every + 1) * every
        except KeyboardInterrupt:
            bar.close()
            _save_checkpoint(algo, out, state, signer, run)
            raise
        bar.close()
        train_seconds = time.perf_counter() - start
        if last_saved != state["iteration"]:  # the final state, unless just saved
            _save_checkpoint(algo, out, state, signer, run)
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
