"""Tests of piezo_control.analysis.theorems: bounds against closed forms, and every check of
check_etsmc shown to fail for a violating design and to pass for a satisfying one.

Closed forms are written out here from the paper's equations, not taken from the module.
"""

import math

import control as ct
import numpy as np
import pytest

from piezo_control.analysis.theorems import (
    check_etsmc,
    hold_drift,
    inter_event_lower_bound,
    lipschitz_constant,
    observed_hold_drift,
    sliding_dynamics,
    sliding_settling_time,
    ultimate_band,
)
from piezo_control.engine.simulation import simulate
from piezo_control.model.hysteresis import slope_bound
from piezo_control.model.params import ETSMC, PZS001, DesignWarning
from piezo_control.model.reference import Sine, Step

TABLE1 = dict(M=0.0059, B=0.2336, K=58.8796, P=0.0184, alpha=0.5724, beta=0.0087, gamma=0.1137)


def _A(p=TABLE1):
    return np.array([[0.0, 1.0], [-p["K"] / p["M"], -p["B"] / p["M"]]])


# ----------------------------------------------------------------------------
# constants and bounds
# ----------------------------------------------------------------------------
def test_lipschitz_constant_is_largest_singular_value():
    A = _A()
    # sqrt of the largest eigenvalue of AᵀA, in closed form for a 2x2 matrix
    m = A.T @ A
    tr, det = np.trace(m), np.linalg.det(m)
    expected = math.sqrt(tr / 2 + math.sqrt(tr * tr / 4 - det))
    assert lipschitz_constant(PZS001) == pytest.approx(expected, rel=1e-12)
    assert 9.97e3 < expected < 9.99e3   # three orders of magnitude above the paper's L = 10


def test_lipschitz_constant_bounds_sampled_difference_quotients():
    rng = np.random.default_rng(0)
    A = _A()

    def f(x):
        k, m, b = TABLE1["K"], TABLE1["M"], TABLE1["B"]
        return np.array([x[1], -k / m * x[0] - b / m * x[1]])

    L = lipschitz_constant(PZS001)
    ratios = []
    for _ in range(4000):
        a, b = rng.normal(size=2) * 10.0 ** rng.uniform(-3, 3), rng.normal(size=2)
        ratios.append(np.linalg.norm(f(a) - f(b)) / np.linalg.norm(a - b))
    ratios = np.array(ratios)
    assert ratios.max() <= L * (1 + 1e-12)
    assert ratios.max() >= 0.999 * L        # the constant is attained (not just a bound)
    # the top right singular vector attains it exactly
    v = np.linalg.svd(A)[2][0]
    assert np.linalg.norm(f(v) - f(0 * v)) == pytest.approx(L, rel=1e-12)


def test_lipschitz_constant_other_params():
    p = PZS001.replace(K=1.0, M=1.0, B=0.0)   # A = [[0, 1], [-1, 0]]: a rotation, norm 1
    assert lipschitz_constant(p) == pytest.approx(1.0, rel=1e-14)


def test_ultimate_band_closed_form():
    c = ETSMC(c1=2.0, mu=0.3, L=7.0)
    b = ultimate_band(c)
    assert b.s == pytest.approx(0.3 / 7.0)
    assert b.e1 == pytest.approx(0.3 / 7.0 / 2.0)
    assert b.e2 == pytest.approx(2 * 0.3 / 7.0)


def test_ultimate_band_e1_bound_is_attained_by_the_filter():
    # x1' = -c1 x1 + s with s = band (constant): x1 -> band / c1
    c = ETSMC(c1=0.5)
    b = ultimate_band(c)
    G = sliding_dynamics(c)
    r = ct.step_response(G * b.s, T=np.linspace(0, 40, 2001))
    assert r.outputs[-1] == pytest.approx(b.e1, rel=1e-6)


