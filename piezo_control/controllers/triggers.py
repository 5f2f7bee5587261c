"""Trigger rules of the ETSMC: when the law (14) is evaluated again.

Selected by ``ETSMC(rule=...)``; each rule is one class with

* the **sampled decision** (:meth:`Trigger.check`, :meth:`Trigger.after_event`), which
  :class:`~piezo_control.ETSMCPolicy` runs at every sample (the python-control block, the
  periodic engine);
* for the exact continuous engine (:mod:`piezo_control.engine.continuous`) a **hold**
  (:meth:`Trigger.hold`): the *gap* ``g(τ)`` of the rule along the hold (an event when
  ``g <= 0``) and a safe step ``Δ`` derived from a *lower bound* of ``g`` over ``[τ, τ + Δ]``
  built from what the engine knows at ``τ``: ``x̃(τ)``, ``x̃'(τ)`` and the bound ``D₂`` of
  ``‖x̃''‖`` for the rest of the hold (see the engine's notes). The engine steps by ``Δ``; as
  the bound keeps ``g > 0`` over the step, no event is ever missed.

Notation: ``e = x̃(t_i) - x̃(t)`` is the event error, ``φ = ‖e‖``; ``θ = σμ/(L‖c‖)`` the
level of (21); ``G = ‖x̃'(τ)‖``; ``ψ(Δ) = G Δ + D₂ Δ²/2`` bounds the change of ``x̃``, hence
of ``φ`` and ``‖x̃‖``, over a step ``Δ`` (both are 1-Lipschitz functions of ``x̃``).

Rules (``ETSMC.rule``):

``"paper"``
    (21): ``φ >= θ``. Gap ``θ - φ``, lower bound ``θ - φ - ψ(Δ)``.
``"relative"``
    Mixed relative/absolute: ``φ >= σ_r ‖x̃‖ + θ``. Gap ``σ_r‖x̃‖ + θ - φ``, lower bound
    ``gap - (1 + σ_r) ψ(Δ)``.
``"dynamic"``
    Girard's dynamic triggering (A. Girard, "Dynamic triggering mechanisms for
    event-triggered control", IEEE Trans. Autom. Control 60(7), 1992–1997, 2015), with the
    static part ``θ - φ``: ``η' = -λ η + (θ - φ)``, ``η(0) = 0``, an event when
    ``η + θ_η (θ - φ) <= 0``. ``η`` is continuous across events. Between events
    ``η + θ_η(θ - φ) > 0`` gives ``η' > -(λ + 1/θ_η) η``, so ``η >= 0``; as ``θ_η → ∞`` the
    rule becomes (21). See :class:`Dynamic` for its bound and how ``η`` is integrated.
``"s_based"``
    On the sliding variable: ``|s(t) - s(t_i)| >= θ_s``, the scalar form of the event error
    used in the ETSMC literature (the sampling of ``s`` itself, see A. K. Behera,
    B. Bandyopadhyay, M. Cucuzzella, A. Ferrara, X. Yu, "A survey on event-triggered sliding
    mode control", IEEE J. Emerg. Sel. Topics Ind. Electron. 2(3), 2021). Since
    ``s - s_i = -cᵀ e``, ``|s - s_i| <= ‖c‖ φ``. Gap ``θ_s - |s - s_i|``, lower bound
    ``gap - |s'| Δ - ‖c‖ D₂ Δ²/2``.
``"petc"``
    Periodic event-triggered control: (21) checked only at ``t = k h_check``. Exact by
    construction (the engine evaluates the exact flow at the grid instants; no search).
``"dwell"``
    (21) with a minimum dwell time: no event before ``t_i + t_min``; from there on, (21).
    The search jumps to ``t_i + t_min`` and then runs the bound of (21).
``"weighted"``
    A trigger in consistent units: ``φ_w = ‖(e₁, e₂/ω_w)‖ >= θ_w`` (µm), ``ω_w`` in rad/s
    (``ETSMC.omega_w``, default ``c1``: then ``‖·‖`` weighs the two errors as the sliding
    surface ``s/c1 = x̃1 + x̃2/c1`` does). Unlike (21), whose level on the mixed (µm, µm/s)
    vector is reached by the velocity long before the position, it fires on a position
    offset ``|Δx̃1| >= θ_w`` whatever the velocity. Gap ``θ_w - φ_w``; as ``φ_w`` is
    1-Lipschitz in ``(x̃1, x̃2/ω_w)``, lower bound ``gap - G_w Δ - w D₂ Δ²/2`` with
    ``G_w = ‖(x̃1', x̃2'/ω_w)‖`` and ``w = max(1, 1/ω_w)``.

Sampled forms (period ``dt``): the rules above with the decision taken at the samples;
``"dynamic"`` advances ``η`` by the exact solution of its ODE with ``φ`` held at its sample
value, ``η⁺ = e^{-λ dt} η + (1 - e^{-λ dt})/λ (θ - φ_k)`` (``φ_k = 0`` after an event);
``"petc"`` needs ``h_check`` to be a multiple of ``dt`` and checks at every
``h_check/dt``-th sample; ``"dwell"`` checks once ``m dt >= t_min`` (``m`` samples since the
event). Their counters and ``η`` are extra policy state (:attr:`Trigger.state_names`).

Liveness: every rule can stop firing with the error outside the band (e.g. a large
threshold); the engine's check then marks the run *stalled* (status 5), whatever the rule.
"""

