"""The exact event-driven simulator of the ETSMC loop.

Between two events the voltage is held, so ``h`` is constant and the mechanics are linear
with a constant force term: their flow is closed form (:mod:`piezo_control._mechanics`,
DESIGN fact 1). At an event the law (14) is evaluated with ``h(t_i⁻)`` and the voltage
jump moves ``h`` by the exact jump map (DESIGN fact 2). Hence no ODE solver, no step-size
error: the loop is simulated *exactly* (to floating-point rounding).

Two triggering modes:

``"continuous"``
    Event instants of rule (21) are exact. The first crossing of ``‖x̃(t_i) - x̃(t)‖ = θ``
    (``θ = σμ/(L‖c‖)``) is found by *safe stepping* on the analytic event-error norm
    ``φ(τ)``: from a point ``τ_k`` with ``φ(τ_k) < θ`` the next point is the largest ``Δ``
    with ``φ(τ_k) + ‖x̃'(τ_k)‖ Δ + D₂ Δ²/2 <= θ``, where ``D₂`` bounds ``‖x̃''‖`` for the
    rest of the hold: the plant part ``[ÿ, y⃛]`` solves the homogeneous mechanics, whose
    energy norm ``sqrt((K/M) p² + q²)`` never grows when ``B >= 0``, and the reference part
    is bounded by :attr:`Reference.derivative_bounds`. Since ``φ' <= ‖x̃'‖``, no crossing can
    lie before the next point: none is ever missed. The iteration converges to the
    crossing from below (quadratically when the motion is radial) and stops when the step
    is below ``time_tol`` and a probe ``10·time_tol`` later is past the threshold, so event
    times are located to ``<= 10·time_tol`` (1e-12 s by default).

``"periodic"``
    The trigger is checked at ``t = k dt`` only (a digital controller): exactly the loop of
    :func:`piezo_control.etsmc_loop` simulated by ``ct.input_output_response``, with the
    same floating-point operations, but far faster.

The law and the trigger are those of :mod:`piezo_control.control` — the same functions
the python-control blocks call.
"""

from __future__ import annotations

import math
import numbers
import sys
import time as _time

import control as ct
import numpy as np

from ._mechanics import Mechanics
from ._validate import as_controller, as_params, positive
from .control import LawConstants, smc_law, trigger_fired
from .hysteresis import jump_scalar
from .params import ETSMC, PZS001, BoucWenParams
from .plant import zoh_step
from .reference import Reference

__all__ = ["simulate", "simulate_many", "EventResponse", "OUTPUT_LABELS"]

#: Outputs of an :class:`EventResponse`, in order.
OUTPUT_LABELS = ("y", "ydot", "e", "edot", "u", "s", "h")
_STATE_LABELS = ("position", "velocity", "hysteresis")
_INPUT_LABELS = ("xd", "xd_dot", "xd_ddot")

_STATUS_OK, _STATUS_MAX_EVENTS, _STATUS_ZENO, _STATUS_NONFINITE = 0, 1, 2, 3


