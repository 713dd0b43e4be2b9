"""The topology study runner and the command line."""

import csv
import json

import matplotlib.pyplot as plt
import numpy as np
import pytest

import swarm_env as se
from baselines.experiments.study import CHUNK_RUNS, RUN_FIELDS, run_topology_study
from baselines.experiments.study_config import StudyConfig, group_seed_offset
from swarm_env.run.cli import main
from swarm_env.sim.metrics import edge_density, normalized_diameter
from swarm_env.task.topologies import get_topology, initial_positions

STAT = {"median", "q25", "q75", "p05", "p95"}
GROUP_KEYS = {
    "runs",
    "final_diameter",
    "tree_stretch",
    "edges_lost",
    "connectivity_lost_runs",
    "edges_gained",
    "boundary_edges",
}


@pytest.fixture(scope="module")
def small_study():
    cfg = StudyConfig(n_agents=8, runs=60, rounds=400, seed=11, visibility=50.0)
    return cfg, run_topology_study(cfg, workers=1, progress=False)


def test_contract_and_guarantees(small_study):
    cfg, result = small_study
    assert {"n_agents", "runs", "rounds", "seed", "seconds", "groups"} <= set(result)
    assert list(result["groups"]) == list(cfg.groups)
    for name, group in result["groups"].items():
        assert GROUP_KEYS <= set(group), name
        for key in ("final_diameter", "tree_stretch", "boundary_edges"):
            assert set(group[key]) == STAT
            s = group[key]
            assert s["p05"] <= s["q25"] <= s["median"] <= s["q75"] <= s["p95"]
        assert group["runs"] == 60
        assert group["edges_lost"] == 0 and group["connectivity_lost_runs"] == 0
        runs = result["per_run"][name]
        assert len(runs["final_diameter"]) == 60
        # V times the initial hop diameter bounds the final diameter.
        assert (np.array(runs["final_diameter"]) <= np.array(runs["hop_diameter"])).all()
    assert result["groups"]["complete"]["final_diameter"]["p95"] <= 1.0
    assert max(result["per_run"]["complete"]["final_diameter"]) <= 1.0
    json.dumps(result)  # serialisable


@pytest.mark.slow
def test_workers_do_not_change_results(small_study):
    cfg, result = small_study
    two = run_topology_study(cfg, workers=2, progress=False)
    assert two["groups"] == result["groups"]
    assert two["per_run"] == result["per_run"]
    assert two["series"] == result["series"]


def test_skipping_frozen_swarms_changes_nothing():
    """One chunk re-simulated with plain core.step for every round, no skipping, same streams."""
    cfg = StudyConfig(n_agents=6, runs=CHUNK_RUNS, rounds=600, groups=["dense"], seed=5)
    fast = run_topology_study(cfg, workers=1, progress=False)["per_run"]["dense"]
    assert 0 < np.mean(np.array(fast["absorbed_round"]) > 0)  # some froze before the end
    seq = np.random.SeedSequence(cfg.seed + group_seed_offset("dense"), spawn_key=(6, 0))
    init_seq, move_seq = seq.spawn(2)
    pos = initial_positions("dense", np.random.default_rng(init_seq), CHUNK_RUNS, 6, 2, 50.0)
    rng = np.random.default_rng(move_seq)
    for _ in range(cfg.rounds):
        pos = se.step(pos, se.random_directions(rng, CHUNK_RUNS, 6, 2), 50.0).positions
    assert np.array_equal(normalized_diameter(pos, 50.0), np.array(fast["final_diameter"]))


def test_config_rejects_bad_input():
    with pytest.raises(ValueError, match="unknown group 'ring'"):
        StudyConfig(groups=["ring"])
    with pytest.raises(ValueError, match="runs must be an integer >= 1"):
        StudyConfig(runs=0)
    with pytest.raises(ValueError, match="needs n_agents >= 6"):
        StudyConfig(n_agents=4, groups=["sparse"])
    with pytest.raises(ValueError, match="sampling must be one of disk, square, got 'circle'"):
        StudyConfig(sampling="circle")
    with pytest.raises(ValueError, match=r"'sparse' \(square sampling\) needs n_agents >= 6"):
        StudyConfig(n_agents=4, groups=["sparse"], sampling="square")


