"""Tests of piezo_control.analysis.describing.

The Bouc-Wen describing function is checked against an independent Fourier analysis of
steady loops obtained by integrating the rate form (2) with solve_ivp (no jump map), against
python-control's generic ``ct.describing_function`` on the same object, and against its
closed-form limits. The chattering prediction is compared with an exact switching
simulation and with python-control's describing_function_response.
"""

import math

import control as ct
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from piezo_control.analysis.describing import (
    BoucWenNonlinearity,
    RelayNonlinearity,
    chattering_prediction,
    simulate_chattering,
    smc_switching_tf,
)
from piezo_control.model.params import ETSMC, PZS001

T1 = dict(M=0.0059, B=0.2336, K=58.8796, P=0.0184, alpha=0.5724, beta=0.0087, gamma=0.1137)


def _fourier_df(A, p=T1, n=4001):
    """N(A) of the steady loop of h' = aP u' - b|u'|h - g u'|h|, u = A sin t (solve_ivp).

    The steady loop is the fixed point of the one-cycle map started at u = -A (t = -pi/2),
    found with brentq; each cycle is integrated with DOP853 (no jump map is used).
    """
    ap, b, g = p["alpha"] * p["P"], p["beta"], p["gamma"]

    def rhs(t, x):
        ud = A * math.cos(t)
        return [ap * ud - b * abs(ud) * x[0] - g * ud * abs(x[0])]

    def cycle(h0, dense=False):
        return solve_ivp(rhs, (-np.pi / 2, 1.5 * np.pi), [h0], method="DOP853", rtol=1e-12,
                         atol=1e-16, dense_output=dense)

    z0 = ap / (b + g)
    h_low = brentq(lambda h0: cycle(h0).y[0, -1] - h0, -z0, z0, xtol=1e-16)
    sol = cycle(h_low, dense=True)
    th = np.linspace(-np.pi / 2, 1.5 * np.pi, n)
    y = p["P"] * A * np.sin(th) - sol.sol(th)[0]
    b1 = np.trapezoid(y * np.sin(th), th) / np.pi
    a1 = np.trapezoid(y * np.cos(th), th) / np.pi
    return complex(b1, a1) / A


@pytest.mark.parametrize("A", [2.0, 10.0, 40.0, 150.0])
def test_df_matches_independent_fourier_analysis(A):
    N = BoucWenNonlinearity(PZS001).describing_function(A)
    ref = _fourier_df(A)
    assert abs(N - ref) <= 1e-8 * abs(ref)


def test_df_limits_and_sign_convention():
    F = BoucWenNonlinearity(PZS001)
    P, a = T1["P"], T1["alpha"]
    assert F.describing_function(0.0) == pytest.approx(P * (1 - a))
    assert F.describing_function(1e-3).real == pytest.approx(P * (1 - a), rel=1e-4)
    assert F.describing_function(1e5).real == pytest.approx(P, rel=1e-3)
    # hysteresis: output lags input -> a1 < 0 -> Im N < 0 (python-control: N = (b1 + j a1)/A)
    for A in (5.0, 50.0, 500.0):
        assert F.describing_function(A).imag < 0
    # the imaginary part is -(area of the loop)/(pi A^2): check with the steady cycle
    A = 30.0
    th, u, y = F.steady_cycle(A, 4096)
    area = -np.sum(y * np.gradient(u, th)) * (th[1] - th[0])   # -∮ y du (ccw loop > 0)
    assert F.describing_function(A, 4096).imag == pytest.approx(-area / (np.pi * A * A),
                                                                  rel=1e-3)


@pytest.mark.parametrize("A", [3.0, 25.0, 120.0])
def test_df_matches_python_control_generic_path(A):
    F = BoucWenNonlinearity(PZS001)
    own = F.describing_function(A, num_points=100)     # leaves F on the steady loop
    generic = ct.describing_function(F, A, num_points=100, try_method=False)
    assert abs(generic - own) <= 1e-9 * abs(own)
    # and the method path of ct.describing_function uses the object's own method
    assert ct.describing_function(F, [A])[0] == pytest.approx(F.describing_function(A))


def test_generic_path_from_virgin_state_is_transient():
    # why the steady loop is computed: one warm-up cycle is not the steady loop at small A
    F = BoucWenNonlinearity(PZS001)
    F.reset()
    generic = ct.describing_function(F, 3.0, num_points=100, try_method=False)
    own = F.describing_function(3.0, num_points=100)
    assert abs(generic - own) > 1e-6 * abs(own)


