"""``swarm-env evaluate``: a policy on topology groups, paired against random."""

from __future__ import annotations

from baselines.commands.shared import (
    baseline_names,
    model_text,
    study_size_options,
)
from baselines.report.outputs import evaluate_summary, topology_summary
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
    positive_int,
    run_dir,
    run_options,
    say,
)
from swarm_env.sim.dynamics import Dynamics


def cmd_evaluate(args) -> int:
    """Run ``swarm-env evaluate`` (the handler ``add_evaluate`` sets).

    Args:
        args: the parsed arguments.

    Returns:
        0, the exit status.

    Raises:
        UsageError: bad input, found before any long computation.
        OutputError: the output could not be written.
    """
    from baselines.experiments.evaluate import evaluate
    from baselines.experiments.study import write_topology
    from baselines.experiments.study_config import StudyConfig
    from baselines.policies import load_policy

    try:
        policy = load_policy(args.policy)
        forward = getattr(args, "forward", "blas")
        if forward != "blas":  # a trained model's networks in one order of operations
            if not hasattr(policy, "forward"):
                raise ValueError(f"--forward {forward} is for shipped or trained models")
            policy.forward = forward
        config = StudyConfig(
            n_agents=args.n_agents,
            runs=args.runs,
            rounds=args.rounds,
            groups=args.topology,
            seed=args.seed,
            **option_values(args, ("sampling", *BAND_OPTIONS, *DYNAMICS_OPTIONS, *ENGINE_OPTIONS)),
        )
        if hasattr(policy, "check_setting"):  # a trained model: its setting must fit
            policy.check_setting(config.n_agents, config.dim)
    except ValueError as err:
        raise UsageError(str(err)) from None
    trained = getattr(policy, "options", None)
    if trained is not None and Dynamics.from_options(trained) != config.dynamics:
        say(
            f"note: {args.policy} was trained in {model_text(Dynamics.from_options(trained))}; "
            f"this evaluation runs it in {model_text(config.dynamics)} (the model flags set it)"
        )
    from baselines.experiments.evaluate import COMPARED
    from baselines.experiments.study import study_memory

    studies = 2 + (len(COMPARED) if getattr(policy, "trained", False) else 0)
    check_memory(
        study_memory(config, args.workers, studies),
        f"evaluate with --runs {args.runs} --rounds {args.rounds} --n-agents {args.n_agents}",
    )
    with run_dir(args, seed=args.seed, policy=policy.describe(), sampling=args.sampling) as run:
        result = evaluate(policy, config, workers=args.workers, progress=not args.no_progress)
        write_topology(run.path, result, "evaluate")
    print(topology_summary(result))
    print(evaluate_summary(result))
    print(run.wrote())
    return 0


def add_evaluate(sub) -> None:
    """Add the ``evaluate`` subcommand (an entry point of ``swarm_env.commands``).

    Args:
        sub: the subparsers of ``swarm-env`` (``add_subparsers``); the subcommand's
            handler is set as its ``func`` default.
    """
    from baselines.experiments.study_config import GROUPS

    p = sub.add_parser("evaluate", help="a policy on topology groups, paired against random")
    p.add_argument(
        "--policy",
        required=True,
        help=f"a baseline ({baseline_names()}), a shipped model by name (any-n, sparse-n10, "
        "sparse-n10-unshielded), or a trained model.zip or RLlib run folder (policy_numpy.npz)",
    )
    p.add_argument(
        "--topology",
        type=parse_groups,
        default=list(GROUPS),
        help=f"comma-separated groups [{','.join(GROUPS)}]",
    )
    p.add_argument("--n-agents", type=positive_int, default=10, help="agents per swarm [10]")
    p.add_argument(
        "--forward",
        choices=("blas", "fixed"),
        default="blas",
        help="how a trained model's networks run: blas (numpy's matrix products, as the "
        "committed results) or fixed (one order of operations: the same bits on every CPU, "
        "faster at large N) [blas]",
    )
    study_size_options(p)
    option_flags(p, ("sampling", *BAND_OPTIONS))
    dynamics_options(p)
    engine_options(p)
    run_options(p)
    p.set_defaults(func=cmd_evaluate)
