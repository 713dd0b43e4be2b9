"""``swarm-env reproduce``: every experiment of the paper, its JSON, CSV and figures, and REPORT.md.

Full size is the paper's: 1,000,000 two-agent runs of 100 rounds, the Bellman equation at
(400, 256), (800, 512) and (1200, 1024), and the topology study at N = 10 (200 runs per group)
and N = 20, 50 (100 runs), 5,000 rounds each. ``quick`` shrinks every size so the whole command
takes seconds; it is the README's main-job command.

Beside the defaults it runs the paper's own protocols: the Bellman equation in the "cells"
scheme at every size it solves (``bellman_sizes_cells.json``), and the N = 10 study once more
with square sampling (``topology_square.*``), at the same size as the disk N = 10 study. The two
add about 2.5 CPU-seconds to the full run (0.6 to ``quick``); the default outputs are unchanged
by them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from baselines.experiments.study import run_topology_study
from baselines.experiments.study_config import GROUPS, PAPER_SEED, StudyConfig

PAPER = {
    "mean_d1": 2 / np.pi,
    "mean_d1_sq": 0.5,
    "hitting_time_mean": 9.51,
    "hitting_time_se": 0.009,
    "bellman_h0": 9.50,
    "bellman_residual": 5e-14,
}


@dataclass(frozen=True)
class ReproduceSize:
    """How big each experiment is."""

    two_agent_runs: int
    two_agent_rounds: int
    bellman_sizes: tuple[tuple[int, int], ...]
    topology_runs: int
    size_runs: int
    rounds: int
    sizes: tuple[int, ...] = (20, 50)


FULL = ReproduceSize(1_000_000, 100, ((400, 256), (800, 512), (1200, 1024)), 200, 100, 5000)
QUICK = ReproduceSize(100_000, 100, ((200, 128), (400, 256)), 40, 20, 1000)


def _fmt(x, digits: int = 4) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def expansion_by_round(series: dict, by: int) -> float:
    """Share of the median diameter's total change that happened by round ``by``."""
    rounds = np.asarray(series["round"])
    median = np.asarray(series["diameter"]["median"])
    total = median[-1] - median[0]
    if total <= 0:
        return float("nan")
    k = int(np.searchsorted(rounds, min(by, rounds[-1])))
    return float((median[k] - median[0]) / total)


def reproduce_memory(quick: bool = False, workers: int = 1) -> int:
    """Estimated peak bytes of ``reproduce``: the two-agent run, the largest Bellman solve and
    the three topology studies, all kept until the report is written."""
    from baselines.experiments.bellman import bellman_memory
    from baselines.experiments.study import study_memory
    from baselines.experiments.two_agent import two_agent_memory

    size = QUICK if quick else FULL
    # The N = 10 study twice: disk and square sampling.
    studies = [(10, size.topology_runs)] * 2 + [(m, size.size_runs) for m in size.sizes]
    return (
        two_agent_memory(size.two_agent_runs, size.two_agent_rounds, workers)
        + max(bellman_memory(m) for m, _ in size.bellman_sizes)
        + sum(
            study_memory(StudyConfig(n_agents=n, runs=r, rounds=size.rounds), workers)
            for n, r in studies
        )
    )


