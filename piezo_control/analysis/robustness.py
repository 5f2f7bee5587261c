"""Robustness of the SMC/ETSMC law (8)/(14) to model error, and a liveness check.

The law (8) cancels the stage's stiffness, damping and hysteresis *through the model*;
when stage ``p`` and model ``m`` differ, a residual is left in the sliding dynamics. This
module derives it exactly (:func:`sliding_residual`, :func:`residual_terms`), bounds it over
a reference's operating range, finds per parameter the largest model error for which the
bound proves the sliding condition (:func:`robustness_margin`), checks the margins by
simulation (:func:`classify_run`, :func:`simulated_margin`, :func:`confirm_margin`) and
provides two items of :func:`~piezo_control.analysis.theorems.check_etsmc`
(:func:`check_model_error`, :func:`check_liveness`).

The residual
------------
With ``a = K/M``, ``b = B/M``, ``g1 = K P / M`` (4), subscripts ``p`` (stage) and ``m``
(model), and ``r = g1p / g1m``: the law (8) is ``g1m u = am (y + h_m) + bm ẏ + ẍd - c1 x̃2
- Ks sign(s)``, the stage (1) ``ÿ = ap (Pp u - h_p - y) - bp ẏ``, and (7) differentiated
``ṡ = c1 x̃2 + ÿ - ẍd``. Substituting, ``ṡ = -r Ks sign(s) + Δ`` with

``Δ = (r am - ap) y + (r bm - bp) ẏ + (r am h_m - ap h_p) + (r - 1) ẍd - (r - 1) c1 x̃2``

(terms ``stiffness``, ``damping``, ``hysteresis``, ``reference``, ``error``); ``Δ = 0`` for
an exact model. The switching term is scaled by ``r`` too: ``s ṡ < 0`` holds exactly when
``Δ sign(s) < r Ks``, and ``sup |Δ| < r Ks`` is sufficient. One parameter in error:

* ``P``: the two hysteresis states, driven by the same voltage from rest, are proportional
  (``h`` scales with ``αP``: divide (2) by ``αP``), so the hysteresis term vanishes and
  ``Δ = (r - 1)(ap y + bp ẏ + ẍd - c1 x̃2)``: a stiffness left over by the cancellation,
  negative for ``r > 1`` (divergence) and positive for ``r < 1`` (stall at
  ``|y| ≈ r Ks / (|r - 1| ap)``);
* ``K``: ``r am = ap``, only ``(r - 1)(bp ẏ + ẍd - c1 x̃2)`` is left; ``M``: only
  ``(r - 1)(ẍd - c1 x̃2)``; ``α, β, γ``: ``r = 1``, only ``ap (h_m - h_p)``.

The operating range and the bound
---------------------------------
``Δ`` is bounded over a grid of ``[0, T]`` (``T`` the horizon; one period ``2π/ω`` for a
:class:`~piezo_control.Sine`) with the error anywhere in a box ``|x̃1| <= E1``,
``|x̃2| <= E2`` (default the band of Theorem 2, ``E1 = μ/(L c1)``, ``E2 = 2μ/L`` (20)).
``Δ`` is affine in ``(x̃1, x̃2)`` (``y = xd + x̃1``, ``ẏ = ẋd + x̃2``), so over the box

``sup |Δ| = max_t |Δ(t, 0, 0)| + |r am - ap| E1 + |r bm - bp - (r - 1) c1| E2``

exactly. The hysteresis states are evaluated along the *operating voltage path*, the voltage
that makes the stage follow the reference exactly, ``Pp u - h_p(u) = xd + (Bp ẋd + Mp
ẍd)/Kp`` (1), from rest, found with the exact inverse
:func:`~piezo_control.controllers.baselines.invert_hysteresis`; ``h_p`` and ``h_m`` are the
stage's and the model's loops along it (:func:`~piezo_control.bouc_wen_path`). This is exact
for ``P, K, M, B`` (the hysteresis term is zero whatever the path) and an approximation for
``α, β, γ`` (the voltage's excursions around the path are not included).

Convention: **model value = stage value × (1 + δ)**, one parameter at a time (the others
as in ``model``, default the stage's); the ``+`` margin is the largest ``δ > 0``, the
``-`` margin the largest ``|δ|``, ``δ < 0``. Each is found by a monotone bisection: the
ratio ``sup |Δ| / (r Ks)`` is scanned on a geometric grid of ``δ`` up to ``max_error``, and
the first crossing of 1 is bisected to 1e-6 relative (the ratio is ``|δ|`` times a constant
for ``P``, monotone in ``|δ|`` for ``K, M, B``; the grid guards ``α, β, γ``).

What the bound means
--------------------
It is *sufficient* for the continuous law (8), not necessary. For the paper's design (Table 1, ``c1
= 0.5, Ks = 8, σ = μ = 0.1, L = 10``) the margin in ``P`` is 0.0786 % on ``Step(1)`` and on
``Sine(1, 1)`` (stiffness term). Simulated breaking points (:func:`simulated_margin`, ``dt = 0.1
ms``, 20 s for the step, one period for the sine, to 1 %, sides −/+): the law (8) at every sample
(PeriodicSMC) 0.081/0.089 % (step) and 0.083/0.088 % (sine), so the bound is conservative by 3–13 %;
the ETSMC (14) 0.084/0.079 % (step) but 0.050/0.069 % (sine). The ETSMC holds the voltage between
events and its hold drift (:func:`~piezo_control.analysis.theorems.hold_drift`) adds to ``Δ``: on
the sine it breaks *inside* the margin of (8), which for the ETSMC is an estimate, not a guarantee.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._validate import choice, integer, positive, real
from ..controllers.baselines import PeriodicSMC, invert_hysteresis
from ..model.hysteresis import bouc_wen_path
from ..model.params import ETSMC, PZS001, BoucWenParams, as_controller, as_params
from ..model.reference import Reference, Sine, as_reference
from ._report import Check

__all__ = [
    "PARAMETERS",
    "RESIDUAL_TERMS",
    "residual_terms",
    "sliding_residual",
    "OperatingRange",
    "operating_range",
    "RobustnessMargin",
    "robustness_margin",
    "classify_run",
    "simulated_margin",
    "confirm_margin",
    "check_model_error",
    "check_liveness",
]

#: The plant parameters a margin can be computed for.
PARAMETERS = ("P", "alpha", "beta", "gamma", "M", "B", "K")

#: Names of the terms of the residual, in the order of :func:`residual_terms`.
RESIDUAL_TERMS = ("stiffness", "damping", "hysteresis", "reference", "error")

_PAPER = ETSMC()


# -- the residual (one equation, one place) ------------------------------------------------
def _coefficients(stage: BoucWenParams, model: BoucWenParams):
    """``r, ap, am, r am - ap, r bm - bp`` of the residual."""
    r = stage.g1 / model.g1
    ap, am = stage.K / stage.M, model.K / model.M
    return r, ap, am, r * am - ap, r * model.B / model.M - stage.B / stage.M


def residual_terms(y, ydot, h_stage, h_model, xd_dot, xd_ddot, *,
                   stage: BoucWenParams = PZS001, model: BoucWenParams = PZS001,
                   controller: ETSMC = _PAPER) -> dict:
    """The terms of the residual ``Δ = ṡ + r Ks sign(s)`` of the law (8) on a mismatched stage.

    Parameters
    ----------
    y, ydot : float or array_like
        Stage position and velocity.
    h_stage, h_model : float or array_like
        The stage's and the model's hysteresis states.
    xd_dot, xd_ddot : float or array_like
        Reference velocity and acceleration (``x̃2 = ẏ - ẋd``).
    stage, model : BoucWenParams, optional
        The stage and the model the law (8) is built on.
    controller : ETSMC, optional
        ``c1`` is used.

    Returns
    -------
    dict
        ``stiffness = (r am - ap) y``, ``damping = (r bm - bp) ẏ``,
        ``hysteresis = r am h_m - ap h_p``, ``reference = (r - 1) ẍd``,
        ``error = -(r - 1) c1 x̃2``, their sum ``total`` and the gain ratio
        ``r = g1p/g1m`` (a float).

    Notes
    -----
    (1), (4), (7) and (8) combined (module notes): ``ṡ = -r Ks sign(s) + Δ``.

    Examples
    --------
    >>> from piezo_control import PZS001
    >>> from piezo_control.analysis.robustness import residual_terms
    >>> t = residual_terms(1.0, 0.0, 0.0, 0.0, 0.0, 0.0, model=PZS001.replace(P=PZS001.P * 1.01))
    >>> round(t["total"], 3), round(t["r"], 6)     # ≈ -1 % of K/M ≈ 9980 at y = 1 µm
    (-98.808, 0.990099)
    """
    p = as_params(stage, "stage")
    m = as_params(model, "model")
    c = as_controller(controller)
    r, ap, am, k_y, k_v = _coefficients(p, m)
    y, ydot, hp, hm, v, acc = (np.asarray(x, dtype=float)
                               for x in (y, ydot, h_stage, h_model, xd_dot, xd_ddot))
    out = {"stiffness": k_y * y, "damping": k_v * ydot, "hysteresis": r * am * hm - ap * hp,
           "reference": (r - 1.0) * acc, "error": -(r - 1.0) * c.c1 * (ydot - v)}
    out["total"] = sum(out[k] for k in RESIDUAL_TERMS)
    scalar = all(np.ndim(x) == 0 for x in (y, ydot, hp, hm, v, acc))
    out = {k: float(x) if scalar else x for k, x in out.items()}
    out["r"] = r
    return out


def sliding_residual(y, ydot, h_stage, h_model, xd_dot, xd_ddot, *,
                     stage: BoucWenParams = PZS001, model: BoucWenParams = PZS001,
                     controller: ETSMC = _PAPER):
    """The residual ``Δ`` of the sliding dynamics ``ṡ = -r Ks sign(s) + Δ`` (module notes).

    The sum of :func:`residual_terms`; same parameters. Zero when ``model == stage``.

    Examples
    --------
    >>> from piezo_control.analysis.robustness import sliding_residual
    >>> sliding_residual(1.0, 0.3, 0.05, 0.05, 0.2, -1.0)   # exact model
    0.0
    """
    return residual_terms(y, ydot, h_stage, h_model, xd_dot, xd_ddot, stage=stage,
                          model=model, controller=controller)["total"]


# -- the operating range -------------------------------------------------------------------
@dataclass(frozen=True)
class OperatingRange:
    """The reference on a grid, the operating voltage path and the error box.

    Attributes
    ----------
    t, xd, xd_dot, xd_ddot : ndarray
        The grid over ``[0, T]`` (``T``, s) and the reference on it.
    u, h_stage : ndarray
        The operating voltage path (module notes), from rest, and the stage's ``h`` on it.
    e1, e2 : float
        The error box ``|x̃1| <= e1``, ``|x̃2| <= e2``.
    """

    t: np.ndarray
    xd: np.ndarray
    xd_dot: np.ndarray
    xd_ddot: np.ndarray
    u: np.ndarray
    h_stage: np.ndarray
    e1: float
    e2: float
    T: float


def _default_horizon(reference):
    return 2.0 * math.pi / reference.omega if isinstance(reference, Sine) else 2.0


def _error_box(controller, error_bound):
    if error_bound is None:
        band = controller.mu / controller.L   # the band μ/L of (20)
        return band / controller.c1, 2.0 * band
    if isinstance(error_bound, (str, bytes)) or np.ndim(error_bound) != 1 \
            or len(error_bound) != 2:
        raise ValueError(f"`error_bound` must be a pair (E1, E2) of bounds on |x̃1| and "
                         f"|x̃2|, got {error_bound!r}")
    return tuple(real(f"`error_bound[{i}]`", v, nonneg=True) for i, v in enumerate(error_bound))


def operating_range(params: BoucWenParams = PZS001, controller: ETSMC = _PAPER,
                    reference: Reference | None = None, *, T=None, error_bound=None,
                    n_points=2001) -> OperatingRange:
    """The reference's operating range over which :func:`robustness_margin` bounds ``Δ``.

    Parameters
    ----------
    params : BoucWenParams, optional
        The stage.
    controller : ETSMC, optional
        Gives the default error box (the band of (20)).
    reference : Reference, optional
        Default ``Step(1.0)``.
    T : float, optional
        Horizon, s; default one period ``2π/ω`` for a :class:`~piezo_control.Sine`, else 2 s.
    error_bound : (float, float), optional
        ``(E1, E2)``, bounds on ``|x̃1|`` (µm) and ``|x̃2|`` (µm/s); default
        ``(μ/(L c1), 2μ/L)``.
    n_points : int, optional
        Grid points over ``[0, T]`` (2 to 10**6).

    Returns
    -------
    OperatingRange

    Raises
    ------
    TypeError, ValueError
        For bad arguments, or a stage whose hysteresis cannot be inverted (``k_max >= P``).
    """
    from ..model.reference import Step

    p = as_params(params)
    c = as_controller(controller)
    reference = Step(1.0) if reference is None else as_reference(reference)
    T = _default_horizon(reference) if T is None else positive("T", T)
    n = integer("n_points", n_points, minimum=2, maximum=10**6)
    e1, e2 = _error_box(c, error_bound)
    t = np.linspace(0.0, T, n)
    xd, v, acc, _ = reference.derivatives(t)
    w = xd + (p.B * v + p.M * acc) / p.K        # (1) with y = xd: P u - h = w
    u = np.empty(n)
    u_prev = h_prev = 0.0                        # from rest
    for i, wi in enumerate(w.tolist()):
        u[i] = u_prev = invert_hysteresis(wi, h_prev, u_prev, p)
        h_prev = p.P * u_prev - wi
    h = bouc_wen_path(np.concatenate(([0.0], u)), 0.0, p)[1:]   # exact loop along the path
    return OperatingRange(t=t, xd=xd, xd_dot=v, xd_ddot=acc, u=u, h_stage=h, e1=e1, e2=e2,
                          T=T)


def _model_hysteresis(rng: OperatingRange, model: BoucWenParams):
    return bouc_wen_path(np.concatenate(([0.0], rng.u)), 0.0, model)[1:]


def _sup(rng: OperatingRange, stage, model, c, h_model):
    """``(sup|Δ| / (r Ks), sup|Δ|, r, {term: sup|term|})`` over the operating range."""
    r, ap, am, k_y, k_v = _coefficients(stage, model)
    terms = residual_terms(rng.xd, rng.xd_dot, rng.h_stage, h_model, rng.xd_dot, rng.xd_ddot,
                           stage=stage, model=model, controller=c)
    k_e2 = k_v - (r - 1.0) * c.c1
    total = float(np.max(np.abs(terms["total"]))) + abs(k_y) * rng.e1 + abs(k_e2) * rng.e2
    sups = {"stiffness": float(np.max(np.abs(k_y) * (np.abs(rng.xd) + rng.e1))),
            "damping": float(np.max(np.abs(k_v) * (np.abs(rng.xd_dot) + rng.e2))),
            "hysteresis": float(np.max(np.abs(terms["hysteresis"]))),
            "reference": float(np.max(np.abs(terms["reference"]))),
            "error": abs(r - 1.0) * c.c1 * rng.e2}
    return total / (r * c.Ks), total, r, sups


def _dominant(sups):
    name = max(sups, key=sups.get)
    return name if sups[name] > 0 else "none"


# -- the margin ----------------------------------------------------------------------------
@dataclass(frozen=True)
class RobustnessMargin:
    """Result of :func:`robustness_margin`.

    Attributes
    ----------
    margins : dict
        ``{parameter: (minus, plus)}``: the largest ``|δ|`` on each side for which the
        sliding condition is proven (model value = stage value × (1 + δ)); ``max_error``
        when no violation was found up to it (see :attr:`capped`).
    capped : dict
        ``{parameter: (minus, plus)}``: True where the margin is only ``>= max_error``.
    dominant : dict
        ``{parameter: (minus, plus)}``: the residual term with the largest supremum at
        the margin.
    per_percent : dict
        ``{parameter: (sup|Δ|, dominant term)}`` with the model 1 % above the stage.
    nominal_residual, nominal_terms, nominal_dominant, nominal_ratio
        For the given ``model`` (0 and ``"none"`` when it is the stage): ``sup |Δ|`` over
        the operating range, each term's supremum, the largest term, ``sup|Δ| / (r Ks)``.
    params, model, controller, reference, T, error_bound, max_error
        The inputs.
    """

    margins: dict
    capped: dict
    dominant: dict
    per_percent: dict
    nominal_residual: float
    nominal_terms: dict
    nominal_dominant: str
    nominal_ratio: float
    params: BoucWenParams
    model: BoucWenParams
    controller: ETSMC
    reference: Reference
    T: float
    error_bound: tuple
    max_error: float

    def margin(self, parameter) -> float:
        """The smaller of the two sides' margins for ``parameter``."""
        if parameter not in self.margins:
            raise KeyError(f"no margin for {parameter!r}; computed: {list(self.margins)}")
        return min(self.margins[parameter])

    @property
    def smallest(self):
        """``(parameter, margin)`` with the smallest margin."""
        name = min(self.margins, key=self.margin)
        return name, self.margin(name)

    def as_dict(self) -> dict:
        """JSON-ready ``dict`` of the result."""
        return {
            "convention": "model value = stage value * (1 + delta)",
            "margins": {k: {"minus": lo, "plus": hi, "minus_capped": self.capped[k][0],
                            "plus_capped": self.capped[k][1], "dominant_minus":
                            self.dominant[k][0], "dominant_plus": self.dominant[k][1],
                            "residual_per_percent": self.per_percent[k][0],
                            "dominant_per_percent": self.per_percent[k][1]}
                        for k, (lo, hi) in self.margins.items()},
            "nominal_residual": self.nominal_residual, "nominal_terms": dict(self.nominal_terms),
            "nominal_dominant": self.nominal_dominant, "nominal_ratio": self.nominal_ratio,
            "params": self.params.as_dict(), "model": self.model.as_dict(),
            "controller": self.controller.as_dict(), "reference": repr(self.reference),
            "T": self.T, "error_bound": list(self.error_bound), "max_error": self.max_error}

    def __str__(self):
        head = (f"{'parameter':<10}{'margin -':>14}{'margin +':>14}  {'dominant (-/+)':<24}"
                f"{'sup|Δ| at +1 %':>16}")
        lines = [f"Robustness to model error (model = stage × (1 + δ)): {self.reference!r}, "
                 f"T = {self.T:.4g} s, |x̃1| <= {self.error_bound[0]:.3g}, "
                 f"|x̃2| <= {self.error_bound[1]:.3g}; condition sup|Δ| < r Ks, "
                 f"Ks = {self.controller.Ks:g}", head, "-" * len(head)]
        for k, (lo, hi) in self.margins.items():
            dm, dp = self.dominant[k]
            cm, cp = self.capped[k]
            lines.append(f"{k:<10}{_pct(lo, cm, 4):>14}{_pct(hi, cp, 4):>14}  {dm + ' / ' + dp:<24}"
                         f"{self.per_percent[k][0]:>16.4g}")
        lines.append(f"given model: sup|Δ| = {self.nominal_residual:.4g} "
                     f"({self.nominal_ratio:.3g} × r Ks), dominant term: "
                     f"{self.nominal_dominant}")
        return "\n".join(lines)


