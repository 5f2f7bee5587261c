"""Baseline controllers for an honest comparison with the ETSMC, and :func:`compare`.

Three digital (sampled at ``dt``, zero-order hold) baselines, each written once as a pure
per-sample *policy* (:mod:`piezo_control.engine.policy`) that serves both as a python-control
block and in the fast exact loop:

* :class:`PeriodicSMC` — the law (8) evaluated at every sample (time-triggered SMC); the
  law is :func:`piezo_control.controllers.smc.smc_law`, the same function the ETSMC uses;
* :class:`BoundaryLayerSMC` — (8) with ``sign(s)`` replaced by ``sat(s/φ)`` (the
  ``switch`` keyword of ``smc_law``), the classical chattering remedy;
* :class:`PIDInverse` — PID on the force term ``w = P u - h`` with a model feedforward,
  followed by an exact inverse of the Bouc-Wen element (:func:`invert_hysteresis`).

Like the ETSMC, each keeps its own model of the hysteresis (the stage's ``h`` is not
measured), driven by the voltage it commands, and clips its command to the actuator's
limits. :func:`~piezo_control.compare` runs them all on one reference.

The inverse of the hysteresis
-----------------------------
At a sample the voltage jumps from ``u_prev`` to ``u`` and ``h`` moves to
``J(h, u - u_prev)`` (the exact jump map, :ref:`exact-jump`), so the force term during the
hold is ``g(u) = P u - J(h, u - u_prev)``. Its slope is ``P - dh/du`` with
``dh/du = αP - β d h - γ|h|`` evaluated at the *new* ``h`` (``d = sign(u - u_prev)``);
on the invariant set ``|h| <= z0`` this lies in ``[P - k_max, P - k_min]``, positive when
``k_max < P`` (for Table 1 ``k_max = αP``). ``g`` is then continuous and strictly
increasing, so ``g(u) = w`` has exactly one root, bracketed by
``u_prev ± |g(u_prev) - w| / (P - k_max)``; it is found by Newton's method safeguarded by
bisection on that bracket. This is an *exact* inverse of the model (to 1e-12 V), not an
approximate inverse model.
"""

from __future__ import annotations

import control as ct

from .._validate import finite_result, integer, positive, real
from ..analysis.linear import pid_gains
from ..blocks.plant import PLANT_OUTPUTS, sampled_piezo_plant
from ..engine.policy import policy_block
from ..model.hysteresis import jump_scalar, slope, slope_bound
from ..model.params import (
    ETSMC,
    IDEAL_AMPLIFIER,
    PZS001,
    Actuator,
    BoucWenParams,
    as_controller,
    as_params,
    clip_voltage,
    model_block_params,
)
from .smc import LIMIT_KEYS, MODEL_KEYS, REFERENCE_INPUTS, LawConstants, law

#: The paper's Section IV design, the default everywhere (frozen, so safe to share).
_PAPER = ETSMC()

__all__ = [
    "PeriodicSMC",
    "BoundaryLayerSMC",
    "PIDInverse",
    "invert_hysteresis",
    "periodic_smc_controller",
    "boundary_layer_smc_controller",
    "pid_inverse_controller",
    "baseline_loop",
]


def _sat(x):
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


class _ModelPolicy:
    """What every baseline shares: a model, voltage limits and the held command.

    The last two state entries are ``u_held`` (the command of the previous sample) and
    ``h_model`` (the model's ``h(t_k⁻)``); :meth:`_hold` clips a command and advances the
    model by the exact jump map.
    """

    aux_label = "s"

    def __init__(self, model, actuator):
        self.model = as_params(model, "model")
        if actuator is None:
            actuator = IDEAL_AMPLIFIER
        if not isinstance(actuator, Actuator):
            raise TypeError(f"`actuator` must be an Actuator, got {type(actuator).__name__}")
        self.actuator = actuator
        self.u_min, self.u_max = actuator.u_min, actuator.u_max
        self._element = self.model.element

    def _hold(self, u, u_held, h_model):
        u = clip_voltage(u, self.u_min, self.u_max)
        return u, jump_scalar(h_model, u - u_held, *self._element)

    def _base_params(self) -> dict:
        prm = model_block_params(self.model)
        prm.update(u_min=self.u_min, u_max=self.u_max)
        return prm

    @staticmethod
    def _split(values):
        """``(model, rest, actuator)`` from block values ``model…, rest…, u_min, u_max``."""
        return (BoucWenParams(*values[:7]), values[7:-2],
                Actuator(u_min=values[-2], u_max=values[-1]))


