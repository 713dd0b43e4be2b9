"""The experiments' subcommands: ``topology``, ``two-agent``, ``bellman``, ``evaluate``,
``leaderboard``, ``reproduce``, ``activation`` and ``render``, each added to ``swarm-env`` by an
entry point (``add_*``) of ``swarm_env.commands``.
"""

from __future__ import annotations

import argparse
import os
import sys

from baselines.outputs import (
    evaluate_summary,
    topology_figures,
    topology_summary,
    two_agent_summary,
    write_topology,
)
from swarm_env.options import EnvOptions
from swarm_env.run.cli import (
    UsageError,
    band_from_args,
    band_options,
    check_memory,
    comma_items,
    dynamics_from_args,
    dynamics_options,
    option_help,
    parse_groups,
    positive_int,
    run_dir,
    run_options,
    say,
    seed_int,
)
from swarm_env.run.results import write_json
from swarm_env.sim.dynamics import Dynamics


def _baselines() -> str:
    """The registered baselines for a help text: ``random, alpha[=A], ballistic, ...``."""
    from baselines.policies import POLICIES

    return ", ".join(f"{name}[=A]" if name == "alpha" else name for name in POLICIES)


def _sizes(text: str) -> list[int]:
    from swarm_env.run.cli import MAX_INT, int_at_least, shown_text

    size = int_at_least(2, "distinct integers >= 2")  # MAX_INT at most, however many digits
    items = comma_items(text, "integers like 10 or 10,20,50")  # none empty
    if not all(t.lstrip("+-").replace("_", "").isdigit() for t in items):
        raise argparse.ArgumentTypeError(
            f"expected integers like 10 or 10,20,50, got {shown_text(text)}"
        )
    try:
        sizes = [size(t) for t in items]
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"expected distinct integers >= 2 (at most {MAX_INT}), got {shown_text(text)}"
        ) from None
    if len(set(sizes)) != len(sizes):
        raise argparse.ArgumentTypeError(f"expected distinct integers >= 2, got {text!r}")
    return sizes


def _target(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1), got {text!r}") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"the target must lie in (0, 1), got {text!r}")
    return value


def cmd_topology(args) -> int:
    from baselines.study import StudyConfig, run_topology_study

    try:
        configs = [
            StudyConfig(
                n_agents=n,
                runs=args.runs,
                rounds=args.rounds,
                groups=args.groups,
                seed=args.seed,
                dim=args.dim,
                band=band_from_args(args),
                sampling=args.sampling,
                dynamics=dynamics_from_args(args),
            )
            for n in args.n_agents
        ]
    except ValueError as err:
        raise UsageError(str(err)) from None
    from baselines.study import study_memory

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
    print(f"wrote {run.out}: {', '.join(run.files)} and manifest.json")
    return 0


def cmd_two_agent(args) -> int:
    from baselines import figures_two_agent as f2
    from baselines.two_agent import run_two_agent, two_agent_memory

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
    print(f"wrote {run.out}: {', '.join(run.files)} and manifest.json")
    return 0


def cmd_bellman(args) -> int:
    from baselines.bellman import check_bellman, solve_bellman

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


def _model_text(dynamics) -> str:
    options = dynamics.describe()
    if not options:
        return "the idealised model"
    return "the model with " + ", ".join(f"{k}={v!r}" for k, v in options.items())


def cmd_evaluate(args) -> int:
    from baselines.evaluate import evaluate
    from baselines.policies import load_policy
    from baselines.study import StudyConfig

    try:
        policy = load_policy(args.policy)
        config = StudyConfig(
            n_agents=args.n_agents,
            runs=args.runs,
            rounds=args.rounds,
            groups=args.topology,
            seed=args.seed,
            band=band_from_args(args),
            sampling=args.sampling,
            dynamics=dynamics_from_args(args),
        )
        if hasattr(policy, "check_setting"):  # a trained model: its setting must fit
            policy.check_setting(config.n_agents, config.dim)
    except ValueError as err:
        raise UsageError(str(err)) from None
    trained = getattr(policy, "options", None)
    if trained is not None and Dynamics.from_options(trained) != config.dynamics:
        say(
            f"note: {args.policy} was trained in {_model_text(Dynamics.from_options(trained))}; "
            f"this evaluation runs it in {_model_text(config.dynamics)} (the model flags set it)"
        )
    from baselines.evaluate import COMPARED
    from baselines.study import study_memory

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
    print(f"wrote {run.out}: {', '.join(run.files)} and manifest.json")
    return 0


def _names(text: str) -> list[str]:
    return comma_items(text, "comma-separated policy names")


def cmd_leaderboard(args) -> int:
    from baselines.leaderboard import (
        LeaderboardConfig,
        leaderboard_entries,
        leaderboard_memory,
        models_found,
        run_leaderboard,
        summary,
        write_leaderboard,
    )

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
    print(f"wrote {run.out}: {', '.join(run.files)} and manifest.json")
    return 0


