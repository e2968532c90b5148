"""Install Python packages into the project's venv with uv, configured as pip is.

``make`` fills ``.venv`` with this script (``python tools/venv_install.py PYTHON REQ...``).
uv, a resolver and installer from PyPI, unpacks the wheels in parallel and compiles no
bytecode at install time (Python writes a module's cache when it first imports it, and the
Makefile's commands keep those caches): on 2 cores it installs the test environment in about
17 s where pip took about 70 s on one core, compiling all 12,000 modules as it went (uv's
``--compile-bytecode`` adds about 25 s on 2 cores for that; the tests import a third of them).

uv does not read pip's configuration. A machine may point pip at local indexes, a folder of
wheels and a constraints file (``pip config list`` shows them), so this script hands the same
settings to uv as options and environment variables (:func:`uv_settings`). A pip setting with
no uv equivalent here, or a uv that cannot be installed, makes it install with pip instead,
saying why in one line: the packages then come from where pip takes them, only more slowly.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field

LIST_KEYS = {
    "extra-index-url": "--extra-index-url",
    "find-links": "--find-links",
    "constraint": "--constraint",
    "trusted-host": "--allow-insecure-host",
}
"""pip settings that hold a whitespace-separated list, and the uv option each item goes to."""
VALUE_KEYS = {"index-url": "--index-url"}
"""pip settings with one value, and its uv option."""
ENV_KEYS = {
    "cert": ("SSL_CERT_FILE",),
    "timeout": ("UV_HTTP_TIMEOUT",),
    "default-timeout": ("UV_HTTP_TIMEOUT",),
    "proxy": ("HTTPS_PROXY", "HTTP_PROXY"),
}
"""pip settings that uv reads from environment variables."""
FLAG_KEYS = {"no-index": "--no-index", "pre": "--prerelease=allow"}
"""pip switches, and the uv option a true value turns on."""
IGNORED_KEYS = frozenset(
    {
        "disable-pip-version-check",
        "no-input",
        "quiet",
        "verbose",
        "progress-bar",
        "no-color",
        "root-user-action",
        "cache-dir",
        "no-cache-dir",
        "break-system-packages",
        "retries",
        "require-virtualenv",
        "no-python-version-warning",
        "config-file",
    }
)
"""pip settings that change how pip talks, not what it installs, and ``config-file`` (the
file named by ``PIP_CONFIG_FILE``, whose settings are listed with the others): not handed on."""
SECTIONS = (":env:", "install", "global")
"""Sections of ``pip config list`` in the order pip obeys them: environment variables, then
the install command's section, then the global one."""


class PipConfigError(ValueError):
    """A line of ``pip config list`` that is not ``section.key=value``."""


@dataclass(frozen=True)
class UvSettings:
    """What uv needs to install as pip is configured.

    Attributes
    ----------
    args : tuple of str
        Options for ``uv pip install``.
    env : dict of str to str
        Environment variables to set for uv.
    untranslated : tuple of str
        pip settings (``section.key``) that have no uv equivalent here; when there are any,
        the install is left to pip.
    """

    args: tuple[str, ...] = ()
    env: dict[str, str] = field(default_factory=dict)
    untranslated: tuple[str, ...] = ()


def parse_pip_config(text: str) -> dict[str, dict[str, str]]:
    """Parse the output of ``pip config list``.

    Parameters
    ----------
    text : str
        Lines ``section.key='value'`` (the value as Python prints a string).

    Returns
    -------
    dict of str to dict of str to str
        ``{key: {section: value}}``.

    Raises
    ------
    PipConfigError
        For a line that is not of that form, naming the line.
    """
    out: dict[str, dict[str, str]] = {}
    for line in text.splitlines():
        if not line.strip():
            continue
        name, sep, raw = line.partition("=")
        section, dot, key = name.rpartition(".")
        try:
            value = ast.literal_eval(raw) if sep else None
        except (ValueError, SyntaxError):
            value = None
        if not (dot and section and key) or not isinstance(value, str):
            raise PipConfigError(
                f"pip config line {line!r}: expected section.key='value' "
                "(as pip config list prints it)"
            )
        out.setdefault(key, {})[section] = value
    return out


