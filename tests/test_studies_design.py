"""The studies take a Design and judge their runs with the one assessment.

References are independent of the code under test: metrics recomputed from simulate()
responses with plain numpy, Wilson bounds from scipy, worst runs by brute force.
"""

import concurrent.futures
import math
import threading

import matplotlib
import numpy as np
import pytest
from scipy.stats import binomtest

from piezo_control import ETSMC, PZS001, Actuator, Design, Spec, Step, simulate
from piezo_control.model.uncertainty import perturbed
from piezo_control.studies.assessment import wilson_interval
from piezo_control.studies.montecarlo import METRICS, monte_carlo
from piezo_control.studies.parallel import error_message, parallel_map

matplotlib.use("Agg")
FAST = ETSMC(c1=30, Ks=1500, sigma=0.5, mu=300)
REL = {"P": 0.08, "alpha": 0.1, "M": 0.1}
T = 0.5
SPEC = Spec(settling_time=0.25, error=0.02, horizon=T)
DESIGN = Design(controller=FAST, actuator=Actuator(u_min=-200.0, u_max=200.0), spec=SPEC)


@pytest.fixture(scope="module")
def stages():
    return list(perturbed(PZS001, REL, 10, seed=4))


@pytest.fixture(scope="module")
def study(stages):
    return monte_carlo(DESIGN, stages, Step(1.0), seed=2)


def _reference_metrics(r, spec):
    """settling (last exit from the band, interpolated), max |x̃1| after the deadline and
    the update rate of one response, from its samples with plain numpy."""
    t = np.asarray(r.time)
    e = np.asarray(r.output("y")) - np.asarray(r.reference(t))
    band = spec.band_fraction * 1.0
    a = np.abs(e)
    out = np.flatnonzero(a > band)
    if out.size == 0:
        ts = t[0]
    elif out[-1] == t.size - 1:
        ts = math.inf
    else:
        i = out[-1]
        ts = t[i] + (a[i] - band) / (a[i] - a[i + 1]) * (t[i + 1] - t[i])
    err = a[t >= spec.window_start].max()
    return ts, err, len(r.t_events) / t[-1]


def _meets(m, spec):
    ts, err, rate = m
    return ts <= spec.settling_time and err <= spec.error and rate <= spec.updates_per_s


def test_design_form_equals_the_earlier_form(stages, study):
    old = monte_carlo(stages, Step(1.0), T, model=PZS001, controller=FAST, dt=1e-4,
                      actuator=Actuator(u_min=-200.0, u_max=200.0), seed=2, spec=SPEC)
    assert study.T == T == SPEC.T
    for k in METRICS:
        np.testing.assert_array_equal(study.metrics[k], old.metrics[k])
    np.testing.assert_array_equal(study.e_grid, old.e_grid)
    assert study.messages == old.messages
    assert [a.as_dict() for a in study.assessments()] == \
        [a.as_dict() for a in old.assessments()]


def test_pass_rate_matches_recomputed_metrics_and_scipy(stages, study):
    refs = [_reference_metrics(simulate(DESIGN, Step(1.0), T, stage=st), SPEC)
            for st in stages]
    passed = sum(_meets(m, SPEC) for m in refs)
    pr = study.pass_rate()
    assert 0 < passed < len(stages), "the test needs both outcomes"
    assert (pr.n, pr.passed) == (len(stages), passed)
    assert [a.meets for a in study.assessments()] == [_meets(m, SPEC) for m in refs]
    for a, (ts, err, rate) in zip(study.assessments(), refs, strict=True):
        assert a.metrics["settling_time_s"] == pytest.approx(ts, rel=1e-9, abs=1e-12)
        assert a.metrics["error_um"] == pytest.approx(err, rel=1e-9)
        assert a.metrics["updates_per_s"] == pytest.approx(rate, rel=1e-12)
    ci = binomtest(passed, len(stages)).proportion_ci(method="wilson")
    assert pr.interval == pytest.approx((ci.low, ci.high), abs=1e-12)
    # worst run of each constraint: brute-force argmax over the recomputed metrics
    assert pr.worst["settling_time"][0] == int(np.argmax([m[0] for m in refs]))
    assert pr.worst["error"][0] == int(np.argmax([m[1] for m in refs]))
    assert pr.missed["error"] == sum(m[1] > SPEC.error for m in refs)
    assert study.worst_runs(1) == [pr.worst["settling_time"][0]]
    s = study.summary()["pass_rate"]
    assert (s["passed"], s["interval"]) == (passed, list(pr.interval))
    assert f"meets the spec on {passed} of 10 runs" in repr(study)


