"""Baseline controllers for an honest comparison with the ETSMC, and :func:`compare`.

Three digital (sampled at ``dt``, zero-order hold) baselines, each written once as a pure
per-sample *policy* (:mod:`piezo_control._sampled`) that serves both as a python-control
block and in the fast exact loop:

* :class:`PeriodicSMC` — the law (8) evaluated at every sample (time-triggered SMC); the
  law is :func:`piezo_control.control.smc_law`, the same function the ETSMC uses;
* :class:`BoundaryLayerSMC` — (8) with ``sign(s)`` replaced by ``sat(s/φ)`` (the
  ``switch`` keyword of ``smc_law``), the classical chattering remedy;
* :class:`PIDInverse` — PID on the force term ``w = P u - h`` with a model feedforward,
  followed by an exact inverse of the Bouc-Wen element (:func:`invert_hysteresis`).

:func:`compare` runs the ETSMC (exact event-driven engine and its sampled version) and the
baselines on the same reference and tabulates RMSE, maximum error, settling time, number of
control updates and total variation of ``u``.

The inverse of the hysteresis
-----------------------------
At a sample the voltage jumps from ``u_prev`` to ``u`` and ``h`` moves to
``J(h, u - u_prev)`` (the exact jump map, DESIGN fact 2), so the force term during the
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

import math
import numbers

import control as ct
import numpy as np

from ._sampled import policy_block, run_sampled
from ._validate import as_controller, as_params, positive
from .control import REFERENCE_INPUTS, LawConstants, smc_law
from .hysteresis import jump_scalar, slope_bound
from .linear import pid_gains
from .metrics import settling_time
from .params import ETSMC, PZS001, BoucWenParams
from .plant import sampled_piezo_plant
from .reference import Reference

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
    "Comparison",
    "compare",
]


def _sat(x):
    return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)


class PeriodicSMC:
    """Time-triggered SMC: the law (8) (``smc_law``) at every sample, held for ``dt``.

    ``h`` is the plant's ``h(t_k⁻)``, the convention of the ETSMC (14).
    """

    name = "periodic SMC"
    aux_label = "s"
    state_names = ()
    initial = ()

    def __init__(self, params: BoucWenParams = PZS001, controller: ETSMC = _PAPER):
        self.k = LawConstants(params, controller)

    def step(self, state, y, ydot, h, xd, xd1, xd2):
        u, s = smc_law(y - xd, ydot - xd1, h, xd, xd1, xd2, self.k)
        return u, s, ()


class BoundaryLayerSMC(PeriodicSMC):
    """Boundary-layer SMC: (8) with ``sat(s/φ)`` in place of ``sign(s)``, at every sample.

    Parameters
    ----------
    params, controller : optional
    phi : float, optional
        Boundary-layer width (> 0); default the ETSMC band ``μ/L`` of (20), so both aim at
        the same accuracy in ``s``. Inside the layer the law gives ``ṡ ≈ -(Ks/φ) s``; the
        sampled loop needs ``Ks dt/φ < 2``.
    """

    name = "boundary-layer SMC"

    def __init__(self, params: BoucWenParams = PZS001, controller: ETSMC = _PAPER, *,
                 phi=None):
        c = as_controller(controller)
        super().__init__(params, c)
        self.phi = c.mu / c.L if phi is None else positive("phi", phi)
        inv = 1.0 / self.phi
        self._switch = lambda s: _sat(s * inv)

    def step(self, state, y, ydot, h, xd, xd1, xd2):
        u, s = smc_law(y - xd, ydot - xd1, h, xd, xd1, xd2, self.k, switch=self._switch)
        return u, s, ()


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
    ValueError
        If ``k_max >= P`` (then ``g`` need not be monotone and the inverse need not exist).

    Examples
    --------
    >>> from piezo_control import PZS001, bouc_wen_jump
    >>> from piezo_control.baselines import invert_hysteresis
    >>> u = invert_hysteresis(0.5, 0.0, 0.0, PZS001)
    >>> round(PZS001.P * u - bouc_wen_jump(0.0, 0.0, u, PZS001), 12)
    0.5
    """
    p = as_params(params)
    return _inverse(float(w), float(h), float(u_prev), p.P, p.alpha * p.P, p.beta, p.gamma,
                    p.P - slope_bound(p), tol, maxiter)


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
        d = 1.0 if u > u_prev else -1.0
        slope = P - (ap - beta * d * hn - gamma * abs(hn))
        un = u - g / slope if slope > 0 else 0.5 * (lo + hi)
        if not lo < un < hi:
            un = 0.5 * (lo + hi)
        if abs(un - u) <= tol or hi - lo <= tol:
            return un
        u = un
    return u


