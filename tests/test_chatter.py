"""Issue 20: chatter of the stack voltage as a measured quantity of a Spec, and quiet triggers.

Every metric is held against an independent computation written here: the stack voltage
``v(t)`` as the superposition of the lag's step responses ``Σ Δu_k (1 - e^{-(t - t_k)/τ})``
on a fine grid (ripple, rate), ``np.fft`` of that fine signal (the AC power share above a
frequency), and a plain loop over consecutive updates (the ideal amplifier's rate).
"""

import math
import warnings

import numpy as np
import pytest

from piezo_control import ETSMC, PZS001, Actuator, Design, Spec, Step, simulate
from piezo_control.analysis.chatter import stack_voltage_chatter, stack_voltage_hf_power
from piezo_control.studies import tune_metrics as tm
from piezo_control.studies.assessment import assess

TAU = 1e-4
LAG = Actuator(tau=TAU, u_min=0, u_max=150)


def _updates(seed=1, n=60, T=0.05):
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.sort(rng.uniform(0.0, T, n - 1))])
    u = rng.uniform(-20.0, 40.0, n)
    return t, u


def _v_superposed(tt, t, u, tau):
    """Stack voltage on ``tt``: a sum of step responses (independent of the module)."""
    du = np.diff(np.concatenate([[0.0], u]))
    v = np.zeros_like(tt)
    for tk, d in zip(t, du, strict=True):
        on = tt >= tk
        v[on] += d if tau is None else d * -np.expm1(-(tt[on] - tk) / tau)
    return v


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_ripple_and_rate_of_a_lag_against_a_fine_grid(seed):
    t, u = _updates(seed)
    window = (0.013, 0.047)
    got = stack_voltage_chatter(t, u, Actuator(tau=TAU), window)
    tt = np.linspace(*window, 400_001)
    v = _v_superposed(tt, t, u, TAU)
    ripple = v.max() - v.min()
    assert ripple <= got["ripple_V"] + 1e-9
    assert got["ripple_V"] == pytest.approx(ripple, rel=1e-3)
    rate = np.max(np.abs(np.diff(v)) / np.diff(tt))      # forward differences, h = τ/1000
    assert rate <= got["dv_dt_V_s"] * (1 + 1e-9)
    assert got["dv_dt_V_s"] == pytest.approx(rate, rel=2e-3)


def test_ideal_amplifier_ripple_and_ramp_rate():
    t, u = _updates(4)
    window = (0.02, 0.04)
    got = stack_voltage_chatter(t, u, None, window)
    tt = np.linspace(*window, 200_001)
    v = _v_superposed(tt, t, u, None)
    assert got["ripple_V"] == pytest.approx(v.max() - v.min(), abs=1e-12)
    rates = [abs(u[k] - u[k - 1]) / (t[k] - t[k - 1]) for k in range(1, t.size)
             if window[0] <= t[k] <= window[1]]
    assert got["dv_dt_V_s"] == pytest.approx(max(rates), rel=1e-12)
    assert stack_voltage_chatter(t, u, Actuator(), window) == got     # tau=None: ideal


@pytest.mark.parametrize("tau", [None, 3e-4])
def test_hf_power_against_the_fft_of_a_fine_signal(tau):
    t, u = _updates(5, n=200, T=0.1)
    window = (0.02, 0.09)
    W = window[1] - window[0]
    act = Actuator(tau=tau)
    N = 2 ** 19     # the FFT's own error is under 6e-6 here (1e-6 with 2 ** 21)
    tt = window[0] + np.arange(N) * (W / N)
    v = _v_superposed(tt, t, u, tau)
    p = np.abs(np.fft.rfft(v - v.mean())) ** 2
    f = np.fft.rfftfreq(N, W / N)
    for freq in (50.0, 300.0, 1000.0):
        want = p[f > freq].sum() / p[1:].sum()
        assert stack_voltage_hf_power(t, u, act, window, freq) == pytest.approx(want,
                                                                               abs=5e-5)


def test_constant_voltage_has_no_chatter():
    got = stack_voltage_chatter([0.0, 0.5], [3.0, 3.0], None, (0.2, 1.0))
    assert got == {"ripple_V": 0.0, "dv_dt_V_s": 0.0}
    assert stack_voltage_hf_power([0.0, 0.5], [3.0, 3.0], None, (0.2, 1.0), 10.0) == 0.0


