"""``piezo-control robustness``: Monte Carlo of ETSMC designs over an identified stage model.

Reads a stage-model file (``identify --json``), draws ``--n`` stages from the fit's
covariance (:meth:`~piezo_control.identify.IdentificationResult.sample`), runs every design
on them with :func:`~piezo_control.monte_carlo` (the controller's model is the fitted
stage), and writes into ``--out``, atomically (the whole set or nothing):

* ``robustness.md``: the table printed on stdout (failure and divergence rates, quantiles
  of the settling time and the steady-state error, the worst stage);
* ``robustness.json``: the settings and each design's :meth:`MonteCarloResult.summary`;
* ``robustness_<design>.png``: each design's :meth:`MonteCarloResult.plot`.

``--workers N`` runs the chunks on a spawn process pool; ``--scheduler ADDRESS`` on a Dask
cluster (``distributed.Client(ADDRESS).get_executor()``; needs
``pip install "piezo_control[distributed]"``). The results do not depend on either.
"""

from __future__ import annotations

import json

from ._common import (
    HelpFormatter,
    add_actuator_options,
    add_dt_option,
    add_executor_options,
    add_horizon_option,
    add_lag_option,
    add_out_option,
    add_reference_options,
    add_seed_option,
    add_sensor_options,
    check_dt_horizon,
    integer,
    num,
    positive,
    reference_from_args,
)

__all__ = ["register", "run", "DESIGNS", "parse_design"]

#: Named designs of ``--design``: the paper's ETSMC settings and a more robust set.
DESIGNS = {
    "paper": {"c1": 0.5, "Ks": 8.0, "sigma": 0.1, "mu": 0.1, "L": 10.0},
    "robust": {"c1": 40.0, "Ks": 120.0, "sigma": 0.5, "mu": 10.0, "L": 5.0},
}
_FIELDS = ("c1", "Ks", "sigma", "mu", "L")
#: Default horizon, s.
DEFAULT_HORIZON = 10.0


def parse_design(text):
    """``"paper"``, ``"robust"`` or ``"c1=..,Ks=..,sigma=..,mu=..,L=.."`` -> ``(name, ETSMC)``.

    Settings not given in the ``NAME=VALUE`` form keep the paper's values.
    """
    from ..params import ETSMC

    if text in DESIGNS:
        return text, ETSMC(**DESIGNS[text])
    values = dict(DESIGNS["paper"])
    for item in text.split(","):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in _FIELDS:
            raise ValueError(f"--design expects paper, robust or NAME=VALUE,... with NAME in "
                             f"{', '.join(_FIELDS)}; got {text!r}")
        try:
            values[name] = positive()(value)
        except Exception:
            raise ValueError(f"--design {name}: expected a positive number, got "
                             f"{value!r}") from None
    return text, ETSMC(**values)


def register(subparsers):
    """Add the ``robustness`` sub-command."""
    p = subparsers.add_parser(
        "robustness", formatter_class=HelpFormatter,
        help="Monte Carlo of ETSMC designs over the uncertainty of an identified stage",
        description="Draw stages from the covariance of an identified model (a stage-model "
        "file written by 'identify --json'), run each design's periodic ETSMC loop on every "
        "stage with the fitted model in the controller, and report failure rates, "
        "quantiles and the worst stage (table, figures, JSON).")
    p.add_argument("--model-json", required=True, metavar="FIT.json",
                   help="stage-model file with a covariance ('identify --json')")
    p.add_argument("--n", type=integer(1, 1_000_000), default=1000, metavar="N",
                   help="number of stages drawn from the fit")
    p.add_argument("--design", action="append", default=None, metavar="DESIGN",
                   help="'paper', 'robust' (c1=40, Ks=120, sigma=0.5, mu=10, L=5) or "
                   "c1=..,Ks=..,sigma=..,mu=..,L=.. (others: the paper's); repeatable "
                   "(default: paper)")
    add_reference_options(p)
    add_horizon_option(p, DEFAULT_HORIZON)
    add_dt_option(p, 1e-4, "sampling period of the periodic trigger")
    add_actuator_options(p)
    add_lag_option(p)
    add_sensor_options(p, observers=())
    add_executor_options(p)
    add_seed_option(p)
    add_out_option(p, default="robustness")
    p.set_defaults(func=run)
    return p


