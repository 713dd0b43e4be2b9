"""The ``train`` subcommand, added to ``swarm-env`` by the entry point ``add_train`` of
``swarm_env.commands``. Importing this module needs no torch: the handler imports the pipeline."""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys

from swarm_env.run.cli import UsageError, out_dir
from swarm_env.run.results import OutputError, release_out_dir


def _train_command(args) -> str:
    import shlex

    parts = ["swarm-env", "train", "--config", args.config]
    if args.setting:
        parts += ["--setting", args.setting]
    for item in args.set or []:
        parts += ["--set", item]
    if args.resume:
        parts += ["--resume", args.resume]
    if args.trust_checkpoint:
        parts += ["--trust-checkpoint"]
    if getattr(args, "address", None):
        parts += ["--address", args.address]
    return shlex.join(parts + ["--out", args.out])


TRAIN_EXTRA = ("stable_baselines3", "torch", "yaml")
"""What ``train`` imports as it goes (the ``train`` extra): checked before any work."""


RLLIB_EXTRA = ("ray.rllib", "torch", "yaml", "stable_baselines3")
"""What the RLlib backend imports (the ``rllib`` extra, and of the ``train`` extra PyYAML and
SB3's logger, which writes its trackers' files): checked before any work."""


def _require(modules, what: str, extras: str) -> None:
    """UsageError naming the top-level packages of ``modules`` that are not installed and the
    extras that install them (in the form that fits this install: ``swarm_env.install``).
    Found, not imported: torch alone is 250 MB, and a checkpoint to resume is checked before
    it is loaded."""
    missing = []
    for name in modules:
        try:
            found = importlib.util.find_spec(name) is not None
        except ImportError:  # a parent package that is missing
            found = False
        if not found:
            missing.append(name.split(".")[0])
    if missing:
        from swarm_env.install import extra_hint

        raise UsageError(f"{what} (missing: {', '.join(missing)}): {extra_hint(extras)}")


def _config_file(args) -> str:
    """``--config`` as a file: a path, or a shipped config's name (``training.shipped``)."""
    from training.shipped import resolve_config

    try:
        return resolve_config(args.config)
    except ValueError as err:
        raise UsageError(str(err)) from None


def _say_config(args, path: str) -> None:
    """The first line of a run's output, once its config is checked: which file it trains with
    (the shipped config of that name, or the file given by its path)."""
    from training.shipped import config_used

    print(f"swarm-env train: {config_used(args.config, path)}", flush=True)


def cmd_train(args) -> int:

    from training.rllib.config import RLLIB_ALGOS, config_algo

    config = _config_file(args)
    if config_algo(config, args.setting, args.set or []) in RLLIB_ALGOS:
        return cmd_train_rllib(args)
    if args.address:
        raise UsageError("--address joins a Ray cluster: it applies to RLlib configs only")
    _require(TRAIN_EXTRA, "training needs the train extra", "train")  # train imports them next
    from training.sb3.checkpoints import check_resumable, find_checkpoint
    from training.sb3.config_file import load_config

    try:
        # The checkpoint first: readable and signed (or trusted) before any work, and before
        # the config's check imports torch (a planted file costs no more than it must).
        if args.resume:
            check_resumable(find_checkpoint(args.resume), args.trust_checkpoint)
        cfg, setting = load_config(config, args.setting, args.set or [])
    except ValueError as err:
        raise UsageError(str(err)) from None
    _say_config(args, config)
    out = out_dir(args)
    from training.sb3.train import train  # SB3 and torch: only once the input is checked

    try:
        summary = train(
            cfg,
            out,
            setting,
            resume=args.resume,
            progress=not args.no_progress,
            command=_train_command(args),
            trust_checkpoint=args.trust_checkpoint,
        )
    except (ValueError, OutputError) as err:  # ConfigError, a refused checkpoint, a full disk
        raise UsageError(str(err)) from None
    except BrokenPipeError:  # e.g. piped into `head`: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except KeyboardInterrupt:
        print(
            f"swarm-env train: interrupted; the model so far is in {out / 'checkpoints'} "
            f"(resume with --resume {out})",
            file=sys.stderr,
        )
        return 130
    finally:
        release_out_dir(out)  # the run is over: its lock file goes
    im = summary.get("imitation")
    if im:
        print(
            f"imitated {im['teacher']} (DAgger, {im['iteration'] + 1} "
            f"iteration{'s' if im['iteration'] else ''}): "
            f"{im['samples']:,} labels, {im['agreement']:.0%} of requests within 10% of the "
            f"teacher's, in {im['wall_s']:.1f} s"
        )
    if im and not summary["trained_timesteps"]:
        print(
            f"trained {setting}: no {summary['algo']} step after the imitation (total_timesteps 0)"
        )
    else:
        print(
            f"trained {setting} ({summary['algo']}, {summary['vec_env']} vec env, "
            f"{summary['num_envs']} slots): {summary['trained_timesteps']:,} agent steps in "
            f"{summary['train_seconds']:.1f} s ({summary['steps_per_s']:,.0f} steps/s; env "
            f"{summary['env_steps_per_s']:,.0f} steps/s)"
        )
    for group, c in summary["final_evaluation"].items():
        lo, hi = c["ci95"]
        print(
            f"  {group}: median final diameter {c['policy_median']:.3f} vs random "
            f"{c['random_median']:.3f}, paired difference {c['median_difference']:+.3f} "
            f"[{lo:+.3f}, {hi:+.3f}]"
        )
    written = [
        name
        for name in (
            "model.zip",
            "model.zip.sig",
            "run.json",
            "config.yaml",
            "imitation.csv",
            "progress.csv",
            "evaluations.csv",
            "evaluation.json",
            "train.json",
            "learning_curve.png",
        )
        if (out / name).is_file()
    ]
    checkpoints = len(list((out / "checkpoints").glob("*.zip")))
    if checkpoints:
        written.append(f"checkpoints/ ({checkpoints} zips)")
    for tracker in ("tensorboard", "wandb"):  # wandb/: unless WANDB_DIR points elsewhere
        if (out / tracker).is_dir():
            written.append(f"{tracker}/")
    print(f"wrote {out}: {', '.join(written)}")
    return 0


