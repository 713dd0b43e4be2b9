"""Fuzz the command line: every numeric and choice flag of every subcommand, and every numeric and
choice key of a ``train`` config, given NaN, infinities, zero, -1, 1e308, 10**30, huge integers
(5000 digits, 10**400; in the config file and through ``--set``), an empty and an unknown value.
Each case must end in a valid run (rc 0) or a one-line error (rc 2, no traceback), never a
traceback, a crash or a hang.

The cases run in two worker processes (one per core), each importing the project once and calling
``swarm_env.run.cli.main`` per case under its own time limit (``signal.alarm``). A case that is
still running when its limit fires counts as fine only if it is clearly doing work: it got past the
checks (its run folder was opened, ``--out`` exists, or it printed its first rows); a case stuck
where the alarm cannot reach (a kernel) or that crashes the worker stops the batch, and the test
names it. A worker whose case ran out of time exits and a fresh one takes the rest: the alarm may
have fired inside a compilation (numba's) or a half-made state, which the next case must not
inherit. The subcommands and their flags come from the live parser, so a flag added later is
fuzzed too.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import textwrap

import pytest

from swarm_env.run.cli import build_parser

pytestmark = pytest.mark.slow

HUGE = ["9" * 5000, str(10**400)]
"""Integers past what any option takes: 5000 digits is past Python's own limit for reading one
(4300: ``int()`` raises a ValueError of its own), 10**400 is past a float's range."""

VALUES = ["nan", "inf", "-inf", "0", "-1", "1e308", str(10**30), *HUGE, "", "bogus"]
"""What every flag is given (``bogus``: the unknown value of a choice or a name)."""

CASE_SECONDS = 6
"""A case's time limit; a valid run at the tiny sizes below ends well within it."""

TRAIN_CONFIG = textwrap.dedent(
    """\
    algo: ppo
    total_timesteps: 64
    num_swarms: 1
    log_every: 32
    checkpoint_every: 0
    eval_runs: 2
    eval_rounds: 2
    env: {n_agents: 4, topology: path, max_cycles: 4}
    hyperparams: {n_steps: 8, batch_size: 8, n_epochs: 1, learning_rate: 3e-4}
    """
)

CONFIG_KEYS = {
    "": [
        "num_swarms",
        "total_timesteps",
        "seed",
        "torch_threads",
        "log_every",
        "checkpoint_every",
        "eval_every",
        "eval_runs",
        "eval_rounds",
        "eval_seed",
        "algo",
        "vec_env",
        "eval_group",
        "full_radius",
        "sizes",
        "tensorboard",
    ],
    "hyperparams": [
        "learning_rate",
        "gamma",
        "gae_lambda",
        "clip_range",
        "ent_coef",
        "vf_coef",
        "max_grad_norm",
        "n_steps",
        "batch_size",
        "n_epochs",
        "policy_kwargs",
    ],
    "env": [
        "n_agents",
        "bins",
        "history",
        "max_cycles",
        "max_neighbors",
        "visibility",
        "range_noise",
        "n_directions",
        "topology",
        "obs_mode",
        "action_type",
        "reward",
    ],
}
"""The keys of a ``train`` config that are fuzzed (every numeric one, and the choices), by the
mapping they sit in."""

YAML_VALUES = [".nan", ".inf", "-.inf", "0", "-1", "1e308", str(10**30), *HUGE, "''", "bogus"]


def _base(command: str, out: str) -> list[str]:
    """Arguments that make ``command`` a valid run of a second or less (outputs under ``out``)."""
    small = ["--runs", "2", "--rounds", "2", "--seed", "1"]
    run = ["--workers", "1", "--no-progress", "--out", out]
    return {
        "topology": ["--n-agents", "6", "--groups", "path", *small, *run],
        "two-agent": ["--runs", "20", "--rounds", "5", *run],
        "bellman": ["--cells", "20", "--quadrature", "16", "--out", out],
        "evaluate": ["--policy", "random", "--topology", "path", "--n-agents", "6", *small, *run],
        "leaderboard": [
            "--n-agents",
            "6",
            "--groups",
            "path",
            "--runs",
            "2",
            "--runs-large",
            "2",
            "--rounds",
            "2",
            "--policies",
            "random",
            "--models",
            out + "-models",
            *run,
        ],
        "activation": ["--n-agents", "6", "--groups", "path", "--activation", "1", *small, *run],
        "reproduce": ["--quick", *run],
        "render": [
            "--policy",
            "random",
            "--topology",
            "path",
            "--n-agents",
            "6",
            "--rounds",
            "2",
            "--no-progress",
            "--out",
            out + ".gif",
        ],
        "bench": ["--seconds", "0.01"],
    }.get(command, ["--out", out])


