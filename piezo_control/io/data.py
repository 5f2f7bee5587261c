"""Measurement records: reading and writing ``t,u,y`` CSV files, and a third-party format.

A record is three equally long columns: time ``t`` in s (strictly increasing), voltage ``u``
in V and displacement ``y`` in µm. The toolbox's CSV format has a header line naming the
columns ``t``, ``u``, ``y`` (in any order; other columns are ignored), then one sample per
line. Blank lines and lines starting with ``#`` are skipped. Every problem is reported as a
one-line ``ValueError`` naming the file, the line and the column.
"""

from __future__ import annotations

import csv
import math
import os
from collections import namedtuple

import numpy as np

from .userfile import regular_file

__all__ = [
    "Record",
    "read_csv",
    "write_csv",
    "read_smarthysteresis",
    "read_record",
    "validate_record",
    "COLUMNS",
    "MIN_SAMPLES",
    "MAX_FILE_BYTES",
    "check_readable",
]

#: The required columns of the CSV format.
COLUMNS = ("t", "u", "y")
#: The smallest record accepted (by the readers and by identification).
MIN_SAMPLES = 10
#: The largest file the readers open, bytes (1 GiB).
MAX_FILE_BYTES = 2**30


class Record(namedtuple("Record", "t u y")):
    """A measurement record ``(t, u, y)``: time (s), voltage (V), displacement (µm).

    Examples
    --------
    >>> import numpy as np
    >>> from piezo_control.io.data import Record
    >>> r = Record(np.arange(5.0), np.zeros(5), np.ones(5))
    >>> r.window(1.0, 3.0).t.tolist()
    [1.0, 2.0]
    """

    __slots__ = ()

    def window(self, start=None, stop=None):
        """The samples with ``start <= t < stop`` (either end may be ``None``)."""
        mask = np.ones(self.t.size, dtype=bool)
        if start is not None:
            mask &= self.t >= float(start)
        if stop is not None:
            mask &= self.t < float(stop)
        return Record(self.t[mask], self.u[mask], self.y[mask])

    def __len__(self):  # number of samples, not of fields
        return int(self.t.size)


def validate_record(t, u, y, *, min_samples=MIN_SAMPLES, source="record", dt_rtol=None,
                    lines=None):
    """Check a record and return it as a :class:`Record` of float arrays.

    This is the one place where records are checked: the file readers and the
    identification functions (:func:`piezo_control.identification.identify`, ...) all call it.

    Parameters
    ----------
    t, u, y : array_like, shape (n,)
        Time (s), voltage (V) and displacement (µm). ``y`` may be ``None`` (a record of the
        input only; the returned ``Record.y`` is then ``None``).
    min_samples : int, optional
        Smallest accepted length.
    source : str or None, optional
        Prefix of the error messages, e.g. a file name; ``None`` names the columns as the
        arguments of a function (```y` must be finite, ...``).
    dt_rtol : float, optional
        When given, ``t`` must also be uniformly sampled: every step may differ from the mean
        step ``(t[-1] - t[0]) / (n - 1)`` by at most ``dt_rtol`` times it.
    lines : sequence of int, optional
        Line numbers of the samples in a file; messages then name the line, not the index.

    Returns
    -------
    Record

    Raises
    ------
    TypeError
        If a column does not hold real numbers (complex, text, ``None``, bool).
    ValueError
        If a column is not 1-D, the lengths differ, a value is not finite, ``t`` is not
        strictly increasing (or not uniformly sampled), or there are fewer than
        ``min_samples`` samples. The message names the column and the index.

    Examples
    --------
    >>> from piezo_control.io.data import validate_record
    >>> validate_record([0, 1, 1], [0, 0, 0], [0, 0, 0], min_samples=2)
    Traceback (most recent call last):
    ...
    ValueError: record: column 't' must be strictly increasing, got 1.0 at index 2 after 1.0
    >>> validate_record([0, 1, 2], [0, 1j, 0], None, min_samples=2, source=None)
    Traceback (most recent call last):
    ...
    TypeError: `u` must hold real numbers, got dtype complex128
    """
    pre = "" if source is None else f"{source}: "

    def col(name):
        return f"`{name}`" if source is None else f"column {name!r}"

    cols = {}
    for name, v in zip(COLUMNS, (t, u, y), strict=True):
        if v is None and name == "y":
            continue
        cols[name] = _column(v, f"{pre}{col(name)}")
    n = cols["t"].size
    for name in cols:
        if cols[name].size != n:
            pair = (f"`t` and `{name}`" if source is None else f"columns 't' and {name!r}")
            raise ValueError(f"{pre}{pair} must have equal lengths, got {n} and "
                             f"{cols[name].size}")
    for name, a in cols.items():
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"{pre}{col(name)} must be finite, got "
                             f"{float(a[bad[0]])!r} at index {bad[0]}")
    if n < min_samples:
        raise ValueError(f"{pre}need at least {min_samples} samples, got {n}")
    _check_time(cols["t"], pre, col("t"), lines)
    if dt_rtol is not None:
        _check_uniform(cols["t"], dt_rtol, pre, col("t"))
    return Record(cols["t"], cols["u"], cols.get("y"))


