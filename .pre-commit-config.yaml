# pre-commit hooks (https://pre-commit.com): `pre-commit install` once, then every commit runs
# them on the changed files. ruff reads the project's settings from pyproject.toml ([tool.ruff]),
# the same as `make check` and `make lint`; keep the rev equal to the ruff the venv installs
# (tests/test_project_files.py checks it).
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.8
    hooks:
      - id: ruff
        args: [--fix]
        files: ^(magcarrier|tests)/
      - id: ruff-format
        files: ^(magcarrier|tests)/
  - repo: https://github.com/pre-commit/pre-commit-hooks
    rev: v6.0.0
    hooks:
      - id: check-toml
      - id: check-json
      - id: end-of-file-fixer
        exclude: ^(figures|data/rig)/
      - id: trailing-whitespace
        exclude: ^(figures|data/rig)/
  - repo: https://github.com/python-jsonschema/check-jsonschema
    rev: 0.39.0
    hooks:
      - id: check-github-workflows
      - id: check-jsonschema
        name: check CITATION.cff
        files: ^CITATION\.cff$
        args: [--builtin-schema, vendor.citation-file-format]
  - repo: local
    hooks:
      - id: notebooks-without-outputs
        name: notebooks stored without outputs
        entry: .venv/bin/python -m pytest -q -p no:cacheprovider tests/test_layout.py -k "stored_without_outputs or parameters_and_no_logic or is_thin"
        language: system
        pass_filenames: false
        files: ^notebooks/.*\.ipynb$
