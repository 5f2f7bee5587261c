"""The real-stage section of the reproduction: cases, classification, margins, text, fig5."""

import math

import numpy as np
import pytest

from piezo_control import PZS001, Actuator, Sine, Spec, Step
from piezo_control.analysis.robustness import robustness_margin
from piezo_control.reproduce.real_stage import (
    REAL_STAGE,
    MidStroke,
    judge,
    mid_stroke,
    plot_real_stage,
    real_stage_section,
    real_stage_study,
)


def test_mid_stroke_is_the_static_balance_after_loading(bw_ref):
    s = mid_stroke(PZS001, 75.0)
    h = bw_ref.jump(0.0, 0.0, 75.0, PZS001)            # solve_ivp of dh/du
    assert s["h"] == pytest.approx(h, rel=1e-9)
    assert s["y"] == pytest.approx(PZS001.P * 75.0 - h, rel=1e-12)
    assert s["u"] == 75.0 and s["ydot"] == 0.0
    # the hysteresis has saturated: αP/(β+γ)
    p = PZS001
    assert s["h"] == pytest.approx(p.alpha * p.P / (p.beta + p.gamma), rel=1e-3)


def test_mid_stroke_reference_shifts_only_the_position():
    for ref in (Step(1.0), Sine(1.0, 2.0)):
        m = MidStroke(ref, 1.5)
        t = np.linspace(0, 3, 7)
        a, b = ref.derivatives(t), m.derivatives(t)
        assert np.allclose(b[0], a[0] + 1.5, rtol=0, atol=1e-15)
        for k in (1, 2, 3):
            assert np.array_equal(a[k], b[k])
        assert m.evaluate(0.7)[0] == pytest.approx(ref.evaluate(0.7)[0] + 1.5, abs=1e-15)
        assert m.amplitude == ref.amplitude
        assert m.derivative_bounds == ref.derivative_bounds


#: What the 1.5 s runs are judged against (the reproduction uses the paper's 9 s claims).
SPEC = Spec(settling_time=1.0, error=3e-3)


@pytest.fixture(scope="module")
def study():
    return real_stage_study({"step": Step(1.0)}, 1.5, specs={"step": SPEC})


def test_model_error_cases_diverge_or_stall(study):
    metrics, runs = study
    rows = metrics["cases"]["step"]
    for d in REAL_STAGE["p_errors"]:
        c, p = rows[f"P{100 * d:+g}% continuous"], rows[f"P{100 * d:+g}% periodic"]
        assert c["model_P_error"] == pytest.approx(1 / (1 + d) - 1, rel=1e-12)
        assert c["trigger"] == "continuous" and p["trigger"] == "periodic"
        if d > 0:       # the stage's P too large: the residual pushes away from s = 0
            assert p["status"] == 4 and p["verdict"].startswith("misses (diverged: ")
            assert c["status_name"] in ("zeno", "max_events")
            assert c["verdict"].startswith(f"misses ({c['status_name']}: ")
            assert c["last_inter_event_s"] < REAL_STAGE["zeno_tol"]
            assert p["outcome"] == c["outcome"] == "misses"
        else:           # too small: the loop stalls off the band, far from the reference
            for row in (c, p):
                assert row["outcome"] == "misses"
                assert row["verdict"].startswith("misses (stalled: ") or \
                    "|x̃1| after the deadline" in row["verdict"]
    # the analytic margin in P is well under 1 %: these errors are all outside it
    rm = robustness_margin(PZS001, reference=Step(1.0), parameters=("P",))
    assert metrics["margins"]["step"]["reference"] == list(rm.margins["P"])
    assert max(rm.margins["P"]) < 0.01


