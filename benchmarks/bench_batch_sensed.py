"""Benchmark of the numba batch kernel on real-stage lanes (not part of the test run).

64 mismatched stages (±10 % box around PZS001 in P, alpha, beta, gamma, M, B) x 1 s at
10 kHz, each with the PZS001's amplifier (lag ``tau = 1e-4`` s, 0..150 V), 1 nm position
noise and a Kalman observer of the velocity (seed per lane), the model PZS001. Measured in
the same run:

* the scalar engine (:func:`piezo_control.simulate`, ``trigger="periodic"``) serially on
  ``--scalar-runs`` of the stages, extrapolated to all (the runs cost about the same each);
* the batch kernel (:func:`~piezo_control.engine.batch.run_batch`, numba, metrics only) on
  all stages, the kernel already loaded (the first call outside the timing);

and the ratio, and the µs per lane and sample of both. ``--design stiff`` runs the large-gain
design ``ETSMC(c1=100, Ks=4000, sigma=0.5, mu=6000, L=10)`` (moves large enough that most
lag steps take the quadrature fallback) instead of a moderate one. ``--damping over`` runs
the box around an over-damped identified-like stage instead (``M = 4e-4``, ``B = 0.52``,
``K = 58.9``: ζ ≈ 1.7, the extreme draws of the fit in ``examples/plot_8_tuning.py``; every
stage of the ±10 % box is over-damped), that stage being the controllers' model.
``--observer disturbance`` estimates the velocity with the disturbance observer instead of
the Kalman filter. Run: ``python benchmarks/bench_batch_sensed.py [--stages 64]
[--horizon 1] [--design stiff] [--damping over] [--observer disturbance]``.
"""

import argparse
import warnings

from _timing import best_of

from piezo_control import ETSMC, PZS001, Actuator, Sensor, Step, simulate
from piezo_control.engine.batch import Lane, run_batch
from piezo_control.model._mechanics import mechanics
from piezo_control.model.uncertainty import perturbed
from piezo_control.sensing.sensor import run_seed

REL = {"P": 0.1, "alpha": 0.1, "beta": 0.1, "gamma": 0.1, "M": 0.1, "B": 0.1}
DT = 1e-4
ACT = Actuator(tau=1e-4, u_min=0.0, u_max=150.0)
#: The nominal stage (and the controllers' model) of each ``--damping``.
NOMINAL = {"under": PZS001, "over": PZS001.replace(M=4e-4, B=0.52, K=58.9)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--stages", type=int, default=64)
    ap.add_argument("--horizon", type=float, default=1.0)
    ap.add_argument("--scalar-runs", type=int, default=8)
    ap.add_argument("--design", choices=("medium", "stiff"), default="medium")
    ap.add_argument("--damping", choices=tuple(NOMINAL), default="under")
    ap.add_argument("--observer", choices=("kalman", "disturbance"), default="kalman")
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        design = (ETSMC(c1=100.0, Ks=4000.0, sigma=0.5, mu=6000.0, L=10.0)
                  if a.design == "stiff" else ETSMC(c1=40.0, Ks=120.0, sigma=0.5, mu=10.0,
                                                     L=5.0))
    model = NOMINAL[a.damping]
    stages = perturbed(model, REL, a.stages, seed=1)
    kinds = {mechanics(st).kind for st in stages}
    sensor = Sensor(noise_std=1e-3, velocity="observer", observer=a.observer)
    sensors = [sensor.replace(seed=run_seed(7, i)) for i in range(a.stages)]
    lanes = [Lane(st, model, design, ACT, 1e3, sn) for st, sn in zip(stages, sensors,
                                                                      strict=True)]
    samples = round(a.horizon / DT) + 1
    ref = Step(1.0)
    run_batch(lanes[:1], ref, 2 * DT, DT)                # load the kernel (numba's cache)

    def scalar():
        return [simulate(ref, a.horizon, params=st, model=model, controller=design,
                         actuator=ACT, sensor=sn, trigger="periodic", dt=DT)
                for st, sn in zip(stages[:a.scalar_runs], sensors[:a.scalar_runs],
                                  strict=True)]

    t_scalar, runs = best_of(scalar, 1)
    t_scalar_all = t_scalar / a.scalar_runs * a.stages
    t_batch, b = best_of(lambda: run_batch(lanes, ref, a.horizon, DT), a.repeat)
    for r, j in zip(runs, range(a.scalar_runs), strict=True):     # the same runs, the same result
        assert r.n_events == b.events[j] and r.status == b.status[j]
    per = a.stages * samples
    zeta = [st.damping_ratio for st in stages]
    print(f"{a.stages} {'/'.join(sorted(kinds))}-damped stages (ζ {min(zeta):.2f} to "
          f"{max(zeta):.2f}) x {a.horizon:g} s at "
          f"{1 / DT:g} Hz, lag + {a.observer} observer + 1 nm noise, design {a.design} "
          f"(mean {b.events.mean():.0f} updates per run, {(b.status == 0).sum()} reached "
          f"the horizon)")
    print(f"  scalar engine : {t_scalar_all:8.2f} s  ({1e6 * t_scalar_all / per:7.3f} µs per "
          f"lane-sample; {a.scalar_runs} runs measured)")
    print(f"  batch kernel  : {t_batch:8.3f} s  ({1e6 * t_batch / per:7.3f} µs per "
          f"lane-sample)")
    print(f"  ratio         : {t_scalar_all / t_batch:8.1f} x")


if __name__ == "__main__":
    main()
