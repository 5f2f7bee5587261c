"""The sampled engine's stage for a :class:`~piezo_control.model.element.HysteresisStage`.

The stage ``M ÿ + B ẏ + K y = K y_s`` with the element's static displacement ``y_s``
(:mod:`piezo_control.model.element`) under a zero-order-hold voltage: at the update ``t_k``
the voltage jumps from ``v(t_k⁻)`` to ``u_k`` and the element moves by its exact jump
(:meth:`~piezo_control.model.element.HysteresisElement.move`); over the hold

* without creep ``y_s`` is constant and the mechanics flow in closed form, the very step of
  the Bouc-Wen stage (:func:`~piezo_control.model._mechanics.zoh_flow` with the exact
  ``Ad, Bd``): a Bouc-Wen element through this path gives the numbers of
  :func:`~piezo_control.engine.stage.zoh_step` to the last bit;
* with creep ``y_s(s) = c + sum_j g_j x_j(s)``, ``τ_j x_j' = u − x_j``, a linear system
  with a constant input: ``[y, ẏ, x]`` after the hold is ``exp(F T)`` applied to
  ``[y, ẏ, x, c, u]`` (:func:`creep_transition`), exact up to the matrix exponential's
  rounding.

The element's state (the play operators' outputs, the creep lags) lives in the step
function and, with creep, is recorded at each update for the outputs between the samples;
the engine's ``h`` is the reported ``h = P v − y_s``
(:meth:`~piezo_control.model.element.HysteresisElement.hysteresis`).
"""

from __future__ import annotations

import numpy as np

from ..model._mechanics import mechanics, zoh_flow
from ..model.element import HysteresisStage

__all__ = ["ElementStage", "creep_transition", "check_element_loop"]


def creep_transition(mech, tau, gain, T):
    """Rows ``y, ẏ`` of ``exp(F T)`` for the state ``[y, ẏ, x_1 … x_m, c, u]``.

    ``ÿ = −a y − b ẏ + a (c + sum_j g_j x_j)``, ``x_j' = (u − x_j)/τ_j``, ``c' = u' = 0``
    (``a = K/M``, ``b = B/M``).

    Returns
    -------
    ndarray, shape (2, m + 4)
    """
    from scipy.linalg import expm

    m = len(tau)
    F = np.zeros((m + 4, m + 4))
    F[0, 1] = 1.0
    F[1, 0], F[1, 1] = -mech.a, -mech.b
    F[1, 2:2 + m] = mech.a * np.asarray(gain, dtype=float)
    F[1, 2 + m] = mech.a
    for j, t in enumerate(tau):
        F[2 + j, 2 + j] = -1.0 / t
        F[2 + j, 3 + m] = 1.0 / t
    return expm(F * T)[:2]


