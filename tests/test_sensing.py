"""Sensing: quantiser, seeded noise, velocity estimators and their python-control blocks.

References: closed forms of the backward difference; known derivatives of a sine, a ramp
and a parabola with Levant's accuracy results (``O(L dt)`` exact samples, ``O(√(εL))``
with noise of magnitude ε); the exact ZOH plant (``zoh_step``) for the observer; the
sampled mechanics from ``scipy.linalg.expm``, a Riccati recursion iterated by hand and
``scipy.linalg.solve_discrete_lyapunov`` for the Kalman design; ``numpy.random``'s own
``default_rng`` and ``SeedSequence.spawn`` for the noise and the per-run seeds.
"""

import concurrent.futures
import math
import multiprocessing

import control as ct
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm, solve_discrete_lyapunov

from piezo_control import (
    ETSMC,
    PZS001,
    Step,
    bouc_wen_jump,
    bouc_wen_path,
    etsmc_controller,
    sampled_piezo_plant,
)
from piezo_control.blocks.plant import zoh_step
from piezo_control.controllers.smc import ETSMCPolicy
from piezo_control.sensing.estimators import (
    LEVANT_LAMBDA0,
    BackwardDifference,
    LevantDifferentiator,
    ModelObserver,
    default_levant_L,
    kalman_gain,
    luenberger_gain,
)
from piezo_control.sensing.sensor import (
    DEFAULT_PROCESS_NOISE,
    Sensor,
    differentiator_block,
    noise_signal,
    quantise,
    quantise_scalar,
    quantiser_block,
    run_seed,
    sensor_block,
)

DT = 1e-4
C = np.array([1.0, 0.0])


def _zoh_matrices(p, dt):
    """``Ad``, ``Bd`` of (1) for a held force term, from ``expm`` of the augmented matrix."""
    a, b = p.K / p.M, p.B / p.M
    aug = np.zeros((3, 3))
    aug[:2, :2] = [[0.0, 1.0], [-a, -b]]
    aug[1, 2] = a
    e = expm(aug * dt)
    return e[:2, :2], e[:2, 2]


def _voltage(n, dt=DT):
    """A voltage with slow sweeps, reversals and jumps (exercises the jump map)."""
    t = np.arange(n) * dt
    return 60.0 + 40.0 * np.sin(2 * np.pi * 7 * t) + 20.0 * np.sign(np.sin(2 * np.pi * 45 * t))


def _plant_run(u, p=PZS001, dt=DT, y0=0.0, v0=0.0, h0=0.0, u_prev=0.0):
    """True ``y, ẏ`` at ``t_k`` of the exact ZOH plant driven by ``u`` (``u(0⁻) = u_prev``)."""
    step = zoh_step(p, dt)
    y, v, h = y0, v0, h0
    ys, vs = np.empty(len(u)), np.empty(len(u))
    for k, uk in enumerate(u.tolist()):
        ys[k], vs[k] = y, v
        y, v, h, _, _ = step(y, v, h, u_prev, uk)
        u_prev = uk
    return ys, vs


def _run(est, state, y_meas, u_applied):
    out = np.empty(len(y_meas))
    for k, (ym, ua) in enumerate(zip(y_meas.tolist(), u_applied.tolist(), strict=True)):
        out[k], state = est.step(state, ym, ua)
    return out, state


def _applied(u, u0=0.0):
    """The voltage held over the previous interval at each sample: ``u_{k-1}``, ``u(0⁻)``."""
    return np.concatenate([[u0], u[:-1]])


# ---------------------------------------------------------------------------
# Quantiser
# ---------------------------------------------------------------------------
def test_quantise_values():
    q = 0.25  # a power of two: ties are exact
    cases = {0.0: 0.0, 0.1: 0.0, 0.125: 0.25, 0.124: 0.0, 0.375: 0.5, -0.375: -0.25,
             -0.126: -0.25, 1.1: 1.0, -7.9: -8.0, 3.0: 3.0}
    for y, expected in cases.items():
        assert quantise(y, q) == expected, y
        assert quantise_scalar(y, q) == expected, y
    assert quantise(0.26, 0.0) == 0.26
    arr = np.array(list(cases))
    np.testing.assert_array_equal(quantise(arr, q), list(cases.values()))
    assert quantise(np.ones((2, 3)) * 0.3, 0.25).shape == (2, 3)


