"""
Tuning a controller for your stage and your specification
=========================================================

The paper's ETSMC design was made for the nominal PZS001. On a stage that differs from the
model by a few percent it diverges or stalls, and it never meets a tight specification. This
tutorial designs a controller for the *identified* stage of the robustness tutorial instead,
with :func:`~piezo_control.tune`:

1. identify the stage from its measured record, with the uncertainty of the fit;
2. state the specification (:class:`~piezo_control.Spec`): settling time, error after
   settling, an update budget and the 0–150 V range of the amplifier; position sensing with
   1 nm of noise and the velocity *estimated* by a disturbance observer;
3. tune for the nominal model alone, and see why that is not enough;
4. tune for the stages the fit cannot rule out (draws from its covariance): the tuner says
   which constraint binds and shows the front that can be reached;
5. check the chosen designs and the paper's on 1,000 stages drawn afresh from the fit,
   with new noise.

Each search is one command: ``piezo-control tune --design FIT.json --spec
settling_time=0.3,error=0.02,updates_per_s=2000,u_min=0,u_max=150 --plants 32 --noise-std
1e-3 --velocity observer --observer disturbance --out DIR``; it writes the tuned design to
``DIR/design.json`` (``piezo-control simulate --design DIR/design.json`` runs it) and
says how the design did on fresh stages it was not tuned on.
"""

# %%
# The identified stage and its uncertainty
# ----------------------------------------
# As in the robustness tutorial: the measured record identified with the defaults of
# :func:`~piezo_control.identification.identify` (rest, crop, decimation, validation).
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from piezo_control import ETSMC, Actuator, Design, Spec, Step, tune
from piezo_control.identification import identify
from piezo_control.io.data import read_smarthysteresis
from piezo_control.sensing.sensor import Sensor
from piezo_control.studies.tuning import box_stages, evaluate

try:
    HERE = Path(__file__).resolve().parent
except NameError:  # run interactively from the examples directory
    HERE = Path.cwd()
DATA = HERE.parent / "docs" / "data" / "smarthysteresis" / "hysteresis_v_150_1hz.csv"

record = read_smarthysteresis(DATA)
fit = identify(record.t, record.u, record.y)  # the defaults: rest, crop, decimation, validation
model = fit.params
rel = {k: fit.stderr[k] / abs(getattr(model, k)) for k in ("M", "B", "P", "alpha")}
print("model:", ", ".join(f"{k}={v:.4g}" for k, v in model.as_dict().items()))
print("relative standard errors:", ", ".join(f"{k} {100 * v:.0f} %" for k, v in rel.items()))

# %%
# The specification and the sensor
# --------------------------------
# A 1 µm step must settle (2 % band) within 0.3 s and then stay within 0.02 µm, with at
# most 2,000 control updates per second, the command within 0–150 V. The position sensor
# has 1 nm of noise and the controller gets ``ẏ`` from a disturbance observer
# (:class:`~piezo_control.sensing.sensor.Sensor`, ``observer="disturbance"``: a Kalman observer
# that also estimates the force error a wrong model makes, so that its velocity estimate
# is unbiased on a stage that differs from the model). The amplifier's 0.1 ms lag is left
# out to keep this page fast (``tune(actuator=Actuator(tau=1e-4, ...))`` includes it; the
# tuner's benchmark does).
spec = Spec(settling_time=0.3, error=0.02, updates_per_s=2000, u_min=0, u_max=150)
actuator = Actuator(u_min=0, u_max=150)
sensor = Sensor(noise_std=1e-3, velocity="observer", observer="disturbance")
print(spec.describe(), f"(horizon {spec.T:g} s)")
# the loop to tune: the identified model with its uncertainty, the amplifier, the sensor,
# the spec; the controller is where the search starts (sigma = 0.5, L = 10 stay fixed)
design = Design.from_identification(fit, controller=ETSMC(sigma=0.5), actuator=actuator,
                                    sensor=sensor, spec=spec)
check_stages = fit.sample(1000, seed=2)   # kept aside: stages no search will see


def check(controller, label):
    """``controller`` on the 1,000 fresh stages with new noise: how often it meets the spec."""
    loop = Design(model=model, controller=controller, actuator=actuator, sensor=sensor,
                  spec=spec)
    out = evaluate(loop, stages=check_stages, references=Step(1.0), seed=99)
    runs = out["runs"]
    meets = np.mean([not r["failed"] and r["settling_time_s"] <= spec.settling_time and
                     r["error_um"] <= spec.error and r["updates_per_s"] <= spec.updates_per_s
                     for r in runs])
    tracks = np.mean([r["settling_time_s"] <= spec.settling_time and
                      r["error_um"] <= spec.error for r in runs])
    err = np.array([r["error_um"] for r in runs])
    ups = np.array([r["updates_per_s"] for r in runs])
    print(f"{label:>22}: meets the whole spec on {100 * meets:5.1f} % of 1,000 fresh stages, "
          f"settling and error on {100 * tracks:5.1f} %; error after 0.3 s: median "
          f"{np.median(err):.3g} µm, worst {err.max():.3g} µm; updates/s: median "
          f"{np.median(ups):.0f}, worst {ups.max():.0f}")
    return out