@pytest.mark.parametrize("xn", [0.0, 1e-3, 0.5, 2.0])
def test_inter_event_lower_bound_closed_form(xn):
    c = ETSMC()
    cn = math.sqrt(0.5 ** 2 + 1)
    rho = (1 + cn) * 10.0 * xn
    expected = (1 / 10.0) * math.log(1 + 0.1 * 0.1 / (cn * (rho + 8.0)))
    assert inter_event_lower_bound(PZS001, c, xn) == pytest.approx(expected, rel=1e-12)


def test_inter_event_lower_bound_L_argument_and_arrays():
    c = ETSMC()
    L = lipschitz_constant(PZS001)
    cn = math.hypot(0.5, 1)
    expected = math.log1p(0.01 / (cn * ((1 + cn) * L * 0.1 + 8.0))) / L
    assert inter_event_lower_bound(PZS001, c, 0.1, L="lipschitz") == pytest.approx(expected)
    assert inter_event_lower_bound(PZS001, c, 0.1, L=L) == pytest.approx(expected)
    arr = inter_event_lower_bound(PZS001, c, np.array([0.0, 0.1]))
    assert arr.shape == (2,) and arr[0] > arr[1]
    with pytest.raises(ValueError, match="xtilde_norm"):
        inter_event_lower_bound(PZS001, c, -1.0)
    with pytest.raises(ValueError, match="lipschitz"):
        inter_event_lower_bound(PZS001, c, L="huge")


def test_inter_event_bound_is_the_time_for_the_comparison_solution_to_reach_threshold():
    # (26): ||e(t)|| <= (rho + Ks)/L (exp(L t) - 1); at the bound it equals sigma mu/(L ||c||)
    c = ETSMC(c1=1.3, Ks=3.0, sigma=0.4, mu=0.2, L=25.0)
    xn = 0.07
    T = inter_event_lower_bound(PZS001, c, xn)
    rho = (1 + math.hypot(1.3, 1)) * 25.0 * xn
    e_at_T = (rho + 3.0) / 25.0 * math.expm1(25.0 * T)
    assert e_at_T == pytest.approx(0.4 * 0.2 / (25.0 * math.hypot(1.3, 1)), rel=1e-12)


def test_sliding_settling_time_and_dynamics():
    c = ETSMC(c1=0.5)
    assert sliding_settling_time(c, 1.0, 0.02) == pytest.approx(math.log(50) / 0.5)
    assert sliding_settling_time(c, 0.01, 0.02) == 0.0
    G = sliding_dynamics(c)
    assert np.allclose(ct.poles(G), [-0.5])
    r = ct.initial_response(ct.ss(G), T=np.linspace(0, 10, 101), X0=[1.0])
    # x1(t) = exp(-c1 t) on the surface
    C = ct.ss(G).C[0, 0]
    assert np.allclose(r.outputs, C * np.exp(-0.5 * r.time), rtol=1e-4, atol=1e-8)


# ----------------------------------------------------------------------------
# the hold drift
# ----------------------------------------------------------------------------
def test_hold_drift_terms_closed_form():
    p, c = PZS001, ETSMC()
    a, b = p.K / p.M, p.B / p.M
    theta = 0.1 * 0.1 / (10.0 * math.hypot(0.5, 1))
    state = math.hypot(-a, 0.5 - b) * theta          # ||c^T A|| theta
    kmax = p.alpha * p.P                               # beta < gamma for Table 1
    du = (state + 2 * 8.0) / (p.g1 * (1 - kmax / p.P))
    d = hold_drift(p, c, Step(1.0), 1.0)
    assert d.state == pytest.approx(state, rel=1e-12)
    assert d.paper_state == pytest.approx(0.01)
    assert d.hysteresis == pytest.approx(a * kmax * du, rel=1e-12)
    assert d.reference == 0.0
    assert d.total == pytest.approx(state + a * kmax * du, rel=1e-12)
    assert not d.holds
    # an isolated switch of sign(s) at h = 0 (voltage jump 2Ks/g1, slope alpha P) alone adds
    # (K/M) alpha P 2Ks/g1 = 2 alpha Ks > Ks: the worst case inside D's hysteresis term
    assert a * kmax * 2 * 8.0 / p.g1 == pytest.approx(2 * p.alpha * 8.0)
    assert d.hysteresis > 2 * p.alpha * 8.0 > 8.0


