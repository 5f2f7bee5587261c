"""Named warnings for fits that cannot be trusted, each with what to do.

:func:`diagnose` looks at an :class:`~piezo_control.identification.IdentificationResult` and
returns one sentence per problem. A sentence starting with :data:`DEGENERATE` marks a
*degenerate* fit (:attr:`IdentificationResult.degenerate`): a model parameter at a search
bound, no hysteresis identified, a fit no better than the straight line ``y = a u + b``, a
validation error far above the training error, or a parameter that is not identifiable at
all. A weakly identified direction (the information matrix is near-singular along it) is
named too, but is not degenerate: it is an honest uncertainty, which the covariance carries.
"""

from __future__ import annotations

import math

import numpy as np

from .model import MODEL_NAMES

__all__ = ["diagnose", "DEGENERATE", "WEAK_REL", "VALIDATION_RATIO", "LINE_RATIO",
           "ALPHA_MIN", "LOOP_MIN"]

#: Prefix of the warnings that make a fit degenerate.
DEGENERATE = "degenerate fit: "
#: A direction (in relative units) whose standard error exceeds this is weakly identified.
WEAK_REL = 0.5
#: Smallest eigenvalue of the correlation matrix below which it is counted near-singular.
_CORR_EIG = 1e-6
#: A validation RMSE above this multiple of the training RMSE is flagged.
VALIDATION_RATIO = 2.0
#: A fit whose RMSE exceeds this share of the straight line's is no better than it.
LINE_RATIO = 0.95
#: ``alpha`` below this, or a loop half-width below :data:`LOOP_MIN` of the displacement
#: range, is no hysteresis.
ALPHA_MIN = 1e-3
LOOP_MIN = 0.01

_REMEDY_BOUND = {
    "M": {"low": "the natural frequency sqrt(K/M) reached the top of its range (the "
                 "Nyquist frequency of the fitted samples, or 10 kHz): the record does not "
                 "resolve the resonance; fit with less decimation (--decimate 1), fix M and "
                 "B from a step response, or widen the bound of M (--bound M=LOW:HIGH)",
          "high": "the natural frequency reached 1 Hz, the bottom of its range; widen the "
                  "bound of M (--bound M=LOW:HIGH) or fix M and B"},
    "B": {"low": "no damping identified; widen the bound of B or fix M and B",
          "high": "widen the bound of B (--bound B=LOW:HIGH) or fix M and B"},
    "alpha": {"low": "no hysteresis identified; start from the loop estimate (method "
                     "'auto'), or check that the record shows a loop",
              "high": "widen the bound of alpha (--bound alpha=LOW:HIGH)"},
}


def _bound_side(res, name):
    lo, hi = res.bounds[name]
    v = res.values[name]
    return "low" if abs(v - lo) <= abs(hi - v) else "high"


def _at_bounds(res):
    out = []
    for n in res.at_bounds:
        side = _bound_side(res, n)
        lo, hi = res.bounds[n]
        what = (_REMEDY_BOUND.get(n, {}).get(side) or
                f"widen the bound of {n} (--bound {n}=LOW:HIGH)")
        where = f"{'lower' if side == 'low' else 'upper'} bound {lo if side == 'low' else hi:.4g}"
        msg = f"{n} = {res.values[n]:.4g} is at its {where}: {what}"
        out.append((DEGENERATE if n in MODEL_NAMES else "") + msg)
    return out


def _no_hysteresis(res, y_fit, u_fit):
    """The loop of the fitted model: ``h`` on the fitted voltage beyond its best line in
    ``u`` (a hysteresis that grows linearly with ``u``, e.g. ``beta + gamma <= 0``, is no
    loop either: it only changes the slope)."""
    from .model import SampledModel

    p = res.params
    with np.errstate(all="ignore"):
        h = SampledModel(u_fit, 1.0).hysteresis(np.array([p.alpha * p.P]), np.array([p.beta]),
                                                np.array([p.gamma]), np.array([res.h0]))[0]
        a, b = _line(u_fit, h) if np.all(np.isfinite(h)) else (0.0, 0.0)
        half = float(np.max(np.abs(h - (a * u_fit + b))))
    Y = float(np.ptp(y_fit))
    if not math.isfinite(half):
        return []
    if p.alpha < ALPHA_MIN or half < LOOP_MIN * Y:
        return [f"{DEGENERATE}no hysteresis identified (alpha = {p.alpha:.3g}, beta + gamma = "
                f"{p.beta + p.gamma:.3g}: the model's h departs from a line in u by at most "
                f"{half:.3g} µm, {100 * half / Y:.2g} % of the displacement range): the model "
                "is a linear one; start from the loop estimate (method 'auto'), check the "
                "record shows a loop (record several amplitudes), or widen the bounds of "
                "alpha, beta and gamma"]
    return []


def _line(u, y):
    """Least-squares line ``y ≈ a u + b`` (``a = 0`` for a constant ``u``)."""
    uc = u - u.mean()
    den = float(np.dot(uc, uc))
    a = float(np.dot(uc, y - y.mean()) / den) if den > 0 else 0.0
    return a, float(y.mean() - a * u.mean())


