"""
Robustness over the identified uncertainty
==========================================

An identified model is not one stage but a cloud of plausible stages: the covariance of the
fit says how far each parameter may be off, and which errors go together. This tutorial

1. identifies the Bouc-Wen model of the *measured* record of the identification tutorial
   (from 3.5 s, with a validation window held out of the fit), and writes it as a
   stage-model file;
2. draws stages from the fit's covariance (:meth:`IdentificationResult.sample`);
3. runs the paper's ETSMC design, the "robust" preset of the command line and a design
   whose switching gain is sized for this stage's model error on every stage with a
   0–150 V amplifier (:func:`~piezo_control.monte_carlo`), and compares failure rates and
   the worst stages.

The same study is one command: ``piezo-control robustness --model-json FIT.json --n 1000
--design paper --design robust --u-min 0 --u-max 150``.
"""

# %%
# Identify the measured stage, with a validation window
# -----------------------------------------------------
# The record (Chandra et al. 2023, see the identification tutorial) starts at rest at 0 V
# and has a voltage jump at 3.26 s. :func:`~piezo_control.identification.identify` with its
# defaults finds where the stage is at rest, crops the jump it cannot model, decimates the
# 5 kHz record to what the 1 Hz excitation needs, starts its local search from the loop's
# geometry and holds out the last part of the record to check the model on data it has
# not seen; what it did is in ``fit.notes``, what to distrust in ``fit.warnings``.
import tempfile
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from piezo_control import ETSMC, Actuator, Step, monte_carlo
from piezo_control.identification import IdentificationResult, identify
from piezo_control.io.data import read_smarthysteresis

try:
    HERE = Path(__file__).resolve().parent
except NameError:  # run interactively from the examples directory
    HERE = Path.cwd()
DATA = HERE.parent / "docs" / "data" / "smarthysteresis" / "hysteresis_v_150_1hz.csv"

record = read_smarthysteresis(DATA)
fit = identify(record.t, record.u, record.y)  # the defaults: rest, crop, decimation, validation
print(f"status: {fit.status}; RMSE train {fit.rmse:.4f} µm, "
      f"validation {fit.validation['rmse']:.4f} µm ({fit.validation['samples']} samples)")
print("poorly determined:", ", ".join(fit.poorly_determined()) or "none")
for a, b, r in fit.strong_correlations(0.99):
    print(f"corr({a}, {b}) = {r:+.4f}")

# %%
# The stage-model file
# --------------------
# :meth:`~piezo_control.identification.IdentificationResult.to_json` writes the versioned
# stage-model format of :mod:`piezo_control.io.stagefile`: parameters, which were fitted,
# bounds, covariance (in the order of ``free``), the validation RMSE and the data's
# provenance. Every ``--params-json`` / ``--model-json`` of the command line reads it, and
# the numbers read back are the very same floats.
folder = Path(tempfile.mkdtemp())
fit.to_json(folder / "fit.json")
back = IdentificationResult.from_json(folder / "fit.json")
assert back.params == fit.params and np.array_equal(back.covar, fit.covar)
print((folder / "fit.json").read_text().splitlines()[1:4])

# %%
# Stages from the fit
# -------------------
# The fit's parameters are strongly correlated (``P``, ``alpha`` and ``h0`` move together
# along a ridge of objective (3)), so independent perturbations would be the wrong
# question. :meth:`sample` draws from the multivariate normal law of the fit, keeps the
# fixed ``K`` fixed, and rejects draws outside the search bounds or that are not valid
# parameters. We draw 200 stages: with a 3 s horizon at a 10 kHz trigger, each design
# costs 6 million lane-steps of the batch engine, and the page must build in about a
# minute (``piezo-control robustness --n 1000`` runs the larger study).
N = 200
stages = fit.sample(N, seed=2024)
P = np.array([s.P for s in stages])
alpha = np.array([s.alpha for s in stages])
print(f"{len(stages)} stages, {stages.rejected} draws rejected; "
      f"P in [{P.min():.3f}, {P.max():.3f}] µm/V, alpha in [{alpha.min():.3f}, "
      f"{alpha.max():.3f}]; corr(P, alpha) = {np.corrcoef(P, alpha)[0, 1]:+.3f}")

