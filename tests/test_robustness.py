"""Robustness to model error (piezo_control.analysis.robustness) and the liveness check.

References: the residual is checked against ṡ computed by hand from the stage's equations
(1) and (7) with u from ``smc_law`` (and against a tight ``solve_ivp`` finite difference);
the P and α margins against their closed forms; the hysteresis path against the closed-form
monotone branch of (2); the margins against simulations inside and outside them.
"""

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from piezo_control import ETSMC, PZS001, PeriodicSMC, Sine, Step, simulate
from piezo_control.analysis.robustness import (
    PARAMETERS,
    classify_run,
    confirm_margin,
    operating_range,
    residual_terms,
    robustness_margin,
    simulated_margin,
    sliding_residual,
)
from piezo_control.analysis.theorems import check_etsmc
from piezo_control.controllers.smc import LawConstants, smc_law

PAPER = ETSMC()
A = PZS001.K / PZS001.M
B = PZS001.B / PZS001.M


def _random_pair(rng):
    """A stage near Table 1 and a model with every parameter off by up to ±5 %."""
    stage = PZS001.replace(**{n: getattr(PZS001, n) * rng.uniform(0.9, 1.1) for n in PARAMETERS})
    model = stage.replace(**{n: getattr(stage, n) * rng.uniform(0.95, 1.05) for n in PARAMETERS})
    return stage, model


def _random_state(rng):
    return dict(y=rng.uniform(-2, 2), ydot=rng.uniform(-5, 5), h_p=rng.uniform(-0.08, 0.08),
                h_m=rng.uniform(-0.08, 0.08), xd=rng.uniform(-2, 2), v=rng.uniform(-5, 5),
                acc=rng.uniform(-50, 50))


def _sdot_by_hand(st, stage, model, c):
    """ṡ from (1) and (7) with u from smc_law: ÿ = (K/M)(P u - h - y) - (B/M) ẏ."""
    k = LawConstants(model, c)
    e1, e2 = st["y"] - st["xd"], st["ydot"] - st["v"]
    u, s = smc_law(e1, e2, st["h_m"], st["xd"], st["v"], st["acc"], k)
    yddot = stage.K / stage.M * (stage.P * u - st["h_p"] - st["y"]) - stage.B / stage.M * st["ydot"]
    return c.c1 * e2 + yddot - st["acc"], s


# ----------------------------------------------------------------------------
# the residual
# ----------------------------------------------------------------------------
def test_residual_matches_sdot_from_the_stage_equations():
    rng = np.random.default_rng(1)
    for _ in range(200):
        stage, model = _random_pair(rng)
        c = ETSMC(c1=rng.uniform(0.1, 5), Ks=rng.uniform(1, 20))
        st = _random_state(rng)
        sdot, s = _sdot_by_hand(st, stage, model, c)
        terms = residual_terms(st["y"], st["ydot"], st["h_p"], st["h_m"], st["v"], st["acc"],
                               stage=stage, model=model, controller=c)
        assert terms["r"] == pytest.approx(stage.K * stage.P / stage.M
                                           / (model.K * model.P / model.M), rel=1e-14)
        expected = sdot + terms["r"] * c.Ks * np.sign(s)
        scale = A * (abs(st["y"]) + 0.1) + 50
        assert terms["total"] == pytest.approx(expected, abs=1e-9 * scale)
        assert sum(terms[k] for k in ("stiffness", "damping", "hysteresis", "reference",
                                      "error")) == pytest.approx(terms["total"], abs=1e-9 * scale)


def test_residual_matches_a_finite_difference_of_the_simulated_stage():
    # the stage (1) integrated with the voltage held (h constant: u' = 0) and a polynomial
    # reference; (s(ε) - s(-ε)) / 2ε -> ṡ at 0
    rng = np.random.default_rng(2)
    for _ in range(5):
        stage, model = _random_pair(rng)
        st = _random_state(rng)
        k = LawConstants(model, PAPER)
        u, s0 = smc_law(st["y"] - st["xd"], st["ydot"] - st["v"], st["h_m"], st["xd"], st["v"],
                        st["acc"], k)

        def rhs(t, x, u=u, stage=stage, st=st):
            return [x[1], stage.K / stage.M * (stage.P * u - st["h_p"] - x[0])
                    - stage.B / stage.M * x[1]]

        def s_at(t, st=st, rhs=rhs):
            sol = solve_ivp(rhs, (0.0, t), [st["y"], st["ydot"]], rtol=1e-12, atol=1e-14,
                            method="DOP853")
            y, v = sol.y[:, -1]
            xd = st["xd"] + st["v"] * t + 0.5 * st["acc"] * t * t
            return PAPER.c1 * (y - xd) + (v - st["v"] - st["acc"] * t)

        eps = 1e-6
        fd = (s_at(eps) - s_at(-eps)) / (2 * eps)
        delta = sliding_residual(st["y"], st["ydot"], st["h_p"], st["h_m"], st["v"], st["acc"],
                                 stage=stage, model=model)
        r = stage.g1 / model.g1
        assert fd == pytest.approx(-r * PAPER.Ks * np.sign(s0) + delta, rel=1e-5, abs=1e-3)