def _first_chunk_starts(cfg: StudyConfig, group: str) -> np.ndarray:
    """Chunk 0's starts rebuilt from its seed stream with the class sampled as ``cfg`` says."""
    seq = np.random.SeedSequence(cfg.seed + group_seed_offset(group), spawn_key=(cfg.n_agents, 0))
    init_seq, _ = seq.spawn(2)
    topo = get_topology(group, cfg.sampling)
    return topo.sample(
        np.random.default_rng(init_seq),
        min(cfg.runs, CHUNK_RUNS),
        cfg.n_agents,
        cfg.dim,
        cfg.visibility,
    )


@pytest.mark.slow
def test_square_sampling_reaches_the_starts(small_study):
    """A square study starts from the square classes' draws (on the same seed streams as the
    disk study, so the starts differ only by the sampling) and records its sampling."""
    disk_cfg, disk = small_study
    cfg = StudyConfig(
        n_agents=8,
        runs=60,
        rounds=400,
        seed=11,
        visibility=50.0,
        groups=("dense", "sparse", "path"),
        sampling="square",
    )
    square = run_topology_study(cfg, workers=1, progress=False)
    assert disk["sampling"] == "disk" and square["sampling"] == "square"
    for group in cfg.groups:
        starts = _first_chunk_starts(cfg, group)
        got = square["per_run"][group]
        assert np.array_equal(got["initial_density"][:CHUNK_RUNS], edge_density(starts, 50.0))
        assert np.array_equal(
            got["initial_diameter"][:CHUNK_RUNS], normalized_diameter(starts, 50.0)
        )
        assert square["groups"][group]["edges_lost"] == 0
    assert square["per_run"]["path"] == disk["per_run"]["path"]  # a path draws nothing
    for group in ("dense", "sparse"):
        densities = [r["per_run"][group]["initial_density"] for r in (square, disk)]
        assert densities[0] != densities[1]


