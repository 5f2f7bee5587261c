"""Benchmark of the stage as it is built: modes, delay and slew against the plain lagged stage.

Mismatched stages (±10 % box around PZS001 in P, alpha, beta, gamma, M, B) at 10 kHz with
the PZS001's amplifier (lag ``tau = 1e-4`` s, 0..150 V), the moderate design of
``bench_batch_sensed.py``, model PZS001. Measured in one run:

* **without** the features: the compiled batch kernel (:func:`~piezo_control.engine.batch.
  run_batch`, numba, metrics only) on ``--stages`` stages × ``--horizon`` s, the kernel
  already loaded; and the Python sampled engine on ``--python-runs`` of them;
* **with** a 700 Hz mode (ζ = 0.05, gain 0.01), a transport delay of 1.37 samples and a
  slew limit of 3e4 V/s: the compiled kernel does not simulate these yet (it refuses them,
  naming the feature — shown below), so they run in the Python sampled engine
  (:mod:`piezo_control.engine.built`) on ``--python-runs`` stages, extrapolated to all.

Printed: µs per lane and sample of each, the ratio *with / without* in the Python engine
(the cost of the features themselves) and *with (Python) / without (kernel)* (what a Monte
Carlo study pays today). The issue's target — the kernel with them ≤ 3× the kernel without
— cannot be measured until the kernel runs them. Run: ``python benchmarks/bench_stage_built.py
[--stages 1000] [--horizon 10] [--python-runs 4] [--python-horizon 1]``.
"""

import argparse
import warnings

from _timing import best_of

from piezo_control import ETSMC, PZS001, Actuator, Mode, Step, simulate
from piezo_control.engine.batch import Lane, run_batch
from piezo_control.model.uncertainty import perturbed

REL = {"P": 0.1, "alpha": 0.1, "beta": 0.1, "gamma": 0.1, "M": 0.1, "B": 0.1}
DT = 1e-4
PLAIN = Actuator(tau=1e-4, u_min=0.0, u_max=150.0)
BUILT = PLAIN.replace(slew_rate=3e4, delay=1.37 * DT)
MODES = (Mode(700.0, 0.05, 0.01),)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--stages", type=int, default=1000)
    ap.add_argument("--horizon", type=float, default=10.0)
    ap.add_argument("--python-runs", type=int, default=4)
    ap.add_argument("--python-horizon", type=float, default=1.0)
    a = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        design = ETSMC(c1=40.0, Ks=120.0, sigma=0.5, mu=10.0, L=5.0)
    stages = perturbed(PZS001, REL, a.stages, seed=1)
    built = [st.replace(modes=MODES) for st in stages]
    ref = Step(1.0)
    lanes = [Lane(st, PZS001, design, PLAIN, 1e3) for st in stages]
    run_batch(lanes[:1], ref, 2 * DT, DT)                # load the kernel (numba's cache)
    try:
        Lane(built[0], PZS001, design, BUILT, 1e3)
        refused = "runs them"
    except ValueError as exc:
        refused = f"refuses them: {exc}"
    t_kernel, b = best_of(lambda: run_batch(lanes, ref, a.horizon, DT), 1)
    per_kernel = a.stages * (round(a.horizon / DT) + 1)

    def python(stage_list, act):
        return [simulate(ref, a.python_horizon, params=st, model=PZS001, controller=design,
                         actuator=act, trigger="periodic", dt=DT, engine="python")
                for st in stage_list[:a.python_runs]]

    per_python = a.python_runs * (round(a.python_horizon / DT) + 1)
    t_plain, _ = best_of(lambda: python(stages, PLAIN), 1)
    t_built, runs = best_of(lambda: python(built, BUILT), 1)
    us = {k: 1e6 * t / n for k, t, n in (("kernel", t_kernel, per_kernel),
                                         ("plain", t_plain, per_python),
                                         ("built", t_built, per_python))}
    print(f"{a.stages} stages x {a.horizon:g} s at {1 / DT:g} Hz, lag 1e-4 s, 0..150 V "
          f"(kernel: mean {b.events.mean():.0f} updates per run, {(b.status == 0).sum()} "
          "reached the horizon)")
    print(f"  compiled kernel with modes, delay, slew: {refused}")
    print(f"  kernel, without          : {t_kernel:8.2f} s  ({us['kernel']:8.3f} µs per "
          "lane-sample)")
    print(f"  Python engine, without   : {us['plain']:8.3f} µs per lane-sample "
          f"({a.python_runs} runs x {a.python_horizon:g} s)")
    print(f"  Python engine, with      : {us['built']:8.3f} µs per lane-sample "
          f"(mode 700 Hz, delay 1.37 dt, slew 3e4 V/s; {sum(r.success for r in runs)} of "
          f"{len(runs)} reached the horizon)")
    print(f"  ratio with/without (Python engine)  : {us['built'] / us['plain']:8.2f} x")
    print(f"  ratio with (Python) / without (kernel): {us['built'] / us['kernel']:8.1f} x; "
          f"{a.stages} x {a.horizon:g} s with them ≈ "
          f"{us['built'] * per_kernel / 1e6:,.0f} s in Python")


if __name__ == "__main__":
    main()
