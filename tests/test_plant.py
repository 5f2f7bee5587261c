"""The plant blocks against independent references.

References: ``scipy.linalg.expm`` ZOH matrices and an integrated jump map (conftest ``bw_ref``),
tight ``solve_ivp`` integrations, closed forms typed in from (1)-(2).
"""

import math

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from piezo_control import (
    PZS001,
    BoucWenParams,
    bouc_wen_path,
    piezo_plant,
    sampled_piezo_plant,
    small_signal_tf,
)
from piezo_control.model._mechanics import Mechanics

OVERDAMPED = PZS001.replace(B=100.0)  # b^2 > 4a, fast mode ~ -1.7e4 1/s
OTHER = BoucWenParams(M=0.01, B=0.5, K=40.0, P=0.03, alpha=0.4, beta=0.2, gamma=0.05)
LSODA_TIGHT = dict(solve_ivp_method="LSODA", solve_ivp_kwargs=dict(rtol=1e-10, atol=1e-12))


def _staircase(tk, uk, dt):
    """Knots for input_output_response's linear interpolation that hold u[k] on [t_k, t_k+1).

    Each t_k appears twice (old value, then new value); python-control's interpolation
    (searchsorted, side='left') then gives exactly u[k-1] up to t_k and u[k] after it.
    """
    T = np.append(np.repeat(tk, 2)[1:], tk[-1] + dt)
    U = np.append(np.repeat(uk, 2)[:-1], uk[-1])
    return T, U


