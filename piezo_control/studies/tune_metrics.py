"""Evaluation of ETSMC designs for :func:`piezo_control.tune`: runs, metrics, worst cases.

A *run* is one closed loop: a design, a stage, a reference, the actuator and the sensor of
the study, simulated with the toolbox's exact engine. Its metrics against a
:class:`~piezo_control.studies.tuning.Spec` are computed by :func:`run_metrics`; a design's metrics
are the worst case over its runs (:func:`worst_case`), and its constraint violations follow
from those (:func:`violations`).

Runs are grouped in chunks (:func:`evaluate_chunk`, module level so that any
:class:`concurrent.futures.Executor` can run them); the noise of run ``(stage i,
reference j)`` is seeded by :func:`~piezo_control.run_seed` ``(seed, i · n_refs + j)``,
the same for every design (common random numbers: designs are compared on the same noise),
so the results do not depend on the executor or the chunking.
"""

from __future__ import annotations

import math

import numpy as np

from ..analysis.chatter import stack_voltage_chatter, stack_voltage_hf_power
from ..analysis.metrics import settling_time
from ..engine.records import QUIET_GAP_S

__all__ = ["RUN_METRICS", "CONSTRAINTS", "EXCESS_CAP", "ENGINES", "run_metrics",
           "batch_metrics", "failed_metrics", "worst_case", "violations", "evaluate_chunk",
           "use_batch", "quiet_error", "QUIET_GAP_S"]

#: Per-run (and worst-case) metrics, with their units.
RUN_METRICS = {
    "settling_time_s": "s",     # last exit from the band (inf: never inside at the end)
    "error_um": "µm",           # max |x̃1| over the error window
    "updates_per_s": "1/s",     # control updates per second (whole run, or after settling)
    "u_min_V": "V",             # smallest commanded voltage
    "u_max_V": "V",             # largest commanded voltage
    "max_abs_u_V": "V",
    "bias_um": "µm",            # mean x̃1 over the error window (worst case: largest |.|)
    "chatter_um": "µm",         # half the peak-to-peak x̃1 over the error window
    "ripple_V": "V",            # peak-to-peak stack voltage over the error window
    "dv_dt_V_s": "V/s",         # largest stack-voltage rate over it (analysis.chatter)
    "hf_power": "",             # share of its AC power above hf_freq (absent: not measured)
    "quiet_error_um": "µm",     # max |x̃1| in the window during quiet holds (QUIET_GAP_S)
    "failed": "",               # 1 if the run did not reach the horizon (diverged, ...)
}
#: The constraints of a :class:`~piezo_control.studies.tuning.Spec`: (spec field, metric, sense).
CONSTRAINTS = (("settling_time", "settling_time_s", "max"), ("error", "error_um", "max"),
               ("updates_per_s", "updates_per_s", "max"), ("u_min", "u_min_V", "min"),
               ("u_max", "u_max_V", "max"), ("bias", "bias_um", "abs"),
               ("chatter", "chatter_um", "max"), ("ripple", "ripple_V", "max"),
               ("dv_dt", "dv_dt_V_s", "max"), ("hf_power", "hf_power", "max"))

#: Largest excess counted per constraint (a run that never settles or diverges).
EXCESS_CAP = 10.0
#: How the runs are simulated: the batch engine where it can (``"auto"``), always
#: (``"batch"``: an error where it cannot), or one :func:`~piezo_control.simulate` per run.
ENGINES = ("auto", "batch", "scalar")


def failed_metrics():
    """The metrics of a run that did not reach the horizon: the worst possible values (but
    ``quiet_error_um = 0``: its miss is the stop itself)."""
    return {"settling_time_s": math.inf, "error_um": math.inf, "updates_per_s": math.inf,
            "u_min_V": -math.inf, "u_max_V": math.inf, "max_abs_u_V": math.inf,
            "bias_um": math.inf, "chatter_um": math.inf, "ripple_V": math.inf,
            "dv_dt_V_s": math.inf, "hf_power": 1.0, "failed": 1.0,
            # a diagnosis, not a limit: a stopped run is reported by its stop, not as quiet
            "quiet_error_um": 0.0}


