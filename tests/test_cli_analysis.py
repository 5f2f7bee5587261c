"""End-to-end tests of ``piezo-control check`` and ``piezo-control compare``."""

import contextlib
import io
import json
import math

import pytest

from piezo_control.cli import main


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(argv)
    return status, out.getvalue(), err.getvalue()


def test_check_paper_settings_table_and_json(tmp_path):
    path = tmp_path / "sub" / "check.json"
    status, out, _ = _run(["check", "--horizon", "0.3", "--json", str(path)])
    assert status == 0
    assert "Ks > μ (16)" in out and "FAIL" in out
    data = json.loads(path.read_text())
    checks = {c["key"]: c for c in data["checks"]}
    assert checks["Ks_gt_mu"]["passed"] is True
    assert checks["lipschitz"]["passed"] is False
    # independent value of ||[[0,1],[-K/M,-B/M]]||_2 for Table 1 (about 9979.7)
    K, M, B = 58.8796, 0.0059, 0.2336
    a, b = K / M, B / M
    tr = 1 + a * a + b * b
    det = a * a
    lip = math.sqrt(tr / 2 + math.sqrt(tr * tr / 4 - det))
    assert checks["lipschitz"]["values"]["lipschitz_constant"] == pytest.approx(lip)
    assert data["controller"] == {"c1": 0.5, "Ks": 8.0, "sigma": 0.1, "mu": 0.1, "L": 10.0}


def test_check_strict_and_design_options():
    status, out, _ = _run(["check", "--horizon", "0.05", "--strict"])
    assert status == 1
    status, out, _ = _run(["check", "--reference", "sine", "--omega", "2", "--horizon", "0.05",
                           "--L", "100", "--Ks", "12"])
    assert status == 0
    assert "L = 100," in out and "Ks = 12," in out and "Sine(amplitude=1.0, omega=2.0" in out


@pytest.mark.parametrize("argv,needle", [
    (["check", "--Ks", "abc"], "positive number"),
    (["check", "--horizon", "-1"], "positive number"),
    (["check", "--amplitude", "0"], "non-zero"),
    (["compare", "--dt", "1", "--horizon", "0.1"], "--dt"),
    (["check", "--sigma", "2"], "sigma"),
])
def test_user_errors_exit_2_with_one_line(argv, needle):
    status, out, err = _run(argv)
    assert status == 2
    assert needle in err and len(err.strip().splitlines()) == 1


def test_compare_end_to_end(tmp_path):
    path = tmp_path / "cmp.json"
    status, out, _ = _run(["compare", "--reference", "sine", "--horizon", "0.2",
                           "--json", str(path)])
    assert status == 0
    assert "PID + inverse" in out and "boundary-layer SMC" in out
    data = json.loads(path.read_text())
    rows = data["controllers"]
    assert rows["periodic_smc"]["updates"] == 2001
    assert rows["etsmc"]["updates"] < 2001
    assert all(r["rmse"] > 0 for r in rows.values())
