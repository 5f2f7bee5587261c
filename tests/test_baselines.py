"""Tests of piezo_control.controllers.baselines, the sampled engine for any policy, and compare."""

import math

import control as ct
import numpy as np
import pytest

from piezo_control import bouc_wen_jump, simulate
from piezo_control.controllers.baselines import (
    BoundaryLayerSMC,
    PeriodicSMC,
    PIDInverse,
    baseline_loop,
    boundary_layer_smc_controller,
    invert_hysteresis,
    periodic_smc_controller,
    pid_inverse_controller,
)
from piezo_control.controllers.smc import LawConstants, smc_law
from piezo_control.model.params import ETSMC, PZS001
from piezo_control.model.reference import Sine, Step
from piezo_control.studies.comparison import compare

DT = 1e-4


def run_sampled(policy, ref, T, *, dt):
    return simulate(ref, T, controller=policy, trigger="periodic", dt=dt)


@pytest.mark.parametrize("make", [
    lambda: (PeriodicSMC(), periodic_smc_controller(dt=DT)),
    lambda: (BoundaryLayerSMC(), boundary_layer_smc_controller(dt=DT)),
    lambda: (PIDInverse(dt=DT), pid_inverse_controller(dt=DT)),
])
def test_fast_loop_equals_python_control_interconnect(make):
    policy, block = make()
    loop = baseline_loop(block)
    t = np.arange(150) * DT
    ref = Sine(1.0, 20.0)
    r = ct.input_output_response(loop, t, ref.as_inputs(t))
    f = run_sampled(policy, ref, t[-1], dt=DT)
    assert np.array_equal(r.outputs[0], f.output("y"))
    assert np.array_equal(r.outputs[3], f.output("u"))
    assert np.array_equal(r.outputs[2], f.h_events)          # the block's h is h(t_k⁻)
    assert np.array_equal(r.outputs[4], f.output(policy.aux_label))


def test_fast_loop_matches_independent_sampled_plant(bw_ref):
    # open loop: the policy applies a given voltage sequence
    useq = np.concatenate([np.linspace(0, 60, 40), np.linspace(60, -20, 40)])

    class Seq:
        name, key, aux_label = "sequence", "seq", "k"

        def initial_state(self, u0=0.0, h0=0.0):
            return (0,)

        def step(self, state, y, ydot, xd, xd1, xd2):
            return float(useq[state[0]]), 0.0, True, (state[0] + 1,)

    r = run_sampled(Seq(), Step(0.0), (useq.size - 1) * 1e-3, dt=1e-3)
    expected = bw_ref.sampled(PZS001, 1e-3, useq)
    assert np.allclose(r.output("y"), expected[0], rtol=1e-9, atol=1e-12)
    assert np.allclose(r.h_events, expected[2], rtol=1e-9, atol=1e-12)   # h(t_k⁻)


def test_periodic_smc_is_the_one_law():
    k = LawConstants(PZS001, ETSMC())
    u, aux, event, _ = PeriodicSMC().step((0.0, 0.01), 0.3, 0.1, 1.0, 0.2, -0.1)
    assert event
    assert (u, aux) == smc_law(-0.7, -0.1, 0.01, 1.0, 0.2, -0.1, k)


def test_boundary_layer_law_closed_form():
    p, c = PZS001, ETSMC()
    pol = BoundaryLayerSMC(p, c, phi=0.05)
    a, b, g1 = p.K / p.M, p.B / p.M, p.g1
    for e1, e2 in ((0.01, 0.0), (-1.0, 0.0), (0.0, 0.02)):
        s = 0.5 * e1 + e2
        sat = max(-1.0, min(1.0, s / 0.05))
        cf = 0.5 * e2 - a * e1 - b * e2
        expected = -(cf + 8.0 * sat - a * 0.0 - a * 1.0) / g1
        u, s_out, _, _ = pol.step((0.0, 0.0), e1 + 1.0, e2, 1.0, 0.0, 0.0)
        assert u == pytest.approx(expected) and s_out == pytest.approx(s)
    # default phi = mu / L
    assert BoundaryLayerSMC().phi == pytest.approx(0.01)


