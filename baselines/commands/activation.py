"""``swarm-env activation``: the random rule under asynchronous activation."""

from __future__ import annotations

import argparse

from baselines.commands.shared import study_size_options
from swarm_env.run.cli import (
    UsageError,
    check_memory,
    parse_groups,
    positive_int,
    run_dir,
    run_options,
)
from swarm_env.run.results import write_json


def _activations(text: str):
    from swarm_env.sim.dynamics import SEQUENTIAL, Dynamics

    out = []
    for part in text.split(","):
        part = part.strip()
        try:
            out.append(part if part == SEQUENTIAL else float(part))
            Dynamics(activation=out[-1])
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected probabilities in (0, 1] or 'sequential', comma-separated; got {text!r}"
            ) from None
    if len(set(out)) != len(out):
        raise argparse.ArgumentTypeError(f"activations must not repeat, got {text!r}")
    return out


def cmd_activation(args) -> int:
    """Run ``swarm-env activation`` (the handler ``add_activation`` sets).

    Args:
        args: the parsed arguments.

    Returns:
        0, the exit status.

    Raises:
        UsageError: bad input, found before any long computation.
        OutputError: the output could not be written.
    """
    from baselines.experiments.activation import plot, run_activation_study, summary
    from baselines.experiments.study import study_memory
    from baselines.experiments.study_config import StudyConfig

    try:
        for group in args.groups:
            StudyConfig(n_agents=args.n_agents, groups=(group,))  # a clear error before work
        # What run_activation_study runs per activation (one at a time): every round recorded.
        config = StudyConfig(
            n_agents=args.n_agents,
            runs=args.runs,
            rounds=args.rounds,
            groups=tuple(args.groups),
            seed=args.seed,
            record_every=1,
        )
    except ValueError as err:
        raise UsageError(str(err)) from None
    check_memory(
        study_memory(config, args.workers),
        f"activation with --runs {args.runs} --rounds {args.rounds} --n-agents {args.n_agents}",
    )
    with run_dir(args, seed=args.seed) as run:
        result = run_activation_study(
            n_agents=args.n_agents,
            runs=args.runs,
            rounds=args.rounds,
            groups=args.groups,
            seed=args.seed,
            activations=args.activation,
            workers=args.workers,
            progress=not args.no_progress,
        )
        write_json(run.path / "activation.json", result)
        plot(result, run.path / "activation.png")
    print(summary(result))
    print(run.wrote())
    return 0


def add_activation(sub) -> None:
    """Add the ``activation`` subcommand (an entry point of ``swarm_env.commands``).

    Args:
        sub: the subparsers of ``swarm-env`` (``add_subparsers``); the subcommand's
            handler is set as its ``func`` default.
    """
    from baselines.experiments.activation import ACTIVATIONS, DEFAULT_GROUPS
    from baselines.experiments.study_config import GROUPS

    p = sub.add_parser("activation", help="the random rule under asynchronous activation")
    p.add_argument(
        "--activation",
        type=_activations,
        default=list(ACTIVATIONS),
        help="comma-separated probabilities in (0, 1] and/or 'sequential' "
        f"[{','.join(map(str, ACTIVATIONS))}]",
    )
    p.add_argument("--n-agents", type=positive_int, default=10, help="agents per swarm [10]")
    study_size_options(p)
    p.add_argument(
        "--groups",
        type=parse_groups,
        default=list(DEFAULT_GROUPS),
        help=f"comma-separated groups of {','.join(GROUPS)} [{','.join(DEFAULT_GROUPS)}]",
    )
    run_options(p)
    p.set_defaults(func=cmd_activation)
