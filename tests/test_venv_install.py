"""tools/venv_install.py: uv installs the venv as pip is configured, or pip does it.

The translation is checked setting by setting against what pip and uv document, the choice
between the two installers with a recording stand-in for the processes, and the whole route
against pip itself: pip, told by a configuration file to take packages only from a folder,
lists its settings; uv, given their translation, installs a wheel of that folder into another
venv, and only there.
"""

from __future__ import annotations

import base64
import hashlib
import importlib.util
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("venv_install", ROOT / "tools" / "venv_install.py")
vi = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = vi  # dataclasses look their module up there
_spec.loader.exec_module(vi)


MACHINE = """\
global.cert='/etc/ssl/certs/ca-certificates.crt'
global.constraint='/etc/xdg/pip/constraints.txt'
global.extra-index-url='file:///opt/pypi/simple file:///opt/pypi-more/simple'
global.find-links='/opt/wheels'
:env:.cert='/etc/ssl/certs/ca-certificates.crt'
:env:.default-timeout='180'
:env:.disable-pip-version-check='1'
:env:.find-links='/opt/wheels'
"""
"""``pip config list`` as this workplace's machines print it."""


def test_a_machines_pip_settings_become_uv_options():
    s = vi.uv_settings(vi.parse_pip_config(MACHINE))
    assert s.args == (
        "--constraint", "/etc/xdg/pip/constraints.txt",
        "--extra-index-url", "file:///opt/pypi/simple",
        "--extra-index-url", "file:///opt/pypi-more/simple",
        "--find-links", "/opt/wheels",
        "--index-strategy", "unsafe-best-match",
    )  # fmt: skip
    assert s.env == {
        "SSL_CERT_FILE": "/etc/ssl/certs/ca-certificates.crt",
        "UV_HTTP_TIMEOUT": "180",
    }
    assert s.untranslated == ()


def test_the_value_pip_obeys_is_the_one_handed_on():
    # environment over the install command's section over the global one; a section of
    # another command is not pip install's
    text = (
        "global.index-url='https://a.example/simple'\n"
        "install.index-url='https://b.example/simple'\n"
        "global.find-links='/g'\n"
        ":env:.find-links='/e1 /e2'\n"
        "download.extra-index-url='https://c.example/simple'\n"
    )
    s = vi.uv_settings(vi.parse_pip_config(text))
    assert s.args == (
        "--find-links", "/e1", "--find-links", "/e2",
        "--index-url", "https://b.example/simple",
        "--index-strategy", "unsafe-best-match",
    )  # fmt: skip


def test_one_index_needs_no_index_strategy_and_switches_follow_their_value():
    text = (
        "global.index-url='https://a.example/simple'\nglobal.no-index='false'\nglobal.pre='yes'\n"
    )
    s = vi.uv_settings(vi.parse_pip_config(text))
    assert s.args == ("--index-url", "https://a.example/simple", "--prerelease=allow")
    proxy = vi.uv_settings(vi.parse_pip_config("global.proxy='http://p:3128'\n"))
    assert proxy.env == {"HTTPS_PROXY": "http://p:3128", "HTTP_PROXY": "http://p:3128"}
    assert vi.uv_settings({}).args == ()


def test_a_setting_uv_cannot_take_is_named():
    text = "global.only-binary=':all:'\n:env:.no-build-isolation='1'\nglobal.quiet='1'\n"
    s = vi.uv_settings(vi.parse_pip_config(text))
    assert s.untranslated == (":env:.no-build-isolation", "global.only-binary")


def test_a_value_is_read_as_python_prints_it():
    cfg = vi.parse_pip_config("""global.find-links="/it's here"\n\n""")
    assert cfg == {"find-links": {"global": "/it's here"}}


@pytest.mark.parametrize(
    "line", ["find-links='/x'", "global.find-links=/x", "global.find-links", ".k='v'", "g.k=3"]
)
def test_a_line_that_is_not_a_setting_is_refused_by_name(line):
    with pytest.raises(vi.PipConfigError, match=r"expected section\.key") as err:
        vi.parse_pip_config(line)
    assert isinstance(err.value, ValueError) and repr(line) in str(err.value)


def test_main_needs_an_interpreter_and_a_requirement(capsys):
    assert vi.main([sys.executable]) == 2
    assert "usage" in capsys.readouterr().err


class _Runs:
    """Stands in for ``subprocess.run``: answers each command by its first matching rule."""

    def __init__(self, rules):
        self.rules, self.calls = rules, []

    def __call__(self, cmd, **kw):
        self.calls.append((list(cmd), kw))
        text = " ".join(cmd)
        for needle, (code, out, err) in self.rules:
            if needle in text:
                return subprocess.CompletedProcess(cmd, code, out, err)
        return subprocess.CompletedProcess(cmd, 0, "", "")


