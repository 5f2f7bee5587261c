"""Tests of piezo_control.identify: the exact sampled model, objective (3), the optimisers,
identifiability and the uncertainty report."""

import json
import math
from pathlib import Path

import control as ct
import numpy as np
import pytest

from piezo_control.blocks.plant import sampled_piezo_plant
from piezo_control.identification import (
    IdentificationResult,
    default_bounds,
    excitation,
    identify,
    mse_objective,
    simulate_output,
    synthetic_data,
)
from piezo_control.identification.model import SampledModel
from piezo_control.io.data import read_smarthysteresis
from piezo_control.model.hysteresis import bouc_wen_path
from piezo_control.model.params import PZS001

#: A parameter set that is not PZS001 (all six fitted values differ).
TRUE = PZS001.replace(M=0.0072, B=0.27, P=0.0205, alpha=0.5, beta=0.016, gamma=0.098)
FITTED = ("M", "B", "P", "alpha", "beta", "gamma")
REAL = Path(__file__).resolve().parents[1] / "docs" / "data" / "smarthysteresis" / \
    "hysteresis_v_150_1hz.csv"


def rel_err(result, true=TRUE):
    return {n: abs(result.values[n] / getattr(true, n) - 1) for n in FITTED}


@pytest.fixture(scope="module")
def clean():
    return synthetic_data(TRUE, duration=4.0, dt=1e-3, seed=11)


@pytest.fixture(scope="module")
def noisy():
    return synthetic_data(TRUE, duration=6.0, dt=1e-3, noise=0.01, offset=0.2, seed=12)


# ----------------------------------------------------------------------------
# The exact sampled model against independent references
# ----------------------------------------------------------------------------
def test_simulate_matches_python_control_sampled_plant():
    dt = 1e-3
    t = np.arange(0, 0.6, dt)
    u = excitation("mixed", t, amplitude=80.0, seed=3)
    h0, off = 0.03, -0.4
    y = simulate_output(t, u, TRUE, h0=h0, offset=off)
    plant = sampled_piezo_plant(TRUE, dt=dt)
    ref = ct.input_output_response(plant, t, u, [TRUE.P * u[0] - h0, 0.0, h0, u[0]])
    np.testing.assert_allclose(y, ref.outputs[0] + off, rtol=0, atol=1e-12)


def test_static_equilibrium_start_and_constant_input():
    t = np.arange(0, 0.1, 1e-3)
    y = simulate_output(t, np.full(t.size, 40.0), TRUE, h0=0.05, offset=1.0)
    np.testing.assert_allclose(y, TRUE.P * 40.0 - 0.05 + 1.0, atol=1e-13)


def test_slow_input_follows_quasi_static_loop():
    # far below resonance the displacement is P u - h with h from the hysteresis path
    t = np.arange(0, 20.0, 1e-3)
    u = 50 - 50 * np.cos(2 * np.pi * 0.05 * t)
    y = simulate_output(t, u, TRUE)
    static = TRUE.P * u - bouc_wen_path(u, 0.0, TRUE)
    assert np.max(np.abs(y - static)) < 2e-3 * np.ptp(static)


def test_population_pass_equals_per_candidate_runs(clean):
    model = SampledModel(clean.u, 1e-3)
    rng = np.random.default_rng(0)
    base = np.array([TRUE.M, TRUE.B, TRUE.K, TRUE.P, TRUE.alpha, TRUE.beta, TRUE.gamma, 0.1, 0.0])
    theta = base * rng.uniform(0.7, 1.3, (6, base.size))
    batch = model.outputs(theta)
    for row, yb in zip(theta, batch, strict=True):
        p = PZS001.replace(**dict(zip(("M", "B", "K", "P", "alpha", "beta", "gamma"), row[:7],
                                      strict=True)))
        np.testing.assert_allclose(yb, simulate_output(clean.t, clean.u, p, offset=row[7],
                                                       h0=row[8]), rtol=0, atol=1e-13)


def test_objective_is_mean_squared_error(clean):
    assert mse_objective(clean.t, clean.u, clean.y_true, TRUE) == 0.0
    other = TRUE.replace(P=0.021)
    expect = np.mean((clean.y_true - simulate_output(clean.t, clean.u, other)) ** 2)
    assert mse_objective(clean.t, clean.u, clean.y_true, other) == pytest.approx(expect)


