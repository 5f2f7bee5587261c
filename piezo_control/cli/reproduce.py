"""``piezo-control reproduce``: the paper's Section IV, side by side with what it printed.

Runs :func:`piezo_control.reproduce.paper.reproduce` and prints one summary line per case; the
figures, ``metrics.json`` and ``report.md`` are written into ``--out`` as one set.
"""

from __future__ import annotations

from ._common import (
    SIMULATED_ROWS,
    HelpFormatter,
    add_controller_options,
    add_dt_option,
    add_horizon_option,
    add_out_option,
    add_plant_options,
    check_dt_horizon,
    controller_from_args,
    num,
    plant_from_args,
    plural,
)

__all__ = ["register"]

#: The fixed sampling period of the extra periodic run (the paper's apparent sampling), s.
PAPER_SAMPLING = 0.005


def register(subparsers):
    """Add the ``reproduce`` sub-command."""
    p = subparsers.add_parser(
        "reproduce", formatter_class=HelpFormatter,
        help="run the paper's two simulation cases and the real-stage study; write "
        "fig1-5.png, metrics.json, report.md",
        description="Reproduce Section IV of the ETSMC paper (step and sine cases, exact and "
        "periodic triggering) and write the figures, metrics.json and report.md.",
    )
    add_out_option(p)
    add_horizon_option(p, 15.0, " (the paper's 15 s)")
    add_dt_option(p, 1e-4, "sampling period of the periodic trigger (10 kHz)")
    p.add_argument("--quiet", action="store_true", help="do not print progress or the summary")
    add_plant_options(p)
    add_controller_options(p)
    p.set_defaults(func=run)
    return p


def check_size(T, dt):
    """Refuse up front a horizon/sampling period whose runs would not fit in memory."""
    from .._validate import n_samples

    check_dt_horizon(dt, T)
    for step in (dt, PAPER_SAMPLING):
        n_samples(T, min(step, T), rows=SIMULATED_ROWS)


def summary_line(case, m):
    """One line per case: settling, steady-state error, events, min T_i, the paper's values."""
    c, paper = m["continuous"], m["paper"]
    settling = "not reached" if c["settling_time_s"] is None else \
        f"{num(c['settling_time_s'])} s"
    tmin = c.get("inter_event_min_s")
    tmin = (f"{num(tmin * 1e3)} ms" if tmin is not None and c["events"] >= 2
            else "n/a (fewer than 2 events)")
    return (f"{case}: settling {settling}, steady-state error "
            f"{num(c['steady_state_error'])} µm, {plural(c['events'], 'event')}, "
            f"min T_i {tmin} (paper: settling {num(paper['settling_time_s'])} s, "
            f"error {num(paper['steady_state_error'])} µm)")


def stage_line(case, rows):
    """One line per case of the real-stage section: how many runs ended how."""
    counts = {}
    for row in rows.values():
        counts[row["outcome"]] = counts.get(row["outcome"], 0) + 1
    return (f"{case} on a real stage: " + ", ".join(f"{n} {k}" for k, n in counts.items())
            + f" of {len(rows)} runs (report.md, fig5.png)")


def run(args):
    """Run the reproduction; return the exit status."""
    check_size(args.horizon, args.dt)
    params = plant_from_args(args)
    controller = controller_from_args(args)

    from ..reproduce.paper import reproduce

    metrics = reproduce(args.out, T=args.horizon, dt=args.dt, params=params,
                        controller=controller, progress=not args.quiet)
    if not args.quiet:
        for case, verdicts in metrics["against_paper"].items():
            print(summary_line(case, metrics[case]))
            print(f"  against the paper's claims: exact trigger {verdicts['continuous']}")
        for case, rows in metrics["real_stage"]["cases"].items():
            print(stage_line(case, rows))
    return 0
