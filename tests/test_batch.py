"""The batch engine against the scalar engine, lane by lane (an independent code path)."""

import math

import numpy as np
import pytest

from piezo_control import ETSMC, PZS001, Actuator, Sine, Step, simulate
from piezo_control.controllers.smc import LawConstants, trigger_fired
from piezo_control.engine.batch import trigger_fired_array
from piezo_control.studies.montecarlo import simulate_batch

DT = 1e-4


def _mixed():
    """Eight lanes: mismatched stages (some diverge), two designs, limits, a y_limit."""
    stages = [PZS001, PZS001.replace(P=PZS001.P * 1.08, M=PZS001.M * 0.93),
              PZS001.replace(alpha=PZS001.alpha * 0.9, M=PZS001.M * 1.1),
              PZS001.replace(beta=PZS001.beta * 1.1, B=PZS001.B * 0.9),
              PZS001.replace(M=PZS001.M * 1.1), PZS001.replace(K=PZS001.K * 0.95),
              PZS001.replace(gamma=PZS001.gamma * 0.9), PZS001]
    models = [None, PZS001, PZS001, PZS001, PZS001, None, PZS001, PZS001.replace(P=0.02)]
    designs = [ETSMC(), ETSMC().replace(Ks=2.0), ETSMC(), ETSMC().replace(c1=0.5),
               ETSMC(), ETSMC().replace(sigma=0.5), ETSMC(), ETSMC()]
    acts = [None, None, Actuator(u_min=-20, u_max=60), None, None,
            Actuator(u_min=0.0, u_max=10.0), None, None]
    return stages, models, designs, acts


@pytest.mark.parametrize("ref", [Step(1.0), Sine(amplitude=2.0, omega=20.0)])
def test_mixed_batch_equals_scalar_engine_lane_by_lane(ref):
    stages, models, designs, acts = _mixed()
    T = 0.8
    batch = simulate_batch(ref, T, params=stages, model=models, controller=designs,
                           actuator=acts, dt=DT)
    statuses = set()
    for st, md, c, a, b in zip(stages, models, designs, acts, batch, strict=True):
        r = simulate(ref, T, params=st, model=md, controller=c, actuator=a,
                     trigger="periodic", dt=DT)
        statuses.add(r.status)
        assert (b.status, b.message, b.t_final) == (r.status, r.message, r.t_final)
        np.testing.assert_array_equal(b.t_events, r.t_events)
        ok = np.isfinite(r.output("y"))
        np.testing.assert_array_equal(np.isfinite(b.output("y")), ok)
        assert np.max(np.abs(b.output("y")[ok] - r.output("y")[ok])) <= 1e-12
        np.testing.assert_allclose(b.u_events, r.u_events, rtol=0, atol=1e-9)
    if isinstance(ref, Step):
        assert {0, 4} <= statuses, "the batch must mix lanes that diverge and lanes that do not"


def test_lane_results_do_not_depend_on_the_other_lanes():
    stages, models, designs, acts = _mixed()
    together = simulate_batch(Step(1.0), 0.6, params=stages, model=models,
                              controller=designs, actuator=acts, dt=DT)
    for i in (0, 3, 4):
        alone = simulate_batch(Step(1.0), 0.6, params=stages[i], model=models[i],
                               controller=designs[i], actuator=acts[i], dt=DT)[0]
        np.testing.assert_array_equal(alone.outputs, together[i].outputs)
        np.testing.assert_array_equal(alone.t_events, together[i].t_events)


def test_y_limit_and_max_events_stop_a_lane_as_the_scalar_engine_does():
    T = 0.2
    for kw in ({"y_limit": 0.05}, {"max_events": 17}):
        b = simulate_batch(Step(1.0), T, params=[PZS001, PZS001.replace(P=0.02)], dt=DT,
                           **kw)
        for st, rb in zip((PZS001, PZS001.replace(P=0.02)), b, strict=True):
            r = simulate(Step(1.0), T, params=st, trigger="periodic", dt=DT, **kw)
            assert (rb.status, rb.message, rb.t_final) == (r.status, r.message, r.t_final)
            assert not rb.success and rb.status == (4 if "y_limit" in kw else 1)
            np.testing.assert_array_equal(rb.t_events, r.t_events)


def test_array_trigger_decides_as_the_scalar_rule_even_at_the_threshold():
    rng = np.random.default_rng(5)
    k = LawConstants(PZS001, ETSMC())
    thr = k.threshold
    n = 4000
    e1, e2 = rng.normal(size=n) * thr, rng.normal(size=n) * thr
    # events errors exactly at, and one ulp around, the threshold along random directions
    ang = rng.uniform(0, 2 * np.pi, n)
    rad = thr * (1.0 + rng.integers(-3, 4, n) * 2.2e-16)
    e1ev, e2ev = e1 + rad * np.cos(ang), e2 + rad * np.sin(ang)
    got = trigger_fired_array(e1ev, e2ev, e1, e2, np.full(n, thr))
    cols = (e1ev.tolist(), e2ev.tolist(), e1.tolist(), e2.tolist())
    want = [trigger_fired(a, b, c, d, k) for a, b, c, d in zip(*cols, strict=True)]
    np.testing.assert_array_equal(got, want)
    assert 0 < got.sum() < n
    # NaN fires, as in the scalar engine's `not err < threshold`
    assert trigger_fired_array(np.array([math.nan]), np.zeros(1), np.zeros(1), np.zeros(1),
                               np.array([thr]))[0]


def test_batch_arguments_are_validated():
    with pytest.raises(ValueError, match="different lengths"):
        simulate_batch(Step(1.0), 0.01, params=[PZS001] * 2, controller=[ETSMC()] * 3, dt=DT)
    with pytest.raises(TypeError, match=r"params\[1\]"):
        simulate_batch(Step(1.0), 0.01, params=[PZS001, "x"], dt=DT)
    with pytest.raises(TypeError, match="actuator"):
        simulate_batch(Step(1.0), 0.01, actuator=3.0, dt=DT)
    with pytest.raises(ValueError, match="dt"):
        simulate_batch(Step(1.0), 0.01, dt=0.1)
    with pytest.raises(ValueError, match="empty"):
        simulate_batch(Step(1.0), 0.01, params=[], dt=DT)