# %%
# A design for the nominal model
# ------------------------------
# :func:`~piezo_control.tune` runs aDE-Jaya (the optimiser of the identification) over
# ``c1``, ``Ks`` and ``mu`` of the ETSMC (log scales; ``σ = 0.5`` and ``L = 10`` fixed, the
# trigger threshold is ``σμ/(L‖c‖)``). Every candidate is simulated with the exact engine
# on every stage of the study; its *worst case* decides: a design that meets the
# specification everywhere beats every design that does not, and among those the fewest
# updates win. The search meets the spec tightened by a 10 % safety margin (the default),
# so that the design keeps some room on stages and noise it was not tuned on. Here the
# study has one stage: the model itself (the validation can then only rerun it with
# fresh noise).
tic = time.perf_counter()
nominal = tune(design, stages=[model], references=Step(1.0), budget=120, seed=0)
print(nominal, f"({time.perf_counter() - tic:.1f} s)")
print("nominal design:", {k: round(getattr(nominal.best, k), 4) for k in ("c1", "Ks", "mu")})

# %%
# It meets the specification with very few updates — on the model. On the stages the fit
# cannot rule out it is another matter:
check(ETSMC(), "paper's design")
check(nominal.best, "tuned for the nominal")

# %%
# A design for the identified uncertainty
# ---------------------------------------
# Now the study holds 32 draws from the fit's covariance (``n_stages=32``,
# :meth:`~piezo_control.Design.sample`; the correlations between ``P``, ``alpha`` and ``M``
# are kept). The tuner keeps 64 other draws apart, with other noise, and validates its
# choice on them: a design is *feasible* only if it meets the specification there too.
tic = time.perf_counter()
robust = tune(design, n_stages=32, references=Step(1.0), budget=120, seed=0)
print(f"{robust.n_designs} designs, {robust.n_runs} runs in "
      f"{time.perf_counter() - tic:.1f} s ({robust.runs_per_s:.0f} runs/s)")
print(robust)
print("validation:", robust.validation.describe())

# %%
# The report compares the least violating design with the paper's on the same runs, names
# the constraint that binds, gives the validation and lists the front:
print(robust.report())

# %%
# The front: worst-case settling time against the update rate, coloured by the error.
# Nothing meets the update budget: with this fit's uncertainty (``P`` known only to tens of
# percent: the relative standard errors printed above), every
# design that settles on all the stages updates almost at every sample.
fig = robust.plot()
plt.show()

# %%
# What can be reached
# -------------------
# The budget is the binding constraint, so drop it (``updates_per_s=inf``): the tuner now
# finds the design with the fewest updates that meets the settling time and the error on
# every tuning stage.
# If the validation fails, the tuner adds the worst failing stages to its training set and
# searches again from its best design (at most three more rounds), validating each time on
# fresh stages.
reachable = tune(design.replace(spec=Spec(settling_time=0.3, error=0.02, u_min=0,
                                          u_max=150)),
                 n_stages=32, references=Step(1.0), budget=120, seed=0)
print(reachable)
print("validation:", reachable.validation.describe(), f"({len(reachable.rounds)} round(s))")
print("robust design:", {k: round(getattr(reachable.best, k), 4) for k in ("c1", "Ks", "mu")})
check(reachable.best, "tuned for the fit")

# %%
# With a better model
# -------------------
# How much would a better identification buy? Suppose a richer record pinned ``P``,
# ``alpha``, ``M`` and ``B`` down to ±5 %: the 16 corners of that box
# (:func:`~piezo_control.studies.tuning.box_stages`) as the study, with the original specification.
better = tune(design, stages=box_stages(model, 0.05, names=("P", "alpha", "M", "B")),
              references=Step(1.0), budget=120, seed=0)
print(better)
print({k: round(v, 4) for k, v in better.metrics.items()
       if k in ("settling_time_s", "error_um", "updates_per_s")})

# %%
# What the numbers say
# --------------------
# (The script prints the figures each time it runs; read them, not this text, for the
# numbers.) The paper's design does not settle on this stage: its switching gain is far
# below the model error it must dominate. The design tuned for the nominal model is the
# most frugal and the most fragile: it meets the specification on the model and fails on
# most of the stages the fit allows. The design tuned for the fit's uncertainty settles and
# tracks on most of the fresh stages (not all: 32 tuning stages do not cover the tails of
# the fit's law; the tuner's own validation on 64 fresh draws says so before any hidden
# check does: tune on more, or with a larger margin), at a price the tuner states plainly:
# close to 10,000 updates per second, five times the budget.
#
# The cure is not in the controller but in the model: this record determines ``P``,
# ``alpha`` and ``h0`` poorly (they are nearly collinear). With the model known to ±5 %,
# the same specification comes within a few percent of the budget (the last search above
# says whether it meets the tightened one). A box is not always enough either: on the
# PZS001 with a ±10 % box, the amplifier's lag, 1 nm of noise and a Kalman observer, the
# benchmark ``benchmarks/bench_tune_generalisation.py`` finds no design that meets settling
# ≤ 0.3 s, 0.01 µm and ≤ 2,000 updates/s on the box's corners, and the tuner says so.
