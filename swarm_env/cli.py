"""The ``swarm-env`` command line.

The command line is the application shell over every layer: subcommands for experiments import
``baselines`` (and, for training, ``training``) inside their handlers, so that ``import swarm_env``
never needs them. Every subcommand checks all of its input (and that ``--out`` is writable) before
any long computation, exits with status 2 and a one-line message on bad input, and writes results
atomically: a command that writes several files writes them as one run (``swarm_env.results``),
which replaces the previous run in ``--out`` as a whole or, if interrupted, not at all.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import shlex
import sys
from collections.abc import Sequence

from swarm_env.results import (
    OutputError,
    RunDir,
    prepare_out_dir,
    prepare_out_file,
    write_csv,
    write_json,
)


class UsageError(Exception):
    """Bad input found before any work started."""


class _Parser(argparse.ArgumentParser):
    """Bad arguments end with one line on stderr and status 2 (no usage dump)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _int_at_least(low: int, what: str):
    """An argparse type: an integer >= ``low``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = low - 1
        if value < low:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return value

    return parse


_positive_int = _int_at_least(1, "a positive integer")
_seed = _int_at_least(0, "a non-negative integer")


def _groups(text: str) -> list[str]:
    return [g.strip() for g in text.split(",") if g.strip()]


def _out(args) -> object:
    try:
        return prepare_out_dir(args.out)
    except ValueError as err:
        raise UsageError(str(err)) from None


# What an interrupt (Ctrl-C) leaves behind, for main's message; _run_dir keeps it up to date.
_INTERRUPTED = ["nothing was written"]


@contextlib.contextmanager
def _run_dir(args, seed=None, **extra):
    """The staging folder of this run in ``--out`` (``swarm_env.results.RunDir``): the files
    written into ``run.path`` replace the previous run in ``--out`` when the block ends."""
    command = shlex.join(["swarm-env", *(getattr(args, "argv", None) or sys.argv[1:])])
    try:
        run = RunDir(args.out, command=command, seed=seed, extra=extra).open()
    except ValueError as err:
        raise UsageError(str(err)) from None
    _INTERRUPTED[0] = f"nothing of this run was written; {run.out} still holds {run.previous()}"
    with run:
        yield run
    _INTERRUPTED[0] = f"its results had been written to {run.out}"


def _say(text: str) -> None:
    """Print while a run is still computing: a reader that went away (``| head``) must not
    abort the run, so further output goes to the null device instead."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def _check_memory(needed: int, what: str) -> None:
    from swarm_env.memory import check_fits

    try:
        check_fits(needed, what)
    except ValueError as err:
        raise UsageError(str(err)) from None


def _positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds > 0, got {text!r}")
    return value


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
            f"{g['boundary_edges']['median']:g}", g["reverted_moves"],
        ])  # fmt: skip
    head = [
        "group", "runs", "diam/V", "IQR", "stretch", "lost", "disconn", "gained", "bnd", "reverted",
    ]  # fmt: skip
    return (
        f"topology study: N = {result['n_agents']}, {result['rounds']} rounds, "
        f"seed {result['seed']}, {result['seconds']:.1f} s\n" + _table(head, rows)
    )


def write_topology(out, result: dict, stem: str = "topology") -> None:
    """``{stem}.json`` (the contract), ``{stem}_runs.csv`` (one row per run) and
    ``{stem}_series.csv`` (per group and recorded round, percentiles over runs)."""
    from swarm_env.study import RUN_FIELDS, STAT_KEYS

    rows = []
    for group, runs in result["per_run"].items():
        for i in range(len(runs["final_diameter"])):
            rows.append([group, i] + [runs[k][i] for k in RUN_FIELDS])
    write_csv(out / f"{stem}_runs.csv", ["group", "run", *RUN_FIELDS], rows)
    metrics = ("diameter", "tree_stretch", "boundary_edges")
    header = ["group", "round"] + [f"{m}_{s}" for m in metrics for s in STAT_KEYS]
    rows = []
    for group, series in result["series"].items():
        for k, rnd in enumerate(series["round"]):
            rows.append([group, rnd] + [series[m][s][k] for m in metrics for s in STAT_KEYS])
    write_csv(out / f"{stem}_series.csv", header, rows)
    write_json(
        out / f"{stem}.json", {k: v for k, v in result.items() if k not in ("per_run", "series")}
    )