class EventResponse(ct.TimeResponseData):
    """Result of :func:`simulate`: a ``ct.TimeResponseData`` with event information.

    The time series (``.time``, ``.outputs``, ``.states``, ``.inputs``) are on the output
    grid; ``.plot()``, ``.to_pandas()`` and ``ct.time_response_plot`` work as for any
    python-control response. Outputs: ``y, ydot, e (= x̃1), edot (= x̃2), u, s, h``
    (right-continuous: at an event instant, ``u`` and ``h`` are the values after it);
    states ``position, velocity, hysteresis``; inputs ``xd, xd_dot, xd_ddot``.

    Attributes
    ----------
    t_events : ndarray
        Event instants ``t_i`` (the first is 0).
    u_events, s_events, h_events : ndarray
        Voltage applied at each event, ``s(t_i)``, and ``h(t_i⁻)`` used by the law.
    y_events, ydot_events : ndarray
        Plant position and velocity at each event.
    e_events : ndarray, shape (2, n_events)
        ``x̃(t_i)``.
    success : bool
        False if the run stopped early (see ``status`` and ``message``).
    status : int
        0 reached the horizon; 1 ``max_events`` reached; 2 Zeno behaviour; 3 non-finite state.
    message : str
        What happened, and when.
    trigger : str
        ``"continuous"`` or ``"periodic"``; ``dt`` the sampling period (or None).
    t_final : float
        Time reached (``T`` on success).
    wall_time : float
        Seconds spent in the event loop.
    """

    def __init__(self, time, outputs, states, inputs, *, events, trigger, dt, status,
                 message, t_final, reference, plant_params, controller, wall_time):
        super().__init__(
            time, outputs, states, inputs,
            output_labels=list(OUTPUT_LABELS), state_labels=list(_STATE_LABELS),
            input_labels=list(_INPUT_LABELS),
            title=f"ETSMC ({trigger} trigger), {reference!r}", sysname="etsmc",
            success=status == _STATUS_OK, message=message, plot_inputs=False,
        )
        self.t_events = events["t"]
        self.u_events = events["u"]
        self.s_events = events["s"]
        self.h_events = events["h"]
        self.y_events = events["y"]
        self.ydot_events = events["v"]
        self.e_events = np.vstack([events["e1"], events["e2"]])
        self.status = status
        self.trigger = trigger
        self.dt = dt
        self.t_final = t_final
        self.reference = reference
        self.plant_params = plant_params
        self.controller = controller
        self.wall_time = wall_time

    @property
    def inter_event_times(self):
        """``T_i = t_{i+1} - t_i`` (length ``n_events - 1``)."""
        return np.diff(self.t_events)

    @property
    def n_events(self) -> int:
        """Number of events, including the one at ``t = 0``."""
        return int(self.t_events.size)

    def output(self, name):
        """The output trace called ``name`` (one of :data:`OUTPUT_LABELS`)."""
        try:
            return self.outputs[OUTPUT_LABELS.index(name)]
        except ValueError:
            raise ValueError(f"unknown output {name!r}; outputs are {OUTPUT_LABELS}") from None

    def __repr__(self):
        return (f"<EventResponse {self.trigger}: {self.n_events} events in "
                f"[0, {self.t_final:g}] s, success={self.success}>")


# ----------------------------------------------------------------------------
# argument handling
# ----------------------------------------------------------------------------
def _initial(initial_state):
    if initial_state is None:
        return 0.0, 0.0, 0.0, 0.0
    keys = ("y", "ydot", "h", "u")
    if isinstance(initial_state, dict):
        unknown = sorted(set(initial_state) - set(keys))
        if unknown:
            raise ValueError(f"`initial_state` has unknown key(s) {unknown}; allowed: {keys}")
        vals = [initial_state.get(k, 0.0) for k in keys]
    else:
        vals = list(np.asarray(initial_state, dtype=float).ravel())
        if len(vals) != 4:
            raise ValueError("`initial_state` must be a dict with keys y, ydot, h, u or a "
                             f"sequence of 4 values [y, ydot, h, u(0-)], got {initial_state!r}")
    out = []
    for k, v in zip(keys, vals, strict=True):
        if isinstance(v, bool) or not isinstance(v, (numbers.Real, np.floating)):
            raise TypeError(f"`initial_state[{k!r}]` must be a real number, got {v!r}")
        if not math.isfinite(float(v)):
            raise ValueError(f"`initial_state[{k!r}]` must be finite, got {v!r}")
        out.append(float(v))
    return tuple(out)


def _check_int(name, value, minimum):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"`{name}` must be an integer >= {minimum}, got {value!r}")
    return int(value)


# ----------------------------------------------------------------------------
# event loops
# ----------------------------------------------------------------------------
class _Recorder:
    """Event records, one tuple per event (one ``append`` on the hot path)."""

    FIELDS = ("t", "y", "v", "h", "hp", "u", "s", "e1", "e2")

    def __init__(self):
        self.rows = []

    def __len__(self):
        return len(self.rows)

    def arrays(self):
        data = np.array(self.rows, dtype=float).reshape(-1, len(self.FIELDS))
        return {k: data[:, i].copy() for i, k in enumerate(self.FIELDS)}


