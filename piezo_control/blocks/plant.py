"""The piezo stage as python-control blocks, and its small-signal (branch) linearisation.

Three models of the same plant, (1)–(2):

* :func:`piezo_plant` — continuous time (``dt = 0``). python-control gives an ``nlsys``
  only ``(t, x, u, params)``, never ``u'`` (:ref:`exact-input-rate`), so either ``udot``
  is an input, or the voltage amplifier is modelled as a first-order lag ``v' = (u - v)/tau`` whose
  output ``v`` drives the stack and whose rate ``v'`` drives ``h``.
* :func:`sampled_piezo_plant` — discrete time (``dt > 0``), *exact* for a zero-order-hold
  input: at each sample the voltage jumps (the jump map of
  :func:`~piezo_control.bouc_wen_jump`), then the mechanics flow in closed form.
* :func:`small_signal_tf` — the linear transfer function on a loading or unloading branch.

State names differ from output names (``position`` vs ``y``) so that
``TimeResponseData.to_pandas`` keeps both (:ref:`exact-state-names`).
"""

from __future__ import annotations

import functools
import math
import numbers

import control as ct
import numpy as np

from .._validate import block_name, finite_result, positive, real
from ..engine.built import (
    built_measured,
    built_sample,
    dac_voltage,
    delay_split,
    oscillator_rows,
)
from ..engine.stage import Stage, zoh_step
from ..model._mechanics import mechanics
from ..model.hysteresis import rate, slope
from ..model.params import PZS001, BoucWenParams, as_actuator, as_params

__all__ = ["piezo_plant", "sampled_piezo_plant", "small_signal_tf", "branch_slope", "zoh_step",
           "PLANT_OUTPUTS"]

#: Output names shared by every plant block.
PLANT_OUTPUTS = ("y", "ydot", "h")

_FIELDS = ("M", "B", "K", "P", "alpha", "beta", "gamma")


@functools.lru_cache(maxsize=64)
def _resolved(values: tuple) -> BoucWenParams:
    return BoucWenParams(*values)


def _from_call(params: dict) -> BoucWenParams:
    """The parameter set for one call of an update/output function.

    python-control merges the block's default ``params`` with any given to
    ``input_output_response(..., params=...)``; the result is validated once and cached.
    """
    return _resolved(tuple(float(params[k]) for k in _FIELDS))


@functools.lru_cache(maxsize=64)
def _no_built(value):
    """``value`` (params or actuator), refused with modes, a slew limit, a delay or a
    converter resolution: the continuous block does not model them (the sampled block
    :func:`sampled_piezo_plant` does, as :func:`~piezo_control.simulate`)."""
    if getattr(value, "modes", ()):
        raise ValueError("the continuous-time block piezo_plant does not model "
                         "BoucWenParams.modes; use sampled_piezo_plant(..., dt=...) or "
                         "simulate(..., trigger='periodic')")
    return value


def _tau_from_call(value):
    """``actuator_tau`` as given to the block or to ``input_output_response(params=...)``."""
    return positive("actuator_tau", value)