def _sizes(text: str) -> list[int]:
    try:
        sizes = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected integers like 10 or 10,20,50, got {text!r}"
        ) from None
    if not sizes or min(sizes) < 2 or len(set(sizes)) != len(sizes):
        raise argparse.ArgumentTypeError(f"expected distinct integers >= 2, got {text!r}")
    return sizes


def topology_figures(out, results: list[dict]) -> list:
    """The topology figures of the first size, and the size comparison if there are several."""
    from baselines import figures_topology as ft

    first = results[0]
    paths = [
        ft.plot_final_diameter(first, out / "final_diameter.png"),
        ft.plot_density_scatter(first, out / "density_vs_final.png"),
        ft.plot_diameter_over_time(first, out / "diameter_over_time.png"),
    ]
    if len(results) > 1:
        paths.append(ft.plot_final_diameter_sizes(results[1:], out / "final_diameter_sizes.png"))
    return paths


def cmd_topology(args) -> int:
    from swarm_env.study import StudyConfig, run_topology_study

    try:
        configs = [
            StudyConfig(
                n_agents=n, runs=args.runs, rounds=args.rounds, groups=args.groups,
                seed=args.seed, dim=args.dim, band=_band(args),
            )
            for n in args.n_agents
        ]  # fmt: skip
    except ValueError as err:
        raise UsageError(str(err)) from None
    from swarm_env.study import study_memory

    _check_memory(
        sum(study_memory(c, args.workers) for c in configs),
        f"topology with --runs {args.runs} --rounds {args.rounds} --n-agents "
        + ",".join(map(str, args.n_agents)),
    )
    with _run_dir(args, seed=args.seed) as run:
        results = []
        for k, config in enumerate(configs):
            result = run_topology_study(config, workers=args.workers, progress=not args.no_progress)
            stem = "topology" if k == 0 else f"topology_n{config.n_agents}"
            write_topology(run.path, result, stem)
            _say(topology_summary(result))
            results.append(result)
        topology_figures(run.path, results)
    print(f"wrote {run.out}: {', '.join(run.files)} and manifest.json")
    return 0


# ---------------------------------------------------------------------------------------------
# bench


def cmd_bench(args) -> int:
    from swarm_env.bench import bench_workers, run_bench

    if args.json is not None:
        try:
            prepare_out_file(args.json)
        except ValueError as err:
            raise UsageError(str(err)) from None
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
    if args.json is not None:
        try:
            write_json(args.json, rows)
        except OSError as err:
            raise OutputError(
                f"cannot write {args.json}: {err.strerror or err}; the rows are printed above "
                "and nothing was written"
            ) from None
        print(f"wrote {args.json}")
    return 0


# ---------------------------------------------------------------------------------------------
# two-agent, bellman


def _target(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1), got {text!r}") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"the target must lie in (0, 1), got {text!r}")
    return value


def _num(value, spec: str) -> str:
    """``value`` formatted with ``spec``, or ``n/a`` for None (a statistic that does not exist,
    such as a standard error of one run)."""
    return "n/a" if value is None else format(value, spec)