def _pct(x, capped, digits=3):
    return (">=" if capped else "") + f"{100 * x:.{digits}g} %"


def _perturbed(model, stage, name, delta):
    return model.replace(**{name: getattr(stage, name) * (1.0 + delta)})


class _Evaluator:
    """``ratio(δ)`` for one parameter, with the model's loop recomputed only when needed."""

    def __init__(self, rng, stage, model, c, name):
        self.rng, self.stage, self.model, self.c, self.name = rng, stage, model, c, name
        base = model.replace(**{name: getattr(stage, name)})
        self.h_base = _model_hysteresis(rng, base)
        self.ap_base = base.alpha * base.P

    def __call__(self, delta):
        m = _perturbed(self.model, self.stage, self.name, delta)
        if self.name in ("beta", "gamma") or self.ap_base == 0.0:
            hm = _model_hysteresis(self.rng, m)
        else:                              # h scales with αP along a fixed path
            hm = self.h_base * (m.alpha * m.P / self.ap_base)
        return _sup(self.rng, self.stage, m, self.c, hm)


def _side_margin(ratio, cap, n_grid=40, rtol=1e-6):
    """Largest ``δ`` in ``[0, cap]`` before ``ratio(δ) >= 1`` first happens (scan + bisect)."""
    if ratio(0.0)[0] >= 1.0:
        return 0.0, False
    lo = 0.0
    for d in np.geomspace(1e-7 * cap, cap, n_grid).tolist():
        if ratio(d)[0] >= 1.0:
            hi = d
            break
        lo = d
    else:
        return cap, True
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if ratio(mid)[0] >= 1.0:
            hi = mid
        else:
            lo = mid
    return lo, False