def test_hold_drift_reference_term_for_a_sine():
    p = PZS001
    a, b = p.K / p.M, p.B / p.M
    d = hold_drift(p, ETSMC(), Sine(1.0, 2.0), 10.0, max_hold=1e-3)
    # r' = xd''' + a xd' + b xd''; for A sin(wt): sup|r'| = A w sqrt((a - w^2)^2 + (b w)^2)
    w = 2.0
    expected = w * math.hypot(a - w * w, b * w) * 1e-3
    assert d.reference == pytest.approx(expected, rel=1e-6)


def test_observed_drift_matches_direct_sdot_and_stays_below_the_bound():
    # a design for which the bound holds: small hysteresis, threshold 4x smaller
    p = PZS001.replace(alpha=0.2)
    c = ETSMC(L=40.0)
    r = simulate(Step(1.0), 0.15, params=p, controller=c)
    d = hold_drift(p, c, Step(1.0), 0.15, max_hold=float(r.inter_event_times.max()))
    obs = observed_hold_drift(r)
    assert d.holds
    assert 0 < obs <= d.total
    # independent evaluation at the end of each hold: s' from the plant equations
    te, (e1, e2), u, hm = r.t_events, r.e_events, r.u_events, r.h_events
    a, b = p.K / p.M, p.B / p.M
    i = np.arange(5, te.size - 1)
    # the jump applied at event i moved h from hm[i] to hm[i+1]
    w = p.P * u[i] - hm[i + 1]
    acc_end = -a * (e1[i + 1] + 1.0 - w) - b * e2[i + 1]
    sdot_end = 0.5 * e2[i + 1] + acc_end
    d_end = sdot_end + 8.0 * np.sign(r.s_events[i])
    assert np.max(np.abs(d_end)) <= obs * (1 + 1e-9)
    assert np.max(np.abs(d_end)) > 0.5 * obs


# ----------------------------------------------------------------------------
# check_etsmc: every check fails for a violating design and passes for a satisfying one
# ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def paper_step():
    return check_etsmc(PZS001, ETSMC(), Step(1.0), 0.5)


def test_paper_settings_lipschitz_fails_and_Ks_gt_mu_passes(paper_step):
    rep = paper_step
    assert [ch.key for ch in rep.checks] == ["Ks_gt_mu", "lipschitz", "band", "inter_event",
                                             "zeno", "sliding", "model_error", "liveness"]
    assert rep["Ks_gt_mu"].passed
    assert not rep["lipschitz"].passed
    assert "9980" in rep["lipschitz"].detail and "10" in rep["lipschitz"].detail
    lip = rep["lipschitz"].values["lipschitz_constant"]
    assert lip == pytest.approx(lipschitz_constant(PZS001))
    assert not rep.passed
    # the findings for the paper's step: band and (22) hold, sliding condition does not
    assert rep["band"].passed and rep["inter_event"].passed and rep["zeno"].passed
    assert not rep["sliding"].passed


def test_report_is_printable_and_exportable(paper_step):
    import json

    text = str(paper_step)
    for ch in paper_step.checks:
        assert ch.name in text
    assert "FAIL" in text and "pass" in text
    d = json.loads(json.dumps(paper_step.as_dict()))
    assert d["passed"] is False
    assert [c["passed"] for c in d["checks"]] == [ch.passed for ch in paper_step.checks]
    assert "| check |" in paper_step.table(markdown=True)
    with pytest.raises(KeyError):
        paper_step["nope"]


