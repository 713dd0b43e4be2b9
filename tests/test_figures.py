"""What the figures promise a reader: log axes labelled between the decades, a distinct colour
and marker per leaderboard policy, and factories whose signatures show the env's arguments."""

from __future__ import annotations

import inspect
import json
from pathlib import Path

import matplotlib.pyplot as plt

import swarm_env
from baselines.figures_leaderboard import _styles
from baselines.figures_topology import _log_axis
from swarm_env.envs.pettingzoo import RangeOnlyDispersion

ROOT = Path(__file__).resolve().parents[1]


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