class PIDInverse:
    """PID with model feedforward on ``w = P u - h``, then the exact hysteresis inverse.

    ``w_k = xd + (B/K) ẋd + (M/K) ẍd - Kp x̃1 - Ki I_k - Kd x̃2`` (``I_{k+1} = I_k + dt x̃1``)
    and ``u_k = invert_hysteresis(w_k, h(t_k⁻), u_{k-1})``. The feedforward inverts the
    mechanics ``M ÿ + B ẏ + K y = K w``; the gains default to
    :func:`~piezo_control.analysis.pid_gains` (three poles at -100 rad/s).

    Parameters
    ----------
    params : BoucWenParams, optional
    dt : float
        Sampling period (for the integral), s.
    gains : dict, optional
        ``{"Kp", "Ki", "Kd"}``.
    """

    name = "PID + inverse"
    aux_label = "w"
    state_names = ("integral", "u_last")
    initial = (0.0, 0.0)

    def __init__(self, params: BoucWenParams = PZS001, *, dt, gains=None):
        p = as_params(params)
        self.dt = positive("dt", dt)
        g = pid_gains(p) if gains is None else dict(gains)
        for key in ("Kp", "Ki", "Kd"):
            v = g.get(key)
            if isinstance(v, bool) or not isinstance(v, numbers.Real) or not math.isfinite(v):
                raise ValueError(f"`gains[{key!r}]` must be a finite real number, got {v!r}")
        self.gains = g
        self._c = (p.P, p.alpha * p.P, p.beta, p.gamma, p.P - slope_bound(p))
        self._ff = (p.B / p.K, p.M / p.K)

    def step(self, state, y, ydot, h, xd, xd1, xd2):
        integral, u_last = state
        e1, e2 = y - xd, ydot - xd1
        g = self.gains
        w = (xd + self._ff[0] * xd1 + self._ff[1] * xd2
             - g["Kp"] * e1 - g["Ki"] * integral - g["Kd"] * e2)
        u = _inverse(w, h, u_last, *self._c)
        return u, w, (integral + self.dt * e1, u)


# ----------------------------------------------------------------------------
# python-control blocks
# ----------------------------------------------------------------------------
def periodic_smc_controller(params: BoucWenParams = PZS001, controller: ETSMC = _PAPER, *,
                            dt, name="periodic_smc"):
    """Time-triggered SMC (8) as a discrete python-control block.

    Returns
    -------
    control.NonlinearIOSystem
        Discrete (``dt``), no states; inputs ``y, ydot, h, xd, xd_dot, xd_ddot``; outputs
        ``u, s``. Connect with :func:`~piezo_control.sampled_piezo_plant` (same ``dt``) by
        signal names, or use :func:`baseline_loop`.

    Examples
    --------
    >>> from piezo_control.baselines import periodic_smc_controller
    >>> ctrl = periodic_smc_controller(dt=1e-4)
    >>> ctrl.input_labels, ctrl.output_labels
    (['y', 'ydot', 'h', 'xd', 'xd_dot', 'xd_ddot'], ['u', 's'])
    """
    return policy_block(PeriodicSMC(params, controller), dt=dt, name=name)


def boundary_layer_smc_controller(params: BoucWenParams = PZS001,
                                  controller: ETSMC = _PAPER, *, dt, phi=None,
                                  name="boundary_layer_smc"):
    """Boundary-layer SMC (``sat(s/φ)`` in (8)) as a discrete python-control block.

    Returns
    -------
    control.NonlinearIOSystem
        As :func:`periodic_smc_controller`.
    """
    return policy_block(BoundaryLayerSMC(params, controller, phi=phi), dt=dt, name=name)


