"""The numba kernel runs the laws ``"implicit"`` and ``"super_twisting"`` and the rule
``"weighted"`` (issue 20).

* the compiled pieces (the implicit and super-twisting events, the weighted decision with its
  shortcut) against
  the Python definitions the scalar engine runs, bit for bit, on random inputs (the Python
  definitions are held to hand-written references in ``test_law_implicit.py``,
  ``test_law_super_twisting.py`` and ``test_trigger_weighted.py``);
* whole lanes of a mixed batch (lag or not, limits, mismatched models, estimators, both
  variants alone and together) against the scalar engine's record, every field of every
  sample, and :func:`simulate` (statuses, messages, events, ``y``);
* ``simulate(engine="compiled")`` against ``engine="python"``; :func:`monte_carlo` on the
  batch path against its per-run path.
"""

import math
import warnings

import numpy as np
import pytest

from piezo_control import ETSMC, PZS001, Actuator, Sensor, Sine, Step, monte_carlo, simulate
from piezo_control._validate import n_samples
from piezo_control.controllers.laws import implicit_switch
from piezo_control.controllers.smc import (
    ETSMCPolicy,
    LawConstants,
    implicit_event,
    super_twisting_event,
    switched_law,
)
from piezo_control.controllers.triggers import weighted_event_fired
from piezo_control.engine import _batch_numba as nb
from piezo_control.engine.batch import Lane, kernel_runs, lane_runs, run_batch
from piezo_control.engine.policy import SensedPolicy
from piezo_control.engine.records import FIELDS
from piezo_control.engine.sampled import run_sampled
from piezo_control.engine.stage import Stage
from piezo_control.model.hysteresis import jump_scalar
from piezo_control.model.params import clip_voltage
from piezo_control.model.uncertainty import perturbed
from piezo_control.studies import montecarlo as mc_mod

DT = 1e-4
LAG = Actuator(tau=1e-4, u_min=0.0, u_max=150.0)
LIMITS = Actuator(u_min=0.0, u_max=150.0)
RELAY = dict(c1=253.0, Ks=3118.0, sigma=0.5, mu=5167.0, L=10.0)
KALMAN = Sensor(noise_std=2e-3, quantum=1e-3, velocity="observer", seed=21)
DIFFERENCE = Sensor(noise_std=1e-3, quantum=1e-3, velocity="difference", seed=22)


def _etsmc(**kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")     # Ks <= mu: a DesignWarning, on purpose
        return ETSMC(**kw)


IMPLICIT = _etsmc(**RELAY, law="implicit")
IMPLICIT_H = _etsmc(**{**RELAY, "mu": 500.0}, law="implicit", h_pred=6e-4)
WEIGHTED = _etsmc(**RELAY, rule="weighted", theta_w=1e-3)
WEIGHTED_W = _etsmc(c1=60.0, Ks=800.0, sigma=0.5, mu=1000.0, L=10.0, rule="weighted",
                    theta_w=2e-3, omega_w=400.0)
BOTH = _etsmc(**RELAY, law="implicit", rule="weighted", theta_w=1e-3)
DESIRED_W = _etsmc(c1=40.0, Ks=120.0, sigma=0.5, mu=10.0, L=5.0, law="desired",
                   rule="weighted", theta_w=1e-3)
TWIST = _etsmc(**{**RELAY, "mu": 500.0}, law="super_twisting")
TWIST_W = _etsmc(**RELAY, law="super_twisting", rule="weighted", theta_w=1e-3, k1=1000.0)
DESIGNS = (IMPLICIT, IMPLICIT_H, WEIGHTED, WEIGHTED_W, BOTH, DESIRED_W, TWIST, TWIST_W)


@pytest.fixture(scope="module", autouse=True)
def compiled_kernel():
    """Compile (or load from numba's cache) the kernel once for the module."""
    run_batch([Lane(PZS001, PZS001, BOTH, LAG, 1e3, KALMAN)], Step(1.0), 2 * DT, DT)


def _same(a, b):
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b) or (
        math.isnan(a) and math.isnan(b))


