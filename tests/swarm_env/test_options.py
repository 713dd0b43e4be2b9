"""The options are declared once (``EnvOptions``): the signature, the docstring, the docs table,
the CLI flags and the training configs follow the declaration, and ``max_cycles`` is never
stale."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import re
from pathlib import Path

import numpy as np
import pytest

import swarm_env
from swarm_env.envs.batch import SwarmBatch
from swarm_env.envs.pettingzoo import RENDER_OPTIONS, RangeOnlyDispersion
from swarm_env.options import EnvOptions, Option

ROOT = Path(__file__).resolve().parents[2]
KEYWORDS = EnvOptions.keywords()
SMALL = {"n_agents": 6, "topology": "sparse", "max_cycles": 4}


def test_every_option_is_declared_with_its_help():
    for f in dataclasses.fields(EnvOptions):
        if f.init:
            spec = f.metadata.get("option")
            assert isinstance(spec, Option), f.name
            assert spec.help and not spec.help.endswith("."), f.name
    assert swarm_env.EnvOptions is EnvOptions


def test_the_signature_is_the_declaration():
    """``inspect.signature``/``help`` of the class and both factories show every option with
    its declared default, then the render options."""
    expected = [*KEYWORDS, *RENDER_OPTIONS]
    for target in (RangeOnlyDispersion, swarm_env.parallel_env, swarm_env.env):
        params = inspect.signature(target).parameters
        assert list(params) == expected, target
        for name in KEYWORDS:
            assert params[name].default == EnvOptions.default(name), (target, name)
            assert params[name].kind is inspect.Parameter.KEYWORD_ONLY
    assert "n_agents: 'int' = 10" in str(inspect.signature(swarm_env.parallel_env))


def test_the_docstring_lists_every_option_with_its_default():
    doc = RangeOnlyDispersion.__doc__
    arguments = doc[doc.index("## Arguments") :]
    for name in (*KEYWORDS, *RENDER_OPTIONS):
        assert re.search(rf"^- ``{name}`` \(", arguments, re.M), name
    assert f"- ``n_agents`` (10): {EnvOptions.help('n_agents')}." in arguments
    assert "an integer >= 2" in arguments and "one of 'sorted', 'histogram'" in arguments


def _docs_table(path: Path, header: str) -> list[tuple[str, str]]:
    lines = path.read_text().splitlines()
    start = lines.index(header) + 2
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        rows.append((cells[0], cells[1]))
    return rows


def test_the_docs_table_has_a_row_per_option_with_its_default():
    """docs/environment.md's table of arguments: every option, in declaration order, with the
    declared default (an option added without its row fails here)."""
    names, defaults = [], []
    rows = _docs_table(ROOT / "docs/environment.md", "| argument | default | meaning |")
    for name_cell, default_cell in rows:
        cell_names = re.findall(r"`([a-z_]+)`", name_cell)
        names += cell_names
        shown = re.findall(r"`([^`]*)`", default_cell)
        assert len(shown) == len(cell_names), name_cell
        defaults += shown
    assert names == [*KEYWORDS, *RENDER_OPTIONS]
    params = inspect.signature(RangeOnlyDispersion).parameters
    for name, shown in zip(names, defaults, strict=True):
        if name == "max_neighbors":
            assert EnvOptions.default(name) is None and shown == "n_agents - 1"
            continue
        assert ast.literal_eval(shown) == params[name].default, name


def test_the_model_options_page_names_options_and_their_flags():
    rows = _docs_table(
        ROOT / "docs/model-options.md",
        "| option (flag) | default | meaning (lengths in units of V) |",
    )
    for name_cell, _ in rows:
        name = re.match(r"`([a-z_]+)`", name_cell).group(1)
        assert name in KEYWORDS, name


def _option_flags():
    """Every flag of ``swarm-env`` whose destination is an environment option."""
    from swarm_env.run.cli import build_parser

    for action in build_parser()._actions:
        if isinstance(action, argparse._SubParsersAction):
            for command, parser in action.choices.items():
                for flag in parser._actions:
                    if flag.dest in KEYWORDS:
                        yield command, flag


# Experiment inputs named like an option but of another shape: swarm sizes (lists, or the study's
# own size), topology groups, and the bench's lists of backends and devices to compare; each has
# help of its own.
OWN_HELP = {"n_agents", "topology", ("activation", "activation"), ("bench", "backend")}
OWN_HELP |= {("bench", "device")}


def test_cli_flags_take_help_defaults_and_choices_from_the_declaration():
    seen = set()
    for command, flag in _option_flags():
        if flag.dest in OWN_HELP or (command, flag.dest) in OWN_HELP:
            continue
        seen.add(flag.dest)
        spec = EnvOptions.declaration(flag.dest)
        if isinstance(flag, argparse._StoreFalseAction):  # --no-shield turns a default off
            expected = f"turn {flag.dest} off (on by default): {spec.help}"
            assert flag.help == expected, (command, flag.option_strings)
        else:
            assert flag.help.startswith(spec.help + " ["), (command, flag.option_strings)
        assert flag.default == EnvOptions.default(flag.dest), (command, flag.dest)
        if flag.choices is not None:
            assert tuple(flag.choices) == tuple(spec.choices), (command, flag.dest)
    assert {"dim", "sampling", "band_margin", "range_noise", "shield", "max_step"} <= seen


def test_config_env_keys_are_the_declared_options():
    from training.policy.model_file import env_options

    known = env_options({})
    assert list(known) == list(KEYWORDS)
    assert all(known[name] == EnvOptions.default(name) for name in KEYWORDS)


@pytest.mark.parametrize("name", [n for n in KEYWORDS if EnvOptions.declaration(n).low is not None])
def test_integer_bounds_come_from_the_declaration(name):
    low = EnvOptions.declaration(name).low
    with pytest.raises(ValueError, match=rf"^{name} must be an integer >= {low}, got {low - 1}$"):
        EnvOptions(**{name: low - 1})


@pytest.mark.parametrize("name", ["obs_mode", "action_type", "reward", "noise_model"])
def test_choices_come_from_the_declaration(name):
    choices = ", ".join(map(repr, EnvOptions.declaration(name).choices))
    # A component option also names the base class an instance may have.
    with pytest.raises(
        ValueError, match=re.escape(f"{name} must be one of {choices}") + ".*got 'x'$"
    ):
        EnvOptions(**{name: "x"})


def test_no_option_is_copied_onto_the_adapters():
    env = swarm_env.parallel_env(**SMALL)
    batch = SwarmBatch(2, **SMALL)
    for adapter in (env, batch):
        assert not set(vars(adapter)) & set(KEYWORDS), type(adapter)
        assert adapter.options is adapter.engine.options
    assert env.options.n_agents == batch.options.n_agents == 6


def _truncates_after(env, rounds):
    env.reset(seed=0)
    for k in range(rounds):
        _, _, _, truncs, _ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
        if k < rounds - 1:
            assert not any(truncs.values())
    assert all(truncs.values()) and not env.agents


def test_max_cycles_set_on_the_env_is_the_engines_option():
    env = swarm_env.parallel_env(**SMALL)
    env.max_cycles = 2
    assert env.max_cycles == env.options.max_cycles == env.engine.options.max_cycles == 2
    _truncates_after(env, 2)
    with pytest.raises(ValueError, match="max_cycles must be an integer >= 1, got 0"):
        env.max_cycles = 0
    assert env.options.max_cycles == 2
    assert env.options == EnvOptions.from_kwargs(**{**SMALL, "max_cycles": 2})


def test_max_cycles_set_on_the_batch_and_the_vec_env_is_the_engines_option():
    pytest.importorskip("stable_baselines3")
    from swarm_env.envs.sb3 import MixedSizeVecEnv, SwarmVecEnv

    batch = SwarmBatch(2, **SMALL)
    batch.max_cycles = 3
    assert batch.engine.options.max_cycles == batch.options.max_cycles == 3
    venv = SwarmVecEnv(2, **SMALL)
    venv.set_attr("max_cycles", 5)
    assert venv.batch.engine.options.max_cycles == 5
    assert venv.get_attr("max_cycles", [0]) == [5] and venv.get_attr("n_agents", [0]) == [6]
    with pytest.raises(ValueError, match="max_cycles must be an integer >= 1"):
        venv.set_attr("max_cycles", -1)
    with pytest.raises(ValueError, match="history is fixed"):
        venv.set_attr("history", 2)
    mixed = MixedSizeVecEnv([6, 8], num_swarms=1, max_neighbors=7, topology="sparse")
    mixed.set_attr("max_cycles", 9)
    assert [p.batch.engine.options.max_cycles for p in mixed.parts] == [9, 9]
