"""Hardening of piezo_control.identify: failed fits are reported, budgets are honest, bad
records and options get clear errors, and the JSON output is atomic and strict."""

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from piezo_control.identification import (
    default_bounds,
    identify,
    mse_objective,
    simulate_output,
    synthetic_data,
)
from piezo_control.io.data import read_smarthysteresis
from piezo_control.model.params import PZS001

REAL = Path(__file__).resolve().parents[1] / "docs" / "data" / "smarthysteresis" / \
    "hysteresis_v_150_1hz.csv"


@pytest.fixture(scope="module")
def rec():
    return synthetic_data(PZS001, duration=1.0, dt=1e-3, noise=0.001, seed=1)


def strict_json(text):
    def refuse(name):
        raise AssertionError(f"non-standard JSON constant {name}")
    return json.loads(text, parse_constant=refuse)


# ----------------------------------------------------------------------------
# A fit where every candidate diverges is a failure, never success with nan
# ----------------------------------------------------------------------------
FAILING = [
    pytest.param(dict(bounds={"alpha": (1e300, 1e301)}), id="alpha-1e300"),
    pytest.param(dict(fixed={"M": 1e-300}), id="M-1e-300"),  # 1e-308: K/M overflows, refused
    pytest.param(dict(bounds={"beta": (-10.0, -5.0)}), id="negative-beta"),
]


@pytest.mark.parametrize("method", ["ade-jaya", "de", "least_squares"])
@pytest.mark.parametrize("kwargs", FAILING)
def test_all_candidates_penalised_is_failure(rec, method, kwargs):
    res = identify(rec.t, rec.u, rec.y, method=method, seed=0, max_evals=400, **kwargs)
    assert res.success is False and res.converged is False
    assert res.status == "failed"
    assert "penalty" in res.message or "not finite" in res.message
    # an independent code path agrees that the returned parameters do not give a fit
    ref = mse_objective(rec.t, rec.u, rec.y, res.params, h0=res.h0, offset=res.offset)
    assert not math.isfinite(ref) or ref > 1e6 * np.var(rec.y)
    assert not math.isfinite(res.mse) or res.mse > 1e6 * np.var(rec.y)
    report = res.fit_report()
    assert "success            = False" in report and "failed" in report
    assert "residual lag-1" not in report  # no residual statistics for a failed fit
    d = strict_json(json.dumps(res.to_dict(), allow_nan=False))
    assert d["success"] is False and d["status"] == "failed"
    if not math.isfinite(res.mse):
        assert d["mse"] is None


# ----------------------------------------------------------------------------
# Budget exhaustion is reported as such
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["ade-jaya", "de"])
def test_budget_exhausted_without_polish(rec, method):
    res = identify(rec.t, rec.u, rec.y, method=method, seed=1, max_evals=120, polish=False,
                   restarts=0)
    assert res.status == "budget exhausted" and res.converged is False
    assert res.success is False
    assert "maximum number of evaluations reached" in res.message
    assert "status             = budget exhausted" in res.fit_report()


def test_budget_exhausted_then_polished_says_so(rec):
    res = identify(rec.t, rec.u, rec.y, method="ade-jaya", seed=1, max_evals=120, restarts=0)
    assert res.status == "budget exhausted" and res.converged is False
    assert math.isfinite(res.mse)
    report = res.fit_report()
    status_line = next(ln for ln in report.splitlines() if "status " in ln)
    if res.success:  # the polish converged: the report explains what success means here
        assert "polish converged" in status_line and "raise max_evals" in status_line
    assert "success            = True (maximum" not in report
    assert res.to_dict()["status"] == "budget exhausted"


def test_least_squares_budget_exhausted():
    # a measured record from the box centre: least squares needs more than its minimum of
    # 10 iterations
    rec = read_smarthysteresis(REAL).window(3.5, 5.0)
    res = identify(rec.t[::4], rec.u[::4], rec.y[::4], method="least_squares", max_evals=1)
    assert res.status == "budget exhausted" and not res.success and not res.converged
    assert "maximum number of evaluations reached" in res.message


def test_converged_fit_status(rec):
    res = identify(rec.t, rec.u, rec.y, method="least_squares", initial=PZS001, offset=False,
                   h0=False)
    assert res.success and res.converged and res.status == "converged"
    assert "status             = converged" in res.fit_report()


def test_huge_restarts_stay_within_the_budget(rec):
    res = identify(rec.t, rec.u, rec.y, method="ade-jaya", seed=0, max_evals=200,
                   restarts=10**12, polish=False)
    assert res.nfev <= 200 + 2 * len(res.free) + 2 * 40
    assert res.status == "budget exhausted"


# ----------------------------------------------------------------------------
# Records: types, None, magnitudes, sampling
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["t", "u", "y"])
def test_none_and_complex_records_name_the_argument(rec, which):
    base = {"t": rec.t, "u": rec.u, "y": rec.y}
    for bad in (None, base[which] + 1e-3j):
        args = dict(base, **{which: bad})
        with pytest.raises(TypeError, match=f"`{which}` must"):
            identify(args["t"], args["u"], args["y"])
        with pytest.raises(TypeError, match=f"`{which}` must"):
            mse_objective(args["t"], args["u"], args["y"])
        with pytest.raises(TypeError, match=f"`{which}` must"):
            default_bounds(args["t"], args["u"], args["y"])
        if which != "y":
            with pytest.raises(TypeError, match=f"`{which}` must"):
                simulate_output(args["t"], args["u"])