def piezo_plant(params: BoucWenParams = PZS001, *, actuator_tau=None, name="piezo"):
    """Continuous-time Bouc-Wen piezo stage (1)–(2) as a ``ct.NonlinearIOSystem``.

    Parameters
    ----------
    params : BoucWenParams, optional
        Plant parameters (default :data:`~piezo_control.PZS001`). They become the block's
        python-control ``params``, so ``ct.input_output_response(..., params={"K": ...})``
        overrides them for one simulation.
    actuator_tau : float, optional
        Time constant of a first-order amplifier lag ``v' = (u - v)/tau``. If omitted the
        block has inputs ``u`` and ``udot`` (the user supplies the voltage rate); if given it
        has the single input ``u`` and an extra state ``amplifier`` (= ``v``). For sliding
        mode control the lag must be fast (``tau <= 1e-4`` s, :ref:`exact-input-rate`).
    name : str, optional
        System name used by ``ct.interconnect``.

    Returns
    -------
    control.NonlinearIOSystem
        ``dt = 0``; states ``position, velocity, hysteresis`` (+ ``amplifier``);
        outputs ``y`` (µm), ``ydot`` (µm/s), ``h`` (µm).

    Raises
    ------
    TypeError, ValueError
        For a wrong ``params`` type or a non-positive ``actuator_tau``.

    Notes
    -----
    Without the lag, ``M y'' + B y' + K y = K (P u - h)`` and ``h' = alpha P u' - beta |u'| h
    - gamma u' |h|`` with ``u' = udot``. With the lag, ``u`` is replaced by ``v`` in both.
    ``ct.linearize`` on this block differentiates ``|u'|`` one-sidedly at ``u' = 0``
    (:ref:`exact-branches`); use :func:`small_signal_tf` for a branch-explicit linear model.

    Examples
    --------
    >>> import control as ct, numpy as np
    >>> from piezo_control import piezo_plant
    >>> sys = piezo_plant(actuator_tau=1e-4)
    >>> sys.input_labels, sys.output_labels
    (['u'], ['y', 'ydot', 'h'])
    """
    p = _no_built(as_params(params))
    block_name(name)
    states = ["position", "velocity", "hysteresis"]
    if actuator_tau is None:
        def updfcn(t, x, u, prm):
            q = _from_call(prm)
            y, v, h = x[0], x[1], x[2]
            uu, ud = u[0], u[1]
            return np.array([v, mechanics(q).acceleration(y, v, q.P * uu - h),
                             rate(h, ud, *q.element)])

        inputs = ["u", "udot"]
    else:
        tau = positive("actuator_tau", actuator_tau)
        states.append("amplifier")

        def updfcn(t, x, u, prm):
            q = _from_call(prm)
            y, v, h, va = x[0], x[1], x[2], x[3]
            vdot = (u[0] - va) / _tau_from_call(prm["actuator_tau"])
            return np.array([v, mechanics(q).acceleration(y, v, q.P * va - h),
                             rate(h, vdot, *q.element),
                             vdot])

        inputs = ["u"]

    def outfcn(t, x, u, prm):
        return np.array([x[0], x[1], x[2]])

    prm = p.as_dict()
    if actuator_tau is not None:
        prm["actuator_tau"] = tau
    return ct.nlsys(updfcn, outfcn, states=states, inputs=inputs, outputs=list(PLANT_OUTPUTS),
                    params=prm, name=name, dt=0)


def sampled_piezo_plant(params: BoucWenParams = PZS001, *, dt, actuator=None, name="piezo"):
    """Discrete-time piezo stage, exact for a zero-order-hold voltage (:ref:`exact-zoh`).

    Parameters
    ----------
    params : BoucWenParams, optional
        Plant parameters (default :data:`~piezo_control.PZS001`).
    dt : float
        Sampling period in s (> 0).
    actuator : Actuator, optional
        The amplifier: its limits saturate the input, its lag ``tau`` filters it exactly
        (:ref:`exact-amplifier-lag`); its slew limit, transport delay and converter step
        (the stage as built, :ref:`exact-stage-built`) too. Default: ideal.
    name : str, optional
        System name used by ``ct.interconnect``.

    Returns
    -------
    control.NonlinearIOSystem
        ``dt = dt``; input ``u``; outputs ``y, ydot, h``; states ``position, velocity,
        hysteresis, u_hold`` (``amplifier``, the stack voltage, with a lag). The state at
        sample ``k`` is ``[y(t_k), y'(t_k), h(t_k^-), u_{k-1}]``, so the outputs at ``k``
        depend on ``u[0..k-1]`` only (no direct feed-through) and the initial state ``0``
        means ``u(0^-) = 0``. Its ``params`` are the seven Bouc-Wen parameters (and
        ``actuator_tau``), overridable per simulation. For the stage as built (``params``
        with :attr:`~piezo_control.BoucWenParams.modes`, or an actuator with a slew limit,
        a delay or a converter step) the states are the mechanics' own ``position,
        velocity``, ``hysteresis``, ``amplifier``, ``mode{i}, mode{i}_rate`` of each mode
        and the commands still on their way to the amplifier, ``pending0..pending{m}``
        (``delay = m dt + r``, ``0 <= r < dt``); the output ``y`` is ``position + Σ
        mode{i}`` (and ``ydot`` likewise), the step the sampled engine's
        (:class:`~piezo_control.engine.built.BuiltStage`).

    Notes
    -----
    At ``t_k`` the input jumps from ``u_{k-1}`` to ``u_k``; the rate-independent element
    moves ``h`` by the exact jump map, ``h_k^+ = J(h, u_{k-1}, u_k)``; over ``[t_k, t_k +
    dt)`` the force term ``w = P u_k - h_k^+`` is constant and
    ``[y, y'](t_{k+1}) = Ad [y, y'](t_k) + Bd w`` with the exact ``Ad = exp(A dt)``.
    No approximation is made, so this block agrees with a tightly integrated continuous
    plant driven by the same held voltage. With a lag the step is
    :meth:`piezo_control.engine.stage.Stage.zoh`, the one the engine uses.

    Examples
    --------
    >>> import control as ct, numpy as np
    >>> from piezo_control import sampled_piezo_plant
    >>> plant = sampled_piezo_plant(dt=1e-4)
    >>> t = np.arange(0, 0.05, 1e-4)
    >>> resp = ct.input_output_response(plant, t, 50.0 * np.ones_like(t))
    >>> resp.outputs.shape
    (3, 500)
    """
    from ..engine.policy import finite_inputs

    p = as_params(params)
    dt = positive("dt", dt)
    block_name(name)
    actuator = as_actuator(actuator)
    if p.modes or actuator.built:
        return _sampled_built_plant(p, dt, actuator, name)
    clip = actuator.clip
    prm = p.as_dict()
    if actuator.tau is not None:
        prm["actuator_tau"] = actuator.tau

    @functools.lru_cache(maxsize=64)
    def stage_step(q, tau):
        return Stage(q, tau=tau).zoh(dt)

    def updfcn(t, x, u, prm):
        tau = None if actuator.tau is None else _tau_from_call(prm["actuator_tau"])
        (uk,) = finite_inputs(name, ("u",), u)
        y, v, h, vs, _ = stage_step(_from_call(prm), tau)(
            float(x[0]), float(x[1]), float(x[2]), float(x[3]), clip(uk), t)
        return np.array([y, v, h, vs])

    def outfcn(t, x, u, prm):
        return np.array([x[0], x[1], x[2]])

    last = "u_hold" if actuator.tau is None else "amplifier"
    return ct.nlsys(updfcn, outfcn, states=["position", "velocity", "hysteresis", last],
                    inputs=["u"], outputs=list(PLANT_OUTPUTS), params=prm, name=name, dt=dt)


