"""The code of the README and of the pages in docs/ runs: every ```python block, every example a
page includes, and every `swarm-env` command line of a ```bash block parses with the live parser."""

import contextlib
import io
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from swarm_env.run.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```([^\n]*)\n(.*?)^```", re.S | re.M)

# What a fence may be: code that a test below runs or parses, a configuration sample, or a
# directive of the site. Any other (```py, ```Python...) would slip past these tests.
FENCES = {"python", "bash", "toml", "", "{argparse}", "{include}", "{literalinclude}", "{toctree}"}
FENCES |= {"{eval-rst}"}

# Pages whose blocks take long (training); their test is marked slow.
SLOW_PAGES = {"training-sb3.md"}

# What a page's blocks must have computed, beyond running.
CHECKS = {
    "README.md": lambda ns: ns["infos"]["agent_0"]["edges_lost"] == 0,
    "core.md": lambda ns: (
        ns["out"].positions.shape == (1000, 10, 2) and (ns["out"].edges_lost == 0).all()
    ),
    "environment.md": lambda ns: (
        ns["infos"]["agent_0"]["edges_lost"] == 0 and ns["critic_input"].shape == (20,)
    ),
    "experiments.md": lambda ns: ns["infos"]["agent_0"]["edges_lost"] == 0,
    "model-options.md": lambda ns: not ns["env"].options.shield,
    "training-sb3.md": lambda ns: len(ns["returns"]) == 16,
    "vector-env.md": lambda ns: ns["obs"].shape[:2] == (4, 10),
}

# The examples that pages include, with arguments small enough for a test.
EXAMPLE_ARGS = {"ppo_vec_env.py": ["--timesteps", "2048"]}
# What each says it wrote (in its working folder) and a word of what it prints.
EXAMPLE_WRITES = {"ppo_vec_env.py": ("runs/ppo_vec_env/model.zip", "mean return")}


def fences(page: Path) -> list[tuple[str, str]]:
    """``(language, body)`` of each fenced block; a directive's argument (```{include} FILE) is
    the first line of its body."""
    out = []
    for info, body in FENCE.findall(page.read_text()):
        lang, _, argument = info.strip().partition(" ")
        out.append((lang, f"{argument}\n{body}" if argument else body))
    return out


def python_blocks(page: Path) -> list[str]:
    return [code for lang, code in fences(page) if lang == "python"]


def pages_with_code() -> list:
    return [
        pytest.param(page, id=page.name, marks=[pytest.mark.slow] * (page.name in SLOW_PAGES))
        for page in PAGES
        if python_blocks(page)
    ]


def test_every_fence_is_one_the_tests_know():
    for page in PAGES:
        for lang, _ in fences(page):
            assert lang in FENCES, f"{page.name}: a ```{lang} block"


def test_every_page_with_a_check_has_code():
    names = {page.name for page in PAGES if python_blocks(page)}
    assert set(CHECKS) <= names, set(CHECKS) - names


CONTINUED = "# continues the block above"
"""The first line of a block that a reader runs after the one before it, in the same session;
every other block runs alone, pasted into a fresh interpreter."""


@pytest.mark.parametrize("page", pages_with_code())
def test_the_python_blocks_of_a_page_run(page, tmp_path, monkeypatch):
    """Each block of a page runs alone, in a namespace of its own (a block that starts with
    ``CONTINUED`` in the one before it), in an empty folder (a block may write files there:
    runs/best); the page's check reads what its blocks defined."""
    monkeypatch.chdir(tmp_path)
    defined: dict = {}
    namespace: dict = {}
    for k, block in enumerate(python_blocks(page)):
        if not block.startswith(CONTINUED):
            namespace = {"__name__": "__docs__"}
        exec(compile(block, f"{page.name}, block {k + 1}", "exec"), namespace)  # noqa: S102
        defined.update(namespace)
    if page.name in CHECKS:
        assert CHECKS[page.name](defined)


def included_examples() -> set[str]:
    found = set()
    for page in PAGES:
        for lang, body in fences(page):
            if lang == "{literalinclude}":
                path = body.splitlines()[0].strip()
                assert path.startswith("../examples/"), path
                found.add(Path(path).name)
    return found


