"""examples/bench_vs_mpe.py runs, with or without mpe2 installed (the code of the README and of
the pages in docs/ is run by tests/test_docs_examples.py)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "examples" / "bench_vs_mpe.py"


def fake_mpe2(*names: str) -> str:
    """A prelude that installs a stand-in ``mpe2`` (version 9.9) holding only ``names``."""
    spread = (
        "types.SimpleNamespace(parallel_env=lambda N, max_cycles: "
        "swarm_env.parallel_env(n_agents=N, max_cycles=max_cycles))"
    )
    return (
        "import sys, types, swarm_env; fake = types.ModuleType('mpe2'); fake.__version__ = '9.9'; "
        + "".join(f"fake.{name} = {spread}; " for name in names)
        + "sys.modules['mpe2'] = fake; "
    )


# No mpe2 module and no mpe2 distribution, even where mpe2 is really installed.
NO_MPE2 = """
import sys, importlib.metadata as md
sys.modules['mpe2'] = None
_version = md.version
def _no_mpe2(name):
    if name == 'mpe2':
        raise md.PackageNotFoundError(name)
    return _version(name)
md.version = _no_mpe2
"""

FAKE_MPE2 = fake_mpe2("simple_spread_v3")


def run(tmp_path, block_mpe2, fake_mpe2=False, prelude=None, extra=()):
    out = tmp_path / "rows.json"
    if prelude is None:
        prelude = NO_MPE2 if block_mpe2 else "import sys; "
        if fake_mpe2:
            prelude = FAKE_MPE2
    argv = ["bench_vs_mpe", "--steps", "300", "--mpe-steps", "20", "--json", str(out), *extra]
    code = (
        f"{prelude}import runpy; sys.argv = {argv!r}; "
        f"runpy.run_path({str(SCRIPT)!r}, run_name='__main__')"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    return proc, json.loads(out.read_text())


@pytest.mark.slow
def test_without_mpe2_it_says_so_and_exits_0(tmp_path):
    proc, rows = run(tmp_path, block_mpe2=True)
    assert proc.returncode == 0, proc.stderr
    assert "mpe2 is not installed" in proc.stdout
    assert [r["component"] for r in rows] == ["parallel_env"]
    assert rows[0]["env_steps_per_s"] > 0 and rows[0]["n_agents"] == 10


@pytest.mark.slow
def test_with_mpe2_it_prints_the_ratio(tmp_path):
    """mpe2 replaced by a stand-in module (it is an optional benchmark dependency that CI does not
    install): the script's comparison path times both and prints the ratio."""
    proc, rows = run(tmp_path, block_mpe2=False, fake_mpe2=True)
    assert proc.returncode == 0, proc.stderr
    assert "ratio swarm-env / mpe2" in proc.stdout
    assert [r["component"] for r in rows] == ["parallel_env", "mpe2.simple_spread_v3"]
    assert all(r["env_steps_per_s"] > 0 for r in rows)


@pytest.mark.slow
def test_mpe2_1_2_with_only_simple_spread_v4_is_timed_not_called_missing(tmp_path):
    """mpe2 1.2 ships simple_spread_v4 and no simple_spread_v3: v4 is timed and named."""
    proc, rows = run(tmp_path, False, prelude=fake_mpe2("simple_spread_v4"))
    assert proc.returncode == 0, proc.stderr
    assert "not installed" not in proc.stdout
    assert "mpe2 9.9: timing simple_spread_v4" in proc.stdout
    assert [r["component"] for r in rows] == ["parallel_env", "mpe2.simple_spread_v4"]


@pytest.mark.slow
def test_auto_prefers_v4_and_either_can_be_chosen(tmp_path):
    both = fake_mpe2("simple_spread_v3", "simple_spread_v4")
    _, rows = run(tmp_path, False, prelude=both)
    assert rows[1]["component"] == "mpe2.simple_spread_v4"
    _, rows = run(tmp_path, False, prelude=both, extra=("--mpe-env", "simple_spread_v3"))
    assert rows[1]["component"] == "mpe2.simple_spread_v3"


@pytest.mark.slow
def test_an_mpe2_without_either_module_is_not_reported_missing(tmp_path):
    proc, rows = run(tmp_path, False, prelude=fake_mpe2())
    assert proc.returncode == 0, proc.stderr
    assert "not installed" not in proc.stdout
    assert "mpe2 9.9 is installed, but simple_spread_v4" in proc.stdout
    assert "simple_spread_v3" in proc.stdout
    assert [r["component"] for r in rows] == ["parallel_env"]