@settings(max_examples=300, deadline=None)
@given(y=st.floats(-1e6, 1e6), q=st.floats(1e-9, 10.0))
def test_quantise_error_and_idempotence(y, q):
    yq = quantise(y, q)
    assert abs(yq - y) <= 0.5 * q * (1 + 1e-12) + 4 * math.ulp(y)
    assert quantise(yq, q) == yq
    n = yq / q
    assert abs(n - round(n)) <= 1e-9 * max(1.0, abs(n))  # a multiple of q
    assert quantise(np.array([y]), q)[0] == yq  # array path = scalar path, bit for bit


def test_quantise_scalar_passes_non_finite_through():
    assert math.isnan(quantise_scalar(math.nan, 0.1))
    assert quantise_scalar(math.inf, 0.1) == math.inf
    assert quantise_scalar(1e300, 1e-3) == 1e300  # far below the grid's resolution


# ---------------------------------------------------------------------------
# Seeded noise and per-run seeds
# ---------------------------------------------------------------------------
def test_noise_reproducible_and_matches_numpy():
    s = Sensor(noise_std=2e-3, seed=12)
    a, b = s.noise(1000), s.noise(1000)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, np.random.default_rng(12).standard_normal(1000) * 2e-3)
    assert not np.array_equal(a, Sensor(noise_std=2e-3, seed=13).noise(1000))
    np.testing.assert_array_equal(s.noise(10, seed=5), Sensor(noise_std=2e-3, seed=5).noise(10))
    big = s.noise(200_000)
    assert abs(big.mean()) < 5 * 2e-3 / math.sqrt(big.size)
    assert abs(big.std() / 2e-3 - 1) < 0.01
    np.testing.assert_array_equal(Sensor(seed=1).noise(4), np.zeros(4))
    assert s.noise(0).shape == (0,)


def test_noise_signal_is_the_sensor_noise():
    s = Sensor(noise_std=1e-3, seed=3)
    t = np.arange(50) * DT
    np.testing.assert_array_equal(noise_signal(s, t), s.noise(50))


def test_run_seed_is_the_spawned_child():
    for study in (0, 7, 2**40 + 3):
        children = np.random.SeedSequence(study).spawn(6)
        for i, child in enumerate(children):
            assert run_seed(study, i) == int(child.generate_state(1, np.uint64)[0])
    seeds = {run_seed(s, i) for s in range(5) for i in range(50)}
    assert len(seeds) == 250


def test_run_seed_independent_of_worker_count_and_order():
    studies, index = [11] * 40, list(range(40))
    serial = [run_seed(s, i) for s, i in zip(studies, index, strict=True)]
    assert [run_seed(11, i) for i in index[::-1]] == serial[::-1]
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(max_workers=2, mp_context=ctx) as pool:
        for chunksize in (1, 7):
            assert list(pool.map(run_seed, studies, index, chunksize=chunksize)) == serial


# ---------------------------------------------------------------------------
# Backward difference
# ---------------------------------------------------------------------------
def test_backward_difference_polynomial_and_sine_exact():
    n, dt = 500, 1e-3
    t = np.arange(n) * dt
    est = BackwardDifference(dt)
    # y = 2 t^3 - t^2 + 4 t + 1: the difference quotient in closed form
    y = 2 * t**3 - t**2 + 4 * t + 1
    got, _ = _run(est, est.initial_state(1.0, ydot0=4.0), y, np.zeros(n))
    exact = 2 * (3 * t**2 - 3 * t * dt + dt**2) - (2 * t - dt) + 4
    exact[0] = 4.0  # initial_state makes the first estimate ydot0
    np.testing.assert_allclose(got, exact, rtol=0, atol=1e-9)
    w = 2 * np.pi * 13
    y = np.sin(w * t)
    got, _ = _run(est, est.initial_state(0.0, ydot0=w), y, np.zeros(n))
    exact = 2 * np.sin(w * dt / 2) / dt * np.cos(w * (t - dt / 2))
    np.testing.assert_allclose(got[1:], exact[1:], rtol=0, atol=1e-9)
    assert got[0] == pytest.approx(w)