def quiet_error(t, e, t_events, window_start):
    """The largest ``|x̃1|`` over the samples ``t >= window_start`` that lie in a quiet
    hold: between two consecutive updates (or the last update and the end of the run) more
    than :data:`QUIET_GAP_S` apart, both ends included; 0 when there is none."""
    t = np.asarray(t, dtype=float)
    a = np.abs(np.asarray(e, dtype=float))
    te = np.asarray(t_events, dtype=float)
    ends = np.append(te, t[-1])
    out = 0.0
    for k in np.nonzero(np.diff(ends) > QUIET_GAP_S)[0]:
        lo = int(np.searchsorted(t, max(ends[k], window_start), side="left"))
        hi = int(np.searchsorted(t, ends[k + 1], side="right"))
        if hi > lo:
            out = max(out, float(np.max(a[lo:hi])))
    return out


def run_metrics(t, e, t_events, u_events, *, success, band, window_start, after_settling,
                actuator=None, hf_freq=100.0):
    """The metrics of one run (:data:`RUN_METRICS`) from its samples and its events.

    Parameters
    ----------
    t, e : ndarray
        Instants (s) and the true tracking error ``x̃1 = y - xd`` (µm) there.
    t_events, u_events : ndarray
        Update instants and the voltages commanded there.
    success : bool
        Whether the run reached the horizon; if not, :func:`failed_metrics`.
    band : float
        Settling band, µm (``band_fraction · |amplitude|``).
    window_start : float
        Start of the error window, s (the specification's settling deadline): the error,
        bias and chattering are taken over ``t >= window_start``.
    after_settling : bool
        Count the update rate over the error window only (else over the whole run).
    actuator : Actuator or None, optional
        The amplifier of the run (its lag shapes the stack voltage); None: ideal.
    hf_freq : float or None, optional
        The frequency of ``hf_power``, Hz (None: not measured, the key is absent).

    Returns
    -------
    dict

    Notes
    -----
    The stack-voltage metrics (``ripple_V``, ``dv_dt_V_s``, ``hf_power``) are those of
    :mod:`piezo_control.analysis.chatter` over ``[t_w, T]``, ``t_w`` the first sample of
    the error window; ``quiet_error_um`` is :func:`quiet_error`.
    """
    if not success:
        return failed_metrics()
    T = float(t[-1])
    ts = float(settling_time(t, e, band))
    win = t >= window_start
    if not win.any():
        raise ValueError(f"the error window starts at {window_start!r} s, after the horizon "
                         f"T = {T!r} s")
    ew = e[win]
    if after_settling:
        n = int(np.count_nonzero(t_events >= window_start))
        span = T - window_start
        rate = n / span if span > 0 else math.inf
    else:
        rate = t_events.size / T
    window = (float(t[win][0]), T)
    volt = stack_voltage_chatter(t_events, u_events, actuator, window)
    return {"settling_time_s": ts, "error_um": float(np.max(np.abs(ew))),
            "updates_per_s": float(rate), "u_min_V": float(np.min(u_events)),
            "u_max_V": float(np.max(u_events)), "max_abs_u_V": float(np.max(np.abs(u_events))),
            "bias_um": float(np.mean(ew)),
            "chatter_um": 0.5 * float(np.max(ew) - np.min(ew)),
            "ripple_V": volt["ripple_V"], "dv_dt_V_s": volt["dv_dt_V_s"],
            "quiet_error_um": quiet_error(t, e, t_events, window_start), "failed": 0.0,
            **({} if hf_freq is None else {"hf_power": stack_voltage_hf_power(
                t_events, u_events, actuator, window, hf_freq)})}


