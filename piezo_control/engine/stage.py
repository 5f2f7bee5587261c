"""The real stage: Bouc-Wen parameters, an amplifier lag and an input disturbance, exact.

The stage obeys ``M ÿ + B ẏ + K y = K (P v − h + d(t))`` with the stack voltage ``v`` and
``h`` driven by ``v`` through the Bouc-Wen element (2). While the controller holds a
command ``u``:

* without a lag, ``v = u``: the voltage jumps at the update, ``h`` jumps by the exact jump
  map, and (without a disturbance) the mechanics flow in closed form;
* with an amplifier lag ``v' = (u − v)/τ``, ``v(s) = u + (v₀ − u) e^{−s/τ}`` is monotone, so
  ``h(s) = J(h₀, v(s) − v₀)`` is the closed-form jump map along it (see
  :ref:`exact-amplifier-lag`). The mechanics are then driven by the smooth known force
  ``f(s) = P v(s) − h(s) + d(t₀ + s)``, and ``z(T) = Φ(T) z₀ + ∫₀ᵀ Φ(T − s) [0, K/M]ᵀ f(s) ds``
  with the exact transition ``Φ`` is evaluated by Gauss–Legendre quadrature on pieces where
  ``f`` is analytic: split where ``h`` changes sign (its slope has a kink there), at the
  disturbance's breakpoints, and every ``2τ`` while the lag is active; after ``40τ`` the
  voltage has converged to ``u`` to double precision and the force is constant again.

Six nodes per piece make the quadrature error far below 1e-12 µm for the exponentials of
the lag (the Gauss error of ``e^{−x}`` on ``[0, 2]`` is ~1e-12 relative to an integral of
order ``(K/M) dt² |f|``); the tests hold the result against a tight ``solve_ivp``.
"""

from __future__ import annotations

import math

import numpy as np

from .._mechanics import mechanics
from ..hysteresis import jump_scalar, slope, zero_crossing

__all__ = ["Stage"]

#: Gauss–Legendre nodes per analytic piece.
NODES = 6
#: Longest piece while the lag is active, in units of ``tau``.
LAG_PIECE = 2.0
#: After this many ``tau`` the stack voltage equals the command to double precision.
LAG_SETTLED = 40.0
#: Longest piece for a disturbance (s): disturbances are assumed smooth on this scale.
DIST_PIECE = 1e-4

_X, _W = (a.tolist() for a in np.polynomial.legendre.leggauss(NODES))