def _sampled_built_plant(p, dt, actuator, name):
    """:func:`sampled_piezo_plant` of the stage as built (modes, slew, delay, converter).

    The state the sampled engine's :class:`~piezo_control.engine.built.BuiltStage` keeps
    inside its step is the block's state here: the mechanics' own ``position, velocity``,
    ``hysteresis``, the stack voltage ``amplifier``, each mode's ``mode{i}, mode{i}_rate``
    and the ``m + 1`` commands still on their way to the amplifier (``pending{j}``, the
    oldest first; ``delay = m dt + r``). A step appends the converter's output of the
    clipped input to the queue and holds the amplifier input at the oldest until ``r``,
    then at the next (:func:`~piezo_control.engine.built.built_sample`, the engine's own
    function).
    """
    from ..engine.policy import finite_inputs

    clip = actuator.clip
    m, r = delay_split(actuator.delay, dt)
    tau0 = 0.0 if actuator.tau is None else actuator.tau
    S = math.inf if actuator.slew_rate is None else actuator.slew_rate
    qd = 0.0 if actuator.dac_step is None else actuator.dac_step
    n_modes = len(p.modes)
    i_mode, i_queue = 4, 4 + 2 * n_modes
    prm = p.as_dict()
    if actuator.tau is not None:
        prm["actuator_tau"] = actuator.tau

    @functools.lru_cache(maxsize=64)
    def rows(q):
        osc = oscillator_rows(q.replace(modes=p.modes))
        return osc, max(math.sqrt(row[1]) for row in osc)

    def updfcn(t, x, u, prm):
        q = _from_call(prm)
        tau = tau0 if actuator.tau is None else _tau_from_call(prm["actuator_tau"])
        osc, w_max = rows(q)
        (uk,) = finite_inputs(name, ("u",), u)
        queue = [float(v) for v in x[i_queue:i_queue + m + 1]] + [dac_voltage(clip(uk), qd)]
        z = [[float(x[0]), float(x[1])]] + [[float(x[i_mode + 2 * i]),
                                              float(x[i_mode + 2 * i + 1])]
                                             for i in range(n_modes)]
        ap, beta, gamma = q.element
        h, vs = built_sample(z, float(x[2]), float(x[3]), queue[0], queue[1], dt, r, tau, S,
                             q.P, ap, beta, gamma, osc, w_max)
        return np.array([z[0][0], z[0][1], h, vs, *(c for row in z[1:] for c in row),
                         *queue[1:]])

    def outfcn(t, x, u, prm):
        z = [[x[0], x[1]]] + [[x[i_mode + 2 * i], x[i_mode + 2 * i + 1]]
                              for i in range(n_modes)]
        return np.array([*built_measured(z), x[2]])

    states = (["position", "velocity", "hysteresis", "amplifier"]
              + [f"mode{i}{suffix}" for i in range(n_modes) for suffix in ("", "_rate")]
              + [f"pending{j}" for j in range(m + 1)])
    return ct.nlsys(updfcn, outfcn, states=states, inputs=["u"], outputs=list(PLANT_OUTPUTS),
                    params=prm, name=name, dt=dt)


