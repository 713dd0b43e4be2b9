"""The site in docs/ builds with warnings as errors (broken links, unknown references and
docstrings that do not parse fail it), and its command-line page lists every subcommand and
every option of the live parser, no more and no fewer. Needs the docs extra: .ci/run installs it
and then runs ``python -m pytest -q tests/docs``."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("sphinx", reason="the docs extra is not installed")
pytest.importorskip("sphinxarg", reason="the docs extra is not installed")
pytest.importorskip("myst_parser", reason="the docs extra is not installed")
pytest.importorskip("furo", reason="the docs extra is not installed")

from swarm_env.run.cli import build_parser  # noqa: E402

DOCS = Path(__file__).resolve().parents[2] / "docs"


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    """One fresh build (its own doctree cache, so every page is read and every warning seen)."""
    out = tmp_path_factory.mktemp("site")
    command = [
        sys.executable,
        "-m",
        "sphinx",
        "-W",
        "--keep-going",
        "-n",
        "-q",
        "-b",
        "html",
        "-d",
        str(out / "doctrees"),
        str(DOCS),
        str(out / "html"),
    ]
    return subprocess.run(command, capture_output=True, text=True), out / "html"


@pytest.mark.slow
def test_the_site_builds_with_warnings_as_errors(site):
    build, html = site
    assert build.returncode == 0, build.stderr[-4000:]
    assert build.stderr == ""
    for page in DOCS.glob("*.md"):
        assert (html / page.with_suffix(".html").name).is_file(), page.name
    assert (html / "api" / "swarm_env.sim.core.html").is_file()
    assert (html / "api" / "training.rllib.train.html").is_file()


def subcommands() -> dict:
    action = next(a for a in build_parser()._actions if a.dest == "command")
    return action.choices


def listed(action) -> set[str]:
    """What the page shows for an argument: its option strings, or a positional's name."""
    return set(action.option_strings) or {action.metavar or action.dest}


@pytest.mark.slow
def test_the_command_line_page_lists_every_subcommand_and_option(site):
    build, html = site
    assert build.returncode == 0, build.stderr[-4000:]
    page = (html / "cli.html").read_text()
    starts = {name: page.find(f'<section id="swarm-env-{name}">') for name in subcommands()}
    assert all(start >= 0 for start in starts.values()), [n for n, s in starts.items() if s < 0]
    bounds = sorted(starts.values()) + [len(page)]
    for name, parser in subcommands().items():
        start = starts[name]
        section = page[start : bounds[bounds.index(start) + 1]]
        assert f"usage: swarm-env {name} " in re.sub(r"<[^>]+>", "", section), name
        shown = set(re.findall(r"<dt><kbd>(.*?)</kbd>", section))
        shown = {option for kbd in shown for option in re.split(r"</kbd>, <kbd>", kbd)}
        expected = set().union(*(listed(a) for a in parser._actions if a.dest != "help"))
        assert shown == expected, name