from __future__ import annotations

import math

import numpy as np

from ..model.params import RULE_SETTINGS

__all__ = ["Trigger", "Paper", "Relative", "Dynamic", "SBased", "PETC", "Dwell", "Weighted",
           "make_trigger", "safe_step", "RULE_FIELDS", "event_error", "event_fired",
           "weighted_event_error", "weighted_event_fired"]

#: The settings of each rule (fields of :class:`~piezo_control.ETSMC`), in block order.
RULE_FIELDS = RULE_SETTINGS

# Gauss–Legendre nodes on [0, 1] for the quadrature of η's ODE along a hold.
_GL_X, _GL_W = (a.tolist() for a in np.polynomial.legendre.leggauss(6))
_GL_X = [0.5 * (x + 1.0) for x in _GL_X]
_GL_W = [0.5 * w for w in _GL_W]


def safe_step(gap, gnorm, d2b):
    """The largest ``Δ`` with ``gnorm Δ + d2b Δ²/2 <= gap``, or a lower bound of it.

    ``2 gap / (gnorm + sqrt(gnorm² + 2 d2b gap))``; where that overflows, the bound
    ``min(gap / (2 gnorm), sqrt(gap / (2 d2b)))``, which is never larger.

    Examples
    --------
    >>> from piezo_control.controllers.triggers import safe_step
    >>> safe_step(1.0, 1.0, 0.0), safe_step(0.5, 0.0, 1.0)
    (1.0, 1.0)
    """
    den = gnorm + math.sqrt(gnorm * gnorm + 2.0 * d2b * gap)
    if den < math.inf:
        return 2.0 * gap / den if den > 0.0 else math.inf
    return min(gap / (2.0 * gnorm) if gnorm > 0.0 else math.inf,
               math.sqrt(gap / d2b * 0.5) if d2b > 0.0 else math.inf)


