"""Benchmark of the exact event-driven engine (not part of the test run).

Measures, in one run on this machine:

1. the periodic engine against ``ct.input_output_response`` on the same discrete loop
   (``etsmc_loop``, dt = 1e-4), checking the outputs are identical;
2. the exact continuous-trigger 15 s sine case (and the step case);
3. events processed per second.

Ratios are against baselines measured in the same run (the machines are shared and noisy).
Run: ``python benchmarks/bench_engine.py [--horizon-pc 1.0]``.
"""

import argparse

import control as ct
import numpy as np
from _timing import best_of

from piezo_control import Sine, Step, etsmc_loop, simulate


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon-pc", type=float, default=1.0,
                    help="horizon of the python-control comparison, s (default 1)")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    dt = 1e-4

    print("== periodic engine vs ct.input_output_response (dt = 1e-4)")
    for ref in (Step(1.0), Sine(1.0, 1.0)):
        T = args.horizon_pc
        t = np.arange(int(round(T / dt)) + 1) * dt
        loop = etsmc_loop(dt=dt)
        t_pc, pc = best_of(lambda loop=loop, t=t, ref=ref:
                           ct.input_output_response(loop, t, ref.as_inputs(t)), 1)
        t_en, en = best_of(lambda ref=ref, T=T: simulate(ref, T, trigger="periodic", dt=dt),
                           args.repeat)
        dy = np.max(np.abs(pc.outputs[0] - en.output("y")))
        du = np.max(np.abs(pc.outputs[3] - en.output("u")))
        print(f"  {ref!r}: {t.size} samples; python-control {t_pc:.3f} s "
              f"({1e6 * t_pc / t.size:.1f} µs/step), engine {t_en:.4f} s "
              f"({1e6 * t_en / t.size:.2f} µs/step) -> {t_pc / t_en:.0f}x faster; "
              f"max |dy| = {dy:.1e} µm, max |du| = {du:.1e} V, events {en.n_events}")

    print("== exact continuous trigger, 15 s")
    for ref in (Sine(1.0, 1.0), Step(1.0)):
        t_c, r = best_of(lambda ref=ref: simulate(ref, 15.0), args.repeat)
        print(f"  {ref!r}: {t_c:.3f} s total ({r.wall_time:.3f} s in the event loop), "
              f"{r.n_events} events, {r.n_events / r.wall_time:,.0f} events/s, "
              f"success={r.success}")
    print("== periodic engine, 15 s at 10 kHz")
    for ref in (Sine(1.0, 1.0), Step(1.0)):
        t_p, r = best_of(lambda ref=ref: simulate(ref, 15.0, trigger="periodic", dt=dt),
                         args.repeat)
        print(f"  {ref!r}: {t_p:.3f} s, {r.n_events} events of 150001 samples, "
              f"{150001 / r.wall_time:,.0f} samples/s")


if __name__ == "__main__":
    main()
