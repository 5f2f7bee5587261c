"""The moonshot of the stage as built, evaluated (not tuned) on fresh stages.

The problem: a 1 µm step on a ±20 % box around the PZS001 (``P, alpha, beta, gamma, M,
B``), a 0–150 V amplifier with τ = 1e-4 s, a slew limit of 3e4 V/s, a transport delay of
one sample, a structural mode at 700 Hz (ζ = 0.05, gain 0.01), 5 nm of position noise and
the velocity from the disturbance observer, checked at 10 kHz. Specification: settling
≤ 0.3 s, ``|x̃1| ≤ 0.01 µm`` after it, ≤ 2,000 updates/s and a voltage ripple ≤ 2 V peak to
peak after settling.

Three designs on the same stages and noise (``--stages`` fresh uniform draws of the box,
modes on every stage, the model without them):

* ``paper``: the paper's settings;
* ``relay``: the tuner's design of the ±10 % problem (c1 = 253, Ks = 3118, μ = 5167, σ = 0.5,
  L = 10), a sampled relay;
* ``implicit``: the same gains with the implicit law (``law="implicit"``, ``h_pred`` two
  samples: the delay plus the hold), and μ = 500.

They are *evaluated*, not tuned (written when the compiled kernel did not run the stage
as built; it now does, ``bench_kernel_built.py``, at some 8–17 µs per lane and sample
instead of the Python engine's ~300 µs, ``bench_stage_built.py``). Printed per design: the
pass rate with its 95 % Wilson interval, the worst case of each constraint, median
updates/s and ripple; and the wall time. Run: ``python benchmarks/bench_moonshot.py
[--stages 30] [--seed 7]``.

Measured on 12 stages (seed 7), the moonshot is **not reached** by any of the three: the
paper's design meets the spec on 0 of 12 (never settles, 9,990 updates/s, median ripple
4 V, worst |x̃1| 2.2 µm), the relay on 0 of 12 (median ripple 51 V at 1,316 updates/s,
worst |x̃1| 0.047 µm, a quiet trigger holding 0.026 µm on one stage), and the implicit law
with the relay's gains on 0 of 12 (median ripple 45 V at 6,235 updates/s, worst |x̃1|
0.030 µm): its one-step prediction knows neither the delay nor the slew limit nor the
mode, so with them it chatters too. 2–3 s of wall time per 1 s run.
"""

import argparse
import time

import numpy as np

from piezo_control import ETSMC, PZS001, Actuator, Design, Mode, Sensor, Spec, Step
from piezo_control.model.uncertainty import perturbed
from piezo_control.studies.montecarlo import monte_carlo

NAMES = ("P", "alpha", "beta", "gamma", "M", "B")
DT = 1e-4
SPEC = Spec(settling_time=0.3, error=0.01, updates_per_s=2000, ripple=2.0, u_min=0.0,
            u_max=150.0)
ACT = Actuator(tau=1e-4, u_min=0.0, u_max=150.0, slew_rate=3e4, delay=DT)
SENSOR = Sensor(noise_std=5e-3, velocity="observer", observer="disturbance")
MODE = Mode(700.0, 0.05, 0.01)
RELAY = dict(c1=253.0, Ks=3118.0, sigma=0.5, mu=5167.0, L=10.0)
DESIGNS = {
    "paper": ETSMC(),
    "relay": ETSMC(**RELAY),
    "implicit": ETSMC(**{**RELAY, "mu": 500.0}, law="implicit", h_pred=2 * DT),
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--stages", type=int, default=30)
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    draws = perturbed(PZS001, dict.fromkeys(NAMES, 0.2), args.stages, seed=args.seed,
                      kind="uniform")
    stages = [p.replace(modes=(MODE,)) for p in draws]
    print(f"{len(stages)} fresh stages of the ±20 % box, each with a 700 Hz mode; "
          f"spec: {SPEC.describe()}")
    for name, controller in DESIGNS.items():
        d = Design(model=PZS001, controller=controller, actuator=ACT, sensor=SENSOR,
                   trigger="periodic", dt=DT, spec=SPEC)
        t0 = time.perf_counter()
        mc = monte_carlo(d, stages, Step(1.0), seed=args.seed)
        wall = time.perf_counter() - t0
        judged = mc.assessments()
        rate = mc.pass_rate()
        ups = np.array([a.metrics.get("updates_per_s", np.nan) for a in judged], float)
        rip = np.array([a.metrics.get("ripple_V", np.nan) for a in judged], float)
        print(f"{name:>9}: {rate.describe()} ({wall:.0f} s); median updates/s "
              f"{np.nanmedian(ups):.0f}, median ripple {np.nanmedian(rip):.3g} V")
        for k, w in rate.worst.items():
            print(f"           worst {k}: {w}")


if __name__ == "__main__":
    main()