class Trigger:
    """Base of the rules (module notes): sampled decision and continuous hold.

    Parameters
    ----------
    controller : ETSMC
        The design (its ``rule`` and the rule's settings).
    dt : float or None, optional
        Sampling period for the sampled decision of the time-based rules.

    Attributes
    ----------
    state_names : tuple of str
        The rule's own policy state (appended to the policy's).
    theta : float
        ``σμ/(L‖c‖)``.
    """

    state_names: tuple = ()

    def __init__(self, controller, dt=None):
        self.controller = controller
        self.theta = controller.trigger_threshold
        self.c1 = controller.c1
        self.dt = dt

    def initial_state(self) -> tuple:
        """The rule's state at ``k = 0``."""
        return ()

    def _need_dt(self):
        if self.dt is None:
            raise ValueError(f"rule={self.controller.rule!r} needs the sampling period: build "
                             "the ETSMCPolicy with dt=")

    # -- sampled ------------------------------------------------------------------------
    def check(self, rstate, e1i, e2i, e1, e2):
        """``None`` if the rule fires at this sample, else the rule state at the next one."""
        return None if event_fired(e1i, e2i, e1, e2, self.theta) else rstate

    def after_event(self, rstate) -> tuple:
        """The rule state at the next sample after an event at this one."""
        return rstate

    # -- continuous ---------------------------------------------------------------------
    #: the setting a hold of (21)'s kind reads (σ_r of "relative", t_min of "dwell")
    hold_setting = None

    def hold(self, rev):
        """The gap functions along the holds of one run (``rev``: the reference).

        Returns an object with ``start(t, e1, e2, rstate, at)`` (a hold from the event at
        ``t`` with ``x̃(t) = (e1, e2)``, the rule state ``rstate``; ``at(τ)`` is the stage's
        exact flow from there), then ``eval(tau, x1, x2, d1, d2, d2b) -> (gap, dtau)`` (the gap
        at ``τ`` and the safe step; called at increasing ``τ``), ``rate(tau, x1, x2, d1, d2)``
        (``-g'(τ)`` at the last ``eval`` point, for the final Newton step; 0 if unknown),
        ``gap_at(tau, x1, x2)`` and ``end(tau)`` (the rule state after an event at ``τ``).
        """
        return self._hold(self, rev)


def event_error(e1_event, e2_event, e1, e2) -> float:
    """The event error ``‖x̃(t_i) - x̃(t)‖`` of rule (21) (Euclidean norm)."""
    return math.hypot(e1_event - e1, e2_event - e2)


def event_fired(e1i, e2i, e1, e2, theta) -> bool:
    """The decision of rule (21): ``L ‖c‖ ‖x̃(t_i) - x̃(t)‖ >= σ μ``, i.e. ``φ >= θ``.

    The one definition of the decision: :class:`~piezo_control.ETSMCPolicy` (every
    sampled engine and block), :func:`~piezo_control.controllers.smc.trigger_fired`, the sampled
    rules built on (21) and the numba batch kernel (which compiles this function) call it.

    Parameters
    ----------
    e1i, e2i : float
        ``x̃(t_i)``, the tracking error at the last event.
    e1, e2 : float
        ``x̃(t)`` now.
    theta : float
        ``θ = σ μ / (L ‖c‖)`` (:attr:`~piezo_control.ETSMC.trigger_threshold`).

    Returns
    -------
    bool
        ``not φ < θ`` with ``φ`` the :func:`event_error`: the same as ``φ >= θ`` for every
        number, and a NaN error (a non-finite state) fires, so the law is evaluated again
        and the failure shows.

    Examples
    --------
    >>> from piezo_control.controllers.triggers import event_fired
    >>> event_fired(0.0, 0.0, 3e-3, 4e-3, 5e-3), event_fired(0.0, 0.0, 3e-3, 4e-3, 5.1e-3)
    (True, False)
    """
    return not event_error(e1i, e2i, e1, e2) < theta


def weighted_event_error(e1_event, e2_event, e1, e2, omega) -> float:
    """The event error ``‖(x̃1(t_i) - x̃1(t), (x̃2(t_i) - x̃2(t))/ω_w)‖`` of the rule
    ``"weighted"``, µm (``omega``: ``ω_w``, rad/s)."""
    return math.hypot(e1_event - e1, (e2_event - e2) / omega)