def test_row_figures_match_the_run(study):
    metrics, runs = study
    for key, row in metrics["cases"]["step"].items():
        r = runs["step"][key]
        u = r.u_events[np.isfinite(r.u_events)]
        assert row["max_abs_u"] == pytest.approx(np.max(np.abs(u)))
        assert row["events"] == r.n_events
        assert row["status"] == r.status
    mid = metrics["cases"]["step"]["0-150 V mid-stroke"]
    r = runs["step"]["0-150 V mid-stroke"]
    assert 0.0 <= mid["u_range"][0] and mid["u_range"][1] <= 150.0
    assert r.output("y")[0] == pytest.approx(mid_stroke()["y"])
    noisy = metrics["cases"]["step"]["noise levant"]
    assert noisy["trigger"] == "periodic" and noisy["dt"] == 1e-4
    assert runs["step"]["lag"].actuator == Actuator(tau=1e-4)


def _independent_outcome(r, settling, error, band):
    """A run that stopped early misses; otherwise it meets when |x̃1| leaves the band for the
    last time by the deadline and stays within the error limit after it."""
    if r.status != 0:
        return "misses"
    t, e = np.asarray(r.time), np.abs(np.asarray(r.output("e")))
    out = np.nonzero(e > band)[0]
    settled = out.size == 0 or (out[-1] + 1 < t.size and t[out[-1] + 1] <= settling)
    return "meets" if settled and e[t >= settling].max() <= error else "misses"


def test_verdicts_recomputed_from_the_runs(study):
    """Each row's outcome, and the one assessment (`judge`) against a loose spec that some
    runs meet, recomputed here from the run's samples."""
    metrics, runs = study
    loose = Spec(settling_time=1.0, error=0.9, band_fraction=0.9)
    seen = set()
    for key, row in metrics["cases"]["step"].items():
        r = runs["step"][key]
        assert row["outcome"] == _independent_outcome(r, 1.0, 3e-3, 0.02), key
        want = _independent_outcome(r, 1.0, 0.9, 0.9)
        assert judge(r, loose, 1.5)[0] == want, key
        seen |= {row["outcome"], want}
    assert seen == {"meets", "misses"}          # both kinds are recomputed


def test_no_spec_is_not_judged():
    metrics, _ = real_stage_study({"step": Step(1.0)}, 0.2, settings={"p_errors": ()})
    assert {row["outcome"] for row in metrics["cases"]["step"].values()} == {"not assessed"}


def test_lag_mismatch_is_the_model_path_against_the_stage(study):
    from piezo_control.model.hysteresis import bouc_wen_path

    metrics, runs = study
    r = runs["step"]["lag"]
    h_model = bouc_wen_path(np.concatenate(([0.0], r.u_events)), 0.0, PZS001)[1:]
    # the model's h after update i is the stage's h only without the lag
    want = np.max(np.abs(h_model[:-1] - r.h_events[1:]))
    assert metrics["cases"]["step"]["lag"]["h_mismatch_max"] == pytest.approx(want)
    assert want > 0
    assert metrics["cases"]["step"]["P+1% periodic"]["h_mismatch_max"] is None


def test_section_and_figure(study):
    import json

    import matplotlib.pyplot as plt

    metrics, runs = study
    json.dumps(metrics, allow_nan=False)         # JSON-ready
    text = "\n".join(real_stage_section(metrics, runs))
    assert "## The paper's design on a real stage" in text
    assert "| case | trigger | against the paper's claims (`assess`) | engine status |" in text
    assert "diverged at t =" in text and "misses (diverged: " in text
    assert "periodic, dt = 0.0001 s" in text and "exact (continuous)" in text
    assert f"y = P·75 V − h = {mid_stroke()['y']:.4g} µm" in text
    fig = plot_real_stage(runs)
    try:
        assert len(fig.axes) == 9
        assert all(ax.get_yscale() == "log" for ax in fig.axes)
        assert fig.axes[-1].get_xlabel() == "t [s]"
    finally:
        plt.close(fig)


def test_exact_trigger_budget_scales_with_the_horizon():
    metrics, _ = real_stage_study({"step": Step(1.0)}, 0.3,
                                  settings={"p_errors": (0.01,)})
    st = metrics["settings"]
    assert st["max_events_continuous"] == 10_000
    assert st["p_errors"] == [0.01] and math.isclose(st["T"], 0.3)
    assert set(metrics["cases"]["step"]) >= {"P+1% continuous", "P+1% periodic", "lag"}
