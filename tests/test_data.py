"""Tests of piezo_control.io.data: CSV round trip, every validation error, SmartHysteresis."""

import hashlib
import os
from pathlib import Path

import numpy as np
import pytest

from piezo_control.io.data import (
    MAX_FILE_BYTES,
    Record,
    check_readable,
    read_csv,
    read_record,
    read_smarthysteresis,
    validate_record,
    write_csv,
)

REAL = Path(__file__).resolve().parents[1] / "docs" / "data" / "smarthysteresis" / \
    "hysteresis_v_150_1hz.csv"
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "smarthysteresis" / \
    "hysteresis_v_150_1hz.csv"


def body(n=12, dt=0.01):
    return "".join(f"{k * dt!r},{k * 1.5!r},{k * 0.25!r}\n" for k in range(n))


def write(tmp_path, text, name="rec.csv"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_round_trip_is_exact(tmp_path):
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.5, 1.5, 50)) * 1e-3
    u, y = rng.normal(size=50) * 100, rng.normal(size=50) / 3
    p = tmp_path / "r.csv"
    write_csv(p, t, u, y, header_comment="true params\nsecond line")
    rec = read_csv(p)
    assert isinstance(rec, Record) and len(rec) == 50
    np.testing.assert_array_equal(rec.t, t)
    np.testing.assert_array_equal(rec.u, u)
    np.testing.assert_array_equal(rec.y, y)
    assert p.read_text().startswith("# true params\n# second line\nt,u,y\n")


def test_column_order_extra_columns_blank_and_comment_lines(tmp_path):
    text = "# a comment\n\ny, extra ,t,u\n" + "".join(
        f"{k * 0.25},{99},{k * 0.01},{k * 1.5}\n\n" for k in range(12))
    rec = read_csv(write(tmp_path, text))
    np.testing.assert_allclose(rec.t, np.arange(12) * 0.01)
    np.testing.assert_allclose(rec.u, np.arange(12) * 1.5)
    np.testing.assert_allclose(rec.y, np.arange(12) * 0.25)


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "empty file; expected a header line 't,u,y'"),
        ("# only a comment\n\n", "empty file"),
        ("t,u\n" + body(), "line 1: header must name the columns t,u,y; missing 'y'"),
        ("time,volt,disp\n" + body(), "missing 't', 'u', 'y'"),
        ("t,u,y,t\n" + body(), "line 1: duplicate column 't' in header"),
        ("t,u,y\n" + body(5) + "0.5,1.0\n" + body(5), "line 7: expected 3 fields (t,u,y), got 2"),
        ("t,u,y\n" + body(3) + "0.5,1.0,2,3\n", "line 5: expected 3 fields (t,u,y), got 4"),
        ("t,u,y\n" + body(3) + "0.5,abc,2\n", "line 5, column 'u': not a number: 'abc'"),
        ("t,u,y\n" + body(3) + "0.5,1,\n", "line 5, column 'y': not a number: ''"),
        ("t,u,y\n" + body(3) + "0.5,1,nan\n", "line 5, column 'y': value must be finite"),
        ("t,u,y\n" + body(3) + "inf,1,2\n", "line 5, column 't': value must be finite, got 'inf'"),
        ("t,u,y\n" + body(3) + "0.02,1,2\n" + "".join(f"{k},0,0\n" for k in range(1, 9)),
         "line 5, column 't': time must be strictly increasing, got 0.02 after 0.02"),
        ("t,u,y\n0.1,0,0\n0.05,0,0\n" + body(), "line 3, column 't': time must be strictly "
         "increasing, got 0.05 after 0.1"),
        ("t,u,y\n" + body(4), "need at least 10 samples, got 4"),
        ('t,u,y\n"0.0,1,2\n' + body(), "expected 3 fields"),
    ],
)
def test_every_validation_error_is_one_line(tmp_path, text, message):
    p = write(tmp_path, text)
    with pytest.raises(ValueError) as exc:
        read_csv(p)
    msg = str(exc.value)
    assert "\n" not in msg
    assert msg.startswith(str(p) + ": ")
    assert message in msg


