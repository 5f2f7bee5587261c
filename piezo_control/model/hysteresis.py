"""The Bouc-Wen hysteresis element (2): rate form, exact jump map, input paths, loops.

The element ``h' = alpha P u' - beta |u'| h - gamma u' |h|`` is rate-independent: dividing
by ``u'`` gives

``dh/du = alpha P - beta sign(u') h - gamma |h|``,

so ``h`` depends on the *path* of ``u``, not on its speed. Along a monotone move of length
``r = |u1 - u0|`` in direction ``d = sign(u1 - u0)``, the signed variable ``g = d h`` obeys
``dg/dr = alpha P - beta g - gamma |g|``: linear on each side of ``g = 0``, with rate
``k+ = beta + gamma`` for ``g > 0`` and ``k- = beta - gamma`` for ``g < 0``. On each side

``g(r) = g0 exp(-k r) + alpha P (1 - exp(-k r)) / k``   (``= g0 + alpha P r`` if ``k = 0``),

and ``g`` can cross zero at most once (towards the side of ``sign(alpha P)``), after a
distance ``r* = log1p(-k g0 / (alpha P)) / k``. This gives the exact jump map
(:ref:`exact-jump`), written here once in two drivers: a scalar one for the event-driven
engine and a broadcasting numpy one for populations and sampled paths. Both use the same
two formulas, :func:`_region_flow` and :func:`_crossing_distance`.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from .._validate import check_memory, finite_result, integer, real, signal, signals
from .params import PZS001, BoucWenParams, as_params

__all__ = [
    "bouc_wen_rate",
    "slope_bound",
    "bouc_wen_jump",
    "bouc_wen_path",
    "hysteresis_loop",
    "rate",
    "slope",
    "zero_crossing",
    "jump_scalar",
    "jump_array",
    "monotone_runs",
]


# ----------------------------------------------------------------------------
# The two formulas (scalar or array, via the namespace ``xp``)
# ----------------------------------------------------------------------------
def _region_flow(g0, r, ap, k, xp):
    """``g(r)`` on one side of zero: ``g0 e^{-k r} + ap (1 - e^{-k r}) / k``."""
    if xp is math:
        try:
            em1 = math.expm1(-k * r)
        except OverflowError:  # a diverging branch (k < 0): report inf, as numpy does
            return math.copysign(math.inf, ap if g0 == 0.0 else g0)
        frac = -em1 / k if k != 0.0 else r
        g = g0 * (1.0 + em1) + ap * frac
        return g if math.isfinite(g) else math.copysign(math.inf, ap if g0 == 0.0 else g0)
    em1 = xp.expm1(-k * r)
    safe_k = xp.where(k != 0.0, k, 1.0)
    frac = xp.where(k != 0.0, -em1 / safe_k, r)
    g = g0 * (1.0 + em1) + ap * frac
    # a diverging branch gives inf - inf: the sign of the divergence is that of g0 (or ap)
    return xp.where(xp.isfinite(g), g, xp.copysign(xp.inf, xp.where(g0 == 0.0, ap, g0)))


def _crossing_distance(g0, ap, k, xp):
    """Distance ``r*`` at which ``g`` reaches zero from ``g0`` (``sign(g0) = -sign(ap)``).

    ``inf`` where the flow never reaches zero (possible only for ``k < 0``).
    """
    x = -g0 / ap  # > 0 by assumption
    kx = k * x
    if xp is math:
        if kx <= -1.0:
            return math.inf
        return math.log1p(kx) / k if k != 0.0 else x
    ok = kx > -1.0
    safe_k = xp.where(k != 0.0, k, 1.0)
    val = xp.where(k != 0.0, xp.log1p(xp.where(ok, kx, 0.0)) / safe_k, x)
    return xp.where(ok, val, xp.inf)


# ----------------------------------------------------------------------------
# The element's two local formulas: rate (2) and slope dh/du on a branch
# ----------------------------------------------------------------------------
def rate(h, udot, ap, beta, gamma):
    """Rate form (2): ``h' = αP u' - β |u'| h - γ u' |h|`` (floats or arrays).

    ``ap`` is ``αP``. The single implementation of (2), used by the continuous plant block,
    :func:`bouc_wen_rate` and the describing-function code.
    """
    return ap * udot - beta * abs(udot) * h - gamma * udot * abs(h)


def slope(h, direction, ap, beta, gamma):
    """``dh/du = αP - β d h - γ |h|`` on the branch ``d = sign(u')`` (= ±1), from (2).

    The local slope of the loop, used by the branch-explicit linearisation
    (:func:`~piezo_control.branch_slope`) and by the exact hysteresis inverse.
    """
    return ap - beta * direction * h - gamma * abs(h)


# ----------------------------------------------------------------------------
# Drivers
# ----------------------------------------------------------------------------
def jump_scalar(h, du, ap, beta, gamma):
    """Scalar jump map on floats: ``h`` after a monotone input move of ``du``."""
    if du == 0.0:
        return h
    d = 1.0 if du > 0.0 else -1.0
    r = abs(du)
    g = d * h
    if g == 0.0 and ap == 0.0:
        return h
    if g > 0.0 or (g == 0.0 and ap > 0.0):
        side = 1.0
    else:
        side = -1.0
    k = beta + gamma if side > 0 else beta - gamma
    if ap != 0.0 and g != 0.0 and (g > 0.0) != (ap > 0.0):
        rstar = _crossing_distance(g, ap, k, math)
        if r >= rstar:
            k_other = beta - gamma if side > 0 else beta + gamma
            return d * _region_flow(0.0, r - rstar, ap, k_other, math)
    return d * _region_flow(g, r, ap, k, math)


def zero_crossing(h, direction, ap, beta, gamma):
    """Input distance at which ``h`` reaches 0 along a monotone move (``inf`` if never).

    The move is in ``direction`` (±1); the same formula as inside :func:`jump_scalar`, used
    to split a smooth input path (an amplifier's exponential) where ``h`` changes sign.
    """
    g = direction * h
    if ap == 0.0 or g == 0.0 or (g > 0.0) == (ap > 0.0):
        return math.inf
    return _crossing_distance(g, ap, beta - gamma if g < 0.0 else beta + gamma, math)


def jump_array(h, du, ap, beta, gamma):
    """Broadcasting jump map (all arguments broadcast against each other)."""
    h, du, ap, beta, gamma = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (h, du, ap, beta, gamma))
    )
    d = np.sign(du)
    r = np.abs(du)
    g = d * h
    pos = (g > 0.0) | ((g == 0.0) & (ap > 0.0))
    kp, km = beta + gamma, beta - gamma
    k = np.where(pos, kp, km)
    k_other = np.where(pos, km, kp)
    crossing = (ap != 0.0) & (g != 0.0) & ((g > 0.0) != (ap > 0.0))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        safe_ap = np.where(crossing, ap, 1.0)
        rstar = np.where(crossing, _crossing_distance(np.where(crossing, g, -1.0), safe_ap, k, np),
                         np.inf)
        crossed = crossing & (r >= rstar)
        r_after = np.where(crossed, r - np.where(crossed, rstar, 0.0), r)
        g_new = np.where(
            crossed,
            _region_flow(0.0, r_after, ap, k_other, np),
            _region_flow(g, r, ap, k, np),
        )
    frozen = (d == 0.0) | ((g == 0.0) & (ap == 0.0))
    return np.where(frozen, h, d * g_new)


# ----------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------
def bouc_wen_rate(h, udot, params: BoucWenParams = PZS001):
    """Rate form (2) of the Bouc-Wen element.

    Parameters
    ----------
    h : float or array_like
        Hysteresis state.
    udot : float or array_like
        Input rate ``u'`` in V/s.
    params : BoucWenParams, optional
        Model parameters (default :data:`PZS001`).

    Returns
    -------
    float or ndarray
        ``h' = alpha P u' - beta |u'| h - gamma u' |h|``.

    Raises
    ------
    TypeError
        If ``h`` or ``udot`` is not real (complex, text, bool).
    ValueError
        If ``h`` or ``udot`` holds NaN or inf.

    Examples
    --------
    >>> from piezo_control import bouc_wen_rate, PZS001
    >>> float(bouc_wen_rate(0.0, 1.0, PZS001)) == PZS001.alpha * PZS001.P
    True
    """
    p = as_params(params)
    h, udot = signals(h=h, udot=udot)
    with np.errstate(over="ignore", invalid="ignore"):
        hdot = rate(h, udot, p.alpha * p.P, p.beta, p.gamma)
    return finite_result(hdot, f"`h`={h!r}, `udot`={udot!r}")


def slope_bound(params: BoucWenParams = PZS001) -> float:
    """``k_max = sup |dh/du|`` of (2) over the invariant set ``|h| <= z0``.

    Dividing (2) by ``u'`` gives ``dh/du = alpha P - beta sign(u') h - gamma |h|``. On
    ``|h| <= z0`` its magnitude is largest either at ``h = 0`` (``alpha P``) or at
    ``|h| = z0`` on the branch moving back towards zero (``alpha P + (beta - gamma) z0``),
    hence ``k_max = alpha P + max(0, beta - gamma) z0``. So ``P - k_max`` is the smallest
    slope of ``P u - h(u)`` and ``|h(u1) - h(u0)| <= k_max |u1 - u0|`` for every jump.

    Parameters
    ----------
    params : BoucWenParams, optional
        Model parameters (default :data:`PZS001`).

    Returns
    -------
    float
        ``k_max`` in µm/V.

    Raises
    ------
    TypeError
        If ``params`` is not a :class:`BoucWenParams`.
    ValueError
        If the hysteresis has no invariant bound ``z0`` (see
        :attr:`BoucWenParams.has_bounded_hysteresis`).

    Examples
    --------
    >>> from piezo_control import PZS001
    >>> from piezo_control.model.hysteresis import slope_bound
    >>> slope_bound(PZS001) == PZS001.alpha * PZS001.P   # beta < gamma for Table 1
    True
    """
    p = as_params(params)
    z0 = p.hysteresis_bound  # raises ValueError when no invariant bound exists
    return abs(p.alpha * p.P) + max(0.0, p.beta - p.gamma) * z0


def bouc_wen_jump(h, u0, u1, params: BoucWenParams = PZS001):
    """Exact hysteresis state after the input moves monotonically from ``u0`` to ``u1``.

    This is the closed-form solution of ``dh/du = alpha P - beta sign(u1 - u0) h - gamma |h|``
    (equation (2) divided by ``u'``), valid whatever the speed of the move (the element is
    rate-independent). It is what a zero-order hold applies when the voltage jumps.

    Parameters
    ----------
    h : float or array_like
        Hysteresis state before the move.
    u0, u1 : float or array_like
        Input before and after the move, V. All of ``h, u0, u1`` broadcast together.
    params : BoucWenParams, optional
        Model parameters (default :data:`PZS001`).

    Returns
    -------
    float or ndarray
        ``h`` after the move; a float when all inputs are scalars.

    Raises
    ------
    TypeError
        If an input is not real (complex, text, bool).
    ValueError
        If an input is not finite, or the move ``u1 - u0`` overflows a float.

    Notes
    -----
    With ``g = sign(u1 - u0) h`` and ``r = |u1 - u0|``, ``g`` follows an exponential towards
    ``alpha P / (beta + gamma)`` while ``g > 0`` and towards ``alpha P / (beta - gamma)`` (or
    away from it) while ``g < 0``, crossing zero at most once. A zero-length move returns
    ``h`` unchanged. Reversing a move does *not* return to the start: it follows the other
    branch of the loop.

    Conditioning: on the branch moving back towards zero the rate is ``k- = beta - gamma``;
    when it is negative (as for the PZS001) rounding errors grow like ``exp(|k-| r)`` along
    that branch until ``h`` crosses zero. For ``beta = 0`` the saturation value ``z0`` is an
    *unstable* equilibrium of that branch, so a long move back from ``h = z0`` is
    ill-conditioned in any floating-point arithmetic (the exact answer stays at ``z0``).
    A branch that diverges (``h`` outside the invariant set) gives ``±inf``.

    Examples
    --------
    >>> from piezo_control import bouc_wen_jump
    >>> h1 = bouc_wen_jump(0.0, 0.0, 50.0)
    >>> h2 = bouc_wen_jump(h1, 50.0, 0.0)
    >>> round(h1, 4), round(h2, 4)
    (0.0859, -0.0842)
    """
    p = as_params(params)
    ap = p.element[0]
    if all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in (h, u0, u1)):
        h, u0, u1 = (real(f"`{name}`", v) for name, v in (("h", h), ("u0", u0), ("u1", u1)))
        return jump_scalar(h, _move(u0, u1, "`u1 - u0`"), ap, p.beta, p.gamma)
    arrs = [np.asarray(signal(name, v), dtype=float)
            for name, v in (("h", h), ("u0", u0), ("u1", u1))]
    try:
        np.broadcast_shapes(*(a.shape for a in arrs))
    except ValueError as exc:
        raise ValueError(
            f"`h`, `u0`, `u1` must broadcast together, got shapes "
            f"{arrs[0].shape}, {arrs[1].shape}, {arrs[2].shape}"
        ) from exc
    return jump_array(arrs[0], _move(arrs[1], arrs[2], "`u1 - u0`"), ap, p.beta, p.gamma)


def _move(u0, u1, label):
    """``u1 - u0`` (floats or arrays), refused when the move's length overflows."""
    with np.errstate(over="ignore"):
        du = np.subtract(u1, u0)
    if not np.all(np.isfinite(du)):
        raise ValueError(f"{label} overflows: the input move is longer than the largest "
                         "float (about 1.8e308 V)")
    return float(du) if np.ndim(du) == 0 else du


def monotone_runs(u):
    """Split sample indices into runs over which ``u`` is monotone.

    Returns the list of run start indices ``[0, i1, i2, ..., n-1]``: on each
    ``u[start:end+1]`` the input is non-decreasing or non-increasing.
    """
    du = np.diff(u)
    sgn = np.sign(du)
    # carry the last non-zero direction over flat stretches
    nz = np.flatnonzero(sgn)
    if nz.size == 0:
        return [0, len(u) - 1]
    idx = np.maximum.accumulate(np.where(sgn != 0, np.arange(sgn.size), -1))
    filled = np.where(idx >= 0, sgn[np.maximum(idx, 0)], sgn[nz[0]])
    turns = np.flatnonzero(filled[1:] != filled[:-1]) + 1
    return [0, *turns.tolist(), len(u) - 1]


def bouc_wen_path(u, h0=0.0, params: BoucWenParams = PZS001):
    """Run the element along a sampled input path.

    Parameters
    ----------
    u : array_like, shape (n,)
        Input samples, V.
    h0 : float, optional
        Hysteresis state at ``u[0]``.
    params : BoucWenParams, optional
        Model parameters.

    Returns
    -------
    ndarray, shape (n,)
        ``h`` at each sample. Exact for any input that is monotone between consecutive
        samples (linear interpolation, or a zero-order hold), because on each monotone run
        ``h(u) = bouc_wen_jump(h_start, u_start, u)`` — the jump map is a flow in ``u``.

    Raises
    ------
    ValueError
        If ``u`` is not a finite 1-D array with at least one sample, a step of ``u``
        overflows a float, or ``h0`` is not finite.
    TypeError
        If ``u`` or ``h0`` is not real.
    """
    p = as_params(params)
    u = signal("u", u)
    if np.ndim(u) != 1 or u.size == 0:
        raise ValueError(f"`u` must be a non-empty 1-D array, got shape {np.shape(u)}")
    h0 = real("`h0`", h0)
    _move(u[:-1], u[1:], "a step of `u`")
    ap = p.element[0]
    out = np.empty_like(u)
    out[0] = h0
    if u.size == 1:
        return out
    starts = monotone_runs(u)
    h = h0
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        seg = jump_array(h, u[a + 1 : b + 1] - u[a], ap, p.beta, p.gamma)
        out[a + 1 : b + 1] = seg
        h = float(seg[-1])
    return out


def hysteresis_loop(amplitude, *, offset=None, cycles=2, points_per_cycle=400, h0=0.0,
                    params: BoucWenParams = PZS001):
    """The steady ``u``–``h`` and ``u``–``y_static`` loop for a periodic input.

    The input is ``u = offset - amplitude·cos θ``, θ from 0 to ``2π·cycles``: a cosine sweep
    from ``offset - amplitude`` to ``offset + amplitude`` and back, repeated ``cycles``
    times. Because the element is rate-independent, the loop is the same for every
    frequency.

    Parameters
    ----------
    amplitude : float
        Half the peak-to-peak input, V (> 0).
    offset : float, optional
        Centre of the input; default ``amplitude`` (a unipolar 0 … 2·amplitude sweep, as
        used with piezo amplifiers).
    cycles : int, optional
        Number of cycles; the last one is returned (the first may still be transient).
    points_per_cycle : int, optional
        Samples per cycle.
    h0 : float, optional
        Initial hysteresis state.
    params : BoucWenParams, optional

    Returns
    -------
    u, h, y : ndarray
        Input, hysteresis state and quasi-static displacement ``y = P u - h`` over the
        last cycle.
    """
    amplitude = real("`amplitude`", amplitude, positive=True)
    cycles = integer("cycles", cycles, minimum=1, maximum=10**6)
    n = integer("points_per_cycle", points_per_cycle, minimum=8, maximum=10**7)
    offset = amplitude if offset is None else real("`offset`", offset)
    h0 = real("`h0`", h0)
    as_params(params)
    check_memory(8.0 * 4 * (n * cycles + 1), f"{n * cycles + 1:,} loop samples",
                 "use fewer cycles or points_per_cycle")
    if not math.isfinite(offset + amplitude) or not math.isfinite(offset - amplitude):
        raise ValueError(f"`offset` ± `amplitude` overflows, got offset={offset!r}, "
                         f"amplitude={amplitude!r}")
    theta = np.linspace(0.0, 2 * np.pi * cycles, n * cycles + 1)
    u = offset - amplitude * np.cos(theta)
    h = bouc_wen_path(u, h0=h0, params=params)
    last = slice(n * (cycles - 1), None)
    u_l, h_l = u[last], h[last]
    return u_l, h_l, params.P * u_l - h_l