def worst_case(rows):
    """The worst case of the metrics of several runs (one dict per run).

    The largest value of every metric, except ``u_min_V`` (the smallest) and ``bias_um``
    (the one of largest magnitude, with its sign); ``failed`` is the number of failed runs.
    A metric that some row lacks (``hf_power`` where it was not measured) is left out.
    """
    out = {}
    for key in RUN_METRICS:
        if any(key not in r for r in rows):        # a metric these rows do not carry
            continue
        vals = np.array([r[key] for r in rows], dtype=float)
        if key == "u_min_V":
            out[key] = float(vals.min())
        elif key == "bias_um":
            out[key] = float(vals[np.argmax(np.abs(vals))])
        elif key == "failed":
            out[key] = float(vals.sum())
        else:
            out[key] = float(vals.max())
    return out


def _excess(value, limit, sense, span):
    """Relative excess of ``value`` over ``limit`` (0 if within), capped at EXCESS_CAP."""
    if sense == "abs":
        value = abs(value)
    if sense == "min":
        over = limit - value
    else:
        over = value - limit
    if not over > 0:
        return 0.0 if not math.isnan(over) else EXCESS_CAP
    # the voltage limits relative to a span, the positive limits of the others in log
    x = over / span if span is not None else math.log(value / limit)
    return min(EXCESS_CAP, x)


def violations(spec, worst):
    """``{constraint: relative excess}`` of a design's worst case (0 where it is met).

    Time, error, rate, bias, chattering and voltage-chatter constraints count
    ``log(value/limit)``, and so does ``"quiet"`` (the ``quiet_error_um`` of a quiet
    trigger against the spec's ``error``); the
    voltage limits count the excess over the span of the allowed range (or over
    ``max(1 V, |limit|)`` for a half-open range); each is capped at :data:`EXCESS_CAP`.
    Constraints the specification leaves open (infinite or None) are not listed.
    """
    span = spec.u_max - spec.u_min
    span = span if math.isfinite(span) else None
    out = {}
    for field, metric, sense in CONSTRAINTS:
        limit = getattr(spec, field)
        if limit is None or math.isinf(limit):     # left open by the specification
            continue
        if field in ("u_min", "u_max"):
            s = span if span is not None else max(1.0, abs(limit))
            out[field] = _excess(worst[metric], limit, "min" if field == "u_min" else
                                 "max", s)
        else:
            out[field] = _excess(worst[metric], limit, sense, None)
    if math.isfinite(spec.error):
        out["quiet"] = _excess(worst.get("quiet_error_um", 0.0), spec.error, "max", None)
    return out


def _simulate_run(job, common):
    """One run through :func:`~piezo_control.simulate` (the scalar engine): its metrics."""
    from ..engine.simulation import simulate

    design, stage, reference, sensor = job
    opts = common["opts"]
    try:
        r = simulate(reference, common["T"], params=stage, model=common["model"],
                     controller=design, trigger=common["trigger"], dt=common["dt"],
                     actuator=common["actuator"], sensor=sensor, y_limit=common["y_limit"],
                     max_events=common["max_events"])
    except ValueError:            # a design the engine refuses for this stage
        return failed_metrics()
    band = opts["band_fraction"] * abs(reference.amplitude)
    return run_metrics(r.time, r.output("e"), r.t_events, r.u_events, success=r.success,
                       band=band, window_start=opts["window_start"],
                       after_settling=opts["after_settling"], actuator=common["actuator"],
                       hf_freq=opts.get("hf_freq"))


