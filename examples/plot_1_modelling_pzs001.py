"""
Modelling the PZS001 stack
==========================

This tutorial builds the Bouc-Wen model (1)–(2) of the Thorlabs PZS001 piezo stack with the
identified parameters of Table 1 of the paper, and looks at it the way a control engineer
would before designing a controller:

* the quasi-static hysteresis loops at several input amplitudes;
* the loops at several input *frequencies*, simulated with python-control's
  ``input_output_response`` on the continuous plant, which show that the Bouc-Wen element
  is rate-independent;
* the exact jump map that follows from rate independence, and the exact sampled
  (zero-order-hold) plant built on it;
* the small-signal plant on the loading and unloading branches: Bode diagram, step
  response and ``ct.stability_margins``.

Units throughout: displacement and ``h`` in µm, voltage in V, time in s.
"""

# %%
# Parameters
# ----------
# :data:`~piezo_control.model.params.PZS001` is a frozen, validated
# :class:`~piezo_control.model.params.BoucWenParams` holding exactly the values of Table 1. The
# mechanics ``M y'' + B y' + K y = K (P u - h)`` are an under-damped second-order system;
# ``g1 = K P / M`` is the input gain of the state-space form (4), and ``z0 = αP/(β+γ)``
# bounds ``|h|``.

import control as ct
import matplotlib.pyplot as plt
import numpy as np

from piezo_control import (
    PZS001,
    bouc_wen_jump,
    bouc_wen_path,
    hysteresis_loop,
    piezo_plant,
    sampled_piezo_plant,
    small_signal_tf,
)
from piezo_control.analysis.plots import (
    plot_branch_bode,
    plot_hysteresis_loops,
    plot_rate_independence,
)

p = PZS001
for name, value in p.as_dict().items():
    print(f"{name:>6} = {value}")
print(f"natural frequency  ωn = sqrt(K/M)       = {p.natural_frequency:.2f} rad/s "
      f"({p.natural_frequency / (2 * np.pi):.2f} Hz)")
print(f"damping ratio      ζ  = B/(2 sqrt(K M)) = {p.damping_ratio:.4f}")
print(f"input gain         g1 = K P / M         = {p.g1:.2f}")
print(f"hysteresis bound   z0 = αP/(β+γ)        = {p.hysteresis_bound:.5f} µm")

# %%
# Hysteresis loops at several amplitudes
# --------------------------------------
# With the mechanics at rest, (1) gives the quasi-static displacement ``y = P u - h``.
# :func:`~piezo_control.hysteresis_loop` runs the element along a unipolar cosine sweep
# ``0 → 2A → 0`` and returns the steady loop. For the PZS001 the hysteresis is a small part
# of the stroke, so it is clearer in ``h`` itself (right): the loops widen with the
# amplitude until ``h`` saturates at ``±z0``.

fig, (ax_y, ax_h) = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
amplitudes = [10.0, 25.0, 50.0, 75.0]
plot_hysteresis_loops(amplitudes, ax=ax_y)
plot_hysteresis_loops(amplitudes, quantity="h", ax=ax_h)
ax_h.axhline(p.hysteresis_bound, color="k", lw=0.8, ls=":")
ax_h.axhline(-p.hysteresis_bound, color="k", lw=0.8, ls=":")

u, h, y = hysteresis_loop(50.0, points_per_cycle=400)  # last cycle starts at u = 0
i_up, i_down = 100, 300  # a quarter and three quarters of the cycle: u = 50 V
print(f"A = 50 V: stroke {np.ptp(y):.3f} µm; at u = {u[i_up]:.0f} V, "
      f"h = {h[i_up]:+.4f} µm loading and {h[i_down]:+.4f} µm unloading")

# %%
# Rate independence through python-control
# ----------------------------------------
# :func:`~piezo_control.piezo_plant` is a continuous-time ``ct.NonlinearIOSystem``. An
# ``nlsys`` update function receives ``(t, x, u, params)`` and never the input derivative,
# so without an amplifier model the block takes ``udot`` as a second input. We drive it with
# ``u = A (1 - cos 2πft)`` and its exact derivative at three frequencies and plot the last
# of two cycles.
#
# Dividing (2) by ``u'`` gives ``dh/du = αP - β sign(u') h - γ |h|``, with no time in it:
# the ``h``–``u`` loops coincide (left). The displacement (right) does depend on frequency,
# because the mechanics (ωn ≈ 100 rad/s ≈ 16 Hz) filter ``P u - h``.

plant = piezo_plant(p)
print(plant)

