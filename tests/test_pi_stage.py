"""The hysteresis seam and a closed loop on a Prandtl–Ishlinskii stage.

References written here: a play-operator loop of plain ``if``s (not ``play_step``) and the
mechanics (with the creep lags as ODE states) integrated by a tight ``solve_ivp`` over each
sample with the PI output held; the controller is the toolbox's own policy, driven by the
reference stage. The Bouc-Wen element through the seam is held bit for bit against the
existing :class:`~piezo_control.engine.stage.Stage`.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from piezo_control import (
    ETSMC,
    PZS001,
    Actuator,
    BoucWenElement,
    Design,
    HysteresisStage,
    PIElement,
    PrandtlIshlinskii,
    Sine,
    Step,
    export_c,
    simulate,
)
from piezo_control.controllers.smc import ETSMCPolicy
from piezo_control.engine.element_stage import ElementStage
from piezo_control.engine.stage import Stage
from piezo_control.model.hysteresis import slope_bound

DT = 1e-4
#: A PI stage close to the PZS001's loop (a fit of its Bouc-Wen loop at ±60 V, rounded),
#: so that the ETSMC on the PZS001 model tracks on it.
PI = PrandtlIshlinskii([0.0, 12.0, 24.0, 36.0], [0.0129, 0.0036, 0.0013, 0.0005])
PI_CREEP = PrandtlIshlinskii(PI.thresholds, PI.weights, [0.02, 0.3], [0.0006, 0.0004],
                             0.01)
REF = Sine(0.6, 2 * math.pi * 20.0)


#: A surface fast enough for the 20 Hz sine, a trigger that holds about half the samples.
CONTROLLER = ETSMC(c1=300.0, Ks=8.0, mu=7.0, sigma=0.9, L=1.0)


def _design():
    return Design(model=PZS001, controller=CONTROLLER, trigger="periodic", dt=DT)


def reference_loop(pi, mech, ref, t, design):
    """The loop on ``pi`` with plain plays and ``solve_ivp`` of the mechanics and creep."""
    policy = ETSMCPolicy(design.model, design.controller, design.actuator).sampled(DT)
    state = policy.initial_state(0.0, 0.0)
    r, w = list(pi.thresholds), list(pi.weights)
    taus, gains = list(pi.creep_tau), list(pi.creep_gain)
    z = [0.0] * len(r)                  # virgin plays at 0 V
    x = [0.0] * len(taus)               # creep settled at 0 V
    y = yd = 0.0
    xd, xd1, xd2, _ = (a.tolist() for a in ref.derivatives(t))
    M, B, K = mech.M, mech.B, mech.K
    out = {"y": [], "ydot": [], "u": [], "event": [], "h": [], "sol": []}
    for k in range(t.size):
        u, _, event, state = policy.step(state, y, yd, xd[k], xd1[k], xd2[k])
        for i, ri in enumerate(r):      # each play after the monotone jump to u
            if u - ri > z[i]:
                z[i] = u - ri
            elif u + ri < z[i]:
                z[i] = u + ri
        c = sum(wi * zi for wi, zi in zip(w, z, strict=True)) + pi.offset
        ys = c + sum(g * xj for g, xj in zip(gains, x, strict=True))
        out["h"].append((sum(w) + sum(gains)) * u - ys)
        out["y"].append(y)
        out["ydot"].append(yd)
        out["u"].append(u)
        out["event"].append(event)

        def rhs(_, s, c=c, u=u):
            f = c + sum(g * s[2 + j] for j, g in enumerate(gains))
            return [s[1], (K * f - B * s[1] - K * s[0]) / M,
                    *((u - s[2 + j]) / tau for j, tau in enumerate(taus))]

        sol = solve_ivp(rhs, (0.0, DT), [y, yd, *x], method="DOP853", rtol=1e-12,
                        atol=1e-15, dense_output=True)
        out["sol"].append(sol.sol)
        y, yd, *x = sol.y[:, -1].tolist()
    return out


@pytest.mark.parametrize("pi", [PI, PI_CREEP], ids=["plays", "plays+creep"])
def test_closed_loop_matches_independent_reference(pi):
    T = 0.05
    design = _design()
    stage = HysteresisStage(pi, PZS001.M, PZS001.B, PZS001.K)
    r = simulate(design, REF, T, stage=stage)
    assert r.success, r.message
    ref = reference_loop(pi, stage, REF, r.time, design)
    du = np.diff(ref["u"])
    assert np.ptp(ref["u"]) > 100.0 and du.max() > 1.0 and du.min() < -1.0  # both ways
    assert np.abs(r.output("e")).max() < 0.3
    np.testing.assert_allclose(r.output("y"), ref["y"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.output("ydot"), ref["ydot"], rtol=0, atol=1e-10)
    np.testing.assert_allclose(r.output("h"), ref["h"], rtol=0, atol=1e-12)
    ev = np.flatnonzero(ref["event"])
    np.testing.assert_array_equal(r.t_events, r.time[ev])
    np.testing.assert_allclose(r.u_events, np.asarray(ref["u"])[ev], rtol=0, atol=1e-9)
    assert 100 < r.n_events < 0.7 * r.time.size   # the trigger holds some samples


@pytest.mark.parametrize("pi", [PI, PI_CREEP], ids=["plays", "plays+creep"])
def test_outputs_between_samples(pi):
    """Output times off the sample grid: the closed-form flow or the creep's exact hold."""
    T = 0.01
    design = _design()
    stage = HysteresisStage(pi, PZS001.M, PZS001.B, PZS001.K)
    grid = np.linspace(0.0, T - DT, 173)
    r = simulate(design, REF, T, stage=stage, timepts=grid)
    samples = simulate(design, REF, T, stage=stage)
    ref = reference_loop(pi, stage, REF, samples.time, design)
    k = np.minimum((grid / DT + 1e-9).astype(int), samples.time.size - 1)
    y_ref = [ref["sol"][i](g - samples.time[i])[0] for i, g in zip(k, grid, strict=True)]
    np.testing.assert_allclose(r.output("y"), y_ref, rtol=0, atol=1e-9)


