"""Monte Carlo studies: stage populations, metrics against the scalar engine, executors.

The executors are real: a spawn process pool and a two-process Dask LocalCluster.
"""

import concurrent.futures
import math
import multiprocessing

import matplotlib
import numpy as np
import pytest

from piezo_control import (
    PZS001,
    FunctionReference,
    Step,
    response_metrics,
    simulate,
    simulate_many,
)
from piezo_control.model.uncertainty import perturbed
from piezo_control.sensing.sensor import run_seed
from piezo_control.studies.montecarlo import METRICS, monte_carlo

matplotlib.use("Agg")
REL = {"P": 0.1, "alpha": 0.1, "beta": 0.1, "gamma": 0.1, "M": 0.1, "B": 0.1}


# ---------------------------------------------------------------- perturbed
def test_perturbed_uniform_is_reproducible_and_in_the_box():
    a = perturbed(PZS001, REL, 50, seed=3)
    b = perturbed(PZS001, REL, 50, seed=3)
    assert a == b and a != perturbed(PZS001, REL, 50, seed=4)
    assert len(a) == 50 and a.rejected == 0 and a.kind == "uniform"
    for name, r in REL.items():
        x = np.array([getattr(s, name) for s in a]) / getattr(PZS001, name)
        assert np.all((x >= 1 - r) & (x <= 1 + r)) and x.min() < 1 - r / 2 < 1 + r / 2 < x.max()
    assert all(s.K == PZS001.K for s in a)


def test_perturbed_normal_rejects_and_counts_invalid_draws():
    st = perturbed(PZS001, {"P": 1.0}, 200, seed=0, kind="normal")
    assert len(st) == 200 and all(s.P > 0 for s in st)
    # P/P0 = 1 + N(0,1) <= 0 with probability Phi(-1) ~ 16 %: rejected and counted
    assert 15 < st.rejected < 70
    x = np.array([s.P for s in perturbed(PZS001, {"P": 0.05}, 2000, seed=1, kind="normal")])
    assert abs(x.std() / PZS001.P - 0.05) < 0.005


def test_perturbed_corners():
    st = perturbed(PZS001, {"P": 0.1, "M": 0.2}, seed=None, kind="corners")
    got = sorted((round(s.P / PZS001.P, 12), round(s.M / PZS001.M, 12)) for s in st)
    assert got == [(0.9, 0.8), (0.9, 1.2), (1.1, 0.8), (1.1, 1.2)]
    assert len(perturbed(PZS001, {"B": 2.0}, 2, seed=0, kind="corners")) == 1  # B < 0 left out
    with pytest.raises(ValueError, match="2\\*\\*2"):
        perturbed(PZS001, {"P": 0.1, "M": 0.2}, 3, seed=0, kind="corners")


@pytest.mark.parametrize("kw, exc, match", [
    ({"rel": {"Q": 0.1}, "n": 2}, ValueError, "unknown parameter 'Q'"),
    ({"rel": {"P": -0.1}, "n": 2}, ValueError, "rel\\['P'\\]"),
    ({"rel": {"P": 0.1}}, ValueError, "`n` is required"),
    ({"rel": [0.1], "n": 2}, TypeError, "rel"),
    ({"rel": {"P": 0.1}, "n": 2, "kind": "box"}, ValueError, "kind"),
    ({"rel": dict.fromkeys("MBKP", 50.0) | dict.fromkeys(("alpha", "beta"), 50.0),
      "n": 3, "kind": "normal"}, ValueError, "too wide"),
])
def test_perturbed_refuses_bad_input(kw, exc, match):
    with pytest.raises(exc, match=match):
        perturbed(PZS001, seed=0, **kw)