class PeriodicSMC(_ModelPolicy):
    """Time-triggered SMC: the law (8) (``smc_law``) at every sample, held for ``dt``.

    ``h`` is the model's ``h(t_k⁻)``, the convention of the ETSMC (14).

    Parameters
    ----------
    params : BoucWenParams, optional
        The model the law uses.
    controller : ETSMC, optional
        ``c1`` and ``Ks`` are used.
    actuator : Actuator, optional
        Voltage limits of the command.
    """

    name = "periodic SMC"
    key = "periodic_smc"
    state_names = ("u_held", "h_model")
    param_keys = MODEL_KEYS + ("c1", "Ks") + LIMIT_KEYS

    def __init__(self, params: BoucWenParams = PZS001, controller: ETSMC = _PAPER, *,
                 actuator: Actuator | None = None):
        super().__init__(params, actuator)
        self.controller = as_controller(controller)
        self.k = LawConstants(self.model, self.controller)

    def initial_state(self, u0=0.0, h0=0.0):
        """``(u(0⁻), h0)``."""
        return (float(u0), float(h0))

    def _switch(self, s):
        return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)

    def step(self, state, y, ydot, xd, xd1, xd2):
        """One sample: ``(u, s, True, new_state)``."""
        u_held, h_model = state
        u, s = law(y - xd, ydot - xd1, h_model, xd, xd1, xd2, self.k,
                       switch=self._switch)
        u, h_next = self._hold(u, u_held, h_model)
        return u, s, True, (u, h_next)

    def block_params(self) -> dict:
        """Model, ``c1, Ks`` and limits as python-control ``params``."""
        prm = self._base_params()
        prm.update(c1=self.controller.c1, Ks=self.controller.Ks)
        return prm

    def with_block_params(self, values):
        """The same controller with the values of :attr:`param_keys`."""
        model, (c1, Ks), act = self._split(values)
        return type(self)(model, self.controller.replace(c1=c1, Ks=Ks), actuator=act)


class BoundaryLayerSMC(PeriodicSMC):
    """Boundary-layer SMC: (8) with ``sat(s/φ)`` in place of ``sign(s)``, at every sample.

    Parameters
    ----------
    params, controller, actuator : optional
        As for :class:`PeriodicSMC`.
    phi : float, optional
        Boundary-layer width (> 0); default the ETSMC band ``μ/L`` of (20), so both aim at
        the same accuracy in ``s``. Inside the layer the law gives ``ṡ ≈ -(Ks/φ) s``; the
        sampled loop needs ``Ks dt/φ < 2``.
    """

    name = "boundary-layer SMC"
    key = "boundary_layer_smc"
    param_keys = MODEL_KEYS + ("c1", "Ks", "phi") + LIMIT_KEYS

    def __init__(self, params: BoucWenParams = PZS001, controller: ETSMC = _PAPER, *,
                 phi=None, actuator: Actuator | None = None):
        c = as_controller(controller)
        super().__init__(params, c, actuator=actuator)
        self.phi = c.mu / c.L if phi is None else positive("phi", phi)
        self._inv = 1.0 / self.phi

    def _switch(self, s):
        return _sat(s * self._inv)

    def block_params(self) -> dict:
        """Model, ``c1, Ks, phi`` and limits as python-control ``params``."""
        prm = super().block_params()
        prm["phi"] = self.phi
        return prm

    def with_block_params(self, values):
        """The same controller with the values of :attr:`param_keys`."""
        model, (c1, Ks, phi), act = self._split(values)
        return type(self)(model, self.controller.replace(c1=c1, Ks=Ks), phi=phi,
                          actuator=act)


def invert_hysteresis(w, h, u_prev, params: BoucWenParams = PZS001, *, tol=1e-12,
                      maxiter=100):
    """The voltage ``u`` with ``P u - J(h, u - u_prev) = w`` (exact inverse, module notes).

    Parameters
    ----------
    w : float
        Desired force term ``P u - h`` during the next hold, µm.
    h : float
        Hysteresis state before the jump, ``h(t_k⁻)``.
    u_prev : float
        Voltage before the jump.
    params : BoucWenParams, optional
    tol : float, optional
        Tolerance on ``u``, V.
    maxiter : int, optional

    Returns
    -------
    float

    Raises
    ------
    TypeError
        If ``w``, ``h`` or ``u_prev`` is not a real number.
    ValueError
        If ``w``, ``h`` or ``u_prev`` is not finite, or ``k_max >= P`` (then ``g`` need not
        be monotone and the inverse need not exist).

    Examples
    --------
    >>> from piezo_control import PZS001, bouc_wen_jump
    >>> from piezo_control.controllers.baselines import invert_hysteresis
    >>> u = invert_hysteresis(0.5, 0.0, 0.0, PZS001)
    >>> round(PZS001.P * u - bouc_wen_jump(0.0, 0.0, u, PZS001), 12)
    0.5
    """
    p = as_params(params)
    w, h, u_prev = (real(f"`{name}`", v) for name, v in (("w", w), ("h", h), ("u_prev", u_prev)))
    u = _inverse(w, h, u_prev, p.P, *p.element, p.P - slope_bound(p),
                 real("`tol`", tol, positive=True), integer("maxiter", maxiter, minimum=1))
    return finite_result(u, f"`w`={w!r}, `h`={h!r}, `u_prev`={u_prev!r}")


