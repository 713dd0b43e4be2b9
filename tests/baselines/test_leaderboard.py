"""The leaderboard: every policy on a grid of sizes and groups, paired with random.

It runs here at a tiny size (two sizes, two groups, a few runs of a few rounds); its cells must be
``evaluate``'s numbers for the same starts, a model that cannot run a size gets n/a, bad input
stops before any work, and a seed gives the same leaderboard whatever the workers.
"""

import csv
import json

import pytest

from baselines.experiments.evaluate import evaluate
from baselines.experiments.leaderboard import LEADERBOARD_SEED, LeaderboardConfig, run_leaderboard
from baselines.experiments.leaderboard_entries import (
    MODELS_DIR,
    discover_models,
    leaderboard_entries,
)
from baselines.experiments.study_config import PAPER_SEED, StudyConfig
from baselines.policies import load_policy
from swarm_env.run.cli import main
from swarm_env.run.results import read_run

MODEL = MODELS_DIR / "sparse-n10"  # sorted observations of n - 1 slots: it runs at N = 10 only
SIZES, GROUPS, RUNS, ROUNDS = (10, 12), ("sparse", "path"), 8, 40

pytestmark = pytest.mark.skipif(not (MODEL / "model.zip").is_file(), reason="no shipped model")


@pytest.fixture
def models(tmp_path):
    """A models folder holding only the shipped N = 10 model (so the test does not depend on
    which other models ship), and a folder without a model, which is not one."""
    folder = tmp_path / "models"
    folder.mkdir()
    (folder / "sparse-n10").symlink_to(MODEL)
    (folder / "notes").mkdir()
    (folder / "notes" / "README.txt").write_text("not a model")
    return folder


@pytest.fixture(scope="module")
def board():
    pytest.importorskip("stable_baselines3")  # the model loader is the train extra's
    entries = leaderboard_entries(["tumble", "sparse-n10"], MODELS_DIR)
    config = LeaderboardConfig(sizes=SIZES, groups=GROUPS, runs=RUNS, rounds=ROUNDS)
    return run_leaderboard(entries, config, workers=1, progress=False)


def cell(result, n, group, policy):
    (found,) = [
        c for c in result["cells"] if (c["n_agents"], c["group"], c["policy"]) == (n, group, policy)
    ]
    return found


@pytest.mark.slow
def test_the_cells_are_evaluates_numbers_on_the_same_starts(board):
    """The model, tumble and centroid at N = 10 as ``evaluate`` of the model gives them (it sets
    a trained model beside ballistic, tumble and centroid on the same runs): medians, intervals,
    paired differences to random and the gap closed, equal to the last bit."""
    assert board["options"]["policies"] == ["random", "centroid", "tumble", "sparse-n10"]
    model = load_policy(str(MODEL))
    config = StudyConfig(
        n_agents=10, runs=RUNS, rounds=ROUNDS, groups=GROUPS, seed=LEADERBOARD_SEED
    )
    result = evaluate(model, config, workers=1, progress=False)
    comparison = result["comparison"]
    for g in GROUPS:
        paired = comparison["groups"][g]
        mine = cell(board, 10, g, "sparse-n10")
        assert mine["status"] == "ok"
        assert mine["median"] == paired["policy_median"]
        assert mine["median_difference"] == paired["median_difference"]
        assert mine["difference_ci95"] == paired["ci95"]
        assert mine["fraction_better"] == paired["fraction_better"]
        assert cell(board, 10, g, "random")["median"] == paired["random_median"]
        for name, label in (("sparse-n10", model.describe()), ("tumble", "tumble")):
            row = comparison["policies"][g][label]
            mine = cell(board, 10, g, name)
            assert mine["median_ci95"] == row["ci95"]
            assert mine["median_difference"] == row["median_difference"]
            assert mine["difference_ci95"] == row["difference_ci95"]
            gap = comparison["gap_closed"][g][label]
            assert mine["gap_closed"] == gap["fraction"]
            assert mine["gap_closed_ci95"] == gap["ci95"]
        centroid = comparison["policies"][g]["centroid"]
        assert cell(board, 10, g, "centroid")["median"] == centroid["median"]
        assert cell(board, 10, g, "centroid")["gap_closed"] == 1.0
        assert cell(board, 10, g, "random")["gap_closed"] == 0.0
    # A different seed gives other starts, so other numbers (the test above can fail).
    other = evaluate(
        model,
        StudyConfig(n_agents=10, runs=RUNS, rounds=ROUNDS, groups=GROUPS, seed=PAPER_SEED),
        workers=1,
        progress=False,
    )
    assert (
        other["comparison"]["groups"]["sparse"]["policy_median"]
        != cell(board, 10, "sparse", "sparse-n10")["median"]
    )