# ---------------------------------------------------------------------------
# Levant differentiator
# ---------------------------------------------------------------------------
W5 = 2 * np.pi * 5
LEVANT_CASES = {  # name: (f, f', L >= |f''|)
    "sine": (lambda t: np.sin(W5 * t), lambda t: W5 * np.cos(W5 * t), 2 * W5**2),
    "ramp": (lambda t: 3 + 20 * t, lambda t: 20 + 0 * t, 1000.0),
    "parabola": (lambda t: 250 * t**2, lambda t: 500 * t, 1000.0),
}


def _levant_error(name, dt, T, noise=None, start=None):
    f, fd, L = LEVANT_CASES[name]
    n = int(round(T / dt)) + 1
    t = np.arange(n) * dt
    y = f(t) if noise is None else f(t) + noise(n)
    est = LevantDifferentiator(dt, L)
    state = est.initial_state(*(start if start else (float(f(0.0)) + 0.2, float(fd(0.0)) - 30)))
    got, _ = _run(est, state, y, np.zeros(n))
    return t, got - fd(t), L


@pytest.mark.parametrize("dt", [1e-4, 1e-5])
@pytest.mark.parametrize("name", list(LEVANT_CASES))
def test_levant_converges_in_finite_time_to_O_L_dt(name, dt):
    t, err, L = _levant_error(name, dt, 0.5)
    bound = 3.0 * L * dt  # measured: 1.3 (ramp), 1.9 (parabola), 2.4 (sine) x L dt
    outside = np.flatnonzero(np.abs(err) > bound)
    t_conv = t[outside[-1] + 1] if outside.size else 0.0
    late = np.abs(err[t > 0.15]).max()
    # z1 moves at rate λ0 L and ḟ at most at L: the error cannot vanish faster than this
    t_min = abs(err[0]) / ((LEVANT_LAMBDA0 + 1) * L)
    print(f"{name} dt={dt:g}: converged at {t_conv * 1e3:.1f} ms (>= {t_min * 1e3:.1f} ms), "
          f"late max error {late:.3g} = {late / (L * dt):.2f} L dt")
    assert abs(err[0]) > 10 * bound  # a genuinely wrong start
    assert t_min <= t_conv < 0.1  # finite time (measured 29 - 71 ms, the same for both dt)
    assert late <= bound
    assert late >= 0.5 * LEVANT_LAMBDA0 * L * dt  # it does chatter at the O(L dt) level


def test_levant_is_the_euler_sampled_differentiator():
    """One step = explicit Euler of ż0 = -λ1 √L |e|^½ sign e + z1, ż1 = -λ0 L sign e."""
    dt, L = 1e-4, 3000.0
    rng = np.random.default_rng(2)
    y = np.cumsum(rng.normal(0.0, 1e-3, 500))
    est = LevantDifferentiator(dt, L)
    state = est.initial_state(0.01, -2.0)
    z = np.array([0.01, -2.0])
    for yk in y.tolist():
        e = z[0] - yk
        z = z + dt * np.array([-1.5 * np.sqrt(L * abs(e)) * np.sign(e) + z[1],
                               -1.1 * L * np.sign(e)])
        v, state = est.step(state, yk, 0.0)
        assert v == pytest.approx(z[1], rel=1e-12, abs=1e-12)
        assert state == pytest.approx(tuple(z), rel=1e-12, abs=1e-12)


def test_levant_noise_error_is_of_order_sqrt_noise_L():
    dt = 1e-5
    rng = np.random.default_rng(0)
    errs = {}
    for eps in (1e-3, 1e-4, 1e-5):
        t, err, L = _levant_error("sine", dt, 1.0, start=(0.0, W5),
                                  noise=lambda n, e=eps: rng.uniform(-e, e, n))
        errs[eps] = np.abs(err[t > 0.3]).max()
        ref = math.sqrt(eps * L)
        print(f"eps={eps:g}: max error {errs[eps]:.3g} = {errs[eps] / ref:.2f} sqrt(eps L) "
              f"(L dt = {L * dt:.3g}; backward difference would give ~{2 * eps / dt:.3g})")
        assert errs[eps] <= 2.0 * ref + 3.0 * L * dt  # measured 0.9 - 1.4 sqrt(eps L)
        assert errs[eps] >= 0.5 * ref  # and the sqrt(eps L) order is attained
    assert errs[1e-3] < 2 * errs[1e-5] * math.sqrt(100)  # grows no faster than sqrt(eps)


