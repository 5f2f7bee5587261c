"""The exact sampled loop for any policy.

At ``t_k = k dt`` the policy sees the measured ``y, ẏ`` and the reference, and commands
``u_k``; the stage is then advanced by its exact zero-order-hold step (the voltage jump
moves ``h`` by the exact jump map and the mechanics flow in closed form, see
:ref:`exact-zoh`), in a plain scalar loop — a few µs per sample instead of about 130 µs for
``ct.input_output_response`` of the equivalent interconnect.
"""

from __future__ import annotations

import math
import time

from .records import (
    DIVERGED,
    MAX_EVENTS,
    NONFINITE,
    OK,
    TIME_LIMIT,
    WALL_CHECK_EVERY,
    Progress,
    Run,
    max_events_message,
    stop_message,
    time_limit_message,
)

__all__ = ["run_sampled"]


def run_sampled(policy, stage_step, t, xd, xd1, xd2, y, v, h, u_prev, *, h_model=None,
                y_limit=math.inf, max_events=None, progress=False, max_wall=None) -> Run:
    """Run ``policy`` against ``stage_step`` on the sample instants ``t``.

    Parameters
    ----------
    policy : Policy
    stage_step : callable
        ``(y, ydot, h, vs, u, t) -> (y', ydot', h', vs', h_plus)``, the exact step of the
        stage over one sample (:meth:`piezo_control.engine.stage.Stage.zoh`); ``vs`` is the
        stack voltage (``u(t⁻)`` without an amplifier lag).
    t, xd, xd1, xd2 : list of float
        Sample instants and the reference with its derivatives there.
    y, v, h, u_prev : float
        Initial stage state (``u_prev = u(0⁻)``, also the initial stack voltage).
    h_model : float, optional
        Initial ``h`` of the policy's internal model (default ``h``).
    y_limit : float, optional
        A run with ``|y| >= y_limit`` stops as diverged.
    max_events : int, optional
        Stop after this many law evaluations.
    progress : bool, optional
    max_wall : float, optional
        Stop (status ``time_limit``) once this many seconds of computation have passed
        (the clock is read every :data:`~piezo_control.engine.records.WALL_CHECK_EVERY`
        samples); None: no limit.

    Returns
    -------
    Run
        One row per sample.
    """
    rows = []
    append = rows.append
    step = policy.step
    state = policy.initial_state(u_prev, h if h_model is None else h_model)
    n = len(t)
    n_events = 0
    max_events = math.inf if max_events is None else max_events
    prog = Progress(progress, t[-1] if t[-1] > 0 else 1.0, policy.name)
    every = max(1, n // 10)
    vs = u_prev
    deadline = math.inf if max_wall is None else time.perf_counter() + max_wall
    for i in range(n):
        u, aux, event, state = step(state, y, v, xd[i], xd1[i], xd2[i])
        y1, v1, h1, vs1, hp = stage_step(y, v, h, vs, u, t[i])
        append((t[i], y, v, h, hp, u, aux, event, vs))
        if not -y_limit < y1 < y_limit:
            status = NONFINITE if math.isnan(y1) or math.isinf(y1) else DIVERGED
            tt = t[i + 1] if i + 1 < n else t[i]
            return Run(rows, status, stop_message(status, tt, y1, y_limit), tt)
        if event:
            n_events += 1
            if n_events >= max_events:
                return Run(rows, MAX_EVENTS, max_events_message(max_events, t[i]), t[i])
        y, v, h, vs = y1, v1, h1, vs1
        if progress and i % every == 0:
            prog.update(t[i])
        if i % WALL_CHECK_EVERY == WALL_CHECK_EVERY - 1 and time.perf_counter() > deadline:
            return Run(rows, TIME_LIMIT, time_limit_message(max_wall, t[i]), t[i])
    return Run(rows, OK, f"reached the horizon T = {t[-1]:g} s ({n} samples)", t[-1])
