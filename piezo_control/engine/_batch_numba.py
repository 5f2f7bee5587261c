"""The pieces of the numba batch loop of :mod:`piezo_control.engine.batch` (optional).

numba is an optional dependency (the ``fast`` extra). With it, :func:`run_batch` runs every
lane in one compiled loop, sample after sample with plain scalar arithmetic — the scalar
engine's (:func:`piezo_control.simulate`, ``trigger="periodic"``) operations in its order,
so each lane gives the scalar engine's results to the last bit (the tests check ``y``, the
events, statuses and messages on mixed batches). Without numba the numpy path of
:mod:`~piezo_control.engine.batch` runs; both give the same results.

Why a compiled copy, and how it is bound to the single definitions
------------------------------------------------------------------
numba compiles functions of numbers, not functions that dispatch on a namespace or catch
CPython's exceptions, so the equations cannot be called as they are. They are not rewritten
either: :func:`~piezo_control.controllers.smc.smc_law` (14),
:func:`~piezo_control.controllers.smc.sliding_variable` (7),
:func:`~piezo_control.controllers.triggers.event_error`,
:func:`~piezo_control.controllers.triggers.event_fired`
and :func:`~piezo_control.controllers.smc.trigger_fired` (21), the voltage clip
:func:`~piezo_control.model.params.clip_voltage`, the mechanics' zero-order-hold step
:func:`~piezo_control.model._mechanics.zoh_flow` and the jump map
:func:`~piezo_control.model.hysteresis.jump_scalar` are compiled **from their own code objects**
(:func:`compiled`), with only their leaf helpers swapped for numba-ready equivalents:

* the jump map's two formulas (``g(r)`` on one side of zero and the crossing distance
  ``r*``), whose Python versions take an ``xp`` namespace and turn CPython's
  ``OverflowError`` of ``math.expm1`` into ``±inf`` (:func:`region_flow` and
  :func:`crossing_distance` below do the same; numba's ``expm1``/``log1p`` are the C
  library's, as CPython's, bit for bit);
* ``sign`` with ``sign(0) = 0`` (the float branch of the Python helper);
* ``math.hypot``: CPython's is not the C library's ``hypot`` (numba's), but its own
  correctly rounded ``vector_norm`` — numba's ``hypot`` differs from it in the last bit in
  about 1 case in 1,000. :func:`cpython_hypot` is that algorithm, as the running CPython
  version computes it.

The trigger is decided by :func:`decide`: the compiled ``event_fired`` wherever the squared
error is not certainly below the threshold (a cheap test that leaves every decision
unchanged, see there). The sampled ETSMC step of the law (14) — trigger, law, clip, hold,
the model's jump — is :func:`~piezo_control.controllers.smc.etsmc_sample`, the function
:meth:`~piezo_control.controllers.smc.ETSMCPolicy.step` runs, compiled (:data:`sample`, with
``decide`` for the decision). The lane loop still writes out the order of the law ``"desired"``'s
step and of the plant's step (:func:`~piezo_control.blocks.plant.zoh_step`: the stage's jump, then
the compiled ``zoh_flow``), as the numpy batch engine does. The tests bind every piece to the
Python definitions: the compiled law, trigger, ``hypot`` and jump map against the Python
functions bit for bit on tens of thousands of random inputs (zero crossings, signed zeros,
extremes, non-finite values), and whole lanes against the scalar engine.

The lane loop that calls these pieces is :mod:`piezo_control.engine._batch_kernel`; the
pieces of the real stage (amplifier lag, sensor, the law ``"desired"``) are in
:mod:`piezo_control.engine._batch_sensed`.
"""

from __future__ import annotations

import math
import sys
import types
from collections import namedtuple

import numba

from ..controllers import laws, smc, triggers
from ..model import _mechanics, hysteresis, params

__all__ = ["compiled", "region_flow", "crossing_distance", "cpython_hypot", "sign",
           "jump", "law", "error", "rule", "fired", "sliding", "decide", "certainly_below",
           "clip", "zoh", "fast_rule", "event", "sample", "LawTuple", "switched",
           "implicit_switch", "implicit", "weighted_error", "weighted_rule",
           "decide_weighted", "super_twisting"]

_jit = numba.njit(error_model="numpy")

#: The law's constants as numba sees them (the fields of
#: :class:`~piezo_control.controllers.smc.LawConstants`
#: that :func:`~piezo_control.controllers.smc.smc_law`,
#: :func:`~piezo_control.controllers.smc.trigger_fired` and
#: :func:`~piezo_control.controllers.smc.etsmc_sample` read; the model's jump constants default to
#: NaN where unused).
LawTuple = namedtuple("LawTuple", ["a", "b", "g1", "c1", "Ks", "threshold", "ap", "beta",
                                   "gamma"], defaults=(math.nan, math.nan, math.nan))


