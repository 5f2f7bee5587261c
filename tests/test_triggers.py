"""The trigger rules of ETSMC(rule=...) against independent references."""

import math

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from piezo_control import ETSMC, PZS001, Actuator, ETSMCPolicy, Sine, Step, etsmc_loop, simulate
from piezo_control.export.ccode import exportable
from piezo_control.studies.montecarlo import simulate_batch

# a scenario not used elsewhere: a softer, more damped stage, a two-tone-free smooth sine
STAGE = PZS001.replace(M=0.005, B=0.35, K=50.0, P=0.021, alpha=0.5, beta=0.015, gamma=0.09)
REF = Sine(0.7, 9.0, phase=0.4, offset=0.1)
BASE = dict(c1=3.0, Ks=12.0, sigma=0.25, mu=0.4, L=6.0)
DESIGNS = {
    "paper": ETSMC(**BASE),
    "relative": ETSMC(**BASE, rule="relative", sigma_r=1e-3),
    "dynamic": ETSMC(**BASE, rule="dynamic", lam=300.0, theta_eta=2e-3),
    "s_based": ETSMC(**BASE, rule="s_based", theta_s=0.005),
    "petc": ETSMC(**BASE, rule="petc", h_check=2.5e-4),
    "dwell": ETSMC(**BASE, rule="dwell", t_min=4e-4),
}


def _law(e1, e2, h, xd, xd1, xd2, m, c):
    """Law (8) written out from the paper."""
    a, b, g1 = m.K / m.M, m.B / m.M, m.K * m.P / m.M
    s = c.c1 * e1 + e2
    return -(c.c1 * e2 - a * e1 - b * e2 + c.Ks * np.sign(s) - a * h - xd2 - a * xd
             - b * xd1) / g1


def _rule_gap(c, ei, x, eta=0.0):
    """The rule's gap written from its definition (event when <= 0)."""
    theta = c.sigma * c.mu / (c.L * math.hypot(c.c1, 1.0))
    phi = math.hypot(ei[0] - x[0], ei[1] - x[1])
    if c.rule == "relative":
        return c.sigma_r * math.hypot(x[0], x[1]) + theta - phi
    if c.rule == "s_based":
        return c.theta_s - abs(c.c1 * (x[0] - ei[0]) + (x[1] - ei[1]))
    if c.rule == "dynamic":
        return eta + c.theta_eta * (theta - phi)
    return theta - phi


def _reference_events(c, T, bw_ref, tau=None, d=None, n_max=60):
    """Event instants of ``c.rule`` by solve_ivp (terminal events; grid checks for petc).

    The stage ``[y, ẏ, h, v]`` (``v`` the stack voltage, lagged by ``tau``; ``d`` an input
    disturbance), plus ``η`` for the dynamic rule; the controller's model is exact.
    """
    p, ref = STAGE, REF
    theta = c.sigma * c.mu / (c.L * math.hypot(c.c1, 1.0))
    dyn = c.rule == "dynamic"
    t, z, hm, u_prev = 0.0, np.zeros(5 if dyn else 4), 0.0, 0.0
    times = []
    while t < T and len(times) < n_max:
        xd, xd1, xd2, _ = ref.evaluate(t)
        ei = (z[0] - xd, z[1] - xd1)
        u = _law(ei[0], ei[1], hm, xd, xd1, xd2, p, c)
        hm = bw_ref.jump(hm, u_prev, u, p)
        u_prev = u
        if tau is None:
            z[2], z[3] = bw_ref.jump(z[2], z[3], u, p), u
        times.append(t)

        def err(tt, x):
            r0, r1, _, _ = ref.evaluate(tt)
            return (x[0] - r0, x[1] - r1)

        def rhs(tt, x, u=u, ei=ei):
            vdot = 0.0 if tau is None else (u - x[3]) / tau
            force = p.P * x[3] - x[2] + (0.0 if d is None else d.evaluate(tt)[0])
            hdot = p.alpha * p.P * vdot - p.beta * abs(vdot) * x[2] - p.gamma * vdot * abs(x[2])
            dx = [x[1], p.K / p.M * (force - x[0]) - p.B / p.M * x[1], hdot, vdot]
            if dyn:
                e = err(tt, x)
                dx.append(-c.lam * x[4] + theta - math.hypot(ei[0] - e[0], ei[1] - e[1]))
            return dx

        def gap(tt, x, ei=ei):
            return _rule_gap(c, ei, err(tt, x), x[4] if dyn else 0.0)

        gap.terminal, gap.direction = True, -1
        opts = dict(method="DOP853", rtol=1e-12, atol=1e-15, max_step=2e-5)
        if c.rule == "petc":   # (21) at the grid instants only: integrate grid to grid
            k = math.floor(t / c.h_check + 1e-9) + 1
            while k * c.h_check <= T:
                z = solve_ivp(rhs, (t, k * c.h_check), z, **opts).y[:, -1].copy()
                t = k * c.h_check
                if gap(t, z) <= 0.0:
                    break
                k += 1
            else:
                break
            continue
        t0 = t
        if c.rule == "dwell":
            t0 = t + c.t_min
            z = solve_ivp(rhs, (t, t0), z, **opts).y[:, -1].copy()
            if gap(t0, z) <= 0.0:
                t = t0
                continue
        sol = solve_ivp(rhs, (t0, T), z, events=gap, **opts)
        if sol.t_events[0].size == 0:
            break
        t, z = float(sol.t_events[0][0]), sol.y_events[0][0].copy()
    return np.array(times)


