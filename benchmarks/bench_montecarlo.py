"""Benchmark of the batch engine for Monte Carlo studies (not part of the test run).

1,000 mismatched stages (±10 % box around PZS001 in P, alpha, beta, gamma, M, B) x 10 s,
periodic trigger at 10 kHz: wall time of the batch engine serially, over a 2-worker process
pool and over a 2-worker Dask LocalCluster, against the scalar engine run serially on a
subset (``--scalar-runs``, extrapolated to all stages) measured in the same run.
Run: ``python benchmarks/bench_montecarlo.py [--stages 1000] [--horizon 10]``.
"""

import argparse
import concurrent.futures
import multiprocessing
import time

import numpy as np

from piezo_control import PZS001, Step, simulate
from piezo_control.montecarlo import monte_carlo
from piezo_control.uncertainty import perturbed

REL = {"P": 0.1, "alpha": 0.1, "beta": 0.1, "gamma": 0.1, "M": 0.1, "B": 0.1}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stages", type=int, default=1000)
    ap.add_argument("--horizon", type=float, default=10.0)
    ap.add_argument("--scalar-runs", type=int, default=20)
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args()
    st = perturbed(PZS001, REL, args.stages, seed=0)
    ref, T, dt = Step(1.0), args.horizon, 1e-4

    t0 = time.perf_counter()
    for s in st[:args.scalar_runs]:
        simulate(ref, T, params=s, model=PZS001, trigger="periodic", dt=dt)
    scalar = (time.perf_counter() - t0) / args.scalar_runs * len(st)
    print(f"scalar engine: {args.scalar_runs} runs measured, {scalar:.1f} s extrapolated to "
          f"{len(st)} runs")
    t0 = time.perf_counter()
    serial = monte_carlo(st, ref, T, model=PZS001, dt=dt, seed=0)
    t_serial = time.perf_counter() - t0
    print(f"batch, serial:          {t_serial:6.1f} s  ({scalar / t_serial:5.1f}x scalar)")
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=ctx) as pool:
        pool.submit(int).result()       # workers started outside the timing
        t0 = time.perf_counter()
        pp = monte_carlo(st, ref, T, model=PZS001, dt=dt, seed=0, executor=pool)
        t_pool = time.perf_counter() - t0
    print(f"batch, 2-process pool:  {t_pool:6.1f} s  ({scalar / t_pool:5.1f}x scalar)")
    same = all(np.array_equal(serial.metrics[k], pp.metrics[k], equal_nan=True)
               for k in serial.metrics)
    if not args.no_dask:
        from distributed import Client, LocalCluster

        with LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            t0 = time.perf_counter()
            dk = monte_carlo(st, ref, T, model=PZS001, dt=dt, seed=0,
                             executor=client.get_executor())
            t_dask = time.perf_counter() - t0
        print(f"batch, 2-worker Dask:   {t_dask:6.1f} s  ({scalar / t_dask:5.1f}x scalar, "
              f"{100 * (t_dask / t_pool - 1):+.0f} % vs the pool)")
        same = same and all(np.array_equal(serial.metrics[k], dk.metrics[k], equal_nan=True)
                            for k in serial.metrics)
    print(f"identical metrics across executors: {same}; "
          f"{int(serial.metrics['success'].sum())}/{len(st)} runs succeeded")


if __name__ == "__main__":
    main()