def test_default_levant_L_formula():
    a, b = PZS001.K / PZS001.M, PZS001.B / PZS001.M
    assert default_levant_L(PZS001) == pytest.approx((a + b * math.sqrt(a)) * PZS001.P * 150)
    # a full-range step from rest stays below it: ÿ = -a (y - w) - b ẏ along the response
    u = np.full(4000, 150.0)
    y, v = _plant_run(u, dt=1e-5)
    w = PZS001.P * 150.0 - bouc_wen_jump(0.0, 0.0, 150.0)  # the held force term
    acc = np.abs(-a * (y - w) - b * v)
    assert acc.max() <= default_levant_L(PZS001)
    assert Sensor(levant_L=123.0).levant_constant() == 123.0


# ---------------------------------------------------------------------------
# Observer
# ---------------------------------------------------------------------------
def _riccati_by_hand(ad, bd, r, q):
    p = np.eye(2)
    for _ in range(200_000):
        pp = p - np.outer(p @ C, C @ p) / (C @ p @ C + r)
        new = ad @ pp @ ad.T + q * q * np.outer(bd, bd)
        if np.allclose(new, p, rtol=1e-14, atol=0):
            break
        p = new
    return p @ C / (C @ p @ C + r), p


@pytest.mark.parametrize("noise,qproc", [(1e-3, 1e-2), (1e-4, 1e-3), (1e-2, 1e-1)])
def test_kalman_gain_equals_hand_iterated_riccati(noise, qproc):
    ad, bd = _zoh_matrices(PZS001, DT)
    k_ref, p_ref = _riccati_by_hand(ad, bd, noise**2, qproc)
    gain, p_prior, p_post = kalman_gain(PZS001, DT, noise, qproc)
    np.testing.assert_allclose(gain, k_ref, rtol=1e-7)
    np.testing.assert_allclose(p_prior, p_ref, rtol=1e-7)
    np.testing.assert_allclose(p_post, p_ref - np.outer(k_ref, C @ p_ref), rtol=1e-6)
    est = Sensor(noise_std=noise, velocity="observer", process_noise=qproc).estimator(PZS001, DT)
    np.testing.assert_allclose(est.gain, k_ref, rtol=1e-7)
    # the sensor's design includes the quantisation variance q²/12
    qs = Sensor(noise_std=noise, quantum=3 * noise, velocity="observer", process_noise=qproc)
    k_q, _ = _riccati_by_hand(ad, bd, noise**2 + (3 * noise) ** 2 / 12, qproc)
    np.testing.assert_allclose(qs.estimator(PZS001, DT).gain, k_q, rtol=1e-7)


@pytest.mark.parametrize("sensor", [
    Sensor(velocity="observer"),
    Sensor(velocity="observer", observer="luenberger", observer_poles=(0.9, 0.8)),
    Sensor(velocity="observer", observer="luenberger", observer_poles=(0.5 + 0.3j, 0.5 - 0.3j)),
], ids=["kalman", "luenberger-real", "luenberger-complex"])
def test_observer_converges_exactly_without_noise(sensor):
    n = 3000
    u = _voltage(n)
    y, v = _plant_run(u, y0=0.05, v0=-3.0)
    est = sensor.estimator(PZS001, DT)
    got, state = _run(est, est.initial_state(0.0, 0.0), y, _applied(u))  # wrong y0, ẏ0
    err = np.abs(got - v)
    # its Bouc-Wen model followed the applied voltage: h(t_{n-1}⁻) by the path of u_0..u_{n-2}
    assert state[2] == pytest.approx(bouc_wen_path(np.r_[0.0, u[:-1]])[-1], rel=1e-10)
    assert state[3] == u[-2]
    print(f"{est.name}: |error| {err[0]:.3g} at t=0, {err[-200:].max():.2g} at the end")
    assert err[0] > 1.0
    assert err[-200:].max() <= 1e-9


