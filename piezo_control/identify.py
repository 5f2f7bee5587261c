"""Parameter identification of the Bouc-Wen model: objective (3), aDE-Jaya, scipy optimisers.

The identified model is the plant (1)–(2) driven by a *sampled* voltage held between samples
(zero-order hold), started in static equilibrium with the first sample::

    y(t0) = P u(t0) - h0 + offset,   y'(t0) = 0,   h(t0) = h0.

Its output at the sample instants is computed exactly, without an ODE solver, and for a
whole population of candidate parameter sets in one array pass:

1. the hysteresis sequence depends on ``u`` only. On each monotone run of the samples,
   ``h_k = J(h_start, u_start, u_k)`` with the exact jump map ``J`` of
   :mod:`piezo_control.hysteresis` (it is a flow in ``u``), evaluated as one
   ``(population x run length)`` array;
2. the mechanics are a linear second-order system driven by ``w_k = P u_k - h_k``, held over
   ``[t_k, t_{k+1})``. Its exact zero-order-hold discretisation (from
   :class:`piezo_control._mechanics.Mechanics`) is a second-order IIR filter from ``w`` to
   ``y``, applied per candidate with :func:`scipy.signal.lfilter`.

The objective is the mean squared error (3) of the paper,
``f = (1/N) sum_i (yr_i - yBW_i)^2``, minimised by :func:`identify`.

Identifiability
---------------
From ``u -> y`` only ``K/M`` and ``B/M`` of the mechanics are identifiable: multiplying
``M, B, K`` by one factor leaves ``y`` unchanged (divide (1) by ``K``). :func:`identify`
therefore holds ``K`` fixed by default (at ``initial.K`` or the PZS001 value) and fits the
other six parameters, plus the sensor ``offset`` and the initial hysteresis state ``h0``.
"""

from __future__ import annotations

import math
import numbers
import sys
import time
from collections import namedtuple
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, signal

from ._mechanics import Mechanics
from ._validate import real
from .hysteresis import jump_array, monotone_runs
from .params import PZS001, BoucWenParams

__all__ = [
    "identify",
    "IdentificationResult",
    "simulate_output",
    "mse_objective",
    "default_bounds",
    "synthetic_data",
    "excitation",
    "SyntheticData",
    "MODEL_NAMES",
    "PARAM_NAMES",
]

#: The seven parameters of the Bouc-Wen model (1)–(2), in :class:`BoucWenParams` order.
MODEL_NAMES = ("M", "B", "K", "P", "alpha", "beta", "gamma")
#: All quantities :func:`identify` can fit: the model parameters, the sensor offset and h0.
PARAM_NAMES = MODEL_NAMES + ("offset", "h0")
_INDEX = {n: i for i, n in enumerate(PARAM_NAMES)}
#: Parameters searched on a logarithmic scale when their bounds are positive.
_LOG_NAMES = ("M", "B", "K", "P")
#: Parameters searched on an asinh scale (sign-changing, magnitude unknown over decades).
_ASINH_NAMES = ("beta", "gamma")
#: Default relative tolerance on the sampling period.
DT_RTOL = 1e-3
_MIN_SAMPLES = 10

_MBK = namedtuple("_MBK", "M B K")


# ----------------------------------------------------------------------------
# Input checking
# ----------------------------------------------------------------------------
def _as_record(t, u, y=None, *, dt_rtol=DT_RTOL, min_samples=_MIN_SAMPLES):
    """Validated float arrays ``t, u(, y)`` and the sampling period ``dt``."""
    arrays = {}
    for name, v in (("t", t), ("u", u), ("y", y)):
        if v is None:
            continue
        a = np.asarray(v, dtype=float)
        if a.ndim != 1:
            raise ValueError(f"`{name}` must be a 1-D array, got shape {a.shape}")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise ValueError(f"`{name}` must be finite, got {float(a[bad[0]])!r} at index {bad[0]}")
        arrays[name] = a
    n = arrays["t"].size
    for name, a in arrays.items():
        if a.size != n:
            raise ValueError(f"`t` and `{name}` must have equal lengths, got {n} and {a.size}")
    if n < min_samples:
        raise ValueError(f"need at least {min_samples} samples, got {n}")
    t = arrays["t"]
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = bad[0] + 1
        raise ValueError(f"`t` must be strictly increasing, got t[{i}]={float(t[i])!r} after "
                         f"t[{i - 1}]={float(t[i - 1])!r}")
    dt = (t[-1] - t[0]) / (n - 1)
    dev = np.abs(steps - dt)
    worst = int(np.argmax(dev))
    if dev[worst] > dt_rtol * dt:
        raise ValueError(
            f"`t` must be uniformly sampled (relative tolerance {dt_rtol:g}); step "
            f"t[{worst + 1}] - t[{worst}] = {float(steps[worst])!r} differs from the mean "
            f"{float(dt)!r}; resample the record onto a uniform grid"
        )
    return arrays["t"], arrays["u"], arrays.get("y"), float(dt)


def _check_finite_real(name, value):
    return real(f"`{name}`", value)


# ----------------------------------------------------------------------------
# The batch model: exact sampled response for a population of candidates
# ----------------------------------------------------------------------------
class _SampledModel:
    """Exact ZOH response of (1)–(2) on a fixed sampled input, for many candidates at once.

    Everything that depends on the input only (sampling period, the samples where ``u``
    changes, the monotone runs) is computed once here.
    """

    def __init__(self, u, dt):
        self.u = np.asarray(u, dtype=float)
        self.dt = float(dt)
        n = self.u.size
        # samples where the input changes: h moves only there (zero-order hold)
        keep = np.ones(n, dtype=bool)
        keep[1:] = self.u[1:] != self.u[:-1]
        self.uc = self.u[keep]
        self.expand = np.cumsum(keep) - 1  # sample -> index into the compressed input
        starts = monotone_runs(self.uc) if self.uc.size > 1 else [0, 0]
        self.runs = [(a, b, self.uc[a + 1 : b + 1] - self.uc[a])
                     for a, b in zip(starts[:-1], starts[1:], strict=True) if b > a]

    def hysteresis(self, ap, beta, gamma, h0):
        """``h_k`` for each candidate, shape ``(pop, n)``; arguments of shape ``(pop,)``."""
        ap, beta, gamma, h = (np.asarray(v, dtype=float)[:, None] for v in (ap, beta, gamma, h0))
        hc = np.empty((ap.shape[0], self.uc.size))
        hc[:, :1] = h
        for a, b, du in self.runs:
            seg = jump_array(h, du[None, :], ap, beta, gamma)
            hc[:, a + 1 : b + 1] = seg
            h = seg[:, -1:]
        return hc[:, self.expand]

    def filter_coefficients(self, M, B, K):
        """Numerator and denominator of the exact ZOH transfer function ``w -> y``."""
        ad, bd = Mechanics(_MBK(M, B, K)).discretize(self.dt)
        # y_k = C z_k, z_{k+1} = Ad z_k + Bd w_k  =>  H(z) = C adj(zI - Ad) Bd / det(zI - Ad)
        den = np.array([1.0, -(ad[0, 0] + ad[1, 1]), ad[0, 0] * ad[1, 1] - ad[0, 1] * ad[1, 0]])
        num = np.array([0.0, bd[0], ad[0, 1] * bd[1] - ad[1, 1] * bd[0]])
        return num, den

    def outputs(self, theta):
        """Model displacement for parameter rows ``theta`` (``(pop, 9)``, PARAM_NAMES order).

        Rows with invalid mechanics (non-positive ``M`` or ``K``, negative ``B``) or a
        diverging response give rows of ``nan``.
        """
        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        M, B, K, P, alpha, beta, gamma, offset, h0 = theta.T
        with np.errstate(all="ignore"):
            h = self.hysteresis(alpha * P, beta, gamma, h0)
            w = P[:, None] * self.u[None, :] - h
            w0 = w[:, :1]
            dev = w - w0
            y = np.empty_like(w)
            for i in range(theta.shape[0]):
                if not (M[i] > 0 and K[i] > 0 and B[i] >= 0 and np.isfinite(dev[i, -1])):
                    y[i] = np.nan
                    continue
                try:
                    num, den = self.filter_coefficients(M[i], B[i], K[i])
                except OverflowError:  # extreme over-damping: exp(q dt) overflows
                    y[i] = np.nan
                    continue
                y[i] = signal.lfilter(num, den, dev[i])
            y += w0 + offset[:, None]
        return y


