"""The ETSMC law variants (piezo_control.controllers.laws): equations, blocks, engines."""

import math

import control as ct
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from piezo_control import ETSMC, PZS001, Actuator, Sine, Step, etsmc_controller, simulate
from piezo_control.controllers.laws import contraction_factor, hold_error_integral
from piezo_control.controllers.smc import ETSMCPolicy, etsmc_loop
from piezo_control.export.ccode import exportable
from piezo_control.model.hysteresis import jump_scalar

P = PZS001
A, B, G1 = P.K / P.M, P.B / P.M, P.K * P.P / P.M
AP, BETA, GAMMA = P.alpha * P.P, P.beta, P.gamma
VARIANTS = ("post_jump", "desired", "integral", "adaptive", "boundary", "super_twisting")


def _sgn(x):
    return float(np.sign(x))


def _states(rng, n=40):
    for _ in range(n):
        y, v, xd, xd1, xd2 = rng.normal(size=5) * (1.0, 20.0, 1.0, 5.0, 50.0)
        h, u_prev = rng.uniform(-0.8, 0.8) * P.hysteresis_bound, rng.uniform(-30, 30)
        yield y, v, xd, xd1, xd2, h, u_prev


def _state(pol, u_prev, h, extra=()):
    return (1.0, u_prev, 0.0, 0.0, h, *extra)


def _paper_u(e1, e2, h, xd, xd1, xd2, c1, ks_sw):
    """(8) written out: -(1/g1)(c1 x̃2 - a x̃1 - b x̃2 + Ks sign - a h - ẍd - a xd - b ẋd)."""
    return -(c1 * e2 - A * e1 - B * e2 + ks_sw - A * h - xd2 - A * xd - B * xd1) / G1


def test_post_jump_against_brute_force_root():
    c = ETSMC(law="post_jump")
    pol = ETSMCPolicy(P, c, Actuator(u_min=-20.0, u_max=25.0))
    rng = np.random.default_rng(3)
    for y, v, xd, xd1, xd2, h, u_prev in _states(rng, 200):
        e1, e2 = y - xd, v - xd1
        s = c.c1 * e1 + e2

        def fixed(u, e1=e1, e2=e2, h=h, u_prev=u_prev, s=s, xd=xd, xd1=xd1, xd2=xd2):
            hp = jump_scalar(h, u - u_prev, AP, BETA, GAMMA)
            return u - min(25.0, max(-20.0, _paper_u(e1, e2, hp, xd, xd1, xd2, c.c1,
                                                     c.Ks * _sgn(s))))

        ref = brentq(fixed, -1e3, 1e3, xtol=1e-15, rtol=1e-15, maxiter=500)
        u, s_out, new = pol.law_step(_state(pol, u_prev, h), y, v, xd, xd1, xd2)
        assert abs(u - ref) <= 1e-12 * max(1.0, abs(ref))
        assert s_out == pytest.approx(s, abs=1e-12)
        assert new[4] == jump_scalar(h, u - u_prev, AP, BETA, GAMMA)


def test_contraction_factor_is_alpha_for_pzs001_and_bounds_the_slope():
    rho = contraction_factor(AP, BETA, GAMMA, P.P, P.hysteresis_bound)
    assert rho == pytest.approx(P.alpha, rel=1e-12)
    rng = np.random.default_rng(0)
    for _ in range(200):   # finite differences of h⁺/P never exceed rho
        h = rng.uniform(-1, 1) * P.hysteresis_bound
        du, eps = rng.uniform(-20, 20), 1e-6
        slope = (jump_scalar(h, du + eps, AP, BETA, GAMMA)
                 - jump_scalar(h, du, AP, BETA, GAMMA)) / eps / P.P
        assert abs(slope) <= rho + 1e-6


def test_post_jump_refuses_a_model_without_contraction():
    with pytest.raises(ValueError, match="contraction"):
        ETSMCPolicy(P.replace(alpha=1.5), ETSMC(law="post_jump"))


def test_desired_law_term_by_term():
    c = ETSMC(law="desired")
    pol = ETSMCPolicy(P, c)
    rng = np.random.default_rng(4)
    for y, v, xd, xd1, xd2, h, u_prev in _states(rng):
        u_ff_prev, h_d = rng.uniform(-30, 30), rng.uniform(-0.5, 0.5) * P.hysteresis_bound
        e1, e2 = y - xd, v - xd1
        s = c.c1 * e1 + e2
        u_ff = (xd2 + A * xd + B * xd1 + A * h_d) / G1
        want = (xd2 + A * xd + B * xd1 + A * h_d - c.c1 * e2 - c.Ks * _sgn(s)) / G1
        u, s_out, new = pol.law_step(_state(pol, u_prev, h, (u_ff_prev, h_d)), y, v, xd,
                                     xd1, xd2)
        assert u == pytest.approx(want, rel=1e-12, abs=1e-12)
        assert new[5] == pytest.approx(u_ff, rel=1e-12, abs=1e-12)
        assert new[6] == pytest.approx(jump_scalar(h_d, u_ff - u_ff_prev, AP, BETA, GAMMA),
                                       rel=1e-12, abs=1e-15)
        assert new[4] == jump_scalar(h, u - u_prev, AP, BETA, GAMMA)