def test_not_text_and_missing_file(tmp_path):
    p = tmp_path / "bin.csv"
    p.write_bytes(b"t,u,y\n\xff\xfe\x00\x01\n")
    with pytest.raises(ValueError, match="not a UTF-8 text file"):
        read_csv(p)
    with pytest.raises(OSError):
        read_csv(tmp_path / "missing.csv")


def test_validate_record_errors():
    ok = np.arange(12.0)
    assert validate_record(ok, ok, ok).t.dtype == float
    with pytest.raises(ValueError, match="record: columns 't' and 'u' must have equal lengths"):
        validate_record(ok, ok[:-1], ok)
    with pytest.raises(ValueError, match="column 'y' must be 1-D"):
        validate_record(ok, ok, ok.reshape(3, 4))
    bad = ok.copy()
    bad[4] = np.inf
    with pytest.raises(ValueError, match="column 'u' must be finite, got inf at index 4"):
        validate_record(ok, bad, ok)
    with pytest.raises(ValueError, match="need at least 10 samples, got 3"):
        validate_record(ok[:3], ok[:3], ok[:3])
    with pytest.raises(ValueError, match="write_csv: column 't' must be strictly increasing"):
        write_csv("unused.csv", ok[::-1], ok, ok)


def test_window_is_half_open():
    t = np.arange(10.0)
    rec = Record(t, t * 2, t * 3)
    w = rec.window(2.0, 5.0)
    assert w.t.tolist() == [2.0, 3.0, 4.0]
    assert w.u.tolist() == [4.0, 6.0, 8.0]
    assert len(rec.window(start=8.0)) == 2 and len(rec.window(stop=1.0)) == 1


def test_smarthysteresis_real_file():
    rec = read_smarthysteresis(REAL)
    assert len(rec) == 50001
    assert rec.t[0] == 0.0 and rec.t[-1] == pytest.approx(10.0, abs=1e-3)
    assert np.all(rec.u[rec.t < 3.25] == 0.0)  # voltage off before the jump at 3.2572 s
    assert rec.u.min() == pytest.approx(-150.0) and rec.u.max() == pytest.approx(150.0)
    assert np.mean(rec.y[rec.t < 3.0]) == pytest.approx(-1.6, abs=0.1)  # sensor offset
    assert abs(rec.y).max() == pytest.approx(19.73, abs=0.01)
    assert read_record(REAL).t.size == 50001  # auto-detected
    # the copy in the repository is the third-party file, unchanged (SHA-256 of the shared
    # original; compared with it directly where shared/ lies beside the checkout, as in CI)
    digest = hashlib.sha256(REAL.read_bytes()).hexdigest()
    assert digest == "480af23e3cdae958eef05601a43e55cec79a93f6d49d05d61cfbe3e4d6281b4c"
    if SHARED.exists():
        assert REAL.read_bytes() == SHARED.read_bytes()


@pytest.mark.parametrize(
    "text, message",
    [
        (",0,1,2\n,0.1,1\n", "line 2: expected 4 fields (index, t, y, u)"),
        (",0,1,2\n,0.1,x,2\n", "line 2, column 'y': not a number: 'x'"),
        (",0,1,2\n,0.1,1,nan\n", "line 2, column 'u': value must be finite"),
        (",0,1,2\n,0,1,2\n", "line 2, column 't': time must be strictly increasing"),
        (",0,1,2\n,0.1,1,2\n", "need at least 10 samples, got 2"),
    ],
)
def test_smarthysteresis_errors(tmp_path, text, message):
    with pytest.raises(ValueError, match=None) as exc:
        read_smarthysteresis(write(tmp_path, text), min_samples=10 if "need" in message else 2)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_read_record_formats(tmp_path):
    p = write(tmp_path, "t,u,y\n" + body())
    assert len(read_record(p)) == 12
    assert len(read_record(p, format="csv")) == 12
    sh = write(tmp_path, "".join(f",{k * 0.1},{k},{2 * k}\n" for k in range(12)), "s.csv")
    rec = read_record(sh)
    assert rec.u.tolist() == [2.0 * k for k in range(12)]
    assert rec.y.tolist() == [float(k) for k in range(12)]
    with pytest.raises(ValueError, match="header must name the columns"):
        read_record(sh, format="csv")
    with pytest.raises(ValueError, match="`format` must be"):
        read_record(p, format="xlsx")