def test_deadbeat_observer_is_exact_after_two_samples():
    s = Sensor(velocity="observer", observer="luenberger", observer_poles=(0.0, 0.0))
    u = _voltage(200)
    y, v = _plant_run(u, y0=0.3, v0=10.0)
    est = s.estimator(PZS001, DT)
    got, _ = _run(est, est.initial_state(0.0, 0.0), y, _applied(u))
    np.testing.assert_allclose(got[1:], v[1:], rtol=0, atol=1e-8)


@pytest.mark.parametrize("poles", [(0.9, 0.8), (0.7, 0.7), (0.5 + 0.3j, 0.5 - 0.3j)])
def test_luenberger_poles_are_placed(poles):
    ad, _ = _zoh_matrices(PZS001, DT)
    k = np.array(luenberger_gain(PZS001, DT, poles))
    eig = np.linalg.eigvals((np.eye(2) - np.outer(k, C)) @ ad)
    np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(np.array(poles)),
                               atol=1e-6)


def test_observer_error_reaches_the_noise_limited_level():
    """Model = plant, noise only: error variance = the Lyapunov solution for the gain."""
    noise, n = 1e-3, 60_000
    s = Sensor(noise_std=noise, velocity="observer", seed=4)
    u = _voltage(n)
    y, v = _plant_run(u)
    est = s.estimator(PZS001, DT)
    got, _ = _run(est, est.initial_state(0.02, 1.0), y + s.noise(n), _applied(u))
    ad, _ = _zoh_matrices(PZS001, DT)
    k = np.array(est.gain)
    f = (np.eye(2) - np.outer(k, C)) @ ad
    sigma = solve_discrete_lyapunov(f, noise**2 * np.outer(k, k))
    std = (got - v)[10_000:].std()
    print(f"velocity error std {std:.4g} µm/s, predicted {math.sqrt(sigma[1, 1]):.4g}; "
          f"backward difference: {math.sqrt(2) * noise / DT:.3g}")
    assert std == pytest.approx(math.sqrt(sigma[1, 1]), rel=0.1)
    assert abs((got - v)[10_000:].mean()) < 0.2 * std


def test_kalman_filter_error_matches_its_covariance_under_process_noise():
    """Linear model with the disturbance the design assumes: error covariance = P_post."""
    noise, qproc, n = 1e-3, 1e-2, 60_000
    ad, bd = _zoh_matrices(PZS001, DT)
    rng = np.random.default_rng(9)
    eta, meas = rng.standard_normal(n) * qproc, rng.standard_normal(n) * noise
    s = Sensor(noise_std=noise, velocity="observer", process_noise=qproc)
    est = s.estimator(PZS001.replace(alpha=0.0), DT)  # h = 0: the model is linear
    u = _voltage(n)
    z = np.zeros(2)
    state = est.initial_state(0.0)
    errs = np.empty(n)
    u_prev = 0.0
    for k in range(n):
        vh, state = est.step(state, float(z[0] + meas[k]), u_prev)
        errs[k] = vh - z[1]
        z = ad @ z + bd * (PZS001.P * u[k] + eta[k])
        u_prev = float(u[k])
    _, _, p_post = kalman_gain(PZS001, DT, noise, qproc)
    std = errs[5000:].std()
    assert std == pytest.approx(math.sqrt(p_post[1, 1]), rel=0.05)


# ---------------------------------------------------------------------------
# Blocks: the same step, bit for bit
# ---------------------------------------------------------------------------
SENSORS = [
    Sensor(noise_std=1e-3, quantum=5e-4, velocity="exact", seed=1),
    Sensor(noise_std=1e-3, quantum=5e-4, velocity="difference", seed=2),
    Sensor(noise_std=1e-3, quantum=5e-4, velocity="levant", seed=3),
    Sensor(noise_std=1e-3, quantum=5e-4, velocity="observer", seed=4),
    Sensor(noise_std=1e-3, velocity="observer", observer="luenberger",
           observer_poles=(0.6 + 0.2j, 0.6 - 0.2j), seed=5),
    Sensor(noise_std=1e-3, quantum=5e-4, velocity="observer", observer="disturbance", seed=6),
]
IDS = ["exact", "difference", "levant", "kalman", "luenberger", "disturbance"]


