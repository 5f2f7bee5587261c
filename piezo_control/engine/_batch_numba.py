"""The batch loop of :mod:`piezo_control.engine.batch` compiled with numba (optional).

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
either: :func:`~piezo_control.smc.smc_law` (14), :func:`~piezo_control.smc.sliding_variable`
(7), :func:`~piezo_control.smc.event_error` and :func:`~piezo_control.smc.trigger_fired`
(21) and the jump map :func:`~piezo_control.hysteresis.jump_scalar` are compiled **from their
own code objects** (:func:`compiled`), with only their leaf helpers swapped for numba-ready
equivalents:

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

The trigger is decided by :func:`decide`: the compiled ``event_error`` wherever the squared
error is not certainly below the threshold (a cheap test that leaves every decision
unchanged, see there). The sampled ETSMC step (:meth:`~piezo_control.smc.ETSMCPolicy.step`:
trigger, law, clip, hold, the model's jump) and the plant's zero-order-hold step
(:func:`~piezo_control.plant.zoh_step`) are re-stated in :func:`_lane` operation for
operation, as the numpy batch engine re-states them. The tests bind every piece to the
Python definitions: the compiled law, trigger, ``hypot`` and jump map against the Python
functions bit for bit on tens of thousands of random inputs (zero crossings, signed zeros,
extremes, non-finite values), and whole lanes against the scalar engine.

Caching: the kernel is compiled once per machine (``cache=True``, a few seconds) and loaded
from numba's cache afterwards. numba's cache does not notice edits to the functions a kernel
calls, so the kernel is built as a closure over a fingerprint of the source files of those
functions: an edit to the law or the jump map changes the fingerprint, hence the cache key.
"""

from __future__ import annotations

import hashlib
import inspect
import math
import sys
import types
from collections import namedtuple

import numba
import numpy as np

from .. import hysteresis, smc
from . import records
from .records import DIVERGED, MAX_EVENTS, NONFINITE, OK, STALLED, stall_message, stop_message

__all__ = ["compiled", "region_flow", "crossing_distance", "cpython_hypot", "sign",
           "jump", "law", "error", "fired", "sliding", "decide", "certainly_below", "LawTuple",
           "run_lanes"]

_jit = numba.njit(error_model="numpy")

#: The law's constants as numba sees them (the fields of :class:`~piezo_control.smc.LawConstants`
#: that :func:`~piezo_control.smc.smc_law` and :func:`~piezo_control.smc.trigger_fired` read).
LawTuple = namedtuple("LawTuple", ["a", "b", "g1", "c1", "Ks", "threshold"])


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


#: ``math`` as the compiled :func:`~piezo_control.smc.event_error` sees it.
_CPYTHON_MATH = types.ModuleType("cpython_math")
_CPYTHON_MATH.hypot = cpython_hypot

# The single definitions, compiled from their own code (module notes).
sliding = _jit(smc.surface)
jump = compiled(hysteresis.jump_scalar, _region_flow=region_flow,
                _crossing_distance=crossing_distance)
law = compiled(smc.law, _sign=sign, surface=sliding)
error = compiled(smc.event_error, math=_CPYTHON_MATH)
fired = compiled(smc.trigger_fired, event_error=error)


@_jit
def certainly_below(threshold):
    """``θ² (1 - 1e-9)``: a squared event error below it is certainly below ``θ`` (21).

    0 (no shortcut) unless ``θ²`` is a normal number far from overflow.
    """
    q = threshold * threshold
    return q * (1.0 - 1e-9) if 1e-290 < q < 1e290 else 0.0


@_jit
def decide(e1_event, e2_event, e1, e2, threshold, low):
    """The scalar engine's decision ``not event_error(...) < threshold`` (rule (21)).

    Shortcut: where ``d1² + d2² < low`` (:func:`certainly_below`) the error is below the
    threshold by ~5e-10 relative, far more than the few ulp that rounding the squares and
    ``hypot`` (within one ulp) can move it, so the decision is the same without computing
    the norm (about half of the kernel's time otherwise); elsewhere, and for non-finite or
    overflowing differences, :func:`~piezo_control.smc.event_error` decides.
    """
    d1, d2 = e1_event - e1, e2_event - e2
    if d1 * d1 + d2 * d2 < low:
        return False
    return not error(e1_event, e2_event, e1, e2) < threshold


def _fingerprint() -> str:
    """Hash of the sources the kernel is compiled from (part of numba's cache key)."""
    h = hashlib.sha256()
    for mod in (hysteresis, smc, records, sys.modules[__name__]):
        with open(inspect.getsourcefile(mod), "rb") as f:
            h.update(f.read())
    h.update(repr(sys.version_info[:2]).encode())
    return h.hexdigest()


