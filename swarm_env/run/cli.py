"""The ``swarm-env`` command line: the shell, its shared options, and ``bench``.

Each package contributes its own subcommands through the entry-point group
``swarm_env.commands`` (``pyproject.toml``): ``baselines.commands`` the experiments (``topology``,
``two-agent``, ``bellman``, ``evaluate``, ``leaderboard``, ``reproduce``), ``training.commands``
``train``, and this module ``bench``. Each entry point is a function ``add(subparsers)`` that
adds one subcommand; so this module imports nothing of the layers above it, and another installed
package can add a subcommand the same way (docs/extending.md).

Every subcommand checks all of its input (and that ``--out`` is writable) before any long
computation, exits with status 2 and a one-line message on bad input (raise ``UsageError``), and
writes results atomically: a command that writes several files writes them as one run
(``run_dir``, ``swarm_env.run.results``), which replaces the previous run in ``--out`` as a whole
or, if interrupted, not at all. The helpers below are what the subcommands share.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import shlex
import sys
from collections.abc import Sequence
from importlib.metadata import entry_points

from swarm_env.run.results import (
    OutputError,
    RunDir,
    prepare_out_dir,
    prepare_out_file,
    write_json,
)


class UsageError(Exception):
    """Bad input found before any work started."""


_NEGATIVE_NUMBER = re.compile(
    r"^-(?:[0-9][0-9_]*\.?[0-9_]*(?:[eE][-+]?[0-9]+)?|\.[0-9]+(?:[eE][-+]?[0-9]+)?"
    r"|(?i:inf|infinity|nan))$"
)
"""What reads as a negative number, not an option: argparse's own test takes ``-1`` and ``-.5``
only, so ``--range-noise -inf`` or ``-1e308`` ended in "expected one argument" instead of the
option's own message."""


