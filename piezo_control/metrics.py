"""Tracking and event metrics, as used in the reproduction of the paper's Section IV.

Definitions (used everywhere in the toolbox, and in ``metrics.json``):

* **settling time** — the smallest ``t`` after which ``|x̃1| <= band`` holds to the end of
  the record, ``band = 0.02·|amplitude|`` by default. On sampled data the last crossing of
  the band is located by linear interpolation between the samples around it.
* **steady-state error** — ``max |x̃1|`` over the last ``window`` seconds (1 s).
* **inter-event times** — ``T_i = t_{i+1} - t_i``; their minimum and maximum; the event
  count includes the event at ``t = 0``.
"""

from __future__ import annotations

import math

import numpy as np

from ._validate import positive, real_array

__all__ = ["settling_time", "steady_state_error", "event_metrics", "response_metrics"]


def _series(t, e):
    t = real_array("t", t, ndim=None, finite=False)
    e = real_array("e", e, ndim=None, finite=False)
    if t.ndim != 1 or e.shape != t.shape or t.size < 2:
        raise ValueError(f"`t` and `e` must be 1-D arrays of the same length >= 2, got shapes "
                         f"{t.shape} and {e.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(e))):
        raise ValueError("`t` and `e` must be finite")
    if np.any(np.diff(t) <= 0):
        raise ValueError("`t` must be strictly increasing")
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


def response_metrics(resp, *, band_fraction=0.02, window=1.0):
    """Settling time, steady-state error and event metrics of an :class:`EventResponse`.

    Parameters
    ----------
    resp : EventResponse
        From :func:`piezo_control.simulate`.
    band_fraction : float, optional
        Settling band as a fraction of the reference's ``amplitude`` (default 2 %).
    window : float, optional
        Steady-state window, s.

    Returns
    -------
    dict
        ``settling_time_s`` (``None`` if it never settles), ``steady_state_error``,
        ``steady_state_window_s`` (the window actually used) and
        ``steady_state_is_whole_run`` (True when ``window`` covers the whole run: then the
        "steady-state" error includes the transient — run longer or give a shorter
        window), ``events``, ``inter_event_min_s``, ``inter_event_max_s``,
        ``inter_event_mean_s``, ``max_abs_s_last_window``, ``success``.

    Raises
    ------
    TypeError
        If ``resp`` is not an EventResponse.
    ValueError
        If ``band_fraction`` or ``window`` is not a positive finite number, or the
        reference has zero amplitude (no settling band).
    """
    from .simulate import EventResponse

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
    s = resp.output("s")[good]
    out = {
        "settling_time_s": None if math.isinf(ts) else ts,
        "steady_state_error": steady_state_error(t, e, window),
        "steady_state_window_s": float(min(window, t[-1] - t[0])),
        "steady_state_is_whole_run": bool(window >= t[-1] - t[0]),
        "max_abs_s_last_window": float(np.max(np.abs(s[t >= t[-1] - window]))),
    }
    out.update(event_metrics(resp.t_events))
    out["success"] = bool(resp.success)
    return out
