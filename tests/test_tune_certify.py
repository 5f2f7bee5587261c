"""A certified search (tune(..., certify=True)): (16) and Assumption 2 by construction."""

import numpy as np
import pytest

from piezo_control import (
    ETSMC,
    PZS001,
    Actuator,
    Design,
    DesignWarning,
    Sensor,
    Spec,
    Step,
    tune,
)
from piezo_control.cli import main

SPEC = Spec(settling_time=0.2, horizon=0.4)


def spectral_lipschitz(p):
    """‖[[0, 1], [-K/M, -B/M]]‖₂ by numpy's SVD (not the toolbox's formula)."""
    return float(np.linalg.norm(np.array([[0.0, 1.0], [-p.K / p.M, -p.B / p.M]]), 2))


@pytest.fixture(scope="module")
def certified():
    with pytest.warns(DesignWarning, match=r"\(16\)"):   # mu > Ks: the start violates (16)
        start = ETSMC(c1=30, Ks=1500, sigma=0.5, mu=3000)
    d = Design(controller=start, spec=SPEC)
    return tune(d, references=Step(1.0), budget=12, seed=0, certify=True, rounds=0)


def test_every_searched_design_satisfies_16_and_assumption_2(certified):
    lip = spectral_lipschitz(PZS001)
    assert certified.best.L == pytest.approx(lip, rel=1e-12)
    designs = [rec["design"] for rec in certified.history]
    assert len(designs) >= 12
    assert all(d.L >= lip * (1 - 1e-12) for d in designs)
    assert all(d.Ks > d.mu for d in designs)        # the start had mu = 3000 > Ks = 1500
    rep = certified.check(max_events=100_000)
    assert rep["Ks_gt_mu"].passed and rep["lipschitz"].passed


def test_the_report_says_what_holds_and_what_is_assumed(certified):
    cond = certified.conditions()
    assert cond["by_construction"] == ["Ks > μ (16)",
                                       "L >= Lipschitz constant of f (Assumption 2)"]
    assert set(cond["hold"]) | set(cond["do_not_hold"]) >= set(cond["by_construction"])
    assert set(cond["by_construction"]) <= set(cond["hold"])
    # a periodic loop: the exact trigger (21) is an assumption, not a property
    assert any("exact trigger (21)" in a for a in cond["assumed"])
    text = certified.report()
    assert "Certified search (certify=True): by construction" in text
    assert "Assumed by the theorems" in text


def test_the_trigger_thresholds_searched_are_the_same():
    """Raising L scales the range of mu by the same factor: sigma*mu/(L*|c|) unchanged."""
    from piezo_control.studies.tuning import DEFAULT_BOUNDS, _certified

    base = ETSMC(L=10.0)
    lip = spectral_lipschitz(PZS001)
    b, _, table = _certified(base, None, DEFAULT_BOUNDS, ("c1", "Ks", "mu"), None, lip)
    lo, hi, _ = DEFAULT_BOUNDS["mu"]
    assert table["mu"][0] / b.L == pytest.approx(lo / base.L)
    assert table["mu"][1] / b.L == pytest.approx(hi / base.L)


def test_without_certify_L_is_a_trigger_knob():
    d = Design(controller=ETSMC(c1=30, Ks=1500, sigma=0.5, mu=300), spec=SPEC)
    res = tune(d, references=Step(1.0), budget=8, seed=0, rounds=0)
    assert res.best.L == 10.0 and not res.conditions()["by_construction"]
    assert "Not a certified search" in res.report()


def test_assumptions_name_the_loop_as_built():
    d = Design(controller=ETSMC(c1=30, Ks=1500, sigma=0.5, mu=300), spec=SPEC,
               actuator=Actuator(tau=1e-4, u_min=0, u_max=150),
               sensor=Sensor(noise_std=1e-3, velocity="observer"))
    res = tune(d, references=Step(1.0), budget=8, seed=0, rounds=0, certify=True)
    assumed = " ".join(res.conditions()["assumed"])
    assert "lag τ = 0.0001 s" in assumed and "[0, 150] V" in assumed
    assert "velocity: observer" in assumed


def test_certify_must_be_a_boolean():
    with pytest.raises(TypeError, match="certify"):
        tune(Design(spec=SPEC), references=Step(1.0), budget=8, certify="yes")


def test_cli_certify(tmp_path, capsys):
    out = tmp_path / "t"
    code = main(["tune", "--certify", "--budget", "8", "--rounds", "0", "--seed", "0",
                 "--box", "0.05", "--plants", "1", "--validation", "1",
                 "--spec", "settling_time=0.2,horizon=0.4", "--out", str(out)])
    assert code in (0, 3)
    text = capsys.readouterr().out
    assert "Certified search (certify=True)" in text
    assert Design.load(out / "design.json").controller.L == pytest.approx(
        spectral_lipschitz(PZS001), rel=1e-12)
