"""IdentificationResult.sample: stages from the fit's covariance (statistics, bounds, rejection)."""

import math

import numpy as np
import pytest
from scipy import stats

from piezo_control import PZS001
from piezo_control.identification import IdentificationResult, identify, synthetic_data
from piezo_control.io.stagefile import encode
from piezo_control.model.uncertainty import Stages

N = 10_000
Z = 5.0  # tolerance in standard errors of the estimate


def crafted(free, values, cov, bounds):
    """A result with a given covariance (through the file reader, not through a fit)."""
    cov = np.asarray(cov, float)
    se = np.sqrt(np.diag(cov))
    with np.errstate(invalid="ignore"):
        corr = cov / np.outer(se, se)
    params = dict(PZS001.as_dict(), **{k: v for k, v in values.items() if k in PZS001.as_dict()})
    return IdentificationResult.from_dict(encode({
        "params": params, "offset": values.get("offset", 0.0), "h0": 0.0, "free": list(free),
        "fixed": {k: v for k, v in params.items() if k not in free},
        "bounds": {k: list(bounds[k]) for k in free}, "stderr": dict(zip(free, se, strict=True)),
        "covariance": cov, "correlation": corr, "mse": 1.0, "rmse": 1.0,
        "method": "least_squares", "status": "converged"}))


def check_moments(draws, mean, cov, n):
    """Sample mean and covariance against the law's, within Z standard errors of each."""
    sd = np.sqrt(np.diag(cov))
    np.testing.assert_array_less(np.abs(draws.mean(axis=0) - mean), Z * sd / math.sqrt(n))
    s = np.cov(draws, rowvar=False)
    # Var(S_ij) = (cov_ij^2 + cov_ii cov_jj) / n for normal data
    tol = Z * np.sqrt((cov**2 + np.outer(np.diag(cov), np.diag(cov))) / n)
    np.testing.assert_array_less(np.abs(s - cov), tol)


def test_moments_and_correlations_kept():
    free = ("P", "alpha", "beta", "offset")
    values = {"P": 0.0184, "alpha": 0.5724, "beta": 0.0087, "offset": 0.1}
    sd = np.array([1e-3, 0.02, 5e-4, 0.1])
    corr = np.array([[1.0, 0.9, -0.6, 0.3], [0.9, 1.0, -0.5, 0.2], [-0.6, -0.5, 1.0, 0.0],
                     [0.3, 0.2, 0.0, 1.0]])
    cov = corr * np.outer(sd, sd)
    res = crafted(free, values, cov, {"P": (1e-4, 1.0), "alpha": (0.0, 1.5),
                                      "beta": (0.0, 1.0), "offset": (-10.0, 10.0)})
    st = res.sample(N, seed=1)
    assert isinstance(st, Stages) and len(st) == N and st.rejected == 0
    assert st.kind == "covariance" and st.nominal == res.params
    draws = np.array([[s.P, s.alpha, s.beta] for s in st])
    check_moments(draws, np.array([0.0184, 0.5724, 0.0087]), cov[:3, :3], N)
    r = np.corrcoef(draws, rowvar=False)[0, 1]
    assert abs(r - 0.9) < Z * (1 - 0.81) / math.sqrt(N)  # sd of r ~ (1 - rho^2)/sqrt(n)
    for s in st:  # fixed ones exactly fixed
        assert (s.M, s.B, s.K, s.gamma) == (PZS001.M, PZS001.B, PZS001.K, PZS001.gamma)


@pytest.fixture(scope="module")
def fit():
    rec = synthetic_data(PZS001, duration=2.0, dt=1e-3, noise=0.01, seed=11)
    return identify(rec.t, rec.u, rec.y, method="least_squares", initial=PZS001)


def test_sampling_a_real_fit(fit):
    st = fit.sample(N, seed=7)
    names = [k for k in fit.free if k in ("M", "B", "P", "alpha", "beta", "gamma")]
    assert len(names) == 6 and st.rejected == 0
    idx = [fit.free.index(k) for k in names]
    draws = np.array([[getattr(s, k) for k in names] for s in st])
    check_moments(draws, np.array([fit.values[k] for k in names]),
                  fit.covar[np.ix_(idx, idx)], N)
    assert all(s.K == fit.params.K for s in st)  # K is fixed by default
    lo = np.array([fit.bounds[k][0] for k in names])
    hi = np.array([fit.bounds[k][1] for k in names])
    assert np.all((draws >= lo) & (draws <= hi))


def test_reproducible_per_seed(fit):
    a, b, c = fit.sample(50, seed=3), fit.sample(50, seed=3), fit.sample(50, seed=4)
    assert list(a) == list(b) and list(a) != list(c)
    assert a.seed == 3


def test_draws_outside_the_bounds_are_rejected_and_counted():
    # lower bound at the mean: half the draws fall outside; the kept ones are half-normal
    n, mu, sd = 4000, 0.5, 0.1
    res = crafted(("alpha",), {"alpha": mu}, [[sd**2]], {"alpha": (mu, 1.5)})
    st = res.sample(n, seed=0)
    a = np.array([s.alpha for s in st])
    assert a.min() >= mu and a.max() <= 1.5
    # rejected ~ negative binomial(n, p = 1/2): mean n, sd sqrt(2 n)
    assert abs(st.rejected - n) < Z * math.sqrt(2 * n)
    half_normal_mean = mu + sd * math.sqrt(2 / math.pi)
    assert abs(a.mean() - half_normal_mean) < Z * sd * math.sqrt(1 - 2 / math.pi) / math.sqrt(n)


def test_invalid_draws_are_rejected_and_counted():
    # bounds allow P <= 0, BoucWenParams refuses it: P(reject) = Phi(-1)
    n, mu = 4000, 0.0184
    res = crafted(("P",), {"P": mu}, [[mu**2]], {"P": (-1.0, 1.0)})
    st = res.sample(n, seed=5)
    assert all(s.P > 0 for s in st)
    q = stats.norm.cdf(-1.0)
    mean, sd = n * q / (1 - q), math.sqrt(n * q) / (1 - q)
    assert abs(st.rejected - mean) < Z * sd


def test_errors(fit):
    with pytest.raises(ValueError, match="`n` must be"):
        fit.sample(0, seed=0)
    res = crafted(("alpha",), {"alpha": 0.5}, [[1.0]], {"alpha": (0.5, 0.5 + 1e-9)})
    with pytest.raises(ValueError, match="draws rejected"):
        res.sample(10, seed=0)
    only_offset = crafted(("offset",), {"offset": 0.0}, [[1.0]], {"offset": (-1.0, 1.0)})
    with pytest.raises(ValueError, match="no model parameter was fitted"):
        only_offset.sample(10, seed=0)
    k_free = crafted(("K", "P"), {"K": 50.0, "P": 0.02}, [[np.inf, np.nan], [np.nan, 1e-6]],
                     {"K": (1.0, 100.0), "P": (1e-3, 1.0)})
    with pytest.raises(ValueError, match="K not identifiable"):
        k_free.sample(10, seed=0)
