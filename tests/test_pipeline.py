"""The notebook pipeline executes with an explicit kernel and fails loudly."""

import sys
from pathlib import Path

import pytest

from magcarrier.reporting.pipeline import run_all


def _notebook(path, body):
    import nbformat  # here, not at collection: it imports jsonschema (see test_project_files)

    nb = nbformat.v4.new_notebook()
    params = nbformat.v4.new_code_cell("out_dir = '.'\nquick = False")
    params.metadata["tags"] = ["parameters"]
    nb.cells = [params, nbformat.v4.new_code_cell(body)]
    nb.metadata["kernelspec"] = {
        "name": "magcarrier",
        "display_name": "magcarrier",
        "language": "python",
    }
    nbformat.write(nb, path)


def _run_quick(out, books, *, kernel="magcarrier", **kw):
    """run_all in quick mode on the notebooks of ``books``, their executed copies beside
    them (``books/../executed``), a 120 s cell timeout unless given."""
    kw.setdefault("timeout_s", 120)
    return run_all(
        out, kernel=kernel, quick=True, notebooks_dir=books,
        executed_dir=books.parent / "executed", **kw,
    )  # fmt: skip


@pytest.mark.e2e
@pytest.mark.slow
def test_failing_cell_exits_nonzero_and_names_cell(tmp_path, capsys):
    books = tmp_path / "nb"
    books.mkdir()
    _notebook(
        books / "01_ok.ipynb",
        "from magcarrier.reporting.report import write_section\n"
        "write_section(out_dir, 'k01', 'ok', [])\nassert quick is True",
    )
    _notebook(books / "02_bad.ipynb", "raise RuntimeError('boom in cell')")
    with pytest.raises(SystemExit) as exc:
        _run_quick(tmp_path / "out", books)
    assert exc.value.code == 1
    err = capsys.readouterr().err
    assert "02_bad.ipynb" in err and "RuntimeError" in err and "boom in cell" in err
    assert (tmp_path / "out" / "01_ok" / "report.json").exists()
    # the executed copy, with the traceback, where it was asked for (not the checkout's build/)
    assert f"executed copy with the traceback: {tmp_path / 'executed' / '02_bad.ipynb'}" in err
    assert "boom in cell" in (tmp_path / "executed" / "02_bad.ipynb").read_text()


@pytest.mark.e2e
@pytest.mark.slow
def test_two_at_once_runs_every_notebook_and_stops_on_a_failure(tmp_path, capsys, monkeypatch):
    """jobs=2: the notebooks run at the same time (each cell sleeps; both sleep at once), each
    kernel starts in the notebook's folder with its thread pools sized to half the cores and
    the caller's working directory is left as it was (papermill changes its process's:
    threads would share it); a failing notebook still exits 1 naming its cell, after the
    other has written its output."""
    import json
    import os

    from magcarrier.cores import THREAD_POOL_VARIABLES, threads_each

    books = tmp_path / "nb"
    books.mkdir()
    for k in (1, 2, 3):
        _notebook(
            books / f"0{k}_nap.ipynb",
            "import os, time\nt0 = time.time()\ncwd = os.getcwd()\ntime.sleep(2)\n"
            f"pools = ','.join(os.environ.get(v, '-') for v in {THREAD_POOL_VARIABLES!r})\n"
            "from magcarrier.reporting.report import write_section\n"
            f"write_section(out_dir, 'k0{k}', 'nap', [], notes=f'{{t0}} {{pools}} {{cwd}}')",
        )
    monkeypatch.chdir(tmp_path)
    here = os.getcwd()
    # a relative out: taken against the caller's working directory
    times = _run_quick(Path("out"), books, jobs=2)
    assert sorted(times) == ["01_nap", "02_nap", "03_nap"]
    notes = [json.loads((tmp_path / "out" / s / "report.json").read_text())["notes"] for s in times]
    starts = sorted(float(n.split(" ", 1)[0]) for n in notes)
    assert starts[1] - starts[0] < 2.0  # the second started while the first slept
    assert [n.split(" ", 2)[2] for n in notes] == [str(books)] * 3
    # what the caller set is kept (pytest-xdist sets them), else each kernel gets its share
    pools = ",".join(os.environ.get(v, str(threads_each(2))) for v in THREAD_POOL_VARIABLES)
    assert [n.split(" ", 2)[1] for n in notes] == [pools] * 3
    assert os.getcwd() == here
    assert (tmp_path / "out" / "REPORT.md").is_file()
    _notebook(books / "04_bad.ipynb", "raise RuntimeError('boom at once')")
    with pytest.raises(SystemExit) as exc:
        _run_quick(tmp_path / "out2", books, jobs=2, only=["03", "04"])
    assert exc.value.code == 1
    assert "04_bad.ipynb" in capsys.readouterr().err
    assert os.getcwd() == here
    assert (tmp_path / "out2" / "03_nap" / "report.json").exists()


def test_jobs_must_be_a_positive_integer(tmp_path):
    from magcarrier.validation import ParameterError

    with pytest.raises(ParameterError, match="jobs"):
        run_all(tmp_path, kernel="magcarrier", notebooks_dir=tmp_path, jobs=0)


