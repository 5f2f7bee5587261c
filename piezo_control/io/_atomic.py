"""Atomic file output: a file or a folder of files is either complete or absent.

Every file is written under a temporary name in the destination's folder and then moved
into place with :func:`os.replace`, which is atomic on one file system: a reader (or the
next run) sees the old file or the new one, never a truncated one. :func:`output_folder`
extends this to a whole output set (figures, JSON, report): it is built in a temporary
sibling folder and moved into place only when the block exits without an exception.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import tempfile
import threading
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_savefig", "atomic_writer",
           "output_folder", "check_output_folder"]


@contextlib.contextmanager
def _signals_deferred():
    """Hold SIGINT/SIGTERM until the block is done (POSIX main thread; else a no-op).

    The renames that commit an output set are then never split by a Ctrl-C: a pending
    signal is delivered, as a ``KeyboardInterrupt`` for SIGINT, right after the block.
    """
    sigs = {signal.SIGINT, getattr(signal, "SIGTERM", signal.SIGINT)}
    can = hasattr(signal, "pthread_sigmask") and threading.current_thread() is \
        threading.main_thread()
    old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs) if can else None
    try:
        yield
    finally:
        if can:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def _named(path, what):
    """Re-raise an ``OSError`` of the temporary files and renames as one naming ``path``,
    the name the user gave (the temporary names are ours)."""
    try:
        yield
    except OSError as exc:
        raise OSError(exc.errno, f"cannot write {what} {path}: "
                                 f"{exc.strerror or exc}") from None


def check_output_folder(path) -> Path:
    """Refuse, before any work, an output folder that :func:`output_folder` could not write.

    ``path`` must not be an existing file, and a folder must be creatable beside it: a
    temporary folder is made (and removed at once) in its nearest existing ancestor, as
    :func:`output_folder` will do. Nothing is left behind.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    OSError
        Naming ``path`` as given.
    """
    path = Path(os.fspath(path))
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(f"output folder {path} exists and is not a folder")
    anc = path.absolute().parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    with _named(path, "the output folder"):
        os.rmdir(tempfile.mkdtemp(prefix=f".{path.name}.probe-", dir=anc))
    return path


@contextlib.contextmanager
def atomic_writer(path):
    """Yield a temporary path beside ``path``; on success move it onto ``path``.

    For writers that take a file name (e.g. :func:`piezo_control.write_csv`). The
    temporary name keeps the suffix of ``path``. On an exception the temporary file is
    removed and ``path`` is left as it was.

    Raises
    ------
    FileNotFoundError
        If the folder of ``path`` does not exist.
    """
    path = Path(os.fspath(path))
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise FileNotFoundError(f"output folder does not exist: {folder}")
    with _named(path, "the file"):
        fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}",
                                   dir=folder)
    os.close(fd)
    try:
        yield Path(tmp)
        with _named(path, "the file"):
            os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file + :func:`os.replace`).

    Returns
    -------
    pathlib.Path
        ``path``.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> atomic_write_bytes(d / "a.bin", b"xyz").read_bytes()
    b'xyz'
    """
    path = Path(os.fspath(path))
    with atomic_writer(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    return path


def atomic_write_text(path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; see :func:`atomic_write_bytes`."""
    return atomic_write_bytes(path, text.encode(encoding))


def atomic_savefig(fig, path, **kwargs) -> Path:
    """``fig.savefig(path, **kwargs)``, atomically.

    The format is taken from ``kwargs["format"]`` or the suffix of ``path``.
    """
    path = Path(os.fspath(path))
    kwargs.setdefault("format", path.suffix.lstrip(".") or None)
    with atomic_writer(path) as tmp:
        fig.savefig(tmp, **kwargs)
    return path


def _is_own_set(folder: Path, names) -> bool:
    """True if every entry of ``folder`` is one of ``names`` (so it may be replaced)."""
    return all(entry.name in names for entry in folder.iterdir())


@contextlib.contextmanager
def output_folder(path):
    """Build a whole output set in a temporary sibling folder; move it to ``path`` on success.

    Yields the temporary folder: write every file of the set into it. When the block ends
    without an exception the set is committed:

    * ``path`` does not exist: the temporary folder is renamed to ``path``;
    * ``path`` holds only files of the new set's names (an older run of the same
      command) or nothing: old → backup, new → ``path``, backup removed;
    * ``path`` also holds other files (a folder shared with other commands or the user's
      files, which are never deleted): each new file is moved in with
      :func:`os.replace`.

    The renames run with SIGINT/SIGTERM held, so a Ctrl-C leaves either the previous
    complete set or the new one. On an exception (a failure, a Ctrl-C) the temporary
    folder is removed and ``path`` is untouched.

    Raises
    ------
    NotADirectoryError
        If ``path`` exists and is not a folder.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> base = pathlib.Path(tempfile.mkdtemp())
    >>> with output_folder(base / "out") as tmp:
    ...     _ = (tmp / "a.txt").write_text("new")
    >>> sorted(p.name for p in (base / "out").iterdir())
    ['a.txt']
    """
    path = Path(os.fspath(path))
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(f"output folder {path} exists and is not a folder")
    parent = path.absolute().parent
    with _named(path, "the output folder"):
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.new-", dir=parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    names = {entry.name for entry in tmp.iterdir()}
    try:
        with _named(path, "the output folder"), _signals_deferred():
            if not path.exists():
                os.replace(tmp, path)
            elif _is_own_set(path, names):
                backup = Path(tempfile.mkdtemp(prefix=f".{path.name}.old-", dir=parent))
                os.rmdir(backup)
                os.replace(path, backup)
                try:
                    os.replace(tmp, path)
                except BaseException:
                    os.replace(backup, path)
                    raise
                shutil.rmtree(backup, ignore_errors=True)
            else:
                for name in sorted(names):
                    os.replace(tmp / name, path / name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