class Stage:
    """The stage a controller acts on: parameters, optional lag ``tau`` and disturbance.

    Parameters
    ----------
    params : BoucWenParams
    tau : float or None
        Amplifier time constant, s.
    disturbance : Reference or None
        Input-equivalent disturbance ``d(t)``, µm (any reference-like signal).

    Notes
    -----
    The stage state is ``(y, ẏ, h, vs)``: ``vs`` is the stack voltage (without a lag, the
    voltage applied so far, ``u(t⁻)``).
    """

    def __init__(self, params, *, tau=None, disturbance=None):
        self.params = params
        self.tau = tau
        self.disturbance = disturbance
        self.mech = mechanics(params)
        self.P = params.P
        self.element = params.element
        self.closed_form = tau is None and disturbance is None
        #: Instants where the disturbance (hence the force) has a kink.
        self.breakpoints = () if disturbance is None else tuple(sorted(disturbance.breakpoints))

    # -- the force and its pieces -----------------------------------------------------
    def voltage(self, vs0, u, s):
        """Stack voltage a time ``s`` after the update (``u`` without a lag)."""
        if self.tau is None:
            return u
        return u + (vs0 - u) * math.exp(-s / self.tau)

    def force(self, h0, vs0, u, t0, s, h_plus):
        """``f = P v − h + d`` a time ``s`` after the update at ``t0``."""
        if self.tau is None:
            f = self.P * u - h_plus
        else:
            v = self.voltage(vs0, u, s)
            f = self.P * v - jump_scalar(h0, v - vs0, *self.element)
        if self.disturbance is not None:
            f += self.disturbance.evaluate(t0 + s)[0]
        return f

    def _breaks(self, h0, vs0, u, t0, T):
        """Piece boundaries in ``[0, T]`` where the force is analytic in between."""
        cuts = {0.0, T}
        if self.tau is not None and u != vs0:
            # pieces of LAG_PIECE·tau, shorter while the remaining move is large: h(v(s))
            # varies like exp(-k |Δ| e^{-s/τ}) with k <= |β| + |γ|
            tau = self.tau
            lag_end = min(T, LAG_SETTLED * tau)
            kd = (abs(self.element[1]) + abs(self.element[2])) * abs(u - vs0)
            s = 0.0
            while s < lag_end:
                s = min(lag_end, s + LAG_PIECE * tau / max(1.0, kd * math.exp(-s / tau)))
                cuts.add(s)
            r = zero_crossing(h0, 1.0 if u > vs0 else -1.0, *self.element)
            frac = r / abs(u - vs0)
            if frac < 1.0:
                tc = -self.tau * math.log1p(-frac)
                if 0.0 < tc < T:
                    cuts.add(tc)
        if self.disturbance is not None:
            cuts.update(bp - t0 for bp in self.breakpoints if t0 < bp < t0 + T)
            edges = sorted(cuts)
            for a, b in zip(edges[:-1], edges[1:], strict=True):
                n = math.ceil((b - a) / DIST_PIECE)
                cuts.update(a + (b - a) * i / n for i in range(1, n))
        return sorted(cuts)

    def _forced(self, a, b):
        """Is the force possibly non-constant on ``[a, b]``?"""
        return self.disturbance is not None or (self.tau is not None and
                                                a < LAG_SETTLED * self.tau)

    # -- one hold ----------------------------------------------------------------------
    def evaluator(self, y, v, h, vs, u, t0, T_max):
        """``at(s) -> (y, ẏ)`` for ``0 <= s`` in the hold that starts at ``t0``.

        ``(y, v, h, vs)`` is the state at the update (before the jump). Calls must come in
        increasing ``s`` (the event search moves forward): the state at each piece
        boundary up to ``s`` is propagated once and kept. Pieces are laid out up to
        ``T_max``; beyond it the last piece is continued.
        """
        ap, beta, gamma = self.element
        hp = jump_scalar(h, u - vs, ap, beta, gamma) if self.tau is None else h
        flow, kernel, force = self.mech.flow_scalar, self.mech.kernel, self.force
        edges = self._breaks(h, vs, u, t0, T_max)
        known = [0, y, v]               # index of the last boundary reached, state there

        def partial(a, b, ya, va):
            if not self._forced(a, b):
                return flow(ya, va, force(h, vs, u, t0, a, hp), b - a)
            yb, vb = flow(ya, va, 0.0, b - a)          # Φ(b − a) z(a)
            half = 0.5 * (b - a)
            for x, w in zip(_X, _W, strict=True):
                s = a + half * (x + 1.0)
                ky, kv = kernel(b - s)
                f = force(h, vs, u, t0, s, hp) * w * half
                yb += ky * f
                vb += kv * f
            return yb, vb

        def at(s):
            i, ya, va = known
            while i + 2 < len(edges) and edges[i + 1] <= s:
                ya, va = partial(edges[i], edges[i + 1], ya, va)
                i += 1
            known[:] = (i, ya, va)
            if s == edges[i]:
                return ya, va
            return partial(edges[i], s, ya, va)

        return at

    def hold(self, y, v, h, vs, u, t0, T):
        """The stage state ``(y, ẏ, h, vs)`` a time ``T >= 0`` after the update to ``u``.

        ``(y, v, h, vs)`` is the state at the update instant ``t0`` (before the jump).
        """
        ap, beta, gamma = self.element
        if self.tau is None:
            hp = jump_scalar(h, u - vs, ap, beta, gamma)
            if self.disturbance is None:
                y1, v1 = self.mech.flow_scalar(y, v, self.P * u - hp, T)
                return y1, v1, hp, u
            y1, v1 = self.evaluator(y, v, h, vs, u, t0, T)(T)
            return y1, v1, hp, u
        y1, v1 = self.evaluator(y, v, h, vs, u, t0, T)(T)
        v_end = self.voltage(vs, u, T)
        return y1, v1, jump_scalar(h, v_end - vs, ap, beta, gamma), v_end

    def force_derivatives(self, h0, vs0, u, t0, s, hp, rest):
        """``(f, f', B)``: the force, its rate, and ``B >= ∫ |f''|`` over the next ``rest`` s.

        With a lag, ``f' = (P − κ) v'`` with ``κ = dh/dv`` (:func:`~piezo_control.hysteresis.
        slope`) and ``|f''| <= |P − κ| |v''| + |κ'| v'²`` with ``|κ'| <= (|β| + |γ|) |κ|``;
        ``v' = −Δ e^{−s/τ}/τ`` (``Δ = v₀ − u``), so the integral has a closed-form bound.
        Along a monotone input move ``h`` is monotone, so ``|h|`` stays within its end
        values, which bounds ``κ``. A disturbance adds ``d, d'`` and
        ``rest · sup |d''|`` (its :attr:`~piezo_control.Reference.derivative_bounds`).
        """
        if self.tau is None:
            f, fp, bound = self.P * u - hp, 0.0, 0.0
        else:
            ap, beta, gamma = self.element
            tau = self.tau
            delta = vs0 - u
            e = math.exp(-s / tau)
            v = u + delta * e
            h = jump_scalar(h0, v - vs0, ap, beta, gamma)
            kappa = slope(h, 1.0 if u > vs0 else -1.0, ap, beta, gamma)
            f = self.P * v - h
            fp = (self.P - kappa) * (-delta * e / tau)
            hb = max(abs(h), abs(jump_scalar(h0, u - vs0, ap, beta, gamma)))
            kb = abs(ap) + (abs(beta) + abs(gamma)) * hb
            ad = abs(delta) * e
            bound = (abs(self.P) + kb) * ad / tau + \
                (abs(beta) + abs(gamma)) * kb * ad * ad / (2.0 * tau)
        if self.disturbance is not None:
            d, d1, _, _ = self.disturbance.evaluate(t0 + s)
            f, fp = f + d, fp + d1
            bound += rest * self.disturbance.derivative_bounds[0]
        return f, fp, bound

    # -- the sampled loop's step -------------------------------------------------------
    def zoh(self, dt):
        """The exact step over one sample period ``dt`` for the sampled engine.

        Returns ``step(y, ydot, h, vs, u, t) -> (y', ydot', h', vs', h⁺)`` with ``h⁺`` the
        hysteresis right after the update at ``t`` (= ``h`` with a lag). Without a lag
        and a disturbance this is :func:`piezo_control.plant.zoh_step`; with a lag, the
        quadrature weights of the usual case (a move that neither changes the sign of
        ``h`` nor needs shorter pieces) are precomputed once.
        """
        from ..plant import zoh_step

        if self.closed_form:
            return zoh_step(self.params, dt)
        if self.disturbance is not None or self.tau is None:
            hold = self.hold
            ap, beta, gamma = self.element
            lag = self.tau is not None

            def step_general(y, v, h, vs, u, t):
                y1, v1, h1, vs1 = hold(y, v, h, vs, u, t, dt)
                return y1, v1, h1, vs1, (h if lag else jump_scalar(h, u - vs, ap, beta,
                                                                     gamma))

            return step_general
        return self._lag_step(dt)

    def _lag_step(self, dt):
        tau = self.tau
        ap, beta, gamma = self.element
        P = self.P
        kb = abs(beta) + abs(gamma)
        edges = self._breaks(0.0, 0.0, 1.0 / max(kb, 1e-300), 0.0, dt)   # the kd = 1 layout
        pieces = []
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            half = 0.5 * (b - a)
            nodes = []
            for x, w in zip(_X, _W, strict=True):
                s = a + half * (x + 1.0)
                ky, kv = self.mech.kernel(b - s)
                nodes.append((math.exp(-s / tau), ky * w * half, kv * w * half))
            pieces.append((b - a, self._forced(a, b), math.exp(-a / tau), tuple(nodes)))
        e_end = math.exp(-dt / tau)
        flow = self.mech.flow_scalar
        hold = self.hold

        def step_lag(y, v, h, vs, u, t):
            du = u - vs
            move = du * (1.0 - e_end)
            if (kb * abs(du) > 1.0 or
                    zero_crossing(h, 1.0 if du > 0.0 else -1.0, ap, beta, gamma) <= abs(move)):
                y1, v1, h1, vs1 = hold(y, v, h, vs, u, t, dt)
                return y1, v1, h1, vs1, h
            for length, forced, e_a, nodes in pieces:
                if not forced:
                    va = u - du * e_a
                    y, v = flow(y, v, P * va - jump_scalar(h, va - vs, ap, beta, gamma),
                                length)
                    continue
                y, v = flow(y, v, 0.0, length)
                for e, ky, kv in nodes:
                    va = u - du * e
                    f = P * va - jump_scalar(h, va - vs, ap, beta, gamma)
                    y += ky * f
                    v += kv * f
            v_end = u - du * e_end
            return y, v, jump_scalar(h, v_end - vs, ap, beta, gamma), v_end, h

        return step_lag
