"""
Identifying a Bouc-Wen model from measured data
===============================================

This tutorial fits the Bouc-Wen model (1)–(2) of the ETSMC paper to a *measured* piezo
actuator record by minimising the mean squared error (3), validates the identified model on
data it has not seen, and looks honestly at which parameters the record determines.

The data are third-party measurements (Chandra et al., *Appl. Phys. Lett.* 2023, MIT
licensed, see ``docs/data/smarthysteresis/README.md``): the commanded voltage and the
displacement of a piezo stack sampled at 5 kHz for 10 s. The voltage is 0 V until
t = 3.2572 s, jumps to about −87 V and then follows a 150 V, 1 Hz sine. The sensor has an
offset of about −1.6 µm.
"""

# %%
# Load the record
# ---------------
# :func:`piezo_control.io.data.read_smarthysteresis` reads the third-party format (no header;
# index, time, displacement, voltage) into a ``Record(t, u, y)``.
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from piezo_control.identification import identify
from piezo_control.io.data import Record, read_smarthysteresis

try:
    HERE = Path(__file__).resolve().parent
except NameError:  # run interactively from the examples directory
    HERE = Path.cwd()
DATA = HERE.parent / "docs" / "data" / "smarthysteresis" / "hysteresis_v_150_1hz.csv"

record = read_smarthysteresis(DATA)
print(f"{len(record)} samples, dt = {np.diff(record.t).mean() * 1e3:.3f} ms")

fig, (ax_u, ax_y) = plt.subplots(2, 1, sharex=True, figsize=(8, 4.5), layout="constrained")
ax_u.plot(record.t, record.u, lw=0.8)
ax_u.set_ylabel("u [V]")
ax_y.plot(record.t, record.y, lw=0.8)
ax_y.set_ylabel("y [µm]")
ax_y.set_xlabel("t [s]")
for ax in (ax_u, ax_y):
    ax.axvspan(3.5, 7.0, color="C2", alpha=0.15, label="training")
    ax.axvspan(7.0, 10.0, color="C1", alpha=0.15, label="validation")
ax_u.legend(loc="lower left")
ax_u.set_title("measured record")

# %%
# Training and validation windows
# -------------------------------
# We train on t ∈ [3.5, 7) s and validate on [7, 10] s. The stack has a history at 3.5 s
# (the voltage jump at 3.2572 s), so its hysteresis state is unknown there: the initial
# state ``h0`` is fitted together with the sensor ``offset`` (both are fitted by default).
# The model starts in static equilibrium with the first input sample,
# ``y(t0) = P u(t0) − h0 + offset``, ``y'(t0) = 0``, ``h(t0) = h0``.
#
# A 1 Hz excitation sampled at 5 kHz is heavily oversampled, so the global search runs on
# every 4th sample (1.25 kHz): the model is simulated exactly for whatever sampled input it
# is given, and the identified continuous-time parameters are then evaluated at the full
# rate.
data = record.window(3.5, None)  # training followed by validation, full rate
train = data.window(None, 7.0)
val = data.t >= 7.0
train4 = Record(train.t[::4], train.u[::4], train.y[::4])


def rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


# %%
# Baseline: a least-squares line
# ------------------------------
# The simplest model, ``y ≈ a u + b``, fitted on the training window.
line = np.polyfit(train.u, train.y, 1)
y_line = np.polyval(line, data.u)
line_train, line_val = rmse(y_line[~val], data.y[~val]), rmse(y_line[val], data.y[val])
print(f"line: slope {line[0]:.4f} µm/V; RMSE train {line_train:.3f} µm, "
      f"validation {line_val:.3f} µm")

# %%
# Global identification
# ---------------------
# :func:`~piezo_control.identification.identify` minimises (3) with aDE-Jaya (the default), three
# independent runs (``restarts=2``) and a local least-squares polish. ``K`` is held fixed
# (only ``M/K`` and ``B/K`` are identifiable from voltage to displacement), the other six
# parameters, ``offset`` and ``h0`` are fitted. The message lists the best value of each run:
# on this record runs can end in different basins (see below).
fit = identify(train4.t, train4.u, train4.y, seed=3)
print(fit.fit_report())
print(fit.message)

# %%
# Validation: continue the simulation
# -----------------------------------
# The identified model is simulated from 3.5 s through the validation window at the full
# sampling rate, so the validation samples are predicted from the voltage alone.
y_model = fit.simulate(data.t, data.u)
bw_train, bw_val = rmse(y_model[~val], data.y[~val]), rmse(y_model[val], data.y[val])
print(f"{'model':<12} {'train RMSE':>11} {'validation RMSE':>16}")
print(f"{'line':<12} {line_train:>9.3f} µm {line_val:>14.3f} µm")
print(f"{'Bouc-Wen':<12} {bw_train:>9.3f} µm {bw_val:>14.3f} µm")
print(f"validation RMSE: Bouc-Wen is {line_val / bw_val:.0f} times better than the line")

