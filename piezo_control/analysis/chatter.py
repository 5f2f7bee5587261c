"""Chatter of the stack voltage, exact: ripple, largest rate and high-frequency power share.

The command ``u`` is held between updates (zero-order hold) and the amplifier is ideal
(``v = u``) or a first-order lag (``v' = (u - v)/τ``, :class:`~piezo_control.Actuator`),
so the stack voltage ``v`` is piecewise constant or piecewise exponential: between two
updates it is monotone and its rate ``|v'|`` decreases. Hence, over a window
``[t0, t1]``,

* the extremes of ``v`` are among ``v(t0)``, ``v(t1)`` and ``v`` at the updates in the
  window (**ripple** = their peak-to-peak, V);
* the largest rate (**dv/dt**, V/s) is the right-hand rate ``|u_k - v(t)|/τ`` at ``t0`` or
  at an update in the window. For an ideal amplifier a step has an infinite rate; there
  :func:`stack_voltage_chatter` reports instead the largest ``|u_k - u_{k-1}| / (t_k -
  t_{k-1})`` over the updates ``t_k`` in the window: the rate of the slowest ramp that
  would reach each command by its update instant (the slew rate an amplifier would need
  to follow the sampled command);
* the **high-frequency power share** (:func:`stack_voltage_hf_power`) is the share of
  the AC power of ``v`` over the window (its mean removed) carried by the Fourier
  harmonics ``n/W`` (``W = t1 - t0``) above a frequency: the Fourier coefficients of a
  piecewise exponential are closed form, so no grid is sampled.

The stack voltage starts at 0 V (the engines' initial state); the first update is the
one at ``t = 0``.
"""

from __future__ import annotations

import math

import numpy as np

from .._validate import real

__all__ = ["stack_voltage_chatter", "stack_voltage_hf_power", "voltage_at_updates"]

#: Harmonics evaluated per block of :func:`stack_voltage_hf_power` (bounds its memory).
_BLOCK = 256


def _tau(actuator):
    tau = None if actuator is None else actuator.tau
    return None if tau is None else float(tau)


def voltage_at_updates(t_events, u_events, actuator):
    """The stack voltage just before each update, V (continuous with a lag).

    Parameters
    ----------
    t_events, u_events : array_like
        Update instants (s, increasing) and the (clipped) commands held from them (V).
    actuator : Actuator or None
        The amplifier (None: ideal).

    Returns
    -------
    ndarray
        ``v(t_k⁻)``: the previous command for an ideal amplifier, the lag's exact
        :func:`~piezo_control.engine.stage.lag_voltage` otherwise (0 V before the first).
    """
    from ..engine.stage import lag_voltage

    t = np.asarray(t_events, dtype=float)
    u = np.asarray(u_events, dtype=float)
    tau = _tau(actuator)
    out = np.empty(t.size)
    v = 0.0
    for k in range(t.size):
        if k > 0:
            v = u[k - 1] if tau is None else lag_voltage(v, u[k - 1], t[k] - t[k - 1], tau)
        out[k] = v
    return out


