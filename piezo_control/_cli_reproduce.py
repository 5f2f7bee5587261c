"""``piezo-control reproduce``: the paper's Section IV, side by side with what it printed."""

from __future__ import annotations

from ._validate import positive_text

_positive = positive_text


def register(subparsers):
    p = subparsers.add_parser(
        "reproduce",
        help="run the paper's two simulation cases; write fig1-4.png, metrics.json, report.md",
        description="Reproduce Section IV of the ETSMC paper (step and sine cases, exact and "
        "periodic triggering) and write the figures, metrics.json and report.md.",
    )
    p.add_argument("--out", default="results", help="output directory (default: results/)")
    p.add_argument("--horizon", type=str, default="15", metavar="T",
                   help="simulated time in s (default: 15, as in the paper)")
    p.add_argument("--dt", type=str, default="1e-4",
                   help="sampling period of the periodic trigger in s (default: 1e-4)")
    p.add_argument("--quiet", action="store_true", help="do not print progress")
    p.set_defaults(func=_run)


def _run(args):
    from .reproduce import reproduce

    T = _positive(args.horizon)
    dt = _positive(args.dt)
    if dt > T:
        raise ValueError(f"--dt ({dt:g}) must not exceed --horizon ({T:g})")
    if T < 0.01:
        raise ValueError(f"--horizon must be at least 0.01 s, got {T:g}")
    metrics = reproduce(args.out, T=T, dt=dt, progress=not args.quiet)
    if not args.quiet:
        for case, m in metrics.items():
            c = m["continuous"]
            print(f"{case}: settling {c['settling_time_s']} s, steady-state error "
                  f"{c['steady_state_error']:.3g} µm, {c['events']} events "
                  f"(paper: {m['paper']['settling_time_s']} s, "
                  f"{m['paper']['steady_state_error']:g} µm)")
    return 0
