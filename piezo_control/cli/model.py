"""``piezo-control model``: figures and a JSON summary of the Bouc-Wen plant (PZS001).

Writes into ``--out`` (default ``results/``), as one set (all files or none):

* ``hysteresis_loops.png`` — quasi-static ``u``–``y`` loops at ``--amplitudes``;
* ``rate_independence.png`` — ``h``–``u`` loops of the continuous plant at ``--frequencies``;
* ``bode_branches.png`` — Bode diagram of the small-signal plant on both branches at ``--h0``;
* ``model.json`` — Table 1 parameters, derived quantities and the branch transfer functions'
  DC gains and stability margins.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from ._common import HelpFormatter, add_out_option, positive
from ._common import real as real_type

__all__ = ["register", "model_summary", "FREQUENCY_RANGE", "AMPLITUDE_RANGE"]

DEFAULT_AMPLITUDES = (10.0, 25.0, 50.0, 75.0)
DEFAULT_FREQUENCIES = (0.1, 1.0, 10.0)
DEFAULT_H0 = 0.05
RATE_AMPLITUDE = 50.0

#: ``--frequencies`` range, Hz: each loop simulates two periods of the continuous plant,
#: so 0.01 Hz already takes about 200 s of simulated time (a few seconds of computing).
FREQUENCY_RANGE = (0.01, 1e4)
#: ``--amplitudes`` range, V.
AMPLITUDE_RANGE = (1e-3, 1e4)
#: ``--h0`` range, µm.
H0_MAX = 1e3

FIGURES = ("hysteresis_loops.png", "rate_independence.png", "bode_branches.png")


def register(subparsers):
    """Add the ``model`` sub-command to the ``piezo-control`` parser."""
    p = subparsers.add_parser(
        "model", formatter_class=HelpFormatter,
        help="hysteresis loops, rate independence, branch Bode plots and a JSON summary",
        description="Model the piezo stack (default: the PZS001 of Table 1; --design FILE: "
        "the design's model; --model FILE: a design, stage-model or parameter file): write "
        "hysteresis_loops.png, rate_independence.png, bode_branches.png and model.json into "
        "DIR, as one set.",
    )
    add_out_option(p)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--design", metavar="FILE", default=None,
                   help="design file ('identify --json'): its model")
    g.add_argument("--model", "--params-json", dest="params_json", metavar="FILE",
                   default=None,
                   help="a design file, a stage-model file or a JSON object of M, B, K, P, "
                   "alpha, beta, gamma (--params-json: the earlier name)")
    p.add_argument("--amplitudes", type=positive(*AMPLITUDE_RANGE), nargs="+",
                   default=list(DEFAULT_AMPLITUDES), metavar="V",
                   help="loop amplitudes in V, input 0..2A, within [0.001, 1e4] "
                   "(default: 10 25 50 75)")
    p.add_argument("--frequencies", type=positive(*FREQUENCY_RANGE), nargs="+",
                   default=list(DEFAULT_FREQUENCIES), metavar="HZ",
                   help="frequencies of the rate-independence loops in Hz, within [0.01, 1e4] "
                   "(default: 0.1 1 10)")
    p.add_argument("--h0", type=real_type(-H0_MAX, H0_MAX), default=DEFAULT_H0, metavar="UM",
                   help="operating point h0 of the branch linearisation in µm")
    p.set_defaults(func=run)
    return p


def _finite_or_none(x):
    """A float, or ``None`` for an infinite/undefined value (JSON has no inf or NaN)."""
    x = float(x)
    return x if math.isfinite(x) else None


def model_summary(params=None, *, h0=DEFAULT_H0):
    """The content of ``model.json`` for ``params`` and operating point ``h0``.

    Parameters
    ----------
    params : BoucWenParams, optional
        The plant (default PZS001, Table 1).
    h0 : float, optional
        Operating point of the branch linearisation, µm.

    Returns
    -------
    dict
        ``parameters`` (the seven fields), ``derived`` (``natural_frequency_rad_s``,
        ``damping_ratio``, ``g1``, ``z0``) and ``branches`` (``loading`` and ``unloading``,
        each with ``branch``, ``h0``, ``k_h``, ``dc_gain`` and ``margins`` from
        ``control.stability_margins``: ``gain_margin``, ``phase_margin_deg``,
        ``stability_margin``, ``phase_crossover_rad_s``, ``gain_crossover_rad_s``,
        ``stability_margin_freq_rad_s``). A margin without a crossover is infinite and its
        frequency undefined; both are stored as ``null``.
    """
    import control as ct

    from ..blocks.plant import branch_slope, small_signal_tf
    from ..model.params import PZS001

    params = PZS001 if params is None else params
    branches = {}
    for name, b in (("loading", 1), ("unloading", -1)):
        g = small_signal_tf(params, h0=h0, branch=b)
        gm, pm, sm, wpc, wgc, wms = ct.stability_margins(g)
        branches[name] = {
            "branch": b,
            "h0": float(h0),
            "k_h": branch_slope(params, h0=h0, branch=b),
            "dc_gain": float(ct.dcgain(g)),
            "margins": {
                "gain_margin": _finite_or_none(gm),
                "phase_margin_deg": _finite_or_none(pm),
                "stability_margin": _finite_or_none(sm),
                "phase_crossover_rad_s": _finite_or_none(wpc),
                "gain_crossover_rad_s": _finite_or_none(wgc),
                "stability_margin_freq_rad_s": _finite_or_none(wms),
            },
        }
    z0 = params.hysteresis_bound if params.has_bounded_hysteresis else None
    return {
        "model": "Bouc-Wen piezo stage, equations (1)-(2); PZS001 parameters of Table 1",
        "units": {"displacement": "um", "voltage": "V", "time": "s"},
        "parameters": params.as_dict(),
        "derived": {
            "natural_frequency_rad_s": params.natural_frequency,
            "damping_ratio": params.damping_ratio,
            "g1": params.g1,
            "z0": z0,
        },
        "small_signal_tf": "G(s) = K (P - k_h) / (M s^2 + B s + K), "
                           "k_h = alpha P - beta branch h0 - gamma |h0|",
        "branches": branches,
        "margins_note": "control.stability_margins of G(s) as a loop transfer function; "
                        "null means no crossover (infinite margin, undefined frequency)",
    }


def run(args):
    """Write the figures and ``model.json`` as one set; return the exit status."""
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg"):
        matplotlib.use("Agg")  # files only: never needs a display
    import matplotlib.pyplot as plt

    from ..analysis.plots import plot_branch_bode, plot_hysteresis_loops, plot_rate_independence
    from ..io._atomic import atomic_savefig, atomic_write_text, output_folder
    from ..model.params import PZS001
    from ._design import load_model_file

    source = args.design or args.params_json
    params = PZS001 if source is None else load_model_file(source)[0]
    print(f"model: {source or 'PZS001 (Table 1)'}: "
          + ", ".join(f"{k}={v:.4g}" for k, v in params.as_dict().items()))
    with output_folder(args.out) as tmp:
        def save(fig, filename):
            try:
                atomic_savefig(fig, tmp / filename, dpi=120)
            finally:
                plt.close(fig)

        save(plot_hysteresis_loops(args.amplitudes, params).figure, FIGURES[0])
        rate_ax = plot_rate_independence(args.frequencies, params, amplitude=RATE_AMPLITUDE)
        save(rate_ax.figure, FIGURES[1])
        save(plot_branch_bode(params, h0=args.h0)[0, 0].figure, FIGURES[2])

        summary = model_summary(params, h0=args.h0)
        if source is not None:
            summary["model"] = (f"Bouc-Wen piezo stage, equations (1)-(2); parameters from "
                                f"{source}")
        summary["figures"] = {
            FIGURES[0]: {"amplitudes_V": list(args.amplitudes)},
            FIGURES[1]: {"frequencies_Hz": list(args.frequencies),
                         "amplitude_V": RATE_AMPLITUDE},
            FIGURES[2]: {"h0_um": args.h0},
        }
        atomic_write_text(tmp / "model.json",
                          json.dumps(summary, indent=2, allow_nan=False) + "\n")
    for name in (*FIGURES, "model.json"):
        print(f"wrote {Path(args.out) / name}")
    return 0

