"""Every dataset classified (complete, interrupted, killed, truncated, corrupt),
its schema checked against the data dictionary, the events table, and ``rig replay``
refusing or marking anything but complete."""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from magcarrier.cli import main
from magcarrier.rig.run.dataset import (
    EVENT_COLUMNS,
    STATES,
    Column,
    DatasetError,
    Recorder,
    classify,
    load,
)

SHIPPED = sorted(Path(__file__).resolve().parents[1].glob("data/rig/2*"))[0]
COLS = (Column("t_s", "s", "time"), Column("x_m", "m", "position"))


@pytest.fixture
def run(tmp_path):
    """A copy of a shipped rig run with its table uncompressed (1669 rows, reached)."""
    dst = tmp_path / SHIPPED.name
    shutil.copytree(SHIPPED, dst)
    gz = dst / "data.csv.gz"
    (dst / "data.csv").write_bytes(gzip.decompress(gz.read_bytes()))
    gz.unlink()
    return dst


def _replay(capsys, *argv):
    code = main(["rig", "replay", *map(str, argv)])
    out = capsys.readouterr()
    return code, out.out, out.err


def _meta(folder, **changes):
    meta = json.loads((folder / "meta.json").read_text())
    meta.update(changes)
    (folder / "meta.json").write_text(json.dumps(meta))


def test_a_closed_whole_run_is_complete(run, capsys):
    ds = load(run)
    assert ds.state == "complete" and ds.complete and ds.state_reason == ""
    assert classify(run) == ("complete", "")
    code, out, _ = _replay(capsys, run)
    assert code == 0 and "complete" in out and "[" not in out


def test_a_table_cut_mid_line_is_truncated_and_refused(run, capsys):
    data = run / "data.csv"
    with data.open("r+b") as fh:  # cut the file in the middle of a row, as a bad copy would
        fh.truncate(data.stat().st_size // 2)
    ds = load(run)
    rows = json.loads((run / "meta.json").read_text())["rows"]
    assert ds.state == "truncated" and not ds.complete and ds.truncated
    assert f"of the {rows} rows" in ds.state_reason and ds.n_rows < rows
    code, out, err = _replay(capsys, run)
    assert code == 4 and out == "" and "is truncated" in err and "--allow-incomplete" in err
    assert len(err.strip().splitlines()) == 1
    code, out, _ = _replay(capsys, run, "--allow-incomplete")
    lines = out.strip().splitlines()
    assert code == 4 and lines and all(line.startswith("[TRUNCATED] ") for line in lines)


def test_a_table_cut_at_a_line_end_is_truncated_by_the_row_count(run):
    data = run / "data.csv"
    lines = data.read_text().splitlines(keepends=True)
    data.write_text("".join(lines[:100]))
    ds = load(run)
    assert ds.state == "truncated" and not ds.truncated and ds.n_rows == 99


@pytest.mark.parametrize("outcome", ["interrupted", "terminated", "aborted"])
def test_runs_cut_short_are_interrupted(run, capsys, outcome):
    _meta(run, outcome=outcome, error="KeyboardInterrupt" if outcome == "interrupted" else None)
    ds = load(run)
    assert ds.state == "interrupted" and outcome in ds.state_reason
    code, _, err = _replay(capsys, run)
    assert code == 4 and "is interrupted" in err


def test_a_run_never_closed_is_killed(run, capsys):
    _meta(run, outcome="running", end_utc=None)
    ds = load(run)
    assert ds.state == "killed" and "never closed" in ds.state_reason
    assert _replay(capsys, run)[0] == 4


def test_meta_json_that_is_not_an_object_is_corrupt(run, capsys):
    (run / "meta.json").write_text("[1, 2, 3]")
    with pytest.raises(DatasetError, match="expected a JSON object, got a JSON list") as e:
        load(run)
    assert e.value.state == "corrupt"
    assert classify(run)[0] == "corrupt"
    code, _, err = _replay(capsys, run)
    assert code == 4 and "corrupt dataset" in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_a_table_missing_a_dictionary_column_is_corrupt(run, capsys):
    data = run / "data.csv"
    rows = [r.split(",") for r in data.read_text().splitlines()]
    k = rows[0].index("est_x_m")
    data.write_text("".join(",".join(r[:k] + r[k + 1 :]) + "\n" for r in rows))
    with pytest.raises(DatasetError, match=r"lacks column\(s\) est_x_m of the data dictionary"):
        load(run)
    code, _, err = _replay(capsys, run)
    assert code == 4 and "est_x_m" in err and "KeyError" not in err


def test_a_dictionary_without_a_run_column_and_unknown_columns_are_corrupt(run):
    doc = json.loads((run / "columns.json").read_text())
    doc["columns"] = [c for c in doc["columns"] if c["name"] != "ref_y_m"]
    (run / "columns.json").write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match="run table without column"):
        load(run)