def robustness_margin(params: BoucWenParams = PZS001, controller: ETSMC = _PAPER,
                      reference: Reference | None = None, *, parameters=PARAMETERS,
                      model: BoucWenParams | None = None, T=None, error_bound=None,
                      max_error=1.0, n_points=2001) -> RobustnessMargin:
    """Largest model error, per plant parameter, for which the sliding condition is proven.

    For each parameter and each sign, the largest ``δ`` such that, with the model's value
    ``stage value × (1 + δ)`` (the other model parameters as in ``model``), the residual
    bound ``sup |Δ|`` over the operating range stays below ``r Ks`` (module notes).

    Parameters
    ----------
    params : BoucWenParams, optional
        The stage (default Table 1).
    controller : ETSMC, optional
        Design (default: the paper's).
    reference : Reference, optional
        Default ``Step(1.0)``.
    parameters : sequence of str, optional
        Which of :data:`PARAMETERS` to compute margins for (default all seven).
    model : BoucWenParams, optional
        The model (default: the stage itself). Its residual over the operating range is
        reported as ``nominal_residual``.
    T : float, optional
        Horizon of the operating range, s (default: one period of a
        :class:`~piezo_control.Sine`, else 2 s).
    error_bound : (float, float), optional
        Bounds ``(E1, E2)`` on ``|x̃1|``, ``|x̃2|`` on the sliding-relevant set; default the
        band of (20), ``(μ/(L c1), 2μ/L)``.
    max_error : float, optional
        Largest ``|δ|`` searched (default 1 = 100 %); a margin that reaches it is reported
        as ``>= max_error``. On the ``-`` side ``M``, ``K`` and ``P`` stay positive.
    n_points : int, optional
        Grid points of the operating range.

    Returns
    -------
    RobustnessMargin

    Raises
    ------
    TypeError, ValueError
        For arguments of the wrong type; for an unknown or no parameter name, out-of-range
        values, or a stage whose hysteresis cannot be inverted.

    Notes
    -----
    The residual is (1), (4), (7), (8) combined (module notes); the bound is sufficient
    for the continuous law (8), not necessary, and does not include the hold drift of the
    event-triggered law (14). Margins by a geometric scan of ``δ`` followed by bisection.

    Examples
    --------
    >>> from piezo_control import PZS001, ETSMC, Step
    >>> from piezo_control.analysis.robustness import robustness_margin
    >>> rm = robustness_margin(PZS001, ETSMC(), Step(1.0), parameters=("P", "K"))
    >>> f"{100 * rm.margin('P'):.4f} %"      # well under 1 %
    '0.0786 %'
    >>> rm.dominant["P"]
    ('stiffness', 'stiffness')
    """
    from ..model.reference import Step

    p = as_params(params)
    c = as_controller(controller)
    reference = Step(1.0) if reference is None else as_reference(reference)
    m = p if model is None else as_params(model, "model")
    if isinstance(parameters, str):
        parameters = (parameters,)
    parameters = tuple(parameters)
    if not parameters:
        raise ValueError("`parameters` must name at least one of " + ", ".join(PARAMETERS))
    for name in parameters:
        choice("parameters", name, PARAMETERS)
    cap = positive("max_error", max_error)
    rng = operating_range(p, c, reference, T=T, error_bound=error_bound, n_points=n_points)
    ratio0, total0, _, sups0 = _sup(rng, p, m, c, _model_hysteresis(rng, m))
    margins, capped, dominant, per_pct = {}, {}, {}, {}
    for name in parameters:
        ev = _Evaluator(rng, p, m, c, name)
        minus_cap = cap if name in ("alpha", "beta", "gamma", "B") else min(cap, 1.0 - 1e-9)
        lo, lo_cap = _side_margin(lambda d, ev=ev: ev(-d), minus_cap)
        hi, hi_cap = _side_margin(ev, cap)
        margins[name], capped[name] = (lo, hi), (lo_cap, hi_cap)
        dominant[name] = (_dominant(ev(-lo)[3]), _dominant(ev(hi)[3]))
        one = ev(0.01)
        per_pct[name] = (one[1], _dominant(one[3]))
    return RobustnessMargin(
        margins=margins, capped=capped, dominant=dominant, per_percent=per_pct,
        nominal_residual=total0, nominal_terms=sups0, nominal_dominant=_dominant(sups0),
        nominal_ratio=ratio0, params=p, model=m, controller=c, reference=reference, T=rng.T,
        error_bound=(rng.e1, rng.e2), max_error=cap)


