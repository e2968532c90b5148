"""Fuzzing the command line: options and file formats (gains, scenes, sweep specs, calibration
files, rig datasets, gaussmeter tables).

Every input must end with an exit code of :data:`magcarrier.cli.EXIT_CODES` and either a
result (stdout) or exactly one line on stderr; never a traceback (an exception out of
``main``), a run over its time budget, or a silent default (where a result can be checked
against the input: the gains a run used are the file's, the planned scene is the file's,
a sweep has its spec's runs, a replayed dataset its rows).

The CLI runs in-process (``magcarrier.cli.main``) on small sizes, each example under a
wall-clock budget (SIGALRM). ``derandomize=True``: the same examples on every run, so CI
is stable; the example counts keep the file under a minute.
"""

from __future__ import annotations

import contextlib
import gzip
import io
import itertools
import json
import shutil
import signal
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from magcarrier.cli import EXIT_CODES, main

pytestmark = pytest.mark.slow

BUDGET_S = 30.0
"""Wall-clock budget of one CLI call, s (the slowest valid example takes a few seconds)."""

SHIPPED = sorted(Path(__file__).resolve().parents[1].glob("data/rig/2*"))[0]

FUZZ = settings(
    derandomize=True,
    deadline=None,
    max_examples=80,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    database=None,
)


class _OverBudget(BaseException):
    """Raised by the alarm: the call ran over :data:`BUDGET_S`."""


class _ReachedRig(Exception):
    """Raised instead of starting the simulated rig: every check before it passed."""


def _alarm(signum, frame):
    raise _OverBudget


def cli(argv: list[str]) -> tuple[int, str, str]:
    """``magcarrier argv`` in-process: (exit code, stdout, stderr), checked against the rules."""
    out, err = io.StringIO(), io.StringIO()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, BUDGET_S)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as e:  # argparse: usage errors and --help
                code = e.code if isinstance(e.code, int) else 2
            except _ReachedRig:
                code = 0
                print("reached the rig", file=out)
    except _OverBudget:
        pytest.fail(f"over the {BUDGET_S:g} s budget: magcarrier {' '.join(argv)}")
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    stdout, stderr = out.getvalue(), err.getvalue()
    lines = [x for x in stderr.splitlines() if x.strip()]
    where = (
        f"magcarrier {' '.join(argv)} -> {code}\nstdout: {stdout[:500]}\nstderr: {stderr[:2000]}"
    )
    assert code in EXIT_CODES, where
    assert "Traceback" not in stderr, where
    if code == 2:  # bad input: one line, naming the command
        assert len(lines) == 1 and lines[0].startswith("magcarrier"), where
    else:
        assert stdout.strip() or len(lines) == 1, where
    return code, stdout, stderr


@pytest.fixture(scope="module")
def tmp():
    folder = Path(tempfile.mkdtemp(prefix="fuzz-cli-"))
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(scope="module")
def no_rig():
    """``rig run --sim`` stops where the simulated rig would start (the checks are done)."""

    def reached(*args, **kwargs):
        raise _ReachedRig

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("magcarrier.cli.rig.open_sim_rig", reached)
        yield


# -- values ------------------------------------------------------------------------------

NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["1e308", "-1e308", "1e-308", "0", "-0", "nan", "inf", "abc", "", "1,5",
                     "0x10", "1e9", str(2**70), "-1"]),
)  # fmt: skip
JSON_SCALARS = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=8),
)
JSON_VALUES = st.recursive(
    JSON_SCALARS, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=6,
)  # fmt: skip


def _write(folder: Path, name: str, content: str | bytes) -> str:
    f = folder / name
    f.write_bytes(
        content if isinstance(content, bytes) else content.encode("utf-8", "surrogatepass")
    )
    return str(f)


# -- options -----------------------------------------------------------------------------


@FUZZ
@given(
    speed=st.one_of(st.sampled_from(["2e-3", "5e-3", "1e-2"]), NUMBERS),
    settle=st.one_of(st.sampled_from(["0", "0.3"]), NUMBERS),
    seed=st.one_of(st.integers(-3, 2**64).map(str), NUMBERS),
    extra=st.lists(
        st.sampled_from([["--noise-um", "inf"], ["--noise-um", "3"], ["--max-duration", "1e308"],
                         ["--max-duration", "0.5"], ["--max-memory-mb", "0.001"], ["--model", "full"],
                         ["--controller", "pid"], ["--controller", "mpc"], ["--planner", "grid"],
                         ["--no-meniscus"], ["--trace", "out.txt"], ["--bogus"]]),
        max_size=3,
    ),
)  # fmt: skip
def test_simulate_options(speed, settle, seed, extra):
    argv = ["simulate", "--scene", "straight", "--speed", speed, "--settle", settle,
            "--seed", seed, "--json", *itertools.chain(*extra)]  # fmt: skip
    code, out, _ = cli(argv)
    if code != 2:
        assert json.loads(out)["outcome"]


