"""Tests of piezo_control.analysis.linear: branch plants, margins and PID gains against closed forms
written out here from (1)–(2), and bad input refused with an error naming the argument."""

import math
import warnings

import control as ct
import numpy as np
import pytest

from piezo_control.analysis.linear import (
    baseline_open_loops,
    branch_margins,
    branch_plants,
    pid_gains,
    pid_tf,
)
from piezo_control.model.params import PZS001

TABLE1 = dict(M=0.0059, B=0.2336, K=58.8796, P=0.0184, alpha=0.5724, beta=0.0087, gamma=0.1137)
Z0 = TABLE1["alpha"] * TABLE1["P"] / (TABLE1["beta"] + TABLE1["gamma"])


# ----------------------------------------------------------------------------
# linear analysis
# ----------------------------------------------------------------------------
def test_branch_plants_and_margins_closed_form():
    h0 = 0.05
    plants = branch_plants(PZS001, h0=h0)
    t = TABLE1
    for name, d in (("loading", 1), ("unloading", -1)):
        kh = t["alpha"] * t["P"] - t["beta"] * d * h0 - t["gamma"] * abs(h0)
        assert float(np.real(ct.dcgain(plants[name]))) == pytest.approx(t["P"] - kh)
    m = branch_margins(PZS001, h0=h0)
    # the plant alone: DC gain < 1 and |G| < 1 everywhere -> no gain crossover
    assert all(math.isinf(v["gm"]) for v in m.values())
    for name, d in (("loading", 1), ("unloading", -1)):
        kh = t["alpha"] * t["P"] - t["beta"] * d * h0 - t["gamma"] * abs(h0)
        assert m[name]["dc_gain"] == pytest.approx(t["P"] - kh)
        assert m[name]["k_h"] == pytest.approx(kh)


def test_pid_gains_place_the_poles():
    p = 100.0
    g = pid_gains(PZS001, bandwidth=p)
    t = TABLE1
    poles = np.roots([t["M"], t["B"] + t["K"] * g["Kd"], t["K"] * (1 + g["Kp"]), t["K"] * g["Ki"]])
    assert np.allclose(poles, -p, rtol=1e-3)
    cl = ct.feedback(baseline_open_loops(PZS001, gains=g)["pid + inverse"], 1)
    # unity feedback of C(s) K/(Ms^2+Bs+K): M s^3 + (B+K Kd) s^2 + K(1+Kp) s + K Ki
    assert np.allclose(np.sort_complex(ct.poles(cl)), np.sort_complex(poles), atol=1e-2)


def test_baseline_open_loop_margins_are_positive():
    loops = baseline_open_loops(PZS001, h0=0.05)
    for name, L in loops.items():
        gm, pm, sm, wpc, wgc, wms = ct.stability_margins(L)
        assert pm > 0, name
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # matplotlib/python-control notices under Agg
        from piezo_control.analysis.linear import bode, step

        cplt = bode(loops)
        assert len(cplt.lines) > 0
        steps = step({k: ct.feedback(v, 1) for k, v in loops.items()}, T=0.2)
        assert all(abs(float(r.outputs[-1]) - 1.0) < 0.05 for r in steps.values())


def test_analysis_still_exports_the_linear_names():
    import piezo_control
    import piezo_control.analysis.linear as linear
    import piezo_control.analysis.theorems as analysis

    for name in linear.__all__:
        assert getattr(analysis, name) is getattr(linear, name)
    for name in ("branch_plants", "branch_margins", "pid_gains", "baseline_open_loops"):
        assert getattr(piezo_control, name) is getattr(linear, name)


def test_pid_gains_closed_form_at_a_huge_bandwidth():
    # p = 1e100: Ki = p^3 M/K is still a float; Kp, Kd from the formulas written out here
    g = pid_gains(PZS001, bandwidth=1e100)
    m_k = TABLE1["M"] / TABLE1["K"]
    assert g["Ki"] == pytest.approx(1e300 * m_k, rel=1e-12)
    assert g["Kp"] == pytest.approx(3e200 * m_k, rel=1e-12)
    assert g["Kd"] == pytest.approx(3e100 * m_k, rel=1e-12)


def test_operating_point_on_the_edge_of_the_invariant_set_is_accepted():
    m = branch_margins(PZS001, h0=-Z0)
    # at h0 = -z0, k_h = alpha P - beta d h0 - gamma |h0|: loading (d = +1) moves h back
    # towards zero, unloading (d = -1) is saturated (k_h = alpha P - (beta + gamma) z0 = 0)
    kh = TABLE1["alpha"] * TABLE1["P"] + TABLE1["beta"] * Z0 - TABLE1["gamma"] * Z0
    assert m["loading"]["k_h"] == pytest.approx(kh, rel=1e-9)
    assert m["unloading"]["k_h"] == pytest.approx(0.0, abs=1e-12)


def test_unbounded_hysteresis_huge_h0_gives_a_clear_error():
    # no invariant set (beta + gamma <= 0): h0 is not range-checked, but the margins of
    # a plant with an overflowing gain are refused instead of raising LinAlgError
    p = PZS001.replace(beta=0.1, gamma=-0.2)
    assert not p.has_bounded_hysteresis
    with pytest.raises(ValueError, match="stability margins"):
        branch_margins(p, h0=1e200)
    with pytest.raises(ValueError, match="h0"):
        branch_margins(p, h0=1e308)
    # a moderate h0 is still analysed: k_h = alpha P - beta d h0 - gamma |h0|
    m = branch_margins(p, h0=1.0)
    assert m["loading"]["k_h"] == pytest.approx(TABLE1["alpha"] * TABLE1["P"] - 0.1 + 0.2)


@pytest.mark.parametrize(
    "call, exc, match",
    [
        (lambda: branch_margins(h0=1e308), ValueError, "h0"),
        (lambda: branch_margins(h0=float("nan")), ValueError, "h0"),
        (lambda: branch_plants(h0=1.01 * Z0), ValueError, "h0"),
        (lambda: branch_plants(h0="0"), TypeError, "h0"),
        (lambda: branch_plants("PZS001"), TypeError, "params"),
        (lambda: branch_margins(controller="pid"), TypeError, "controller"),
        (lambda: pid_gains(bandwidth=1e308), ValueError, "bandwidth"),
        (lambda: pid_gains(bandwidth=0.0), ValueError, "bandwidth"),
        (lambda: pid_gains(bandwidth=float("inf")), ValueError, "bandwidth"),
        (lambda: baseline_open_loops(h0=1e308), ValueError, "h0"),
    ],
)
def test_bad_input_is_refused_naming_the_argument(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


def test_pid_tf_is_the_pid():
    g = {"Kp": 2.0, "Ki": 3.0, "Kd": 0.5}
    C = pid_tf(g)
    w = np.array([0.5, 7.0])
    assert np.allclose(C(1j * w), 2.0 + 3.0 / (1j * w) + 0.5j * w)
    assert C.input_labels == ["e"] and C.output_labels == ["w"]
    assert math.isfinite(float(np.abs(C(1j))))