def cmd_reproduce(args) -> int:
    from baselines.reproduce import reproduce, reproduce_memory
    from baselines.study import PAPER_SEED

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


def _sampling_option(p) -> None:
    p.add_argument(
        "--sampling",
        choices=EnvOptions.declaration("sampling").choices,
        default=EnvOptions.default("sampling"),
        help=option_help("sampling"),
    )


def _dim_option(p) -> None:
    p.add_argument(
        "--dim",
        type=int,
        choices=EnvOptions.declaration("dim").choices,
        default=EnvOptions.default("dim"),
        help=option_help("dim"),
    )


def _study_size_options(p) -> None:
    """``--runs``, ``--rounds`` and ``--seed`` of the studies that run the topology study."""
    from baselines.study import PAPER_SEED

    p.add_argument("--runs", type=positive_int, default=200, help="runs per group [200]")
    p.add_argument("--rounds", type=positive_int, default=5000, help="rounds per run [5000]")
    p.add_argument("--seed", type=seed_int, default=PAPER_SEED, help=f"base seed [{PAPER_SEED}]")


def add_topology(sub) -> None:
    """The ``topology`` subcommand (an entry point of ``swarm_env.commands``)."""
    from baselines.study import GROUPS

    p = sub.add_parser("topology", help="the topology study")
    p.add_argument(
        "--n-agents",
        type=_sizes,
        default=[10],
        help="agents per swarm, or several (10,20,50) for the size study; the first writes "
        "topology.json, the others topology_nN.json [10]",
    )
    _study_size_options(p)
    p.add_argument(
        "--groups",
        type=parse_groups,
        default=list(GROUPS),
        help=f"comma-separated groups [{','.join(GROUPS)}]",
    )
    _dim_option(p)
    _sampling_option(p)
    band_options(p)
    dynamics_options(p)
    run_options(p)
    p.set_defaults(func=cmd_topology)


def add_two_agent(sub) -> None:
    """The ``two-agent`` subcommand (an entry point of ``swarm_env.commands``)."""
    from baselines.study import PAPER_SEED

    p = sub.add_parser("two-agent", help="the two-agent Monte Carlo")
    p.add_argument("--runs", type=positive_int, default=1_000_000, help="runs [1000000]")
    p.add_argument("--rounds", type=positive_int, default=100, help="rounds per run [100]")
    p.add_argument("--target", type=_target, default=0.97, help="target b in (0, 1) [0.97]")
    p.add_argument("--seed", type=seed_int, default=PAPER_SEED, help=f"seed [{PAPER_SEED}]")
    run_options(p)
    p.set_defaults(func=cmd_two_agent)


def add_bellman(sub) -> None:
    """The ``bellman`` subcommand (an entry point of ``swarm_env.commands``)."""
    from baselines.bellman import SCHEMES

    p = sub.add_parser("bellman", help="the Bellman equation of the mean hitting time")
    p.add_argument("--cells", type=positive_int, default=400, help="cells M [400]")
    p.add_argument("--quadrature", type=positive_int, default=256, help="points Q per angle [256]")
    p.add_argument("--target", type=_target, default=0.97, help="target b in (0, 1) [0.97]")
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


def add_evaluate(sub) -> None:
    """The ``evaluate`` subcommand (an entry point of ``swarm_env.commands``)."""
    from baselines.study import GROUPS

    p = sub.add_parser("evaluate", help="a policy on topology groups, paired against random")
    p.add_argument(
        "--policy",
        required=True,
        help=f"a baseline ({_baselines()}), a shipped model by name (any-n, sparse-n10, "
        "sparse-n10-unshielded), or a trained model.zip or RLlib run folder (policy_numpy.npz)",
    )
    p.add_argument(
        "--topology",
        type=parse_groups,
        default=list(GROUPS),
        help=f"comma-separated groups [{','.join(GROUPS)}]",
    )
    p.add_argument("--n-agents", type=positive_int, default=10, help="agents per swarm [10]")
    _study_size_options(p)
    _sampling_option(p)
    band_options(p)
    dynamics_options(p)
    run_options(p)
    p.set_defaults(func=cmd_evaluate)