@pytest.mark.parametrize("w,h,u_prev", [(0.5, 0.0, 0.0), (-0.3, 0.05, 10.0), (1.2, -0.08, 200.0),
                                        (0.0, 0.0, 0.0), (0.001, 0.07, 0.5)])
def test_inverse_hysteresis_is_exact(w, h, u_prev):
    u = invert_hysteresis(w, h, u_prev, PZS001)
    hn = bouc_wen_jump(h, u_prev, u, PZS001)
    assert PZS001.P * u - hn == pytest.approx(w, abs=1e-12)


def test_inverse_rejects_non_invertible_model():
    p = PZS001.replace(alpha=1.5)   # k_max = 1.5 P > P: not monotone
    with pytest.raises(ValueError, match="inverted"):
        invert_hysteresis(0.1, 0.0, 0.0, p)


def test_pid_inverse_tracks_in_closed_loop():
    r = run_sampled(PIDInverse(dt=DT), Sine(1.0, 5.0), 0.6, dt=DT)
    e = r.output("e")
    assert r.success
    assert np.max(np.abs(e[r.time > 0.3])) < 1e-3   # poles at -100 rad/s: settled
    # the model feedforward and the exact inverse give w = P u - h(after the jump)
    u, h_after, w = r.output("u"), r.output("h"), r.output("w")
    assert np.allclose(PZS001.P * u - h_after, w, atol=1e-11)


def test_smc_baselines_reach_the_surface_in_closed_loop():
    for pol in (PeriodicSMC(), BoundaryLayerSMC()):
        r = run_sampled(pol, Step(1.0), 0.3, dt=DT)
        s = r.output("s")
        # reaching takes |s(0)|/Ks = 0.0625 s; afterwards |s| stays small
        assert np.max(np.abs(s[r.time > 0.1])) < 0.01, pol.name
    # the boundary layer removes the chattering of u
    tv = {pol.name: np.sum(np.abs(np.diff(run_sampled(pol, Step(1.0), 0.3, dt=DT).output("u"))))
          for pol in (PeriodicSMC(), BoundaryLayerSMC())}
    assert tv["boundary-layer SMC"] < 0.2 * tv["periodic SMC"]


def test_compare_reports_every_controller():
    cmp = compare(Sine(1.0, 1.0), 0.3, dt=DT)
    assert list(cmp.rows) == ["ETSMC (exact trigger)", "ETSMC (checked every 0.0001 s)",
                              "periodic SMC", "boundary-layer SMC", "PID + inverse"]
    for name, row in cmp.rows.items():
        assert set(row) == {"key", "rmse", "max_error", "settling_time", "updates",
                            "total_variation_u", "max_abs_u", "success", "bias",
                            "bias_stderr", "limit_cycle_e", "limit_cycle_s", "updates_per_s",
                            "switching_per_s", "updates_per_s_settled", "du_per_s_settled"}
        resp = cmp.responses[name]
        e = resp.output("e")
        assert row["rmse"] == pytest.approx(math.sqrt(np.mean(e ** 2)))
        assert row["max_error"] == pytest.approx(np.max(np.abs(e)))
    et = cmp.responses["ETSMC (exact trigger)"]
    assert cmp.rows["ETSMC (exact trigger)"]["updates"] == et.n_events
    u_ev = np.concatenate([[0.0], et.u_events])
    assert cmp.rows["ETSMC (exact trigger)"]["total_variation_u"] == \
        pytest.approx(np.sum(np.abs(np.diff(u_ev))))
    assert cmp.rows["periodic SMC"]["updates"] == 3001
    # the event trigger saves updates over the time-triggered SMC
    assert cmp.rows["ETSMC (exact trigger)"]["updates"] < cmp.rows["periodic SMC"]["updates"]
    text = str(cmp)
    assert "PID + inverse" in text and "RMSE" in text
    d = cmp.as_dict()
    assert set(d["controllers"]) == {"etsmc", "etsmc_sampled", "periodic_smc",
                                     "boundary_layer_smc", "pid_inverse"}
    assert {v["label"] for v in d["controllers"].values()} == set(cmp.rows)


def test_compare_argument_errors():
    with pytest.raises(ValueError, match="unknown controller"):
        compare(Step(1.0), 0.1, include=["nope"])
    with pytest.raises(TypeError, match="Reference"):
        compare(1.0, 0.1)
