"""Segment records of a loop run, status codes and progress reporting."""

from __future__ import annotations

import sys

import numpy as np

__all__ = ["Run", "Progress", "STATUS", "FIELDS", "stall_message"]

#: Status codes of every run, with their names (``status`` of a response).
STATUS = {
    0: "ok",
    1: "max_events",
    2: "zeno",
    3: "nonfinite",
    4: "diverged",
    5: "stalled",
}
OK, MAX_EVENTS, ZENO, NONFINITE, DIVERGED, STALLED = range(6)

#: A hold longer than this (s) is a *quiet trigger* for the assessment of a run
#: (:func:`piezo_control.studies.tune_metrics.quiet_error`): the largest ``|x̃1|`` over
#: the error window's part of such holds misses a spec whose ``error`` it exceeds.
QUIET_GAP_S = 0.01

#: Fields of one segment row: start time, stage position and velocity at the start,
#: stage ``h`` before and after the voltage jump (equal with an amplifier lag), the
#: commanded voltage, the policy's auxiliary output (``s`` for the SMC laws), event flag
#: (1 where the law was evaluated), stack voltage at the start (``u(t⁻)`` without a lag).
FIELDS = ("t", "y", "v", "h", "hp", "u", "aux", "event", "vs")


class Run:
    """What an engine returns: the segment rows, a status, a message and the time reached."""

    __slots__ = ("rows", "status", "message", "t_end")

    def __init__(self, rows, status, message, t_end):
        self.rows, self.status, self.message, self.t_end = rows, status, message, t_end

    def arrays(self) -> dict:
        """The rows as one float array per field."""
        data = np.array(self.rows, dtype=float).reshape(-1, len(FIELDS))
        return {k: data[:, i].copy() for i, k in enumerate(FIELDS)}


def stop_message(status, t, y=None, y_limit=None):
    """The message of a run that stopped early at time ``t``."""
    if status == NONFINITE:
        return f"non-finite state at t = {t:.9g} s (y = {y!r})"
    if status == DIVERGED:
        return f"diverged: |y| = {abs(y):.3g} µm > y_limit = {y_limit:g} µm at t = {t:.9g} s"
    raise ValueError(status)


def stall_message(t_last, T, s_end, band):
    """The message of a *stalled* ETSMC run, or None if it is not stalled.

    The trigger (21) fires on the *change* of ``x̃`` since the last event; with a large
    threshold (or a stage the model does not match) the loop can settle with the trigger
    silent and the error outside the band ``|s| < μ/L`` of (20) — a dead controller that
    would otherwise count as a success. Criterion: no event during the last half of the
    horizon ``T`` and ``|s|`` at the last sample above ``band``.
    """
    if T - t_last <= 0.5 * T or not abs(s_end) > band:
        return None
    return (f"stalled: no event since t = {t_last:.6g} s while |s| = {abs(s_end):.3g} stays "
            f"above the band mu/L = {band:.3g} (20); the trigger threshold is too large for "
            "this loop")


class Progress:
    """Prints ``label: NN% (t = ...)`` to stderr every 10 % of the horizon, if enabled."""

    def __init__(self, enabled, T, label):
        self.enabled, self.T, self.label = enabled, T, label
        self.next = 0.1

    def update(self, t):
        if self.enabled and t >= self.next * self.T:
            print(f"  {self.label}: {100 * t / self.T:3.0f}% (t = {t:.3g} s)", file=sys.stderr,
                  flush=True)
            while self.next * self.T <= t:
                self.next += 0.1
