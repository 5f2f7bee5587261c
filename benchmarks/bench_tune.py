"""Benchmark of the robust tuner on the moonshot problem (not part of the test run).

The problem: a 1 µm step on every stage of a ±10 % box around the PZS001 (``P, alpha, beta,
gamma, M, B``: the 64 corners), a 0–150 V amplifier with τ = 0.1 ms, 1 nm of position noise
and the velocity estimated by the disturbance observer; specification settling ≤ 0.3 s,
``|x̃1| ≤ 0.01 µm`` after 0.3 s, ≤ 2,000 updates/s. Measured in the same run:

* the cost of one design on the 64 stages with the scalar engine (``simulate``, serially,
  on ``--scalar-designs`` designs) and inside the tuner (batch engine), and their ratio;
* the tuning run with :func:`piezo_control.tune`'s defaults (``tune(design, box=0.1)``:
  the 64 corners and 16 random draws, a 10 % margin, validation on the corners and 64
  fresh draws with fresh noise, up to 3 further rounds; budget 200), serially and, with
  ``--workers 2``, on a 2-process pool: wall time, designs evaluated, stage-runs per
  second, the tuner's validation verdict;
* the chosen design, the paper's design and a 10 kHz periodic SMC (law (8) at every sample,
  the chosen ``c1, Ks``) on ``--check`` fresh stages (1,000 uniform draws in the box plus
  the corners) with noise seeds the tuner never used, against the specification.

Run: ``python benchmarks/bench_tune.py [--budget 200] [--workers 2] [--check 1000]``.
"""

import argparse
import concurrent.futures
import json
import multiprocessing
import time
import warnings

import numpy as np

from piezo_control import (
    ETSMC,
    PZS001,
    Actuator,
    Design,
    DesignWarning,
    PeriodicSMC,
    Spec,
    Step,
    simulate,
    tune,
)
from piezo_control.sensing.sensor import Sensor, run_seed
from piezo_control.studies.tune_metrics import run_metrics
from piezo_control.studies.tuning import box_stages, evaluate

SPEC = Spec(settling_time=0.3, error=0.01, updates_per_s=2000, u_min=0, u_max=150)
ACT = Actuator(tau=1e-4, u_min=0.0, u_max=150.0)
SENSOR = Sensor(noise_std=1e-3, velocity="observer", observer="disturbance")


def scalar_design_cost(design, stages, seed):
    """Seconds to run one design on ``stages`` with ``simulate`` (the scalar engine)."""
    t0 = time.perf_counter()
    for i, st in enumerate(stages):
        simulate(Step(1.0), SPEC.T, params=st, model=PZS001, controller=design,
                 trigger="periodic", dt=1e-4, actuator=ACT,
                 sensor=SENSOR.replace(seed=run_seed(seed, i)))
    return time.perf_counter() - t0


def periodic_smc_check(c1, Ks, stages, seed):
    """The 10 kHz periodic SMC (law (8) every sample) on ``stages``: fraction meeting SPEC."""
    ok = 0
    worst = {"settling_time_s": 0.0, "error_um": 0.0, "updates_per_s": 0.0}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DesignWarning)
        ctrl = PeriodicSMC(PZS001, ETSMC(c1=c1, Ks=Ks), actuator=ACT)
    for i, st in enumerate(stages):
        r = simulate(Step(1.0), SPEC.T, params=st, controller=ctrl, trigger="periodic",
                     dt=1e-4, actuator=ACT, sensor=SENSOR.replace(seed=run_seed(seed, i)))
        m = run_metrics(r.time, r.output("e"), r.t_events, r.u_events, success=r.success,
                        band=0.02, window_start=SPEC.window_start, after_settling=False)
        ok += (m["settling_time_s"] <= SPEC.settling_time and m["error_um"] <= SPEC.error
               and m["updates_per_s"] <= SPEC.updates_per_s)
        for k in worst:
            worst[k] = max(worst[k], m[k])
    return ok / len(stages), worst


