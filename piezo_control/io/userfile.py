"""The one reader of the JSON files a user hands in (design files, stage-model files).

:func:`read_json` refuses, with one line that names the file, anything that is not a
regular file of reasonable size holding strict, UTF-8, moderately nested JSON: a
directory, a device or a FIFO (also behind a symlink), a file over :data:`MAX_BYTES`, a
truncated or non-JSON text, ``NaN``/``Infinity`` literals, or nesting deeper than
:data:`MAX_DEPTH`. The schema helpers (:func:`section`, :func:`number`, :func:`text`)
name the file and the field of every wrong type, missing or extra key and non-finite
value, so that a bad file never reaches the numerical code.
"""

from __future__ import annotations

import json
import math
import os
import stat

__all__ = ["MAX_BYTES", "MAX_DEPTH", "regular_file", "read_json", "section", "number", "text",
           "FileError"]

#: Largest user JSON file read, bytes (a design or stage-model file is a few kB).
MAX_BYTES = 16 * 2**20
#: Deepest nesting of arrays and objects accepted (a design file nests 4 levels).
MAX_DEPTH = 32


class FileError(ValueError):
    """A user file that cannot be read as what it claims to be (the message names it)."""


def _depth(text: str) -> int:
    """The deepest nesting of ``[`` and ``{`` outside strings (a linear scan)."""
    depth = best = 0
    in_str = escape = False
    for ch in text:
        if in_str:
            if escape:
                escape = False
            elif ch == "\\":
                escape = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            best = max(best, depth)
        elif ch in "]}":
            depth -= 1
    return best


def _refuse_constant(name):
    raise ValueError(f"{name} is not strict JSON")


def _file_kind(mode):
    for test, kind in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a named pipe (FIFO)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return kind
    return "not a regular file"


def regular_file(path, what, max_bytes):
    """Refuse, before opening it, a path that is not a regular file of at most ``max_bytes``.

    The one check of every file a user hands in (design and stage-model files, records): a
    directory, a named pipe (FIFO), a device such as ``/dev/zero`` or a socket, also behind
    a symlink, would make a reader fail obscurely, block for ever or never end.

    Parameters
    ----------
    path : str or os.PathLike
    what : str
        What the file should be, for the messages (``"CSV file"``, ``"design file"``).
    max_bytes : int
        The largest size accepted.

    Returns
    -------
    str
        ``os.fspath(path)``.

    Raises
    ------
    OSError
        If the path does not exist or cannot be examined (``os.stat`` does not open the
        file, so a FIFO without a writer cannot block it).
    FileError
        (a ``ValueError``) One line naming the path, if it is not a regular file or is
        larger than ``max_bytes``.

    Examples
    --------
    >>> try:
    ...     regular_file("/dev/zero", "CSV file", 2**30)
    ... except FileError as exc:
    ...     print(exc)
    /dev/zero: not a regular file (a character device); expected a CSV file
    """
    name = os.fspath(path)
    info = os.stat(name)
    if not stat.S_ISREG(info.st_mode):
        raise FileError(f"{name}: not a regular file ({_file_kind(info.st_mode)}); "
                        f"expected a {what}")
    if info.st_size > max_bytes:
        raise FileError(f"{name}: {_size(info.st_size)} is larger than the "
                        f"{_size(max_bytes)} a {what} may have")
    return name


def _size(n):
    return f"{n / 2**30:.3g} GiB" if n >= 2**30 else f"{n:,} bytes"


