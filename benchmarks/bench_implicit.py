"""Benchmark: the law ``"implicit"`` and the rule ``"weighted"`` in the numba kernel vs the
scalar engine (not part of the test run).

The problem: a 1 µm step, 1 s at 10 kHz, on ``--stages`` stages of a ±10 % box around the
PZS001 (``P, alpha, beta, gamma, M, B``), a 0–150 V amplifier with τ = 0.1 ms, 1 nm of
position noise and the velocity estimated by the Kalman observer, the model PZS001; the
tuned relay's gains (``c1 = 253, Ks = 3118, σ = 0.5, μ = 5167, L = 10``) with
``law="implicit"`` (and, with ``--rule weighted``, ``θ_w = 1 nm``). Measured in the same
run, the kernel already loaded (the first call outside the timing):

* the tuner's evaluation of one design on every stage (:func:`piezo_control.studies.
  tuning.evaluate`) with ``engine="scalar"`` (``simulate`` run by run, the Python engine
  for these laws before the kernel ran them) on ``--scalar-stages`` of the stages,
  extrapolated, and with ``engine="batch"`` (the kernel) on all;
* :func:`piezo_control.monte_carlo` on the batch path and on its per-run path
  (``simulate(engine="python")``, the same metrics, checked);
* the same tuner evaluation of the paper's law (14) with the same gains in the kernel: the
  baseline the implicit law is compared with.

Measured here (2 shared cores, 64 stages, scalar engine timed on 4; noisy under load):
implicit law, rule (21): tuner evaluation 16.3 s scalar vs 0.22 s kernel (75x; 3.9 vs 294
stage-runs/s), Monte Carlo 30.9 s vs 0.23 s (137x); the implicit law costs 0.40x the
paper's law in the kernel (fewer updates). With ``--rule weighted`` (θ_w = 1 nm, which the
1 nm noise keeps firing): 83 s vs 1.8 s (46x), Monte Carlo 67 s vs 1.9 s (35x). The metrics
of the two engines agree (ripple and dv/dt to 3e-14 relative: the response's reduction of
the voltage against the kernel's accumulators, as for the paper's law).

Run: ``python benchmarks/bench_implicit.py [--stages 64] [--scalar-stages 8] [--rule weighted]``.
"""

import argparse
import time
import warnings

import numpy as np

from piezo_control import ETSMC, PZS001, Actuator, Sensor, Spec, Step, monte_carlo
from piezo_control.engine import simulation
from piezo_control.model.uncertainty import perturbed
from piezo_control.studies import montecarlo as mc_mod
from piezo_control.studies.tuning import evaluate

REL = {"P": 0.1, "alpha": 0.1, "beta": 0.1, "gamma": 0.1, "M": 0.1, "B": 0.1}
ACT = Actuator(tau=1e-4, u_min=0.0, u_max=150.0)
SENSOR = Sensor(noise_std=1e-3, velocity="observer")
SPEC = Spec(settling_time=0.3, error=0.01, updates_per_s=2000, u_min=0, u_max=150,
            horizon=1.0)
RELAY = dict(c1=253.0, Ks=3118.0, sigma=0.5, mu=5167.0, L=10.0)


def _python_engine(fn):
    """``fn()`` with every ``simulate`` on the Python engine (the kernel refused, as it was
    for these laws before it ran them)."""
    saved = simulation.kernel_runs
    simulation.kernel_runs = lambda *args: False
    try:
        return fn()
    finally:
        simulation.kernel_runs = saved


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--stages", type=int, default=64)
    ap.add_argument("--scalar-stages", type=int, default=8)
    ap.add_argument("--rule", choices=("paper", "weighted"), default="paper")
    a = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        implicit = ETSMC(**RELAY, law="implicit", rule=a.rule, theta_w=1e-3)
        paper = ETSMC(**RELAY, rule=a.rule, theta_w=1e-3)
    stages = perturbed(PZS001, REL, a.stages, seed=1)
    ns = min(a.scalar_stages, a.stages)
    common = dict(references=Step(1.0), spec=SPEC, actuator=ACT, sensor=SENSOR, seed=3)
    evaluate(implicit, PZS001, stages=stages[:1], engine="batch", **common)   # load kernel

    t_sc, sc = _timed(lambda: _python_engine(lambda: evaluate(
        implicit, PZS001, stages=stages[:ns], engine="scalar", **common)))
    t_sc_all = t_sc / ns * a.stages
    t_b, b = _timed(lambda: evaluate(implicit, PZS001, stages=stages, engine="batch",
                                     **common))
    t_p, _ = _timed(lambda: evaluate(paper, PZS001, stages=stages, engine="batch", **common))
    _, b_ns = _timed(lambda: evaluate(implicit, PZS001, stages=stages[:ns], engine="batch",
                                      **common))
    keys = [k for k in sc["runs"][0] if k != "bias_um"]     # bias: a sum, other order
    differ = {}         # largest relative difference per metric (the ripple: rounding)
    for r, q in zip(sc["runs"], b_ns["runs"], strict=True):
        for k in keys:
            if repr(r[k]) != repr(q[k]):
                rel = abs(r[k] - q[k]) / max(abs(r[k]), abs(q[k]))
                differ[k] = max(differ.get(k, 0.0), rel)

    kw = dict(model=PZS001, controller=implicit, actuator=ACT, sensor=SENSOR, seed=9)
    t_mc, mc = _timed(lambda: monte_carlo(stages, Step(1.0), 1.0, **kw))
    batch_runs = mc_mod._batch_runs
    mc_mod._batch_runs = lambda *args: False            # the per-run path: simulate()
    try:
        t_mc_sc, mc_sc = _timed(lambda: _python_engine(
            lambda: monte_carlo(stages[:ns], Step(1.0), 1.0, **kw)))
    finally:
        mc_mod._batch_runs = batch_runs
    for k in ("events", "steady_state_error"):
        assert np.array_equal(mc.metrics[k][:ns], mc_sc.metrics[k]), k
    t_mc_sc_all = t_mc_sc / ns * a.stages

    runs = a.stages
    print(f"law='implicit', rule={a.rule!r}; {a.stages} stages x 1 s at 10 kHz, lag, "
          f"Kalman observer (scalar engine timed on {ns} stages, extrapolated)")
    print(f"  tuner evaluate, scalar engine: {t_sc_all:8.2f} s  ({runs / t_sc_all:8.1f} "
          f"stage-runs/s)")
    print(f"  tuner evaluate, kernel       : {t_b:8.2f} s  ({runs / t_b:8.1f} stage-runs/s)"
          f"   ratio {t_sc_all / t_b:6.1f}x")
    print(f"  monte_carlo, per-run simulate: {t_mc_sc_all:8.2f} s")
    print(f"  monte_carlo, kernel          : {t_mc:8.2f} s   ratio {t_mc_sc_all / t_mc:6.1f}x")
    print(f"  baseline: law (14), same gains, kernel evaluate: {t_p:8.2f} s  (implicit / "
          f"paper {t_b / t_p:5.2f}x)")
    print(f"  kernel: feasible={b['feasible']}, pass rate {b['pass_rate'].passed}/{runs}; "
          f"metrics differing between the scalar engine and the kernel on the timed stages "
          f"(bias aside, relative): {differ or 'none'}")


if __name__ == "__main__":
    main()
