"""
Event-triggered sliding-mode control of the PZS001
==================================================

This tutorial builds the paper's event-triggered sliding-mode controller (ETSMC) as
python-control blocks, wires it to the exact sampled plant with ``ct.interconnect``,
simulates it with python-control and with the toolbox's exact event-driven engine, and
compares the two.

The controller is the sliding-mode law (8),

.. math::

   u = -\\frac{1}{g_1}\\Big(c^T f(\\tilde x) + K_s\\,\\mathrm{sign}(s) - \\tfrac{K}{M} h
       - \\ddot x_d - \\tfrac{K}{M} x_d - \\tfrac{B}{M} \\dot x_d\\Big),
   \\qquad s = c_1 \\tilde x_1 + \\tilde x_2 ,

evaluated only at event instants :math:`t_i` and held in between (14). An event fires when
the event error reaches the level of rule (21):
:math:`L\\,\\|c\\|\\,\\|\\tilde x(t_i) - \\tilde x(t)\\| \\ge \\sigma\\mu`.
"""

# %%
# The blocks
# ----------
# The paper's settings are the defaults of :class:`~piezo_control.ETSMC`. The controller
# block samples at ``dt``; its internal states hold the voltage, :math:`\tilde x(t_i)` and a
# Bouc-Wen model driven by its own output, which gives the ``h`` of (14) exactly under the
# zero-order hold.
import control as ct
import matplotlib.pyplot as plt
import numpy as np

from piezo_control import (
    ETSMC,
    PZS001,
    Sine,
    Step,
    etsmc_controller,
    sampled_piezo_plant,
    simulate,
)

design = ETSMC()
print(design)
print(f"trigger level sigma*mu/(L*|c|) = {design.trigger_threshold:.3g}")

dt = 1e-4
plant = sampled_piezo_plant(PZS001, dt=dt, name="plant")
ctrl = etsmc_controller(PZS001, design, dt=dt, name="etsmc")
loop = ct.interconnect([plant, ctrl], inputs=["xd", "xd_dot", "xd_ddot"],
                       outputs=["y", "u", "s", "event"], check_unused=False)
print(loop)

# %%
# Simulating with python-control
# -------------------------------
# References carry analytic derivatives (Assumption 1); ``as_inputs`` gives the three input
# rows the controller needs. Here: :math:`x_d = \sin t` µm for half a second.
ref = Sine(amplitude=1.0, omega=1.0)
T = 0.5
t = np.arange(int(round(T / dt)) + 1) * dt
pc = ct.input_output_response(loop, t, ref.as_inputs(t))
print(f"python-control: {int(pc.outputs[3].sum())} events in {T} s")

# %%
# The same loop with the exact engine
# -----------------------------------
# :func:`~piezo_control.simulate` with ``trigger="periodic"`` checks the trigger at the same
# sample instants and applies the same law and the same exact plant step — the results are
# identical, computed some 50–100 times faster (see ``benchmarks/bench_engine.py``).
fast = simulate(ref, T, trigger="periodic", dt=dt)
print(f"engine: {fast.n_events} events; max |y difference| = "
      f"{np.max(np.abs(fast.output('y') - pc.outputs[0])):.1e} µm, max |u difference| = "
      f"{np.max(np.abs(fast.output('u') - pc.outputs[1])):.1e} V")

# %%
# Exact event instants
# --------------------
# With ``trigger="continuous"`` the engine finds the event instants of (21) exactly: between
# events the plant is linear with a constant input and its flow is closed form, so the first
# crossing is located analytically, with a guarantee that no crossing is missed.
exact = simulate(ref, T)
print(exact)
print(f"inter-event times: {exact.inter_event_times.min() * 1e3:.3f} ms to "
      f"{exact.inter_event_times.max() * 1e3:.3f} ms")

fig, axs = plt.subplots(3, 1, figsize=(7, 7), sharex=True, layout="constrained")
axs[0].plot(t, ref(t), "k--", label="$x_d$")
axs[0].plot(exact.time, exact.output("y"), label="y, exact trigger")
axs[0].plot(t, pc.outputs[0], ":", label="y, periodic (python-control)")
axs[0].set_ylabel("µm")
axs[0].legend()
axs[1].plot(exact.time, exact.output("s"), label="exact trigger")
axs[1].plot(t, pc.outputs[2], ":", label="periodic")
axs[1].axhspan(-design.mu / design.L, design.mu / design.L, color="tab:green", alpha=0.15,
               label=r"band $\mu/L$ (20)")
axs[1].set_ylabel("s")
axs[1].set_ylim(-0.05, 0.02)
axs[1].legend()
axs[2].step(exact.t_events, exact.u_events, where="post", label="exact trigger")
axs[2].step(t, pc.outputs[1], ":", where="post", label="periodic")
axs[2].set_ylabel("u [V]")
axs[2].set_xlabel("time [s]")
axs[2].legend()

# %%
# A result is a python-control response
# -------------------------------------
# :class:`~piezo_control.EventResponse` is a ``ct.TimeResponseData``, so its ``plot()`` and
# ``to_pandas()`` work, with event data (``t_events``, ``u_events``, ``success``,
# ``message``) on top.
step = simulate(Step(1.0), 2.0)
step.plot()
df = step.to_pandas()
print(df[["time", "y", "e", "u", "s"]].iloc[::400])

# %%
# When a run cannot go on
# -----------------------
# A run that cannot continue stops with ``success=False`` and says why, instead of
# returning a wrong trajectory. Here, a limit on the number of events:
short = simulate(Step(1.0), 2.0, max_events=100)
print(short.success, short.status, short.message)

# %%
# A design of your own
# --------------------
# Parameters are validated on construction; a design that violates ``Ks > mu`` (16) is
# allowed but warned about (see the tutorial *Checking an ETSMC design* for all the
# conditions). A stiffer sliding surface settles faster at the price of more events:
for c1 in (0.5, 2.0, 5.0):
    r = simulate(Step(1.0), 3.0, controller=ETSMC(c1=c1))
    e = np.abs(r.output("e"))
    print(f"c1 = {c1}: |x̃1(3 s)| = {e[-1]:.2e} µm, {r.n_events} events")