def test_every_included_example_has_test_arguments():
    assert included_examples() == set(EXAMPLE_ARGS)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXAMPLE_ARGS))
def test_an_included_example_runs(name, tmp_path):
    script = ROOT / "examples" / name
    proc = subprocess.run(
        [sys.executable, str(script), *EXAMPLE_ARGS[name]],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    written, said = EXAMPLE_WRITES[name]
    assert (tmp_path / written).is_file() and written in proc.stdout and said in proc.stdout


INLINE = re.compile(r"(?<!`)`([^`]+)`(?!`)")
PLACEHOLDER = re.compile(r"[A-Z][A-Z0-9_]*")
"""A token (or a part of one between ``/ = , :``) in capitals: ``N``, ``K``, ``DIR``, ``PATH``."""


def _optional_parts_removed(line: str) -> str:
    while re.search(r"\[[^\[\]]*\]", line):
        line = re.sub(r"\s*\[[^\[\]]*\]", "", line)
    return line


def command_lines(page: Path):
    """The `swarm-env` command lines of a page's bash blocks, with the block's shell variables
    (`E="..."`) expanded and optional parts (`[--set key=value ...]`) left out; then those of
    its inline code that give flags (`swarm-env evaluate --policy any-n ...`, over a line break
    too), which a reader pastes as well."""
    for lang, body in fences(page):
        if lang != "bash":
            continue
        variables = {}
        for line in body.splitlines():
            assignment = re.fullmatch(r"([A-Z]+)=(.*)", line.strip())
            if assignment:
                variables[assignment[1]] = " ".join(shlex.split(assignment[2]))
                continue
            for part in line.split("&&"):
                part = part.strip()
                if not part.startswith("swarm-env "):
                    continue
                for name, value in variables.items():
                    part = part.replace(f"${name}", value)
                yield _optional_parts_removed(part)
    for span in INLINE.findall(FENCE.sub("", page.read_text())):
        span = " ".join(span.split())
        if span.startswith("swarm-env ") and " -" in span:
            yield _optional_parts_removed(span)


def test_the_pages_show_every_subcommand():
    shown = {line.split()[1] for page in PAGES for line in command_lines(page)}
    subparsers = next(a for a in build_parser()._actions if a.dest == "command")
    assert shown == set(subparsers.choices)


def test_the_command_check_reads_inline_code_and_fails_what_would_fail():
    # The checker itself, on a page made for it: inline commands over a line break are read,
    # and a missing required argument or a placeholder fails.
    text = (
        "Run `swarm-env evaluate --policy any-n\n--out runs/a` or `swarm-env train` (a name);\n"
        "```bash\nswarm-env topology --out runs/b\n```\n"
    )
    page = Path(__file__).parent / "_inline_check.md"
    try:
        page.write_text(text)
        lines = list(command_lines(page))
    finally:
        page.unlink()
    assert lines == [
        "swarm-env topology --out runs/b",
        "swarm-env evaluate --policy any-n --out runs/a",
    ]
    assert _command_problem("swarm-env evaluate --policy any-n --out runs/a") is None
    assert "required: --out" in _command_problem("swarm-env evaluate --policy any-n")
    assert "placeholder" in _command_problem("swarm-env topology --n-agents N --out runs/x")
    assert "placeholder" in _command_problem("swarm-env evaluate --policy DIR/model.zip --out x")
    assert _command_problem("swarm-env topology --help") is None


def _command_problem(line: str) -> str | None:
    """Why ``line`` would not run as written (None when it parses with the live parser)."""
    argv = shlex.split(line, comments=True)[1:]
    for token in argv:
        parts = [p for p in re.split(r"[/=,:]", token) if p]
        if any(PLACEHOLDER.fullmatch(p) for p in parts):
            return f"{token!r} is a placeholder"
    parser = build_parser()
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            parser.parse_args(argv)
    except SystemExit as stop:
        if stop.code == 0:  # --help
            return None
        return (err.getvalue().strip().splitlines() or ["exit status 2"])[-1]
    return None


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_every_command_of_a_page_parses(page):
    problems = [f"{line}: {why}" for line in command_lines(page) if (why := _command_problem(line))]
    assert not problems, f"{page.name}:\n" + "\n".join(problems)
