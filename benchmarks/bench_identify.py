"""Benchmark of parameter identification (not part of the test run).

Measures, in one run on this machine, for a 20,000-sample synthetic record (noise 0.01 µm,
a parameter set that is not PZS001):

1. the default global identification (aDE-Jaya, three runs, least-squares polish): wall and
   CPU time to converge, number of model evaluations, MSE / noise variance and the largest
   relative parameter error;
2. evaluations per second of objective (3): the vectorised population pass against a
   per-candidate loop over the same exact model, and against a plain scalar per-sample
   loop (jump map + ZOH mechanics step by step), all measured in the same run.

With ``--workers N`` the default identification is run twice, serially and with its
restarts on an ``N``-worker spawn ``ProcessPoolExecutor`` (``identify(executor=...)``; the
pool is started before the clock), and the two results are checked to be identical.

Ratios are against baselines measured in the same run (the machines are shared and noisy).
Run: ``python benchmarks/bench_identify.py [--method de] [--skip-fit] [--workers 2]``.
"""

import argparse
import concurrent.futures
import multiprocessing
import time

import numpy as np
from _timing import best_of

from piezo_control.identification import identify, synthetic_data
from piezo_control.identification.model import SampledModel
from piezo_control.model._mechanics import Mechanics
from piezo_control.model.hysteresis import jump_scalar
from piezo_control.model.params import PZS001

TRUE = PZS001.replace(M=0.0068, B=0.26, P=0.0201, alpha=0.52, beta=0.013, gamma=0.104)
NAMES = ("M", "B", "P", "alpha", "beta", "gamma")


def scalar_loop(u, dt, row):
    """The textbook implementation: one candidate, one sample at a time."""
    M, B, K, P, alpha, beta, gamma, offset, h0 = (float(v) for v in row)
    ad, bd = Mechanics(PZS001.replace(M=M, B=B, K=K)).discretize(dt)
    a00, a01, a10, a11 = ad.ravel().tolist()
    b0, b1 = bd.tolist()
    ap = alpha * P
    h, u_prev = h0, float(u[0])
    y, v = P * u_prev - h0, 0.0
    out = np.empty(u.size)
    for k, uk in enumerate(u.tolist()):
        out[k] = y + offset
        h = jump_scalar(h, uk - u_prev, ap, beta, gamma)
        w = P * uk - h
        y, v = a00 * y + a01 * v + b0 * w, a10 * y + a11 * v + b1 * w
        u_prev = uk
    return out


def fit(data, method, executor, label):
    print(f"\n== identify(method={method!r}), defaults, {label}")
    c0, t0 = time.process_time(), time.perf_counter()
    res = identify(data.t, data.u, data.y, method=method, seed=0, executor=executor)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    err = max(abs(res.values[k] / getattr(TRUE, k) - 1) for k in NAMES)
    print(f"time to converge: {wall:.1f} s wall, {cpu:.1f} s CPU (this process); "
          f"nfev = {res.nfev}; success = {res.success}")
    print(f"mse / noise variance = {res.mse / 1e-4:.4f}; max relative parameter error = "
          f"{err * 100:.3f} %")
    print(f"message: {res.message}")
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--method", default="ade-jaya", choices=("ade-jaya", "de"))
    ap.add_argument("--pop", type=int, default=40, help="population size of the pass")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-fit", action="store_true", help="only measure evaluations/s")
    ap.add_argument("--workers", type=int, default=0,
                    help="also run the fit with its restarts on N spawn worker processes")
    args = ap.parse_args()

    data = synthetic_data(TRUE, duration=9.9995, dt=5e-4, noise=0.01, seed=2024)
    n, dt = data.t.size, 5e-4
    print(f"record: {n} samples, dt = {dt} s, noise std 0.01 µm, excitation 'mixed'")

    if not args.skip_fit:
        res = fit(data, args.method, None, "serial")
        if args.workers:
            ctx = multiprocessing.get_context("spawn")
            with concurrent.futures.ProcessPoolExecutor(args.workers, mp_context=ctx) as pool:
                list(pool.map(abs, range(args.workers)))  # start the workers first
                par = fit(data, args.method, pool, f"{args.workers} workers")
            same = par.params == res.params and par.mse == res.mse and par.nfev == res.nfev
            print(f"\nidentical to the serial result: {same}")

    print(f"\n== evaluations/s of objective (3), population of {args.pop}")
    rng = np.random.default_rng(0)
    base = np.array([TRUE.M, TRUE.B, TRUE.K, TRUE.P, TRUE.alpha, TRUE.beta, TRUE.gamma, 0.0,
                     0.0])
    theta = base * rng.uniform(0.8, 1.2, (args.pop, base.size))
    model = SampledModel(data.u, dt)
    t_vec, y_vec = best_of(lambda: model.outputs(theta), args.repeat)
    t_loop, y_loop = best_of(lambda: np.vstack([model.outputs(r[None, :]) for r in theta]),
                             args.repeat)
    n_scalar = 4
    t_scal, y_scal = best_of(lambda: np.vstack([scalar_loop(data.u, dt, r)
                                                for r in theta[:n_scalar]]), 1)
    assert np.allclose(y_vec, y_loop, atol=1e-12)
    assert np.allclose(y_vec[:n_scalar], y_scal, atol=1e-9)
    ev_vec, ev_loop, ev_scal = args.pop / t_vec, args.pop / t_loop, n_scalar / t_scal
    print(f"vectorised population pass : {ev_vec:8.0f} evals/s "
          f"({ev_vec * n / 1e6:.1f} M samples/s)")
    print(f"per-candidate loop         : {ev_loop:8.0f} evals/s  -> ratio {ev_vec / ev_loop:.2f}x")
    print(f"plain scalar per-sample    : {ev_scal:8.1f} evals/s  -> ratio {ev_vec / ev_scal:.0f}x")


if __name__ == "__main__":
    main()
