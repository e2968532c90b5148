"""The run recorder and loader: round trip, metadata life cycle, SIGKILL survival."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import magcarrier.rig
from magcarrier.rig.run.dataset import (
    RUN_COLUMNS,
    Column,
    DatasetError,
    Recorder,
    archive,
    load,
    write_json_atomic,
)

COLS = (Column("t_s", "s", "time"), Column("x_m", "m", "position"), Column("n", "1", "count"))


def test_round_trip_with_missing_values(tmp_path):
    rows = [{"t_s": 0.0, "x_m": 1e-3, "n": 1}, {"t_s": 0.1, "x_m": None, "n": 2}, {"t_s": 0.2}]
    with Recorder(tmp_path, "rt", {"scene": "paper"}, columns=COLS) as rec:
        for r in rows:
            rec.write(r)
    ds = load(rec.path)
    assert ds.n_rows == 3 and ds.complete and ds.outcome == "completed"
    np.testing.assert_array_equal(ds["t_s"], [0.0, 0.1, 0.2])
    assert ds["x_m"][0] == 1e-3 and math.isnan(ds["x_m"][1]) and math.isnan(ds["n"][2])
    assert ds.meta["scene"] == "paper" and ds.meta["rows"] == 3
    assert ds.dictionary["x_m"] == {"unit": "m", "description": "position"}
    assert not ds.truncated
    # the package-level loader is the same function
    assert magcarrier.rig.load(rec.path / "data.csv").n_rows == 3


@pytest.mark.slow
@given(
    st.lists(st.floats(allow_nan=False, allow_infinity=False, width=64), min_size=1, max_size=30)
)
def test_floats_survive_to_nine_significant_digits(tmp_path_factory, xs):
    root = tmp_path_factory.mktemp("h")
    with Recorder(root, "h", columns=COLS, fsync_period_s=10) as rec:
        for x in xs:
            rec.write({"x_m": x})
    got = load(rec.path)["x_m"]
    np.testing.assert_allclose(got, xs, rtol=1e-8, atol=0)


def test_folder_name_and_meta_life_cycle(tmp_path):
    rec = Recorder(tmp_path, "paper-58um", {"controller": {"kind": "anpid"}})
    assert rec.path.parent == tmp_path
    stamp, name = rec.path.name.split("-", 1)
    assert name == "paper-58um" and len(stamp) == 16 and stamp.endswith("Z")
    meta = json.loads((rec.path / "meta.json").read_text())
    assert meta["outcome"] == "running" and meta["end_utc"] is None
    assert meta["package_version"] == magcarrier.__version__
    assert "git_commit" in meta and meta["controller"] == {"kind": "anpid"}
    rec.update_meta(firmware_version="1.0")
    rec.write({"t_s": 0.0, "found": True})
    rec.close("aborted", error="link lost")
    meta = json.loads((rec.path / "meta.json").read_text())
    assert meta["outcome"] == "aborted" and meta["error"] == "link lost"
    assert meta["firmware_version"] == "1.0" and meta["end_utc"] and meta["rows"] == 1
    ds = load(rec.path)
    assert set(ds.columns) == {c.name for c in RUN_COLUMNS}
    assert set(ds.dictionary) == {c.name for c in RUN_COLUMNS}
    assert ds["found"][0] == 1.0
    assert rec.close() == rec.path  # closing twice is a no-op


def test_two_runs_in_the_same_second_get_distinct_folders(tmp_path):
    a = Recorder(tmp_path, "same", columns=COLS)
    b = Recorder(tmp_path, "same", columns=COLS)
    assert a.path != b.path
    a.close()
    b.close()


def test_exception_in_block_records_aborted(tmp_path):
    with pytest.raises(RuntimeError), Recorder(tmp_path, "boom", columns=COLS) as rec:
        rec.write({"t_s": 1.0})
        raise RuntimeError("camera died")
    ds = load(rec.path)
    assert ds.outcome == "aborted" and "camera died" in ds.meta["error"] and ds.n_rows == 1


def test_every_run_column_has_unit_and_description():
    names = [c.name for c in RUN_COLUMNS]
    assert len(names) == len(set(names))
    for c in RUN_COLUMNS:
        assert c.unit and len(c.description) > 10
        if c.name.endswith("_m"):
            assert c.unit == "m", c
        if c.name.endswith("_A"):
            assert c.unit == "A", c


def test_atomic_json_never_leaves_a_partial_file(tmp_path):
    p = write_json_atomic(tmp_path / "m.json", {"a": np.float64(1.5), "b": float("nan")})
    assert json.loads(p.read_text()) == {"a": 1.5, "b": None}
    assert [q.name for q in tmp_path.iterdir()] == ["m.json"]


@pytest.mark.parametrize("name", ["", "../up", "a b", "-lead", "x" * 65, 3])
def test_bad_run_names(tmp_path, name):
    with pytest.raises(DatasetError, match="run name"):
        Recorder(tmp_path, name)


def test_write_errors(tmp_path):
    rec = Recorder(tmp_path, "w", columns=COLS)
    with pytest.raises(DatasetError, match="unknown column"):
        rec.write({"nope": 1.0})
    rec.close()
    with pytest.raises(DatasetError, match="closed"):
        rec.write({"t_s": 1.0})
    with pytest.raises(DatasetError, match="fsync_period_s"):
        Recorder(tmp_path, "w", columns=COLS, fsync_period_s=-1)
    with pytest.raises(DatasetError, match="unique"):
        Recorder(tmp_path, "w", columns=COLS + COLS[:1])


def test_load_errors(tmp_path):
    with pytest.raises(DatasetError, match="not a folder"):
        load(tmp_path / "absent")
    with pytest.raises(DatasetError, match=r"meta\.json is missing"):
        load(tmp_path)
    rec = Recorder(tmp_path, "bad", columns=COLS)
    rec.write({"t_s": 1.0})
    rec.close()
    (rec.path / "meta.json").write_text("{not json")
    with pytest.raises(DatasetError, match="unreadable"):
        load(rec.path)
    write_json_atomic(rec.path / "meta.json", {"outcome": "completed"})
    (rec.path / "data.csv").write_text("t_s,x_m,n\n1,2\n3,4,5\n")
    with pytest.raises(DatasetError, match="row 2 has 2 cells"):
        load(rec.path)
    (rec.path / "data.csv").write_text("t_s,x_m,n\n1,abc,3\n")
    with pytest.raises(DatasetError, match="non-numeric"):
        load(rec.path)
    (rec.path / "data.csv").write_text("")
    with pytest.raises(DatasetError, match="no header"):
        load(rec.path)


def test_partial_last_line_is_dropped(tmp_path):
    rec = Recorder(tmp_path, "cut", columns=COLS)
    rec.write({"t_s": 1.0, "x_m": 2.0, "n": 3})
    rec.close()
    with (rec.path / "data.csv").open("a") as fh:
        fh.write("2.0,3.1")  # a row cut by a kill, no newline
    ds = load(rec.path)
    assert ds.truncated and ds.n_rows == 1


def test_frames_saved_when_asked(tmp_path):
    with Recorder(
        tmp_path, "fr", columns=(*COLS, Column("frame_index", "1", "frame")), save_frames=True
    ) as rec:
        img = np.full((8, 10, 3), 77, np.uint8)
        rec.write({"frame_index": 5}, frame=img)
    ds = load(rec.path)
    import cv2

    np.testing.assert_array_equal(cv2.imread(str(ds.frame_path(5))), img)


CHILD = textwrap.dedent(
    """
    import sys
    from magcarrier.rig.run.dataset import Recorder
    rec = Recorder(sys.argv[1], "killed", {"scene": "paper"}, fsync_period_s=3600)
    k = 0
    while True:
        rec.write({"t_s": k / 30, "frame_index": k, "est_x_m": 1e-6 * k, "latency_s": 1e-3})
        print(k, flush=True)
        k += 1
    """
)


def test_sigkill_loses_at_most_the_row_in_flight(tmp_path):
    """Kill -9 the writer mid-stream: every row it had written is on disk and loads."""
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(tmp_path)], stdout=subprocess.PIPE, text=True
    )
    try:
        acknowledged = -1
        for line in proc.stdout:
            acknowledged = int(line)
            if acknowledged >= 200:
                break
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    (folder,) = list(tmp_path.iterdir())
    ds = load(folder)
    assert ds.outcome == "running" and not ds.complete  # killed: never closed
    assert ds.n_rows >= acknowledged + 1
    np.testing.assert_array_equal(ds["frame_index"], np.arange(ds.n_rows))
    np.testing.assert_allclose(ds["est_x_m"], 1e-6 * np.arange(ds.n_rows))


def test_archive_round_trip_and_refuses_open_runs(tmp_path):
    rec = Recorder(tmp_path, "arch", columns=COLS)
    for k in range(50):
        rec.write({"t_s": k / 30, "x_m": 1e-6 * k, "n": k})
    with pytest.raises(DatasetError, match="still running"):
        archive(rec.path)
    rec.close()
    before = load(rec.path)
    gz = archive(rec.path)
    assert gz.name == "data.csv.gz" and not (rec.path / "data.csv").exists()
    after = load(rec.path)
    for k in before.columns:
        np.testing.assert_array_equal(before[k], after[k])
    with pytest.raises(DatasetError, match=r"no data\.csv"):
        archive(rec.path)
    gz.write_bytes(b"not gzip")
    with pytest.raises(DatasetError, match="unreadable"):
        load(rec.path)