def pid_inverse_controller(params: BoucWenParams = PZS001, *, dt, gains=None,
                           name="pid_inverse"):
    """PID + exact inverse-hysteresis feedforward as a discrete python-control block.

    Returns
    -------
    control.NonlinearIOSystem
        Discrete (``dt``); states ``integral, u_last``; inputs ``y, ydot, h, xd, xd_dot,
        xd_ddot``; outputs ``u, w``.
    """
    return policy_block(PIDInverse(params, dt=dt, gains=gains), dt=dt, name=name)


def baseline_loop(controller_block, params: BoucWenParams = PZS001, *, name=None):
    """Close a baseline block with the exact sampled plant of the same ``dt``.

    Parameters
    ----------
    controller_block : control.NonlinearIOSystem
        One of the blocks above.
    params : BoucWenParams, optional

    Returns
    -------
    control.InterconnectedSystem
        Inputs ``xd, xd_dot, xd_ddot``; outputs ``y, ydot, h, u`` and the controller's second
        output (``s`` or ``w``); states: the plant's four
        (``position, velocity, hysteresis, u_hold``) then the controller's.

    Examples
    --------
    >>> import control as ct, numpy as np
    >>> from piezo_control.reference import Step
    >>> from piezo_control.baselines import baseline_loop, periodic_smc_controller
    >>> loop = baseline_loop(periodic_smc_controller(dt=1e-4))
    >>> t = np.arange(0, 0.005, 1e-4)
    >>> r = ct.input_output_response(loop, t, Step(1.0).as_inputs(t))
    >>> r.outputs.shape
    (5, 50)
    """
    plant = sampled_piezo_plant(params, dt=controller_block.dt, name="plant")
    aux = controller_block.output_labels[1]
    return ct.interconnect([plant, controller_block], inputs=list(REFERENCE_INPUTS),
                           outputs=["y", "ydot", "h", "u", aux],
                           name=name or f"{controller_block.name}_loop")


# ----------------------------------------------------------------------------
# comparison
# ----------------------------------------------------------------------------
class Comparison:
    """Result of :func:`compare`.

    Attributes
    ----------
    rows : dict
        Controller name → ``{"rmse", "max_error", "settling_time", "updates",
        "total_variation_u", "success"}`` (errors in µm, times in s, variation in V).
    responses : dict
        Controller name → its response (``EventResponse`` or ``SampledResponse``).
    reference, T, dt : the common setting.

    ``str()`` gives a table, :meth:`as_dict` a JSON-ready dict.
    """

    COLUMNS = ("rmse", "max_error", "settling_time", "updates", "total_variation_u")

    def __init__(self, rows, responses, *, reference, T, dt, band):
        self.rows, self.responses = rows, responses
        self.reference, self.T, self.dt, self.band = reference, T, dt, band

    def as_dict(self):
        """JSON-ready dict (``None`` for a settling time that was not reached)."""
        rows = {}
        for name, r in self.rows.items():
            rows[name] = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                          for k, v in r.items()}
        return {"reference": repr(self.reference), "T": self.T, "dt": self.dt,
                "settling_band": self.band, "controllers": rows}

    def __str__(self):
        heads = ("controller", "RMSE [µm]", "max |e| [µm]", "settling [s]", "updates",
                 "TV(u) [V]")
        lines = [f"Comparison on {self.reference!r}, T = {self.T:g} s, dt = {self.dt:g} s "
                 f"(settling band {self.band:.3g} µm)"]
        w = max(len(n) for n in self.rows) + 2
        lines.append(f"{heads[0]:<{w}}" + "".join(f"{h:>14}" for h in heads[1:]))
        for name, r in self.rows.items():
            st = r["settling_time"]
            st = "—" if not math.isfinite(st) else f"{st:.4g}"
            flag = "" if r["success"] else "  (run failed)"
            lines.append(f"{name:<{w}}{r['rmse']:>14.3g}{r['max_error']:>14.3g}{st:>14}"
                         f"{r['updates']:>14d}{r['total_variation_u']:>14.4g}{flag}")
        return "\n".join(lines)


def _row(t, e, u_updates, n_updates, band, success):
    good = np.isfinite(e)
    t, e = t[good], e[good]
    tv = float(np.sum(np.abs(np.diff(np.concatenate([[0.0], u_updates])))))
    return {"rmse": float(np.sqrt(np.mean(e * e))), "max_error": float(np.max(np.abs(e))),
            "settling_time": settling_time(t, e, band), "updates": int(n_updates),
            "total_variation_u": tv, "success": bool(success)}


