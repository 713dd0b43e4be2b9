"""Sphinx configuration of the swarm-env documentation.

Build from the repository root, with the project installed with its ``train`` and ``docs`` extras
(the API reference imports every public module, torch's included)::

    sphinx-build -W --keep-going -n -b html docs docs/_build/html
"""

import re
from importlib.metadata import version as _version

project = "swarm-env"
author = "the swarm-env authors"
release = _version("swarm-env")
copyright = "the swarm-env authors, MIT licence"

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinxarg.ext",
]

source_suffix = {".md": "markdown", ".rst": "restructuredtext"}
exclude_patterns = ["_build"]
templates_path = ["_templates"]

# Markdown: `page.md#a-heading` links resolve to the heading, as they do on GitHub.
myst_heading_anchors = 3

# The API reference: one page per public module, generated at build time from the docstrings.
autosummary_generate = True
autodoc_member_order = "bysource"
autodoc_default_options = {"show-inheritance": True}
# The RLlib backend imports Ray, which has a venv of its own (docs/training-rllib.md); the TorchRL
# env imports TorchRL and TensorDict (the recipes extra).
autodoc_mock_imports = ["ray", "torchrl", "tensordict"]

# Every internal reference must resolve; the other libraries' objects have no inventory here (no
# network at build time), so references into them are not checked.
nitpicky = True
_OUTSIDE = (
    "numpy|np|pathlib|os|collections|argparse|typing|concurrent|contextlib|json|io|inspect|"
    "gymnasium|pettingzoo|stable_baselines3|torch|torchrl|tensordict|ray|supersuit|matplotlib|"
    "scipy|numba|yaml"
)
nitpick_ignore_regex = [
    (r"py:.*", rf"({_OUTSIDE})(\..*)?"),
    # Private helpers (a leading underscore) are not part of the reference.
    (r"py:.*", r".*\._\w+"),
]

# A package that re-exports its modules' names (``swarm_env.task.topologies`` re-exports
# ``base.Topology``) documents each of them twice, at the package and at the defining module; a
# short name in an annotation then has two targets, both the same object. Missing targets stay
# errors (nitpicky); only that ambiguity is not reported.
suppress_warnings = ["ref.python"]

# Typographic quotes, but "--no-shield" in a help text stays two hyphens, not an en dash.
smartquotes_action = "qe"

html_theme = "furo"
html_title = f"swarm-env {release}"


# Docstrings are Google style (``Args:``, ``Attributes:``), read by napoleon. An attribute's
# docstring is one sentence whose first colon napoleon would take for "type: description"
# ("Rounds of each evaluation run (0: the environment's ``max_cycles``)."), so those are kept
# as written.
_ATTRIBUTES = {"attribute", "data", "property"}
_kept: dict[str, list[str]] = {}
_HEADING = re.compile(r"^(\s*)#{2,4} (.+)$")


def _headings_to_rubrics(app, what, name, obj, options, lines):
    """Gymnasium's and PettingZoo's docstrings head their sections in Markdown (``## Rewards``);
    reStructuredText has no sections inside a docstring, so each becomes a rubric."""
    out = []
    for line in lines:
        match = _HEADING.match(line)
        out += [f"{match[1]}.. rubric:: {match[2]}", ""] if match else [line]
    lines[:] = out
    if what in _ATTRIBUTES:
        _kept[name] = list(lines)


def _restore_attributes(app, what, name, obj, options, lines):
    if what in _ATTRIBUTES and name in _kept:
        lines[:] = _kept.pop(name)


def setup(app):
    # Napoleon's own handler runs at the default priority, 500: one hook before it, one after.
    app.connect("autodoc-process-docstring", _headings_to_rubrics, priority=400)
    app.connect("autodoc-process-docstring", _restore_attributes, priority=600)