def compiled(func, **replace):
    """``func`` compiled by numba from its own code object, some global names replaced."""
    glb = dict(func.__globals__)
    glb.update(replace)
    code, defaults = func.__code__, func.__defaults__ or ()
    if code.co_kwonlyargcount:      # numba takes no keyword-only arguments: make them last
        kw = code.co_varnames[code.co_argcount:code.co_argcount + code.co_kwonlyargcount]
        defaults = (*defaults, *(func.__kwdefaults__[name] for name in kw))
        code = code.replace(co_argcount=code.co_argcount + len(kw), co_kwonlyargcount=0)
    clone = types.FunctionType(code, glb, func.__name__, defaults or None, func.__closure__)
    clone.__qualname__ = func.__qualname__
    return _jit(clone)


@_jit
def region_flow(g0, r, ap, k, xp=None):
    """``g0 e^{-k r} + ap (1 - e^{-k r}) / k`` (the jump map's flow on one side of zero)."""
    x = -k * r
    em1 = math.expm1(x)
    if math.isinf(em1) and math.isfinite(x):    # CPython's OverflowError: a diverging branch
        return math.copysign(math.inf, ap if g0 == 0.0 else g0)
    frac = -em1 / k if k != 0.0 else r
    return g0 * (1.0 + em1) + ap * frac


@_jit
def crossing_distance(g0, ap, k, xp=None):
    """Distance ``r*`` at which ``g`` reaches zero from ``g0`` (``inf`` if never)."""
    x = -g0 / ap
    kx = k * x
    if kx <= -1.0:
        return math.inf
    return math.log1p(kx) / k if k != 0.0 else x


@_jit
def sign(s):
    """``sign(s)`` with ``sign(0) = 0`` (and ``sign(nan) = 0``), on floats."""
    return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)


_T27 = 134217729.0          # 2**27 + 1, Veltkamp's split
_DBL_MIN = 2.2250738585072014e-308


@_jit
def _split(x):
    t = x * _T27
    hi = t - (t - x)
    return hi, x - hi


@_jit
def _hypot_split(x, y, mx):
    """CPython <= 3.11 ``vector_norm`` of two finite coordinates (``mx`` the larger)."""
    csum, frac1, frac2, frac3 = 1.0, 0.0, 0.0, 0.0
    max_e = math.frexp(mx)[1]
    if max_e >= -1023:
        scale = math.ldexp(1.0, -max_e)
        for x0 in (x, y):
            hi, lo = _split(x0 * scale)
            xx = hi * hi
            old = csum
            csum += xx
            frac1 += (old - csum) + xx
            xx = 2.0 * hi * lo
            old = csum
            csum += xx
            frac2 += (old - csum) + xx
            frac3 += lo * lo
        h = math.sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
        hi, lo = _split(h)
        xx = -hi * hi
        old = csum
        csum += xx
        frac1 += (old - csum) + xx
        xx = -2.0 * hi * lo
        old = csum
        csum += xx
        frac2 += (old - csum) + xx
        xx = -lo * lo
        old = csum
        csum += xx
        frac3 += (old - csum) + xx
        xx = csum - 1.0 + (frac1 + frac2 + frac3)
        return (h + xx / (2.0 * h)) / scale
    for x0 in (x, y):      # tiny: divide by the larger instead of scaling
        xx = x0 / mx
        xx = xx * xx
        old = csum
        csum += xx
        frac1 += (old - csum) + xx
    return mx * math.sqrt(csum - 1.0 + frac1)


@_jit
def _two_product(x, y):
    """``(x y, error)`` exactly (what ``fma(x, y, -x y)`` gives), by Dekker's split."""
    z = x * y
    xh, xl = _split(x)
    yh, yl = _split(y)
    return z, xl * yl - (((z - xh * yh) - xl * yh) - xh * yl)


@_jit
def _hypot_fma(x, y, mx):
    """CPython >= 3.12 ``vector_norm`` of two finite coordinates (``mx`` the larger)."""
    if math.frexp(mx)[1] < -1023:     # make subnormals normal first (exact: a power of 2)
        return _DBL_MIN * _hypot_fma(x / _DBL_MIN, y / _DBL_MIN, mx / _DBL_MIN)
    scale = math.ldexp(1.0, -math.frexp(mx)[1])
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for x0 in (x, y):
        xs = x0 * scale
        phi, plo = _two_product(xs, xs)
        s = csum + phi
        frac2 += (csum - s) + phi
        csum = s
        frac1 += plo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    phi, plo = _two_product(-h, h)
    s = csum + phi
    frac2 += (csum - s) + phi
    csum = s
    frac1 += plo
    xx = csum - 1.0 + (frac1 + frac2)
    h += xx / (2.0 * h)
    return h / scale


