"""The robust tuner: metrics against independent computations, worst case by brute force,
a known optimum by enumeration, determinism, infeasible specifications, the CLI."""

import concurrent.futures
import itertools
import json
import math
import multiprocessing
import warnings

import matplotlib
import numpy as np
import pytest

from piezo_control import ETSMC, PZS001, Actuator, DesignWarning, Spec, Step, simulate, tune
from piezo_control.cli import main
from piezo_control.io.stagefile import write_stage_model
from piezo_control.sensing.sensor import Sensor, run_seed
from piezo_control.studies.tune_metrics import violations, worst_case
from piezo_control.studies.tune_result import pareto_mask
from piezo_control.studies.tuning import box_stages, default_parameters, evaluate

matplotlib.use("Agg")

SPEC = Spec(settling_time=0.15, error=0.01, updates_per_s=3000, horizon=0.3)
STAGES = [PZS001, PZS001.replace(P=PZS001.P * 1.05), PZS001.replace(alpha=PZS001.alpha * 0.95),
          PZS001.replace(M=PZS001.M * 1.05, B=PZS001.B * 0.95)]
DESIGN = ETSMC(c1=60.0, Ks=3000.0, sigma=0.5, mu=2000.0)


def reference_metrics(r, spec, amplitude=1.0):
    """The metrics of one response, computed here from the definitions of the Spec."""
    t, e = r.time, r.output("e")
    band = spec.band_fraction * abs(amplitude)
    out_idx = np.flatnonzero(np.abs(e) > band)
    if out_idx.size == 0:
        ts = t[0]
    elif out_idx[-1] == t.size - 1:
        ts = math.inf
    else:
        i = out_idx[-1]
        a0, a1 = abs(e[i]), abs(e[i + 1])
        ts = t[i] + (a0 - band) / (a0 - a1) * (t[i + 1] - t[i])
    w = e[t >= spec.window_start]
    return {"settling_time_s": ts, "error_um": np.abs(w).max(),
            "updates_per_s": r.n_events / t[-1], "u_min_V": r.u_events.min(),
            "u_max_V": r.u_events.max(), "bias_um": w.mean(),
            "chatter_um": (w.max() - w.min()) / 2}


# -- Spec --------------------------------------------------------------------------------
def test_spec_defaults_and_validation():
    s = Spec(settling_time=0.3, error=0.01, updates_per_s=2000, u_min=0, u_max=150)
    assert (s.T, s.window_start) == (1.0, 0.3)
    assert Spec().T == 1.0 and Spec().window_start == 0.5
    assert Spec(settling_time=2.0).T == 4.0
    assert "≤ 2000 updates/s" in s.describe() and "u in [0, 150] V" in s.describe()
    for kw, match in [({"settling_time": 0}, "settling_time"), ({"error": -1}, "error"),
                      ({"updates_per_s": float("nan")}, "updates_per_s"),
                      ({"u_min": 5, "u_max": 5}, "u_min"),
                      ({"bias": 0}, "bias"), ({"band_fraction": 1.0}, "band_fraction"),
                      ({"settling_time": 0.5, "horizon": 0.5}, "horizon")]:
        with pytest.raises(ValueError, match=match):
            Spec(**kw)
    with pytest.raises(TypeError, match="Spec.error"):
        Spec(error="small")
    with pytest.raises(TypeError, match="after_settling"):
        Spec(after_settling=1)


def test_violations_and_worst_case_by_hand():
    spec = Spec(settling_time=0.2, error=0.01, updates_per_s=1000, u_min=0, u_max=100,
                bias=0.005)
    rows = [{"settling_time_s": 0.1, "error_um": 0.02, "updates_per_s": 500, "u_min_V": 1.0,
             "u_max_V": 90.0, "max_abs_u_V": 90.0, "bias_um": -0.004, "chatter_um": 0.001,
             "failed": 0.0},
            {"settling_time_s": 0.3, "error_um": 0.005, "updates_per_s": 800, "u_min_V": -10.0,
             "u_max_V": 50.0, "max_abs_u_V": 50.0, "bias_um": 0.003, "chatter_um": 0.002,
             "failed": 0.0}]
    w = worst_case(rows)
    assert w == {"settling_time_s": 0.3, "error_um": 0.02, "updates_per_s": 800,
                 "u_min_V": -10.0, "u_max_V": 90.0, "max_abs_u_V": 90.0, "bias_um": -0.004,
                 "chatter_um": 0.002, "failed": 0.0}
    v = violations(spec, w)
    assert v["settling_time"] == pytest.approx(math.log(1.5))
    assert v["error"] == pytest.approx(math.log(2.0))
    assert v["u_min"] == pytest.approx(10 / 100)      # excess over the span of the range
    assert v["updates_per_s"] == v["u_max"] == v["bias"] == 0.0
    assert "chatter" not in v                         # not required


