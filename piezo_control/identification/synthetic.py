"""Synthetic identification records: excitations and the exact model response plus noise."""

from __future__ import annotations

from collections import namedtuple

import numpy as np

from .._validate import check_memory, positive, real, real_array
from ..io.data import MIN_SAMPLES
from ..model.params import PZS001, BoucWenParams, as_params
from .model import simulate_output

__all__ = ["EXCITATIONS", "SyntheticData", "excitation", "synthetic_data",
           "check_staircase_size", "STAIRCASE_HOLD", "MIXED_STAIRCASE_SHARE"]

#: The excitation kinds of :func:`excitation`.
EXCITATIONS = ("mixed", "staircase", "sine", "nested")
#: Shortest hold of a staircase level, s, and the share of a ``mixed`` record that is a
#: staircase.
STAIRCASE_HOLD = 0.1
MIXED_STAIRCASE_SHARE = 0.4
#: Float64 arrays of one entry per staircase level (holds, edges, levels) and temporaries.
_STAIRCASE_ROWS = 4


def check_staircase_size(kind, span, what, how):
    """Refuse, before drawing it, a staircase larger than the memory budget.

    Parameters
    ----------
    kind : str
        The excitation kind (only ``"staircase"`` and ``"mixed"`` have levels).
    span : float
        Length of the record, s.
    what, how : str
        How the message names the record (e.g. ``"--duration 1e9 s"``) and the remedy.

    Raises
    ------
    ValueError
        With the size the levels would need.
    """
    share = {"staircase": 1.0, "mixed": MIXED_STAIRCASE_SHARE}.get(kind, 0.0)
    if not share:
        return
    levels = share * span / STAIRCASE_HOLD + 3.0      # a float: no overflow for any span
    check_memory(8.0 * _STAIRCASE_ROWS * levels,
                 f"{levels:.3g} staircase levels ({what}, one level per "
                 f"{STAIRCASE_HOLD:g}-0.3 s)", how)


class SyntheticData(namedtuple("SyntheticData", "t u y y_true")):
    """A synthetic record: times ``t`` (s), voltage ``u`` (V), noisy ``y`` and noise-free
    ``y_true`` (µm)."""

    __slots__ = ()


def excitation(kind, t, *, amplitude=100.0, frequency=1.0, seed=None):
    """A voltage excitation for identification experiments, between 0 and ``amplitude``.

    Parameters
    ----------
    kind : {"mixed", "staircase", "sine", "nested"}
        ``"staircase"``: random levels held for 0.1–0.3 s (transients excite ``M`` and
        ``B``, the levels trace minor loops of every size); ``"sine"``: ``A (1 - cos 2π f
        t)/2``; ``"nested"``: the same sweep with an amplitude decaying to 10 %, giving nested
        loops; ``"mixed"`` (the default of :func:`synthetic_data`): a staircase over the
        first 40 % of the record followed by the nested sweeps.
    t : array_like, shape (n,)
        Sample times, s.
    amplitude : float, optional
        Peak voltage, V.
    frequency : float, optional
        Sweep frequency of ``"sine"`` and ``"nested"``, Hz.
    seed : int or numpy.random.Generator, optional
        Seed of the random levels.

    Returns
    -------
    ndarray, shape (n,)

    Examples
    --------
    >>> import numpy as np
    >>> from piezo_control.identification import excitation
    >>> u = excitation("sine", np.linspace(0, 1, 5), amplitude=10.0)
    >>> np.round(u, 6).tolist()
    [0.0, 5.0, 10.0, 5.0, 0.0]
    """
    if kind not in EXCITATIONS:
        raise ValueError(f"`kind` must be one of {', '.join(EXCITATIONS)}, got {kind!r}")
    t = real_array("t", t, ndim=None)
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"`t` must be a 1-D array of at least 2 samples, got shape {t.shape}")
    amplitude = positive("amplitude", amplitude)
    frequency = positive("frequency", frequency)
    rng = np.random.default_rng(seed)
    tau = t - t[0]
    span = tau[-1] if tau[-1] > 0 else 1.0
    check_staircase_size(kind, float(tau[-1]), f"`t` spans {float(tau[-1]):g} s",
                         "use a shorter record or kind='sine'/'nested'")
    if not np.isfinite(2.0 * np.pi * frequency * span):
        raise ValueError(f"`frequency` x duration overflows, got frequency={frequency!r}")

    def staircase(tt):
        holds = rng.uniform(STAIRCASE_HOLD, 0.3,
                            int(np.ceil((tt[-1] - tt[0]) / STAIRCASE_HOLD)) + 2)
        edges = tt[0] + np.concatenate([[0.0], np.cumsum(holds)])
        levels = rng.uniform(0.0, amplitude, holds.size)
        levels[0] = 0.0
        return levels[np.clip(np.searchsorted(edges, tt, side="right") - 1, 0, holds.size - 1)]

    def sweep(tt, decay):
        env = 1.0 - 0.9 * (tt - tt[0]) / max(tt[-1] - tt[0], 1e-300) if decay else 1.0
        return amplitude * env * (1 - np.cos(2 * np.pi * frequency * (tt - tt[0]))) / 2

    if kind == "staircase":
        return staircase(tau)
    if kind == "sine":
        return sweep(tau, False)
    if kind == "nested":
        return sweep(tau, True)
    split = tau <= MIXED_STAIRCASE_SHARE * span
    out = np.empty_like(tau)
    out[split] = staircase(tau[split])
    if np.any(~split):
        out[~split] = sweep(tau[~split], True)
    return out