# ----------------------------------------------------------------------------
# Identifiability
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("c", [0.1, 3.0, 250.0])
def test_scaling_m_b_k_leaves_output_unchanged(clean, c):
    scaled = TRUE.replace(M=c * TRUE.M, B=c * TRUE.B, K=c * TRUE.K)
    np.testing.assert_allclose(simulate_output(clean.t, clean.u, scaled),
                               clean.y_true, rtol=0, atol=1e-10)


def test_fixed_k_at_other_value_recovers_ratios(clean):
    k_fix = 10.0
    start = {"M": TRUE.M * k_fix / TRUE.K * 1.1, "B": TRUE.B * k_fix / TRUE.K * 0.9,
             "P": 0.02, "alpha": 0.45, "beta": 0.02, "gamma": 0.09}
    res = identify(clean.t, clean.u, clean.y, method="least_squares", fixed={"K": k_fix},
                   initial=start, offset=False, h0=False)
    assert res.params.K == k_fix
    assert res.params.M / k_fix == pytest.approx(TRUE.M / TRUE.K, rel=1e-6)
    assert res.params.B / k_fix == pytest.approx(TRUE.B / TRUE.K, rel=1e-6)
    assert "K" in res.fixed and "identifiable" in res.fit_report()


def test_freeing_k_is_reported_unidentifiable(clean):
    res = identify(clean.t, clean.u, clean.y, method="least_squares", initial=TRUE,
                   bounds={"K": (10.0, 200.0)}, offset=False, h0=False)
    assert res.mse < 1e-12
    assert {"M", "B", "K"} <= set(res.uncertainty["singular"])
    assert all(math.isinf(res.stderr[n]) for n in ("M", "B", "K"))
    assert np.isfinite(res.stderr["P"])
    report = res.fit_report()
    assert "not identifiable" in report and "singular Jacobian" in report


# ----------------------------------------------------------------------------
# Recovery of known parameters
# ----------------------------------------------------------------------------
def test_local_recovery_noise_free(clean):
    start = {n: getattr(TRUE, n) * f for n, f in zip(FITTED, (1.2, 0.8, 1.1, 0.9, 1.3, 0.85),
                                                     strict=True)}
    res = identify(clean.t, clean.u, clean.y, method="least_squares", initial=start,
                   offset=False, h0=False)
    assert res.success
    assert max(rel_err(res).values()) < 1e-6
    assert res.rmse < 1e-8


@pytest.mark.parametrize("method", ["ade-jaya", pytest.param("de", marks=pytest.mark.slow)])
def test_global_recovery_noise_free(clean, method):
    res = identify(clean.t, clean.u, clean.y, method=method, seed=2, restarts=0)
    assert res.success, res.message
    assert max(rel_err(res).values()) <= 0.005, rel_err(res)
    assert abs(res.offset) < 1e-6 and abs(res.h0) < 1e-6
    assert res.rmse < 1e-6
    # the history is monotone and ends at the optimum
    assert np.all(np.diff(res.history[:, 1]) <= 0)
    assert res.history[-1, 1] == pytest.approx(res.mse, rel=1e-6, abs=1e-16)


@pytest.fixture(scope="module")
def noisy_fits(noisy):
    return {m: identify(noisy.t, noisy.u, noisy.y, method=m, seed=5, restarts=1, validate=None)
            for m in ("ade-jaya", "de")}


@pytest.mark.slow  # long end to end: CI's second step (pytest -m slow)
def test_noisy_mse_near_noise_variance(noisy, noisy_fits):
    for res in noisy_fits.values():
        assert 0.95 * 1e-4 < res.mse < 1.03e-4
        # at most what the true parameters achieve (they are one candidate)
        true_mse = mse_objective(noisy.t, noisy.u, noisy.y, TRUE, offset=0.2)
        assert res.mse <= true_mse * (1 + 1e-9)
        assert max(rel_err(res).values()) < 0.03
        assert res.offset == pytest.approx(0.2, abs=0.01)


@pytest.mark.slow  # long end to end: CI's second step (pytest -m slow)
def test_ade_jaya_and_de_reach_the_same_optimum(noisy_fits):
    a, d = noisy_fits["ade-jaya"], noisy_fits["de"]
    assert a.mse == pytest.approx(d.mse, rel=1e-6)
    for n in FITTED:
        assert a.values[n] == pytest.approx(d.values[n], rel=1e-3)