# %%
# Three designs, every stage
# --------------------------
# The controller is built on the fitted model; each run's stage is a draw. The amplifier
# limits the command to 0–150 V, the reference is a 1 µm step, the horizon 3 s and the
# steady-state error is ``max |x̃1|`` over the last 0.5 s.
#
# * ``paper``: the paper's settings for the PZS001;
# * ``robust``: the command line's preset (larger ``c1`` and ``Ks``, wider trigger band);
# * ``sized``: the switching gain sized for this stage. The model error enters the
#   acceleration through ``(K/M) ΔP u``: with ``K/M ≈ 3.6e4 s⁻²`` (the fitted ``M`` is
#   small), a 25 % error on ``P ≈ 0.3 µm/V`` and ``u ≈ 50 V`` it is about ``1e5 µm/s²``,
#   four orders of magnitude above the paper's ``Ks = 8``. So ``Ks = 1e5`` (and
#   ``c1 = 100`` for a fast surface).
DESIGNS = {
    "paper": ETSMC(),  # c1=0.5, Ks=8, sigma=0.1, mu=0.1, L=10
    "robust": ETSMC(c1=40.0, Ks=120.0, sigma=0.5, mu=10.0, L=5.0),
    "sized": ETSMC(c1=100.0, Ks=1e5, sigma=0.5, mu=10.0, L=5.0),
}
T = 3.0
amp = Actuator(u_min=0.0, u_max=150.0)
results = {}
for name, design in DESIGNS.items():
    tic = time.perf_counter()
    results[name] = monte_carlo(stages, Step(1.0), T, model=fit.params, controller=design,
                                dt=1e-4, actuator=amp, seed=1, window=0.5)
    print(f"{name}: {time.perf_counter() - tic:.1f} s")

# %%
# Failure rates and the worst stages
# ----------------------------------
# A run *fails* when it diverges or the solver stops (``success=False``); a run that does
# not enter the 2 % band for good has an infinite settling time. The worst stage is the
# successful run with the largest steady-state error. ``within 0.05`` counts the runs
# whose steady-state error is below 0.05 µm (5 % of the step).
print(f"{'design':<8} {'failed':>7} {'settled':>8} {'within 0.05':>12} {'settling q50':>13} "
      f"{'ss-error q50':>13} {'q95':>8} {'max':>8} {'updates/s q50':>14}")
for name, mc in results.items():
    m = mc.metrics
    settled = np.isfinite(m["settling_time_s"]) & m["success"]
    s = mc.summary()["metrics"]
    st, sse = s["settling_time_s"], s["steady_state_error"]
    close = np.mean(m["success"] & (m["steady_state_error"] < 0.05))
    print(f"{name:<8} {100 * np.mean(~m['success']):6.1f}% {100 * settled.mean():7.1f}% "
          f"{100 * close:11.1f}% {st['q50']:12.3g}s {sse['q50']:12.3g}  {sse['q95']:8.3g} "
          f"{sse['max']:8.3g} {s['updates_per_s']['q50']:14.4g}")
for name, mc in results.items():
    w = mc.worst()
    st = stages[w]
    print(f"worst stage of {name}: run {w}, steady-state error "
          f"{mc.metrics['steady_state_error'][w]:.3g} µm; P={st.P:.4f}, alpha={st.alpha:.4f}, "
          f"beta={st.beta:.3g}, gamma={st.gamma:.3g}")

# %%
# The envelope of the tracking error over the stages, with the worst runs, and the spread
# of the metrics (:meth:`MonteCarloResult.plot`):
for name, mc in results.items():
    fig = mc.plot(worst=3)
    fig.suptitle(f"design {name}: {N} stages drawn from the fit", fontsize="medium")
plt.show()

# %%
# What the numbers say
# --------------------
# Read the table honestly (the script prints it every time it runs). On the stages drawn
# from this fit, the paper's design and the ``robust`` preset fail in practice, although no
# run diverges numerically: on a stage more sensitive than the model (larger ``P``) the
# command runs into the 150 V limit and stays there (the stage parks at about 20 µm), and on
# a less sensitive one the loop stalls far from the reference. Their switching gains are
# tiny against this stage's model error. The ``sized`` design tracks the step on most
# stages (its steady-state error is a few hundredths of a µm), at a price: it updates the
# command at nearly every sample, so the event trigger saves little. A design for this stage
# therefore needs a better model (a richer record: the fit's ``P``, ``alpha`` and ``h0`` are
# nearly collinear), or a trigger and gain co-designed for the model error.
