"""A notebook run in JupyterLab shows what it computes: its figure inline and the comparison
table (the paper's value beside ours), not a dict of file paths.

JupyterLab is started as ``make lab`` starts it (the venv's ``jupyter lab`` with the
project's kernel), on a copy of ``notebooks/04_planning.ipynb`` whose parameters point its
output at a temporary folder and select quick mode; headless Chromium (Debian's, driven by
Playwright without a browser download, as the live-view test) opens it, waits until the
notebook's kernel is idle, runs every cell with JupyterLab's own "Run All Cells" command
(what the Run menu calls) and waits for an image and a table in the outputs.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
JUPYTER = Path(sys.executable).with_name("jupyter")
TOKEN = "magcarrier-test"

pytestmark = [
    pytest.mark.e2e,
    pytest.mark.skipif(CHROMIUM is None, reason="Debian chromium is not installed (make apt-deps)"),
    pytest.mark.skipif(not JUPYTER.is_file(), reason="jupyter is not installed in this venv"),
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _notebook_copy(folder: Path, out_dir: Path) -> Path:
    nb = json.loads((ROOT / "notebooks" / "04_planning.ipynb").read_text())
    for cell in nb["cells"]:
        if "parameters" in cell.get("metadata", {}).get("tags", []):
            cell["source"] = [f"out_dir = {str(out_dir)!r}\n", "quick = True\n", 'scene = "paper"\n',
                              "half_width = 1.5e-3\n"]  # fmt: skip
    path = folder / "04_planning.ipynb"
    path.write_text(json.dumps(nb))
    return path


def _wait_for_lab(url: str, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if proc.poll() is not None:
            raise RuntimeError(f"jupyter lab exited with {proc.returncode}")
        try:
            with urllib.request.urlopen(f"{url}/api/status?token={TOKEN}", timeout=2) as r:
                if r.status == 200:
                    return
        except OSError:
            time.sleep(0.5)
    raise TimeoutError("jupyter lab did not start")


def _wait_for_idle_kernel(url: str, timeout: float = 180.0) -> dict:
    """The notebook's session once its kernel has started and is idle (the REST API)."""
    t0 = time.monotonic()
    sessions: list = []
    while time.monotonic() - t0 < timeout:
        with urllib.request.urlopen(f"{url}/api/sessions?token={TOKEN}", timeout=5) as r:
            sessions = json.loads(r.read())
        if sessions and sessions[0]["kernel"]["execution_state"] == "idle":
            return sessions[0]
        time.sleep(0.5)
    raise TimeoutError(f"the notebook's kernel did not become idle: {sessions}")


def test_a_notebook_run_in_jupyterlab_shows_its_figure_and_table(tmp_path):
    pw = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
    work = tmp_path / "notebooks"
    work.mkdir()
    _notebook_copy(work, tmp_path / "out")
    port = _free_port()
    env = {**os.environ, "JUPYTER_CONFIG_DIR": str(tmp_path / "cfg"), "HOME": str(tmp_path)}
    root_flag = ["--allow-root"] if os.geteuid() == 0 else []
    proc = subprocess.Popen(
        [str(JUPYTER), "lab", f"--notebook-dir={work}", "--no-browser", f"--port={port}",
         "--ServerApp.ip=127.0.0.1", f"--IdentityProvider.token={TOKEN}",
         "--LabApp.expose_app_in_browser=True", *root_flag],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=work,
    )  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    try:
        _wait_for_lab(url, proc)
        with pw.sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=CHROMIUM,
                args=["--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"],
            )
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(f"{url}/lab/tree/04_planning.ipynb?token={TOKEN}", timeout=120_000)
            page.wait_for_selector(".jp-Notebook .jp-Cell", timeout=120_000)
            page.wait_for_function("() => window.jupyterapp !== undefined", timeout=120_000)
            page.evaluate("async () => { await window.jupyterapp.restored; }")
            # the kernel named in the notebook ("magcarrier") must be the one that starts
            session = _wait_for_idle_kernel(url)
            assert session["kernel"]["name"] == "magcarrier"
            page.evaluate("() => window.jupyterapp.commands.execute('notebook:run-all-cells')")
            out = ".jp-OutputArea-output"
            try:
                page.wait_for_selector(f"{out} img", timeout=300_000)
                page.wait_for_selector(f"{out} table", timeout=120_000)
            except pw.TimeoutError:
                page.screenshot(path=str(tmp_path / "lab.png"))
                raise AssertionError(
                    f"no figure and table after Run All (screenshot {tmp_path / 'lab.png'}):\n"
                    + page.inner_text(".jp-Notebook")[-2000:]
                ) from None
            table = page.inner_text(f"{out} table")
            assert "paper" in table and "ours" in table and "Fig 6" in table
            img_ok = page.evaluate(
                f"[...document.querySelectorAll('{out} img')].every(i => i.naturalWidth > 100)"
            )
            assert img_ok, "an inline figure did not load"
            errors = page.query_selector_all(
                ".jp-RenderedText[data-mime-type='application/vnd.jupyter.stderr']"
            )
            assert not [e.inner_text() for e in errors if "Traceback" in e.inner_text()]
            browser.close()
    finally:
        proc.terminate()
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