def _fuzzed_flags(parser: argparse.ArgumentParser) -> list[str]:
    """The flags of a subcommand that take a number or a choice (a typed value or choices)."""
    out = []
    for action in parser._actions:
        if (
            not action.option_strings
            or action.nargs == 0
            or isinstance(action, argparse._HelpAction)
        ):
            continue
        if action.type is not None or action.choices is not None:
            out.append(max(action.option_strings, key=len))
    return out


def _replace(argv: list[str], flag: str, value: str) -> list[str]:
    """``argv`` with ``flag`` given ``value`` (replacing the base's value if it has one)."""
    if flag in argv:
        k = argv.index(flag)
        return [*argv[:k], flag, value, *argv[k + 2 :]]
    return [*argv, flag, value]


def _cli_cases(tmp_path) -> list[dict]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    cases = []
    for name, subparser in sub.choices.items():
        if name == "train":  # its numbers live in the config: _config_cases
            continue
        for flag in _fuzzed_flags(subparser):
            for value in VALUES:
                out = str(tmp_path / f"case{len(cases)}")
                os.makedirs(out + "-models")  # leaderboard --models: an empty folder
                argv = [name, *_replace(_base(name, out), flag, value)]
                cases.append({"argv": argv, "out": out})
    return cases


def _config_cases(tmp_path) -> list[dict]:
    import yaml

    cases = []
    for mapping, keys in CONFIG_KEYS.items():
        for key in keys:
            for value in YAML_VALUES:
                config = yaml.safe_load(TRAIN_CONFIG)
                node = config.setdefault(mapping, {}) if mapping else config
                node[key] = "@"  # replaced by the value as written in the file
                text = yaml.safe_dump(config).replace("'@'", value)
                path = tmp_path / f"config{len(cases)}.yaml"
                path.write_text(text)
                out = str(tmp_path / f"train{len(cases)}")
                argv = ["train", "--config", str(path), "--no-progress", "--out", out]
                cases.append({"argv": argv, "out": out, "key": f"{mapping}.{key}={value}"})
    base = tmp_path / "base.yaml"
    base.write_text(TRAIN_CONFIG)
    for mapping, keys in CONFIG_KEYS.items():  # the same keys through --set, huge integers
        for key in keys:
            for value in HUGE:
                dotted = f"{mapping}.{key}" if mapping else key
                out = str(tmp_path / f"train{len(cases)}")
                argv = [
                    "train",
                    "--config",
                    str(base),
                    "--set",
                    f"{dotted}={value}",
                    "--no-progress",
                    "--out",
                    out,
                ]
                cases.append({"argv": argv, "out": out, "key": f"--set {dotted}={value[:8]}"})
    return cases


WORKER = r"""
import contextlib, io, json, os, signal, sys, traceback

os.environ.setdefault("MPLBACKEND", "Agg")
import swarm_env.run.cli as cli


class Timeout(BaseException):
    pass


def alarm(signum, frame):
    raise Timeout()


signal.signal(signal.SIGALRM, alarm)
seconds, first = int(sys.argv[1]), True
for line in sys.stdin:
    case = json.loads(line)
    print(json.dumps({"start": case["argv"]}), flush=True)
    out, err = io.StringIO(), io.StringIO()
    result = {"argv": case["argv"]}
    cli._INTERRUPTED[0] = "nothing was written"
    signal.alarm(seconds * (5 if first else 1))  # the first case imports and compiles
    first = False
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                result["rc"] = cli.main(case["argv"])
            except SystemExit as exit:
                result["rc"] = exit.code if isinstance(exit.code, int) else 2
    except Timeout:
        working = (
            cli._INTERRUPTED[0] != "nothing was written"
            or os.path.exists(case["out"])
            or out.getvalue().strip() != ""
        )
        result["rc"] = "working" if working else "timeout"
        result["restart"] = True
    except BaseException:
        result["rc"] = "traceback"
        result["traceback"] = traceback.format_exc(limit=4)
    finally:
        signal.alarm(0)
    result["stderr"] = err.getvalue()
    print(json.dumps(result), flush=True)
    if result.get("restart"):  # interrupted anywhere: the rest in a fresh process
        break
"""