# -- one run, the worst case, the study's seeds ---------------------------------------------
@pytest.mark.parametrize("sensor", [None, Sensor(noise_std=1e-3, velocity="observer")])
def test_worst_case_is_the_worst_by_brute_force(sensor):
    act = Actuator(tau=1e-4, u_min=0.0, u_max=150.0)
    refs = [Step(1.0), Step(0.5)]
    out = evaluate(DESIGN, PZS001, plants=STAGES, references=refs, spec=SPEC, actuator=act,
                   sensor=sensor, seed=11)
    assert len(out["runs"]) == len(STAGES) * len(refs)
    mine = []
    for i, st in enumerate(STAGES):
        for j, ref in enumerate(refs):
            sen = None if sensor is None else sensor.replace(seed=run_seed(11, i * 2 + j))
            r = simulate(ref, SPEC.T, params=st, model=PZS001, controller=DESIGN,
                         trigger="periodic", dt=1e-4, actuator=act, sensor=sen)
            assert r.success
            m = reference_metrics(r, SPEC, ref.amplitude)
            got = out["runs"][i * 2 + j]
            for k, v in m.items():
                assert got[k] == pytest.approx(v, rel=1e-12, abs=1e-15), k
            mine.append(m)
    w = out["worst"]
    assert w["settling_time_s"] == max(m["settling_time_s"] for m in mine)
    assert w["error_um"] == max(m["error_um"] for m in mine)
    assert w["updates_per_s"] == max(m["updates_per_s"] for m in mine)
    assert w["u_min_V"] == min(m["u_min_V"] for m in mine)
    # the bias is a sum (ulps apart between engines): the worst is the largest |bias|
    assert abs(w["bias_um"]) == pytest.approx(max(abs(m["bias_um"]) for m in mine),
                                              rel=1e-12)
    assert out["feasible"] == all(
        m["settling_time_s"] <= SPEC.settling_time and m["error_um"] <= SPEC.error and
        m["updates_per_s"] <= SPEC.updates_per_s for m in mine)


def test_failed_run_is_the_worst_value():
    # the paper's law with a +10 % gain error diverges: every metric at its worst
    out = evaluate(ETSMC(c1=36, Ks=105, sigma=0.54, mu=9.8), PZS001,
                   plants=[PZS001, PZS001.replace(P=PZS001.P * 1.1)], references=Step(1.0),
                   spec=Spec(settling_time=0.5, horizon=2.0))
    assert out["runs"][0]["failed"] == 0 and out["runs"][1]["failed"] == 1
    assert out["worst"]["failed"] == 1 and math.isinf(out["worst"]["settling_time_s"])
    assert not out["feasible"] and out["binding"] == "settling_time"


def test_box_stages_corners_and_draws():
    st = box_stages(PZS001, 0.1, 5, seed=2)
    assert len(st) == 64 + 5
    ratios = {round(c.P / PZS001.P, 12) for c in st[:64]}
    assert ratios == {0.9, 1.1}
    corners = {tuple(round(getattr(c, k) / getattr(PZS001, k), 12)
                     for k in ("P", "alpha", "beta", "gamma", "M", "B")) for c in st[:64]}
    assert corners == set(itertools.product((0.9, 1.1), repeat=6))
    assert all(0.9 <= c.K / PZS001.K <= 1.1 or c.K == PZS001.K for c in st[64:])
    assert all(c.K == PZS001.K for c in st)


def test_pareto_mask_by_brute_force():
    rng = np.random.default_rng(0)
    pts = rng.integers(0, 6, size=(60, 3)).astype(float)
    keep = pareto_mask(pts)
    for i in range(len(pts)):
        dominated = any(np.all(pts[j] <= pts[i]) and np.any(pts[j] < pts[i])
                        for j in range(len(pts)))
        assert keep[i] == (not dominated)