def test_residual_is_zero_for_an_exact_model():
    rng = np.random.default_rng(3)
    y, yd, h, v, acc = (rng.uniform(-3, 3, 500) for _ in range(5))
    terms = residual_terms(y, yd, h, h, v, acc, stage=PZS001, model=PZS001)
    assert terms["r"] == 1.0
    assert np.max(np.abs(terms["total"])) <= 1e-12 * A
    rm = robustness_margin(PZS001, PAPER, Sine(1.0, 1.0), parameters=("P",))
    assert rm.nominal_residual <= 1e-9 and rm.nominal_dominant == "none"


# ----------------------------------------------------------------------------
# the operating range and the margins against closed forms
# ----------------------------------------------------------------------------
def test_operating_path_is_the_exact_inverse_and_the_monotone_branch():
    rng = operating_range(PZS001, PAPER, Step(1.0), n_points=101)
    assert np.allclose(PZS001.P * rng.u - rng.h_stage, 1.0, atol=1e-9)
    # a step from rest: one monotone rise; on it g = h obeys dg/du = αP - (β + γ) g
    k = PZS001.beta + PZS001.gamma
    z0 = PZS001.alpha * PZS001.P / k
    assert rng.h_stage[-1] == pytest.approx(z0 * -math.expm1(-k * rng.u[-1]), rel=1e-9)
    sine = operating_range(PZS001, PAPER, Sine(1.0, 1.0))
    assert sine.T == pytest.approx(2 * math.pi) and sine.e1 == pytest.approx(0.02)
    assert sine.e2 == pytest.approx(0.02)


@pytest.mark.parametrize("ref", [Step(1.0), Sine(1.0, 1.0), Step(2.5)])
def test_P_margin_closed_form(ref):
    # P alone in error: Δ = (r-1)(a y + b ẏ + ẍd - c1 x̃2), |r-1|/r = |δ|, so the margin is
    # Ks / sup(|a xd + b ẋd + ẍd| + a E1 + |b - c1| E2) on both sides
    rm = robustness_margin(PZS001, PAPER, ref, parameters=("P",))
    t = np.linspace(0, rm.T, 2001)
    xd, v, acc, _ = ref.derivatives(t)
    sup = np.max(np.abs(A * xd + B * v + acc)) + A * 0.02 + abs(B - PAPER.c1) * 0.02
    lo, hi = rm.margins["P"]
    assert lo == pytest.approx(PAPER.Ks / sup, rel=1e-5)
    assert hi == pytest.approx(PAPER.Ks / sup, rel=1e-5)
    assert rm.dominant["P"] == ("stiffness", "stiffness")


def test_paper_design_margin_in_P_is_well_under_one_percent():
    rm = robustness_margin(PZS001, PAPER, Step(1.0))
    assert rm.margin("P") == pytest.approx(7.859e-4, rel=1e-3)
    assert rm.smallest == ("P", rm.margin("P"))
    # ≈ K/M · 1 µm per 1 % of P, i.e. ~100 against Ks = 8
    assert rm.per_percent["P"][0] == pytest.approx(A * 1.02 * 0.01 / 1.01, rel=0.01)
    assert set(rm.margins) == set(PARAMETERS)
    text = str(rm)
    assert "0.07859 %" in text and "stiffness" in text
    d = rm.as_dict()
    assert d["margins"]["P"]["minus"] == rm.margins["P"][0]
    assert d["convention"].startswith("model value = stage value")
    assert json.loads(json.dumps(d))["margins"]["alpha"]["dominant_plus"] == "hysteresis"


