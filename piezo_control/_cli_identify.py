"""The ``identify`` and ``synth`` sub-commands of ``piezo-control``.

``piezo-control identify DATA.csv`` fits the Bouc-Wen model (objective (3)) to a record and
prints the fit report; ``piezo-control synth OUT.csv`` writes a synthetic record from any
parameter set, with noise. User errors are raised as ``ValueError``/``OSError`` and printed
as one line by :func:`piezo_control.cli.main`.
"""

from __future__ import annotations

import json
import math
import os
import sys

import numpy as np

from .data import read_record, write_csv
from .identify import EXCITATIONS, PARAM_NAMES, identify, synthetic_data
from .params import PZS001, BoucWenParams

__all__ = ["register"]


def _parse_value(text, option):
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{option}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise ValueError(f"{option}: {text!r} is not finite")
    return v


def _parse_assignments(items, option, *, names=PARAM_NAMES):
    """``["K=58.8", ...]`` -> ``{"K": 58.8}``."""
    out = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ValueError(f"{option} expects NAME=VALUE, got {item!r}")
        if name not in names:
            raise ValueError(f"{option}: unknown parameter {name!r}; expected one of "
                             f"{', '.join(names)}")
        out[name] = _parse_value(value, f"{option} {name}")
    return out


def _parse_bounds(items):
    out = {}
    for item in items or ():
        name, sep, value = item.partition("=")
        name = name.strip()
        lo, sep2, hi = value.partition(":")
        if not sep or not sep2 or not name:
            raise ValueError(f"--bound expects NAME=LOW:HIGH, got {item!r}")
        if name not in PARAM_NAMES:
            raise ValueError(f"--bound: unknown parameter {name!r}; expected one of "
                             f"{', '.join(PARAM_NAMES)}")
        out[name] = (_parse_value(lo, f"--bound {name}"), _parse_value(hi, f"--bound {name}"))
    return out


def _plot(path, t, u, y, ymodel, result):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 4.5), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(t, y, lw=0.8, label="measured")
    ax1.plot(t, ymodel, lw=0.8, label="model")
    ax1.plot(t, y - ymodel, lw=0.6, label="residual")
    ax1.set_xlabel("t [s]")
    ax1.set_ylabel("y [µm]")
    ax1.set_title(f"measured vs model (rmse {result.rmse:.3g} µm)")
    ax1.legend(loc="best")
    ax2.plot(u, y, lw=0.8, label="measured")
    ax2.plot(u, ymodel, lw=0.8, label="model")
    ax2.set_xlabel("u [V]")
    ax2.set_ylabel("y [µm]")
    ax2.set_title("hysteresis loop")
    ax2.legend(loc="best")
    fig.savefig(path, dpi=110)


def _cmd_identify(args):
    rec = read_record(args.data, format=args.format)
    if args.t_start is not None or args.t_stop is not None:
        rec = rec.window(args.t_start, args.t_stop)
        if len(rec) < 10:
            raise ValueError(f"--t-start/--t-stop leave {len(rec)} samples; need at least 10")
    fixed = _parse_assignments(args.fix, "--fix")
    initial = _parse_assignments(args.initial, "--initial")
    bounds = _parse_bounds(args.bound)
    if args.max_evals is not None and args.max_evals < 1:
        raise ValueError(f"--max-evals must be a positive integer, got {args.max_evals}")
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    kwargs = {}
    if args.max_evals is not None:
        kwargs["max_evals"] = args.max_evals
    if args.popsize is not None:
        kwargs["popsize"] = args.popsize
    result = identify(rec.t, rec.u, rec.y, method=args.method, fixed=fixed or None,
                      bounds=bounds or None, initial=initial or None, seed=args.seed,
                      offset=not args.no_offset, h0=not args.no_h0, polish=not args.no_polish,
                      progress=progress, **kwargs)
    print(result.fit_report())
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result.to_dict(), fh, indent=2, allow_nan=False)
            fh.write("\n")
    if args.plot:
        _plot(args.plot, rec.t, rec.u, rec.y, result.simulate(rec.t, rec.u), result)
    return 0


def _load_params_json(path):
    with open(path, encoding="utf-8") as fh:
        try:
            data = json.load(fh)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from None
    if isinstance(data, dict) and isinstance(data.get("params"), dict):
        data = data["params"]
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object of parameters")
    return data


