"""Compare the ETSMC with the baselines on one reference: :func:`compare`.

Every controller runs through the same engine (:func:`~piezo_control.simulate`), on the same
stage, with the same model and voltage limits, and returns the same response class; the
table reports RMSE, maximum error, settling time, number of control updates and the total
variation of the applied voltage.
"""

from __future__ import annotations

import math

import numpy as np

from ._validate import as_controller, as_params, as_reference, n_samples, positive
from .baselines import BoundaryLayerSMC, PeriodicSMC, PIDInverse
from .metrics import settling_time
from .params import ETSMC, PZS001, Actuator, BoucWenParams
from .simulate import simulate

__all__ = ["Comparison", "compare", "CONTROLLERS"]

#: Machine keys of the controllers :func:`compare` knows, with their display names.
CONTROLLERS = {
    "etsmc": "ETSMC (exact trigger)",
    "etsmc_sampled": "ETSMC (sampled trigger)",
    "periodic_smc": PeriodicSMC.name,
    "boundary_layer_smc": BoundaryLayerSMC.name,
    "pid_inverse": PIDInverse.name,
}


class Comparison:
    """Result of :func:`compare`.

    Attributes
    ----------
    rows : dict
        Display name → ``{"key", "rmse", "max_error", "settling_time", "updates",
        "total_variation_u", "max_abs_u", "success"}`` (errors in µm, times in s, voltages
        in V).
    responses : dict
        Display name → its :class:`~piezo_control.EventResponse`.
    reference, T, dt : the common setting.

    ``str()`` gives a table, :meth:`as_dict` a JSON-ready dict keyed by machine keys.
    """

    COLUMNS = ("rmse", "max_error", "settling_time", "updates", "total_variation_u",
               "max_abs_u")

    def __init__(self, rows, responses, *, reference, T, dt, band):
        self.rows, self.responses = rows, responses
        self.reference, self.T, self.dt, self.band = reference, T, dt, band

    def as_dict(self):
        """JSON-ready dict keyed by machine key (``None`` for a settling time not reached)."""
        rows = {}
        for name, r in self.rows.items():
            row = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                   for k, v in r.items() if k != "key"}
            row["label"] = name
            rows[r["key"]] = row
        return {"reference": repr(self.reference), "T": self.T, "dt": self.dt,
                "settling_band": self.band, "controllers": rows}

    def __str__(self):
        heads = ("controller", "RMSE [µm]", "max |e| [µm]", "settling [s]", "updates",
                 "TV(u) [V]", "max |u| [V]")
        lines = [f"Comparison on {self.reference!r}, T = {self.T:g} s, dt = {self.dt:g} s "
                 f"(settling band {self.band:.3g} µm)"]
        w = max(len(n) for n in self.rows) + 2
        lines.append(f"{heads[0]:<{w}}" + "".join(f"{h:>14}" for h in heads[1:]))
        for name, r in self.rows.items():
            st = r["settling_time"]
            st = "—" if not math.isfinite(st) else f"{st:.4g}"
            flag = "" if r["success"] else "  (run failed)"
            lines.append(f"{name:<{w}}{r['rmse']:>14.3g}{r['max_error']:>14.3g}{st:>14}"
                         f"{r['updates']:>14d}{r['total_variation_u']:>14.4g}"
                         f"{r['max_abs_u']:>14.4g}{flag}")
        return "\n".join(lines)


def _row(key, r, band):
    t, e = r.time, r.output("e")
    good = np.isfinite(e)
    t, e = t[good], e[good]
    u = r.u_events[np.isfinite(r.u_events)]
    with np.errstate(over="ignore", invalid="ignore"):  # a blown-up (failed) run: inf
        tv = float(np.sum(np.abs(np.diff(np.concatenate([[0.0], u])))))
        rmse = float(np.sqrt(np.mean(e * e))) if e.size else math.nan
    return {"key": key, "rmse": rmse,
            "max_error": float(np.max(np.abs(e))) if e.size else math.nan,
            "settling_time": settling_time(t, e, band) if e.size > 1 else math.inf,
            "updates": int(r.n_updates), "total_variation_u": tv,
            "max_abs_u": float(np.max(np.abs(u))) if u.size else math.nan,
            "success": bool(r.success)}


