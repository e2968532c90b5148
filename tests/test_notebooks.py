"""Every notebook of ``notebooks/`` runs in quick mode and shows what it computed.

The stored notebooks are executed by papermill with small parameters (``quick = True``), one
after the other in the ``magcarrier`` kernel that ``make venv`` installs, as ``make figures``
runs them with the full ones. Each executed copy must show its result, as a researcher sees it
in JupyterLab and a reader on the site: its figures inline (PNG outputs, one per figure file
the notebook wrote), the paper-vs-ours comparison as an HTML table, and no error output; the
report gathers every notebook's section and the claims ledger.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from magcarrier.reporting.pipeline import run_all

ROOT = Path(__file__).resolve().parents[1]
STORED = sorted(p for p in (ROOT / "notebooks").glob("*.ipynb") if not p.name.startswith("_"))
KERNEL = "magcarrier"

pytestmark = pytest.mark.e2e


def _kernel_installed() -> bool:
    from jupyter_client.kernelspec import KernelSpecManager

    return KERNEL in KernelSpecManager().find_kernel_specs()


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory) -> tuple[Path, Path, dict[str, float]]:
    """(figures folder, executed copies' folder, seconds per notebook) of one quick run."""
    if not _kernel_installed():
        pytest.skip(f"the Jupyter kernel {KERNEL!r} is not installed: make venv installs it")
    tmp = tmp_path_factory.mktemp("quick")
    out, executed = tmp / "figures", tmp / "executed"
    times = run_all(out, kernel=KERNEL, quick=True, executed_dir=executed, jobs=1)
    return out, executed, times


def _outputs(nb: dict) -> list[dict]:
    return [o for c in nb["cells"] if c["cell_type"] == "code" for o in c.get("outputs", [])]


def test_every_notebook_runs_and_the_report_gathers_them(quick_run):
    out, executed, times = quick_run
    assert sorted(times) == [p.stem for p in STORED]
    assert sorted(p.stem for p in executed.glob("*.ipynb")) == sorted(times)
    report = (out / "REPORT.md").read_text()
    assert "## Claims" in report
    for stem in times:
        section = json.loads((out / stem / "report.json").read_text())
        assert section, stem
    ledger = json.loads((out / "claims.json").read_text())
    assert ledger, "the claims ledger is empty"


@pytest.mark.parametrize("stem", [p.stem for p in STORED])
def test_an_executed_notebook_shows_its_figures_and_its_table(quick_run, stem):
    out, executed, _ = quick_run
    nb = json.loads((executed / f"{stem}.ipynb").read_text())
    outputs = _outputs(nb)
    assert not [o for o in outputs if o["output_type"] == "error"]
    images = [o for o in outputs if "image/png" in o.get("data", {})]
    written = sorted((out / stem).glob("*.png"))
    assert written, f"{stem} wrote no figure"
    assert len(images) == len(written), f"{stem}: {len(images)} shown, {len(written)} written"
    tables = [o["data"]["text/html"] for o in outputs if "text/html" in o.get("data", {})]
    assert any("<table" in "".join(t) for t in tables), f"{stem} shows no HTML table"
