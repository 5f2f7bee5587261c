"""
Checking an ETSMC design
========================

The paper's Theorems 2 and 3 rest on conditions that a user has to verify for *their*
numbers: ``Ks > μ`` (16), a Lipschitz constant ``L`` of ``f`` in (6), the band
``|s| < μ/L`` (20), the inter-event bound (22) and the reaching condition (19).
:func:`~piezo_control.analysis.theorems.check_etsmc` evaluates every one of them and compares the
predictions with an exact event-driven simulation. This tutorial runs it on the paper's
settings, explains what fails and why, and checks a design for which the conditions hold.
"""

# %%
# The paper's design
# ------------------
# ``c = [0.5, 1]``, ``Ks = 8``, ``σ = 0.1``, ``μ = 0.1``, ``L = 10`` on the PZS001 of
# Table 1, tracking a 1 µm step. The report prints as a table.

import matplotlib.pyplot as plt
import numpy as np

from piezo_control.analysis.theorems import (
    check_etsmc,
    hold_drift,
    inter_event_lower_bound,
    lipschitz_constant,
    sliding_settling_time,
    ultimate_band,
)
from piezo_control.engine.simulation import simulate
from piezo_control.model.params import ETSMC, PZS001
from piezo_control.model.reference import Sine, Step

paper = ETSMC()
report = check_etsmc(PZS001, paper, Step(1.0), T=1.0)
print(report)

# %%
# The Lipschitz constant
# ----------------------
# ``f(x̃) = A x̃`` with ``A = [[0, 1], [-K/M, -B/M]]`` is linear, so its Lipschitz constant
# is the spectral norm of ``A`` — about 1e4, not 10. With ``L = 10`` the inequality (18)
# and the differential inequality (25) are not valid, so the theorems do not formally
# apply to the paper's numbers (the simulation may still behave well).

print(f"Lipschitz constant of f: {lipschitz_constant(PZS001):.1f}  (paper: L = {paper.L:g})")

# %%
# The band and the inter-event times
# ----------------------------------
# The band (20) is ``μ/L = 0.01``; in sliding it implies ``|x̃1| <= μ/(L c1)``. The bound
# (22) depends on ``‖x̃(t_i)‖``, so the check evaluates it at every event. The figure shows
# the observed inter-event times against (22) at their own ``‖x̃(t_i)‖``.

r = report.response
xn = np.hypot(*r.e_events[:, :-1])
lb = inter_event_lower_bound(PZS001, paper, xn)
band = ultimate_band(paper)
fig, axs = plt.subplots(2, 1, figsize=(7, 6), layout="constrained")
axs[0].plot(r.time, r.output("s"), lw=0.6)
axs[0].axhspan(-band.s, band.s, color="tab:green", alpha=0.2, label="band μ/L (20)")
axs[0].set_ylim(-0.05, 0.05)
axs[0].set_ylabel("s")
axs[0].legend(loc="lower right")
axs[1].semilogy(r.t_events[:-1], r.inter_event_times, ".", ms=1, label="observed $T_i$")
axs[1].semilogy(r.t_events[:-1], lb, "-", lw=0.8, label="bound (22)")
axs[1].set_xlabel("time [s]")
axs[1].set_ylabel("inter-event time [s]")
axs[1].legend(loc="upper right", markerscale=8)

# %%
# The sliding condition under the hold
# ------------------------------------
# The toolbox holds the *whole* voltage (14) between events. Substituting it in (17) gives
# ``ṡ = -Ks sign(s(t_i)) + d(t)``, where the drift ``d`` collects what the held law no longer
# cancels: the state change ``cᵀA (x̃ - x̃(t_i))``, the jump of ``h`` caused by the voltage
# jump (the law uses ``h(t_i⁻)``), and the motion of the reference. Only drift *away* from
# the surface, ``d·sign(s(t_i)) > Ks``, can break sliding; drift towards it is harmless.
# The a-priori bound is loose: its hysteresis part, ``2α Ks``, is the worst case of an
# isolated switch of ``s`` near ``h ≈ 0``. In alternating chattering ``h(t_i⁻)`` already
# holds the previous jump, and in the exact runs ``ṡ`` has the right sign right after every
# event; the few violating holds fail late, in long holds, where the jump offset and the
# drift of the state and the reference add up. The bound and what the run shows:

d = hold_drift(PZS001, paper, Step(1.0), 1.0)
sl = report["sliding"].values
print(f"drift bound D = {d.total:.3g} (state {d.state:.3g}, hysteresis {d.hysteresis:.3g}) "
      f"vs Ks = {paper.Ks:g}; observed away from the surface {sl['observed_max_away']:.3g}, "
      f"in {100 * sl['fraction_of_holds_violating']:.2g} % of the holds")

# %%
# A sinusoid, started on the reference
# ------------------------------------
# When the loop starts with zero error (``ẏ(0) = ẋd(0)``), ``‖x̃(t_i)‖`` stays small and
# (22) is at its largest; the reference then moves during each hold and some inter-event
# times fall below (22). The check reports it.

rep_sine = check_etsmc(PZS001, paper, Sine(1.0, 1.0), T=0.3, initial_state={"ydot": 1.0})
print(rep_sine["inter_event"].detail)

# %%
# A design that satisfies the conditions
# --------------------------------------
# A trigger threshold four times smaller (``L = 40``) and an actuator with less hysteresis
# (``α = 0.2``) make the drift bound smaller than ``Ks``: every hold then moves ``s``
# towards zero. (``L`` is still far below the Lipschitz constant, and the check says so.)

plant = PZS001.replace(alpha=0.2)
good = ETSMC(L=40.0)
print(check_etsmc(plant, good, Step(1.0), T=0.3))

# %%
# Settling in the sliding phase
# -----------------------------
# On the surface ``x̃1' = -c1 x̃1``: a 2 % band takes ``ln(50)/c1`` seconds — 7.8 s for
# ``c1 = 0.5``, which is what dominates the paper's settling times. A steeper surface
# settles faster at the price of a larger ``|s(0)|``.

for c1 in (0.5, 2.0, 5.0):
    ts = sliding_settling_time(ETSMC(c1=c1), 1.0, 0.02)
    r = simulate(Step(1.0), 1.2 * ts + 0.5, controller=ETSMC(c1=c1))
    e = np.abs(r.output("e"))
    observed = r.time[np.flatnonzero(e > 0.02)[-1] + 1]
    print(f"c1 = {c1:>3}: predicted {ts:.2f} s (+ reaching), simulated {observed:.2f} s")
