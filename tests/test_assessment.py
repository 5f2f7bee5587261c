"""The one assessment of a run against a Spec: independent recomputation, vocabulary, rates."""

import math

import numpy as np
import pytest

from piezo_control import ETSMC, PZS001, Design, Spec, Step, simulate
from piezo_control.studies.assessment import assess, failed_to_run, pass_rate, wilson_interval

DESIGN = Design(controller=ETSMC(c1=30.0, Ks=1500.0, sigma=0.5, mu=300.0))


@pytest.fixture(scope="module")
def run():
    return simulate(DESIGN, Step(1.0), 0.8)


def _by_hand(r, spec):
    """The metrics recomputed from the response with plain loops (not tune_metrics)."""
    t, e = np.asarray(r.time), np.asarray(r.output("e"))
    band = spec.band_fraction * 1.0
    last_out = 0.0
    for ti, ei in zip(t, e, strict=True):
        if abs(ei) > band:
            last_out = ti
    # the settling time: the first sample after the last one outside the band
    idx = int(np.searchsorted(t, last_out, side="right"))
    settle = t[idx] if idx < t.size else math.inf
    win = [abs(ei) for ti, ei in zip(t, e, strict=True) if ti >= spec.window_start]
    return settle, max(win), len(r.t_events) / t[-1], max(r.u_events), min(r.u_events)


def test_metrics_match_an_independent_recomputation(run):
    spec = Spec(settling_time=0.3, error=0.01, updates_per_s=5000, u_min=-1e3, u_max=1e3)
    a = assess(run, spec)
    settle, err, rate, umax, umin = _by_hand(run, spec)
    assert a.metrics["settling_time_s"] == pytest.approx(settle, abs=2e-4)
    assert a.metrics["error_um"] == err
    assert a.metrics["updates_per_s"] == pytest.approx(rate, rel=1e-12)
    assert a.metrics["u_max_V"] == umax and a.metrics["u_min_V"] == umin
    assert a.outcome == "meets" and a.meets and a.missed == () and a.ran


def test_each_missed_constraint_is_named_with_value_and_limit(run):
    settle, err, rate, umax, _ = _by_hand(run, Spec(settling_time=0.3))
    a = assess(run, Spec(settling_time=0.05, error=err / 2, updates_per_s=rate / 2,
                         u_max=umax / 2))
    assert a.outcome == "misses"
    assert set(a.missed) == {"settling_time", "error", "updates_per_s", "u_max"}
    text = a.describe()
    assert text.startswith("misses: settling ") and "> 0.05 s" in text
    assert f"> {err / 2:.4g} µm" in text and "updates" in text and "highest command" in text


def test_a_diverged_run_misses_with_its_reason():
    stage = PZS001.replace(P=1.3 * PZS001.P)
    r = simulate(Design(), Step(1.0), 2.0, stage=stage)
    assert not r.success
    a = assess(r, Spec(settling_time=0.5, error=0.01))
    assert a.ran and a.outcome == "misses" and a.stopped == r.status_name
    assert a.describe().startswith(f"misses ({r.status_name}: ")
    assert set(a.missed) == {"settling_time", "error"}


def test_failed_to_run_and_as_dict():
    a = failed_to_run(Spec(error=0.01), "the engine refused the stage")
    assert a.outcome == "failed to run" and not a.meets
    assert a.describe() == "failed to run: the engine refused the stage"
    d = a.as_dict()
    assert d["outcome"] == "failed to run" and d["metrics"]["error_um"] is None


@pytest.mark.parametrize("k, n, lo, hi", [
    (0, 10, 0.0, 0.2775), (5, 10, 0.2366, 0.7634), (10, 10, 0.7225, 1.0),
    (81, 263, 0.2553, 0.3662),
])
def test_wilson_interval_against_published_values(k, n, lo, hi):
    a, b = wilson_interval(k, n)
    assert a == pytest.approx(lo, abs=1e-4) and b == pytest.approx(hi, abs=1e-4)


def test_pass_rate_counts_and_worst_runs(run):
    spec = Spec(settling_time=0.3, error=0.01)
    good = assess(run, spec)
    bad = assess(run, Spec(settling_time=0.3, error=good.metrics["error_um"] / 2))
    stopped = assess(simulate(Design(), Step(1.0), 2.0, stage=PZS001.replace(P=1.3 * PZS001.P)),
                     spec)
    pr = pass_rate([good, bad, stopped, failed_to_run(spec, "no")])
    assert (pr.n, pr.passed, pr.failed_to_run) == (4, 1, 1)
    assert pr.missed["stopped"] == 1 and pr.missed["error"] == 3
    assert pr.worst["error"][1] == math.inf and pr.worst["error"][0] in (2, 3)
    assert pr.interval == wilson_interval(1, 4)
    assert "meets the spec on 1 of 4 runs (25.0 %" in pr.describe()


@pytest.mark.parametrize("k, n", [(0, 1), (3, 7), (287, 300), (1000, 1000), (12, 5000)])
def test_wilson_interval_against_scipy(k, n):
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    a, b = wilson_interval(k, n)
    assert a == pytest.approx(ci.low, abs=1e-12) and b == pytest.approx(ci.high, abs=1e-12)