def branch_slope(params: BoucWenParams = PZS001, *, h0=0.0, branch=1):
    """``k_h = dh/du`` on a branch: ``alpha P - beta·branch·h0 - gamma |h0|`` (from (2)).

    Parameters
    ----------
    params : BoucWenParams, optional
    h0 : float, optional
        Hysteresis state at the operating point.
    branch : {+1, -1}, optional
        ``+1`` loading (``u' > 0``), ``-1`` unloading (``u' < 0``).
    """
    p = as_params(params)
    if isinstance(branch, (bool, np.bool_)) or not isinstance(branch, numbers.Real) \
            or branch not in (1, -1):
        raise ValueError(f"`branch` must be +1 (loading) or -1 (unloading), got {branch!r}")
    h0 = real("`h0`", h0)
    return finite_result(slope(h0, branch, *p.element), f"`h0`={h0!r}")


def small_signal_tf(params: BoucWenParams = PZS001, *, h0=0.0, branch=1, name=None):
    """Small-signal transfer function from ``u`` to ``y`` on one hysteresis branch.

    ``G(s) = K (P - k_h) / (M s² + B s + K)``, ``k_h = alpha P - beta·branch·h0 - gamma |h0|``.

    Parameters
    ----------
    params : BoucWenParams, optional
        Plant parameters (default :data:`~piezo_control.PZS001`).
    h0 : float, optional
        Hysteresis state at the operating point.
    branch : {+1, -1}, optional
        ``+1`` for the loading branch (``u' > 0``), ``-1`` for unloading (``u' < 0``).
    name : str, optional
        System name; default ``"loading"`` or ``"unloading"`` (used in plot legends).

    Returns
    -------
    control.TransferFunction
        Continuous-time, input ``u``, output ``y``. Its DC gain ``P - k_h`` is the local slope
        ``dy/du`` of the quasi-static loop ``y = P u - h(u)``.

    Raises
    ------
    ValueError
        If ``branch`` is not ±1 or ``h0`` is not finite.

    Notes
    -----
    On a branch ``h`` follows the voltage with ``dh/du = k_h`` (rate independence, (2)
    divided by ``u'``), so small variations give ``δh = k_h δu`` and (1) yields ``G``.

    How it relates to ``ct.linearize(piezo_plant(), x0, [u0, udot0])``: that linearisation
    has the two inputs ``u`` and ``udot``; its ``h`` row is ``δh' = -λ δh + k_h δudot`` with
    ``λ = beta |udot0| + gamma udot0 sign(h0)``, and ``k_h`` evaluated on the branch
    ``sign(udot0)``. Substituting ``δudot = s δu`` gives ``K/(M s² + B s + K)·(P - k_h
    s/(s + λ))``, which tends to ``G`` as ``udot0 → 0`` (``λ → 0``) from the chosen side. At
    exactly ``udot0 = 0`` python-control's one-sided forward difference silently picks the
    loading branch for the ``udot`` column (:ref:`exact-branches`); this function makes the branch
    explicit instead.

    Examples
    --------
    >>> import control as ct
    >>> from piezo_control import small_signal_tf, PZS001
    >>> G = small_signal_tf(PZS001, branch=+1)
    >>> round(float(ct.dcgain(G)), 6) == round(PZS001.P * (1 - PZS001.alpha), 6)
    True
    """
    p = as_params(params)
    kh = branch_slope(p, h0=h0, branch=branch)
    block_name(name)
    if name is None:
        name = "loading" if branch == 1 else "unloading"
    return ct.tf([p.K * (p.P - kh)], [p.M, p.B, p.K], inputs="u", outputs="y", name=name)