def _row(name, s):
    m = s["metrics"]
    st, sse = m.get("settling_time_s", {}), m.get("steady_state_error", {})
    worst = s["worst"]
    return (f"| {name} | {s['runs']} | {100 * s['failure_rate']:.1f} % | "
            f"{100 * s['divergence_rate']:.1f} % | {num(st.get('q50'))} | {num(st.get('q95'))} "
            f"| {num(st.get('max'))} | {num(sse.get('q50'))} | {num(sse.get('q95'))} | "
            f"{num(sse.get('max'))} | {'-' if worst is None else worst['index']} |")


def table(summaries):
    """The Markdown table of ``{design: summary}``."""
    head = ("| design | runs | failed | diverged | settling q50 [s] | q95 | max | "
            "ss-error q50 [µm] | q95 | max | worst run |")
    lines = [head, "|" + "---|" * 11]
    lines += [_row(name, s) for name, s in summaries.items()]
    return "\n".join(lines)


def run(args):
    """Run the study; return the exit status."""
    import contextlib

    from .._io import atomic_savefig, atomic_write_text, output_folder
    from .._validate import n_samples
    from ..identify import IdentificationResult
    from ..montecarlo import monte_carlo
    from ..stagefile import json_ready
    from ._common import actuator_from_args, executor_from_args, sensor_from_args

    check_dt_horizon(args.dt, args.horizon)
    n_samples(args.horizon, args.dt)
    designs = dict(parse_design(d) for d in (args.design or ["paper"]))
    reference = reference_from_args(args)
    actuator = actuator_from_args(args)
    sensor = sensor_from_args(args)
    fit = IdentificationResult.from_json(args.model_json)
    seed = args.seed
    stages = fit.sample(args.n, seed=seed)
    summaries, results = {}, {}
    with contextlib.ExitStack() as stack:
        executor = executor_from_args(args, stack)
        for name, design in designs.items():
            mc = monte_carlo(stages, reference, args.horizon, model=fit.params,
                             controller=design, dt=args.dt, actuator=actuator, sensor=sensor,
                             executor=executor, seed=seed)
            results[name], summaries[name] = mc, mc.summary()
    text = table(summaries)
    worst = [f"worst stage of {name}: " + ", ".join(f"{k}={v:.6g}" for k, v in
                                                    s["worst"]["stage"].items())
             for name, s in summaries.items() if s["worst"] is not None]
    report = "\n".join([f"# Robustness over {len(stages)} stages drawn from {args.model_json}",
                        "", f"({stages.rejected} draws rejected; horizon {args.horizon:g} s, "
                        f"dt {args.dt:g} s, reference {args.reference})", "", text, ""]
                       + worst) + "\n"
    print(report, end="")
    data = json_ready({
        "model": str(args.model_json), "n": len(stages), "rejected": stages.rejected,
        "seed": seed, "reference": {"kind": args.reference, "amplitude": args.amplitude,
                                    "omega": args.omega},
        "horizon": args.horizon, "dt": args.dt,
        "actuator": None if actuator is None else actuator.as_dict(),
        "sensor": None if sensor is None else {"noise_std": args.noise_std,
                                                "velocity": args.velocity},
        "designs": {name: {"controller": designs[name].as_dict(), "summary": summaries[name]}
                    for name in designs},
    })
    with output_folder(args.out) as tmp:
        atomic_write_text(tmp / "robustness.md", report)
        atomic_write_text(tmp / "robustness.json",
                          json.dumps(data, indent=2, allow_nan=False) + "\n")
        import matplotlib.pyplot as plt

        for i, (name, mc) in enumerate(results.items()):
            fig = mc.plot()
            fig.suptitle(f"design {name}", fontsize="medium")
            safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)
            atomic_savefig(fig, tmp / f"robustness_{i + 1}_{safe}.png", dpi=100)
            plt.close(fig)
    print(f"wrote {args.out}/robustness.md, robustness.json and {len(results)} figure(s)")
    return 0