def _versus_line(res, u_fit, y_fit, uw, yw, window):
    out = []
    a, b = _line(u_fit, y_fit)
    line = math.sqrt(float(np.mean((y_fit - (a * u_fit + b)) ** 2)))
    if not res.rmse < LINE_RATIO * line:
        out.append(f"{DEGENERATE}the fit (rmse {res.rmse:.4g} µm) is no better than the "
                   f"straight line y = {a:.4g} u + {b:.4g} (rmse {line:.4g} µm): the "
                   "hysteresis model explains nothing more; check the bounds (widen those "
                   "reported at a bound), start from the loop estimate (method 'auto'), or "
                   "record several amplitudes")
    v = res.validation
    if window is not None and v and v.get("rmse") is not None and window.any():
        r = yw[window] - (a * uw[window] + b)
        lval = math.sqrt(float(np.mean(r * r)))
        if not v["rmse"] < lval:
            out.append(f"{DEGENERATE}on the validation window the model (rmse "
                       f"{v['rmse']:.4g} µm) predicts no better than the straight line "
                       f"(rmse {lval:.4g} µm); record several amplitudes or a longer record")
    return out


def _validation(res):
    v = res.validation
    if not v or v.get("rmse") is None or not math.isfinite(v["rmse"]):
        return []
    if v["rmse"] > VALIDATION_RATIO * res.rmse:
        return [f"{DEGENERATE}the validation rmse {v['rmse']:.4g} µm is "
                f"{v['rmse'] / res.rmse:.3g} times the training rmse {res.rmse:.4g} µm: the "
                "model does not predict samples it was not fitted to (over-fitted, or the "
                "stage changed); fit a longer record that covers the amplitudes of the "
                "validation window, or check the window"]
    return []


def _remedy_direction(names):
    out = []
    if set(names) & {"P", "alpha", "beta", "gamma", "h0"}:
        out.append("record several amplitudes (minor loops) so that the slope and the "
                   "hysteresis separate")
    if "h0" in names:
        out.append("or start the record at rest and hold h0 = 0 (h0=False / --no-h0)")
    if set(names) & {"M", "B"}:
        out.append("excite the mechanics (steps, or a sweep up to the resonance) or fix "
                   "M and B")
    if "offset" in names:
        out.append("record the sensor at rest (u = 0) to fix the offset")
    return "; ".join(out)


def _scale(res, name):
    """The size of ``name`` a relative error refers to (``beta`` and ``gamma`` together:
    the loop's saturation depends on their sum, one of them may be about 0)."""
    if name in ("beta", "gamma"):
        return abs(res.values["beta"]) + abs(res.values["gamma"])
    return res._scale(name)


def _directions(res):
    out = []
    singular = list(res.uncertainty.get("singular") or ())
    if singular:
        degenerate = any(n in MODEL_NAMES for n in singular)
        out.append(f"{DEGENERATE if degenerate else ''}singular Jacobian: not identifiable "
                   f"from this record: {', '.join(singular)} (the information matrix is "
                   f"singular along them); fix them, or "
                   f"{_remedy_direction(singular) or 'give a richer record'}")
    names = [n for n in res.free if n not in singular and math.isfinite(res.stderr[n])]
    if len(names) < 2:
        return out
    idx = [res.free.index(n) for n in names]
    cov = np.asarray(res.covar, dtype=float)[np.ix_(idx, idx)]
    if not np.all(np.isfinite(cov)):
        return out
    scale = np.array([_scale(res, n) for n in names])
    scale = np.where(scale > 0, scale, 1.0)
    rel = cov / np.outer(scale, scale)
    if not np.all(np.isfinite(rel)):
        return out
    lam, vec = np.linalg.eigh(0.5 * (rel + rel.T))
    sd = np.sqrt(np.clip(lam, 0.0, None))
    se = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    corr = cov / np.outer(se, se)
    cmin = float(np.linalg.eigvalsh(0.5 * (corr + corr.T))[0])
    if sd[-1] > WEAK_REL or cmin < _CORR_EIG:
        v = vec[:, -1] if sd[-1] > WEAK_REL else vec[:, int(np.argmin(
            np.linalg.eigvalsh(0.5 * (corr + corr.T))))]
        v = v * np.sign(v[np.argmax(np.abs(v))])
        big = [i for i in np.argsort(-np.abs(v)) if abs(v[i]) >= 0.25]
        comb = ", ".join(f"{names[i]} {v[i]:+.2f}" for i in big)
        out.append(f"weakly identified direction: ({comb}) in relative units is determined "
                   f"only to +/- {100 * sd[-1]:.3g} % (near-singular information matrix, "
                   f"smallest correlation eigenvalue {cmin:.2g}): the record does not "
                   f"separate {', '.join(names[i] for i in big)}; "
                   f"{_remedy_direction([names[i] for i in big])}")
    return out


def diagnose(res, u_fit, y_fit, uw, yw, *, window=None, rest_notes=()):
    """The named warnings of a fit (see the module's docstring), most serious first.

    Parameters
    ----------
    res : IdentificationResult
        The fit (its ``validation`` set).
    u_fit, y_fit : ndarray
        The fitted samples.
    uw, yw : ndarray
        The record the validation window ``window`` (a mask over it) refers to.
    rest_notes : list of str
        The messages of :func:`~piezo_control.identification.rest_check` on the record.
    """
    if res.status == "failed":
        return []
    with np.errstate(all="ignore"):
        out = _diagnose(res, u_fit, y_fit, uw, yw, window)
    if "h0" not in res.free and rest_notes:
        out.append(f"h0 is held at {res.values['h0']:.4g} but the record does not start at "
                   "rest: its hysteresis state is unknown; free h0 (drop h0=False / --no-h0)")
    # degenerate ones first
    return sorted(out, key=lambda w: not w.startswith(DEGENERATE))


def _diagnose(res, u_fit, y_fit, uw, yw, window):
    return (_no_hysteresis(res, y_fit, u_fit) + _versus_line(res, u_fit, y_fit, uw, yw, window)
            + _at_bounds(res) + _validation(res) + _directions(res))