@pytest.mark.e2e
@pytest.mark.slow
def test_notebooks_run_in_their_own_folder_and_relative_outputs_land_in_the_repo(tmp_path):
    """As in JupyterLab, the kernel starts in the notebook's folder; ``publish`` anchors a
    relative ``out_dir`` at the repository root, so no ``notebooks/figures/`` appears."""
    from magcarrier.resources import source_root

    books = tmp_path / "nb"
    books.mkdir()
    _notebook(
        books / "01_cwd.ipynb",
        "import os, pathlib\n"
        "pathlib.Path(out_dir, 'cwd.txt').write_text(os.getcwd())\n"
        "from magcarrier.resources import data_dir\n"
        "assert (data_dir('scenes') / 'paper.toml').is_file()",
    )
    _run_quick(tmp_path / "out", books)
    assert (tmp_path / "out" / "01_cwd" / "cwd.txt").read_text() == str(books)
    root = source_root()
    assert root is not None and not (root / "notebooks" / "figures").exists()


def test_publish_anchors_relative_out_dir_at_the_repository_root(tmp_path, monkeypatch):
    import importlib
    import types

    pub = importlib.import_module("magcarrier.reporting.publish")  # the module, not the function

    monkeypatch.setattr(pub, "source_root", lambda: tmp_path)
    monkeypatch.chdir(tmp_path / ".." if (tmp_path / "..").exists() else tmp_path)
    # an experiment module (tables) and its section module (figures, section), as publish finds them
    exp = types.ModuleType("magcarrier.experiments.fake_study")
    exp.tables = lambda r: {"t": {"a": [1, 2]}}
    shown = types.ModuleType("magcarrier.reporting.sections.fake_study")
    shown.figures, shown.section = (lambda r: {}), (lambda r: ([], "notes"))
    monkeypatch.setitem(sys.modules, shown.__name__, shown)
    out = pub.publish(exp, None, "figures/xx", "k", "title")
    assert out["section"] == tmp_path / "figures" / "xx" / "report.json"
    assert (tmp_path / "figures" / "xx" / "t.csv").is_file()


def test_report_preamble_keeps_the_times_of_notebooks_not_rerun(tmp_path):
    from magcarrier.reporting.pipeline import _merge_times

    for stem in ("01_a", "02_b"):
        (tmp_path / stem).mkdir()
        (tmp_path / stem / "report.json").write_text("{}")
    assert _merge_times(tmp_path, {"01_a": 1.0, "02_b": 2.0}, False) == {"01_a": 1.0, "02_b": 2.0}
    assert _merge_times(tmp_path, {"02_b": 5.0}, False) == {"01_a": 1.0, "02_b": 5.0}
    assert _merge_times(tmp_path, {"02_b": 0.5}, True) == {"02_b": 0.5}  # quick never mixes


def test_figures_command_passes_its_options_to_run_all(tmp_path, monkeypatch):
    """``python -m magcarrier.cli.figures`` and ``magcarrier figures``: one set of options."""
    from magcarrier.cli import figures, main
    from magcarrier.reporting.pipeline import DEFAULT_TIMEOUT_S, ROOT

    calls, readmes = [], []
    monkeypatch.setattr(figures, "run_all", lambda out, **kw: calls.append({"out": out, **kw}))
    monkeypatch.setattr(figures, "update_readme", lambda *a: readmes.append(a))
    argv = ["--kernel", "k", "--out", str(tmp_path), "--quick", "--only", "01", "--timeout", "5",
            "--jobs", "2"]  # fmt: skip
    assert figures.main(argv) == 0
    assert main(["figures", *argv]) == 0
    want = {"out": tmp_path, "kernel": "k", "quick": True, "only": ["01"], "timeout_s": 5,
            "jobs": 2}  # fmt: skip
    assert calls == [want, want]
    monkeypatch.chdir(tmp_path)
    assert figures.main(["--kernel", "k", "--out", "rel"]) == 0
    assert calls[-1]["out"] == tmp_path / "rel"  # resolved where the command started
    assert figures.main(["--kernel", "k"]) == 0  # the defaults of the old entry point
    assert calls[-1] == {
        "out": ROOT / "figures",
        "kernel": "k",
        "quick": False,
        "only": None,
        "timeout_s": DEFAULT_TIMEOUT_S,
        "jobs": 1,
    }
    # only the full run into the checkout's figures/ rewrites the README's results table
    assert readmes == [(ROOT / "README.md", ROOT / "figures" / "claims.json")]
    with pytest.raises(SystemExit):
        figures.main([])  # --kernel is required (papermill needs an explicit kernel)


def test_report_preamble_names_the_command():
    from magcarrier.reporting.pipeline import _preamble

    assert "`python -m magcarrier.cli.figures`" in _preamble({}, False)
    assert "at a time" not in _preamble({}, False)
    assert "2 notebooks ran at a time" in _preamble({}, False, jobs=2)


@pytest.mark.e2e
@pytest.mark.parametrize("jobs", [1, 2])
def test_an_error_outside_a_cell_reaches_the_caller(tmp_path, jobs):
    """Not a failing cell (no exit code 1, no "FAILED"): a kernel that does not exist is
    jupyter_client's error, in one process or from the pool."""
    from jupyter_client.kernelspec import NoSuchKernel

    books = tmp_path / "nb"
    books.mkdir()
    _notebook(books / "01_ok.ipynb", "pass")
    with pytest.raises(NoSuchKernel):
        _run_quick(tmp_path / "out", books, kernel="no-such-kernel", timeout_s=60, jobs=jobs)
