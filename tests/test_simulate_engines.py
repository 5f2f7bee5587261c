"""``simulate(engine=...)``: the compiled kernel against the Python engine, bit for bit.

A periodic ETSMC run that the numba batch kernel supports goes through it as a batch of
one lane (``engine="auto"``/``"compiled"``); ``engine="python"`` runs the Python loop
:func:`~piezo_control.engine.sampled.run_sampled`. Both must give the same
:class:`~piezo_control.EventResponse` — every array to the last bit (signed zeros and NaN
included), the same status, message and time reached — on the paper's law, an amplifier
lag, sensors with noise and observers, model mismatch, voltage limits, diverging, stalled
and capped runs. The compiled path is also held against an independent ``solve_ivp``
integration of (1)-(2) with the lag, written here from the paper.
"""

import importlib
import math
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from piezo_control import (
    ETSMC,
    PZS001,
    Actuator,
    PeriodicSMC,
    Sensor,
    Sine,
    Step,
    simulate,
)
from piezo_control.engine import batch as batch_mod

# the module, not the function
simulate_mod = importlib.import_module("piezo_control.engine.simulation")

pytest.importorskip("numba")

DT = 1e-4
LAG = Actuator(tau=1e-4, u_min=0.0, u_max=150.0)
LIMITS = Actuator(u_min=0.0, u_max=150.0)
MEDIUM = ETSMC(c1=40.0, Ks=120.0, sigma=0.5, mu=10.0, L=5.0)
DESIRED = MEDIUM.replace(law="desired")
with warnings.catch_warnings():
    warnings.simplefilter("ignore")     # Ks <= mu: a DesignWarning, on purpose
    STIFF = ETSMC(c1=100.0, Ks=4000.0, sigma=0.5, mu=6000.0, L=10.0)
KALMAN = Sensor(noise_std=1e-3, velocity="observer", seed=11)
LUENBERGER = Sensor(noise_std=1e-3, quantum=5e-4, velocity="observer", observer="luenberger",
                    observer_poles=(0.6, 0.7), seed=12)
DIFFERENCE = Sensor(noise_std=1e-3, quantum=1e-3, velocity="difference", seed=13)
DISTURBANCE = Sensor(noise_std=1e-3, velocity="observer", observer="disturbance", seed=15)
MISMATCH = PZS001.replace(P=PZS001.P * 1.1, alpha=PZS001.alpha * 0.9)
WILD = PZS001.replace(P=PZS001.P * 1.08, M=PZS001.M * 0.93)        # diverges with Ks = 2
OVER = PZS001.replace(M=4e-4, B=0.52, K=58.9)                       # over-damped