def test_df_usable_with_describing_function_response():
    # a stable linear loop around the actuator: no limit cycle expected (N is nearly real)
    H = ct.tf([50.0], [1.0, 2.0, 1.0])
    F = BoucWenNonlinearity(PZS001)
    resp = ct.describing_function_response(H, F, np.linspace(1, 100, 20),
                                           omega=np.logspace(-1, 2, 200))
    assert len(resp.intersections) == 0
    assert np.allclose(resp.N_vals, -1 / ct.describing_function(F, np.linspace(1, 100, 20)))


def test_call_is_stateful_and_exact():
    from piezo_control import bouc_wen_jump

    F = BoucWenNonlinearity(PZS001)
    y1 = F(50.0)
    h1 = bouc_wen_jump(0.0, 0.0, 50.0, PZS001)
    assert y1 == pytest.approx(T1["P"] * 50.0 - h1)
    y2 = F(0.0)
    assert y2 == pytest.approx(-bouc_wen_jump(h1, 50.0, 0.0, PZS001))
    with pytest.raises(ValueError):
        F.describing_function(-1.0)


def test_relay_df():
    R = RelayNonlinearity(8.0)
    assert R.describing_function(2.0) == pytest.approx(16.0 / (np.pi * 2.0) * 2)
    assert ct.describing_function(R, 0.5, try_method=False, num_points=4000) == \
        pytest.approx(4 * 8.0 / (np.pi * 0.5), rel=1e-3)


def test_switching_tf_limits():
    # tau -> 0 gives the ideal sliding loop H = 1/s (s' = -w)
    H = smc_switching_tf(PZS001, ETSMC(), actuator_tau=1e-9)
    w = np.array([10.0, 100.0, 1000.0])
    assert np.allclose(H(1j * w), 1 / (1j * w), rtol=1e-4)


def test_no_limit_cycle_without_delay():
    pr = chattering_prediction(delay=0.0)
    assert not pr.exists and math.isnan(pr.amplitude)
    H = smc_switching_tf()
    ph = np.angle(H(1j * np.logspace(0, 7, 500)))
    assert np.all(ph > -np.pi)   # relative degree 2: the phase never reaches -180°


@pytest.mark.parametrize("delay", [5e-5, 1e-4])
def test_chattering_prediction_vs_simulation(delay):
    pr = chattering_prediction(PZS001, ETSMC(), actuator_tau=1e-4, delay=delay)
    H = smc_switching_tf(PZS001, ETSMC(), actuator_tau=1e-4)
    # harmonic balance: arg H(jw) - w delay = -pi and A = 4 Ks |H| / pi
    assert np.angle(H(1j * pr.omega)) - pr.omega * delay == pytest.approx(-np.pi, abs=1e-9)
    assert pr.amplitude == pytest.approx(4 * 8.0 * abs(H(1j * pr.omega)) / np.pi)
    # python-control's describing_function_response finds the same point
    assert pr.omega_python_control == pytest.approx(pr.omega, rel=1e-3)
    assert pr.amplitude_python_control == pytest.approx(pr.amplitude, rel=1e-3)
    sim = simulate_chattering(PZS001, ETSMC(), actuator_tau=1e-4, delay=delay, T=0.012)
    assert sim.success
    # measured (DF is a first-harmonic approximation): within 15 % here
    assert sim.omega == pytest.approx(pr.omega, rel=0.15)
    assert sim.first_harmonic == pytest.approx(pr.amplitude, rel=0.15)
    assert sim.amplitude == pytest.approx(pr.amplitude, rel=0.15)


