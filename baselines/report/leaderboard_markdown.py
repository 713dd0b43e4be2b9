"""The leaderboard's result as text: ``LEADERBOARD.md`` (``markdown``), its headline table
(``best_table``) and the printed summary (``summary``)."""

from __future__ import annotations

import re
from collections.abc import Sequence

__all__ = ["beats_baseline", "best_table", "markdown", "summary"]


def _label(policy: dict) -> str:
    return policy["name"] + (" (privileged)" if policy["privileged"] else "")


def _diff(c: dict, key: str = "median_difference", interval: str = "difference_ci95") -> str:
    lo, hi = c[interval]
    return f"{c[key]:+.3f} [{lo:+.3f}, {hi:+.3f}]"


def _versus(c: dict) -> str:
    """The paired difference to the cell's best baseline [95% CI]; that baseline's own row says
    so."""
    if c["policy"] == c["best_baseline"]:
        return "best baseline"
    return _diff(c, "baseline_difference", "baseline_difference_ci95")


def beats_baseline(cells: dict, policies: dict) -> list[str]:
    """The learned policies (kind ``"model"``) of one cell, ``{policy: cell}``, whose 95%
    interval of the paired difference to the cell's best baseline lies above 0, in the
    policies' order.

    Args:
        cells: the cell's rows by policy name.
        policies: the result's policies by name (their ``kind``).
    """
    return [
        name
        for name, c in cells.items()
        if policies[name]["kind"] == "model"
        and c["status"] == "ok"
        and c["baseline_difference_ci95"][0] > 0
    ]


def _gap(c: dict, interval: bool = True) -> str:
    """The gap closed [95% CI] (``interval``) or alone; ``n/a (no gap)``, or ``no gap`` alone,
    where the cell has no resolved gap (``gap_closed`` None)."""
    if c["gap_closed"] is None:
        return "n/a (no gap)" if interval else "no gap"
    lo, hi = c["gap_closed_ci95"]
    text = _percent(c["gap_closed"])
    return text + (f" [{_percent(lo)}, {_percent(hi)}]" if interval else "")


def _percent(value: float) -> str:
    """``value`` as a whole percentage, ``0%`` rather than ``-0%`` for a small negative one."""
    if round(value * 100) == 0:
        value = 0.0
    return f"{value:.0%}"


def _by_cell(result: dict) -> dict:
    out: dict = {}
    for c in result["cells"]:
        out.setdefault((c["n_agents"], c["group"]), {})[c["policy"]] = c
    return out


def _compared(result: dict) -> bool:
    """Whether ``result`` holds the paired differences to the best baseline (a leaderboard.json
    of format 1, from before them, does not: it reads as it was written)."""
    return "best_baseline" in result


def best_table(result: dict) -> tuple[list[str], list[list[str]]]:
    """The headline: per size (rows) and group (columns) the best policy that is not
    privileged, its paired difference to random and the gap it closes; then, where a learned
    policy's interval of the paired difference to the cell's best baseline lies above 0,
    ``; beats B: M`` (``beats_baseline``)."""
    cells = _by_cell(result)
    policies = {p["name"]: p for p in result["policies"]}
    groups = result["options"]["groups"]
    rows = []
    for n in result["options"]["n_agents"]:
        row = [str(n)]
        for g in groups:
            names = result["best"][str(n)][g]
            c = cells[(n, g)][names[0]]
            text = f"{', '.join(names)} {c['median_difference']:+.3f} ({_gap(c, False)})"
            if _compared(result):
                beat = beats_baseline(cells[(n, g)], policies)
                if beat:
                    text += f"; beats {result['best_baseline'][str(n)][g]}: {', '.join(beat)}"
            row.append(text)
        rows.append(row)
    return ["N", *groups], rows