def test_alpha_margin_closed_form():
    # α alone: r = 1 and h_m = (1 + δ) h_p along the path (h scales with αP), so
    # Δ = a (h_m - h_p) = a δ h_p and the margin is Ks / (a sup|h_p|) on both sides
    rm = robustness_margin(PZS001, PAPER, Step(1.0), parameters=("alpha",))
    q = PAPER.Ks / (A * np.max(np.abs(operating_range().h_stage)))
    assert rm.margins["alpha"] == pytest.approx((q, q), rel=1e-5)
    assert rm.dominant["alpha"] == ("hysteresis", "hysteresis")


def test_margins_monotone():
    ks = [robustness_margin(PZS001, ETSMC(Ks=k), Step(1.0), parameters=("P",)).margin("P")
          for k in (2.0, 4.0, 8.0, 16.0)]
    assert np.all(np.diff(ks) > 0)
    assert ks[1] == pytest.approx(2 * ks[0], rel=1e-5)          # ∝ Ks
    amps = [robustness_margin(PZS001, PAPER, Step(a), parameters=("P", "gamma")).margin("P")
            for a in (0.5, 1.0, 2.0)]
    assert np.all(np.diff(amps) < 0)
    # the margin's ratio crosses 1 exactly there: just inside holds, just outside not
    rm = robustness_margin(PZS001, PAPER, Sine(1.0, 1.0), parameters=("P",),
                           model=PZS001.replace(P=PZS001.P * (1 + 0.9 * 7.859e-4)))
    assert 0.85 < rm.nominal_ratio < 0.95 and rm.nominal_dominant == "stiffness"


def test_large_margins_are_capped_and_reported():
    rm = robustness_margin(PZS001, PAPER, Step(1.0), parameters=("B", "K"), max_error=0.5)
    assert rm.margins["B"] == (0.5, 0.5) and rm.capped["B"] == (True, True)
    assert ">=50 %" in str(rm)


# ----------------------------------------------------------------------------
# confirmation by simulation (periodic trigger, dt = 0.1 ms, 2 s)
# ----------------------------------------------------------------------------
def _run(ref, factor, margin, law="etsmc"):
    model = PZS001.replace(P=PZS001.P * (1 + factor * margin))
    if law == "smc":
        return simulate(ref, 2.0, params=PZS001, controller=PeriodicSMC(model, PAPER),
                        trigger="periodic", dt=1e-4, y_limit=5.0)
    return simulate(ref, 2.0, params=PZS001, model=model, trigger="periodic", dt=1e-4,
                    y_limit=5.0)


MARGIN_P = 7.859e-4


@pytest.mark.parametrize("ref", [Step(1.0), Sine(1.0, 1.0)])
@pytest.mark.parametrize("factor", [0.9, -0.9])
def test_inside_the_margin_the_loop_tracks(ref, factor):
    # the law (8) the margin is proven for (sampled every 0.1 ms), and the ETSMC on the step
    nominal = simulate(ref, 2.0, trigger="periodic", dt=1e-4)
    laws = ("etsmc", "smc") if isinstance(ref, Step) else ("smc",)
    for law in laws:
        r = _run(ref, factor, MARGIN_P, law)
        assert r.success and classify_run(r) == "tracks"
        e, e0 = np.abs(r.output("e")), np.abs(nominal.output("e"))
        late = r.time > 1.8
        assert np.max(e[late]) < np.max(e0[late]) + 0.05


def test_the_etsmc_on_a_sine_breaks_inside_the_margin_of_the_continuous_law():
    # documented limitation: the hold drift of (14) adds to the residual; at half the
    # margin the ETSMC still tracks the sine, at 0.9 of it it does not
    assert classify_run(_run(Sine(1.0, 1.0), 0.5, MARGIN_P)) == "tracks"
    assert classify_run(_run(Sine(1.0, 1.0), -0.5, MARGIN_P)) == "tracks"
    assert classify_run(_run(Sine(1.0, 1.0), 0.9, MARGIN_P)) == "stalled"


@pytest.mark.parametrize(("ref", "factor", "outcome"), [
    (Step(1.0), 3.0, "stalled"), (Step(1.0), -3.0, "stalled"),
    (Sine(1.0, 1.0), 2.0, "stalled"), (Sine(1.0, 1.0), -3.0, "diverged")])
def test_outside_the_margin_the_loop_breaks(ref, factor, outcome):
    assert classify_run(_run(ref, factor, MARGIN_P)) == outcome


