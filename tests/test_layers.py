"""The house's floors: every import points to the same or a lower floor, and none closes a cycle.

Read from the source's imports: every import counts, those inside functions too (they are arrows
all the same, only later). The floors, lowest first (``FLOORS``):

0. ``swarm_env.checks``, ``swarm_env.memory``, ``swarm_env.install``, ``swarm_env.files``: helpers
   with no model in them
1. ``swarm_env.sim``: the model (shielded step, kernels, grid, band, dynamics, metrics, reference)
2. ``swarm_env.task``: the episode's components (actions, observations, rewards, topologies)
3. ``swarm_env.options``, ``swarm_env.engine``: the rules of an episode for ``B`` swarms
4. ``swarm_env.envs``: the adapters (PettingZoo, the numpy batch, SB3, rendering)
5. ``swarm_env.run``: what every experiment shares (results, workers, bench, the CLI shell)
6. ``swarm_env`` itself (``swarm_env/__init__.py``, the public names): nothing in the package
   imports from it, so it is the top of ``swarm_env``
7. ``baselines``: the paper's experiments and reference policies, with floors of its own inside
   (``BASELINES_FLOORS``):

   0. ``baselines.policies``, ``baselines.report``: the reference policies (their registry,
      loader and rollout); what the experiments print and draw alike (summaries, plot style,
      the leaderboard's Markdown)
   1. ``baselines.experiments``: the experiments and their figures
   2. ``baselines.commands``: the experiments' subcommands
   3. ``baselines`` itself (``baselines/__init__.py``)

8. ``training``: the SB3 and RLlib pipelines, with floors of its own inside (``TRAINING_FLOORS``):

   0. ``training.inputs``, ``training.features``, ``training.shipped``: what the networks read
      (numpy) and their extractors (torch); the shipped data
   1. ``training.policy``: what a trained policy is (model files, their reading and signing)
   2. ``training.sb3``: the Stable-Baselines3 pipeline (config, train, run logs, trackers)
   3. ``training.rllib``: the RLlib pipeline, which reuses the SB3 pipeline's rules and logs
   4. ``training.commands``, ``training.bench``: ``swarm-env train``, the training bench suite
   5. ``training`` itself (``training/__init__.py``)

Modules on one floor may import each other (the cycle test keeps that honest). A new module of
``swarm_env`` must be placed on a floor here, and the top of ``swarm_env`` holds at most eight
modules: the rest belongs in a subpackage.
"""

from __future__ import annotations

import ast
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("swarm_env", "baselines", "training")
FLOORS: tuple[tuple[str, ...], ...] = (
    ("swarm_env.checks", "swarm_env.memory", "swarm_env.install", "swarm_env.files"),
    ("swarm_env.sim",),
    ("swarm_env.task",),
    ("swarm_env.options", "swarm_env.engine"),
    ("swarm_env.envs",),
    ("swarm_env.run",),
    ("swarm_env",),
    ("baselines",),
    ("training",),
)
TRAINING_FLOORS: tuple[tuple[str, ...], ...] = (
    ("training.inputs", "training.features", "training.shipped"),
    ("training.policy",),
    ("training.sb3",),
    ("training.rllib",),
    ("training.commands", "training.bench"),
    ("training",),
)
BASELINES_FLOORS: tuple[tuple[str, ...], ...] = (
    ("baselines.policies", "baselines.report"),
    ("baselines.experiments",),
    ("baselines.commands",),
    ("baselines",),
)
INNER_FLOORS: dict[str, tuple[tuple[str, ...], ...]] = {
    "baselines": BASELINES_FLOORS,
    "training": TRAINING_FLOORS,
}
TOP_MODULES_AT_MOST = 8


def floor_of(
    module: str, floors: Iterable[Iterable[str]] = FLOORS, roots: tuple[str, ...] = ("swarm_env",)
) -> int | None:
    """The floor of ``module``: that of the longest listed name equal to it or a package above it
    (a name in ``roots`` names only the package root; its modules are listed one by one), else
    None."""
    best, best_len = None, -1
    for rank, names in enumerate(floors):
        for name in names:
            inside = module.startswith(name + ".") and name not in roots
            if (module == name or inside) and len(name) > best_len:
                best, best_len = rank, len(name)
    return best


