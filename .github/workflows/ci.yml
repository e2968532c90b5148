# The README's commands on a fresh runner: `make test` (ruff, pytest with the firmware in
# simavr and the live view in headless Chromium, every notebook with small parameters) and
# `make figures` (every notebook executed by papermill, figures/ and figures/REPORT.md), then
# `make docs` (the documentation site built from those executed notebooks).
# Each make target installs what it needs itself (a venv; Debian packages through sudo).
name: ci

on:
  push:
    branches: [main]
  pull_request:
  workflow_dispatch:

permissions:
  contents: read

concurrency:
  group: ci-${{ github.ref }}
  cancel-in-progress: true

jobs:
  test:
    runs-on: ubuntu-latest
    timeout-minutes: 60
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: make test
        run: make test PYTHON=python

  figures:
    runs-on: ubuntu-latest
    timeout-minutes: 60
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
      - name: make figures
        run: make figures PYTHON=python
      - name: make docs (the site from the executed notebooks; warnings are errors)
        run: make docs PYTHON=python
      - name: executed notebooks, figures and the site
        uses: actions/upload-artifact@v4
        with:
          name: figures-and-site
          path: |
            figures/
            build/docs/html/
