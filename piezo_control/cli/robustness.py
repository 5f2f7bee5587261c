"""``piezo-control robustness``: Monte Carlo of a design over the uncertainty of its stage.

Takes the design options of every command (``--design FILE``, ``--model FIT.json`` (also
spelt ``--model-json``), the ETSMC, amplifier, sensor, sampling, disturbance and
``--spec``; :mod:`piezo_control.cli._design`), draws ``--n`` stages from the fit's
covariance (:meth:`~piezo_control.Design.sample`) or takes the corners of a box of
relative errors around the model and ``--n`` draws inside it (``--box REL``,
:func:`piezo_control.studies.tuning.box_stages`), runs the design, and each ``--variant`` of its
ETSMC, on them with :func:`~piezo_control.monte_carlo`, and writes into ``--out``,
atomically (the whole set or nothing):

* ``robustness.md``: the report printed on stdout. With a spec (the design's or
  ``--spec``): per variant the pass rate with its 95 % Wilson interval, the runs missing
  each constraint, and the worst run of each constraint (index, the stage's offset from
  the model, value against limit). Without a spec: runs stopped early, settled,
  quantiles of the settling time and of ``max |x̃1|`` over a named final window;
* ``robustness.json``: the settings and each variant's summary (and pass rate);
* ``robustness_<k>_<variant>.png``: each variant's :meth:`MonteCarloResult.plot` (with a
  spec: ``|x̃1|`` on a log axis with the band, the error limit, the deadline and the
  worst runs).

``--workers N`` runs the chunks on a spawn process pool; ``--scheduler ADDRESS`` on a Dask
cluster (``distributed.Client(ADDRESS).get_executor()``; needs
``pip install "piezo_control[distributed]"``). The results do not depend on either.
"""

from __future__ import annotations

import json
import math

from . import _design as dsg
from ._common import (
    HelpFormatter,
    add_executor_options,
    add_horizon_option,
    add_out_option,
    add_progress_options,
    add_reference_options,
    add_seed_option,
    check_dt_horizon,
    integer,
    num,
    positive,
    progress_from_args,
    reference_from_args,
)

__all__ = ["register", "run", "DESIGNS", "parse_design", "parse_variant", "MAX_RUNS"]

#: Named ETSMC variants of ``--variant``: the paper's settings and a more robust set.
DESIGNS = {
    "paper": {"c1": 0.5, "Ks": 8.0, "sigma": 0.1, "mu": 0.1, "L": 10.0},
    "robust": {"c1": 40.0, "Ks": 120.0, "sigma": 0.5, "mu": 10.0, "L": 5.0},
}
_FIELDS = ("c1", "Ks", "sigma", "mu", "L")
#: Default horizon without a spec, s.
DEFAULT_HORIZON = 10.0
#: Largest number of runs of one study (``--n``, plus the 64 corners of ``--box``): every
#: run keeps about 1000 samples of x̃1 for the figure (8 kB, twice while the chunks of the
#: batch engine are joined) and its metrics and assessment (a few kB), so 100,000 runs
#: stay well inside the 4 GiB memory budget of the batch engine's buffers.
MAX_RUNS = 100_000
#: Corners of a ``--box`` (two values of each of its six parameters).
BOX_CORNERS = 64
_PARAMS = ("M", "B", "K", "P", "alpha", "beta", "gamma")
_HEAD = {"settling_time": "settling", "error": "error", "updates_per_s": "updates",
         "u_min": "u_min", "u_max": "u_max", "bias": "bias", "chatter": "chatter",
         "ripple": "ripple", "dv_dt": "dv/dt", "hf_power": "HF power", "quiet": "quiet"}
#: Final window of ``max |x̃1|`` without a spec, s (at most half the horizon).
WINDOW = 1.0


