"""The files of a citable research package: licence, citation, CI workflow, pre-commit,
the Binder/repo2docker environment, and that they agree with the Makefile and pyproject.

Validation uses the schemas that ``check-jsonschema`` ships (the Citation File Format's and
GitHub's workflow schema, vendored in the package), so it runs without a network.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

yaml = pytest.importorskip("yaml")

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
MAKEFILE = (ROOT / "Makefile").read_text()


def _make_var(name: str) -> str:
    """The value of ``NAME := value`` or ``NAME ?= value`` in the Makefile."""
    m = re.search(rf"^{name}\s*[:?]?=\s*(.*)$", MAKEFILE, re.M)
    assert m, f"Makefile has no {name}"
    return m.group(1).strip()


def _validate(schema: str, path: Path) -> list[str]:
    """Errors of the YAML file ``path`` against check-jsonschema's vendored ``schema``."""
    jsonschema = pytest.importorskip("jsonschema")
    vendor = pytest.importorskip("check_jsonschema.builtin_schemas.vendor")
    name = schema.removeprefix("vendor.")
    schema_doc = json.loads((Path(vendor.__file__).parent / f"{name}.json").read_text())
    validator = jsonschema.validators.validator_for(schema_doc)(
        schema_doc, format_checker=jsonschema.FormatChecker()
    )
    doc = yaml.safe_load(path.read_text())
    if True in doc:  # YAML 1.1 reads a workflow's `on:` key as the boolean True
        doc["on"] = doc.pop(True)
    return [e.message for e in validator.iter_errors(doc)]


def test_licence_is_the_one_pyproject_declares():
    text = (ROOT / "LICENSE").read_text()
    assert PYPROJECT["project"]["license"] == "MIT"
    assert text.startswith("MIT License")
    assert "data/brightfield/LICENSE-trackpy-examples.txt" in text  # third-party data named
    assert (ROOT / "data" / "brightfield" / "LICENSE-trackpy-examples.txt").is_file()


def test_citation_file_validates_and_matches_the_package():
    path = ROOT / "CITATION.cff"
    errors = _validate("vendor.citation-file-format", path)
    assert not errors, errors
    cff = yaml.safe_load(path.read_text())
    assert cff["version"] == PYPROJECT["project"]["version"]
    assert cff["license"] == PYPROJECT["project"]["license"]
    titles = [r["title"] for r in cff["references"]]
    assert any("potential field algorithm and adaptive non-linear PID" in t for t in titles)


def test_citation_validation_can_fail(tmp_path):
    bad = tmp_path / "CITATION.cff"
    bad.write_text("cff-version: 1.2.0\ntitle: x\n")  # no message, no authors
    assert _validate("vendor.citation-file-format", bad)


def test_workflow_validates_and_runs_the_readme_commands():
    workflows = sorted((ROOT / ".github" / "workflows").glob("*.yml"))
    assert workflows, "no CI workflow"
    for wf in workflows:
        errors = _validate("vendor.github-workflows", wf)
        assert not errors, (wf.name, errors)
    runs = " ".join(
        step.get("run", "")
        for wf in workflows
        for job in yaml.safe_load(wf.read_text())["jobs"].values()
        for step in job["steps"]
    )
    assert "make test" in runs and "make figures" in runs and "make docs" in runs
    assert runs.index("make figures") < runs.index("make docs")  # the site renders its outputs


def test_ci_entry_point_installs_the_makefile_packages_then_tests():
    text = (ROOT / ".ci" / "run").read_text()
    assert "make apt-deps" in text and "make test" in text
    assert text.index("make apt-deps") < text.index("make test")


def test_pre_commit_uses_the_project_ruff():
    config = yaml.safe_load((ROOT / ".pre-commit-config.yaml").read_text())
    repos = {r["repo"]: r for r in config["repos"]}
    ruff = repos["https://github.com/astral-sh/ruff-pre-commit"]
    installed = subprocess.run(
        [sys.executable, "-m", "ruff", "--version"], capture_output=True, text=True, check=True
    ).stdout.split()[1]
    assert ruff["rev"] == f"v{installed}", "keep the hook's ruff equal to the venv's"
    assert {h["id"] for h in ruff["hooks"]} == {"ruff", "ruff-format"}
    assert "[tool.ruff]" in (ROOT / "pyproject.toml").read_text()  # the settings it reads
    for repo in config["repos"]:
        for hook in repo["hooks"]:
            assert isinstance(hook["id"], str) and hook["id"]


def test_binder_environment_matches_the_makefile():
    apt = [
        line.strip()
        for line in (ROOT / "binder" / "apt.txt").read_text().splitlines()
        if line.strip() and not line.startswith("#")
    ]
    assert sorted(apt) == sorted(_make_var("APT_PACKAGES").split())
    post = (ROOT / "binder" / "postBuild").read_text()
    # the extras the venv's recipe installs (its first install line)
    recipe = re.search(r"^\$\(STAMP\):.*\n((?:\t.*\n)+)", MAKEFILE, re.M).group(1)
    extras = re.search(r"install.* -e '\.\[([^\]]*)\]'", recipe, re.I).group(1)
    assert f"-e '.[{extras}]'" in post
    assert f"--name {_make_var('KERNEL')}" in post
    assert "make -C rig/firmware" in post and "make -C rig/simavr" in post
    assert (ROOT / "binder" / "postBuild").stat().st_mode & 0o111, "postBuild must be executable"
    runtime = (ROOT / "binder" / "runtime.txt").read_text().strip()
    assert runtime == "python-3.11"
    assert PYPROJECT["project"]["requires-python"] == ">=3.11"


def test_real_frames_ship_with_the_project():
    from magcarrier.resources import data_dir

    frames = sorted(data_dir("brightfield").glob("bf_*.png"))
    assert len(frames) == 25
    setup = (ROOT / "setup.py").read_text()
    assert '"brightfield": ("data/brightfield"' in setup
    assert "graft data/brightfield" in (ROOT / "MANIFEST.in").read_text()


def test_contributing_names_the_commands():
    text = (ROOT / "CONTRIBUTING.md").read_text()
    for cmd in ("make check", "make test", "make figures"):
        assert cmd in text


def test_the_longest_first_list_names_test_files_that_exist():
    from tests.conftest import LONGEST_FIRST

    here = Path(__file__).resolve().parent
    assert len(set(LONGEST_FIRST)) == len(LONGEST_FIRST)
    assert [n for n in LONGEST_FIRST if not (here / n).is_file()] == []


def test_nbformat_is_imported_without_the_parser_building_iri_checker():
    """With ``rfc3987`` installed (the test extra), jsonschema checks IRIs with it and never
    imports ``rfc3987_syntax``, whose import builds 38 parsers (about 3 s in each process
    that imports nbformat: papermill, Jupyter, the site build, check-jsonschema)."""
    code = "import sys, nbformat, jsonschema; print('rfc3987_syntax' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", "jsonschema imported rfc3987_syntax: is rfc3987 missing?"
    import jsonschema

    checker = jsonschema.FormatChecker()  # and IRIs are still checked, by rfc3987
    assert checker.conforms("https://example.org/a%20b", "iri")
    assert not checker.conforms("not an iri", "iri")
