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
    assert data["controller"] == {"c1": 0.5, "Ks": 8.0, "sigma": 0.1, "mu": 0.1, "L": 10.0,
                                  "law": "paper", "rule": "paper"}


def test_check_strict_and_design_options():
    status, out, _ = _run(["check", "--horizon", "0.05", "--strict"])
    assert status == 1
    status, out, _ = _run(["check", "--reference", "sine", "--omega", "2", "--horizon", "0.05",
                           "--L", "100", "--Ks", "12"])
    assert status == 0
    assert "L = 100," in out and "Ks = 12," in out and "Sine(amplitude=1.0, omega=2.0" in out


@pytest.mark.parametrize("argv,needle", [
    (["check", "--Ks", "abc"], "argument --Ks: expected a positive number, got 'abc'"),
    (["check", "--horizon", "-1"], "argument --horizon: expected a positive number"),
    (["check", "--amplitude", "0"], "non-zero"),
    (["compare", "--dt", "1", "--horizon", "0.1"], "--dt (1 s) must not exceed --horizon"),
    (["check", "--sigma", "2"], "sigma"),
    (["check", "--reference", "sine", "--omega", "1e200"], "argument --omega"),
    (["check", "--amplitude", "1e300"], "argument --amplitude"),
    (["compare", "--dt", "1e-9"], "GiB"),
    (["compare", "--phi", "nan"], "argument --phi"),
])
def test_user_errors_exit_2_with_one_line(argv, needle):
    status, out, err = _run(argv)
    assert status == 2
    assert needle in err and len(err.strip().splitlines()) == 1
    assert err.startswith(f"piezo-control {argv[0]}: error: ") and "Traceback" not in err


def test_compare_end_to_end(tmp_path):
    path = tmp_path / "cmp.json"
    status, out, _ = _run(["compare", "--reference", "sine", "--horizon", "0.2",
                           "--json", str(path)])
    assert status == 0
    assert "PID + inverse" in out and "boundary-layer SMC" in out
    data = json.loads(path.read_text())
    rows = data["controllers"]
    assert list(rows) == ["etsmc", "etsmc_sampled", "periodic_smc", "boundary_layer_smc",
                          "pid_inverse"]
    assert rows["periodic_smc"]["updates"] == 2001  # 0.2 s / 1e-4 s + 1 samples
    assert rows["periodic_smc"]["label"] == "periodic SMC"
    assert rows["etsmc"]["updates"] < 2001
    assert all(r["rmse"] > 0 for r in rows.values())
    assert list(path.parent.iterdir()) == [path]  # no temporary file left behind


def test_default_horizons_cover_the_paper_settling():
    from piezo_control.cli import build_parser

    p = build_parser()
    for cmd in ("check", "reproduce"):
        assert p.parse_args([cmd]).horizon == 15.0  # the paper's 7.9 s settling fits
    from piezo_control.cli.compare import DEFAULT_HORIZON

    # compare: the spec's horizon, else the paper's 15 s (resolved when it runs)
    assert p.parse_args(["compare"]).horizon is None and DEFAULT_HORIZON == 15.0


def test_check_binary_params_json_names_the_path(tmp_path):
    bad = tmp_path / "blob.json"
    bad.write_bytes(b"\x89PNG\xff\xfe\x00")
    status, _, err = _run(["check", "--params-json", str(bad)])
    assert status == 2 and str(bad) in err and "UTF-8" in err
    assert len(err.strip().splitlines()) == 1


def test_check_params_json_changes_the_plant(tmp_path):
    fit = tmp_path / "fit.json"
    table1 = {"M": 0.0059, "B": 0.2336, "K": 58.8796, "P": 0.0184, "alpha": 0.5724,
              "beta": 0.0087, "gamma": 0.1137}
    fit.write_text(json.dumps({"params": dict(table1, M=0.0118)}))
    out = tmp_path / "c.json"
    assert _run(["check", "--horizon", "0.05", "--params-json", str(fit),
                 "--json", str(out)])[0] == 0
    # ||[[0,1],[-K/M,-B/M]]||_2 with the doubled mass: about half the Table 1 value
    K, M, B = 58.8796, 0.0118, 0.2336
    a, b = K / M, B / M
    tr = 1 + a * a + b * b
    lip = math.sqrt(tr / 2 + math.sqrt(tr * tr / 4 - a * a))
    checks = {c["key"]: c for c in json.loads(out.read_text())["checks"]}
    assert checks["lipschitz"]["values"]["lipschitz_constant"] == pytest.approx(lip)


