"""The ``piezo-control`` command line.

Each sub-command lives in its own module and registers itself through a
``register(subparsers)`` function that adds an ``argparse`` parser whose ``func`` default
takes the parsed arguments and returns an exit code. User errors (bad arguments, bad
files, invalid parameters) are raised as ``ValueError``/``TypeError``/``OSError`` and
printed here as one line, with exit status 2 and no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["main", "build_parser"]

#: Modules that contribute sub-commands, in the order shown by ``--help``.
_COMMAND_MODULES = (
    "piezo_control._cli_model",
    "piezo_control._cli_reproduce",
    "piezo_control._cli_identify",
    "piezo_control._cli_analysis",
)


class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line and exit with status 2."""

    def error(self, message):  # pragma: no cover - exercised through main()
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """The complete argument parser (all available sub-commands)."""
    from . import __version__

    parser = _Parser(
        prog="piezo-control",
        description="Model, identify and control a Bouc-Wen piezoelectric actuator "
        "(default: the Thorlabs PZS001 of the ETSMC paper).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for modname in _COMMAND_MODULES:
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name == modname:
                continue
            raise
        mod.register(sub)
    return parser


def main(argv=None) -> int:
    """Entry point of ``piezo-control``; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (ValueError, TypeError, OSError) as exc:
        msg = " ".join(str(exc).split()) or type(exc).__name__
        print(f"piezo-control {args.command}: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # pragma: no cover
        print("piezo-control: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