@FUZZ
@given(
    speed=st.one_of(st.sampled_from(["5e-4", "2e-5"]), NUMBERS),
    duration=st.one_of(st.none(), NUMBERS),
    lost=st.one_of(st.none(), NUMBERS),
    name=st.one_of(st.none(), st.text(max_size=70)),
    flags=st.lists(st.sampled_from([["--lockstep"], ["--pixel-size", "1e-6"], ["--truth", "x.json"],
                                    ["--port", "/dev/null"], ["--controller", "mpc"],
                                    ["--latency-frames", "11"], ["--core-factor", "-1"]]),
                   max_size=2),
)  # fmt: skip
def test_rig_run_options(no_rig, tmp, speed, duration, lost, name, flags):
    argv = ["rig", "run", "--sim", "--scene", "straight", "--speed", speed, "--out",
            str(tmp / "runs"), *itertools.chain(*flags)]  # fmt: skip
    for flag, value in (("--max-duration", duration), ("--lost-limit", lost), ("--name", name)):
        if value is not None:
            argv += [flag, value] if not value.startswith("-") else [f"{flag}={value}"]
    cli(argv)


# -- gain files --------------------------------------------------------------------------

GAIN_KEYS = st.sampled_from(["kp", "ki", "kd", "tf", "kpp", "Kp", "w1", "gamma1", "gain_max",
                             "derivative_on", "adaptation", "u_max", "bogus", ""])  # fmt: skip


@FUZZ
@given(
    kind=st.sampled_from(["pid", "npid", "anpid", "lqr", 3, None]),
    gains=st.dictionaries(GAIN_KEYS, st.one_of(st.floats(-50, 50), JSON_SCALARS), max_size=5),
    base=st.booleans(),
    raw=st.one_of(st.none(), st.binary(max_size=20), st.just("[]"), st.just('{"gains": 1}')),
)
def test_gain_files(tmp, kind, gains, base, raw):
    payload = {"kp": 20.0, "ki": 4.0, "kd": 0.05} if base else {}
    payload.update(gains)
    content = raw if raw is not None else json.dumps({"controller": kind, "gains": payload})
    f = _write(tmp, "gains.json", content)
    ctrl = kind if kind in ("pid", "npid", "anpid") else "pid"
    code, out, _ = cli(["simulate", "--scene", "straight", "--speed", "5e-3", "--settle", "0.2",
                        "--controller", ctrl, "--gains", f, "--json"])  # fmt: skip
    if code != 2:  # accepted: the run used the file's gains, not a default
        assert raw is None and isinstance(payload.get("kp"), int | float)
        assert json.loads(out)["gains"]["x"]["kp"]["initial"] == pytest.approx(payload["kp"])


@FUZZ
@given(
    layout=st.sampled_from(["bare", "params", "per-kind", "loop-unit"]),
    params=st.dictionaries(GAIN_KEYS, st.one_of(st.floats(-1e4, 1e4), JSON_SCALARS), max_size=4),
)
def test_rig_gain_files(no_rig, tmp, layout, params):
    doc = {
        "bare": params,
        "params": {"controller": "pid", "params": params},
        "per-kind": {"pid": params, "note": "x"},
        "loop-unit": {"controller": "pid", "gains": params},
    }[layout]
    f = _write(tmp, "rig_gains.json", json.dumps(doc))
    cli(["rig", "run", "--sim", "--scene", "straight", "--speed", "5e-4", "--controller", "pid",
         "--gains", f, "--out", str(tmp / "runs")])  # fmt: skip


# -- scenes ------------------------------------------------------------------------------

POINT = st.lists(st.one_of(st.floats(-6e-3, 6e-3), JSON_SCALARS), min_size=0, max_size=3)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float):
        return repr(v) if v == v and abs(v) != float("inf") else ("nan" if v != v else "inf")
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v if x is not None) + "]"
    return str(v)


@FUZZ
@given(
    name=st.one_of(st.text(max_size=10), st.integers()),
    start=POINT,
    goal=POINT,
    obstacles=st.lists(st.tuples(POINT, st.one_of(st.floats(-1e-3, 1e-3), JSON_SCALARS)), max_size=2),
    drop=st.sets(st.sampled_from(["name", "start", "goal"])),
    raw=st.one_of(st.none(), st.binary(max_size=30)),
)  # fmt: skip
def test_scene_files(tmp, name, start, goal, obstacles, drop, raw):
    entries = {"name": name, "start": start, "goal": goal}
    text = "".join(f"{k} = {_toml_value(v)}\n" for k, v in entries.items() if k not in drop)
    for center, radius in obstacles:
        if radius is not None:
            text += (
                f"[[obstacle]]\ncenter = {_toml_value(center)}\nradius = {_toml_value(radius)}\n"
            )
    f = _write(tmp, "scene.toml", raw if raw is not None else text)
    code, out, _ = cli(["plan", f, "--json"])
    if code in (0, 1):  # a planned scene is the file's
        assert json.loads(out)["scene"] == str(name)