@pytest.mark.parametrize("rule", ["relative", "dynamic", "s_based", "petc", "dwell"])
def test_continuous_event_instants_match_solve_ivp(rule, bw_ref):
    c, T = DESIGNS[rule], 0.02
    t_ref = _reference_events(c, T, bw_ref)
    r = simulate(REF, T, params=STAGE, controller=c)
    assert r.success, r.message
    m = min(t_ref.size, r.n_events)
    assert m >= 25
    assert np.max(np.abs(r.t_events[:m] - t_ref[:m])) <= 1e-9
    # the rules differ: not the instants of (21)
    paper = simulate(REF, T, params=STAGE, controller=DESIGNS["paper"])
    k = min(m, paper.n_events)
    assert np.max(np.abs(paper.t_events[:k] - r.t_events[:k])) > 1e-6


@pytest.mark.parametrize("rule, tau, d", [
    ("dynamic", 1e-4, None),
    ("relative", None, Sine(0.03, 150.0)),
    ("s_based", 5e-5, Sine(0.02, 90.0, phase=1.0)),
])
def test_rules_on_a_stage_with_lag_or_disturbance_match_solve_ivp(rule, tau, d, bw_ref):
    c, T = DESIGNS[rule], 0.012
    t_ref = _reference_events(c, T, bw_ref, tau=tau, d=d)
    r = simulate(REF, T, params=STAGE, controller=c, actuator=Actuator(tau=tau),
                 disturbance=d)
    assert r.success, r.message
    m = min(t_ref.size, r.n_events)
    assert m >= 15
    assert np.max(np.abs(r.t_events[:m] - t_ref[:m])) <= 1e-9


def test_dwell_time_and_petc_grid():
    T = 0.05
    dw = simulate(REF, T, params=STAGE, controller=DESIGNS["dwell"])
    gaps = np.diff(dw.t_events)
    assert gaps.min() >= 4e-4 - 1e-15
    assert np.sum(np.abs(gaps - 4e-4) < 1e-12) > 10          # the dwell time is active
    pe = simulate(REF, T, params=STAGE, controller=DESIGNS["petc"])
    k = pe.t_events / 2.5e-4
    assert np.max(np.abs(k - np.round(k))) * 2.5e-4 <= 1e-15 * T / 1e-3
    assert np.unique(np.round(k)).size == pe.n_events > 20
    # a sampled PETC: (21) checked at every 5th sample of dt = 5e-5
    sp = simulate(REF, T, params=STAGE, controller=DESIGNS["petc"], trigger="periodic",
                  dt=5e-5)
    idx = np.round(sp.t_events / 5e-5).astype(int)
    assert np.all(idx % 5 == 0)
    sd = simulate(REF, T, params=STAGE, controller=DESIGNS["dwell"], trigger="periodic",
                  dt=1e-4)
    assert np.diff(sd.t_events).min() >= 4e-4 - 1e-12


@pytest.mark.parametrize("rule", ["paper", "relative", "dynamic", "s_based", "petc", "dwell"])
def test_periodic_engine_equals_the_python_control_loop_bit_for_bit(rule):
    c, dt, T = DESIGNS[rule], 5e-5, 0.02
    r = simulate(REF, T, params=STAGE, controller=c, trigger="periodic", dt=dt)
    t = np.arange(int(round(T / dt)) + 1) * dt
    loop = etsmc_loop(STAGE, c, dt=dt)
    pc = ct.input_output_response(loop, t, REF.as_inputs(t))
    assert np.array_equal(pc.outputs[0], r.output("y"))
    assert np.array_equal(pc.outputs[3], r.output("u"))
    fired = np.flatnonzero(pc.outputs[5] > 0.5)
    assert fired.size == r.n_events > 10
    assert np.array_equal(t[fired], r.t_events)


