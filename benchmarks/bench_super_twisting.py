"""Benchmark: the super-twisting law (``law="super_twisting"``) against the relay (the
paper's law (14)) with the same gains (not part of the test run).

The problem: a 1 µm step, ``--horizon`` s (default 2) at 10 kHz, the PZS001 as stage and
model (and, second, a stage 10 % off the model: ``P`` +10 %, ``alpha`` −10 %, ``M`` +10 %),
a 0–150 V amplifier with τ = 0.1 ms; the tuned relay's gains (``c1 = 253, Ks = 3118,
σ = 0.5, μ = 5167, L = 10``) for both laws, the super-twisting gains at their defaults
``k1 = 1.5 sqrt(Ks)``, ``k2 = 1.1 Ks``; and the same with ``μ = 500`` (a finer trigger).
Per run, measured in the same run (:mod:`piezo_control.analysis.chatter`, exact on the
piecewise-exponential stack voltage): the stack voltage's ripple (peak-to-peak) and largest
rate over the steady window ``[T/2, T]`` and after the spec's settling deadline (0.3 s,
:func:`~piezo_control.studies.assessment.assess`), its share of AC power above 100 Hz, the
updates per second over the run and over the steady window, the settling time and the
largest ``|x̃1|`` after the deadline; then the super-twisting/relay ratios.

A third run per case gives the super-twisting law ``k1 = 1000`` (``k2`` the default 3,430),
found by a small sweep on these two stages (not a validated design).

Measured here (2 shared cores; T = 2 s, steady window [1, 2] s; "after" = after the 0.3 s
deadline; the printout of one run, rounded):

================================= ======= ======= ========= ========= ====== ========= ========
run                               ripple  ripple  updates/s updates/s t_s    max |x̃1| |x̃1(T)|
                                  [1,2] V after V (run)     [1,2]     s      after µm  µm
================================= ======= ======= ========= ========= ====== ========= ========
PZS001, μ 5167: relay             42.0    42.0    1,478     1,539     0.094  4.8e-4    1.6e-4
PZS001, μ 5167: super-tw.         0       1.54    19.5      0         inf    0.125     0.121
PZS001, μ 5167: s.-tw. k1 1000    0       0       47        0         0.068  8.9e-3    8.8e-3
PZS001, μ 500: relay              23.9    23.9    3,261     3,333     0.089  2.1e-4    1.9e-4
PZS001, μ 500: super-tw.          0       6.05    82        0         0.465  0.095     3.8e-3
PZS001, μ 500: s.-tw. k1 1000     0       0       236       0         0.033  4.5e-4    3.1e-4
10 % off, μ 5167: relay           42.1    42.1    1,154     1,186     0.080  1.7e-3    6.3e-4
10 % off, μ 5167: super-tw.       0       11.9    27.5      0         inf    0.661     0.654
10 % off, μ 5167: s.-tw. k1 1000  0       0       64        0         0.264  0.019     0.016
10 % off, μ 500: relay            37.8    37.8    3,860     3,913     0.076  3.8e-4    3.3e-4
10 % off, μ 500: super-tw.        5.61    45.7    169       36        1.07   0.634     5.7e-4
10 % off, μ 500: s.-tw. k1 1000   0       0       167.5     0         0.032  3.4e-3    3.4e-3
================================= ======= ======= ========= ========= ====== ========= ========

The relay's stack voltage has 99.9–100 % of its AC power above 100 Hz and a largest rate of
2.5–3.5e5 V/s in the steady window; the super-twisting runs none (0 V/s) except the last
default one (8.7e3 V/s, 1.9 % above 100 Hz). Ratios super-twisting/relay in the same run:
steady ripple 0 (0.148 for 10 % off, μ 500, defaults), updates/s 0.013–0.072.

So, honestly: the super-twisting command does not chatter — where the relay switches
24–42 V at ~1.2–3.9 kHz forever, the super-twisting loops end on a constant voltage with
the trigger quiet. But with the relay's gains and the defaults ``k1 = 1.5 sqrt(Ks) = 84``,
``k2 = 1.1 Ks`` the loop is slow (``k1 |s|^½`` is weak against the initial ``|s| = c1 =
253 µm/s``; the integral winds up during the reaching and overshoots by 0.09 µm) and with
the relay's trigger (μ = 5167) it goes quiet holding an offset of 0.12 µm (0.65 µm on the
stage 10 % off): once the continuous law stops moving the state, (21) sees no change — the
quiet-trigger stall of (21), worse here than for the relay, which keeps the state moving.
Only the finer trigger with ``k1 = 1000`` meets settling <= 0.3 s and 0.01 µm on both stages
(0 V ripple, 168–236 updates/s). The defaults are a starting point, not a design.

Run: ``python benchmarks/bench_super_twisting.py [--horizon 2]``.
"""