def rank_of(module: str) -> tuple[int, int] | None:
    """``(floor, inner floor)`` of ``module``: the inner floor is its rank in ``INNER_FLOORS``
    inside ``baselines`` (``BASELINES_FLOORS``) or ``training`` (``TRAINING_FLOORS``; the
    package's name names only its root there), 0 elsewhere; None when either is unplaced."""
    floor = floor_of(module)
    if floor is None:
        return None
    package = module.partition(".")[0]
    if package not in INNER_FLOORS:
        return floor, 0
    inner = floor_of(module, INNER_FLOORS[package], roots=(package,))
    return None if inner is None else (floor, inner)


def upward_arrows(
    graph: Mapping[str, Iterable[str]], floor: Callable[[str], Any] = rank_of
) -> list[tuple[str, str]]:
    """Every import ``(importer, imported)`` of ``graph`` that runs up a floor."""
    return sorted(
        (name, target)
        for name, targets in graph.items()
        for target in targets
        if floor(target) > floor(name)
    )


def cycles(graph: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """The cycles a depth-first search of ``graph`` meets (a back edge closes one)."""
    state: dict[str, int] = {}
    stack: list[str] = []
    found = []

    def visit(node: str) -> None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                found.append(stack[stack.index(nxt) :] + [nxt])
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)
    return found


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


def test_every_module_has_a_floor():
    unplaced = sorted(name for name in MODULES if floor_of(name) is None)
    assert not unplaced, f"place these modules on a floor in FLOORS: {unplaced}"
    inner = sorted(name for name in MODULES if rank_of(name) is None)
    assert not inner, f"place these modules on a floor of INNER_FLOORS: {inner}"


@pytest.mark.parametrize("name", sorted(MODULES))
def test_imports_point_down(name):
    upward = [target for _, target in upward_arrows({name: GRAPH[name]})]
    assert not upward, f"{name} (floor {rank_of(name)}) imports a higher floor: {upward}"


def test_nothing_in_swarm_env_imports_the_package_root():
    # ``from swarm_env import checks`` names the module ``swarm_env.checks``; ``from swarm_env
    # import parallel_env`` names the root, whose names are for users (use the defining module).
    inside = sorted(n for n, t in GRAPH.items() if n.startswith("swarm_env.") and "swarm_env" in t)
    assert not inside, f"import from the defining module, not the package root: {inside}"


def test_at_most_eight_modules_at_the_top_of_swarm_env():
    top = sorted(p.name for p in (ROOT / "swarm_env").glob("*.py"))
    assert len(top) <= TOP_MODULES_AT_MOST, f"{len(top)} modules at the top of swarm_env: {top}"


def test_no_import_cycles():
    found = cycles(GRAPH)
    assert not found, "import cycles: " + "; ".join(" -> ".join(c) for c in found)


def test_the_graph_is_read_from_the_source():
    # The checker itself: known arrows are found, lazy ones included.
    assert "swarm_env.sim.core" in GRAPH["swarm_env.engine"]
    assert "swarm_env.engine" in GRAPH["swarm_env.envs.pettingzoo"]
    assert "swarm_env.envs.sb3" in GRAPH["swarm_env.run.bench"]  # inside a function
    assert any(t.startswith("baselines") for t in GRAPH["training.sb3.train"])
    assert "training.policy.model_file" in GRAPH["training.policy.actor"]


def test_the_floors_rank_as_listed():
    assert floor_of("swarm_env.checks") == 0
    assert floor_of("swarm_env.sim.kernels.shield") == 1
    assert floor_of("swarm_env.task.rewards") == 2
    assert floor_of("swarm_env.engine") == floor_of("swarm_env.options") == 3
    assert floor_of("swarm_env.envs.sb3.callbacks") == 4
    assert floor_of("swarm_env.run.cli") == 5
    assert floor_of("swarm_env") == 6
    assert floor_of("baselines.experiments.leaderboard") == 7
    assert floor_of("training.shipped") == 8
    assert floor_of("swarm_env.newmodule") is None  # a new top-level module must be placed


def test_the_floors_inside_training_rank_as_listed():
    assert rank_of("swarm_env.engine") == (3, 0)
    assert rank_of("training.features") == rank_of("training.shipped") == (8, 0)
    assert rank_of("training.policy.state_dict") == rank_of("training.policy") == (8, 1)
    assert rank_of("training.sb3.train") == (8, 2)
    assert rank_of("training.rllib.train") == (8, 3)
    assert rank_of("training.commands") == rank_of("training.bench") == (8, 4)
    assert rank_of("training") == (8, 5)
    assert rank_of("training.newmodule") is None  # a new top-level module must be placed
    assert rank_of("training.sb3.newmodule") == (8, 2)  # inside a subpackage: its floor