def test_Ks_gt_mu_fails_for_violating_design():
    with pytest.warns(DesignWarning):
        c = ETSMC(Ks=0.05, mu=0.1)
    rep = check_etsmc(PZS001, c, Step(1.0), 0.05)
    assert not rep["Ks_gt_mu"].passed


def test_lipschitz_passes_for_large_L():
    rep = check_etsmc(PZS001, ETSMC(L=1e4), Step(1.0), 0.002)
    assert rep["lipschitz"].passed


@pytest.fixture(scope="module")
def sine_on_reference():
    """The paper's design started on the reference of a sine (one study, two tests)."""
    return check_etsmc(PZS001, ETSMC(), Sine(1.0, 1.0), 0.3, initial_state={"ydot": 1.0})


def test_band_fails_when_left_and_when_never_reached(sine_on_reference):
    # starting on the reference of a sine: the band is entered at t = 0 and then left
    rep = sine_on_reference
    assert not rep["band"].passed
    assert rep["band"].values["observed_max"] > rep["band"].values["band"]
    # tiny Ks: the held voltage barely moves the stage, the trigger never fires
    rep = check_etsmc(PZS001, ETSMC(Ks=0.2), Step(1.0), 0.5)
    assert not rep["band"].passed and "never entered" in rep["band"].detail


def test_inter_event_bound_fails_on_reference_when_started_on_it(sine_on_reference):
    rep = sine_on_reference
    ch = rep["inter_event"]
    assert not ch.passed and ch.values["violations"] >= 1 and ch.values["worst_ratio"] < 1
    # independent recomputation of (22) at the events of that run
    r = rep.response
    xn = np.hypot(*r.e_events[:, :-1])
    cn = math.hypot(0.5, 1)
    lb = np.log1p(0.01 / (cn * ((1 + cn) * 10 * xn + 8))) / 10
    assert int(np.sum(r.inter_event_times < lb * (1 - 1e-9))) == ch.values["violations"]


def test_zeno_fails_for_a_tiny_threshold_and_passes_otherwise(paper_step):
    rep = check_etsmc(PZS001, ETSMC(L=1e9), Step(1.0), 0.01)
    assert not rep["zeno"].passed and "Zeno" in rep["zeno"].detail
    assert paper_step["zeno"].passed


def test_sliding_condition_passes_for_a_satisfying_design():
    rep = check_etsmc(PZS001.replace(alpha=0.2), ETSMC(L=40.0), Step(1.0), 0.15)
    assert rep["sliding"].passed
    assert rep["sliding"].values["observed_max"] < rep["sliding"].values["bound"] < 8.0
    assert rep["band"].passed and rep["inter_event"].passed


def test_check_accepts_a_precomputed_response():
    r = simulate(Step(1.0), 0.2)
    rep = check_etsmc(response=r)
    assert rep.response is r and rep.T == pytest.approx(0.2)
    with pytest.raises(ValueError, match="continuous"):
        check_etsmc(response=simulate(Step(1.0), 0.01, trigger="periodic", dt=1e-4))




# ----------------------------------------------------------------------------
# the drift, evaluated independently from the event records and the paper's (1), (7)
# ----------------------------------------------------------------------------
def _drift_at_hold_ends(r):
    """d = s' + Ks sign(s(t_i)) at the start and at the end of every hold of run ``r``.

    Written from the event records alone: during hold i the voltage is u_i and h is the
    value after the jump, which is the h recorded just before event i+1 (for the last hold:
    the h output at t_final). s' = c1 x̃2 + (ÿ - ẍd) with M ÿ = K (P u - h - y) - B ẏ (1).
    """
    p, c, ref = r.plant_params, r.controller, r.reference
    assert r.time[-1] == pytest.approx(r.t_final)
    te = np.append(r.t_events, r.t_final)
    e1 = np.append(r.e_events[0], r.output("e")[-1])
    e2 = np.append(r.e_events[1], r.output("edot")[-1])
    h_plus = np.append(r.h_events[1:], r.output("h")[-1])
    w = p.P * r.u_events - h_plus
    sgn = np.sign(r.s_events)

    def d(k, hold):
        xd, xd1, xd2, _ = ref.derivatives(te[k])
        y, v = e1[k] + xd, e2[k] + xd1
        acc = (p.K * (w[hold] - y) - p.B * v) / p.M
        return c.c1 * e2[k] + (acc - xd2) + c.Ks * sgn[hold]

    i = np.arange(r.n_events)
    return d(i, i), d(i + 1, i), sgn


