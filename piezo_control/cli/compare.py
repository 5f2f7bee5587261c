"""``piezo-control compare``: the ETSMC against periodic SMC, boundary-layer SMC, PID + inverse.

Runs :func:`piezo_control.compare` on one reference and prints the table;
``--json FILE`` writes it keyed by stable machine names (:data:`KEYS`), each row also
giving its display ``label``.
"""

from __future__ import annotations

from ..compare import CONTROLLERS
from ._common import (
    SIMULATED_ROWS,
    HelpFormatter,
    add_controller_options,
    add_dt_option,
    add_horizon_option,
    add_json_option,
    add_plant_options,
    add_reference_options,
    check_dt_horizon,
    controller_from_args,
    plant_from_args,
    positive,
    reference_from_args,
    write_json,
)

__all__ = ["register", "KEYS", "DEFAULT_HORIZON"]

#: Default horizon, s: the paper's 15 s, long enough for its 7.9 s settling (2 % band).
DEFAULT_HORIZON = 15.0
#: The controllers compared, by machine key, in the order of the table.
KEYS = tuple(CONTROLLERS)


def register(subparsers):
    """Add the ``compare`` sub-command."""
    q = subparsers.add_parser(
        "compare", formatter_class=HelpFormatter,
        help="compare the ETSMC with periodic SMC, boundary-layer SMC and PID + inverse",
        description="Run the ETSMC (exact and sampled trigger) and the baselines on one "
        "reference; print RMSE, max error, settling time, control updates and total "
        "variation of u. --json keys: " + ", ".join(KEYS) + ".",
    )
    add_reference_options(q)
    add_horizon_option(q, DEFAULT_HORIZON, " (the paper's 15 s: its settling takes 7.9 s)")
    add_dt_option(q, 1e-4, "sampling period of the sampled controllers and the evaluation "
                  "grid")
    q.add_argument("--phi", type=positive(), default=None, metavar="W",
                   help="boundary-layer width of the boundary-layer SMC (default: mu/L)")
    add_plant_options(q)
    add_controller_options(q)
    add_json_option(q)
    q.set_defaults(func=run)
    return q


def run(args):
    """Run the comparison; return the exit status."""
    from .._validate import n_samples

    check_dt_horizon(args.dt, args.horizon)
    n_samples(args.horizon, args.dt, rows=SIMULATED_ROWS * len(KEYS))
    params = plant_from_args(args)
    controller = controller_from_args(args)
    reference = reference_from_args(args)

    from ..compare import compare

    cmp = compare(reference, args.horizon, params=params, controller=controller, dt=args.dt,
                  phi=args.phi, include=KEYS)
    print(cmp)
    if args.json:
        write_json(args.json, cmp.as_dict())
    return 0
