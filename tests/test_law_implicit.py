"""Issue 20: the implicit (Acary–Brogliato) discrete-time ETSMC law, ``law="implicit"``.

The update at an event against a hand-written reference (the law (8) written out, the
Bouc-Wen jump by a tight ``solve_ivp`` in ``u``), and the closed loop against the relay
(the explicit law (14)) on the same stage: far less voltage ripple and far fewer updates.
"""

import math
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from piezo_control import ETSMC, PZS001, Actuator, Spec, Step, simulate
from piezo_control.controllers.smc import ETSMCPolicy
from piezo_control.studies.assessment import assess

RELAY = dict(c1=253, Ks=3118, sigma=0.5, mu=5167, L=10)


def _etsmc(**kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ETSMC(**kw)


def _jump(h, u0, u1, p):
    if u1 == u0:
        return h
    d = math.copysign(1.0, u1 - u0)
    sol = solve_ivp(lambda u, x: [p.alpha * p.P - p.beta * d * x[0] - p.gamma * abs(x[0])],
                    (u0, u1), [h], rtol=1e-12, atol=1e-15)
    return float(sol.y[0, -1])


def _reference_update(m, c, h, u_prev, hm, e1, e2, xd, xd1, xd2, lo, hi):
    """σ = sat((s + h ṡ₀)/(h Ks)), ṡ₀ = -a (J(h⁻, u₀ - u_prev) - h⁻), written out."""
    a, b, g1 = m.K / m.M, m.B / m.M, m.K * m.P / m.M
    s = c.c1 * e1 + e2

    def U(sig):
        return -(c.c1 * e2 - a * e1 - b * e2 + c.Ks * sig - a * hm - xd2 - a * xd
                 - b * xd1) / g1

    u0 = min(hi, max(lo, U(0.0)))
    s_dot0 = -a * (_jump(hm, u_prev, u0, m) - hm)
    sigma = min(1.0, max(-1.0, (s + h * s_dot0) / (h * c.Ks)))
    u = min(hi, max(lo, U(sigma)))
    return u, s, _jump(hm, u_prev, u, m), sigma


@pytest.mark.parametrize("h_pred", [None, 3e-4])
def test_the_update_against_a_hand_written_reference(h_pred):
    c = _etsmc(**RELAY, law="implicit", h_pred=h_pred)
    act = Actuator(u_min=0, u_max=150)
    pol = ETSMCPolicy(PZS001, c, act, dt=1e-4)
    h = 1e-4 if h_pred is None else h_pred
    rng = np.random.default_rng(7)
    sigmas = []
    for _ in range(40):
        u_prev, hm = rng.uniform(10, 100), rng.uniform(-0.3, 0.3)
        e1, e2 = rng.normal(0, 1e-3), rng.normal(0, 0.3)
        xd, xd1, xd2 = 1.0, 0.0, 0.0
        state = (1.0, u_prev, 0.0, 0.0, hm)
        u, s, new = pol.law_step(state, xd + e1, xd1 + e2, xd, xd1, xd2)
        ur, sr, hr, sig = _reference_update(PZS001, c, h, u_prev, hm, e1, e2, xd, xd1, xd2,
                                            0.0, 150.0)
        assert s == pytest.approx(sr, rel=1e-12, abs=1e-15)
        assert u == pytest.approx(ur, rel=1e-9, abs=1e-9)
        assert new[4] == pytest.approx(hr, rel=1e-9, abs=1e-12)
        sigmas.append(sig)
    sigmas = np.array(sigmas)
    assert (np.abs(sigmas) < 1).any() and (np.abs(sigmas) == 1).any()   # both regimes


def test_on_the_surface_the_command_does_not_switch():
    """Inside ±h Ks the implicit σ is linear in s: across s = ±1e-3 the command moves by
    about Ks (2e-3/(h Ks))/g1 ≈ 0.11 V, where the relay's jumps by 2 Ks/g1 ≈ 34 V."""
    c = _etsmc(**RELAY, law="implicit")
    relay = ETSMCPolicy(PZS001, _etsmc(**RELAY), Actuator(), dt=1e-4)
    pol = ETSMCPolicy(PZS001, c, Actuator(), dt=1e-4)
    u_prev = 58.0
    out = {}
    for name, p in (("implicit", pol), ("relay", relay)):
        us = []
        for e2 in (-1e-3, 1e-3):        # s = ±1e-3 around the surface
            state = (1.0, u_prev, 0.0, 0.0, 0.0)
            us.append(p.law_step(state, 1.0, e2, 1.0, 0.0, 0.0)[0])
        out[name] = abs(us[1] - us[0])
    g1 = PZS001.K * PZS001.P / PZS001.M
    assert out["relay"] == pytest.approx(2 * c.Ks / g1, rel=1e-3)
    assert out["implicit"] < 0.01 * out["relay"]


def test_against_the_relay_on_the_same_stage():
    act = Actuator(tau=1e-4, u_min=0, u_max=150)
    stage = PZS001.replace(P=PZS001.P * 1.1, alpha=PZS001.alpha * 0.9, M=PZS001.M * 1.1)
    spec = Spec(settling_time=0.3, error=0.01, ripple=2.0)
    got = {}
    for law, mu in (("paper", 5167.0), ("implicit", 5167.0), ("implicit", 500.0)):
        r = simulate(Step(1.0), 1.0, params=stage, model=PZS001,
                     controller=_etsmc(**{**RELAY, "mu": mu}, law=law), trigger="periodic",
                     dt=1e-4, actuator=act)
        assert r.success
        got[(law, mu)] = assess(r, spec)
    relay, imp = got[("paper", 5167.0)].metrics, got[("implicit", 500.0)].metrics
    assert relay["ripple_V"] > 30 and imp["ripple_V"] < 0.5
    assert imp["updates_per_s"] < 0.3 * relay["updates_per_s"]
    assert got[("implicit", 500.0)].meets
    same = got[("implicit", 5167.0)].metrics          # the relay's very trigger
    assert same["ripple_V"] < 0.5 and same["updates_per_s"] < 0.2 * relay["updates_per_s"]


def test_settings_and_the_paths_that_refuse_it():
    with pytest.raises(ValueError, match="ETSMC.h_pred"):
        ETSMC(law="implicit", h_pred=0.0)
    c = _etsmc(**RELAY, law="implicit")
    assert c.as_dict()["h_pred"] is None and "h_pred" not in _etsmc(**RELAY).as_dict()
    with pytest.raises(ValueError, match="h_pred"):     # the continuous engine has no dt
        simulate(Step(1.0), 0.01, params=PZS001, controller=c, trigger="continuous")
    c = _etsmc(**RELAY, law="implicit", h_pred=1e-4)
    r = simulate(Step(1.0), 0.05, params=PZS001, controller=c, trigger="continuous")
    assert r.success


def test_with_an_ideal_amplifier_h_pred_the_hold_removes_the_limit_cycle():
    """The prediction step must match the holds: with an ideal amplifier and (21), h_pred =
    dt leaves a limit cycle of 6-sample holds; h_pred = 0.6 ms (that hold) removes it."""
    act = Actuator(u_min=0, u_max=150)
    spec = Spec(settling_time=0.3, error=0.01)
    rip = {}
    for h in (1e-4, 6e-4):
        r = simulate(Step(1.0), 1.0, params=PZS001,
                     controller=_etsmc(**RELAY, law="implicit", h_pred=h), trigger="periodic",
                     dt=1e-4, actuator=act)
        rip[h] = assess(r, spec).metrics
    assert rip[1e-4]["ripple_V"] > 10
    assert rip[6e-4]["ripple_V"] < 0.5 and rip[6e-4]["error_um"] < 0.01