def test_sliding_counts_only_drift_away_from_the_surface():
    # a fast sine: the reference pulls s towards the surface in many holds (|d| >= Ks but
    # d sign(s(t_i)) < -Ks); only drift away from the surface breaks (19)
    rep = check_etsmc(PZS001, ETSMC(), Sine(1.0, 20.0), 0.1, points_per_hold=2)
    ch = rep["sliding"]
    d0, d1, sgn = _drift_at_hold_ends(rep.response)
    away = np.maximum(d0 * sgn, d1 * sgn)
    n_away = int(np.sum(away > 8.0))
    n_abs = int(np.sum(np.maximum(np.abs(d0), np.abs(d1)) >= 8.0))
    n_toward = int(np.sum(np.minimum(d0 * sgn, d1 * sgn) < -8.0))
    n = rep.response.n_events
    assert n_toward > 100 and n_abs > 100 * max(n_away, 1)     # the old rule counted these
    assert abs(ch.values["fraction_of_holds_violating"] * n - n_away) <= 0.5
    assert ch.values["observed_max"] == pytest.approx(max(np.abs(d0).max(), np.abs(d1).max()),
                                                      rel=1e-9)
    assert ch.values["observed_max_away"] == pytest.approx(away.max(), rel=1e-9)
    assert "away from the surface" in ch.detail


def test_paper_step_reaching_holds_after_every_event_and_fails_late_in_long_holds(paper_step):
    # the module notes: 2 alpha Ks is a worst case (isolated switch at h = 0); in the run,
    # d sign(s(t_i)) < Ks right after every event, and the holds that violate (19) are long
    # ones, violating at their end
    r = paper_step.response
    d0, d1, sgn = _drift_at_hold_ends(r)
    switched = np.r_[False, sgn[1:] != sgn[:-1]]
    assert switched.sum() > 1000
    assert np.all(d0 * sgn < 8.0)
    late = d1 * sgn > 8.0
    assert late.sum() > 0
    holds = np.diff(np.append(r.t_events, r.t_final))
    assert holds[late].min() > 3 * np.median(holds)
    assert paper_step["sliding"].values["fraction_of_holds_violating"] > 0


# ----------------------------------------------------------------------------
# the slope bound of the hysteresis
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("beta, gamma", [(0.0087, 0.1137), (0.2, 0.05), (0.1, 0.1)])
def test_slope_bound_is_sup_of_dh_du_on_the_invariant_set(beta, gamma):
    p = PZS001.replace(beta=beta, gamma=gamma)
    ap = TABLE1["alpha"] * TABLE1["P"]
    z0 = ap / (beta + gamma)
    expected = ap + max(0.0, beta - gamma) * z0          # closed form, written out here
    assert slope_bound(p) == pytest.approx(expected, rel=1e-14)
    # dh/du = alpha P - beta d h - gamma |h| (2)/u' on a grid of |h| <= z0, both directions
    h = np.linspace(-z0, z0, 2001)
    slopes = [ap - beta * d * h - gamma * np.abs(h) for d in (1.0, -1.0)]
    sup = max(np.abs(s).max() for s in slopes)
    assert sup == pytest.approx(expected, rel=1e-12)


def test_slope_bound_needs_an_invariant_set():
    with pytest.raises(ValueError, match="z0"):
        slope_bound(PZS001.replace(beta=-0.2))
    with pytest.raises(TypeError, match="params"):
        slope_bound("PZS001")


