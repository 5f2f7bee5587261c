"""compare(): the chattering columns, extra designs, the real-stage options, plot, pandas."""

import sys

import numpy as np
import pytest

from piezo_control import ETSMC, Actuator, Sine, Step, simulate
from piezo_control.model.params import PZS001
from piezo_control.sensing.sensor import Sensor
from piezo_control.studies.comparison import compare

DT = 1e-4
ROBUST = ETSMC(c1=40, Ks=120, sigma=0.5, mu=10, L=5)


@pytest.fixture(scope="module")
def cmp():
    return compare(Step(1.0), 1.0, dt=DT, window=0.3, designs={"robust": ROBUST},
                   include=["etsmc", "etsmc_sampled", "periodic_smc", "pid_inverse"])


def test_design_rows_are_the_design_run_directly(cmp):
    assert list(cmp.rows) == ["ETSMC (exact trigger)", "ETSMC (checked every 0.0001 s)",
                              "ETSMC robust (exact trigger)",
                              "ETSMC robust (checked every 0.0001 s)", "periodic SMC",
                              "PID + inverse"]
    grid = np.arange(10001) * DT
    for name, kw in (("ETSMC robust (exact trigger)", {}),
                     ("ETSMC robust (checked every 0.0001 s)",
                      {"trigger": "periodic", "dt": DT})):
        r = simulate(Step(1.0), 1.0, controller=ROBUST, timepts=grid, **kw)
        row = cmp.rows[name]
        assert row["updates"] == r.n_events
        assert row["rmse"] == pytest.approx(np.sqrt(np.mean(r.output("e") ** 2)), rel=1e-12)
    d = cmp.as_dict()
    assert d["window"] == 0.3
    assert d["controllers"]["etsmc_robust_sampled"]["label"] == \
        "ETSMC robust (checked every 0.0001 s)"


def test_chattering_columns_recomputed_by_hand(cmp):
    for name, row in cmp.rows.items():
        r = cmp.responses[name]
        t, e = r.time, np.asarray(r.output("e"))
        last = t >= 1.0 - 0.3 - 1e-12
        # trapezoidal and plain means of N samples differ by at most 2 max|e| / N
        assert row["bias"] == pytest.approx(
            np.mean(e[last]), abs=2 * np.max(np.abs(e[last])) / last.sum() + 1e-15)
        assert row["updates_per_s"] == pytest.approx(np.count_nonzero(r.t_events < 1.0))
        if row["limit_cycle_s"] is not None:
            assert row["limit_cycle_s"] >= np.ptp(r.output("s")[last]) / 2
    # the robust design settles within 1 s; the paper's does not (7.9 s)
    rob = cmp.rows["ETSMC robust (exact trigger)"]
    assert rob["switching_per_s"] > 0 and rob["du_per_s_settled"] > 0
    assert cmp.rows["ETSMC (exact trigger)"]["switching_per_s"] is None
    text = str(cmp)
    assert "Chattering and offset" in text and "switches/s*" in text
    assert text.count("ETSMC robust (exact trigger)") == 2


def test_plot_and_to_pandas(cmp, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = cmp.plot()
    try:
        ax_e, ax_log, ax_u, ax_n, ax_b = fig.axes
        n = len(cmp.rows)
        assert len(ax_e.lines) == len(ax_log.lines) == len(ax_u.lines) == n
        assert ax_log.get_yscale() == "log" and ax_n.get_yscale() == "log"
        assert [p.get_height() for p in ax_n.patches] == \
            [r["updates"] for r in cmp.rows.values()]
        assert [p.get_height() for p in ax_b.patches] == \
            pytest.approx([r["bias"] for r in cmp.rows.values()])
        np.testing.assert_array_equal(ax_e.lines[2].get_ydata(),
                                      cmp.responses["ETSMC robust (exact trigger)"].output("e"))
    finally:
        plt.close(fig)
    df = cmp.to_pandas()
    assert list(df.index) == list(cmp.rows)
    assert df.loc["periodic SMC", "updates"] == 10001
    assert np.isnan(df.loc["PID + inverse", "limit_cycle_s"])
    assert df.loc["ETSMC robust (exact trigger)", "key"] == "etsmc_robust"
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(ImportError, match="needs pandas"):
        cmp.to_pandas()


def test_sensor_disturbance_and_model_reach_every_controller():
    sensor = Sensor(noise_std=2e-3, velocity="difference", seed=3)
    dist = Sine(0.05, 30.0)
    model = PZS001.replace(K=1.1 * PZS001.K)
    act = Actuator(u_min=-60.0, u_max=60.0)
    c = compare(Sine(1.0, 5.0), 0.2, dt=DT, sensor=sensor, disturbance=dist, model=model,
                actuator=act, designs={"robust": ROBUST})
    # a noisy sensor needs the sampled loop: the exact-trigger rows are left out
    assert [r["key"] for r in c.rows.values()] == [
        "etsmc_sampled", "etsmc_robust_sampled", "periodic_smc", "boundary_layer_smc",
        "pid_inverse"]
    grid = np.arange(2001) * DT
    r = simulate(Sine(1.0, 5.0), 0.2, controller=ROBUST, model=model, actuator=act,
                 trigger="periodic", dt=DT, sensor=sensor, disturbance=dist, timepts=grid)
    got = c.responses["ETSMC robust (checked every 0.0001 s)"]
    np.testing.assert_array_equal(got.output("e"), r.output("e"))
    assert got.disturbance is dist and got.model == model
    clean = compare(Sine(1.0, 5.0), 0.2, dt=DT, include=["periodic_smc"], model=model,
                    actuator=act)
    assert clean.rows["periodic SMC"]["rmse"] != c.rows["periodic SMC"]["rmse"]
    with pytest.raises(ValueError, match="sensor"):
        compare(Step(1.0), 0.05, sensor=sensor, include=["etsmc"])
    # an ideal sensor keeps the exact trigger
    assert "etsmc" in [r["key"] for r in compare(Step(1.0), 0.02, sensor=Sensor(),
                                                 include=["etsmc"]).rows.values()]


@pytest.mark.parametrize("kw, exc, match", [
    ({"designs": [ROBUST]}, TypeError, "designs"),
    ({"designs": {"9x": ROBUST}}, ValueError, "designs"),
    ({"designs": {"a b": ROBUST}}, ValueError, "designs"),
    ({"designs": {"sampled": ROBUST}}, ValueError, "sampled"),
    ({"designs": {"x": "ETSMC"}}, TypeError, r"designs\['x'\]"),
    ({"window": 0.0}, ValueError, "window"),
    ({"sensor": "noisy"}, TypeError, "sensor"),
    ({"disturbance": 1.0}, TypeError, "disturbance"),
])
def test_compare_refuses_bad_input(kw, exc, match):
    with pytest.raises(exc, match=match):
        compare(Step(1.0), 0.02, include=["etsmc"], **kw)
