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

__all__ = [
    "Record",
    "read_csv",
    "write_csv",
    "read_smarthysteresis",
    "read_record",
    "validate_record",
    "COLUMNS",
    "MIN_SAMPLES",
]

#: The required columns of the CSV format.
COLUMNS = ("t", "u", "y")
#: The smallest record accepted.
MIN_SAMPLES = 10


class Record(namedtuple("Record", "t u y")):
    """A measurement record ``(t, u, y)``: time (s), voltage (V), displacement (µm).

    Examples
    --------
    >>> import numpy as np
    >>> from piezo_control.data import Record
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


def validate_record(t, u, y, *, min_samples=MIN_SAMPLES, source="record"):
    """Check a record and return it as a :class:`Record` of float arrays.

    Parameters
    ----------
    t, u, y : array_like, shape (n,)
        Time (s), voltage (V) and displacement (µm).
    min_samples : int, optional
        Smallest accepted length.
    source : str, optional
        Name used in error messages.

    Returns
    -------
    Record

    Raises
    ------
    ValueError
        If a column is not 1-D, the lengths differ, a value is not finite, ``t`` is not
        strictly increasing, or there are fewer than ``min_samples`` samples. The message
        names the column and the index.

    Examples
    --------
    >>> from piezo_control.data import validate_record
    >>> validate_record([0, 1, 1], [0, 0, 0], [0, 0, 0], min_samples=2)
    Traceback (most recent call last):
    ...
    ValueError: record: column 't' must be strictly increasing, got 1.0 at index 2 after 1.0
    """
    cols = {}
    for name, v in zip(COLUMNS, (t, u, y), strict=True):
        a = np.asarray(v, dtype=float)
        if a.ndim != 1:
            raise ValueError(f"{source}: column {name!r} must be 1-D, got shape {a.shape}")
        cols[name] = a
    n = cols["t"].size
    for name in ("u", "y"):
        if cols[name].size != n:
            raise ValueError(f"{source}: columns 't' and {name!r} must have equal lengths, "
                             f"got {n} and {cols[name].size}")
    for name, a in cols.items():
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"{source}: column {name!r} must be finite, got "
                             f"{float(a[bad[0]])!r} at index {bad[0]}")
    if n < min_samples:
        raise ValueError(f"{source}: need at least {min_samples} samples, got {n}")
    tt = cols["t"]
    bad = np.flatnonzero(np.diff(tt) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise ValueError(f"{source}: column 't' must be strictly increasing, got "
                         f"{float(tt[i])!r} at index {i} after {float(tt[i - 1])!r}")
    return Record(cols["t"], cols["u"], cols["y"])


def _parse_float(text, where, column):
    s = text.strip()
    try:
        v = float(s)
    except ValueError:
        raise ValueError(f"{where}, column {column!r}: not a number: {s!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{where}, column {column!r}: value must be finite, got {s!r}")
    return v


def _rows(path):
    """``(line number, fields)`` of the non-blank, non-comment lines of a CSV file."""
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


def _check_time(path, lines, t):
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise ValueError(f"{path}: line {lines[i]}, column 't': time must be strictly "
                         f"increasing, got {float(t[i])!r} after {float(t[i - 1])!r}")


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
        line with the wrong number of fields, a value that is not a finite number, time
        not strictly increasing, or too few samples.

    Examples
    --------
    >>> import os, tempfile
    >>> from piezo_control.data import read_csv, write_csv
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
    if data.shape[0] < min_samples:
        raise ValueError(f"{path}: need at least {min_samples} samples, got {data.shape[0]}")
    _check_time(path, lines, data[:, 0])
    return Record(data[:, 0].copy(), data[:, 1].copy(), data[:, 2].copy())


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
        value is not a finite number, or time is not strictly increasing.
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
    if data.shape[0] < min_samples:
        raise ValueError(f"{path}: need at least {min_samples} samples, got {data.shape[0]}")
    _check_time(path, lines, data[:, 0])
    return Record(data[:, 0].copy(), data[:, 1].copy(), data[:, 2].copy())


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