class _Parser(argparse.ArgumentParser):
    """Bad arguments end with one line on stderr and status 2 (no usage dump); a negative number
    in any spelling (``-1e308``, ``-inf``) is an option's value (``_NEGATIVE_NUMBER``)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


MAX_INT = 2**63 - 1
"""The largest integer an option takes (numpy's int64): a size past it cannot be an array's, and
the memory estimates stay within float range."""


def shown_text(text: str, most: int = 60) -> str:
    """``repr(text)`` for an error message, a long one cut to its ends and its length (a
    5000-digit integer is not echoed whole)."""
    if len(text) <= most:
        return repr(text)
    return f"{text[: most // 2]!r}...{text[-8:]!r} ({len(text)} characters)"


def int_at_least(low: int, what: str):
    """An argparse type: an integer in [``low``, ``MAX_INT``]. An integer of thousands of digits
    (past Python's own limit for reading one, 4300) is refused like any other out of range."""

    def parse(text: str) -> int:
        digits = text.strip().lstrip("+-").replace("_", "")
        if len(digits) > len(str(MAX_INT)) + 1 and digits.isdigit():  # past MAX_INT: unread
            value = MAX_INT + 1 if not text.strip().startswith("-") else low - 1
        else:
            try:
                value = int(text)
            except ValueError:
                value = low - 1
        if value > MAX_INT:
            raise argparse.ArgumentTypeError(
                f"expected {what} <= 2**63 - 1, got {shown_text(text)}"
            )
        if value < low:
            raise argparse.ArgumentTypeError(f"expected {what}, got {shown_text(text)}")
        return value

    return parse


positive_int = int_at_least(1, "a positive integer")
seed_int = int_at_least(0, "a non-negative integer")


def parse_groups(text: str) -> list[str]:
    """An argparse type: comma-separated names, none empty (``''`` and ``a,,b`` are refused)."""
    return comma_items(text, "comma-separated topology groups")


def comma_items(text: str, what: str) -> list[str]:
    """The stripped items of a comma-separated list, or an ArgumentTypeError naming ``what``
    if the list or one of its items is empty."""
    items = [g.strip() for g in text.split(",")]
    if not all(items):
        raise argparse.ArgumentTypeError(f"expected {what}, none empty; got {text!r}")
    return items


def out_dir(args) -> object:
    try:
        return prepare_out_dir(args.out)
    except ValueError as err:
        raise UsageError(str(err)) from None


# What an interrupt (Ctrl-C) leaves behind, for main's message; _run_dir keeps it up to date.
_INTERRUPTED = ["nothing was written"]


@contextlib.contextmanager
def run_dir(args, seed=None, **extra):
    """The staging folder of this run in ``--out`` (``swarm_env.run.results.RunDir``): the files
    written into ``run.path`` replace the previous run in ``--out`` when the block ends."""
    command = shlex.join(["swarm-env", *(getattr(args, "argv", None) or sys.argv[1:])])
    try:
        run = RunDir(args.out, command=command, seed=seed, extra=extra).open()
    except ValueError as err:
        raise UsageError(str(err)) from None
    _INTERRUPTED[0] = f"nothing of this run was written; {run.out} still holds {run.previous()}"
    with run:
        yield run
        if hasattr(args, "cluster"):  # an experiment's manifest says where its chunks ran
            from swarm_env.run.workers import where

            run.extra["where"] = where()
    _INTERRUPTED[0] = f"its results had been written to {run.out}"


def say(text: str) -> None:
    """Print while a run is still computing: a reader that went away (``| head``) must not
    abort the run, so further output goes to the null device instead."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def check_memory(needed: int, what: str) -> None:
    from swarm_env.memory import check_fits

    try:
        check_fits(needed, what)
    except ValueError as err:
        raise UsageError(str(err)) from None


MAX_SECONDS = 86_400.0
"""The longest duration an option takes (a day): ``bench --seconds 1e308`` would never end."""


def positive_seconds(text: str) -> float:
    """An argparse type: a number of seconds in (0, ``MAX_SECONDS``]."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and 0 < value <= MAX_SECONDS):
        raise argparse.ArgumentTypeError(
            f"expected a number of seconds in (0, {MAX_SECONDS:.0f}] (a day at most), got {text!r}"
        )
    return value


def table(header: Sequence[str], rows: Sequence[Sequence]) -> str:
    cells = [list(map(str, header))] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def run_options(p: argparse.ArgumentParser) -> None:
    """Options every long-running experiment shares: ``--workers``, ``--address``, ``--out``,
    ``--no-progress``. ``main`` runs a command with ``--address`` on that Ray cluster
    (``swarm_env.run.workers.on_cluster``)."""
    from swarm_env.run.workers import default_workers

    p.add_argument(
        "--workers",
        type=positive_int,
        default=default_workers(),
        help="worker processes, capped to the chunks and the cores (with --address the "
        "cluster's CPUs instead); results do not depend on it [both cores]",
    )
    p.add_argument(
        "--address",
        dest="cluster",
        metavar="HOST:PORT|auto",
        default=None,
        help="run the chunks as tasks on the running Ray cluster there (`ray start --head` "
        "prints it; auto: the one this machine joined), as many at a time as it has CPUs; "
        "the same results as on this machine [this machine's worker processes]",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def option_help(name: str, default: str | None = None) -> str:
    """The help of the flag that sets environment option ``name``: the help text declared in
    ``swarm_env.options.EnvOptions``, then the default (``default``, else the declared one)."""
    from swarm_env.options import EnvOptions

    shown = EnvOptions.default(name) if default is None else default
    shown = f"{shown:g}" if isinstance(shown, float) else shown
    return f"{EnvOptions.declaration(name).help} [{shown}]"


def band_options(p: argparse.ArgumentParser) -> None:
    """The tolerance band (units of V), see ``swarm_env.sim.band``."""
    from swarm_env.options import EnvOptions

    for name in ("band_margin", "band_lock"):
        flag = "--" + name.replace("_", "-")
        p.add_argument(flag, type=float, default=EnvOptions.default(name), help=option_help(name))


def band_from_args(args):
    """The ``ToleranceBand`` of ``band_options``."""
    from swarm_env.sim.band import ToleranceBand

    return ToleranceBand(margin=args.band_margin, lock=args.band_lock)


def _activation(text: str):
    if text == "sequential":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a probability in (0, 1] or 'sequential', got {text!r}"
        ) from None


def dynamics_options(p: argparse.ArgumentParser) -> None:
    """The model beyond the paper's (``swarm_env.sim.dynamics``): range noise, activation,
    shield. Defaults, choices and help are the options' declarations (``EnvOptions``)."""
    from swarm_env.options import EnvOptions

    default = EnvOptions.default
    g = p.add_argument_group("model", "beyond the idealised model (lengths in units of V)")
    g.add_argument(
        "--range-noise",
        type=float,
        default=default("range_noise"),
        help=option_help("range_noise"),
    )
    g.add_argument(
        "--noise-model",
        choices=EnvOptions.declaration("noise_model").choices,
        default=default("noise_model"),
        help=option_help("noise_model"),
    )
    g.add_argument(
        "--noise-margin",
        type=float,
        default=default("noise_margin"),
        help=option_help("noise_margin"),
    )
    g.add_argument(
        "--activation",
        type=_activation,
        default=default("activation"),
        help=option_help("activation"),
    )
    g.add_argument(
        "--no-shield",
        dest="shield",
        action="store_false",
        help=option_help("shield"),
    )
    g.add_argument(
        "--max-step",
        type=float,
        default=default("max_step"),
        help=option_help("max_step", "0.5"),
    )


def dynamics_from_args(args):
    """The ``Dynamics`` of ``dynamics_options`` (a ``UsageError`` naming a bad option)."""
    from swarm_env.sim.dynamics import Dynamics

    try:
        return Dynamics(**{name: getattr(args, name) for name in Dynamics.names()})
    except ValueError as err:
        raise UsageError(str(err)) from None


# ---------------------------------------------------------------------------------------------
# bench


def _report_large(row: dict) -> None:
    rss = "" if row["peak_rss_mib"] is None else f"{row['peak_rss_mib']:,.0f}"
    print(
        f"{row['component']:>10}  {row['dim']:>3}  {row['n_agents']:>8}  {row['mean_degree']:>6.2f}"
        f"  {row['ms_per_step']:>9.3f}  {row['best_ms_per_step']:>9.3f}"
        f"  {row['agent_steps_per_s']:>13,.0f}  {row['edges_lost']:>4}  {rss:>13}",
        flush=True,
    )


def _report_large_env(row: dict) -> None:
    print(
        f"{row['component']:>12}  {row['n_agents']:>8}  {row['batch']:>6}"
        f"  {row['agent_steps_per_s']:>13,.0f}  {row['env_steps_per_s']:>11,.1f}",
        flush=True,
    )


def cmd_bench(args) -> int:
    from swarm_env.run.bench import bench_workers, run_bench, run_large_bench, run_large_env_bench

    if args.training and args.large:
        raise UsageError("bench: choose one of --large and --training")
    if args.json is not None:
        try:
            prepare_out_file(args.json)
        except ValueError as err:
            raise UsageError(str(err)) from None
    if args.training:
        return _bench_training(args)
    if args.large:
        print(
            f"{'component':>10}  dim  n_agents  degree  ms/step  best ms/step"
            "  agent-steps/s  lost  peak RSS MiB"
        )
        rows = run_large_bench(seconds=args.seconds, report=_report_large)
        print(
            f"\n{'component':>12}  n_agents  swarms  agent-steps/s  env-steps/s  "
            "(geometric starts, histogram observations)"
        )
        rows += run_large_env_bench(seconds=args.seconds, report=_report_large_env)
        return _write_rows(args.json, rows)
    if bench_workers(args.workers) < args.workers:
        print(
            f"swarm-env bench: --workers {args.workers} capped to the "
            f"{bench_workers(args.workers)} usable cores",
            file=sys.stderr,
        )
    print(f"{'component':>15}  n_agents   batch  workers  agent-steps/s  env-steps/s")

    def report(row: dict) -> None:
        print(
            f"{row['component']:>15}  {row['n_agents']:>8}  {row['batch']:>6}  {row['workers']:>7}"
            f"  {row['agent_steps_per_s']:>13,.0f}  {row['env_steps_per_s']:>11,.0f}",
            flush=True,
        )

    rows = run_bench(workers=args.workers, seconds=args.seconds, report=report)
    return _write_rows(args.json, rows)


def _report_training(row: dict, first: bool) -> None:
    if first:  # the header with the first row: the suite checks its extra before any output
        print(f"{'component':>9}  {'setting':>10}  {'steps':>9}  {'seconds':>7}  agent-steps/s")
    print(
        f"{row['component']:>9}  {row['setting']:>10}  {row['steps']:>9,}  {row['seconds']:>7.1f}"
        f"  {row['agent_steps_per_s']:>13,.0f}",
        flush=True,
    )


def _bench_training(args) -> int:
    from swarm_env.run.bench import bench_suite

    suite = bench_suite("train")
    if suite is None:
        from swarm_env.install import extra_hint

        raise UsageError(f"bench --training needs the train extra: {extra_hint('train')}")
    shown: list[dict] = []

    def report(row: dict) -> None:
        _report_training(row, first=not shown)
        shown.append(row)

    rows = suite(seconds=args.seconds, report=report)
    rates = {row["setting"]: row["agent_steps_per_s"] for row in rows}
    if rates.get("sparse-n10") and "any-n-ppo" in rates:
        print(f"any-n-ppo / sparse-n10: {rates['any-n-ppo'] / rates['sparse-n10']:.2f}")
    return _write_rows(args.json, rows)


def _write_rows(path, rows: list[dict]) -> int:
    if path is not None:
        try:
            write_json(path, rows)
        except OSError as err:
            raise OutputError(
                f"cannot write {path}: {err.strerror or err}; the rows are printed above "
                "and nothing was written"
            ) from None
        print(f"wrote {path}")
    return 0


def add_bench(sub) -> None:
    """The ``bench`` subcommand (an entry point of ``swarm_env.commands``)."""
    p = sub.add_parser("bench", help="throughput of the core and the environment")
    p.add_argument(
        "--workers", type=positive_int, default=1, help="also measure with this many processes [1]"
    )
    p.add_argument(
        "--seconds", type=positive_seconds, default=1.5, help="time per setting, > 0 [1.5]"
    )
    p.add_argument("--json", help="write the rows as a JSON list to this file")
    p.add_argument(
        "--large",
        action="store_true",
        help="instead: one large swarm (N = 100 to 10^5, geometric start, mean degree ~8) on the "
        "grid index, ms per step and peak memory",
    )
    p.add_argument(
        "--training",
        action="store_true",
        help="instead: PPO training agent-steps/s of the shipped settings sparse-n10 (an MLP) "
        "and any-n-ppo (the any-size network) (--seconds each, after a warm-up; the train extra)",
    )
    p.set_defaults(func=cmd_bench)


# ---------------------------------------------------------------------------------------------

COMMAND_GROUP = "swarm_env.commands"
ORDER = (
    "topology",
    "two-agent",
    "bellman",
    "evaluate",
    "leaderboard",
    "activation",
    "reproduce",
    "render",
    "train",
    "bench",
)
"""The order of the subcommands in ``--help``; others follow in name order."""


def build_parser() -> argparse.ArgumentParser:
    """The parser with every subcommand that an installed package registers."""
    parser = _Parser(
        prog="swarm-env",
        description="Range-only swarm dispersion: experiments, training and benchmarks.",
    )
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=_Parser
    )
    found = {ep.name: ep for ep in entry_points(group=COMMAND_GROUP)}
    if not found:
        raise SystemExit(
            "swarm-env: no subcommands are registered: install the project "
            "(pip install -c constraints.txt -e .) so its entry points exist"
        )
    rank = {name: k for k, name in enumerate(ORDER)}
    for name in sorted(found, key=lambda n: (rank.get(n, len(ORDER)), n)):
        found[name].load()(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    _INTERRUPTED[0] = "nothing was written"
    from swarm_env.run.cluster import ClusterError
    from swarm_env.run.workers import on_cluster

    try:
        # The experiments' --address (run_options: "cluster"); train's own is RLlib's, its own.
        address = getattr(args, "cluster", None)
        if address is not None:
            from swarm_env.run.cluster import check_address

            try:
                check_address(address)
            except ValueError as err:
                raise UsageError(str(err)) from None
        with on_cluster(address):
            return args.func(args)
    except UsageError as err:
        print(f"swarm-env {args.command}: error: {err}", file=sys.stderr)
        return 2
    except OutputError as err:
        print(f"swarm-env {args.command}: error: {err}", file=sys.stderr)
        return 1
    except ClusterError as err:
        print(f"swarm-env {args.command}: error: {err}; {_INTERRUPTED[0]}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # e.g. piped into `head`: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except KeyboardInterrupt:
        print(f"\nswarm-env {args.command}: interrupted; {_INTERRUPTED[0]}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    # ``python -m swarm_env.run.cli``: run the imported module's main, whose state (the interrupt
    # message) the subcommands update, not this ``__main__`` copy's.
    from swarm_env.run.cli import main as _main

    sys.exit(_main())