# ----------------------------------------------------------------------------
# bad input: a clear error naming the argument
# ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "call, exc, match",
    [
        (lambda r: check_etsmc(response=r, points_per_hold=0), ValueError, "points_per_hold"),
        (lambda r: check_etsmc(response=r, points_per_hold=2.5), TypeError, "points_per_hold"),
        (lambda r: check_etsmc(response="x"), TypeError, "response"),
        (lambda r: check_etsmc(response=r, T=1.0), ValueError, "`T`"),
        (lambda r: check_etsmc(response=r, reference=Step(2.0)), ValueError, "reference"),
        (lambda r: check_etsmc(reference="x", T=0.01), TypeError, "reference"),
        (lambda r: check_etsmc(T=float("nan")), ValueError, "`T`"),
        (lambda r: check_etsmc(response=r, min_inter_event=-1), ValueError, "min_inter_event"),
        (lambda r: observed_hold_drift("x"), TypeError, "resp"),
        (lambda r: observed_hold_drift(r, points_per_hold=1), ValueError, "points_per_hold"),
        (lambda r: hold_drift(T=0.0), ValueError, "`T`"),
        (lambda r: hold_drift(max_hold=float("inf")), ValueError, "max_hold"),
        (lambda r: hold_drift(reference=1.0), TypeError, "reference"),
        (lambda r: inter_event_lower_bound(L=float("nan")), ValueError, "`L`"),
        (lambda r: sliding_settling_time(band=0.0), ValueError, "band"),
        (lambda r: sliding_settling_time(e1_0="1"), TypeError, "e1_0"),
    ],
)
def test_bad_input_is_refused_naming_the_argument(call, exc, match):
    r = simulate(Step(1.0), 0.01)
    with pytest.raises(exc, match=match):
        call(r)


def test_inter_event_bound_at_the_simulated_trigger_level():
    # (25) with the true Lipschitz constant at the θ of the trigger actually run
    from piezo_control import ETSMC, PZS001, lipschitz_constant
    from piezo_control.analysis.theorems import inter_event_lower_bound

    c = ETSMC()
    lf, theta = lipschitz_constant(PZS001), c.trigger_threshold
    got = inter_event_lower_bound(PZS001, c, 0.0, L="lipschitz", theta=theta)
    assert got == pytest.approx(math.log1p(lf * theta / c.Ks) / lf, rel=1e-12)
    assert 7.4e-5 < got < 7.6e-5                     # the review's 7.5e-5 s
    # the default theta is the design's own: the paper's (22)
    assert inter_event_lower_bound(PZS001, c, 0.3, L=c.L, theta=theta) == \
        pytest.approx(inter_event_lower_bound(PZS001, c, 0.3), rel=1e-12)


@pytest.mark.slow
def test_check_of_a_run_stopped_early_by_max_events():
    # found by the tuner: a huge switching gain with a tiny trigger threshold makes the
    # continuous run stop at max_events long before T; the band check must still report
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DesignWarning)
        d = ETSMC(c1=131.0, Ks=51714.0, sigma=0.5, mu=1.87, L=10.0)
    # the event-storm guard would stop it after 10,000 events (0.14 ms): lifted here, so
    # that the run reaches max_events as the tuner's did
    run = simulate(Step(1.0), 2.0, params=PZS001, controller=d, trigger="continuous",
                   max_events=400_000, max_event_rate=math.inf)
    rep = check_etsmc(response=run)
    assert rep.response.status_name == "max_events"
    band = rep["band"]
    t_end = rep.response.t_final
    te, e1 = rep.response.t_events, np.abs(rep.response.e_events[0])
    late = te >= 0.9 * t_end
    assert late.sum() > 1000
    # the reported |x̃1| is taken over the last 10 % of the time simulated (which holds
    # the event instants there), not over an empty window
    assert band.values["e1_observed_end"] >= e1[late].max() > 0
    assert not rep.passed