# -- the search --------------------------------------------------------------------------------
def test_recovers_the_enumerated_optimum():
    """One searched setting (mu, the trigger threshold) on a fine grid: the tuner's choice
    is at least as good as the best grid point, and feasible."""
    spec = Spec(settling_time=0.15, error=0.004, horizon=0.3)
    base = ETSMC(c1=60.0, Ks=3000.0, sigma=0.5)
    bounds = {"mu": (10.0, 1e4)}
    grid = np.geomspace(10.0, 1e4, 61)
    best = math.inf
    for mu in grid:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", DesignWarning)     # (16): Ks <= mu
            d = base.replace(mu=float(mu))
        out = evaluate(d, PZS001, plants=STAGES[:2], references=Step(1.0), spec=spec)
        if out["feasible"]:
            best = min(best, out["worst"]["updates_per_s"])
    assert math.isfinite(best)
    res = tune(PZS001, plants=STAGES[:2], references=Step(1.0), spec=spec, base=base,
               parameters=("mu",), bounds=bounds, budget=48, popsize=8, seed=4)
    assert res.feasible
    assert res.metrics["updates_per_s"] <= best * 1.01
    # the chosen design, re-evaluated from scratch, has the reported worst case
    again = evaluate(res.best, PZS001, plants=STAGES[:2], references=Step(1.0), spec=spec)
    assert again["worst"] == {k: res.metrics[k] for k in again["worst"]}


def test_deterministic_per_seed_and_executor_independent():
    kw = dict(plants=STAGES[:2], references=Step(1.0), spec=SPEC,
              sensor=Sensor(noise_std=1e-3, velocity="observer"), budget=12, popsize=6)
    a = tune(PZS001, seed=5, **kw)
    b = tune(PZS001, seed=5, **kw)
    c = tune(PZS001, seed=6, **kw)
    keys = ("c1", "Ks", "mu", "fitness", "error_um", "updates_per_s")
    ha = [tuple(r[k] for k in keys) for r in a.history]
    assert ha == [tuple(r[k] for k in keys) for r in b.history]
    assert ha != [tuple(r[k] for k in keys) for r in c.history]
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=ctx) as pool:
        d = tune(PZS001, seed=5, executor=pool, chunksize=5, **kw)
    assert ha == [tuple(r[k] for k in keys) for r in d.history]
    # 12 designs and the baseline on 2 stages, and the validation: the 2 stages, fresh noise
    assert a.best == d.best and a.n_runs == d.n_runs == (12 + 1) * 2 + 2
    assert a.validation == d.validation and a.validation_seed != a.seed


def test_infeasible_spec_is_reported():
    spec = Spec(settling_time=0.002, error=1e-6, horizon=0.1)
    res = tune(PZS001, references=Step(1.0), spec=spec, budget=8, seed=0)
    assert not res.feasible
    assert res.binding in ("settling_time", "error")
    assert res.metrics["violations"][res.binding] > 0
    rep = res.report()
    assert "No evaluated design meets the specification" in rep and res.binding in rep
    assert "infeasible" in repr(res)


def test_result_front_report_plot():
    res = tune(PZS001, plants=STAGES[:2], references=Step(1.0), spec=SPEC, budget=16,
               popsize=8, seed=1)
    front = res.pareto_records()
    assert front and all(r["updates_per_s"] <= s["updates_per_s"] for r, s in
                         zip(front, front[1:], strict=False))
    # no evaluated design dominates a front member
    for r in front:
        for h in res.history:
            if h["failed"]:
                continue
            a = np.array([h["settling_time_s"], h["error_um"], h["updates_per_s"]])
            b = np.array([r["settling_time_s"], r["error_um"], r["updates_per_s"]])
            assert not (np.all(a <= b) and np.any(a < b))
    df = res.pareto
    assert list(df["updates_per_s"]) == [r["updates_per_s"] for r in front]
    assert {"c1", "Ks", "mu", "settling_time_s", "error_um", "max_abs_u_V"} <= set(df.columns)
    assert res.baseline["design"] == ETSMC()          # the paper's design, for comparison
    assert math.isinf(res.baseline["settling_time_s"])  # ... which does not settle in 0.3 s
    fig = res.plot()
    assert fig.axes[0].get_xlabel() == "worst-case updates per second"
    d = json.loads(json.dumps(res.to_dict(), default=str))
    assert d["best"]["c1"] == res.best.c1 and d["n_designs"] == 16
    assert res.n_runs == (16 + 1) * 2 + 2          # and the 2 validation runs