def test_bouc_wen_through_the_seam_is_bit_for_bit():
    """A Bouc-Wen element behind the seam: the numbers of the existing Stage, every bit."""
    design = _design()
    stage = PZS001.replace(P=PZS001.P * 0.98, alpha=0.6)         # stage != model
    seam = HysteresisStage(BoucWenElement(stage), stage.M, stage.B, stage.K)
    for ref in (REF, Step(1.0)):
        a = simulate(design, ref, 0.05, stage=stage, engine="python")
        b = simulate(design, ref, 0.05, stage=seam)
        assert a.success and b.success
        np.testing.assert_array_equal(a.outputs, b.outputs)
        np.testing.assert_array_equal(a.t_events, b.t_events)
        np.testing.assert_array_equal(a.h_plus_events, b.h_plus_events)
    # the two steps on a voltage sequence with reversals, directly
    rng = np.random.default_rng(7)
    volts = np.cumsum(rng.normal(0.0, 8.0, 400)).tolist()
    s1, s2 = Stage(stage).zoh(DT), ElementStage(seam).zoh(DT)
    x1 = x2 = (0.0, 0.0, 0.0, 0.0)
    for u in volts:
        o1, o2 = s1(*x1, u, 0.0), s2(*x2, u, 0.0)
        assert o1 == o2
        x1, x2 = o1[:4], o2[:4]


def test_bouc_wen_element_contract():
    el = BoucWenElement(PZS001)
    assert el.slope_bound() == slope_bound(PZS001)
    # dh/du = αP − β d h − γ|h| sampled densely over |h| <= z0, both directions
    z0 = PZS001.alpha * PZS001.P / (PZS001.beta + PZS001.gamma)
    h = np.linspace(-z0, z0, 20001)
    k = np.concatenate([PZS001.alpha * PZS001.P - PZS001.beta * d * h - PZS001.gamma * abs(h)
                        for d in (-1.0, 1.0)])
    lo, hi = el.slope_range()
    assert lo == pytest.approx(PZS001.P - k.max(), abs=1e-15)
    assert hi == pytest.approx(PZS001.P - k.min(), abs=1e-15)
    assert el.parameters() == {"P": 0.0184, "alpha": 0.5724, "beta": 0.0087,
                               "gamma": 0.1137}
    assert el.initial_state(3.0) == 0.0 and el.hysteresis(0.25, 1.0) == 0.25