def _pure_chain(sensor, y, v, noise, u, model=PZS001, u0=0.0):
    m = sensor.measurement(model, DT)
    state = m.initial_state(y[0], v[0], 0.0, u0)
    ym, vm = np.empty(len(y)), np.empty(len(y))
    for k, ua in enumerate(_applied(u, u0).tolist()):
        ym[k], vm[k], state = m.step(state, float(y[k]), float(v[k]), float(noise[k]), ua)
    return ym, vm, m


@pytest.mark.parametrize("sensor", SENSORS, ids=IDS)
def test_sensor_block_equals_pure_step(sensor):
    n = 400
    t = np.arange(n) * DT
    u = _voltage(n)
    y, v = _plant_run(u, u_prev=10.0)
    noise = noise_signal(sensor, t)
    ym, vm, m = _pure_chain(sensor, y, v, noise, u, u0=10.0)
    blk = sensor_block(sensor, DT)
    assert blk.input_labels == ["y", "ydot", "noise", "u"]
    assert blk.output_labels == ["y_meas", "ydot_meas"]
    x0 = [*m.initial_state(y[0], v[0], 0.0, 10.0), 10.0]
    resp = ct.input_output_response(blk, t, [y, v, noise, u], initial_state=x0)
    np.testing.assert_array_equal(resp.outputs[0], ym)
    np.testing.assert_array_equal(resp.outputs[1], vm)
    if sensor.velocity == "exact":
        np.testing.assert_array_equal(vm, v)
    np.testing.assert_array_equal(ym, quantise(y + noise, sensor.quantum))


@pytest.mark.parametrize("sensor", SENSORS[1:], ids=IDS[1:])
def test_differentiator_block_equals_pure_step(sensor):
    n = 300
    t = np.arange(n) * DT
    u = _voltage(n)
    y, _ = _plant_run(u)
    ym = quantise(y + noise_signal(sensor, t), sensor.quantum)
    est = sensor.estimator(PZS001, DT)
    ref, _ = _run(est, est.initial_state(ym[0]), ym, _applied(u))
    blk = differentiator_block(sensor, DT)
    assert blk.input_labels == ["y_meas", "u"] and blk.output_labels == ["ydot_hat"]
    assert blk.state_labels == [*est.state_names, "u_last"]
    resp = ct.input_output_response(blk, t, [ym, u],
                                    initial_state=[*est.initial_state(ym[0]), 0.0])
    np.testing.assert_array_equal(resp.outputs[0], ref)


def test_block_params_overrides_are_honoured():
    n = 200
    t = np.arange(n) * DT
    u = _voltage(n)
    y, v = _plant_run(u)
    base = Sensor(noise_std=1e-3, quantum=1e-3, velocity="levant", seed=8)
    noise = noise_signal(base, t)
    # quantum and levant_L through params = a sensor built with them
    ym, vm, m = _pure_chain(base.replace(quantum=2e-3, levant_L=5000.0), y, v, noise, u)
    x0 = [*m.initial_state(y[0], v[0]), 0.0]
    resp = ct.input_output_response(sensor_block(base, DT), t, [y, v, noise, u],
                                    initial_state=x0,
                                    params={"quantum": 2e-3, "levant_L": 5000.0})
    np.testing.assert_array_equal(resp.outputs[0], ym)
    np.testing.assert_array_equal(resp.outputs[1], vm)
    # the observer's model and Kalman design through params
    obs = Sensor(noise_std=1e-3, velocity="observer", seed=8)
    other = PZS001.replace(P=0.02, gamma=0.1)
    ym, vm, m = _pure_chain(obs.replace(process_noise=0.05), y, v, noise, u, model=other)
    prm = {"model_P": 0.02, "model_gamma": 0.1, "process_noise": 0.05}
    blk = differentiator_block(obs, DT)
    assert set(blk.params) >= {"model_M", "model_P", "noise_std", "process_noise"}
    resp = ct.input_output_response(blk, t, [ym, u], params=prm,
                                    initial_state=[*m.initial_state(y[0], v[0]), 0.0])
    np.testing.assert_array_equal(resp.outputs[0], vm)
    # the quantiser block
    qb = quantiser_block(1e-3, DT)
    resp = ct.input_output_response(qb, t, y, params={"quantum": 4e-3})
    np.testing.assert_array_equal(resp.outputs, quantise(y, 4e-3))
    with pytest.raises(ValueError, match="quantum"):
        ct.input_output_response(qb, t, y, params={"quantum": -1.0})