# -- confirmation by simulation ------------------------------------------------------------
def classify_run(resp, *, stall_fraction=0.1, band_factor=2.0, window=0.1) -> str:
    """What a run with a mismatched model did: ``"tracks"``, ``"stalled"``, ``"diverged"``…
    (the sliding mode kept or lost; not a spec verdict:
    :func:`~piezo_control.studies.assessment.assess`)

    Parameters
    ----------
    resp : EventResponse
        An ETSMC (or :class:`~piezo_control.PeriodicSMC`) run of
        :func:`~piezo_control.simulate`; its design gives the band ``μ/L``.
    stall_fraction : float, optional
        ``f``: a *stall* is an error larger than ``f`` times the reference's amplitude.
    band_factor : float, optional
        ``|s| > band_factor · μ/L`` counts as off the sliding band (>= 1; the default 2
        leaves room for the overshoot of a sampled trigger).
    window : float, optional
        Fraction of the horizon, at its end, examined when ``|s|`` never entered the band
        (0 < window <= 1).

    Returns
    -------
    str
        ``"diverged"`` (status 4, ``|y| >= y_limit``); ``"stalled"`` for status 5 (the
        engine saw the trigger fall silent off the band) and when, after ``|s|`` first
        entered ``μ/L`` (or in the last ``window`` of the run if it never did), there is a
        time with
        ``|x̃1| > f |amplitude|`` while ``|s| > band_factor μ/L`` — a large error off the
        sliding band: the sliding mode is lost (a large error *on* the surface is the slow
        decay ``exp(-c1 t)`` of (7) and does not count); ``"failed"`` for any other early
        stop; ``"tracks"`` otherwise.

    Raises
    ------
    TypeError, ValueError
        If ``resp`` is not an SMC/ETSMC EventResponse; for options out of range.

    Examples
    --------
    >>> from piezo_control import PZS001, Step, simulate
    >>> from piezo_control.analysis.robustness import classify_run
    >>> r = simulate(Step(1.0), 2.0, model=PZS001.replace(P=1.01 * PZS001.P),
    ...              trigger="periodic", dt=1e-4)
    >>> classify_run(r)      # the model's P 1 % too large: the loop stalls
    'stalled'
    """
    from ..engine.simulation import EventResponse

    design = getattr(resp, "controller", None)
    design = design if isinstance(design, ETSMC) else getattr(design, "controller", None)
    if not isinstance(resp, EventResponse) or not isinstance(design, ETSMC):
        raise TypeError(f"`resp` must be an EventResponse of an SMC/ETSMC run from "
                        f"piezo_control.simulate, got {type(resp).__name__}")
    f = positive("stall_fraction", stall_fraction)
    factor = real("`band_factor`", band_factor)
    if factor < 1:
        raise ValueError(f"`band_factor` must be >= 1, got {band_factor!r}")
    window = positive("window", window)
    if window > 1:
        raise ValueError(f"`window` must lie in (0, 1], got {window!r}")
    if not resp.success:
        return {4: "diverged", 5: "stalled"}.get(resp.status, "failed")
    band = design.mu / design.L
    t = np.asarray(resp.time, dtype=float)
    e = np.abs(np.asarray(resp.output("e"), dtype=float))
    s = np.abs(np.asarray(resp.output("s"), dtype=float))
    inside = np.flatnonzero(s < band)
    start = int(inside[0]) if inside.size else int(np.searchsorted(
        t, t[-1] - window * (t[-1] - t[0])))
    big = e[start:] > f * abs(resp.reference.amplitude)
    return "stalled" if np.any(big & (s[start:] > factor * band)) else "tracks"


