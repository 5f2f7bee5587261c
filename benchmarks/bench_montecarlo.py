"""Benchmark of the batch engine for Monte Carlo studies (not part of the test run).

1,000 mismatched stages (±10 % box around PZS001 in P, alpha, beta, gamma, M, B) x 10 s,
periodic trigger at 10 kHz. Measured in the same run:

* the scalar engine (:func:`piezo_control.simulate`) run serially on a subset
  (``--scalar-runs``) and extrapolated to all stages (the runs cost about the same each);
* the numba backend of the batch engine (the default when numba is installed): the one-off
  compilation (in a fresh process with an empty numba cache) and the load from the cache,
  then the study serially and over a 2-process pool (workers started and warmed outside the
  timing);
* with ``--numpy``, the numpy backend serially; with ``--dask``, a 2-worker Dask LocalCluster.

The goal (issue 11): < 10 s serially on a 2-core machine (moonshot < 3 s), and >= 15x the
serial scalar engine. Run: ``python benchmarks/bench_montecarlo.py [--stages 1000]
[--horizon 10] [--numpy] [--dask]``.
"""

import argparse
import concurrent.futures
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from piezo_control import ETSMC, IDEAL_AMPLIFIER, PZS001, Step, simulate
from piezo_control.engine.batch import Lane, numba_available, run_batch
from piezo_control.model.uncertainty import perturbed
from piezo_control.studies.montecarlo import monte_carlo

REL = {"P": 0.1, "alpha": 0.1, "beta": 0.1, "gamma": 0.1, "M": 0.1, "B": 0.1}
_FIRST_CALL = (
    "import time; t0 = time.perf_counter()\n"
    "from piezo_control import PZS001, ETSMC, IDEAL_AMPLIFIER, Step\n"
    "from piezo_control.engine.batch import Lane, run_batch\n"
    "t1 = time.perf_counter()\n"
    "run_batch([Lane(PZS001, PZS001, ETSMC(), IDEAL_AMPLIFIER, 1e3)], Step(1.0), 2e-4, 1e-4,"
    " backend='numba')\n"
    "print(t1 - t0, time.perf_counter() - t1)\n")


def _first_call(cache_dir):
    """Seconds to import, then for a first numba run, in a fresh process using ``cache_dir``."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, check=True,
                         capture_output=True, text=True)
    return [float(x) for x in out.stdout.split()[-2:]]


def _warm(delay):
    """Load the compiled kernel in a pool worker (from numba's cache)."""
    run_batch([Lane(PZS001, PZS001, ETSMC(), IDEAL_AMPLIFIER, 1e3)], Step(1.0), 2e-4, 1e-4)
    time.sleep(delay)
    return os.getpid()


def _line(label, seconds, scalar):
    print(f"{label:<34s} {seconds:7.2f} s  ({scalar / seconds:6.1f}x the scalar engine)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stages", type=int, default=1000)
    ap.add_argument("--horizon", type=float, default=10.0)
    ap.add_argument("--scalar-runs", type=int, default=20)
    ap.add_argument("--numpy", action="store_true", help="also time the numpy backend")
    ap.add_argument("--dask", action="store_true", help="also time a 2-worker Dask cluster")
    args = ap.parse_args()
    st = perturbed(PZS001, REL, args.stages, seed=0)
    ref, T, dt = Step(1.0), args.horizon, 1e-4
    print(f"{len(st)} stages x {T:g} s at {1 / dt:g} Hz; numba available: "
          f"{numba_available()}")

    if numba_available():
        with tempfile.TemporaryDirectory() as cache:
            (imp, cold), (_, warm) = _first_call(cache), _first_call(cache)
        print(f"numba: first call in a fresh process {cold:.1f} s with compilation, "
              f"{warm:.2f} s from the cache (after {imp:.1f} s importing piezo_control)")

    t0 = time.perf_counter()
    for s in st[:args.scalar_runs]:
        simulate(ref, T, params=s, model=PZS001, trigger="periodic", dt=dt)
    scalar = (time.perf_counter() - t0) / args.scalar_runs * len(st)
    print(f"scalar engine: {args.scalar_runs} runs measured serially, {scalar:.1f} s "
          f"extrapolated to {len(st)} runs")

    monte_carlo(st[:2], ref, 2 * dt, model=PZS001, dt=dt)        # kernel loaded
    t0, c0 = time.perf_counter(), time.process_time()
    serial = monte_carlo(st, ref, T, model=PZS001, dt=dt, seed=0)
    t_serial, c_serial = time.perf_counter() - t0, time.process_time() - c0
    backend = "numba" if numba_available() else "numpy"
    _line(f"batch ({backend}), serial:", t_serial, scalar)
    print(f"  ({c_serial:.2f} s of CPU time: the wall time is longer when other processes "
          f"share the cores; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)")

    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=ctx) as pool:
        pids = {f.result() for f in [pool.submit(_warm, 0.5) for _ in range(2)]}
        t0 = time.perf_counter()
        pp = monte_carlo(st, ref, T, model=PZS001, dt=dt, seed=0, executor=pool)
        t_pool = time.perf_counter() - t0
    _line(f"batch ({backend}), 2-process pool:", t_pool, scalar)
    if len(pids) < 2:
        print("  (only one worker was warmed up before the timing)")
    same = all(np.array_equal(serial.metrics[k], pp.metrics[k], equal_nan=True)
               for k in serial.metrics)

    if args.numpy:
        lanes = [Lane(s, PZS001, ETSMC(), IDEAL_AMPLIFIER, 1e3) for s in st]
        t0 = time.perf_counter()
        b_np = run_batch(lanes, ref, T, dt, backend="numpy")
        t_np = time.perf_counter() - t0
        _line("batch (numpy), serial:", t_np, scalar)
        same_np = (np.array_equal(b_np.status, serial.metrics["status"])
                   and np.array_equal(b_np.events, serial.metrics["events"]))
        print(f"  numpy backend: same statuses and event counts as the default: {same_np}")

    if args.dask:
        from distributed import Client, LocalCluster

        with LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            client.run(_warm, 0.0)
            t0 = time.perf_counter()
            dk = monte_carlo(st, ref, T, model=PZS001, dt=dt, seed=0,
                             executor=client.get_executor())
            t_dask = time.perf_counter() - t0
        _line(f"batch ({backend}), 2-worker Dask:", t_dask, scalar)
        same = same and all(np.array_equal(serial.metrics[k], dk.metrics[k], equal_nan=True)
                            for k in serial.metrics)
    print(f"identical metrics across executors: {same}; "
          f"{int(serial.metrics['success'].sum())}/{len(st)} runs succeeded")
    best = min(t_serial, t_pool)
    print(f"goal (< 10 s serially, >= 15x the scalar engine): "
          f"{'met' if t_serial < 10 and scalar / t_serial >= 15 else 'NOT met'} "
          f"(serial {t_serial:.2f} s, {scalar / t_serial:.0f}x); moonshot (< 3 s): "
          f"{'met' if best < 3 else 'not met'} (best {best:.2f} s)")


if __name__ == "__main__":
    main()