def parse_variant(text, base=None):
    """``"paper"``, ``"robust"`` or ``"c1=..,Ks=..,..."`` -> ``(name, ETSMC)``.

    Settings not given in the ``NAME=VALUE`` form keep those of ``base`` (default: the
    paper's ETSMC).
    """
    from ..model.params import ETSMC

    if text in DESIGNS:
        return text, ETSMC(**DESIGNS[text])
    base = ETSMC(**DESIGNS["paper"]) if base is None else base
    values = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or name not in _FIELDS:
            raise ValueError(f"--variant expects paper, robust or NAME=VALUE,... with NAME "
                             f"in {', '.join(_FIELDS)}; got {text!r}")
        try:
            values[name] = positive()(value)
        except Exception:
            raise ValueError(f"--variant {name}: expected a positive number, got "
                             f"{value!r}") from None
    return text, base.replace(**values)


#: Earlier name of :func:`parse_variant`.
parse_design = parse_variant


def register(subparsers):
    """Add the ``robustness`` sub-command."""
    p = subparsers.add_parser(
        "robustness", formatter_class=HelpFormatter,
        help="Monte Carlo of a design over the uncertainty of its stage: pass rate of the "
        "spec",
        description="Draw stages from the covariance of the design's identified model "
        "(--design FILE or --model FIT.json, written by 'identify --json') or from a box "
        "of relative errors around it (--box REL), run the design (and each --variant) on "
        "every stage with the model in the controller, and report, against the spec "
        "(the design's or --spec), the pass rate with its 95 % Wilson interval and the "
        "worst run of each constraint (table, figures, JSON).")
    dsg.add_design_options(p, stage=False)
    p.add_argument("--box", type=positive(hi=0.99), default=None, metavar="REL",
                   help="stages: the 64 corners of a box of relative errors ±REL of P, "
                   "alpha, beta, gamma, M, B around the model, plus --n uniform draws in it "
                   "(default: --n draws from the fit's uncertainty)")
    p.add_argument("--n", type=integer(1, MAX_RUNS), default=1000, metavar="N",
                   help=f"number of stages drawn, at most {MAX_RUNS:,} (each run keeps ~1000 "
                   "samples of x̃1 and its metrics: the memory budget of the batch engine)")
    p.add_argument("--max-wall", type=positive(), default=None, metavar="S",
                   help="start no run after S seconds of computation per variant; the runs "
                   "not started are reported as failed, stopped at the time limit "
                   "(default: no limit)")
    p.add_argument("--variant", action="append", default=None, metavar="VARIANT",
                   help="an ETSMC variant of the design: 'paper', 'robust' (c1=40, Ks=120, "
                   "sigma=0.5, mu=10, L=5) or c1=..,Ks=..,sigma=..,mu=..,L=.. (others: the "
                   "design's); repeatable (default: the design's ETSMC)")
    add_reference_options(p)
    add_horizon_option(p, None, " (default: the spec's horizon, else "
                       f"{DEFAULT_HORIZON:g} s)")
    add_executor_options(p)
    add_seed_option(p)
    add_progress_options(p)
    add_out_option(p, default="robustness")
    p.set_defaults(func=run)
    return p


def _offset(stage, model):
    """``"P +3.1 %, alpha -2 %"``: the stage's relative offset from the model."""
    parts = [f"{k} {100 * (getattr(stage, k) / getattr(model, k) - 1):+.3g} %"
             for k in _PARAMS if getattr(model, k) != 0 and getattr(stage, k) != getattr(model, k)]
    return ", ".join(parts) if parts else "the model"


def _pass_dict(pr, judged, stages, model, spec):
    worst = {}
    for name, (i, value) in pr.worst.items():
        a = judged[i]
        text = a.miss_text(name) if a.ran and a.stopped is None else a.describe()
        worst[name] = {"index": i, "value": value, "limit": spec.limit(name),
                       "meets": a.violations.get(name, 0) == 0, "text": text,
                       "outcome": a.describe(), "stage": stages[i].as_dict(),
                       "offset": _offset(stages[i], model)}
    return {"n": pr.n, "passed": pr.passed, "rate": pr.rate, "interval": list(pr.interval),
            "failed_to_run": pr.failed_to_run, "missed": dict(pr.missed), "worst": worst}


