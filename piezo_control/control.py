"""Sliding-mode control (8), event-triggered SMC (14) and the triggering rule (21).

The laws are written **once**, as plain functions of floats (or numpy arrays), and used
by the python-control blocks below *and* by the exact event-driven engine in
:mod:`piezo_control.simulate`:

* :func:`sliding_variable` — ``s = c1 x̃1 + x̃2`` (7);
* :func:`smc_law` — ``u = -(1/g1)(cᵀf(x̃) + Ks sign(s) - (K/M) h - ẍd - (K/M) xd - (B/M) ẋd)``
  (8); the ETSMC (14) is the same law evaluated at the event instants and held;
* :func:`trigger_fired` — rule (21): an event when ``L ‖c‖ ‖x̃(t_i) - x̃(t)‖ >= σ μ``,
  i.e. when the event error reaches ``σ μ / (L ‖c‖)``.

Conventions (paper-faithful, DESIGN.md): ``x̃ = [y - xd, ẏ - ẋd]``; ``sign(0) = 0``;
Euclidean norms; the ``h`` in (14) is the hysteresis state just *before* the event (the
voltage jump then moves it by the jump map); the first event is at ``t = 0``; the plant
starts at rest with ``y = ẏ = h = 0`` and ``u(0⁻) = 0`` unless told otherwise.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np

from ._validate import as_controller, as_params, block_name, positive
from .hysteresis import jump_scalar
from .params import ETSMC, PZS001, BoucWenParams
from .plant import piezo_plant, sampled_piezo_plant

__all__ = [
    "LawConstants",
    "sliding_variable",
    "smc_law",
    "trigger_fired",
    "smc_controller",
    "etsmc_controller",
    "smc_loop",
    "etsmc_loop",
    "REFERENCE_INPUTS",
]

#: Names of the reference inputs of every controller block.
REFERENCE_INPUTS = ("xd", "xd_dot", "xd_ddot")


class LawConstants:
    """Constants of the SMC law for one plant and controller, precomputed once.

    Attributes
    ----------
    a, b : float
        ``K/M`` and ``B/M``.
    g1 : float
        ``K P / M`` (4).
    c1, Ks : float
        Sliding-surface slope and switching gain.
    threshold : float
        ``σ μ / (L ‖c‖)``, the event-error level of rule (21).
    """

    __slots__ = ("a", "b", "g1", "c1", "Ks", "threshold", "P", "ap", "beta", "gamma")

    def __init__(self, params: BoucWenParams = PZS001, controller: ETSMC = ETSMC()):
        p = as_params(params)
        c = as_controller(controller)
        self.a = p.K / p.M
        self.b = p.B / p.M
        self.g1 = p.g1
        self.c1 = c.c1
        self.Ks = c.Ks
        self.threshold = c.trigger_threshold
        self.P = p.P
        self.ap = p.alpha * p.P
        self.beta = p.beta
        self.gamma = p.gamma


def _sign(s):
    """``sign(s)`` with ``sign(0) = 0``, for floats (fast path) and arrays."""
    if isinstance(s, np.ndarray):
        return np.sign(s)
    return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)


def sliding_variable(e1, e2, c1):
    """Sliding variable (7), ``s = cᵀ x̃ = c1 x̃1 + x̃2``.

    Parameters
    ----------
    e1, e2 : float or ndarray
        Tracking errors ``x̃1 = y - xd`` and ``x̃2 = ẏ - ẋd`` (5).
    c1 : float
        Surface slope.
    """
    return c1 * e1 + e2


def smc_law(e1, e2, h, xd, xd_dot, xd_ddot, k: LawConstants, *, switch=None):
    """The sliding-mode control law (8) (and (14) when evaluated at an event).

    ``u = -(1/g1) (cᵀ f(x̃) + Ks sign(s) - (K/M) h - ẍd - (K/M) xd - (B/M) ẋd)`` with
    ``f(x̃) = [x̃2, -(K/M) x̃1 - (B/M) x̃2]`` and ``sign(0) = 0``. ``switch`` replaces
    ``sign`` (e.g. ``lambda s: min(1, max(-1, s/φ))`` for a boundary-layer SMC).

    Parameters
    ----------
    e1, e2 : float or ndarray
        ``x̃1 = y - xd``, ``x̃2 = ẏ - ẋd``.
    h : float or ndarray
        Hysteresis state (for the ETSMC: just before the event).
    xd, xd_dot, xd_ddot : float or ndarray
        Reference and its derivatives.
    k : LawConstants
        Plant and controller constants.
    switch : callable, optional
        Switching function of ``s``; default ``sign`` with ``sign(0) = 0``.

    Returns
    -------
    u, s : float or ndarray
        Control voltage and sliding variable.

    Examples
    --------
    >>> from piezo_control.control import LawConstants, smc_law
    >>> k = LawConstants()
    >>> u, s = smc_law(-1.0, 0.0, 0.0, 1.0, 0.0, 0.0, k)   # step of 1 µm, plant at rest
    >>> s, round(u, 6) == round(k.Ks / k.g1, 6)
    (-0.5, True)
    """
    s = k.c1 * e1 + e2
    cf = k.c1 * e2 - k.a * e1 - k.b * e2
    sw = _sign(s) if switch is None else switch(s)
    u = -(cf + k.Ks * sw - k.a * h - xd_ddot - k.a * xd - k.b * xd_dot) / k.g1
    return u, s


def trigger_fired(e1_event, e2_event, e1, e2, k: LawConstants) -> bool:
    """Triggering rule (21): ``L ‖c‖ ‖x̃(t_i) - x̃(t)‖ >= σ μ``.

    Evaluated as ``‖x̃(t_i) - x̃(t)‖ >= σ μ / (L ‖c‖)`` (``k.threshold``), the form used by the
    exact engine's root finding, so every code path takes the same decision.
    """
    return math.hypot(e1_event - e1, e2_event - e2) >= k.threshold


# ----------------------------------------------------------------------------
# python-control blocks
# ----------------------------------------------------------------------------
def smc_controller(params: BoucWenParams = PZS001, controller: ETSMC = ETSMC(), *,
                   name="smc"):
    """Continuous sliding-mode controller (8) as a static ``ct.NonlinearIOSystem``.

    Parameters
    ----------
    params : BoucWenParams, optional
        The plant model the law is built on.
    controller : ETSMC, optional
        ``c1`` and ``Ks`` are used (the trigger settings are ignored).
    name : str, optional

    Returns
    -------
    control.NonlinearIOSystem
        ``dt = 0``, no states; inputs ``y, ydot, h, xd, xd_dot, xd_ddot``; outputs ``u, s``.
        Meant for loops with ``piezo_plant(actuator_tau=...)`` (see :func:`smc_loop`): the
        ``sign`` makes the loop chatter, and a continuous ODE solver needs a fast amplifier
        lag between them.
    """
    k = LawConstants(params, controller)
    block_name(name)

    def outfcn(t, x, u, prm):
        uu, s = smc_law(u[0] - u[3], u[1] - u[4], u[2], u[3], u[4], u[5], k)
        return np.array([uu, s])

    return ct.nlsys(None, outfcn, inputs=["y", "ydot", "h", *REFERENCE_INPUTS],
                    outputs=["u", "s"], name=name, dt=0)


def _etsmc_decision(x, inp, k: LawConstants):
    """Pure ETSMC sample logic shared by the block's output and update functions.

    ``x = [started, u_held, e1_event, e2_event, h_model]`` where ``h_model = h(t_k⁻)``;
    ``inp = [y, ydot, xd, xd_dot, xd_ddot]``. Returns ``(fire, u, s, e1, e2)``.
    """
    y, v, xd, xd1, xd2 = (float(w) for w in inp)
    e1, e2 = y - xd, v - xd1
    fire = x[0] < 0.5 or trigger_fired(float(x[2]), float(x[3]), e1, e2, k)
    if fire:
        u, _ = smc_law(e1, e2, float(x[4]), xd, xd1, xd2, k)
    else:
        u = float(x[1])
    return fire, u, k.c1 * e1 + e2, e1, e2


def etsmc_controller(params: BoucWenParams = PZS001, controller: ETSMC = ETSMC(), *, dt,
                     name="etsmc"):
    """Event-triggered sliding-mode controller (14) with trigger (21), sampled at ``dt``.

    The trigger is checked at every sample ``t_k = k dt``; when it fires (and at ``t = 0``)
    the law (14) is evaluated and its output held (zero-order hold) until the next event.

    Parameters
    ----------
    params : BoucWenParams, optional
        Plant model used by the law and by the internal hysteresis model.
    controller : ETSMC, optional
        ``c1, Ks, σ, μ, L``.
    dt : float
        Sampling period, s (> 0).
    name : str, optional

    Returns
    -------
    control.NonlinearIOSystem
        Discrete (``dt``). Inputs ``y, ydot, xd, xd_dot, xd_ddot``; outputs ``u`` (the held
        voltage), ``s`` (sliding variable at the sample), ``event`` (1 where the trigger
        fired). States ``started, u_held, e1_event, e2_event, h_model``: ``x̃(t_i)`` of the
        last event, the held voltage, and a Bouc-Wen model driven by the block's own output,
        which supplies ``h`` exactly under the zero-order hold (it must start from the
        plant's ``h``; both default to 0).

    Notes
    -----
    Output and update functions are pure and recompute the trigger decision from the
    state (python-control calls output functions several times per step, DESIGN fact 5).
    Connect it with :func:`~piezo_control.sampled_piezo_plant` of the same ``dt`` by signal
    names, e.g. ``ct.interconnect([plant, ctrl], inputs=["xd", "xd_dot", "xd_ddot"],
    outputs=["y", "u"])``, or use :func:`etsmc_loop`. python-control warns about the
    outputs left unconnected (``s``, ``event``, the plant's ``h``) unless they are listed
    in ``outputs`` or ``check_unused=False`` is given.

    Examples
    --------
    >>> import control as ct
    >>> from piezo_control import sampled_piezo_plant, etsmc_controller
    >>> loop = ct.interconnect([sampled_piezo_plant(dt=1e-4), etsmc_controller(dt=1e-4)],
    ...                        inputs=["xd", "xd_dot", "xd_ddot"], outputs=["y", "u"],
    ...                        check_unused=False)
    >>> loop.ninputs, loop.noutputs, loop.dt
    (3, 2, 0.0001)
    """
    k = LawConstants(params, controller)
    dt = positive("dt", dt)
    block_name(name)

    def outfcn(t, x, u, prm):
        fire, uu, s, _, _ = _etsmc_decision(x, u, k)
        return np.array([uu, s, 1.0 if fire else 0.0])

    def updfcn(t, x, u, prm):
        fire, uu, _, e1, e2 = _etsmc_decision(x, u, k)
        h_new = jump_scalar(float(x[4]), uu - float(x[1]), k.ap, k.beta, k.gamma)
        if fire:
            return np.array([1.0, uu, e1, e2, h_new])
        return np.array([1.0, uu, x[2], x[3], h_new])

    return ct.nlsys(updfcn, outfcn, inputs=["y", "ydot", *REFERENCE_INPUTS],
                    outputs=["u", "s", "event"],
                    states=["started", "u_held", "e1_event", "e2_event", "h_model"],
                    name=name, dt=dt)


def etsmc_loop(params: BoucWenParams = PZS001, controller: ETSMC = ETSMC(), *, dt,
               name="etsmc_loop"):
    """The standard sampled ETSMC loop: exact ZOH plant + :func:`etsmc_controller`.

    Returns
    -------
    control.InterconnectedSystem
        Inputs ``xd, xd_dot, xd_ddot``; outputs ``y, ydot, h, u, s, event``. Its states are
        the plant's four followed by the controller's five (all zero = at rest).

    Examples
    --------
    >>> import control as ct, numpy as np
    >>> from piezo_control import etsmc_loop, Step
    >>> loop = etsmc_loop(dt=1e-4)
    >>> t = np.arange(0, 0.01, 1e-4)
    >>> resp = ct.input_output_response(loop, t, Step(1.0).as_inputs(t))
    >>> int(resp.outputs[5].sum()) >= 1    # events fired
    True
    """
    plant = sampled_piezo_plant(params, dt=dt, name="plant")
    ctrl = etsmc_controller(params, controller, dt=dt, name="controller")
    return ct.interconnect([plant, ctrl], inputs=list(REFERENCE_INPUTS),
                           outputs=["y", "ydot", "h", "u", "s", "event"], name=name)


def smc_loop(params: BoucWenParams = PZS001, controller: ETSMC = ETSMC(), *,
             actuator_tau=1e-4, name="smc_loop"):
    """Continuous SMC loop: ``piezo_plant(actuator_tau)`` + :func:`smc_controller`.

    Returns
    -------
    control.InterconnectedSystem
        Inputs ``xd, xd_dot, xd_ddot``; outputs ``y, ydot, h, u, s``. Simulating it with
        ``ct.input_output_response`` is slow and stiff (the ``sign`` chatters; DESIGN fact 9);
        use ``solve_ivp_method="LSODA"`` or a tight ``max_step`` and check ``success``.
    """
    plant = piezo_plant(params, actuator_tau=actuator_tau, name="plant")
    ctrl = smc_controller(params, controller, name="controller")
    return ct.interconnect([plant, ctrl], inputs=list(REFERENCE_INPUTS),
                           outputs=["y", "ydot", "h", "u", "s"], name=name)
