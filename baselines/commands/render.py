"""``swarm-env render``: a video of one episode of a policy (or two side by side)."""

from __future__ import annotations

import argparse

from baselines.commands.shared import baseline_names
from swarm_env.run.cli import (
    DYNAMICS_OPTIONS,
    UsageError,
    dynamics_options,
    option_values,
    positive_int,
    seed_int,
)


def _fps(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not 1.0 <= value <= 60.0:
        raise argparse.ArgumentTypeError(f"expected frames per second in [1, 60], got {text!r}")
    return value


def cmd_render(args) -> int:
    """Run ``swarm-env render`` (the handler ``add_render`` sets).

    Args:
        args: the parsed arguments.

    Returns:
        0, the exit status.

    Raises:
        UsageError: bad input, found before any long computation.
        OutputError: the output could not be written.
    """
    from baselines.experiments import video
    from swarm_env.run.results import OutputError, prepare_out_file
    from swarm_env.sim.dynamics import Dynamics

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
            dynamics=Dynamics(**option_values(args, DYNAMICS_OPTIONS)),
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
    """Add the ``render`` subcommand (an entry point of ``swarm_env.commands``).

    Args:
        sub: the subparsers of ``swarm-env`` (``add_subparsers``); the subcommand's
            handler is set as its ``func`` default.
    """
    from baselines.experiments.video import MAX_ROUNDS, SIZES
    from swarm_env.run.cli import int_at_least

    p = sub.add_parser("render", help="a video of one episode of a policy (or two side by side)")
    p.add_argument(
        "--policy",
        required=True,
        help=f"a baseline ({baseline_names()}), a shipped model by name (any-n, sparse-n10, "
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
