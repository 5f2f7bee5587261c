"""
Tuning a controller for your stage and your specification
=========================================================

The paper's ETSMC design was made for the nominal PZS001. On a stage that differs from the
model by a few percent it diverges or stalls, and it never meets a tight specification. This
tutorial designs a controller for the *identified* stage of the robustness tutorial instead:

1. identify the stage from its measured record, with the uncertainty of the fit;
2. state the specification (:class:`~piezo_control.Spec`): settling time, error after
   settling, an update budget and the 0–150 V range of the amplifier;
3. let :func:`~piezo_control.tune` search the ETSMC settings that meet it on every stage
   the fit cannot rule out, with the amplifier's lag, 1 nm of position noise and the
   velocity *estimated* by a disturbance observer, using as few control updates as
   possible;
4. look at the reachable trade-off (the Pareto front), the chosen design against the
   paper's, and check both on 1,000 stages drawn afresh from the fit, with new noise.

The same search is one command: ``piezo-control tune --model-json FIT.json --spec
settling_time=0.3,error=0.02,updates_per_s=2000,u_min=0,u_max=150 --tau 1e-4 --noise-std
1e-3 --velocity observer --observer disturbance``.
"""

# %%
# The identified stage and its uncertainty
# ----------------------------------------
# As in the robustness tutorial: the measured record from 3.5 s, a validation window held
# out, every 8th sample, the local fit started from the rounded global optimum.
import math
import time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from piezo_control import ETSMC, Actuator, Spec, Step, monte_carlo, tune
from piezo_control.data import Record, read_smarthysteresis
from piezo_control.identify import identify
from piezo_control.sensing import Sensor
from piezo_control.tune import evaluate

try:
    HERE = Path(__file__).resolve().parent
except NameError:  # run interactively from the examples directory
    HERE = Path.cwd()
DATA = HERE.parent / "docs" / "data" / "smarthysteresis" / "hysteresis_v_150_1hz.csv"

record = read_smarthysteresis(DATA).window(3.5, None)
data = Record(record.t[::8], record.u[::8], record.y[::8])
start = {"M": 0.0016, "B": 0.52, "P": 0.30, "alpha": 0.57, "beta": 0.00091,
         "gamma": 3.3e-5, "offset": -0.091, "h0": 20.0}
fit = identify(data.t, data.u, data.y, method="least_squares", initial=start,
               validate=(8.5, math.inf))
model = fit.params
rel = {k: fit.stderr[k] / abs(getattr(model, k)) for k in ("M", "B", "P", "alpha")}
print("model:", ", ".join(f"{k}={v:.4g}" for k, v in model.as_dict().items()))
print("relative standard errors:", ", ".join(f"{k} {100 * v:.0f} %" for k, v in rel.items()))

# %%
# The specification and the real stage
# ------------------------------------
# A 1 µm step must settle (2 % band) within 0.3 s and then stay within 0.02 µm, with at
# most 2,000 control updates per second, the command within 0–150 V. The amplifier lags
# with τ = 0.1 ms, the position sensor has 1 nm of noise and the controller gets ``ẏ``
# from a disturbance observer (:class:`~piezo_control.sensing.Sensor`, ``observer=
# "disturbance"``: a Kalman observer that also estimates the force error a wrong model
# makes, so its velocity estimate is unbiased on a stage that differs from the model).
spec = Spec(settling_time=0.3, error=0.02, updates_per_s=2000, u_min=0, u_max=150)
actuator = Actuator(tau=1e-4, u_min=0, u_max=150)
sensor = Sensor(noise_std=1e-3, velocity="observer", observer="disturbance")
print(spec.describe(), f"(horizon {spec.T:g} s)")

# %%
# The stages to design for
# ------------------------
# The design must work on the stages the fit cannot rule out: draws from its covariance
# (:meth:`~piezo_control.identify.IdentificationResult.sample`; the correlations between
# ``P``, ``alpha`` and ``M`` are kept). We tune on 32 draws and keep 1,000 other draws to
# check the result on stages the tuner never saw.
tuning_stages = fit.sample(32, seed=1)
check_stages = fit.sample(1000, seed=2)
P = np.array([s.P for s in tuning_stages])
print(f"{len(tuning_stages)} tuning stages, P in [{P.min():.3f}, {P.max():.3f}] µm/V")