def _theta_row(params, offset, h0):
    p = params
    return np.array([p.M, p.B, p.K, p.P, p.alpha, p.beta, p.gamma, offset, h0])


def _check_params(params):
    if not isinstance(params, BoucWenParams):
        raise TypeError(f"`params` must be a BoucWenParams, got {type(params).__name__}")
    return params


def simulate_output(t, u, params: BoucWenParams = PZS001, *, h0=0.0, offset=0.0,
                    dt_rtol=DT_RTOL):
    """Exact sampled displacement ``yBW`` of the Bouc-Wen model used in the objective (3).

    The voltage ``u[k]`` is held over ``[t[k], t[k+1])`` (zero-order hold) and the model
    starts in static equilibrium with the first sample: ``y(t0) = P u(t0) - h0 + offset``,
    ``y'(t0) = 0``, ``h(t0) = h0``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Uniformly spaced sample times, s (relative tolerance ``dt_rtol`` on the steps).
    u : array_like, shape (n,)
        Voltage samples, V.
    params : BoucWenParams, optional
        Model parameters (default :data:`~piezo_control.PZS001`).
    h0 : float, optional
        Hysteresis state at ``t[0]``, µm.
    offset : float, optional
        Constant added to the displacement (sensor offset), µm.
    dt_rtol : float, optional
        Allowed relative deviation of each sampling step from the mean step.

    Returns
    -------
    ndarray, shape (n,)
        ``y(t[k])``, µm. Exact (no discretisation error) for a held input.

    Raises
    ------
    ValueError
        If the arrays are not finite, of unequal length, shorter than 10 samples, or not
        uniformly sampled.

    Notes
    -----
    At each sample the hysteresis state jumps by the exact map of
    :func:`~piezo_control.bouc_wen_jump`, then ``[y, y']`` follows the exact zero-order-hold
    discretisation of the mechanics with ``w = P u_k - h_k``; this is the same model as
    :func:`~piezo_control.sampled_piezo_plant` started from ``[P u0 - h0, 0, h0, u0]``.

    Examples
    --------
    >>> import numpy as np
    >>> from piezo_control.identify import simulate_output
    >>> t = np.arange(0, 0.2, 1e-3)
    >>> y = simulate_output(t, np.full(t.size, 50.0))
    >>> round(float(y[0]), 3)  # static equilibrium: P u0 - h0
    0.92
    """
    p = _check_params(params)
    h0 = _check_finite_real("h0", h0)
    offset = _check_finite_real("offset", offset)
    t, u, _, dt = _as_record(t, u, dt_rtol=dt_rtol)
    return _SampledModel(u, dt).outputs(_theta_row(p, offset, h0)[None, :])[0]


def mse_objective(t, u, y, params: BoucWenParams = PZS001, *, h0=0.0, offset=0.0,
                  dt_rtol=DT_RTOL):
    """The identification objective (3): mean squared error of the model displacement.

    ``f(M, B, K, P, alpha, beta, gamma) = (1/N) sum_i (yr_i - yBW_i)^2`` with ``yBW`` from
    :func:`simulate_output` (the model started in static equilibrium with ``h(t0) = h0``).

    Parameters
    ----------
    t, u, y : array_like, shape (n,)
        Sample times (s), voltage (V) and measured displacement ``yr`` (µm).
    params : BoucWenParams, optional
        Candidate parameters.
    h0, offset : float, optional
        Initial hysteresis state and sensor offset, µm.
    dt_rtol : float, optional
        Allowed relative deviation of the sampling steps from their mean.

    Returns
    -------
    float
        The mean squared error, µm².

    Examples
    --------
    >>> import numpy as np
    >>> from piezo_control import PZS001
    >>> from piezo_control.identify import mse_objective, simulate_output
    >>> t = np.arange(0, 0.5, 1e-3)
    >>> u = 50 + 50 * np.sin(2 * np.pi * t)
    >>> y = simulate_output(t, u, PZS001)
    >>> mse_objective(t, u, y, PZS001)
    0.0
    >>> mse_objective(t, u, y + 0.1, PZS001) > 0.0099
    True
    """
    p = _check_params(params)
    t, u, y, dt = _as_record(t, u, y, dt_rtol=dt_rtol)
    h0 = _check_finite_real("h0", h0)
    offset = _check_finite_real("offset", offset)
    model = _SampledModel(u, dt).outputs(_theta_row(p, offset, h0)[None, :])[0]
    return float(np.mean((y - model) ** 2))


# ----------------------------------------------------------------------------
# Bounds, fixed values and the search space
# ----------------------------------------------------------------------------
def default_bounds(t, u, y, *, K=PZS001.K):
    """Default search bounds, from the record's scales and physically plausible ranges.

    Parameters
    ----------
    t, u, y : array_like, shape (n,)
        The record (s, V, µm).
    K : float, optional
        The stiffness the mechanics are expressed with (``K`` is held fixed by default,
        see :func:`identify`).

    Returns
    -------
    dict
        ``name -> (low, high)`` for every name in :data:`PARAM_NAMES`.

    Notes
    -----
    With ``U = ptp(u)``, ``Y = ptp(y)`` and ``s`` the slope of the least-squares line of
    ``y`` on ``u``:

    * ``M`` such that the natural frequency ``sqrt(K/M)`` lies in ``[2π·1 Hz, ω_max]``,
      ``ω_max = min(π/dt, 2π·10 kHz)`` (a resonance above the Nyquist frequency cannot be
      resolved); ``B`` such that the damping ratio can lie in ``[0.01, 2]``;
    * ``P`` in ``[|s|/5, 20|s|]`` (``y ≈ P u - h`` with ``|h|`` bounded);
    * ``alpha`` in ``[0, 1.5]``; ``beta`` in ``[0, 100/U]`` and ``gamma`` in
      ``[-100/U, 100/U]`` (the loop saturates after an input travel of about
      ``1/(beta + gamma)``; ``beta >= 0`` keeps the hysteresis bounded);
    * ``h0`` in ``[-Y, Y]`` and ``offset`` in ``[min(y) - Y, max(y) + Y]``.

    Examples
    --------
    >>> import numpy as np
    >>> from piezo_control.identify import default_bounds
    >>> t = np.arange(0, 1, 1e-3)
    >>> b = default_bounds(t, 100 * t, 2 * t)
    >>> b["alpha"]
    (0.0, 1.5)
    >>> [round(v, 4) for v in b["P"]]
    [0.004, 0.4]
    """
    t, u, y, dt = _as_record(t, u, y)
    K = _check_finite_real("K", K)
    if K <= 0:
        raise ValueError(f"`K` must be > 0, got {K!r}")
    U = float(np.ptp(u))
    Y = float(np.ptp(y))
    if U <= 0:
        raise ValueError("`u` is constant: the record does not excite the actuator")
    if Y <= 0:
        raise ValueError("`y` is constant: the record holds no response")
    uc = u - u.mean()
    s = abs(float(np.dot(uc, y - y.mean()) / np.dot(uc, uc)))
    s = max(s, 1e-3 * Y / U)
    w_lo, w_hi = 2 * np.pi * 1.0, min(np.pi / dt, 2 * np.pi * 1e4)
    m_lo, m_hi = K / w_hi**2, K / w_lo**2
    b_lo, b_hi = 2 * 0.01 * math.sqrt(K * m_lo), 2 * 2.0 * math.sqrt(K * m_hi)
    return {
        "M": (m_lo, m_hi),
        "B": (b_lo, b_hi),
        "K": (K / 100.0, K * 100.0),
        "P": (s / 5.0, 20.0 * s),
        "alpha": (0.0, 1.5),
        "beta": (0.0, 100.0 / U),
        "gamma": (-100.0 / U, 100.0 / U),
        "offset": (float(y.min()) - Y, float(y.max()) + Y),
        "h0": (-Y, Y),
    }