def cmd_train_rllib(args) -> int:
    """``swarm-env train`` for a config whose ``algo`` is RLlib's (``training.rllib.train``)."""

    _require(RLLIB_EXTRA, "RLlib training needs the rllib extra", "train,rllib")
    from training.rllib.config import load_rllib_config

    config = _config_file(args)
    try:
        cfg, setting = load_rllib_config(config, args.setting, args.set or [])
        from training.rllib import algorithm, checkpoints
        from training.rllib import train as rllib_train

        algorithm.check_hyperparams(cfg)
        if args.resume:
            checkpoints.check_rllib_resumable(
                checkpoints.find_rllib_checkpoint(args.resume), args.trust_checkpoint
            )
        if args.address:
            from swarm_env.run.cluster import check_address

            check_address(args.address)
    except ValueError as err:
        raise UsageError(str(err)) from None
    _say_config(args, config)
    out = out_dir(args)
    try:
        summary = rllib_train.train_rllib(
            cfg,
            out,
            setting,
            resume=args.resume,
            progress=not args.no_progress,
            command=_train_command(args),
            address=args.address,
            trust_checkpoint=args.trust_checkpoint,
        )
    except (ValueError, OutputError) as err:
        raise UsageError(str(err)) from None
    except KeyboardInterrupt:
        print(
            f"swarm-env train: interrupted; the run so far is in {out / 'checkpoints'} "
            f"(resume with --resume {out})",
            file=sys.stderr,
        )
        return 130
    finally:
        release_out_dir(out)  # the run is over: its lock file goes
    print(
        f"trained {setting} (rllib_ppo, {summary['num_env_runners']} env runners): "
        f"{summary['iterations']} iterations, {summary['trained_timesteps']:,} agent steps in "
        f"{summary['train_seconds']:.1f} s ({summary['steps_per_s']:,.0f} steps/s)"
    )
    for group, c in summary["final_evaluation"].items():
        lo, hi = c["ci95"]
        print(
            f"  {group}: median final diameter {c['policy_median']:.3f} vs random "
            f"{c['random_median']:.3f}, paired difference {c['median_difference']:+.3f} "
            f"[{lo:+.3f}, {hi:+.3f}]"
        )
    checkpoints = len(list((out / "checkpoints").glob("iter_*")))
    written = [
        "policy_numpy.npz",
        "progress.csv",
        "evaluations.csv",
        "evaluation.json",
        "train.json",
        f"checkpoints/ ({checkpoints})",
    ]
    written += [f"{t}/" for t in ("tensorboard", "wandb") if (out / t).is_dir()]
    print(f"wrote {out}: {', '.join(written)}")
    return 0


def add_train(sub) -> None:
    """The ``train`` subcommand (an entry point of ``swarm_env.commands``)."""
    p = sub.add_parser(
        "train", help="train a direction policy with Stable-Baselines3 (or Ray RLlib)"
    )
    p.add_argument(
        "--config",
        required=True,
        help="the name of a shipped config: ppo, sac, rllib_ppo (training/configs/ of the "
        "installed package), or a YAML file's path (with a / or a .yaml/.yml suffix: "
        "./my.yaml); a bare name is never a file of the working folder",
    )
    p.add_argument("--setting", help="setting of the config file (needed if it holds several)")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a config key, dotted into env and hyperparams (env.history=2); repeatable",
    )
    p.add_argument(
        "--resume",
        metavar="DIR|ZIP",
        help="continue from a checkpoint zip, or a training folder (its newest checkpoint, or its "
        "model.zip when that is further); a checkpoint is code as much as data (resuming "
        "unpickles it), so only checkpoints this user's `swarm-env train` signed are accepted",
    )
    p.add_argument(
        "--trust-checkpoint",
        action="store_true",
        help="resume from an unsigned or foreign checkpoint: trust it like a script you run",
    )
    p.add_argument(
        "--address",
        metavar="HOST:PORT|auto",
        help="RLlib configs: join the running Ray cluster there (`ray start --head` prints it; "
        "auto: the one this machine joined)",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)
