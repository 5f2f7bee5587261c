"""``piezo-control tune``: a robust ETSMC design for a specification, validated on fresh stages.

Takes a design (``--design FILE``, a design or stage-model file, or ``--model FIT.json``,
earlier ``--model-json``) and every design option of the other commands (the ETSMC, the
amplifier, the sensor with each observer, the sampling, ``--spec``), says first what it
tunes, then searches the ETSMC settings with :func:`~piezo_control.tune`. The stages the
design must work on are ``--plants N`` draws from the fit's uncertainty
(:meth:`~piezo_control.Design.sample`), or, with ``--box REL``, the 64 corners of a ±REL
box of ``P, alpha, beta, gamma, M, B`` around the model plus ``--plants N`` uniform draws
in it (:func:`~piezo_control.studies.tuning.box_stages`). The chosen design is then validated on
stages the search never saw (``--validation N`` fresh draws; for a box also its corners)
with fresh noise; a failed validation adds the worst failing stages to the training set
and searches again (``--rounds``), validating each time on a fresh set. The result goes
into ``--out``, atomically:

* ``design.json``: the tuned design with its spec (:meth:`~piezo_control.Design.save`;
  run it with ``simulate --design DIR/design.json``);
* ``tune.md``: :meth:`TuneResult.report` (also printed): training worst case against the
  paper's design, the validation (pass rate with its 95 % interval, worst run of each
  constraint), the binding constraint, the Pareto front, the cost of the search;
* ``tune.json``: :meth:`TuneResult.to_dict` (the chosen controller under ``best``);
* ``pareto.csv``: the front, one row per design;
* ``front.png``: :meth:`TuneResult.plot`.

The exit status is 0 when the chosen design meets the specification on every training
and every validation run, 3 when it does not (the output says which constraint binds, on
the training or the validation runs), 2 for a usage error.
"""

from __future__ import annotations

import csv
import io
import json
import math

from . import _design as dsg
from ._common import (
    HelpFormatter,
    add_executor_options,
    add_out_option,
    add_reference_options,
    add_seed_option,
    integer,
    positive,
    real,
    reference_from_args,
)

__all__ = ["register", "run", "INFEASIBLE_STATUS"]

#: Exit status when the chosen design does not meet the specification (training or
#: validation).
INFEASIBLE_STATUS = 3


def register(subparsers):
    """Add the ``tune`` sub-command."""
    p = subparsers.add_parser(
        "tune", formatter_class=HelpFormatter,
        help="search an ETSMC design that meets a specification on every identified stage, "
        "validated on fresh stages; write design.json",
        description="Search the ETSMC settings (aDE-Jaya on the exact periodic loop) that "
        "meet --spec in the worst case over the stages the identification (or --box) cannot "
        "rule out, with the fewest control updates per second; validate the choice on "
        "fresh stages with fresh noise; write the tuned design (design.json), the report, "
        "the Pareto front. Exit status 0 when the design meets the spec on every training "
        "and validation run, 3 when not, 2 on a usage error.")
    dsg.add_design_options(p, legacy_params="model", spec=True, sampling=True,
                           disturbance=False, stage=False)
    g = p.add_argument_group("stages and validation")
    g.add_argument("--plants", type=integer(0, 100_000), default=None, metavar="N",
                   help="training stages drawn from the fit's uncertainty (default 64), or, "
                   "with --box, uniform draws added to the corners (default 16)")
    g.add_argument("--box", type=positive(hi=0.9), default=None, metavar="REL",
                   help="use the corners of a ±REL box of P, alpha, beta, gamma, M, B "
                   "around the model (e.g. 0.1) and --plants draws in it")
    g.add_argument("--validation", type=integer(0, 100_000), default=None, metavar="N",
                   help="fresh random stages of each validation (default 64; with --box also "
                   "the corners, with fresh noise)")
    g.add_argument("--rounds", type=integer(0, 100), default=None, metavar="N",
                   help="further searches at most after a failed validation (default 3)")
    g.add_argument("--margin", type=real(0.0, 0.99), default=None, metavar="M",
                   help="safety margin: search for the spec tightened by M (default 0.1)")
    g.add_argument("--certify", action="store_true",
                   help="search only designs with Ks > mu (16) and L >= the model's Lipschitz "
                   "constant (Assumption 2); the report says what holds and what is assumed")
    s = p.add_argument_group("search")
    s.add_argument("--budget", type=integer(4, 1_000_000), default=200, metavar="N",
                   help="designs evaluated by the first search")
    s.add_argument("--popsize", type=integer(4, 10_000), default=None, metavar="N",
                   help="population of the search (default: 4 per searched setting, >= 8)")
    add_reference_options(p)
    add_executor_options(p)
    add_seed_option(p)
    p.add_argument("--progress", action="store_true", help="one line per generation on stderr")
    add_out_option(p, default="tune")
    p.set_defaults(func=run)
    return p