def _run(controller, params=PZS001):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return simulate(Step(1.0), 1.0, params=params, model=PZS001, controller=controller,
                        trigger="periodic", dt=1e-4, actuator=LAG)


RELAY = dict(c1=253, Ks=3118, sigma=0.5, mu=5167, L=10)      # the tuned design (README)


def test_the_relay_design_chatters_and_a_smooth_one_does_not():
    spec = Spec(settling_time=0.3, error=0.01, ripple=2.0, dv_dt=3e4, hf_power=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        relay = ETSMC(**RELAY)
    smooth = ETSMC(c1=253, Ks=3118, sigma=0.5, mu=50, L=10, law="boundary", phi=100.0)
    a = assess(_run(relay), spec)
    assert a.metrics["error_um"] < 0.01                    # nanometres, as a relay...
    assert a.metrics["ripple_V"] > 30.0                    # ...switching tens of volts
    assert a.metrics["dv_dt_V_s"] > 1e5
    assert a.metrics["hf_power"] > 0.99
    assert set(a.missed) == {"ripple", "dv_dt", "hf_power"}
    assert "voltage ripple" in a.describe() and "above 100 Hz" in a.describe()
    b = assess(_run(smooth), spec)
    assert b.metrics["ripple_V"] < 0.1 and b.metrics["dv_dt_V_s"] < 1e3
    assert b.meets, b.describe()


def test_metrics_of_a_run_hold_the_module_functions():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = _run(ETSMC(**RELAY))
    m = tm.run_metrics(r.time, r.output("e"), r.t_events, r.u_events, success=True,
                       band=0.02, window_start=0.3, after_settling=False, actuator=LAG,
                       hf_freq=100.0)
    w0 = float(r.time[r.time >= 0.3][0])
    ch = stack_voltage_chatter(r.t_events, r.u_events, LAG, (w0, float(r.time[-1])))
    assert m["ripple_V"] == ch["ripple_V"] and m["dv_dt_V_s"] == ch["dv_dt_V_s"]


@pytest.mark.parametrize("tau", [TAU, None])
def test_batch_kernel_accumulators_equal_the_record_metrics(tau, compiled_kernel_loaded):
    from piezo_control.engine.batch import Lane, run_batch

    act = Actuator(tau=tau, u_min=0, u_max=150)
    stage = PZS001.replace(P=PZS001.P * 1.2, alpha=PZS001.alpha * 1.2, M=PZS001.M * 0.8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl = ETSMC(**RELAY)
    for st in (PZS001, stage):
        lane = Lane(st, PZS001, ctrl, act, 1e3, None)
        b = run_batch([lane], Step(1.0), 1.0, 1e-4, record="full", band=0.02,
                      window_start=0.3, backend="numba")
        got = tm.batch_metrics(b, window_start=0.3, after_settling=False, actuators=[act],
                               hf_freq=100.0)[0]
        fired = b.rows["event"][:, 0] == 1.0
        te, ue = b.t[fired], b.rows["u"][fired, 0]
        e = b.rows["y"][:, 0] - Step(1.0).derivatives(b.t)[0]
        want = tm.run_metrics(b.t, e, te, ue, success=True, band=0.02, window_start=0.3,
                              after_settling=False, actuator=act, hf_freq=100.0)
        for key in ("ripple_V", "dv_dt_V_s", "hf_power", "quiet_error_um", "error_um"):
            assert got[key] == pytest.approx(want[key], rel=1e-9, abs=1e-15), key


def test_numpy_backend_accumulators_equal_the_record_metrics():
    from piezo_control.engine.batch import Lane, run_batch

    act = Actuator(u_min=0, u_max=150)
    stage = PZS001.replace(P=PZS001.P * 1.2, alpha=PZS001.alpha * 1.2, M=PZS001.M * 0.8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl = ETSMC(**RELAY)
    lanes = [Lane(st, PZS001, ctrl, act, 1e3, None) for st in (PZS001, stage)]
    b = run_batch(lanes, Step(1.0), 1.0, 1e-4, record="full", band=0.02, window_start=0.3,
                  backend="numpy")
    got = tm.batch_metrics(b, window_start=0.3, after_settling=False)
    for j in range(2):
        fired = b.rows["event"][:, j] == 1.0
        e = b.rows["y"][:, j] - Step(1.0).derivatives(b.t)[0]
        want = tm.run_metrics(b.t, e, b.t[fired], b.rows["u"][fired, j], success=True,
                              band=0.02, window_start=0.3, after_settling=False,
                              actuator=act, hf_freq=None)
        for key in ("ripple_V", "dv_dt_V_s", "quiet_error_um"):
            assert got[j][key] == pytest.approx(want[key], rel=1e-12, abs=1e-15), key


# -- the spec ---------------------------------------------------------------------------
@pytest.mark.parametrize("field,value", [("ripple", 0.0), ("dv_dt", -1.0), ("hf_power", 0.0),
                                         ("hf_power", 1.5), ("hf_freq", 0.0),
                                         ("ripple", math.nan)])
def test_spec_refuses_bad_chatter_limits(field, value):
    with pytest.raises(ValueError, match=f"Spec.{field}"):
        Spec(**{field: value})


def test_spec_chatter_fields_describe_tighten_and_round_trip():
    s = Spec(settling_time=0.3, error=0.01, ripple=2.0, dv_dt=3e4, hf_power=0.2, hf_freq=50)
    text = s.describe()
    assert "voltage ripple ≤ 2 V" in text and "dv/dt ≤ 30000 V/s" in text
    assert "20 % of the voltage's AC power above 50 Hz" in text
    t = s.tightened(0.1)
    assert (t.ripple, t.dv_dt, t.hf_power, t.hf_freq) == pytest.approx((1.8, 2.7e4, 0.18, 50))
    assert Spec.from_dict(s.as_dict()) == s
    old = {k: v for k, v in s.as_dict().items()
           if k not in ("ripple", "dv_dt", "hf_power", "hf_freq")}
    assert Spec.from_dict(old).ripple is None         # a spec written before issue 20


def test_design_file_keeps_the_chatter_limits(tmp_path):
    spec = Spec(settling_time=0.3, error=0.01, ripple=2.0, dv_dt=3e4, hf_power=0.2)
    d = Design(controller=ETSMC(c1=30, Ks=1500, sigma=0.5, mu=300), spec=spec)
    path = tmp_path / "d.json"
    d.save(path)
    assert Design.load(path).spec == spec


# -- the quiet trigger --------------------------------------------------------------------
def test_quiet_trigger_holding_an_offset_is_a_named_miss():
    """P and α 20 % above the model, M 20 % below: the relay design's trigger (21) goes quiet
    (under 100 updates/s) holding a 0.0126 µm offset, which the engine's stall check
    (|s| > μ/L) does not flag."""
    stage = PZS001.replace(P=PZS001.P * 1.2, alpha=PZS001.alpha * 1.2, M=PZS001.M * 0.8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = _run(ETSMC(**RELAY), stage)
    assert r.success                                     # not stalled for the engine
    a = assess(r, Spec(settling_time=0.3, error=0.01))
    assert "quiet" in a.missed
    # independent: the longest hold after the deadline and |x̃1| over it
    te = np.append(r.t_events, r.time[-1])
    gaps = np.diff(te)
    k = int(np.argmax(np.where(te[1:] > 0.3, gaps, 0.0)))
    assert gaps[k] > 0.01
    e = np.abs(r.output("e"))
    on = (r.time >= max(te[k], 0.3)) & (r.time <= te[k + 1])
    assert e[on].max() > 0.01
    assert a.metrics["quiet_error_um"] >= e[on].max()
    assert f"quiet trigger with |x̃1| = {a.metrics['quiet_error_um']:.4g} µm > 0.01 µm" in \
        a.describe()


def test_a_settled_run_is_not_a_quiet_miss():
    stage = PZS001.replace(P=PZS001.P * 0.8, alpha=PZS001.alpha * 0.8, M=PZS001.M * 0.8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = _run(ETSMC(**RELAY), stage)
    a = assess(r, Spec(settling_time=0.3, error=0.01))
    assert a.meets and a.violations["quiet"] == 0.0
    # quiet holds exist on a settled run (few updates) but |x̃1| stays within the error
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = _run(ETSMC(**RELAY), PZS001.replace(P=PZS001.P * 1.2, M=PZS001.M * 1.2))
    b = assess(r, Spec(settling_time=0.3, error=0.01))
    assert 0 < b.metrics["quiet_error_um"] <= 0.01 and b.meets


def test_cli_spec_parser_takes_the_chatter_limits():
    from piezo_control.cli._design import parse_spec

    s = parse_spec("settling_time=0.3,ripple=2,dv_dt=3e4,hf_power=0.5,hf_freq=50")
    assert (s.ripple, s.dv_dt, s.hf_power, s.hf_freq) == (2.0, 3e4, 0.5, 50.0)
    with pytest.raises(ValueError, match="Spec.ripple"):
        parse_spec("ripple=0")


def test_the_tuner_sees_the_chatter_limits(compiled_kernel_loaded):
    from piezo_control.studies.tuning import evaluate

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        relay = ETSMC(**RELAY)
    spec = Spec(settling_time=0.3, error=0.01, ripple=2.0, dv_dt=3e4, horizon=0.6)
    kw = dict(plants=[PZS001], references=Step(1.0), spec=spec, actuator=LAG)
    out = evaluate(relay, PZS001, engine="batch", **kw)
    assert out["violations"]["ripple"] > 0 and out["violations"]["dv_dt"] > 0
    assert not out["feasible"] and out["worst"]["ripple_V"] > 30
    with pytest.raises(ValueError, match="hf_power"):
        evaluate(relay, PZS001, engine="batch",
                 **{**kw, "spec": Spec(settling_time=0.3, hf_power=0.5, horizon=0.6)})
    hf = evaluate(relay, PZS001, **{**kw, "spec": Spec(settling_time=0.3, hf_power=0.5,
                                                       horizon=0.6)})
    assert hf["worst"]["hf_power"] > 0.99 and hf["violations"]["hf_power"] > 0


def test_monte_carlo_judges_the_chatter_limits_as_assess(compiled_kernel_loaded):
    from piezo_control import monte_carlo

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        relay = ETSMC(**RELAY)
    stages = [PZS001, PZS001.replace(P=PZS001.P * 1.2, alpha=PZS001.alpha * 1.2,
                                     M=PZS001.M * 0.8)]
    spec = Spec(settling_time=0.3, error=0.01, ripple=2.0, dv_dt=3e4, hf_power=0.5,
                horizon=0.6)
    d = Design(controller=relay, actuator=LAG, trigger="periodic", dt=1e-4, spec=spec)
    mc = monte_carlo(d, stages, Step(1.0))                 # the batch engine
    got = mc.assessments()
    for st, a in zip(stages, got, strict=True):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = simulate(Step(1.0), 0.6, params=st, model=PZS001, controller=relay,
                         trigger="periodic", dt=1e-4, actuator=LAG)
        want = assess(r, spec)
        assert a.missed == want.missed
        for key in ("ripple_V", "dv_dt_V_s", "hf_power", "quiet_error_um"):
            assert a.metrics[key] == pytest.approx(want.metrics[key], rel=1e-9), key
    assert "ripple" in got[0].missed and "quiet" in got[1].missed


def test_cli_simulate_reports_the_stack_voltage_and_takes_the_new_variants(tmp_path, capsys):
    from piezo_control.cli import main

    args = ["simulate", "--out", str(tmp_path / "o"), "--horizon", "0.6", "--trigger",
            "periodic", "--dt", "1e-4", "--c1", "253", "--Ks", "3118", "--sigma", "0.5",
            "--mu", "500", "--L", "10", "--u-min", "0", "--u-max", "150", "--tau", "1e-4",
            "--spec", "settling_time=0.3,error=0.01,ripple=2"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(args + ["--law", "implicit", "--rule", "weighted"]) == 0
    out = capsys.readouterr().out
    assert "stack voltage after 0.3 s: ripple" in out and "voltage ripple ≤ 2 V" in out
    assert main(args[:-2] + ["--spec", "ripple=0"]) == 2
    err = capsys.readouterr().err
    assert "error: Spec.ripple must be > 0" in err and err.count("\n") == 1


@pytest.mark.parametrize("args,err", [
    (([0.0, 1.0], [1.0], None, (0, 1)), ValueError),
    (([0.0, 2.0, 1.0], [1.0, 2.0, 3.0], None, (0, 1)), ValueError),
    (([0.0, 1.0], [1.0, math.nan], None, (0, 1)), ValueError),
    (([0.5, 1.0], [1.0, 2.0], None, (0.0, 1.0)), ValueError),      # before the first update
    (([0.0, 1.0], [1.0, 2.0], None, (1.0, 0.5)), ValueError),
    (([0.0, 1.0], [1.0, 2.0], 1e-4, (0.0, 1.0)), TypeError),        # not an Actuator
])
def test_chatter_functions_refuse_bad_input(args, err):
    with pytest.raises(err):
        stack_voltage_chatter(*args)
    with pytest.raises(err):
        stack_voltage_hf_power(*args, 10.0)
    with pytest.raises(ValueError, match="freq"):
        stack_voltage_hf_power([0.0, 1.0], [1.0, 2.0], None, (0.0, 1.0), 0.0)


def _v_built(tt, t, u, tau, S, delay, q):
    """Stack voltage on ``tt`` of ``v' = clip((w - v)/τ, -S, S)``, the input ``w`` the
    converter's ``q·round(u/q)`` arriving ``delay`` after each update: a tight ``solve_ivp``
    over each hold (independent of the module's closed form)."""
    from scipy.integrate import solve_ivp

    c = np.append(np.asarray(t) + delay, np.inf)
    w = q * np.floor(np.asarray(u) / q + 0.5)
    out = np.zeros_like(tt)
    v = 0.0
    for k in range(len(t)):
        a, b = c[k], min(c[k + 1], tt[-1])
        if a >= tt[-1]:
            break
        sol = solve_ivp(lambda s, x, wk=w[k]: [np.clip((wk - x[0]) / tau, -S, S)], (a, b),
                        [v], rtol=1e-12, atol=1e-12, dense_output=True, method="DOP853")
        on = (tt >= a) & (tt <= b)
        if on.any():
            out[on] = sol.sol(tt[on])[0]
        v = float(sol.y[0, -1])
    return out


@pytest.mark.parametrize("seed", [6, 7])
def test_chatter_of_a_slew_limited_delayed_quantised_amplifier(seed):
    """Ripple, rate and AC power share of the stack voltage behind a lag, a slew limit, a
    fractional-sample delay and a converter step, against a tight integration."""
    t, u = _updates(seed, n=80, T=0.02)
    tau, S, delay, q = 1e-4, 3e4, 1.37e-4, 0.25
    act = Actuator(tau=tau, slew_rate=S, delay=delay, dac_step=q)
    window = (0.006, 0.019)
    N = 2 ** 18
    W = window[1] - window[0]
    tt = window[0] + np.arange(N + 1) * (W / N)
    v = _v_built(tt, t, u, tau, S, delay, q)
    got = stack_voltage_chatter(t, u, act, window)
    arrivals = t + delay                        # the extremes: where the input changes
    te = np.sort(np.concatenate([window, arrivals[(arrivals > window[0]) &
                                                  (arrivals < window[1])]]))
    ve = _v_built(te, t, u, tau, S, delay, q)
    assert got["ripple_V"] == pytest.approx(ve.max() - ve.min(), rel=1e-9)
    assert v.max() - v.min() <= got["ripple_V"] + 1e-9
    rate = np.max(np.abs(np.diff(v)) / np.diff(tt))
    assert rate <= got["dv_dt_V_s"] * (1 + 1e-6) and got["dv_dt_V_s"] <= S
    assert got["dv_dt_V_s"] == pytest.approx(rate, rel=2e-3)
    vv = v[:-1]
    p = np.abs(np.fft.rfft(vv - vv.mean())) ** 2
    f = np.fft.rfftfreq(N, W / N)
    for freq in (500.0, 3000.0):
        want = p[f > freq].sum() / p[1:].sum()
        assert stack_voltage_hf_power(t, u, act, window, freq) == pytest.approx(want,
                                                                               abs=2e-4)
    # without the slew limit and the delay the voltage moves faster and earlier
    plain = stack_voltage_chatter(t, u, Actuator(tau=tau), window)
    assert plain["dv_dt_V_s"] > S and plain != got


def test_ideal_amplifier_with_a_slew_limit_ramps():
    """τ = 0, slew S: each move is a ramp at S to the command (ripple of the ramps, rate S)."""
    act = Actuator(slew_rate=100.0)
    got = stack_voltage_chatter([0.0, 0.1, 0.2], [1.0, 3.0, 2.0], act, (0.05, 0.3))
    # the ramp from 1 V to 3 V takes 20 ms; to 2 V then 10 ms: v spans 1..3 V
    assert got["ripple_V"] == pytest.approx(2.0, abs=1e-12) and got["dv_dt_V_s"] == 100.0
    assert stack_voltage_chatter([0.0, 0.1], [1.0, 1.0], act, (0.05, 0.3))["dv_dt_V_s"] == 0.0