def _column(v, label):
    """``v`` as a 1-D float array; ``label`` names it in messages."""
    try:
        a = np.asarray(v)
    except (TypeError, ValueError) as exc:  # ragged input
        raise ValueError(f"{label} must be an array of real numbers: {exc}") from None
    if a.dtype == bool or a.dtype.kind not in "iuf":
        what = "None" if v is None else f"dtype {a.dtype}"
        raise TypeError(f"{label} must hold real numbers, got {what}")
    if a.ndim != 1:
        raise ValueError(f"{label} must be 1-D, got shape {a.shape}")
    return a.astype(float)


def _check_time(t, pre, label, lines=None):
    bad = np.flatnonzero(np.diff(t) <= 0)
    if not bad.size:
        return
    i = int(bad[0]) + 1
    if lines is not None:
        raise ValueError(f"{pre}line {lines[i]}, {label}: time must be strictly "
                         f"increasing, got {float(t[i])!r} after {float(t[i - 1])!r}")
    raise ValueError(f"{pre}{label} must be strictly increasing, got {float(t[i])!r} at "
                     f"index {i} after {float(t[i - 1])!r}")


def _check_uniform(t, dt_rtol, pre, label):
    with np.errstate(over="ignore"):
        span = t[-1] - t[0]
    if not math.isfinite(span):
        raise ValueError(f"{pre}{label} spans more than the float range "
                         f"({float(t[0])!r} to {float(t[-1])!r})")
    steps = np.diff(t)
    dt = span / (t.size - 1)
    dev = np.abs(steps - dt)
    worst = int(np.argmax(dev))
    if dev[worst] > dt_rtol * dt:
        raise ValueError(
            f"{pre}{label} must be uniformly sampled (relative tolerance {dt_rtol:g}); step "
            f"t[{worst + 1}] - t[{worst}] = {float(steps[worst])!r} differs from the mean "
            f"{float(dt)!r}; resample the record onto a uniform grid"
        )


def _parse_float(text, where, column):
    s = text.strip()
    try:
        v = float(s)
    except ValueError:
        raise ValueError(f"{where}, column {column!r}: not a number: {s!r}") from None
    if not math.isfinite(v):
        spelled = s.lower().lstrip("+-") in ("inf", "infinity", "nan")
        why = "" if spelled else " (the number overflows a 64-bit float)"
        shown = repr(s) if len(s) <= 40 else f"{s[:30]!r}... ({len(s)} characters)"
        raise ValueError(f"{where}, column {column!r}: value must be finite, got {shown}{why}")
    return v


