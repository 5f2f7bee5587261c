"""The exact event-driven engine against independent references."""

import math

import control as ct
import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from piezo_control import (
    ETSMC,
    PZS001,
    EventResponse,
    FunctionReference,
    Multisine,
    Sine,
    SmoothStep,
    Step,
    etsmc_loop,
    simulate,
)

OTHER_PLANT = PZS001.replace(M=0.004, B=0.5, K=40.0, P=0.02, alpha=0.4, beta=0.02, gamma=0.08)
OTHER_CTRL = ETSMC(c1=2.0, Ks=15.0, sigma=0.3, mu=0.2, L=5.0)


# ----------------------------------------------------------------------------
# independent reference implementation (solve_ivp everywhere, own formulas)
# ----------------------------------------------------------------------------
def _h_after(h, u0, u1, p):
    """h after a monotone move u0 -> u1, by integrating dh/du (2)/u' tightly."""
    if u1 == u0:
        return h
    d = math.copysign(1.0, u1 - u0)
    sol = solve_ivp(lambda u, x: [p.alpha * p.P - p.beta * d * x[0] - p.gamma * abs(x[0])],
                    (u0, u1), [h], rtol=1e-12, atol=1e-15, method="DOP853")
    return float(sol.y[0, -1])


def _control(y, v, h, xd, xd1, xd2, p, c):
    """Law (8) rearranged by hand: u = (a y + b v + a h + xd'' - c1 e2 - Ks sign s)/g1."""
    a, b = p.K / p.M, p.B / p.M
    e1, e2 = y - xd, v - xd1
    s = c.c1 * e1 + e2
    return (a * y + b * v + a * h + xd2 - c.c1 * e2 - c.Ks * np.sign(s)) / (p.K * p.P / p.M)


def independent_events(ref, T, p, c, n_max):
    """Event instants of (21) from solve_ivp with terminal event detection."""
    theta = c.sigma * c.mu / (c.L * math.hypot(c.c1, 1.0))
    t, y, v, h, u_prev = 0.0, 0.0, 0.0, 0.0, 0.0
    times, volts = [], []
    while t < T and len(times) < n_max:
        xd, xd1, xd2, _ = ref.derivatives(np.array([t]))
        xd, xd1, xd2 = float(xd[0]), float(xd1[0]), float(xd2[0])
        u = _control(y, v, h, xd, xd1, xd2, p, c)
        h = _h_after(h, u_prev, u, p)
        u_prev = u
        times.append(t)
        volts.append(u)
        e1i, e2i = y - xd, v - xd1

        def rhs(tt, x, u=u, h=h):
            return [x[1], (p.K * (p.P * u - h) - p.B * x[1] - p.K * x[0]) / p.M]

        def trig(tt, x, e1i=e1i, e2i=e2i):
            r0, r1, _, _ = ref.derivatives(np.array([tt]))
            return math.hypot(e1i - (x[0] - r0[0]), e2i - (x[1] - r1[0])) - theta

        trig.terminal = True
        trig.direction = 1
        sol = solve_ivp(rhs, (t, T), [y, v], events=trig, rtol=1e-12, atol=1e-15,
                        method="DOP853", max_step=2e-5)
        if sol.t_events[0].size == 0:
            break
        t = float(sol.t_events[0][0])
        y, v = (float(w) for w in sol.y_events[0][0])
    return np.array(times), np.array(volts)


@pytest.mark.parametrize(
    "ref, p, c, T",
    [
        (Step(1.0), PZS001, ETSMC(), 0.02),
        (Sine(0.5, 5.0, phase=0.3), OTHER_PLANT, OTHER_CTRL, 0.03),
        (SmoothStep(2.0, 0.05), PZS001, ETSMC(c1=1.0, Ks=20.0), 0.02),
    ],
)
def test_continuous_events_match_solve_ivp(ref, p, c, T):
    n = 120
    t_ref, u_ref = independent_events(ref, T, p, c, n)
    r = simulate(ref, T, params=p, controller=c)
    m = min(t_ref.size, r.n_events)
    assert m >= 40
    np.testing.assert_allclose(r.t_events[:m], t_ref[:m], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r.u_events[:m], u_ref[:m], rtol=1e-7, atol=1e-7)


def _flow_expm(p, y0, v0, w, tau):
    """Flow of the mechanics by eigen-decomposition of A (checked against scipy's expm)."""
    a = np.array([[0.0, 1.0], [-p.K / p.M, -p.B / p.M]])
    lam, vec = np.linalg.eig(a)
    z = np.linalg.solve(vec, np.array([y0 - w, v0], dtype=complex))
    out = ((vec[:, None, :] * np.exp(np.multiply.outer(tau, lam))[None]) @ z).real
    check = scipy.linalg.expm(a * tau[-1]) @ np.array([y0 - w, v0])
    np.testing.assert_allclose(out[:, -1], check, rtol=1e-9, atol=1e-12)
    return out[0] + w, out[1]


