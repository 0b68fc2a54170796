# The hooks .ci/run's lint step runs, on each commit (pip install -e ".[lint]",
# then `pre-commit install`; `pre-commit run --all-files` checks the tree).
# ruff and mypy run from the venv (language: system), so they are the versions
# the [lint] extra installs and mypy sees the installed numpy and gymnasium.
# The C in csrc/ follows the style stated in CONTRIBUTING.md (no formatter hook).
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
      - id: mypy
        name: mypy (the public API, as configured in pyproject.toml)
        entry: mypy
        language: system
        pass_filenames: false
        types: [python]
