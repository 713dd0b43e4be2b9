"""examples/probe_variants.py: runs end to end on a few short runs, and refuses the
leaderboard's seed."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

PATH = Path(__file__).parents[2] / "examples" / "probe_variants.py"


def _module():
    spec = importlib.util.spec_from_file_location("probe_variants", PATH)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_it_compares_the_variants_on_the_same_starts(tmp_path):
    module = _module()
    assert module.main(["--runs", "3", "--rounds", "15", "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "probe_variants.json").read_text())["rows"]
    assert set(rows) == {
        "random",
        "probe",
        "probe(probes=2)",
        "probe(probes=3)",
        "probe(away=2)",
        "probe-crowd",
    }
    assert "vs_probe" not in rows["probe"] and len(rows["probe(away=2)"]["vs_probe"]) == 3


def test_it_refuses_the_leaderboards_seed():
    from baselines.experiments.leaderboard import LEADERBOARD_SEED

    with pytest.raises(ValueError, match="held-out"):
        _module().compare(10, 2, 5, LEADERBOARD_SEED)
