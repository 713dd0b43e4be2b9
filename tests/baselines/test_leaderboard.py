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