def _csv(rows, columns):
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def _design(args):
    """The chosen design to tune (the tuner's defaults where the options say nothing)."""
    from ..design import Design
    from ..model.params import ETSMC, Actuator

    chosen = dsg.design_from_args(args, base=Design(controller=ETSMC(sigma=0.5)))
    d = chosen.design
    if d.spec is None:
        raise ValueError("tune needs a specification: --spec NAME=VALUE,... (or a design "
                         "file with one)")
    a, spec = d.actuator, d.spec
    if a is not None and (math.isinf(a.u_min) or math.isinf(a.u_max)):
        # the amplifier's open limits are the spec's range, as the tuner's default
        d = d.replace(actuator=a.replace(
            u_min=a.u_min if math.isfinite(a.u_min) else spec.u_min,
            u_max=a.u_max if math.isfinite(a.u_max) else spec.u_max))
    elif a is None and (math.isfinite(spec.u_min) or math.isfinite(spec.u_max)):
        d = d.replace(actuator=Actuator(u_min=spec.u_min, u_max=spec.u_max))
    if args.box is None and not d.has_uncertainty:
        raise ValueError("the design's model has no identified uncertainty to draw stages "
                         "from: give --model/--design FIT.json with a covariance, or --box REL")
    if args.box is None and args.plants == 0:
        raise ValueError("--plants must be >= 1 without --box")
    chosen.design = d
    return chosen


def run(args):
    """Run the search; return the exit status."""
    import contextlib

    from ..io._atomic import atomic_savefig, atomic_write_text, output_folder
    from ..io.stagefile import json_ready
    from ..studies.tuning import tune
    from ._common import executor_from_args

    chosen = _design(args)
    reference = reference_from_args(args)
    dsg.announce(chosen, what="tunes")
    d = chosen.design
    kw = {k: getattr(args, k) for k in ("rounds", "margin") if getattr(args, k) is not None}
    if args.certify:
        kw["certify"] = True
    with contextlib.ExitStack() as stack:
        executor = executor_from_args(args, stack)
        res = tune(d, box=args.box, n_stages=args.plants, validation=args.validation,
                   references=reference, budget=args.budget, popsize=args.popsize,
                   seed=args.seed, executor=executor, progress=args.progress, **kw)
    report = res.report()
    print(report, end="")
    front = res.pareto_records()
    data = json_ready({"design_file": chosen.source or None, **res.to_dict()})
    with output_folder(args.out) as tmp:
        res.design.save(tmp / "design.json")
        atomic_write_text(tmp / "tune.md", report)
        atomic_write_text(tmp / "tune.json", json.dumps(data, indent=2, allow_nan=False) +
                          "\n")
        atomic_write_text(tmp / "pareto.csv", _csv(front, res.pareto_columns))
        import matplotlib.pyplot as plt

        fig = res.plot()
        atomic_savefig(fig, tmp / "front.png", dpi=100)
        plt.close(fig)
    v = res.validation
    print(f"validation ({res.validation_text}, fresh noise): {v.describe()}")
    if res.feasible:
        verdict = "meets the specification on every training and validation run"
    elif res.training_feasible:
        verdict = (f"meets the training runs but not the validation (binding on validation: "
                   f"{res.binding})")
    else:
        verdict = f"no design meets the specification (binding on training: {res.binding})"
    print(f"wrote {args.out}/design.json (the tuned design: simulate --design "
          f"{args.out}/design.json), tune.md, tune.json, pareto.csv and front.png: {verdict}")
    return 0 if res.feasible else INFEASIBLE_STATUS