_HYPOT = _hypot_fma if sys.version_info >= (3, 12) else _hypot_split


@_jit
def cpython_hypot(a, b):
    """``math.hypot(a, b)`` exactly as the running CPython computes it (not libm's)."""
    x, y = abs(a), abs(b)
    mx = 0.0
    if x > mx:
        mx = x
    if y > mx:
        mx = y
    if math.isinf(mx):
        return mx
    if math.isnan(x) or math.isnan(y):
        return math.nan
    if mx == 0.0:
        return mx
    return _HYPOT(x, y, mx)


#: ``math`` as the compiled :func:`~piezo_control.controllers.smc.event_error` sees it.
_CPYTHON_MATH = types.ModuleType("cpython_math")
_CPYTHON_MATH.hypot = cpython_hypot

# The single definitions, compiled from their own code (module notes).
sliding = _jit(smc.surface)
jump = compiled(hysteresis.jump_scalar, _region_flow=region_flow,
                _crossing_distance=crossing_distance)
switched = _jit(smc.switched_law)
law = compiled(smc.law, _sign=sign, surface=sliding, switched_law=switched)
error = compiled(triggers.event_error, math=_CPYTHON_MATH)
rule = compiled(triggers.event_fired, event_error=error)
fired = compiled(smc.trigger_fired, event_fired=rule)
clip = _jit(params.clip_voltage)
zoh = _jit(_mechanics.zoh_flow)


@_jit
def certainly_below(threshold):
    """``θ² (1 - 1e-9)``: a squared event error below it is certainly below ``θ`` (21).

    0 (no shortcut) unless ``θ²`` is a normal number far from overflow.
    """
    q = threshold * threshold
    return q * (1.0 - 1e-9) if 1e-290 < q < 1e290 else 0.0


@_jit
def decide(e1_event, e2_event, e1, e2, threshold, low):
    """The scalar engine's decision of rule (21),
    :func:`~piezo_control.controllers.triggers.event_fired`.

    Shortcut: where ``d1² + d2² < low`` (:func:`certainly_below`) the error is below the
    threshold by ~5e-10 relative, far more than the few ulp that rounding the squares and
    ``hypot`` (within one ulp) can move it, so the decision is the same without computing
    the norm (about half of the kernel's time otherwise); elsewhere, and for non-finite or
    overflowing differences, the compiled ``event_fired`` (:data:`rule`) decides.
    """
    d1, d2 = e1_event - e1, e2_event - e2
    if d1 * d1 + d2 * d2 < low:
        return False
    return rule(e1_event, e2_event, e1, e2, threshold)


@_jit
def fast_rule(e1_event, e2_event, e1, e2, threshold):
    """:func:`decide` with its shortcut's bound computed here: ``event_fired`` as the kernel
    runs it inside the compiled :func:`~piezo_control.controllers.smc.etsmc_sample`."""
    return decide(e1_event, e2_event, e1, e2, threshold, certainly_below(threshold))


event = compiled(smc.etsmc_event, law=law, clip_voltage=clip, jump_scalar=jump)
sample = compiled(smc.etsmc_sample, event_fired=fast_rule, surface=sliding, etsmc_event=event)


# The law "implicit" and the rule "weighted" (kernel: the lanes that are not the paper's),
# compiled from their own code.
implicit_switch = compiled(laws.implicit_switch, sat=_jit(laws.sat))
implicit = compiled(smc.implicit_event, surface=sliding, switched_law=switched,
                    clip_voltage=clip, jump_scalar=jump, implicit_switch=implicit_switch)
# The law "super_twisting", compiled from its own code (laws.sign itself: NaN stays NaN).
_law_sign = _jit(laws.sign)
super_twisting = compiled(
    smc.super_twisting_event, surface=sliding, switched_law=switched, clip_voltage=clip,
    jump_scalar=jump, sign=_law_sign,
    super_twisting_integral=_jit(laws.super_twisting_integral),
    super_twisting_term=compiled(laws.super_twisting_term, sign=_law_sign))
weighted_error = compiled(triggers.weighted_event_error, math=_CPYTHON_MATH)
weighted_rule = compiled(triggers.weighted_event_fired, weighted_event_error=weighted_error)


@_jit
def decide_weighted(e1_event, e2_event, e1, e2, omega, theta, low):
    """The scalar engine's decision of the rule ``"weighted"``,
    :func:`~piezo_control.controllers.triggers.weighted_event_fired`, with :func:`decide`'s
    shortcut on ``d1² + (d2/ω)²`` (``low = certainly_below(θ_w)``)."""
    d1, d2 = e1_event - e1, (e2_event - e2) / omega
    if d1 * d1 + d2 * d2 < low:
        return False
    return weighted_rule(e1_event, e2_event, e1, e2, omega, theta)