def test_compare_designs_plot_and_chattering_columns(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = tmp_path / "cmp.json"
    status, out, _ = _run(["compare", "--horizon", "0.1", "--window", "0.05",
                           "--variant", "robust:c1=40,Ks=120,sigma=0.5,mu=10,L=5",
                           "--variant", "slow:c1=0.2", "--json", str(path), "--plot"])
    assert status == 0
    assert "ETSMC robust (exact trigger)" in out and "switches/s" in out and "bias" in out
    rows = json.loads(path.read_text())["controllers"]
    assert list(rows) == ["etsmc", "etsmc_sampled", "etsmc_robust", "etsmc_robust_sampled",
                          "etsmc_slow", "etsmc_slow_sampled", "periodic_smc",
                          "boundary_layer_smc", "pid_inverse"]
    assert rows["etsmc_robust"]["label"] == "ETSMC robust (exact trigger)"
    for r in rows.values():
        assert r["bias"] is not None and r["updates_per_s"] > 0
    assert rows["pid_inverse"]["limit_cycle_s"] is None       # no sliding variable
    assert rows["periodic_smc"]["updates_per_s"] == pytest.approx(1e4)
    # the robust design differs from the paper's; the unnamed settings are --c1 ... --L
    assert rows["etsmc_robust"]["updates"] != rows["etsmc"]["updates"]
    png = tmp_path / "compare.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cmp.json", "compare.png"]


def test_compare_design_is_the_library_design(tmp_path):
    from piezo_control import ETSMC, Step, compare

    path = tmp_path / "c.json"
    assert _run(["compare", "--horizon", "0.05", "--Ks", "9", "--variant", "a:c1=2",
                 "--json", str(path)])[0] == 0
    row = json.loads(path.read_text())["controllers"]["etsmc_a"]
    lib = compare(Step(1.0), 0.05, include=["etsmc"], controller=ETSMC(Ks=9.0),
                  designs={"a": ETSMC(c1=2.0, Ks=9.0)})
    assert row["updates"] == lib.rows["ETSMC a (exact trigger)"]["updates"]
    assert row["rmse"] == pytest.approx(lib.rows["ETSMC a (exact trigger)"]["rmse"],
                                        rel=1e-12)


def test_compare_model_and_voltage_limits(tmp_path):
    table1 = {"M": 0.0059, "B": 0.2336, "K": 58.8796, "P": 0.0184, "alpha": 0.5724,
              "beta": 0.0087, "gamma": 0.1137}
    fit = tmp_path / "model.json"
    fit.write_text(json.dumps(dict(table1, K=1.2 * table1["K"])))
    path = tmp_path / "c.json"
    assert _run(["compare", "--horizon", "0.1", "--model-json", str(fit), "--u-max", "20",
                 "--json", str(path)])[0] == 0
    rows = json.loads(path.read_text())["controllers"]
    assert all(r["max_abs_u"] <= 20 + 1e-12 for r in rows.values())
    ref = tmp_path / "r.json"
    assert _run(["compare", "--horizon", "0.1", "--json", str(ref)])[0] == 0
    base = json.loads(ref.read_text())["controllers"]
    assert rows["etsmc"]["rmse"] != base["etsmc"]["rmse"]


@pytest.mark.parametrize("argv, needle", [
    (["compare", "--variant", "robust"], "expected NAME:K=V"),
    (["compare", "--variant", "r:c2=1"], "K one of"),
    (["compare", "--variant", "r:c1=x"], "r:c1=x"),
    (["compare", "--variant", "r:c1=1,c1=2"], "given twice"),
    (["compare", "--variant", "r:sigma=2"], "sigma"),
    (["compare", "--variant", "r:c1=1", "--variant", "r:c1=2"], "'r' is given twice"),
    (["compare", "--variant", "9r:c1=1", "--horizon", "0.01"], "designs"),
    (["compare", "--window", "0"], "argument --window"),
])
def test_compare_design_errors_exit_2(argv, needle):
    status, _, err = _run(argv)
    assert status == 2
    assert needle in err and len(err.strip().splitlines()) == 1
