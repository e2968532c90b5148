"""The ``magcarrier`` command.

Sub-commands live in :mod:`magcarrier.cli`, one module each, every one
exposing ``register(subparsers)`` that adds its parser and sets
``func(args) -> int`` as the handler; what several of them share (argument types,
the rig commands' options and plumbing) is in :mod:`magcarrier.cli.common`, which is
not a sub-command, nor is :mod:`magcarrier.cli.paths` (where commands write), nor are the
modules whose name starts with ``_``. Errors a user can fix (bad arguments, missing
devices, invalid files) are reported as one line on stderr with an exit code of
:data:`EXIT_CODES` and no traceback; usage errors too (the parser's message and where the
help is, exit code 2, no usage block).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import re
import sys
from typing import NoReturn

from magcarrier import __version__
from magcarrier.cli.common import non_negative_int, one_line
from magcarrier.exceptions import CommandError, MagcarrierError

__all__ = [
    "EXIT_CODES",
    "CommandError",
    "build_parser",
    "join_negative_values",
    "main",
    "non_negative_int",
    "plain",
]


EXIT_CODES = {
    0: "success (the goal was reached; the dataset is complete)",
    1: "the goal was not reached, or a collision, or the rig run was aborted by an error",
    2: "bad input: a usage error, a bad or missing file, a parameter out of range",
    3: "a run that did not end well: rig run ended timeout/lost/diverged/camera_ended; "
    "simulate stopped the run (the particle left the reservoir, its state became "
    "non-finite, or the controller ran away)",
    4: "not a clean record: rig run reached the goal but the coils went off unexpectedly "
    "(reached_with_faults); rig replay of a dataset that is not complete",
    130: "interrupted (Ctrl-C)",
    143: "terminated (SIGTERM)",
}
"""Exit codes of every sub-command (the README's table)."""

_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$|^-(inf|nan)$", re.IGNORECASE)
_ROLE = re.compile(r":[a-z]+:`~?([^`]+)`")
_NOT_COMMANDS = frozenset({"common", "paths"})
"""Modules of :mod:`magcarrier.cli` without a leading underscore that are not sub-commands."""


def plain(text: str | None) -> str | None:
    """Help text without reStructuredText markup (``x``, :func:`y`, `z`).

    Parameters
    ----------
    text : str or None
        Help or description text (None passes through).

    Examples
    --------
    >>> plain("see :func:`magcarrier.plan` and ``--json``")
    'see magcarrier.plan and --json'
    """
    if text is None:
        return None
    text = _ROLE.sub(
        lambda m: m.group(1).rsplit(".", 1)[-1] if "~" in m.group(0) else m.group(1), text
    )
    return text.replace("``", "").replace("`", "")


class _Parser(argparse.ArgumentParser):
    """A parser whose usage errors are one line: ``PROG: error: MESSAGE (see PROG --help)``,
    exit code 2 (its sub-parsers are of the same class)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Every option's default after its help (unless the help names it, or there is none);
    descriptions keep their line breaks."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if (
            "default" in text
            or d in (None, argparse.SUPPRESS)
            or isinstance(action, argparse._StoreTrueAction | argparse._HelpAction)
            or not action.option_strings
        ):
            return text
        return f"{text} (default: %(default)s)"


def _polish(parser: argparse.ArgumentParser, help_text: str | None = None) -> None:
    """Same formatter, plain text and a description for ``parser`` and its sub-parsers."""
    parser.formatter_class = _Formatter
    parser.description = plain(parser.description) or plain(help_text)
    for action in parser._actions:
        if action.help not in (None, argparse.SUPPRESS):
            action.help = plain(action.help)
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                _polish(sub, helps.get(name))


def join_negative_values(argv: list[str]) -> list[str]:
    """``--speed -250e-6`` → ``--speed=-250e-6``: argparse takes a value that starts with
    ``-`` and is not a plain integer or decimal for an option ("expected one argument").

    Parameters
    ----------
    argv : list of str
        Command-line arguments (without the program name).

    Examples
    --------
    >>> join_negative_values(["simulate", "--speed", "-250e-6", "--json"])
    ['simulate', '--speed=-250e-6', '--json']
    """
    out: list[str] = []
    k = 0
    while k < len(argv):
        a = argv[k]
        if (
            a.startswith("--")
            and "=" not in a
            and k + 1 < len(argv)
            and _NEGATIVE_NUMBER.match(argv[k + 1])
        ):
            out.append(f"{a}={argv[k + 1]}")
            k += 2
            continue
        out.append(a)
        k += 1
    return out


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every sub-command registered."""

    ap = _Parser(
        prog="magcarrier",
        description="Magnetic microcarrier toolkit.",
        epilog="exit codes: "
        + "; ".join(f"{k} {v.split(':')[0].split(' (')[0]}" for k, v in EXIT_CODES.items()),
    )
    ap.add_argument("--version", action="version", version=f"magcarrier {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_") or info.name in _NOT_COMMANDS:
            continue
        module = importlib.import_module(f"magcarrier.cli.{info.name}")
        module.register(sub)
    _polish(ap)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit code (:data:`EXIT_CODES`).

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default: ``sys.argv[1:]``).
    """
    ap = build_parser()
    args = ap.parse_args(join_negative_values(list(sys.argv[1:] if argv is None else argv)))
    try:
        return int(args.func(args) or 0)
    except CommandError as err:
        print(f"magcarrier {args.command}: error: {one_line(err)}", file=sys.stderr)
        return err.code
    except (MagcarrierError, ValueError, OSError) as err:  # bad input the library refused
        print(f"magcarrier {args.command}: error: {one_line(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"magcarrier {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