def test_pi_element_contract():
    el = PIElement(PI_CREEP)
    st = el.initial_state(0.0)
    rng = np.random.default_rng(3)
    v_prev, z = 0.0, [0.0] * PI.n_operators
    for v in rng.uniform(-60, 60, 200).tolist():
        st = el.move(st, v_prev, v)
        z = [min(max(zi, v - ri), v + ri) for zi, ri in zip(z, PI.thresholds, strict=True)]
        creep = float(np.dot(PI_CREEP.creep_gain, st.creep))
        assert el.displacement(st, v) == pytest.approx(
            float(np.dot(PI.weights, z)) + creep + 0.01, abs=1e-15)
        # h = P v − y_s is bounded by sum w r (+ the offset) with the creep settled
        settled = el.hold(st, v, 1e3)
        assert abs(el.hysteresis(settled, v)) <= sum(
            w * r for w, r in zip(PI.weights, PI.thresholds, strict=True)) + 0.01 + 1e-12
        v_prev = v
    assert el.gain == pytest.approx(0.0183 + 0.001, abs=1e-16)
    assert el.slope_range() == pytest.approx((0.0129, 0.0183), abs=1e-16)
    assert el.slope_bound() == pytest.approx(0.0193 - 0.0129, abs=1e-16)
    assert el.bounds()["w_0"] == (0.0, math.inf) and set(el.parameters()) == {
        "w_0", "w_1", "w_2", "w_3", "g_0", "g_1", "offset"}


# -- refusals ----------------------------------------------------------------------------
def _pi_stage():
    return HysteresisStage.from_params(PI, PZS001)


def test_engine_auto_falls_back_and_compiled_refuses():
    design = _design()
    r = simulate(design, REF, 0.01, stage=_pi_stage(), engine="auto")
    p = simulate(design, REF, 0.01, stage=_pi_stage(), engine="python")
    np.testing.assert_array_equal(r.outputs, p.outputs)
    with pytest.raises(ValueError, match="engine='compiled' does not run this loop.*"
                                         "Bouc-Wen stage only"):
        simulate(design, REF, 0.01, stage=_pi_stage(), engine="compiled")


@pytest.mark.parametrize("change, match", [
    ({"trigger": "continuous", "dt": None}, "trigger='periodic' only"),
    ({"actuator": Actuator(tau=1e-4)}, r"Actuator.tau=0.0001"),
    ({"actuator": Actuator(slew_rate=3e4)}, r"Actuator.slew_rate=30000.0"),
    ({"disturbance": Step(0.1)}, "without a `disturbance`"),
])
def test_refused_loops(change, match):
    design = _design().replace(**change)
    with pytest.raises(ValueError, match=match):
        simulate(design, REF, 0.01, stage=_pi_stage())


def test_voltage_limits_are_allowed():
    design = _design().replace(actuator=Actuator(u_min=-5.0, u_max=5.0))
    r = simulate(design, REF, 0.02, stage=_pi_stage())
    assert r.success and r.output("u").max() == 5.0 and r.output("u").min() == -5.0


def test_refused_arguments(tmp_path):
    with pytest.raises(ValueError, match=r"initial_state\['h'\]"):
        simulate(_design(), REF, 0.01, stage=_pi_stage(), initial_state={"h": 0.1})
    with pytest.raises(TypeError, match="give `model=`"):
        simulate(REF, 0.01, stage=_pi_stage(), trigger="periodic", dt=DT)
    with pytest.raises(TypeError, match="`stage` must be a BoucWenParams, got a "
                                        "HysteresisStage"):
        export_c(_design(), directory=tmp_path, stage=_pi_stage())
    with pytest.raises(TypeError, match="HysteresisStage"):
        Design(model=_pi_stage())
    with pytest.raises(ValueError, match="`M` must be > 0, got -1.0"):
        HysteresisStage(PI, -1.0, 0.2, 58.0)
    with pytest.raises(ValueError, match="`B` must be >= 0"):
        HysteresisStage(PI, 0.006, -0.2, 58.0)
    with pytest.raises(TypeError, match="`element` must be a hysteresis element.*str"):
        HysteresisStage("pi", 0.006, 0.2, 58.0)
    with pytest.raises(TypeError, match="`params` must be a BoucWenParams"):
        HysteresisStage.from_params(PI, {"M": 1})


def test_earlier_form_with_a_model():
    a = simulate(REF, 0.01, stage=_pi_stage(), model=PZS001, controller=CONTROLLER,
                 trigger="periodic", dt=DT)
    b = simulate(_design(), REF, 0.01, stage=_pi_stage())
    np.testing.assert_array_equal(a.outputs, b.outputs)