@pytest.mark.slow
def test_cli_topology_writes_contract(tmp_path, capsys):
    rc = main(
        [
            "topology",
            "--n-agents",
            "6",
            "--runs",
            "10",
            "--rounds",
            "50",
            "--groups",
            "complete,path",
            "--seed",
            "3",
            "--out",
            str(tmp_path),
            "--no-progress",
            "--workers",
            "1",
        ]
    )
    assert rc == 0
    data = json.loads((tmp_path / "topology.json").read_text())
    assert data["n_agents"] == 6 and data["runs"] == 10 and data["rounds"] == 50
    assert set(data["groups"]) == {"complete", "path"}
    with open(tmp_path / "topology_runs.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 20 and set(rows[0]) == {"group", "run", *RUN_FIELDS}
    with open(tmp_path / "topology_series.csv") as handle:
        series = list(csv.DictReader(handle))
    assert len(series) == 2 * 6  # rounds 0, 10, ..., 50 per group
    assert float(series[0]["diameter_median"]) == pytest.approx(
        data_median_initial(rows, "complete"), rel=1e-12
    )
    image = plt.imread(tmp_path / "final_diameter.png")
    assert image.ndim == 3 and min(image.shape[:2]) > 200 and image.std() > 0.05  # not blank
    out = capsys.readouterr().out
    assert "complete" in out and "path" in out and "diam/V" in out


@pytest.mark.slow
@pytest.mark.parametrize("command", ["topology", "evaluate"])
def test_cli_sampling_reaches_the_study(command, tmp_path, capsys):
    """``--sampling square`` on both commands: the study's starts are the square ones (the
    per-run initial densities of a direct square study), and the JSON and the manifest say so."""
    args = [
        command,
        "--n-agents",
        "8",
        "--runs",
        "6",
        "--rounds",
        "30",
        "--seed",
        "5",
        "--sampling",
        "square",
        "--out",
        str(tmp_path),
        "--no-progress",
        "--workers",
        "1",
    ]
    if command == "topology":
        args += ["--groups", "dense,sparse"]
    else:
        args += ["--policy", "stay", "--topology", "dense,sparse"]
    assert main(args) == 0
    data = json.loads((tmp_path / f"{command}.json").read_text())
    assert data["sampling"] == "square"
    assert json.loads((tmp_path / "manifest.json").read_text())["sampling"] == "square"
    direct = run_topology_study(
        StudyConfig(
            n_agents=8, runs=6, rounds=30, seed=5, groups=("dense", "sparse"), sampling="square"
        ),
        progress=False,
    )
    with open(tmp_path / f"{command}_runs.csv") as handle:
        rows = list(csv.DictReader(handle))
    for group in ("dense", "sparse"):
        written = [float(r["initial_density"]) for r in rows if r["group"] == group]
        assert written == pytest.approx(direct["per_run"][group]["initial_density"], abs=1e-15)
    assert "square sampling" in capsys.readouterr().out


def test_cli_bad_sampling_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["topology", "--sampling", "hexagon", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and "--sampling" in err
    assert not (tmp_path / "topology.json").exists()


def data_median_initial(rows, group):
    return float(np.median([float(r["initial_diameter"]) for r in rows if r["group"] == group]))


@pytest.mark.parametrize(
    "args, message",
    [
        (["topology", "--groups", "ring"], "unknown group 'ring'"),
        (["topology", "--n-agents", "4", "--groups", "sparse"], "needs n_agents >= 6"),
        (["topology", "--out", "/proc/nope/x"], "cannot write to output folder"),
    ],
)
def test_cli_bad_input_exits_nonzero_with_one_line(args, message, tmp_path, capsys):
    if "--out" not in args:
        args = args + ["--out", str(tmp_path)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "topology.json").exists()


@pytest.mark.parametrize("args", [["topology", "--runs", "0"], ["topology", "--rounds", "x"]])
def test_cli_rejects_non_positive_sizes(args, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(args + ["--out", str(tmp_path)])
    assert exc.value.code == 2


@pytest.mark.slow
def test_cli_bench_json_rows(tmp_path, capsys):
    """Smoke test of the bench's output format (its numbers are not asserted)."""
    target = tmp_path / "bench.json"
    assert main(["bench", "--seconds", "0.05", "--json", str(target)]) == 0
    rows = json.loads(target.read_text())
    keys = {"component", "n_agents", "batch", "workers", "agent_steps_per_s", "env_steps_per_s"}
    assert all(set(r) >= keys for r in rows)
    core = {(r["n_agents"], r["batch"]) for r in rows if r["component"] == "core"}
    assert core == {(10, 1000), (50, 100), (2, 100_000)}
    vec = {(r["n_agents"], r["batch"]) for r in rows if r["component"] == "vec_env"}
    assert vec == {(10, 1000), (50, 100)}  # the dev install has Stable-Baselines3
    assert all(r["agent_steps_per_s"] > 0 for r in rows)


def test_zero_band_needs_the_exact_check_and_it_holds():
    """With margin = lock = 0, float64 rounding would lose edges in the study; the
    exact check reverts those moves and no edge is lost."""
    from swarm_env.sim.band import ToleranceBand

    cfg = StudyConfig(
        runs=50, rounds=2000, groups=["dense", "path"], seed=1, band=ToleranceBand(0.0, 0.0)
    )
    result = run_topology_study(cfg, workers=1, progress=False)
    reverted = sum(g["reverted_moves"] for g in result["groups"].values())
    assert reverted > 0
    for g in result["groups"].values():
        assert g["edges_lost"] == 0 and g["connectivity_lost_runs"] == 0


def test_the_final_diameter_figure_draws_the_runs_medians(tmp_path, monkeypatch):
    """The figure is of the data: one box per group in order, each box's median line at the
    median of that group's runs (read back from the figure's artists before it is saved)."""
    import baselines.experiments.figures_topology as ft

    drawn = []
    monkeypatch.setattr(ft, "write_png", lambda path, fig: drawn.append(fig) or path)
    monkeypatch.setattr(ft.plt, "close", lambda fig: None)
    result = run_topology_study(
        StudyConfig(n_agents=6, runs=30, rounds=200, groups=("complete", "path", "dense"), seed=4),
        progress=False,
    )
    ft.plot_final_diameter(result, tmp_path / "f.png")
    ax = drawn[0].axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["complete", "path", "dense"]
    medians = sorted(
        (line.get_xdata().mean(), line.get_ydata()[0])
        for line in ax.lines
        # A box's median line spans the box (width 0.15); its caps only half of it.
        if len(set(line.get_ydata())) == 1 and np.ptp(line.get_xdata()) == pytest.approx(0.15)
    )
    assert len(medians) == 3
    for (_, y), group in zip(medians, ("complete", "path", "dense"), strict=True):
        assert y == pytest.approx(np.median(result["per_run"][group]["final_diameter"]))