def read_json(path, what="JSON file"):
    """The decoded content of the user's JSON file ``path``, checked before it is parsed.

    Parameters
    ----------
    path : str or os.PathLike
    what : str, optional
        What the file should be, for the messages (e.g. ``"design file"``).

    Returns
    -------
    object
        The decoded JSON value.

    Raises
    ------
    FileError
        (a ``ValueError``) If ``path`` does not exist, is not a regular file (after
        following symlinks), is larger than :data:`MAX_BYTES`, is not UTF-8, not strict
        JSON, or nested deeper than :data:`MAX_DEPTH`. The message names the file.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "x.json"
    >>> _ = p.write_text('{"a": [1, 2]}')
    >>> read_json(p)
    {'a': [1, 2]}
    >>> _ = p.write_text('{"a": NaN}')
    >>> read_json(p)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
        ...
    piezo_control.io.userfile.FileError: ...x.json: not valid JSON (NaN is not strict JSON)
    """
    name = os.fspath(path)
    try:
        regular_file(name, what, MAX_BYTES)
    except FileNotFoundError:
        raise FileError(f"{name}: no such {what}") from None
    except OSError as exc:
        raise FileError(f"{name}: cannot read the {what} ({exc.strerror})") from None
    try:
        with open(name, "rb") as fh:
            raw = fh.read(MAX_BYTES + 1)
    except OSError as exc:
        raise FileError(f"{name}: cannot read the {what} ({exc.strerror})") from None
    if len(raw) > MAX_BYTES:
        raise FileError(f"{name}: larger than the {MAX_BYTES:,} bytes a {what} may have")
    try:
        content = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise FileError(f"{name}: not a UTF-8 text file (byte {exc.start}); expected "
                        f"a {what} (JSON)") from None
    if _depth(content) > MAX_DEPTH:
        raise FileError(f"{name}: nested deeper than {MAX_DEPTH} levels; not a {what}")
    try:
        return json.loads(content, parse_constant=_refuse_constant)
    except json.JSONDecodeError as exc:
        raise FileError(f"{name}: not valid JSON ({exc.msg} at line {exc.lineno}, column "
                        f"{exc.colno}); expected a {what}") from None
    except ValueError as exc:
        raise FileError(f"{name}: not valid JSON ({exc})") from None
    except RecursionError:  # pragma: no cover - the depth check comes first
        raise FileError(f"{name}: nested too deeply; not a {what}") from None


def section(data, where, *, required=(), optional=()):
    """``data`` checked to be a JSON object with exactly the allowed keys.

    Parameters
    ----------
    data : object
        A decoded JSON value.
    where : str
        ``"FILE: field"`` for the messages.
    required, optional : sequence of str
        Keys that must be present / may be present.

    Returns
    -------
    dict

    Raises
    ------
    FileError
        If ``data`` is not an object, misses a required key or has an unknown one.
    """
    if not isinstance(data, dict):
        raise FileError(f"{where} must be a JSON object, got {_kind(data)}")
    missing = [k for k in required if k not in data]
    if missing:
        raise FileError(f"{where}: missing field(s) {', '.join(map(repr, missing))}")
    allowed = set(required) | set(optional)
    extra = sorted(k for k in data if k not in allowed)
    if extra:
        raise FileError(f"{where}: unknown field(s) {', '.join(map(repr, extra))} (allowed: "
                        f"{', '.join(sorted(allowed))})")
    return data


def _kind(v) -> str:
    if v is None:
        return "null"
    return {bool: "a boolean", int: "a number", float: "a number", str: "a string",
            list: "an array", dict: "an object"}.get(type(v), type(v).__name__)


def number(v, where, *, allow_null=False, infinite=True):
    """The float of a JSON number (``"inf"``/``"-inf"`` for infinities when allowed).

    Raises
    ------
    FileError
        For a boolean, a string other than ``"inf"``/``"-inf"``, an array or object,
        ``null`` (unless ``allow_null``), or an infinity when ``infinite`` is false.
    """
    if v is None and allow_null:
        return None
    if isinstance(v, str) and v in ("inf", "-inf", "+inf") and infinite:
        return math.inf if v != "-inf" else -math.inf
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        allowed = "a number" + (' or "inf"/"-inf"' if infinite else "")
        raise FileError(f"{where} must be {allowed}, got {_kind(v)} {v!r}"[:200])
    x = float(v)
    if not math.isfinite(x):  # pragma: no cover - strict JSON has no such literal
        raise FileError(f"{where} must be finite, got {v!r}")
    return x


def text(v, where, *, allow_null=False):
    """The str of a JSON string (``None`` for ``null`` when allowed)."""
    if v is None and allow_null:
        return None
    if not isinstance(v, str):
        raise FileError(f"{where} must be a string, got {_kind(v)}")
    return v


def encode_number(x):
    """A float for a strict-JSON file: ``"inf"``/``"-inf"`` for infinities."""
    if isinstance(x, float) and math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return x