def _spec_table(rows, spec):
    names = [k for k in _HEAD if k in next(iter(rows.values()))["missed"]]
    head = ("| variant | runs | meets | pass rate | 95 % CI | "
            + " | ".join(f"miss {_HEAD[k]}" for k in names)
            + " | stopped early | failed to run | worst run (value) |")
    lines = [head, "|" + "---|" * (8 + len(names))]
    for name, p in rows.items():
        lo, hi = p["interval"]
        worst = "; ".join(f"{_HEAD[k]}: {w['index']} ("
                          + ("never" if w["value"] == math.inf else num(w["value"], 4)) + ")"
                          for k, w in p["worst"].items())
        lines.append(f"| {name} | {p['n']} | {p['passed']} | {100 * p['rate']:.1f} % | "
                     f"{100 * lo:.1f}–{100 * hi:.1f} % | "
                     + " | ".join(str(p["missed"][k]) for k in names)
                     + f" | {p['missed']['stopped']} | {p['failed_to_run']} | {worst} |")
    return "\n".join(lines)


def _plain_row(name, s, window):
    m = s["metrics"]
    st, sse = m.get("settling_time_s", {}), m.get("steady_state_error", {})
    worst = s["worst"]
    return (f"| {name} | {s['runs']} | {s['stopped']} | {s['settled']} | "
            f"{num(st.get('q50'))} | {num(st.get('q95'))} | {num(st.get('max'))} | "
            f"{num(sse.get('q50'))} | {num(sse.get('q95'))} | {num(sse.get('max'))} | "
            f"{'-' if worst is None else worst['index']} |")


def _stop_reasons(mc, most=3):
    """``[(reason, count)]`` of the runs that stopped early, the commonest first: each
    message up to its first parenthesis or number-bearing detail."""
    import collections
    import re

    failed = [m for m, ok in zip(mc.messages, mc.metrics["success"], strict=True) if not ok]
    keys = [re.split(r" \(| at t = |: \|", m, maxsplit=1)[0].strip() or "stopped"
            for m in failed]
    return collections.Counter(keys).most_common(most)


def table(summaries, window):
    """The Markdown table of ``{variant: summary}`` (no spec)."""
    head = ("| variant | runs | stopped early | settled | settling q50 [s] | q95 | max | "
            f"max |x̃1| last {window:g} s q50 [µm] | q95 | max | worst run |")
    lines = [head, "|" + "---|" * 11]
    lines += [_plain_row(name, s, window) for name, s in summaries.items()]
    return "\n".join(lines)


def _stages(args, design):
    from ..studies.tuning import box_stages

    if args.box is not None:
        stages = box_stages(design.model, args.box, n_random=args.n,
                            seed=0 if args.seed is None else args.seed)
        if len(stages) > MAX_RUNS:
            raise ValueError(f"--box: {len(stages):,} stages, more than {MAX_RUNS:,}")
        return stages, 0, f"the {len(stages) - args.n} corners of a ±{args.box:g} box " \
            f"around the model and {args.n} draws in it"
    if not design.has_uncertainty:
        raise ValueError("the design's model has no fit uncertainty to draw stages from: "
                         "give --model FIT.json (or --design FILE) with a covariance "
                         "('identify --json'), or --box REL")
    stages = design.sample(args.n, seed=args.seed)
    return list(stages), stages.rejected, f"{len(stages)} stages drawn from the fit's " \
        "uncertainty"


