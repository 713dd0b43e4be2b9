"""``swarm-env leaderboard``: every baseline and shipped model on a grid of sizes and starts."""

from __future__ import annotations

import os
import sys

from baselines.commands.shared import baseline_names, parse_sizes
from swarm_env.run.cli import (
    UsageError,
    check_memory,
    comma_items,
    option_flags,
    parse_groups,
    positive_int,
    run_dir,
    run_options,
    seed_int,
)


def _names(text: str) -> list[str]:
    return comma_items(text, "comma-separated policy names")


def cmd_leaderboard(args) -> int:
    """Run ``swarm-env leaderboard`` (the handler ``add_leaderboard`` sets).

    Args:
        args: the parsed arguments.

    Returns:
        0, the exit status.

    Raises:
        UsageError: bad input, found before any long computation.
        OutputError: the output could not be written.
    """
    from baselines.experiments.leaderboard import (
        LeaderboardConfig,
        leaderboard_memory,
        run_leaderboard,
        write_leaderboard,
    )
    from baselines.experiments.leaderboard_entries import leaderboard_entries, models_found
    from baselines.report.leaderboard_markdown import summary

    try:
        config = LeaderboardConfig(
            sizes=args.n_agents,
            groups=args.groups,
            runs=args.runs,
            runs_large=args.runs_large,
            rounds=args.rounds,
            seed=args.seed,
            dim=args.dim,
        )
        if args.models is not None and not os.path.isdir(args.models):
            raise ValueError(f"--models {args.models!r} is not a folder")
        entries = leaderboard_entries(args.policies, args.models)
    except ValueError as err:
        raise UsageError(str(err)) from None
    if args.policies is None:  # every model: say which were found, and where
        print(f"swarm-env leaderboard: {models_found(args.models)}", file=sys.stderr)
    check_memory(
        leaderboard_memory(config, entries, args.workers),
        f"leaderboard with --runs {args.runs} --runs-large {args.runs_large} --rounds "
        f"{args.rounds} --n-agents " + ",".join(map(str, args.n_agents)),
    )
    with run_dir(args, seed=args.seed) as run:
        result = run_leaderboard(
            entries, config, workers=args.workers, progress=not args.no_progress
        )
        write_leaderboard(run.path, result, run.command)
    print(summary(result))
    print(run.wrote())
    return 0


def add_leaderboard(sub) -> None:
    """Add the ``leaderboard`` subcommand (an entry point of ``swarm_env.commands``).

    Args:
        sub: the subparsers of ``swarm-env`` (``add_subparsers``); the subcommand's
            handler is set as its ``func`` default.
    """
    from baselines.experiments.leaderboard import (
        GROUPS,
        LARGE_N,
        LEADERBOARD_SEED,
        ROUNDS,
        RUNS,
        RUNS_LARGE,
        SIZES,
    )

    sizes = ",".join(map(str, SIZES))
    p = sub.add_parser(
        "leaderboard", help="every baseline and shipped model on a grid of sizes and starts"
    )
    p.add_argument(
        "--n-agents",
        type=parse_sizes,
        default=list(SIZES),
        help=f"comma-separated swarm sizes [{sizes}]",
    )
    p.add_argument(
        "--groups",
        type=parse_groups,
        default=list(GROUPS),
        help=f"comma-separated topology groups [{','.join(GROUPS)}]",
    )
    p.add_argument(
        "--runs",
        type=positive_int,
        default=RUNS,
        help=f"runs per cell below N = {LARGE_N} [{RUNS}]",
    )
    p.add_argument(
        "--runs-large",
        type=positive_int,
        default=RUNS_LARGE,
        help=f"runs per cell from N = {LARGE_N} on, where a run costs 50 to 110 times one at "
        f"N = 100 [{RUNS_LARGE}]",
    )
    p.add_argument("--rounds", type=positive_int, default=ROUNDS, help=f"rounds per run [{ROUNDS}]")
    p.add_argument(
        "--seed",
        type=seed_int,
        default=LEADERBOARD_SEED,
        help=f"base seed of the starts, held out from training and tuning [{LEADERBOARD_SEED}]",
    )
    option_flags(p, ("dim",))
    p.add_argument(
        "--policies",
        type=_names,
        default=None,
        help=f"comma-separated subset: baselines ({baseline_names()}), shipped models by folder "
        "name, or paths of other models; random and centroid always run [every baseline and "
        "every model of --models]",
    )
    p.add_argument(
        "--models",
        default=None,
        help="the folder of shipped models: each subfolder holding a model.zip or "
        "policy_numpy.npz is one [the installed package's shipped models, training/models]",
    )
    run_options(p)
    p.set_defaults(func=cmd_leaderboard)