class ElementStage:
    """A :class:`~piezo_control.model.element.HysteresisStage` for the sampled engine.

    The interface of :class:`~piezo_control.engine.stage.Stage` that
    :func:`~piezo_control.engine.sampled.run_sampled` and
    :func:`~piezo_control.engine.response.build_response` use: :meth:`zoh`, :meth:`hold`,
    ``closed_form``, ``mech``, ``P`` and ``params``.

    Parameters
    ----------
    stage : HysteresisStage
    v0 : float
        The voltage before the first update, V: the element starts at rest under it
        (:meth:`~piezo_control.model.element.HysteresisElement.initial_state`).
    """

    def __init__(self, stage, v0=0.0):
        if not isinstance(stage, HysteresisStage):
            raise TypeError(f"`stage` must be a HysteresisStage, got {type(stage).__name__}")
        self.params = stage
        self.element = stage.element
        self.mech = mechanics(stage)
        self.P = stage.element.gain
        self.v0 = v0
        self.tau, self.gain = (tuple(c) for c in stage.element.creep)
        self.closed_form = not self.tau
        self.breakpoints = ()
        #: With creep: the element's state at each update instant, before the jump.
        self.states = {}

    def zoh(self, dt):
        """The exact step over one sample period ``dt``: ``step(y, ẏ, h, vs, u, t) ->
        (y', ẏ', h', vs', h⁺)`` (the protocol of :meth:`Stage.zoh`).

        The step keeps the element's state: one step function runs one simulation, its
        samples in order (``h`` and ``vs`` come back as the engine passes them).
        """
        el = self.element
        box = [el.initial_state(self.v0)]
        move, disp, hyst = el.move, el.displacement, el.hysteresis
        if self.closed_form:
            ad, bd = self.mech.discretize(dt)
            a0, a1, a2, a3 = ad.ravel().tolist()
            b0, b1 = bd.tolist()

            def step(y, v, h, vs, u, t=0.0):
                st = move(box[0], vs, u)
                box[0] = st
                hp = hyst(st, u)
                y1, v1 = zoh_flow(y, v, disp(st, u), a0, a1, a2, a3, b0, b1)
                return y1, v1, hp, u, hp

            return step
        E = creep_transition(self.mech, self.tau, self.gain, dt)
        g = np.asarray(self.gain)
        states, hold = self.states, el.hold

        def step_creep(y, v, h, vs, u, t=0.0):
            states[t] = box[0]
            st = move(box[0], vs, u)
            hp = hyst(st, u)
            x = el.creep_state(st)
            c = disp(st, u) - float(g @ x)
            y1, v1 = (E @ np.concatenate(([y, v], x, [c, u]))).tolist()
            box[0] = hold(st, u, dt)
            return y1, v1, hyst(box[0], u), u, hp

        return step_creep

    def hold(self, y, v, h, vs, u, t0, T):
        """The state ``(y, ẏ, h, vs)`` a time ``T`` after the update to ``u`` at ``t0``.

        With creep only (without, the response uses the closed-form flow of the constant
        force ``P u − h⁺``); ``t0`` is an update of the last run, whose element state
        :meth:`zoh`'s step recorded.
        """
        el = self.element
        st = el.move(self.states[t0], vs, u)
        x = el.creep_state(st)
        c = el.displacement(st, u) - float(np.asarray(self.gain) @ x)
        E = creep_transition(self.mech, self.tau, self.gain, T)
        y1, v1 = (E @ np.concatenate(([y, v], x, [c, u]))).tolist()
        return y1, v1, el.hysteresis(el.hold(st, u, T), u), u


def check_element_loop(stage, *, trigger, actuator, disturbance, h0, engine):
    """Refuse what the sampled engine does not simulate on a hysteresis stage (ValueError).

    The periodic trigger only, no amplifier lag nor built-stage features (slew, delay,
    converter), no disturbance, ``h(0) = 0`` (the element starts at rest under ``u(0⁻)``),
    not the compiled kernel.
    """
    kind = type(stage.element).__name__
    if engine == "compiled":
        raise ValueError(f"engine='compiled' does not run this loop (a HysteresisStage with "
                         f"a {kind}: the compiled kernel simulates the Bouc-Wen stage only): "
                         "use engine='python' or 'auto'")
    if trigger != "periodic":
        raise ValueError(f"a HysteresisStage ({kind}) is simulated with trigger='periodic' "
                         "only (the sampled Python engine), got trigger='continuous'")
    if disturbance is not None:
        raise ValueError(f"a HysteresisStage ({kind}) is simulated without a `disturbance`")
    if actuator is not None:
        extra = [f"Actuator.{k}={getattr(actuator, k)!r}" for k, off in
                 (("tau", None), ("slew_rate", None), ("delay", 0.0), ("dac_step", None))
                 if getattr(actuator, k) != off]
        if extra:
            raise ValueError(f"a HysteresisStage ({kind}) is simulated with an ideal "
                             f"amplifier (voltage limits only), got {', '.join(extra)}")
    if h0 != 0.0:
        raise ValueError(f"`initial_state['h']` must be 0 for a HysteresisStage ({kind}): "
                         f"its element starts at rest under u(0-), got {h0!r}")
