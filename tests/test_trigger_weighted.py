"""Issue 20: the trigger in consistent units, rule ``"weighted"``: ``‖(Δx̃1, Δx̃2/ω_w)‖ >= θ_w``.

Held against a hand-written sampled loop (exact ZOH by ``scipy.linalg.expm``, the Bouc-Wen
jump by a tight ``solve_ivp`` in ``u``), against its own definition along the exact
continuous engine's holds, and shown to fire on a position offset where (21) does not.
"""

import math
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from piezo_control import ETSMC, PZS001, Actuator, Sine, Spec, Step, simulate
from piezo_control.controllers.triggers import event_fired, weighted_event_fired
from piezo_control.studies.assessment import assess

RELAY = dict(c1=253, Ks=3118, sigma=0.5, mu=5167, L=10)


def _etsmc(**kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return ETSMC(**kw)


def test_settings_are_validated_and_reported():
    c = _etsmc(**RELAY, rule="weighted", theta_w=2e-3)
    assert c.as_dict()["theta_w"] == 2e-3 and c.as_dict()["omega_w"] is None
    assert "theta_w" not in _etsmc(**RELAY).as_dict()
    for kw, match in [({"theta_w": 0.0}, "ETSMC.theta_w"), ({"omega_w": -1.0}, "ETSMC.omega_w"),
                      ({"omega_w": math.inf}, "ETSMC.omega_w")]:
        with pytest.raises(ValueError, match=match):
            ETSMC(rule="weighted", **kw)
    with pytest.raises(TypeError, match="ETSMC.omega_w"):
        ETSMC(rule="weighted", omega_w="fast")


def test_fires_on_a_pure_position_offset_where_rule_21_does_not():
    c = _etsmc(**RELAY)
    theta21 = c.trigger_threshold                  # ≈ 1.02 on the mixed (µm, µm/s) vector
    offset = 0.013                                 # µm, the velocity settled (Δx̃2 = 0)
    assert not event_fired(0.0, 0.0, offset, 0.0, theta21)
    assert weighted_event_fired(0.0, 0.0, offset, 0.0, c.c1, 1e-3)
    # and a velocity change of the same weighted size fires too: the units are consistent
    assert weighted_event_fired(0.0, 0.0, 0.0, 1e-3 * c.c1, c.c1, 1e-3)
    assert not weighted_event_fired(0.0, 0.0, 0.0, 0.99e-3 * c.c1, c.c1, 1e-3)


def _jump(h, u0, u1, p):
    """The Bouc-Wen element moved from u0 to u1: dh/du = αP − β sign(Δu) h − γ|h|."""
    if u1 == u0:
        return h
    d = math.copysign(1.0, u1 - u0)
    sol = solve_ivp(lambda u, x: [p.alpha * p.P - p.beta * d * x[0] - p.gamma * abs(x[0])],
                    (u0, u1), [h], rtol=1e-12, atol=1e-15)
    return float(sol.y[0, -1])


def _hand_loop(stage, model, c, ref, T, dt, omega, theta):
    """The sampled ETSMC (14) with the weighted rule, written out."""
    a, b, g1 = model.K / model.M, model.B / model.M, model.K * model.P / model.M
    A = np.array([[0.0, 1.0, 0.0], [-stage.K / stage.M, -stage.B / stage.M,
                                    stage.K / stage.M], [0.0, 0.0, 0.0]])
    Phi = expm(A * dt)
    n = int(round(T / dt)) + 1
    t = np.arange(n) * dt
    xd, xd1, xd2 = ref.derivatives(t)[:3]
    y = v = h = hm = u = 0.0
    ev = (0.0, 0.0)
    events, ys = [], []
    for k in range(n):
        e1, e2 = y - xd[k], v - xd1[k]
        ys.append(y)
        if k == 0 or math.hypot(ev[0] - e1, (ev[1] - e2) / omega) >= theta:
            s = c.c1 * e1 + e2
            sw = 1.0 if s > 0 else (-1.0 if s < 0 else 0.0)
            un = -(c.c1 * e2 - a * e1 - b * e2 + c.Ks * sw - a * hm - xd2[k] - a * xd[k]
                   - b * xd1[k]) / g1
            hm = _jump(hm, u, un, model)
            h = _jump(h, u, un, stage)
            u, ev = un, (e1, e2)
            events.append(t[k])
        y, v, _ = Phi @ np.array([y, v, stage.P * u - h])
    return np.array(events), np.array(ys)


@pytest.mark.parametrize("omega_w", [None, 400.0])
def test_sampled_rule_against_a_hand_written_loop(omega_w):
    stage = PZS001.replace(P=PZS001.P * 1.03, alpha=PZS001.alpha * 0.97)
    c = _etsmc(c1=60.0, Ks=800.0, sigma=0.5, mu=1000.0, L=10, rule="weighted",
               theta_w=2e-3, omega_w=omega_w)
    ref = Sine(1.0, 2 * math.pi * 5.0)
    T, dt = 0.1, 1e-4
    r = simulate(ref, T, params=stage, model=PZS001, controller=c, trigger="periodic", dt=dt,
                 actuator=Actuator())
    assert r.success
    events, ys = _hand_loop(stage, PZS001, c, ref, T, dt, c.c1 if omega_w is None else omega_w,
                            2e-3)
    assert 20 < events.size < r.time.size / 2            # a trigger, not a periodic loop
    np.testing.assert_array_equal(r.t_events, events)
    np.testing.assert_allclose(r.output("y"), ys, rtol=0, atol=1e-9)


def test_continuous_engine_fires_exactly_at_the_level():
    c = _etsmc(c1=60.0, Ks=800.0, sigma=0.5, mu=1000.0, L=10, rule="weighted", theta_w=2e-3)
    r = simulate(Sine(1.0, 2 * math.pi * 5.0), 0.1, params=PZS001, controller=c,
                 trigger="continuous")
    assert r.success and r.n_events > 20
    e1, e2 = r.e_events
    phi = np.hypot(np.diff(e1), np.diff(e2) / c.c1)         # at each event after the first
    np.testing.assert_allclose(phi, 2e-3, rtol=1e-6)
    # between events the rule's error stays below the level (no event missed)
    t, x1, x2 = r.time, r.output("e"), r.output("edot")
    k = np.searchsorted(r.t_events, t, side="right") - 1
    inside = t > r.t_events[k]
    gap = np.hypot(e1[k] - x1, (e2[k] - x2) / c.c1)[inside]
    assert gap.max() <= 2e-3 * (1 + 1e-6)


def test_the_quiet_offset_of_rule_21_is_gone_with_the_weighted_rule():
    """The stage of issue 20's quiet trigger (P, α +20 %, M −20 %): (21) holds 0.0126 µm
    at under 100 updates/s; the weighted rule (θ_w = 1 nm) keeps |x̃1| ≤ 0.0015 µm."""
    stage = PZS001.replace(P=PZS001.P * 1.2, alpha=PZS001.alpha * 1.2, M=PZS001.M * 0.8)
    act = Actuator(tau=1e-4, u_min=0, u_max=150)
    spec = Spec(settling_time=0.3, error=0.01)
    out = {}
    for rule in ("paper", "weighted"):
        r = simulate(Step(1.0), 1.0, params=stage, model=PZS001,
                     controller=_etsmc(**RELAY, rule=rule, theta_w=1e-3), trigger="periodic",
                     dt=1e-4, actuator=act)
        out[rule] = assess(r, spec)
    assert "quiet" in out["paper"].missed and out["paper"].metrics["updates_per_s"] < 100
    assert out["weighted"].meets and out["weighted"].metrics["error_um"] < 0.0015
