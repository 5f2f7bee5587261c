"""``piezo-control tune``: a robust ETSMC design for a specification, on an identified stage.

Reads a stage-model file (``identify --json``): the controller's model is its fit. The
stages the design must work on are ``--plants N`` draws from the fit's covariance
(:meth:`~piezo_control.identify.IdentificationResult.sample`), or, with ``--box REL``, the
64 corners of a ±REL box of ``P, alpha, beta, gamma, M, B`` around the fit plus ``--plants
N`` uniform draws in it (:func:`~piezo_control.tune.box_stages`). :func:`~piezo_control.tune`
then searches the design; the result goes into ``--out``, atomically:

* ``tune.md``: :meth:`TuneResult.report` (also printed): the chosen design against the
  paper's, the binding constraint, the Pareto front, the cost of the search;
* ``tune.json``: :meth:`TuneResult.to_dict` (the chosen design is under ``best``);
* ``pareto.csv``: the front, one row per design;
* ``front.png``: :meth:`TuneResult.plot`.

The exit status is 0 when a design meets the specification on every stage, 3 when none
does (the report says which constraint binds), 2 for a usage error.
"""

from __future__ import annotations

import csv
import io
import json
import math

from ._common import (
    HelpFormatter,
    add_actuator_options,
    add_dt_option,
    add_executor_options,
    add_lag_option,
    add_out_option,
    add_reference_options,
    add_seed_option,
    add_sensor_options,
    integer,
    positive,
    reference_from_args,
)

__all__ = ["register", "run", "parse_spec", "INFEASIBLE_STATUS"]

#: Exit status when no evaluated design meets the specification.
INFEASIBLE_STATUS = 3
_SPEC_FIELDS = ("settling_time", "error", "updates_per_s", "u_min", "u_max", "bias",
                "chatter", "band_fraction", "horizon")


def parse_spec(text):
    """``"settling_time=0.3,error=0.01,..."`` -> :class:`~piezo_control.Spec` (fields by name).

    ``after_settling`` takes ``true``/``false``; the other fields numbers (``inf`` allowed
    where the field allows it).
    """
    from ..tune import Spec

    values = {}
    for item in text.split(","):
        name, sep, value = item.partition("=")
        name, value = name.strip(), value.strip()
        if not sep or name not in (*_SPEC_FIELDS, "after_settling"):
            raise ValueError(f"--spec expects NAME=VALUE,... with NAME in "
                             f"{', '.join((*_SPEC_FIELDS, 'after_settling'))}; got {text!r}")
        if name == "after_settling":
            if value.lower() not in ("true", "false"):
                raise ValueError(f"--spec after_settling: expected true or false, got "
                                 f"{value!r}")
            values[name] = value.lower() == "true"
            continue
        try:
            values[name] = float(value)
        except ValueError:
            raise ValueError(f"--spec {name}: expected a number, got {value!r}") from None
    return Spec(**values)


def register(subparsers):
    """Add the ``tune`` sub-command."""
    p = subparsers.add_parser(
        "tune", formatter_class=HelpFormatter,
        help="search an ETSMC design that meets a specification on every identified stage",
        description="Search the ETSMC settings (aDE-Jaya on the exact periodic loop) that "
        "meet --spec in the worst case over the stages the identification cannot rule out, "
        "with the fewest control updates per second; write the report, the Pareto front "
        "and the chosen design.")
    p.add_argument("--model-json", required=True, metavar="FIT.json",
                   help="stage-model file ('identify --json'): the controller's model")
    p.add_argument("--spec", required=True, type=str, metavar="NAME=VALUE,...",
                   help="the specification, e.g. settling_time=0.3,error=0.01,"
                   "updates_per_s=2000,u_min=0,u_max=150")
    p.add_argument("--plants", type=integer(0, 100_000), default=None, metavar="N",
                   help="stages drawn from the fit's covariance (default 64), or, with "
                   "--box, uniform draws added to the corners (default 0)")
    p.add_argument("--box", type=positive(hi=0.9), default=None, metavar="REL",
                   help="use the corners of a ±REL box of P, alpha, beta, gamma, M, B "
                   "around the fit (e.g. 0.1)")
    p.add_argument("--law", choices=("paper", "post_jump", "desired", "integral", "adaptive",
                                     "boundary"), default="paper", help="law variant")
    p.add_argument("--rule", choices=("paper", "relative", "dynamic", "s_based", "petc",
                                      "dwell"), default="paper", help="trigger rule")
    p.add_argument("--budget", type=integer(4, 1_000_000), default=200, metavar="N",
                   help="designs evaluated by the search")
    p.add_argument("--popsize", type=integer(4, 10_000), default=None, metavar="N",
                   help="population of the search (default: 4 per searched setting, >= 8)")
    add_reference_options(p)
    add_dt_option(p, 1e-4, "sampling period of the controller")
    add_actuator_options(p)
    add_lag_option(p)
    add_sensor_options(p, observers=("kalman", "disturbance"))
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


def _stages(args, fit_path):
    from ..identify import IdentificationResult
    from ..params import BoucWenParams
    from ..tune import box_stages
    from ._common import load_params_json

    model = BoucWenParams.from_dict(load_params_json(fit_path))
    if args.box is not None:
        return model, box_stages(model, args.box, args.plants or 0, seed=args.seed or 0)
    fit = IdentificationResult.from_json(fit_path)
    n = 64 if args.plants is None else args.plants
    if n < 1:
        raise ValueError("--plants must be >= 1 without --box")
    return fit.params, list(fit.sample(n, seed=args.seed))


def run(args):
    """Run the search; return the exit status."""
    import contextlib

    from .._io import atomic_savefig, atomic_write_text, output_folder
    from ..params import Actuator
    from ..stagefile import json_ready
    from ..tune import tune
    from ._common import executor_from_args, sensor_from_args

    spec = parse_spec(args.spec)
    reference = reference_from_args(args)
    u_min = args.u_min if math.isfinite(args.u_min) else spec.u_min
    u_max = args.u_max if math.isfinite(args.u_max) else spec.u_max
    actuator = Actuator(tau=args.tau, u_min=u_min, u_max=u_max)
    sensor = sensor_from_args(args)
    model, stages = _stages(args, args.model_json)
    with contextlib.ExitStack() as stack:
        executor = executor_from_args(args, stack)
        res = tune(model, plants=stages, references=reference, spec=spec, actuator=actuator,
                   sensor=sensor, law=args.law, rule=args.rule, dt=args.dt,
                   budget=args.budget, popsize=args.popsize, seed=args.seed,
                   executor=executor, progress=args.progress)
    report = res.report()
    print(report, end="")
    front = res.pareto_records()
    data = json_ready({"model_json": str(args.model_json), **res.to_dict()})
    with output_folder(args.out) as tmp:
        atomic_write_text(tmp / "tune.md", report)
        atomic_write_text(tmp / "tune.json", json.dumps(data, indent=2, allow_nan=False) +
                          "\n")
        atomic_write_text(tmp / "pareto.csv", _csv(front, res.pareto_columns))
        import matplotlib.pyplot as plt

        fig = res.plot()
        atomic_savefig(fig, tmp / "front.png", dpi=100)
        plt.close(fig)
    verdict = "meets the specification" if res.feasible else \
        f"no design meets the specification (binding: {res.binding})"
    print(f"wrote {args.out}/tune.md, tune.json, pareto.csv and front.png: {verdict}")
    return 0 if res.feasible else INFEASIBLE_STATUS