def test_a_model_that_cannot_run_a_size_gets_na_there(board):
    for g in GROUPS:
        na = cell(board, 12, g, "sparse-n10")
        assert na["status"] == "n/a" and "median" not in na
        assert "n_agents=12" in na["reason"] and not na["best"]
        assert cell(board, 12, g, "tumble")["status"] == "ok"
    # The best policy of a cell is one that is not privileged: never centroid.
    for n in SIZES:
        for g in GROUPS:
            best = board["best"][str(n)][g]
            assert best and "centroid" not in best
            top = max(
                cell(board, n, g, p)["median_difference"]
                for p in ("random", "tumble", "sparse-n10")
                if cell(board, n, g, p)["status"] == "ok"
            )
            assert all(cell(board, n, g, p)["median_difference"] == top for p in best)


@pytest.mark.slow
def test_the_command_writes_every_file_with_na_cells(models, tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "board"
    rc = main(
        [
            "leaderboard",
            "--n-agents",
            "10,12",
            "--groups",
            "sparse,path",
            "--runs",
            "6",
            "--rounds",
            "30",
            "--policies",
            "tumble,sparse-n10",
            "--models",
            str(models),
            "--workers",
            "1",
            "--no-progress",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    manifest = read_run(out)
    assert set(manifest["files"]) == {
        "leaderboard.json",
        "leaderboard.csv",
        "LEADERBOARD.md",
        "leaderboard.png",
    }
    data = json.loads((out / "leaderboard.json").read_text())
    assert data["options"]["seed"] == LEADERBOARD_SEED
    assert data["options"]["runs_per_size"] == {"10": 6, "12": 6}
    assert data["seeds"]["leaderboard"] == LEADERBOARD_SEED and "versions" in data
    kinds = {p["name"]: p for p in data["policies"]}
    assert kinds["centroid"]["privileged"] and kinds["sparse-n10"]["kind"] == "model"
    rows = list(csv.DictReader((out / "leaderboard.csv").open()))
    assert len(rows) == 2 * 2 * 4  # sizes x groups x policies
    na = [r for r in rows if r["status"] == "n/a"]
    assert {(r["n_agents"], r["policy"]) for r in na} == {("12", "sparse-n10")}
    assert all(r["median"] == "" and r["reason"] for r in na)
    assert all(r["best_baseline"] in ("random", "tumble") for r in rows)
    assert all(r["baseline_difference"] == "" for r in na)
    text = (out / "LEADERBOARD.md").read_text()
    assert "centroid (privileged)" in text and "**" in text
    assert "## N = 12 (6 runs per cell)\n\nn/a at this size: `sparse-n10`." in text
    assert (out / "leaderboard.png").read_bytes().startswith(b"\x89PNG\r\n\x1a\n")
    assert "best policy per cell" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--n-agents", "1"], "distinct integers >= 2"),
        (["--n-agents", "10,10"], "distinct integers >= 2"),
        (["--groups", "sparse,nosuch"], "unknown group 'nosuch'"),
        (["--groups", "sparse,sparse"], "must not repeat"),
        (["--runs", "0"], "positive integer"),
        (["--runs-large", "-1"], "positive integer"),
        (["--rounds", "x"], "positive integer"),
        (["--seed", "-3"], "non-negative integer"),
        (["--dim", "4"], "invalid choice"),
        (["--policies", "tumble,nosuch"], "unknown policy 'nosuch'"),
        (["--policies", "tumble,tumble"], "must not repeat"),
        (["--policies", "alpha=2"], "alpha must lie in [0, 1]"),
        (["--models", "/nonexistent/models"], "is not a folder"),
    ],
)
def test_bad_input_is_one_line_and_status_2_before_any_work(args, message, tmp_path, capsys):
    out = tmp_path / "never"
    if "--models" not in args:
        args = [*args, "--models", str(tmp_path)]
    try:
        rc = main(["leaderboard", *args, "--out", str(out)])
    except SystemExit as exc:  # argparse's own checks
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()  # nothing was started, not even the output folder


def test_a_model_named_like_a_baseline_is_refused(tmp_path, capsys):
    (tmp_path / "tumble").mkdir()
    (tmp_path / "tumble" / "policy_numpy.npz").write_bytes(b"")
    rc = main(["leaderboard", "--models", str(tmp_path), "--out", str(tmp_path / "o")])
    assert rc == 2 and "has the name of the baseline 'tumble'" in capsys.readouterr().err


def test_models_are_found_by_their_files(models, tmp_path):
    """Every folder holding a model.zip or a policy_numpy.npz is a model (a new one, such as
    training/models/any-n, is picked up without a change here); others are not."""
    assert [p.name for p in discover_models(models)] == ["sparse-n10"]
    (models / "any-n").mkdir()
    (models / "any-n" / "policy_numpy.npz").write_bytes(b"")
    assert [p.name for p in discover_models(models)] == ["any-n", "sparse-n10"]
    assert discover_models(tmp_path / "nothing") == []
    # Every shipped model takes part by default, next to every baseline.
    pytest.importorskip("stable_baselines3")
    names = [e.name for e in leaderboard_entries(None, MODELS_DIR)]
    shipped = [p.name for p in discover_models(MODELS_DIR)]
    assert names[: len(names) - len(shipped)] == [
        "random",
        "alpha=0.5",
        "ballistic",
        "tumble",
        "probe",
        "probe-crowd",
        "centroid",
        "stay",
    ]
    assert names[len(names) - len(shipped) :] == shipped and "sparse-n10" in shipped


@pytest.mark.slow
def test_a_seed_gives_the_same_leaderboard_whatever_the_workers(board):
    pytest.importorskip("stable_baselines3")
    entries = leaderboard_entries(["tumble", "sparse-n10"], MODELS_DIR)
    config = LeaderboardConfig(sizes=SIZES, groups=GROUPS, runs=RUNS, rounds=ROUNDS)
    again = run_leaderboard(entries, config, workers=2, progress=False)
    assert again["cells"] == board["cells"] and again["best"] == board["best"]
    other = LeaderboardConfig(sizes=SIZES, groups=GROUPS, runs=RUNS, rounds=ROUNDS, seed=1)
    moved = run_leaderboard(entries, other, workers=1, progress=False)
    assert [c.get("median") for c in moved["cells"]] != [c.get("median") for c in board["cells"]]


def test_runs_per_cell_drop_at_large_sizes():
    config = LeaderboardConfig(sizes=(10, 1000), groups=("path",), runs=40, runs_large=3)
    assert [s.runs for s in config.studies] == [40, 3]


@pytest.mark.slow
def test_without_the_train_extra_the_shipped_models_still_run(tmp_path):
    """The shipped models' weights are read without torch (training.policy.model_file): without the
    train extra the leaderboard runs them, and says on stderr which models it found where."""
    import json
    import subprocess
    import sys

    code = (
        "import sys\n"
        "for name in ('torch', 'stable_baselines3'):\n"
        "    sys.modules[name] = None  # `import name` now fails as if it were not installed\n"
        "from swarm_env.run.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    base = [
        "leaderboard",
        "--n-agents",
        "10",
        "--groups",
        "path",
        "--runs",
        "2",
        "--rounds",
        "3",
        "--no-progress",
    ]
    proc = subprocess.run(
        [sys.executable, "-c", code, *base, "--out", str(tmp_path / "a")],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert "3 models shipped with the installed package" in proc.stderr
    result = json.loads((tmp_path / "a" / "leaderboard.json").read_text())
    models = {p["name"] for p in result["policies"] if p["kind"] == "model"}
    assert models == {"any-n", "sparse-n10", "sparse-n10-unshielded"}


@pytest.mark.slow
def test_a_model_that_runs_at_any_size_fills_every_cell():
    """The shipped any-n model (a set over its neighbours) has a number at N = 12, where the
    N = 10 model is n/a, from the same folder of models and nothing named in the code."""
    if not (MODELS_DIR / "any-n" / "model.zip").is_file():
        pytest.skip("no any-n model shipped")
    pytest.importorskip("stable_baselines3")
    entries = leaderboard_entries(["any-n", "sparse-n10"], MODELS_DIR)
    config = LeaderboardConfig(sizes=(10, 12), groups=("path",), runs=4, rounds=20)
    result = run_leaderboard(entries, config, workers=1, progress=False)
    for n in (10, 12):
        assert cell(result, n, "path", "any-n")["status"] == "ok"
    assert cell(result, 12, "path", "sparse-n10")["status"] == "n/a"


TABLE_BREAKERS = ["good | 9.999 | **best** |", "a`b", "<img src=x>", "two\nlines", "-x", ".hidden"]
"""Model folder names that would rewrite LEADERBOARD.md's columns, open a code span or an HTML
tag, break a line, or start like an option or a hidden file: refused at load."""


@pytest.mark.parametrize("name", TABLE_BREAKERS)
def test_a_model_folder_whose_name_would_rewrite_the_table_is_refused(name, tmp_path, capsys):
    folder = tmp_path / "models"
    folder.mkdir()
    (folder / name).symlink_to(MODEL)
    with pytest.raises(ValueError, match="a model's name .* must be letters, digits and"):
        leaderboard_entries(None, folder)
    with pytest.raises(ValueError, match="must be letters"):  # a path given to --policies too
        leaderboard_entries([str(folder / name / "model.zip")])
    out = tmp_path / "o"
    rc = main(["leaderboard", "--models", str(folder), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "rename the folder" in err, err
    assert not out.exists()


def test_model_names_of_letters_digits_and_dot_dash_plus_underscore_are_taken(tmp_path):
    folder = tmp_path / "models"
    folder.mkdir()
    for name in ("sparse-n10", "my_model.v2+ft"):
        (folder / name).symlink_to(MODEL)
    entries = leaderboard_entries(None, folder)
    assert {"sparse-n10", "my_model.v2+ft"} <= {e.name for e in entries}


def test_free_text_in_the_markdown_is_escaped_and_the_committed_board_is_unchanged():
    from baselines.report.leaderboard_markdown import _md_code, _md_text, markdown

    assert _md_text("a | b\n**c** <x> `d` [e]") == r"a \| b \*\*c\*\* \<x\> \`d\` \[e\]"
    assert _md_code("plain") == "`plain`"
    assert _md_code("x ``y`` z\nw") == "``` x ``y`` z w ```"
    folder = MODELS_DIR.parents[1] / "baselines/results/leaderboard"
    result = json.loads((folder / "leaderboard.json").read_text())
    assert markdown(result, result["command"]) == (folder / "LEADERBOARD.md").read_text()
    # A command line, a model's path and its recorded setting cannot break out of their spans.
    model = next(p for p in result["policies"] if p["kind"] == "model")
    model["path"] = "x`|\n# heading"
    model["trained"]["topology"] = "sparse | **1** |"
    text = markdown(result, "swarm-env leaderboard --out `x`\n| a | b |")
    assert "\n# heading" not in text and "\n| a | b |" not in text
    assert "`` x`| # heading ``" in text and "`sparse | **1** |` starts" in text


# ---------------------------------------------------------------------------------------------
# the best baseline of a cell, and the gap rule


def _row(differences: dict, kinds: dict | None = None) -> list:
    """A constructed cell: ``(entry, cell)`` per policy, ``differences`` its paired differences
    to random (None: an n/a cell); ``kinds`` names the models."""
    from baselines.experiments.leaderboard_entries import Entry
    from baselines.policies import make_policy

    row = []
    for name, diff in differences.items():
        kind = (kinds or {}).get(name, "baseline")
        policy = make_policy("stay" if kind == "model" else name)
        cell = {"status": "n/a"} if diff is None else {"status": "ok", "median_difference": diff}
        row.append((Entry(name, policy, kind), cell))
    return row


def test_the_best_baseline_is_the_best_hand_written_rule_of_the_cell():
    """Among the policies, ``best`` may be a model; the best baseline is the best non-privileged
    baseline by the same rule: never a model, never the privileged centroid."""
    from baselines.experiments.leaderboard import best_policies

    diffs = {"random": 0.0, "tumble": 0.1, "probe": 0.2, "centroid": 0.5, "m": 0.3, "m12": None}
    row = _row(diffs, {"m": "model", "m12": "model"})
    assert best_policies(row) == ["m"]
    assert best_policies(row, baselines_only=True) == ["probe"]
    # A model that is n/a in the cell (None) takes no part; ties keep the policies' order.
    row = _row({"random": 0.0, "tumble": 0.2, "probe": 0.2, "m": None}, {"m": "model"})
    assert best_policies(row) == best_policies(row, baselines_only=True) == ["tumble", "probe"]
    # When no baseline beats random, random is the best baseline (at 0).
    row = _row({"random": 0.0, "stay": -0.1, "centroid": 0.4, "m": 0.1}, {"m": "model"})
    assert best_policies(row, baselines_only=True) == ["random"]


def test_every_cell_is_paired_with_its_best_baseline(board):
    """The leaderboard's best baseline of each cell is the best non-privileged baseline of its
    cells, the same in every row of the cell; only it has difference 0 [0, 0] to itself."""
    from baselines.experiments.leaderboard import best_policies
    from baselines.experiments.leaderboard_entries import leaderboard_entries

    entries = {e.name: e for e in leaderboard_entries(["tumble", "sparse-n10"], MODELS_DIR)}
    for n in SIZES:
        for g in GROUPS:
            row = [(entries[p], cell(board, n, g, p)) for p in board["options"]["policies"]]
            name = board["best_baseline"][str(n)][g]
            assert name == best_policies(row, baselines_only=True)[0]
            assert entries[name].kind == "baseline" and not entries[name].privileged
            assert all(c["best_baseline"] == name for _, c in row)
            mine = cell(board, n, g, name)
            assert mine["baseline_difference"] == 0.0
            assert mine["baseline_difference_ci95"] == [0.0, 0.0]
    # The tiny grid has a cell whose best baseline is not random (so the next test can fail).
    assert board["best_baseline"]["12"]["sparse"] == "tumble"


def test_the_difference_to_the_best_baseline_is_the_shared_paired_comparison(board):
    """Every ok cell's difference to the best baseline is ``paired_comparison`` of the same runs
    (the policies' final diameters on the same starts, from the topology study), as its
    difference to random is: the same function and bootstrap."""
    import numpy as np

    from baselines.experiments.evaluate import paired_comparison
    from baselines.experiments.study import run_topology_study
    from baselines.policies import make_policy

    policies = {p: make_policy(p) for p in ("random", "centroid", "tumble")}
    policies["sparse-n10"] = load_policy(str(MODEL))
    checked = 0
    for n in SIZES:
        config = StudyConfig(
            n_agents=n, runs=RUNS, rounds=ROUNDS, groups=GROUPS, seed=LEADERBOARD_SEED
        )
        final = {
            name: run_topology_study(config, progress=False, policy=policy)["per_run"]
            for name, policy in policies.items()
            if cell(board, n, GROUPS[0], name)["status"] == "ok"
        }
        for g in GROUPS:
            runs = {
                k: {"final_diameter": np.asarray(v[g]["final_diameter"])} for k, v in final.items()
            }
            baseline = board["best_baseline"][str(n)][g]
            for name, values in runs.items():
                mine = cell(board, n, g, name)
                to_random = paired_comparison(values, runs["random"])
                assert mine["median_difference"] == to_random["median_difference"]  # same runs
                paired = paired_comparison(values, runs[baseline])
                assert mine["baseline_difference"] == paired["median_difference"]
                assert mine["baseline_difference_ci95"] == paired["ci95"]
                checked += 1
    assert checked == 2 * 4 + 2 * 3
    random = cell(board, 12, "sparse", "random")  # paired with tumble, not with itself
    assert random["baseline_difference"] != random["median_difference"]


def test_the_gap_is_resolved_only_above_the_tolerance():
    """No gap: equal medians (the interval straddles 0), or a gap whose interval lies above 0
    but below 0.001 V (``complete`` starts end within the band's bits of V); a gap: 0.3 V."""
    import numpy as np

    from baselines.experiments.leaderboard import GAP_TOLERANCE, gap_resolved

    rng = np.random.default_rng(5)
    random = 3.0 + rng.normal(0.0, 0.2, 40)
    assert not gap_resolved(random, random + rng.normal(0.0, 0.2, 40))
    assert not gap_resolved(random, random + 1e-7 * (1.0 + rng.random(40)))
    assert not gap_resolved(random, random + 0.5 * GAP_TOLERANCE)
    assert gap_resolved(random, random + 0.3 + rng.normal(0.0, 0.05, 40))
    assert gap_resolved(random, random + 2 * GAP_TOLERANCE)


def test_a_cell_without_a_gap_has_no_gap_closed_and_says_n_a():
    """On ``complete`` starts random and centroid end at the same diameter (to 1e-7 V): every
    policy's gap closed is None and reads ``n/a (no gap)``; on ``sparse`` starts it is a number
    (0 for random, 100% for centroid). The rule is the centroid row's interval."""
    from baselines.experiments.leaderboard import GAP_TOLERANCE
    from baselines.report.leaderboard_markdown import best_table, markdown

    entries = leaderboard_entries(["stay"], MODELS_DIR)
    config = LeaderboardConfig(sizes=(10,), groups=("complete", "sparse"), runs=8, rounds=40)
    result = run_leaderboard(entries, config, workers=1, progress=False)
    for g, gap in (("complete", False), ("sparse", True)):
        centroid = cell(result, 10, g, "centroid")
        assert (centroid["difference_ci95"][0] >= GAP_TOLERANCE) is gap
        for p in ("random", "centroid", "stay"):
            c = cell(result, 10, g, p)
            assert (c["gap_closed"] is not None) is gap
            assert (c["gap_closed_ci95"] != [None, None]) is gap
    assert cell(result, 10, "complete", "centroid")["difference_ci95"][0] > 0  # yet no gap
    assert cell(result, 10, "sparse", "centroid")["gap_closed"] == 1.0
    text = markdown(result)
    rows = [line for line in text.splitlines() if line.startswith("| complete | ")]
    assert len(rows) == 3 and all(" | n/a (no gap) | " in r for r in rows)
    rows = [line for line in text.splitlines() if line.startswith("| sparse | ")]
    assert len(rows) == 3 and not any("n/a" in r for r in rows)
    assert " | 100% [100%, 100%] | " in rows[1]
    (line,) = best_table(result)[1]
    assert line[1].endswith("(no gap)") and line[2].endswith("%)")


def test_the_markdown_marks_a_learned_policy_that_beats_the_best_baseline(board):
    """``; beats B: M`` in the headline where a model's interval of the paired difference to
    the best baseline lies above 0, and nowhere else: not for a baseline, not for an interval
    that reaches 0; the tables show the difference beside the one to random."""
    import copy

    from baselines.report.leaderboard_markdown import beats_baseline, best_table, markdown

    result = copy.deepcopy(board)
    marks = [c for row in best_table(result)[1] for c in row[1:] if "; beats " in c]
    above = [
        c
        for c in result["cells"]
        if c["policy"] == "sparse-n10"
        and c["status"] == "ok"
        and c["baseline_difference_ci95"][0] > 0
    ]
    assert len(marks) == len(above)  # as computed (one cell of the tiny grid: N = 10 path)
    for c in result["cells"]:
        if c["status"] == "ok":
            c["baseline_difference_ci95"] = [-0.01, 0.02]
    assert not any("; beats " in c for row in best_table(result)[1] for c in row)
    cell(result, 12, "sparse", "tumble")["baseline_difference_ci95"] = [0.01, 0.02]  # a baseline
    cell(result, 10, "sparse", "sparse-n10")["baseline_difference_ci95"] = [0.0, 0.02]  # reaches 0
    assert not any("; beats " in c for row in best_table(result)[1] for c in row)
    cell(result, 10, "path", "sparse-n10")["baseline_difference_ci95"] = [0.01, 0.02]
    head, rows = best_table(result)
    shown = {(r[0], g): c for r in rows for g, c in zip(head[1:], r[1:], strict=True)}
    baseline = result["best_baseline"]["10"]["path"]
    assert shown[("10", "path")].endswith(f"; beats {baseline}: sparse-n10")
    assert sum("; beats " in c for c in shown.values()) == 1
    policies = {p["name"]: p for p in result["policies"]}
    cells = {c["policy"]: c for c in result["cells"] if (c["n_agents"], c["group"]) == (10, "path")}
    assert beats_baseline(cells, policies) == ["sparse-n10"]
    text = markdown(result)
    assert (
        "| paired difference to random [95% CI] | gap closed [95% CI] | paired difference to "
        "the best baseline [95% CI] | absorbed |"
    ) in text
    (row,) = [line for line in text.splitlines() if line.startswith("| path | **sparse-n10** |")]
    mine = cell(result, 10, "path", "sparse-n10")["baseline_difference"]
    assert f" | {mine:+.3f} [+0.010, +0.020] | " in row
    (tumble,) = [line for line in text.splitlines() if line.startswith("| sparse | **tumble** |")]
    assert "| best baseline |" in tumble  # N = 12 sparse: tumble is its own best baseline


def test_the_csv_has_the_best_baseline_columns(board):
    from baselines.experiments.leaderboard import CSV_FIELDS, csv_rows

    rows = [dict(zip(CSV_FIELDS, r, strict=True)) for r in csv_rows(board)]
    assert len(rows) == len(board["cells"])
    for r, c in zip(rows, board["cells"], strict=True):
        assert r["best_baseline"] == board["best_baseline"][str(c["n_agents"])][c["group"]]
        if c["status"] == "ok":
            assert r["baseline_difference"] == c["baseline_difference"]
            assert [r["baseline_difference_lo"], r["baseline_difference_hi"]] == c[
                "baseline_difference_ci95"
            ]
        else:
            assert r["baseline_difference"] == r["baseline_difference_lo"] == ""
