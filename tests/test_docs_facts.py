"""What the README and the docs state is what the code and the shipped results say: the README's
headline numbers are those of the result files, and the environment page's property table is
the environment module's."""

import itertools
import json
import re
from pathlib import Path

import pytest

import swarm_env.envs.pettingzoo

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "baselines" / "results"
README = (ROOT / "README.md").read_text()


def load(path: Path) -> dict:
    return json.loads(path.read_text())


def test_the_two_agent_and_bellman_headlines_are_the_results():
    two = load(RESULTS / "two_agent.json")
    assert f"`E[D_1]` = {two['mean_d1']:.4f}" in README
    hitting = two["hitting_time"]
    assert f"{hitting['mean']:.3f} ± {hitting['se']:.4f} rounds" in README
    assert two["target"] == 0.97 and "a distance of 0.97 V" in README
    finest = max(load(RESULTS / "bellman_sizes.json"), key=lambda row: row["cells"])
    assert finest["scheme"] == "linear"
    assert f"{finest['h0']:.4f} by the Bellman equation" in README


def test_the_studies_lose_no_edge_and_keep_the_papers_order():
    order = ["complete", "dense", "medium", "sparse", "path"]
    swarms = {}
    for name in ("topology.json", "topology_n20.json", "topology_n50.json"):
        study = load(RESULTS / name)
        groups = study["groups"]
        assert list(groups) == order and study["rounds"] == 5000
        assert all(
            g["edges_lost"] == 0 and g["connectivity_lost_runs"] == 0 for g in groups.values()
        )
        medians = [groups[g]["final_diameter"]["median"] for g in order]
        assert medians == sorted(medians)
        swarms[study["n_agents"]] = sum(g["runs"] for g in groups.values())
    assert swarms == {10: 1000, 20: 500, 50: 500}
    assert "1,000 swarms of N = 10 and 500\n  each of N = 20 and 50, 5000 rounds each" in README
    assert "complete < dense < medium < sparse <\n  path at every size" in README


def test_the_learned_policy_headline_is_its_evaluation():
    evaluation = load(ROOT / "training/models/sparse-n10/evaluate_fresh/evaluate.json")
    assert evaluation["runs"] == 1000 and "on 1000 fresh sparse starts of N = 10" in README
    comparison = evaluation["comparison"]
    policies = comparison["policies"]["sparse"]
    model = policies["training/models/sparse-n10/model.zip"]
    low, high = model["difference_ci95"]
    assert f"median\n  final diameter of {model['median']:.3f} V" in README
    assert f"against random's {policies['random']['median']:.3f} V" in README
    assert (
        f"(paired difference {model['median_difference']:+.3f} [{low:+.3f}, {high:+.3f}])" in README
    )
    gap = comparison["gap_closed"]["sparse"]["training/models/sparse-n10/model.zip"]["fraction"]
    assert f"{gap:.0%} of the way to a privileged policy" in README


def docstring_table(doc: str) -> dict[str, str]:
    """The rows of the first simple table of a docstring (one line per row, no header)."""
    lines = doc.splitlines()
    borders = [k for k, line in enumerate(lines) if re.fullmatch(r"=+ +=+", line)]
    split = lines[borders[0]].index(" =") + 1
    rows = lines[borders[0] + 1 : borders[1]]
    return {row[:split].strip(): row[split:].strip().replace("``", "`") for row in rows}


def page_table(page: str) -> dict[str, str]:
    """The rows of the first Markdown table of a page, without its header."""
    lines = page.splitlines()
    start = next(k for k, line in enumerate(lines) if line.startswith("|"))
    rows = list(itertools.takewhile(lambda line: line.startswith("|"), lines[start:]))[2:]
    return dict(tuple(cell.strip() for cell in row.strip("|").split("|")) for row in rows)


