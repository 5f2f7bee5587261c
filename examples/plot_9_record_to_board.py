"""
From the measured record to the board: one design
=================================================

A stage engineer's path through the toolbox is one object, a
:class:`~piezo_control.Design`, handed from step to step as one file:

1. **identify** the stage from its measured record: the design's model, with the
   uncertainty of the fit;
2. state the **specification** and the loop as it will be built (amplifier, sensor,
   velocity observer, sampling);
3. **tune** the controller for every stage the fit cannot rule out; the tuner keeps a
   validation set apart and says how the design does on stages it was not tuned on;
4. **check** the tuned design: one run, judged by the one assessment of the spec, and a
   Monte Carlo study of fresh stages with its pass rate and 95 % interval;
5. **export** it to C for the controller board, with a harness that simulates the
   design's model.

The same path on the command line::

    piezo-control identify RECORD.csv --json fit.json
    piezo-control tune --design fit.json --spec settling_time=0.3,error=0.02,... --out tuned
    piezo-control simulate --design tuned/design.json --horizon 1
    piezo-control robustness --design tuned/design.json --n 200
    piezo-control export-c --design tuned/design.json --dir board --harness

Every command prints first what it runs (stage, model, controller, sensing, actuator,
sampling, spec), and any option overrides the file's value and says so.
"""

# %%
# 1. The model and its uncertainty
# --------------------------------
# The bundled record (±150 V at 1 Hz), identified with the defaults of
# :func:`~piezo_control.identification.identify`: it finds the rest, crops the voltage
# jump, decimates and holds out the end of the record for validation.
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from piezo_control import (
    ETSMC,
    Actuator,
    Design,
    Sensor,
    Spec,
    Step,
    export_c,
    monte_carlo,
    simulate,
    tune,
)
from piezo_control.identification import identify
from piezo_control.io.data import read_smarthysteresis
from piezo_control.studies.assessment import assess

try:
    HERE = Path(__file__).resolve().parent
except NameError:  # run interactively from the examples directory
    HERE = Path.cwd()
DATA = HERE.parent / "docs" / "data" / "smarthysteresis" / "hysteresis_v_150_1hz.csv"

record = read_smarthysteresis(DATA)
fit = identify(record.t, record.u, record.y)  # the defaults: rest, crop, decimation, validation
print(f"training RMSE {fit.rmse:.4f} µm, validation RMSE {fit.validation['rmse']:.4f} µm")

# %%
# 2. The loop as it will be built, and what it must do
# ----------------------------------------------------
# A 1 µm step must settle (2 % band) within 0.3 s and then stay within 0.02 µm, the
# command within 0–150 V (no update budget here: with this fit's uncertainty none can be
# met, as the tuning tutorial shows). The amplifier lags by 0.1 ms, the position sensor has
# 1 nm of noise and the velocity comes from the disturbance observer; the controller is
# checked at 10 kHz. The controller settings are where the tuner starts.
design = Design.from_identification(
    fit,
    controller=ETSMC(c1=30.0, Ks=1500.0, sigma=0.5, mu=300.0),
    actuator=Actuator(tau=1e-4, u_min=0.0, u_max=150.0),
    sensor=Sensor(noise_std=1e-3, velocity="observer", observer="disturbance"),
    trigger="periodic", dt=1e-4,
    spec=Spec(settling_time=0.3, error=0.02, u_min=0, u_max=150),
    name="bundled stage, 1 µm steps",
)
print(design.describe())

# %%
# The design is one file. Loading it gives back the very same design (floats are written
# exactly), so the next command runs what this one saved.
folder = Path(tempfile.mkdtemp())
path = design.save(folder / "fit.json")
assert Design.load(path) == design
print(f"{path.name}: {path.stat().st_size:,} bytes")

# %%
# 3. Tuning for every stage the fit cannot rule out
# -------------------------------------------------
# The training stages are draws from the fit's covariance; the validation stages are other
# draws, with other noise; the design is called feasible only if it meets the spec on every
# validation run. The search budget is kept small to keep this page fast; the tuning
# tutorial shows the search in full.
result = tune(design, references=Step(1.0), budget=48, n_stages=16, validation=32,
              rounds=1, seed=1)
print(result.message)
print("training worst case:",
      ", ".join(f"{k} {result.metrics[k]:.4g}" for k in ("settling_time_s", "error_um",
                                                         "updates_per_s")))
print("validation:", result.validation.describe())
print("feasible (training and validation):", result.feasible)
tuned = result.design
print(tuned.describe())

# %%
# 4. Checking the tuned design
# ----------------------------
# One run on the design's model, judged by the one assessment of the spec: it names every
# constraint it misses, with its value and its limit.
run = simulate(tuned, Step(1.0), tuned.spec.T)
verdict = assess(run, tuned.spec)
print(verdict.describe())

# %%
# On fresh stages drawn from the fit, with new noise: the pass rate with its 95 % Wilson
# interval, and the worst run of each constraint.
stages = tuned.sample(100, seed=7)
study = monte_carlo(tuned, stages, Step(1.0), seed=11)
rate = study.pass_rate()
print(rate.describe())
for name, (i, value) in rate.worst.items():
    print(f"  worst {name}: run {i}, {value:.4g}")

# %%
# The tuner did not claim more than it found: the design meets the spec on the model, but
# not on every stage the fit allows. ``result.feasible`` is True only if the spec is met on
# every training run *and* every validation run; the printed worst training case and this
# fresh study (its pass rate and worst runs above) show where it is not. The fit knows
# ``P`` only to tens of percent; a record at several amplitudes (a narrower uncertainty), a
# looser error limit or a larger search budget are the ways forward, and each is one change
# to the design.
fig, ax = plt.subplots(figsize=(6, 3.5), layout="constrained")
ax.semilogy(run.time, np.abs(run.output("e")) + 1e-9, lw=0.8)
ax.axhline(tuned.spec.error, color="k", ls="--", lw=0.8, label="error limit")
ax.axvline(tuned.spec.settling_time, color="grey", ls=":", lw=0.8, label="settling deadline")
ax.set_xlabel("t [s]")
ax.set_ylabel("|x̃1| [µm]")
ax.set_title(f"tuned design on the model: {verdict.outcome}")
ax.legend(loc="upper right")

# %%
# 5. On the board
# ---------------
# :func:`~piezo_control.export_c` writes the controller as plain C99 from the same design
# (its model, gains, voltage limits, the disturbance observer, the period), and a harness
# that simulates the design's model; the generated code is proved identical to the
# simulation in the C export tests.
board = folder / "board"
board.mkdir()
out = export_c(tuned, board, harness=True)
print("\n".join(p.name for p in out.paths))