def _install(monkeypatch, rules):
    runs = _Runs(rules)
    monkeypatch.setattr(vi.subprocess, "run", runs)
    code = vi.install("/venv/bin/python", ["-e", ".[test]"])
    return code, [c for c, _ in runs.calls], runs


PIP_FALLBACK = ["/venv/bin/python", "-m", "pip", "install", "--quiet", "-e", ".[test]"]


def test_uv_gets_the_translated_settings_and_the_interpreter(monkeypatch):
    code, cmds, runs = _install(
        monkeypatch,
        [("config list", (0, MACHINE, "")), ("find_uv_bin", (0, "/venv/bin/uv\n", ""))],
    )
    assert code == 0
    assert cmds[1] == [
        "/venv/bin/python",
        "-m",
        "pip",
        "install",
        "--quiet",
        "--upgrade",
        "pip",
        "uv",
    ]
    expected = vi.uv_settings(vi.parse_pip_config(MACHINE))
    uv_cmd, uv_kw = runs.calls[-1]
    assert uv_cmd == ["/venv/bin/uv", "pip", "install", "--quiet", "--python", "/venv/bin/python",
                      *expected.args, "-e", ".[test]"]  # fmt: skip
    assert uv_kw["env"]["UV_HTTP_TIMEOUT"] == "180"


@pytest.mark.parametrize(
    ("rules", "why"),
    [
        ([("config list", (1, "", "boom"))], "pip config list failed"),
        ([("config list", (0, "nonsense\n", ""))], "expected section.key"),
        ([("config list", (0, "global.no-binary=':all:'\n", ""))], "global.no-binary"),
        ([("upgrade pip uv", (1, "", "x\nERROR: no uv here\n"))], "ERROR: no uv here"),
        ([("find_uv_bin", (1, "", "ModuleNotFoundError"))], "not found"),
    ],
    ids=["config-fails", "config-unreadable", "untranslatable", "uv-not-installable", "uv-missing"],
)
def test_pip_installs_when_uv_cannot_and_says_why(monkeypatch, capsys, rules, why):
    code, cmds, _ = _install(monkeypatch, rules)
    assert code == 0 and cmds[-1] == PIP_FALLBACK
    assert not any("uv" == Path(c[0]).name for c in cmds)
    err = capsys.readouterr().err
    assert "installing with pip" in err and why in err


def test_a_failing_uv_install_is_the_exit_code(monkeypatch):
    code, cmds, _ = _install(
        monkeypatch,
        [("config list", (0, "", "")), ("find_uv_bin", (0, "/venv/bin/uv", "")),
         ("uv pip install", (1, "", "no solution"))],
    )  # fmt: skip
    assert code == 1 and cmds[-1][:3] == ["/venv/bin/uv", "pip", "install"]


def _wheel(folder: Path, name: str, version: str) -> Path:
    """A pure-Python wheel of one module ``name`` (``VALUE = version``), RECORD included."""
    dist = f"{name}-{version}.dist-info"
    files = {
        f"{name}.py": f"VALUE = {version!r}\n",
        f"{dist}/METADATA": f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n",
        f"{dist}/WHEEL": "Wheel-Version: 1.0\nGenerator: test\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
    }
    record = []
    for path, text in files.items():
        digest = base64.urlsafe_b64encode(hashlib.sha256(text.encode()).digest()).rstrip(b"=")
        record.append(f"{path},sha256={digest.decode()},{len(text.encode())}")
    files[f"{dist}/RECORD"] = "\n".join([*record, f"{dist}/RECORD,,"]) + "\n"
    out = folder / f"{name}-{version}-py3-none-any.whl"
    with zipfile.ZipFile(out, "w") as zf:
        for path, text in files.items():
            zf.writestr(path, text)
    return out


@pytest.mark.slow  # a venv and three pip processes: a few seconds
@pytest.mark.skipif(importlib.util.find_spec("uv") is None, reason="uv is not installed")
def test_uv_installs_from_where_pip_is_told_to_look(tmp_path):
    wheels = tmp_path / "wheels"
    wheels.mkdir()
    _wheel(wheels, "mc_probe", "1.0")
    _wheel(wheels, "mc_probe", "2.0")
    conf = tmp_path / "pip.conf"
    conf.write_text(f"[global]\nno-index = true\nfind-links = {wheels}\n")
    # a venv whose pip and uv are this environment's (no download), through a .pth line
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    purelib = Path(subprocess.check_output([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], text=True).strip())  # fmt: skip
    (purelib / "_test_env.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PIP_", "VIRTUAL_ENV"))}
    env |= {"PIP_CONFIG_FILE": str(conf), "UV_CACHE_DIR": str(tmp_path / "uv-cache")}
    out = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "venv_install.py"), str(py), "mc_probe<2"],
        env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "installing with pip" not in out.stderr  # uv did it
    assert (purelib / "mc_probe.py").read_text() == "VALUE = '1.0'\n"
    assert importlib.util.find_spec("mc_probe") is None  # not in this environment