def test_default_parameters_and_bad_arguments():
    assert default_parameters() == ("c1", "Ks", "mu")
    assert default_parameters("integral", "s_based") == ("c1", "Ks", "mu", "ki", "theta_s")
    assert default_parameters("implicit", "weighted") == ("c1", "Ks", "h_pred", "theta_w")
    assert default_parameters("super_twisting") == ("c1", "mu", "k1", "k2")
    ok = dict(references=Step(1.0), spec=SPEC, budget=8)
    for kw, exc, match in [
            ({"spec": {"error": 1}}, TypeError, "spec"),
            ({"references": []}, ValueError, "references"),
            ({"references": Step(0.0)}, ValueError, "amplitude"),
            ({"parameters": ("c1", "nope")}, ValueError, "nope"),
            ({"bounds": {"c1": (5.0, 1.0)}}, ValueError, "low < high"),
            ({"bounds": {"Ks": (0.0, 10.0)}}, ValueError, "log scale"),
            ({"budget": 2}, ValueError, "budget"),
            ({"executor": object()}, TypeError, "executor"),
            ({"plants": []}, ValueError, "plants"),
            ({"actuator": "0..150"}, TypeError, "actuator"),
            ({"trigger": "fast"}, ValueError, "trigger")]:
        with pytest.raises(exc, match=match):
            tune(PZS001, **{**ok, **kw})


# -- the CLI -----------------------------------------------------------------------------------
def test_cli_end_to_end(tmp_path, capsys):
    fit = tmp_path / "fit.json"
    write_stage_model(fit, PZS001)
    out = tmp_path / "tuned"
    code = main(["tune", "--model-json", str(fit), "--spec",
                 "settling_time=0.15,error=0.01,updates_per_s=3000,horizon=0.3",
                 "--box", "0.05", "--budget", "8", "--popsize", "4", "--seed", "2",
                 "--u-min", "0", "--u-max", "150", "--noise-std", "1e-3",
                 "--velocity", "observer", "--observer", "disturbance", "--out", str(out)])
    text = capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["design.json", "front.png", "pareto.csv",
                                                       "tune.json", "tune.md"]
    d = json.loads((out / "tune.json").read_text(encoding="utf-8"))
    assert code == (0 if d["feasible"] else 3)
    assert "# Tuning for: settling ≤ 0.15 s" in text and len(d["stages"]) == 64 + 16
    # the chosen design, run again through the library, has the reported worst case
    best = ETSMC(**d["best"])
    stages = [PZS001.from_dict(p) for p in d["stages"]]
    assert stages[:64] == box_stages(PZS001, 0.05)
    again = evaluate(best, PZS001, plants=stages,
                     references=Step(1.0), spec=Spec.from_dict(d["spec"]),
                     actuator=Actuator(u_min=0.0, u_max=150.0),
                     sensor=Sensor(noise_std=1e-3, velocity="observer",
                                   observer="disturbance"), seed=2)
    assert again["worst"]["updates_per_s"] == d["metrics"]["updates_per_s"]
    assert again["worst"]["error_um"] == d["metrics"]["error_um"]
    rows = (out / "pareto.csv").read_text(encoding="utf-8").splitlines()
    assert rows[0].startswith("c1,Ks,mu,settling_time_s") and len(rows) == 1 + len(d["pareto"])


