# Checks run on each commit once `pre-commit install` is run in the checkout
# (docs/contributing.md): ruff's lint and format on the staged files, then the type checker.
repos:
  # ruff's own hooks, at the ruff the dev extra installs (keep the two in step).
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.8
    hooks:
      - id: ruff-check
      - id: ruff-format
  # mypy from the active venv (the dev and train extras: it reads their packages' types), on what
  # pyproject.toml's [tool.mypy] names, whichever Python files were staged; as .ci/run runs it.
  - repo: local
    hooks:
      - id: mypy
        name: mypy
        entry: python -m mypy
        language: system
        types: [python]
        pass_filenames: false
