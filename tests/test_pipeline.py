"""The notebook pipeline executes with an explicit kernel and fails loudly."""

import nbformat
import pytest

from magcarrier.reporting.pipeline import run_all


def _notebook(path, body):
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
        run_all(
            tmp_path / "out", kernel="magcarrier", quick=True, notebooks_dir=books, timeout_s=120
        )
    assert exc.value.code == 1
    err = capsys.readouterr().err
    assert "02_bad.ipynb" in err and "RuntimeError" in err and "boom in cell" in err
    assert (tmp_path / "out" / "01_ok" / "report.json").exists()