@pytest.mark.slow  # long end to end: CI's second step (pytest -m slow)
def test_standard_errors_cover_the_truth(noisy_fits):
    res = noisy_fits["ade-jaya"]
    for n in FITTED:
        z = abs(res.values[n] - getattr(TRUE, n)) / res.stderr[n]
        assert z < 5, (n, z)
    c = res.correl
    np.testing.assert_allclose(c, c.T)
    np.testing.assert_allclose(np.diag(c), 1.0)
    assert np.all(np.abs(c) <= 1 + 1e-9)
    assert res.uncertainty["rho1"] < 0.1  # white noise


def test_determinism_for_a_seed(clean):
    kw = dict(seed=7, max_evals=400, polish=False, restarts=0)
    for method in ("ade-jaya", "de"):
        a = identify(clean.t, clean.u, clean.y, method=method, **kw)
        b = identify(clean.t, clean.u, clean.y, method=method, **kw)
        c = identify(clean.t, clean.u, clean.y, method=method, **dict(kw, seed=8))
        assert a.values == b.values and a.nfev == b.nfev
        np.testing.assert_array_equal(a.history, b.history)
        assert a.values != c.values
        assert a.nfev <= 400 + 2 * len(a.free) + 1


def test_budget_exhaustion_is_not_success(clean):
    res = identify(clean.t, clean.u, clean.y, method="ade-jaya", seed=1, max_evals=100,
                   polish=False)
    assert not res.success
    assert "maximum number of evaluations" in res.message


def test_restarts_keep_the_best_run(clean):
    one = identify(clean.t, clean.u, clean.y, method="ade-jaya", seed=3, max_evals=900,
                   polish=False, restarts=0)
    three = identify(clean.t, clean.u, clean.y, method="ade-jaya", seed=3, max_evals=2700,
                     polish=False,  # 3 x 900
                     restarts=2)
    assert "best of 1 run(s)" in one.message and "best of 3 run(s)" in three.message
    runs = [float(v) for v in three.message.split("run(s): ")[1].rstrip(")").split(", ")]
    assert runs[0] == pytest.approx(one.mse, rel=1e-3)  # the first run is the same run
    assert three.mse == pytest.approx(min(runs), rel=1e-3) and three.mse <= one.mse


def test_progress_goes_to_stderr(clean, capsys):
    identify(clean.t, clean.u, clean.y, method="ade-jaya", seed=1, max_evals=200, polish=False,
             progress=True)
    out, err = capsys.readouterr()
    assert out == ""
    assert "identify: nfev=" in err


def test_result_serialises_and_reports(clean):
    res = identify(clean.t, clean.u, clean.y, method="least_squares", initial=TRUE)
    assert isinstance(res, IdentificationResult)
    d = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert set(d["params"]) == {"M", "B", "K", "P", "alpha", "beta", "gamma"}
    for key in ("mse", "rmse", "offset", "h0", "stderr", "nfev", "success"):
        assert key in d
    report = res.fit_report()
    for name in ("M", "alpha", "gamma", "offset", "h0", "mse (objective 3)"):
        assert name in report
    np.testing.assert_allclose(res.simulate(clean.t, clean.u), clean.y, atol=1e-8)


# ----------------------------------------------------------------------------
# Argument validation
# ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(method="newton"), "`method` must be one of"),
        (dict(bounds={"Q": (0, 1)}), "unknown parameter 'Q' in `bounds`"),
        (dict(bounds={"alpha": (1.0, 0.5)}), r"bounds\['alpha'\] must have low < high"),
        (dict(bounds={"alpha": (0.0, math.inf)}), r"must be finite"),
        (dict(bounds={"alpha": 3}), r"must be a pair"),
        (dict(bounds={"P": (-1.0, 1.0)}), r"bounds\['P'\] must be > 0"),
        (dict(fixed={"zeta": 1.0}), "unknown parameter 'zeta' in `fixed`"),
        (dict(fixed={"M": -1.0}), r"BoucWenParams.M must be > 0"),
        (dict(fixed={"alpha": 0.5}, bounds={"alpha": (0, 1)}), "both fixed and bounded"),
        (dict(initial={"alpha": 5.0}), r"initial\['alpha'\] = 5.0 lies outside its bounds"),
        (dict(initial={"foo": 1.0}), "unknown parameter 'foo' in `initial`"),
        (dict(max_evals=0), "`max_evals` must be a positive integer"),
        (dict(tol=-1.0), "`tol` must be > 0"),
        (dict(restarts=-1), "`restarts` must be a non-negative integer"),
        (dict(offset=False, fixed={"offset": 1.0}), "given both"),
    ],
)
def test_invalid_arguments(clean, kwargs, match):
    with pytest.raises(ValueError, match=match):
        identify(clean.t, clean.u, clean.y, **kwargs)