def two_agent_summary(result: dict) -> str:
    """The human summary of a ``two_agent.json`` result; every statistic may be None."""
    ht, rounds = result["hitting_time"], result["rounds"]
    lines = [
        f"two agents: {result['runs']:,} runs x {rounds} rounds, target {result['target']}, "
        f"{result['seconds']:.1f} s",
        f"  E[D_1]   = {_num(result['mean_d1'], '.5f')} +- {_num(result['mean_d1_se'], '.5f')}"
        "  (2/pi = 0.63662)",
        f"  E[D_1^2] = {_num(result['mean_d1_sq'], '.5f')} +- "
        f"{_num(result['mean_d1_sq_se'], '.5f')}  (1/2)",
    ]
    if ht["mean"] is None:
        lines.append(f"  hitting time: no run entered the target within {rounds} round(s)")
    else:
        q = ht["quantiles"]
        lines.append(
            f"  hitting time ({result['entered_runs']:,} of {result['runs']:,} runs entered): mean "
            f"{ht['mean']:.3f} +- {_num(ht['se'], '.3f')} (sd {_num(ht['std'], '.2f')}), median "
            f"{ht['median']:g}, 5/25/75/95%: {q['0.05']}/{q['0.25']}/{q['0.75']}/{q['0.95']}"
        )
    exceeds = result["mean_exceeds_round"]
    lines.append(
        f"  not entered by round {rounds}: {result['not_entered_fraction']:.2e}; "
        + (
            f"mean distance never exceeds the target within {rounds} round(s)"
            if exceeds is None
            else f"mean exceeds target at round {exceeds} (inside "
            f"{result['occupancy_at_mean_exceeds_round']:.3f}, entered "
            f"{result['entered_at_mean_exceeds_round']:.3f})"
        )
    )
    devs = [abs(d["mc_gain"] - d["theory_gain"]) / d["se"] for d in result["drift"] if d["se"]]
    lines.append(
        f"  drift lemma on {len(result['drift'])} distances: "
        + (f"worst deviation {max(devs):.2f} SE" if devs else "no standard error (one sample)")
    )
    return "\n".join(lines)


def cmd_two_agent(args) -> int:
    from baselines import figures_two_agent as f2
    from baselines.two_agent import run_two_agent, two_agent_memory

    _check_memory(
        two_agent_memory(args.runs, args.rounds, args.workers),
        f"two-agent with --runs {args.runs} --rounds {args.rounds}",
    )
    with _run_dir(args, seed=args.seed) as run:
        result = run_two_agent(
            runs=args.runs, rounds=args.rounds, target=args.target, seed=args.seed,
            workers=args.workers, progress=not args.no_progress,
        )  # fmt: skip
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
        check_bellman(args.cells, args.quadrature, args.target)
    except ValueError as err:
        raise UsageError(str(err)) from None
    with _run_dir(args) as run:
        try:
            result = solve_bellman(cells=args.cells, quadrature=args.quadrature, target=args.target)
        except ValueError as err:  # a grid too coarse to solve (found by the solve)
            raise UsageError(str(err)) from None
        write_json(run.path / "bellman.json", result)
    out = run.out
    print(
        f"Bellman: (M, Q) = ({result['cells']}, {result['quadrature']}), target "
        f"{result['target']}: h(0) = {result['h0']:.6f}, residual {result['residual']:.1e}, "
        f"{result['seconds']:.2f} s"
    )
    print(f"wrote {out}: bellman.json and manifest.json")
    return 0


# ---------------------------------------------------------------------------------------------
# evaluate, reproduce


def evaluate_summary(result: dict) -> str:
    """Paired comparison with random; for a trained model, the table beside the baselines."""
    rows = []
    for g, c in result["comparison"]["groups"].items():
        lo, hi = c["ci95"]
        rows.append([
            g, f"{c['policy_median']:.3f}", f"{c['random_median']:.3f}",
            f"{c['median_difference']:+.3f}", f"[{lo:+.3f}, {hi:+.3f}]",
        ])  # fmt: skip
    head = ["group", result["policy"], "random", "paired diff", "95% CI"]
    text = "final diameter / V (medians; paired median difference vs random)\n" + _table(head, rows)
    table = result["comparison"].get("policies")
    if table:
        rows = []
        for g, policies in table.items():
            gaps = result["comparison"].get("gap_closed", {}).get(g, {})
            for name, row in policies.items():
                lo, hi = row["ci95"]
                diff = ""
                if "median_difference" in row:
                    dlo, dhi = row["difference_ci95"]
                    diff = f"{row['median_difference']:+.3f} [{dlo:+.3f}, {dhi:+.3f}]"
                gap = gaps.get(name, {}).get("fraction")
                rows.append([
                    g, name, f"{row['median']:.3f} [{lo:.3f}, {hi:.3f}]", diff,
                    "" if gap is None else f"{gap:.0%}",
                ])  # fmt: skip
        head = ["group", "policy", "median [95% CI]", "diff to random [95% CI]", "gap closed"]
        text += "\n\nbeside the baselines (same runs)\n" + _table(head, rows)
    return text