amp, cycles, ppc = 50.0, 2, 400
fig, (ax_h, ax_y) = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
for i, freq in enumerate([0.5, 5.0, 10.0]):
    w = 2 * np.pi * freq
    t = np.linspace(0.0, cycles / freq, cycles * ppc + 1)
    u = amp * (1 - np.cos(w * t))
    udot = amp * w * np.sin(w * t)
    resp = ct.input_output_response(plant, t, [u, udot],
                                    solve_ivp_kwargs={"rtol": 1e-8, "atol": 1e-11})
    last = slice(ppc * (cycles - 1), None)
    lw = 1.0 + 2.0 * 0.6**i
    ax_h.plot(u[last], resp.outputs[2][last], lw=lw, label=f"{freq:g} Hz")
    ax_y.plot(u[last], resp.outputs[0][last], lw=lw, label=f"{freq:g} Hz")
    err = np.max(np.abs(resp.outputs[2] - bouc_wen_path(u)))
    print(f"{freq:5.1f} Hz: max |h - exact rate-independent h| = {err:.1e} µm")
ax_h.set(xlabel="voltage u [V]", ylabel="hysteresis state h [µm]", title="h–u: one loop")
ax_y.set(xlabel="voltage u [V]", ylabel="displacement y [µm]",
         title="y–u: the mechanics add phase lag")
for ax in (ax_h, ax_y):
    ax.grid(True, alpha=0.3)
    ax.legend()

# %%
# The same comparison, against the quasi-static loop, is packaged as
# :func:`~piezo_control.analysis.plots.plot_rate_independence` (it is also what
# ``piezo-control model`` writes to ``rate_independence.png``).

ax = plot_rate_independence([0.5, 5.0, 50.0], amplitude=50.0, points_per_cycle=200)

# %%
# The exact jump map
# ------------------
# Because the element is rate-independent, a *jump* of the voltage from ``u0`` to ``u1``
# (what a zero-order hold or a digital amplifier applies) moves ``h`` exactly as a slow
# monotone sweep would. Along the sweep ``dh/du`` is linear in ``h`` on each side of
# ``h = 0``, so :func:`~piezo_control.bouc_wen_jump` is a closed form: exponentials, with
# at most one zero crossing. It broadcasts over numpy arrays.
#
# Below, starting from several states ``h0`` at ``u0 = 50`` V, ``h`` after a jump to each
# ``u1``: all curves approach the loading branch limit ``+z0`` for ``u1 > u0`` and
# ``-z0`` for ``u1 < u0``. Reversing a jump does not return to the start.

u1 = np.linspace(0.0, 100.0, 401)
fig, ax = plt.subplots(layout="constrained")
for h0 in np.linspace(-0.08, 0.08, 5):
    ax.plot(u1, bouc_wen_jump(h0, 50.0, u1), label=f"h0 = {h0:+.2f} µm")
ax.plot(50.0 * np.ones(5), np.linspace(-0.08, 0.08, 5), "ko")
ax.set(xlabel="voltage after the jump u1 [V]", ylabel="h after the jump [µm]",
       title="Exact jump map from u0 = 50 V")
ax.grid(True, alpha=0.3)
ax.legend(fontsize="small")

h_up = bouc_wen_jump(0.0, 0.0, 80.0)
h_back = bouc_wen_jump(h_up, 80.0, 0.0)
print(f"0 → 80 V: h = {h_up:+.5f} µm;  then 80 → 0 V: h = {h_back:+.5f} µm (not 0)")

# %%
# The sampled plant
# -----------------
# Between voltage updates ``u' = 0``: ``h`` is constant and the mechanics are linear with a
# constant input, so they too have a closed-form flow. Together with the jump map this
# gives :func:`~piezo_control.sampled_piezo_plant`, a discrete-time ``nlsys`` that is *exact*
# for a zero-order-hold voltage: no ODE solver, no step-size error. (python-control cannot
# interconnect a continuous and a discrete system, so digital loops are built entirely in
# discrete time with this block.)
#
# Driven by a staircase (a 4 Hz triangle held every 5 ms), ``h[k]`` is exactly the Bouc-Wen
# element run along the sample sequence, and the displacement follows the continuous plant.

Ts = 5e-3
dplant = sampled_piezo_plant(p, dt=Ts)
tk = np.arange(int(0.5 / Ts)) * Ts
uk = 100.0 * (1.0 - np.abs(2.0 * ((4.0 * tk) % 1.0) - 1.0))  # 4 Hz triangle, 0 … 100 V
dresp = ct.input_output_response(dplant, tk, uk)

# the state h at sample k+1 is h right after the jump to u[k]
h_exact = bouc_wen_path(uk)
print("max |h[k+1] - exact path| =", np.max(np.abs(dresp.states[2][1:] - h_exact[:-1])))

