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

__all__ = ["settling_time", "steady_state_error", "event_metrics", "response_metrics"]


def _series(t, e):
    t = np.asarray(t, dtype=float)
    e = np.asarray(e, dtype=float)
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
    band = float(band)
    if not (math.isfinite(band) and band > 0):
        raise ValueError(f"`band` must be positive and finite, got {band!r}")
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
    window = float(window)
    if not (math.isfinite(window) and window > 0):
        raise ValueError(f"`window` must be positive and finite, got {window!r}")
    sel = t >= t[-1] - window
    return float(np.max(np.abs(e[sel])))


def event_metrics(t_events):
    """Event count and the extreme inter-event times of an event sequence.

    Returns
    -------
    dict
        ``events`` (count, including ``t = 0``), ``inter_event_min_s``,
        ``inter_event_max_s`` (``None`` with fewer than two events), ``inter_event_mean_s``.
    """
    te = np.asarray(t_events, dtype=float)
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
        ``events``, ``inter_event_min_s``, ``inter_event_max_s``, ``inter_event_mean_s``,
        ``max_abs_s_last_window``, ``success``.
    """
    t = resp.time
    e = resp.output("e")
    good = np.isfinite(e)
    t, e = t[good], e[good]
    band = band_fraction * abs(resp.reference.amplitude)
    ts = settling_time(t, e, band)
    s = resp.output("s")[good]
    out = {
        "settling_time_s": None if math.isinf(ts) else ts,
        "steady_state_error": steady_state_error(t, e, window),
        "max_abs_s_last_window": float(np.max(np.abs(s[t >= t[-1] - window]))),
    }
    out.update(event_metrics(resp.t_events))
    out["success"] = bool(resp.success)
    return out
