"""The ``piezo-control`` command line.

Each sub-command is a module of this package with a ``register(subparsers)`` function
that adds its ``argparse`` parser and sets ``func``, which takes the parsed arguments and
returns an exit status. :data:`COMMANDS` lists them, in the order of ``--help``; adding a
sub-command is one module plus one entry there::

    from . import check, compare, export_c, identify, model, reproduce, robustness, my_command
    COMMANDS = (model, reproduce, identify, check, compare, my_command)

Shared options and value parsers live in :mod:`piezo_control.cli._common`; a sub-command
module imports the heavier parts (matplotlib, the simulations) inside its ``func``.

Exit status: 0 success; 1 a ``--strict`` check failed; 2 a user error (bad option, bad
file, a size over the memory budget), printed as one line ``piezo-control CMD: error:
...``; 130 interrupted (Ctrl-C at any moment, also while the package is imported), printed
as one line ``piezo-control: interrupted``. Never a traceback for these.
"""

from __future__ import annotations

import argparse
import sys

from .. import _interrupt
from . import check, compare, export_c, identify, model, reproduce, robustness, simulate, tune
from ._common import HelpFormatter

__all__ = ["main", "build_parser", "COMMANDS"]

#: The sub-command modules, in the order shown by ``--help``.
COMMANDS = (model, reproduce, simulate, identify, check, compare, export_c, robustness,
            tune)


class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line and exit with status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())}\n")


def build_parser() -> argparse.ArgumentParser:
    """The complete argument parser (every sub-command of :data:`COMMANDS`).

    Returns
    -------
    argparse.ArgumentParser

    Examples
    --------
    >>> args = build_parser().parse_args(["check", "--horizon", "2"])
    >>> args.command, args.horizon
    ('check', 2.0)
    """
    from .._version import __version__

    parser = _Parser(
        prog="piezo-control",
        description="Model, identify and control a Bouc-Wen piezoelectric actuator "
        "(default: the Thorlabs PZS001 of the ETSMC paper).",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for mod in COMMANDS:
        mod.register(sub)
    return parser


def _one_line(exc):
    return " ".join(str(exc).split()) or type(exc).__name__


def main(argv=None) -> int:
    """Entry point of ``piezo-control``; returns the exit status.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0, 1 (``--strict`` check failed), 2 (user error) or 130 (interrupted).

        ``--help`` and ``--version`` return 0, an unparsable option 2 (one line on
        stderr); nothing raises ``SystemExit``.
    """
    command = None
    try:
        _interrupt.release()
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:  # --help, --version, or an unparsable option
            return exc.code if isinstance(exc.code, int) else 2
        command = args.command
        if getattr(args, "func", None) is None:
            parser.print_help()
            return 2
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return _interrupted()
    except (ValueError, TypeError, OSError, OverflowError, FloatingPointError,
            MemoryError) as exc:
        if _interrupt.interrupted():    # the Ctrl-C, turned into another error
            return _interrupted()
        _interrupt.install()  # a Ctrl-C while the error is printed: quiet, 130
        if isinstance(exc, MemoryError):
            exc = "out of memory; use a shorter horizon, a larger --dt or fewer samples"
        print(f"piezo-control {command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except Exception:
        if _interrupt.interrupted():    # e.g. numpy's ImportError of an interrupted import
            return _interrupted()
        raise
    finally:
        _interrupt.finished()  # a Ctrl-C while the interpreter exits is ignored


def _interrupted() -> int:
    """Say ``piezo-control: interrupted`` and end the command line with 130."""
    _interrupt.install()  # a second Ctrl-C while this is printed: as quiet
    print(_interrupt.MESSAGE, file=sys.stderr)
    _interrupt.exit_interrupted()   # the command line ends here, with 130
    return _interrupt.STATUS
