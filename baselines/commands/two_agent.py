"""``swarm-env two-agent`` and ``swarm-env bellman``: the two-agent Monte Carlo and the Bellman
equation of its mean hitting time."""

from __future__ import annotations

from baselines.commands.shared import parse_target
from baselines.report.outputs import two_agent_summary
from swarm_env.run.cli import UsageError, check_memory, positive_int, run_dir, run_options, seed_int
from swarm_env.run.results import write_json


def cmd_two_agent(args) -> int:
    """Run ``swarm-env two-agent`` (the handler ``add_two_agent`` sets).

    Args:
        args: the parsed arguments.

    Returns:
        0, the exit status.

    Raises:
        UsageError: bad input, found before any long computation.
        OutputError: the output could not be written.
    """
    from baselines.experiments import figures_two_agent as f2
    from baselines.experiments.two_agent import run_two_agent, two_agent_memory

    check_memory(
        two_agent_memory(args.runs, args.rounds, args.workers),
        f"two-agent with --runs {args.runs} --rounds {args.rounds}",
    )
    with run_dir(args, seed=args.seed) as run:
        result = run_two_agent(
            runs=args.runs,
            rounds=args.rounds,
            target=args.target,
            seed=args.seed,
            workers=args.workers,
            progress=not args.no_progress,
        )
        write_json(run.path / "two_agent.json", result)
        f2.plot_drift(result, run.path / "drift.png")
        f2.plot_occupancy(result, run.path / "two_agent_occupancy.png")
        f2.plot_hitting_times(result, run.path / "hitting_times.png")
    print(two_agent_summary(result))
    print(run.wrote())
    return 0


def add_two_agent(sub) -> None:
    """Add the ``two-agent`` subcommand (an entry point of ``swarm_env.commands``).

    Args:
        sub: the subparsers of ``swarm-env`` (``add_subparsers``); the subcommand's
            handler is set as its ``func`` default.
    """
    from baselines.experiments.study_config import PAPER_SEED

    p = sub.add_parser("two-agent", help="the two-agent Monte Carlo")
    p.add_argument("--runs", type=positive_int, default=1_000_000, help="runs [1000000]")
    p.add_argument("--rounds", type=positive_int, default=100, help="rounds per run [100]")
    p.add_argument("--target", type=parse_target, default=0.97, help="target b in (0, 1) [0.97]")
    p.add_argument("--seed", type=seed_int, default=PAPER_SEED, help=f"seed [{PAPER_SEED}]")
    run_options(p)
    p.set_defaults(func=cmd_two_agent)


def cmd_bellman(args) -> int:
    """Run ``swarm-env bellman`` (the handler ``add_bellman`` sets).

    Args:
        args: the parsed arguments.

    Returns:
        0, the exit status.

    Raises:
        UsageError: bad input, found before any long computation.
        OutputError: the output could not be written.
    """
    from baselines.experiments.bellman import check_bellman, solve_bellman

    try:
        check_bellman(args.cells, args.quadrature, args.target, args.scheme)
    except ValueError as err:
        raise UsageError(str(err)) from None
    with run_dir(args, scheme=args.scheme) as run:
        try:
            result = solve_bellman(
                cells=args.cells,
                quadrature=args.quadrature,
                target=args.target,
                scheme=args.scheme,
            )
        except ValueError as err:  # a grid too coarse to solve (found by the solve)
            raise UsageError(str(err)) from None
        write_json(run.path / "bellman.json", result)
    out = run.out
    print(
        f"Bellman ({result['scheme']}): (M, Q) = ({result['cells']}, {result['quadrature']}), "
        f"target {result['target']}: h(0) = {result['h0']:.6f}, residual {result['residual']:.1e}, "
        f"{result['seconds']:.2f} s"
    )
    print(f"wrote {out}: bellman.json and manifest.json")
    return 0


def add_bellman(sub) -> None:
    """Add the ``bellman`` subcommand (an entry point of ``swarm_env.commands``).

    Args:
        sub: the subparsers of ``swarm-env`` (``add_subparsers``); the subcommand's
            handler is set as its ``func`` default.
    """
    from baselines.experiments.bellman import SCHEMES

    p = sub.add_parser("bellman", help="the Bellman equation of the mean hitting time")
    p.add_argument("--cells", type=positive_int, default=400, help="cells M [400]")
    p.add_argument("--quadrature", type=positive_int, default=256, help="points Q per angle [256]")
    p.add_argument("--target", type=parse_target, default=0.97, help="target b in (0, 1) [0.97]")
    p.add_argument(
        "--scheme",
        choices=SCHEMES,
        default=SCHEMES[0],
        help="linear: interpolated rows, exact start row (the more accurate); cells: the "
        "paper's protocol, piecewise-constant rows and the start row on the tensor grid "
        f"[{SCHEMES[0]}]",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_bellman)