def _truthy(value: str) -> bool:
    return value.strip().lower() in {"1", "true", "yes", "on"}


def uv_settings(config: dict[str, dict[str, str]]) -> UvSettings:
    """Translate pip's settings into uv's.

    For each setting the value pip obeys is taken (:data:`SECTIONS`, first found). When
    pip has more than its default index (extra indexes or find-links), uv is told to pick
    the best version across all of them, as pip does (``--index-strategy
    unsafe-best-match``; uv's default takes a package from the first index that has it).

    Parameters
    ----------
    config : dict
        ``{key: {section: value}}`` (:func:`parse_pip_config`).

    Returns
    -------
    UvSettings
        The options and environment, and the settings left untranslated.
    """
    args: list[str] = []
    env: dict[str, str] = {}
    untranslated: list[str] = []
    for key in sorted(config):
        by_section = config[key]
        section = next((s for s in SECTIONS if s in by_section), None)
        if section is None:  # a section of another pip command (download, wheel, ...)
            continue
        value = by_section[section]
        if key in LIST_KEYS:
            for item in value.split():
                args += [LIST_KEYS[key], item]
        elif key in VALUE_KEYS:
            args += [VALUE_KEYS[key], value]
        elif key in ENV_KEYS:
            env.update(dict.fromkeys(ENV_KEYS[key], value))
        elif key in FLAG_KEYS:
            if _truthy(value):
                args.append(FLAG_KEYS[key])
        elif key not in IGNORED_KEYS:
            untranslated.append(f"{section}.{key}")
    if any(a in ("--extra-index-url", "--find-links") for a in args):
        args += ["--index-strategy", "unsafe-best-match"]
    return UvSettings(tuple(args), env, tuple(untranslated))


def _pip(python: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([python, "-m", "pip", *args], capture_output=True, text=True)


def _say(message: str) -> None:
    print(f"[magcarrier] {message}", file=sys.stderr, flush=True)


def _install_with_pip(python: str, requirements: Sequence[str], why: str) -> int:
    _say(f"installing with pip ({why})")
    return subprocess.run([python, "-m", "pip", "install", "--quiet", *requirements]).returncode


def install(python: str, requirements: Sequence[str]) -> int:
    """Install ``requirements`` into the environment of ``python``; return the exit code.

    pip itself is upgraded and uv installed first, by pip.

    Parameters
    ----------
    python : str
        The venv's interpreter.
    requirements : sequence of str
        What ``pip install`` would be given (``-e``, ``'.[test]'``, names with versions).

    Returns
    -------
    int
        The installer's exit code (0: installed).
    """
    listed = _pip(python, "config", "list")
    if listed.returncode != 0:
        return _install_with_pip(python, requirements, "pip config list failed")
    try:
        settings = uv_settings(parse_pip_config(listed.stdout))
    except PipConfigError as exc:
        return _install_with_pip(python, requirements, str(exc))
    if settings.untranslated:
        why = "pip settings uv has no equivalent for here: " + ", ".join(settings.untranslated)
        return _install_with_pip(python, requirements, why)
    got = _pip(python, "install", "--quiet", "--upgrade", "pip", "uv")
    if got.returncode != 0:
        last = (got.stderr.strip().splitlines() or ["no message"])[-1]
        return _install_with_pip(python, requirements, f"uv could not be installed: {last}")
    found = subprocess.run(
        [python, "-c", "import uv; print(uv.find_uv_bin())"], capture_output=True, text=True
    )
    uv = found.stdout.strip()
    if found.returncode != 0 or not uv:
        return _install_with_pip(python, requirements, "uv was installed but not found")
    cmd = [uv, "pip", "install", "--quiet", "--python", python, *settings.args, *requirements]
    return subprocess.run(cmd, env={**os.environ, **settings.env}).returncode


def main(argv: Sequence[str] | None = None) -> int:
    """``python tools/venv_install.py PYTHON REQUIREMENT...``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) < 2:
        print("usage: venv_install.py PYTHON REQUIREMENT...", file=sys.stderr)
        return 2
    return install(argv[0], argv[1:])


if __name__ == "__main__":
    sys.exit(main())
