"""The ``swarm-env`` command line: the shell and the options its subcommands share.

Each package contributes its own subcommands through the entry-point group
``swarm_env.commands`` (``pyproject.toml``): ``baselines.commands`` the experiments (``topology``,
``two-agent``, ``bellman``, ``evaluate``, ``leaderboard``, ``reproduce``, ``activation``,
``render``), ``training.commands`` ``train``, and ``swarm_env.run.bench_command`` ``bench``. Each
entry point is a function ``add(subparsers)`` that adds one subcommand; so this module imports
nothing of the layers above it, and another installed package can add a subcommand the same way
(docs/extending.md).

Every subcommand checks all of its input (and that ``--out`` is writable) before any long
computation, exits with status 2 and a one-line message on bad input (raise ``UsageError``), and
writes results atomically: a command that writes several files writes them as one run
(``run_dir``, ``swarm_env.run.results``), which replaces the previous run in ``--out`` as a whole
or, if interrupted, not at all. The helpers below are what the subcommands share.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import re
import shlex
import sys
from collections.abc import Sequence
from importlib.metadata import entry_points
from typing import Any

from swarm_env.run.results import (
    OutputError,
    RunDir,
    prepare_out_dir,
)


class UsageError(Exception):
    """Bad input found before any work started."""


_NEGATIVE_NUMBER = re.compile(
    r"^-(?:[0-9][0-9_]*\.?[0-9_]*(?:[eE][-+]?[0-9]+)?|\.[0-9]+(?:[eE][-+]?[0-9]+)?"
    r"|(?i:inf|infinity|nan))$"
)
"""What reads as a negative number, not an option: ``-1``, ``-.5``, ``-1e308``, ``-inf``, ``-nan``
(argparse's own test takes the first two only), so such a value reaches the option's own check."""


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


BAND_OPTIONS = ("band_margin", "band_lock")
"""The tolerance band's options (units of V, ``swarm_env.sim.band``)."""
DYNAMICS_OPTIONS = (
    "range_noise",
    "noise_model",
    "noise_margin",
    "activation",
    "shield",
    "max_step",
)
"""The model beyond the paper's (``swarm_env.sim.dynamics``): range noise, activation, shield."""
ENGINE_OPTIONS = ("backend", "device")
"""Where the rounds run (``swarm_env.sim.backend``): the same results on either backend."""


def _activation(text: str):
    if text == "sequential":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a probability in (0, 1] or 'sequential', got {text!r}"
        ) from None


_READERS: dict[str, Any] = {"int": int, "float": float, "float | None": float}
"""The argparse type of an option's flag, by the option's declared type (its annotation)."""
_OWN_READERS: dict[str, Any] = {"activation": _activation}
"""The options whose flags read their value their own way (a number or a name)."""


def option_flag(name: str) -> tuple[list[str], dict[str, Any]]:
    """The flag of environment option ``name`` as ``add_argument`` takes it, generated from its
    declaration in ``swarm_env.options.EnvOptions``.

    Args:
        name: an option of ``EnvOptions``.

    Returns:
        ``(flags, keywords)`` for ``add_argument``, ``--name-with-dashes`` taking a value of the
        declared type (an integer or a number; one of the declared ``choices`` where there are some)
        with the declared default, or, for an option that is True by default, ``--no-name`` turning
        it off; the help is ``option_help``'s (a default of None shows the value it stands for).

    Raises:
        KeyError: if ``name`` is not an option.
    """
    from swarm_env.options import EnvOptions
    from swarm_env.sim.dynamics import DEFAULT_MAX_STEP

    spec, default = EnvOptions.declaration(name), EnvOptions.default(name)
    field_type = {f.name: f.type for f in dataclasses.fields(EnvOptions)}[name]
    type_name = field_type if isinstance(field_type, str) else getattr(field_type, "__name__", "")
    flag = "--" + name.replace("_", "-")
    if default is True:
        off = "--no-" + name.replace("_", "-")
        help_ = f"turn {name} off (on by default): {EnvOptions.declaration(name).help}"
        return [off], {"dest": name, "action": "store_false", "help": help_}
    shown = {"max_step": f"{DEFAULT_MAX_STEP:g}"}.get(name) if default is None else None
    keywords: dict[str, Any] = {"default": default, "help": option_help(name, shown)}
    reader = _OWN_READERS.get(name, _READERS.get(type_name))
    if spec.choices is not None:
        keywords["choices"] = tuple(spec.choices)
    if reader is not None and (spec.choices is None or reader is int):
        keywords["type"] = reader
    return [flag], keywords


def option_flags(
    p: argparse.ArgumentParser,
    names: Sequence[str],
    title: str | None = None,
    description: str | None = None,
) -> None:
    """Add the flags of the environment options ``names`` (``option_flag``) to ``p``.

    Args:
        p: the subcommand's parser.
        names: options of ``swarm_env.options.EnvOptions``, in the order of the help.
        title: where given, the flags go into an argument group of this title.
        description: the group's description.
    """
    target = p.add_argument_group(title, description) if title is not None else p
    for name in names:
        flags, keywords = option_flag(name)
        target.add_argument(*flags, **keywords)


def dynamics_options(p: argparse.ArgumentParser) -> None:
    """The flags of ``DYNAMICS_OPTIONS``, in the argument group ``model`` of ``p``."""
    option_flags(p, DYNAMICS_OPTIONS, "model", "beyond the idealised model (lengths in units of V)")


def engine_options(p: argparse.ArgumentParser) -> None:
    """The flags of ``ENGINE_OPTIONS``, in the argument group ``engine`` of ``p``."""
    option_flags(p, ENGINE_OPTIONS, "engine", "where the rounds run; the results are the same")


def option_values(args, names: Sequence[str]) -> dict[str, Any]:
    """The values of the flags of ``option_flags`` as environment options' keywords.

    Args:
        args: the parsed arguments.
        names: the options whose flags the parser has.

    Returns:
        ``{name: value}``, for ``swarm_env.options.EnvOptions`` (or a config that holds one,
        such as the topology study's) to check, once.
    """
    return {name: getattr(args, name) for name in names}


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
