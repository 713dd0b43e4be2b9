"""``swarm-env topology``: the topology study, one size or several."""

from __future__ import annotations

from baselines.commands.shared import parse_sizes, study_size_options
from baselines.report.outputs import topology_summary
from swarm_env.run.cli import (
    BAND_OPTIONS,
    DYNAMICS_OPTIONS,
    ENGINE_OPTIONS,
    UsageError,
    check_memory,
    dynamics_options,
    engine_options,
    option_flags,
    option_values,
    parse_groups,
    run_dir,
    run_options,
    say,
)


def cmd_topology(args) -> int:
    """Run ``swarm-env topology`` (the handler ``add_topology`` sets).

    Args:
        args: the parsed arguments.

    Returns:
        0, the exit status.

    Raises:
        UsageError: bad input, found before any long computation.
        OutputError: the output could not be written.
    """
    from baselines.experiments.figures_topology import topology_figures
    from baselines.experiments.study import run_topology_study, write_topology
    from baselines.experiments.study_config import StudyConfig

    model = option_values(
        args, ("dim", "sampling", *BAND_OPTIONS, *DYNAMICS_OPTIONS, *ENGINE_OPTIONS)
    )
    try:
        configs = [
            StudyConfig(
                n_agents=n,
                runs=args.runs,
                rounds=args.rounds,
                groups=args.groups,
                seed=args.seed,
                **model,
            )
            for n in args.n_agents
        ]
    except ValueError as err:
        raise UsageError(str(err)) from None
    from baselines.experiments.study import study_memory

    check_memory(
        sum(study_memory(c, args.workers) for c in configs),
        f"topology with --runs {args.runs} --rounds {args.rounds} --n-agents "
        + ",".join(map(str, args.n_agents)),
    )
    with run_dir(args, seed=args.seed, sampling=args.sampling) as run:
        results = []
        for k, config in enumerate(configs):
            result = run_topology_study(config, workers=args.workers, progress=not args.no_progress)
            stem = "topology" if k == 0 else f"topology_n{config.n_agents}"
            write_topology(run.path, result, stem)
            say(topology_summary(result))
            results.append(result)
        topology_figures(run.path, results)
    print(run.wrote())
    return 0


def add_topology(sub) -> None:
    """Add the ``topology`` subcommand (an entry point of ``swarm_env.commands``).

    Args:
        sub: the subparsers of ``swarm-env`` (``add_subparsers``); the subcommand's
            handler is set as its ``func`` default.
    """
    from baselines.experiments.study_config import GROUPS

    p = sub.add_parser("topology", help="the topology study")
    p.add_argument(
        "--n-agents",
        type=parse_sizes,
        default=[10],
        help="agents per swarm, or several (10,20,50) for the size study; the first writes "
        "topology.json, the others topology_nN.json [10]",
    )
    study_size_options(p)
    p.add_argument(
        "--groups",
        type=parse_groups,
        default=list(GROUPS),
        help=f"comma-separated groups [{','.join(GROUPS)}]",
    )
    option_flags(p, ("dim", "sampling", *BAND_OPTIONS))
    dynamics_options(p)
    engine_options(p)
    run_options(p)
    p.set_defaults(func=cmd_topology)
