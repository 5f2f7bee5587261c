"""Issue 20: the super-twisting (second-order sliding mode) ETSMC law, ``law="super_twisting"``.

The update at an event against a hand-written reference (the law written out, the Bouc-Wen
jump by a tight ``solve_ivp`` in ``u``); the sampled and continuous engines' event
sequences replayed by an independent controller written here (trigger (21), the law, the
internal model, ``w`` integrated over the event instants' differences); a closed loop of
that controller and an exact ZOH plant written here (``scipy.linalg.expm``) against the
engine; the python-control block in ``ct.interconnect`` against ``simulate``; the
anti-windup bound; the settings; the CLI's list of laws; and the measured comparison with
the relay (the paper's law (14)) on the PZS001 with a 0–150 V amplifier and τ = 0.1 ms.
"""

import math
import warnings

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from piezo_control import (
    ETSMC,
    PZS001,
    Actuator,
    Sine,
    Spec,
    Step,
    etsmc_controller,
    simulate,
)
from piezo_control.cli import main
from piezo_control.cli._design import LAWS as CLI_LAWS
from piezo_control.controllers.smc import ETSMCPolicy, etsmc_loop
from piezo_control.model.hysteresis import jump_scalar
from piezo_control.model.params import LAWS
from piezo_control.studies.assessment import assess

RELAY = dict(c1=253.0, Ks=3118.0, sigma=0.5, mu=5167.0, L=10.0)
LIMITS = Actuator(u_min=0.0, u_max=150.0)
LAG = Actuator(tau=1e-4, u_min=0.0, u_max=150.0)
OFF = PZS001.replace(P=PZS001.P * 1.1, alpha=PZS001.alpha * 0.9, M=PZS001.M * 1.1)
DT = 1e-4


