"""Tracking and event metrics, as used in the reproduction of the paper's Section IV.

Definitions (used everywhere in the toolbox, and in ``metrics.json``):

* **settling time** — the smallest ``t`` after which ``|x̃1| <= band`` holds to the end of
  the record, ``band = 0.02·|amplitude|`` by default. On sampled data the last crossing of
  the band is located by linear interpolation between the samples around it.
* **steady-state error** — ``max |x̃1|`` over the last ``window`` seconds (1 s).
* **inter-event times** — ``T_i = t_{i+1} - t_i``; their minimum and maximum; the event
  count includes the event at ``t = 0``.

Chattering and offset (any loop; the windows are half-open ``[start, end)`` where a rate
is counted):

* **long-run bias** — the time average of ``x̃1`` over the last ``window`` seconds
  (trapezoidal rule), with its standard error from batch means
  (:func:`long_run_bias`). Event-triggered chattering leaves a DC offset: the mean of
  ``s`` over a switching cycle is not zero, so ``x̃1`` settles to a constant, not to 0.
* **limit-cycle amplitude** — ``(max - min)/2`` of a signal over the last ``window``
  seconds (:func:`limit_cycle_amplitude`).
* **switching frequency** — sign changes of ``s`` per second (:func:`switching_frequency`);
  a symmetric limit cycle of ``f`` Hz switches ``2 f`` times per second.
* **update rate** — control updates per second (:func:`update_rate`).
* **voltage variation rate** — ``Σ|Δu|`` per second, the total variation of the
  piecewise-constant command (:func:`voltage_variation_rate`).
"""

from __future__ import annotations

import math

import numpy as np

from .._validate import integer, positive, real, real_array

__all__ = ["CHATTERING_KEYS", "settling_time", "steady_state_error", "event_metrics",
           "response_metrics", "long_run_bias", "limit_cycle_amplitude", "switching_frequency",
           "update_rate", "voltage_variation_rate"]

#: The chattering and offset keys of :func:`response_metrics`, in order.
CHATTERING_KEYS = ("bias", "bias_stderr", "limit_cycle_e", "limit_cycle_s", "updates_per_s",
                   "switching_per_s", "updates_per_s_settled", "du_per_s_settled")


