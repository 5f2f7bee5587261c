"""Control laws (7), (8), (14), trigger (21) and the python-control controller blocks."""

import math
import warnings

import control as ct
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from piezo_control import (
    ETSMC,
    PZS001,
    DesignWarning,
    Step,
    etsmc_controller,
    piezo_plant,
    sampled_piezo_plant,
    smc_controller,
    smc_law,
    smc_loop,
    trigger_fired,
)
from piezo_control.controllers.smc import LawConstants

finite = st.floats(-10, 10, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(y=finite, v=finite, h=st.floats(-0.08, 0.08), xd=finite, xd1=finite, xd2=finite)
def test_law_makes_sdot_equal_minus_ks_sign_s(y, v, h, xd, xd1, xd2):
    """Theorem 1 / (12): with u from (8) the plant (4) gives ṡ = -Ks sign(s) exactly."""
    p, c = PZS001, ETSMC(c1=0.7, Ks=3.0)
    u, s = smc_law(y - xd, v - xd1, h, xd, xd1, xd2, LawConstants(p, c))
    ydd = (p.K * (p.P * u - h) - p.B * v - p.K * y) / p.M  # plant (1) with the held h
    sdot = c.c1 * (v - xd1) + (ydd - xd2)
    expected = -c.Ks * np.sign(c.c1 * (y - xd) + (v - xd1))
    assert sdot == pytest.approx(expected, abs=1e-6 * (1 + abs(p.K / p.M * y)))
    assert s == pytest.approx(c.c1 * (y - xd) + (v - xd1))


def test_law_matches_equation_8_term_by_term_and_arrays():
    p, c = PZS001, ETSMC()
    k = LawConstants(p, c)
    rng = np.random.default_rng(3)
    e1, e2, h, xd, xd1, xd2 = rng.normal(size=(6, 50))
    u, s = smc_law(e1, e2, h, xd, xd1, xd2, k)
    KM, BM = p.K / p.M, p.B / p.M
    f = np.array([e2, -KM * e1 - BM * e2])
    ctf = np.array([c.c1, 1.0]) @ f
    u_paper = -(1 / (p.K * p.P / p.M)) * (ctf + c.Ks * np.sign(s) - KM * h - xd2 - KM * xd
                                           - BM * xd1)
    np.testing.assert_allclose(u, u_paper, rtol=1e-12, atol=1e-12)
    # scalar path gives the same numbers, sign(0) = 0
    for i in range(5):
        us, _ = smc_law(float(e1[i]), float(e2[i]), float(h[i]), float(xd[i]), float(xd1[i]),
                        float(xd2[i]), k)
        assert us == pytest.approx(u[i], rel=1e-13)
    u0, s0 = smc_law(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, k)
    assert s0 == 0.0 and u0 == 0.0


def test_trigger_rule_21():
    c = ETSMC()
    k = LawConstants(PZS001, c)
    thr = c.sigma * c.mu / (c.L * math.hypot(c.c1, 1))
    assert not trigger_fired(0.0, 0.0, 0.0, 0.999 * thr, k)
    assert trigger_fired(0.0, 0.0, 0.0, 1.001 * thr, k)
    assert trigger_fired(0.0, 0.0, 0.6 * thr, 0.81 * thr, k)  # Euclidean norm 1.0068 thr
    assert not trigger_fired(0.1, 0.2, 0.1 + 0.6 * thr, 0.2 + 0.79 * thr, k)


def test_controller_parameter_validation():
    for field, bad in [("c1", 0.0), ("Ks", -1.0), ("mu", 0.0), ("L", -2.0), ("sigma", 1.0),
                       ("sigma", 0.0), ("c1", float("nan"))]:
        with pytest.raises(ValueError, match=f"ETSMC.{field}"):
            ETSMC(**{field: bad})
    with pytest.raises(TypeError, match="ETSMC.Ks"):
        ETSMC(Ks="8")
    with pytest.warns(DesignWarning, match=r"\(16\)"):
        ETSMC(Ks=0.05, mu=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ETSMC()  # the paper's design satisfies (16)


def test_block_signatures():
    smc = smc_controller()
    assert smc.input_labels == ["y", "ydot", "h", "xd", "xd_dot", "xd_ddot"]
    assert smc.output_labels == ["u", "s"] and smc.nstates == 0 and smc.dt == 0
    et = etsmc_controller(dt=1e-4)
    assert et.input_labels == ["y", "ydot", "xd", "xd_dot", "xd_ddot"]
    assert et.output_labels == ["u", "s", "event"] and et.dt == 1e-4
    assert "u" not in et.state_labels
    with pytest.raises(ValueError, match="`dt`"):
        etsmc_controller(dt=0)
    with pytest.raises(TypeError, match="`controller`"):
        etsmc_controller(controller=None, dt=1e-4)
    with pytest.raises(TypeError, match="`params`"):
        smc_controller(params=None)


def test_issue_interconnect_by_signal_names():
    dt = 1e-4
    with pytest.warns(UserWarning, match="Unused output"):
        loop = ct.interconnect([sampled_piezo_plant(dt=dt), etsmc_controller(dt=dt)],
                               inputs=["xd", "xd_dot", "xd_ddot"], outputs=["y", "u"])
    t = np.arange(200) * dt
    r = ct.input_output_response(loop, t, Step(1.0).as_inputs(t))
    assert r.outputs.shape == (2, 200)
    assert r.outputs[0, -1] > 0.0


def test_etsmc_block_output_function_is_pure():
    et = etsmc_controller(dt=1e-4)
    x = np.array([1.0, 3.0, 0.0, 0.0, 0.01])
    u_in = np.array([0.0, 0.5, 0.0, 0.0, 0.0])  # large velocity error -> event
    y1 = et._out(0.0, x, u_in)
    y2 = et._out(0.0, x, u_in)
    np.testing.assert_array_equal(y1, y2)
    assert y1[2] == 1.0
    x_next = et._rhs(0.0, x, u_in)
    assert x_next[1] == y1[0] and x_next[2] == 0.0 - 0.0 and x_next[3] == 0.5
    quiet = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
    assert et._out(0.0, x, quiet)[2] == 0.0 and et._out(0.0, x, quiet)[0] == 3.0


def test_continuous_smc_loop_reaching_phase():
    """SMC (8) through python-control with an amplifier lag: the reaching law of Theorem 1.

    With ``v' = (u - v)/tau`` the law gives ``ṡ = g1 (v - u) - Ks sign(s)``. Near ``h = 0`` on
    the loading branch ``h ≈ alpha P v``, and the law's ``(K/M) h`` term feeds ``h/P`` back into
    ``u``: ``u ≈ u_b + alpha v`` with ``u_b`` nearly constant during reaching, so ``v - u``
    decays with the time constant ``tau' = tau/(1 - alpha)``. Starting at rest on a 0.01 µm
    step (``s(0) = -0.005``): ``s(t) = -0.005 + Ks (t - tau' (1 - exp(-t/tau')))``. Only the
    reaching phase is simulated: once sliding, the ideal relay behind a lag switches ever
    faster (second-order sliding) and a continuous ODE solver stalls (DESIGN fact 9) — use
    the event-driven engine for sliding-phase studies.
    """
    c = ETSMC()
    tau = 1e-4
    loop = smc_loop(controller=c, actuator_tau=tau)
    t = np.linspace(0, 6e-4, 61)
    r = ct.input_output_response(loop, t, Step(0.01).as_inputs(t), solve_ivp_method="LSODA",
                                 solve_ivp_kwargs={"rtol": 1e-9, "atol": 1e-12})
    assert r.success
    s = r.outputs[4]
    tau_eff = tau / (1 - PZS001.alpha)
    expected = -0.005 + c.Ks * (t - tau_eff * (1 - np.exp(-t / tau_eff)))
    np.testing.assert_allclose(s, expected, atol=2e-5)


def test_smc_block_equals_law_in_closed_loop_algebra():
    """The continuous block's output is the law evaluated on its inputs."""
    smc = smc_controller()
    k = LawConstants()
    inp = np.array([0.3, -0.2, 0.01, 0.5, 0.1, -0.4])
    out = smc._out(0.0, np.zeros(0), inp)
    u, s = smc_law(0.3 - 0.5, -0.2 - 0.1, 0.01, 0.5, 0.1, -0.4, k)
    assert out[0] == pytest.approx(u) and out[1] == pytest.approx(s)
    plant = piezo_plant(actuator_tau=1e-4)
    assert plant.input_labels == ["u"]


def test_control_module_is_a_deprecated_alias_of_smc():
    import piezo_control.control as old
    import piezo_control.controllers.smc as smc

    with pytest.warns(DeprecationWarning, match="piezo_control.controllers.smc"):
        assert old.smc_law is smc.smc_law
    with pytest.raises(AttributeError):
        old.no_such_name  # noqa: B018
