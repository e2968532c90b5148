"""The ``magcarrier`` command.

Sub-commands live in :mod:`magcarrier.cli`, one module each, every one
exposing ``register(subparsers)`` that adds its parser and sets
``func(args) -> int`` as the handler. Errors a user can fix (bad arguments,
missing devices, invalid files) are reported as one line on stderr with a
non-zero exit code and no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from magcarrier import __version__

__all__ = ["CommandError", "build_parser", "main"]


class CommandError(Exception):
    """A failure to report to the user as one line, with an exit code."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every sub-command registered."""

    ap = argparse.ArgumentParser(prog="magcarrier", description="Magnetic microcarrier toolkit.")
    ap.add_argument("--version", action="version", version=f"magcarrier {__version__}")
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"magcarrier.cli.{info.name}")
        module.register(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit code."""
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CommandError as err:
        print(f"magcarrier {args.command}: error: {err}", file=sys.stderr)
        return err.code
    except (ValueError, OSError) as err:
        print(f"magcarrier {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"magcarrier {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