def _default_y_limit(reference, T):
    return 100.0 * float(np.max(np.abs(reference(np.linspace(0.0, T, 2001))))) + 10.0


def _mismatched_run(reference, T, stage, model, c, law, trigger, dt, y_limit):
    """One run of the stage with the law built on ``model`` (ETSMC or law (8) sampled)."""
    from ..engine.simulation import simulate

    if law == "smc":
        return simulate(reference, T, params=stage, controller=PeriodicSMC(model, c),
                        trigger="periodic", dt=dt, y_limit=y_limit)
    return simulate(reference, T, params=stage, model=model, controller=c, trigger=trigger,
                    dt=dt, y_limit=y_limit)


def simulated_margin(params: BoucWenParams = PZS001, controller: ETSMC = _PAPER,
                     reference: Reference | None = None, T=2.0, *, parameter="P", sign=1,
                     model: BoucWenParams | None = None, start=1e-3, max_error=1.0,
                     rtol=0.02, law="etsmc", trigger="periodic", dt=1e-4, y_limit=None,
                     **classify):
    """The model error at which a simulated run stops tracking (the simulated breaking point).

    Bisection on ``δ`` (model value = stage value × (1 + sign·δ)) between a ``δ`` whose run
    :func:`classify_run` calls ``"tracks"`` and one it does not; the bracket is found by
    doubling from ``start``.

    Parameters
    ----------
    params, controller, reference, T
        Stage, design, reference (default ``Step(1.0)``) and horizon of each run, s.
    parameter, sign : str, {1, -1}, optional
        One of :data:`PARAMETERS`, and the side of the error.
    model : BoucWenParams, optional
        The other model parameters (default the stage's).
    start, max_error, rtol : float, optional
        First trial ``δ``, the largest tried and the relative width of the final bracket.
    law : {"etsmc", "smc"}, optional
        The ETSMC (14) with ``trigger`` (default), or the law (8) the margin is proven
        for, evaluated at every sample (:class:`~piezo_control.PeriodicSMC`, ``dt``).
    trigger, dt : optional
        As in :func:`~piezo_control.simulate` (default: periodic at 0.1 ms, fast).
    y_limit : float, optional
        Divergence limit of each run, µm (default ``100 × max |xd| + 10``).
    **classify
        ``stall_fraction``, ``band_factor``, ``window`` of :func:`classify_run`.

    Returns
    -------
    (float, str)
        The smallest ``δ`` found not to track (to ``rtol``) and the outcome there;
        ``(inf, "tracks")`` if every run up to ``max_error`` tracked.

    Raises
    ------
    ValueError
        If the run with an exact model does not track, or for bad arguments.
    """
    from ..model.reference import Step

    p = as_params(params)
    c = as_controller(controller)
    reference = Step(1.0) if reference is None else as_reference(reference)
    T = positive("T", T)
    choice("parameter", parameter, PARAMETERS)
    choice("law", law, ("etsmc", "smc"))
    if sign not in (1, -1) or isinstance(sign, bool):
        raise ValueError(f"`sign` must be 1 or -1, got {sign!r}")
    base = p if model is None else as_params(model, "model")
    start, cap, rtol = (positive(n, v) for n, v in (("start", start), ("max_error", max_error),
                                                      ("rtol", rtol)))
    y_limit = _default_y_limit(reference, T) if y_limit is None else positive("y_limit",
                                                                                 y_limit)

    def outcome(delta):
        m = _perturbed(base, p, parameter, sign * delta)
        return classify_run(_mismatched_run(reference, T, p, m, c, law, trigger, dt, y_limit),
                            **classify)

    if outcome(0.0) != "tracks":
        raise ValueError("the run with the model's parameter exact does not track: no margin "
                         "to measure")
    lo, hi = 0.0, min(start, cap)
    while (res := outcome(hi)) == "tracks":
        if hi >= cap:
            return math.inf, "tracks"
        lo, hi = hi, min(2.0 * hi, cap)
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        out = outcome(mid)
        if out == "tracks":
            lo = mid
        else:
            hi, res = mid, out
    return hi, res