def add_leaderboard(sub) -> None:
    """The ``leaderboard`` subcommand (an entry point of ``swarm_env.commands``)."""
    from baselines.leaderboard import (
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
        type=_sizes,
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
    _dim_option(p)
    p.add_argument(
        "--policies",
        type=_names,
        default=None,
        help=f"comma-separated subset: baselines ({_baselines()}), shipped models by folder "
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


def add_reproduce(sub) -> None:
    """The ``reproduce`` subcommand (an entry point of ``swarm_env.commands``)."""

    p = sub.add_parser("reproduce", help="all of the paper's experiments, figures and REPORT.md")
    p.add_argument("--quick", action="store_true", help="reduced sizes, finishes in seconds")
    run_options(p)
    p.set_defaults(func=cmd_reproduce)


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
    from baselines.activation import plot, run_activation_study, summary
    from baselines.study import StudyConfig, study_memory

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
    print(f"wrote {run.out}: {', '.join(run.files)} and manifest.json")
    return 0


def add_activation(sub) -> None:
    """The ``activation`` subcommand (an entry point of ``swarm_env.commands``)."""
    from baselines.activation import ACTIVATIONS, DEFAULT_GROUPS
    from baselines.study import GROUPS

    p = sub.add_parser("activation", help="the random rule under asynchronous activation")
    p.add_argument(
        "--activation",
        type=_activations,
        default=list(ACTIVATIONS),
        help="comma-separated probabilities in (0, 1] and/or 'sequential' "
        f"[{','.join(map(str, ACTIVATIONS))}]",
    )
    p.add_argument("--n-agents", type=positive_int, default=10, help="agents per swarm [10]")
    _study_size_options(p)
    p.add_argument(
        "--groups",
        type=parse_groups,
        default=list(DEFAULT_GROUPS),
        help=f"comma-separated groups of {','.join(GROUPS)} [{','.join(DEFAULT_GROUPS)}]",
    )
    run_options(p)
    p.set_defaults(func=cmd_activation)


def _fps(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not 1.0 <= value <= 60.0:
        raise argparse.ArgumentTypeError(f"expected frames per second in [1, 60], got {text!r}")
    return value


def cmd_render(args) -> int:
    from baselines import video
    from swarm_env.run.results import OutputError, prepare_out_file

    specs = [args.policy] + ([args.side_by_side] if args.side_by_side else [])
    try:
        fmt = video.video_format(args.out)
        if fmt == "mp4" and video.mp4_encoder() is None:
            raise ValueError(video.MP4_HELP)
        out = prepare_out_file(args.out)
        episodes = video.start_episodes(
            specs,
            n_agents=args.n_agents,
            topology=args.topology,
            seed=args.seed,
            rounds=args.rounds,
            size=args.size,
            disks=not args.no_disks,
            dynamics=dynamics_from_args(args),
        )
    except ValueError as err:
        raise UsageError(str(err)) from None
    from tqdm import tqdm

    bar = tqdm(total=args.rounds, unit="round", disable=args.no_progress, leave=False)
    try:
        count = video.write_video(
            out, video.episode_frames(episodes, args.rounds, lambda: bar.update(1)), args.fps
        )
    except OSError as err:
        raise OutputError(f"cannot write {out}: {err}; nothing was written") from None
    finally:
        bar.close()
    last = ", ".join(f"{e.label} {e.diameter:.2f}" for e in episodes)
    print(f"wrote {out}: {count} frames at {args.fps:g} fps; final diameter {last}")
    return 0


def add_render(sub) -> None:
    """The ``render`` subcommand (an entry point of ``swarm_env.commands``)."""
    from baselines.video import MAX_ROUNDS, SIZES
    from swarm_env.run.cli import int_at_least

    p = sub.add_parser("render", help="a video of one episode of a policy (or two side by side)")
    p.add_argument(
        "--policy",
        required=True,
        help=f"a baseline ({_baselines()}), a shipped model by name (any-n, sparse-n10, "
        "sparse-n10-unshielded), or a trained model.zip or RLlib run folder (policy_numpy.npz)",
    )
    p.add_argument(
        "--side-by-side",
        metavar="POLICY2",
        help="a second policy beside the first, from the same start (same seed)",
    )
    p.add_argument("--topology", default="sparse", help="the start's topology class [sparse]")
    p.add_argument("--n-agents", type=positive_int, default=10, help="agents [10]")
    p.add_argument("--seed", type=seed_int, default=0, help="the episode's seed [0]")
    p.add_argument(
        "--rounds",
        type=int_at_least(1, "a positive integer"),
        default=100,
        help=f"rounds, at most {MAX_ROUNDS} (the video has one frame more) [100]",
    )
    p.add_argument("--fps", type=_fps, default=12.0, help="frames per second, 1 to 60 [12]")
    p.add_argument(
        "--size",
        type=int,
        default=256,
        help=f"side of one panel in pixels, {SIZES[0]} to {SIZES[1]} [256]",
    )
    p.add_argument("--no-disks", action="store_true", help="do not draw the certified disks")
    dynamics_options(p)
    p.add_argument(
        "--out",
        required=True,
        help="the video: .gif (Pillow) or .mp4 (needs ffmpeg: pip install imageio-ffmpeg)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_render)