def cmd_evaluate(args) -> int:
    from baselines.evaluate import evaluate
    from baselines.policies import load_policy
    from swarm_env.study import StudyConfig

    try:
        policy = load_policy(args.policy)
        config = StudyConfig(
            n_agents=args.n_agents, runs=args.runs, rounds=args.rounds, groups=args.topology,
            seed=args.seed, band=_band(args),
        )  # fmt: skip
        if hasattr(policy, "check_setting"):  # a trained model: its setting must fit
            policy.check_setting(config.n_agents, config.dim)
    except ValueError as err:
        raise UsageError(str(err)) from None
    from baselines.evaluate import COMPARED
    from swarm_env.study import study_memory

    studies = 2 + (len(COMPARED) if getattr(policy, "trained", False) else 0)
    _check_memory(
        study_memory(config, args.workers, studies),
        f"evaluate with --runs {args.runs} --rounds {args.rounds} --n-agents {args.n_agents}",
    )
    with _run_dir(args, seed=args.seed, policy=policy.describe()) as run:
        result = evaluate(policy, config, workers=args.workers, progress=not args.no_progress)
        write_topology(run.path, result, "evaluate")
    print(topology_summary(result))
    print(evaluate_summary(result))
    print(f"wrote {run.out}: {', '.join(run.files)} and manifest.json")
    return 0


def cmd_reproduce(args) -> int:
    from baselines.reproduce import reproduce, reproduce_memory
    from swarm_env.study import PAPER_SEED

    _check_memory(
        reproduce_memory(args.quick, args.workers),
        "reproduce" + (" --quick" if args.quick else ""),
    )
    with _run_dir(args, seed=PAPER_SEED, quick=args.quick) as run:
        summary = reproduce(
            run.path, quick=args.quick, workers=args.workers, progress=not args.no_progress
        )
    print(summary["summary"])
    print(
        f"\nwrote {len(run.files)} files and manifest.json to {run.out} in "
        f"{summary['seconds']:.1f} s; see {run.out / 'REPORT.md'}"
    )
    return 0


# ---------------------------------------------------------------------------------------------
# train


def _train_command(args) -> str:
    import shlex

    parts = ["swarm-env", "train", "--config", args.config]
    if args.setting:
        parts += ["--setting", args.setting]
    for item in args.set or []:
        parts += ["--set", item]
    if args.resume:
        parts += ["--resume", args.resume]
    if args.trust_checkpoint:
        parts += ["--trust-checkpoint"]
    return shlex.join(parts + ["--out", args.out])


