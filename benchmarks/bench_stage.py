"""Benchmark: the amplifier-lag loop (PZS001 + ETSMC, τ = 1e-4 s, 10 kHz periodic trigger).

Not part of the test run. Measures, side by side in one run on this machine:

1. the exact engine on the 10 s sine, with the lag and without it (ratio: goal <= 3x), both
   engines of :func:`~piezo_control.simulate`: the Python loop (``engine="python"``) and the
   compiled numba kernel (``engine="compiled"``; its first call in the process, which loads
   the kernel from numba's cache or compiles it, is timed apart);
2. its accuracy: the engine's command sequence is replayed through the stage with lag,
   integrated independently sample interval by sample interval with ``solve_ivp``
   (DOP853, rtol 1e-12) from the paper's equations (1)-(2) and ``v' = (u - v)/τ``, on a
   shorter horizon (``--ref-horizon``); max |Δy| in µm (goal <= 1e-9);
3. python-control, discrete loop: ``ct.input_output_response`` of
   ``etsmc_loop(dt, actuator=Actuator(tau=1e-4))`` (exact sampled lag plant), on
   ``--pc-horizon`` s, compared with the engine and scaled to 10 s;
4. python-control, continuous plant: ``piezo_plant(actuator_tau=1e-4)`` (an ``nlsys``)
   driven by the engine's commands, one ``ct.input_output_response`` per sample interval
   (python-control has no mixed time bases, so a sampled controller cannot close the
   loop around it), with ``solve_ivp`` tolerances tightened step by step;
5. pathsim (``pip install .[bench]``): an ``ODE`` block of the same stage driven by a
   ``Source`` of the engine's commands, its RKDP87 solver with fixed steps ``dt/m``
   aligned with the samples, ``m`` increased step by step.

The accuracy of 3-5 is against the reference of 2. Times of the shorter runs are scaled
linearly to the 10 s horizon (said in the output). Ratios are against peers measured in
the same run (the machines are shared and noisy). Run:
``python benchmarks/bench_stage.py [--ref-horizon 0.5] [--pc-horizon 1] [--cont-horizon 0.05]``.
"""

import argparse
import time

import control as ct
import numpy as np
from _timing import best_of
from scipy.integrate import solve_ivp

from piezo_control import PZS001, Actuator, Sine, etsmc_loop, piezo_plant, simulate

TAU = 1e-4
DT = 1e-4
T = 10.0
REF = Sine(1.0, 1.0)
P = PZS001


def rhs(x, u):
    """(1)-(2) with the lag, written here from the paper (independent of the package)."""
    y, yd, h, v = x
    vd = (u - v) / TAU
    hd = P.alpha * P.P * vd - P.beta * abs(vd) * h - P.gamma * vd * abs(h)
    ydd = (P.K * (P.P * v - h) - P.B * yd - P.K * y) / P.M
    return np.array([yd, ydd, hd, vd])


def reference(u, n):
    """y at the first n + 1 samples: solve_ivp DOP853 rtol 1e-12 on each hold."""
    x = np.zeros(4)
    ys = [0.0]
    for k in range(n):
        sol = solve_ivp(lambda _t, x, uk=u[k]: rhs(x, uk), (0.0, DT), x, method="DOP853",
                        rtol=1e-12, atol=1e-16)
        x = sol.y[:, -1]
        ys.append(x[0])
    return np.array(ys)


def pc_continuous(u, n, rtol, atol):
    """The nlsys lag plant, one input_output_response per hold."""
    plant = piezo_plant(actuator_tau=TAU)
    x = np.zeros(4)
    ys = [0.0]
    for k in range(n):
        r = ct.input_output_response(plant, [0.0, DT], U=u[k], X0=x,
                                     solve_ivp_method="DOP853",
                                     solve_ivp_kwargs={"rtol": rtol, "atol": atol})
        x = r.states[:, -1]
        ys.append(x[0])
    return np.array(ys)