def _check_bounds(bounds, defaults):
    out = dict(defaults)
    if bounds is None:
        return out
    if not isinstance(bounds, dict):
        raise TypeError(f"`bounds` must be a dict name -> (low, high), got {type(bounds).__name__}")
    for name, pair in bounds.items():
        if name not in _INDEX:
            raise ValueError(f"unknown parameter {name!r} in `bounds`; expected one of "
                             f"{', '.join(PARAM_NAMES)}")
        try:
            lo, hi = pair
        except (TypeError, ValueError):
            raise ValueError(f"bounds[{name!r}] must be a pair (low, high), got {pair!r}") from None
        lo = _check_finite_real(f"bounds[{name!r}][0]", lo)
        hi = _check_finite_real(f"bounds[{name!r}][1]", hi)
        if not lo < hi:
            raise ValueError(f"bounds[{name!r}] must have low < high, got ({lo!r}, {hi!r})")
        if name in ("M", "K", "P") and lo <= 0:
            raise ValueError(f"bounds[{name!r}] must be > 0 (the model needs {name} > 0), "
                             f"got low={lo!r}")
        if name == "B" and lo < 0:
            raise ValueError(f"bounds['B'] must be >= 0, got low={lo!r}")
        out[name] = (lo, hi)
    return out


class _Space:
    """Map between the free parameters (physical units) and the unit box ``[0, 1]^d``.

    ``M, B, K, P`` are searched on a log scale when their lower bound is positive;
    ``beta`` and ``gamma`` (whose magnitudes are unknown over decades and which may change
    sign) on an ``asinh`` scale resolving ``1e-4`` of the largest bound; the others linearly.
    """

    _LIN, _LOG, _ASINH = 0, 1, 2

    def __init__(self, free, values, bounds):
        self.free = tuple(free)
        self.values = np.array([values[n] for n in PARAM_NAMES], dtype=float)
        self.idx = np.array([_INDEX[n] for n in self.free], dtype=int)
        lo = np.array([bounds[n][0] for n in self.free], dtype=float)
        hi = np.array([bounds[n][1] for n in self.free], dtype=float)
        self.kind = np.array([self._LOG if n in _LOG_NAMES and bounds[n][0] > 0 else
                              self._ASINH if n in _ASINH_NAMES else self._LIN
                              for n in self.free], dtype=int)
        self.x0 = np.where(self.kind == self._ASINH, 1e-4 * np.maximum(abs(lo), abs(hi)), 1.0)
        self.lo, self.hi = lo, hi
        self.a, self.b = self._forward(lo), self._forward(hi)

    def _forward(self, x):
        x = np.asarray(x, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.select([self.kind == self._LOG, self.kind == self._ASINH],
                             [np.log(np.where(self.kind == self._LOG, x, 1.0)),
                              np.arcsinh(x / self.x0)], x)

    @property
    def dim(self):
        return len(self.free)

    def to_physical(self, z):
        z = np.atleast_2d(z)
        s = self.a + z * (self.b - self.a)
        with np.errstate(over="ignore"):
            return np.select([self.kind == self._LOG, self.kind == self._ASINH],
                             [np.exp(s), self.x0 * np.sinh(s)], s)

    def to_unit(self, x):
        return (self._forward(x) - self.a) / (self.b - self.a)

    def dphys_dunit(self, x):
        """``d theta / d z`` at physical point ``x`` (the free parameters)."""
        x = np.asarray(x, dtype=float)
        d = np.select([self.kind == self._LOG, self.kind == self._ASINH],
                      [x, np.sqrt(self.x0**2 + x**2)], 1.0)
        return d * (self.b - self.a)

    def theta(self, z):
        """Full parameter rows (PARAM_NAMES order) for unit-box rows ``z``."""
        z = np.atleast_2d(z)
        th = np.tile(self.values, (z.shape[0], 1))
        th[:, self.idx] = self.to_physical(z)
        return th


class _Problem:
    """Objective (3) over a search space, counting evaluations and keeping the history."""

    def __init__(self, model, y, space, *, profile_offset, offset_bounds, progress):
        self.model = model
        self.y = y
        self.n = y.size
        self.space = space
        self.profile_offset = profile_offset
        self.offset_bounds = offset_bounds
        self.nfev = 0
        self.history = []  # (nfev, best mse)
        self.best = math.inf
        self.best_z = None
        self.progress = progress
        self._t0 = time.perf_counter()
        self._last_print = -math.inf
        # a finite penalty for diverging or invalid candidates (keeps optimiser statistics finite)
        self.penalty = 1e6 * (float(np.var(y)) + float(np.mean(y)) ** 2 + 1.0)
        # absolute tolerance on the objective: noise-free data can reach mse = 0
        self.atol = 1e-12 * float(np.mean(y**2))

    def outputs(self, z):
        return self.model.outputs(self.space.theta(z))

    def mse(self, z):
        """Objective (3) for rows ``z`` of the unit box (offset profiled when requested)."""
        z = np.atleast_2d(z)
        yhat = self.outputs(z)
        r = self.y[None, :] - yhat
        if self.profile_offset:
            lo, hi = self.offset_bounds
            off = np.clip(np.mean(r, axis=1), lo, hi)
            r = r - off[:, None]
        with np.errstate(all="ignore"):
            f = np.mean(r * r, axis=1)
        f = np.where(np.isfinite(f) & (f < self.penalty), f, self.penalty)
        self.nfev += z.shape[0]
        i = int(np.argmin(f))
        if f[i] < self.best:
            self.best = float(f[i])
            self.best_z = z[i].copy()
        self.history.append((self.nfev, self.best))
        self._report()
        return f

    def profiled_offset(self, z):
        r = self.y - self.outputs(z[None, :])[0]
        lo, hi = self.offset_bounds
        return float(np.clip(np.mean(r), lo, hi))

    def _report(self, force=False):
        if not self.progress:
            return
        now = time.perf_counter() - self._t0
        if force or now - self._last_print >= 1.0:
            self._last_print = now
            print(f"identify: nfev={self.nfev:7d}  best mse={self.best:.6g}  "
                  f"rmse={math.sqrt(self.best):.6g}  ({now:.1f} s)", file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------
# Optimisers (all work on the unit box)
# ----------------------------------------------------------------------------
def _latin_hypercube(rng, n, d):
    """``n`` points of a Latin hypercube in ``[0, 1]^d``."""
    z = (rng.permuted(np.tile(np.arange(n), (d, 1)), axis=1).T + rng.random((n, d))) / n
    return z


def _ade_jaya(problem, rng, *, popsize, max_evals, tol, x0=None, maxiter=None):
    """aDE-Jaya on the unit box: adaptive DE (JADE) hybridised with Jaya moves.

    Returns ``(z_best, f_best, nit, converged, message)``.
    """
    d = problem.space.dim
    npop = popsize
    pop = _latin_hypercube(rng, npop, d)
    if x0 is not None:
        pop[0] = x0
    f = problem.mse(pop)
    mu_f, mu_cr = 0.5, 0.5  # JADE location parameters of F and CR
    c = 0.1                 # JADE learning rate
    n_pbest = max(2, int(math.ceil(0.1 * npop)))
    p_jaya = 0.5            # probability that an individual makes a Jaya move
    succ = {"de": 1.0, "jaya": 1.0}
    tried = {"de": 2.0, "jaya": 2.0}
    archive = np.empty((0, d))
    nit = 0
    message = "maximum number of evaluations reached"
    converged = False
    maxiter = math.inf if maxiter is None else maxiter
    best_hist = []
    stall = 30  # generations without relative improvement > tol before stopping
    while problem.nfev + npop <= max_evals and nit < maxiter:
        nit += 1
        order = np.argsort(f, kind="stable")
        best, worst = pop[order[0]], pop[order[-1]]
        # --- adaptive F (Cauchy) and CR (normal), JADE
        F = mu_f + 0.1 * rng.standard_cauchy(npop)
        while np.any(F <= 0):
            bad = F <= 0
            F[bad] = mu_f + 0.1 * rng.standard_cauchy(int(bad.sum()))
        F = np.minimum(F, 1.0)
        CR = np.clip(rng.normal(mu_cr, 0.1, npop), 0.0, 1.0)
        # --- DE/current-to-pbest/1/bin with archive
        pbest = pop[order[rng.integers(0, n_pbest, npop)]]
        r1 = (np.arange(npop) + rng.integers(1, npop, npop)) % npop
        union = np.vstack([pop, archive])
        r2 = rng.integers(0, union.shape[0], npop)
        clash = (r2 == np.arange(npop)) | (r2 == r1)
        r2[clash] = (r2[clash] + 1 + rng.integers(0, union.shape[0] - 1, int(clash.sum()))) % \
            union.shape[0]
        mutant = pop + F[:, None] * (pbest - pop) + F[:, None] * (pop[r1] - union[r2])
        cross = rng.random((npop, d)) < CR[:, None]
        cross[np.arange(npop), rng.integers(0, d, npop)] = True
        trial_de = np.where(cross, mutant, pop)
        # --- Jaya move (Rao 2016); in the unit box |X| = X
        r_a, r_b = rng.random((npop, d)), rng.random((npop, d))
        trial_jaya = pop + r_a * (best - pop) - r_b * (worst - pop)
        use_jaya = rng.random(npop) < p_jaya
        trial = np.where(use_jaya[:, None], trial_jaya, trial_de)
        # --- bounds: move half-way from the parent to the violated bound
        trial = np.where(trial < 0.0, 0.5 * pop, trial)
        trial = np.where(trial > 1.0, 0.5 * (pop + 1.0), trial)
        ft = problem.mse(trial)
        # --- greedy selection and adaptation
        better = ft < f
        keep = ft <= f
        de_ok = better & ~use_jaya
        if np.any(de_ok):
            sf, scr = F[de_ok], CR[de_ok]
            mu_f = (1 - c) * mu_f + c * float(np.sum(sf**2) / np.sum(sf))
            mu_cr = (1 - c) * mu_cr + c * float(np.mean(scr))
        for key, mask in (("jaya", use_jaya), ("de", ~use_jaya)):
            succ[key] = 0.9 * succ[key] + float(np.sum(better & mask))
            tried[key] = 0.9 * tried[key] + float(np.sum(mask))
        rate_j, rate_d = succ["jaya"] / tried["jaya"], succ["de"] / tried["de"]
        p_jaya = float(np.clip(rate_j / (rate_j + rate_d + 1e-300), 0.1, 0.9))
        archive = np.vstack([archive, pop[better]])
        if archive.shape[0] > npop:
            archive = archive[rng.choice(archive.shape[0], npop, replace=False)]
        pop = np.where(keep[:, None], trial, pop)
        f = np.where(keep, ft, f)
        fmin = float(f.min())
        if float(f.max()) - fmin <= tol * fmin + problem.atol \
                or float(np.ptp(pop, axis=0).max()) < 1e-9:
            converged = True
            message = "population converged"
            break
        best_hist.append(fmin)
        if len(best_hist) > stall and best_hist[-stall - 1] - fmin <= tol * fmin + problem.atol:
            converged = True
            message = f"best value improved by less than tol over the last {stall} generations"
            break
    i = int(np.argmin(f))
    return pop[i].copy(), float(f[i]), nit, converged, message


def _scipy_de(problem, rng, *, popsize, max_evals, tol, x0=None):
    """scipy's differential_evolution, whole population per call (``vectorized=True``)."""
    d = problem.space.dim
    mult = max(1, int(math.ceil(popsize / d)))
    maxiter = max(1, (max_evals - problem.nfev) // (mult * d) - 1)

    def func(zt):  # zt has shape (d, S)
        return problem.mse(np.asarray(zt).T)

    res = optimize.differential_evolution(
        func, [(0.0, 1.0)] * d, popsize=mult, maxiter=maxiter, tol=tol, atol=problem.atol,
        polish=False, init="latinhypercube", updating="deferred", vectorized=True,
        x0=x0, rng=rng,
    )
    converged = bool(res.success)
    return np.clip(res.x, 0.0, 1.0), float(res.fun), int(res.nit), converged, str(res.message)


def _fd_jacobian(func, z, step=1e-5):
    """Central-difference Jacobian of the batch function ``func`` at ``z`` (one batch call).

    Points are clipped to the unit box, so the stencil becomes one-sided at a bound.
    """
    d = z.size
    up = np.clip(z + step * np.eye(d), 0.0, 1.0)
    dn = np.clip(z - step * np.eye(d), 0.0, 1.0)
    vals = func(np.vstack([up, dn]))
    h = (up - dn)[np.arange(d), np.arange(d)]
    return ((vals[:d] - vals[d:]) / h[:, None]).T


def _least_squares(problem, z0, *, max_evals, xtol=1e-10):
    """Local least-squares refinement (trust-region reflective) on the unit box."""
    sq = math.sqrt(problem.n)

    def batch_res(z):
        yhat = problem.outputs(z)
        problem.nfev += z.shape[0]
        return (yhat - problem.y[None, :]) / sq

    def fun(z):
        r = batch_res(z[None, :])[0]
        r = np.where(np.isfinite(r), r, 1e6)
        f = float(np.dot(r, r))
        if f < problem.best:
            problem.best, problem.best_z = f, z.copy()
        problem.history.append((problem.nfev, problem.best))
        problem._report()
        return r

    def jac(z):
        return _fd_jacobian(batch_res, z)

    z0 = np.clip(z0, 0.0, 1.0)
    budget = max(10, (max_evals - problem.nfev) // (2 * z0.size + 1))
    res = optimize.least_squares(fun, z0, jac=jac, bounds=(0.0, 1.0), method="trf",
                                 x_scale="jac", xtol=xtol, ftol=1e-12, gtol=1e-12,
                                 max_nfev=budget)
    return res.x, float(2 * res.cost), int(res.nfev), res.status > 0, str(res.message)


# ----------------------------------------------------------------------------
# Uncertainty
# ----------------------------------------------------------------------------
_RCOND = 1e-6  # relative singular value (of a finite-difference Jacobian) counted as zero


def _uncertainty(problem, z, resid):
    """Covariance ``s² (JᵀJ)⁻¹`` in physical units at ``z`` (free parameters of ``problem``).

    Returns ``(covar, stderr, correl, info)``. Parameters along a (numerically) singular
    direction of ``J`` get infinite standard errors and ``nan`` correlations.
    """
    space = problem.space
    p, n = space.dim, problem.n
    x = space.to_physical(z)[0]

    def batch(zz):
        return problem.outputs(zz)

    jz = _fd_jacobian(batch, z)
    problem.nfev += 2 * p
    jac = jz / space.dphys_dunit(x)[None, :]
    dof = max(n - p, 1)
    s2 = float(np.dot(resid, resid)) / dof
    # lag-1 autocorrelation of the residuals: correlated residuals carry less information
    rc = resid - resid.mean()
    denom = float(np.dot(rc, rc))
    rho = float(np.dot(rc[1:], rc[:-1]) / denom) if denom > 0 else 0.0
    rho = min(max(rho, 0.0), 0.999)
    inflation = (1 + rho) / (1 - rho)
    scale = np.linalg.norm(jac, axis=0)
    info = {"s2": s2, "rho1": rho, "inflation": inflation, "condition": math.inf,
            "singular": [], "dof": dof, "yscale": float(np.ptp(problem.y))}
    if not np.all(np.isfinite(jac)) or np.any(scale == 0):
        cov = np.full((p, p), np.nan)
        np.fill_diagonal(cov, np.inf)
        info["singular"] = list(space.free)
        return cov, np.full(p, np.inf), np.full((p, p), np.nan), info
    js = jac / scale
    _, sv, vt = np.linalg.svd(js, full_matrices=False)
    info["condition"] = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    good = sv > _RCOND * sv[0]
    v = vt.T
    cov_s = (v[:, good] / sv[good] ** 2) @ v[:, good].T
    cov = s2 * inflation * cov_s / np.outer(scale, scale)
    stderr = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    null = np.abs(v[:, ~good]).max(axis=1) > 1e-6 if np.any(~good) else np.zeros(p, bool)
    stderr[null] = np.inf
    cov[null, :] = np.nan
    cov[:, null] = np.nan
    cov[null, null] = np.inf
    with np.errstate(invalid="ignore", divide="ignore"):
        correl = cov / np.outer(stderr, stderr)
    correl[null, :] = np.nan
    correl[:, null] = np.nan
    np.fill_diagonal(correl, 1.0)
    info["singular"] = [space.free[i] for i in np.flatnonzero(null)]
    return cov, stderr, correl, info


# ----------------------------------------------------------------------------
# Result
# ----------------------------------------------------------------------------
@dataclass
class IdentificationResult:
    """The outcome of :func:`identify` (modelled on lmfit's ``MinimizerResult``).

    Attributes
    ----------
    params : BoucWenParams
        The identified model parameters (fixed ones at their fixed values).
    offset, h0 : float
        The identified (or fixed) sensor offset and initial hysteresis state, µm.
    mse, rmse : float
        Objective (3) at the optimum, µm², and its square root, µm.
    nfev : int
        Number of model evaluations (one candidate over the whole record each).
    nit : int
        Iterations (generations) of the global method, or of ``least_squares``.
    success : bool
        Whether the optimiser reported convergence: the global search, or the polish that
        refined its result (a budget-limited search whose polish converged succeeds).
    message : str
        The optimiser's message.
    method : str
        ``"ade-jaya"``, ``"de"`` or ``"least_squares"``.
    values : dict
        All of :data:`PARAM_NAMES` -> value.
    free : tuple of str
        The fitted names, in the order of ``covar`` and ``correl``.
    fixed : dict
        Fixed names -> value.
    bounds : dict
        Search bounds of the free names.
    stderr : dict
        Standard errors of the free names (``inf`` where not identifiable).
    covar, correl : ndarray
        Covariance and correlation matrices of the free names (``nan`` rows for
        unidentifiable ones).
    history : ndarray, shape (m, 2)
        Convergence history: columns ``nfev`` and best objective value so far.
    at_bounds : tuple of str
        Free names that ended within 0.1 % (of the search box) of a bound.
    ndata : int
        Number of samples.
    dt : float
        Sampling period, s.
    elapsed : float
        Wall-clock time, s.
    uncertainty : dict
        ``s2`` (residual variance), ``rho1`` (lag-1 autocorrelation of the residuals),
        ``inflation`` (the covariance factor ``(1 + rho1)/(1 - rho1)``), ``condition``
        (of the column-scaled Jacobian), ``singular`` (unidentifiable names), ``dof``.
    """

    params: BoucWenParams
    offset: float
    h0: float
    mse: float
    rmse: float
    nfev: int
    nit: int
    success: bool
    message: str
    method: str
    values: dict
    free: tuple
    fixed: dict
    bounds: dict
    stderr: dict
    covar: np.ndarray
    correl: np.ndarray
    history: np.ndarray
    at_bounds: tuple
    ndata: int
    dt: float
    elapsed: float
    uncertainty: dict = field(default_factory=dict)

    def simulate(self, t, u):
        """The identified model's displacement for the record ``t, u``.

        The model starts, at ``t[0]``, in static equilibrium with ``h = h0`` (the fitted
        initial state) and includes the fitted ``offset``; to validate on later data,
        simulate from the start of the training record through the validation window.
        """
        return simulate_output(t, u, self.params, h0=self.h0, offset=self.offset)

    def _scale(self, name):
        """The size a standard error of ``name`` is compared with."""
        v = abs(self.values[name])
        if name in ("offset", "h0"):  # may legitimately be 0: compare with the data range
            v = max(v, 0.01 * self.uncertainty.get("yscale", 0.0))
        return v

    def poorly_determined(self, rel=0.5):
        """Free names whose standard error exceeds ``rel`` times their size (or is inf).

        The size is ``|value|``; for ``offset`` and ``h0`` (which may be 0) at least 1 % of
        the measured displacement range.
        """
        return [n for n in self.free
                if not np.isfinite(self.stderr[n]) or self.stderr[n] > rel * self._scale(n)]

    def strong_correlations(self, threshold=0.95):
        """Pairs ``(a, b, r)`` of free names with ``|corr| >= threshold``."""
        pairs = []
        for i, a in enumerate(self.free):
            for j in range(i + 1, len(self.free)):
                r = self.correl[i, j]
                if np.isfinite(r) and abs(r) >= threshold:
                    pairs.append((a, self.free[j], float(r)))
        return pairs

    def to_dict(self):
        """A JSON-ready ``dict``: ``params``, ``offset``, ``h0``, ``mse``, ``rmse``, ... .

        Non-finite numbers (unidentifiable standard errors) become ``None``.
        """
        def num(v):
            v = float(v)
            return v if math.isfinite(v) else None

        return {
            "params": self.params.as_dict(),
            "offset": self.offset,
            "h0": self.h0,
            "mse": self.mse,
            "rmse": self.rmse,
            "method": self.method,
            "success": self.success,
            "message": self.message,
            "nfev": self.nfev,
            "nit": self.nit,
            "ndata": self.ndata,
            "dt": self.dt,
            "elapsed": self.elapsed,
            "free": list(self.free),
            "fixed": dict(self.fixed),
            "bounds": {k: list(v) for k, v in self.bounds.items()},
            "stderr": {k: num(v) for k, v in self.stderr.items()},
            "correl": [[num(v) for v in row] for row in self.correl],
            "at_bounds": list(self.at_bounds),
            "uncertainty": {k: (num(v) if isinstance(v, float) else v)
                            for k, v in self.uncertainty.items()},
        }

    def fit_report(self, correl_threshold=0.5):
        """A readable report: fit statistics, values ± standard errors, correlations."""
        u = self.uncertainty
        lines = ["[[Fit statistics]]",
                 f"    method             = {self.method}",
                 f"    success            = {self.success} ({self.message})",
                 f"    # data points      = {self.ndata} (dt = {self.dt:.6g} s)",
                 f"    # variables        = {len(self.free)}",
                 f"    # evaluations      = {self.nfev}",
                 f"    elapsed            = {self.elapsed:.2f} s",
                 f"    mse (objective 3)  = {self.mse:.6g} µm²",
                 f"    rmse               = {self.rmse:.6g} µm"]
        if u:
            lines.append(f"    residual lag-1 autocorrelation = {u.get('rho1', 0.0):.3f} "
                         f"(covariance inflated x{u.get('inflation', 1.0):.3g})")
            lines.append(f"    Jacobian condition number      = {u.get('condition', math.nan):.3g}")
        lines.append("[[Variables]]")
        width = max(len(n) for n in PARAM_NAMES)
        for n in PARAM_NAMES:
            v = self.values[n]
            if n in self.fixed:
                note = "(fixed)"
                if n == "K":
                    note = "(fixed: only M/K and B/K are identifiable from u -> y)"
                lines.append(f"    {n:<{width}} = {v: .7g} {note}")
                continue
            se = self.stderr[n]
            if not np.isfinite(se):
                err = "+/- inf (not identifiable)"
            else:
                rel = abs(se / v) * 100 if v != 0 else math.inf
                err = f"+/- {se:.3g} ({rel:.3g}%)" if math.isfinite(rel) else f"+/- {se:.3g}"
                if se > 0.5 * self._scale(n):
                    err += "  POORLY DETERMINED"
            lo, hi = self.bounds[n]
            extra = "  AT BOUND" if n in self.at_bounds else ""
            lines.append(f"    {n:<{width}} = {v: .7g} {err}{extra}  [bounds {lo:.4g}, {hi:.4g}]")
        pairs = self.strong_correlations(correl_threshold)
        if pairs:
            lines.append(f"[[Correlations]] (|corr| >= {correl_threshold})")
            for a, b, r in sorted(pairs, key=lambda p: -abs(p[2])):
                lines.append(f"    C({a}, {b}) = {r:+.4f}")
        if u.get("singular"):
            lines.append("[[Warnings]]")
            lines.append("    singular Jacobian: not identifiable from this record: "
                         + ", ".join(u["singular"]))
        lines.append("[[Notes]]")
        lines.append("    standard errors: s² (JᵀJ)⁻¹ at the optimum (J = Jacobian of the model "
                     "output),")
        lines.append("    inflated for residual autocorrelation. They describe the local "
                     "curvature of")
        lines.append("    objective (3) only: optimistic where the model is wrong or the "
                     "excitation poor.")
        return "\n".join(lines)

    def __repr__(self):
        return (f"IdentificationResult(method={self.method!r}, success={self.success}, "
                f"rmse={self.rmse:.4g}, nfev={self.nfev}, params={self.params!r})")


# ----------------------------------------------------------------------------
# identify()
# ----------------------------------------------------------------------------
_METHODS = ("ade-jaya", "de", "least_squares")


def _start_values(initial):
    values = dict(PZS001.as_dict(), offset=0.0, h0=0.0)
    given = set()
    if initial is None:
        return values, given
    if isinstance(initial, BoucWenParams):
        items = initial.as_dict()
    elif isinstance(initial, dict):
        items = initial
    else:
        raise TypeError(f"`initial` must be a BoucWenParams or a dict, got "
                        f"{type(initial).__name__}")
    for name, v in items.items():
        if name not in _INDEX:
            raise ValueError(f"unknown parameter {name!r} in `initial`; expected one of "
                             f"{', '.join(PARAM_NAMES)}")
        values[name] = _check_finite_real(f"initial[{name!r}]", v)
        given.add(name)
    return values, given


def _resolve_fixed(fixed, values, bounds, offset, h0):
    out = {}
    if fixed is not None:
        if not isinstance(fixed, dict):
            raise TypeError(f"`fixed` must be a dict name -> value, got {type(fixed).__name__}")
        for name, v in fixed.items():
            if name not in _INDEX:
                raise ValueError(f"unknown parameter {name!r} in `fixed`; expected one of "
                                 f"{', '.join(PARAM_NAMES)}")
            out[name] = _check_finite_real(f"fixed[{name!r}]", v)
    if bounds is not None and isinstance(bounds, dict):
        both = sorted(set(out) & set(bounds))
        if both:
            raise ValueError(f"parameter(s) {', '.join(both)} are both fixed and bounded")
    if "K" not in out and not (isinstance(bounds, dict) and "K" in bounds):
        out["K"] = values["K"]
    for name, flag in (("offset", offset), ("h0", h0)):
        if flag is True:
            continue
        if flag is False:
            flag = 0.0
        v = _check_finite_real(name, flag)
        if name in out and out[name] != v:
            raise ValueError(f"`{name}` is given both as a keyword and in `fixed`")
        out[name] = v
    return out


def identify(t, u, y, *, method="ade-jaya", bounds=None, fixed=None, initial=None, seed=None,
             max_evals=30000, offset=True, h0=True, popsize=None, tol=1e-2, restarts=2,
             polish=True, progress=False, dt_rtol=DT_RTOL):
    """Identify the Bouc-Wen parameters by minimising the mean squared error (3).

    ``f = (1/N) sum_i (yr_i - yBW_i)^2``, where ``yBW`` is the exact sampled response
    (:func:`simulate_output`) of the model (1)–(2) to the recorded voltage held between
    samples, started in static equilibrium ``y(t0) = P u(t0) - h0 + offset``,
    ``y'(t0) = 0``, ``h(t0) = h0``.

    Parameters
    ----------
    t, u, y : array_like, shape (n,)
        Uniformly sampled times (s), voltage (V) and measured displacement (µm).
    method : {"ade-jaya", "de", "least_squares"}, optional
        ``"ade-jaya"`` (default): the hybrid adaptive-DE/Jaya global search (see Notes);
        ``"de"``: :func:`scipy.optimize.differential_evolution`, evaluating the whole
        population per call; ``"least_squares"``: local trust-region refinement
        (:func:`scipy.optimize.least_squares`) from ``initial``.
    bounds : dict, optional
        ``name -> (low, high)`` overriding :func:`default_bounds` for any of
        :data:`PARAM_NAMES`. Giving bounds for ``K`` frees ``K`` (it is then not
        identifiable; the report says so).
    fixed : dict, optional
        ``name -> value`` for parameters held fixed. ``K`` is fixed by default at
        ``initial.K`` (or the PZS001 value).
    initial : BoucWenParams or dict, optional
        Start values: the starting point of ``least_squares`` (the centre of the box for
        names not given) and a member of the initial population of the global methods.
    seed : int or numpy.random.Generator, optional
        Seed of the global methods; the same seed gives the same result.
    max_evals : int, optional
        Budget of model evaluations (one candidate over the whole record each) of the global
        search, or of ``least_squares``. The polish of a global result adds at most about
        ``200`` evaluations per free parameter, the uncertainty estimate ``2 d``.
    offset, h0 : bool or float, optional
        ``True`` (default) fits the sensor offset / the initial hysteresis state; ``False``
        holds it at 0; a number holds it at that value.
    popsize : int, optional
        Population size of the global methods (default ``max(20, 5 d)`` for ``d`` searched
        parameters).
    tol : float, optional
        The global search stops when the population's objective values agree to this
        relative tolerance.
    restarts : int, optional
        Independent restarts of the global method (fresh population; each run may use an
        equal share of what is left of ``max_evals``). The best run is kept; the message
        lists every run's best value, so runs ending in different basins are visible.
        Default 2 (three runs).
    polish : bool, optional
        Refine the global result with ``least_squares`` (default True).
    progress : bool, optional
        Print the best objective value to stderr about once a second.
    dt_rtol : float, optional
        Allowed relative deviation of the sampling steps from their mean. Non-uniform
        sampling beyond it is rejected (resample onto a uniform grid first).

    Returns
    -------
    IdentificationResult

    Raises
    ------
    ValueError
        For invalid records, unknown names, empty or inverted bounds, fixed values outside
        the model's domain, or an ``initial`` value outside its bounds.
    TypeError
        For arguments of the wrong type.

    Notes
    -----
    *Identifiability.* Only ``M/K`` and ``B/K`` are identifiable from ``u -> y``: scaling
    ``M, B, K`` together leaves ``y`` unchanged. ``K`` is therefore fixed by default.

    *Offset.* During the global search the offset (a linear parameter) is eliminated exactly:
    for every candidate it is set to the mean residual, clipped to its bounds. The polish
    then refines all free parameters together.

    *aDE-Jaya.* The exact update rules of ref. [10] are not available; this is a documented
    interpretation on the unit box (every parameter mapped to ``[0, 1]``, logarithmically for
    ``M, B, K, P``, by ``asinh`` for ``beta, gamma``): each generation, every individual makes
    either a JADE move (DE/current-to-pbest/1/bin with an archive, ``F ~ Cauchy(mu_F, 0.1)``,
    ``CR ~ N(mu_CR, 0.1)``, ``mu`` updated from successful moves by the Lehmer and the
    arithmetic mean) or a Jaya move ``X' = X + r1 (X_best - |X|) - r2 (X_worst - |X|)``
    (Rao 2016; ``|X| = X`` in the unit box). The probability of a Jaya move adapts to the
    recent success rates of the two moves (clipped to ``[0.1, 0.9]``). A component leaving
    the box is moved half-way from the parent to the bound; selection is greedy.
    All trials of a generation are simulated in one array pass.

    *Uncertainty.* ``covar = s² (JᵀJ)⁻¹`` with the Jacobian ``J`` of the model output at the
    optimum (central differences), ``s² = SSR/(N - p)``, multiplied by
    ``(1 + rho1)/(1 - rho1)`` for the lag-1 autocorrelation ``rho1`` of the residuals.
    Directions with singular value below ``1e-6`` of the largest (of the column-scaled
    finite-difference Jacobian, whose precision is about that) are reported as
    unidentifiable (infinite standard error).

    Examples
    --------
    >>> from piezo_control import PZS001
    >>> from piezo_control.identify import identify, synthetic_data
    >>> data = synthetic_data(PZS001, duration=2.0, dt=1e-3, seed=1)
    >>> res = identify(data.t, data.u, data.y, method="least_squares", initial=PZS001,
    ...                offset=False, h0=False)
    >>> res.success, res.rmse < 1e-8
    (True, True)
    >>> round(res.params.alpha, 4)
    0.5724
    """
    started = time.perf_counter()
    if method not in _METHODS:
        raise ValueError(f"`method` must be one of {', '.join(_METHODS)}, got {method!r}")
    t, u, y, dt = _as_record(t, u, y, dt_rtol=dt_rtol)
    values, given = _start_values(initial)
    fixed_v = _resolve_fixed(fixed, values, bounds, offset, h0)
    values.update(fixed_v)
    all_bounds = _check_bounds(bounds, default_bounds(t, u, y, K=values["K"]))
    free = [n for n in PARAM_NAMES if n not in fixed_v]
    if not free:
        raise ValueError("nothing to identify: every parameter is fixed")
    # validate the fixed model values through the parameter class (names the field)
    BoucWenParams(**{n: (fixed_v[n] if n in fixed_v else PZS001.as_dict()[n])
                     for n in MODEL_NAMES})
    for n in given & set(free):
        lo, hi = all_bounds[n]
        if not lo <= values[n] <= hi:
            raise ValueError(f"initial[{n!r}] = {values[n]!r} lies outside its bounds "
                             f"[{lo!r}, {hi!r}]")
    if isinstance(max_evals, bool) or not isinstance(max_evals, numbers.Integral) \
            or max_evals < 1:
        raise ValueError(f"`max_evals` must be a positive integer, got {max_evals!r}")
    if isinstance(restarts, bool) or not isinstance(restarts, numbers.Integral) or restarts < 0:
        raise ValueError(f"`restarts` must be a non-negative integer, got {restarts!r}")
    tol = _check_finite_real("tol", tol)
    if tol <= 0:
        raise ValueError(f"`tol` must be > 0, got {tol!r}")
    rng = np.random.default_rng(seed)
    model = _SampledModel(u, dt)

    # ---- global phase (offset profiled) -------------------------------------------
    profile = "offset" in free and method != "least_squares"
    g_free = [n for n in free if not (profile and n == "offset")]
    message, nit, converged = "", 0, False
    history = []
    nfev = 0
    if method == "least_squares":
        space = _Space(free, values, all_bounds)
        # start at `initial` where given, elsewhere at the centre of the (unit) box
        start = space.to_unit(np.array([values[n] if n in given else 1.0 for n in free]))
        z_full = np.where([n in given for n in free], start, 0.5)
    else:
        if popsize is None:
            popsize = max(20, 5 * len(g_free))
        if isinstance(popsize, bool) or not isinstance(popsize, numbers.Integral) or popsize < 5:
            raise ValueError(f"`popsize` must be an integer >= 5, got {popsize!r}")
        g_space = _Space(g_free, values, all_bounds)
        prob = _Problem(model, y, g_space, profile_offset=profile,
                        offset_bounds=all_bounds["offset"], progress=progress)
        x0 = None
        if given & set(g_free):
            x0 = np.clip(g_space.to_unit(np.array([values[n] for n in g_free])), 0.0, 1.0)
        runner = _ade_jaya if method == "ade-jaya" else _scipy_de

        def share(k):  # budget of run k: an equal share of what is left
            return prob.nfev + (max_evals - prob.nfev) // (restarts + 1 - k)

        zg, fg, nit, converged, message = runner(prob, rng, popsize=int(popsize),
                                                 max_evals=share(0), tol=tol, x0=x0)
        runs = [fg]
        # independent restarts (fresh population) while the budget allows; keep the best
        while len(runs) <= restarts and prob.nfev + 2 * popsize <= max_evals:
            zr, fr, nr, cr, mr = runner(prob, rng, popsize=int(popsize),
                                        max_evals=share(len(runs)), tol=tol)
            runs.append(fr)
            nit += nr
            if fr < fg:
                zg, fg, converged, message = zr, fr, cr, mr
        message = f"{message} (best of {len(runs)} run(s): " + \
            ", ".join(f"{v:.4g}" for v in runs) + ")"
        nfev = prob.nfev
        history = list(prob.history)
        best_phys = g_space.to_physical(zg)[0]
        for n, v in zip(g_free, best_phys, strict=True):
            values[n] = float(v)
        if profile:
            values["offset"] = prob.profiled_offset(zg)
        space = _Space(free, values, all_bounds)
        z_full = np.clip(space.to_unit(np.array([values[n] for n in free])), 0.0, 1.0)

    # ---- local phase ---------------------------------------------------------------
    lprob = _Problem(model, y, space, profile_offset=False, offset_bounds=all_bounds["offset"],
                     progress=progress)
    lprob.nfev = nfev
    if method != "least_squares":
        lprob._t0 = prob._t0
    if method == "least_squares" or polish:
        before = float(lprob.mse(z_full[None, :])[0])
        zl, fl, lnfev, ok, lmsg = _least_squares(lprob, z_full,
                                                 max_evals=max(max_evals, nfev + 200 * len(free)))
        if method == "least_squares":
            nit, converged, message = lnfev, ok, lmsg
        elif fl <= before:
            message = f"{message}; polished by least_squares ({lmsg})"
            converged = converged or ok
        if fl <= before or method == "least_squares":
            z_full = np.clip(zl, 0.0, 1.0)
    history += lprob.history
    lprob._report(force=True)
    x = space.to_physical(z_full)[0]
    for n, v in zip(free, x, strict=True):
        values[n] = float(v)
    yhat = model.outputs(space.theta(z_full))[0]
    resid = y - yhat
    mse = float(np.mean(resid**2))
    cov, se, corr, info = _uncertainty(lprob, z_full, resid)
    at_b = tuple(n for n, z in zip(free, z_full, strict=True) if z < 1e-3 or z > 1 - 1e-3)
    params = BoucWenParams(**{n: values[n] for n in MODEL_NAMES})
    hist = np.array(history, dtype=float).reshape(-1, 2)
    hist[:, 1] = np.minimum.accumulate(hist[:, 1])  # best so far, over both phases
    return IdentificationResult(
        params=params, offset=values["offset"], h0=values["h0"], mse=mse, rmse=math.sqrt(mse),
        nfev=int(lprob.nfev), nit=int(nit), success=bool(converged), message=message,
        method=method, values={n: values[n] for n in PARAM_NAMES}, free=tuple(free),
        fixed={n: values[n] for n in fixed_v}, bounds={n: all_bounds[n] for n in free},
        stderr={n: float(s) for n, s in zip(free, se, strict=True)}, covar=cov, correl=corr,
        history=hist, at_bounds=at_b, ndata=int(y.size), dt=dt,
        elapsed=time.perf_counter() - started, uncertainty=info,
    )


# ----------------------------------------------------------------------------
# Synthetic data
# ----------------------------------------------------------------------------
#: The excitation kinds of :func:`excitation`.
EXCITATIONS = ("mixed", "staircase", "sine", "nested")


class SyntheticData(namedtuple("SyntheticData", "t u y y_true")):
    """A synthetic record: times ``t`` (s), voltage ``u`` (V), noisy ``y`` and noise-free
    ``y_true`` (µm)."""

    __slots__ = ()


def _check_positive(name, value):
    return real(f"`{name}`", value, positive=True)


def excitation(kind, t, *, amplitude=100.0, frequency=1.0, seed=None):
    """A voltage excitation for identification experiments, between 0 and ``amplitude``.

    Parameters
    ----------
    kind : {"mixed", "staircase", "sine", "nested"}
        ``"staircase"``: random levels held for 0.1–0.3 s (transients excite ``M`` and
        ``B``, the levels trace minor loops of every size); ``"sine"``: ``A (1 - cos 2π f
        t)/2``; ``"nested"``: the same sweep with an amplitude decaying to 10 %, giving nested
        loops; ``"mixed"`` (the default of :func:`synthetic_data`): a staircase over the
        first 40 % of the record followed by the nested sweeps.
    t : array_like, shape (n,)
        Sample times, s.
    amplitude : float, optional
        Peak voltage, V.
    frequency : float, optional
        Sweep frequency of ``"sine"`` and ``"nested"``, Hz.
    seed : int or numpy.random.Generator, optional
        Seed of the random levels.

    Returns
    -------
    ndarray, shape (n,)

    Examples
    --------
    >>> import numpy as np
    >>> from piezo_control.identify import excitation
    >>> u = excitation("sine", np.linspace(0, 1, 5), amplitude=10.0)
    >>> np.round(u, 6).tolist()
    [0.0, 5.0, 10.0, 5.0, 0.0]
    """
    if kind not in EXCITATIONS:
        raise ValueError(f"`kind` must be one of {', '.join(EXCITATIONS)}, got {kind!r}")
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"`t` must be a 1-D array of at least 2 samples, got shape {t.shape}")
    amplitude = _check_positive("amplitude", amplitude)
    frequency = _check_positive("frequency", frequency)
    rng = np.random.default_rng(seed)
    tau = t - t[0]
    span = tau[-1] if tau[-1] > 0 else 1.0

    def staircase(tt):
        holds = rng.uniform(0.1, 0.3, int(np.ceil((tt[-1] - tt[0]) / 0.1)) + 2)
        edges = tt[0] + np.concatenate([[0.0], np.cumsum(holds)])
        levels = rng.uniform(0.0, amplitude, holds.size)
        levels[0] = 0.0
        return levels[np.clip(np.searchsorted(edges, tt, side="right") - 1, 0, holds.size - 1)]

    def sweep(tt, decay):
        env = 1.0 - 0.9 * (tt - tt[0]) / max(tt[-1] - tt[0], 1e-300) if decay else 1.0
        return amplitude * env * (1 - np.cos(2 * np.pi * frequency * (tt - tt[0]))) / 2

    if kind == "staircase":
        return staircase(tau)
    if kind == "sine":
        return sweep(tau, False)
    if kind == "nested":
        return sweep(tau, True)
    split = tau <= 0.4 * span
    out = np.empty_like(tau)
    out[split] = staircase(tau[split])
    if np.any(~split):
        out[~split] = sweep(tau[~split], True)
    return out


def synthetic_data(params: BoucWenParams = PZS001, *, duration=10.0, dt=5e-4, u=None,
                   kind="mixed", amplitude=100.0, frequency=1.0, noise=0.0, offset=0.0, h0=0.0,
                   seed=None):
    """A synthetic identification record from a known parameter set.

    The exact sampled response (:func:`simulate_output`, the model of objective (3)) to an
    excitation, plus white Gaussian measurement noise.

    Parameters
    ----------
    params : BoucWenParams, optional
        The true parameters (default PZS001).
    duration, dt : float, optional
        Record length and sampling period, s (``n = round(duration/dt) + 1`` samples).
    u : array_like, optional
        The voltage samples; default :func:`excitation` of ``kind``.
    kind, amplitude, frequency : optional
        Passed to :func:`excitation`.
    noise : float, optional
        Standard deviation of the measurement noise, µm (the MSE of the true model is
        about ``noise**2``).
    offset, h0 : float, optional
        Sensor offset and initial hysteresis state, µm.
    seed : int, optional
        Seed of the excitation and the noise.

    Returns
    -------
    SyntheticData
        ``(t, u, y, y_true)``.

    Examples
    --------
    >>> from piezo_control.identify import synthetic_data
    >>> d = synthetic_data(duration=1.0, dt=1e-3, noise=0.01, seed=0)
    >>> d.t.size, round(float(((d.y - d.y_true) ** 2).mean()) / 1e-4, 1)
    (1001, 1.0)
    """
    p = _check_params(params)
    duration = _check_positive("duration", duration)
    dt = _check_positive("dt", dt)
    noise = _check_finite_real("noise", noise)
    if noise < 0:
        raise ValueError(f"`noise` must be >= 0, got {noise!r}")
    n = int(round(duration / dt)) + 1
    if n < _MIN_SAMPLES:
        raise ValueError(f"`duration`/`dt` gives {n} samples; need at least {_MIN_SAMPLES}")
    t = np.arange(n) * dt
    rng = np.random.default_rng(seed)
    if u is None:
        u = excitation(kind, t, amplitude=amplitude, frequency=frequency, seed=rng)
    else:
        u = np.asarray(u, dtype=float)
        if u.shape != t.shape:
            raise ValueError(f"`u` must have {n} samples (duration/dt + 1), got shape {u.shape}")
    y_true = simulate_output(t, u, p, h0=h0, offset=offset)
    y = y_true + noise * rng.standard_normal(n) if noise > 0 else y_true.copy()
    return SyntheticData(t, np.asarray(u, dtype=float), y, y_true)