def test_no_dataset_is_not_a_state(tmp_path):
    with pytest.raises(DatasetError, match="not a folder") as e:
        classify(tmp_path / "absent")
    assert e.value.state is None
    assert set(STATES) == {"complete", "interrupted", "killed", "truncated", "corrupt"}


def test_events_round_trip_with_counts_and_dictionary(tmp_path):
    with Recorder(tmp_path, "ev", columns=COLS) as rec:
        rec.write({"t_s": 0.0, "x_m": 1.0})
        rec.write_event("watchdog_trip", "coils off, 0.2 s", t_s=0.0, frame_index=0, count=2)
        rec.write_event("retry", "SET: attempt 2, after no reply")  # a comma in the detail
    ds = load(rec.path)
    assert ds.event_counts() == {"watchdog_trip": 2, "retry": 1}
    assert ds.meta["events"] == {"watchdog_trip": 2, "retry": 1}
    assert ds.events[0]["t_s"] == 0.0 and ds.events[1]["frame_index"] is None
    assert ds.events[1]["detail"] == "SET: attempt 2, after no reply"
    doc = json.loads((rec.path / "columns.json").read_text())
    assert [c["name"] for c in doc["events"]["columns"]] == [c.name for c in EVENT_COLUMNS]
    with pytest.raises(DatasetError, match="event kind"):
        Recorder(tmp_path, "bad", columns=COLS).write_event("Bad Kind")


def test_a_recorder_root_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(DatasetError, match="is a file: expected a folder"):
        Recorder(f, "r", columns=COLS)


def test_shipped_datasets_are_complete():
    for folder in sorted(SHIPPED.parent.glob("2*")):
        ds = load(folder)
        assert ds.state == "complete", folder
        assert np.all(np.diff(ds["frame_index"]) >= 1)


def test_a_dataset_without_its_data_dictionary_is_corrupt_and_not_replayed(run, capsys):
    (run / "columns.json").unlink()
    with pytest.raises(DatasetError, match=r"columns\.json, the data dictionary, is missing") as e:
        load(run)
    assert e.value.state == "corrupt" and classify(run)[0] == "corrupt"
    code, out, err = _replay(capsys, run)
    assert code == 4 and out == "" and "columns.json" in err
    assert len(err.strip().splitlines()) == 1


def test_calibrate_refuses_a_tracking_run_and_writes_nothing_into_it(run, capsys):
    code = main(["rig", "calibrate", "--dataset", str(run)])
    err = capsys.readouterr().err
    assert code == 2 and "not a calibration run" in err and "rig calibrate --sim" in err
    assert len(err.strip().splitlines()) == 1
    assert not (run / "calibration.json").exists()
    _meta(run, kind="sweep")  # any other kind: named
    assert main(["rig", "calibrate", "--dataset", str(run)]) == 2
    assert "kind = 'sweep'" in capsys.readouterr().err
    assert main(["rig", "calibrate", "--dataset", str(run.parent / "absent")]) == 2
    assert "no dataset" in capsys.readouterr().err