def _inverse(w, h, u_prev, P, ap, beta, gamma, slope_min, tol=1e-12, maxiter=100):
    if not slope_min > 0:
        raise ValueError("the hysteresis cannot be inverted: P - k_max must be > 0, got "
                         f"{slope_min!r}")
    r0 = P * u_prev - h - w
    if r0 == 0.0:
        return u_prev
    width = abs(r0) / slope_min * (1.0 + 1e-9) + tol
    if r0 < 0:
        lo, hi = u_prev, u_prev + width
    else:
        lo, hi = u_prev - width, u_prev
    u = u_prev - r0 / P  # Newton from u_prev with the largest slope: stays in the bracket
    for _ in range(maxiter):
        hn = jump_scalar(h, u - u_prev, ap, beta, gamma)
        g = P * u - hn - w
        if g > 0:
            hi = u
        else:
            lo = u
        dg = P - slope(hn, 1.0 if u > u_prev else -1.0, ap, beta, gamma)
        un = u - g / dg if dg > 0 else 0.5 * (lo + hi)
        if not lo < un < hi:
            un = 0.5 * (lo + hi)
        if abs(un - u) <= tol or hi - lo <= tol:
            return un
        u = un
    return u


class PIDInverse(_ModelPolicy):
    """PID with model feedforward on ``w = P u - h``, then the exact hysteresis inverse.

    ``w_k = xd + (B/K) ẋd + (M/K) ẍd - Kp x̃1 - Ki I_k - Kd x̃2`` (``I_{k+1} = I_k + dt x̃1``)
    and ``u_k = invert_hysteresis(w_k, h(t_k⁻), u_{k-1})`` with the model's ``h``. The
    feedforward inverts the mechanics ``M ÿ + B ẏ + K y = K w``; the gains default to
    :func:`~piezo_control.pid_gains` (three poles at -100 rad/s).

    Parameters
    ----------
    params : BoucWenParams, optional
        The model.
    dt : float
        Sampling period (for the integral), s.
    gains : dict, optional
        ``{"Kp", "Ki", "Kd"}``.
    actuator : Actuator, optional
        Voltage limits of the command.
    """

    name = "PID + inverse"
    key = "pid_inverse"
    aux_label = "w"
    state_names = ("integral", "u_held", "h_model")
    param_keys = MODEL_KEYS + ("Kp", "Ki", "Kd") + LIMIT_KEYS

    def __init__(self, params: BoucWenParams = PZS001, *, dt, gains=None,
                 actuator: Actuator | None = None):
        super().__init__(params, actuator)
        p = self.model
        self.dt = positive("dt", dt)
        if gains is not None and not isinstance(gains, dict):
            raise TypeError(f"`gains` must be a dict with Kp, Ki, Kd, got {gains!r}")
        g = pid_gains(p) if gains is None else gains
        missing = [k for k in ("Kp", "Ki", "Kd") if k not in g]
        if missing:
            raise ValueError(f"`gains` lacks {', '.join(missing)}")
        self.gains = {key: real(f"`gains[{key!r}]`", g[key]) for key in ("Kp", "Ki", "Kd")}
        self._c = (p.P, *p.element, p.P - slope_bound(p))
        self._ff = (p.B / p.K, p.M / p.K)

    def initial_state(self, u0=0.0, h0=0.0):
        """``(0, u(0⁻), h0)``: no integral yet."""
        return (0.0, float(u0), float(h0))

    def step(self, state, y, ydot, xd, xd1, xd2):
        """One sample: ``(u, w, True, new_state)``."""
        integral, u_held, h_model = state
        e1, e2 = y - xd, ydot - xd1
        g = self.gains
        w = (xd + self._ff[0] * xd1 + self._ff[1] * xd2
             - g["Kp"] * e1 - g["Ki"] * integral - g["Kd"] * e2)
        u, h_next = self._hold(_inverse(w, h_model, u_held, *self._c), u_held, h_model)
        return u, w, True, (integral + self.dt * e1, u, h_next)

    def block_params(self) -> dict:
        """Model, gains and limits as python-control ``params``."""
        prm = self._base_params()
        prm.update(self.gains)
        return prm

    def with_block_params(self, values):
        """The same controller with the values of :attr:`param_keys`."""
        model, (kp, ki, kd), act = self._split(values)
        return type(self)(model, dt=self.dt, gains={"Kp": kp, "Ki": ki, "Kd": kd},
                          actuator=act)