# ---------------------------------------------------------------- metrics
def test_periodic_metrics_equal_those_of_the_scalar_engine():
    st = perturbed(PZS001, REL, 6, seed=11)
    T = 1.5
    mc = monte_carlo(st, Step(1.0), T, model=PZS001, seed=1)
    assert 0 < mc.metrics["success"].sum() < len(st), "want both outcomes in the study"
    for i, s in enumerate(st):
        r = simulate(Step(1.0), T, params=s, model=PZS001, trigger="periodic", dt=1e-4)
        assert mc.metrics["status"][i] == r.status and mc.messages[i] == r.message
        assert mc.metrics["events"][i] == r.n_events
        assert mc.metrics["max_abs_u"][i] == np.max(np.abs(r.u_events))
        if not r.success:
            assert math.isnan(mc.metrics["steady_state_error"][i])
            continue
        rm = response_metrics(r)
        ts = mc.metrics["settling_time_s"][i]
        assert (rm["settling_time_s"] is None and ts == math.inf) or ts == rm["settling_time_s"]
        assert mc.metrics["steady_state_error"][i] == rm["steady_state_error"]
        e = r.output("e")
        assert mc.metrics["bias"][i] == pytest.approx(np.mean(e[r.time >= 0.8 * T]), abs=1e-12)
        assert mc.metrics["updates_per_s"][i] == r.n_events / T


def test_a_settling_run_is_measured_as_settling_time_does():
    # a slow smooth reference a perfect model tracks: the settling time is finite
    st = [PZS001, PZS001.replace(P=PZS001.P * 1.02)]
    ref = Step(0.2)
    mc = monte_carlo(st, ref, 1.2, model=None, dt=2e-4, seed=0)
    for i, s in enumerate(st):
        r = simulate(ref, 1.2, params=s, trigger="periodic", dt=2e-4)
        rm = response_metrics(r)
        want = math.inf if rm["settling_time_s"] is None else rm["settling_time_s"]
        assert mc.metrics["settling_time_s"][i] == want
        assert mc.metrics["steady_state_error"][i] == rm["steady_state_error"]


def _one(t):
    return np.ones_like(t)


def _zero(t):
    return np.zeros_like(t)


def test_continuous_trigger_runs_through_simulate_and_failures_are_recorded():
    st = perturbed(PZS001, {"P": 0.05}, 2, seed=2)
    mc = monte_carlo(st, Step(1.0), 0.1, model=PZS001, trigger="continuous", seed=0)
    for i, s in enumerate(st):
        r = simulate(Step(1.0), 0.1, params=s, model=PZS001)
        assert mc.metrics["events"][i] == r.n_events
        assert mc.metrics["steady_state_error"][i] == response_metrics(
            r, window=1.0)["steady_state_error"]
    bad = monte_carlo(st, FunctionReference(_one, _zero, _zero), 0.1, model=PZS001,
                      trigger="continuous", seed=0)
    assert not bad.metrics["success"].any() and list(bad.metrics["status"]) == [-1, -1]
    assert [f["index"] for f in bad.failures] == [0, 1]
    assert "derivative" in bad.failures[0]["message"]


def test_summary_pandas_plot_and_failures():
    st = perturbed(PZS001, REL, 8, seed=11)
    mc = monte_carlo(st, Step(1.0), 1.0, model=PZS001, seed=5)
    s = mc.summary()
    ok = mc.metrics["success"]
    assert s["runs"] == 8 and s["failure_rate"] == pytest.approx(1 - ok.mean())
    assert s["divergence_rate"] == pytest.approx(np.mean(mc.metrics["status"] == 4))
    w = s["worst"]["index"]
    assert ok[w] and mc.metrics["steady_state_error"][w] == np.max(
        mc.metrics["steady_state_error"][ok])
    assert s["metrics"]["events"]["min"] <= s["metrics"]["events"]["q50"]
    assert {f["index"] for f in mc.failures} == set(np.flatnonzero(~ok).tolist())
    assert all(f["status_name"] in ("diverged", "stalled") for f in mc.failures)
    df = mc.to_pandas()
    assert list(df.columns[:len(METRICS)]) == list(METRICS) and len(df) == 8
    assert df["P"].tolist() == [p.P for p in st]
    fig = mc.plot()
    assert len(fig.axes) == 4
    matplotlib.pyplot.close(fig)
    assert run_seed(5, 2) == mc.run_seed(2) != mc.run_seed(3)