#: (name, simulate() keywords, expected status): the runs both engines must agree on.
CASES = [
    ("paper-law", dict(reference=Step(1.0), T=0.1), 0),
    ("paper-law-sine-lag", dict(reference=Sine(1.0, 1.0), T=0.3, actuator=Actuator(tau=1e-4)),
     0),
    ("mismatch-limits", dict(reference=Step(1.0), T=0.2, params=MISMATCH, model=PZS001,
                             controller=MEDIUM, actuator=LIMITS), 0),
    ("tight-limits-lag", dict(reference=Sine(2.0, 20.0), T=0.2, params=MISMATCH,
                              model=PZS001, controller=STIFF,
                              actuator=Actuator(tau=5e-5, u_min=-1.0, u_max=12.0)), 0),
    ("kalman-lag-mismatch", dict(reference=Step(1.0), T=0.2, params=MISMATCH, model=PZS001,
                                 controller=MEDIUM, actuator=LAG, sensor=KALMAN), 0),
    ("luenberger", dict(reference=Sine(2.0, 20.0), T=0.2, params=MISMATCH, model=PZS001,
                        controller=STIFF, actuator=LIMITS, sensor=LUENBERGER), 0),
    ("difference-desired", dict(reference=Step(1.0), T=0.2, params=MISMATCH, model=PZS001,
                                controller=DESIRED, actuator=LAG, sensor=DIFFERENCE), 0),
    ("disturbance-observer-over-damped", dict(reference=Step(1.0), T=0.2, params=OVER,
                                              model=OVER, controller=MEDIUM, actuator=LAG,
                                              sensor=DISTURBANCE), 0),
    ("diverges-lag", dict(reference=Step(1.0), T=0.3, params=WILD, model=PZS001,
                          controller=ETSMC().replace(Ks=2.0), actuator=Actuator(tau=1e-4),
                          y_limit=5.0), 4),
    ("diverges-sensed", dict(reference=Step(1.0), T=0.3, params=WILD, model=PZS001,
                             controller=ETSMC().replace(Ks=2.0), sensor=KALMAN, y_limit=5.0),
     4),
    ("stalled", dict(reference=Step(1.0), T=1.0, model=PZS001.replace(P=0.02),
                     actuator=Actuator(tau=1e-4)), 5),
    ("max-events", dict(reference=Step(1.0), T=0.2, controller=STIFF, actuator=LAG,
                        sensor=DIFFERENCE, max_events=17), 1),
    ("timepts-inside-holds", dict(reference=Sine(1.0, 5.0), T=0.05, actuator=LAG,
                                  timepts=np.linspace(0.0, 0.05, 777)), 0),
]


def _bits(a):
    """An array's bytes: equal bytes are the same values to the last bit."""
    a = np.ascontiguousarray(np.asarray(a, dtype=float))
    return a.shape, a.tobytes()


def assert_same_response(a, b):
    """Every array and every scalar of two responses identical (wall time aside)."""
    for name in ("time", "outputs", "states", "inputs"):
        assert _bits(getattr(a, name)) == _bits(getattr(b, name)), name
    keys = set(a.__dict__) | set(b.__dict__)
    for key in sorted(keys - {"wall_time"}):
        va, vb = a.__dict__.get(key), b.__dict__.get(key)
        if isinstance(va, np.ndarray) and va.dtype.kind == "f":
            assert _bits(va) == _bits(vb), key
        elif isinstance(va, np.ndarray):
            np.testing.assert_array_equal(va, vb, err_msg=key)
        elif key in ("t", "x", "u", "y"):      # TimeResponseData's own arrays
            np.testing.assert_array_equal(va, vb, err_msg=key)
        else:
            assert va == vb or repr(va) == repr(vb), key
    assert (a.success, a.status, a.message, a.t_final) == \
        (b.success, b.status, b.message, b.t_final)


@pytest.fixture(scope="module", autouse=True)
def compiled_kernel():
    """Compile (or load from numba's cache) the kernel once for the module."""
    simulate(Step(1.0), 2 * DT, trigger="periodic", dt=DT, actuator=LAG, sensor=KALMAN,
             engine="compiled")


@pytest.mark.parametrize("name,kw,status", CASES, ids=[c[0] for c in CASES])
def test_compiled_engine_gives_the_python_engines_response_bit_for_bit(name, kw, status):
    py = simulate(trigger="periodic", dt=DT, engine="python", **kw)
    cc = simulate(trigger="periodic", dt=DT, engine="compiled", **kw)
    assert py.status == status, (name, py.message)
    assert_same_response(py, cc)
    assert py.n_events > 1
    if name == "tight-limits-lag":      # the limits really clip the command
        assert {float(np.max(py.u_events)), float(np.min(py.u_events))} & {12.0, -1.0}
    if status == 4:
        assert not cc.success and "diverged" in cc.message
        assert np.isnan(cc.output("y")[-1])