def confirm_margin(margin: RobustnessMargin, parameter="P", T=2.0, *, factors=(0.9, 3.0),
                   law="etsmc", dt=1e-4, y_limit=None, **classify) -> dict:
    """Simulate with the model at ``stage value × (1 ± k · margin)`` for each ``k``.

    Inside the margin (``k < 1``) the law (8) tracks; outside (``k > 1``) it is expected
    to stall or diverge once the operating range is reached (module notes: the bound is
    sufficient, not necessary, and the ETSMC's hold adds to it).

    Parameters
    ----------
    margin : RobustnessMargin
        From :func:`robustness_margin` (its stage, model, design and reference are used).
    parameter : str, optional
        A parameter of ``margin``.
    T : float, optional
        Horizon of each run, s.
    factors : sequence of float, optional
        The multiples ``k`` of the margin (> 0).
    law, dt, y_limit, **classify
        As in :func:`simulated_margin` (always the periodic trigger at ``dt``).

    Returns
    -------
    dict
        ``{(sign, k): outcome}`` with ``sign`` in ``(-1, 1)``.

    Examples
    --------
    >>> from piezo_control import Step
    >>> from piezo_control.analysis.robustness import confirm_margin, robustness_margin
    >>> rm = robustness_margin(reference=Step(1.0), parameters=("P",))
    >>> confirm_margin(rm, "P", 2.0, factors=(0.9,))
    {(-1, 0.9): 'tracks', (1, 0.9): 'tracks'}
    """
    if not isinstance(margin, RobustnessMargin):
        raise TypeError(f"`margin` must be a RobustnessMargin, got {type(margin).__name__}")
    if parameter not in margin.margins:
        raise ValueError(f"`parameter` must be one of {list(margin.margins)}, got "
                         f"{parameter!r}")
    T = positive("T", T)
    choice("law", law, ("etsmc", "smc"))
    ks = [positive("factors", k) for k in factors]
    ref, p, c = margin.reference, margin.params, margin.controller
    y_limit = _default_y_limit(ref, T) if y_limit is None else positive("y_limit", y_limit)
    out = {}
    for sign, side in ((-1, 0), (1, 1)):
        for k in ks:
            m = _perturbed(margin.model, p, parameter, sign * k * margin.margins[parameter][side])
            r = _mismatched_run(ref, T, p, m, c, law, "periodic", dt, y_limit)
            out[(sign, k)] = classify_run(r, **classify)
    return out