def pathsim_replay(u, n, m):
    """pathsim: ODE block + Source of the commands, RKDP87 with fixed steps dt/m."""
    from pathsim import Connection, Simulation
    from pathsim.blocks import ODE, Scope, Source
    from pathsim.solvers import RKDP87

    h = DT / m

    def command(t):
        # the hold of the step that starts at t: the step's own stages stay in it, its
        # last stage (t + h) sees the next sample's command (a limit of this set-up)
        return u[min(int(t / DT + 1e-6), n - 1)]

    src = Source(command)
    ode = ODE(lambda x, uu, t: rhs(x, uu[0]), np.zeros(4))
    scope = Scope()
    sim = Simulation([src, ode, scope], [Connection(src, ode), Connection(ode[0], scope)],
                     dt=h, Solver=RKDP87, log=False)
    sim.run(duration=n * DT, adaptive=False)
    t, data = scope.read()
    t = np.asarray(t)
    y = np.asarray(data)[0]
    idx = np.searchsorted(t, np.arange(n + 1) * DT - 1e-3 * h)
    return y[np.minimum(idx, len(y) - 1)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref-horizon", type=float, default=0.5)
    ap.add_argument("--pc-horizon", type=float, default=1.0)
    ap.add_argument("--cont-horizon", type=float, default=0.05)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    amp = Actuator(tau=TAU)

    print(f"== exact engine, {REF!r}, T = {T:g} s, periodic dt = {DT:g} s")
    t0 = time.perf_counter()
    simulate(REF, 2 * DT, trigger="periodic", dt=DT, actuator=amp, engine="compiled")
    t_first = time.perf_counter() - t0
    print(f"  compiled kernel, first call in this process (numba cache load or compile): "
          f"{t_first:.2f} s")
    times = {}
    for engine in ("python", "compiled"):
        t_lag, r = best_of(lambda e=engine: simulate(REF, T, trigger="periodic", dt=DT,
                                                     actuator=amp, engine=e), args.repeat)
        t_nolag, _ = best_of(lambda e=engine: simulate(REF, T, trigger="periodic", dt=DT,
                                                       engine=e), args.repeat)
        times[engine] = t_lag
        print(f"  engine={engine!r}: lag {t_lag:.3f} s ({r.n_events} updates, "
              f"{r.status_name}); no lag {t_nolag:.3f} s -> lag/no-lag = "
              f"{t_lag / t_nolag:.2f}x (goal <= 3x)")
        if engine == "python":
            r_py = r
    same = np.max(np.abs(r.output("y") - r_py.output("y")))
    print(f"  compiled vs python: max |dy| = {same:.1e} µm, events identical: "
          f"{np.array_equal(r.t_events, r_py.t_events)}; compiled "
          f"{times['python'] / times['compiled']:.0f}x faster")
    t_lag = times["compiled"]
    u = r.output("u")

    n = int(round(args.ref_horizon / DT))
    t0 = time.perf_counter()
    y_ref = reference(u, n)
    t_ref = time.perf_counter() - t0
    err_engine = np.max(np.abs(r.output("y")[:n + 1] - y_ref))
    print(f"== reference: solve_ivp DOP853 rtol 1e-12 per hold, {args.ref_horizon:g} s "
          f"({t_ref:.1f} s): engine max |dy| = {err_engine:.2e} µm (goal <= 1e-9)")

    rows = [("exact engine (lag), compiled", t_lag, err_engine),
            ("exact engine (lag), python", times["python"], err_engine)]

    npc = int(round(args.pc_horizon / DT))
    t_pc = np.arange(npc + 1) * DT
    loop = etsmc_loop(dt=DT, actuator=amp)
    w, pc = best_of(lambda: ct.input_output_response(loop, t_pc, REF.as_inputs(t_pc)), 1)
    m = min(n, npc)
    err_pc = np.max(np.abs(pc.outputs[0][:m + 1] - y_ref[:m + 1]))
    same = np.max(np.abs(pc.outputs[0] - r.output("y")[:npc + 1]))
    scaled = w * T / args.pc_horizon
    print(f"== python-control discrete loop (etsmc_loop, exact sampled lag), "
          f"{args.pc_horizon:g} s: {w:.2f} s -> {scaled:.1f} s for 10 s; max |dy| vs "
          f"reference {err_pc:.2e} µm, vs engine {same:.1e} µm")
    rows.append(("python-control etsmc_loop (discrete)", scaled, err_pc))

    nc = int(round(args.cont_horizon / DT))
    print(f"== python-control continuous nlsys plant, one input_output_response per hold, "
          f"{args.cont_horizon:g} s")
    for rtol in (1e-6, 1e-9, 1e-12):
        atol = rtol * 1e-3
        t0 = time.perf_counter()
        yc = pc_continuous(u, nc, rtol, atol)
        w = time.perf_counter() - t0
        err = np.max(np.abs(yc - y_ref[:nc + 1]))
        print(f"  rtol {rtol:g}, atol {atol:g}: {w:.2f} s -> {w * T / args.cont_horizon:.0f} "
              f"s for 10 s; max |dy| = {err:.2e} µm")
        rows.append((f"python-control nlsys, rtol {rtol:g}", w * T / args.cont_horizon, err))
        if err <= 1e-9:
            break

    try:
        import pathsim
    except ImportError:
        print("== pathsim: not installed (pip install .[bench])")
    else:
        print(f"== pathsim {pathsim.__version__}: ODE + Source, RKDP87 fixed step dt/m, "
              f"{args.cont_horizon:g} s")
        for m_sub in (1, 4, 16):
            t0 = time.perf_counter()
            yp = pathsim_replay(u, nc, m_sub)
            w = time.perf_counter() - t0
            err = np.max(np.abs(yp - y_ref[:nc + 1]))
            print(f"  m = {m_sub}: {w:.2f} s -> {w * T / args.cont_horizon:.0f} s for 10 s; "
                  f"max |dy| = {err:.2e} µm")
            rows.append((f"pathsim RKDP87 dt/{m_sub}", w * T / args.cont_horizon, err))
            if err <= 1e-9:
                break

    print("== summary (10 s horizon; scaled where measured shorter)")
    for name, w, err in rows:
        print(f"  {name:<40} {w:10.3f} s   max |dy| {err:.1e} µm   "
              f"{w / t_lag:10.1f}x the compiled engine   "
              f"{w / times['python']:8.2f}x the python engine")
    peers = [(w, name) for name, w, err in rows[2:] if err <= 1e-9]
    if peers:
        w, name = min(peers)
        print(f"  fastest peer at <= 1e-9 µm: {name}; compiled engine "
              f"{w / t_lag:.0f}x faster, python engine {w / times['python']:.0f}x faster "
              "(goal >= 100x)")
    else:
        print("  no peer reached 1e-9 µm in this run")


if __name__ == "__main__":
    main()