def cmd_train(args) -> int:
    try:
        from training.config import ConfigError, load_config
        from training.train import check_resumable, find_checkpoint, train
    except ImportError as err:
        raise UsageError(
            f"training needs the train extra: pip install -c constraints.txt -e '.[train]' ({err})"
        ) from None
    try:
        cfg, setting = load_config(args.config, args.setting, args.set or [])
        if args.resume:  # readable and signed (or trusted), before any work
            check_resumable(find_checkpoint(args.resume), args.trust_checkpoint)
    except ValueError as err:
        raise UsageError(str(err)) from None
    out = _out(args)
    try:
        summary = train(
            cfg, out, setting, resume=args.resume, progress=not args.no_progress,
            command=_train_command(args), trust_checkpoint=args.trust_checkpoint,
        )  # fmt: skip
    except ConfigError as err:
        raise UsageError(str(err)) from None
    except BrokenPipeError:  # e.g. piped into `head`: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except KeyboardInterrupt:
        print(
            f"swarm-env train: interrupted; the model so far is in {out / 'checkpoints'} "
            f"(resume with --resume {out})",
            file=sys.stderr,
        )
        return 130
    print(
        f"trained {setting} ({summary['algo']}, {summary['vec_env']} vec env, "
        f"{summary['num_envs']} slots): {summary['trained_timesteps']:,} agent steps in "
        f"{summary['train_seconds']:.1f} s ({summary['steps_per_s']:,.0f} steps/s; env "
        f"{summary['env_steps_per_s']:,.0f} steps/s)"
    )
    for group, c in summary["final_evaluation"].items():
        lo, hi = c["ci95"]
        print(
            f"  {group}: median final diameter {c['policy_median']:.3f} vs random "
            f"{c['random_median']:.3f}, paired difference {c['median_difference']:+.3f} "
            f"[{lo:+.3f}, {hi:+.3f}]"
        )
    written = [
        name for name in ("model.zip", "config.yaml", "progress.csv", "evaluations.csv",
                          "evaluation.json", "train.json", "learning_curve.png")
        if (out / name).is_file()
    ]  # fmt: skip
    checkpoints = len(list((out / "checkpoints").glob("*.zip")))
    if checkpoints:
        written.append(f"checkpoints/ ({checkpoints} zips)")
    if (out / "tensorboard").is_dir():
        written.append("tensorboard/")
    print(f"wrote {out}: {', '.join(written)}")
    return 0


# ---------------------------------------------------------------------------------------------


def _run_options(p: argparse.ArgumentParser) -> None:
    """Options every long-running experiment shares."""
    from swarm_env.study import default_workers

    p.add_argument(
        "--workers", type=_positive_int, default=default_workers(),
        help="worker processes, capped to the chunks and the cores; results do not depend on "
        "it [both cores]",
    )  # fmt: skip
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _band_options(p: argparse.ArgumentParser) -> None:
    """The tolerance band (units of V), see ``swarm_env.band``."""
    from swarm_env.band import DEFAULT_BAND

    p.add_argument(
        "--band-margin",
        type=float,
        default=DEFAULT_BAND.margin,
        help=f"margin subtracted from every radius [{DEFAULT_BAND.margin:g}]",
    )
    p.add_argument(
        "--band-lock",
        type=float,
        default=DEFAULT_BAND.lock,
        help=f"radius below which an agent is locked [{DEFAULT_BAND.lock:g}]",
    )


def _band(args):
    from swarm_env.band import ToleranceBand

    return ToleranceBand(margin=args.band_margin, lock=args.band_lock)


