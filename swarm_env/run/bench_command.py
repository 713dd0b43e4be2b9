"""``swarm-env bench``: throughput of the core and the environment (``swarm_env.run.bench``), of
one large swarm (``--large``), or of training (``--training``, a suite of an installed layer)."""

from __future__ import annotations

import argparse
import math
import sys

from swarm_env.run.bench_backends import BACKENDS, DTYPES, MAX_NUM_ENVS
from swarm_env.run.cli import UsageError, positive_int
from swarm_env.run.results import OutputError, prepare_out_file, write_json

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
    """Run ``swarm-env bench`` (the handler ``add_bench`` sets).

    Args:
        args: the parsed arguments.

    Returns:
        0, the exit status.

    Raises:
        UsageError: bad input, found before any long computation.
        OutputError: the output could not be written.
    """
    from swarm_env.run.bench import bench_workers, run_bench, run_large_bench, run_large_env_bench

    suites = [flag for flag in ("large", "training", "policies") if getattr(args, flag, False)]
    if len(suites) > 1:
        named = [f"--{suite}" for suite in suites]
        raise UsageError(f"bench: choose one of {', '.join(named[:-1])} and {named[-1]}")
    backend_mode = _backend_flags(args)
    if backend_mode and suites:
        raise UsageError(
            f"bench: {backend_mode[0]} times the core on a backend; it does not combine with "
            f"--{suites[0]}"
        )
    if args.json is not None:
        try:
            prepare_out_file(args.json)
        except ValueError as err:
            raise UsageError(str(err)) from None
    if backend_mode:
        return _bench_backends(args)
    if args.training:
        return _bench_training(args)
    if args.policies:
        return _bench_policies(args)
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


BACKEND_FLAGS = ("backend", "device", "num_envs", "n_agents", "dtype", "torchrl")


def _backend_flags(args) -> list[str]:
    """The backend options given (``--backend``, ``--device``...), as their flags."""
    return [
        "--" + name.replace("_", "-")
        for name in BACKEND_FLAGS
        if getattr(args, name, None) is not None
    ]


def _bench_backends(args) -> int:
    from swarm_env.run.bench import check_seconds
    from swarm_env.run.bench_backends import plan_backend_bench, run_backend_bench

    backends = list(dict.fromkeys(args.backend or ["numba"]))
    device = args.device or "cpu"
    num_envs = list(dict.fromkeys(args.num_envs or [1000]))
    n = 10 if args.n_agents is None else args.n_agents
    dtypes = list(dict.fromkeys(args.dtype or ["float64"]))
    if args.workers != 1:
        raise UsageError("bench: --backend times one process; --workers does not apply")
    try:
        plan_backend_bench(backends, num_envs, n, device, dtypes)
    except ValueError as err:
        raise UsageError(f"bench: {err}") from None
    if "torch" in backends or args.torchrl:
        _check_torch(device)
    if args.torchrl:
        try:
            import torchrl  # noqa: F401
        except ImportError:
            from swarm_env.install import extra_hint

            raise UsageError(
                f"bench --torchrl needs TorchRL (the recipes extra): {extra_hint('recipes')}"
            ) from None
    print(
        f"{'component':>9}  {'backend':>7}  {'device':>6}  {'dtype':>7}  num_envs  n_agents"
        f"  {'rounds':>7}  agent-steps/s  env-steps/s",
        flush=True,
    )

    def report(row: dict) -> None:
        print(
            f"{row['component']:>9}  {row['backend']:>7}  {row['device']:>6}  {row['dtype']:>7}"
            f"  {row['num_envs']:>8}"
            f"  {row['n_agents']:>8}  {row['steps']:>7}  {row['agent_steps_per_s']:>13,.0f}"
            f"  {row['env_steps_per_s']:>11,.0f}",
            flush=True,
        )

    rows = run_backend_bench(
        backends, num_envs, n, device, dtypes, check_seconds(args.seconds), report, args.torchrl
    )
    return _write_rows(args.json, rows)