def test_compiled_implicit_event_is_the_python_one_bit_for_bit():
    rng = np.random.default_rng(3)
    model = PZS001.replace(P=PZS001.P * 1.05, beta=0.02)
    checked = set()
    for design in (IMPLICIT, IMPLICIT_H, _etsmc(c1=40.0, Ks=120.0, law="implicit")):
        k = LawConstants(model, design)
        kt = nb.LawTuple(k.a, k.b, k.g1, k.c1, k.Ks, k.threshold, k.ap, k.beta, k.gamma)
        for _ in range(3000):
            u_prev, hm = rng.uniform(-20.0, 160.0), rng.uniform(-0.5, 0.5)
            e1 = rng.normal(0.0, 10.0 ** rng.uniform(-5, 0))
            e2 = rng.normal(0.0, 10.0 ** rng.uniform(-3, 2))
            xd, xd1, xd2 = rng.normal(0.0, [1.0, 30.0, 1e3])
            lo, hi = ((0.0, 150.0), (-math.inf, math.inf))[rng.integers(2)]
            h = 10.0 ** rng.uniform(-5, -2)
            args = (u_prev, hm, e1, e2, xd, xd1, xd2)
            want = implicit_event(*args, k, lo, hi, h)
            got = nb.implicit(*args, kt, lo, hi, h)
            assert all(_same(g, w) for g, w in zip(got, want, strict=True)), args
            u0 = clip_voltage(switched_law(e1, e2, hm, xd, xd1, xd2, k, 0.0), lo, hi)
            s_dot0 = -k.a * (jump_scalar(hm, u0 - u_prev, k.ap, k.beta, k.gamma) - hm)
            sigma = implicit_switch(k.c1 * e1 + e2, s_dot0, h, k.Ks)
            checked.add((want[0] in (lo, hi), abs(sigma) < 1.0))
    assert checked == {(True, True), (True, False), (False, True), (False, False)}


def test_compiled_super_twisting_event_is_the_python_one_bit_for_bit():
    rng = np.random.default_rng(5)
    model = PZS001.replace(P=PZS001.P * 1.05, beta=0.02)
    checked = set()
    for design in (TWIST, TWIST_W, _etsmc(c1=40.0, Ks=120.0, law="super_twisting")):
        k = LawConstants(model, design)
        kt = nb.LawTuple(k.a, k.b, k.g1, k.c1, k.Ks, k.threshold, k.ap, k.beta, k.gamma)
        st = ETSMCPolicy(model, design, dt=DT).settings
        for _ in range(3000):
            u_prev, hm = rng.uniform(-20.0, 160.0), rng.uniform(-0.5, 0.5)
            e1 = rng.normal(0.0, 10.0 ** rng.uniform(-5, 0))
            e2 = rng.choice([0.0, -0.0, rng.normal(0.0, 10.0 ** rng.uniform(-3, 2))])
            if e2 == 0.0:
                e1 = 0.0
            xd, xd1, xd2 = rng.normal(0.0, [1.0, 30.0, 1e3])
            lo, hi = ((0.0, 150.0), (-math.inf, math.inf))[rng.integers(2)]
            w_max = k.g1 * (hi - lo)
            w, sgn = rng.normal(0.0, 10.0 ** rng.uniform(1, 5)), rng.choice([-1.0, 0.0, 1.0])
            hold = rng.choice([0.0, 10.0 ** rng.uniform(-4, 1)])
            args = (u_prev, hm, e1, e2, xd, xd1, xd2)
            want = super_twisting_event(*args, k, lo, hi, st["k1"], st["k2"], w_max, w, sgn,
                                        hold)
            got = nb.super_twisting(*args, kt, lo, hi, st["k1"], st["k2"], w_max, w, sgn,
                                    hold)
            assert all(_same(g, x) for g, x in zip(got, want, strict=True)), args
            checked.add((want[0] in (lo, hi), abs(want[3]) == w_max, want[4]))
    assert {c[0] for c in checked} == {True, False} and {c[1] for c in checked} == {True, False}
    assert {c[2] for c in checked} == {-1.0, 0.0, 1.0}
    for bad in (math.nan, math.inf):     # non-finite measurements: the law's NaN as Python's
        k = LawConstants(PZS001, TWIST)
        kt = nb.LawTuple(k.a, k.b, k.g1, k.c1, k.Ks, k.threshold, k.ap, k.beta, k.gamma)
        args = (50.0, 0.1, bad, 0.0, 1.0, 0.0, 0.0, k, 0.0, 150.0, 80.0, 3000.0, 2e4, 5.0,
                1.0, 1e-4)
        want = super_twisting_event(*args)
        got = nb.super_twisting(*args[:7], kt, *args[8:])
        # (u, s, w, sign(s)); the model's h after a NaN step is the jump map's business
        # (Python's jump_scalar gives inf there, the compiled one NaN; the run stops anyway)
        assert all(_same(got[i], want[i]) for i in (0, 1, 3, 4))