def test_one_percent_errors_diverge_or_stall():
    ref = Step(1.0)
    up = simulate(ref, 2.0, params=PZS001.replace(P=1.01 * PZS001.P), model=PZS001,
                  trigger="periodic", dt=1e-4)
    down = simulate(ref, 2.0, params=PZS001.replace(P=0.99 * PZS001.P), model=PZS001,
                    trigger="periodic", dt=1e-4)
    assert classify_run(up) == "diverged" and up.status == 4
    assert classify_run(down) == "stalled"
    assert float(down.output("y")[-1]) == pytest.approx(0.08, abs=0.01)


def test_simulated_margin_is_not_below_the_analytic_one_for_the_law_it_proves():
    d, out = simulated_margin(PZS001, PAPER, Sine(1.0, 1.0), 2.0, sign=-1, law="smc",
                              start=4e-4, rtol=0.05)
    assert d >= MARGIN_P and d < 2 * MARGIN_P and out in ("stalled", "diverged")


# ----------------------------------------------------------------------------
# the two items of check_etsmc
# ----------------------------------------------------------------------------
def test_check_model_error_item():
    rep = check_etsmc(PZS001, PAPER, T=0.1)
    ch = rep["model_error"]
    assert not ch.passed and ch.values["smallest_parameter"] == "P"
    assert "P -0.0786 %/+0.0786 %" in ch.detail
    assert check_etsmc(PZS001, PAPER, T=0.1, model_tolerance=5e-4)["model_error"].passed


def test_liveness_item_fails_a_silent_trigger():
    big = ETSMC(sigma=0.9, mu=2.0)
    assert big.trigger_threshold >= 0.04
    rep = check_etsmc(PZS001, big, T=0.5)
    assert rep.response.n_events == 1
    assert float(rep.response.output("e")[-1]) == pytest.approx(-1.0, abs=1e-2)
    ch = rep["liveness"]
    assert not ch.passed and ch.values["events_in_window"] == 0
    assert check_etsmc(PZS001, PAPER, T=0.1)["liveness"].passed
    r = simulate(Step(1.0), 0.5, controller=big, trigger="periodic", dt=1e-4)
    assert classify_run(r) == "stalled"


# ----------------------------------------------------------------------------
# bad input
# ----------------------------------------------------------------------------
def test_bad_input():
    with pytest.raises(ValueError, match="parameters"):
        robustness_margin(parameters=("Q",))
    with pytest.raises(ValueError, match="parameters"):
        robustness_margin(parameters=())
    with pytest.raises(ValueError, match="max_error"):
        robustness_margin(max_error=0.0)
    with pytest.raises(ValueError, match="error_bound"):
        robustness_margin(error_bound=(0.1,))
    with pytest.raises(ValueError, match="error_bound"):
        robustness_margin(error_bound=(0.1, -1.0))
    with pytest.raises(TypeError, match="model"):
        robustness_margin(model="PZS001")
    with pytest.raises(TypeError, match="reference"):
        robustness_margin(PZS001, PAPER, 1.0)
    with pytest.raises(ValueError, match="T"):
        robustness_margin(T=-1.0)
    with pytest.raises(TypeError, match="stage"):
        residual_terms(0, 0, 0, 0, 0, 0, stage=None)
    with pytest.raises(TypeError, match="resp"):
        classify_run("run")
    r = simulate(Step(1.0), 0.01, trigger="periodic", dt=1e-4)
    with pytest.raises(ValueError, match="window"):
        classify_run(r, window=2.0)
    with pytest.raises(ValueError, match="band_factor"):
        classify_run(r, band_factor=0.5)
    with pytest.raises(ValueError, match="sign"):
        simulated_margin(sign=2)
    with pytest.raises(ValueError, match="law"):
        simulated_margin(law="pid")
    with pytest.raises(ValueError, match="model_tolerance"):
        check_etsmc(T=0.01, model_tolerance=-0.01)
    with pytest.raises(ValueError, match="liveness_window"):
        check_etsmc(T=0.01, liveness_window=1.5)


def test_confirm_margin_helper():
    rm = robustness_margin(PZS001, PAPER, Step(1.0), parameters=("P",))
    out = confirm_margin(rm, "P", 2.0, factors=(0.9, 3.0), y_limit=5.0)
    assert out == {(-1, 0.9): "tracks", (-1, 3.0): "stalled", (1, 0.9): "tracks",
                   (1, 3.0): "stalled"}
    with pytest.raises(TypeError, match="margin"):
        confirm_margin(0.001)
    with pytest.raises(ValueError, match="parameter"):
        confirm_margin(rm, "K")