def test_no_crossing_is_missed_between_events():
    """Dense check with an independent (expm) flow: φ < θ inside every hold interval."""
    ref = Multisine([0.3, 0.1], [2.0, 40.0])
    c = ETSMC()
    r = simulate(ref, 0.01, controller=c)
    theta = c.trigger_threshold
    p = PZS001
    assert r.n_events > 20
    # reconstruct the state at each event by chaining the independent flow
    y = v = 0.0
    for i in range(r.n_events - 1):
        t0, t1 = r.t_events[i], r.t_events[i + 1]
        w = p.P * r.u_events[i] - _h_after(r.h_events[i], r.u_events[i - 1] if i else 0.0,
                                           r.u_events[i], p)
        xd, xd1, _, _ = ref.derivatives(np.array([t0]))
        e1i, e2i = y - xd[0], v - xd1[0]
        np.testing.assert_allclose([e1i, e2i], r.e_events[:, i], atol=1e-10)
        np.testing.assert_allclose([y, v], [r.y_events[i], r.ydot_events[i]], atol=1e-10)
        tau = np.linspace(0.0, t1 - t0, 400)
        yy, vv = _flow_expm(p, y, v, w, tau)
        r0, r1, _, _ = ref.derivatives(t0 + tau)
        phi = np.hypot(e1i - (yy - r0), e2i - (vv - r1))
        assert np.all(phi[:-1] < theta * (1 + 1e-9))
        assert phi[-1] == pytest.approx(theta, rel=1e-6)
        y, v = yy[-1], vv[-1]


# ----------------------------------------------------------------------------
# periodic engine == python-control loop
# ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "ref, p, c, dt",
    [
        (Step(1.0), PZS001, ETSMC(), 1e-4),
        (Sine(), PZS001, ETSMC(), 1e-4),
        (Sine(0.5, 5.0, offset=0.2), OTHER_PLANT, OTHER_CTRL, 2e-4),
    ],
)
def test_periodic_engine_equals_python_control(ref, p, c, dt):
    T = 0.15
    r = simulate(ref, T, params=p, controller=c, trigger="periodic", dt=dt)
    t = np.arange(int(round(T / dt)) + 1) * dt
    pc = ct.input_output_response(etsmc_loop(p, c, dt=dt), t, ref.as_inputs(t))
    np.testing.assert_allclose(r.time, t, atol=1e-15)
    assert np.max(np.abs(pc.outputs[0] - r.output("y"))) <= 1e-9
    assert np.max(np.abs(pc.outputs[1] - r.output("ydot"))) <= 1e-7
    assert np.max(np.abs(pc.outputs[3] - r.output("u"))) <= 1e-9
    assert np.max(np.abs(pc.outputs[4] - r.output("s"))) <= 1e-9
    fired = np.flatnonzero(pc.outputs[5] > 0.5)
    np.testing.assert_allclose(r.t_events, t[fired], atol=1e-12)


def test_continuous_is_the_limit_of_periodic():
    ref = Sine(1.0, 2.0)
    T = 0.3
    grid = np.linspace(0, T, 301)
    exact = simulate(ref, T, timepts=grid)
    errs = []
    for dt in (1e-4, 1e-5, 1e-6):
        per = simulate(ref, T, trigger="periodic", dt=dt, timepts=grid)
        errs.append(np.max(np.abs(per.output("e") - exact.output("e"))))
    # the sampled trigger fires up to dt late: the difference shrinks like O(dt)
    assert errs[0] > errs[1] > errs[2]
    assert errs[0] / errs[2] > 50
    assert errs[2] < 5e-4


def test_step_reaches_band_of_theorem_2():
    c = ETSMC()
    r = simulate(Step(1.0), 3.0, controller=c)
    s = r.output("s")
    t = r.time
    # reaching phase lasts about |s(0)|/Ks = 0.0625 s
    assert abs(s[0]) == pytest.approx(0.5)
    assert np.max(np.abs(s[t > 0.2])) < c.mu / c.L
    # and x̃1 then decays like exp(-c1 t) (sliding dynamics)
    e = r.output("e")
    sel = (t > 1.0) & (t < 2.5)
    slope = np.polyfit(t[sel], np.log(np.abs(e[sel])), 1)[0]
    assert slope == pytest.approx(-c.c1, rel=0.02)


def test_breakpoint_of_delayed_step_triggers_event():
    r = simulate(Step(1.0, time=0.01), 0.02)
    assert np.any(np.isclose(r.t_events, 0.01, atol=1e-15))
    # before the step nothing moves: only the initial event
    assert r.t_events[1] == pytest.approx(0.01)


def test_initial_state_and_rest():
    # starting at equilibrium with xd = y: no motion, s = 0, u keeps the plant at rest
    p = PZS001
    u0 = 50.0
    h0 = 0.0
    y0 = p.P * u0 - h0
    r = simulate(Step(y0), 0.05, initial_state={"y": y0, "ydot": 0.0, "h": h0, "u": u0})
    assert r.success
    assert r.n_events == 1
    assert np.max(np.abs(r.output("e"))) < 1e-12
    assert r.u_events[0] == pytest.approx(u0, rel=1e-12)


