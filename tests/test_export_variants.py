"""The generated C runs the laws ``"implicit"`` and ``"super_twisting"`` and the rule
``"weighted"`` (issue 20).

As for the paper's law and rule (``test_export.py``): the C code is compiled with the system
C compiler (``-ffp-contract=off``), loaded through ``ctypes`` and replayed on the measured
signals of the Python engine's periodic run (``engine="python"``), and closed around the
toolbox's exact ZOH plant step: the same update instants and the same commands, to the
last bit.
"""

from __future__ import annotations

import math
import re
import warnings

import numpy as np
import pytest
from test_export import (
    MISMATCHED,
    close_loop_with_python_plant,
    compile_shared,
    event_times,
    replay_response,
)

from piezo_control import ETSMC, PZS001, Actuator, Design, Sine, Step, simulate
from piezo_control.export.ccode import export_c

LIMITS = Actuator(u_min=0.0, u_max=150.0)
RELAY = dict(c1=253.0, Ks=3118.0, sigma=0.5, mu=5167.0, L=10.0)


def _etsmc(**kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")     # Ks <= mu: a DesignWarning, on purpose
        return ETSMC(**kw)


#: (design, reference, T, dt, model, actuator)
CASES = {
    "implicit-step-limits": (_etsmc(**RELAY, law="implicit"), Step(1.0), 0.2, 1e-4, None,
                             LIMITS),
    "implicit-hpred-sine-mismatch": (_etsmc(**{**RELAY, "mu": 500.0}, law="implicit",
                                            h_pred=6e-4),
                                     Sine(1.0, omega=2 * math.pi * 5, offset=1.0), 0.3, 1e-4,
                                     MISMATCHED, LIMITS),
    "implicit-no-limits-50us": (_etsmc(c1=60.0, Ks=800.0, sigma=0.5, mu=1000.0, L=10.0,
                                       law="implicit"), Sine(2.0, omega=40.0, offset=0.5), 0.2,
                                5e-5, None, None),
    "weighted-sine": (_etsmc(c1=60.0, Ks=800.0, sigma=0.5, mu=1000.0, L=10.0, rule="weighted",
                             theta_w=2e-3, omega_w=400.0),
                      Sine(1.0, omega=2 * math.pi * 5), 0.2, 1e-4, None, None),
    "weighted-step-mismatch-limits": (_etsmc(**RELAY, rule="weighted", theta_w=1e-3),
                                      Step(1.0), 0.3, 1e-4, MISMATCHED, LIMITS),
    "both-step-lower-limit": (_etsmc(**RELAY, law="implicit", rule="weighted", theta_w=1e-3),
                              Step(1.0), 0.3, 1e-4, MISMATCHED, Actuator(u_min=0.0)),
    # super-twisting: the anti-windup clip with both limits, none (W = inf) and one
    "st-step-limits": (_etsmc(**{**RELAY, "mu": 500.0}, law="super_twisting"), Step(1.0),
                       0.3, 1e-4, None, LIMITS),
    "st-sine-mismatch-gains": (_etsmc(**{**RELAY, "mu": 500.0}, law="super_twisting",
                                      k1=300.0, k2=2e4),
                               Sine(1.0, omega=2 * math.pi * 5, offset=1.0), 0.3, 1e-4,
                               MISMATCHED, LIMITS),
    "st-no-limits-50us": (_etsmc(c1=60.0, Ks=800.0, sigma=0.5, mu=1000.0, L=10.0,
                                 law="super_twisting"), Sine(2.0, omega=40.0, offset=0.5), 0.2,
                          5e-5, None, None),
    "st-weighted-lower-limit": (_etsmc(**RELAY, law="super_twisting", rule="weighted",
                                       theta_w=1e-3), Step(1.0), 0.3, 1e-4, MISMATCHED,
                                Actuator(u_min=0.0)),
}


def _run(case):
    c, ref, T, dt, model, act = CASES[case]
    r = simulate(ref, T, params=PZS001, model=model, controller=c, actuator=act,
                 trigger="periodic", dt=dt, engine="python")
    assert r.success, r.message
    return r


def _export(case, directory):
    c, ref, T, dt, model, act = CASES[case]
    return export_c(c, PZS001 if model is None else model, dt=dt, directory=directory,
                    actuator=act)


@pytest.mark.parametrize("case", list(CASES))
def test_replay_matches_the_python_engine(case, tmp_path):
    r = _run(case)
    ctrl = compile_shared(_export(case, tmp_path), tmp_path)
    u, ev = replay_response(ctrl, r)
    np.testing.assert_array_equal(event_times(r, ev), r.t_events)
    assert 5 < r.n_events < r.time.size            # a trigger, not a periodic loop
    np.testing.assert_array_equal(u, r.output("u"))           # to the last bit


@pytest.mark.parametrize("case", list(CASES))
def test_closed_loop_with_the_python_plant_is_bit_identical(case, tmp_path):
    c, ref, T, dt, model, act = CASES[case]
    r = _run(case)
    ctrl = compile_shared(_export(case, tmp_path), tmp_path)
    t_ev, u_ev = close_loop_with_python_plant(ctrl, ref, T, dt, PZS001)
    np.testing.assert_array_equal(t_ev, r.t_events)
    np.testing.assert_array_equal(u_ev, r.u_events)


def test_the_implicit_law_in_c_does_not_chatter_where_the_relay_does(tmp_path):
    """Closed around the plant, the C implicit law holds a far quieter command than the C
    relay on the same design (the point of the law, seen in the generated code)."""
    ripple = {}
    for law in ("paper", "implicit"):
        c = _etsmc(**RELAY, law=law, h_pred=6e-4 if law == "implicit" else None)
        out = export_c(c, PZS001, dt=1e-4, directory=tmp_path, actuator=LIMITS, name=law)
        t_ev, u_ev = close_loop_with_python_plant(compile_shared(out, tmp_path), Step(1.0),
                                                  0.6, 1e-4, PZS001)
        late = u_ev[t_ev >= 0.3]
        ripple[law] = late.max() - late.min() if late.size else 0.0
    assert ripple["paper"] > 10.0 and ripple["implicit"] < 0.5


def test_constants_and_text(tmp_path):
    c = _etsmc(**RELAY, law="implicit", rule="weighted", theta_w=1.5e-3)
    out = export_c(Design(controller=c, dt=2e-4), tmp_path)
    lits = dict(re.findall(r"static const double (\w+) = ([^;]+);", out.source.read_text()))
    assert float(lits["H_PRED"]) == 2e-4 == out.constants["h_pred"]      # h_pred: None → dt
    assert float(lits["OMEGA_W"]) == 253.0 and float(lits["THETA_W"]) == 1.5e-3
    assert "THETA" not in lits                      # (21)'s level is not used
    c = _etsmc(**RELAY, law="implicit", rule="weighted", h_pred=5e-4, omega_w=90.0)
    out = export_c(Design(controller=c, dt=1e-4), tmp_path)
    lits = dict(re.findall(r"static const double (\w+) = ([^;]+);", out.source.read_text()))
    assert float(lits["H_PRED"]) == 5e-4 and float(lits["OMEGA_W"]) == 90.0
    for law, rule in (("integral", "paper"), ("paper", "dynamic")):
        with pytest.raises(ValueError, match=f"'{law if law != 'paper' else rule}'"):
            export_c(Design(controller=_etsmc(law=law, rule=rule), dt=1e-4), tmp_path)


@pytest.mark.parametrize("law,rule", [("implicit", "paper"), ("paper", "weighted"),
                                      ("implicit", "weighted"), ("super_twisting", "paper")])
def test_replay_of_a_lagged_mismatched_run(law, rule, tmp_path):
    """With an amplifier lag (the stage's business, not the controller's) on a stage off the
    model: the C controller fed the Python engine's measurements makes its updates."""
    act = Actuator(tau=1e-4, u_min=0.0, u_max=150.0)
    c = _etsmc(**{**RELAY, "mu": 500.0}, law=law, rule=rule, theta_w=1e-3)
    stage = PZS001.replace(P=PZS001.P * 1.1, alpha=PZS001.alpha * 0.9, M=PZS001.M * 1.1)
    r = simulate(Step(1.0), 0.3, params=stage, model=PZS001, controller=c, actuator=act,
                 trigger="periodic", dt=1e-4, engine="python")
    assert r.success, r.message
    ctrl = compile_shared(export_c(c, PZS001, dt=1e-4, directory=tmp_path, actuator=act),
                          tmp_path)
    u, ev = replay_response(ctrl, r)
    np.testing.assert_array_equal(event_times(r, ev), r.t_events)
    assert 5 < r.n_events < r.time.size
    np.testing.assert_array_equal(u, r.output("u"))
