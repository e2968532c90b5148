"""Issue 11: one-line messages naming the argument, the value and what is expected;
``--help`` with a description per sub-command and every option's help and default."""

from __future__ import annotations

import argparse
import re

import pytest

from magcarrier.cli import EXIT_CODES, build_parser, join_negative_values, main, plain
from magcarrier.cli.rig import _run_name
from magcarrier.rig.dataset import Recorder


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
        (["simulate", "--scene", "paper", "--speed", "-250e-6"], "--speed = -0.00025 m/s"),
        (["rig", "run", "--sim", "--scene", "paper", "--speed", "-250e-6"], "--speed must be > 0"),
        (["simulate", "--scene", "paper", "--speed", "1e-3", "--seed=-1"], "--seed must be an"),
        (["plan", "paper", "--seed", "-3"], "--seed must be an integer >= 0, got '-3'"),
        (["simulate", "--scene", "paper", "--speed", "1e-3", "--settle", "-1"], "--settle"),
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
        (b"{not json", "expected a JSON gain file"),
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
    assert plain(":class:`~magcarrier.rig.link.Status`") == "Status"


def test_exit_codes_are_documented_in_the_top_level_help():
    text = build_parser().format_help()
    for code in EXIT_CODES:
        assert f"{code} " in text
