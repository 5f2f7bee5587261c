"""``piezo-control check``: an ETSMC design against Theorems 2–3 and a simulation.

Evaluates the conditions with :func:`piezo_control.analysis.theorems.check_etsmc` and prints them as
a table; ``--json FILE`` also writes them (atomically). ``--strict`` makes a failed check
exit with status 1.
"""

from __future__ import annotations

from . import _design as dsg
from ._common import (
    HelpFormatter,
    add_horizon_option,
    add_json_option,
    add_reference_options,
    reference_from_args,
    write_json,
)

__all__ = ["register", "DEFAULT_HORIZON", "MAX_HORIZON"]

#: Default horizon, s: the paper's 15 s, long enough for its 7.9 s settling (2 % band).
DEFAULT_HORIZON = 15.0
#: Longest horizon, s (the exact continuous trigger fires every ~0.1 ms).
MAX_HORIZON = 1e4
#: What the check leaves out of a design, said on stdout when the design has it.
NOT_CHECKED = ("Theorems 2-3 are about the exact trigger (21) on an ideal amplifier with "
               "exact y and ydot: the check runs them; the design's {what} are not used "
               "(run 'simulate --design' for them)")


def register(subparsers):
    """Add the ``check`` sub-command."""
    p = subparsers.add_parser(
        "check", formatter_class=HelpFormatter,
        help="check an ETSMC design against Theorems 2-3 and a simulation",
        description="Evaluate Ks > mu (16), L against the Lipschitz constant of f, the band "
        "(20), the inter-event bound (22), Zeno-freeness and the sliding condition under the "
        "hold, for the given design (--design FILE, or the paper's ETSMC on the PZS001) on "
        "the stage (--stage FILE; default: the design's model), on an exact "
        "continuous-trigger run. --params-json FILE is the earlier name of --model.",
    )
    add_reference_options(p)
    add_horizon_option(p, DEFAULT_HORIZON, " (the paper's 15 s: its settling takes 7.9 s)",
                       hi=MAX_HORIZON)
    dsg.add_design_options(p, legacy_params="model", spec=False, sampling=False,
                           disturbance=False)
    add_json_option(p)
    p.add_argument("--strict", action="store_true",
                   help="exit with status 1 when a check fails")
    p.set_defaults(func=run)
    return p


def run(args):
    """Run the checks; return the exit status."""
    from ..design import Design

    chosen = dsg.design_from_args(args, base=Design(trigger="continuous", dt=None))
    d = chosen.design
    reference = reference_from_args(args)

    from ..analysis.theorems import check_etsmc

    dsg.announce(chosen)
    unused = [what for what, on in (("sampling", d.trigger != "continuous"),
                                    ("actuator", d.actuator is not None),
                                    ("sensor", d.sensor is not None),
                                    ("disturbance", d.disturbance is not None)) if on]
    if unused:
        print("  note:        " + NOT_CHECKED.format(what=", ".join(unused)))
    rep = check_etsmc(d, reference, args.horizon, stage=chosen.stage)
    print(rep)
    if args.json:
        write_json(args.json, rep.as_dict())
    return 1 if (args.strict and not rep.passed) else 0
