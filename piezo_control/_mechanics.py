"""Closed-form flow of the linear mechanics of (1) under a constant force term.

Between control updates the input is held, so ``u' = 0``, ``h`` is constant and
``w = P u - h`` is constant (see *How the exact simulation works*). The mechanics
``M y'' + B y' + K y = K w`` then have the exact solution

``z(t) = z_inf + Phi(t) (z0 - z_inf)``, ``z = [y, y']``, ``z_inf = [w, 0]``,

with ``Phi(t) = exp(A t)``, ``A = [[0, 1], [-a, -b]]``, ``a = K/M``, ``b = B/M``. For a
2x2 matrix with ``s = -b/2`` and ``D = s**2 - a``,

``Phi(t) = e^{s t} [[C - s S, S], [-a S, C + s S]]``

where ``C = cos(q t)``, ``S = sin(q t)/q`` with ``q = sqrt(-D)`` (under-damped),
``C = cosh(q t)``, ``S = sinh(q t)/q`` with ``q = sqrt(D)`` (over-damped), or
``C = 1``, ``S = t`` (critically damped). ``sin(q t)/q`` is accurate for small ``q``, so
no series expansion is needed near critical damping.

This module is the one place where that flow is written; the plant blocks, the
event-driven engine and the identification code all use it.
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["Mechanics", "mechanics", "flow_under", "kernel_under"]


class Mechanics:
    """Exact propagation of ``[y, y']`` for a constant force term ``w``.

    Parameters
    ----------
    params : BoucWenParams
        The plant parameters (only ``M``, ``B``, ``K`` are used).
    """

    __slots__ = ("a", "b", "s", "q", "kind", "flow_scalar")

    def __init__(self, params):
        self.a = params.K / params.M
        self.b = params.B / params.M
        self.s = -0.5 * self.b
        disc = self.s * self.s - self.a
        if disc < 0:
            self.kind = "under"
            self.q = math.sqrt(-disc)
        elif disc > 0:
            self.kind = "over"
            self.q = math.sqrt(disc)
        else:
            self.kind = "critical"
            self.q = 0.0
        self.flow_scalar = self._make_flow_scalar()

    def _make_flow_scalar(self):
        """A float-only :meth:`flow` (the event-driven engine's hot path).

        The same formula as :meth:`flow`, with the under-damped case (the PZS001's) written
        out (:func:`flow_under`) so that one call costs one ``exp``, one ``cos`` and one
        ``sin``.
        """
        if self.kind != "under":
            return self.flow
        s, a, q = self.s, self.a, self.q
        inv_q = 1.0 / q

        def flow_scalar(y0, v0, w, t):
            return flow_under(y0, v0, w, t, s, a, q, inv_q)

        return flow_scalar

    @property
    def constants(self):
        """``(s, a, q, 1/q)``: the arguments of :func:`flow_under` and :func:`kernel_under`."""
        return self.s, self.a, self.q, 1.0 / self.q if self.q else math.inf

    # ------------------------------------------------------------------
    def _ecs(self, t, xp):
        """``(e, C, S)`` with ``e C = e^{s t} C(t)`` and ``e S = e^{s t} S(t)``.

        ``t`` a scalar (``xp=math``) or an array (``xp=np``).
        """
        e = xp.exp(self.s * t)
        if self.kind == "under":
            qt = self.q * t
            return e, xp.cos(qt), xp.sin(qt) / self.q
        if self.kind == "over":
            # e^{st} cosh(qt) and e^{st} sinh(qt)/q written with the slow mode e^{(s+q)t}
            # factored out: cosh/sinh overflow for qt > ~710 although the products decay.
            qt = self.q * t
            em = xp.expm1(-2.0 * qt)
            return xp.exp((self.s + self.q) * t), 1.0 + 0.5 * em, -0.5 * em / self.q
        return e, 1.0 + 0.0 * t, t

    def transition(self, t):
        """``Phi(t) = exp(A t)`` as a ``(2, 2)`` array (``t`` a scalar)."""
        e, c, sn = self._ecs(float(t), math)
        s, a = self.s, self.a
        return np.array([[e * (c - s * sn), e * sn], [-e * a * sn, e * (c + s * sn)]])

    def kernel(self, t):
        """``Φ(t) [0, a]ᵀ``: the response of ``[y, y']`` to a unit force impulse ``t`` ago.

        ``z(T) = Φ(T) z0 + ∫ Φ(T - s) [0, a]ᵀ w(s) ds`` for a time-varying force term ``w``.
        """
        if self.kind == "under":
            return kernel_under(t, self.s, self.a, self.q)
        e, c, sn = self._ecs(t, math)
        a = self.a
        return a * e * sn, a * e * (c + self.s * sn)

    def discretize(self, dt):
        """Exact zero-order-hold discretisation ``z[k+1] = Ad z[k] + Bd w[k]``.

        Returns
        -------
        Ad : ndarray, shape (2, 2)
        Bd : ndarray, shape (2,)
            ``Bd = (I - Ad) [1, 0]^T``, because the equilibrium for ``w`` is ``[w, 0]``.
        """
        ad = self.transition(dt)
        bd = np.array([1.0 - ad[0, 0], -ad[1, 0]])
        return ad, bd

    def flow(self, y0, v0, w, t):
        """Position and velocity a time ``t >= 0`` after ``(y0, v0)``, with force term ``w``.

        Scalars (fast pure-Python path) or numpy arrays of ``t`` (broadcasting).
        """
        xp = np if isinstance(t, np.ndarray) else math
        e, c, sn = self._ecs(t, xp)
        s, a = self.s, self.a
        d = y0 - w
        y = w + e * ((c - s * sn) * d + sn * v0)
        v = e * (-a * sn * d + (c + s * sn) * v0)
        return y, v

    def acceleration(self, y, v, w):
        """``y'' = -a (y - w) - b y'`` for the held force term ``w``."""
        return -self.a * (y - w) - self.b * v

    def energy_norm(self, p, q):
        """``sqrt(a p² + q²)``, the norm in which ``exp(A t)`` is non-expansive (B >= 0).

        ``d/dt (a p² + q²) = -2 b q² <= 0`` along ``[p, q]' = A [p, q]``. Any time derivative
        of ``[y, y']`` obeys the same homogeneous equation, so its energy norm never grows
        while the input is held; ``euclid_factor * energy_norm`` bounds its 2-norm.
        """
        return math.sqrt(self.a * p * p + q * q)

    @property
    def euclid_factor(self):
        """``max(1, sqrt(1/a))``: ``‖v‖₂ <= euclid_factor · energy_norm(v)``."""
        return max(1.0, math.sqrt(1.0 / self.a))


def flow_under(y0, v0, w, t, s, a, q, inv_q):
    """The under-damped flow on floats: ``(y, y')`` a time ``t`` after ``(y0, v0)``.

    ``s = -b/2``, ``a = K/M``, ``q = sqrt(a - s²)``, ``inv_q = 1/q`` (:attr:`Mechanics.
    constants`); :meth:`Mechanics.flow` with ``S = sin(q t) inv_q``. Plain floats, so the
    numba batch kernel compiles this very function.
    """
    e = math.exp(s * t)
    qt = q * t
    c = math.cos(qt)
    sn = math.sin(qt) * inv_q
    d = y0 - w
    return w + e * ((c - s * sn) * d + sn * v0), e * (-a * sn * d + (c + s * sn) * v0)


def kernel_under(t, s, a, q):
    """:meth:`Mechanics.kernel` of an under-damped stage on floats (``S = sin(q t)/q``)."""
    e = math.exp(s * t)
    qt = q * t
    c = math.cos(qt)
    sn = math.sin(qt) / q
    return a * e * sn, a * e * (c + s * sn)


@functools.lru_cache(maxsize=256)
def mechanics(params) -> Mechanics:
    """The :class:`Mechanics` of a (hashable, frozen) parameter set, built once and cached."""
    return Mechanics(params)