def build_parser() -> argparse.ArgumentParser:
    from swarm_env.study import GROUPS, PAPER_SEED

    parser = _Parser(
        prog="swarm-env",
        description="Range-only swarm dispersion: experiments and benchmarks.",
    )
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=_Parser
    )

    p = sub.add_parser("topology", help="the topology study")
    p.add_argument(
        "--n-agents", type=_sizes, default=[10],
        help="agents per swarm, or several (10,20,50) for the size study; the first writes "
        "topology.json, the others topology_nN.json [10]",
    )  # fmt: skip
    p.add_argument("--runs", type=_positive_int, default=200, help="runs per group [200]")
    p.add_argument("--rounds", type=_positive_int, default=5000, help="rounds per run [5000]")
    p.add_argument(
        "--groups", type=_groups, default=list(GROUPS),
        help=f"comma-separated groups [{','.join(GROUPS)}]",
    )  # fmt: skip
    p.add_argument("--seed", type=_seed, default=PAPER_SEED, help=f"base seed [{PAPER_SEED}]")
    p.add_argument("--dim", type=int, choices=(2, 3), default=2, help="2 or 3 [2]")
    _band_options(p)
    _run_options(p)
    p.set_defaults(func=cmd_topology)

    p = sub.add_parser("two-agent", help="the two-agent Monte Carlo")
    p.add_argument("--runs", type=_positive_int, default=1_000_000, help="runs [1000000]")
    p.add_argument("--rounds", type=_positive_int, default=100, help="rounds per run [100]")
    p.add_argument("--target", type=_target, default=0.97, help="target b in (0, 1) [0.97]")
    p.add_argument("--seed", type=_seed, default=PAPER_SEED, help=f"seed [{PAPER_SEED}]")
    _run_options(p)
    p.set_defaults(func=cmd_two_agent)

    p = sub.add_parser("bellman", help="the Bellman equation of the mean hitting time")
    p.add_argument("--cells", type=_positive_int, default=400, help="cells M [400]")
    p.add_argument("--quadrature", type=_positive_int, default=256, help="points Q per angle [256]")
    p.add_argument("--target", type=_target, default=0.97, help="target b in (0, 1) [0.97]")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=cmd_bellman)

    p = sub.add_parser("evaluate", help="a policy on topology groups, paired against random")
    p.add_argument(
        "--policy",
        required=True,
        help="a baseline (random, alpha[=A], ballistic, tumble, centroid, stay) or a "
        "trained model.zip",
    )
    p.add_argument(
        "--topology",
        type=_groups,
        default=list(GROUPS),
        help=f"comma-separated groups [{','.join(GROUPS)}]",
    )
    p.add_argument("--n-agents", type=_positive_int, default=10, help="agents per swarm [10]")
    p.add_argument("--runs", type=_positive_int, default=200, help="runs per group [200]")
    p.add_argument("--rounds", type=_positive_int, default=5000, help="rounds per run [5000]")
    p.add_argument("--seed", type=_seed, default=PAPER_SEED, help=f"base seed [{PAPER_SEED}]")
    _band_options(p)
    _run_options(p)
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("reproduce", help="all of the paper's experiments, figures and REPORT.md")
    p.add_argument("--quick", action="store_true", help="reduced sizes, finishes in seconds")
    _run_options(p)
    p.set_defaults(func=cmd_reproduce)

    p = sub.add_parser("train", help="train a direction policy with Stable-Baselines3")
    p.add_argument("--config", required=True, help="YAML config (training/configs/*.yaml)")
    p.add_argument("--setting", help="setting of the config file (needed if it holds several)")
    p.add_argument(
        "--set", action="append", metavar="KEY=VALUE",
        help="override a config key (dotted for env.* and hyperparams.*); repeatable",
    )  # fmt: skip
    p.add_argument(
        "--resume", metavar="DIR|ZIP",
        help="continue from a checkpoint zip, or a training folder (its newest checkpoint, or its "
        "model.zip when that is further); a checkpoint is code as much as data (resuming "
        "unpickles it), so only checkpoints this user's `swarm-env train` signed are accepted",
    )  # fmt: skip
    p.add_argument(
        "--trust-checkpoint", action="store_true",
        help="resume from an unsigned or foreign checkpoint: trust it like a script you run",
    )  # fmt: skip
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("bench", help="throughput of the core and the environment")
    p.add_argument(
        "--workers", type=_positive_int, default=1, help="also measure with this many processes [1]"
    )
    p.add_argument(
        "--seconds", type=_positive_seconds, default=1.5, help="time per setting, > 0 [1.5]"
    )
    p.add_argument("--json", help="write the rows as a JSON list to this file")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    _INTERRUPTED[0] = "nothing was written"
    try:
        return args.func(args)
    except UsageError as err:
        print(f"swarm-env {args.command}: error: {err}", file=sys.stderr)
        return 2
    except OutputError as err:
        print(f"swarm-env {args.command}: error: {err}", file=sys.stderr)
        return 1
    except BrokenPipeError:  # e.g. piped into `head`: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1
    except KeyboardInterrupt:
        print(f"\nswarm-env {args.command}: interrupted; {_INTERRUPTED[0]}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