def test_monte_carlo_refuses_bad_input():
    with pytest.raises(TypeError, match=r"plants\[1\]"):
        monte_carlo([PZS001, 1.0], Step(1.0), 0.1, model=PZS001)
    with pytest.raises(ValueError, match="trigger"):
        monte_carlo([PZS001], Step(1.0), 0.1, model=PZS001, trigger="event")
    with pytest.raises(TypeError, match="executor"):
        monte_carlo([PZS001], Step(1.0), 0.1, model=PZS001, executor=4)
    with pytest.raises(ValueError, match="chunksize"):
        monte_carlo([PZS001], Step(1.0), 0.1, model=PZS001, chunksize=0)


# ---------------------------------------------------------------- executors
@pytest.fixture(scope="module")
def dask_executor():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        yield client.get_executor()


def _same(a, b):
    for k in METRICS:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k])
    np.testing.assert_array_equal(a.e_grid, b.e_grid)
    assert a.messages == b.messages


@pytest.mark.slow  # long end to end: CI's second step (pytest -m slow)
def test_results_identical_serial_process_pool_and_dask(dask_executor):
    st = perturbed(PZS001, REL, 7, seed=21)
    args = (st, Step(1.0), 0.6)
    serial = monte_carlo(*args, model=PZS001, seed=9)
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=ctx) as pool:
        _same(serial, monte_carlo(*args, model=PZS001, seed=9, executor=pool))
        _same(serial, monte_carlo(*args, model=PZS001, seed=9, executor=pool, chunksize=3))
    _same(serial, monte_carlo(*args, model=PZS001, seed=9, executor=dask_executor,
                              chunksize=2))
    _same(serial, monte_carlo(*args, model=PZS001, seed=9, chunksize=1))
    cont = monte_carlo(st[:3], Step(1.0), 0.05, model=PZS001, trigger="continuous", seed=9)
    _same(cont, monte_carlo(st[:3], Step(1.0), 0.05, model=PZS001, trigger="continuous",
                            seed=9, executor=dask_executor))


@pytest.mark.slow  # long end to end: CI's second step (pytest -m slow)
def test_simulate_many_on_dask(dask_executor):
    runs = [{"reference": Step(1.0), "T": 0.05, "params": p}
            for p in perturbed(PZS001, {"P": 0.1}, 3, seed=0)]
    serial = simulate_many(runs)
    remote = simulate_many(runs, executor=dask_executor, chunksize=1)
    for a, b in zip(serial, remote, strict=True):
        np.testing.assert_array_equal(a.outputs, b.outputs)
        np.testing.assert_array_equal(a.t_events, b.t_events)


def test_keep_responses_and_progress(capsys):
    st = perturbed(PZS001, {"P": 0.1}, 3, seed=0)
    mc = monte_carlo(st, Step(1.0), 0.05, model=PZS001, keep_responses=True, progress=True,
                     chunksize=2)
    assert "monte carlo: 3/3 runs" in capsys.readouterr().err
    for s, r in zip(st, mc.responses, strict=True):
        ref = simulate(Step(1.0), 0.05, params=s, model=PZS001, trigger="periodic", dt=1e-4)
        np.testing.assert_array_equal(r.output("y"), ref.output("y"))


def test_sensor_and_lag_runs_are_the_simulate_runs_with_derived_seeds():
    from piezo_control import ETSMC, Actuator, Sensor, simulate

    st = perturbed(PZS001, {"P": 0.005, "alpha": 0.05}, 3, seed=4)
    sen = Sensor(noise_std=1e-3, velocity="observer")
    act = Actuator(tau=1e-4, u_min=0.0, u_max=150.0)
    c = ETSMC(c1=40.0, Ks=120.0, sigma=0.5, mu=10.0, L=5.0)
    mc = monte_carlo(st, Step(1.0), 0.1, model=PZS001, controller=c, actuator=act,
                     sensor=sen, seed=9, keep_responses=True)
    for i, stage in enumerate(st):
        r = simulate(Step(1.0), 0.1, params=stage, model=PZS001, controller=c, actuator=act,
                     sensor=sen.replace(seed=run_seed(9, i)), trigger="periodic", dt=1e-4)
        assert np.array_equal(r.output("y"), mc.responses[i].output("y"))
        assert mc.metrics["events"][i] == r.n_events