def _inputs(t_events, u_events, window, actuator=None):
    from ..model.params import Actuator

    if actuator is not None and not isinstance(actuator, Actuator):
        raise TypeError(f"`actuator` must be an Actuator or None, got "
                        f"{type(actuator).__name__}")
    t = np.asarray(t_events, dtype=float)
    u = np.asarray(u_events, dtype=float)
    if t.ndim != 1 or t.shape != u.shape:
        raise ValueError(f"t_events and u_events must be 1-D of one length, got shapes "
                         f"{t.shape} and {u.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.diff(t) >= 0)):
        raise ValueError("t_events must be finite and non-decreasing")
    if not np.all(np.isfinite(u)):
        raise ValueError("u_events must be finite (a run that stopped has no chatter "
                         "metrics)")
    if len(window) != 2:
        raise ValueError(f"the window must be (t0, t1), got {window!r}")
    t0, t1 = (real("window", w) for w in window)
    if not t0 <= t1:
        raise ValueError(f"the window must have t0 <= t1, got {window!r}")
    if t.size == 0 or not t[0] <= t0:
        raise ValueError("the window must start at or after the first update")
    return t, u, t0, t1


def _pieces(t, u, actuator, t0, t1):
    """The holds clipped to ``[t0, t1]``: start, end, command, voltage at the start."""
    from ..engine.stage import lag_voltage

    tau = _tau(actuator)
    vb = voltage_at_updates(t, u, actuator)
    k0 = int(np.searchsorted(t, t0, side="right")) - 1        # the hold at t0
    k1 = int(np.searchsorted(t, t1, side="right"))            # updates <= t1
    idx = np.arange(k0, k1)
    a = np.maximum(t[idx], t0)
    b = np.append(t[idx[1:]], t1)
    b = np.minimum(b, t1)
    uu = u[idx]
    if tau is None:
        va = uu.copy()
    else:
        va = vb[idx].copy()
        va[0] = lag_voltage(vb[k0], u[k0], t0 - t[k0], tau)
    return a, b, uu, va, vb, k0, k1


def stack_voltage_chatter(t_events, u_events, actuator, window) -> dict:
    """Ripple and largest rate of the stack voltage over a window, exact (module notes).

    Parameters
    ----------
    t_events, u_events : array_like
        Update instants (s, increasing, the first at or before ``window[0]``) and the
        commands held from them (V, already clipped by the actuator).
    actuator : Actuator or None
        The amplifier: ideal (None or ``tau=None``) or a first-order lag ``tau``.
    window : tuple of float
        ``(t0, t1)``, s.

    Raises
    ------
    TypeError, ValueError
        For an actuator that is not an :class:`~piezo_control.Actuator`, update arrays of
        different lengths, non-finite or decreasing instants, non-finite commands, or a
        window that starts before the first update or ends before it starts.

    Returns
    -------
    dict
        ``ripple_V``: ``max v - min v`` over ``[t0, t1]``; ``dv_dt_V_s``: the largest
        right-hand rate ``|v'|`` over it (a lag), or for an ideal amplifier the largest
        ``|u_k - u_{k-1}|/(t_k - t_{k-1})`` over the updates ``t_k`` in the window (0 when
        there is none).

    Examples
    --------
    >>> from piezo_control import Actuator
    >>> from piezo_control.analysis.chatter import stack_voltage_chatter
    >>> stack_voltage_chatter([0.0, 1.0, 2.0], [1.0, 3.0, 2.0], None, (0.5, 3.0))
    {'ripple_V': 2.0, 'dv_dt_V_s': 2.0}
    """
    t, u, t0, t1 = _inputs(t_events, u_events, window, actuator)
    tau = _tau(actuator)
    a, b, uu, va, vb, k0, k1 = _pieces(t, u, actuator, t0, t1)
    if tau is None:
        values = uu
        ks = np.arange(1, k1)
        ks = ks[t[ks] >= t0]
        rates = np.abs(u[ks] - u[ks - 1]) / (t[ks] - t[ks - 1])
    else:
        from ..engine.stage import lag_voltage

        v_end = lag_voltage(va[-1], uu[-1], b[-1] - a[-1], tau)
        values = np.append(va, v_end)
        rates = np.abs(uu - va) / tau
    return {"ripple_V": float(np.max(values) - np.min(values)),
            "dv_dt_V_s": float(np.max(rates)) if rates.size else 0.0}


def stack_voltage_hf_power(t_events, u_events, actuator, window, freq) -> float:
    """Share of the stack voltage's AC power above ``freq`` over a window, exact.

    Parameters
    ----------
    t_events, u_events, actuator, window
        As :func:`stack_voltage_chatter`.
    freq : float
        Frequency, Hz (> 0).

    Returns
    -------
    float
        ``1 - Σ_{1 <= n <= freq W} 2|c_n|² / P_AC`` in ``[0, 1]``, with ``c_n =
        (1/W) ∫ v(t) e^{-2πi n (t - t0)/W} dt`` the Fourier coefficients of ``v`` over the
        window ``W = t1 - t0`` (closed form on each hold), ``P_AC = (1/W) ∫ v² dt - c_0²``
        its power with the mean removed (Parseval: ``P_AC = Σ_{n>=1} 2|c_n|²``). 0 for a
        constant voltage (no AC power) or an empty window.

    Examples
    --------
    >>> from piezo_control.analysis.chatter import stack_voltage_hf_power
    >>> t = [0.0] + [0.5 + 0.001 * k for k in range(1000)]    # 500 Hz square wave
    >>> u = [0.0] + [1.0 if k % 2 else -1.0 for k in range(1000)]
    >>> round(stack_voltage_hf_power(t, u, None, (0.5, 1.5), 100.0), 6)
    1.0
    """
    t, u, t0, t1 = _inputs(t_events, u_events, window, actuator)
    freq = real("freq", freq, positive=True)
    W = t1 - t0
    if not W > 0:
        return 0.0
    tau = _tau(actuator)
    a, b, uu, va, _, _, _ = _pieces(t, u, actuator, t0, t1)
    D = b - a
    A = va - uu                     # v = u + A e^{-(t-a)/τ} on each hold
    if tau is None:
        m1 = np.sum(uu * D)
        m2 = np.sum(uu * uu * D)
    else:
        g1 = -np.expm1(-D / tau) * tau
        g2 = -np.expm1(-2.0 * D / tau) * (tau / 2.0)
        m1 = np.sum(uu * D + A * g1)
        m2 = np.sum(uu * uu * D + 2.0 * uu * A * g1 + A * A * g2)
    mean = m1 / W
    p_ac = m2 / W - mean * mean
    scale = max(m2 / W, 1e-300)
    if not p_ac > 1e-13 * scale:
        return 0.0
    n_max = int(math.floor(freq * W * (1.0 + 1e-12)))
    low = 0.0
    for n0 in range(1, n_max + 1, _BLOCK):
        n = np.arange(n0, min(n_max, n0 + _BLOCK - 1) + 1, dtype=float)
        w = 2.0 * math.pi * n / W                              # rad/s
        ph = np.exp(-1j * np.outer(a - t0, w))                 # e^{-iω(a - t0)}
        iw = 1j * w
        held = -np.expm1(-np.outer(D, iw)) / iw                # ∫_0^D e^{-iωs} ds
        terms = uu[:, None] * held
        if tau is not None:
            z = 1.0 / tau + iw
            terms = terms + A[:, None] * (-np.expm1(-np.outer(D, z)) / z)
        c = np.sum(ph * terms, axis=0) / W
        low += float(np.sum(2.0 * np.abs(c) ** 2))
    return float(min(1.0, max(0.0, 1.0 - low / p_ac)))