# For comparison, a continuous plant with a fast amplifier lag (τ = 20 µs), integrated on a
# fine grid; the held voltage steps at t_k over one fine interval (python-control
# interpolates inputs linearly between time points).
nf = 50
tf = np.linspace(0.0, tk[-1], nf * (len(tk) - 1) + 1)
uf = uk[np.clip(np.ceil(tf / Ts - 1e-9).astype(int) - 1, 0, None)]
cresp = ct.input_output_response(piezo_plant(p, actuator_tau=2e-5), tf, uf,
                                 solve_ivp_kwargs={"max_step": 2e-5})
diff = np.max(np.abs(cresp.outputs[0][::nf] - dresp.outputs[0]))
print(f"max |y_continuous - y_sampled| at the samples = {diff:.1e} µm "
      f"(of a {np.ptp(dresp.outputs[0]):.2f} µm stroke; it shrinks with τ and the step width)")

fig, (ax_u, ax_yk) = plt.subplots(2, 1, sharex=True, figsize=(8, 5), layout="constrained")
ax_u.step(tk, uk, where="post", label="held voltage u")
ax_u.set(ylabel="u [V]")
ax_yk.plot(tf, cresp.outputs[0], color="0.6", lw=2, label="continuous plant, τ = 20 µs")
ax_yk.plot(tk, dresp.outputs[0], "C1.", ms=3, label="sampled_piezo_plant (exact ZOH)")
ax_yk.set(xlabel="time [s]", ylabel="y [µm]")
for ax in (ax_u, ax_yk):
    ax.grid(True, alpha=0.3)
    ax.legend(loc="lower center", fontsize="small")

# %%
# Both branches: Bode, step response, margins
# -------------------------------------------
# On a branch of the loop ``h`` follows ``u`` with slope
# ``k_h = αP - β·branch·h0 - γ|h0|``, so the small-signal plant from ``u`` to ``y`` is
# ``G(s) = K (P - k_h) / (M s² + B s + K)`` — :func:`~piezo_control.small_signal_tf`. The
# two branches share the resonance and differ in DC gain by ``2 β h0``. (``ct.linearize`` on
# :func:`~piezo_control.piezo_plant` at ``u' = 0`` silently picks one branch, because it uses
# one-sided differences; ``small_signal_tf`` makes the branch explicit.)

h0 = 0.05
G_up = small_signal_tf(p, h0=h0, branch=+1)
G_down = small_signal_tf(p, h0=h0, branch=-1)
print(G_up)
print(f"DC gains: loading {ct.dcgain(G_up):.5f} µm/V, unloading {ct.dcgain(G_down):.5f} µm/V")

axs = plot_branch_bode(p, h0=h0)

# %%
# Step responses of the branch models (a 1 V small-signal step). The overshoot follows from
# ζ ≈ 0.2: ``exp(-πζ/sqrt(1-ζ²))`` ≈ 53 %.

step_up = ct.step_response(G_up, T=np.linspace(0, 0.1, 1001))
step_down = ct.step_response(G_down, T=np.linspace(0, 0.1, 1001))
cplt = step_up.plot(label="loading", title="Small-signal step responses on both branches")
step_down.plot(ax=cplt.axes, label="unloading")
info = ct.step_info(G_up)
zeta = p.damping_ratio
print(f"overshoot {info['Overshoot']:.1f} % (closed form "
      f"{100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2)):.1f} %), "
      f"settling time {info['SettlingTime']:.3f} s")

# %%
# ``ct.stability_margins`` of the branch plants as loop transfer functions: ``|G| < 1`` at
# every frequency, so there is no gain crossover and both margins are infinite. The margins
# become informative for a loop with a controller — here a pure integrator
# ``C(s) = ki / s`` with ``ki = 1000`` V/(µm·s). The lightly damped resonance limits the gain
# margin, and the loading branch (larger DC gain) is the tighter one.

for name, G in (("loading", G_up), ("unloading", G_down)):
    gm, pm, sm, wpc, wgc, wms = ct.stability_margins(G)
    print(f"G, {name:9s}: gm = {gm}, pm = {pm}, stability margin = {sm:.3f}")
C = ct.tf([1000.0], [1.0, 0.0])
for name, G in (("loading", G_up), ("unloading", G_down)):
    gm, pm, sm, wpc, wgc, wms = ct.stability_margins(C * G)
    print(f"C·G, {name:9s}: gm = {gm:.2f} at {wpc:.1f} rad/s, "
          f"pm = {pm:.1f}° at {wgc:.1f} rad/s")

# %%
# Next steps: the controllers of the paper (sliding-mode control (8) and its event-triggered
# version (14) with the trigger (21)) are built on these plant blocks.