def test_the_floors_inside_baselines_rank_as_listed():
    assert rank_of("baselines.policies") == rank_of("baselines.policies.registry") == (7, 0)
    assert rank_of("baselines.report.leaderboard_markdown") == (7, 0)
    assert rank_of("baselines.experiments.study") == rank_of("baselines.experiments") == (7, 1)
    assert rank_of("baselines.commands.topology") == (7, 2)
    assert rank_of("baselines") == (7, 3)
    assert rank_of("baselines.newmodule") is None  # a new top-level module must be placed
    assert rank_of("baselines.experiments.newmodule") == (7, 1)  # inside a subpackage: its floor


def test_a_planted_upward_arrow_or_cycle_is_caught():
    # The checks themselves, on a graph with one arrow up each way and one cycle.
    planted = {
        "swarm_env.sim.core": {"swarm_env.sim.band", "swarm_env.engine"},  # sim -> engine: up
        "swarm_env.task.rewards": {"swarm_env.sim.metrics"},  # down: fine
        "swarm_env.envs.batch": {"swarm_env"},  # an adapter importing the package root: up
        "baselines.policies": {"swarm_env", "training.policy.model_policy"},  # one fine, one up
        "swarm_env.sim.band": set(),
        "training.policy.actor": {"training.features", "training.sb3.config"},  # policy -> sb3: up
    }
    assert upward_arrows(planted) == [
        ("baselines.policies", "training.policy.model_policy"),
        ("swarm_env.envs.batch", "swarm_env"),
        ("swarm_env.sim.core", "swarm_env.engine"),
        ("training.policy.actor", "training.sb3.config"),
    ]
    assert cycles(planted) == []
    planted["swarm_env.sim.band"] = {"swarm_env.sim.core"}  # same floor, but a cycle
    assert cycles(planted) == [["swarm_env.sim.band", "swarm_env.sim.core", "swarm_env.sim.band"]]


def test_a_planted_upward_arrow_inside_baselines_is_caught():
    # Policies and the report never import an experiment or a command; experiments no command.
    planted = {
        "baselines.policies.registry": {"baselines.policies.base", "baselines.experiments.study"},
        "baselines.report.outputs": {"swarm_env.run.cli", "baselines.commands.topology"},
        "baselines.experiments.leaderboard": {"baselines.report.leaderboard_markdown"},  # down
        "baselines.experiments.study": {"baselines.commands.shared"},
        "baselines.commands.evaluate": {"baselines.experiments.evaluate", "baselines.policies"},
    }
    assert upward_arrows(planted) == [
        ("baselines.experiments.study", "baselines.commands.shared"),
        ("baselines.policies.registry", "baselines.experiments.study"),
        ("baselines.report.outputs", "baselines.commands.topology"),
    ]


def test_every_subcommand_comes_from_an_entry_point_of_its_own_layer():
    from importlib.metadata import entry_points

    found = {ep.name: ep.value.split(":")[0] for ep in entry_points(group="swarm_env.commands")}
    assert found == {
        "topology": "baselines.commands.topology",
        "two-agent": "baselines.commands.two_agent",
        "bellman": "baselines.commands.two_agent",
        "evaluate": "baselines.commands.evaluate",
        "leaderboard": "baselines.commands.leaderboard",
        "reproduce": "baselines.commands.reproduce",
        "activation": "baselines.commands.activation",
        "render": "baselines.commands.render",
        "train": "training.commands",
        "bench": "swarm_env.run.bench_command",
    }


def test_the_bench_suites_come_from_the_training_layer():
    from importlib.metadata import entry_points

    found = {ep.name: ep.value for ep in entry_points(group="swarm_env.bench_suites")}
    assert found == {
        "train": "training.bench:run_training_bench",
        "policies": "training.bench:run_policy_bench",
    }


@pytest.mark.slow
def test_without_the_train_extra_train_is_a_one_line_error_and_a_model_evaluates(tmp_path):
    # A fresh interpreter in which torch, SB3 and yaml cannot be imported (as after
    # `pip install swarm-env` alone): `train` says what to install; `evaluate --policy
    # model.zip` runs (its weights are read without torch:
    # training.policy.state_dict.read_state_dict).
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
    args = ["bench", "--training", "--seconds", "0.1"]  # the training layer's suite: the same
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    assert proc.returncode == 2 and proc.stdout == "", proc.stderr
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