def _etsmc(**kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")     # Ks <= mu: a DesignWarning, on purpose
        return ETSMC(**kw)


def _sign(x):
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


def _solve_jump(h, u0, u1, p):
    if u1 == u0:
        return h
    d = math.copysign(1.0, u1 - u0)
    sol = solve_ivp(lambda u, x: [p.alpha * p.P - p.beta * d * x[0] - p.gamma * abs(x[0])],
                    (u0, u1), [h], rtol=1e-12, atol=1e-15)
    return float(sol.y[0, -1])


class Controller:
    """The super-twisting ETSMC written out here, independently of the toolbox's code:
    trigger (21), ``u = clip(U_eq - (k1 |s|^½ sign(s) + w)/g1)`` with ``w`` advanced over
    the time between the events (``t_i - t_{i-1}``) with the sign held, clipped to
    ``±g1 (u_max - u_min)``; the internal model jumps by the (tested) jump map."""

    def __init__(self, m, c, lo, hi, k1=None, k2=None):
        self.a, self.b, self.g1 = m.K / m.M, m.B / m.M, m.K * m.P / m.M
        self.m, self.c, self.lo, self.hi = m, c, lo, hi
        self.k1 = 1.5 * math.sqrt(c.Ks) if k1 is None else k1
        self.k2 = 1.1 * c.Ks if k2 is None else k2
        self.W = self.g1 * (hi - lo)
        self.theta = c.sigma * c.mu / (c.L * math.sqrt(c.c1 ** 2 + 1.0))
        self.started, self.u, self.h, self.w, self.sgn, self.t_ev = False, 0.0, 0.0, 0.0, \
            0.0, 0.0
        self.e_ev = (0.0, 0.0)

    def law(self, t, e1, e2, xd, xd1, xd2):
        a, b, g1, c = self.a, self.b, self.g1, self.c
        s = c.c1 * e1 + e2
        hold = t - self.t_ev if self.started else 0.0
        w = min(self.W, max(-self.W, self.w + hold * self.k2 * self.sgn))
        u_eq = -(c.c1 * e2 - a * e1 - b * e2 - a * self.h - xd2 - a * xd - b * xd1) / g1
        u = min(self.hi, max(self.lo, u_eq - (self.k1 * math.sqrt(abs(s)) * _sign(s) + w)
                             / g1))
        return u, s, w

    def step(self, t, y, v, xd, xd1, xd2):
        e1, e2 = y - xd, v - xd1
        if self.started and math.hypot(self.e_ev[0] - e1, self.e_ev[1] - e2) < self.theta:
            return self.u, False
        u, s, w = self.law(t, e1, e2, xd, xd1, xd2)
        m = self.m
        self.h = jump_scalar(self.h, u - self.u, m.alpha * m.P, m.beta, m.gamma)
        self.u, self.w, self.sgn, self.t_ev, self.e_ev = u, w, _sign(s), t, (e1, e2)
        self.started = True
        return u, True


def test_the_update_against_a_hand_written_reference():
    c = _etsmc(**{**RELAY, "mu": 500.0}, law="super_twisting", k1=300.0)
    pol = ETSMCPolicy(PZS001, c, LIMITS, dt=DT)
    m = PZS001
    a, b, g1 = m.K / m.M, m.B / m.M, m.K * m.P / m.M
    W = g1 * 150.0
    rng = np.random.default_rng(11)
    regimes = set()
    for _ in range(60):
        u_prev, hm = rng.uniform(10, 100), rng.uniform(-0.3, 0.3)
        e1, e2 = rng.normal(0, 10 ** rng.uniform(-4, 0)), rng.normal(0, 10 ** rng.uniform(-2, 2))
        xd, xd1, xd2 = 1.0, rng.normal(0, 5), rng.normal(0, 100)
        w, sgn, hold = rng.normal(0, 1e4), rng.choice([-1.0, 0.0, 1.0]), rng.uniform(0, 3)
        state = (1.0, u_prev, 0.0, 0.0, hm, w, sgn, hold)
        y, ydot = xd + e1, xd1 + e2
        u, s, new = pol.law_step(state, y, ydot, xd, xd1, xd2)
        e1, e2 = y - xd, ydot - xd1            # what the controller sees
        sr = c.c1 * e1 + e2
        wr = min(W, max(-W, w + hold * 1.1 * c.Ks * sgn))
        ueq = -(c.c1 * e2 - a * e1 - b * e2 - a * hm - xd2 - a * xd - b * xd1) / g1
        raw = ueq - (300.0 * math.sqrt(abs(sr)) * _sign(sr) + wr) / g1
        ur = min(150.0, max(0.0, raw))
        assert s == pytest.approx(sr, rel=1e-12, abs=1e-15)
        assert new[5] == pytest.approx(wr, rel=1e-12, abs=1e-9)
        assert u == pytest.approx(ur, rel=1e-12, abs=1e-9)
        assert new[4] == pytest.approx(_solve_jump(hm, u_prev, ur, m), rel=1e-9, abs=1e-12)
        assert new[6] == _sign(sr) and new[7] == 0.0 and new[1] == u
        regimes.add(("w clipped" if abs(wr) == W else "w free",
                     "u clipped" if raw != ur else "u free"))
    assert {r[0] for r in regimes} == {"w clipped", "w free"}
    assert {r[1] for r in regimes} == {"u clipped", "u free"}


@pytest.mark.parametrize("stage, act, ref", [
    (PZS001, LIMITS, Step(1.0)),
    (OFF, LAG, Sine(1.0, omega=2 * math.pi * 5, offset=1.0)),
])
def test_sampled_run_replayed_by_an_independent_controller(stage, act, ref):
    c = _etsmc(**{**RELAY, "mu": 500.0}, law="super_twisting", k1=1000.0)
    r = simulate(ref, 0.4, params=stage, model=PZS001, controller=c, actuator=act,
                 trigger="periodic", dt=DT, engine="python")
    assert r.success, r.message
    ctl = Controller(PZS001, c, 0.0, 150.0, k1=1000.0)
    t = r.time
    xd, xd1, xd2 = ref.as_inputs(t)
    us, events = [], []
    for i in range(t.size):
        u, ev = ctl.step(t[i], r.output("y")[i], r.output("ydot")[i], xd[i], xd1[i], xd2[i])
        us.append(u)
        events.append(ev)
    np.testing.assert_array_equal(t[np.array(events)], r.t_events)
    assert 20 < r.n_events < t.size / 5
    np.testing.assert_allclose(us, r.output("u"), rtol=0, atol=1e-12)


def test_closed_loop_with_an_exact_zoh_plant_written_here():
    """The independent controller around an exact ZOH plant (``expm`` of the augmented
    mechanics, the stage's jump map): the same events and ``y`` within 1e-12 µm."""
    c = _etsmc(**{**RELAY, "mu": 500.0}, law="super_twisting", k1=1000.0)
    stage, T = OFF, 0.3
    r = simulate(Step(1.0), T, params=stage, model=PZS001, controller=c, actuator=LIMITS,
                 trigger="periodic", dt=DT, engine="python")
    a, b = stage.K / stage.M, stage.B / stage.M
    big = expm(np.array([[0.0, 1.0, 0.0], [-a, -b, a], [0.0, 0.0, 0.0]]) * DT)
    ctl = Controller(PZS001, c, 0.0, 150.0, k1=1000.0)
    y = v = h = u_prev = 0.0
    ys, t_ev = [], []
    for ti in r.time:
        ys.append(y)
        u, ev = ctl.step(ti, y, v, 1.0, 0.0, 0.0)
        if ev:
            t_ev.append(ti)
        h = jump_scalar(h, u - u_prev, stage.alpha * stage.P, stage.beta, stage.gamma)
        force = stage.P * u - h
        y, v = big[0, 0] * y + big[0, 1] * v + big[0, 2] * force, \
            big[1, 0] * y + big[1, 1] * v + big[1, 2] * force
        u_prev = u
    np.testing.assert_array_equal(t_ev, r.t_events)
    np.testing.assert_allclose(ys, r.output("y"), rtol=0, atol=1e-12)


def test_continuous_engine_runs_it_with_the_hold_lengths():
    """The exact continuous trigger: each command is the law at the event with ``w``
    advanced over the exact hold (``t_i - t_{i-1}``)."""
    c = _etsmc(c1=60.0, Ks=800.0, sigma=0.5, mu=1000.0, L=10.0, law="super_twisting")
    ref = Sine(1.0, omega=20.0, offset=1.0)
    r = simulate(ref, 0.2, params=OFF, model=PZS001, controller=c, actuator=LIMITS,
                 trigger="continuous")
    assert r.success, r.message
    assert r.n_events > 30
    ctl = Controller(PZS001, c, 0.0, 150.0)
    m = PZS001
    for t, y, v, u_got in zip(r.t_events, r.y_events, r.ydot_events, r.u_events,
                              strict=True):
        xd, xd1, xd2, _ = ref.evaluate(t)
        u, s, w = ctl.law(t, y - xd, v - xd1, xd, xd1, xd2)
        assert u == pytest.approx(u_got, rel=1e-12, abs=1e-11)
        ctl.h = jump_scalar(ctl.h, u - ctl.u, m.alpha * m.P, m.beta, m.gamma)
        ctl.u, ctl.w, ctl.sgn, ctl.t_ev, ctl.started = u, w, _sign(s), t, True
    assert np.ptp(r.u_events) > 1.0


def test_the_block_in_interconnect_equals_simulate_and_takes_its_settings_in_params():
    c = _etsmc(**{**RELAY, "mu": 500.0}, law="super_twisting")
    t = np.arange(3000) * DT
    U = Step(1.0).as_inputs(t)
    blk = etsmc_controller(PZS001, c, dt=DT, actuator=LIMITS)
    assert blk.state_labels[5:] == ["w_st", "s_sign", "hold_time"]
    assert blk.params["k1"] == 1.5 * math.sqrt(3118.0) and blk.params["k2"] == 1.1 * 3118.0
    for change in ({}, {"k1": 1000.0, "k2": 9000.0}):
        loop = etsmc_loop(PZS001, c, dt=DT, actuator=LIMITS)
        resp = ct.input_output_response(loop, t, U, params=change)
        r = simulate(Step(1.0), t[-1], params=PZS001, controller=c.replace(**change),
                     actuator=LIMITS, trigger="periodic", dt=DT, engine="python")
        ev = resp.outputs[5] > 0.5
        np.testing.assert_array_equal(t[ev], r.t_events)
        np.testing.assert_allclose(resp.outputs[0], r.output("y"), rtol=0, atol=1e-12)
        np.testing.assert_allclose(resp.outputs[3], r.output("u"), rtol=0, atol=1e-10)


def test_anti_windup_clips_the_integral_at_the_voltage_range():
    """A 10 µm step needs ~540 V: the command saturates at 150 V and ``w`` (k2 = 2e5, so
    that it would reach ``W`` in 0.14 s) stops at ``-g1 (u_max - u_min)`` instead of
    winding up."""
    c = _etsmc(**{**RELAY, "mu": 500.0}, law="super_twisting", k2=2e5)
    t = np.arange(4000) * DT
    loop = etsmc_loop(PZS001, c, dt=DT, actuator=LIMITS)
    resp = ct.input_output_response(loop, t, Step(10.0).as_inputs(t), return_x=True)
    W = PZS001.K * PZS001.P / PZS001.M * 150.0
    w = resp.states[4 + 5]           # the plant's 4 states, then the controller's
    assert resp.state_labels[9] == "controller_w_st"
    assert np.min(w) == -W and np.count_nonzero(w == -W) > 100 and np.max(w) <= 0.0
    u = resp.outputs[3]
    assert u[-1] == 150.0 and np.count_nonzero(u == 150.0) > 1000


@pytest.mark.parametrize("bad, exc", [
    ({"k1": 0.0}, ValueError), ({"k2": -1.0}, ValueError), ({"k1": math.nan}, ValueError),
    ({"k2": math.inf}, ValueError), ({"k1": "big"}, TypeError), ({"k2": True}, TypeError),
])
def test_bad_settings_are_refused_naming_the_field(bad, exc):
    name = next(iter(bad))
    with pytest.raises(exc, match=f"ETSMC.{name}"):
        ETSMC(law="super_twisting", **bad)


def test_settings_defaults_and_as_dict():
    c = ETSMC(Ks=16.0, law="super_twisting")
    pol = ETSMCPolicy(PZS001, c, LIMITS, dt=DT)
    assert pol.settings == {"k1": 6.0, "k2": 1.1 * 16.0}
    assert pol.w_max == PZS001.K * PZS001.P / PZS001.M * 150.0
    assert ETSMCPolicy(PZS001, c, dt=DT).w_max == math.inf
    assert c.as_dict()["k1"] is None and "k1" not in ETSMC().as_dict()
    assert ETSMC(law="super_twisting", k1=2.0, k2=3.0).replace(Ks=1.0).as_dict()["k2"] == 3.0


def test_the_cli_lists_the_laws_of_etsmc(tmp_path, capsys):
    assert CLI_LAWS == LAWS and "super_twisting" in LAWS and "levant" not in LAWS
    out = tmp_path / "o"
    assert main(["simulate", "--out", str(out), "--horizon", "0.5", "--law", "levant"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "invalid choice: 'levant'" in err
    assert main(["simulate", "--out", str(out), "--horizon", "0.05", "--trigger", "periodic",
                 "--law", "super_twisting"]) == 0


def test_against_the_relay_with_the_same_gains():
    """PZS001 stage and model, 0–150 V, τ = 0.1 ms, 1 µm step (bench_super_twisting.py):
    the relay ripples ~42 V at ~1,500 updates/s after settling; the super-twisting command
    does not ripple. With the defaults and the relay's trigger the loop goes quiet holding
    a 0.12 µm offset (documented); with ``k1 = 1000`` and μ = 500 it meets the spec."""
    spec = Spec(settling_time=0.3, error=0.01, ripple=2.0)
    got = {}
    for key, law, mu, k1 in (("relay", "paper", 5167.0, None),
                             ("default", "super_twisting", 5167.0, None),
                             ("k1", "super_twisting", 500.0, 1000.0)):
        r = simulate(Step(1.0), 1.0, params=PZS001, model=PZS001, actuator=LAG,
                     controller=_etsmc(**{**RELAY, "mu": mu}, law=law, k1=k1),
                     trigger="periodic", dt=DT)
        assert r.success, r.message
        got[key] = assess(r, spec)
    relay, default, tuned = (got[k].metrics for k in ("relay", "default", "k1"))
    assert relay["ripple_V"] > 40 and relay["updates_per_s"] > 1000
    assert default["ripple_V"] < 0.05 * relay["ripple_V"]
    assert default["updates_per_s"] < 0.05 * relay["updates_per_s"]
    assert default["error_um"] > 0.1 and not got["default"].meets      # the quiet offset
    assert tuned["ripple_V"] == 0.0 and tuned["updates_per_s"] < 0.4 * relay["updates_per_s"]
    assert got["k1"].meets and got["relay"].meets is False           # the relay's ripple