def compare(reference, T, *, params: BoucWenParams = PZS001, model: BoucWenParams | None = None,
            controller: ETSMC = ETSMC(), dt=1e-4, actuator: Actuator | None = None, phi=None,
            gains=None, band_fraction=0.02, include=None) -> Comparison:
    """Run the ETSMC and the baselines on one reference and tabulate their performance.

    Parameters
    ----------
    reference : Reference
    T : float
        Horizon, s.
    params : BoucWenParams, optional
        The stage.
    model : BoucWenParams, optional
        The model every controller is built on (default ``params``).
    controller : ETSMC, optional
        ETSMC settings; the SMC baselines use its ``c1`` and ``Ks``.
    dt : float, optional
        Sampling period of the sampled controllers and the evaluation grid, s.
    actuator : Actuator, optional
        Voltage limits applied to every controller's command.
    phi : float, optional
        Boundary-layer width (default ``μ/L``).
    gains : dict, optional
        PID gains (default :func:`~piezo_control.pid_gains`).
    band_fraction : float, optional
        Settling band as a fraction of ``|reference.amplitude|``.
    include : sequence of str, optional
        Subset of the keys of :data:`CONTROLLERS` (default all).

    Returns
    -------
    Comparison
        Per controller: RMSE and maximum of ``|x̃1|`` on the grid ``t_k = k dt``, settling
        time (:func:`~piezo_control.settling_time`), number of control updates (events for
        the ETSMC (14)/(21), samples for the time-triggered baselines), the total variation
        ``Σ|Δu|`` of the applied voltage (from ``u(0⁻) = 0``) and ``max |u|``.

    Examples
    --------
    >>> from piezo_control import Step, compare
    >>> cmp = compare(Step(1.0), 0.05, include=["etsmc", "pid_inverse"])
    >>> sorted(cmp.rows)
    ['ETSMC (exact trigger)', 'PID + inverse']
    """
    as_reference(reference)
    stage = as_params(params)
    m = stage if model is None else as_params(model, "model")
    c = as_controller(controller)
    T = positive("T", T)
    dt = positive("dt", dt)
    if dt > T:
        raise ValueError(f"`dt` must not exceed `T` = {T!r}, got {dt!r}")
    include = tuple(CONTROLLERS) if include is None else tuple(include)
    unknown = [k for k in include if k not in CONTROLLERS]
    if unknown:
        raise ValueError(f"unknown controller(s) {unknown}; choose from {list(CONTROLLERS)}")
    band = positive("band_fraction", band_fraction) * abs(reference.amplitude)
    if not band > 0:
        raise ValueError(f"the settling band `band_fraction` * |amplitude| must be > 0, got "
                         f"{band!r}")
    grid = np.arange(n_samples(T, dt, rows=24)) * dt
    common = {"params": stage, "timepts": grid}
    runs = {}
    if "etsmc" in include:
        runs["etsmc"] = dict(controller=c, model=m, actuator=actuator, trigger="continuous")
    if "etsmc_sampled" in include:
        runs["etsmc_sampled"] = dict(controller=c, model=m, actuator=actuator,
                                     trigger="periodic", dt=dt)
    if "periodic_smc" in include:
        runs["periodic_smc"] = dict(controller=PeriodicSMC(m, c, actuator=actuator))
    if "boundary_layer_smc" in include:
        runs["boundary_layer_smc"] = dict(
            controller=BoundaryLayerSMC(m, c, phi=phi, actuator=actuator))
    if "pid_inverse" in include:
        runs["pid_inverse"] = dict(controller=PIDInverse(m, dt=dt, gains=gains,
                                                         actuator=actuator))
    rows, resps = {}, {}
    for key in include:
        kw = runs[key]
        kw.setdefault("trigger", "periodic")
        if kw["trigger"] == "periodic":
            kw.setdefault("dt", dt)
        r = simulate(reference, grid[-1], **common, **kw)
        name = CONTROLLERS[key]
        if key == "etsmc_sampled":
            name = f"ETSMC (checked every {dt:g} s)"
        rows[name] = _row(key, r, band)
        resps[name] = r
    return Comparison(rows, resps, reference=reference, T=float(grid[-1]), dt=dt, band=band)