# ----------------------------------------------------------------------------
# python-control blocks
# ----------------------------------------------------------------------------
def periodic_smc_controller(params: BoucWenParams = PZS001, controller: ETSMC = _PAPER, *,
                            dt, actuator: Actuator | None = None, name="periodic_smc"):
    """Time-triggered SMC (8) as a discrete python-control block.

    Returns
    -------
    control.NonlinearIOSystem
        Discrete (``dt``); states ``u_held, h_model``; inputs ``y, ydot, xd, xd_dot,
        xd_ddot``; outputs ``u, s, event``; ``params`` as :attr:`PeriodicSMC.param_keys`.
        Connect with :func:`~piezo_control.sampled_piezo_plant` (same ``dt``) by signal
        names, or use :func:`baseline_loop`.

    Examples
    --------
    >>> from piezo_control.controllers.baselines import periodic_smc_controller
    >>> ctrl = periodic_smc_controller(dt=1e-4)
    >>> ctrl.input_labels, ctrl.output_labels
    (['y', 'ydot', 'xd', 'xd_dot', 'xd_ddot'], ['u', 's', 'event'])
    """
    return policy_block(PeriodicSMC(params, controller, actuator=actuator), dt=dt, name=name)


def boundary_layer_smc_controller(params: BoucWenParams = PZS001,
                                  controller: ETSMC = _PAPER, *, dt, phi=None,
                                  actuator: Actuator | None = None,
                                  name="boundary_layer_smc"):
    """Boundary-layer SMC (``sat(s/φ)`` in (8)) as a discrete python-control block.

    Returns
    -------
    control.NonlinearIOSystem
        As :func:`periodic_smc_controller`, with the extra parameter ``phi``.
    """
    return policy_block(BoundaryLayerSMC(params, controller, phi=phi, actuator=actuator),
                        dt=dt, name=name)


def pid_inverse_controller(params: BoucWenParams = PZS001, *, dt, gains=None,
                           actuator: Actuator | None = None, name="pid_inverse"):
    """PID + exact inverse-hysteresis feedforward as a discrete python-control block.

    Returns
    -------
    control.NonlinearIOSystem
        Discrete (``dt``); states ``integral, u_held, h_model``; inputs ``y, ydot, xd,
        xd_dot, xd_ddot``; outputs ``u, w, event``.
    """
    return policy_block(PIDInverse(params, dt=dt, gains=gains, actuator=actuator), dt=dt,
                        name=name)


def baseline_loop(controller_block, params: BoucWenParams = PZS001, *, name=None):
    """Close a controller block with the exact sampled stage of the same ``dt``.

    Parameters
    ----------
    controller_block : control.NonlinearIOSystem
        One of the blocks above (or :func:`~piezo_control.etsmc_controller`).
    params : BoucWenParams, optional
        The stage.

    Returns
    -------
    control.InterconnectedSystem
        Inputs ``xd, xd_dot, xd_ddot``; outputs ``y, ydot, h, u`` and the controller's second
        output (``s`` or ``w``); states: the plant's four
        (``position, velocity, hysteresis, u_hold``) then the controller's.

    Examples
    --------
    >>> import control as ct, numpy as np
    >>> from piezo_control.model.reference import Step
    >>> from piezo_control.controllers.baselines import baseline_loop, periodic_smc_controller
    >>> loop = baseline_loop(periodic_smc_controller(dt=1e-4))
    >>> t = np.arange(0, 0.005, 1e-4)
    >>> r = ct.input_output_response(loop, t, Step(1.0).as_inputs(t))
    >>> r.outputs.shape
    (5, 50)
    """
    plant = sampled_piezo_plant(params, dt=controller_block.dt, name="plant")
    aux = controller_block.output_labels[1]
    return ct.interconnect([plant, controller_block], inputs=list(REFERENCE_INPUTS),
                           outputs=[*PLANT_OUTPUTS, "u", aux], check_unused=False,
                           name=name or f"{controller_block.name}_loop")
