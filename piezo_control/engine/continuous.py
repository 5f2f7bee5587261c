"""Exact event instants of the ETSMC's trigger rule: the continuous trigger.

Between two events the voltage is held, so the stage's ``h`` is constant and its mechanics
are linear with a constant force term: their flow is closed form. At an event the policy
evaluates the law (14) and the voltage jump moves ``h`` by the exact jump map (see
:ref:`exact-events`).

The first instant where the rule fires is found by *safe stepping* on the rule's *gap*
``g(τ)`` (an event when ``g <= 0``; for (21), ``g = θ - φ`` with the analytic event-error
norm ``φ(τ) = ‖x̃(t_i) - x̃(τ)‖`` and ``θ = σμ/(L‖c‖)``): from a point ``τ_k`` with
``g(τ_k) > 0`` the next point is the largest ``Δ`` for which the rule's *lower bound* of
``g`` over ``[τ_k, τ_k + Δ]`` stays ``>= 0`` (:mod:`piezo_control.controllers.triggers`; for (21)
``φ(τ_k) + ‖x̃'(τ_k)‖ Δ + D₂ Δ²/2 <= θ``). The bounds are built from ``x̃(τ_k)``,
``x̃'(τ_k)`` and ``D₂``, a bound of ``‖x̃''‖`` for the rest of the hold: the stage part
``[ÿ, y⃛]`` solves the homogeneous mechanics, whose energy norm ``sqrt((K/M) p² + q²)``
never grows when ``B >= 0``, and the reference part is bounded by
:attr:`~piezo_control.Reference.derivative_bounds`. Since for (21) ``φ' <= ‖x̃'‖``,
``φ(τ+Δ) <= φ(τ) + ‖x̃'‖Δ + D₂Δ²/2``: no crossing can lie before the next point, none is
ever missed. The iteration converges to the crossing from below and stops when the step is
below ``time_tol`` and a probe ``10·time_tol`` later is past the threshold (or the Newton
estimate of the crossing lies within it), so event times are located to ``<= 10·time_tol``.
The time-based rules (``"petc"``, ``"dwell"``) step straight to their check instants.
"""

from __future__ import annotations

import functools
import math
import time

from ..controllers.laws import hold_error_integral
from ..controllers.triggers import make_trigger, safe_step
from ..model.hysteresis import jump_scalar
from .records import (
    DIVERGED,
    MAX_EVENT_RATE,
    MAX_EVENTS,
    NONFINITE,
    OK,
    STORM_MIN_EVENTS,
    TIME_LIMIT,
    WALL_CHECK_EVERY,
    ZENO,
    Progress,
    Run,
    max_events_message,
    stop_message,
    storm_message,
    time_limit_message,
)

__all__ = ["run_continuous", "check_reference_bounds", "safe_step"]


def check_reference_bounds(ref, name="reference"):
    """Raise unless ``ref`` has finite bounds on ``|xd''|`` and ``|xd'''|`` (no-miss proof)."""
    acc_b, jerk_b = ref.derivative_bounds
    if not (math.isfinite(acc_b) and math.isfinite(jerk_b)):
        raise ValueError(
            f"the continuous trigger needs finite bounds on the 2nd and 3rd derivatives of the "
            f"{name} to guarantee no event is missed; {ref!r} has derivative_bounds="
            f"{ref.derivative_bounds!r} "
            "(give acc_bound= and jerk_bound= to FunctionReference, or use trigger='periodic')"
        )
    return math.hypot(acc_b, jerk_b)