def check_readable(path):
    """Refuse, before opening it, a path that is not a regular file of at most 1 GiB.

    A directory, a named pipe (FIFO), a device such as ``/dev/zero`` or a socket would make
    a reader fail obscurely, block for ever or never end; a file larger than
    :data:`MAX_FILE_BYTES` is not a record this module can hold in memory.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    str
        ``os.fspath(path)``.

    Raises
    ------
    OSError
        If the path does not exist or cannot be examined.
    ValueError
        (:class:`~piezo_control.io.userfile.FileError`) One line naming the path, if it
        is not a regular file or is too large: :func:`~piezo_control.io.userfile.regular_file`.

    Examples
    --------
    >>> from piezo_control.io.data import check_readable
    >>> try:
    ...     check_readable("/dev/zero")
    ... except ValueError as exc:
    ...     print(exc)
    /dev/zero: not a regular file (a character device); expected a CSV file
    """
    return regular_file(path, "CSV file", MAX_FILE_BYTES)


def _rows(path):
    """``(line number, fields)`` of the non-blank, non-comment lines of a CSV file."""
    check_readable(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            out = []
            while True:
                try:
                    row = next(reader)
                except StopIteration:
                    break
                except csv.Error as exc:
                    raise ValueError(f"{path}: line {reader.line_num}: {exc}") from None
                if not row or all(not f.strip() for f in row) or row[0].lstrip().startswith("#"):
                    continue
                out.append((reader.line_num, row))
            return out
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a UTF-8 text file ({exc.reason})") from None


def read_csv(path, *, min_samples=MIN_SAMPLES):
    """Read a ``t,u,y`` CSV file.

    Parameters
    ----------
    path : str or os.PathLike
        The file. Its first non-blank, non-comment line is a header naming at least the
        columns ``t`` (s), ``u`` (V) and ``y`` (µm); every later line holds one sample.
    min_samples : int, optional
        Smallest accepted number of samples.

    Returns
    -------
    Record

    Raises
    ------
    OSError
        If the file cannot be opened.
    ValueError
        One line naming the file, line and column: missing or duplicate header columns, a
        line with the wrong number of fields, a value that is not a finite number (or
        overflows a float), time not strictly increasing, or too few samples; or naming the
        path, before opening it, when it is not a regular file or is larger than
        :data:`MAX_FILE_BYTES` (see :func:`check_readable`).

    Examples
    --------
    >>> import os, tempfile
    >>> from piezo_control.io.data import read_csv, write_csv
    >>> path = os.path.join(tempfile.mkdtemp(), "rec.csv")
    >>> write_csv(path, range(10), [0.0] * 10, [1.5] * 10)
    >>> rec = read_csv(path)
    >>> len(rec), float(rec.y[0])
    (10, 1.5)
    """
    path = os.fspath(path)
    rows = _rows(path)
    if not rows:
        raise ValueError(f"{path}: empty file; expected a header line 't,u,y'")
    head_line, header = rows[0]
    names = [h.strip() for h in header]
    for name in names:
        if names.count(name) > 1 and name in COLUMNS:
            raise ValueError(f"{path}: line {head_line}: duplicate column {name!r} in header")
    missing = [c for c in COLUMNS if c not in names]
    if missing:
        raise ValueError(f"{path}: line {head_line}: header must name the columns t,u,y; "
                         f"missing {', '.join(repr(m) for m in missing)} (got "
                         f"{','.join(names)!r})")
    pos = {c: names.index(c) for c in COLUMNS}
    nfields = len(names)
    data = np.empty((len(rows) - 1, 3))
    lines = []
    for k, (lineno, row) in enumerate(rows[1:]):
        if len(row) != nfields:
            raise ValueError(f"{path}: line {lineno}: expected {nfields} fields "
                             f"({','.join(names)}), got {len(row)}")
        where = f"{path}: line {lineno}"
        for j, c in enumerate(COLUMNS):
            data[k, j] = _parse_float(row[pos[c]], where, c)
        lines.append(lineno)
    return validate_record(data[:, 0], data[:, 1], data[:, 2], min_samples=min_samples,
                           source=path, lines=lines)


def write_csv(path, t, u, y, *, header_comment=None):
    """Write a record as a ``t,u,y`` CSV file (values written to full precision).

    Parameters
    ----------
    path : str or os.PathLike
        Destination.
    t, u, y : array_like, shape (n,)
        Time (s), voltage (V), displacement (µm); validated by :func:`validate_record`
        (at least one sample).
    header_comment : str, optional
        Written first as ``# ...`` comment lines (skipped by :func:`read_csv`).
    """
    rec = validate_record(t, u, y, min_samples=1, source="write_csv")
    with open(os.fspath(path), "w", newline="", encoding="utf-8") as fh:
        if header_comment:
            for line in str(header_comment).splitlines():
                fh.write(f"# {line}\n")
        fh.write("t,u,y\n")
        for a, b, c in zip(rec.t.tolist(), rec.u.tolist(), rec.y.tolist(), strict=True):
            fh.write(f"{a!r},{b!r},{c!r}\n")


def read_smarthysteresis(path, *, min_samples=MIN_SAMPLES):
    """Read the measured piezo data of the SmartHysteresis repository (Chandra et al. 2023).

    The format has no header and four columns per line: an empty index column, time (s),
    measured displacement (µm) and commanded voltage (V); see
    ``docs/data/smarthysteresis/README.md``.

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file, e.g. ``hysteresis_v_150_1hz.csv``.
    min_samples : int, optional
        Smallest accepted number of samples.

    Returns
    -------
    Record
        ``t, u`` (the voltage, 4th column), ``y`` (the displacement, 3rd column).

    Raises
    ------
    OSError
        If the file cannot be opened.
    ValueError
        One line naming the file, line and column, if a line does not have four fields, a
        value is not a finite number, or time is not strictly increasing; or naming the
        path when it is not a regular file of at most :data:`MAX_FILE_BYTES`
        (:func:`check_readable`).
    """
    path = os.fspath(path)
    rows = _rows(path)
    names = ("index", "t", "y", "u")
    data = np.empty((len(rows), 3))
    lines = []
    for k, (lineno, row) in enumerate(rows):
        if len(row) != 4:
            raise ValueError(f"{path}: line {lineno}: expected 4 fields (index, t, y, u) of the "
                             f"SmartHysteresis format, got {len(row)}")
        where = f"{path}: line {lineno}"
        for j, col in ((0, 1), (1, 3), (2, 2)):
            data[k, j] = _parse_float(row[col], where, names[col])
        lines.append(lineno)
    return validate_record(data[:, 0], data[:, 1], data[:, 2], min_samples=min_samples,
                           source=path, lines=lines)


def read_record(path, *, format="auto", min_samples=MIN_SAMPLES):
    """Read a record in the toolbox's ``t,u,y`` CSV format or the SmartHysteresis format.

    Parameters
    ----------
    path : str or os.PathLike
    format : {"auto", "csv", "smarthysteresis"}, optional
        ``"auto"`` picks ``"smarthysteresis"`` when the first data line has four fields
        and an empty first field, and ``"csv"`` otherwise.
    min_samples : int, optional

    Returns
    -------
    Record
    """
    if format not in ("auto", "csv", "smarthysteresis"):
        raise ValueError(f"`format` must be 'auto', 'csv' or 'smarthysteresis', got {format!r}")
    if format == "auto":
        format = "csv"
        check_readable(path)
        with open(os.fspath(path), newline="", encoding="utf-8-sig", errors="replace") as fh:
            for line in fh:
                if line.strip() and not line.lstrip().startswith("#"):
                    fields = line.strip().split(",")
                    if len(fields) == 4 and fields[0].strip() == "":
                        format = "smarthysteresis"
                    break
    if format == "csv":
        return read_csv(path, min_samples=min_samples)
    return read_smarthysteresis(path, min_samples=min_samples)
