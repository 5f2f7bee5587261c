"""Metric definitions on synthetic signals with known answers."""

import math

import numpy as np
import pytest

from piezo_control import (
    Step,
    event_metrics,
    response_metrics,
    settling_time,
    simulate,
    steady_state_error,
)


def test_settling_time_of_exponential_and_oscillation():
    t = np.linspace(0, 20, 20001)
    assert settling_time(t, np.exp(-0.5 * t), 0.02) == pytest.approx(math.log(50) / 0.5,
                                                                      abs=1e-6)
    # a decaying oscillation: settles at the last time its envelope-crossing peak exceeds
    e = np.exp(-t) * np.cos(10 * t)
    ts = settling_time(t, e, 0.1)
    assert np.all(np.abs(e[t > ts + 1e-3]) <= 0.1)
    assert np.abs(e[(t < ts) & (t > ts - 0.2)]).max() > 0.1 * 0.99
    assert settling_time(t, 0.01 * np.ones_like(t), 0.02) == 0.0
    assert math.isinf(settling_time(t, np.where(t > 19.99, 1.0, 0.0), 0.5))


def test_steady_state_error_window():
    t = np.linspace(0, 10, 1001)
    e = np.where(t < 8.5, 1.0, 0.01) * np.sign(np.sin(7 * t) + 0.1)
    assert steady_state_error(t, e, 1.0) == pytest.approx(0.01)
    assert steady_state_error(t, e, 2.0) == pytest.approx(1.0)


def test_event_metrics():
    m = event_metrics([0.0, 0.1, 0.15, 0.45])
    assert m["events"] == 4
    assert m["inter_event_min_s"] == pytest.approx(0.05)
    assert m["inter_event_max_s"] == pytest.approx(0.3)
    assert event_metrics([0.0])["inter_event_min_s"] is None


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: settling_time([0, 1], [0, 1, 2], 0.1), "same length"),
        (lambda: settling_time([0, 0], [1, 1], 0.1), "increasing"),
        (lambda: settling_time([0, 1], [1, 1], -1), "band"),
        (lambda: settling_time([0, 1], [np.nan, 1], 1), "finite"),
        (lambda: steady_state_error([0, 1], [1, 1], 0), "window"),
        (lambda: event_metrics([]), "non-empty"),
        (lambda: event_metrics([1.0, 0.5]), "non-decreasing"),
        (lambda: event_metrics([0.0, np.nan]), "t_events"),
        (lambda: event_metrics([[0.0, 1.0]]), "1-D"),
        (lambda: steady_state_error([0, 1], [1, 1], np.nan), "window"),
        (lambda: settling_time([0, 1], [1, 1], np.inf), "band"),
    ],
)
def test_metric_validation(call, match):
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.parametrize(
    "call, exc, match",
    [
        (lambda r: response_metrics("x"), TypeError, "resp"),
        (lambda r: response_metrics(r, band_fraction=0.0), ValueError, "band_fraction"),
        (lambda r: response_metrics(r, window=np.nan), ValueError, "window"),
        (lambda r: response_metrics(simulate(Step(0.0), 0.01)), ValueError, "amplitude"),
        (lambda r: event_metrics(["0", "1"]), TypeError, "t_events"),
        (lambda r: settling_time(["a", "b"], [1, 1], 0.1), TypeError, "`t`"),
        (lambda r: settling_time([0, 1], [1, 1], "0.1"), TypeError, "band"),
    ],
)
def test_bad_input_is_refused_naming_the_argument(call, exc, match):
    r = simulate(Step(1.0), 0.01)
    with pytest.raises(exc, match=match):
        call(r)


def test_response_metrics_on_a_simulation():
    r = simulate(Step(2.0), 1.0)
    m = response_metrics(r)
    e = r.output("e")
    assert m["events"] == r.n_events
    assert m["steady_state_error"] == pytest.approx(np.max(np.abs(e[r.time >= 0.0])))
    assert m["settling_time_s"] is None  # 1 s is far too short for a 2 % band
    assert m["success"] is True


def test_response_metrics_says_when_the_window_is_the_whole_run():
    from piezo_control import Step, response_metrics, simulate

    short = response_metrics(simulate(Step(1.0), 0.5))
    assert short["steady_state_is_whole_run"] and short["steady_state_window_s"] == 0.5
    long = response_metrics(simulate(Step(1.0), 1.5), window=1.0)
    assert not long["steady_state_is_whole_run"] and long["steady_state_window_s"] == 1.0


# -- chattering and offset metrics --------------------------------------------------------

from piezo_control import Sine  # noqa: E402
from piezo_control.analysis.metrics import (  # noqa: E402
    limit_cycle_amplitude,
    long_run_bias,
    switching_frequency,
    update_rate,
    voltage_variation_rate,
)