@pytest.mark.parametrize("which", ["t", "u", "y"])
def test_values_beyond_float_squares_are_refused(rec, which):
    base = {"t": rec.t, "u": rec.u, "y": rec.y}
    args = dict(base, **{which: base[which] * 1e200 + (1.0 if which == "t" else 0.0)})
    with pytest.raises(ValueError, match=f"`{which}` holds values up to .* in magnitude"):
        identify(args["t"], args["u"], args["y"])
    with pytest.raises(ValueError, match=f"`{which}` holds values"):
        default_bounds(args["t"], args["u"], args["y"])


def test_too_long_sampling_period_needs_mechanics_bounds(rec):
    t = rec.t * 1000.0  # dt = 1 s: no resonance above 1 Hz can be resolved
    with pytest.raises(ValueError, match="too long for the default bounds of M and B"):
        identify(t, rec.u, rec.y)
    with pytest.raises(ValueError, match="too long"):
        default_bounds(t, rec.u, rec.y)
    # with M and B given the fit runs (quasi-static record: M and B barely matter)
    res = identify(t, rec.u, rec.y, method="least_squares", initial=PZS001,
                   fixed={"M": PZS001.M, "B": PZS001.B})
    assert res.success and math.isfinite(res.mse)


@pytest.mark.parametrize("value, exc, match", [
    (math.nan, ValueError, "`dt_rtol` must be finite"),
    (-1.0, ValueError, "`dt_rtol` must be > 0"),
    (1.5, ValueError, "`dt_rtol` must be < 1"),
    ("x", TypeError, "`dt_rtol` must be a real number"),
])
def test_dt_rtol_is_validated(rec, value, exc, match):
    for call in (lambda: identify(rec.t, rec.u, rec.y, dt_rtol=value),
                 lambda: default_bounds(rec.t, rec.u, rec.y, dt_rtol=value),
                 lambda: simulate_output(rec.t, rec.u, dt_rtol=value)):
        with pytest.raises(exc, match=match):
            call()


def test_dt_rtol_is_used_by_default_bounds(rec):
    t = rec.t.copy()
    t[100] += 0.3e-3  # a 30 % jitter of one step
    with pytest.raises(ValueError, match="uniformly sampled"):
        default_bounds(t, rec.u, rec.y)
    loose = default_bounds(t, rec.u, rec.y, dt_rtol=0.5)
    assert loose["P"] == default_bounds(rec.t, rec.u, rec.y)["P"]
    res = identify(t, rec.u, rec.y, method="least_squares", initial=PZS001, dt_rtol=0.5)
    assert math.isfinite(res.mse)


# ----------------------------------------------------------------------------
# Sizes refused up front
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs, match", [
    (dict(popsize=100_000_000), r"population of 100,000,000 candidates .* would need .* GiB"),
    (dict(max_evals=10**15), r"history of max_evals = .* would need .* GiB"),
    (dict(popsize=4), "`popsize` must be an integer >= 5"),
    (dict(popsize=2.5), "`popsize` must be an integer >= 5"),
    (dict(max_evals=True), "`max_evals` must be a positive integer"),
])
def test_sizes_refused_up_front(rec, kwargs, match):
    with pytest.raises(ValueError, match=match):
        identify(rec.t, rec.u, rec.y, method="ade-jaya", **kwargs)


@pytest.mark.parametrize("kwargs", [dict(polish="yes"), dict(progress=1)])
def test_flags_must_be_booleans(rec, kwargs):
    with pytest.raises(TypeError, match="must be True or False"):
        identify(rec.t, rec.u, rec.y, **kwargs)


# ----------------------------------------------------------------------------
# JSON: strict and atomic
# ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fitted(rec):
    return identify(rec.t, rec.u, rec.y, method="least_squares", initial=PZS001,
                    bounds={"K": (10.0, 200.0)})  # K free: infinite standard errors


def test_to_json_is_strict(fitted, tmp_path):
    assert any(math.isinf(v) for v in fitted.stderr.values())
    path = tmp_path / "fit.json"
    fitted.to_json(path)
    d = strict_json(path.read_text(encoding="utf-8"))
    assert d["params"] == fitted.params.as_dict()
    assert d["stderr"]["K"] is None and d["status"] == fitted.status
    assert d["mse"] == pytest.approx(fitted.mse)
    assert [p.name for p in tmp_path.iterdir()] == ["fit.json"]  # no temporary left


def test_to_json_never_half_written(fitted, tmp_path, monkeypatch):
    path = tmp_path / "fit.json"
    path.write_text("old", encoding="utf-8")

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        fitted.to_json(path)
    assert path.read_text(encoding="utf-8") == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["fit.json"]


def test_to_json_of_a_failed_fit(rec, tmp_path):
    res = identify(rec.t, rec.u, rec.y, method="least_squares",
                   bounds={"alpha": (1e300, 1e301)})
    path = tmp_path / "failed.json"
    res.to_json(path)
    d = strict_json(path.read_text(encoding="utf-8"))
    assert d["success"] is False and d["status"] == "failed" and d["mse"] is None
    with pytest.raises(OSError):
        res.to_json(os.path.join(tmp_path, "missing-folder", "x.json"))


@pytest.mark.parametrize("method", ["ade-jaya", "de", "least_squares"])
def test_only_the_offset_free(method):
    rec = synthetic_data(PZS001, duration=1.0, dt=1e-3, noise=0.001, offset=0.3, seed=1)
    res = identify(rec.t, rec.u, rec.y, method=method, seed=0, validate=None,
                   fixed=dict(PZS001.as_dict(), h0=0.0))
    assert res.free == ("offset",) and res.success and res.status == "converged"
    # the least-squares offset is the mean residual of the true model
    assert res.offset == pytest.approx(np.mean(rec.y - simulate_output(rec.t, rec.u)),
                                       abs=1e-9)