# -- sweep specs -------------------------------------------------------------------------

SPEC = {
    "sweep": {"name": "f", "model": "paper", "seeds": 2, "settle_time": 0.2, "chunk_size": 2},
    "scenes": {"names": ["straight"]},
    "speeds": {"values": [5e-3]},
    "controllers": [{"name": "pid", "kind": "pid", "gains": "pid_tuned.json"}],
}
SPEC_CHANGES = st.sampled_from(
    [
        ("sweep", "seeds", 100_000_000), ("sweep", "seeds", [1, 2]), ("sweep", "seeds", 0),
        ("sweep", "base_seed", -1), ("sweep", "base_seed", 2**63), ("sweep", "settle_time", 1e308),
        ("sweep", "chunk_size", 0.5), ("sweep", "metrics", "reached"), ("sweep", "model", 3),
        ("sweep", "design", "latin"), ("sweep", "extra", 1), ("speeds", "values", [0.5]),
        ("speeds", "values", [1e-9]), ("speeds", "values", ["fast"]), ("scenes", "names", ["nowhere"]),
        ("scenes", "names", "straight"), ("scenes", "random", {"count": 1, "seed": 3}),
        ("scenes", "random", {"count": 10**6}), ("disturbances", "fps", [1e308]),
        ("disturbances", "latency_frames", [11]), ("disturbances", "noise_std", [-1.0]),
        ("disturbances", "brownian", [2]), ("disturbances", "wind", [1.0]),
        ("controllers", None, [{"name": "m", "kind": "mpc", "gains": "pid_tuned.json"}]),
        ("controllers", None, [{"name": "p", "kind": "pid", "gains": "nowhere.json"}]),
        ("controllers", None, {"name": "p"}), ("sweep", None, 5), ("disturbances", None, [1]),
    ]
)  # fmt: skip


def _toml(doc: dict) -> str:
    out = []
    for table, body in doc.items():
        if table == "controllers" and isinstance(body, list):
            for c in body:
                out.append(
                    "[[controllers]]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in c.items())
                )
        elif isinstance(body, dict):
            lines = []
            for k, v in body.items():
                if isinstance(v, dict):
                    inner = ", ".join(f"{a} = {_toml_value(b)}" for a, b in v.items())
                    lines.append(f"{k} = {{ {inner} }}\n")
                else:
                    lines.append(f"{k} = {_toml_value(v)}\n")
            out.append(f"[{table}]\n" + "".join(lines))
        else:
            out.insert(0, f"{table} = {_toml_value(body)}\n")
    return "\n".join(out)


@settings(FUZZ, max_examples=40)
@given(changes=st.lists(SPEC_CHANGES, max_size=2), raw=st.one_of(st.none(), st.binary(max_size=20)))
def test_sweep_specs(tmp, changes, raw):
    doc = json.loads(json.dumps(SPEC))
    for table, key, value in changes:
        if key is None:
            doc[table] = value
        else:
            if not isinstance(doc.get(table), dict):
                doc[table] = {}
            doc[table][key] = value
    f = _write(tmp, "spec.toml", raw if raw is not None else _toml(doc))
    out_dir = Path(tempfile.mkdtemp(dir=tmp))
    code, _, _ = cli(["sweep", f, "--out", str(out_dir), "--scheduler", "serial", "--quiet",
                      "--no-figures"])  # fmt: skip
    if code == 0:  # a finished sweep has its spec's runs
        import pandas as pd

        from magcarrier.sweep import load_spec

        assert len(pd.read_parquet(out_dir / "runs.parquet")) == load_spec(f).n_runs


# -- calibration files -------------------------------------------------------------------


@FUZZ
@given(
    doc=st.one_of(
        JSON_VALUES,
        st.fixed_dictionaries(
            {"format": st.sampled_from(["magcarrier-plant-calibration/1", "x"])},
            optional={
                "core_factors": st.one_of(JSON_VALUES, st.fixed_dictionaries({"value": JSON_VALUES})),
                "model_core_factor": st.one_of(JSON_VALUES, st.fixed_dictionaries({"value": JSON_VALUES})),
                "latency_frames": st.fixed_dictionaries({"value": JSON_VALUES}),
            },
        ),
    ),
    flag=st.sampled_from(["--calibration", "--truth"]),
)  # fmt: skip
def test_calibration_files(no_rig, tmp, doc, flag):
    f = _write(tmp, "cal.json", json.dumps(doc))
    cli(["rig", "run", "--sim", "--scene", "straight", "--speed", "5e-4", flag, f,
         "--out", str(tmp / "runs")])  # fmt: skip