# ----------------------------------------------------------------------------
# Paths that are not regular files, huge files, overflowing numbers, argument types
# ----------------------------------------------------------------------------
def special_paths(tmp_path):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)  # no writer: opening it for reading would block for ever
    return [("/dev/zero", "a character device"), (tmp_path, "a directory"),
            (fifo, "a named pipe (FIFO)")]


@pytest.mark.parametrize("reader", [read_csv, read_smarthysteresis, read_record])
def test_non_regular_paths_are_refused_before_opening(tmp_path, reader):
    for path, kind in special_paths(tmp_path):
        with pytest.raises(ValueError) as exc:
            reader(path)
        msg = str(exc.value)
        assert msg == f"{path}: not a regular file ({kind}); expected a CSV file"
        if kind.startswith("a named"):
            os.unlink(path)


def test_file_larger_than_the_limit_is_refused(tmp_path):
    big = tmp_path / "big.csv"
    with open(big, "wb") as fh:  # sparse: no disk space used
        fh.truncate(MAX_FILE_BYTES + 1)
    for reader in (read_csv, read_record):
        with pytest.raises(ValueError, match=r"big.csv: 1 GiB is larger than the 1 GiB"):
            reader(big)
    assert check_readable(REAL) == str(REAL)


@pytest.mark.parametrize("text, message", [
    ("1e999", "value must be finite, got '1e999' (the number overflows a 64-bit float)"),
    ("-1" + "0" * 400, "overflows a 64-bit float"),
    ("inf", "value must be finite, got 'inf'"),
])
def test_overflowing_numbers_are_one_line_errors(tmp_path, text, message):
    p = write(tmp_path, "t,u,y\n" + body(3) + f"0.5,{text},2\n" + body(10, dt=1.0)[10:])
    with pytest.raises(ValueError) as exc:
        read_csv(p)
    msg = str(exc.value)
    assert "line 5, column 'u': value must be finite, got " in msg and message in msg
    assert len(msg) < len(str(p)) + 150  # a 401-digit number is shown shortened
    if "overflows" not in message:
        assert "overflows" not in str(exc.value)


def test_validate_record_types_and_uniform_sampling():
    ok = np.arange(12.0)
    with pytest.raises(TypeError, match="record: column 'u' must hold real numbers, got dtype "
                                        "complex128"):
        validate_record(ok, ok + 1j, ok)
    with pytest.raises(TypeError, match="column 't' must hold real numbers, got None"):
        validate_record(None, ok, ok)
    with pytest.raises(TypeError, match="`y` must hold real numbers, got dtype bool"):
        validate_record(ok, ok, ok > 3, source=None)
    with pytest.raises(ValueError, match="`t` must be an array of real numbers"):
        validate_record([0, [1, 2]], ok, ok, source=None)
    assert validate_record(ok, ok, None).y is None
    jitter = ok.copy()
    jitter[5] += 0.01
    assert validate_record(jitter, ok, ok).t[5] == 5.01  # not checked unless asked
    with pytest.raises(ValueError, match=r"`t` must be uniformly sampled \(relative tolerance "
                                         r"0.001\); step t\[5\] - t\[4\]"):
        validate_record(jitter, ok, ok, source=None, dt_rtol=1e-3)
    validate_record(jitter, ok, ok, dt_rtol=0.05)
    with pytest.raises(ValueError, match="spans more than the float range"):
        validate_record(np.array([-1.5e308, 0, 1.5e308]), ok[:3], ok[:3], min_samples=3,
                        dt_rtol=0.1)