def test_cli_infeasible_exit_status_and_usage_errors(tmp_path, capsys):
    fit = tmp_path / "fit.json"
    write_stage_model(fit, PZS001)
    code = main(["tune", "--model-json", str(fit), "--spec",
                 "settling_time=0.002,error=1e-6,horizon=0.1", "--box", "0.05",
                 "--budget", "4", "--seed", "0", "--out", str(tmp_path / "o")])
    assert code == 3
    assert "no design meets the specification" in capsys.readouterr().out
    assert main(["tune", "--model-json", str(fit), "--spec", "settle=1",
                 "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err
    assert "--spec expects NAME=VALUE" in err and "Traceback" not in err
    assert not (tmp_path / "p").exists()


def test_margin_tightens_the_search_and_spec_round_trip():
    s = Spec(settling_time=0.3, error=0.01, updates_per_s=2000, u_min=0, u_max=150,
             chatter=0.004)
    t = s.tightened(0.2)
    assert (t.settling_time, t.error, t.updates_per_s, t.chatter) == pytest.approx(
        (0.24, 0.008, 1600, 0.0032))
    assert (t.u_min, t.u_max, t.T, t.bias) == (0, 150, s.T, None)
    assert s.tightened(0.0) is s
    with pytest.raises(ValueError, match="margin"):
        s.tightened(1.0)
    assert Spec.from_dict(s.as_dict()) == s
    assert Spec.from_dict({**s.as_dict(), "u_min": None}).u_min == -math.inf
    with pytest.raises(ValueError, match="'speed'"):
        Spec.from_dict({"speed": 1})
    res = tune(PZS001, references=Step(1.0), spec=SPEC, budget=8, seed=3, margin=0.5)
    assert res.target == SPEC and res.spec == SPEC.tightened(0.5)
    assert "Searched with a safety margin" in res.report()
    # feasibility is judged on the tightened specification
    again = evaluate(res.best, PZS001, references=Step(1.0), spec=res.spec, seed=res.seed)
    assert again["feasible"] == res.feasible


@pytest.mark.parametrize("after", [False, True])
def test_batch_engine_metrics_equal_the_scalar_engine(after):
    """The tuner's two paths: the numba batch engine and one simulate() per run."""
    act = Actuator(tau=1e-4, u_min=0.0, u_max=150.0)
    spec = Spec(settling_time=0.12, error=0.01, horizon=0.25, after_settling=after)
    sensors = [None, Sensor(noise_std=1e-3, velocity="observer", observer="disturbance"),
               Sensor(noise_std=1e-3, quantum=1e-3, velocity="difference")]
    for sensor in sensors:
        for design in (DESIGN, DESIGN.replace(law="desired"), ETSMC()):
            kw = dict(plants=STAGES, references=[Step(1.0), Step(0.4)], spec=spec,
                      actuator=act, sensor=sensor, seed=3)
            a = evaluate(design, PZS001, engine="batch", **kw)
            b = evaluate(design, PZS001, engine="scalar", **kw)
            for ra, rb in zip(a["runs"], b["runs"], strict=True):
                assert ra.keys() == rb.keys()
                for k in ra:
                    # the bias summed in another order; the lag's stack voltage
                    # advanced sample by sample (kernel) or hold by hold (record)
                    if k in ("bias_um", "ripple_V", "dv_dt_V_s"):
                        assert ra[k] == pytest.approx(rb[k], rel=1e-12, abs=1e-18)
                    else:
                        assert ra[k] == rb[k], k
            assert a["feasible"] == b["feasible"] and a["binding"] == b["binding"]
    # a run the batch engine does not port: "auto" falls back, "batch" refuses
    lev = Sensor(noise_std=1e-3, velocity="levant")
    kw = dict(plants=STAGES[:1], references=Step(1.0), spec=spec, sensor=lev)
    assert evaluate(DESIGN, PZS001, **kw)["runs"] == \
        evaluate(DESIGN, PZS001, engine="scalar", **kw)["runs"]
    with pytest.raises(ValueError, match="levant"):
        evaluate(DESIGN, PZS001, engine="batch", **kw)
    with pytest.raises(ValueError, match="engine"):
        evaluate(DESIGN, PZS001, engine="gpu", **kw)


@pytest.mark.slow  # long end to end: CI's second step (pytest -m slow)
def test_scipy_de_method_and_a_dask_cluster():
    distributed = pytest.importorskip("distributed")
    kw = dict(plants=STAGES[:2], references=Step(1.0), spec=SPEC, budget=12, popsize=6,
              seed=8)
    de = tune(PZS001, method="de", **kw)
    assert de.n_designs == 12 and [r["fitness"] for r in de.history] == \
        [r["fitness"] for r in tune(PZS001, method="de", **kw).history]
    with pytest.raises(ValueError, match="method"):
        tune(PZS001, method="random", **kw)
    serial = tune(PZS001, **kw)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        on_dask = tune(PZS001, executor=client.get_executor(), chunksize=3, **kw)
    assert [(r["c1"], r["Ks"], r["mu"], r["fitness"]) for r in on_dask.history] == \
        [(r["c1"], r["Ks"], r["mu"], r["fitness"]) for r in serial.history]
