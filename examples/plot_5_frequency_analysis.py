"""
Frequency-domain analysis of a hysteretic actuator
==================================================

Hysteresis makes the PZS001 nonlinear, but three linear views still say a lot:

* on a loading or unloading *branch* the small-signal plant is linear (:ref:`exact-branches`):
  Bode diagrams, step responses and ``ct.stability_margins``, also for a linear baseline
  loop (PID with an inverse of the hysteresis);
* the *describing function* of the actuator nonlinearity ``Φ(u) = P u - h(u)``, a gain
  and a phase lag that depend on the amplitude only (the element is rate-independent);
* the *harmonic balance* of the sliding-mode loop, which predicts the chattering caused
  by the amplifier and a switching delay.
"""

# %%
# Branch plants and their margins
# -------------------------------
# ``G±(s) = K (P - k_h±)/(M s² + B s + K)`` with ``k_h± = αP ∓ β h0 - γ|h0|``: the branch
# changes the gain, not the poles (``ωn ≈ 100 rad/s``, ``ζ ≈ 0.2``).

import control as ct
import matplotlib.pyplot as plt
import numpy as np

from piezo_control.analysis.describing import (
    BoucWenNonlinearity,
    chattering_prediction,
    simulate_chattering,
    smc_switching_tf,
)
from piezo_control.analysis.theorems import (
    baseline_open_loops,
    bode,
    branch_margins,
    branch_plants,
    step,
)
from piezo_control.model.params import ETSMC, PZS001

plants = branch_plants(PZS001, h0=0.05)
bode(plants)
for name, m in branch_margins(PZS001, h0=0.05).items():
    print(f"{name:>9}: DC gain {m['dc_gain']:.5f} µm/V, k_h = {m['k_h']:.5f}")

# %%
# A linear baseline loop
# ----------------------
# With an exact inverse of the hysteresis
# (:func:`~piezo_control.controllers.baselines.invert_hysteresis`) the plant seen by a PID on the
# force term is ``K/(M s² + B s + K)``. Gains placing three poles at -100 rad/s give these margins;
# the same PID without the inverse sees a branch plant instead.

loops = baseline_open_loops(PZS001, h0=0.05)
for name, L in loops.items():
    gm, pm, sm, wpc, wgc, wms = ct.stability_margins(L)
    print(f"{name:>16}: phase margin {pm:5.1f}° at {wgc:6.1f} rad/s, gain margin {gm:.3g}")
closed = {name: ct.feedback(L, 1) for name, L in loops.items()}
fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
for name, r in step(closed, T=np.linspace(0, 0.15, 600)).items():
    ax.plot(r.time, r.outputs, label=name)
ax.set_xlabel("time [s]")
ax.set_ylabel("y (unit step)")
ax.legend()

# %%
# The describing function of the actuator
# ---------------------------------------
# :class:`~piezo_control.analysis.describing.BoucWenNonlinearity` computes the steady loop exactly
# and projects it onto ``sin`` and ``cos`` (python-control's convention
# ``N(A) = (b1 + j a1)/A``). For small amplitudes ``N → P(1 - α)``, for large ones
# ``N → P`` (``h`` saturates); the negative phase is the lag of the hysteresis loop. The
# generic ``ct.describing_function`` gives the same values once the element is on its
# steady loop.

F = BoucWenNonlinearity(PZS001)
amps = np.logspace(-1, 3, 60)
N = ct.describing_function(F, amps)
fig, axs = plt.subplots(2, 1, figsize=(7, 5), sharex=True, layout="constrained")
axs[0].semilogx(amps, np.abs(N) / PZS001.P)
axs[0].axhline(1 - PZS001.alpha, color="0.5", ls="--", lw=0.8, label="P(1-α)")
axs[0].set_ylabel("|N| / P")
axs[0].legend()
axs[1].semilogx(amps, np.degrees(np.angle(N)))
axs[1].set_ylabel("phase of N [deg]")
axs[1].set_xlabel("amplitude A [V]")
own = F.describing_function(25.0, num_points=100)
generic = complex(ct.describing_function(F, [25.0], num_points=100, try_method=False)[0])
print(f"N(25 V): own {own:.6f}, python-control generic {generic:.6f}")

# %%
# Chattering of the continuous SMC
# --------------------------------
# With ``w = Ks sign(s)`` the rest of the loop — law (8), amplifier lag ``τ``, stage — is
# linear around the surface: :func:`~piezo_control.analysis.describing.smc_switching_tf`. With the
# lag alone it behaves like ``1/(s(τ's + 1))``: relative degree 2, phase never reaching
# -180°, so harmonic balance predicts **no** limit cycle (the ideal loop switches ever
# faster). A delay ``τd`` of the switching term (a digital comparator, half a sampling
# period) adds ``-ω τd`` of phase and a limit cycle appears; its amplitude and frequency
# are compared with an exact switching simulation.

H = smc_switching_tf(PZS001, ETSMC(), actuator_tau=1e-4)
print("without delay:", chattering_prediction(actuator_tau=1e-4).exists)
rows = []
for delay in (2e-5, 5e-5, 1e-4):
    pr = chattering_prediction(PZS001, ETSMC(), actuator_tau=1e-4, delay=delay)
    sim = simulate_chattering(PZS001, ETSMC(), actuator_tau=1e-4, delay=delay, T=0.012)
    rows.append((delay, pr, sim))
    print(f"delay {delay * 1e6:5.0f} µs: DF {pr.amplitude:.3e} at {pr.omega:7.0f} rad/s | "
          f"simulated {sim.amplitude:.3e} (1st harmonic {sim.first_harmonic:.3e}) at "
          f"{sim.omega:7.0f} rad/s -> amplitude error "
          f"{100 * (pr.amplitude / sim.first_harmonic - 1):+.0f} %, frequency error "
          f"{100 * (pr.omega / sim.omega - 1):+.0f} %")

fig, ax = plt.subplots(figsize=(7, 3.5), layout="constrained")
delay, pr, sim = rows[1]
sel = sim.t > 0.006
ax.plot(sim.t[sel] * 1e3, sim.s[sel], lw=0.8, label="simulated s")
ax.axhline(pr.amplitude, color="tab:red", ls="--", lw=0.8, label="DF amplitude")
ax.axhline(-pr.amplitude, color="tab:red", ls="--", lw=0.8)
ax.set_xlabel("time [ms]")
ax.set_ylabel("s")
ax.legend(loc="upper right")
