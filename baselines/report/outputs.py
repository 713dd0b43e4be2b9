"""The experiments' printed summaries: what ``topology``, ``evaluate``, ``two-agent`` and
``reproduce`` print, shared by the commands and ``reproduce``."""

from __future__ import annotations

from swarm_env.run.cli import table


def topology_summary(result: dict) -> str:
    """The human summary table of a ``topology.json`` result (with the edges lost per million
    edge-rounds when the model is not the idealised one)."""
    beyond = "dynamics" in result
    rows = []
    for name, g in result["groups"].items():
        d, s = g["final_diameter"], g["tree_stretch"]
        rows.append(
            [
                name,
                g["runs"],
                f"{d['median']:.3f}",
                f"[{d['q25']:.3f}, {d['q75']:.3f}]",
                f"{s['median']:.3f}",
                g["edges_lost"],
                g["connectivity_lost_runs"],
                g["edges_gained"],
                f"{g['boundary_edges']['median']:g}",
                g["reverted_moves"],
            ]
            + ([f"{g['losses_per_million_edge_rounds']:.3g}"] if beyond else [])
        )
    head = [
        "group",
        "runs",
        "diam/V",
        "IQR",
        "stretch",
        "lost",
        "disconn",
        "gained",
        "bnd",
        "reverted",
    ] + (["lost/1e6 edge-rounds"] if beyond else [])
    model = ""
    if beyond:
        model = ", " + ", ".join(f"{k}={v!r}" for k, v in result["dynamics"].items())
    return (
        f"topology study: N = {result['n_agents']}, {result['rounds']} rounds, "
        f"seed {result['seed']}"
        + (f", {result['sampling']} sampling" if result.get("sampling", "disk") != "disk" else "")
        + f"{model}, {result['seconds']:.1f} s\n"
        + table(head, rows)
    )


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


def evaluate_summary(result: dict) -> str:
    """Paired comparison with random; for a trained model, the table beside the baselines."""
    rows = []
    for g, c in result["comparison"]["groups"].items():
        lo, hi = c["ci95"]
        rows.append(
            [
                g,
                f"{c['policy_median']:.3f}",
                f"{c['random_median']:.3f}",
                f"{c['median_difference']:+.3f}",
                f"[{lo:+.3f}, {hi:+.3f}]",
            ]
        )
    head = ["group", result["policy"], "random", "paired diff", "95% CI"]
    text = "final diameter / V (medians; paired median difference vs random)\n" + table(head, rows)
    beside = result["comparison"].get("policies")
    if beside:
        rows = []
        for g, policies in beside.items():
            gaps = result["comparison"].get("gap_closed", {}).get(g, {})
            for name, row in policies.items():
                lo, hi = row["ci95"]
                diff = ""
                if "median_difference" in row:
                    dlo, dhi = row["difference_ci95"]
                    diff = f"{row['median_difference']:+.3f} [{dlo:+.3f}, {dhi:+.3f}]"
                gap = gaps.get(name, {}).get("fraction")
                rows.append(
                    [
                        g,
                        name,
                        f"{row['median']:.3f} [{lo:.3f}, {hi:.3f}]",
                        diff,
                        "" if gap is None else f"{gap:.0%}",
                    ]
                )
        head = ["group", "policy", "median [95% CI]", "diff to random [95% CI]", "gap closed"]
        text += "\n\nbeside the baselines (same runs)\n" + table(head, rows)
    return text