def weighted_event_fired(e1i, e2i, e1, e2, omega, theta) -> bool:
    """The decision of the rule ``"weighted"``: ``φ_w >= θ_w`` (a NaN error fires).

    Parameters
    ----------
    e1i, e2i : float
        ``x̃(t_i)`` at the last event (µm, µm/s).
    e1, e2 : float
        ``x̃(t)`` now.
    omega : float
        ``ω_w``, rad/s.
    theta : float
        ``θ_w``, µm.

    Returns
    -------
    bool

    Examples
    --------
    >>> from piezo_control.controllers.triggers import weighted_event_fired
    >>> weighted_event_fired(0.0, 0.0, 0.002, 0.0, 100.0, 1e-3)   # a position offset
    True
    >>> weighted_event_fired(0.0, 0.0, 0.0, 0.05, 100.0, 1e-3)    # 0.05 µm/s: 5e-4 µm
    False
    """
    return not weighted_event_error(e1i, e2i, e1, e2, omega) < theta


class _PaperHold:
    # x: the rule's own setting (σ_r of "relative", t_min of "dwell")
    __slots__ = ("theta", "e1", "e2", "x")

    def __init__(self, rule, rev):
        self.theta, self.x = rule.theta, rule.hold_setting
        self.e1 = self.e2 = 0.0

    def start(self, t, e1, e2, rstate, at):
        self.e1, self.e2 = e1, e2

    def eval(self, tau, x1, x2, d1, d2, d2b):
        g1e, g2e = self.e1 - x1, self.e2 - x2
        phi = math.hypot(g1e, g2e)
        gap = self.theta - phi
        if gap <= 0.0:
            return gap, 0.0
        # safe_step(gap, ‖x̃'‖, d2b), its usual branch inlined (the hot loop of the engine)
        gnorm = math.hypot(d1, d2)
        den = gnorm + math.sqrt(gnorm * gnorm + 2.0 * d2b * gap)
        if 0.0 < den < math.inf:
            return gap, 2.0 * gap / den
        return gap, safe_step(gap, gnorm, d2b)

    def rate(self, tau, x1, x2, d1, d2):
        """``φ'(τ) = -(e·x̃')/φ``."""
        g1e, g2e = self.e1 - x1, self.e2 - x2
        phi = math.hypot(g1e, g2e)
        return -(g1e * d1 + g2e * d2) / phi if phi > 0.0 else 0.0

    def gap_at(self, tau, x1, x2):
        return self.theta - math.hypot(self.e1 - x1, self.e2 - x2)

    def end(self, tau):
        return ()


class Paper(Trigger):
    """Rule (21): an event when ``‖x̃(t_i) - x̃(t)‖ >= σμ/(L‖c‖)``.

    No miss: ``φ(τ + Δ) <= φ(τ) + ψ(Δ)`` and the step keeps ``φ(τ) + ψ(Δ) <= θ``.
    Liveness: the inter-event time is at least ``θ / sup‖x̃'‖`` (no Zeno behaviour on a
    bounded trajectory); the run is marked stalled if the rule stops firing off the band.
    """


class Relative(Trigger):
    """Mixed rule ``‖e‖ >= σ_r ‖x̃‖ + θ`` (``σ_r = ETSMC.sigma_r >= 0``).

    No miss: over a step ``Δ``, ``φ`` grows by at most ``ψ(Δ)`` and ``‖x̃‖`` falls by at most
    ``ψ(Δ)``, so ``g(τ + Δ) >= g(τ) - (1 + σ_r) ψ(Δ)``; the step keeps that ``>= 0``.
    Liveness: the level is at least (21)'s, so inter-event times are at least those of
    (21) from the same state; far from the surface it may stop firing (reported stalled).
    """

    def __init__(self, controller, dt=None):
        super().__init__(controller, dt)
        self.sr = self.hold_setting = controller.sigma_r

    def check(self, rstate, e1i, e2i, e1, e2):
        fire = math.hypot(e1i - e1, e2i - e2) >= self.sr * math.hypot(e1, e2) + self.theta
        return None if fire else rstate