fig, (ax_t, ax_l) = plt.subplots(1, 2, figsize=(10, 4), layout="constrained")
ax_t.plot(data.t, data.y, lw=0.8, label="measured")
ax_t.plot(data.t, y_model, lw=0.8, label="Bouc-Wen")
ax_t.plot(data.t, data.y - y_model, lw=0.6, label="residual")
ax_t.axvline(7.0, color="k", lw=0.8, ls="--")
ax_t.set_xlabel("t [s]")
ax_t.set_ylabel("y [µm]")
ax_t.legend(loc="lower left")
ax_t.set_title("training | validation")
ax_l.plot(data.u[val], data.y[val], lw=0.8, label="measured")
ax_l.plot(data.u[val], y_model[val], lw=0.8, label="Bouc-Wen")
ax_l.plot(data.u[val], y_line[val], lw=0.8, label="line")
ax_l.set_xlabel("u [V]")
ax_l.set_ylabel("y [µm]")
ax_l.set_title("hysteresis loop, validation window")
ax_l.legend(loc="upper left")

# %%
# Which parameters does this record determine?
# --------------------------------------------
# The record has a single amplitude and a single frequency. The report's standard errors
# come from ``s² (JᵀJ)⁻¹`` at the optimum, inflated for the strongly autocorrelated residuals
# (model error, not white noise). Strong correlations mean that the data only fix
# combinations of parameters:
print("poorly determined:", ", ".join(fit.poorly_determined()) or "none")
for a, b, r in fit.strong_correlations(0.9):
    print(f"corr({a}, {b}) = {r:+.3f}")

fig, ax = plt.subplots(figsize=(5, 4.2), layout="constrained")
im = ax.imshow(fit.correl, vmin=-1, vmax=1, cmap="RdBu_r")
ax.set_xticks(range(len(fit.free)), fit.free, rotation=45)
ax.set_yticks(range(len(fit.free)), fit.free)
fig.colorbar(im, ax=ax, label="correlation")
ax.set_title("parameter correlations at the optimum")

# %%
# A flat valley: profiling ``P``
# ------------------------------
# To see what the correlations mean, hold ``P`` fixed at smaller values and refit all the
# other parameters locally (a profile of objective (3)). ``alpha`` and ``h0`` move a long
# way to compensate while the RMSE, on training *and* validation data, hardly changes: the
# single-amplitude record does not separate these models. Identifying ``P`` and ``alpha``
# reliably needs excitation at several amplitudes (minor loops), as in the default
# ``"mixed"`` excitation of :func:`~piezo_control.identification.synthetic_data`.
print(f"{'P':>8} {'alpha':>8} {'h0':>8} {'RMSE train':>11} {'RMSE val':>9}")
profile = []
for factor in (0.5, 0.7, 0.85, 1.0):
    p_fix = factor * fit.values["P"]
    start = {n: v for n, v in fit.values.items() if n not in ("K", "P")}
    start["h0"] *= factor
    prof = identify(train4.t, train4.u, train4.y, method="least_squares", initial=start,
                    fixed={"P": p_fix})
    y_prof = prof.simulate(data.t, data.u)
    profile.append((p_fix, rmse(y_prof[~val], data.y[~val]), rmse(y_prof[val], data.y[val])))
    print(f"{p_fix:8.4f} {prof.values['alpha']:8.4f} {prof.values['h0']:8.3f} "
          f"{profile[-1][1]:9.4f} µm {profile[-1][2]:7.4f} µm")

fig, ax = plt.subplots(figsize=(5, 3.5), layout="constrained")
prof_arr = np.array(profile)
ax.plot(prof_arr[:, 0], prof_arr[:, 1], "o-", label="training")
ax.plot(prof_arr[:, 0], prof_arr[:, 2], "s--", label="validation")
ax.axhline(line_val, color="k", lw=0.8, ls=":", label="line (validation)")
ax.set_yscale("log")
ax.set_xlabel("P held fixed [µm/V]")
ax.set_ylabel("RMSE [µm]")
ax.set_title("profile of objective (3) in P")
ax.legend()

# %%
# The defaults, on the whole record
# ---------------------------------
# Everything above can be left to :func:`~piezo_control.identification.identify`: given the
# whole record, it finds the rest before the jump at 3.2572 s and crops a quarter period
# after it (the stage's transient is not in the model), holds the last 30 % out for
# validation, decimates to what a 1 Hz excitation needs, and starts a local least-squares
# fit from an estimate read off the loop. ``preprocess["notes"]`` says what it did; the
# warnings name what the record cannot determine (here the single amplitude leaves a
# combination of ``P``, ``alpha``, ``beta`` and ``h0`` weakly identified).
auto = identify(record.t, record.u, record.y)
for note in auto.preprocess["notes"]:
    print("note:", note)
for warning in auto.warnings:
    print("warning:", warning)
print(f"RMSE train {auto.rmse:.3f} µm, validation {auto.validation['rmse']:.3f} µm; "
      f"degenerate: {auto.degenerate}")

# %%
# Summary
# -------
# * The Bouc-Wen model predicts the validation window far better than a straight line.
# * ``K`` is not identifiable from ``u -> y`` and is held fixed; ``M`` and ``B`` are only
#   meaningful relative to it.
# * On a single-amplitude record, ``P``, ``alpha`` and ``h0`` trade off against each other:
#   read the report's standard errors and correlations before trusting a single value, and
#   record several amplitudes when the parameters themselves matter.
plt.show()