def test_integral_law_term_by_term():
    c = ETSMC(law="integral", ki=0.07)
    pol = ETSMCPolicy(P, c)
    rng = np.random.default_rng(5)
    for y, v, xd, xd1, xd2, h, u_prev in _states(rng):
        e_int = rng.normal()
        e1, e2 = y - xd, v - xd1
        s_i = c.c1 * e1 + e2 + 0.07 * e_int
        want = -(c.c1 * e2 - A * e1 - B * e2 + 0.07 * e1 + c.Ks * _sgn(s_i) - A * h - xd2
                 - A * xd - B * xd1) / G1
        u, s_out, new = pol.law_step(_state(pol, u_prev, h, (e_int, 0.0)), y, v, xd, xd1, xd2)
        assert u == pytest.approx(want, rel=1e-12, abs=1e-12)
        assert s_out == pytest.approx(s_i, abs=1e-12)
        assert new[5] == e_int and new[6] == e1


def test_adaptive_law_term_by_term():
    c = ETSMC(law="adaptive", ka=30.0, sigma_a=4.0, Ks_max=20.0)
    pol = ETSMCPolicy(P, c)
    rng = np.random.default_rng(6)
    for y, v, xd, xd1, xd2, h, u_prev in _states(rng):
        ks_prev, T = rng.uniform(8, 20), rng.uniform(0, 0.05)
        e1, e2 = y - xd, v - xd1
        s = c.c1 * e1 + e2
        # exact solution of dKs/dt = ka|s| - σa (Ks - Ks0) with |s| frozen, then clipped
        ks = 8.0 + (ks_prev - 8.0) * math.exp(-4.0 * T) + 30.0 * abs(s) * (
            1 - math.exp(-4.0 * T)) / 4.0
        ks = min(20.0, max(8.0, ks))
        want = _paper_u(e1, e2, h, xd, xd1, xd2, c.c1, ks * _sgn(s))
        u, _, new = pol.law_step(_state(pol, u_prev, h, (ks_prev, T)), y, v, xd, xd1, xd2)
        assert u == pytest.approx(want, rel=1e-12, abs=1e-12)
        assert new[5] == pytest.approx(ks, rel=1e-13) and new[6] == 0.0


def test_boundary_law_term_by_term():
    c = ETSMC(law="boundary", phi=0.3)
    pol = ETSMCPolicy(P, c)
    rng = np.random.default_rng(7)
    for y, v, xd, xd1, xd2, h, u_prev in _states(rng):
        e1, e2 = (y - xd) * 0.1, (v - xd1) * 0.01   # inside and outside the layer
        s = c.c1 * e1 + e2
        want = _paper_u(e1, e2, h, xd + 0.0, xd1, xd2, c.c1, c.Ks * min(1, max(-1, s / 0.3)))
        u, _, _ = pol.law_step(_state(pol, u_prev, h), xd + e1, xd1 + e2, xd, xd1, xd2)
        assert u == pytest.approx(want, rel=1e-12, abs=1e-12)
    assert ETSMCPolicy(P, ETSMC(law="boundary")).settings["phi"] == pytest.approx(0.01)


@pytest.mark.parametrize("law", VARIANTS)
def test_periodic_engine_equals_the_block(law):
    dt, T = 1e-4, 0.08
    ref = Sine(0.5, 20.0, offset=0.3)
    c = ETSMC(law=law)
    r = simulate(ref, T, controller=c, trigger="periodic", dt=dt)
    t = r.time
    blk = etsmc_controller(controller=c, dt=dt)
    assert blk.nstates == 5 + {"desired": 2, "integral": 2, "adaptive": 2,
                               "super_twisting": 3}.get(law, 0)
    xd, xd1, xd2 = ref.as_inputs(t)
    # the block, fed the engine's measured signals, commands the same voltages bit for bit
    rep = ct.input_output_response(blk, t, [r.output("y"), r.output("ydot"), xd, xd1, xd2])
    np.testing.assert_array_equal(rep.outputs[0], r.output("u"))
    if law != "integral":   # the response's s is (7); the integral block outputs s + ki∫x̃1
        np.testing.assert_array_equal(rep.outputs[1], r.output("s"))
    # and the closed python-control loop agrees with the engine
    loop = ct.input_output_response(etsmc_loop(P, c, dt=dt), t, ref.as_inputs(t))
    assert np.max(np.abs(loop.outputs[3] - r.output("u"))) <= 1e-8