def test_failures_are_reported_not_hidden():
    r = simulate(Step(1.0), 1.0, max_events=10)
    assert not r.success and r.status == 1 and "max_events" in r.message
    assert r.n_events == 10
    assert np.isnan(r.output("y")[-1])
    z = simulate(Step(1.0), 1.0, zeno_tol=1e-3, zeno_count=5)
    assert not z.success and z.status == 2 and "Zeno" in z.message
    nf = simulate(Step(1.0), 0.01, initial_state={"y": 1e308, "ydot": 1e308, "h": 0, "u": 0})
    assert not nf.success and nf.status == 3 and "non-finite" in nf.message
    per = simulate(Step(1.0), 1.0, trigger="periodic", dt=1e-3, max_events=3)
    assert not per.success and per.status == 1


def test_event_response_is_time_response_data():
    r = simulate(Sine(), 0.05)
    assert isinstance(r, EventResponse) and isinstance(r, ct.TimeResponseData)
    df = r.to_pandas()
    for col in ("time", "y", "e", "u", "s", "position", "hysteresis", "xd"):
        assert col in df.columns
    np.testing.assert_allclose(df["y"], r.output("y"))
    np.testing.assert_allclose(r.inter_event_times, np.diff(r.t_events))
    assert r.inter_event_times.min() > 0
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cplt = r.plot()
    assert cplt.lines.size > 0
    plt.close("all")
    with pytest.raises(ValueError, match="unknown output"):
        r.output("nope")


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        ({"T": -1.0}, ValueError, "`T`"),
        ({"T": float("nan")}, ValueError, "`T`"),
        ({"trigger": "sometimes"}, ValueError, "`trigger`"),
        ({"trigger": "periodic"}, ValueError, "`dt` is required"),
        ({"trigger": "periodic", "dt": 0.0}, ValueError, "`dt`"),
        ({"trigger": "periodic", "dt": 10.0}, ValueError, "`dt`"),
        ({"dt": 1e-3}, ValueError, "only used"),
        ({"params": {"M": 1}}, TypeError, "`params`"),
        ({"controller": 3}, TypeError, "`controller`"),
        ({"initial_state": [1, 2]}, ValueError, "`initial_state`"),
        ({"initial_state": {"q": 1}}, ValueError, "unknown key"),
        ({"initial_state": {"y": float("inf")}}, ValueError, "finite"),
        ({"timepts": [0.0, 0.2, 0.1]}, ValueError, "`timepts`"),
        ({"timepts": [0.0, 5.0]}, ValueError, "`timepts`"),
        ({"max_events": 0}, ValueError, "`max_events`"),
        ({"time_tol": -1.0}, ValueError, "`time_tol`"),
    ],
)
def test_bad_arguments(kwargs, exc, match):
    args = {"T": 0.1}
    args.update(kwargs)
    T = args.pop("T")
    with pytest.raises(exc, match=match):
        simulate(Step(1.0), T, **args)


def test_bad_reference():
    with pytest.raises(TypeError, match="`reference`"):
        simulate(lambda t: t, 0.1)
    unbounded = FunctionReference(np.sin, np.cos, lambda t: -np.sin(t))
    with pytest.raises(ValueError, match="bounds"):
        simulate(unbounded, 0.1)
    # periodic does not need the bounds
    assert simulate(unbounded, 0.01, trigger="periodic", dt=1e-3).success


@pytest.mark.slow  # long end to end: CI's second step (pytest -m slow)
def test_simulate_many_serial_and_parallel_agree():
    from piezo_control import simulate_many

    runs = [{"reference": Sine(1.0, w), "T": 0.2, "controller": ETSMC(c1=c1)}
            for w, c1 in ((1.0, 0.5), (3.0, 2.0), (5.0, 1.0))]
    serial = simulate_many(runs)
    single = [simulate(**kw) for kw in runs]
    parallel = simulate_many(runs, workers=2)
    for a, b, c in zip(serial, single, parallel, strict=True):
        np.testing.assert_array_equal(a.t_events, b.t_events)
        np.testing.assert_array_equal(a.t_events, c.t_events)
        np.testing.assert_array_equal(a.outputs, c.outputs)


def test_simulate_many_errors_name_the_run():
    from piezo_control import simulate_many

    with pytest.raises(ValueError, match=r"run 1: `T`"):
        simulate_many([{"reference": Step(1.0), "T": 0.01}, {"reference": Step(1.0), "T": -1}])
    with pytest.raises(ValueError, match=r"runs\[0\]` lacks T"):
        simulate_many([{"reference": Step(1.0)}])
    with pytest.raises(TypeError, match=r"runs\[0\]"):
        simulate_many([Step(1.0)])
    with pytest.raises(ValueError, match="`workers`"):
        simulate_many([], workers=0)
    lam = FunctionReference(lambda t: 0 * t, lambda t: 0 * t, lambda t: 0 * t,
                            acc_bound=0.0, jerk_bound=0.0)
    with pytest.raises(TypeError, match="picklable"):
        simulate_many([{"reference": lam, "T": 0.01}] * 2, workers=2)
