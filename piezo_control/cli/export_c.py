"""``piezo-control export-c``: the sampled ETSMC as plain C99 code.

Writes ``NAME.h`` and ``NAME.c`` (and, with ``--harness``, ``NAME_test.c``, a closed-loop
test printing CSV) with :func:`piezo_control.export.ccode.export_c` of the design
(``--design FILE``, or the paper's ETSMC on the PZS001 at 10 kHz, with every design option
overriding it); the generated controller is the one :func:`piezo_control.simulate` runs
for that design. The sensor's velocity estimator (``--velocity``, ``--observer``,
including the disturbance observer) goes into the generated controller: the code is then
fed the measured position only. The harness simulates the design's model unless
``--stage FILE`` is given, and says which. Earlier options kept for one release:
``--params-json`` (the harness's stage, and the model unless ``--model``/``--design``
gives one) and ``--model-json`` (``--model``).
"""

from __future__ import annotations

from pathlib import Path

from . import _design as dsg
from ._common import HelpFormatter, positive

__all__ = ["register", "run"]


#: :data:`piezo_control.export.ccode.PRECISIONS`, written out so that ``--help`` does not import
#: the code generator (a test holds them equal).
PRECISIONS = ("double", "float")


def register(subparsers):
    """Add the ``export-c`` sub-command."""
    p = subparsers.add_parser(
        "export-c", formatter_class=HelpFormatter,
        help="write the ETSMC controller as C99 code (NAME.h, NAME.c, optional test harness)",
        description="Generate plain C99 code of the sampled event-triggered sliding-mode "
        "controller (14) with trigger (21) of a design (--design FILE, e.g. written by "
        "'identify --json', or the paper's ETSMC on the PZS001 at 10 kHz; every option "
        "overrides it and says so), identical to the toolbox's simulation of that design, "
        "with its sensor's velocity estimator. The harness simulates the design's model "
        "unless --stage FILE is given. Earlier options: --model-json (--model), "
        "--params-json (the harness's stage, and the model unless --model or --design "
        "gives one).",
    )
    p.add_argument("--dir", default=".", metavar="DIR",
                   help="output directory, created if needed")
    p.add_argument("--name", default="etsmc", help="prefix of the files and C names")
    p.add_argument("--precision", choices=PRECISIONS, default="double",
                   help="arithmetic of the controller")
    p.add_argument("--harness", action="store_true",
                   help="also write NAME_test.c, a closed-loop test printing CSV (it "
                   "simulates the design's model, or --stage FILE)")
    dsg.add_design_options(p, legacy_params="stage", spec=False, disturbance=False)
    p.add_argument("--levant-L", type=positive(), default=None, metavar="UM_S2",
                   help="bound on |yddot| of the Levant differentiator of --velocity levant, "
                   "µm/s² (default: the design's, else from the model and a 150 V range)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    """Run ``export-c`` with parsed arguments; returns the exit status (0)."""
    from ..design import Design
    from ..export.ccode import check_name, export_c, exportable

    check_name(args.name)          # before the directory is made: nothing written if refused
    chosen = dsg.design_from_args(args, base=Design())
    d = chosen.design
    if args.levant_L is not None:
        if d.sensor is None or d.sensor.velocity != "levant":
            raise ValueError(f"--levant-L is only used with --velocity levant, got --velocity "
                             f"{'exact' if d.sensor is None else d.sensor.velocity}")
        d = chosen.design = d.replace(sensor=d.sensor.replace(levant_L=args.levant_L))
    if d.trigger != "periodic":
        raise ValueError("export-c generates the controller run at a sampling period: the "
                         "design has --trigger continuous; give --trigger periodic --dt DT")
    kind = exportable(d.controller, d.sensor)  # refuses what has no C generator, first
    directory = Path(args.dir)
    dsg.announce(chosen)
    print(f"  generates:   {kind} (NAME_step every dt = {d.dt:g} s)")
    if args.harness:
        which = f"--stage {chosen.stage_label}" if chosen.stage_label else \
            "the design's model"
        print(f"  harness:     simulates {which}" + ("" if chosen.stage == d.model else
                                                     " (not the controller's model)"))
    notes = []
    if d.actuator is not None and d.actuator.tau is not None:
        notes.append(f"the amplifier lag tau = {d.actuator.tau:g} s is the amplifier's: not "
                     "in the controller" + (", nor in the harness" if args.harness else ""))
    if d.sensor is not None and d.sensor.noise_std > 0 and args.harness:
        notes.append("the harness simulates no sensor noise")
    if d.disturbance is not None:
        notes.append("the disturbance is not generated (the harness simulates none)")
    for n in notes:
        print(f"  note:        {n}")
    directory.mkdir(parents=True, exist_ok=True)
    out = export_c(d, directory, name=args.name, precision=args.precision,
                   harness=args.harness, stage=chosen.stage)
    for path in out.paths:
        print(f"wrote {path}")
    return 0
