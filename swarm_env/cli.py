"""The ``swarm-env`` command line.

The command line is the application shell over every layer: subcommands for experiments import
``baselines`` (and, for training, ``training``) inside their handlers, so that ``import swarm_env``
never needs them. Every subcommand checks all of its input (and that ``--out`` is writable) before
any long computation, exits with status 2 and a one-line message on bad input, and writes results
atomically.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from swarm_env.results import prepare_out_dir, write_csv, write_json


class UsageError(Exception):
    """Bad input found before any work started."""


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def _groups(text: str) -> list[str]:
    return [g.strip() for g in text.split(",") if g.strip()]


def _out(args) -> object:
    try:
        return prepare_out_dir(args.out)
    except ValueError as err:
        raise UsageError(str(err)) from None


def _table(header: Sequence[str], rows: Sequence[Sequence]) -> str:
    cells = [list(map(str, header))] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# topology


def topology_summary(result: dict) -> str:
    """The human summary table of a ``topology.json`` result."""
    rows = []
    for name, g in result["groups"].items():
        d, s = g["final_diameter"], g["tree_stretch"]
        rows.append([
            name, g["runs"], f"{d['median']:.3f}", f"[{d['q25']:.3f}, {d['q75']:.3f}]",
            f"{s['median']:.3f}", g["edges_lost"], g["connectivity_lost_runs"], g["edges_gained"],
            f"{g['boundary_edges']['median']:g}",
        ])  # fmt: skip
    head = ["group", "runs", "diam/V", "IQR", "stretch", "lost", "disconn", "gained", "bnd"]
    return (
        f"topology study: N = {result['n_agents']}, {result['rounds']} rounds, "
        f"seed {result['seed']}, {result['seconds']:.1f} s\n" + _table(head, rows)
    )


def write_topology(out, result: dict, stem: str = "topology") -> None:
    """``{stem}.json`` (contract + series) and ``{stem}_runs.csv`` (one row per run)."""
    from swarm_env.study import RUN_FIELDS

    per_run = result["per_run"]
    rows = []
    for group, runs in per_run.items():
        for i in range(len(runs["final_diameter"])):
            rows.append([group, i] + [runs[k][i] for k in RUN_FIELDS])
    write_csv(out / f"{stem}_runs.csv", ["group", "run", *RUN_FIELDS], rows)
    write_json(out / f"{stem}.json", {k: v for k, v in result.items() if k != "per_run"})


def cmd_topology(args) -> int:
    from swarm_env.study import StudyConfig, run_topology_study

    try:
        config = StudyConfig(
            n_agents=args.n_agents, runs=args.runs, rounds=args.rounds, groups=args.groups,
            seed=args.seed, dim=args.dim,
        )  # fmt: skip
    except ValueError as err:
        raise UsageError(str(err)) from None
    out = _out(args)
    result = run_topology_study(config, workers=args.workers, progress=not args.no_progress)
    write_topology(out, result)
    print(topology_summary(result))
    print(f"wrote {out / 'topology.json'} and {out / 'topology_runs.csv'}")
    return 0


# ---------------------------------------------------------------------------------------------
# bench


def cmd_bench(args) -> int:
    from swarm_env.bench import run_bench

    if args.json:
        try:
            prepare_out_dir(__import__("pathlib").Path(args.json).resolve().parent)
        except ValueError as err:
            raise UsageError(str(err)) from None
    head = ["component", "n_agents", "batch", "workers", "agent-steps/s", "env-steps/s"]
    print("  ".join(head))

    def report(row: dict) -> None:
        print(
            f"{row['component']:>9}  {row['n_agents']:>8}  {row['batch']:>5}  {row['workers']:>7}"
            f"  {row['agent_steps_per_s']:>13,.0f}  {row['env_steps_per_s']:>11,.0f}",
            flush=True,
        )

    rows = run_bench(workers=args.workers, seconds=args.seconds, report=report)
    if args.json:
        write_json(args.json, rows)
        print(f"wrote {args.json}")
    return 0


# ---------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    from swarm_env.study import GROUPS, PAPER_SEED, default_workers

    parser = argparse.ArgumentParser(
        prog="swarm-env",
        description="Range-only swarm dispersion: experiments and benchmarks.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("topology", help="the topology study (SPEC 2.3)")
    p.add_argument("--n-agents", type=_positive_int, default=10, help="agents per swarm [10]")
    p.add_argument("--runs", type=_positive_int, default=200, help="runs per group [200]")
    p.add_argument("--rounds", type=_positive_int, default=5000, help="rounds per run [5000]")
    p.add_argument(
        "--groups", type=_groups, default=list(GROUPS),
        help=f"comma-separated groups [{','.join(GROUPS)}]",
    )  # fmt: skip
    p.add_argument("--seed", type=_seed, default=PAPER_SEED, help=f"base seed [{PAPER_SEED}]")
    p.add_argument("--dim", type=int, choices=(2, 3), default=2, help="2 or 3 [2]")
    p.add_argument(
        "--workers",
        type=_positive_int,
        default=default_workers(),
        help="worker processes; results do not depend on it [both cores]",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_topology)

    p = sub.add_parser("bench", help="throughput of the core and the environment")
    p.add_argument(
        "--workers", type=_positive_int, default=1, help="also measure with this many processes [1]"
    )
    p.add_argument("--seconds", type=float, default=1.5, help="time per setting [1.5]")
    p.add_argument("--json", help="write the rows as a JSON list to this file")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except UsageError as err:
        print(f"swarm-env {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"swarm-env {args.command}: interrupted; no partial results written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
