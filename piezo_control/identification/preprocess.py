"""What :func:`~piezo_control.identification.identify` does to a record before it fits it.

* :func:`plan` — the automatic choices: the usable part of the record (cropped after an
  isolated voltage jump the model cannot follow, the settling time after it dropped), the
  decimation, the validation window; each choice comes with a sentence saying so;
* :func:`loop_estimate` — a start point read off the loop geometry: the slope ``P`` of
  the branches, the hysteresis ``h = P u - y + offset`` it implies, and
  ``alpha P, beta, gamma`` from the increments of ``h`` (the Bouc-Wen law (2) is linear in
  them), ``h0`` and ``offset`` from the loop's centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Plan", "plan", "loop_estimate", "JUMP_FRACTION", "TARGET_SAMPLES",
           "VALIDATION_SHARE", "BANDWIDTH_FACTOR"]

#: A one-sample voltage step larger than this fraction of the voltage range is a jump.
JUMP_FRACTION = 0.05
#: ``decimate="auto"`` keeps about this many samples in the fitted window ...
TARGET_SAMPLES = 4000
#: ... and at least this many samples per period of the voltage's bandwidth.
BANDWIDTH_FACTOR = 200
#: ``validate="auto"`` holds out this share of the usable record (its end).
VALIDATION_SHARE = 0.3
#: Fewest samples :func:`plan` leaves for the automatic validation window to be taken.
_MIN_AUTO_SPLIT = 100


@dataclass
class Plan:
    """The automatic choices of :func:`plan` (indices into the validated record)."""

    start: int  #: first usable sample
    stop: int  #: one past the last usable sample
    decimate: int  #: keep every ``decimate``-th sample for the fit
    validate: tuple | None  #: ``(t0, t1)`` held out, or None
    notes: list = field(default_factory=list)  #: what was done, one sentence each
    rest: list = field(default_factory=list)  #: ``(t0, t1)`` spans where the voltage is held
    jumps: list = field(default_factory=list)  #: times of the voltage jumps

    def as_dict(self, t):
        return {"t_start": float(t[self.start]), "t_stop": float(t[self.stop - 1]),
                "samples": int(self.stop - self.start), "decimate": int(self.decimate),
                "validate": None if self.validate is None else [float(v) for v in
                                                                self.validate],
                "rest": [[float(a), float(b)] for a, b in self.rest],
                "jumps": [float(v) for v in self.jumps], "notes": list(self.notes)}


def _held_spans(t, u, min_samples):
    """``(i0, i1)`` spans of at least ``min_samples`` samples where ``u`` does not change."""
    tol = 1e-9 * max(float(np.ptp(u)), 1e-300)
    moving = np.abs(np.diff(u)) > tol
    out, i = [], 0
    for k in np.flatnonzero(moving).tolist() + [u.size - 1]:
        if k - i + 1 >= min_samples:
            out.append((i, k))
        i = k + 1
    return out


def _bandwidth(u, dt):
    """Frequency (Hz) below which 99 % of the energy of ``u - mean(u)`` lies."""
    x = u - u.mean()
    spec = np.abs(np.fft.rfft(x)) ** 2
    if spec.sum() <= 0:
        return 0.0
    cum = np.cumsum(spec) / spec.sum()
    k = int(np.searchsorted(cum, 0.99))
    return float(k / (u.size * dt))


def _dominant(u, dt):
    """Frequency (Hz) of the largest peak of the spectrum of ``u - mean(u)`` (0: none)."""
    spec = np.abs(np.fft.rfft(u - u.mean()))
    k = int(np.argmax(spec[1:])) + 1 if spec.size > 1 else 0
    return float(k / (u.size * dt)) if spec.size > 1 and spec[k] > 0 else 0.0


def _isolated_jumps(u, jumps, window, rest):
    """The jumps the model cannot follow: no other jump within ``window`` samples, a moving
    voltage after, and before it either a moving voltage (a discontinuity of a smooth
    excitation) or the voltage held since the first sample for at least ``rest`` samples
    (the excitation starts from rest with a jump). A held level before a jump elsewhere
    (a staircase, a staircase followed by a sweep) is a step the model follows: it is
    kept."""
    out = []
    for j in jumps:
        near = [k for k in jumps if k != j and abs(k - j) <= window]
        after = np.diff(u[j + 1 : j + 1 + window])
        before = np.diff(u[max(0, j - window) : j + 1])
        moving_after = after.size > 0 and np.mean(after != 0) > 0.5
        moving_before = before.size > 0 and np.mean(before != 0) > 0.5
        from_rest = j + 1 >= rest and bool(np.all(u[: j + 1] == u[0]))
        if not near and moving_after and (moving_before or from_rest):
            out.append(j)
    return out


def plan(t, u, y, dt, *, crop="auto", decimate="auto", validate="auto"):
    """The automatic choices of :func:`identify` for a validated record.

    Parameters
    ----------
    t, u, y : ndarray
        The validated record; ``dt`` its sampling period.
    crop : {"auto", False}
        ``"auto"``: after an *isolated* voltage jump (a one-sample step above
        :data:`JUMP_FRACTION` of the voltage range, followed by a moving voltage, with no
        other jump near it, and preceded by a moving voltage or by a voltage held since the
        first sample over at least 2 % of the record: the start of an excitation from
        rest; not the held steps of a
        staircase, which the model follows) the stage creeps and rings in a way the model does
        not describe: the record is cut into the pieces between such jumps, the longest is
        kept, and a quarter period of the excitation (at most 10 % of the piece) is
        dropped after the jump for the transient to settle. ``False``: use every sample.
    decimate : {"auto"} or int
        ``"auto"``: keep every ``N``-th sample with ``N`` the largest integer that leaves at
        least :data:`TARGET_SAMPLES` samples to fit and :data:`BANDWIDTH_FACTOR` samples
        per period of the voltage's bandwidth (99 % of its energy); ``1`` or an int:
        that decimation.
    validate : {"auto"}, None, or (t0, t1)
        ``"auto"``: the last :data:`VALIDATION_SHARE` (30 %) of the usable record;
        ``None``: no window; a pair is passed through.

    Returns
    -------
    Plan
    """
    n = t.size
    U = float(np.ptp(u))
    notes = []
    steps = np.abs(np.diff(u))
    jumps = (np.flatnonzero(steps > JUMP_FRACTION * U) if U > 0 else np.empty(0, int)).tolist()
    min_rest = max(10, n // 50)
    rest = [(float(t[a]), float(t[b])) for a, b in _held_spans(t, u, min_rest)]
    start, stop = 0, n
    if crop == "auto" and jumps:
        iso = _isolated_jumps(u, jumps, max(10, n // 100), min_rest)
        if iso:
            cuts = [0] + [j + 1 for j in iso] + [n]
            pieces = list(zip(cuts[:-1], cuts[1:], strict=True))
            start, stop = max(pieces, key=lambda p: p[1] - p[0])
            if start > 0:
                f = _dominant(u[start:stop], dt)
                settle = 0.25 / f if f > 0 else 0.0
                skip = min(int(math.ceil(settle / dt)), (stop - start) // 10)
                notes.append(
                    f"the voltage jumps by {steps[start - 1]:.4g} V at t = {t[start]:.6g} s "
                    "(from rest into a moving excitation): the model does not follow the "
                    "stage's transient there; fitting from t = "
                    f"{t[start + skip]:.6g} s (a quarter period, {skip * dt:.3g} s, after "
                    "the jump; give crop=False / --no-crop to fit every sample)")
                start += skip
            if stop < n:
                notes.append(f"fitting up to t = {t[stop - 1]:.6g} s (the voltage jumps "
                             f"at t = {t[stop]:.6g} s)")
    m = stop - start
    if validate == "auto":
        n_val = int(round(VALIDATION_SHARE * m))
        if m - n_val >= _MIN_AUTO_SPLIT and n_val >= 10:
            t0 = float(t[stop - n_val])
            validate = (t0, math.inf if stop == n else float(t[stop - 1]) + 0.5 * dt)
            notes.append(f"validating on the last {100 * VALIDATION_SHARE:.0f} % of the "
                         f"record, t >= {t0:.6g} s (give validate=None / --no-validate to "
                         "fit every sample)")
        else:
            validate = None
    if decimate == "auto":
        n_fit = m if validate is None else int(np.sum(t[start:stop] < validate[0]))
        f = _bandwidth(u[start:stop], dt)
        by_size = n_fit // TARGET_SAMPLES
        by_band = int(1.0 / (BANDWIDTH_FACTOR * f * dt)) if f > 0 else by_size
        decimate = max(1, min(by_size, by_band))
        if decimate > 1:
            notes.append(f"decimating {decimate}x for the fit (dt = {decimate * dt:.4g} s: "
                         f"{n_fit // decimate} samples, {1 / (decimate * dt * f):.0f} per "
                         f"period of the voltage's {f:.3g} Hz bandwidth; the validation runs "
                         "at the full rate; give decimate=1 / --decimate 1 to fit every "
                         "sample)")
    return Plan(start, stop, int(decimate), validate, notes, rest,
                [float(t[j + 1]) for j in jumps[:20]])


def _hysteresis_regression(u, h, step):
    """``(alpha P, beta, gamma)`` from increments of ``h`` over voltage steps >= ``step``."""
    # resample at voltage increments of at least `step` (noise of h averages out)
    idx = [0]
    for k in range(1, u.size):
        if abs(u[k] - u[idx[-1]]) >= step or (k + 1 < u.size and
                                               (u[k + 1] - u[k]) * (u[k] - u[k - 1]) < 0):
            idx.append(k)
    idx = np.asarray(idx)
    du, dh = np.diff(u[idx]), np.diff(h[idx])
    hm = 0.5 * (h[idx][1:] + h[idx][:-1])
    a = np.column_stack([du, -np.abs(du) * hm, -du * np.abs(hm)])
    coef, *_ = np.linalg.lstsq(a, dh, rcond=None)
    return coef, float(np.sum((a @ coef - dh) ** 2))


def loop_estimate(u, y):
    """A start point ``{P, alpha, beta, gamma, h0, offset}`` read off the loop ``y(u)``.

    For a trial slope ``P`` the hysteresis is ``h = P u - y`` up to the offset; its centre
    (``(max + min)/2``) gives the offset, and the law (2) ``dh = alpha P du - beta |du| h -
    gamma du |h|`` is linear in ``alpha P, beta, gamma``: a least-squares fit on the
    increments of ``h`` over voltage steps of 1 % of the range. ``P`` is scanned between
    the least-squares slope of ``y`` on ``u`` and 4 times it; the ``P`` whose law best
    explains the increments, with ``alpha`` in ``(0, 1)``, ``beta >= 0`` and
    ``beta + gamma > 0`` (a bounded loop), is kept. ``M`` and ``B`` are not estimated
    (the loop at low frequency does not show them).

    Examples
    --------
    >>> import numpy as np
    >>> from piezo_control import PZS001
    >>> from piezo_control.identification import simulate_output
    >>> t = np.arange(0, 2, 1e-3)
    >>> u = 50 + 50 * np.sin(2 * np.pi * t)
    >>> est = loop_estimate(u, simulate_output(t, u, PZS001))
    >>> 0.5 < est["P"] / PZS001.P < 2
    True
    """
    from .model import SampledModel

    U = float(np.ptp(u))
    uc = u - u.mean()
    den = float(np.dot(uc, uc))
    s = abs(float(np.dot(uc, y - y.mean()) / den)) if den > 0 else 0.0
    if not s > 0:
        raise ValueError("the record shows no slope of y on u: no loop to read")
    cands = []
    for P in s * np.geomspace(1.05, 2.5, 10):
        h = P * u - y
        off = -0.5 * (h.max() + h.min())
        h = h + off
        (ap, beta, gamma), _ = _hysteresis_regression(u, h, 0.01 * U)
        if 0 < ap / P < 1.5 and beta >= 0 and beta + gamma > 0:
            cands.append((P, ap / P, beta, gamma, float(h[0]), float(off)))
    if not cands:  # no slope gives a bounded loop: a mild default hysteresis
        hs = 0.05 * float(np.ptp(y))
        P, alpha = 1.2 * s, 0.2
        bg = alpha * P / max(hs, 1e-300)
        return {"P": P, "alpha": alpha, "beta": 0.1 * bg, "gamma": 0.9 * bg, "h0": 0.0,
                "offset": float(y.mean() - s * u.mean())}
    # the candidate whose simulated (static) loop is closest to y, the offset profiled
    c = np.array(cands)
    model = SampledModel(u, 1.0)
    with np.errstate(all="ignore"):
        h = model.hysteresis(c[:, 1] * c[:, 0], c[:, 2], c[:, 3], c[:, 4])
        r = y[None, :] - (c[:, :1] * u[None, :] - h)
        off = r.mean(axis=1)
        mse = np.mean((r - off[:, None]) ** 2, axis=1)
    i = int(np.nanargmin(np.where(np.isfinite(mse), mse, np.inf)))
    P, alpha, beta, gamma, h0, _ = cands[i]
    return {"P": float(P), "alpha": float(alpha), "beta": float(beta), "gamma": float(gamma),
            "h0": float(h0), "offset": float(off[i])}