def test_closed_loop_interconnect_equals_pure_loop():
    """Plant + sensor block + ETSMC block = the same pure steps in a plain loop."""
    n = 300
    t = np.arange(n) * DT
    s = Sensor(noise_std=2e-4, quantum=1e-4, velocity="observer", seed=21)
    plant = sampled_piezo_plant(dt=DT, name="plant")
    sens = sensor_block(s, DT, name="sensor")
    ctrl = etsmc_controller(dt=DT, name="controller")
    loop = ct.interconnect(
        [plant, sens, ctrl],
        connections=[["sensor.y", "plant.y"], ["sensor.ydot", "plant.ydot"],
                     ["sensor.u", "controller.u"], ["plant.u", "controller.u"],
                     ["controller.y", "sensor.y_meas"], ["controller.ydot", "sensor.ydot_meas"]],
        inplist=["sensor.noise", "controller.xd", "controller.xd_dot", "controller.xd_ddot"],
        outlist=["plant.y", "sensor.ydot_meas", "controller.u", "controller.event"],
        inputs=["noise", "xd", "xd_dot", "xd_ddot"], outputs=["y", "ydot_meas", "u", "event"],
        check_unused=False)
    ref = Step(1.0).as_inputs(t)
    noise = noise_signal(s, t)
    m = s.measurement(PZS001, DT)
    x0 = np.zeros(loop.nstates)
    x0[4:9] = [*m.initial_state(0.0), 0.0]
    resp = ct.input_output_response(loop, t, [noise, *ref], initial_state=x0)
    # the pure loop
    pol = ETSMCPolicy(PZS001, ETSMC())
    step = zoh_step(PZS001, DT)
    y = v = h = u_prev = 0.0
    st_m, st_p = m.initial_state(0.0), pol.initial_state()
    us, ys = [], []
    for k in range(n):
        ym, vm, st_m = m.step(st_m, y, v, float(noise[k]), u_prev)
        u, _, _, st_p = pol.step(st_p, ym, vm, *(float(r[k]) for r in ref))
        ys.append(y)
        us.append(u)
        y, v, h, _, _ = step(y, v, h, u_prev, u)
        u_prev = u
    np.testing.assert_array_equal(resp.outputs[0], ys)
    np.testing.assert_array_equal(resp.outputs[2], us)
    assert resp.outputs[3].sum() > 10  # the trigger fired, on the estimated velocity