def batch_metrics(b, *, window_start, after_settling, actuators=None, hf_freq=None):
    """The metrics of every lane of a metrics-mode batch run (:class:`~piezo_control.engine.
    batch.BatchRun` with ``window_start``): what :func:`run_metrics` gives for each lane's
    response, from the kernel's accumulators (the bias is summed in another order: equal to
    about 1e-15 relative). ``hf_power`` needs the update record: computed for a full
    record (``b.rows``) with ``hf_freq`` and the lanes' ``actuators``, else absent."""
    from ..engine.batch import settling_times

    t = b.t
    T = float(t[-1])
    n_win = int(np.count_nonzero(t >= window_start))
    settled = settling_times(b)
    out = []
    for j in range(b.status.size):
        if b.status[j] != 0:
            out.append(failed_metrics())
            continue
        ts = float(settled[j])
        if after_settling:
            span = T - window_start
            rate = int(b.events_after[j]) / span if span > 0 else math.inf
        else:
            rate = int(b.events[j]) / T
        hf = {}
        if hf_freq is not None and b.rows is not None:
            fired = b.rows["event"][:, j] == 1.0
            hf["hf_power"] = stack_voltage_hf_power(
                t[fired], b.rows["u"][fired, j], None if actuators is None else actuators[j],
                (float(t[t >= window_start][0]), T), hf_freq)
        out.append({"settling_time_s": ts, "error_um": float(b.e_max_after[j]),
                    "updates_per_s": float(rate), "u_min_V": float(b.u_min_cmd[j]),
                    "u_max_V": float(b.u_max_cmd[j]), "max_abs_u_V": float(b.max_abs_u[j]),
                    "bias_um": float(b.e_sum_after[j]) / n_win,
                    "chatter_um": 0.5 * float(b.e_hi_after[j] - b.e_lo_after[j]),
                    "ripple_V": float(b.v_hi_after[j] - b.v_lo_after[j]),
                    "dv_dt_V_s": float(b.dv_dt_after[j]),
                    "quiet_error_um": float(b.quiet_after[j]), "failed": 0.0, **hf})
    return out


def _batch_runs(jobs, common):
    """The jobs the batch engine can run, grouped by reference: ``{k: metrics}``."""
    from ..engine.batch import Lane, run_batch

    opts = common["opts"]
    groups = {}
    for k, (design, stage, reference, sensor) in enumerate(jobs):
        try:
            lane = Lane(stage, stage if common["model"] is None else common["model"], design,
                        common["actuator"], common["y_limit"], sensor)
        except ValueError:
            if common["engine"] == "batch":
                raise
            continue
        groups.setdefault(id(reference), (reference, []))[1].append((k, lane))
    out = {}
    for reference, members in groups.values():
        band = opts["band_fraction"] * abs(reference.amplitude)
        b = run_batch([lane for _, lane in members], reference, common["T"], common["dt"],
                      max_events=common["max_events"], record="metrics", band=band,
                      window_start=opts["window_start"], backend="numba")
        rows = batch_metrics(b, window_start=opts["window_start"],
                             after_settling=opts["after_settling"])
        out.update({k: m for (k, _), m in zip(members, rows, strict=True)})
    return out


def use_batch(common) -> bool:
    """Whether the runs of a study go through the batch engine (numba, periodic trigger,
    and a spec without ``hf_power``, which needs the update record)."""
    from ..engine.batch import numba_available

    if common["engine"] == "scalar" or common["trigger"] != "periodic":
        if common["engine"] == "batch":
            raise ValueError("engine='batch' needs trigger='periodic'")
        return False
    if common["opts"].get("hf_freq") is not None:       # Spec.hf_power: the update record
        if common["engine"] == "batch":
            raise ValueError("engine='batch' keeps no update record, which Spec.hf_power "
                             "needs: use engine='auto' (the scalar engine) or drop hf_power")
        return False
    if not numba_available():
        if common["engine"] == "batch":
            raise ValueError("engine='batch' needs numba (pip install \"piezo_control[fast]\")")
        return False
    return True


def evaluate_chunk(jobs, common):
    """Metrics of each run of ``jobs`` (a list of ``(design, stage, reference, sensor)``).

    ``common`` holds the settings shared by every run: ``T, dt, trigger, model, actuator,
    y_limit, max_events, engine`` and ``opts`` (``band_fraction, window_start,
    after_settling``). With ``engine="auto"`` the runs the numba batch engine supports
    (periodic trigger; laws ``"paper"``/``"desired"``, rule (21), the estimators it ports)
    go through it, the others through :func:`~piezo_control.simulate`; both give the same
    metrics (the tests hold them equal). Module level, so that it can be submitted to any
    executor.
    """
    done = _batch_runs(jobs, common) if use_batch(common) else {}
    return [done[k] if k in done else _simulate_run(job, common)
            for k, job in enumerate(jobs)]
