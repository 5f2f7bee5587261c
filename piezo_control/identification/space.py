"""The parameter table of :func:`~piezo_control.identification.identify` and its search space.

In the spirit of lmfit's ``Parameters``: every quantity in :data:`PARAM_NAMES` is a
:class:`Parameter` with ``value``, ``vary``, ``min`` and ``max`` going in (from ``initial``,
``fixed``, ``bounds`` and :func:`default_bounds`) and ``stderr`` coming out. The free
parameters are searched on the unit box ``[0, 1]^d`` through :class:`Space` (logarithmic
for ``M, B, K, P``, ``asinh`` for ``beta, gamma``, linear otherwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import real
from ..model.params import PZS001, BoucWenParams
from .model import DT_RTOL, MODEL_NAMES, PARAM_NAMES, checked_record

__all__ = ["Parameter", "ParameterTable", "Space", "default_bounds", "record_bounds",
           "build_table", "INDEX"]

#: Position of each name in a parameter row.
INDEX = {n: i for i, n in enumerate(PARAM_NAMES)}
#: Parameters searched on a logarithmic scale when their bounds are positive.
LOG_NAMES = ("M", "B", "K", "P")
#: Parameters searched on an asinh scale (sign-changing, magnitude unknown over decades).
ASINH_NAMES = ("beta", "gamma")
#: Lowest natural frequency of the default bounds, rad/s (1 Hz).
_W_LOW = 2 * np.pi * 1.0


# ----------------------------------------------------------------------------
# Default bounds
# ----------------------------------------------------------------------------
def record_bounds(u, y, dt, K):
    """:func:`default_bounds` of a validated record; ``M`` and ``B`` are left out when the
    sampling period is too long to resolve a resonance above 1 Hz (``π/dt < 2π·1 Hz``)."""
    U, Y = float(np.ptp(u)), float(np.ptp(y))
    if U <= 0:
        raise ValueError("`u` is constant: the record does not excite the actuator")
    if Y <= 0:
        raise ValueError("`y` is constant: the record holds no response")
    uc = u - u.mean()
    s = abs(float(np.dot(uc, y - y.mean()) / np.dot(uc, uc)))
    s = max(s, 1e-3 * Y / U)
    out = {
        "K": (K / 100.0, K * 100.0),
        "P": (s / 5.0, 20.0 * s),
        "alpha": (0.0, 1.5),
        "beta": (0.0, 100.0 / U),
        "gamma": (-100.0 / U, 100.0 / U),
        "offset": (float(y.min()) - Y, float(y.max()) + Y),
        "h0": (-Y, Y),
    }
    w_hi = min(np.pi / dt, 2 * np.pi * 1e4)
    if w_hi > _W_LOW:
        m_lo, m_hi = K / w_hi**2, K / _W_LOW**2
        out["M"] = (m_lo, m_hi)
        out["B"] = (2 * 0.01 * math.sqrt(K * m_lo), 2 * 2.0 * math.sqrt(K * m_hi))
    return out


def _no_mechanics_bounds(dt):
    return (f"the sampling period dt = {dt:.6g} s is too long for the default bounds of M and "
            f"B (a resonance between 1 Hz and the Nyquist frequency 1/(2 dt)); give `bounds` "
            f"or `fixed` values for M and B")


def default_bounds(t, u, y, *, K=PZS001.K, dt_rtol=DT_RTOL):
    """Default search bounds, from the record's scales and physically plausible ranges.

    Parameters
    ----------
    t, u, y : array_like, shape (n,)
        The record (s, V, µm).
    K : float, optional
        The stiffness the mechanics are expressed with (``K`` is held fixed by default,
        see :func:`identify`).
    dt_rtol : float, optional
        Allowed relative deviation of the sampling steps from their mean, in ``(0, 1)``.

    Returns
    -------
    dict
        ``name -> (low, high)`` for every name in :data:`PARAM_NAMES`.

    Raises
    ------
    ValueError
        For an invalid record (see :func:`simulate_output`), a constant ``u`` or ``y``, or
        a sampling period longer than 0.5 s (no resonance above 1 Hz can be resolved).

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
    >>> from piezo_control.identification import default_bounds
    >>> t = np.arange(0, 1, 1e-3)
    >>> b = default_bounds(t, 100 * t, 2 * t)
    >>> b["alpha"]
    (0.0, 1.5)
    >>> [round(v, 4) for v in b["P"]]
    [0.004, 0.4]
    """
    if y is None:
        raise TypeError("`y` must be an array of real numbers, got None")
    t, u, y, dt = checked_record(t, u, y, dt_rtol=dt_rtol)
    K = real("`K`", K, positive=True)
    out = record_bounds(u, y, dt, K)
    if "M" not in out:
        raise ValueError(_no_mechanics_bounds(dt))
    return {n: out[n] for n in PARAM_NAMES}


# ----------------------------------------------------------------------------
# The parameter table
# ----------------------------------------------------------------------------
@dataclass
class Parameter:
    """One entry of the table: ``value``, ``vary``, ``min``, ``max`` in; ``stderr`` out."""

    name: str
    value: float
    vary: bool = True
    min: float = -math.inf
    max: float = math.inf
    given: bool = False  #: the value was given in ``initial``
    stderr: float = math.nan


class ParameterTable(dict):
    """``name -> Parameter`` for every name of :data:`PARAM_NAMES`, in that order."""

    @property
    def free(self):
        return tuple(n for n, p in self.items() if p.vary)

    @property
    def values(self):  # name -> current value (lmfit: valuesdict)
        return {n: p.value for n, p in self.items()}

    @property
    def fixed(self):
        return {n: p.value for n, p in self.items() if not p.vary}

    def bounds(self, names=None):
        return {n: (self[n].min, self[n].max) for n in (self.free if names is None else names)}

    def space(self, names=None):
        """The unit-box :class:`Space` of ``names`` (default: the free names)."""
        names = self.free if names is None else tuple(names)
        return Space(names, self.values, self.bounds(names))

    def set_values(self, names, x):
        for n, v in zip(names, x, strict=True):
            self[n].value = float(v)

    def model_params(self):
        return BoucWenParams(**{n: self[n].value for n in MODEL_NAMES})


def _named_values(arg, what):
    if not isinstance(arg, dict):
        raise TypeError(f"`{what}` must be a dict name -> value, got {type(arg).__name__}")
    for name in arg:
        if name not in INDEX:
            raise ValueError(f"unknown parameter {name!r} in `{what}`; expected one of "
                             f"{', '.join(PARAM_NAMES)}")
    return arg


def _start_values(initial):
    values = dict(PZS001.as_dict(), offset=0.0, h0=0.0)
    if initial is None:
        return values, set()
    if isinstance(initial, BoucWenParams):
        initial = initial.as_dict()
    elif not isinstance(initial, dict):
        raise TypeError(f"`initial` must be a BoucWenParams or a dict, got "
                        f"{type(initial).__name__}")
    for name, v in _named_values(initial, "initial").items():
        values[name] = real(f"`initial[{name!r}]`", v)
    return values, set(initial)


def _resolve_fixed(fixed, values, bounds, offset, h0):
    out = {}
    if fixed is not None:
        for name, v in _named_values(fixed, "fixed").items():
            out[name] = real(f"`fixed[{name!r}]`", v)
    if isinstance(bounds, dict):
        both = sorted(set(out) & set(bounds))
        if both:
            raise ValueError(f"parameter(s) {', '.join(both)} are both fixed and bounded")
    if "K" not in out and not (isinstance(bounds, dict) and "K" in bounds):
        out["K"] = values["K"]
    for name, flag in (("offset", offset), ("h0", h0)):
        if flag is True:
            continue
        v = real(f"`{name}`", 0.0 if flag is False else flag)
        if name in out and out[name] != v:
            raise ValueError(f"`{name}` is given both as a keyword and in `fixed`")
        out[name] = v
    # the fixed model values must be valid model parameters (the message names the field)
    BoucWenParams(**dict(PZS001.as_dict(), **{n: out[n] for n in MODEL_NAMES if n in out}))
    return out


def _check_bounds(bounds, defaults):
    out = dict(defaults)
    if bounds is None:
        return out
    if not isinstance(bounds, dict):
        raise TypeError(f"`bounds` must be a dict name -> (low, high), got {type(bounds).__name__}")
    for name, pair in _named_values(bounds, "bounds").items():
        try:
            lo, hi = pair
        except (TypeError, ValueError):
            raise ValueError(f"bounds[{name!r}] must be a pair (low, high), got {pair!r}") from None
        lo = real(f"`bounds[{name!r}][0]`", lo)
        hi = real(f"`bounds[{name!r}][1]`", hi)
        if not lo < hi:
            raise ValueError(f"bounds[{name!r}] must have low < high, got ({lo!r}, {hi!r})")
        if name in ("M", "K", "P") and lo <= 0:
            raise ValueError(f"bounds[{name!r}] must be > 0 (the model needs {name} > 0), "
                             f"got low={lo!r}")
        if name == "B" and lo < 0:
            raise ValueError(f"bounds['B'] must be >= 0, got low={lo!r}")
        out[name] = (lo, hi)
    return out


def build_table(u, y, dt, *, bounds=None, fixed=None, initial=None, offset=True, h0=True):
    """The :class:`ParameterTable` of :func:`identify` for a validated record.

    Start values are PZS001 (``offset = h0 = 0``) overridden by ``initial``; ``K`` is
    fixed unless bounded; bounds are :func:`default_bounds` overridden by ``bounds``.
    """
    values, given = _start_values(initial)
    fixed_v = _resolve_fixed(fixed, values, bounds, offset, h0)
    values.update(fixed_v)
    defaults = record_bounds(u, y, dt, values["K"])
    all_bounds = _check_bounds(bounds, defaults)
    table = ParameterTable()
    for n in PARAM_NAMES:
        vary = n not in fixed_v
        if vary and n not in all_bounds:  # M or B without default bounds
            raise ValueError(_no_mechanics_bounds(dt))
        lo, hi = all_bounds.get(n, (-math.inf, math.inf))
        table[n] = Parameter(n, values[n], vary, lo, hi, given=n in given)
        if vary and table[n].given and not lo <= values[n] <= hi:
            raise ValueError(f"initial[{n!r}] = {values[n]!r} lies outside its bounds "
                             f"[{lo!r}, {hi!r}]")
    if not table.free:
        raise ValueError("nothing to identify: every parameter is fixed")
    return table


# ----------------------------------------------------------------------------
# The unit box
# ----------------------------------------------------------------------------
class Space:
    """Map between the free parameters (physical units) and the unit box ``[0, 1]^d``.

    ``M, B, K, P`` are searched on a log scale when their lower bound is positive;
    ``beta`` and ``gamma`` (whose magnitudes are unknown over decades and which may change
    sign) on an ``asinh`` scale resolving ``1e-4`` of the largest bound; the others linearly.
    """

    _LIN, _LOG, _ASINH = 0, 1, 2

    def __init__(self, free, values, bounds):
        self.free = tuple(free)
        self.values = np.array([values[n] for n in PARAM_NAMES], dtype=float)
        self.idx = np.array([INDEX[n] for n in self.free], dtype=int)
        lo = np.array([bounds[n][0] for n in self.free], dtype=float)
        hi = np.array([bounds[n][1] for n in self.free], dtype=float)
        self.kind = np.array([self._LOG if n in LOG_NAMES and bounds[n][0] > 0 else
                              self._ASINH if n in ASINH_NAMES else self._LIN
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
        """Physical values of unit-box rows ``z``; the box maps into the bounds exactly
        (clipped: ``exp(log(lo))`` may differ from ``lo`` in the last bit)."""
        z = np.atleast_2d(z)
        s = self.a + z * (self.b - self.a)
        with np.errstate(over="ignore"):
            x = np.select([self.kind == self._LOG, self.kind == self._ASINH],
                          [np.exp(s), self.x0 * np.sinh(s)], s)
        return np.clip(x, self.lo, self.hi)

    def to_unit(self, x):
        with np.errstate(invalid="ignore", over="ignore"):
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