# ---------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs,exc,match", [
    (dict(noise_std=-1e-3), ValueError, "noise_std"),
    (dict(noise_std=math.nan), ValueError, "noise_std"),
    (dict(noise_std="0.1"), TypeError, "noise_std"),
    (dict(quantum=-1.0), ValueError, "quantum"),
    (dict(quantum=math.inf), ValueError, "quantum"),
    (dict(velocity="kalman"), ValueError, "velocity"),
    (dict(velocity=None), ValueError, "velocity"),
    (dict(seed=-1), ValueError, "seed"),
    (dict(seed=1.5), TypeError, "seed"),
    (dict(seed=True), TypeError, "seed"),
    (dict(levant_L=0.0), ValueError, "levant_L"),
    (dict(levant_L=math.inf), ValueError, "levant_L"),
    (dict(observer="extended"), ValueError, "observer"),
    (dict(observer="luenberger"), ValueError, "observer_poles"),
    (dict(observer_poles=(0.5, 0.5)), ValueError, "luenberger"),
    (dict(observer="luenberger", observer_poles=(0.5,)), ValueError, "2 poles"),
    (dict(observer="luenberger", observer_poles=0.5), TypeError, "observer_poles"),
    (dict(observer="luenberger", observer_poles=(1.0, 0.5)), ValueError, "unit circle"),
    (dict(observer="luenberger", observer_poles=(0.5 + 0.1j, 0.5 + 0.1j)), ValueError,
     "conjugate"),
    (dict(observer="luenberger", observer_poles=(math.nan, 0.5)), ValueError, "finite"),
    (dict(observer="luenberger", observer_poles=("a", 0.5)), TypeError, "observer_poles"),
    (dict(process_noise=0.0), ValueError, "process_noise"),
    (dict(process_noise=-1.0), ValueError, "process_noise"),
])
def test_sensor_rejects_bad_fields(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        Sensor(**kwargs)


def test_bad_arguments_elsewhere():
    s = Sensor(noise_std=1e-3, velocity="levant")
    with pytest.raises(ValueError, match="`n`"):
        s.noise(-1)
    with pytest.raises(TypeError, match="`n`"):
        s.noise(2.0)
    with pytest.raises(ValueError, match="seed"):
        s.noise(3, seed=-2)
    with pytest.raises(ValueError, match="budget"):
        s.noise(10**12)
    with pytest.raises(ValueError, match="study_seed"):
        run_seed(-1, 0)
    with pytest.raises(TypeError, match="index"):
        run_seed(1, 0.5)
    with pytest.raises(ValueError, match="`y`"):
        quantise(math.nan, 0.1)
    with pytest.raises(ValueError, match="`y`"):
        quantise([0.0, math.inf], 0.1)
    with pytest.raises(TypeError, match="`y`"):
        quantise("0.1", 0.1)
    with pytest.raises(ValueError, match="quantum"):
        quantise(0.1, -0.1)
    with pytest.raises(TypeError, match="dt"):
        s.estimator(PZS001)
    with pytest.raises(ValueError, match="dt"):
        s.estimator(PZS001, 0.0)
    with pytest.raises(TypeError, match="model"):
        s.estimator("PZS001", DT)
    with pytest.raises(ValueError, match="y0"):
        s.estimator(PZS001, DT).initial_state(math.nan)
    with pytest.raises(TypeError, match="ydot0"):
        Sensor(velocity="observer").estimator(PZS001, DT).initial_state(0.0, "1")
    with pytest.raises(ValueError, match="exact"):
        differentiator_block(Sensor(), DT)
    with pytest.raises(TypeError, match="sensor"):
        sensor_block("sensor", DT)
    with pytest.raises(ValueError, match="dt"):
        sensor_block(s, -1.0)
    with pytest.raises(ValueError, match="timepts"):
        noise_signal(s, [0.0, math.nan])
    with pytest.raises(ValueError, match="quantum"):
        quantiser_block(-1.0, DT)


def test_sensor_defaults_and_replace():
    s = Sensor()
    assert (s.noise_std, s.quantum, s.velocity, s.seed) == (0.0, 0.0, "exact", None)
    assert s.estimator(PZS001, DT) is None
    assert s.process_noise_std == DEFAULT_PROCESS_NOISE
    assert Sensor(noise_std=3e-3, quantum=1e-3).measurement_std == pytest.approx(
        math.sqrt(9e-6 + 1e-6 / 12))
    assert s.replace(velocity="difference").velocity == "difference"
    with pytest.raises(ValueError, match="noise_std"):
        s.replace(noise_std=-1.0)
    assert isinstance(Sensor(velocity="difference").estimator(dt=DT), BackwardDifference)
    assert isinstance(Sensor(velocity="levant").estimator(dt=DT), LevantDifferentiator)
    obs = Sensor(velocity="observer").estimator(dt=DT)
    assert isinstance(obs, ModelObserver) and obs.name == "Kalman observer"
    assert obs.state_names == ("y_hat", "ydot_hat", "h_model", "u_model")
    assert hash(Sensor(observer="luenberger", observer_poles=(0.5 + 0.1j, 0.5 - 0.1j)))
