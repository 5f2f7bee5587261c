"""A quiet Ctrl-C while the ``piezo-control`` command starts.

``import piezo_control`` and the command line's own imports run before
:func:`piezo_control.cli.main` can catch anything. When, and only when, the
process is the command line (the ``piezo-control`` script or ``python -m
piezo_control.cli``), :func:`install` (run first thing by the package) sets a SIGINT
handler that prints ``piezo-control: interrupted`` and exits with status 130, without a
traceback. :func:`piezo_control.cli.main` hands SIGINT back to Python's own handler
(``KeyboardInterrupt``, which it catches) as soon as it starts. A library import in any
other program is left alone.
"""

from __future__ import annotations

import os
import signal
import sys

__all__ = ["MESSAGE", "STATUS", "install", "release", "finished", "running_cli",
           "exit_interrupted", "interrupted"]

MESSAGE = "piezo-control: interrupted"
#: Exit status of an interrupted command (128 + SIGINT, the shell's convention).
STATUS = 130


def running_cli() -> bool:
    """True if this process is the ``piezo-control`` command."""
    argv = list(getattr(sys, "orig_argv", ()) or ())
    for i, arg in enumerate(argv[1:], 1):
        if arg == "-m":
            return argv[i + 1:i + 2] == ["piezo_control.cli"]
        if arg.startswith("-m"):
            return arg[2:] == "piezo_control.cli"
    script = sys.argv[0] if sys.argv else ""
    return os.path.basename(script).split(".")[0] == "piezo-control"


def _quit(signum, frame):  # pragma: no cover - runs in a subprocess (test_cli_interrupt)
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        pass
    os.write(2, (MESSAGE + "\n").encode())
    os._exit(STATUS)


#: Set once a Ctrl-C reached the command after :func:`release`.
_received = False


def _raise(signum, frame):  # pragma: no cover - runs in a subprocess (test_fuzz_round2)
    """Python's own handler, remembering that it ran: a ``KeyboardInterrupt`` raised
    inside an extension module's import (numpy turns it into an ``ImportError``) is still
    recognised as the interrupt it was (:func:`interrupted`)."""
    global _received
    _received = True
    raise KeyboardInterrupt


def install() -> None:
    """Set the quiet SIGINT handler if this process is the command line."""
    try:
        if running_cli() and signal.getsignal(signal.SIGINT) in (signal.default_int_handler,
                                                                _raise):
            signal.signal(signal.SIGINT, _quit)
    except (ValueError, OSError):  # not the main thread, or no signals here
        pass


def release() -> None:
    """Give SIGINT back to Python (``KeyboardInterrupt``) if :func:`install` set it."""
    if signal.getsignal(signal.SIGINT) is _quit:
        signal.signal(signal.SIGINT, _raise)


def interrupted() -> bool:
    """True once a Ctrl-C reached the command line after :func:`release`: an exception
    that follows it (an import that turned the ``KeyboardInterrupt`` into an
    ``ImportError``) is the interrupt, not an error."""
    return _received


def exit_interrupted() -> None:
    """After the command caught a ``KeyboardInterrupt`` and printed :data:`MESSAGE`: end
    the process now with :data:`STATUS` (command line only; a no-op in other programs).

    CPython remembers a ``KeyboardInterrupt`` that passed through ``exec`` of a source
    string (dataclasses, namedtuples, numba build their code so) and, even when the
    exception was caught later, kills itself with SIGINT at exit (status -2 instead of
    130); the outputs are complete or absent by then, so the interpreter's finalization
    has nothing left to do.
    """
    try:
        if not running_cli():
            return
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
    except (OSError, ValueError):
        pass
    os._exit(STATUS)


def finished() -> None:
    """The command is done: ignore SIGINT while the interpreter exits (command line only).

    Its outputs are complete (written atomically) and its exit status is decided; Python
    would otherwise reset a Python-level SIGINT handler to the system default during its
    finalization (which, with numba loaded, takes a moment), and a Ctrl-C in that window
    would kill the process without a word.
    """
    try:
        if running_cli():
            signal.signal(signal.SIGINT, signal.SIG_IGN)
    except (ValueError, OSError):  # not the main thread, or no signals here
        pass


install()