# ---------------------------------------------------------------------------
# Exact mechanics (the closed-form flow shared by the blocks)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("p", [
    PZS001,
    OTHER,
    OVERDAMPED,
    PZS001.replace(B=2 * math.sqrt(PZS001.K * PZS001.M) * (1 + 1e-9)),  # barely over-damped
    BoucWenParams(M=1.0, B=2.0, K=1.0, P=1.0, alpha=0.5, beta=0.1, gamma=0.1),  # critical
    PZS001.replace(B=0.0),  # undamped
], ids=["PZS001", "other", "overdamped", "near-critical", "critical", "undamped"])
@pytest.mark.parametrize("t", [0.0, 1e-5, 3e-3, 0.1, 2.0])
def test_mechanics_transition_is_expm(p, t):
    A = np.array([[0.0, 1.0], [-p.K / p.M, -p.B / p.M]])
    E = expm(A * t)
    m = Mechanics(p)
    got = m.transition(t)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, E, rtol=0, atol=1e-10 * np.abs(E).max())
    ad, bd = m.discretize(t)
    ad_ref, bd_ref = _zoh_ref(p, t)
    # (the augmented expm carries absolute errors ~1e-16 next to Bd ~ 1)
    np.testing.assert_allclose(ad, ad_ref, rtol=0, atol=1e-10 * np.abs(E).max() + 1e-14)
    np.testing.assert_allclose(bd, bd_ref, rtol=0, atol=1e-11)
    # flow, scalar and array, from (y0, v0) with force term w
    y0, v0, w = 0.3, -2.0, 0.7
    z = np.array([w, 0.0]) + E @ np.array([y0 - w, v0])
    y, v = m.flow(y0, v0, w, t)
    assert (y, v) == pytest.approx(tuple(z), rel=1e-10, abs=1e-12)
    # the event-driven engine's float-only path
    assert m.flow_scalar(y0, v0, w, t) == pytest.approx(tuple(z), rel=1e-10, abs=1e-12)
    ya, va = m.flow(y0, v0, w, np.array([t, t]))
    np.testing.assert_allclose(ya, [z[0]] * 2, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(va, [z[1]] * 2, rtol=1e-10, atol=1e-12)


def _zoh_ref(p, dt):
    A = np.array([[0.0, 1.0], [-p.K / p.M, -p.B / p.M]])
    aug = np.zeros((3, 3))
    aug[:2, :2] = A
    aug[1, 2] = p.K / p.M
    E = expm(aug * dt)
    return E[:2, :2], E[:2, 2]


def test_mechanics_long_holds_do_not_overflow():
    # over-damped with q t >> 710: cosh/sinh overflow, the transition itself decays
    m = Mechanics(OVERDAMPED)
    assert m.kind == "over"
    E = expm(np.array(OVERDAMPED.state_matrix()) * 5.0)
    got = m.transition(5.0)
    np.testing.assert_allclose(got, E, rtol=1e-9, atol=0)
    y, v = m.flow(1.0, 0.0, 0.2, 5.0)
    ya, va = m.flow(1.0, 0.0, 0.2, np.array([5.0, 50.0]))
    assert np.all(np.isfinite([y, v, *ya, *va]))
    assert ya[1] == pytest.approx(0.2, abs=1e-12) and va[1] == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------------------
# sampled_piezo_plant: exact for a ZOH voltage sequence
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("p, dt", [(PZS001, 1e-3), (PZS001, 5e-3), (OTHER, 2e-3),
                                   (OVERDAMPED, 0.1)],
                         ids=["PZS001-1ms", "PZS001-5ms", "other", "overdamped-long"])
def test_sampled_plant_against_exact_reference(p, dt, bw_ref):
    rng = np.random.default_rng(11)
    n = 60
    u = rng.uniform(-20.0, 100.0, n)
    u[5:8] = u[4]  # some held samples
    t = np.arange(n) * dt
    resp = ct.input_output_response(sampled_piezo_plant(p, dt=dt), t, u)
    want = bw_ref.sampled(p, dt, u)
    assert resp.outputs.shape == (3, n)
    np.testing.assert_allclose(resp.outputs[0], want[0], rtol=0, atol=1e-9)  # y, µm
    np.testing.assert_allclose(resp.outputs[2], want[2], rtol=0, atol=1e-10)  # h, µm
    np.testing.assert_allclose(resp.outputs[1], want[1], rtol=0,
                               atol=1e-9 * max(1.0, np.abs(want[1]).max()))  # ydot
    # states: [y, y', h(t_k^-), u_{k-1}]
    np.testing.assert_allclose(resp.states[:3], want, rtol=0, atol=1e-9 * max(
        1.0, np.abs(want[1]).max()))
    np.testing.assert_array_equal(resp.states[3], np.concatenate([[0.0], u[:-1]]))


def test_sampled_plant_nonzero_initial_state(bw_ref):
    dt = 1e-3
    u = np.array([10.0, 30.0, 30.0, 5.0, -10.0, 40.0, 60.0, 0.0])
    x0 = [0.2, -5.0, -0.03, 25.0]  # u(0^-) = 25 V
    resp = ct.input_output_response(sampled_piezo_plant(dt=dt), np.arange(8) * dt, u,
                                    initial_state=x0)
    want = bw_ref.sampled(PZS001, dt, u, x0=x0[:3], u_prev=x0[3])
    np.testing.assert_allclose(resp.outputs[[0, 2]], want[[0, 2]], rtol=0, atol=1e-9)


def test_sampled_plant_is_strictly_causal():
    dt = 1e-3
    t = np.arange(20) * dt
    u = np.linspace(0.0, 50.0, 20)
    base = ct.input_output_response(sampled_piezo_plant(dt=dt), t, u).outputs
    u2 = u.copy()
    u2[9] += 30.0
    moved = ct.input_output_response(sampled_piezo_plant(dt=dt), t, u2).outputs
    np.testing.assert_array_equal(moved[:, :10], base[:, :10])  # y[k] uses u[0..k-1]
    assert np.all(np.abs(moved[0, 10:] - base[0, 10:]) > 0)


def test_sampled_plant_step_settles_on_the_static_curve(bw_ref):
    # a held step: y -> P u - h, with h from the jump 0 -> u (virgin curve)
    dt = 1e-3
    t = np.arange(4000) * dt
    resp = ct.input_output_response(sampled_piezo_plant(dt=dt), t, np.full(t.size, 60.0))
    h = bw_ref.jump(0.0, 0.0, 60.0, PZS001)
    assert resp.outputs[2, -1] == pytest.approx(h, abs=1e-12)
    assert resp.outputs[0, -1] == pytest.approx(PZS001.P * 60.0 - h, abs=1e-9)


@pytest.mark.slow
def test_sampled_plant_against_continuous_lag_plant():
    # The continuous plant with amplifier lag tau, integrated tightly (LSODA, rtol 1e-10)
    # under the same held staircase, converges to the exact sampled plant as tau -> 0,
    # at first order (the lag delays the input by about tau).
    dt, n = 2e-3, 25
    rng = np.random.default_rng(3)
    uk = rng.uniform(0.0, 80.0, n)
    tk = np.arange(n) * dt
    exact = ct.input_output_response(sampled_piezo_plant(dt=dt), tk, uk).outputs
    T, U = _staircase(tk, uk, dt)
    taus = [1e-3, 3e-4, 1e-4]
    errs, herrs = [], []
    for tau in taus:
        r = ct.input_output_response(piezo_plant(actuator_tau=tau), T, U, evaluation_times=tk,
                                     **LSODA_TIGHT)
        assert r.outputs.shape == exact.shape
        errs.append(np.abs(r.outputs[0] - exact[0]).max())
        herrs.append(np.abs(r.outputs[2] - exact[2]).max())
    assert errs[0] > errs[1] > errs[2]
    assert herrs[0] > herrs[1] > herrs[2]
    # first order: error / tau roughly constant, and about tau * max|y'|
    ratios = np.array(errs) / np.array(taus)
    assert ratios.max() / ratios.min() < 1.5
    assert errs[-1] < 1.5 * taus[-1] * np.abs(exact[1]).max()
    assert herrs[-1] < 1e-7  # the lag settles within each hold when tau << dt


# ---------------------------------------------------------------------------
# piezo_plant: rate independence, the lag, parameters
# ---------------------------------------------------------------------------
def _cosine_cycle(f, n=800, amp=40.0):
    th = np.linspace(0.0, 2 * np.pi, n + 1)
    t = th / (2 * np.pi * f)
    u = amp * (1 - np.cos(th))
    udot = amp * 2 * np.pi * f * np.sin(th)
    return t, u, udot


def test_piezo_plant_rate_independent_loop():
    sys = piezo_plant()
    hs = {}
    for f in (0.1, 10.0):
        t, u, udot = _cosine_cycle(f)
        # tight on h (the loop); max_step keeps the steps within the input's linear pieces,
        # a quarter of one so that the step across the kink of |h| at h = 0 is short (with
        # whole pieces the solver's error there is 5e-8 on some machines, ~3e-10 with this)
        opts = dict(rtol=1e-10, atol=[1e-3, 1e-1, 1e-13], max_step=t[1] / 4)
        r = ct.input_output_response(sys, t, [u, udot], solve_ivp_method="DOP853",
                                     solve_ivp_kwargs=opts)
        np.testing.assert_array_equal(r.inputs[0], u)
        hs[f] = r.outputs[2]
        # the plant integrates the (linearly interpolated) udot: its voltage path U is the
        # trapezoidal integral, monotone between samples (udot = 0 at the turning samples)
        U = np.concatenate([[0.0], np.cumsum(0.5 * (udot[1:] + udot[:-1]) * np.diff(t))])
        np.testing.assert_allclose(hs[f], bouc_wen_path(U), rtol=0, atol=2e-8)
        # ... which is u up to the trapezoidal error
        np.testing.assert_allclose(hs[f], bouc_wen_path(u), rtol=0, atol=2e-6)
    # the same h-u loop at 0.1 Hz and 10 Hz (a factor 100 in speed)
    np.testing.assert_allclose(hs[0.1], hs[10.0], rtol=0, atol=2e-8)
    assert np.ptp(hs[0.1]) > 0.15  # a real loop, from about -z0 to z0


def test_piezo_plant_rhs_is_equations_1_2():
    p = OTHER
    for actuator_tau in (None, 2e-4):
        sys = piezo_plant(p, actuator_tau=actuator_tau)
        x = [0.1, -3.0, 0.02] + ([12.0] if actuator_tau else [])
        u = [15.0, -7.0] if actuator_tau is None else [15.0]
        if actuator_tau is None:
            vin, vdot = 15.0, -7.0
        else:
            vin, vdot = 12.0, (15.0 - 12.0) / actuator_tau
        want = [-3.0,
                (p.K * (p.P * vin - 0.02) - p.B * -3.0 - p.K * 0.1) / p.M,
                p.alpha * p.P * vdot - p.beta * abs(vdot) * 0.02 - p.gamma * vdot * 0.02]
        if actuator_tau:
            want.append(vdot)
        np.testing.assert_allclose(sys.dynamics(0.0, x, u), want, rtol=1e-14)
        np.testing.assert_array_equal(sys.output(0.0, x, u), x[:3])
        assert sys.isctime() and sys.dt == 0


def test_piezo_plant_params_override_in_simulation():
    t = np.linspace(0.0, 0.05, 101)
    u = 30.0 * np.sin(40 * t) + 30.0
    ud = 1200.0 * np.cos(40 * t)
    kw = dict(solve_ivp_method="LSODA", solve_ivp_kwargs=dict(rtol=1e-10, atol=1e-12))
    a = ct.input_output_response(piezo_plant(), t, [u, ud], params={"K": 70.0, "beta": 0.05},
                                 **kw)
    b = ct.input_output_response(piezo_plant(PZS001.replace(K=70.0, beta=0.05)), t, [u, ud],
                                 **kw)
    np.testing.assert_allclose(a.outputs, b.outputs, rtol=0, atol=1e-9)
    dt = 1e-3
    tk = np.arange(30) * dt
    uk = np.linspace(0.0, 60.0, 30)
    c = ct.input_output_response(sampled_piezo_plant(dt=dt), tk, uk, params={"K": 70.0})
    d = ct.input_output_response(sampled_piezo_plant(PZS001.replace(K=70.0), dt=dt), tk, uk)
    np.testing.assert_allclose(c.outputs, d.outputs, rtol=0, atol=1e-13)
    # and the block's defaults are restored afterwards
    e = ct.input_output_response(sampled_piezo_plant(dt=dt), tk, uk)
    f = ct.input_output_response(sampled_piezo_plant(dt=dt), tk, uk, params={"K": 70.0})
    assert not np.allclose(e.outputs[0], f.outputs[0])


# ---------------------------------------------------------------------------
# small_signal_tf against ct.linearize on a branch, DC gains
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("h0", [0.05, -0.04])
@pytest.mark.parametrize("udot0", [0.01, -0.01])
def test_small_signal_tf_against_linearize(h0, udot0):
    p = PZS001
    lin = ct.linearize(piezo_plant(p), [0.3, 0.0, h0], [20.0, udot0])
    branch = 1 if udot0 > 0 else -1
    kh = p.alpha * p.P - p.beta * branch * h0 - p.gamma * abs(h0)  # dh/du on the branch
    lam = p.beta * abs(udot0) + p.gamma * udot0 * math.copysign(1.0, h0)
    # linearised h row: dh' = -lam dh + kh dudot (equation (2) differentiated by hand)
    assert lin.A[2, 2] == pytest.approx(-lam, rel=1e-6)
    assert lin.B[2, 1] == pytest.approx(kh, rel=1e-8)
    assert lin.B[2, 0] == 0.0
    G = small_signal_tf(p, h0=h0, branch=branch)
    assert G.input_labels == ["u"] and G.output_labels == ["y"]

    def lin_u_to_y(s):  # substitute dudot = s du
        x = np.linalg.solve(s * np.eye(3) - lin.A, lin.B[:, 0] + s * lin.B[:, 1])
        return (lin.C @ x)[0]

    for w in (0.0, 1e-3, 1.0, 10.0, 1e2, 1e3):
        s = 1j * w
        mech = p.K / (p.M * s**2 + p.B * s + p.K)
        closed = mech * (p.P - kh * s / (s + lam))
        assert abs(lin_u_to_y(s) - closed) <= 1e-7 * abs(closed)
        if w >= 1.0:  # w >> lam: the branch transfer function
            g = G(s)
            bound = abs(kh * lam) / ((w - abs(lam)) * abs(p.P - kh)) * abs(g)
            assert abs(lin_u_to_y(s) - g) <= 1.01 * bound + 1e-12
            assert abs(lin_u_to_y(s) - g) <= 1e-3 * abs(g)


def test_linearize_at_rest_picks_the_loading_branch():
    # DESIGN fact 6 / small_signal_tf Notes: at udot0 = 0 the one-sided forward difference
    # differentiates |udot| on the loading side
    h0 = 0.03
    lin = ct.linearize(piezo_plant(), [0.0, 0.0, h0], [10.0, 0.0])
    kh_load = PZS001.alpha * PZS001.P - PZS001.beta * h0 - PZS001.gamma * h0
    assert lin.B[2, 1] == pytest.approx(kh_load, rel=1e-6)


@pytest.mark.parametrize("p", [PZS001, OTHER], ids=["PZS001", "other"])
@pytest.mark.parametrize("h0", [0.0, 0.06, -0.06, 0.02])
@pytest.mark.parametrize("branch", [1, -1])
def test_small_signal_dc_gain(p, h0, branch, bw_ref):
    G = small_signal_tf(p, h0=h0, branch=branch)
    kh = p.alpha * p.P - p.beta * branch * h0 - p.gamma * abs(h0)
    dc = float(ct.dcgain(G))
    assert dc == pytest.approx(p.P - kh, rel=1e-12)
    # the DC gain is the slope dy/du = P - dh/du of the static curve on that branch
    du = branch * 1e-5
    slope = (bw_ref.jump(h0, 5.0, 5.0 + du, p) - h0) / du
    assert dc == pytest.approx(p.P - slope, rel=1e-5)
    # poles are the mechanical ones; usable with the python-control analysis functions
    np.testing.assert_allclose(np.sort_complex(G.poles()), np.sort_complex(np.roots([p.M, p.B,
                                                                                     p.K])))
    step = ct.step_response(G, np.linspace(0, 0.5, 501))
    assert step.outputs[-1] == pytest.approx(dc, rel=1e-3)


def test_small_signal_dc_gain_pzs001_virgin():
    # typed-in closed forms at h0 = 0: P (1 - alpha) on both branches
    for branch in (1, -1):
        assert float(ct.dcgain(small_signal_tf(branch=branch))) == pytest.approx(
            0.0184 * (1 - 0.5724), rel=1e-12)


# ---------------------------------------------------------------------------
# Blocks in ct.interconnect (by signal name) and in input_output_response
# ---------------------------------------------------------------------------
def test_sampled_plant_in_a_discrete_loop(bw_ref):
    dt, kp, n = 1e-3, 40.0, 80
    plant = sampled_piezo_plant(dt=dt, name="stage")
    ctrl = ct.ss([], [], [], [[kp, -kp]], inputs=["r", "y"], outputs=["u"], dt=dt, name="ctrl")
    loop = ct.interconnect([plant, ctrl], inputs="r", outputs=["y", "h", "u"],
                           ignore_outputs=["ydot"], name="loop")
    assert loop.dt == dt
    t = np.arange(n) * dt
    r = np.where(t < 0.04, 1.0, 0.4)
    resp = ct.input_output_response(loop, t, r)
    # own loop: u_k = kp (r_k - y_k), then exact ZOH propagation and the reference jump
    Ad, Bd = bw_ref.zoh(PZS001, dt)
    z, h, u_prev = np.zeros(2), 0.0, 0.0
    for k in range(n):
        uk = kp * (r[k] - z[0])
        assert resp.outputs[0, k] == pytest.approx(z[0], abs=1e-9)
        assert resp.outputs[1, k] == pytest.approx(h, abs=1e-10)
        assert resp.outputs[2, k] == pytest.approx(uk, abs=1e-7)
        h = bw_ref.jump(h, u_prev, uk, PZS001)
        z = Ad @ z + Bd * (PZS001.P * uk - h)
        u_prev = uk


def test_continuous_lag_plant_in_a_loop():
    tau, kp, ki = 1e-4, 20.0, 400.0
    p = PZS001
    plant = piezo_plant(actuator_tau=tau, name="stage")
    # PI controller u = kp e + ki * integral(e), e = r - y
    ctrl = ct.ss([[0.0]], [[1.0, -1.0]], [[ki]], [[kp, -kp]], inputs=["r", "y"],
                 outputs=["u"], name="ctrl")
    loop = ct.interconnect([plant, ctrl], inputs="r", outputs=["y", "h", "u"],
                           ignore_outputs=["ydot"])
    t = np.linspace(0.0, 0.06, 301)
    resp = ct.input_output_response(loop, t, np.ones_like(t), **LSODA_TIGHT)

    def rhs(_t, x):  # own closed loop: [y, y', h, v, integral]
        y, v, h, va, xi = x
        u = kp * (1.0 - y) + ki * xi
        vdot = (u - va) / tau
        return [v, (p.K * (p.P * va - h) - p.B * v - p.K * y) / p.M,
                p.alpha * p.P * vdot - p.beta * abs(vdot) * h - p.gamma * vdot * abs(h),
                vdot, 1.0 - y]

    sol = solve_ivp(rhs, (0.0, t[-1]), np.zeros(5), method="LSODA", t_eval=t, rtol=1e-10,
                    atol=1e-12)
    assert sol.success
    np.testing.assert_allclose(resp.outputs[0], sol.y[0], rtol=0, atol=1e-7)
    np.testing.assert_allclose(resp.outputs[1], sol.y[2], rtol=0, atol=1e-8)
    u_own = kp * (1.0 - sol.y[0]) + ki * sol.y[4]
    np.testing.assert_allclose(resp.outputs[2], u_own, rtol=0, atol=1e-5)
    assert np.ptp(resp.outputs[0]) > 0.3  # the loop really moved the stage


def test_udot_plant_with_a_linear_prefilter_equals_the_lag_plant():
    # a linear block with outputs u = v and udot = (r - v)/tau makes piezo_plant (inputs
    # u, udot) the lag plant: the two must give the same trajectory
    tau = 5e-4
    pre = ct.ss([[-1 / tau]], [[1 / tau]], [[1.0], [-1 / tau]], [[0.0], [1 / tau]],
                inputs="r", outputs=["u", "udot"], name="amp")
    a = ct.interconnect([pre, piezo_plant(name="stage")], inputs="r", outputs=["y", "h"],
                        ignore_outputs=["ydot"])
    b = piezo_plant(actuator_tau=tau)
    t = np.linspace(0.0, 0.04, 201)
    r = 50.0 * (1 - np.cos(2 * np.pi * 25 * t))
    ra = ct.input_output_response(a, t, r, **LSODA_TIGHT)
    rb = ct.input_output_response(b, t, r, **LSODA_TIGHT)
    np.testing.assert_allclose(ra.outputs[0], rb.outputs[0], rtol=0, atol=1e-8)
    np.testing.assert_allclose(ra.outputs[1], rb.outputs[2], rtol=0, atol=1e-9)


def test_to_pandas_keeps_states_and_outputs_distinct():
    dt = 1e-3
    t = np.arange(10) * dt
    resp = ct.input_output_response(sampled_piezo_plant(dt=dt), t, np.linspace(0, 20, 10))
    df = resp.to_pandas()
    assert {"time", "u", "y", "ydot", "h", "position", "velocity", "hysteresis",
            "u_hold"} <= set(df.columns)
    np.testing.assert_array_equal(df["y"], resp.outputs[0])
    np.testing.assert_array_equal(df["position"], resp.states[0])
    np.testing.assert_array_equal(df["u_hold"], np.concatenate([[0.0], resp.inputs[0, :-1]]))
    for sys in (piezo_plant(), piezo_plant(actuator_tau=1e-4)):
        assert not set(sys.state_labels) & set(sys.output_labels)
        assert sys.output_labels == ["y", "ydot", "h"]
    assert piezo_plant(actuator_tau=1e-4).state_labels[-1] == "amplifier"
    assert piezo_plant().input_labels == ["u", "udot"]


# ---------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [PZS001.as_dict(), None, "PZS001"])
def test_plant_blocks_reject_wrong_params_type(bad):
    for call in (lambda: piezo_plant(bad), lambda: piezo_plant(bad, actuator_tau=1e-4),
                 lambda: sampled_piezo_plant(bad, dt=1e-3), lambda: small_signal_tf(bad)):
        with pytest.raises(TypeError, match="`params`"):
            call()


@pytest.mark.parametrize("dt", [0.0, -1e-3, math.nan, math.inf, -math.inf])
def test_sampled_plant_bad_dt_value(dt):
    with pytest.raises(ValueError, match="`dt`"):
        sampled_piezo_plant(dt=dt)


@pytest.mark.parametrize("dt", ["1e-3", None, True, 1e-3j])
def test_sampled_plant_bad_dt_type(dt):
    with pytest.raises(TypeError, match="`dt`"):
        sampled_piezo_plant(dt=dt)


def test_sampled_plant_requires_dt():
    with pytest.raises(TypeError, match="dt"):
        sampled_piezo_plant()


@pytest.mark.parametrize("tau", [0.0, -1e-4, math.nan, math.inf])
def test_piezo_plant_bad_actuator_tau_value(tau):
    with pytest.raises(ValueError, match="`actuator_tau`"):
        piezo_plant(actuator_tau=tau)


@pytest.mark.parametrize("tau", ["1e-4", True, [1e-4]])
def test_piezo_plant_bad_actuator_tau_type(tau):
    with pytest.raises(TypeError, match="`actuator_tau`"):
        piezo_plant(actuator_tau=tau)


@pytest.mark.parametrize("branch", [0, 2, -2, 0.5, True, "+1", None])
def test_small_signal_bad_branch(branch):
    with pytest.raises(ValueError, match="`branch`"):
        small_signal_tf(branch=branch)


@pytest.mark.parametrize("h0", [math.nan, math.inf, "0.1", None])
def test_small_signal_bad_h0(h0):
    with pytest.raises((ValueError, TypeError), match="`h0`"):
        small_signal_tf(h0=h0)


def test_blocks_bad_name():
    for call in (lambda: piezo_plant(name=3), lambda: sampled_piezo_plant(dt=1e-3, name=3)):
        with pytest.raises(TypeError, match="`name`"):
            call()


def test_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError):
        piezo_plant(tau=1e-4)
    with pytest.raises(TypeError):
        sampled_piezo_plant(dt=1e-3, Ts=1e-3)


def test_actuator_tau_override_is_validated():
    plant = piezo_plant(actuator_tau=1e-4)
    t = np.linspace(0, 0.01, 5)
    with pytest.raises(ValueError, match="actuator_tau"):
        ct.input_output_response(plant, t, np.ones_like(t), params={"actuator_tau": -1.0})