class _RelativeHold(_PaperHold):
    __slots__ = ()

    def eval(self, tau, x1, x2, d1, d2, d2b):
        g1e, g2e = self.e1 - x1, self.e2 - x2
        phi = math.hypot(g1e, g2e)
        nx = math.hypot(x1, x2)
        gap = self.x * nx + self.theta - phi
        if gap <= 0.0:
            return gap, 0.0
        return gap, safe_step(gap / (1.0 + self.x), math.hypot(d1, d2), d2b)

    def rate(self, tau, x1, x2, d1, d2):
        nx = math.hypot(x1, x2)
        rate = _PaperHold.rate(self, tau, x1, x2, d1, d2)
        return rate - self.x * (x1 * d1 + x2 * d2) / nx if nx > 0.0 else rate

    def gap_at(self, tau, x1, x2):
        return self.x * math.hypot(x1, x2) + self.theta - math.hypot(self.e1 - x1,
                                                                     self.e2 - x2)


class SBased(Trigger):
    """Rule on the sliding variable: ``|s(t) - s(t_i)| >= θ_s`` (``θ_s = ETSMC.theta_s``).

    No miss: ``s'' = cᵀ x̃''`` so ``|s''| <= ‖c‖ D₂`` and
    ``|s(τ+Δ) - s_i| <= |s(τ) - s_i| + |s'(τ)| Δ + ‖c‖ D₂ Δ²/2``; the step keeps that
    ``<= θ_s``. Liveness: ``|s - s_i| <= ‖c‖ φ``, so no event before (21) with the level
    ``θ_s/‖c‖`` would fire (no Zeno); the rule is blind to errors along the surface
    (``cᵀ e = 0``), where it can stop firing — reported stalled.
    """

    def __init__(self, controller, dt=None):
        super().__init__(controller, dt)
        self.theta_s = controller.theta_s
        self.cn = controller.c_norm

    def check(self, rstate, e1i, e2i, e1, e2):
        fire = abs(self.c1 * (e1 - e1i) + (e2 - e2i)) >= self.theta_s
        return None if fire else rstate



class _SHold:
    __slots__ = ("r", "e1", "e2")

    def __init__(self, rule, rev):
        self.r, self.e1, self.e2 = rule, 0.0, 0.0

    def start(self, t, e1, e2, rstate, at):
        self.e1, self.e2 = e1, e2

    def eval(self, tau, x1, x2, d1, d2, d2b):
        r = self.r
        ds = r.c1 * (x1 - self.e1) + (x2 - self.e2)
        gap = r.theta_s - abs(ds)
        if gap <= 0.0:
            return gap, 0.0
        return gap, safe_step(gap, abs(r.c1 * d1 + d2), r.cn * d2b)

    def rate(self, tau, x1, x2, d1, d2):
        ds = self.r.c1 * (x1 - self.e1) + (x2 - self.e2)
        sp = self.r.c1 * d1 + d2
        return sp if ds > 0.0 else (-sp if ds < 0.0 else abs(sp))

    def gap_at(self, tau, x1, x2):
        return self.r.theta_s - abs(self.r.c1 * (x1 - self.e1) + (x2 - self.e2))

    def end(self, tau):
        return ()


