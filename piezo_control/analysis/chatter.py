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

The stage as built (:class:`~piezo_control.Actuator`'s ``slew_rate``, ``delay`` and
``dac_step``) is exact too: the amplifier's input is the converter's output of each command
(``q·round(u/q)``) and changes ``delay`` after its update; with a slew limit ``S`` each
move is the ramp ``±S`` until ``|w − v| = S τ`` (the whole move without a lag), then the
lag's exponential (:func:`~piezo_control.engine.built.slew_voltage`). ``v`` is still
monotone between changes of the input (extremes at those instants), its rate is at most
``S`` (``S`` on a ramp, ``|w − v|/τ`` on the exponential) and the Fourier coefficients of
a ramp are closed form. A current limit ``I`` into a stack of capacitance ``C`` is the slew
limit ``S = I/C``.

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


def _amplifier(actuator):
    """``(tau, S, delay, q)`` of ``actuator``: lag (0: none), slew limit (inf: none),
    transport delay (s) and converter step (0: none)."""
    if actuator is None:
        return 0.0, math.inf, 0.0, 0.0
    tau = 0.0 if actuator.tau is None else float(actuator.tau)
    S = math.inf if actuator.slew_rate is None else float(actuator.slew_rate)
    q = 0.0 if actuator.dac_step is None else float(actuator.dac_step)
    return tau, S, float(actuator.delay), q


def _inputs_of(t, u, actuator):
    """The amplifier's input: the instants it changes (``t_k + delay``) and its values (the
    converter's output of the commands, :func:`~piezo_control.engine.built.dac_voltage`)."""
    from ..engine.built import dac_voltage

    _, _, delay, q = _amplifier(actuator)
    w = u if q == 0.0 else np.array([dac_voltage(float(x), q) for x in u])
    return t + delay, w


def voltage_at_updates(t_events, u_events, actuator):
    """The stack voltage just before each change of the amplifier's input, V.

    Parameters
    ----------
    t_events, u_events : array_like
        Update instants (s, increasing) and the (clipped) commands held from them (V).
    actuator : Actuator or None
        The amplifier (None: ideal).

    Returns
    -------
    ndarray
        ``v(c_k⁻)`` at ``c_k = t_k + delay`` (the update instants without a delay): the
        previous input for an ideal amplifier, else the closed form of ``v' = clip((w −
        v)/τ, −S, S)`` (:func:`~piezo_control.engine.built.slew_voltage`; the lag's
        :func:`~piezo_control.engine.stage.lag_voltage` without a slew limit); 0 V before
        the first.
    """
    t = np.asarray(t_events, dtype=float)
    u = np.asarray(u_events, dtype=float)
    tau, S, _, _ = _amplifier(actuator)
    return _voltages_before(*_inputs_of(t, u, actuator), tau, S)


def _voltages_before(c, w, tau, S):
    """``v(c_k⁻)`` of the amplifier input ``w_k`` arriving at ``c_k`` (0 V before the
    first): :func:`voltage_at_updates` once the input is known."""
    from ..engine.built import slew_voltage

    out = np.empty(c.size)
    v = 0.0
    for k in range(c.size):
        if k > 0:
            v = slew_voltage(v, w[k - 1], c[k] - c[k - 1], tau, S)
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


def _segments(t, u, actuator, t0, t1):
    """The stack voltage over ``[t0, t1]`` as segments ``v(a + s) = c + l s + A e^{−s/τ}``.

    Returns ``(a, D, c, l, A, tau)``: the segments' starts and lengths (``D >= 0``) and
    their coefficients — a hold of the amplifier's input is one segment, or two with a slew
    limit (the ramp ``l = ±S``, then the lag's exponential ``A``, or the input ``c``
    without a lag); ``tau = 0`` for no lag (``A = 0``). Before the first change of the
    input the voltage is the initial 0 V.
    """
    from ..engine.built import slew_ramp_end

    tau, S, _, _ = _amplifier(actuator)
    c_in, w = _inputs_of(t, u, actuator)
    vb = _voltages_before(c_in, w, tau, S)
    starts = np.concatenate(([-math.inf], c_in))
    ends = np.append(c_in, math.inf)
    inputs = np.concatenate(([0.0], w))
    v_start = np.concatenate(([0.0], vb))
    k0 = int(np.searchsorted(starts, t0, side="right")) - 1   # the hold at t0
    k1 = int(np.searchsorted(starts, t1, side="right"))        # holds starting <= t1
    seg = []
    for k in range(k0, k1):
        ck, wk, vk = starts[k], inputs[k], v_start[k]
        lo, hi = max(ck, t0), min(ends[k], t1)
        du = wk - vk
        s1 = 0.0 if k == 0 else slew_ramp_end(du, tau, S)
        sgn = 1.0 if du > 0.0 else -1.0
        ramp = s1 > 0.0 and lo < ck + s1
        if ramp:                                        # on the ramp
            b = min(hi, ck + s1)
            seg.append((lo, b - lo, vk + sgn * S * (lo - ck), sgn * S, 0.0))
            lo = b
        # after the ramp (a hold starting at t1 counts: its right-hand rate is in)
        if (lo < hi or not ramp) and lo <= hi:
            if tau == 0.0 or k == 0:
                seg.append((lo, hi - lo, wk, 0.0, 0.0))
            else:                                       # the exponential from ck + s1
                ve = vk if s1 == 0.0 else wk - sgn * S * tau
                seg.append((lo, hi - lo, wk, 0.0, (ve - wk) * math.exp(-(lo - ck - s1) / tau)))
    a, D, c, lin, A = (np.array(x, dtype=float) for x in zip(*seg, strict=True))
    return a, D, c, lin, A, tau


