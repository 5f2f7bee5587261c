"""Benchmark of the generated C controller (not part of the test run).

Measures, in one run on this machine:

1. ns per ``NAME_step`` call of the C code from :func:`piezo_control.export.ccode.export_c`
   (double and float), timed in C with ``clock_gettime`` over the measured signals of a
   1 s periodic simulation replayed many times: the mean over a bulk loop, and the 99.9th
   percentile and maximum of single calls (these include the ~20 ns of the clock reads);
2. against the 100 µs budget of a 10 kHz loop;
3. the same with each velocity estimator in the controller (``export_c(...,
   sensor=Sensor(velocity=...))``, double), over the measured positions
   ``quantise(y + noise)`` of a sensed run (noise 1e-4 µm, quantum 1e-4 µm);
4. the Python policy's µs per sample (``ETSMCPolicy.step``, what the periodic engine calls,
   over the same signals) and the whole periodic engine's µs per sample, as the baseline
   ratio.

Run: ``python benchmarks/bench_export.py [--repeat 200]``.
"""

import argparse
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from piezo_control import ETSMC, PZS001, Sensor, Sine, simulate
from piezo_control.controllers.smc import ETSMCPolicy
from piezo_control.export.ccode import export_c
from piezo_control.sensing.sensor import quantise

BENCH_C = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "NAME.h"

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    FILE *f;
    long n, rep, i, r, m = 0;
    double *sig, *single, t0, t1, sink = 0.0;
    int ev, events = 0;
    NAME_state st;
    if (argc != 4) return 2;
    n = atol(argv[2]);
    rep = atol(argv[3]);
    sig = malloc(sizeof(double) * 5 * (size_t)n);
    single = malloc(sizeof(double) * (size_t)n);
    f = fopen(argv[1], "rb");
    if (!f || !sig || !single || fread(sig, sizeof(double), 5 * (size_t)n, f) != 5 * (size_t)n)
        return 3;
    fclose(f);
    /* bulk loop */
    t0 = now_ns();
    for (r = 0; r < rep; ++r) {
        NAME_init(&st);
        for (i = 0; i < n; ++i) {
            const double *s = sig + 5 * i;
            sink += NAME_step(&st, s[0], s[1], s[2], s[3], s[4], &ev);
            events += ev;
        }
    }
    t1 = now_ns();
    /* single calls, once over the signals */
    NAME_init(&st);
    for (i = 0; i < n; ++i) {
        const double *s = sig + 5 * i;
        const double a = now_ns();
        sink += NAME_step(&st, s[0], s[1], s[2], s[3], s[4], &ev);
        single[m++] = now_ns() - a;
    }
    qsort(single, (size_t)m, sizeof(double), cmp);
    printf("%.6g %.6g %.6g %d %.17g\n", (t1 - t0) / ((double)n * (double)rep),
           single[(size_t)(0.999 * (double)(m - 1))], single[m - 1], events, sink);
    return 0;
}
"""


SENSORS = {
    "difference": Sensor(noise_std=1e-4, quantum=1e-4, velocity="difference", seed=1),
    "levant": Sensor(noise_std=1e-4, quantum=1e-4, velocity="levant", seed=1),
    "kalman": Sensor(noise_std=1e-4, quantum=1e-4, velocity="observer", seed=1),
    "luenberger": Sensor(noise_std=1e-4, quantum=1e-4, velocity="observer",
                         observer="luenberger", observer_poles=(0.6 + 0.2j, 0.6 - 0.2j),
                         seed=1),
}


def time_c(cc, cflags, d, name, signals, repeat):
    """Compile the exported ``name`` with the bench driver; ``(mean, p999, max, events)``."""
    sig = d / f"signals_{name}.bin"
    np.ascontiguousarray(signals.T, dtype="<f8").tofile(sig)
    (d / f"bench_{name}.c").write_text(BENCH_C.replace("NAME", name))
    exe = d / f"bench_{name}"
    subprocess.run([cc, "-std=c99", *cflags.split(), "-ffp-contract=off",
                    str(d / f"bench_{name}.c"), str(d / f"{name}.c"), "-o", str(exe), "-lm"],
                   check=True)
    out = subprocess.run([str(exe), str(sig), str(signals.shape[1]), str(repeat)], check=True,
                         capture_output=True, text=True).stdout.split()
    mean, p999, worst = (float(x) for x in out[:3])
    return mean, p999, worst, int(out[3]) // repeat


def report(label, mean, p999, worst, events):
    print(f"  {label:10s}: {mean:7.1f} ns/call mean, {p999:7.1f} ns p99.9, "
          f"{worst:8.1f} ns max single call; {100 * mean / 100e3:.3f} % of the "
          f"100 us budget of a 10 kHz loop ({events} events per pass)")


def python_policy_us(signals, policy):
    """µs per sample of the Python policy's ``step`` (what the periodic engine calls)."""
    y, v, xd, xd1, xd2 = (a.tolist() for a in signals)
    step = policy.step
    state = policy.initial_state()
    t0 = time.perf_counter()
    for i in range(len(y)):
        _, _, _, state = step(state, y[i], v[i], xd[i], xd1[i], xd2[i])
    return 1e6 * (time.perf_counter() - t0) / len(y)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=200,
                    help="passes of the bulk loop over the 10 001 samples (default 200)")
    ap.add_argument("--cflags", default="-O2",
                    help="optimisation flags (default -O2; -ffp-contract=off is always added)")
    args = ap.parse_args()
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise SystemExit("no C compiler (cc/gcc) on PATH")
    dt, T = 1e-4, 1.0
    controller = ETSMC(c1=50.0, Ks=100.0, sigma=0.5, mu=10.0, L=5.0)
    ref = Sine(1.0, omega=2 * np.pi, offset=1.0)
    r = simulate(ref, T, controller=controller, trigger="periodic", dt=dt)
    signals = np.vstack([r.output("y"), r.output("ydot"), *r.inputs])
    n = signals.shape[1]
    print(f"== NAME_step over {n} samples of a 1 s sine run ({r.n_events} events), "
          f"dt = {dt:g} s, {cc} {args.cflags} -ffp-contract=off")
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        for precision in ("double", "float"):
            name = f"etsmc_{precision[0]}"
            export_c(controller, PZS001, dt=dt, directory=d, name=name, precision=precision)
            res = time_c(cc, args.cflags, d, name, signals, args.repeat)
            report(precision, *res)
            if precision == "double":
                c_mean = res[0]
        print("== with the velocity estimated in the controller (double; measured y of a "
              "sensed run, noise 1e-4 um, quantum 1e-4 um)")
        for label, sensor in SENSORS.items():
            rs = simulate(ref, T, controller=controller, trigger="periodic", dt=dt,
                          sensor=sensor)
            ym = quantise(rs.output("y") + sensor.noise(n), sensor.quantum)
            sig = np.vstack([ym, np.zeros(n), *rs.inputs])
            name = f"etsmc_{label}"
            export_c(controller, PZS001, dt=dt, directory=d, name=name, sensor=sensor)
            report(label, *time_c(cc, args.cflags, d, name, sig, args.repeat))
    policy = ETSMCPolicy(PZS001, controller)
    py_us = min(python_policy_us(signals, policy) for _ in range(3))
    r = simulate(ref, T, controller=controller, trigger="periodic", dt=dt)
    engine_us = 1e6 * r.wall_time / n
    print(f"  Python policy (ETSMCPolicy.step): {py_us:.2f} us/sample "
          f"= {1e3 * py_us / c_mean:.0f} x the C double step")
    print(f"  Python periodic engine (controller + exact plant): {engine_us:.2f} us/sample")


if __name__ == "__main__":
    main()