def _run_batches(cases: list[dict], folder, batch_seconds: float) -> tuple[list[dict], list[str]]:
    """Run ``cases`` in two workers at a time; the results, and a line per worker that died or
    hung. A worker that stopped after a case ran out of time is followed by a fresh one for the
    cases it left. Cases, results and the workers' stderr go through files in ``folder`` (no pipe
    to fill)."""
    from concurrent.futures import ThreadPoolExecutor

    env = dict(os.environ, MPLBACKEND="Agg", PYTHONHASHSEED="0")

    def run_half(k: int, half: list[dict]) -> tuple[list[dict], list[str]]:
        results: list[dict] = []
        attempt = 0
        while len(results) < len(half):
            left = half[len(results) :]
            name = f"worker{k}.{attempt}"
            given, got, log = (folder / f"{name}.{ext}" for ext in ("in", "out", "err"))
            given.write_text("".join(json.dumps(c) + "\n" for c in left))
            with open(given) as stdin, open(got, "w") as stdout, open(log, "w") as stderr:
                proc = subprocess.Popen(
                    [sys.executable, "-c", WORKER, str(CASE_SECONDS)],
                    stdin=stdin,
                    stdout=stdout,
                    stderr=stderr,
                    env=env,
                )
                try:
                    proc.wait(timeout=batch_seconds)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            lines = [json.loads(line) for line in got.read_text().splitlines() if line.strip()]
            done = [r for r in lines if "rc" in r]
            results += done
            attempt += 1
            if done and done[-1].get("restart") and proc.returncode == 0:
                continue  # stopped after a case ran out of time: a fresh worker goes on
            if len(results) < len(half):
                started = [r["start"] for r in lines if "start" in r]
                last = started[-1] if started else left[0]["argv"]
                err = log.read_text()[-500:]
                return results, [
                    f"worker ended (rc {proc.returncode}) in swarm-env "
                    f"{' '.join(map(repr, last))}: {err}"
                ]
        return results, []

    with ThreadPoolExecutor(2) as pool:
        parts = list(pool.map(run_half, (0, 1), (cases[0::2], cases[1::2])))
    return [r for part in parts for r in part[0]], [b for part in parts for b in part[1]]


def _failures(results: list[dict]) -> list[str]:
    bad = []
    for r in results:
        rc, err = r["rc"], r["stderr"].strip()
        fine = rc in (0, "working") or (
            rc == 2 and err and len(err.splitlines()) == 1 and "Traceback" not in err
        )
        if not fine:
            detail = r.get("traceback", "") or err[-400:]
            bad.append(f"swarm-env {' '.join(map(repr, r['argv']))}: rc {rc}: {detail}")
    return bad


def test_every_flag_of_every_subcommand_ends_in_a_run_or_one_line_error(tmp_path):
    cases = _cli_cases(tmp_path)
    commands = {c["argv"][0] for c in cases}
    assert {"topology", "bellman", "bench", "activation", "render"} <= commands
    results, broken = _run_batches(cases, tmp_path, batch_seconds=200)
    assert not broken, "\n".join(broken)
    assert len(results) == len(cases)
    failures = _failures(results)
    assert not failures, f"{len(failures)} of {len(cases)} cases:\n" + "\n".join(failures[:20])
    refused = sum(r["rc"] == 2 for r in results)
    assert refused > len(cases) // 2  # most of these values are bad: the checks ran


def test_every_numeric_config_key_ends_in_a_run_or_one_line_error(tmp_path):
    cases = _config_cases(tmp_path)
    results, broken = _run_batches(cases, tmp_path, batch_seconds=200)
    assert not broken, "\n".join(broken)
    assert len(results) == len(cases)
    failures = _failures(results)
    assert not failures, f"{len(failures)} of {len(cases)} cases:\n" + "\n".join(failures[:20])
    refused = [r for r in results if r["rc"] == 2]
    assert len(refused) > len(cases) // 2
    # A value refused is refused before --out is touched.
    by_argv = {tuple(c["argv"]): c for c in cases}
    for r in refused:
        assert not os.path.exists(by_argv[tuple(r["argv"])]["out"]), r