def check(design, stages, seed, executor=None):
    out = evaluate(design, PZS001, plants=stages, references=Step(1.0), spec=SPEC,
                   actuator=ACT, sensor=SENSOR, seed=seed, executor=executor)
    runs = out["runs"]
    meets = [r["settling_time_s"] <= SPEC.settling_time and r["error_um"] <= SPEC.error and
             r["updates_per_s"] <= SPEC.updates_per_s and not r["failed"] for r in runs]
    return float(np.mean(meets)), out["worst"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=int, default=200)
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--check", type=int, default=1000)
    ap.add_argument("--scalar-designs", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    corners = box_stages(PZS001, 0.1)
    report = {}

    # -- baseline: one design on the 64 stages, scalar engine vs the tuner's evaluation ----
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DesignWarning)
        probe = ETSMC(c1=100.0, Ks=4000.0, sigma=0.5, mu=4000.0)
    scalar = sum(scalar_design_cost(probe, corners, 1) for _ in range(args.scalar_designs))
    scalar /= args.scalar_designs
    evaluate(probe, PZS001, plants=corners[:2], references=Step(1.0), spec=SPEC,
             actuator=ACT, sensor=SENSOR, seed=1)                 # warm (compile, caches)
    t0 = time.perf_counter()
    evaluate(probe, PZS001, plants=corners, references=Step(1.0), spec=SPEC, actuator=ACT,
             sensor=SENSOR, seed=1)
    batch = time.perf_counter() - t0
    print(f"one design on 64 stages: scalar engine {scalar:.2f} s, tuner's evaluation "
          f"{batch:.3f} s: {scalar / batch:.0f}x")
    report["design_cost_s"] = {"scalar": scalar, "tuner": batch}

    # -- the tuning run ---------------------------------------------------------------------
    design = Design(controller=ETSMC(sigma=0.5), actuator=ACT, sensor=SENSOR, spec=SPEC)
    kw = dict(box=0.1, references=Step(1.0), budget=args.budget, seed=args.seed)
    t0, c0 = time.perf_counter(), time.process_time()
    res = tune(design, **kw)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"tune (serial, defaults, budget {args.budget}): {wall:.1f} s ({cpu:.1f} s CPU), "
          f"{res.n_designs} designs, {res.n_runs} stage-runs, {res.n_runs / wall:.0f} "
          f"stage-runs/s, {len(res.rounds)} round(s); validation: "
          f"{res.validation.describe()}; {'feasible' if res.feasible else 'not feasible'}")
    report["tune_serial"] = {"wall_s": wall, "cpu_s": cpu, "designs": res.n_designs,
                             "runs": res.n_runs, "rounds": len(res.rounds),
                             "feasible": res.feasible,
                             "validation": [res.validation.passed, res.validation.n]}
    if args.workers:
        ctx = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(args.workers, mp_context=ctx) as pool:
            list(pool.map(abs, range(args.workers)))             # start the workers
            t0 = time.perf_counter()
            res_p = tune(design, executor=pool, **kw)
            wall_p = time.perf_counter() - t0
        same = [r["fitness"] for r in res_p.history] == [r["fitness"] for r in res.history]
        print(f"tune ({args.workers}-process pool): {wall_p:.1f} s "
              f"({wall / wall_p:.2f}x serial); identical history: {same}")
        report["tune_pool"] = {"wall_s": wall_p, "identical": same}
    print(res.report())
    best = res.best
    report["best"] = best.as_dict()
    report["best_metrics"] = {k: v for k, v in res.metrics.items() if k != "violations"}

    # -- fresh stages, fresh noise ------------------------------------------------------------
    fresh = corners + box_stages(PZS001, 0.1, args.check, seed=12345)[64:]
    for name, design in (("tuned", best), ("paper", ETSMC())):
        t0 = time.perf_counter()
        frac, worst = check(design, fresh, seed=987)
        print(f"{name}: meets the spec on {100 * frac:.1f} % of {len(fresh)} fresh stages; "
              f"worst settling {worst['settling_time_s']:.4g} s, error {worst['error_um']:.4g}"
              f" µm, {worst['updates_per_s']:.0f} updates/s, failed {worst['failed']:.0f} "
              f"({time.perf_counter() - t0:.1f} s)")
        report[f"check_{name}"] = {"fraction": frac, "worst": worst}
    n_smc = min(len(fresh), 64)
    frac, worst = periodic_smc_check(best.c1, best.Ks, fresh[:n_smc], 987)
    print(f"10 kHz periodic SMC (c1, Ks of the tuned design) on {n_smc} stages: meets the "
          f"spec on {100 * frac:.1f} %; worst settling {worst['settling_time_s']:.4g} s, "
          f"error {worst['error_um']:.4g} µm, {worst['updates_per_s']:.0f} updates/s")
    report["check_periodic_smc"] = {"fraction": frac, "worst": worst, "stages": n_smc}
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(report, fh, indent=2, default=str)


if __name__ == "__main__":
    main()
