"""The two constraints files agree where they must: ``constraints-benchmarl.txt`` (the benchmarl
venv, which cannot take ``constraints.txt``'s torchrl 0.15) pins the same torch, and every pin
it holds for the benchmarl extra's packages is one the extra admits."""

from pathlib import Path

import pytest
from packaging.requirements import Requirement

tomllib = pytest.importorskip("tomllib", reason="Python 3.11's TOML reader")

ROOT = Path(__file__).resolve().parents[1]


def pins(name: str) -> dict[str, str]:
    out = {}
    for line in (ROOT / name).read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            package, _, version = line.partition("==")
            out[package.lower()] = version
    return out


def test_the_benchmarl_venv_pins_the_projects_torch():
    assert pins("constraints-benchmarl.txt")["torch"] == pins("constraints.txt")["torch"]


def test_the_benchmarl_pins_fall_in_the_extras_ranges():
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    pinned = pins("constraints-benchmarl.txt")
    checked = 0
    for text in extras["optional-dependencies"]["benchmarl"]:
        requirement = Requirement(text)
        if requirement.name in pinned:
            assert requirement.specifier.contains(pinned[requirement.name]), text
            checked += 1
    assert checked >= 3  # torch, torchrl, tensordict at least
    assert "benchmarl" in pinned  # installed with --no-deps after the extra
