"""Compare the ETSMC with the baselines on one reference: :func:`compare`.

Every controller runs through the same engine (:func:`~piezo_control.simulate`), on the same
stage, with the same model, voltage limits, sensor and disturbance, and returns the same
response class; the table reports RMSE, maximum error, settling time, number of control
updates and the total variation of the applied voltage, then the chattering and offset
metrics of :func:`~piezo_control.response_metrics` (long-run bias, limit cycles, switching
and update rates, ``|Δu|`` per second). Named ETSMC designs can be added as extra rows.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping

import numpy as np

from .._validate import n_samples, positive
from ..analysis.metrics import CHATTERING_KEYS, response_metrics, settling_time
from ..controllers.baselines import BoundaryLayerSMC, PeriodicSMC, PIDInverse
from ..engine.simulation import simulate
from ..model.params import ETSMC, PZS001, Actuator, BoucWenParams, as_controller, as_params
from ..model.reference import as_reference
from ..sensing.sensor import as_sensor

__all__ = ["Comparison", "compare", "CONTROLLERS", "BASELINES"]

#: Machine keys of the controllers :func:`compare` knows, with their display names.
CONTROLLERS = {
    "etsmc": "ETSMC (exact trigger)",
    "etsmc_sampled": "ETSMC (sampled trigger)",
    "periodic_smc": PeriodicSMC.name,
    "boundary_layer_smc": BoundaryLayerSMC.name,
    "pid_inverse": PIDInverse.name,
}
#: The baselines of :func:`compare`'s design form, by default.
BASELINES = ("periodic_smc", "boundary_layer_smc", "pid_inverse")
_NAME_RE = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,39}")

#: Second table of ``str(Comparison)``: column, heading, format.
_CHATTER_TABLE = (
    ("bias", "bias [µm]", ".3g"), ("bias_stderr", "± s.e. [µm]", ".2g"),
    ("limit_cycle_e", "LC x̃1 [µm]", ".3g"), ("limit_cycle_s", "LC s [µm/s]", ".3g"),
    ("updates_per_s", "updates/s", ".4g"), ("switching_per_s", "switches/s*", ".4g"),
    ("updates_per_s_settled", "updates/s*", ".4g"), ("du_per_s_settled", "|Δu|/s* [V/s]",
                                                     ".4g"),
)


def _cell(v, fmt):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return format(v, fmt)


class Comparison:
    """Result of :func:`compare`.

    Attributes
    ----------
    rows : dict
        Display name → ``{"key", "rmse", "max_error", "settling_time", "updates",
        "total_variation_u", "max_abs_u", "bias", "bias_stderr", "limit_cycle_e",
        "limit_cycle_s", "updates_per_s", "switching_per_s", "updates_per_s_settled",
        "du_per_s_settled", "success"}`` (errors in µm, times in s, voltages in V, rates in
        1/s and V/s; the chattering keys as in :func:`~piezo_control.response_metrics`,
        ``None`` where undefined).
    responses : dict
        Display name → its :class:`~piezo_control.EventResponse`.
    reference, T, dt, band, window : the common setting.
    spec : Spec or None
        With a spec every row also has ``outcome`` (``"meets"``, ``"misses"``, ``"failed
        to run"``), ``missed`` (the constraints missed) and ``verdict`` (in words), from
        :func:`piezo_control.studies.assessment.assess`.
    assessments : dict
        Display name → its :class:`~piezo_control.studies.assessment.Assessment` (with a spec).
    failed : dict
        Display name → why a controller failed to run (e.g. a baseline that cannot be
        built for the model: the PID's inverse of a hysteresis that cannot be inverted).

    ``str()`` gives two tables, :meth:`as_dict` a JSON-ready dict keyed by machine keys,
    :meth:`to_pandas` a DataFrame, :meth:`plot` a figure.
    """

    COLUMNS = ("rmse", "max_error", "settling_time", "updates", "total_variation_u",
               "max_abs_u") + CHATTERING_KEYS

    def __init__(self, rows, responses, *, reference, T, dt, band, window=1.0, spec=None,
                 failed=None):
        self.rows, self.responses = rows, responses
        self.failed = dict(failed or {})
        self.reference, self.T, self.dt, self.band = reference, T, dt, band
        self.window, self.spec = window, spec
        self.assessments = {}
        if spec is not None:
            from .assessment import assess

            for name, r in responses.items():
                a = self.assessments[name] = assess(r, spec)
                rows[name].update(outcome=a.outcome, missed=list(a.missed),
                                  verdict=a.describe())

    def as_dict(self):
        """JSON-ready dict keyed by machine key (``None`` for a settling time not reached;
        the spec's open limits ``None``)."""
        from ..io.stagefile import json_ready

        rows = {}
        for name, r in self.rows.items():
            row = {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                   for k, v in r.items() if k != "key"}
            row["label"] = name
            rows[r["key"]] = row
        return {"reference": repr(self.reference), "T": self.T, "dt": self.dt,
                "settling_band": self.band, "window": self.window,
                "spec": None if self.spec is None else json_ready(self.spec.as_dict()),
                "controllers": rows,
                "failed_to_run": {name: why for name, why in self.failed.items()}}

    def to_pandas(self):
        """The rows as a ``pandas.DataFrame`` indexed by display name.

        Columns ``key``, :attr:`COLUMNS` and ``success``; undefined values are NaN.
        pandas is an optional dependency: without it this raises ``ImportError``.
        """
        try:
            import pandas as pd
        except ImportError as exc:
            raise ImportError("Comparison.to_pandas() needs pandas (pip install pandas)") \
                from exc
        cols = ("key",) + self.COLUMNS + ("success",)
        data = [[np.nan if r[c] is None else r[c] for c in cols] for r in self.rows.values()]
        return pd.DataFrame(data, index=pd.Index(list(self.rows), name="controller"),
                            columns=list(cols))

    def plot(self):
        """Figure: ``x̃1``, ``log |x̃1|`` and ``u`` of every controller; updates and bias.

        Returns
        -------
        matplotlib.figure.Figure
            Top row: ``x̃1`` (µm), ``|x̃1|`` on a log axis, the applied voltage ``u`` (V),
            against time; bottom row: bar charts of the number of control updates (log
            axis) and of the long-run bias with its standard error (µm, over the last
            :attr:`window` seconds).
        """
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=(13, 7), layout="constrained")
        gs = fig.add_gridspec(2, 6)
        ax_e, ax_log, ax_u = (fig.add_subplot(gs[0, 2 * i:2 * i + 2]) for i in range(3))
        ax_n, ax_b = fig.add_subplot(gs[1, :3]), fig.add_subplot(gs[1, 3:])
        names = list(self.rows)
        for name in names:
            r = self.responses[name]
            e = r.output("e")
            ax_e.plot(r.time, e, lw=0.8, label=name)
            ax_log.semilogy(r.time, np.abs(e), lw=0.6)
            ax_u.step(r.time, r.output("u"), where="post", lw=0.6)
        for a, lab in ((ax_e, "x̃1 [µm]"), (ax_log, "|x̃1| [µm]"), (ax_u, "u [V]")):
            a.set_xlabel("t [s]")
            a.set_ylabel(lab)
        ax_e.legend(fontsize="small", loc="best")
        pos = np.arange(len(names))
        ax_n.bar(pos, [self.rows[n]["updates"] for n in names], color="C0")
        ax_n.set_yscale("log")
        ax_n.set_ylabel("control updates")
        bias = [np.nan if self.rows[n]["bias"] is None else self.rows[n]["bias"]
                for n in names]
        err = [0.0 if self.rows[n]["bias_stderr"] is None else self.rows[n]["bias_stderr"]
               for n in names]
        ax_b.bar(pos, bias, yerr=err, color="C1", capsize=3)
        ax_b.axhline(0.0, color="0.3", lw=0.6)
        ax_b.set_ylabel(f"bias, last {self.window:g} s [µm]")
        for a in (ax_n, ax_b):
            a.set_xticks(pos, names, rotation=25, ha="right", fontsize="small")
        fig.suptitle(f"{self.reference!r}, T = {self.T:g} s, dt = {self.dt:g} s",
                     fontsize="medium")
        return fig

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
        lines.append("")
        lines.append(f"Chattering and offset: bias and limit cycles (LC, half peak-to-peak) "
                     f"over the last {self.window:g} s; * after settling")
        lines.append(f"{'controller':<{w}}" + "".join(f"{h:>15}" for _, h, _ in
                                                       _CHATTER_TABLE))
        for name, r in self.rows.items():
            lines.append(f"{name:<{w}}" + "".join(f"{_cell(r[k], f):>15}" for k, _, f in
                                                   _CHATTER_TABLE))
        if self.spec is not None:
            lines.append("")
            lines.append(f"Against the spec: {self.spec.describe()}")
            for name, r in self.rows.items():
                lines.append(f"{name:<{w}}{r['verdict']}")
                volt = self.assessments[name].voltage_text() if name in self.assessments \
                    else ""
                if volt:
                    lines.append(f"{'':<{w}}{volt}")
        for name, why in self.failed.items():
            lines.append(f"{name}: failed to run: {why}")
        return "\n".join(lines)


def _row(key, r, band, band_fraction, window):
    t, e = r.time, r.output("e")
    good = np.isfinite(e)
    t, e = t[good], e[good]
    u = r.u_events[np.isfinite(r.u_events)]
    with np.errstate(over="ignore", invalid="ignore"):  # a blown-up (failed) run: inf
        tv = float(np.sum(np.abs(np.diff(np.concatenate([[0.0], u])))))
        rmse = float(np.sqrt(np.mean(e * e))) if e.size else math.nan
    row = {"key": key, "rmse": rmse,
           "max_error": float(np.max(np.abs(e))) if e.size else math.nan,
           "settling_time": settling_time(t, e, band) if e.size > 1 else math.inf,
           "updates": int(r.n_updates), "total_variation_u": tv,
           "max_abs_u": float(np.max(np.abs(u))) if u.size else math.nan}
    m = response_metrics(r, band_fraction=band_fraction, window=window) if e.size > 1 \
        else {}
    row.update({k: m.get(k) for k in CHATTERING_KEYS})
    row["success"] = bool(r.success)
    return row


def _sampled_sensor(sensor):
    """True if ``sensor`` needs the sampled loop (noise, quantisation, estimated velocity)."""
    return as_sensor(sensor) is not None and not sensor.is_ideal


def _designs(designs):
    """The named extra ETSMC designs, validated: ``{name: ETSMC}``."""
    if designs is None:
        return {}
    if not isinstance(designs, Mapping):
        raise TypeError(f"`designs` must be a dict of name → ETSMC, got "
                        f"{type(designs).__name__}")
    out = {}
    for name, c in designs.items():
        if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
            raise ValueError(f"`designs`: a name must be a letter then up to 39 letters, "
                             f"digits, '_' or '-', got {name!r}")
        if name == "sampled":
            raise ValueError("`designs`: the name 'sampled' is taken (key etsmc_sampled)")
        out[name] = as_controller(c, f"designs[{name!r}]")
    return out


def compare(design, reference=None, T=None, *, stage=None, baselines=BASELINES, spec=None,
            names=None, params: BoucWenParams = PZS001, model: BoucWenParams | None = None,
            controller: ETSMC = ETSMC(), dt=1e-4, actuator: Actuator | None = None, phi=None,
            gains=None, band_fraction=0.02, include=None, designs=None, sensor=None,
            disturbance=None, window=1.0) -> Comparison:
    """Run designs (or the ETSMC) and the baselines on one reference and tabulate them.

    ``compare([design, ...], reference, T=None, *, stage=None, baselines=BASELINES,
    spec=None)`` runs each :class:`~piezo_control.Design` as it is (its model, ETSMC,
    actuator, sensor, disturbance and sampling) and the ``baselines`` built on the first
    design (its model, ``c1``, ``Ks``, actuator, sensor, disturbance, and its ``dt`` or
    1e-4 s), all on ``stage`` (default: the first design's model). With a spec (``spec=``,
    or the first design's that has one) every row is judged by
    :func:`piezo_control.studies.assessment.assess`: ``outcome`` (meets / misses / failed to
    run), ``missed`` (the constraints missed) and ``verdict`` (in words); ``T`` defaults
    to the spec's horizon.

    The earlier form ``compare(reference, T, *, params=PZS001, model=None,
    controller=ETSMC(), dt=1e-4, ...)`` (the ETSMC with both triggers, extra ``designs``
    and the baselines) is kept for this release; it takes ``spec=`` too.

    Parameters
    ----------
    design : Design or sequence of Design
        The designs compared (in the earlier form: the reference).
    reference : Reference
        (In the earlier form: the horizon ``T``.)
    T : float, optional
        Horizon, s (default: the spec's horizon; required without a spec).
    stage : BoucWenParams, optional
        Design form: the stage every row runs on.
    baselines : sequence of str, optional
        Design form: keys of :data:`CONTROLLERS` among ``"periodic_smc"``,
        ``"boundary_layer_smc"``, ``"pid_inverse"`` (default all three; ``()``: none).
    spec : Spec, optional
        The specification every row is judged against.
    names : sequence of str, optional
        Design form: the rows' names (default: each design's ``name``, else
        ``"design 1"``, ...).

    Other Parameters
    ----------------
    params : BoucWenParams, optional
        The stage.
    model : BoucWenParams, optional
        The model every controller is built on (default ``params``; a different one
        compares the designs on a mismatched stage).
    controller : ETSMC, optional
        ETSMC settings; the SMC baselines use its ``c1`` and ``Ks``.
    dt : float, optional
        Sampling period of the sampled controllers and the evaluation grid, s.
    actuator : Actuator, optional
        Voltage limits (and amplifier lag) applied to every controller's command.
    phi : float, optional
        Boundary-layer width (default ``μ/L``).
    gains : dict, optional
        PID gains (default :func:`~piezo_control.pid_gains`).
    band_fraction : float, optional
        Settling band as a fraction of ``|reference.amplitude|``.
    include : sequence of str, optional
        Subset of the keys of :data:`CONTROLLERS` (default all; with a sensor that needs
        the sampled loop, all but ``"etsmc"``).
    designs : dict, optional
        Extra named ETSMC designs ``{name: ETSMC(...)}`` (a name is a letter then letters,
        digits, ``_`` or ``-``), e.g. another law or trigger rule. Each gets the rows the
        default design gets: ``etsmc_<name>`` (exact trigger) if ``"etsmc"`` is included,
        ``etsmc_<name>_sampled`` if ``"etsmc_sampled"`` is; they follow the default ETSMC
        rows.
    sensor : Sensor, optional
        What every controller sees (:class:`~piezo_control.Sensor`); one with noise,
        quantisation or an estimated velocity runs only the sampled loops.
    disturbance : Reference, optional
        Input-equivalent disturbance ``d(t)``, µm, on the stage of every run.
    window : float, optional
        Final window of the bias and limit-cycle metrics, s.

    Returns
    -------
    Comparison
        Per controller: RMSE and maximum of ``|x̃1|`` on the grid ``t_k = k dt``, settling
        time (:func:`~piezo_control.settling_time`), number of control updates (events for
        the ETSMC (14)/(21), samples for the time-triggered baselines), the total variation
        ``Σ|Δu|`` of the applied voltage (from ``u(0⁻) = 0``), ``max |u|``, and the
        chattering and offset metrics of :func:`~piezo_control.response_metrics`.

    Raises
    ------
    TypeError, ValueError
        For invalid arguments (the message names the argument), an unknown controller key,
        or ``"etsmc"`` requested with a sensor that needs the sampled loop.

    Examples
    --------
    >>> from piezo_control import ETSMC, Design, Spec, Step, compare
    >>> cmp = compare(Step(1.0), 0.05, include=["etsmc", "pid_inverse"],
    ...               designs={"fast": ETSMC(c1=2.0)})
    >>> sorted(cmp.rows)
    ['ETSMC (exact trigger)', 'ETSMC fast (exact trigger)', 'PID + inverse']
    >>> fast = Design(controller=ETSMC(c1=30, Ks=1500, sigma=0.5, mu=300), name="fast")
    >>> cmp = compare([fast, Design()], Step(1.0), baselines=(),
    ...               spec=Spec(settling_time=0.3, error=0.01))
    >>> [(r["outcome"], r["missed"]) for r in cmp.rows.values()]
    [('meets', []), ('misses', ['settling_time', 'error'])]
    """
    from ..design import Design

    if isinstance(design, Design) or (isinstance(design, (list, tuple)) and design
                                      and all(isinstance(d, Design) for d in design)):
        return _compare_designs([design] if isinstance(design, Design) else list(design),
                                reference, T, stage=stage, baselines=baselines, spec=spec,
                                names=names, phi=phi, gains=gains, window=window)
    if T is not None:
        raise TypeError("compare(reference, T, ...) (the earlier form) takes two positional "
                        "arguments, or give a list of Designs first")
    if stage is not None or baselines is not BASELINES or names is not None:
        raise TypeError("`stage`, `baselines` and `names` belong to compare([designs], ...)")
    reference, T = design, reference
    if T is None:
        raise TypeError("compare(reference, T, ...): the horizon `T` is missing")
    as_reference(reference)
    stage = as_params(params)
    m = stage if model is None else as_params(model, "model")
    c = as_controller(controller)
    T = positive("T", T)
    dt = positive("dt", dt)
    window = positive("window", window)
    if dt > T:
        raise ValueError(f"`dt` must not exceed `T` = {T!r}, got {dt!r}")
    extra = _designs(designs)
    if disturbance is not None:
        as_reference(disturbance, "disturbance")
    sampled_only = _sampled_sensor(sensor)
    if include is None:
        include = tuple(k for k in CONTROLLERS if not (sampled_only and k == "etsmc"))
    else:
        include = tuple(include)
    unknown = [k for k in include if k not in CONTROLLERS]
    if unknown:
        raise ValueError(f"unknown controller(s) {unknown}; choose from {list(CONTROLLERS)}")
    if sampled_only and "etsmc" in include:
        raise ValueError(f"`sensor` {sensor!r} needs the sampled loop: leave 'etsmc' (exact "
                         "trigger) out of `include`")
    band = positive("band_fraction", band_fraction) * abs(reference.amplitude)
    if not band > 0:
        raise ValueError(f"the settling band `band_fraction` * |amplitude| must be > 0, got "
                         f"{band!r}")
    grid = np.arange(n_samples(T, dt, rows=24)) * dt
    common = {"params": stage, "timepts": grid, "sensor": sensor, "disturbance": disturbance}
    etsmc = {"model": m, "actuator": actuator}
    runs = {}     # machine key → (display name, simulate() arguments)
    for name, design in {None: c, **extra}.items():
        tag = "etsmc" if name is None else f"etsmc_{name}"
        label = "ETSMC" if name is None else f"ETSMC {name}"
        if "etsmc" in include:
            runs[tag] = (f"{label} (exact trigger)",
                         dict(controller=design, trigger="continuous", **etsmc))
        if "etsmc_sampled" in include:
            runs[f"{tag}_sampled"] = (f"{label} (checked every {dt:g} s)",
                                      dict(controller=design, dt=dt, **etsmc))
    policies = {
        "periodic_smc": lambda: PeriodicSMC(m, c, actuator=actuator),
        "boundary_layer_smc": lambda: BoundaryLayerSMC(m, c, phi=phi, actuator=actuator),
        "pid_inverse": lambda: PIDInverse(m, dt=dt, gains=gains, actuator=actuator),
    }
    failed = {}
    for key, make in policies.items():
        if key in include:
            try:
                runs[key] = (CONTROLLERS[key], dict(controller=make(), dt=dt))
            except ValueError as exc:   # a baseline that cannot be built for this model
                failed[CONTROLLERS[key]] = str(exc)
    rows, resps = {}, {}
    for key, (name, kw) in runs.items():
        kw.setdefault("trigger", "periodic")
        try:
            r = simulate(reference, grid[-1], **common, **kw)
        except ValueError as exc:
            if key not in policies:    # the ETSMC's own settings: the caller's error
                raise
            failed[name] = str(exc)    # a baseline that cannot run on this model
            continue
        rows[name] = _row(key, r, band, band_fraction, window)
        resps[name] = r
    return Comparison(rows, resps, reference=reference, T=float(grid[-1]), dt=dt, band=band,
                      window=window, spec=_as_spec(spec), failed=failed)


def _as_spec(spec):
    from .spec import Spec

    if spec is not None and not isinstance(spec, Spec):
        raise TypeError(f"`spec` must be a Spec, got {type(spec).__name__}")
    return spec


def _key(name):
    return re.sub(r"[^A-Za-z0-9_]+", "_", name).strip("_").lower() or "design"


def _compare_designs(designs, reference, T, *, stage, baselines, spec, names, phi, gains,
                     window):
    """:func:`compare` of a list of Designs (its design form)."""
    as_reference(reference)
    first = designs[0]
    spec = _as_spec(spec) if spec is not None else next(
        (d.spec for d in designs if d.spec is not None), None)
    if T is None:
        if spec is None:
            raise TypeError("compare([designs], reference): give `T=` (no spec gives it)")
        T = spec.T
    T = positive("T", T)
    if spec is not None and not spec.window_start < T:
        raise ValueError(f"the spec's settling deadline {spec.window_start:g} s is not "
                         f"before the horizon T = {T:g} s")
    window = positive("window", window)
    baselines = tuple(baselines or ())
    known = ("periodic_smc", "boundary_layer_smc", "pid_inverse")
    unknown = [k for k in baselines if k not in known]
    if unknown:
        raise ValueError(f"unknown baseline(s) {unknown}; choose from {list(known)}")
    if names is None:
        names = [d.name or f"design {i + 1}" for i, d in enumerate(designs)]
    names = [str(n) for n in names]
    if len(names) != len(designs) or len(set(names)) != len(names):
        raise ValueError(f"`names` must give {len(designs)} distinct names, got {names!r}")
    dt = first.dt if first.trigger == "periodic" else next(
        (d.dt for d in designs if d.trigger == "periodic"), 1e-4)
    if dt > T:
        raise ValueError(f"the sampling period {dt!r} s exceeds the horizon T = {T!r} s")
    stage = first.model if stage is None else as_params(stage, "stage")
    band_fraction = 0.02 if spec is None else spec.band_fraction
    band = band_fraction * abs(reference.amplitude)
    if not band > 0:
        raise ValueError(f"the reference amplitude is {reference.amplitude!r}: no settling "
                         "band")
    n_runs = len(designs) + len(baselines)
    grid = np.arange(n_samples(T, dt, rows=24 * n_runs)) * dt
    rows, resps = {}, {}
    for name, d in zip(names, designs, strict=True):
        label = f"{name} (exact trigger)" if d.trigger == "continuous" else \
            f"{name} (checked every {d.dt:g} s)"
        r = simulate(d, reference, grid[-1], stage=stage, timepts=grid)
        rows[label] = _row(_key(name), r, band, band_fraction, window)
        resps[label] = r
    m, c, act = first.model, first.controller, first.actuator
    policies = {
        "periodic_smc": lambda: PeriodicSMC(m, c, actuator=act),
        "boundary_layer_smc": lambda: BoundaryLayerSMC(m, c, phi=phi, actuator=act),
        "pid_inverse": lambda: PIDInverse(m, dt=dt, gains=gains, actuator=act),
    }
    failed = {}
    for key in baselines:
        try:
            policy = policies[key]()
        except ValueError as exc:   # a baseline that cannot be built for this model
            failed[CONTROLLERS[key]] = str(exc)
            continue
        try:
            r = simulate(reference, grid[-1], params=stage, controller=policy,
                         trigger="periodic", dt=dt, timepts=grid, sensor=first.sensor,
                         disturbance=first.disturbance)
        except ValueError as exc:     # a baseline that cannot run on this model
            failed[CONTROLLERS[key]] = str(exc)
            continue
        rows[CONTROLLERS[key]] = _row(key, r, band, band_fraction, window)
        resps[CONTROLLERS[key]] = r
    return Comparison(rows, resps, reference=reference, T=float(grid[-1]), dt=dt, band=band,
                      window=window, spec=spec, failed=failed)