def synthetic_data(params: BoucWenParams = PZS001, *, duration=10.0, dt=5e-4, u=None,
                   kind="mixed", amplitude=100.0, frequency=1.0, noise=0.0, offset=0.0, h0=0.0,
                   seed=None):
    """A synthetic identification record from a known parameter set.

    The exact sampled response (:func:`simulate_output`, the model of objective (3)) to an
    excitation, plus white Gaussian measurement noise.

    Parameters
    ----------
    params : BoucWenParams, optional
        The true parameters (default PZS001).
    duration, dt : float, optional
        Record length and sampling period, s (``n = round(duration/dt) + 1`` samples).
    u : array_like, optional
        The voltage samples; default :func:`excitation` of ``kind``.
    kind, amplitude, frequency : optional
        Passed to :func:`excitation`.
    noise : float, optional
        Standard deviation of the measurement noise, µm (the MSE of the true model is
        about ``noise**2``).
    offset, h0 : float, optional
        Sensor offset and initial hysteresis state, µm.
    seed : int, optional
        Seed of the excitation and the noise.

    Returns
    -------
    SyntheticData
        ``(t, u, y, y_true)``.

    Examples
    --------
    >>> from piezo_control.identification import synthetic_data
    >>> d = synthetic_data(duration=1.0, dt=1e-3, noise=0.01, seed=0)
    >>> d.t.size, round(float(((d.y - d.y_true) ** 2).mean()) / 1e-4, 1)
    (1001, 1.0)
    """
    p = as_params(params)
    duration = positive("duration", duration)
    dt = positive("dt", dt)
    noise = real("`noise`", noise)
    if noise < 0:
        raise ValueError(f"`noise` must be >= 0, got {noise!r}")
    ratio = duration / dt
    if not ratio < 2**53:
        raise ValueError(f"`duration`/`dt` = {ratio:.3g} samples is too many")
    n = int(round(ratio)) + 1
    check_memory(8.0 * 4 * n, f"a record of {n:,} samples", "use a shorter duration or larger dt")
    if n < MIN_SAMPLES:
        raise ValueError(f"`duration`/`dt` gives {n} samples; need at least {MIN_SAMPLES}")
    t = np.arange(n) * dt
    rng = np.random.default_rng(seed)
    if u is None:
        u = excitation(kind, t, amplitude=amplitude, frequency=frequency, seed=rng)
    else:
        u = np.asarray(u, dtype=float)
        if u.shape != t.shape:
            raise ValueError(f"`u` must have {n} samples (duration/dt + 1), got shape {u.shape}")
    y_true = simulate_output(t, u, p, h0=h0, offset=offset)
    y = y_true + noise * rng.standard_normal(n) if noise > 0 else y_true.copy()
    return SyntheticData(t, np.asarray(u, dtype=float), y, y_true)
