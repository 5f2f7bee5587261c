"""Segment records of a loop run, status codes and progress reporting."""

from __future__ import annotations

import sys

import numpy as np

__all__ = ["Run", "Progress", "STATUS", "FIELDS", "stall_message", "max_events_message",
           "storm_message", "time_limit_message", "MAX_EVENT_RATE", "STORM_MIN_EVENTS",
           "WALL_CHECK_EVERY"]

#: Status codes of every run, with their names (``status`` of a response).
STATUS = {
    0: "ok",
    1: "max_events",
    2: "zeno",
    3: "nonfinite",
    4: "diverged",
    5: "stalled",
    6: "time_limit",
}
OK, MAX_EVENTS, ZENO, NONFINITE, DIVERGED, STALLED, TIME_LIMIT = range(7)

#: Events per second of simulated time beyond which the continuous trigger's run stops as
#: an event storm (status ``max_events``), once :data:`STORM_MIN_EVENTS` events have
#: fired: inter-event times of 50 ns on average, far below any sampling period of a
#: digital controller, and a run that would go on for minutes (about 70 µs per event).
#: The law ``"desired"`` on the paper's settings, the fastest loop of the test suite,
#: fires 1.1e7 per s in its first millisecond. ``simulate(max_event_rate=...)`` changes it.
MAX_EVENT_RATE = 2e7
#: Events before the rate of :data:`MAX_EVENT_RATE` is judged (a start-up burst is no
#: storm).
STORM_MIN_EVENTS = 10_000
#: Loop iterations (samples or events) between two looks at the clock for ``max_wall``.
WALL_CHECK_EVERY = 1024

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


def max_events_message(max_events, t):
    """The message of a run stopped by ``max_events`` at time ``t``, with its event rate."""
    rate = f", {max_events / t:.3g} events per s of simulated time" if t > 0 else ""
    return f"max_events = {max_events} reached at t = {t:.9g} s{rate}; raise max_events"


def storm_message(events, t, max_event_rate):
    """The message of a continuous-trigger run stopped as an event storm at time ``t``."""
    return (f"event storm: {events} events in the first {t:.3g} s ({events / t:.3g} events "
            f"per s of simulated time, above max_event_rate = {max_event_rate:g} per s); "
            "raise max_event_rate, or use trigger='periodic' with a dt")


def time_limit_message(max_wall, t):
    """The message of a run stopped by ``max_wall`` at simulated time ``t``."""
    return (f"stopped at the time limit (max_wall = {max_wall:g} s of computation) at "
            f"t = {t:.9g} s; raise max_wall or shorten the horizon")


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