def test_wilson_interval_matches_scipy():
    for k, n in ((0, 5), (3, 7), (287, 300), (300, 300), (1, 1000)):
        ci = binomtest(k, n).proportion_ci(method="wilson")
        assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_the_paper_design_misses_settling_on_every_run():
    d = Design(spec=Spec(settling_time=0.3, error=0.01))       # the paper's ETSMC
    near = list(perturbed(PZS001, {"B": 0.05}, 4, seed=1))     # r = 1: it does not diverge
    mc = monte_carlo(d, near, Step(1.0), seed=0)
    assert mc.T == 1.0
    judged = mc.assessments()
    assert all(a.outcome == "misses" and "settling_time" in a.missed for a in judged)
    pr = mc.pass_rate()
    assert pr.passed == 0 and pr.missed["settling_time"] == 4
    assert all(a.ran and a.stopped is None for a in judged)
    assert judged[0].describe().startswith("misses: settling never > 0.3 s")


def test_another_spec_of_the_same_window_reuses_the_metrics(stages, study):
    loose = Spec(settling_time=0.25, error=1.0, horizon=T)
    again = monte_carlo(DESIGN.replace(spec=loose), stages, Step(1.0), seed=2)
    assert [a.as_dict() for a in study.assessments(loose)] == \
        [a.as_dict() for a in again.assessments()]
    with pytest.raises(ValueError, match="measures the runs otherwise"):
        study.assessments(Spec(settling_time=0.2, horizon=T))
    kept = monte_carlo(DESIGN, stages[:3], Step(1.0), seed=2, keep_responses=True)
    other = Spec(settling_time=0.2, error=0.02, horizon=T)
    direct = monte_carlo(DESIGN.replace(spec=other), stages[:3], Step(1.0), seed=2)
    for a, b in zip(kept.assessments(other), direct.assessments(), strict=True):
        assert a.outcome == b.outcome and a.missed == b.missed
        assert a.metrics["settling_time_s"] == pytest.approx(b.metrics["settling_time_s"],
                                                             rel=1e-12)


def test_continuous_trigger_and_disturbance_assess_through_simulate(stages):
    from piezo_control import Sine

    d = DESIGN.replace(trigger="continuous")
    mc = monte_carlo(d, stages[:2], Step(1.0), seed=0)
    for a, st in zip(mc.assessments(), stages[:2], strict=True):
        r = simulate(d, Step(1.0), T, stage=st)
        assert a.metrics["settling_time_s"] == pytest.approx(
            _reference_metrics(r, SPEC)[0], rel=1e-9)
    dist = DESIGN.replace(disturbance=Sine(0.05, 20.0))
    mc = monte_carlo(dist, stages[:2], Step(1.0), seed=0)
    r = simulate(dist, Step(1.0), T, stage=stages[1])
    assert mc.assessments()[1].metrics["error_um"] == pytest.approx(
        _reference_metrics(r, SPEC)[1], rel=1e-9)