def test_the_environment_page_shows_the_modules_property_table():
    page = (ROOT / "docs" / "environment.md").read_text()
    table = docstring_table(swarm_env.envs.pettingzoo.__doc__)
    assert len(table) == 12 and table["Import"].startswith("`swarm_env.parallel_env()`")
    assert page_table(page) == table


@pytest.mark.slow
def test_the_leaderboard_headlines_are_its_committed_run():
    """The leaderboard page and the README say what baselines/results/leaderboard holds: the run
    of the command's defaults, its best-per-cell table, and the counts they quote."""
    from baselines.experiments import leaderboard as lb
    from baselines.experiments import leaderboard_entries as entries
    from baselines.report import leaderboard_markdown as md

    folder = RESULTS / "leaderboard"
    board = load(folder / "leaderboard.json")
    o = board["options"]
    # --no-progress only silences the progress bar: the same grid, the same numbers.
    command = board["command"].removesuffix(" --no-progress")
    assert command == "swarm-env leaderboard --out baselines/results/leaderboard"
    assert (o["runs"], o["runs_large"], o["rounds"], o["seed"]) == (
        lb.RUNS,
        lb.RUNS_LARGE,
        lb.ROUNDS,
        lb.LEADERBOARD_SEED,
    )
    assert o["n_agents"] == list(lb.SIZES) and o["groups"] == list(lb.GROUPS)
    shipped = [p.name for p in entries.discover_models(entries.MODELS_DIR)]
    assert [p["name"] for p in board["policies"] if p["kind"] == "model"] == shipped
    page = (ROOT / "docs" / "leaderboard.md").read_text()
    head, rows = md.best_table(board)
    table = "\n".join(
        ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        + ["| " + " | ".join(r) + " |" for r in rows]
    )
    assert table in page and table in (folder / "LEADERBOARD.md").read_text()
    cells = [n for n in board["best"] for g in board["best"][n]]
    wins = {
        name: sum(name in board["best"][n][g] for n in board["best"] for g in board["best"][n])
        for name in ("probe-crowd", "probe", "any-n", "tumble")
    }
    above = sum(c["difference_ci95"][0] > 0 for c in board["cells"] if c["policy"] == "any-n")
    readme, page = (" ".join(text.split()) for text in (README, page))  # wrapping aside
    for text in (readme, page):
        assert (
            f"best range-only policy in {wins['probe-crowd']} of the {len(cells)} cells, "
            f"`probe` in {wins['probe']}, `any-n` in {wins['any-n']}"
        ) in text
        assert f"and `tumble` in {wins['tumble']}" in text
    assert f"beats `random` with the interval above 0 in {above}." in readme
    assert f"above 0 in {above} of {len(cells)} cells" in page


def test_the_any_size_page_shows_the_models_leaderboard_cells():
    """The any-n page's table is that model's row of every cell of the committed leaderboard:
    its paired difference [interval] (bold where it is the cell's best) and the gap closed
    ("no gap" where the cell has none)."""
    board = load(RESULTS / "leaderboard" / "leaderboard.json")
    cells = {(c["n_agents"], c["group"]): c for c in board["cells"] if c["policy"] == "any-n"}
    groups = board["options"]["groups"]
    rows = []
    for n in board["options"]["n_agents"]:
        shown = []
        for g in groups:
            c = cells[(n, g)]
            lo, hi = c["difference_ci95"]
            diff = f"{c['median_difference']:+.3f}"
            diff = f"**{diff}**" if c["best"] else diff
            if c["gap_closed"] is None:  # no resolved gap in the cell (gap_resolved)
                gap = "no gap"
            else:
                gap = f"{0.0 if round(c['gap_closed'] * 100) == 0 else c['gap_closed']:.0%}"
            shown.append(f"{diff} [{lo:+.3f}, {hi:+.3f}], {gap}")
        rows.append(f"| {n} | " + " | ".join(shown) + " |")
    assert "\n".join(rows) in (ROOT / "docs" / "any-size.md").read_text()
