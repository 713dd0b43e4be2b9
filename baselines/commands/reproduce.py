"""``swarm-env reproduce``: all of the paper's experiments, figures and ``REPORT.md``."""

from __future__ import annotations

from swarm_env.run.cli import check_memory, run_dir, run_options


def cmd_reproduce(args) -> int:
    """Run ``swarm-env reproduce`` (the handler ``add_reproduce`` sets).

    Args:
        args: the parsed arguments.

    Returns:
        0, the exit status.

    Raises:
        UsageError: bad input, found before any long computation.
        OutputError: the output could not be written.
    """
    from baselines.experiments.reproduce import reproduce, reproduce_memory
    from baselines.experiments.study_config import PAPER_SEED

    check_memory(
        reproduce_memory(args.quick, args.workers),
        "reproduce" + (" --quick" if args.quick else ""),
    )
    with run_dir(args, seed=PAPER_SEED, quick=args.quick) as run:
        summary = reproduce(
            run.path, quick=args.quick, workers=args.workers, progress=not args.no_progress
        )
    print(summary["summary"])
    print(
        f"\nwrote {len(run.files)} files and manifest.json to {run.out} in "
        f"{summary['seconds']:.1f} s; see {run.out / 'REPORT.md'}"
    )
    return 0


def add_reproduce(sub) -> None:
    """Add the ``reproduce`` subcommand (an entry point of ``swarm_env.commands``).

    Args:
        sub: the subparsers of ``swarm-env`` (``add_subparsers``); the subcommand's
            handler is set as its ``func`` default.
    """

    p = sub.add_parser("reproduce", help="all of the paper's experiments, figures and REPORT.md")
    p.add_argument("--quick", action="store_true", help="reduced sizes, finishes in seconds")
    run_options(p)
    p.set_defaults(func=cmd_reproduce)
