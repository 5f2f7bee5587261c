"""A time limit on a study (max_wall): the runs not started are reported, never dropped."""

import concurrent.futures
import time

import numpy as np
import pytest

from piezo_control import ETSMC, PZS001, Design, Spec, Step, monte_carlo
from piezo_control.cli import main
from piezo_control.studies.parallel import TimeLimit, parallel_map


def slow_sum(chunk):
    time.sleep(0.02)
    return sum(chunk)


def as_failed(exc, chunk):
    return ("failed", type(exc).__name__, str(exc), len(chunk))


def test_serial_chunks_after_the_limit_are_failed_with_time_limit():
    out = parallel_map(slow_sum, range(10), chunksize=1, max_wall=1e-9, on_error=as_failed)
    assert len(out) == 10
    assert all(o[:2] == ("failed", "TimeLimit") and o[3] == 1 for o in out)
    assert "stopped at the time limit" in out[0][2] and "runs [0, 1)" in out[0][2]


def test_a_generous_limit_changes_nothing():
    items = list(range(23))
    assert parallel_map(slow_sum, items, chunksize=4, max_wall=1e6) == \
        [sum(items[i:i + 4]) for i in range(0, 23, 4)]


def test_on_an_executor_the_unfinished_chunks_are_cancelled_and_failed():
    with concurrent.futures.ThreadPoolExecutor(max_workers=1) as ex:
        out = parallel_map(slow_sum, range(8), executor=ex, chunksize=1, max_wall=1e-9,
                           on_error=as_failed)
    # every chunk is accounted for: a result or a TimeLimit failure, in the items' order
    assert len(out) == 8
    for i, o in enumerate(out):
        assert o == i or (o[:2] == ("failed", "TimeLimit") and f"runs [{i}, {i + 1})" in o[2])
    assert any(isinstance(o, tuple) for o in out)


def test_with_raise_the_time_limit_propagates():
    with pytest.raises(TimeLimit, match="time limit"):
        parallel_map(slow_sum, range(3), chunksize=1, max_wall=1e-9)


@pytest.mark.parametrize("bad", [0, -1.0, float("nan")])
def test_a_bad_limit_is_refused_by_name(bad):
    with pytest.raises(ValueError, match="max_wall"):
        parallel_map(sum, [1], max_wall=bad)


def test_monte_carlo_reports_runs_stopped_at_the_limit():
    d = Design(controller=ETSMC(c1=30, Ks=1500, sigma=0.5, mu=300),
               spec=Spec(settling_time=0.1, error=0.05, horizon=0.2))
    stages = [PZS001] * 6
    mc = monte_carlo(d, stages, Step(1.0), seed=1, max_wall=1e-9)
    assert not mc.metrics["success"].any()
    assert all("stopped at the time limit" in m for m in mc.messages)
    rate = mc.pass_rate()
    assert rate.n == 6 and rate.passed == 0 and rate.failed_to_run == 6
    full = monte_carlo(d, stages, Step(1.0), seed=1, max_wall=1e6)
    ref = monte_carlo(d, stages, Step(1.0), seed=1)
    assert np.array_equal(full.metrics["events"], ref.metrics["events"])


def test_cli_robustness_max_wall(tmp_path, capsys):
    out = tmp_path / "rob"
    code = main(["robustness", "--box", "0.05", "--n", "4", "--horizon", "0.05",
                 "--seed", "1", "--max-wall", "1e-9", "--out", str(out)])
    text = capsys.readouterr()
    assert code in (0, 1), text.err
    assert "time limit" in (out / "robustness.md").read_text(encoding="utf-8") + text.out