def markdown(result: dict, command: str = "") -> str:
    """``LEADERBOARD.md``: how it was run, the headline, then per size and group every policy."""
    o = result["options"]
    policies = {p["name"]: p for p in result["policies"]}
    cells = _by_cell(result)
    compared = _compared(result)
    by_runs: dict = {}
    for n, r in o["runs_per_size"].items():
        by_runs.setdefault(r, []).append(n)
    runs = "; ".join(f"{r} at N = {', '.join(ns)}" for r, ns in by_runs.items())
    lines = [
        "# Leaderboard",
        "",
        _md_code(command) if command else "",
        "",
        f"Final diameter of the swarm (units of V) after {o['rounds']} rounds, {o['dim']}-D, the "
        f"idealised model; runs per cell: {runs}; seed {o['seed']} (held out: no training or "
        "tuning used it); every policy on the same starts, paired with `random` run by run. "
        "Per cell: the median final diameter [95% bootstrap interval]; the median paired "
        "difference to `random` [95% interval]; the gap closed, the fraction of the "
        "random-to-centroid gap of medians [95% interval] (0: `random`, 100%: the privileged "
        "`centroid`, which reads positions)"
        + (
            ", n/a (no gap) where the interval of `centroid`'s paired difference to `random` "
            f"starts below {result['gap']['tolerance']:g} V; the median paired difference to "
            "the cell's best baseline (the hand-written range-only rule with the largest paired "
            "difference to `random`, `random` included) [95% interval]"
            if compared
            else ""
        )
        + "; the runs that reached an absorbing configuration "
        "within the rounds. **Bold**: the best policy that is not privileged (the largest paired "
        "difference; `random` when none beats it). n/a: a model that cannot run at that size.",
        "",
        "## Best policy per cell (not privileged)",
        "",
        "Paired difference to `random` (gap closed)"
        + (
            "; beats B: M where the learned policy M's interval of the paired difference to "
            "the cell's best baseline B lies above 0."
            if compared
            else "."
        ),
        "",
    ]
    head, rows = best_table(result)
    lines += _md_table(head, rows)
    models = [p for p in result["policies"] if p["kind"] == "model"]
    if models:
        lines += ["", "Models:", ""]
        for p in models:
            t = p.get("trained", {})
            dyn = t.get("dynamics") or {}
            how = _md_text(", ".join(f"{k}={v!r}" for k, v in dyn.items()))
            sizes = t.get("n_agents")
            sizes = _md_text(", ".join(map(str, sizes)) if isinstance(sizes, list) else sizes)
            lines.append(
                f"- `{p['name']}` ({_md_code(p.get('path', ''))}): trained at N = {sizes} on "
                f"{_md_code(t.get('topology'))} starts"
                + (
                    f" with {how}; here it runs in the idealised model, as every policy does."
                    if how
                    else " in the idealised model."
                )
            )
    for n in o["n_agents"]:
        lines += ["", f"## N = {n} ({o['runs_per_size'][str(n)]} runs per cell)", ""]
        absent = [
            p for p in o["policies"] if all(cells[(n, g)][p]["status"] != "ok" for g in o["groups"])
        ]
        if absent:
            lines += ["n/a at this size: " + ", ".join(f"`{p}`" for p in absent) + ".", ""]
        head = [
            "group",
            "policy",
            "median [95% CI]",
            "paired difference to random [95% CI]",
            "gap closed [95% CI]",
            *(["paired difference to the best baseline [95% CI]"] if compared else []),
            "absorbed",
        ]
        rows = []
        for g in o["groups"]:
            for name in o["policies"]:
                c = cells[(n, g)][name]
                label = _label(policies[name])
                if name in absent:
                    continue
                if c["status"] != "ok":
                    rows.append([g, label, "n/a", "n/a", "n/a", *(["n/a"] if compared else []), ""])
                    continue
                lo, hi = c["median_ci95"]
                row = [
                    g,
                    label,
                    f"{c['median']:.3f} [{lo:.3f}, {hi:.3f}]",
                    "" if name == "random" else _diff(c),
                    _gap(c),
                    *([_versus(c)] if compared else []),
                    f"{c['absorbed_runs']}/{c['runs']}",
                ]
                if c["best"]:
                    row[1:4] = [f"**{v}**" if v else v for v in row[1:4]]
                rows.append(row)
        lines += _md_table(head, rows)
    skipped: dict = {}
    for c in result["cells"]:
        if c["status"] != "ok":
            sizes = skipped.setdefault(c["policy"], {})
            sizes.setdefault(c["n_agents"], c["reason"])
    if skipped:
        lines += ["", "## n/a", ""]
        for name, sizes in skipped.items():
            first = next(iter(sizes.values()))
            lines.append(f"- `{name}` at N = {', '.join(map(str, sizes))}: {_md_text(first)}")
    lines += ["", "![leaderboard](leaderboard.png)", ""]
    cost = result.get("cell_seconds")
    if cost:
        lines += [
            "## Time",
            "",
            f"{result['seconds']:.0f} s with {o['workers']} worker(s). Per policy and size, the "
            "seconds its chunks took, summed (each on one worker, on a shared machine):",
            "",
        ]
        head = ["policy", *(f"N = {n}" for n in o["n_agents"]), "all"]
        rows = []
        for name in o["policies"]:
            per = [
                [cost[str(n)][g][name] for g in o["groups"] if name in cost[str(n)][g]]
                for n in o["n_agents"]
            ]
            shown = [f"{sum(t):.0f}" if t else "n/a" for t in per]
            rows.append([name, *shown, f"{sum(map(sum, per)):.0f}"])
        lines += _md_table(head, rows) + [""]
    lines += [
        "Versions: " + ", ".join(f"{k} {v}" for k, v in result["versions"].items()) + ".",
        "",
    ]
    return "\n".join(lines)


def _one_line(text) -> str:
    """``text`` on one line: newlines and other control characters become spaces."""
    return "".join(" " if ord(c) < 32 or ord(c) == 127 else c for c in str(text))


_MD_SPECIAL = re.compile(r"([\\`*\[\]<>|])")


def _md_text(text) -> str:
    """Free text from a model's files or the command line (a reason, a setting) as Markdown
    shows it literally: on one line, with ``\\ ` * [ ] < > |`` escaped. The names of the tables
    need none of this: they are checked when loaded (``MODEL_NAME``)."""
    return _MD_SPECIAL.sub(r"\\\1", _one_line(text))


def _md_code(text) -> str:
    """``text`` as a Markdown code span, on one line, fenced by more backticks than it holds."""
    text = _one_line(text)
    runs = re.findall(r"`+", text)
    if not runs:
        return f"`{text}`"
    fence = "`" * (max(map(len, runs)) + 1)
    return f"{fence} {text} {fence}"


def _md_table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    return [
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
        *("| " + " | ".join(r) + " |" for r in rows),
    ]


def summary(result: dict) -> str:
    """The printed headline: the best policy per cell that is not privileged."""
    from swarm_env.run.cli import table

    o = result["options"]
    head, rows = best_table(result)
    return (
        f"leaderboard: N = {','.join(map(str, o['n_agents']))}, {o['rounds']} rounds, seed "
        f"{o['seed']}, {len(o['policies'])} policies, {result['seconds']:.1f} s\n"
        "best policy per cell (not privileged): paired difference to random (gap closed)"
        + ("; beats B: M, a model above the best baseline B" if _compared(result) else "")
        + "\n"
        + table(head, rows)
    )