def test_auto_runs_the_compiled_engine_where_it_can(monkeypatch):
    calls = []
    real = simulate_mod._simulate_compiled

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(simulate_mod, "_simulate_compiled", counting)
    kw = dict(trigger="periodic", dt=DT)
    r = simulate(Step(1.0), 0.01, actuator=LAG, sensor=KALMAN, **kw)
    assert calls == [1]
    assert_same_response(r, simulate(Step(1.0), 0.01, actuator=LAG, sensor=KALMAN,
                                     engine="python", **kw))
    # what the kernel does not run goes through the Python loop
    for extra in (dict(controller=ETSMC(law="integral")), dict(controller=ETSMC(rule="dwell")),
                  dict(controller=PeriodicSMC()), dict(disturbance=Sine(0.1, 50.0)),
                  dict(initial_state={"y": 0.5}), dict(initial_state={"u": -0.0}),
                  dict(sensor=Sensor(noise_std=1e-3, velocity="levant"))):
        simulate(Step(1.0), 0.005, **kw, **extra)
    simulate(Step(1.0), 0.005)                       # the continuous trigger
    simulate(Step(1.0), 0.005, engine="python", **kw)
    assert calls == [1]


def test_compiled_engine_refuses_what_it_does_not_run():
    kw = dict(trigger="periodic", dt=DT, engine="compiled")
    for extra, what in ((dict(controller=ETSMC(law="integral")), "law='integral'"),
                        (dict(controller=PeriodicSMC()), "policy"),
                        (dict(disturbance=Sine(0.1, 50.0)), "disturbance"),
                        (dict(initial_state={"h": 0.1}), "at rest"),
                        (dict(sensor=Sensor(velocity="levant")), "levant")):
        with pytest.raises(ValueError, match=what):
            simulate(Step(1.0), 0.005, **extra, **kw)
    with pytest.raises(ValueError, match="continuous"):
        simulate(Step(1.0), 0.005, engine="compiled")
    with pytest.raises(ValueError, match="engine"):
        simulate(Step(1.0), 0.005, trigger="periodic", dt=DT, engine="numba")


def test_without_numba_auto_runs_python_and_compiled_is_refused(monkeypatch):
    monkeypatch.setattr(simulate_mod, "numba_available", lambda: False)
    monkeypatch.setattr(batch_mod, "numba_available", lambda: False)

    def fail(*args, **kwargs):
        raise AssertionError("the compiled engine must not run")

    monkeypatch.setattr(simulate_mod, "_simulate_compiled", fail)
    r = simulate(Step(1.0), 0.01, trigger="periodic", dt=DT, actuator=LAG)
    assert r.success and r.n_events > 1
    with pytest.raises(ImportError, match="numba"):
        simulate(Step(1.0), 0.01, trigger="periodic", dt=DT, engine="compiled")


def _rhs(x, u, p, tau):
    """(1)-(2) with the amplifier lag ``v' = (u - v)/tau``, from the paper."""
    y, yd, h, v = x
    vd = (u - v) / tau
    hd = p.alpha * p.P * vd - p.beta * abs(vd) * h - p.gamma * vd * abs(h)
    ydd = (p.K * (p.P * v - h) - p.B * yd - p.K * y) / p.M
    return [yd, ydd, hd, vd]


def test_compiled_lag_run_matches_an_independent_ode_integration():
    """The compiled run's commands replayed through solve_ivp (DOP853, rtol 1e-12)."""
    tau, n = 1e-4, 60
    r = simulate(Sine(1.0, 30.0), n * DT, trigger="periodic", dt=DT,
                 actuator=Actuator(tau=tau), engine="compiled")
    u, y = r.output("u"), r.output("y")
    assert len(set(u[:n].tolist())) > 10          # the command moves: the lag is active
    x = np.zeros(4)
    err = 0.0
    for k in range(n):
        sol = solve_ivp(lambda _t, x, uk=u[k]: _rhs(x, uk, PZS001, tau), (0.0, DT), x,
                        method="DOP853", rtol=1e-12, atol=1e-16)
        x = sol.y[:, -1]
        err = max(err, abs(x[0] - y[k + 1]))
    assert err < 1e-9, err
    assert math.isfinite(err)