def test_compiled_weighted_decision_is_the_python_one_bit_for_bit():
    rng = np.random.default_rng(4)
    n_fire = n_near = 0
    for _ in range(40000):
        theta, omega = 10.0 ** rng.uniform(-4, -1), 10.0 ** rng.uniform(0, 3)
        e1i, e2i = rng.normal(0.0, 1e-2), rng.normal(0.0, 1.0)
        ang = rng.uniform(0, 2 * math.pi)
        r = theta * (1.0 + rng.choice([0.0, 1e-16, -1e-16, 1e-12, -1e-12, 0.3, -0.3]))
        e1 = e1i - r * math.cos(ang)
        e2 = e2i - r * math.sin(ang) * omega
        low = nb.certainly_below(theta)
        want = weighted_event_fired(e1i, e2i, e1, e2, omega, theta)
        assert nb.decide_weighted(e1i, e2i, e1, e2, omega, theta, low) == want
        assert nb.weighted_rule(e1i, e2i, e1, e2, omega, theta) == want
        n_fire += want
        n_near += abs(math.hypot(e1i - e1, (e2i - e2) / omega) - theta) < 1e-12 * theta
    assert 5000 < n_fire < 35000 and n_near > 1000
    for bad in (math.nan, math.inf):     # a non-finite error fires, as in Python
        assert nb.decide_weighted(0.0, 0.0, bad, 0.0, 100.0, 1e-3, nb.certainly_below(1e-3))


def _mixed():
    """``(stage, model, design, actuator, sensor)``: both variants, lag and none, limits,
    mismatched stages, estimators."""
    st_p = PZS001.replace(P=PZS001.P * 1.1, alpha=PZS001.alpha * 0.9, M=PZS001.M * 1.1)
    st_q = PZS001.replace(P=PZS001.P * 1.2, alpha=PZS001.alpha * 1.2, M=PZS001.M * 0.8)
    cases = []
    for design in DESIGNS:
        for stage, act, sensor in ((st_p, LAG, None), (st_q, LIMITS, None),
                                   (st_p, LAG, KALMAN), (st_q, LIMITS, DIFFERENCE)):
            cases.append((stage, PZS001, design, act, sensor))
    return cases


def _scalar_run(case, ref, T, y_limit):
    """The scalar engine's raw record of one lane (what simulate() runs, before liveness)."""
    stage, model, design, act, sensor = case
    t = np.arange(n_samples(T, DT, rows=12)) * DT
    xd, xd1, xd2, _ = (a.tolist() for a in ref.derivatives(t))
    policy = ETSMCPolicy(model, design, act).sampled(DT)
    if sensor is not None:
        policy = SensedPolicy(policy, sensor.measurement(model, DT),
                              sensor.noise(n_samples(T, DT)).tolist())
    return run_sampled(policy, Stage(stage, tau=act.tau).zoh(DT), t.tolist(), xd, xd1, xd2,
                       0.0, 0.0, 0.0, 0.0, y_limit=y_limit).arrays()


@pytest.mark.parametrize("ref", [Step(1.0), Sine(amplitude=2.0, omega=2 * math.pi * 5,
                                                 offset=2.0)])
def test_lanes_equal_the_scalar_engine_bit_for_bit(ref):
    cases = _mixed()
    T, y_limit = 0.3, 50.0
    lanes = [Lane(*c[:4], y_limit, c[4]) for c in cases]
    b = run_batch(lanes, ref, T, DT, record="full", backend="numba")
    n_events = []
    for i, (case, run) in enumerate(zip(cases, lane_runs(b), strict=True)):
        stage, model, design, act, sensor = case
        r = simulate(ref, T, params=stage, model=model, controller=design, actuator=act,
                     sensor=sensor, trigger="periodic", dt=DT, y_limit=y_limit,
                     engine="python")
        assert (run.status, run.message, run.t_end) == (r.status, r.message, r.t_final), i
        got, want = run.arrays(), _scalar_run(case, ref, T, y_limit)
        for f in FIELDS:
            np.testing.assert_array_equal(got[f], want[f], err_msg=f"lane {i} {f}")
        np.testing.assert_array_equal(got["t"][got["event"] > 0.5], r.t_events)
        np.testing.assert_array_equal(got["y"], r.output("y")[:got["y"].size])
        assert b.events[i] == r.n_events
        n_events.append(r.n_events)
    n = n_samples(T, DT)
    assert min(n_events) > 5 and max(n_events) < n      # triggers, not periodic loops