def reproduce(out: Path, quick: bool = False, workers: int = 1, progress: bool = True) -> dict:
    """Run all of the paper's experiments and write their files (``swarm-env reproduce``).

    Args:
        out: the folder the files go to (the run folder of ``run_dir``).
        quick: reduced sizes (``QUICK``), seconds instead of hours (``FULL``).
        workers: worker processes; the results do not depend on it.
        progress: show progress bars (on stderr).

    Returns:
        A summary dict with ``summary`` (the text the command prints), ``report`` (the text
        of ``REPORT.md``), ``files`` (the names of the files written) and ``seconds``.
    """
    from baselines.experiments import figures_two_agent as f2
    from baselines.experiments.bellman import solve_bellman
    from baselines.experiments.figures_topology import topology_figures
    from baselines.experiments.study import write_topology
    from baselines.experiments.two_agent import run_two_agent
    from swarm_env.run.results import write_json, write_text

    size = QUICK if quick else FULL
    start = time.perf_counter()
    files: list[str] = []

    def keep(path) -> None:
        files.append(Path(path).name)

    # Two agents and the Bellman equation.
    two = run_two_agent(
        runs=size.two_agent_runs,
        rounds=size.two_agent_rounds,
        target=0.97,
        seed=PAPER_SEED,
        workers=workers,
        progress=progress,
    )
    keep(write_json(out / "two_agent.json", two))
    bellman = [solve_bellman(cells=m, quadrature=q, target=0.97) for m, q in size.bellman_sizes]
    cells = [
        solve_bellman(cells=m, quadrature=q, target=0.97, scheme="cells")
        for m, q in size.bellman_sizes
    ]
    keep(write_json(out / "bellman.json", bellman[-1]))
    keep(write_json(out / "bellman_sizes.json", bellman))
    keep(write_json(out / "bellman_sizes_cells.json", cells))
    keep(f2.plot_drift(two, out / "drift.png"))
    keep(f2.plot_occupancy(two, out / "two_agent_occupancy.png"))
    keep(f2.plot_hitting_times(two, out / "hitting_times.png", bellman[-1]["h0"]))

    # The topology study: N = 10, then the size sensitivity.
    studies = {}
    for n, runs in [(10, size.topology_runs)] + [(m, size.size_runs) for m in size.sizes]:
        cfg = StudyConfig(n_agents=n, runs=runs, rounds=size.rounds, groups=GROUPS)
        studies[n] = run_topology_study(cfg, workers=workers, progress=progress)
        stem = "topology" if n == 10 else f"topology_n{n}"
        write_topology(out, studies[n], stem)
        files += [f"{stem}.json", f"{stem}_runs.csv", f"{stem}_series.csv"]
    for path in topology_figures(out, list(studies.values())):
        keep(path)
    # The paper's sampling of the starts, N = 10 at the same size (not in the figures).
    square_cfg = StudyConfig(
        n_agents=10, runs=size.topology_runs, rounds=size.rounds, groups=GROUPS, sampling="square"
    )
    square = run_topology_study(square_cfg, workers=workers, progress=progress)
    write_topology(out, square, "topology_square")
    files += ["topology_square.json", "topology_square_runs.csv", "topology_square_series.csv"]

    seconds = time.perf_counter() - start
    report = render_report(two, bellman, studies, size, quick, seconds, cells, square)
    write_text(out / "REPORT.md", report)
    files.append("REPORT.md")
    return {
        "seconds": seconds,
        "files": files,
        "report": report,
        "summary": render_summary(two, bellman, studies, size, quick, seconds, cells, square),
    }


def render_summary(two, bellman, studies, size, quick, seconds, cells=(), square=None) -> str:
    """A short plain-text account of every part of the report, for the terminal; ``cells``
    (the Bellman "cells" solves) and ``square`` (the N = 10 square-sampling study) when run."""
    ht = two["hitting_time"]

    def pm(value, se, digits):
        return f"{_fmt(value, digits)} ± {_fmt(se, digits)}" if se is not None else _fmt(value)

    if ht["mean"] is None:
        hitting = f"no run entered D >= {two['target']:g} within {two['rounds']} rounds"
    else:
        hitting = (
            f"mean hitting time of D >= {two['target']:g}: {pm(ht['mean'], ht['se'], 3)} "
            f"(paper 9.51 ± 0.009), median {ht['median']:g}"
        )
    drift = [abs(d["mc_gain"] - d["theory_gain"]) / d["se"] for d in two["drift"] if d.get("se")]
    lines = [
        f"reproduce ({'quick' if quick else 'full'} size, {seconds:.1f} s)",
        f"two agents, {two['runs']:,} runs x {two['rounds']} rounds: "
        f"E[D_1] = {pm(two['mean_d1'], two.get('mean_d1_se'), 4)} (2/pi = 0.6366), "
        f"E[D_1^2] = {pm(two['mean_d1_sq'], two.get('mean_d1_sq_se'), 4)} (1/2)",
        f"  {hitting}; drift lemma within "
        + (f"{max(drift):.2f} SE" if drift else "n/a (one sample)"),
        "Bellman h_b(0): "
        + ", ".join(f"{b['h0']:.4f} at (M, Q) = ({b['cells']}, {b['quadrature']})" for b in bellman)
        + f" (paper about 9.50); largest residual {max(b['residual'] for b in bellman):.1e}",
    ]
    if cells:
        lines.append(
            '  the paper\'s "cells" scheme: '
            + ", ".join(f"{b['h0']:.4f}" for b in cells)
            + f"; largest residual {max(b['residual'] for b in cells):.1e}"
        )
    groups = list(next(iter(studies.values()))["groups"])
    rows = [
        [
            n,
            study["runs"],
            *(f"{study['groups'][g]['final_diameter']['median']:.3f}" for g in groups),
        ]
        for n, study in studies.items()
    ]
    lost = sum(b["edges_lost"] for s in studies.values() for b in s["groups"].values())
    disc = sum(b["connectivity_lost_runs"] for s in studies.values() for b in s["groups"].values())
    orders = {
        n: sorted(groups, key=lambda g, s=s: s["groups"][g]["final_diameter"]["median"])
        for n, s in studies.items()
    }
    same = len({tuple(o) for o in orders.values()}) == 1
    lines += [
        f"topology study, {size.rounds} rounds: median final diameter / V",
        _text_table(["N", "runs", *groups], rows),
        *(
            [
                "  N = 10 with square sampling: "
                + ", ".join(
                    f"{g} {square['groups'][g]['final_diameter']['median']:.3f}" for g in groups
                )
            ]
            if square
            else []
        ),
        f"  {lost} edges lost, {disc} disconnected runs; "
        + (
            f"same order at every size: {' < '.join(orders[next(iter(orders))])}"
            if same
            else "orders differ between sizes"
        ),
    ]
    return "\n".join(lines)


