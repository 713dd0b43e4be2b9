"""The layers point one way and no module imports itself back: read from the source's imports.

``swarm_env`` (the environment) imports nothing of ``baselines`` or ``training``; ``baselines``
(the paper's experiments and reference policies) nothing of ``training``; and the graph of
imports between the project's modules has no cycle. Every import counts, those inside functions
too (they are arrows all the same, only later). A module that only re-exports a moved one for
older code, with a DeprecationWarning, is listed in ``SHIMS`` with the one arrow it may have.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("swarm_env", "baselines", "training")
RANK = {"swarm_env": 0, "baselines": 1, "training": 2}
SHIMS = {
    # old path -> the module it forwards to (and may import, lazily)
    "baselines.study": "baselines.study",
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            found[module_name(path)] = path
    return found


MODULES = project_modules()


def imports_of(name: str, path: Path) -> set[str]:
    """The project modules ``name`` imports anywhere in its source."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    targets: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            for alias in node.names:  # a submodule by name, else an attribute of ``base``
                sub = f"{base}.{alias.name}"
                targets.add(sub if sub in MODULES else base)
    out = set()
    for target in targets:
        # ``import swarm_env.sim.core.x`` names the innermost project module it reaches.
        while target and target not in MODULES:
            target = target.rpartition(".")[0]
        if target and target != name:
            out.add(target)
    return out


GRAPH = {name: imports_of(name, path) for name, path in MODULES.items()}


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_point_down(name):
    rank = RANK[name.split(".")[0]]
    upward = sorted(
        target
        for target in GRAPH[name]
        if RANK[target.split(".")[0]] > rank and SHIMS.get(name) != target
    )
    assert not upward, f"{name} imports a higher layer: {upward}"


def test_no_import_cycles():
    # Depth-first search over the module graph; a back edge is a cycle.
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(GRAPH[node]):
            if state.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt) :] + [nxt])
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(GRAPH):
        if node not in state:
            visit(node)
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c) for c in cycles)


def test_the_graph_is_read_from_the_source():
    # The checker itself: known arrows are found, lazy ones included.
    assert "swarm_env.sim.core" in GRAPH["swarm_env.engine"]
    assert "swarm_env.engine" in GRAPH["swarm_env.envs.pettingzoo"]
    assert any(t.startswith("baselines") for t in GRAPH["training.train"])


def test_every_subcommand_comes_from_an_entry_point_of_its_own_layer():
    from importlib.metadata import entry_points

    found = {ep.name: ep.value.split(":")[0] for ep in entry_points(group="swarm_env.commands")}
    assert found == {
        "topology": "baselines.commands", "two-agent": "baselines.commands",
        "bellman": "baselines.commands", "evaluate": "baselines.commands",
        "leaderboard": "baselines.commands", "reproduce": "baselines.commands",
        "activation": "baselines.commands", "render": "baselines.commands",
        "train": "training.commands", "bench": "swarm_env.run.cli",
    }  # fmt: skip


@pytest.mark.slow
def test_without_the_train_extra_train_is_a_one_line_error_and_a_model_evaluates(tmp_path):
    # A fresh interpreter in which torch, SB3 and yaml cannot be imported (as after
    # `pip install swarm-env` alone): `train` says what to install; `evaluate --policy
    # model.zip` runs (its weights are read without torch: training.model_file.read_state_dict).
    import subprocess
    import sys

    code = (
        "import sys\n"
        "for name in ('torch', 'stable_baselines3', 'yaml'):\n"
        "    sys.modules[name] = None  # `import name` now fails as if it were not installed\n"
        "from swarm_env.run.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    args = ["train", "--config", "training/configs/ppo.yaml", "--out", str(tmp_path / "t")]
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "train extra" in lines[0], proc.stderr
    assert 'pip install "swarm-env[train]"' in lines[0]
    args = [
        "evaluate",
        "--policy",
        "training/models/sparse-n10/model.zip",
        "--runs",
        "2",
        "--rounds",
        "5",
        "--topology",
        "path",
        "--no-progress",
        "--out",
        str(tmp_path / "e"),
    ]
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "e" / "evaluate.json").is_file()