class Dynamic(Trigger):
    """Girard's dynamic rule: ``η' = -λη + (θ - φ)``, an event when ``η + θ_η(θ - φ) <= 0``.

    Settings ``λ = ETSMC.lam > 0`` (1/s) and ``θ_η = ETSMC.theta_eta > 0`` (s).

    Notes
    -----
    *Bound.* With ``m = θ - φ(τ)`` and ``η >= 0``, over a step ``Δ <= θ_η/10``: since
    ``θ - φ(τ+s) >= m - ψ(Δ)`` on the step, ``η(τ+Δ) >= e^{-λΔ} η + w (m - ψ(Δ))`` with
    ``w = (1 - e^{-λΔ})/λ <= Δ``, and ``e^{-λΔ} >= 1 - λΔ``; hence
    ``g(τ+Δ) >= g(τ) - Δ (λη + max(-m, 0)) - 1.1 θ_η ψ(Δ)``, a quadratic in ``Δ`` that the
    step keeps ``>= 0``: no event is missed.

    *Liveness.* ``η >= 0`` makes the rule fire no earlier than (21)'s level ``θ`` would
    (an event needs ``φ >= θ + η/θ_η``); it fires at the latest when ``η`` has decayed
    with ``φ > θ`` (``η' = -λη + (θ - φ) < 0`` then), so it cannot stay silent while
    ``φ > θ``.

    *Integration of η.* Along the hold, ``η(τ_{k+1}) = e^{-λΔ} η(τ_k) +
    ∫ e^{-λ(Δ-s)} (θ - φ(τ_k + s)) ds`` with ``φ`` evaluated on the exact flow: six-node
    Gauss–Legendre quadrature on each step of the search. ``φ = ‖e‖`` is analytic wherever
    ``e ≠ 0`` (``e = 0`` at ``τ = 0`` and, non-generically, at isolated instants), and steps
    are capped at ``0.1/ω`` (``ω = sqrt(K/M) + B/M + λ``) and ``θ_η/10``, where the Gauss
    error (order 12) is below 1e-15 relative; the tests hold the event instants against a
    tight ``solve_ivp`` of the mechanics and ``η`` together.
    """

    state_names = ("eta",)

    def __init__(self, controller, dt=None):
        super().__init__(controller, dt)
        self.lam, self.th = controller.lam, controller.theta_eta
        if dt is not None:
            self.a = math.exp(-self.lam * dt)
            self.b = -math.expm1(-self.lam * dt) / self.lam

    def initial_state(self):
        return (0.0,)

    def check(self, rstate, e1i, e2i, e1, e2):
        self._need_dt()
        m = self.theta - math.hypot(e1i - e1, e2i - e2)
        eta = rstate[0]
        if eta + self.th * m <= 0.0:
            return None
        return (self.a * eta + self.b * m,)

    def after_event(self, rstate):
        self._need_dt()
        return (self.a * rstate[0] + self.b * self.theta,)



class _DynamicHold:
    __slots__ = ("r", "t", "e1", "e2", "tau", "eta", "at", "rev", "cap")

    def __init__(self, rule, rev):
        self.r, self.rev = rule, rev
        self.cap = min(0.1 * rule.th, 0.1 / (rule.omega + rule.lam))

    def start(self, t, e1, e2, rstate, at):
        self.t, self.e1, self.e2 = t, e1, e2
        self.tau, self.eta, self.at = 0.0, rstate[0], at

    def _m(self, tau):
        y, v = self.at(tau)
        r0, r1, _, _ = self.rev(self.t + tau)
        return self.r.theta - math.hypot(self.e1 - (y - r0), self.e2 - (v - r1))

    def _eta(self, tau):
        """η at ``τ >= self.tau`` (quadrature from the last accepted point)."""
        d = tau - self.tau
        if d <= 0.0:
            return self.eta
        lam = self.r.lam
        acc = 0.0
        for x, w in zip(_GL_X, _GL_W, strict=True):
            s = d * x
            acc += w * math.exp(-lam * (d - s)) * self._m(self.tau + s)
        return math.exp(-lam * d) * self.eta + d * acc

    def eval(self, tau, x1, x2, d1, d2, d2b):
        self.eta = eta = self._eta(tau)
        self.tau = tau
        r = self.r
        g1e, g2e = self.e1 - x1, self.e2 - x2
        phi = math.hypot(g1e, g2e)
        m = r.theta - phi
        gap = eta + r.th * m
        if gap <= 0.0:
            return gap, 0.0
        lin = r.lam * max(eta, 0.0) + max(-m, 0.0) + 1.1 * r.th * math.hypot(d1, d2)
        return gap, min(self.cap, safe_step(gap, lin, 1.1 * r.th * d2b))

    def rate(self, tau, x1, x2, d1, d2):
        """``-g' = λη - (θ - φ) + θ_η φ'`` at the last evaluated point."""
        r = self.r
        g1e, g2e = self.e1 - x1, self.e2 - x2
        phi = math.hypot(g1e, g2e)
        dphi = -(g1e * d1 + g2e * d2) / phi if phi > 0.0 else 0.0
        return r.lam * self.eta - (r.theta - phi) + r.th * dphi

    def gap_at(self, tau, x1, x2):
        return self._eta(tau) + self.r.th * (self.r.theta - math.hypot(self.e1 - x1,
                                                                       self.e2 - x2))

    def end(self, tau):
        return (self._eta(tau),)