def run_continuous(policy, plant, ref, T, y, v, h, u_prev, *, h_model=None,
                   y_limit=math.inf, max_events, time_tol, zeno_tol, zeno_count,
                   progress, max_event_rate=MAX_EVENT_RATE, max_wall=None) -> Run:
    """The ETSMC loop with the exact event instants of its trigger rule (module notes).

    Parameters
    ----------
    policy : ETSMCPolicy
        Supplies ``law_step`` (the event) and ``controller`` (the rule, ``ETSMC.rule``).
    plant : Stage
        The stage (:class:`~piezo_control.engine.stage.Stage`): closed-form flow between
        events, or, with an amplifier lag or a disturbance, its exact evaluator and the
        bound of the integral of ``|f''|`` of its force, which enters the bound ``D2``.
    ref : Reference
    T : float
    y, v, h, u_prev : float
        Initial stage state.
    max_event_rate : float, optional
        Events per second of simulated time beyond which the run stops as an event storm
        (status ``max_events``, once :data:`~piezo_control.engine.records.STORM_MIN_EVENTS`
        events have fired).
    max_wall : float, optional
        Seconds of computation after which the run stops (status ``time_limit``; the clock
        is read every :data:`~piezo_control.engine.records.WALL_CHECK_EVERY` events).
    """
    rows = []
    mech = plant.mech
    a, b = mech.a, mech.b
    ef = mech.euclid_factor
    ref_d2 = check_reference_bounds(ref)
    rule = make_trigger(policy.controller, mech=mech)
    rstate = rule.initial_state()
    hold = rule.hold(ref.evaluate)
    start, geval, gap_at, rate, end = hold.start, hold.eval, hold.gap_at, hold.rate, hold.end
    stateful = bool(rstate)
    P = plant.P
    ap, beta, gamma = plant.element
    closed, lag = plant.closed_form, plant.tau is not None
    law_step = policy.law_step
    advance = getattr(policy, "advance_hold", None)   # a law's state that flows (laws.py)
    rev = ref.evaluate
    flow = mech.flow_scalar
    kinks = set(ref.breakpoints) | set(plant.breakpoints)
    bps = [bp for bp in sorted(kinks) if 0.0 < bp < T]
    ibp = 0
    probe = 10.0 * time_tol
    # the search must advance: steps below this floor are counted, and too many stop the run
    min_step = max(time_tol, 1e-15 * T)
    state = policy.initial_state(u_prev, h if h_model is None else h_model)
    vs = u_prev
    t = 0.0
    status, message = OK, f"reached the horizon T = {T:g} s"
    small = 0
    prog = Progress(progress, T, "continuous trigger")
    deadline = math.inf if max_wall is None else time.perf_counter() + max_wall
    while True:
        xd, xd1, xd2, _ = rev(t)
        u, s, state = law_step(state, y, v, xd, xd1, xd2)
        e1, e2 = state[2], state[3]
        hp = h if lag else jump_scalar(h, u - vs, ap, beta, gamma)
        rows.append((t, y, v, h, hp, u, s, True, vs))
        if not (math.isfinite(u) and math.isfinite(hp) and math.isfinite(v)
                and -y_limit < y < y_limit):
            status = DIVERGED if math.isfinite(y) and math.isfinite(u) and \
                math.isfinite(hp) and math.isfinite(v) else NONFINITE
            message = (stop_message(status, t, y, y_limit) if status == DIVERGED else
                       f"non-finite state at t = {t:.9g} s (u = {u!r}, h = {hp!r}, y = {y!r})")
            break
        n_ev = len(rows)
        if n_ev >= max_events:
            status, message = MAX_EVENTS, max_events_message(max_events, t)
            break
        if n_ev >= STORM_MIN_EVENTS and n_ev > max_event_rate * t:
            status, message = MAX_EVENTS, storm_message(n_ev, t, max_event_rate)
            break
        if n_ev % WALL_CHECK_EVERY == 0 and time.perf_counter() > deadline:
            status, message = TIME_LIMIT, time_limit_message(max_wall, t)
            break
        prog.update(t)
        w = P * u - hp
        while ibp < len(bps) and bps[ibp] <= t:
            ibp += 1
        t_stop = bps[ibp] if ibp < len(bps) else T
        if closed:
            at = functools.partial(flow, y, v, w)
        else:
            at = plant.evaluator(y, v, h, vs, u, t, T - t + 2.0 * probe)
        # ---- find the next event by safe stepping on the rule's gap g(tau) ----
        start(t, e1, e2, rstate, at)
        tau = 0.0
        yk, vk = y, v
        r0, r1, r2 = xd, xd1, xd2
        event_tau = None
        crawl = 0
        while True:
            if closed:
                acc = -a * (yk - w) - b * vk
                jerk = -a * vk - b * acc
                d2b = ef * math.sqrt(a * acc * acc + jerk * jerk) + ref_d2
            else:
                f, fp, bound = plant.force_derivatives(h, vs, u, t, tau, hp, t_stop - t - tau)
                acc = -a * (yk - f) - b * vk
                jerk = -a * (vk - fp) - b * acc
                d2b = ef * (math.sqrt(a * acc * acc + jerk * jerk) + a * bound) + ref_d2
            d1, d2 = vk - r1, acc - r2           # x̃'(τ)
            gap, dtau = geval(tau, yk - r0, vk - r1, d1, d2, d2b)
            if gap <= 0.0:
                event_tau = tau
                break
            if not (dtau == dtau and gap == gap):   # NaN from a non-finite state
                event_tau = None
                status = NONFINITE
                message = f"non-finite event search at t = {t + tau:.9g} s"
                break
            if dtau <= time_tol:
                # Converged from below. If g is falling fast enough (rate -g' = dgap), the
                # crossing is within gap/dgap <= probe of τ: take the Newton estimate.
                # Otherwise confirm with a probe point.
                dgap = rate(tau, yk - r0, vk - r1, d1, d2)
                if dgap > 0.0 and gap <= dgap * probe:
                    event_tau = tau + gap / dgap
                    break
                yp, vp = at(tau + probe)
                q0, q1, _, _ = rev(t + tau + probe)
                if gap_at(tau + probe, yp - q0, vp - q1) <= 0.0:
                    event_tau = tau + dtau
                    break
                dtau = probe
            if dtau < min_step:
                crawl += 1
                if crawl > 1000:
                    event_tau = None
                    status = ZENO
                    message = (f"the event search stalled at t = {t + tau:.9g} s (steps below "
                               f"{min_step:g} s)")
                    break
            tnew = tau + dtau
            if t + tnew >= t_stop:
                tnew = t_stop - t
                yk, vk = at(tnew)
                if t_stop >= T:
                    event_tau = None
                    tau = tnew
                    break
                # a breakpoint of the reference: check the trigger with its right limit
                r0, r1, r2, _ = rev(t_stop)
                if gap_at(tnew, yk - r0, vk - r1) <= 0.0:
                    event_tau = tnew
                    break
                ibp += 1
                t_stop = bps[ibp] if ibp < len(bps) else T
                tau = tnew
                continue
            tau = tnew
            yk, vk = at(tau)
            r0, r1, r2, _ = rev(t + tau)
        if status != OK:
            t = t + tau
            break
        if event_tau is None:
            break
        y1, v1 = at(event_tau)
        if advance is not None:
            state = advance(state, event_tau, functools.partial(
                hold_error_integral, at, rev, t, event_tau, y, v, y1, v1,
                w if closed else None, a, b, kinks), y1 - rev(t + event_tau)[0])
        y, v = y1, v1
        if stateful:
            rstate = end(event_tau)
        if lag:
            vs_new = plant.voltage(vs, u, event_tau)
            h, vs = jump_scalar(h, vs_new - vs, ap, beta, gamma), vs_new
        else:
            h, vs = hp, u
        t_new = t + event_tau
        if event_tau < zeno_tol:
            small += 1
            if small >= zeno_count:
                status = ZENO
                message = (f"Zeno behaviour: {zeno_count} consecutive inter-event times below "
                           f"{zeno_tol:g} s at t = {t_new:.9g} s")
                t = t_new
                break
        else:
            small = 0
        t = t_new
    return Run(rows, status, message, T if status == OK else t)
