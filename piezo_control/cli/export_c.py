"""``piezo-control export-c``: the sampled ETSMC as plain C99 code.

Writes ``NAME.h`` and ``NAME.c`` (and, with ``--harness``, ``NAME_test.c``, a closed-loop
test printing CSV) with :func:`piezo_control.export.export_c`; the generated controller is
the one :func:`piezo_control.simulate` runs with ``trigger="periodic"``. ``--velocity``
puts a velocity estimator into the generated controller (the ``sensor=`` of
:func:`~piezo_control.export.export_c`): the code is then fed the measured position only.
"""

from __future__ import annotations

from pathlib import Path

from ._common import (
    HelpFormatter,
    actuator_from_args,
    add_actuator_options,
    add_controller_options,
    add_dt_option,
    add_model_option,
    add_plant_options,
    controller_from_args,
    model_from_args,
    plant_from_args,
    positive,
    real,
)

__all__ = ["register", "run"]


def register(subparsers):
    """Add the ``export-c`` sub-command."""
    from ..export import PRECISIONS

    p = subparsers.add_parser(
        "export-c", formatter_class=HelpFormatter,
        help="write the ETSMC controller as C99 code (NAME.h, NAME.c, optional test harness)",
        description="Generate plain C99 code of the sampled event-triggered sliding-mode "
        "controller (14) with trigger (21), identical to the toolbox's simulation "
        "(simulate(..., trigger='periodic')).",
    )
    p.add_argument("--dir", default=".", metavar="DIR",
                   help="output directory, created if needed")
    p.add_argument("--name", default="etsmc", help="prefix of the files and C names")
    add_dt_option(p, 1e-4, "sampling period of the controller (1e-4: a 10 kHz loop)")
    p.add_argument("--precision", choices=PRECISIONS, default="double",
                   help="arithmetic of the controller")
    p.add_argument("--harness", action="store_true",
                   help="also write NAME_test.c, a closed-loop test printing CSV")
    add_controller_options(p)
    add_plant_options(p)
    add_model_option(p)
    add_actuator_options(p)
    from ..sensing import VELOCITY_METHODS

    g = p.add_argument_group("sensing (velocity estimated in the controller)")
    g.add_argument("--velocity", choices=VELOCITY_METHODS, default="exact",
                   help="how the controller gets ydot: 'exact' takes it as an input; the others "
                   "estimate it from the measured y (the ydot argument is then ignored)")
    g.add_argument("--levant-L", type=positive(), default=None, metavar="UM_S2",
                   help="bound on |yddot| of the Levant differentiator, µm/s² (default: "
                   "from the model and a 150 V range)")
    g.add_argument("--noise-std", type=real(0.0, 1e6), default=0.0, metavar="UM",
                   help="position noise std of the sensor, µm (for the Kalman observer's "
                   "design; the code does not add noise)")
    g.add_argument("--quantum", type=real(0.0, 1e6), default=0.0, metavar="UM",
                   help="resolution of the position converter, µm (Kalman design and "
                   "harness; the controller does not quantise)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run ``export-c`` with parsed arguments; returns the exit status (0)."""
    from ..export import export_c

    plant = plant_from_args(args)
    model = model_from_args(args, plant)
    directory = Path(args.dir)
    directory.mkdir(parents=True, exist_ok=True)
    from ..sensing import Sensor

    if args.levant_L is not None and args.velocity != "levant":
        raise ValueError(f"--levant-L is only used with --velocity levant, got --velocity "
                         f"{args.velocity}")
    sensor = None
    if args.velocity != "exact" or args.quantum > 0.0:
        # with --velocity exact, --quantum only gives the harness its position converter
        sensor = Sensor(noise_std=args.noise_std, quantum=args.quantum,
                        velocity=args.velocity, levant_L=args.levant_L)
    out = export_c(controller_from_args(args), model, dt=args.dt, directory=directory,
                   name=args.name, precision=args.precision, actuator=actuator_from_args(args),
                   harness=args.harness, stage=plant, sensor=sensor)
    for path in out.paths:
        print(f"wrote {path}")
    return 0