class PETC(Trigger):
    """Periodic event-triggered control: (21) checked at ``t = k h_check`` only.

    Continuous engine: the hold visits the grid instants after the event and fires at the
    first where (21) holds — exact by construction, nothing to miss between checks.
    Sampled: ``h_check`` must be a multiple ``n dt`` of the period; the check runs at every
    ``n``-th sample (state ``petc_k``, the sample count). Liveness: inter-event times are
    multiples of ``h_check`` (no Zeno); stalling is reported as for (21).
    """

    state_names = ("petc_k",)

    def __init__(self, controller, dt=None):
        super().__init__(controller, dt)
        self.h = controller.h_check
        if dt is not None:
            n = round(self.h / dt)
            if n < 1 or abs(n * dt - self.h) > 1e-9 * self.h:
                raise ValueError(f"rule='petc' needs h_check to be a multiple of the sampling "
                                 f"period dt = {dt!r}, got h_check = {self.h!r}")
            self.n = n

    def initial_state(self):
        return (0.0,)

    def check(self, rstate, e1i, e2i, e1, e2):
        self._need_dt()
        k = rstate[0]
        if k % self.n == 0 and event_fired(e1i, e2i, e1, e2, self.theta):
            return None
        return (k + 1.0,)

    def after_event(self, rstate):
        self._need_dt()
        return (rstate[0] + 1.0,)



class _GridHold(_PaperHold):
    __slots__ = ("t", "h")

    def __init__(self, rule, rev):
        super().__init__(rule, rev)
        self.t, self.h = 0.0, rule.h

    def start(self, t, e1, e2, rstate, at):
        self.t, self.e1, self.e2 = t, e1, e2

    def _next(self, tau):
        """The step to the next grid instant after ``t + τ``."""
        h = self.h
        k = math.floor((self.t + tau) / h + 1e-9) + 1
        return k * h - self.t - tau

    def eval(self, tau, x1, x2, d1, d2, d2b):
        if tau > 0.0:
            gap = self.gap_at(tau, x1, x2)
            if gap <= 0.0:
                return gap, 0.0
        return math.inf, self._next(tau)

    def rate(self, tau, x1, x2, d1, d2):
        return 0.0           # no Newton step: events only on the grid

    def gap_at(self, tau, x1, x2):
        tk = (self.t + tau) / self.h
        if abs(tk - round(tk)) > 1e-9:
            return math.inf          # not a check instant
        return _PaperHold.gap_at(self, tau, x1, x2)


class Dwell(Trigger):
    """(21) with a minimum dwell time ``t_min = ETSMC.t_min`` after each event.

    Continuous engine: the search jumps to ``τ = t_min`` (nothing can fire before), then
    runs the bound of (21). Sampled: (21) is checked once ``m dt >= t_min`` (state
    ``dwell_m``, samples since the event). Liveness: inter-event times ``>= t_min`` (no
    Zeno); stalling is reported as for (21).
    """

    state_names = ("dwell_m",)

    def __init__(self, controller, dt=None):
        super().__init__(controller, dt)
        self.t_min = self.hold_setting = controller.t_min
        if dt is not None:
            self.m_min = max(0, math.ceil(self.t_min / dt - 1e-9))

    def initial_state(self):
        return (0.0,)

    def check(self, rstate, e1i, e2i, e1, e2):
        self._need_dt()
        m = rstate[0]
        if m >= self.m_min and event_fired(e1i, e2i, e1, e2, self.theta):
            return None
        return (m + 1.0,)

    def after_event(self, rstate):
        self._need_dt()
        return (1.0,)



class _DwellHold(_PaperHold):
    __slots__ = ()

    def _blocked(self, tau):
        return tau < self.x and self.x - tau > 4.0 * math.ulp(self.x)

    def eval(self, tau, x1, x2, d1, d2, d2b):
        if self._blocked(tau):
            return math.inf, self.x - tau
        return _PaperHold.eval(self, tau, x1, x2, d1, d2, d2b)

    def gap_at(self, tau, x1, x2):
        return math.inf if self._blocked(tau) else _PaperHold.gap_at(self, tau, x1, x2)


