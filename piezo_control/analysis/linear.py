"""Linear (frequency-domain) analysis of the hysteretic actuator and of the linear baseline.

Thin, branch-explicit wrappers around ``ct.bode_plot``, ``ct.step_response`` and
``ct.stability_margins``. The Bouc-Wen element (2) has no single linearisation: its
small-signal slope ``k_h = dh/du = alpha P - beta·branch·h0 - gamma |h0|`` depends on the
operating point ``h0`` *and* on the direction of motion, so every function here works with
the two branch plants ``G±(s) = K (P - k_h±)/(M s² + B s + K)``
(:func:`~piezo_control.blocks.plant.small_signal_tf`).

:func:`branch_plants`, :func:`branch_margins`
    The loading and unloading plants at an operating point, and their margins.
:func:`pid_gains`, :func:`pid_tf`, :func:`baseline_open_loops`
    The pole-placement PID of the linear baseline (:mod:`piezo_control.controllers.baselines`) and
    its open loops, with and without the inverse of the hysteresis.
:func:`bode`, :func:`step`
    Several systems at once, named for the legends.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np

from .._validate import positive, real
from ..blocks.plant import branch_slope, small_signal_tf
from ..model.params import PZS001, BoucWenParams, as_params

__all__ = [
    "branch_plants",
    "branch_margins",
    "bode",
    "step",
    "pid_gains",
    "pid_tf",
    "baseline_open_loops",
]

_BRANCHES = (("loading", 1), ("unloading", -1))


def _operating_point(p: BoucWenParams, h0) -> float:
    """``h0`` as a float in the invariant set ``|h| <= z0`` (when the model has one)."""
    h0 = real("`h0`", h0)
    if p.has_bounded_hysteresis and abs(h0) > p.hysteresis_bound * (1.0 + 1e-12):
        raise ValueError(f"`h0` must lie in the invariant set |h| <= z0 = "
                         f"{p.hysteresis_bound:.6g} µm of the hysteresis, got {h0!r}")
    return h0


def branch_plants(params: BoucWenParams = PZS001, *, h0=0.0):
    """Small-signal plants on the loading and unloading branches.

    Parameters
    ----------
    params : BoucWenParams, optional
        Plant parameters (default Table 1).
    h0 : float, optional
        Operating point of ``h``, µm. When the hysteresis has an invariant bound ``z0``
        (:attr:`~piezo_control.BoucWenParams.hysteresis_bound`) it must satisfy
        ``|h0| <= z0``: no other operating point is reachable from rest.

    Returns
    -------
    dict
        ``{"loading": G+, "unloading": G-}``, ``G± = K (P - k_h±)/(M s² + B s + K)`` with
        ``k_h± = αP ∓ β h0 - γ|h0|`` (:func:`~piezo_control.blocks.plant.small_signal_tf`), named
        for plot legends.

    Raises
    ------
    TypeError
        If ``params`` is not a BoucWenParams or ``h0`` not a real number.
    ValueError
        If ``h0`` is not finite, lies outside ``|h| <= z0`` or (without an invariant set)
        makes the plant gain overflow.

    Notes
    -----
    The branch slope is (2) divided by ``u'``; the mechanics are (1).

    Examples
    --------
    >>> from piezo_control.analysis.linear import branch_plants
    >>> sorted(branch_plants(h0=0.05))
    ['loading', 'unloading']
    """
    p = as_params(params)
    h0 = _operating_point(p, h0)
    out = {}
    for name, d in _BRANCHES:
        if not math.isfinite(p.K * (p.P - branch_slope(p, h0=h0, branch=d))):
            raise ValueError(f"`h0` = {h0!r} gives a non-finite {name} plant gain "
                             f"K (P - k_h)")
        G = small_signal_tf(p, h0=h0, branch=d)
        G.name = f"{name} (h0={h0:g})"
        out[name] = G
    return out


def branch_margins(params: BoucWenParams = PZS001, *, h0=0.0, controller=None):
    """``ct.stability_margins`` of the branch plants (or of ``controller`` times them).

    Parameters
    ----------
    params : BoucWenParams, optional
    h0 : float, optional
        Operating point of ``h``, µm (see :func:`branch_plants`).
    controller : control.LTI, optional
        A linear controller ``C(s)``; margins of the open loop ``C G±``.

    Returns
    -------
    dict
        Per branch: ``gm, pm, sm, wpc, wgc`` as returned by ``ct.stability_margins`` (gain
        margin, phase margin in degrees, stability margin, phase- and gain-crossover
        frequencies in rad/s; ``inf``/``nan`` where python-control gives them), the plant's
        ``dc_gain`` and the branch slope ``k_h``.

    Raises
    ------
    TypeError
        If ``controller`` is neither None nor a ``control.LTI``.
    ValueError
        For a bad ``h0`` (:func:`branch_plants`), or when python-control cannot compute
        the margins of the open loop (non-finite coefficients).

    Examples
    --------
    >>> from piezo_control.analysis.linear import branch_margins, pid_gains, pid_tf
    >>> m = branch_margins(h0=0.05, controller=pid_tf(pid_gains()) * (1 / 0.0184))
    >>> bool(m["loading"]["pm"] > 0), bool(m["unloading"]["pm"] > 0)
    (True, True)
    """
    p = as_params(params)
    if controller is not None and not isinstance(controller, ct.LTI):
        raise TypeError(f"`controller` must be a control.LTI system or None, got "
                        f"{type(controller).__name__}")
    plants = branch_plants(p, h0=h0)
    out = {}
    for name, d in _BRANCHES:
        G = plants[name]
        L = G if controller is None else controller * G
        try:
            gm, pm, sm, wpc, wgc, _ = ct.stability_margins(L)
        except np.linalg.LinAlgError as exc:
            raise ValueError(f"cannot compute the stability margins of the {name} open loop "
                             f"at h0 = {h0!r} ({exc}); its coefficients are not finite") from None
        out[name] = {"gm": float(gm), "pm": float(pm), "sm": float(sm), "wpc": float(wpc),
                     "wgc": float(wgc), "dc_gain": float(np.real(ct.dcgain(G))),
                     "k_h": branch_slope(p, h0=float(h0), branch=d)}
    return out


def bode(systems, omega=None, **kwargs):
    """``ct.bode_plot`` of several systems (a dict name → LTI, or a list).

    Parameters
    ----------
    systems : dict or list of control.LTI
    omega : array_like, optional
        Frequencies in rad/s (default ``logspace(0, 4, 400)``, around ``ωn ≈ 100``).
    **kwargs
        Passed to ``ct.bode_plot``.

    Returns
    -------
    control.ControlPlot
    """
    syslist = list(systems.values()) if isinstance(systems, dict) else list(systems)
    if isinstance(systems, dict):
        for name, sys in systems.items():
            sys.name = name
    omega = np.logspace(0, 4, 400) if omega is None else np.asarray(omega, dtype=float)
    resp = ct.frequency_response(syslist, omega)
    return ct.bode_plot(resp, **kwargs)


def step(systems, T=None, **kwargs):
    """``ct.step_response`` of several systems (dict name → LTI, or list).

    Returns
    -------
    dict
        name (or index) → ``TimeResponseData``.
    """
    items = systems.items() if isinstance(systems, dict) else enumerate(systems)
    return {k: ct.step_response(sys, T, **kwargs) for k, sys in items}


def pid_gains(params: BoucWenParams = PZS001, *, bandwidth=100.0):
    """PID gains on the force term ``w = P u - h`` placing all three poles at ``-bandwidth``.

    With an exact inverse of the hysteresis (``P u - h(u) = w``,
    :mod:`piezo_control.controllers.baselines`) the plant from ``w`` to ``y`` is ``K/(M s² + B s +
    K)``. With ``w = w_ff - Kp x̃1 - Ki ∫x̃1 - Kd x̃2`` and the model feedforward
    ``w_ff = xd + (B/K) ẋd + (M/K) ẍd``, the error obeys
    ``M s³ + (B + K Kd) s² + K (1 + Kp) s + K Ki = 0``; matching ``M (s + p)³`` gives
    ``Kd = (3pM - B)/K``, ``Kp = 3p²M/K - 1``, ``Ki = p³M/K``.

    Parameters
    ----------
    params : BoucWenParams, optional
    bandwidth : float, optional
        ``p`` in rad/s (> 0).

    Returns
    -------
    dict
        ``{"Kp", "Ki", "Kd"}`` (µm of ``w`` per µm of error, per µm·s, per µm/s).

    Raises
    ------
    ValueError
        If ``bandwidth`` is not a positive finite number, or so large that a gain is not
        a finite float.

    Examples
    --------
    >>> from piezo_control.analysis.linear import pid_gains
    >>> g = pid_gains(bandwidth=100.0)
    >>> round(g["Kp"], 4), round(g["Ki"], 3), round(g["Kd"], 5)
    (2.0061, 100.204, 0.02609)
    """
    pr = as_params(params)
    pb = positive("bandwidth", bandwidth)
    m_k = pr.M / pr.K
    gains = {"Kp": 3.0 * pb * pb * m_k - 1.0, "Ki": pb * pb * pb * m_k,
             "Kd": 3.0 * pb * m_k - pr.B / pr.K}
    if not all(math.isfinite(g) for g in gains.values()):
        raise ValueError(f"`bandwidth` = {bandwidth!r} rad/s gives non-finite PID gains "
                         f"(Ki = p³M/K overflows)")
    return gains


def pid_tf(gains):
    """``C(s) = Kp + Ki/s + Kd s`` as a transfer function (input ``e``, output ``w``).

    Parameters
    ----------
    gains : dict
        ``{"Kp", "Ki", "Kd"}``, e.g. from :func:`pid_gains`.

    Returns
    -------
    control.TransferFunction
    """
    return ct.tf([gains["Kd"], gains["Kp"], gains["Ki"]], [1.0, 0.0], inputs="e",
                 outputs="w", name="pid")


def baseline_open_loops(params: BoucWenParams = PZS001, *, gains=None, h0=0.0):
    """Open loops of the linear baseline, for ``ct.stability_margins`` and Bode plots.

    Parameters
    ----------
    params : BoucWenParams, optional
    gains : dict, optional
        PID gains (default :func:`pid_gains` of ``params``).
    h0 : float, optional
        Operating point of the branch plants (see :func:`branch_plants`).

    Returns
    -------
    dict
        ``"pid + inverse"``: ``C(s) K/(M s² + B s + K)`` (hysteresis cancelled by the
        inverse); ``"pid, loading"`` / ``"pid, unloading"``: the same PID on the raw plant,
        ``C(s) G±(s)/P`` (the PID output scaled to volts by ``1/P``, no inverse).

    Examples
    --------
    >>> import control as ct
    >>> from piezo_control.analysis.linear import baseline_open_loops
    >>> gm, pm, sm, wpc, wgc, wms = ct.stability_margins(baseline_open_loops()["pid + inverse"])
    >>> bool(pm > 30)
    True
    """
    p = as_params(params)
    g = pid_gains(p) if gains is None else gains
    C = pid_tf(g)
    mech = ct.tf([p.K], [p.M, p.B, p.K])
    out = {"pid + inverse": C * mech}
    for name, G in branch_plants(p, h0=h0).items():
        out[f"pid, {name}"] = C * G * (1.0 / p.P)
    for k, sys in out.items():
        sys.name = k
    return out
