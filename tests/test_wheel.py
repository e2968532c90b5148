"""The package works installed from a wheel, outside the source tree.

A wheel is built from the repository (``pip wheel --no-deps``) by the build backend that
``pyproject.toml``'s ``build-system.requires`` names, as for a user; the test extra holds the
same requirements, so the build runs in the test environment instead of a fresh isolated one
(which would install setuptools from the index on every run). It is installed into a fresh
venv in a temporary folder, and the ``magcarrier`` command of that venv plans and simulates the
paper scene from a directory that is not the checkout. Scenes and gains then come from
the wheel's package data (``magcarrier/_data``), never from ``data/``. What differs for a
user outside a checkout is run too: ``rig run --sim`` with the default ``--board auto``
falls back to the stand-in board (the simavr harness cannot be built without the source
tree) with a one-line notice and writes its dataset to the user data folder, saying where;
``sweep quick`` finds the shipped spec by name.

The wheel's first simulation also checks numba's cache: the first process to run the kernel
compiles it, saying so in one line, and writes its machine code beside the installed source;
a second process loads that code, says nothing, and its runs (a small sweep on two
controllers) agree with the first's bit for bit. Split runs (dask workers, a resumed sweep)
rest on this, on a fresh install too, where one process compiles and the others load. The
later commands of the module then load the compiled kernel instead of compiling it again.

Where the dependencies come from: the fresh venv is made ``--without-pip`` and a
``.pth`` file puts the test environment's site-packages after its own. Installing the
dependencies afresh (``pip install <wheel>``) would download about 400 MB (scipy,
OpenCV, jupyterlab, numba, dask, ...) on every CI run; the ``.pth`` route takes a few
seconds, works offline, and still isolates what the test is about: the ``magcarrier``
package itself is only the wheel's copy (a path line in a ``.pth`` file is appended to
``sys.path`` without running the ``.pth`` files inside it, so the checkout's editable
install is not active — asserted below). What it cannot see, an import of a package the
wheel does not declare, is checked by :func:`test_every_third_party_import_is_declared`.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import sysconfig
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
NO_INDEX = ("--no-index",)


def _requirement_name(req: str) -> str:
    """Normalised distribution name of a PEP 508 requirement (``"dask[distributed]>=1"``)."""
    name = req
    for sep in "[<>=!~; ":
        name = name.split(sep)[0]
    return name.strip().lower().replace("_", "-")


@pytest.mark.slow
def test_every_third_party_import_is_declared():
    """Each third-party module imported anywhere in ``magcarrier`` is a declared dependency."""
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    declared = {_requirement_name(r) for r in meta["dependencies"]}
    for extra in meta.get("optional-dependencies", {}).values():
        declared |= {_requirement_name(r) for r in extra}
    dists = packages_distributions()
    missing: dict[str, list[str]] = {}
    for path in sorted((ROOT / "magcarrier").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top in sys.stdlib_module_names or top == "magcarrier":
                    continue
                provided = {d.lower().replace("_", "-") for d in dists.get(top, [top])}
                if not provided & declared:
                    where = f"{path.relative_to(ROOT)}:{node.lineno}"
                    missing.setdefault(top, []).append(where)
    assert not missing, f"imports not declared in pyproject.toml (module: places): {missing}"


def test_the_test_extra_holds_what_the_wheel_is_built_with():
    """The wheel below is built without an isolated build environment, so the test
    environment must hold ``build-system.requires``, with the same bounds."""
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())
    test_extra = {_requirement_name(r): r for r in meta["project"]["optional-dependencies"]["test"]}
    for req in meta["build-system"]["requires"]:
        assert test_extra.get(_requirement_name(req)) == req, req


def _clean_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "MAGCARRIER_"))}
    env.pop("VIRTUAL_ENV", None)
    return env


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """``bin/`` of a fresh venv holding the wheel built from this checkout."""
    tmp = tmp_path_factory.mktemp("wheel")
    wheels = tmp / "dist"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(wheels),
            str(ROOT),
        ],
        check=True,
        capture_output=True,
        env=_clean_env(),
    )
    (wheel,) = wheels.glob("magcarrier-*.whl")
    venv = tmp / "venv"
    base = getattr(sys, "_base_executable", sys.executable)
    subprocess.run([base, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    purelib = subprocess.run(
        [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    deps = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    (Path(purelib) / "_magcarrier_test_deps.pth").write_text("\n".join(deps) + "\n")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(py),
            "install",
            "-q",
            "--no-deps",
            *NO_INDEX,
            str(wheel),
        ],
        check=True,
        capture_output=True,
        env=_clean_env(),
    )
    return venv / "bin"


_SWEEP = """
import sys, tempfile
import numpy as np
from magcarrier.control import kernel
from magcarrier.sweep import run_sweep, spec_from_mapping
spec = spec_from_mapping({
    "sweep": {"name": "cache", "model": "paper", "design": "one_at_a_time", "seeds": 2,
              "settle_time": 0.5, "chunk_size": 4},
    "scenes": {"names": ["straight"]},
    "speeds": {"values": [1e-3]},
    "controllers": [
        {"name": "pid", "kind": "pid", "gains": "pid_tuned.json"},
        {"name": "anpid", "kind": "anpid", "gains": "anpid_tuned.json"},
    ],
    "disturbances": {"meniscus_strength": [1.0, 0.0], "noise_std": [1e-6, 4e-6]},
})
res = run_sweep(spec, tempfile.mkdtemp(), scheduler="serial", progress=False)
np.save(sys.argv[1], res.table.select_dtypes("number").to_numpy(dtype=float))
print(kernel.__file__, kernel.machine_code_cached(), sum(kernel._one_run.stats.cache_misses.values()))
"""
"""A sweep of 12 runs (2 controllers, each at the base and with the meniscus or the noise
changed, one at a time, 2 seeds) saved as one float array; prints where the kernel module is,
whether its code is cached and how many times the per-run function was compiled."""


@pytest.fixture(scope="module")
def first_sweep(installed, tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path]:
    """The wheel's first simulation, which compiles the kernel: the process and its table.

    Every test of the module that simulates asks for it, so it runs before them.
    """
    out = tmp_path_factory.mktemp("first") / "compiled.npy"
    return _run(installed, out.parent, "python", "-c", _SWEEP, str(out)), out


def _run(bin_dir: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(bin_dir / args[0]), *args[1:]],
        cwd=cwd,
        env=_clean_env(),
        capture_output=True,
        text=True,
        timeout=900,
    )


@pytest.mark.slow
def test_wheel_carries_the_data_and_runs_from_its_own_copy(installed, tmp_path):
    code = (
        "import json, magcarrier, magcarrier.resources as r\n"
        "print(json.dumps({'file': magcarrier.__file__, 'root': str(r.source_root()),"
        " 'kinds': {k: sorted(p.name for p in r.data_dir(k).iterdir()) for k in r.DATA_KINDS}}))"
    )
    out = _run(installed, tmp_path, "python", "-c", code)
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout)
    assert Path(info["file"]).is_relative_to(installed.parent), info["file"]
    assert info["root"] == "None"
    for kind, folder in {"scenes": "data/scenes", "gains": "data/gains"}.items():
        shipped = sorted(
            p.name for p in (ROOT / folder).iterdir() if p.suffix in {".toml", ".json"}
        )
        assert info["kinds"][kind] == shipped
    assert "protocol.toml" in info["kinds"]["protocol"]
    # the real microscope frames ship with their licence and provenance
    frames = [n for n in info["kinds"]["brightfield"] if n.endswith(".png")]
    assert len(frames) == 25
    assert {"LICENSE-trackpy-examples.txt", "README.md"} <= set(info["kinds"]["brightfield"])


@pytest.mark.slow
def test_installed_command_plans_the_paper_scene(installed, tmp_path):
    from magcarrier.planning import find_scene, plan
    from magcarrier.planning.scene import Scene

    out = _run(installed, tmp_path, "magcarrier", "plan", "paper", "--json")
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    ref = plan(Scene.load(find_scene("paper")))  # the checkout's planner on data/scenes
    assert got["status"] == "reached"
    assert got["points"] == ref.path.shape[0]
    assert got["length_m"] == pytest.approx(ref.length, rel=1e-12)

    text = _run(installed, tmp_path, "magcarrier", "plan", "paper")
    assert text.returncode == 0, text.stderr
    assert "status: reached" in text.stdout


@pytest.mark.slow
def test_compiled_and_cache_loaded_kernels_give_identical_runs(installed, first_sweep, tmp_path):
    from magcarrier.control.kernel import COMPILE_NOTICE

    first, compiled = first_sweep
    second = _run(installed, tmp_path, "python", "-c", _SWEEP, str(tmp_path / "loaded.npy"))
    for proc in (first, second):
        assert proc.returncode == 0, proc.stderr
    where, cached, compiles = first.stdout.split()
    assert Path(where).is_relative_to(installed.parent)  # the wheel's kernel, not the checkout's
    assert cached == "True" and second.stdout.split()[1:] == ["True", "0"]
    # the first process compiled (and said so once), the per-run function once (not also
    # for the unsigned index numba gives a parallel loop); the second loaded what it wrote
    assert compiles == "1", first.stdout
    assert first.stderr.count(COMPILE_NOTICE) == 1, first.stderr
    assert COMPILE_NOTICE not in second.stderr, second.stderr
    loaded = np.load(tmp_path / "loaded.npy")
    table = np.load(compiled)
    assert table.shape == loaded.shape and table.shape[0] == 12
    np.testing.assert_array_equal(table, loaded)


@pytest.mark.slow
def test_installed_command_simulates_the_paper_scene(installed, first_sweep, tmp_path):
    out = _run(
        installed,
        tmp_path,
        "magcarrier",
        "simulate",
        "--scene",
        "paper",
        "--controller",
        "anpid",
        "--speed",
        "250e-6",
        "--json",
    )
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert got["reached"] is True
    assert got["collided"] is False
    assert 0 < got["ise_x_mm2s"] < 1 and 0 < got["ise_y_mm2s"] < 1


@pytest.mark.slow
def test_installed_rig_run_uses_the_stand_in_and_the_user_data_folder(installed, tmp_path):
    env = _clean_env()
    env.pop("CI", None)  # CI refuses the stand-in on purpose; here it is what a user gets
    env["XDG_DATA_HOME"] = str(tmp_path / "xdg")
    # the vision loops run as Python here: compiling them for the wheel's copy (15-20 s on
    # 2 cores) is not what this test is about; numba's compile and cache from an installed
    # package is checked by test_compiled_and_cache_loaded_kernels_give_identical_runs, and
    # the compiled detector against the Python one in tests/test_subpixel.py
    env["NUMBA_DISABLE_JIT"] = "1"
    cwd = tmp_path / "work"
    cwd.mkdir()
    out = subprocess.run(
        [str(installed / "magcarrier"), "rig", "run", "--sim", "--scene", "straight",
         "--speed", "6e-4", "--lockstep", "--max-duration", "2", "--quiet"],
        cwd=cwd, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert out.returncode == 3, out.stderr  # stopped by --max-duration: "timeout"
    assert "Traceback" not in out.stderr
    notices = [line for line in out.stderr.splitlines() if "stand-in board" in line]
    assert len(notices) == 1, out.stderr
    user_dir = tmp_path / "xdg" / "magcarrier" / "rig"
    assert f"datasets go to {user_dir}" in out.stderr
    dataset = Path(out.stdout.strip().splitlines()[-1])
    assert dataset.parent == user_dir and (dataset / "meta.json").is_file()
    assert json.loads((dataset / "meta.json").read_text())["board"]["kind"] == "standin"
    assert not (cwd / "data").exists()  # nothing written where the user stands


@pytest.mark.slow
def test_installed_sweep_finds_a_shipped_spec_by_name(installed, tmp_path):
    out = _run(installed, tmp_path, "magcarrier", "sweep", "quick", "--out", "q",
               "--scheduler", "serial", "--quiet", "--no-figures")  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("sweep quick: 27 runs")
    assert (tmp_path / "q" / "runs.parquet").is_file()
