"""The identified model: exact batch ZOH response of (1)–(2) and objective (3).

See :mod:`piezo_control.identification` for the model and how its samples are computed exactly.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from .._validate import finite_result, real
from ..io.data import MIN_SAMPLES, validate_record
from ..model._mechanics import Mechanics
from ..model.hysteresis import jump_array, monotone_runs
from ..model.params import PZS001, BoucWenParams, as_params

__all__ = [
    "MODEL_NAMES",
    "PARAM_NAMES",
    "DT_RTOL",
    "MAX_ABS",
    "MIN_SPAN",
    "SampledModel",
    "checked_record",
    "check_dt_rtol",
    "theta_row",
    "simulate_output",
    "mse_objective",
]

#: The seven parameters of the Bouc-Wen model (1)–(2), in :class:`BoucWenParams` order.
MODEL_NAMES = ("M", "B", "K", "P", "alpha", "beta", "gamma")
#: All quantities :func:`identify` can fit: the model parameters, the sensor offset and h0.
PARAM_NAMES = MODEL_NAMES + ("offset", "h0")
#: Default relative tolerance on the sampling period.
DT_RTOL = 1e-3
#: Largest magnitude of a record value: objective (3) squares and sums them.
MAX_ABS = 1e100
#: Smallest time span, and variation of ``u`` and ``y``, of a record to fit (the squares
#: of smaller values leave the float range).
MIN_SPAN = 1e-100

_MBK = namedtuple("_MBK", "M B K")


def check_dt_rtol(dt_rtol):
    """``dt_rtol`` as a float in ``(0, 1)``, or raise naming it."""
    dt_rtol = real("`dt_rtol`", dt_rtol, positive=True)
    if dt_rtol >= 1:
        raise ValueError(f"`dt_rtol` must be < 1 (a relative tolerance), got {dt_rtol!r}")
    return dt_rtol


def checked_record(t, u, y=None, *, dt_rtol=DT_RTOL):
    """Validated float arrays ``t, u, y`` and the sampling period ``dt`` of a record.

    The checks are those of :func:`piezo_control.io.data.validate_record` (with uniform
    sampling to ``dt_rtol``), plus the magnitude limit :data:`MAX_ABS`: objective (3)
    squares the values, and a record in µm, V and s never comes near it. With ``y`` (a
    record to fit) the time span and the variations of ``u`` and ``y`` must be at least
    :data:`MIN_SPAN` (or zero, refused where it matters).
    """
    dt_rtol = check_dt_rtol(dt_rtol)
    rec = validate_record(t, u, y, min_samples=MIN_SAMPLES, source=None, dt_rtol=dt_rtol)
    for name, a in zip(("t", "u", "y"), rec, strict=True):
        if a is not None and a.size and float(np.max(np.abs(a))) > MAX_ABS:
            raise ValueError(
                f"`{name}` holds values up to {float(np.max(np.abs(a))):.3g} in magnitude, "
                f"beyond the {MAX_ABS:g} that objective (3) can square and sum; check the "
                f"units (s, V, µm)")
    if rec.y is not None:
        _check_spans(rec.t, rec.u, rec.y)
    dt = float((rec.t[-1] - rec.t[0]) / (rec.t.size - 1))
    return rec.t, rec.u, rec.y, dt


def _check_spans(t, u, y):
    """Refuse a record to fit whose time span, or variation of ``u`` or ``y``, is below
    :data:`MIN_SPAN`: objective (3) squares the values and could resolve nothing."""
    for name, a, unit in (("t", t, "s"), ("u", u, "V"), ("y", y, "µm")):
        span = float(np.max(a) - np.min(a))
        if 0 < span < MIN_SPAN:
            what = "spans only" if name == "t" else "varies by only"
            raise ValueError(f"`{name}` {what} {span:.3g} {unit}, below the {MIN_SPAN:g} that "
                             f"a fit by objective (3) can resolve; check the units (s, V, µm)")


class SampledModel:
    """Exact ZOH response of (1)–(2) on a fixed sampled input, for many candidates at once.

    Everything that depends on the input only (sampling period, the samples where ``u``
    changes, the monotone runs) is computed once here. The hysteresis is the exact jump
    map :func:`~piezo_control.model.hysteresis.jump_array` on the runs of
    :func:`~piezo_control.model.hysteresis.monotone_runs`; the mechanics are the exact
    discretisation of :class:`piezo_control.model._mechanics.Mechanics`.

    Parameters
    ----------
    u : ndarray, shape (n,)
        Voltage samples, V (validated by the caller).
    dt : float
        Sampling period, s.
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

    #: float64 arrays of shape ``(pop, n)`` alive at once in a pass of :meth:`outputs` and
    #: the objective around it (an upper estimate, used to refuse huge populations).
    ARRAYS_PER_PASS = 8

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

        Rows with invalid mechanics (non-positive ``M`` or ``K``, negative ``B``), mechanics
        whose discretisation is not finite, or a diverging response give rows of ``nan``.
        """
        from scipy import signal

        theta = np.atleast_2d(np.asarray(theta, dtype=float))
        M, B, K, P, alpha, beta, gamma, offset, h0 = theta.T
        with np.errstate(all="ignore"):
            h = self.hysteresis(alpha * P, beta, gamma, h0)
            w = P[:, None] * self.u[None, :] - h
            w0 = w[:, :1]
            dev = w - w0
            y = np.full_like(w, np.nan)
            for i in range(theta.shape[0]):
                if not (M[i] > 0 and K[i] > 0 and B[i] >= 0 and np.isfinite(dev[i, -1])):
                    continue
                try:
                    num, den = self.filter_coefficients(M[i], B[i], K[i])
                except (OverflowError, ZeroDivisionError):  # exp(q dt) overflows, K/M = inf
                    continue
                if np.all(np.isfinite(num)) and np.all(np.isfinite(den)):
                    y[i] = signal.lfilter(num, den, dev[i])
            y += w0 + offset[:, None]
        return y


def theta_row(params, offset, h0):
    """The parameter row (PARAM_NAMES order) of ``params``, ``offset`` and ``h0``."""
    p = params
    return np.array([p.M, p.B, p.K, p.P, p.alpha, p.beta, p.gamma, offset, h0])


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
        Allowed relative deviation of each sampling step from the mean step, in ``(0, 1)``.

    Returns
    -------
    ndarray, shape (n,)
        ``y(t[k])``, µm. Exact (no discretisation error) for a held input; ``nan`` where
        the response of these parameters diverges.

    Raises
    ------
    TypeError
        If ``t`` or ``u`` is ``None`` or does not hold real numbers (complex included).
    ValueError
        If the arrays are not finite, of unequal length, shorter than 10 samples, not
        uniformly sampled, or hold values beyond :data:`MAX_ABS`.

    Notes
    -----
    At each sample the hysteresis state jumps by the exact map of
    :func:`~piezo_control.bouc_wen_jump`, then ``[y, y']`` follows the exact zero-order-hold
    discretisation of the mechanics with ``w = P u_k - h_k``; this is the same model as
    :func:`~piezo_control.sampled_piezo_plant` started from ``[P u0 - h0, 0, h0, u0]``.

    Examples
    --------
    >>> import numpy as np
    >>> from piezo_control.identification import simulate_output
    >>> t = np.arange(0, 0.2, 1e-3)
    >>> y = simulate_output(t, np.full(t.size, 50.0))
    >>> round(float(y[0]), 3)  # static equilibrium: P u0 - h0
    0.92
    """
    p = as_params(params)
    h0 = real("`h0`", h0)
    offset = real("`offset`", offset)
    t, u, _, dt = checked_record(t, u, dt_rtol=dt_rtol)
    with np.errstate(all="ignore"):
        y = SampledModel(u, dt).outputs(theta_row(p, offset, h0)[None, :])[0]
    return finite_result(y, f"`h0`={h0!r}, `offset`={offset!r} with this stage and `u`")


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
        The mean squared error, µm² (``inf`` or ``nan`` if the response of ``params``
        diverges).

    Raises
    ------
    TypeError, ValueError
        As :func:`simulate_output`, for ``y`` too.

    Examples
    --------
    >>> import numpy as np
    >>> from piezo_control import PZS001
    >>> from piezo_control.identification import mse_objective, simulate_output
    >>> t = np.arange(0, 0.5, 1e-3)
    >>> u = 50 + 50 * np.sin(2 * np.pi * t)
    >>> y = simulate_output(t, u, PZS001)
    >>> mse_objective(t, u, y, PZS001)
    0.0
    >>> mse_objective(t, u, y + 0.1, PZS001) > 0.0099
    True
    """
    p = as_params(params)
    h0 = real("`h0`", h0)
    offset = real("`offset`", offset)
    if y is None:
        raise TypeError("`y` must be an array of real numbers, got None")
    t, u, y, dt = checked_record(t, u, y, dt_rtol=dt_rtol)
    model = SampledModel(u, dt).outputs(theta_row(p, offset, h0)[None, :])[0]
    with np.errstate(over="ignore", invalid="ignore"):  # a diverging response gives inf/nan
        return float(np.mean((y - model) ** 2))
