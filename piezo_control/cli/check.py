"""``piezo-control check``: an ETSMC design against Theorems 2–3 and a simulation.

Evaluates the conditions with :func:`piezo_control.analysis.check_etsmc` and prints them as
a table; ``--json FILE`` also writes them (atomically). ``--strict`` makes a failed check
exit with status 1.
"""

from __future__ import annotations

from ._common import (
    HelpFormatter,
    add_controller_options,
    add_horizon_option,
    add_json_option,
    add_plant_options,
    add_reference_options,
    controller_from_args,
    plant_from_args,
    reference_from_args,
    write_json,
)

__all__ = ["register", "DEFAULT_HORIZON", "MAX_HORIZON"]

#: Default horizon, s: the paper's 15 s, long enough for its 7.9 s settling (2 % band).
DEFAULT_HORIZON = 15.0
#: Longest horizon, s (the exact continuous trigger fires every ~0.1 ms).
MAX_HORIZON = 1e4


def register(subparsers):
    """Add the ``check`` sub-command."""
    p = subparsers.add_parser(
        "check", formatter_class=HelpFormatter,
        help="check an ETSMC design against Theorems 2-3 and a simulation",
        description="Evaluate Ks > mu (16), L against the Lipschitz constant of f, the band "
        "(20), the inter-event bound (22), Zeno-freeness and the sliding condition under the "
        "hold, for the plant and the given design, on an exact continuous-trigger run.",
    )
    add_reference_options(p)
    add_horizon_option(p, DEFAULT_HORIZON, " (the paper's 15 s: its settling takes 7.9 s)",
                       hi=MAX_HORIZON)
    add_plant_options(p)
    add_controller_options(p)
    add_json_option(p)
    p.add_argument("--strict", action="store_true",
                   help="exit with status 1 when a check fails")
    p.set_defaults(func=run)
    return p


def run(args):
    """Run the checks; return the exit status."""
    params = plant_from_args(args)
    controller = controller_from_args(args)
    reference = reference_from_args(args)

    from ..analysis import check_etsmc

    rep = check_etsmc(params, controller, reference, args.horizon)
    print(rep)
    if args.json:
        write_json(args.json, rep.as_dict())
    return 1 if (args.strict and not rep.passed) else 0
