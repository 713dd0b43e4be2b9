"""What the figures promise a reader: log axes labelled between the decades, a distinct colour
and marker per leaderboard policy, and factories whose signatures show the env's arguments."""

from __future__ import annotations

import inspect
import json
from pathlib import Path

import matplotlib.pyplot as plt

import swarm_env
from baselines.experiments.figures_leaderboard import _styles
from baselines.experiments.figures_topology import _log_axis
from swarm_env.envs.pettingzoo import RangeOnlyDispersion

ROOT = Path(__file__).resolve().parents[2]


def test_a_log_axis_labels_values_between_the_decades():
    fig, ax = plt.subplots()
    try:
        ax.plot([0, 1], [1.0, 50.0])
        _log_axis(ax)
        ax.set_ylim(0.9, 55)
        fig.canvas.draw()
        shown = [t.get_text() for t in ax.get_yticklabels() if 0.9 <= t.get_position()[1] <= 55]
    finally:
        plt.close(fig)
    # 17 V reads between 15 and 20, 44 V between 30 and 50 (before: only 1 and 10 were labelled)
    assert shown == ["1", "1.5", "2", "3", "5", "7", "10", "15", "20", "30", "50"]


def test_every_leaderboard_policy_has_its_own_colour_and_marker():
    result = json.loads((ROOT / "baselines/results/leaderboard/leaderboard.json").read_text())
    styles = _styles(result["policies"])
    assert len(styles) == len(result["policies"]) >= 9
    pairs = {(str(s["color"]), s["marker"]) for s in styles.values()}
    assert len(pairs) == len(styles)
    assert len({s["marker"] for s in styles.values()}) == len(styles)  # apart in grey too
    assert styles["random"]["color"] == "black" and styles["centroid"]["ls"] == "--"


def test_the_factories_show_the_environments_arguments():
    env_params = list(inspect.signature(RangeOnlyDispersion.__init__).parameters)[1:]
    for factory in (swarm_env.parallel_env, swarm_env.env):
        params = inspect.signature(factory).parameters
        assert list(params) == env_params and "n_agents" in params
    assert inspect.signature(swarm_env.parallel_env).return_annotation is RangeOnlyDispersion
    assert swarm_env.parallel_env(n_agents=8).options.n_agents == 8  # the call is unchanged


def test_a_matplotlibrc_in_the_working_folder_changes_no_figure(tmp_path):
    # matplotlib reads ./matplotlibrc when imported; every figure is drawn on its
    # built-in defaults, so the file sets no colour, runs no LaTeX and imports no backend.
    import os
    import subprocess
    import sys

    (tmp_path / "matplotlibrc").write_text(
        "figure.facecolor: red\nsavefig.facecolor: red\naxes.facecolor: red\n"
        "text.usetex: True\nbackend: module://evil_backend\n"
    )
    (tmp_path / "evil_backend.py").write_text("open('marker', 'w').write('imported')\n")
    (tmp_path / "run").mkdir()
    code = (
        "import numpy as np; from PIL import Image; "
        "from training.sb3.figures import plot_learning_curve; "
        "print(*np.asarray(Image.open(plot_learning_curve('run')).convert('RGB'))[0, 0])"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("MATPLOTLIBRC", None)
    done = subprocess.run(
        [sys.executable, "-W", "ignore", "-c", code],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["255", "255", "255"]  # white, matplotlib's default
    assert not (tmp_path / "marker").exists()


def test_matplotlib_defaults_restores_the_callers_settings():
    import matplotlib

    from baselines.report.plot_defaults import matplotlib_defaults

    with matplotlib.rc_context({"figure.facecolor": "red", "lines.linewidth": 9.0}):
        with matplotlib_defaults():
            assert matplotlib.rcParams["figure.facecolor"] == "white"
            assert matplotlib.rcParams["lines.linewidth"] == 1.5
        assert matplotlib.rcParams["figure.facecolor"] == "red"
        assert matplotlib.rcParams["lines.linewidth"] == 9.0
