"""``piezo-control compare``: the ETSMC against periodic SMC, boundary-layer SMC, PID + inverse.

Runs :func:`piezo_control.baselines.compare` on one reference and prints the table;
``--json FILE`` writes it keyed by stable machine names (:data:`KEYS`), each row also
giving its display ``label``.
"""

from __future__ import annotations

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

__all__ = ["register", "KEYS", "machine_key", "DEFAULT_HORIZON"]

#: Default horizon, s: the paper's 15 s, long enough for its 7.9 s settling (2 % band).
DEFAULT_HORIZON = 15.0
#: The controllers compared, by machine key, in the order of the table.
KEYS = ("etsmc", "etsmc_sampled", "periodic_smc", "boundary_layer_smc", "pid_inverse")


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


def machine_key(label):
    """The stable key of a controller's display label in :class:`~piezo_control.Comparison`.

    Examples
    --------
    >>> machine_key("PID + inverse"), machine_key("ETSMC (checked every 0.0001 s)")
    ('pid_inverse', 'etsmc_sampled')
    """
    from ..baselines import BoundaryLayerSMC, PeriodicSMC, PIDInverse

    fixed = {PeriodicSMC.name: "periodic_smc", BoundaryLayerSMC.name: "boundary_layer_smc",
             PIDInverse.name: "pid_inverse"}
    if label in fixed:
        return fixed[label]
    if label.startswith("ETSMC (exact"):
        return "etsmc"
    if label.startswith("ETSMC (checked"):
        return "etsmc_sampled"
    return "_".join("".join(ch if ch.isalnum() else " " for ch in label.lower()).split())


def as_json(cmp):
    """``Comparison.as_dict()`` with ``controllers`` keyed by :func:`machine_key`."""
    data = cmp.as_dict()
    rows = {}
    for label, row in data["controllers"].items():
        rows[machine_key(label)] = {"label": label, **row}
    data["controllers"] = rows
    return data


def run(args):
    """Run the comparison; return the exit status."""
    from .._validate import n_samples

    check_dt_horizon(args.dt, args.horizon)
    n_samples(args.horizon, args.dt, rows=SIMULATED_ROWS * len(KEYS))
    params = plant_from_args(args)
    controller = controller_from_args(args)
    reference = reference_from_args(args)

    from ..baselines import compare

    cmp = compare(reference, args.horizon, params=params, controller=controller, dt=args.dt,
                  phi=args.phi, include=KEYS)
    print(cmp)
    if args.json:
        write_json(args.json, as_json(cmp))
    return 0