def _text_table(header, rows) -> str:
    cells = [[str(c) for c in header]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    return "\n".join(
        "  " + "  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in cells
    )


def _two_agent_rows(two, bellman) -> list[tuple]:
    """The two-agent and Bellman table's rows: quantity, this run, uncertainty, the paper."""
    ht = two["hitting_time"]
    rows = [
        (
            "E[D_1] (V = 1, D_0 = 0)",
            _fmt(two["mean_d1"]),
            f"± {_fmt(two.get('mean_d1_se'), 5)}",
            "2/pi = 0.6366",
        ),
        ("E[D_1^2]", _fmt(two["mean_d1_sq"]), f"± {_fmt(two.get('mean_d1_sq_se'), 5)}", "1/2"),
        (
            "mean hitting time of D >= 0.97",
            _fmt(ht["mean"], 3),
            f"± {_fmt(ht['se'], 4)}",
            "9.51 ± 0.009",
        ),
        (
            "hitting time median [5%, 95%]",
            f"{ht['median']} [{ht['quantiles']['0.05']}, {ht['quantiles']['0.95']}]",
            "",
            "-",
        ),
        ("not entered by round 100", _fmt(two["not_entered_fraction"], 6), "", "-"),
        ("first round with mean D_t > 0.97", _fmt(two["mean_exceeds_round"]), "", "-"),
        (
            "  occupancy / entered at that round",
            f"{_fmt(two['occupancy_at_mean_exceeds_round'], 3)} / "
            f"{_fmt(two['entered_at_mean_exceeds_round'], 3)}",
            "",
            "-",
        ),
    ]
    for b in bellman:
        rows.append(
            (
                f"Bellman h_b(0), (M, Q) = ({b['cells']}, {b['quadrature']})",
                _fmt(b["h0"]),
                f"residual {b['residual']:.1e}",
                "about 9.50, residual < 5e-14",
            )
        )
    worst_drift = max(
        abs(d["mc_gain"] - d["theory_gain"]) / d["se"] if d.get("se") else 0.0 for d in two["drift"]
    )
    rows.append(
        (
            "drift lemma: largest deviation from theory, in SE",
            f"{worst_drift:.2f}",
            "",
            "(V - D)^2 / 2",
        )
    )
    return rows


def _topology_lines(studies) -> list[str]:
    """The topology table's rows and the paper's claims beside this run's numbers."""
    lines = []
    orders = {}
    for n, study in studies.items():
        medians = {}
        for g, block in study["groups"].items():
            d = block["final_diameter"]
            medians[g] = d["median"]
            lines.append(
                f"| {n} | {g} | {d['median']:.3f} [{d['q25']:.3f}, {d['q75']:.3f}] | "
                f"{block['tree_stretch']['median']:.3f} | {block['edges_lost']} | "
                f"{block['connectivity_lost_runs']} | "
                f"{expansion_by_round(study['series'][g], 100):.0%} / "
                f"{expansion_by_round(study['series'][g], 500):.0%} |"
            )
        orders[n] = sorted(medians, key=medians.get)
    same = len({tuple(o) for o in orders.values()}) == 1
    lost = sum(b["edges_lost"] for s in studies.values() for b in s["groups"].values())
    disc = sum(b["connectivity_lost_runs"] for s in studies.values() for b in s["groups"].values())
    complete_max = max(max(s["per_run"]["complete"]["final_diameter"]) for s in studies.values())
    lines += [
        "",
        "| paper's claim | this run |",
        "|---|---|",
        f"| no edge or connectivity loss | {lost} edges lost, {disc} disconnected runs |",
        f"| complete graphs stay at diameter V | largest final diameter {complete_max:.12f} V |",
        "| paths expand over many visibility ranges | median final path diameter "
        + ", ".join(
            f"{s['groups']['path']['final_diameter']['median']:.2f} V (N = {n})"
            for n, s in studies.items()
        )
        + " |",
        "| median final diameter ordered by initial topology alike at every size | "
        + ("same order at every size: " if same else "orders differ: ")
        + "; ".join(f"N = {n}: {' < '.join(o)}" for n, o in orders.items())
        + " |",
        "",
        "![final diameter](final_diameter.png)",
        "![density](density_vs_final.png)",
        "![sizes](final_diameter_sizes.png)",
        "![over time](diameter_over_time.png)",
        "",
    ]
    return lines


def _bellman_scheme_lines(bellman, cells) -> list[str]:
    """Both schemes' ``h0`` and residual at each size solved, beside the paper's value."""
    lines = [
        "| (M, Q) | h_b(0), linear (default) | residual | h_b(0), cells (the paper's) | "
        "residual | paper |",
        "|---|---|---|---|---|---|",
    ]
    for lin, cel in zip(bellman, cells, strict=True):
        lines.append(
            f"| ({lin['cells']}, {lin['quadrature']}) | {lin['h0']:.4f} | {lin['residual']:.1e} "
            f"| {cel['h0']:.4f} | {cel['residual']:.1e} | about {PAPER['bellman_h0']:.2f} |"
        )
    return lines


def _sampling_lines(disk, square) -> list[str]:
    """The N = 10 median final diameters under both samplings, with the median initial edge
    density of each, and the paper's claims about them checked under both (the paper gives
    the ordering and the complete graphs' diameter, not numeric medians)."""
    lines = [
        "| group | disk (default) [IQR] | square (the paper's) [IQR] | "
        "median initial density, disk / square |",
        "|---|---|---|---|",
    ]
    for g in disk["groups"]:
        d, q = disk["groups"][g]["final_diameter"], square["groups"][g]["final_diameter"]
        density = [r["groups"][g]["initial_density"]["median"] for r in (disk, square)]
        lines.append(
            f"| {g} | {d['median']:.3f} [{d['q25']:.3f}, {d['q75']:.3f}] | "
            f"{q['median']:.3f} [{q['q25']:.3f}, {q['q75']:.3f}] | "
            f"{density[0]:.3f} / {density[1]:.3f} |"
        )
    lost = sum(b["edges_lost"] for b in square["groups"].values())
    disc = sum(b["connectivity_lost_runs"] for b in square["groups"].values())

    def ordered(result) -> str:
        medians = [result["groups"][g]["final_diameter"]["median"] for g in GROUPS]
        holds = all(a < b for a, b in zip(medians, medians[1:], strict=False))
        return "holds" if holds else "does not hold"

    lines += [
        "",
        f"Square sampling: {square['runs']} runs per group, {square['rounds']} rounds, the same "
        f"seed streams as the disk study; {lost} edges lost, {disc} disconnected runs. The "
        "square of half-side R is larger than the disk of radius R, so within each density "
        "window its accepted starts are sparser. The paper gives no numeric medians; its "
        f"ordering ({' < '.join(GROUPS)}) {ordered(disk)} under disk sampling and "
        f"{ordered(square)} under square sampling.",
    ]
    return lines


def render_report(two, bellman, studies, size, quick, seconds, cells=(), square=None) -> str:
    """The Markdown report: each reproduced figure beside the paper's value, where it has one;
    with ``cells`` and ``square`` also the paper's own protocols beside the defaults."""
    rows = _two_agent_rows(two, bellman)
    lines = [
        "# swarm-env: reproduction of the paper's experiments",
        "",
        f"Size: {'quick' if quick else 'full (the paper)'}; wall time {seconds:.1f} s. "
        f"Two agents: {two['runs']:,} runs x {two['rounds']} rounds. Topology: "
        f"{size.rounds} rounds; N = 10 with {size.topology_runs} runs per group, "
        f"N = {', '.join(map(str, size.sizes))} with {size.size_runs}.",
        "",
        "## Two agents and the Bellman equation",
        "",
        "| quantity | this run | uncertainty | paper |",
        "|---|---|---|---|",
        *[f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows],
        "",
        "![drift](drift.png) ![occupancy](two_agent_occupancy.png)",
        "![hitting times](hitting_times.png)",
        "",
    ]
    if cells:
        lines += [
            "### The Bellman equation in both schemes",
            "",
            "linear: interpolated rows, exact start row (the default); cells: the paper's "
            "protocol, piecewise-constant rows, the start row on the tensor grid.",
            "",
            *_bellman_scheme_lines(bellman, cells),
            "",
        ]
    lines += [
        "## Topology study",
        "",
        "| N | group | median final diameter / V [IQR] | tree stretch | edges lost | "
        "disconnected runs | share of expansion by round 100 / 500 |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += _topology_lines(studies)
    if square:
        lines += [
            "### N = 10: disk and square sampling of the starts",
            "",
            *_sampling_lines(studies[10], square),
            "",
        ]
    return "\n".join(lines)