def test_long_run_bias_of_an_offset_sinusoid():
    A, b, f, W = 2e-3, -4e-4, 37.3, 2.0
    t = np.arange(100001) * 1e-4                          # 10 s
    e = b + A * np.sin(2 * np.pi * f * t + 0.4)
    bias, err = long_run_bias(t, e, W)
    # |(1/W) ∫ A sin| over any window W is at most A / (π f W)
    assert abs(bias - b) <= A / (np.pi * f * W)
    assert err <= A / (np.pi * f * W / 10)                # per-batch bound, 10 batches
    # an exact number of periods: the trapezoidal mean is exact
    t2 = np.linspace(0.0, 1.0, 10001)
    assert long_run_bias(t2, b + A * np.cos(2 * np.pi * 20 * t2), 1.0)[0] == \
        pytest.approx(b, abs=1e-15)
    # a non-uniform grid: the same mean
    tn = np.sort(np.concatenate([t2, np.random.default_rng(0).uniform(0, 1, 3000)]))
    assert long_run_bias(tn, b + A * np.cos(2 * np.pi * 20 * tn), 1.0)[0] == \
        pytest.approx(b, abs=2e-6 * A)


def test_bias_standard_error_matches_the_scatter_of_white_noise():
    # iid noise of std σ: the mean of N samples has variance ≈ σ²/N; the batch-means error
    # must estimate it (checked on average over many seeds, and against the seeds' scatter)
    sigma, n = 1e-3, 2001
    t = np.linspace(0.0, 1.0, n)
    rng = np.random.default_rng(1)
    out = np.array([long_run_bias(t, 0.5 + sigma * rng.standard_normal(n), 1.0)
                    for _ in range(300)])
    assert np.mean(out[:, 1] ** 2) == pytest.approx(sigma ** 2 / n, rel=0.12)
    assert np.var(out[:, 0]) == pytest.approx(sigma ** 2 / n, rel=0.2)
    assert np.mean(out[:, 0]) == pytest.approx(0.5, abs=4 * sigma / np.sqrt(n * 300))


def test_limit_cycle_amplitude_of_a_sampled_sinusoid():
    A, w, dt = 3.0, 2 * np.pi * 45.0, 1e-3
    t = np.arange(5001) * dt
    x = 7.0 + A * np.sin(w * t + 0.3)
    got = limit_cycle_amplitude(t, x, 1.0)
    assert A * np.cos(w * dt / 2) - 1e-12 <= got <= A          # the documented bound
    # with the samples at the peaks merged in, exact (non-decreasing times are accepted)
    tp = (np.pi / 2 - 0.3 + np.pi * np.arange(1, 450)) / w
    tm = np.concatenate([t, tp])
    o = np.argsort(tm)
    xm = np.concatenate([x, 7.0 + A * np.sin(w * tp + 0.3)])[o]
    assert limit_cycle_amplitude(tm[o], xm, 1.0) == pytest.approx(A, rel=1e-12)
    # only the final window counts
    x2 = np.where(t < 4.0, 100.0 * np.sin(w * t), x)
    assert limit_cycle_amplitude(t, x2, 0.9) == pytest.approx(got, rel=1e-3)


def test_switching_frequency_counts_the_zeros_of_a_sinusoid():
    w, phi = 2 * np.pi * 13.0, 0.7
    t = np.linspace(0.0, 2.0, 200001)
    s = np.sin(w * t + phi)
    a, b = 0.31, 1.87
    k = np.arange(0, 100)
    zeros = (k * np.pi - phi) / w
    expected = np.count_nonzero((zeros > a) & (zeros < b)) / (b - a)
    assert switching_frequency(t, s, start=a, end=b) == pytest.approx(expected, abs=1e-9)
    assert switching_frequency(t, s) == pytest.approx(2 * 13.0, abs=1 / 2.0)
    # exact zeros are skipped, not counted twice
    assert switching_frequency([0, 1, 2, 3], [1.0, 0.0, -1.0, -1.0]) == pytest.approx(1 / 3)


def test_update_rate_and_voltage_variation_rate_closed_forms():
    h = 2.5e-4
    te = np.arange(8001) * h                                   # 2 s at 4 kHz
    a, b = 0.3337, 1.9
    expected = (np.ceil(b / h - 1e-9) - np.ceil(a / h - 1e-9)) / (b - a)
    assert update_rate(te, start=a, end=b) == pytest.approx(expected, rel=1e-12)
    assert update_rate(te, end=2.0) == pytest.approx(4000.0)
    # u = A sin(ω t) sampled finely: total variation 4 A per period → 2 A ω / π per second
    A, w = 1.5, 2 * np.pi * 5.0
    u = A * np.sin(w * te)
    # (the half-open [0, end) must hold the last sample; the sampled peaks lose at most
    # 2 A (1 - cos(ω h / 2)) each)
    end = 2.0 + h / 2
    tv = voltage_variation_rate(te, u, end=end) * end
    assert 0 <= 4 * A * 10 - tv <= 20 * 2 * A * (1 - np.cos(w * h / 2)) + 1e-12
    # the jump from u(0⁻) counts at t = 0
    assert voltage_variation_rate([0.0, 1.0], [2.0, 2.0], end=2.0, u0=-1.0) == 1.5


