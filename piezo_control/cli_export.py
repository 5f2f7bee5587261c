"""``piezo-control export-c``: write the sampled ETSMC as C99 code for a controller board.

Writes ``NAME.h`` and ``NAME.c`` (and ``NAME_test.c`` with ``--harness``) into ``--dir``
with :func:`piezo_control.export.export_c`; see the docs page "Running the ETSMC on your
controller board".
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from .export import PRECISIONS, export_c
from .params import ETSMC, PZS001, Actuator, BoucWenParams

__all__ = ["register", "run"]

_DEFAULT = ETSMC()


def register(subparsers):
    """Add the ``export-c`` sub-command to the ``piezo-control`` parser."""
    p = subparsers.add_parser(
        "export-c",
        help="write the ETSMC controller as C99 code (NAME.h, NAME.c, optional test harness)",
        description="Generate plain C99 code of the sampled event-triggered sliding-mode "
        "controller (14) with trigger (21), identical to the toolbox's simulation "
        "(simulate(..., trigger='periodic')).",
    )
    p.add_argument("--dir", default=".", metavar="DIR",
                   help="output directory, created if needed (default: .)")
    p.add_argument("--name", default="etsmc",
                   help="prefix of the files and C names (default: etsmc)")
    p.add_argument("--dt", type=float, default=1e-4, metavar="S",
                   help="sampling period in s (default: 1e-4, a 10 kHz loop)")
    p.add_argument("--precision", choices=PRECISIONS, default="double",
                   help="arithmetic of the controller (default: double)")
    p.add_argument("--harness", action="store_true",
                   help="also write NAME_test.c, a closed-loop test printing CSV")
    g = p.add_argument_group("controller (ETSMC); defaults: the paper's Section IV")
    g.add_argument("--c1", type=float, default=_DEFAULT.c1, help="sliding-surface slope (7)")
    g.add_argument("--Ks", type=float, default=_DEFAULT.Ks, help="switching gain of (14)")
    g.add_argument("--sigma", type=float, default=_DEFAULT.sigma,
                   help="trigger parameter sigma of (21), in (0, 1)")
    g.add_argument("--mu", type=float, default=_DEFAULT.mu, help="trigger parameter mu of (21)")
    g.add_argument("--L", type=float, default=_DEFAULT.L, help="Lipschitz constant of (21)")
    m = p.add_argument_group("model and amplifier")
    m.add_argument("--model-json", metavar="PATH",
                   help="JSON with the model parameters M, B, K, P, alpha, beta, gamma "
                   "(flat, or under 'parameters' as in model.json); default: PZS001")
    m.add_argument("--u-min", type=float, default=-math.inf, metavar="V",
                   help="lower voltage limit (default: none)")
    m.add_argument("--u-max", type=float, default=math.inf, metavar="V",
                   help="upper voltage limit (default: none)")
    p.set_defaults(func=run)
    return p


def _load_model(path) -> BoucWenParams:
    if path is None:
        return PZS001
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"--model-json {path}: not valid JSON ({exc})") from None
    if isinstance(data, dict) and isinstance(data.get("parameters"), dict):
        data = data["parameters"]
    if not isinstance(data, dict):
        raise ValueError(f"--model-json {path}: expected a JSON object with the fields "
                         "M, B, K, P, alpha, beta, gamma")
    return BoucWenParams.from_dict(data)


def run(args) -> int:
    """Run ``export-c`` with parsed arguments; returns the exit status (0)."""
    controller = ETSMC(c1=args.c1, Ks=args.Ks, sigma=args.sigma, mu=args.mu, L=args.L)
    model = _load_model(args.model_json)
    actuator = None
    if math.isfinite(args.u_min) or math.isfinite(args.u_max):
        actuator = Actuator(u_min=args.u_min, u_max=args.u_max)
    directory = Path(args.dir)
    directory.mkdir(parents=True, exist_ok=True)
    out = export_c(controller, model, dt=args.dt, directory=directory, name=args.name,
                   precision=args.precision, actuator=actuator, harness=args.harness)
    for path in out.paths:
        print(f"wrote {path}")
    return 0