def _make_kernel(fingerprint):
    @numba.njit(cache=True, error_model="numpy")
    def kernel(E, F, xd, xd1, xd2, t, max_events, band, i_sse, i_bias, stride, block, full,
               rows, out_i, out_f, e_grid):
        if fingerprint == "":       # never: keeps the fingerprint in the cache key
            return
        for j in range(E.shape[1]):
            _lane(j, E, F, xd, xd1, xd2, t, max_events, band, i_sse, i_bias, stride, block,
                  full, rows, out_i, out_f, e_grid)

    return kernel


#: Columns of the kernel's integer and float outputs, per lane.
_I = ("status", "n_rows", "events", "last")
_O = ("t_end", "y_stop", "max_abs_u", "t_last_event", "s_end", "a_last", "a_next", "sse",
      "bias_sum")
I_STATUS, I_ROWS, I_EVENTS, I_LAST = range(4)
O_TEND, O_YSTOP, O_MAXU, O_TFIRE, O_SEND, O_ALAST, O_ANEXT, O_SSE, O_BIAS = range(9)


@_jit
def _lane(j, E, F, xd, xd1, xd2, t, max_events, band, i_sse, i_bias, stride, block, full,
          rows, out_i, out_f, e_grid):
    """Lane ``j`` over every sample: the scalar engine's step, then the metric accumulators.

    ``E``/``F``: the lane tables, rows in the order of :data:`EVERY` and :data:`FIRED`.
    """
    a0, a1, a2, a3, b0, b1 = E[0, j], E[1, j], E[2, j], E[3, j], E[4, j], E[5, j]
    threshold, y_limit = E[6, j], E[8, j]
    low = certainly_below(threshold)
    k = LawTuple(F[0, j], F[1, j], F[2, j], F[3, j], F[4, j], threshold)
    u_min, u_max, P = F[5, j], F[6, j], F[7, j]
    ap_m, ap, beta_m, beta, gamma_m, gamma = F[8, j], F[9, j], F[10, j], F[11, j], F[12, j], \
        F[13, j]
    n = t.size
    y = v = h = h_model = u = e1_ev = e2_ev = 0.0
    w = 0.0
    started = False
    events = 0
    max_u = 0.0
    t_fire = 0.0
    status = OK
    n_rows = n
    t_end = t[n - 1]
    y_stop = math.nan
    last = -1
    a_last = a_next = math.nan
    pending = False
    sse = -math.inf
    bias = 0.0
    part = 0.0
    e1 = e2 = 0.0
    for i in range(n):
        # ETSMCPolicy.step: the trigger (21), else the law (14) clipped and held, the
        # model's jump; then the stage's exact ZOH step (zoh_step)
        e1, e2 = y - xd[i], v - xd1[i]
        event = not started or decide(e1_ev, e2_ev, e1, e2, threshold, low)
        if event:
            un, s = law(e1, e2, h_model, xd[i], xd1[i], xd2[i], k)
            un = u_min if un < u_min else (u_max if un > u_max else un)
            h_model = jump(h_model, un - u, ap_m, beta_m, gamma_m)
            hp = jump(h, un - u, ap, beta, gamma)
            u, e1_ev, e2_ev, started = un, e1, e2, True
            w = P * u - hp
        else:
            s = sliding(e1, e2, k.c1)
            hp = h
        if full:
            rows[0, i, j], rows[1, i, j], rows[2, i, j] = y, v, h
            rows[3, i, j], rows[4, i, j], rows[5, i, j] = hp, u, s
            rows[6, i, j] = 1.0 if event else 0.0
        y, v = a0 * y + a1 * v + b0 * w, a2 * y + a3 * v + b1 * w
        h = hp
        if event:
            events += 1
            t_fire = t[i]
            au = abs(u)
            if au > max_u:
                max_u = au
        # metric accumulators of x̃1 (as the numpy path's block reduction)
        a = abs(e1)
        if a > band:
            last, a_last, pending = i, a, True
        elif pending:
            a_next, pending = a, False
        if i >= i_sse and a > sse:
            sse = a
        if i >= i_bias:
            part += e1
        if (i + 1) % block == 0 or i == n - 1:
            bias += part
            part = 0.0
        if i % stride == 0:
            e_grid[i // stride, j] = e1
        if not -y_limit < y < y_limit:
            status = NONFINITE if math.isnan(y) or math.isinf(y) else DIVERGED
            t_end = t[i + 1] if i + 1 < n else t[i]
            n_rows, y_stop = i + 1, y
            break
        if event and events >= max_events:
            status, t_end, n_rows = MAX_EVENTS, t[i], i + 1
            break
    out_i[I_STATUS, j], out_i[I_ROWS, j], out_i[I_EVENTS, j], out_i[I_LAST, j] = \
        status, n_rows, events, last
    out_f[O_TEND, j], out_f[O_YSTOP, j], out_f[O_MAXU, j] = t_end, y_stop, max_u
    out_f[O_TFIRE, j], out_f[O_SEND, j] = t_fire, sliding(e1, e2, k.c1)
    out_f[O_ALAST, j], out_f[O_ANEXT, j], out_f[O_SSE, j] = a_last, a_next, sse
    out_f[O_BIAS, j] = bias


_KERNEL = None

#: ``rows`` planes of the kernel, in order (fields of a full record).
ROW_FIELDS = ("y", "v", "h", "hp", "u", "aux", "event")


def kernel():
    """The compiled kernel (built, or loaded from numba's cache, on first use)."""
    global _KERNEL
    if _KERNEL is None:
        _KERNEL = _make_kernel(_fingerprint())
    return _KERNEL


#: The rows of the lane tables in the order :func:`_lane` reads them.
EVERY = ("a0", "a1", "a2", "a3", "b0", "b1", "threshold", "guard", "y_limit")
FIRED = ("a", "b", "g1", "c1", "Ks", "u_min", "u_max", "P", "ap_m", "ap", "beta_m", "beta",
         "gamma_m", "gamma")


def run_lanes(out, lanes, tables, xd, xd1, xd2, t, *, max_events, band, i_sse, i_bias,
              stride, block, rows, progress=False):
    """Fill the :class:`~piezo_control.engine.batch.BatchRun` ``out`` with the kernel.

    ``tables`` maps the names of :data:`EVERY` and :data:`FIRED` to one value per lane
    (the rows of :meth:`~piezo_control.engine.batch.Lane.constants`); ``xd, xd1, xd2, t`` are
    float arrays, ``rows`` the full record's dict of ``(n, lanes)`` arrays or None. The
    liveness rule (:func:`~piezo_control.engine.records.stall_message`) and the messages are
    applied here.
    """
    E = np.array([tables[name] for name in EVERY], dtype=float)
    F = np.array([tables[name] for name in FIRED], dtype=float)
    nl, n = E.shape[1], t.size
    full = rows is not None
    out_i = np.zeros((len(_I), nl), dtype=np.int64)
    out_f = np.zeros((len(_O), nl))
    run = kernel()
    chunk = max(1, -(-nl // 10)) if progress else nl
    for j0 in range(0, nl, chunk):
        sl = slice(j0, min(nl, j0 + chunk))
        m = sl.stop - j0
        oi, of = np.zeros((len(_I), m), dtype=np.int64), np.zeros((len(_O), m))
        eg = np.full((out.e_grid.shape[0], m), np.nan)
        pl = np.full((len(ROW_FIELDS), n, m) if full else (len(ROW_FIELDS), 1, 1), np.nan)
        run(np.ascontiguousarray(E[:, sl]), np.ascontiguousarray(F[:, sl]), xd, xd1, xd2, t,
            max_events, band, i_sse, i_bias, stride, block, full, pl, oi, of, eg)
        out_i[:, sl], out_f[:, sl], out.e_grid[:, sl] = oi, of, eg
        if full:
            for p, name in enumerate(ROW_FIELDS):
                rows[name][:, sl] = pl[p]
        if progress:
            print(f"  batch of {nl} lanes (numba): {sl.stop}/{nl} lanes", file=sys.stderr,
                  flush=True)
    out.status[:] = out_i[I_STATUS]
    out.n_rows[:] = out_i[I_ROWS]
    out.events[:] = out_i[I_EVENTS]
    out.t_end[:] = out_f[O_TEND]
    out.max_abs_u[:] = out_f[O_MAXU]
    out.settle["last"][:] = out_i[I_LAST]
    out.settle["a_last"][:] = out_f[O_ALAST]
    out.settle["a_next"][:] = out_f[O_ANEXT]
    out.sse = out_f[O_SSE].copy()
    out.bias_sum = out_f[O_BIAS].copy()
    reached = out.status == OK
    out.bias_count = n - i_bias if reached.any() else 0
    T = float(t[-1])
    for j in range(nl):
        st = int(out.status[j])
        if st in (NONFINITE, DIVERGED):
            out.message[j] = stop_message(st, float(out.t_end[j]), float(out_f[O_YSTOP, j]),
                                          float(E[8, j]))
        elif st == MAX_EVENTS:
            out.message[j] = f"max_events = {max_events} reached at t = {out.t_end[j]:.9g} s"
        else:       # liveness of a lane that reached the horizon, as simulate()
            ctrl = lanes[j].controller
            msg = stall_message(float(out_f[O_TFIRE, j]), T, float(out_f[O_SEND, j]),
                                ctrl.mu / ctrl.L)
            if msg is not None:
                out.status[j], out.message[j] = STALLED, msg
    return out