# %%
# The search
# ----------
# :func:`~piezo_control.tune` runs aDE-Jaya (the optimiser of the identification) over
# ``c1``, ``Ks`` and ``mu`` of the ETSMC (log scales; ``σ = 0.5`` and ``L = 10`` fixed, the
# trigger threshold is ``σμ/(L‖c‖)``). Every candidate is simulated on every tuning stage
# with the exact engine; its *worst case* decides. A design that meets the specification
# everywhere beats every design that does not; among those, the fewest updates win. The
# search is tightened by a 10 % margin (``margin=0.1``) so that the design keeps some room
# on stages and noise it was not tuned on.
tic = time.perf_counter()
result = tune(model, plants=tuning_stages, references=Step(1.0), spec=spec,
              actuator=actuator, sensor=sensor, budget=120, seed=0, margin=0.1)
print(f"{result.n_designs} designs × {len(tuning_stages)} stages = {result.n_runs} runs in "
      f"{time.perf_counter() - tic:.1f} s ({result.runs_per_s:.0f} runs/s)")
print(result)

# %%
# The report compares the chosen design with the paper's on the same runs, names the
# constraint that binds, and lists the front:
print(result.report())

# %%
# The front: worst-case settling time against the update rate, coloured by the error.
# Designs to the left of the budget line and under the settling limit meet both; the
# colour says whether they also meet the error limit.
fig = result.plot()
plt.show()

# %%
# 1,000 fresh stages, new noise
# -----------------------------
# Now the chosen design and the paper's on 1,000 other draws from the fit, with noise seeds
# the tuner never used (:func:`~piezo_control.monte_carlo`, which runs the batch engine).
# ``window=0.7`` takes the steady-state error over ``t >= 0.3 s``, the spec's window.
designs = {"paper": ETSMC(), "tuned": result.best}
table = {}
for name, design in designs.items():
    mc = monte_carlo(check_stages, Step(1.0), spec.T, model=model, controller=design,
                     dt=1e-4, actuator=actuator, sensor=sensor, seed=99, window=0.7)
    m = mc.metrics
    ok = m["success"]
    meets = (ok & (m["settling_time_s"] <= spec.settling_time) &
             (m["steady_state_error"] <= spec.error) &
             (m["updates_per_s"] <= spec.updates_per_s))
    table[name] = m
    print(f"{name:>6}: meets the spec on {100 * meets.mean():5.1f} % of the stages; "
          f"settling ≤ 0.3 s on {100 * np.mean(ok & (m['settling_time_s'] <= 0.3)):5.1f} %, "
          f"max error after 0.3 s {np.nanmax(np.where(ok, m['steady_state_error'], np.nan)):.3g}"
          f" µm, updates/s {np.nanmedian(m['updates_per_s']):.0f} (median), "
          f"{np.nanmax(m['updates_per_s']):.0f} (max)")

# %%
# The worst of the 1,000 stages, through :func:`~piezo_control.tune.evaluate` (the same
# metrics as the tuner's):
worst = evaluate(result.best, model, plants=check_stages[:100], references=Step(1.0),
                 spec=spec, actuator=actuator, sensor=sensor, seed=7)
print("tuned design on 100 fresh stages:", "meets" if worst["feasible"] else
      f"fails (binding: {worst['binding']})", {k: round(v, 5) for k, v in
                                                 worst["worst"].items()})

# %%
# What the numbers say
# --------------------
# (The script prints the figures each time it runs; read them, not this text, for the
# numbers.) The paper's design does not settle on this stage: its switching gain is far
# below the model error it must dominate. The tuned design pays for robustness with a large
# switching gain and a wide trigger band, which the event trigger turns into few updates.
# Whether it meets the specification on *every* fresh stage is checked above, not assumed:
# a design tuned on 32 stages can miss a rarer stage in the tail of the fit's law; tune on
# more stages, or with a larger margin, if the check shows it.