def test_design_form_refuses_what_the_design_holds(stages):
    with pytest.raises(TypeError, match="controller.*from the design"):
        monte_carlo(DESIGN, stages, Step(1.0), controller=ETSMC())
    with pytest.raises(TypeError, match="needs `T=`"):
        monte_carlo(Design(), stages, Step(1.0))
    with pytest.raises(TypeError, match="needs `model=`"):
        monte_carlo(stages, Step(1.0), 0.1)
    with pytest.raises(ValueError, match="settling deadline"):
        monte_carlo(DESIGN, stages, Step(1.0), 0.2)
    with pytest.raises(ValueError, match="band_fraction"):
        monte_carlo(stages, Step(1.0), T, model=PZS001, spec=SPEC, band_fraction=0.05)
    with pytest.raises(ValueError, match="no spec"):
        monte_carlo(Design(), stages[:1], Step(1.0), 0.05).assessments()


def test_plot_marks_the_spec_and_the_worst_runs(study):
    import matplotlib.pyplot as plt

    fig = study.plot(worst=2)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any("deadline 0.25 s" in x for x in labels)
    assert any("error limit 0.02" in x for x in labels)
    assert [f"run {i} (worst)" for i in study.worst_runs(2)] == \
        [x for x in labels if x.endswith("(worst)")]
    assert "meets the spec on" in ax.get_title()
    plt.close(fig)


# ---------------------------------------------------------------- parallel_map
def _double(chunk, k=2):
    return [k * x for x in chunk]


def test_parallel_map_order_chunks_progress_and_failures():
    seen = []
    with concurrent.futures.ThreadPoolExecutor(3) as ex:
        parts = parallel_map(_double, range(10), executor=ex, chunksize=3, args=(3,),
                             progress=seen.append)
    assert parts == [[0, 3, 6], [9, 12, 15], [18, 21, 24], [27]]
    assert sorted(seen) == [1, 3, 3, 3]

    def bad(chunk):
        if 4 in chunk:
            raise ValueError("no four")
        return chunk

    assert parallel_map(bad, range(6), chunksize=2,
                        on_error=lambda exc, c: [error_message(exc)] * len(c)) == \
        [[0, 1], [2, 3], ["ValueError: no four"] * 2]
    with pytest.raises(ValueError, match=r"runs in \[4, 6\): no four"):
        parallel_map(bad, range(6), chunksize=2)
    with pytest.raises(TypeError, match="on_error"):
        parallel_map(bad, range(6), on_error="ignore")


def test_parallel_map_keyboard_interrupt_cancels_pending_chunks():
    calls, gate = [], threading.Event()

    def fn(chunk):
        calls.append(chunk[0])
        if chunk[0] == 0:
            raise KeyboardInterrupt
        gate.wait(5)
        return chunk

    with concurrent.futures.ThreadPoolExecutor(1) as ex:
        with pytest.raises(KeyboardInterrupt):
            parallel_map(fn, range(6), executor=ex, chunksize=1)
        gate.set()
    assert len(calls) < 6


def test_compare_reports_a_baseline_that_cannot_run_on_the_model():
    # the identified stage of the bundled record: the PID's inverse of its hysteresis does
    # not exist (the loop's slope exceeds P), so that baseline fails to run; the others run
    from piezo_control import BoucWenParams, Design, Spec, Step, compare
    from piezo_control.model.params import ETSMC as _ETSMC

    model = BoucWenParams(M=0.001931, B=0.5549, K=58.88, P=0.3186, alpha=0.5958,
                          beta=0.0008164, gamma=3.28e-05)
    d = Design(model=model, controller=_ETSMC(c1=30.0, Ks=1500.0, sigma=0.5, mu=300.0))
    cmp = compare([d], Step(1.0), 0.5, spec=Spec(settling_time=0.3, error=0.05))
    assert set(cmp.failed) == {"PID + inverse"}
    assert "cannot be inverted" in cmp.failed["PID + inverse"]
    assert "PID + inverse: failed to run" in str(cmp)
    assert len(cmp.rows) == 3 and cmp.as_dict()["failed_to_run"] == cmp.failed
