"""``piezo-control compare``: the ETSMC against periodic SMC, boundary-layer SMC, PID + inverse.

Runs :func:`piezo_control.compare` on one reference and prints the tables (tracking, then
chattering and offset); ``--json FILE`` writes them keyed by stable machine names
(:data:`KEYS`, then ``etsmc_<NAME>`` and ``etsmc_<NAME>_sampled`` for each ``--design``),
each row also giving its display ``label``; ``--plot [FILE]`` writes the figure of
:meth:`piezo_control.Comparison.plot`.
"""

from __future__ import annotations

from ._common import (
    CONTROLLER_OPTIONS,
    SIMULATED_ROWS,
    HelpFormatter,
    actuator_from_args,
    add_actuator_options,
    add_controller_options,
    add_dt_option,
    add_horizon_option,
    add_json_option,
    add_model_option,
    add_plant_options,
    add_reference_options,
    check_dt_horizon,
    controller_from_args,
    model_from_args,
    number,
    plant_from_args,
    positive,
    reference_from_args,
    write_json,
)

__all__ = ["register", "KEYS", "DEFAULT_HORIZON", "parse_design"]

#: Default horizon, s: the paper's 15 s, long enough for its 7.9 s settling (2 % band).
DEFAULT_HORIZON = 15.0
#: The controllers compared, by machine key, in the order of the table: the keys of
#: :data:`piezo_control.compare.CONTROLLERS` (a test holds them equal), written out so that
#: ``--help`` does not import the simulations.
KEYS = ("etsmc", "etsmc_sampled", "periodic_smc", "boundary_layer_smc", "pid_inverse")
#: Settings a ``--design`` may give: the numeric ETSMC settings, and its law and rule.
_SETTINGS = tuple(name for name, _, _ in CONTROLLER_OPTIONS)
_SETTING_NAMES_TEXT = ("law", "rule")


def register(subparsers):
    """Add the ``compare`` sub-command."""
    q = subparsers.add_parser(
        "compare", formatter_class=HelpFormatter,
        help="compare the ETSMC with periodic SMC, boundary-layer SMC and PID + inverse",
        description="Run the ETSMC (exact and sampled trigger), any extra ETSMC designs and "
        "the baselines on one reference; print RMSE, max error, settling time, control "
        "updates and total variation of u, then the long-run bias, limit cycles, switching "
        "and update rates and |du| per second. --json keys: " + ", ".join(KEYS) +
        ", etsmc_NAME, etsmc_NAME_sampled.",
    )
    add_reference_options(q)
    add_horizon_option(q, DEFAULT_HORIZON, " (the paper's 15 s: its settling takes 7.9 s)")
    add_dt_option(q, 1e-4, "sampling period of the sampled controllers and the evaluation "
                  "grid")
    q.add_argument("--phi", type=positive(), default=None, metavar="W",
                   help="boundary-layer width of the boundary-layer SMC (default: mu/L)")
    q.add_argument("--window", type=positive(hi=1e6), default=1.0, metavar="S",
                   help="final window of the bias and limit-cycle metrics, s")
    q.add_argument("--design", action="append", default=[], metavar="NAME:K=V,...",
                   help="an extra ETSMC design, e.g. robust:c1=40,Ks=120,sigma=0.5,mu=10,L=5 "
                   "(settings " + ", ".join(_SETTINGS + _SETTING_NAMES_TEXT) + "; the ones "
                   "not given are those of --c1 ... --L); repeatable")
    q.add_argument("--plot", nargs="?", const="compare.png", default=None, metavar="FILE",
                   help="also write the figure (x̃1, log |x̃1|, u, updates, bias) to FILE "
                   "(default name: compare.png)")
    add_plant_options(q)
    add_model_option(q)
    add_actuator_options(q)
    add_controller_options(q)
    add_json_option(q)
    q.set_defaults(func=run)
    return q


def parse_design(text, base):
    """``NAME:K=V,...`` as ``(name, ETSMC)``; the settings not given are ``base``'s.

    Raises
    ------
    ValueError
        If the text is malformed, a setting is unknown, given twice or not a number, or
        the design is invalid; the message quotes the option.
    """
    opt = f"--design {text!r}"
    name, sep, items = text.partition(":")
    if not sep or not name:
        raise ValueError(f"{opt}: expected NAME:K=V,... (e.g. robust:c1=40,Ks=120)")
    changes = {}
    for item in filter(None, (i.strip() for i in items.split(","))):
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or key not in _SETTINGS + _SETTING_NAMES_TEXT:
            raise ValueError(f"{opt}: expected K=V with K one of "
                             f"{', '.join(_SETTINGS + _SETTING_NAMES_TEXT)}, got {item!r}")
        if key in changes:
            raise ValueError(f"{opt}: {key} given twice")
        changes[key] = value.strip() if key in _SETTING_NAMES_TEXT else number(value, opt)
    try:
        return name, base.replace(**changes)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{opt}: {exc}") from None


def run(args):
    """Run the comparison; return the exit status."""
    from .._validate import n_samples

    check_dt_horizon(args.dt, args.horizon)
    params = plant_from_args(args)
    model = model_from_args(args, params)
    actuator = actuator_from_args(args)
    controller = controller_from_args(args)
    designs = {}
    for text in args.design:
        name, design = parse_design(text, controller)
        if name in designs:
            raise ValueError(f"--design: the name {name!r} is given twice")
        designs[name] = design
    n_runs = len(KEYS) + 2 * len(designs)
    n_samples(args.horizon, args.dt, rows=SIMULATED_ROWS * n_runs)
    reference = reference_from_args(args)

    from ..compare import compare

    cmp = compare(reference, args.horizon, params=params, model=model, actuator=actuator,
                  controller=controller, dt=args.dt, phi=args.phi, include=KEYS,
                  designs=designs, window=args.window)
    print(cmp)
    if args.json:
        write_json(args.json, cmp.as_dict())
    if args.plot:
        _save_plot(cmp, args.plot)
        print(f"figure: {args.plot}")
    return 0


def _save_plot(cmp, path):
    """Write the comparison figure to ``path`` atomically (its folder created if needed)."""
    from pathlib import Path

    import matplotlib

    matplotlib.use("Agg")  # files only: never needs a display
    import matplotlib.pyplot as plt

    from .._io import atomic_savefig

    Path(path).absolute().parent.mkdir(parents=True, exist_ok=True)
    fig = cmp.plot()
    try:
        atomic_savefig(fig, path, dpi=120)
    finally:
        plt.close(fig)
