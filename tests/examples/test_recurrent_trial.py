"""Smoke test of examples/recurrent_trial.py (RecurrentPPO beside random and the shipped model):
it trains, evaluates all three on the same starts and writes its JSON. The numbers it reports
are measured by the full run (docs/any-size.md); here only that the pipeline holds together."""

import json
import subprocess
import sys

import pytest

pytest.importorskip("sb3_contrib")


@pytest.mark.slow
def test_the_recurrent_trial_runs_and_compares_on_the_same_starts(tmp_path):
    args = ["--steps", "1280", "--swarms", "4", "--runs", "3", "--out", str(tmp_path)]
    done = subprocess.run(
        [sys.executable, "examples/recurrent_trial.py", *args],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads((tmp_path / "recurrent_trial.json").read_text())
    assert result["steps"] == 1280 and result["runs"] == 3
    for name in ("recurrent_ppo", "sparse-n10"):
        lo, hi = result[name]["ci95"]
        assert lo <= result[name]["median_difference"] <= hi
        assert result[name]["median"] > 1.0  # a spread swarm of 10 (its start is about 1-3 V)
    assert (tmp_path / "recurrent_ppo.zip").is_file()
