# `pre-commit install` once (pip install -e ".[dev]"): ruff's lint and format before each commit,
# the checks that .ci/run makes. The hooks use the ruff installed by the dev extra.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: python -m ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format
        entry: python -m ruff format --force-exclude --check
        language: system
        types_or: [python, pyi]
