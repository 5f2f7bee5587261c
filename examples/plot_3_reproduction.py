"""
Reproducing Section IV of the paper
===================================

``piezo-control reproduce`` — the toolbox's main job — runs the paper's two simulation
cases (case 1: step; case 2: sinusoid) with the paper's settings (Table 1 plant,
:math:`c = [0.5, 1]`, :math:`K_s = 8`, :math:`\\sigma = 0.1`, :math:`\\mu = 0.1`,
:math:`L = 10`), each with exact continuous triggering and with periodic triggering at
10 kHz, and writes replicas of Figs. 1–4, ``metrics.json`` and ``report.md``.

This page runs exactly that (with :func:`piezo_control.reproduce.paper.reproduce`) on every docs
build, so the report below is always the current toolbox's. Where the paper's numbers are not
reproduced, the report says so and why; nothing is tuned to match a figure.
"""

# %%
# Run the reproduction
# --------------------
import json
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt

from piezo_control.reproduce.paper import reproduce

out = Path(tempfile.mkdtemp(prefix="piezo_reproduce_"))
metrics = reproduce(out, progress=False)
print(json.dumps(metrics["step"]["continuous"], indent=1))

# %%
# The report
# ----------
# The side-by-side table (paper vs exact triggering vs periodic triggering) and the notes on
# every difference, as written to ``report.md``:
print((out / "report.md").read_text())

# %%
# Figures 1–4
# -----------
# Case 1 (step of 1 µm): state and reference, tracking error and control input (cf. the
# paper's Fig. 1), then the sliding variable with the band (20) and the inter-event periods
# (Fig. 2). Case 2 (:math:`x_d = \sin t` µm): Figs. 3 and 4.
for name in ("fig1.png", "fig2.png", "fig3.png", "fig4.png"):
    img = plt.imread(out / name)
    fig, ax = plt.subplots(figsize=(img.shape[1] / 100, img.shape[0] / 100))
    ax.imshow(img)
    ax.set_axis_off()
    fig.subplots_adjust(0, 0, 1, 1)
