"""identify(validate=...), the at-rest check, and restarts over an executor."""

import concurrent.futures
import math
import multiprocessing
import warnings
from pathlib import Path

import numpy as np
import pytest

from piezo_control import PZS001
from piezo_control.identification import (
    NotAtRestWarning,
    identify,
    rest_check,
    simulate_output,
    synthetic_data,
)
from piezo_control.io.data import read_smarthysteresis

DATA = Path(__file__).resolve().parents[1] / "docs" / "data" / "smarthysteresis" / \
    "hysteresis_v_150_1hz.csv"


@pytest.fixture(scope="module")
def rec():
    return synthetic_data(PZS001, duration=2.0, dt=1e-3, noise=0.01, seed=5)


def ls(rec, y=None, **kw):
    return identify(rec.t, rec.u, rec.y if y is None else y, method="least_squares",
                    initial=PZS001, **kw)


# ----------------------------------------------------------------------------
# Validation window
# ----------------------------------------------------------------------------
def test_window_is_not_fitted(rec):
    """Garbage in the window changes nothing of the fit; its RMSE shows on the window."""
    win = (rec.t >= 0.8) & (rec.t < 1.2)
    garbage = rec.y + np.where(win, 50.0, 0.0)
    a = ls(rec, validate=(0.8, 1.2))
    b = ls(rec, garbage, validate=(0.8, 1.2))
    assert a.params == b.params and a.offset == b.offset and a.h0 == b.h0
    assert a.ndata == b.ndata == rec.t.size - int(win.sum())
    # the validation RMSE, from an independent code path (simulate_output on the record)
    for res, y in ((a, rec.y), (b, garbage)):
        ym = simulate_output(rec.t, rec.u, res.params, h0=res.h0, offset=res.offset)
        ref = math.sqrt(np.mean((y - ym)[win] ** 2))
        assert res.validation["rmse"] == pytest.approx(ref, rel=1e-9)
        assert res.validation["samples"] == int(win.sum())
    assert a.validation["rmse"] == pytest.approx(0.01, rel=0.2)  # the noise level
    assert b.validation["rmse"] == pytest.approx(50.0, rel=0.01)
    assert "rmse (validation)" in a.fit_report()


def test_window_at_the_end_is_a_shorter_record(rec):
    a = ls(rec, validate=(1.5, math.inf))
    n = int(np.sum(rec.t < 1.5))
    b = identify(rec.t[:n], rec.u[:n], rec.y[:n], method="least_squares", initial=PZS001,
                 validate=None)
    assert a.params == b.params and a.mse == b.mse and a.ndata == n
    assert a.validation["t1"] == math.inf and a.validation["samples"] == rec.t.size - n


@pytest.mark.parametrize("validate, exc, match", [
    ((5.0, 6.0), ValueError, "holds no sample"),
    ((-1.0, 1.9995), ValueError, "leaves 1 samples to fit"),
    ((1.0, 1.0), ValueError, "t0 < t1"),
    (1.0, TypeError, "a pair"),
    ((float("nan"), 1.0), ValueError, "validate\\[0\\]"),
])
def test_window_errors(rec, validate, exc, match):
    with pytest.raises(exc, match=match):
        ls(rec, validate=validate)


# ----------------------------------------------------------------------------
# At rest?
# ----------------------------------------------------------------------------
def test_a_synthetic_record_starts_at_rest(rec):
    assert rest_check(rec.t, rec.u, rec.y) == []


def test_voltage_jump_at_the_start_warns():
    t = np.arange(2000) * 1e-3
    u = np.where(t >= 0.003, 60.0, 0.0) + 40 * np.sin(2 * np.pi * t)
    rec = synthetic_data(PZS001, duration=1.999, dt=1e-3, u=u, noise=0.01, seed=0)
    notes = rest_check(rec.t, rec.u, rec.y)
    assert len(notes) >= 1 and "voltage jumps by 60" in notes[0] and "t = 0.003" in notes[0]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = ls(rec, crop=False)  # by default the jump is cropped away (said in the notes)
    assert [w.category for w in caught] == [NotAtRestWarning] * len(notes)
    assert [str(w.message) for w in caught] == notes
    assert res.warnings == notes and res.to_dict()["warnings"] == notes
    assert "voltage jumps" in res.fit_report()
    cropped = ls(rec)
    assert cropped.preprocess["t_start"] > 0.2 and "jumps by 60" in cropped.preprocess["notes"][0]
    assert not any("does not start at rest" in w for w in cropped.warnings)


def test_a_record_cut_in_a_transient_warns():
    # a staircase record cut 3 ms after a step: the stage (16 Hz resonance) still moves
    full = synthetic_data(PZS001, duration=4.0, dt=1e-3, kind="staircase", seed=2)
    k = int(np.flatnonzero(np.diff(full.u) != 0)[0]) + 3
    t, u, y = full.t[k:], full.u[k:], full.y[k:]
    notes = rest_check(t, u, y)
    assert len(notes) == 1 and "displacement varies" in notes[0]


def test_the_bundled_record():
    """Measured: from its start (0 V, still) and from 3.5 s at rest; cut at the jump, not."""
    r = read_smarthysteresis(DATA)
    assert rest_check(*r.window(None, None)) == []
    assert rest_check(*r.window(3.5, None)) == []
    at_jump = rest_check(*r.window(3.256, None))
    assert len(at_jump) >= 1 and "voltage jumps by 87.1 V" in at_jump[0]
    after = rest_check(*r.window(3.2575, None))
    assert len(after) == 1 and "displacement varies" in after[0]


# ----------------------------------------------------------------------------
# Restarts over an executor
# ----------------------------------------------------------------------------
def test_restarts_identical_on_a_process_pool():
    rec = synthetic_data(PZS001, duration=1.0, dt=1e-3, noise=0.01, seed=8)
    kw = {"method": "ade-jaya", "seed": 4, "max_evals": 1500, "restarts": 2, "polish": False}
    serial = identify(rec.t, rec.u, rec.y, **kw)
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=ctx) as pool, \
            warnings.catch_warnings():
        pooled = identify(rec.t, rec.u, rec.y, executor=pool, **kw)
    assert pooled.params == serial.params and pooled.mse == serial.mse
    assert pooled.offset == serial.offset and pooled.h0 == serial.h0
    assert pooled.nfev == serial.nfev and pooled.message == serial.message
    np.testing.assert_array_equal(pooled.history, serial.history)
    assert "best of 3 run(s)" in serial.message


def test_each_restart_has_its_own_seed():
    rec = synthetic_data(PZS001, duration=1.0, dt=1e-3, noise=0.01, seed=8)
    kw = {"method": "ade-jaya", "max_evals": 1500, "restarts": 2, "polish": False}
    a = identify(rec.t, rec.u, rec.y, seed=4, **kw)
    b = identify(rec.t, rec.u, rec.y, seed=np.random.default_rng(4), **kw)
    c = identify(rec.t, rec.u, rec.y, seed=4, **kw)
    assert a.params == c.params
    runs = a.message.split("best of 3 run(s): ")[1]
    assert len(set(runs.rstrip(")").split(", "))) == 3  # three different runs
    b2 = identify(rec.t, rec.u, rec.y, seed=np.random.default_rng(4), **kw)
    assert b.params == b2.params  # a Generator seed: one draw from it seeds the study


def test_executor_type_is_checked(rec):
    with pytest.raises(TypeError, match="`executor` must be a concurrent.futures.Executor"):
        identify(rec.t, rec.u, rec.y, executor="pool")