@pytest.mark.parametrize("kwargs", [dict(initial=[1, 2]), dict(fixed=[("K", 1.0)]),
                                    dict(bounds=[("P", (0, 1))])])
def test_wrong_argument_types(clean, kwargs):
    with pytest.raises(TypeError):
        identify(clean.t, clean.u, clean.y, **kwargs)


def test_record_validation(clean):
    t, u, y = clean.t, clean.u, clean.y
    with pytest.raises(ValueError, match="equal lengths"):
        identify(t, u[:-1], y)
    with pytest.raises(ValueError, match="at least 10 samples"):
        identify(t[:5], u[:5], y[:5])
    bad = y.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="`y` must be finite, got nan at index 3"):
        identify(t, u, bad)
    with pytest.raises(ValueError, match="strictly increasing"):
        identify(t[::-1], u, y)
    jitter = t.copy()
    jitter[100] += 0.3e-3
    with pytest.raises(ValueError, match="uniformly sampled"):
        identify(jitter, u, y)
    # within the tolerance the record is accepted
    ok = t.copy()
    ok[100] += 1e-8
    assert mse_objective(ok, u, clean.y_true, TRUE) < 1e-20
    with pytest.raises(ValueError, match="constant"):
        default_bounds(t, np.ones_like(u), y)


def test_everything_fixed_is_an_error(clean):
    fixed = dict(TRUE.as_dict(), offset=0.0, h0=0.0)
    with pytest.raises(ValueError, match="nothing to identify"):
        identify(clean.t, clean.u, clean.y, fixed=fixed)


def test_excitations_and_synthetic_data():
    t = np.arange(0, 3.0, 1e-3)
    for kind in ("mixed", "staircase", "sine", "nested"):
        u = excitation(kind, t, amplitude=60.0, seed=1)
        assert u.shape == t.shape and u.min() >= 0.0 and u.max() <= 60.0 + 1e-12
    np.testing.assert_array_equal(excitation("staircase", t, seed=4),
                                  excitation("staircase", t, seed=4))
    with pytest.raises(ValueError, match="`kind` must be one of"):
        excitation("chirp", t)
    d = synthetic_data(TRUE, duration=5.0, dt=1e-3, noise=0.02, seed=2)
    assert np.var(d.y - d.y_true) == pytest.approx(4e-4, rel=0.05)
    with pytest.raises(ValueError, match="`noise` must be >= 0"):
        synthetic_data(noise=-1.0)


# ----------------------------------------------------------------------------
# Real measured data (single amplitude): a good fit, honestly uncertain
# ----------------------------------------------------------------------------
@pytest.mark.slow  # long end to end: CI's second step (pytest -m slow)
def test_real_data_fit_and_uncertainty():
    rec = read_smarthysteresis(REAL).window(3.5, None)
    train = rec.window(None, 7.0)
    # the 1 Hz record is oversampled at 5 kHz: fit every 4th sample, validate at full rate
    res = identify(train.t[::4], train.u[::4], train.y[::4], seed=0, restarts=0)
    model = res.simulate(rec.t, rec.u)
    val = rec.t >= 7.0
    val_rmse = float(np.sqrt(np.mean((model[val] - rec.y[val]) ** 2)))
    line = np.polyfit(train.u, train.y, 1)
    line_rmse = float(np.sqrt(np.mean((np.polyval(line, rec.u[val]) - rec.y[val]) ** 2)))
    assert line_rmse == pytest.approx(1.9, abs=0.1)
    assert res.rmse < 0.25 and val_rmse < 0.25 * line_rmse
    # the single-amplitude record leaves parameters poorly determined or strongly coupled
    assert res.poorly_determined() or res.strong_correlations(0.95)
    assert res.uncertainty["rho1"] > 0.5  # model error, not white noise: inflated covariance
    assert res.uncertainty["inflation"] > 3