def test_rule_state_and_params_of_the_block():
    block = etsmc_loop(STAGE, DESIGNS["dynamic"], dt=5e-5)
    assert "controller_eta" in block.state_labels or "controller.eta" in block.state_labels
    paper = ETSMCPolicy(STAGE, DESIGNS["paper"])
    assert paper.state_names == ("started", "u_held", "e1_event", "e2_event", "h_model")
    assert len(paper.initial_state()) == 5 and "t_min" not in paper.block_params()
    # a params= override of a rule setting equals a block built with it
    dt, T = 5e-5, 0.01
    t = np.arange(int(round(T / dt)) + 1) * dt
    from piezo_control import etsmc_controller, sampled_piezo_plant

    def run(ctrl, **kw):
        loop = ct.interconnect([sampled_piezo_plant(STAGE, dt=dt, name="plant"), ctrl],
                               inputs=["xd", "xd_dot", "xd_ddot"], outputs=["y", "event"],
                               check_unused=False)
        return ct.input_output_response(loop, t, REF.as_inputs(t), **kw).outputs

    blk = etsmc_controller(STAGE, DESIGNS["dwell"], dt=dt)
    assert blk.params["t_min"] == 4e-4
    over = run(blk, params={"t_min": 1e-3})
    assert np.array_equal(over, run(etsmc_controller(STAGE, DESIGNS["dwell"].replace(
        t_min=1e-3), dt=dt)))
    assert not np.array_equal(over, run(blk))


def test_paper_rule_is_the_default_and_unchanged():
    c = ETSMC()
    assert c.rule == "paper" and "sigma_r" not in c.as_dict()
    r1 = simulate(Step(1.0), 0.02, controller=c)
    r2 = simulate(Step(1.0), 0.02, controller=ETSMC(rule="paper", sigma_r=3.0, t_min=1.0))
    assert np.array_equal(r1.t_events, r2.t_events)


def test_bad_rule_settings_and_unsupported_paths_are_refused():
    with pytest.raises(ValueError, match="ETSMC.rule"):
        ETSMC(rule="girard")
    with pytest.raises(ValueError, match="ETSMC.sigma_r"):
        ETSMC(rule="relative", sigma_r=-1.0)
    with pytest.raises(ValueError, match="ETSMC.h_check"):
        ETSMC(h_check=0.0)
    with pytest.raises(ValueError, match="h_check to be a multiple"):
        simulate(REF, 0.01, controller=ETSMC(rule="petc", h_check=1.5e-4), trigger="periodic",
                 dt=1e-4)
    with pytest.raises(ValueError, match="needs the sampling period"):
        ETSMCPolicy(controller=ETSMC(rule="dwell")).step(
            ETSMCPolicy(controller=ETSMC(rule="dwell")).initial_state(), 0, 0, 0, 0, 0)
    with pytest.raises(ValueError, match="rule"):
        exportable(ETSMC(rule="dynamic"))
    with pytest.raises(ValueError, match="rule"):
        simulate_batch(Step(1.0), 0.01, controller=ETSMC(rule="relative"), dt=1e-4)


@pytest.mark.parametrize("rule", ["relative", "s_based", "petc", "dwell", "dynamic"])
def test_a_silent_trigger_is_reported_stalled_for_every_rule(rule):
    # theta = 0.040: one event at t = 0, then x̃1 = -1 µm forever (no rule fires)
    big = dict(sigma=0.9, mu=0.5, L=10.0)
    c = {"relative": ETSMC(**big, rule="relative", sigma_r=1.0),
         "s_based": ETSMC(**big, rule="s_based", theta_s=50.0),
         "petc": ETSMC(**big, rule="petc", h_check=1e-3),
         "dwell": ETSMC(**big, rule="dwell", t_min=1e-3),
         "dynamic": ETSMC(**big, rule="dynamic", lam=10.0, theta_eta=0.1)}[rule]
    r = simulate(Step(1.0), 0.4, controller=c)
    assert not r.success and r.status == 5 and r.n_events == 1, r.message


@pytest.mark.parametrize("rule", ["relative", "dynamic", "s_based"])
def test_sampled_decisions_recomputed_from_the_recorded_errors(rule):
    # the decision of each sample rewritten from the rule's definition (η by its exact
    # solution with ‖e‖ held over the sample)
    c, dt = DESIGNS[rule], 5e-5
    r = simulate(REF, 0.02, params=STAGE, controller=c, trigger="periodic", dt=dt)
    e1, e2 = r.output("e"), r.output("edot")
    fired_at = set(np.round(r.t_events / dt).astype(int).tolist())
    theta = c.sigma * c.mu / (c.L * math.hypot(c.c1, 1.0))
    ei, eta, decisions = None, 0.0, []
    for k in range(e1.size):
        x = (e1[k], e2[k])
        fire = ei is None or _rule_gap(c, ei, x, eta) <= 0.0
        decisions.append(fire)
        if fire:
            ei = x
        if rule == "dynamic":
            m = theta - math.hypot(ei[0] - x[0], ei[1] - x[1])
            eta = math.exp(-c.lam * dt) * eta + (1 - math.exp(-c.lam * dt)) / c.lam * m
    assert {k for k, f in enumerate(decisions) if f} == fired_at
    assert len(fired_at) > 20
