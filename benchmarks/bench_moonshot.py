"""The moonshot of the stage as built: three fixed designs and the tuned one, on fresh stages.

The problem: a 1 µm step on a ±20 % box around the PZS001 (``P, alpha, beta, gamma, M,
B``), a 0–150 V amplifier with τ = 1e-4 s, a slew limit of 3e4 V/s, a transport delay of
one sample, a structural mode at 700 Hz (ζ = 0.05, gain 0.01), 5 nm of position noise and
the velocity from the disturbance observer, checked at 10 kHz. Specification: settling
≤ 0.3 s, ``|x̃1| ≤ 0.01 µm`` after it, ≤ 2,000 updates/s and a voltage ripple ≤ 2 V peak to
peak after settling.

Four designs on the same stages and noise (``--stages`` fresh uniform draws of the box,
modes on every stage, the model without them):

* ``paper``: the paper's settings;
* ``relay``: the tuner's design of the ±10 % problem (c1 = 253, Ks = 3118, μ = 5167, σ = 0.5,
  L = 10), a sampled relay;
* ``implicit``: the same gains with the implicit law (``law="implicit"``, ``h_pred`` two
  samples: the delay plus the hold), and μ = 500;
* ``tuned``: the design ``bench_moonshot_tune.py`` found by a budgeted search and saved in
  ``examples/data/moonshot_design.json`` (super-twisting law, rule (21): c1 = 235.9,
  k1 = 587.1, k2 = 25,067, μ = 5,579); the stages here (seed 7) are none of its search's.

The first three are *evaluated*, not tuned. Printed per design: the pass rate with its
95 % Wilson interval, the worst case of each constraint (run index, value), median
updates/s and ripple; and the wall time. Run: ``python benchmarks/bench_moonshot.py
[--stages 30] [--seed 7]``.

Measured on the default 30 stages (seed 7; 2 shared cores, 2–5 s per design), the moonshot
is **not reached** by any of the four: the paper's design meets the spec on 0 of 30 (95 %
CI 0–11.4 %; never settles, 9,988 updates/s, worst |x̃1| 2.8 µm), the relay on 1 of 30
(0.6–16.7 %; median ripple 45 V at 1,225 updates/s, worst |x̃1| 0.081 µm, a quiet trigger
holding 0.052 µm), the implicit law with the relay's gains on 0 of 30 (0–11.4 %; median
ripple 40 V at 6,176 updates/s, worst |x̃1| 0.036 µm: its one-step prediction knows neither
the delay nor the slew limit nor the mode, so with them it chatters too), and the tuned
design on 12 of 30 (40.0 %, 24.6–57.7 %; median 70 updates/s and 0 V ripple, but on the
stages it misses the quiet trigger of (21) holds offsets up to 1.6 µm, and a run that settles
late ripples up to 95 V).
"""

import argparse
import pathlib
import time
import warnings

import numpy as np

from piezo_control import ETSMC, PZS001, Actuator, Design, Mode, Sensor, Spec, Step
from piezo_control.model.params import DesignWarning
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
#: The design ``bench_moonshot_tune.py`` chose and saved (its controller; the loop is the
#: same: the file holds this actuator, sensor, sampling and spec).
TUNED = pathlib.Path(__file__).resolve().parents[1] / "examples" / "data" / \
    "moonshot_design.json"
with warnings.catch_warnings():        # (16) Ks > μ fails for the relay: it is a reference
    warnings.simplefilter("ignore", DesignWarning)
    DESIGNS = {
        "paper": ETSMC(),
        "relay": ETSMC(**RELAY),
        "implicit": ETSMC(**{**RELAY, "mu": 500.0}, law="implicit", h_pred=2 * DT),
        "tuned": Design.load(TUNED).controller,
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
