"""``piezo-control check`` and ``piezo-control compare``.

``check`` evaluates the conditions of Theorems 2–3 for a design
(:func:`piezo_control.analysis.check_etsmc`) and prints them as a table; ``--json FILE``
also writes them. ``compare`` runs the ETSMC and the baselines on one reference
(:func:`piezo_control.compare`). User errors raise ``ValueError`` (one line,
exit status 2).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from ._validate import positive_text

__all__ = ["register"]


_positive = positive_text


def _add_common(p):
    p.add_argument("--reference", choices=("step", "sine"), default="step",
                   help="reference trajectory (default: step)")
    p.add_argument("--amplitude", default="1", help="step height / sine amplitude in µm "
                   "(default: 1)")
    p.add_argument("--omega", default="1", help="sine frequency in rad/s (default: 1)")
    p.add_argument("--horizon", default=None, metavar="T", help="simulated time in s")
    for name, default in (("c1", 0.5), ("Ks", 8.0), ("sigma", 0.1), ("mu", 0.1), ("L", 10.0)):
        p.add_argument(f"--{name}", default=str(default),
                       help=f"ETSMC setting {name} (default: {default:g}, the paper's)")
    p.add_argument("--json", default=None, metavar="FILE", help="also write the result as JSON")


def register(subparsers):
    """Add the ``check`` and ``compare`` sub-commands."""
    p = subparsers.add_parser(
        "check",
        help="check an ETSMC design against Theorems 2-3 and a simulation",
        description="Evaluate Ks > mu (16), L against the Lipschitz constant of f, the band "
        "(20), the inter-event bound (22), Zeno-freeness and the sliding condition under the "
        "hold, for the PZS001 plant and the given design.",
    )
    _add_common(p)
    p.add_argument("--strict", action="store_true",
                   help="exit with status 1 when a check fails")
    p.set_defaults(func=_run_check)

    q = subparsers.add_parser(
        "compare",
        help="compare the ETSMC with periodic SMC, boundary-layer SMC and PID + inverse",
        description="Run the ETSMC (exact and sampled trigger) and the baselines on one "
        "reference; print RMSE, max error, settling time, control updates and total "
        "variation of u.",
    )
    _add_common(q)
    q.add_argument("--dt", default="1e-4", help="sampling period of the sampled controllers "
                   "in s (default: 1e-4)")
    q.add_argument("--phi", default=None, help="boundary-layer width (default: mu/L)")
    q.set_defaults(func=_run_compare)


def _setup(args, default_T):
    from .params import ETSMC
    from .reference import Sine, Step

    amp = _finite(args.amplitude, "--amplitude")
    if amp == 0:
        raise ValueError("--amplitude must be non-zero")
    if args.reference == "step":
        ref = Step(amp)
    else:
        ref = Sine(amp, _positive(args.omega))
    T = default_T if args.horizon is None else _positive(args.horizon)
    vals = {}
    for name in ("c1", "Ks", "sigma", "mu", "L"):
        vals[name] = _positive(getattr(args, name))
    return ref, T, ETSMC(**vals)


def _finite(text, name):
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{name} must be a number, got {text!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {text!r}")
    return v


def _write_json(path, data):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")


def _run_check(args):
    from .analysis import check_etsmc
    from .params import PZS001

    ref, T, c = _setup(args, 2.0)
    rep = check_etsmc(PZS001, c, ref, T)
    print(rep)
    if args.json:
        _write_json(args.json, rep.as_dict())
    return 1 if (args.strict and not rep.passed) else 0


def _run_compare(args):
    from .compare import compare
    from .params import PZS001

    ref, T, c = _setup(args, 1.0)
    dt = _positive(args.dt)
    if dt > T:
        raise ValueError(f"--dt ({dt:g}) must not exceed --horizon ({T:g})")
    phi = None if args.phi is None else _positive(args.phi)
    cmp = compare(ref, T, params=PZS001, controller=c, dt=dt, phi=phi)
    print(cmp)
    if args.json:
        _write_json(args.json, cmp.as_dict())
    return 0