class Weighted(Trigger):
    """A trigger in consistent units: ``‖(e₁, e₂/ω_w)‖ >= θ_w`` (module notes).

    Settings ``ω_w = ETSMC.omega_w`` (rad/s, None: ``c1``) and ``θ_w = ETSMC.theta_w``
    (µm). No miss: the bound of the module notes. Liveness: the inter-event time is at
    least ``θ_w / sup G_w`` on a bounded trajectory (no Zeno); it fires whenever the
    position moves by ``θ_w`` from its value at the last event, so a quiet trigger cannot
    hold a position offset larger than ``θ_w`` plus the offset the law leaves at an event.
    """

    def __init__(self, controller, dt=None):
        super().__init__(controller, dt)
        self.omega_w = controller.c1 if controller.omega_w is None else controller.omega_w
        self.theta_w = controller.theta_w

    def check(self, rstate, e1i, e2i, e1, e2):
        fired = weighted_event_fired(e1i, e2i, e1, e2, self.omega_w, self.theta_w)
        return None if fired else rstate


class _WeightedHold:
    __slots__ = ("w", "th", "cap", "e1", "e2")

    def __init__(self, rule, rev):
        self.w, self.th = rule.omega_w, rule.theta_w
        self.cap = max(1.0, 1.0 / rule.omega_w)
        self.e1 = self.e2 = 0.0

    def start(self, t, e1, e2, rstate, at):
        self.e1, self.e2 = e1, e2

    def eval(self, tau, x1, x2, d1, d2, d2b):
        gap = self.gap_at(tau, x1, x2)
        if gap <= 0.0:
            return gap, 0.0
        return gap, safe_step(gap, math.hypot(d1, d2 / self.w), self.cap * d2b)

    def rate(self, tau, x1, x2, d1, d2):
        """``φ_w' = -(g₁ x̃1' + g₂ x̃2'/ω_w²)/φ_w``."""
        g1e, g2e = self.e1 - x1, self.e2 - x2
        phi = math.hypot(g1e, g2e / self.w)
        return -(g1e * d1 + g2e * d2 / (self.w * self.w)) / phi if phi > 0.0 else 0.0

    def gap_at(self, tau, x1, x2):
        return self.th - weighted_event_error(self.e1, self.e2, x1, x2, self.w)

    def end(self, tau):
        return ()


# each rule's hold class (defined after the rules, which they read)
Paper._hold, Relative._hold, SBased._hold = _PaperHold, _RelativeHold, _SHold
Dynamic._hold, PETC._hold, Dwell._hold = _DynamicHold, _GridHold, _DwellHold
Weighted._hold = _WeightedHold

_RULES = {"paper": Paper, "relative": Relative, "dynamic": Dynamic, "s_based": SBased,
          "petc": PETC, "dwell": Dwell, "weighted": Weighted}


def make_trigger(controller, dt=None, mech=None) -> Trigger:
    """The :class:`Trigger` of ``controller.rule``.

    Parameters
    ----------
    controller : ETSMC
    dt : float or None, optional
        Sampling period (needed by the sampled decision of ``"dynamic"``, ``"petc"`` and
        ``"dwell"``).
    mech : object, optional
        The mechanics of the stage (``a = K/M``, ``b = B/M``), for the step cap of
        ``"dynamic"`` in the continuous engine.

    Returns
    -------
    Trigger

    Examples
    --------
    >>> from piezo_control import ETSMC
    >>> from piezo_control.controllers.triggers import make_trigger
    >>> type(make_trigger(ETSMC(rule="dwell", t_min=1e-3), dt=1e-4)).__name__
    'Dwell'
    """
    rule = _RULES[controller.rule](controller, dt)
    rule.omega = 0.0 if mech is None else math.sqrt(mech.a) + mech.b
    return rule
