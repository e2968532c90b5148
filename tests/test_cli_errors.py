"""The command line's errors and help: one-line messages naming the argument, the value and
what is expected; ``--help`` with a description per sub-command and every option's help and
default."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from magcarrier.cli import EXIT_CODES, build_parser, join_negative_values, main, plain
from magcarrier.cli.rig import _run_name
from magcarrier.rig.run.dataset import Recorder


def _err(capsys, argv):
    """Exit code and stderr of ``magcarrier argv`` (argparse errors included)."""
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    return code, capsys.readouterr().err


def test_negative_numbers_are_values_not_options():
    assert join_negative_values(["--speed", "-250e-6", "--json"]) == ["--speed=-250e-6", "--json"]
    assert join_negative_values(["--speed", "-.5", "--x", "-1E3"]) == ["--speed=-.5", "--x=-1E3"]
    assert join_negative_values(["--json", "-h"]) == ["--json", "-h"]  # not a number
    assert join_negative_values(["--a=-1", "-5"]) == ["--a=-1", "-5"]


@pytest.mark.parametrize(
    ("argv", "text"),
    [
        (["simulate", "--scene", "paper", "--speed", "-250e-6"], "--speed = -0.00025 is out"),
        (["rig", "run", "--sim", "--scene", "paper", "--speed", "-250e-6"], "--speed must be > 0"),
        (["simulate", "--scene", "paper", "--speed", "1e-3", "--seed=-1"], "--seed must be an"),
        (["plan", "paper", "--seed", "-3"], "--seed must be an integer >= 0, got '-3'"),
        *[
            (["simulate", "--scene", "paper", "--speed", "1e-3", "--latency-frames", v], t)
            for v, t in [
                ("-1", "--latency-frames must be an integer >= 0, got '-1'"),
                ("11", "--latency-frames must be an integer <= 10, got '11'"),
                ("1.5", "--latency-frames must be an integer >= 0, got '1.5'"),
            ]
        ],
        (["simulate", "--scene", "paper", "--speed", "1e-3", "--settle", "-1"], "--settle"),
        (["figures", "--kernel", "k", "--jobs", "0"], "--jobs must be an integer >= 1, got '0'"),
        (["figures", "--kernel", "k", "--jobs", "two"], "--jobs must be an integer >= 1"),
    ],
)
def test_bad_numbers_name_the_flag(capsys, argv, text):
    code, err = _err(capsys, argv)
    assert code == 2 and text in err and "Traceback" not in err
    assert "expected one argument" not in err


@pytest.mark.parametrize(
    ("content", "text"),
    [
        (b"\xef\xbb\xbf{}", "byte-order mark"),
        (b"\x00\x01binary", "binary data"),
        (b"{not json", "not a gain file: not valid JSON"),
    ],
)
def test_bad_gain_files_name_the_file(capsys, tmp_path, content, text):
    f = tmp_path / "gains.json"
    f.write_bytes(content)
    code, err = _err(capsys, ["simulate", "--scene", "paper", "--speed", "1e-3", "--gains", str(f)])
    assert code == 2 and f"--gains {f}" in err and text in err
    assert len(err.strip().splitlines()) == 1


def test_folders_where_files_are_expected(capsys, tmp_path):
    code, err = _err(capsys, ["simulate", "--scene", str(tmp_path), "--speed", "1e-3"])
    assert code == 2 and "is a folder" in err
    code, err = _err(capsys, ["simulate", "--scene", "paper", "--speed", "1e-3", "--gains", str(tmp_path)])  # fmt: skip
    assert code == 2 and "is a folder" in err
    code, err = _err(capsys, ["rig", "run", "--sim", "--scene", str(tmp_path), "--speed", "1e-3"])
    assert code == 2 and "is a folder" in err


def test_out_pointing_at_a_file(capsys, tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    code, err = _err(capsys, ["rig", "run", "--sim", "--scene", "straight", "--speed", "5e-4", "--out", str(f)])  # fmt: skip
    assert code == 2 and f"--out {f}: is a file, expected a folder" in err
    assert "Errno" not in err


def test_unicode_scene_names_make_valid_run_names(tmp_path, capsys):
    for scene in ("Straße – café", "血管", "a" * 80):
        name = _run_name(None, scene, "anpid")
        assert re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}", name) and name.endswith("-anpid")
        Recorder(tmp_path, name).close()  # the recorder takes it
    assert _run_name(None, "Straße – café", "pid") == "Strae-cafe-pid"
    code, err = _err(capsys, ["rig", "run", "--sim", "--scene", "straight", "--speed", "5e-4", "--name", "é"])  # fmt: skip
    assert code == 2 and "--name 'é'" in err


def _parsers(ap, path="magcarrier"):
    yield path, ap
    for action in ap._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, f"{path} {name}")


def test_help_has_descriptions_help_texts_defaults_and_no_markup():
    markup = re.compile(r"``|:[a-z]+:`|`")
    for path, ap in _parsers(build_parser()):
        assert ap.description, f"{path}: no description"
        text = ap.format_help()
        assert not markup.search(text), f"{path}: markup in --help"
        for action in ap._actions:
            if isinstance(action, argparse._SubParsersAction | argparse._HelpAction):
                continue
            assert action.help, f"{path} {action.option_strings or action.dest}: no help"
            shown = action.default not in (None, False, argparse.SUPPRESS)
            if shown and action.option_strings:
                fmt = ap._get_formatter()._get_help_string(action)
                assert "default" in fmt, f"{path} {action.option_strings}: default not shown"


def test_plain_strips_rst_roles():
    assert plain("see :func:`magcarrier.planning.scene.find_scene` and ``x``") == (
        "see magcarrier.planning.scene.find_scene and x"
    )
    assert plain(":class:`~magcarrier.rig.link.link.Status`") == "Status"


def test_exit_codes_are_documented_in_the_top_level_help():
    text = build_parser().format_help()
    for code in EXIT_CODES:
        assert f"{code} " in text


# -- where commands write ----------------------------------------------------------------

SHIPPED_RUN = sorted(Path(__file__).resolve().parents[1].glob("data/rig/2*"))[0]
SIMULATE = ["simulate", "--scene", "straight", "--speed", "1e-3", "--settle", "0.3"]


@pytest.mark.parametrize(
    ("argv", "text"),
    [
        (["plan", "paper", "--plot", "{folder}"], "--plot {folder}: is a folder, expected a file"),
        (["plan", "paper", "--plot", "{tmp}/p"], "--plot {tmp}/p: expected a file name ending in .png"),
        ([*SIMULATE, "--trace", "{folder}"], "--trace {folder}: is a folder"),
        ([*SIMULATE, "--trace", "{tmp}/run.txt"], "expected a file name ending in .csv"),
        (["plan", "paper", "--plot", "{file}/x.png"], "{file} is a file, not a folder"),
        (["rig", "replay", str(SHIPPED_RUN), "--plot", "{folder}"], "--plot {folder}: is a folder"),
        (["rig", "calibrate", "--field", "x.csv", "--output", "{folder}"], "--output {folder}: is a"),
        (["rig", "calibrate", "--field", "x.csv", "--output", "{tmp}/c.txt"], "ending in .json"),
        (["sweep", "quick", "--out", "{file}"], "not a folder"),
        (["rig", "run", "--sim", "--scene", "straight", "--speed", "5e-4", "--out", "{file}/runs"],
         "{file} is a file, not a folder"),
    ],
)  # fmt: skip
def test_output_paths_are_checked_before_any_work(capsys, tmp_path, argv, text):
    folder, file = tmp_path / "figs", tmp_path / "afile"
    folder.mkdir()
    file.write_text("x")
    fill = {"folder": folder, "file": file, "tmp": tmp_path}
    code, err = _err(capsys, [a.format(**fill) for a in argv])
    assert code == 2 and text.format(**fill) in err and len(err.strip().splitlines()) == 1
    # nothing written beside the folder or below the file
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "figs"]
    assert list(folder.iterdir()) == []


def test_missing_folders_are_created_and_every_file_written_is_named(capsys, tmp_path):
    plot = tmp_path / "new" / "sub" / "p.png"
    assert main(["plan", "straight", "--plot", str(plot)]) == 0
    err = capsys.readouterr().err
    assert f"figure: {plot} (created {tmp_path / 'new'}, {tmp_path / 'new' / 'sub'})" in err
    assert plot.read_bytes()[:4] == b"\x89PNG"
    trace = tmp_path / "t" / "run.csv"
    assert main([*SIMULATE, "--trace", str(trace)]) == 0
    assert f"trace: {trace} (created {tmp_path / 't'})" in capsys.readouterr().err
    assert [p.name for p in trace.parent.iterdir()] == ["run.csv"]  # exactly there, no sibling
    again = main([*SIMULATE, "--trace", str(trace), "--json"])  # JSON stays alone on stdout
    out = capsys.readouterr()
    assert again == 0 and out.out.count("\n") == 1 and f"trace: {trace}" in out.err


def test_usage_errors_are_one_line_with_where_the_help_is(capsys):
    code, err = _err(capsys, ["simulate", "--scene", "paper"])
    assert code == 2 and err.count("\n") == 1 and "usage:" not in err
    assert "required: --speed" in err and "(see magcarrier simulate --help)" in err


def test_help_texts_say_what_the_command_offers():
    parsers = dict(_parsers(build_parser()))
    calibrate = parsers["magcarrier rig calibrate"].format_help()
    assert "give --gains" not in calibrate and "--gains" not in calibrate
    assert "give --gains" in parsers["magcarrier rig run"].format_help()
    plan_help = parsers["magcarrier plan"].format_help()
    assert "fmm" in plan_help and "grid" in plan_help and "plan a path with APF" not in plan_help
    assert "--planner" in parsers["magcarrier simulate"].format_help()


@pytest.mark.parametrize(
    ("argv", "text"),
    [
        (["plan", "paper", "--planner", "fmm", "--escape", "none"], "--planner apf only"),
        (["plan", "paper", "--planner", "grid", "--seed", "3"], "--planner apf only"),
        ([*SIMULATE, "--controller", "mpc", "--gains", "x.json"], "the MPC takes no gain file"),
        ([*SIMULATE, "--noise-um", "inf"], "--noise-um = inf"),
        ([*SIMULATE, "--seed", str(2**70)], "--seed must be an integer <= 9223372036854775807"),
    ],
)
def test_options_that_would_be_ignored_or_overflow_are_refused(capsys, argv, text):
    code, err = _err(capsys, argv)
    assert code == 2 and text in err and len(err.strip().splitlines()) == 1


def test_rig_datasets_go_to_the_user_data_folder_outside_a_checkout(monkeypatch, tmp_path, capsys):
    from magcarrier.cli.paths import RIG_OUT_CHECKOUT, default_rig_out, rig_out, user_rig_dir

    assert default_rig_out(None) == (Path(RIG_OUT_CHECKOUT), False)  # this checkout
    assert default_rig_out("x") == (Path("x"), False)
    monkeypatch.setattr("magcarrier.resources.source_root", lambda: None)
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path / "xdg"))
    assert user_rig_dir() == tmp_path / "xdg" / "magcarrier" / "rig"
    assert rig_out(None) == tmp_path / "xdg" / "magcarrier" / "rig"
    assert f"datasets go to {tmp_path / 'xdg' / 'magcarrier' / 'rig'}" in capsys.readouterr().err
    monkeypatch.setenv("XDG_DATA_HOME", "relative/ignored")  # the XDG rule: absolute only
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert user_rig_dir() == tmp_path / "home" / ".local" / "share" / "magcarrier" / "rig"


def test_folders_that_cannot_be_written_are_refused(monkeypatch, tmp_path):
    import os

    from magcarrier.cli.paths import PLOT, check_output_file, check_output_folder
    from magcarrier.exceptions import CommandError

    monkeypatch.setattr(os, "access", lambda path, mode: False)  # as for a user without rights
    with pytest.raises(CommandError, match=r"folder .* is not writable"):
        check_output_file("--plot", tmp_path / "p.png", PLOT)
    with pytest.raises(CommandError, match=r"folder .* is not writable"):
        check_output_folder("--out", tmp_path)
    with pytest.raises(CommandError, match=r"folder .* is not writable"):
        check_output_folder("--out", tmp_path / "new")