# ----------------------------------------------------------------------------
# the describing module's paths agree with the single implementations of the equations
# ----------------------------------------------------------------------------
def test_chattering_simulation_agrees_with_the_plant_block_driven_by_smc_law():
    # an independent path: python-control's piezo_plant block (1)-(2) with the amplifier
    # lag, driven by smc_law (8) with the relay sign held between the switch instants the
    # simulation reports; s from sliding_variable (7)
    from piezo_control import piezo_plant, sliding_variable, smc_law
    from piezo_control.controllers.smc import LawConstants

    tau, delay, T = 1e-4, 5e-5, 3e-3
    sim = simulate_chattering(PZS001, ETSMC(), actuator_tau=tau, delay=delay, T=T)
    assert sim.success and sim.switch_times.size > 6
    plant = piezo_plant(PZS001, actuator_tau=tau)
    k = LawConstants(PZS001, ETSMC())

    def rhs(t, x, relay):
        y, v, h, _ = x
        u, _ = smc_law(y, v, h, 0.0, 0.0, 0.0, k, switch=lambda _s: relay)
        return plant.dynamics(t, x, [u])

    edges = np.concatenate([[0.0], sim.switch_times, [T]])
    x, relay, s_ind = np.array([0.0, 1e-3, 0.0, 0.0]), 1.0, np.empty_like(sim.t)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sol = solve_ivp(rhs, (a, b), x, method="DOP853", args=(relay,), rtol=1e-12,
                        atol=1e-15, dense_output=True, max_step=tau / 4)
        m = (sim.t >= a) & (sim.t <= b)
        y = sol.sol(sim.t[m])
        s_ind[m] = sliding_variable(y[0], y[1], 0.5)
        x, relay = sol.y[:, -1], -relay
    scale = np.max(np.abs(sim.s))
    assert np.max(np.abs(s_ind - sim.s)) <= 1e-7 * scale
    # and each switch comes `delay` after a zero of s of the independent path
    for ts in sim.switch_times:
        i = np.searchsorted(sim.t, ts - delay)
        assert np.sign(s_ind[i - 2]) != np.sign(s_ind[min(i + 1, s_ind.size - 1)])


@pytest.mark.parametrize("A", [4.0, 60.0])
def test_steady_cycle_agrees_with_bouc_wen_path(A):
    from piezo_control import bouc_wen_path

    F = BoucWenNonlinearity(PZS001)
    th, u, y = F.steady_cycle(A, 512)
    h_low = F.steady_turning_point(A)
    # bouc_wen_path from the turning point u = -A (theta = 3 pi/2), through one full cycle
    k0 = 384                                   # theta_k0 = 3 pi / 2
    order = np.r_[np.arange(k0, 512), np.arange(0, k0 + 1)]
    h = bouc_wen_path(u[order], h_low, PZS001)
    assert h[-1] == pytest.approx(h_low, abs=1e-14)            # the loop closes
    assert np.allclose(T1["P"] * u[order[:-1]] - h[:-1], y[order[:-1]], rtol=0, atol=1e-13)


# ----------------------------------------------------------------------------
# bad input: a clear error naming the argument
# ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "call, exc, match",
    [
        (lambda: chattering_prediction(kh=float("nan")), ValueError, "kh"),
        (lambda: chattering_prediction(delay=-1e-5), ValueError, "delay"),
        (lambda: chattering_prediction(delay=1e-4, pade_order=0), ValueError, "pade_order"),
        (lambda: smc_switching_tf(kh="0.01"), TypeError, "kh"),
        (lambda: RelayNonlinearity(1.0).describing_function(float("nan")), ValueError, "`A`"),
        (lambda: RelayNonlinearity(1.0).describing_function(-1.0), ValueError, "`A`"),
        (lambda: BoucWenNonlinearity().describing_function("1"), TypeError, "`A`"),
        (lambda: BoucWenNonlinearity().describing_function(1.0, 4), ValueError, "num_points"),
        (lambda: BoucWenNonlinearity().steady_cycle(float("inf")), ValueError, "`A`"),
        (lambda: simulate_chattering(window=-1), ValueError, "window"),
        (lambda: simulate_chattering(window=1.5), ValueError, "window"),
        (lambda: simulate_chattering(rtol=float("nan")), ValueError, "rtol"),
        (lambda: simulate_chattering(atol=0.0), ValueError, "atol"),
        (lambda: simulate_chattering(s0=float("nan")), ValueError, "s0"),
        (lambda: simulate_chattering(max_switches=0), ValueError, "max_switches"),
        (lambda: simulate_chattering(delay=float("inf")), ValueError, "delay"),
    ],
)
def test_bad_input_is_refused_naming_the_argument(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


def test_unmeasured_chattering_is_not_a_success():
    # too short a horizon for three switchings in the window: nothing measured
    sim = simulate_chattering(delay=5e-5, T=2e-4)
    assert math.isnan(sim.omega)
    assert not sim.success and "not measured" in sim.message
    # and a measured one says so
    ok = simulate_chattering(delay=5e-5, T=3e-3)
    assert ok.success and ok.message == "horizon reached"