def _ramp_moment(x):
    """``φ(x) = (1 − e^{−x}(1 + x))/x²`` (so ``∫_0^D s e^{−zs} ds = D² φ(zD)``), complex
    ``x``; its Taylor series ``Σ_j (−1)^j (j+1)/(j+2)! x^j`` where ``|x| < 0.5`` (the closed
    form cancels there)."""
    x = np.asarray(x, dtype=complex)
    out = np.empty_like(x)
    small = np.abs(x) < 0.5
    xs = x[small]
    acc = np.zeros_like(xs)
    for j in range(15, -1, -1):                        # Horner, error < 1e-17 at |x| = 0.5
        acc = acc * xs + (-1) ** j * (j + 1) / math.factorial(j + 2)
    out[small] = acc
    xl = x[~small]
    out[~small] = (1.0 - np.exp(-xl) * (1.0 + xl)) / (xl * xl)
    return out


def stack_voltage_chatter(t_events, u_events, actuator, window) -> dict:
    """Ripple and largest rate of the stack voltage over a window, exact (module notes).

    Parameters
    ----------
    t_events, u_events : array_like
        Update instants (s, increasing, the first at or before ``window[0]``) and the
        commands held from them (V, already clipped by the actuator).
    actuator : Actuator or None
        The amplifier: ideal (None or ``tau=None``) or a first-order lag ``tau``, with its
        slew limit, transport delay and converter step (module notes).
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
        right-hand rate ``|v'|`` over it (a lag or a slew limit), or for an ideal amplifier
        the largest ``|u_k - u_{k-1}|/(t_k - t_{k-1})`` of the commands over the updates
        ``t_k`` in the window (0 when there is none; a delay shifts every update alike).

    Examples
    --------
    >>> from piezo_control import Actuator
    >>> from piezo_control.analysis.chatter import stack_voltage_chatter
    >>> stack_voltage_chatter([0.0, 1.0, 2.0], [1.0, 3.0, 2.0], None, (0.5, 3.0))
    {'ripple_V': 2.0, 'dv_dt_V_s': 2.0}
    """
    t, u, t0, t1 = _inputs(t_events, u_events, window, actuator)
    tau, S, _, _ = _amplifier(actuator)
    a, D, c, lin, A, tau = _segments(t, u, actuator, t0, t1)
    ends = c + lin * D + (A * np.exp(-D / tau) if tau > 0.0 else 0.0)
    values = np.concatenate((c + A, ends))
    if tau == 0.0 and S == math.inf:        # ideal: the slowest ramp that reaches u_k
        ks = np.arange(1, t.size)
        ks = ks[(t[ks] >= t0) & (t[ks] <= t1)]
        rates = np.abs(u[ks] - u[ks - 1]) / (t[ks] - t[ks - 1])
    else:                                   # the right-hand rate at each segment's start
        rates = np.minimum(np.abs(lin) + (np.abs(A) / tau if tau > 0.0 else 0.0), S)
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
    a, D, c, lin, A, tau = _segments(t, u, actuator, t0, t1)
    # moments ∫v, ∫v² of v = c + l s + A e^{-s/τ} on each segment (l A = 0: a segment is
    # a ramp or an exponential)
    m1 = np.sum(c * D + lin * D * D / 2.0)
    m2 = np.sum(c * c * D + c * lin * D * D + lin * lin * D ** 3 / 3.0)
    if tau > 0.0:
        g1 = -np.expm1(-D / tau) * tau
        g2 = -np.expm1(-2.0 * D / tau) * (tau / 2.0)
        m1 += np.sum(A * g1)
        m2 += np.sum(2.0 * c * A * g1 + A * A * g2)
    mean = m1 / W
    p_ac = m2 / W - mean * mean
    scale = max(m2 / W, 1e-300)
    if not p_ac > 1e-13 * scale:
        return 0.0
    n_max = int(math.floor(freq * W * (1.0 + 1e-12)))
    low = 0.0
    ramps = np.any(lin != 0.0)
    for n0 in range(1, n_max + 1, _BLOCK):
        n = np.arange(n0, min(n_max, n0 + _BLOCK - 1) + 1, dtype=float)
        w = 2.0 * math.pi * n / W                              # rad/s
        ph = np.exp(-1j * np.outer(a - t0, w))                 # e^{-iω(a - t0)}
        iw = 1j * w
        zD = np.outer(D, iw)
        held = -np.expm1(-zD) / iw                             # ∫_0^D e^{-iωs} ds
        terms = c[:, None] * held
        if ramps:                                              # ∫_0^D s e^{-iωs} ds
            terms = terms + lin[:, None] * (D * D)[:, None] * _ramp_moment(zD)
        if tau > 0.0:
            z = 1.0 / tau + iw
            terms = terms + A[:, None] * (-np.expm1(-np.outer(D, z)) / z)
        cn = np.sum(ph * terms, axis=0) / W
        low += float(np.sum(2.0 * np.abs(cn) ** 2))
    return float(min(1.0, max(0.0, 1.0 - low / p_ac)))