def test_simulate_compiled_is_the_python_engine():
    stage = PZS001.replace(P=PZS001.P * 1.1, alpha=PZS001.alpha * 0.9)
    for design in DESIGNS:
        for act, sensor in ((LAG, None), (LIMITS, KALMAN)):
            assert kernel_runs(design, sensor)
            kw = dict(params=stage, model=PZS001, controller=design, actuator=act,
                      sensor=sensor, trigger="periodic", dt=DT)
            a = simulate(Step(1.0), 0.2, engine="compiled", **kw)
            b = simulate(Step(1.0), 0.2, engine="python", **kw)
            assert (a.status, a.message) == (b.status, b.message)
            np.testing.assert_array_equal(a.t_events, b.t_events)
            np.testing.assert_array_equal(a.u_events, b.u_events)
            np.testing.assert_array_equal(a.output("y"), b.output("y"))


def test_monte_carlo_batch_path_equals_per_run_path(monkeypatch):
    box = perturbed(PZS001, {"P": 0.1, "alpha": 0.1, "M": 0.1}, 6, seed=4)
    kw = {"model": PZS001, "seed": 9, "window": 0.1}
    for c, act, sen in ((IMPLICIT, LAG, None), (IMPLICIT_H, LIMITS, None),
                        (WEIGHTED, LAG, KALMAN.replace(seed=None)), (BOTH, LAG, DIFFERENCE),
                        (TWIST, LAG, None), (TWIST_W, LIMITS, KALMAN.replace(seed=None))):
        calls = []
        real = mc_mod.run_batch

        def counting(*args, _real=real, _calls=calls, **kwargs):
            _calls.append(1)
            return _real(*args, **kwargs)

        monkeypatch.setattr(mc_mod, "run_batch", counting)
        a = monte_carlo(box, Step(1.0), 0.3, controller=c, actuator=act, sensor=sen, **kw)
        assert calls, "the batch path must run"
        monkeypatch.setattr(mc_mod, "_batch_runs", lambda *args: False)
        b = monte_carlo(box, Step(1.0), 0.3, controller=c, actuator=act, sensor=sen, **kw)
        monkeypatch.undo()
        assert a.messages == b.messages
        for k in mc_mod.METRICS:
            if k == "bias":     # a sum in another order: within rounding
                np.testing.assert_allclose(a.metrics[k], b.metrics[k], rtol=0, atol=1e-12)
            else:
                np.testing.assert_array_equal(a.metrics[k], b.metrics[k], err_msg=k)
        np.testing.assert_array_equal(a.e_grid, b.e_grid)


def test_the_numpy_backend_refuses_them_by_name():
    for design in (IMPLICIT, WEIGHTED, TWIST):
        with pytest.raises(ValueError, match="backend='numpy'"):
            run_batch([Lane(PZS001, PZS001, design, LIMITS, 1e3)], Step(1.0), 0.01, DT,
                      backend="numpy")
    with pytest.raises(ValueError, match="rule='dynamic'"):
        Lane(PZS001, PZS001, _etsmc(law="implicit", rule="dynamic"), LAG, 1e3)


def test_monte_carlo_routes_other_rules_to_simulate_and_weighted_to_the_kernel(monkeypatch):
    """A rule the kernel does not run, on a plain loop (no lag, no sensor), goes through
    simulate() (it used to reach the batch engine, which refused it); without numba, the
    rule "weighted" does too."""
    dyn = _etsmc(rule="dynamic")
    mc = monte_carlo([PZS001], Step(1.0), 0.02, model=PZS001, controller=dyn, dt=DT,
                     trigger="periodic")
    r = simulate(Step(1.0), 0.02, params=PZS001, model=PZS001, controller=dyn,
                 trigger="periodic", dt=DT)
    assert mc.metrics["events"][0] == r.n_events and mc.messages[0] == r.message
    assert mc_mod._batch_runs(WEIGHTED, LIMITS.replace(u_min=-math.inf), None)
    monkeypatch.setattr(mc_mod, "kernel_runs", lambda *args: False)     # no numba
    assert not mc_mod._batch_runs(WEIGHTED, LIMITS, None)
    assert mc_mod._batch_runs(_etsmc(), LIMITS, None)                   # the numpy path