# -- items of check_etsmc (called with the analysis module's run record) -------------------
def check_model_error(run) -> Check:
    """``check_etsmc`` item: every margin of :func:`robustness_margin` exceeds the tolerance."""
    tol = run.model_tolerance
    name = f"robust to model error (margin > {100 * tol:g} % in every parameter)"
    try:
        rm = robustness_margin(run.params, run.controller, run.reference, T=run.T)
    except ValueError as exc:
        return Check("model_error", name, False, f"no margin: {exc}", {})
    worst, margin = rm.smallest
    detail = ", ".join(f"{k} -{_pct(lo, rm.capped[k][0])}/+{_pct(hi, rm.capped[k][1])}"
                       for k, (lo, hi) in rm.margins.items())
    return Check(
        "model_error", name, margin > tol,
        f"margins (model = stage × (1 ± δ), sup|Δ| < r Ks): {detail}; smallest: {worst} "
        f"({100 * margin:.3g} %, dominant term {rm.dominant[worst][0]}/"
        f"{rm.dominant[worst][1]})",
        {"tolerance": tol, "smallest_parameter": worst, "smallest_margin": margin,
         "margins": {k: list(v) for k, v in rm.margins.items()}})


def check_liveness(run) -> Check:
    """``check_etsmc`` item: the trigger keeps firing while ``|s|`` is outside ``μ/L``.

    Fails when no event occurs in the last ``liveness_window`` of the horizon although
    ``|s| > μ/L`` throughout it (the trigger (21) has gone silent off the band: the held
    voltage is never corrected again).
    """
    r, c = run.response, run.controller
    band = c.mu / c.L
    frac = run.liveness_window
    t = np.asarray(r.time, dtype=float)
    t_end = float(r.t_final)
    t0 = t_end - frac * t_end
    late = (t >= t0) & (t <= t_end)
    s = np.abs(np.asarray(r.output("s"), dtype=float)[late])
    t_ev = np.asarray(r.t_events, dtype=float)
    n_late = int(np.count_nonzero(t_ev >= t0))
    off = bool(s.size) and bool(np.all(s > band))
    ok = n_late > 0 or not off
    last = float(t_ev[-1]) if t_ev.size else math.nan
    min_s = float(np.min(s)) if s.size else math.nan
    return Check(
        "liveness", "trigger keeps firing off the band (liveness of (21))", ok,
        f"{n_late} events in the last {100 * frac:g} % of the run (t >= {t0:.3g} s), last "
        f"event at {last:.3g} s; min |s| there {min_s:.3g} vs band μ/L = {band:.3g}"
        + ("" if ok else ": the trigger has gone silent while the error is off the band"),
        {"events_in_window": n_late, "last_event": last, "min_abs_s_in_window": min_s,
         "band": band, "window": frac})