def compare(reference: Reference, T, *, params: BoucWenParams = PZS001,
            controller: ETSMC = _PAPER, dt=1e-4, phi=None, gains=None,
            band_fraction=0.02, include=None) -> Comparison:
    """Run the ETSMC and the baselines on one reference and tabulate their performance.

    Parameters
    ----------
    reference : Reference
    T : float
        Horizon, s.
    params : BoucWenParams, optional
        Plant (also the model every controller is built on).
    controller : ETSMC, optional
        ETSMC settings; the SMC baselines use its ``c1`` and ``Ks``.
    dt : float, optional
        Sampling period of the sampled controllers and the evaluation grid, s.
    phi : float, optional
        Boundary-layer width (default ``μ/L``).
    gains : dict, optional
        PID gains (default :func:`~piezo_control.analysis.pid_gains`).
    band_fraction : float, optional
        Settling band as a fraction of ``|reference.amplitude|``.
    include : sequence of str, optional
        Subset of ``"etsmc", "etsmc_sampled", "periodic_smc", "boundary_layer_smc",
        "pid_inverse"`` (default all).

    Returns
    -------
    Comparison
        Per controller: RMSE and maximum of ``|x̃1|`` on the grid ``t_k = k dt``, settling
        time (:func:`~piezo_control.metrics.settling_time`), number of control updates
        (events for the ETSMC (14)/(21), samples for the time-triggered baselines) and the
        total variation ``Σ|Δu|`` of the applied voltage (from ``u(0⁻) = 0``).

    Examples
    --------
    >>> from piezo_control.reference import Step
    >>> from piezo_control.baselines import compare
    >>> cmp = compare(Step(1.0), 0.05, include=["etsmc", "pid_inverse"])
    >>> sorted(cmp.rows)
    ['ETSMC (exact trigger)', 'PID + inverse']
    """
    from .simulate import simulate

    if not isinstance(reference, Reference):
        raise TypeError(f"`reference` must be a Reference, got {type(reference).__name__}")
    p = as_params(params)
    c = as_controller(controller)
    T = positive("T", T)
    dt = positive("dt", dt)
    if dt > T:
        raise ValueError(f"`dt` must not exceed `T` = {T!r}, got {dt!r}")
    allowed = ("etsmc", "etsmc_sampled", "periodic_smc", "boundary_layer_smc", "pid_inverse")
    include = allowed if include is None else tuple(include)
    unknown = [k for k in include if k not in allowed]
    if unknown:
        raise ValueError(f"unknown controller(s) {unknown}; choose from {list(allowed)}")
    band = band_fraction * abs(reference.amplitude)
    if not band > 0:
        raise ValueError(f"the settling band must be > 0, got {band!r}")
    n = int(math.floor(T / dt + 1e-9)) + 1
    grid = np.arange(n) * dt
    rows, resps = {}, {}
    if "etsmc" in include:
        r = simulate(reference, grid[-1], params=p, controller=c, trigger="continuous",
                     timepts=grid)
        name = "ETSMC (exact trigger)"
        rows[name] = _row(r.time, r.output("e"), r.u_events, r.n_events, band, r.success)
        resps[name] = r
    if "etsmc_sampled" in include:
        r = simulate(reference, grid[-1], params=p, controller=c, trigger="periodic", dt=dt,
                     timepts=grid)
        name = f"ETSMC (checked every {dt:g} s)"
        rows[name] = _row(r.time, r.output("e"), r.u_events, r.n_events, band, r.success)
        resps[name] = r
    policies = []
    if "periodic_smc" in include:
        policies.append(PeriodicSMC(p, c))
    if "boundary_layer_smc" in include:
        policies.append(BoundaryLayerSMC(p, c, phi=phi))
    if "pid_inverse" in include:
        policies.append(PIDInverse(p, dt=dt, gains=gains))
    for pol in policies:
        r = run_sampled(pol, reference, grid[-1], dt=dt, params=p)
        u = r.output("u")
        rows[pol.name] = _row(r.time, r.output("e"), u[np.isfinite(u)], r.n_updates, band,
                              r.success)
        resps[pol.name] = r
    return Comparison(rows, resps, reference=reference, T=float(grid[-1]), dt=dt, band=band)