def _series(t, e, names=("t", "e"), *, strict=True):
    a, b = names
    t = real_array(a, t, ndim=None, finite=False)
    e = real_array(b, e, ndim=None, finite=False)
    if t.ndim != 1 or e.shape != t.shape or t.size < 2:
        raise ValueError(f"`{a}` and `{b}` must be 1-D arrays of the same length >= 2, got "
                         f"shapes {t.shape} and {e.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(e))):
        raise ValueError(f"`{a}` and `{b}` must be finite")
    d = np.diff(t)
    if np.any(d <= 0) if strict else np.any(d < 0):
        raise ValueError(f"`{a}` must be {'strictly increasing' if strict else 'non-decreasing'}")
    return t, e


def settling_time(t, e, band):
    """Smallest time after which ``|e| <= band`` holds to the end of the record.

    Parameters
    ----------
    t, e : array_like
        Times (strictly increasing) and error samples.
    band : float
        Tolerance (> 0).

    Returns
    -------
    float
        ``t[0]`` if the error is always within the band; ``inf`` if the last sample is
        outside it; otherwise the time of the last crossing, linearly interpolated.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 10, 1001)
    >>> round(settling_time(t, np.exp(-t), 0.02), 3)   # exp(-t) = 0.02 at t = ln 50
    3.912
    """
    t, e = _series(t, e)
    band = positive("band", band)
    a = np.abs(e)
    out = np.flatnonzero(a > band)
    if out.size == 0:
        return float(t[0])
    i = int(out[-1])
    if i == t.size - 1:
        return math.inf
    # |e| goes from a[i] > band to a[i+1] <= band
    frac = (a[i] - band) / (a[i] - a[i + 1])
    return float(t[i] + frac * (t[i + 1] - t[i]))


def steady_state_error(t, e, window=1.0):
    """``max |e|`` over the last ``window`` seconds of the record.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 5, 501)
    >>> steady_state_error(t, np.where(t > 3.5, 0.1, 1.0))
    0.1
    """
    t, e = _series(t, e)
    window = positive("window", window)
    sel = t >= t[-1] - window
    return float(np.max(np.abs(e[sel])))


def event_metrics(t_events):
    """Event count and the extreme inter-event times of an event sequence.

    Returns
    -------
    dict
        ``events`` (count, including ``t = 0``), ``inter_event_min_s``,
        ``inter_event_max_s`` (``None`` with fewer than two events), ``inter_event_mean_s``.

    Raises
    ------
    TypeError
        If ``t_events`` does not hold real numbers.
    ValueError
        If it is empty, not 1-D, not finite or decreasing somewhere.

    Examples
    --------
    >>> event_metrics([0.0, 0.1, 0.4])["inter_event_max_s"]
    0.30000000000000004
    """
    te = real_array("t_events", t_events, ndim=None, finite=True)
    if te.ndim != 1 or te.size == 0:
        raise ValueError(f"`t_events` must be a non-empty 1-D array, got shape {te.shape}")
    if np.any(np.diff(te) < 0):
        raise ValueError("`t_events` must be non-decreasing")
    d = np.diff(te)
    return {
        "events": int(te.size),
        "inter_event_min_s": float(d.min()) if d.size else None,
        "inter_event_max_s": float(d.max()) if d.size else None,
        "inter_event_mean_s": float(d.mean()) if d.size else None,
    }



def _final_window(t, window):
    """Selection of the samples in ``[t[-1] - window, t[-1]]`` (the whole record at most)."""
    window = positive("window", window)
    return t >= t[-1] - window


def _interval(t_end, start, end, label):
    """``(start, end)`` validated: ``end`` defaults to ``t_end``; ``end > start``."""
    start = real("`start`", start)
    end = t_end if end is None else real("`end`", end)
    if not end > start:
        raise ValueError(f"the {label} interval [start, end) is empty: start={start!r}, "
                         f"end={end!r}")
    return start, end


def long_run_bias(t, e, window=1.0, *, batches=10):
    """Time average of ``e`` over the last ``window`` seconds, and its standard error.

    Parameters
    ----------
    t, e : array_like
        Times (strictly increasing), s, and the tracking error ``x̃1``, µm.
    window : float, optional
        Length of the final window, s (the whole record if it is longer).
    batches : int, optional
        Number of equal-length batches the window is cut into for the standard error
        (>= 2; each must hold at least two samples).

    Returns
    -------
    bias : float
        ``(1/W) ∫ e dt`` over the window (trapezoidal rule), µm.
    stderr : float
        Standard error of ``bias`` by batch means: ``std(m_k, ddof=1)/√batches`` with
        ``m_k`` the time averages over the batches, µm.

    Raises
    ------
    TypeError
        If an argument is not real (``batches`` not an integer).
    ValueError
        If the arrays are not 1-D, finite and of one length, ``t`` is not increasing, the
        window is not positive, or a batch holds fewer than two samples.

    Notes
    -----
    In the sliding phase the event-triggered loop chatters around a constant, not around
    zero: the mean of ``s`` over a switching cycle is not zero, and ``x̃1`` follows
    ``c1 x̃1 + ẋ̃1 = s`` to the offset ``⟨s⟩/c1``. The batch-means error is valid when a
    batch is much longer than the correlation time of the chattering (here a few switching
    periods; with the default 1 s window a batch is 0.1 s); a residual slow transient or a
    periodic tracking error shows up as a larger ``stderr``, so ``stderr`` comparable to
    ``|bias|`` says the offset is not resolved.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 2.0, 20001)
    >>> bias, err = long_run_bias(t, 0.3 + np.sin(2 * np.pi * 50 * t))
    >>> round(bias, 9), err < 1e-9
    (0.3, True)
    """
    t, e = _series(t, e)
    batches = integer("batches", batches, 2)
    sel = _final_window(t, window)
    t, e = t[sel], e[sel]
    if t.size < 2 * batches:
        raise ValueError(f"the window holds {t.size} samples: fewer than two per batch "
                         f"(batches={batches}); give a longer `window` or fewer `batches`")
    area = np.concatenate([[0.0], np.cumsum(0.5 * (e[1:] + e[:-1]) * np.diff(t))])
    edges = np.linspace(t[0], t[-1], batches + 1)
    m = np.diff(np.interp(edges, t, area)) / np.diff(edges)
    bias = float(area[-1] / (t[-1] - t[0]))
    return bias, float(np.std(m, ddof=1) / math.sqrt(batches))


def limit_cycle_amplitude(t, x, window=1.0):
    """Half the peak-to-peak value of ``x`` over the last ``window`` seconds.

    Parameters
    ----------
    t, x : array_like
        Times (non-decreasing: samples from several sources may be merged, e.g. a grid
        and the event instants), s, and the signal.
    window : float, optional
        Length of the final window, s.

    Returns
    -------
    float
        ``(max x - min x)/2`` over the samples in the window, in the unit of ``x``.

    Raises
    ------
    TypeError, ValueError
        As :func:`long_run_bias`.

    Notes
    -----
    On samples the peaks can fall between them: for a sinusoid of amplitude ``A`` and
    angular frequency ``ω`` sampled every ``dt`` the result is low by at most
    ``A(1 - cos(ω dt/2)) ≈ A (ω dt)²/8``. Adding samples where the peaks are (for the
    sliding variable of an SMC, the update instants, where ``ṡ`` reverses) removes that
    error; :func:`response_metrics` does so.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 1.0, 1001)
    >>> round(limit_cycle_amplitude(t, 5 + 2 * np.cos(2 * np.pi * 10 * t)), 6)
    2.0
    """
    t, x = _series(t, x, ("t", "x"), strict=False)
    x = x[_final_window(t, window)]
    return float((x.max() - x.min()) / 2)


def switching_frequency(t, s, *, start=None, end=None):
    """Sign changes of ``s`` per second over ``[start, end)``.

    Parameters
    ----------
    t, s : array_like
        Times (strictly increasing), s, and the sliding variable (or any signal). Best the
        values at the update instants (``EventResponse.t_events``, ``s_events``): the SMC's
        discontinuous term switches exactly where ``sign s(t_i)`` changes.
    start, end : float, optional
        The interval, s (default the first and the last sample, both included).

    Returns
    -------
    float
        Number of ``i`` with ``sign s_i ≠ sign s_{i+1}`` (exact zeros skipped, both
        samples in the interval), divided by ``end - start``, 1/s. A symmetric limit cycle
        of frequency ``f`` Hz gives ``2 f``.

    Raises
    ------
    TypeError, ValueError
        If the arrays are not 1-D, finite, of one length and increasing, or the interval
        is empty.

    Notes
    -----
    On a grid, several sign changes between two samples count as at most one: sample at
    least twice per switching period, or use the update instants.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 1.0, 100001)
    >>> round(switching_frequency(t, np.sin(2 * np.pi * 5 * t + 0.1)))  # 5 Hz: 10 /s
    10
    """
    t, s = _series(t, s, ("t", "s"))
    closed = end is None
    start, end = _interval(float(t[-1]), float(t[0]) if start is None else start, end,
                           "switching")
    sel = (t >= start) & ((t <= end) if closed else (t < end)) & (s != 0)
    sg = np.sign(s[sel])
    return float(np.count_nonzero(sg[1:] != sg[:-1]) / (end - start))


def _events(t_events, name="t_events"):
    te = real_array(name, t_events, ndim=None, finite=True)
    if te.ndim != 1 or te.size == 0:
        raise ValueError(f"`{name}` must be a non-empty 1-D array, got shape {te.shape}")
    if np.any(np.diff(te) < 0):
        raise ValueError(f"`{name}` must be non-decreasing")
    return te


def update_rate(t_events, *, start=0.0, end=None):
    """Control updates per second over ``[start, end)``.

    Parameters
    ----------
    t_events : array_like
        Update instants, s (non-decreasing).
    start, end : float, optional
        The interval, s (default ``[0, last update]``; give ``end=T``, the horizon, for a
        whole run).

    Returns
    -------
    float
        Number of updates ``start <= t_i < end`` divided by ``end - start``, 1/s.

    Raises
    ------
    TypeError, ValueError
        If ``t_events`` is not a finite non-decreasing 1-D array or the interval is empty.

    Examples
    --------
    >>> import numpy as np
    >>> update_rate(np.arange(10001) * 1e-4, end=1.0)   # a 10 kHz sampled controller
    10000.0
    """
    te = _events(t_events)
    start, end = _interval(float(te[-1]), start, end, "update")
    return float(np.count_nonzero((te >= start) & (te < end)) / (end - start))


def voltage_variation_rate(t_events, u_events, *, start=0.0, end=None, u0=0.0):
    """Total variation ``Σ|Δu|`` of the piecewise-constant command per second.

    Parameters
    ----------
    t_events, u_events : array_like
        Update instants, s, and the voltage applied from each, V.
    start, end : float, optional
        The interval, s (default ``[0, last update]``).
    u0 : float, optional
        The voltage before the first update, ``u(0⁻)``, V.

    Returns
    -------
    float
        ``Σ |u_i - u_{i-1}|`` over the updates ``start <= t_i < end`` (``u_{-1} = u0``),
        divided by ``end - start``, V/s.

    Raises
    ------
    TypeError, ValueError
        If the arrays are not finite 1-D arrays of one length, ``t_events`` decreases
        somewhere, or the interval is empty.

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(1000) * 1e-3                   # a ±1 V square wave at 10 Hz
    >>> u = np.where(np.sin(2 * np.pi * 10 * t + 0.1) > 0, 1.0, -1.0)
    >>> voltage_variation_rate(t, u, end=1.0, u0=1.0)   # 2 V per switch, 20 switches/s
    40.0
    """
    te = _events(t_events)
    u = real_array("u_events", u_events, ndim=None, finite=True)
    if u.shape != te.shape:
        raise ValueError(f"`t_events` and `u_events` must have one shape, got {te.shape} "
                         f"and {u.shape}")
    u0 = real("`u0`", u0)
    start, end = _interval(float(te[-1]), start, end, "variation")
    du = np.abs(np.diff(np.concatenate([[u0], u])))
    return float(np.sum(du[(te >= start) & (te < end)]) / (end - start))


def _chattering(resp, t, e, s, ts, window):
    """The chattering and offset keys of :func:`response_metrics`."""
    from ..controllers.smc import sliding_variable
    from ..model.params import ETSMC

    te = resp.t_events
    ok = np.isfinite(te) & np.isfinite(resp.u_events) & np.all(np.isfinite(resp.e_events), 0)
    te, ue, ee, se = te[ok], resp.u_events[ok], resp.e_events[:, ok], resp.s_events[ok]
    end = float(resp.t_final)
    n = int(np.count_nonzero(t >= t[-1] - window))
    bias = stderr = None
    if n >= 4:       # a short record: fewer batches (at least 2 of 2 samples)
        bias, stderr = long_run_bias(t, e, window, batches=min(10, n // 2))
    lc_e = limit_cycle_amplitude(*_merged(t, e, te, ee[0]), window)
    c = resp.controller if isinstance(resp.controller, ETSMC) else \
        getattr(resp.controller, "controller", None)
    has_s = s is not None
    lc_s = None
    if has_s:
        grid = (t, s) if not isinstance(c, ETSMC) else \
            _merged(t, s, te, sliding_variable(ee[0], ee[1], c.c1))
        lc_s = limit_cycle_amplitude(*grid, window)
    settled = ts is not None and ts < end and te.size > 0
    out = {
        "bias": bias, "bias_stderr": stderr, "limit_cycle_e": lc_e, "limit_cycle_s": lc_s,
        "updates_per_s": update_rate(te, start=0.0, end=end) if te.size else None,
        "switching_per_s": None, "updates_per_s_settled": None, "du_per_s_settled": None,
    }
    if settled:
        if has_s and np.count_nonzero(te >= ts) > 1:
            after = te >= ts
            out["switching_per_s"] = switching_frequency(te[after], se[after], start=ts,
                                                         end=end)
        out["updates_per_s_settled"] = update_rate(te, start=ts, end=end)
        out["du_per_s_settled"] = voltage_variation_rate(te, ue, start=ts, end=end)
    return out


def _merged(t, x, t2, x2):
    """Two sampled records of one signal, merged in time order."""
    tt = np.concatenate([t, t2])
    order = np.argsort(tt, kind="stable")
    return tt[order], np.concatenate([x, x2])[order]


def response_metrics(resp, *, band_fraction=0.02, window=1.0):
    """Settling, steady-state error, chattering and event metrics of an :class:`EventResponse`.

    Parameters
    ----------
    resp : EventResponse
        From :func:`piezo_control.simulate`.
    band_fraction : float, optional
        Settling band as a fraction of the reference's ``amplitude`` (default 2 %).
    window : float, optional
        Final window, s, of the steady-state error, the bias and the limit-cycle
        amplitudes.

    Returns
    -------
    dict
        Tracking: ``settling_time_s`` (``None`` if it never settles), ``steady_state_error``
        (µm), ``steady_state_window_s`` (the window actually used) and
        ``steady_state_is_whole_run`` (True when ``window`` covers the whole run: then the
        "steady-state" error includes the transient — run longer or give a shorter
        window), ``max_abs_s_last_window`` (µm/s; ``None`` without a sliding variable).

        Chattering and offset (see the module notes): ``bias`` and ``bias_stderr``
        (:func:`long_run_bias` of ``x̃1`` over the window, 10 batches — fewer if the window
        holds fewer than 20 samples, ``None`` below 4 —, µm); ``limit_cycle_e`` (µm) and
        ``limit_cycle_s`` (µm/s; ``None`` for a loop without a sliding variable, e.g. the
        PID) by :func:`limit_cycle_amplitude` over the window, on the grid merged with the
        values at the update instants; ``updates_per_s`` (whole run, 1/s); after settling,
        over ``[settling_time_s, t_final)`` and ``None`` if the run does not settle:
        ``switching_per_s`` (sign changes of ``s(t_i)`` at the updates, 1/s),
        ``updates_per_s_settled`` (1/s) and ``du_per_s_settled`` (``Σ|Δu|`` per second,
        V/s).

        Events: ``events``, ``inter_event_min_s``, ``inter_event_max_s``,
        ``inter_event_mean_s``; and ``success``.

    Raises
    ------
    TypeError
        If ``resp`` is not an EventResponse.
    ValueError
        If ``band_fraction`` or ``window`` is not a positive finite number, or the
        reference has zero amplitude (no settling band).

    Examples
    --------
    >>> from piezo_control import Step, response_metrics, simulate
    >>> m = response_metrics(simulate(Step(1.0), 0.5), window=0.1)
    >>> m["settling_time_s"] is None, m["updates_per_s"] > 100
    (True, True)
    """
    from ..engine.response import EventResponse

    if not isinstance(resp, EventResponse):
        raise TypeError(f"`resp` must be an EventResponse from piezo_control.simulate, got "
                        f"{type(resp).__name__}")
    band_fraction = positive("band_fraction", band_fraction)
    window = positive("window", window)
    t = resp.time
    e = resp.output("e")
    good = np.isfinite(e)
    t, e = t[good], e[good]
    band = band_fraction * abs(resp.reference.amplitude)
    if not band > 0:
        raise ValueError(f"the reference amplitude is {resp.reference.amplitude!r}: no "
                         f"settling band band_fraction·|amplitude| > 0 to measure against")
    ts = settling_time(t, e, band)
    s = resp.output(resp.aux_label)[good] if resp.aux_label == "s" else None
    out = {
        "settling_time_s": None if math.isinf(ts) else ts,
        "steady_state_error": steady_state_error(t, e, window),
        "steady_state_window_s": float(min(window, t[-1] - t[0])),
        "steady_state_is_whole_run": bool(window >= t[-1] - t[0]),
        "max_abs_s_last_window": None if s is None else
        float(np.max(np.abs(s[t >= t[-1] - window]))),
    }
    out.update(_chattering(resp, t, e, s, out["settling_time_s"], window))
    out.update(event_metrics(resp.t_events))
    out["success"] = bool(resp.success)
    return out
