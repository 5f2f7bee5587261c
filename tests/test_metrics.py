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