import argparse
import time
import warnings

import numpy as np

from piezo_control import ETSMC, PZS001, Actuator, Spec, Step, simulate
from piezo_control.analysis.chatter import stack_voltage_chatter, stack_voltage_hf_power
from piezo_control.studies.assessment import assess

ACT = Actuator(tau=1e-4, u_min=0.0, u_max=150.0)
RELAY = dict(c1=253.0, Ks=3118.0, sigma=0.5, mu=5167.0, L=10.0)
SPEC = Spec(settling_time=0.3, error=0.01)
DT = 1e-4
OFF = PZS001.replace(P=PZS001.P * 1.1, alpha=PZS001.alpha * 0.9, M=PZS001.M * 1.1)


#: The runs per stage and trigger: (label, law, super-twisting k1 (None: the default)).
RUNS = (("relay", "paper", None), ("super-tw.", "super_twisting", None),
        ("super-tw. k1 1000", "super_twisting", 1000.0))


def _design(law, mu, k1):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # Ks <= mu: a DesignWarning, on purpose
        return ETSMC(**{**RELAY, "mu": mu}, law=law, k1=k1)


def _measure(stage, law, mu, k1, T):
    t0 = time.perf_counter()
    r = simulate(Step(1.0), T, params=stage, model=PZS001, controller=_design(law, mu, k1),
                 trigger="periodic", dt=DT, actuator=ACT)
    wall = time.perf_counter() - t0
    assert r.success, r.message
    win = (T / 2, T)
    ch = stack_voltage_chatter(r.t_events, r.u_events, ACT, win)
    m = assess(r, SPEC).metrics
    steady = np.count_nonzero(r.t_events >= win[0]) / (win[1] - win[0])
    return {"ripple_steady_V": ch["ripple_V"], "dv_dt_steady_V_s": ch["dv_dt_V_s"],
            "hf_power_100Hz": stack_voltage_hf_power(r.t_events, r.u_events, ACT, win, 100.0),
            "ripple_after_deadline_V": m["ripple_V"], "updates_per_s": r.n_events / T,
            "updates_per_s_steady": steady, "settling_time_s": m["settling_time_s"],
            "error_after_um": m["error_um"], "error_end_um": abs(float(r.output("e")[-1])),
            "wall_s": wall}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=float, default=2.0)
    args = ap.parse_args()
    T = args.horizon
    keys = ("ripple_steady_V", "ripple_after_deadline_V", "dv_dt_steady_V_s",
            "hf_power_100Hz", "updates_per_s", "updates_per_s_steady", "settling_time_s",
            "error_after_um", "error_end_um", "wall_s")
    print(f"1 µm step, T = {T:g} s, dt = {DT:g} s, 0-150 V, tau = 1e-4 s; steady window "
          f"[{T / 2:g}, {T:g}] s; spec deadline 0.3 s")
    print("run".ljust(34) + "".join(k[:14].rjust(15) for k in keys))
    for name, stage in (("PZS001", PZS001), ("10 % off", OFF)):
        for mu in (RELAY["mu"], 500.0):
            got = {}
            for label, law, k1 in RUNS:
                got[label] = m = _measure(stage, law, mu, k1, T)
                print(f"{name}, mu {mu:g}: {label}".ljust(34)
                      + "".join(f"{m[k]:15.4g}" for k in keys))
            rel = got["relay"]
            for label in ("super-tw.", "super-tw. k1 1000"):
                ratio = {k: got[label][k] / rel[k] if rel[k] else float("nan") for k in
                         ("ripple_steady_V", "ripple_after_deadline_V", "updates_per_s",
                          "updates_per_s_steady")}
                print(f"  {label} / relay: " + ", ".join(f"{k} {v:.3g}"
                                                         for k, v in ratio.items()))


if __name__ == "__main__":
    main()