@pytest.mark.parametrize("call, exc, match", [
    (lambda: long_run_bias([0, 1, 2], [0, 1, 2], 1.0), ValueError, "batch"),
    (lambda: long_run_bias(np.arange(50.0), np.ones(50), 10, batches=1), ValueError,
     "batches"),
    (lambda: long_run_bias(np.arange(50.0), np.ones(50), 10, batches=2.5), TypeError,
     "batches"),
    (lambda: long_run_bias(np.arange(50.0), np.ones(50), -1), ValueError, "window"),
    (lambda: limit_cycle_amplitude([0, 1], [0, np.nan]), ValueError, "finite"),
    (lambda: limit_cycle_amplitude([1, 0], [0, 1]), ValueError, "non-decreasing"),
    (lambda: switching_frequency([0, 1], [1, -1], start=1, end=1), ValueError, "empty"),
    (lambda: switching_frequency([0, 1], [1, "a"]), TypeError, "`s`"),
    (lambda: update_rate([], end=1), ValueError, "non-empty"),
    (lambda: update_rate([0, 1], end=np.inf), ValueError, "end"),
    (lambda: voltage_variation_rate([0, 1], [1, 2, 3]), ValueError, "one shape"),
    (lambda: voltage_variation_rate([0, 1], [1, 2], u0=np.nan), ValueError, "u0"),
])
def test_chattering_metric_validation(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


@pytest.mark.parametrize("ref, trigger, bias", [
    pytest.param(Step(1.0), "continuous", -4.27e-4,   # the independent review's 40 s figures
                 marks=pytest.mark.slow),
    pytest.param(Sine(1.0, 1.0), "continuous", 1.72e-4, marks=pytest.mark.slow),
    (Step(1.0), "periodic", -9.78e-4),        # checked every 1e-4 s: a larger offset
])
def test_long_run_bias_of_the_paper_loop(ref, trigger, bias):
    kw = {"trigger": "periodic", "dt": 1e-4} if trigger == "periodic" else {}
    r = simulate(ref, 40.0, **kw)
    m = response_metrics(r, window=5.0)
    assert m["bias"] == pytest.approx(bias, abs=5e-7)       # half a unit of the last digit
    assert m["bias_stderr"] < 1e-3 * abs(m["bias"])          # resolved: a constant offset
    t, e, s = r.time, r.output("e"), r.output("s")
    last = t >= 35.0
    # second path: the plain mean of the samples
    assert np.mean(e[last]) == pytest.approx(m["bias"], rel=1e-3)
    # the rates, recounted from the event record by hand
    ts, T = m["settling_time_s"], r.t_final
    assert 2.0 < ts < 8.0
    te, se, ue = r.t_events, r.s_events, r.u_events
    assert m["updates_per_s"] == pytest.approx(np.count_nonzero(te < T) / T)
    after = (te >= ts) & (te < T)
    assert m["updates_per_s_settled"] == pytest.approx(after.sum() / (T - ts))
    sg = np.sign(se[after])
    flips = sum(1 for i in range(sg.size - 1) if sg[i] != sg[i + 1])
    assert m["switching_per_s"] == pytest.approx(flips / (T - ts))
    i0 = int(np.argmax(after))
    tv = sum(abs(ue[i] - ue[i - 1]) for i in range(i0, ue.size) if te[i] < T)
    assert m["du_per_s_settled"] == pytest.approx(tv / (T - ts))
    assert m["limit_cycle_s"] >= np.ptp(s[last]) / 2 > 0.9 * m["limit_cycle_s"]
    assert m["limit_cycle_e"] >= np.ptp(e[last]) / 2
    assert m["limit_cycle_e"] < 0.02 * abs(m["bias"])        # the offset dominates


def test_chattering_metrics_of_a_loop_without_sliding_variable():
    from piezo_control import PIDInverse

    r = simulate(Step(1.0), 0.3, controller=PIDInverse(dt=1e-4), trigger="periodic", dt=1e-4)
    m = response_metrics(r, window=0.1)
    assert m["limit_cycle_s"] is None and m["switching_per_s"] is None
    assert m["max_abs_s_last_window"] is None
    assert m["updates_per_s"] == pytest.approx(1e4)          # 3000 samples in [0, 0.3)
    sel = r.time >= 0.3 - 0.1 - 1e-12
    assert m["bias"] == pytest.approx(np.trapezoid(r.output("e")[sel], r.time[sel]) / 0.1,
                                      rel=1e-6)