def _check_torch(device: str) -> None:
    try:
        import torch  # noqa: F401
    except ImportError:
        from swarm_env.install import extra_hint

        raise UsageError(
            f"bench --backend torch needs torch (the train extra): {extra_hint('train')}"
        ) from None
    from swarm_env.run.bench_backends import torch_device

    try:
        torch_device(device)
    except ValueError as err:
        raise UsageError(f"bench: {err}") from None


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


def _bench_policies(args) -> int:
    """``--policies``: the shipped models' policy step (the suite ``policies``: training.bench)."""
    from swarm_env.run.bench import bench_suite

    suite = bench_suite("policies")
    if suite is None:
        raise UsageError("bench --policies needs the training layer (a checkout or the wheel)")
    print(f"{'model':>10}  forward  n_agents  agent-steps/s  in act")

    def report(row: dict) -> None:
        print(
            f"{row['model']:>10}  {row['forward']:>7}  {row['n_agents']:>8}"
            f"  {row['agent_steps_per_s']:>13,.0f}  {row['policy_share']:>6.0%}",
            flush=True,
        )

    return _write_rows(args.json, suite(seconds=args.seconds, report=report))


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
    """Add the ``bench`` subcommand (an entry point of ``swarm_env.commands``).

    Args:
        sub: the subparsers of ``swarm-env`` (``add_subparsers``); the subcommand's
            handler is set as its ``func`` default.
    """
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
    g = p.add_argument_group(
        "backends",
        "instead: the observed shielded round of --num-envs swarms on the numba kernels or on "
        "torch (on --device), random unit requests, sparse starts (any of these options selects "
        "it; `component: core` rows with backend, device, dtype and num_envs)",
    )
    g.add_argument(
        "--backend",
        nargs="+",
        choices=BACKENDS,
        help="one or both, alternating within a setting [numba]; beside torch, numba runs "
        "on the CPU, float64 only",
    )
    g.add_argument(
        "--device", help="the torch device: cpu, cuda or cuda:K [cpu]; numba runs on the CPU"
    )
    g.add_argument(
        "--num-envs",
        nargs="+",
        type=positive_int,
        metavar="B",
        help=f"swarms stepped at once, one or more settings, each in [1, {MAX_NUM_ENVS}] [1000]",
    )
    g.add_argument(
        "--n-agents", type=positive_int, metavar="N", help="agents per swarm, in [2, 1000] [10]"
    )
    g.add_argument(
        "--dtype",
        nargs="+",
        choices=DTYPES,
        help="float64 (DEFAULT_BAND) and/or float32 (torch only, torch_view.FLOAT32_BAND) "
        "[float64]",
    )
    g.add_argument(
        "--torchrl",
        action="store_true",
        default=None,
        help="also, after each float64 core row, a `component: torchrl` row: make_torchrl_env "
        "on that backend and device, stepped as a collector steps it (the recipes extra)",
    )
    p.add_argument(
        "--policies",
        action="store_true",
        help="instead: the shipped models' policy step as evaluate runs it (any-n at N = 10, "
        "100, 1000; sparse-n10 at 10), under the blas and the fixed forward",
    )
    p.set_defaults(func=cmd_bench)


def main(argv: list[str] | None = None) -> int:
    """``python -m swarm_env.run.bench_command ARGS``: ``swarm-env bench ARGS`` where the
    project's entry points are not installed (a checkout on ``PYTHONPATH``, as ``.ci/gpu-check``
    runs it).

    Args:
        argv: the arguments after ``bench``; None: ``sys.argv[1:]``.

    Returns:
        0, or 2 for bad input, or 1 when the output could not be written (the exit status).
    """
    parser = argparse.ArgumentParser(prog="swarm-env")
    sub = parser.add_subparsers(dest="command", required=True)
    add_bench(sub)
    args = parser.parse_args(["bench", *(sys.argv[1:] if argv is None else argv)])
    try:
        return args.func(args)
    except UsageError as err:
        print(f"swarm-env bench: error: {err}", file=sys.stderr)
        return 2
    except OutputError as err:
        print(f"swarm-env bench: error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