def _cmd_synth(args):
    base = PZS001.as_dict()
    if args.params_json:
        base.update(BoucWenParams.from_dict(_load_params_json(args.params_json)).as_dict())
    base.update(_parse_assignments(args.param, "--param", names=tuple(base)))
    params = BoucWenParams(**base)
    data = synthetic_data(params, duration=args.duration, dt=args.dt, kind=args.excitation,
                          amplitude=args.amplitude, frequency=args.frequency, noise=args.noise,
                          offset=args.offset, h0=args.h0, seed=args.seed)
    comment = ("synthetic piezo_control record: " + json.dumps(
        {"params": params.as_dict(), "noise": args.noise, "offset": args.offset, "h0": args.h0,
         "excitation": args.excitation, "seed": args.seed}))
    out_dir = os.path.dirname(os.path.abspath(args.output))
    if not os.path.isdir(out_dir):
        raise OSError(f"output directory does not exist: {out_dir}")
    write_csv(args.output, data.t, data.u, data.y, header_comment=comment)
    print(f"wrote {data.t.size} samples to {args.output} (noise std {args.noise:g} µm, "
          f"rms signal {float(np.sqrt(np.mean(data.y_true**2))):.4g} µm)")
    return 0


def register(subparsers):
    """Add the ``identify`` and ``synth`` sub-commands."""
    p = subparsers.add_parser(
        "identify", help="identify Bouc-Wen parameters from a t,u,y record (objective (3))",
        description="Fit the Bouc-Wen model (1)-(2) to a measured record by minimising the mean "
        "squared error (3). K is held fixed unless bounded (only M/K and B/K are identifiable); "
        "the sensor offset and the initial hysteresis state h0 are fitted by default.")
    p.add_argument("data", help="CSV file with header t,u,y (s, V, µm), or the SmartHysteresis "
                   "format")
    p.add_argument("--format", choices=("auto", "csv", "smarthysteresis"), default="auto")
    p.add_argument("--method", choices=("ade-jaya", "de", "least_squares"), default="ade-jaya")
    p.add_argument("--fix", action="append", metavar="NAME=VALUE",
                   help="hold a parameter fixed (repeatable), e.g. --fix K=58.88")
    p.add_argument("--bound", action="append", metavar="NAME=LOW:HIGH",
                   help="search bounds of a parameter (repeatable)")
    p.add_argument("--initial", action="append", metavar="NAME=VALUE",
                   help="start value (repeatable); the start of --method least_squares")
    p.add_argument("--no-offset", action="store_true", help="do not fit a sensor offset")
    p.add_argument("--no-h0", action="store_true", help="start with h0 = 0 instead of fitting it")
    p.add_argument("--no-polish", action="store_true", help="skip the local least-squares polish")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--max-evals", type=int, default=None, help="budget of model evaluations")
    p.add_argument("--popsize", type=int, default=None)
    p.add_argument("--t-start", type=float, default=None, help="use samples with t >= T_START")
    p.add_argument("--t-stop", type=float, default=None, help="use samples with t < T_STOP")
    p.add_argument("--json", metavar="OUT", help="write params, offset, h0, mse, rmse, ... as JSON")
    p.add_argument("--plot", metavar="FIT.png", help="plot measured vs model and the loop")
    prog = p.add_mutually_exclusive_group()
    prog.add_argument("--progress", dest="progress", action="store_true", default=None,
                      help="print progress to stderr (default: when stderr is a terminal)")
    prog.add_argument("--no-progress", dest="progress", action="store_false")
    p.set_defaults(func=_cmd_identify)

    s = subparsers.add_parser(
        "synth", help="write a synthetic t,u,y record from a parameter set, with noise",
        description="Simulate the exact sampled Bouc-Wen model for an excitation and write the "
        "record as CSV (header t,u,y); the true parameters go in a '#' comment line.")
    s.add_argument("output", help="CSV file to write")
    s.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="a model parameter (repeatable); others default to PZS001")
    s.add_argument("--params-json", metavar="FILE",
                   help="JSON with the seven parameters (or an identify --json output)")
    s.add_argument("--excitation", choices=EXCITATIONS, default="mixed")
    s.add_argument("--duration", type=float, default=10.0, help="s (default 10)")
    s.add_argument("--dt", type=float, default=5e-4, help="sampling period, s (default 5e-4)")
    s.add_argument("--amplitude", type=float, default=100.0, help="peak voltage, V")
    s.add_argument("--frequency", type=float, default=1.0, help="sweep frequency, Hz")
    s.add_argument("--noise", type=float, default=0.0, help="noise standard deviation, µm")
    s.add_argument("--offset", type=float, default=0.0, help="sensor offset, µm")
    s.add_argument("--h0", type=float, default=0.0, help="initial hysteresis state, µm")
    s.add_argument("--seed", type=int, default=None)
    s.set_defaults(func=_cmd_synth)