class _Progress:
    def __init__(self, enabled, T, label):
        self.enabled, self.T, self.label = enabled, T, label
        self.next = 0.1

    def update(self, t):
        if self.enabled and t >= self.next * self.T:
            print(f"  {self.label}: {100 * t / self.T:3.0f}% (t = {t:.3g} s)", file=sys.stderr,
                  flush=True)
            while self.next * self.T <= t:
                self.next += 0.1


def _finite(*vals):
    return all(math.isfinite(v) for v in vals)


def _run_continuous(ref, T, mech, k, y, v, h, u_prev, *, max_events, time_tol, zeno_tol,
                    zeno_count, progress):
    rec = _Recorder()
    a, b = mech.a, mech.b
    ef = mech.euclid_factor
    acc_b, jerk_b = ref.derivative_bounds
    if not (math.isfinite(acc_b) and math.isfinite(jerk_b)):
        raise ValueError(
            f"the continuous trigger needs finite bounds on |xd''| and |xd'''| to guarantee no "
            f"event is missed; {ref!r} has derivative_bounds={ref.derivative_bounds!r} "
            "(give acc_bound= and jerk_bound= to FunctionReference, or use trigger='periodic')"
        )
    ref_d2 = math.hypot(acc_b, jerk_b)
    theta = k.threshold
    P, ap, beta, gamma = k.P, k.ap, k.beta, k.gamma
    rev = ref.evaluate
    flow = mech.flow_scalar
    isfinite = math.isfinite
    bps = [bp for bp in sorted(ref.breakpoints) if 0.0 < bp < T]
    ibp = 0
    probe = 10.0 * time_tol
    t = 0.0
    status, message = _STATUS_OK, f"reached the horizon T = {T:g} s"
    small = 0
    prog = _Progress(progress, T, "continuous trigger")
    while True:
        xd, xd1, xd2, _ = rev(t)
        e1, e2 = y - xd, v - xd1
        u, s = smc_law(e1, e2, h, xd, xd1, xd2, k)
        hp = jump_scalar(h, u - u_prev, ap, beta, gamma)
        rec.rows.append((t, y, v, h, hp, u, s, e1, e2))
        if not (isfinite(u) and isfinite(hp) and isfinite(y) and isfinite(v)):
            status = _STATUS_NONFINITE
            message = f"non-finite state at t = {t:.9g} s (u = {u!r}, h = {hp!r}, y = {y!r})"
            break
        if len(rec.rows) >= max_events:
            status = _STATUS_MAX_EVENTS
            message = f"max_events = {max_events} reached at t = {t:.9g} s"
            break
        prog.update(t)
        w = P * u - hp
        while ibp < len(bps) and bps[ibp] <= t:
            ibp += 1
        t_stop = bps[ibp] if ibp < len(bps) else T
        # ---- find the next event by safe stepping on phi(tau) ----
        tau = 0.0
        yk, vk = y, v
        r0, r1, r2 = xd, xd1, xd2
        event_tau = None
        while True:
            acc = -a * (yk - w) - b * vk
            jerk = -a * vk - b * acc
            d1, d2 = vk - r1, acc - r2           # x̃'(τ)
            g1e, g2e = e1 - (yk - r0), e2 - (vk - r1)   # event error e(τ)
            phi = math.hypot(g1e, g2e)
            gap = theta - phi
            if gap <= 0.0:
                event_tau = tau
                break
            gnorm = math.hypot(d1, d2)
            d2b = ef * math.sqrt(a * acc * acc + jerk * jerk) + ref_d2
            den = gnorm + math.sqrt(gnorm * gnorm + 2.0 * d2b * gap)
            dtau = 2.0 * gap / den if den > 0.0 else math.inf
            if dtau <= time_tol:
                # Converged from below. If φ is rising fast enough (φ' = -(e·x̃')/φ), the
                # crossing is within gap/φ' <= probe of τ: take the Newton estimate.
                # Otherwise confirm with a probe point.
                dphi = -(g1e * d1 + g2e * d2) / phi if phi > 0.0 else 0.0
                if dphi > 0.0 and gap <= dphi * probe:
                    event_tau = tau + gap / dphi
                    break
                yp, vp = flow(y, v, w, tau + probe)
                q0, q1, _, _ = rev(t + tau + probe)
                if math.hypot(e1 - (yp - q0), e2 - (vp - q1)) >= theta:
                    event_tau = tau + dtau
                    break
                dtau = probe
            tnew = tau + dtau
            if t + tnew >= t_stop:
                tnew = t_stop - t
                yk, vk = flow(y, v, w, tnew)
                if t_stop >= T:
                    event_tau = None
                    tau = tnew
                    break
                # a breakpoint of the reference: check the trigger with its right limit
                r0, r1, r2, _ = rev(t_stop)
                if math.hypot(e1 - (yk - r0), e2 - (vk - r1)) >= theta:
                    event_tau = tnew
                    break
                ibp += 1
                t_stop = bps[ibp] if ibp < len(bps) else T
                tau = tnew
                continue
            tau = tnew
            yk, vk = flow(y, v, w, tau)
            r0, r1, r2, _ = rev(t + tau)
        if event_tau is None:
            break
        y, v = flow(y, v, w, event_tau)
        h, u_prev = hp, u
        t_new = t + event_tau
        if event_tau < zeno_tol:
            small += 1
            if small >= zeno_count:
                status = _STATUS_ZENO
                message = (f"Zeno behaviour: {zeno_count} consecutive inter-event times below "
                           f"{zeno_tol:g} s at t = {t_new:.9g} s")
                t = t_new
                break
        else:
            small = 0
        t = t_new
    return rec, status, message, (T if status == _STATUS_OK else t)