@FUZZ
@given(
    header=st.sampled_from(["coil,distance_mm,current_A,field_mT", "coil,distance_mm", "", "a,b,c,d"]),
    rows=st.lists(st.lists(st.one_of(st.sampled_from(["+x", "-y", "7", "", "nan", "inf"]),
                                     st.floats(-10, 10).map(repr)), min_size=0, max_size=5),
                  max_size=4),
)  # fmt: skip
def test_gaussmeter_tables(tmp, header, rows):
    f = _write(tmp, "field.csv", header + "\n" + "".join(",".join(r) + "\n" for r in rows))
    cli(["rig", "calibrate", "--field", f, "--output", str(tmp / "field.calibration.json")])


# -- datasets ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def dataset(tmp):
    """A shipped run with its table uncompressed and cut to 200 rows (kept consistent)."""
    src = tmp / "src"
    shutil.copytree(SHIPPED, src)
    lines = gzip.decompress((src / "data.csv.gz").read_bytes()).decode().splitlines(keepends=True)
    (src / "data.csv").write_text("".join(lines[:201]))
    (src / "data.csv.gz").unlink()
    meta = json.loads((src / "meta.json").read_text())
    meta["rows"] = 200
    (src / "meta.json").write_text(json.dumps(meta))
    return src


DATASET_FAULTS = st.sampled_from(
    ["none", "no columns.json", "no meta.json", "no data.csv", "meta list", "meta outcome",
     "meta rows", "meta format", "meta kind", "columns garbage", "columns no list", "cut table",
     "bad cell", "extra column", "events garbage", "not utf-8", "empty table"]
)  # fmt: skip


def _fault(folder: Path, fault: str, value) -> None:
    meta = json.loads((folder / "meta.json").read_text())
    if fault == "no columns.json":
        (folder / "columns.json").unlink()
    elif fault == "no meta.json":
        (folder / "meta.json").unlink()
    elif fault == "no data.csv":
        (folder / "data.csv").unlink()
    elif fault == "meta list":
        (folder / "meta.json").write_text(json.dumps([value]))
    elif fault.startswith("meta "):
        meta[fault[5:]] = value
        (folder / "meta.json").write_text(json.dumps(meta))
    elif fault == "columns garbage":
        (folder / "columns.json").write_text(json.dumps(value))
    elif fault == "columns no list":
        (folder / "columns.json").write_text(json.dumps({"columns": value}))
    elif fault == "cut table":
        text = (folder / "data.csv").read_bytes()
        (folder / "data.csv").write_bytes(text[: len(text) // 3])
    elif fault == "bad cell":
        text = (folder / "data.csv").read_text().splitlines(keepends=True)
        text[5] = text[5].replace(",", f",{str(value)[:5]!s}x,", 1)
        (folder / "data.csv").write_text("".join(text))
    elif fault == "extra column":
        text = (folder / "data.csv").read_text().splitlines(keepends=True)
        (folder / "data.csv").write_text("".join(r.rstrip("\n") + ",1\n" for r in text))
    elif fault == "events garbage":
        (folder / "events.csv").write_text(f"{value}\n")
    elif fault == "not utf-8":
        (folder / "data.csv").write_bytes(b"\xff\xfe" + (folder / "data.csv").read_bytes())
    elif fault == "empty table":
        (folder / "data.csv").write_text("")


@settings(FUZZ, max_examples=120)
@given(faults=st.lists(DATASET_FAULTS, min_size=1, max_size=2), value=JSON_VALUES,
       command=st.sampled_from(["replay", "replay-incomplete", "calibrate"]))  # fmt: skip
def test_datasets(tmp, dataset, faults, value, command):
    folder = Path(tempfile.mkdtemp(dir=tmp)) / "run"
    shutil.copytree(dataset, folder)
    for fault in faults:
        with contextlib.suppress(FileNotFoundError, ValueError, IndexError, TypeError):
            _fault(folder, fault, value)
    if command == "calibrate":
        code, _, _ = cli(["rig", "calibrate", "--dataset", str(folder)])
        assert code != 0 and not (folder / "calibration.json").exists()  # a tracking run
        return
    argv = ["rig", "replay", str(folder)]
    code, out, _ = cli(argv + (["--allow-incomplete"] if command == "replay-incomplete" else []))
    if code == 0:  # replayed as complete: all its rows
        from magcarrier.rig.run.dataset import load

        ds = load(folder)
        assert ds.complete and f"({ds.n_rows} frames" in out