def run(args):
    """Run the study; return the exit status."""
    import contextlib

    from .._validate import n_samples
    from ..design import Design
    from ..io._atomic import atomic_savefig, atomic_write_text, output_folder
    from ..io.stagefile import json_ready
    from ..studies.montecarlo import check_study_memory, monte_carlo
    from ._common import executor_from_args

    chosen = dsg.design_from_args(args, base=Design())
    d = chosen.design
    spec = d.spec
    T = args.horizon if args.horizon is not None else (spec.T if spec is not None
                                                       else DEFAULT_HORIZON)
    if spec is not None and not spec.window_start < T:
        raise ValueError(f"--horizon {T:g} s ends before the spec's settling deadline "
                         f"{spec.window_start:g} s")
    if d.trigger == "periodic":
        check_dt_horizon(d.dt, T)
        n_samples(T, d.dt)
    variants = dict(parse_variant(v, d.controller) for v in (args.variant or []))
    if not variants:
        variants = {d.name or "design": d.controller}
    reference = reference_from_args(args)
    # every variant's result is kept: the whole study, before a stage is drawn
    check_study_memory((args.n + (BOX_CORNERS if args.box is not None else 0)) * len(variants),
                       T, d.dt, trigger=d.trigger)
    stages, rejected, drawn = _stages(args, d)
    window = min(WINDOW, 0.5 * T)
    dsg.announce(chosen)
    print(f"  {'stages:':<12} {drawn}")
    print()
    summaries, results, passes = {}, {}, {}
    with contextlib.ExitStack() as stack:
        executor = executor_from_args(args, stack)
        for name, controller in variants.items():
            mc = monte_carlo(d.replace(controller=controller), stages, reference, T,
                             executor=executor, seed=args.seed, window=window,
                             progress=progress_from_args(args), max_wall=args.max_wall)
            s = mc.summary()
            s["stopped"] = int((~mc.metrics["success"]).sum())
            s["settled"] = int((mc.metrics["success"]
                                & (mc.metrics["settling_time_s"] < math.inf)).sum())
            s["window_s"] = window
            results[name], summaries[name] = mc, s
            if spec is not None:
                passes[name] = _pass_dict(mc.pass_rate(), mc.assessments(), stages,
                                          d.model, spec)
    header = [f"# Robustness over {len(stages)} stages: {drawn}"
              + (f" ({chosen.source})" if chosen.source else ""), "",
              f"({rejected} draws rejected; horizon {T:g} s, "
              + (f"dt {d.dt:g} s, " if d.trigger == "periodic" else "exact trigger, ")
              + f"reference {args.reference})", ""]
    if spec is not None:
        body = [f"spec: {spec.describe()}", "", _spec_table(passes, spec), ""]
        for name, p in passes.items():
            pr = results[name].pass_rate()
            body.append(f"{name}: {pr.describe()}")
            for k, w in p["worst"].items():
                verdict = "" if w["text"].startswith("misses") else \
                    (" (meets)" if w["meets"] else " (misses)")
                body.append(f"  worst {_HEAD[k]}: run {w['index']}, {w['text']}{verdict}; "
                            f"stage {w['offset']}")
    else:
        body = ["no spec (give --spec or a design with one for a pass rate); "
                f"max |x̃1| over the last {window:g} s of each run", "",
                table(summaries, window), ""]
        for name, s in summaries.items():
            if s["worst"] is not None:
                body.append(f"worst stage of {name}: run {s['worst']['index']}, "
                            + _offset(stages[s['worst']['index']], d.model))
    for name, mc in results.items():
        reasons = _stop_reasons(mc)
        if reasons:
            body.append(f"{name}: {summaries[name]['stopped']:,} run(s) stopped early: "
                        + "; ".join(f"{text} ({k:,})" for text, k in reasons))
    report = "\n".join(header + body) + "\n"
    print(report, end="")
    data = json_ready({
        "design": d.to_dict(), "source": chosen.source, "overrides": chosen.overrides,
        "stages": drawn, "n": len(stages), "rejected": rejected, "box": args.box,
        "seed": args.seed, "reference": {"kind": args.reference, "amplitude": args.amplitude,
                                         "omega": args.omega},
        "horizon": T, "dt": d.dt, "window": window,
        "actuator": None if d.actuator is None else d.actuator.as_dict(),
        "sensor": d.to_dict()["sensor"],
        "spec": None if spec is None else spec.as_dict(),
        "designs": {name: {"controller": variants[name].as_dict(),
                           "summary": summaries[name],
                           **({"pass_rate": passes[name]} if spec is not None else {})}
                    for name in variants},
    })
    with output_folder(args.out) as tmp:
        atomic_write_text(tmp / "robustness.md", report)
        atomic_write_text(tmp / "robustness.json",
                          json.dumps(data, indent=2, allow_nan=False) + "\n")
        import matplotlib.pyplot as plt

        for i, (name, mc) in enumerate(results.items()):
            fig = mc.plot()
            fig.suptitle(f"variant {name}", fontsize="medium")
            safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)
            atomic_savefig(fig, tmp / f"robustness_{i + 1}_{safe}.png", dpi=100)
            plt.close(fig)
    print(f"wrote {args.out}/robustness.md, robustness.json and {len(results)} figure(s)")
    return 0
