"""examples/bench_vs_mpe.py runs, with or without mpe2 installed."""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "bench_vs_mpe.py"


def run(tmp_path, block_mpe2):
    out = tmp_path / "rows.json"
    prelude = "import sys; sys.modules['mpe2'] = None; " if block_mpe2 else "import sys; "
    argv = ["bench_vs_mpe", "--steps", "300", "--mpe-steps", "20", "--json", str(out)]
    code = (
        f"{prelude}import runpy; sys.argv = {argv!r}; "
        f"runpy.run_path({str(SCRIPT)!r}, run_name='__main__')"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    return proc, json.loads(out.read_text())


def test_without_mpe2_it_says_so_and_exits_0(tmp_path):
    proc, rows = run(tmp_path, block_mpe2=True)
    assert proc.returncode == 0, proc.stderr
    assert "mpe2 is not installed" in proc.stdout
    assert [r["component"] for r in rows] == ["parallel_env"]
    assert rows[0]["env_steps_per_s"] > 0 and rows[0]["n_agents"] == 10


def test_with_mpe2_it_prints_the_ratio(tmp_path):
    pytest.importorskip("mpe2")
    proc, rows = run(tmp_path, block_mpe2=False)
    assert proc.returncode == 0, proc.stderr
    assert "ratio swarm-env / mpe2" in proc.stdout
    assert [r["component"] for r in rows] == ["parallel_env", "mpe2.simple_spread_v3"]


def test_the_readme_environment_examples_run():
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme[readme.index("## The PettingZoo environment") :]
    end = section.find("\n## ", 1)  # up to the next top-level section, if any
    section = section if end < 0 else section[:end]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) >= 2
    namespace: dict = {}
    for block in blocks:
        exec(block, namespace)  # noqa: S102 - the README's own code
    assert namespace["infos"]["agent_0"]["edges_lost"] == 0