def _run_periodic(ref, T, plant_step, k, dt, y, v, h, u, *, max_events, progress):
    rec = _Recorder()
    n = int(math.floor(T / dt + 1e-9)) + 1
    tgrid = np.arange(n) * dt
    xd_a, xd1_a, xd2_a, _ = (arr.tolist() for arr in ref.derivatives(tgrid))
    tl = tgrid.tolist()
    status, message = _STATUS_OK, f"reached the horizon T = {T:g} s ({n} samples)"
    e1i = e2i = 0.0
    prog = _Progress(progress, T, "periodic trigger")
    every = max(1, n // 10)
    for i in range(n):
        xd, xd1 = xd_a[i], xd1_a[i]
        e1, e2 = y - xd, v - xd1
        if i == 0 or trigger_fired(e1i, e2i, e1, e2, k):
            u_new, s = smc_law(e1, e2, h, xd, xd1, xd2_a[i], k)
            y_next, v_next, hp = plant_step(y, v, h, u, u_new)
            rec.rows.append((tl[i], y, v, h, hp, u_new, s, e1, e2))
            if not _finite(u_new, hp, y, v):
                status = _STATUS_NONFINITE
                message = f"non-finite state at t = {tl[i]:.9g} s (u = {u_new!r}, y = {y!r})"
                return rec, status, message, tl[i]
            if len(rec.rows) >= max_events:
                return (rec, _STATUS_MAX_EVENTS,
                        f"max_events = {max_events} reached at t = {tl[i]:.9g} s", tl[i])
            e1i, e2i, u = e1, e2, u_new
        else:
            y_next, v_next, hp = plant_step(y, v, h, u, u)
        y, v, h = y_next, v_next, hp
        if progress and i % every == 0:
            prog.update(tl[i])
    return rec, status, message, T


def _outputs_on_grid(grid, ev, mech, ref, P):
    """Evaluate the piecewise closed-form trajectory on ``grid`` from the event records."""
    idx = np.searchsorted(ev["t"], grid, side="right") - 1
    idx = np.clip(idx, 0, ev["t"].size - 1)
    tau = grid - ev["t"][idx]
    w = P * ev["u"][idx] - ev["hp"][idx]
    y, v = mech.flow(ev["y"][idx], ev["v"][idx], w, tau)
    xd, xd1, xd2, _ = ref.derivatives(grid)
    return y, v, y - xd, v - xd1, ev["u"][idx], ev["hp"][idx], xd, xd1, xd2


def simulate(reference: Reference, T, *, params: BoucWenParams = PZS001,
             controller: ETSMC = ETSMC(), trigger="continuous", dt=None, initial_state=None,
             timepts=None, max_events=5_000_000, time_tol=1e-13, zeno_tol=1e-9,
             zeno_count=1000, progress=False) -> EventResponse:
    """Simulate the ETSMC loop (1)–(2), (14), (21) exactly, without an ODE solver.

    Parameters
    ----------
    reference : Reference
        The desired trajectory (e.g. :class:`~piezo_control.Step`,
        :class:`~piezo_control.Sine`).
    T : float
        Horizon, s (> 0).
    params : BoucWenParams, optional
        Plant (default :data:`~piezo_control.PZS001`); the law uses the same model.
    controller : ETSMC, optional
        Controller and trigger settings (default: the paper's).
    trigger : {"continuous", "periodic"}, optional
        Exact event instants of (21), or (21) checked at ``t = k dt``.
    dt : float, optional
        Sampling period for ``trigger="periodic"`` (required there, not allowed otherwise).
    initial_state : dict or sequence, optional
        ``{"y", "ydot", "h", "u"}`` (``u`` is ``u(0⁻)``, the voltage before the first
        event) or ``[y, ydot, h, u]``. Default: all zero.
    timepts : array_like, optional
        Increasing times in ``[0, T]`` at which to report the trajectory. Default: the
        sample instants (periodic) or a 1 ms grid (continuous).
    max_events : int, optional
        Stop with ``success=False`` after this many events.
    time_tol : float, optional
        Convergence tolerance of the event search, s; events are located to
        ``10·time_tol``.
    zeno_tol, zeno_count : float, int, optional
        Stop with ``success=False`` (Zeno behaviour) after ``zeno_count`` consecutive
        inter-event times shorter than ``zeno_tol``.
    progress : bool, optional
        Print progress to stderr.

    Returns
    -------
    EventResponse
        Trajectory on ``timepts`` plus event data; ``success=False`` with a ``message`` if
        the run stopped early (the trajectory then ends at ``t_final``; later grid points
        hold NaN).

    Raises
    ------
    TypeError, ValueError
        For invalid arguments (the message names the argument).

    Examples
    --------
    >>> from piezo_control import simulate, Step
    >>> r = simulate(Step(1.0), 0.05)
    >>> r.success, float(r.t_events[0]), r.n_events > 10
    (True, 0.0, True)
    """
    if not isinstance(reference, Reference):
        raise TypeError(f"`reference` must be a piezo_control Reference, got "
                        f"{type(reference).__name__}")
    T = positive("T", T)
    p = as_params(params)
    c = as_controller(controller)
    if trigger not in ("continuous", "periodic"):
        raise ValueError(f"`trigger` must be 'continuous' or 'periodic', got {trigger!r}")
    if trigger == "periodic":
        if dt is None:
            raise ValueError("`dt` is required for trigger='periodic'")
        dt = positive("dt", dt)
        if dt > T:
            raise ValueError(f"`dt` must not exceed the horizon T = {T!r}, got {dt!r}")
    elif dt is not None:
        raise ValueError(f"`dt` is only used with trigger='periodic', got dt={dt!r}")
    max_events = _check_int("max_events", max_events, 1)
    zeno_count = _check_int("zeno_count", zeno_count, 1)
    time_tol = positive("time_tol", time_tol)
    zeno_tol = positive("zeno_tol", zeno_tol)
    y0, v0, h0, u0 = _initial(initial_state)
    if timepts is None:
        grid = (np.arange(int(math.floor(T / dt + 1e-9)) + 1) * dt if trigger == "periodic"
                else np.linspace(0.0, T, int(round(T / 1e-3)) + 1))
    else:
        grid = np.asarray(timepts, dtype=float)
        if grid.ndim != 1 or grid.size == 0:
            raise ValueError(f"`timepts` must be a non-empty 1-D array, got shape {grid.shape}")
        if not np.all(np.isfinite(grid)) or np.any(np.diff(grid) <= 0):
            raise ValueError("`timepts` must be finite and strictly increasing")
        if grid[0] < 0 or grid[-1] > T * (1 + 1e-12):
            raise ValueError(f"`timepts` must lie in [0, T] = [0, {T!r}], got "
                             f"[{grid[0]!r}, {grid[-1]!r}]")

    mech = Mechanics(p)
    k = LawConstants(p, c)
    start = _time.perf_counter()
    if trigger == "continuous":
        rec, status, message, t_end = _run_continuous(
            reference, T, mech, k, y0, v0, h0, u0, max_events=max_events, time_tol=time_tol,
            zeno_tol=zeno_tol, zeno_count=zeno_count, progress=progress)
    else:
        rec, status, message, t_end = _run_periodic(
            reference, T, zoh_step(p, dt), k, dt, y0, v0, h0, u0, max_events=max_events,
            progress=progress)
    wall = _time.perf_counter() - start
    ev = rec.arrays()

    with np.errstate(over="ignore", invalid="ignore"):  # a failed run may hold inf
        y, v, e1, e2, u, h, xd, xd1, xd2 = _outputs_on_grid(grid, ev, mech, reference, p.P)
        s = c.c1 * e1 + e2
    outputs = np.vstack([y, v, e1, e2, u, s, h])
    states = np.vstack([y, v, h])
    inputs = np.vstack([xd, xd1, xd2])
    if status != _STATUS_OK:
        beyond = grid > t_end
        outputs[:, beyond] = np.nan
        states[:, beyond] = np.nan
    events = {k: ev[k] for k in ("t", "u", "s", "h", "e1", "e2", "y", "v")}
    return EventResponse(grid, outputs, states, inputs, events=events, trigger=trigger, dt=dt,
                         status=status, message=message, t_final=t_end, reference=reference,
                         plant_params=p, controller=c, wall_time=wall)


def _run_one(kwargs):
    return simulate(**kwargs)


def simulate_many(runs, *, workers=1):
    """Run several simulations — a design sweep, several references — serially or in parallel.

    Parameters
    ----------
    runs : iterable of dict
        Keyword arguments of :func:`simulate` for each run (``reference`` and ``T`` included).
    workers : int, optional
        Number of worker processes; 1 (default) runs in this process. With more, the runs
        are distributed over a process pool; every argument must then be picklable (e.g. a
        :class:`~piezo_control.FunctionReference` built from module-level functions, not
        lambdas). Workers are started with ``spawn`` (about a second each), so parallel runs
        pay off for long horizons or many runs.

    Returns
    -------
    list of EventResponse
        In the order of ``runs``.

    Raises
    ------
    TypeError, ValueError
        If a run's arguments are invalid; the message names the run's index.

    Examples
    --------
    >>> from piezo_control import ETSMC, Step, simulate_many
    >>> rs = simulate_many([{"reference": Step(1.0), "T": 0.05, "controller": ETSMC(c1=c1)}
    ...                     for c1 in (0.5, 1.0)])
    >>> [r.success for r in rs]
    [True, True]
    """
    runs = list(runs)
    if isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 1:
        raise ValueError(f"`workers` must be a positive integer, got {workers!r}")
    for i, kw in enumerate(runs):
        if not isinstance(kw, dict):
            raise TypeError(f"`runs[{i}]` must be a dict of simulate() arguments, got "
                            f"{type(kw).__name__}")
        missing = [k for k in ("reference", "T") if k not in kw]
        if missing:
            raise ValueError(f"`runs[{i}]` lacks {', '.join(missing)}")
    if workers == 1 or len(runs) < 2:
        out = []
        for i, kw in enumerate(runs):
            try:
                out.append(simulate(**kw))
            except (TypeError, ValueError) as exc:
                raise type(exc)(f"run {i}: {exc}") from exc
        return out
    import concurrent.futures
    import multiprocessing
    import pickle

    try:
        pickle.dumps(runs)
    except (pickle.PicklingError, AttributeError, TypeError) as exc:
        raise TypeError(f"with workers > 1 every run must be picklable: {exc}") from exc
    # "spawn": safe whatever threads the caller runs (fork is not), same on every platform
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(max_workers=int(workers), mp_context=ctx) as pool:
        futures = [pool.submit(_run_one, kw) for kw in runs]
        out = []
        for i, f in enumerate(futures):
            try:
                out.append(f.result())
            except (TypeError, ValueError) as exc:
                raise type(exc)(f"run {i}: {exc}") from exc
        return out