@pytest.mark.parametrize("law", VARIANTS)
def test_continuous_is_the_limit_of_periodic(law):
    ref, T = Step(1.0), 0.02   # the reaching phase: no chattering yet
    grid = np.linspace(0, T, 51)
    c = ETSMC(law=law, ki=2.0)
    exact = simulate(ref, T, controller=c, timepts=grid)
    errs = [np.max(np.abs(simulate(ref, T, controller=c, trigger="periodic", dt=dt,
                                   timepts=grid).output("e") - exact.output("e")))
            for dt in (1e-5, 1e-6)]
    assert errs[1] < errs[0] / 5 and errs[1] < 1e-5


def test_hold_error_integral_against_quad():
    p = PZS001
    a, b = p.K / p.M, p.B / p.M
    from piezo_control.model._mechanics import mechanics

    flow = mechanics(p).flow_scalar
    ref = Sine(0.7, 30.0, phase=0.4)
    y0, v0, w, t0, tau = 0.3, -4.0, 0.9, 0.11, 0.0137

    def at(s):
        return flow(y0, v0, w, s)

    y1, v1 = at(tau)
    got = hold_error_integral(at, ref.evaluate, t0, tau, y0, v0, y1, v1, w, a, b)
    want = quad(lambda s: at(s)[0] - ref.evaluate(t0 + s)[0], 0, tau, epsabs=1e-15,
                epsrel=1e-13)[0]
    assert got == pytest.approx(want, abs=1e-14)
    # the quadrature path (varying force) gives the same
    assert hold_error_integral(at, ref.evaluate, t0, tau, y0, v0, y1, v1, None, a, b) == \
        pytest.approx(want, abs=1e-14)


def test_integral_state_is_exact_in_the_continuous_engine():
    c = ETSMC(law="integral", ki=1.0)
    r = simulate(Sine(0.5, 10.0), 0.2, controller=c, timepts=np.linspace(0, 0.2, 20001))
    # s_I = s + ki ∫x̃1: at the events the engine's s minus the plain s is ki ∫x̃1
    e = r.output("e")
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (e[1:] + e[:-1]) * np.diff(r.time))])
    ref = Sine(0.5, 10.0)
    xd, xd1 = np.array([ref.evaluate(t)[:2] for t in r.t_events]).T
    ki_int = r.s_events - (c.c1 * (r.y_events - xd) + (r.ydot_events - xd1))
    np.testing.assert_allclose(ki_int, np.interp(r.t_events, r.time, integral), atol=1e-9)
    assert np.max(np.abs(ki_int)) > 1e-4


def test_block_params_override_equals_a_block_built_with_it():
    dt, t = 1e-4, np.arange(300) * 1e-4
    U = Step(1.0).as_inputs(t)
    for law, change in (("integral", {"ki": 0.3}), ("adaptive", {"ka": 9.0, "Ks_max": 30.0}),
                        ("boundary", {"phi": 0.02}),
                        ("super_twisting", {"k1": 9.0, "k2": 20.0})):
        base = etsmc_loop(P, ETSMC(law=law), dt=dt)
        built = etsmc_loop(P, ETSMC(law=law, **change), dt=dt)
        r1 = ct.input_output_response(base, t, U, params=change)
        r2 = ct.input_output_response(built, t, U)
        np.testing.assert_array_equal(r1.outputs, r2.outputs)
        assert set(change) <= set(etsmc_controller(controller=ETSMC(law=law), dt=dt).params)


def test_paper_block_is_unchanged_and_variants_refused_by_export():
    blk = etsmc_controller(dt=1e-4)
    assert blk.state_labels == ["started", "u_held", "e1_event", "e2_event", "h_model"]
    assert len(blk.params) == 14
    assert exportable(ETSMC()) == "etsmc"
    with pytest.raises(ValueError, match="law"):
        exportable(ETSMC(law="integral"))


@pytest.mark.parametrize("bad", [{"ki": -1.0}, {"phi": 0.0}, {"ka": -2.0},
                                 {"Ks_min": 9.0}, {"Ks_max": 7.0}, {"sigma_a": math.nan},
                                 {"k1": -1.0}, {"k2": 0.0},
                                 {"law": "pid"}])
def test_bad_law_settings_raise(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        ETSMC(**bad)


def test_sampled_variant_without_dt_is_refused():
    pol = ETSMCPolicy(P, ETSMC(law="integral"))
    st = pol.initial_state()
    _, _, _, st = pol.step(st, 0.0, 0.0, 1.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="sampling period"):
        pol.step(st, 0.0, 0.0, 1.0, 0.0, 0.0)
