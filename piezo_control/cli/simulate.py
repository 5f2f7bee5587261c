"""``piezo-control simulate``: one exact run of the ETSMC on a stage, model, amplifier, sensor.

Runs :func:`piezo_control.simulate` and writes, as one set into ``--out``:
``response.png`` (the :meth:`~piezo_control.EventResponse.plot` figure), ``response.csv``
(time, the reference and every output, one row per grid time) and ``metrics.json``
(:func:`~piezo_control.analysis.metrics.response_metrics`, the outcome, ``success``, ``status``,
``message``, ``max |u|`` and the settings). With a spec (the design's or ``--spec``) the
run is judged by :func:`piezo_control.studies.assessment.assess`: the outcome ``meets`` /
``misses`` (each missed constraint named with its value and limit, or why the run stopped)
is printed and written (``outcome``, ``assessment``); without one the outcome only says
whether the run reached its horizon (``ran``/``stopped``) and the printed ``max |x̃1|``
names the window it is taken on. Exit status 0 for a run that reached the
horizon, 1 for a run that stopped early (diverged, stalled, Zeno, ...: the files are
written and the message printed), 2 for a user error.
"""

from __future__ import annotations

import math

from . import _common as common
from . import _design as dsg
from ._design import parse_disturbance

__all__ = ["register", "run", "parse_disturbance", "DEFAULT_HORIZON", "DEFAULT_DT",
           "CSV_COLUMNS", "VELOCITY_CHOICES"]

#: Default horizon, s (the paper's 15 s).
DEFAULT_HORIZON = 15.0
#: Sampling period of ``--trigger periodic`` when ``--dt`` is not given, s (10 kHz).
DEFAULT_DT = 1e-4
#: Columns of ``response.csv``: time (s), the reference x_d (µm) and the outputs.
CSV_COLUMNS = ("time", "xd", "y", "ydot", "e", "edot", "u", "s", "h")
#: ``--velocity`` choices (see :class:`piezo_control.Sensor`).
VELOCITY_CHOICES = ("exact", "difference", "levant", "observer")


def register(subparsers):
    """Add the ``simulate`` sub-command."""
    p = subparsers.add_parser(
        "simulate", formatter_class=common.HelpFormatter,
        help="simulate the ETSMC on a stage (model error, amplifier, sensor); write "
        "response.png, response.csv, metrics.json",
        description="Simulate a design (--design FILE, or the paper's ETSMC) exactly on a "
        "stage (--stage FILE; default: the design's model), with its amplifier (voltage "
        "limits, lag), sensor (noise, quantisation, velocity estimate) and disturbance; any "
        "option overrides the design file's value and says so. Without --design the "
        "trigger is the exact one of (21). "
        "Exit status 0 when the run reaches the horizon, 1 when it stops early (diverged, "
        "stalled, ...; the files are still written), 2 on a user error.",
    )
    common.add_reference_options(p)
    common.add_horizon_option(p, DEFAULT_HORIZON, hi=1e4)
    dsg.add_design_options(p, legacy_params="stage", spec=True)
    common.add_seed_option(p)
    lim = p.add_argument_group("limits and progress")
    lim.add_argument("--max-wall", type=common.positive(), default=None, metavar="S",
                     help="stop the run after S seconds of computation (status time_limit, "
                     "exit 1; the files hold the trajectory up to there; default: no limit)")
    common.add_progress_options(lim)
    common.add_out_option(p, "simulation")
    p.set_defaults(func=run)
    return p


def _clean(value):
    """JSON-safe: non-finite floats become None."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def _metrics(r, args, sensor, spec=None):
    import numpy as np

    from ..analysis.metrics import response_metrics
    from ..studies.assessment import assess

    u = np.asarray(r.u_events, dtype=float)
    u = u[np.isfinite(u)]
    if spec is not None:
        a = assess(r, spec)
        verdict = {"outcome": a.outcome, "assessment": a.as_dict(), "spec": spec.as_dict()}
    else:     # no spec: whether the run reached its horizon, nothing more
        verdict = {"outcome": "ran" if r.success else "stopped", "assessment": None,
                   "spec": None}
    return _clean({
        **response_metrics(r), **verdict, "status": int(r.status),
        "status_name": r.status_name, "message": r.message, "t_final": float(r.t_final),
        "max_abs_u": float(np.max(np.abs(u))) if u.size else None,
        "wall_time_s": float(r.wall_time),
        "settings": {
            "reference": repr(r.reference), "horizon": args.horizon, "trigger": r.trigger,
            "dt": r.dt, "params": r.plant_params.as_dict(), "model": r.model.as_dict(),
            "controller": r.controller.as_dict(),
            "actuator": None if r.actuator is None else r.actuator.as_dict(),
            "sensor": None if sensor is None else {
                "noise_std": sensor.noise_std, "quantum": sensor.quantum,
                "velocity": sensor.velocity, "seed": sensor.seed},
            "disturbance": None if r.disturbance is None else repr(r.disturbance)}})


def _write(out, r, metrics):
    import json

    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "pdf", "svg"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from ..io._atomic import atomic_savefig, atomic_write_text, output_folder

    table = np.column_stack([r.time, r.inputs[0]] + [r.output(n) for n in CSV_COLUMNS[2:]])
    lines = [",".join(CSV_COLUMNS)]
    lines += [",".join(f"{v:.17g}" for v in row) for row in table.tolist()]
    fig = r.plot().figure
    try:
        with output_folder(out) as tmp:
            atomic_savefig(fig, tmp / "response.png", dpi=120)
            atomic_write_text(tmp / "response.csv", "\n".join(lines) + "\n")
            atomic_write_text(tmp / "metrics.json",
                              json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    finally:
        plt.close(fig)


def _summary(r, m, args, out, spec=None):
    tmin, tmax = m["inter_event_min_s"], m["inter_event_max_s"]
    ti = (f", T_i {common.num(tmin * 1e3)}–{common.num(tmax * 1e3)} ms" if tmin is not None and
          tmax is not None else "")
    settling = "not reached" if m["settling_time_s"] is None else \
        f"{common.num(m['settling_time_s'])} s"
    if spec is not None:
        from ..studies.assessment import assess

        a = assess(r, spec)
        volt = a.voltage_text()
        verdict = f"spec ({spec.describe()}): {a.describe()}" + (f"; {volt}" if volt else "")
    else:
        w = m["steady_state_window_s"]
        where = (f"over the whole run (0–{common.num(r.t_final)} s)"
                 if m["steady_state_is_whole_run"] else f"over the last {common.num(w)} s")
        verdict = (f"no spec (give --spec for a verdict): settling {settling}, max |x̃1| "
                   f"{common.num(m['steady_state_error'])} µm {where}")
    return "\n".join([
        f"{r.controller_name}, {r.trigger} trigger"
        + (f" (dt = {common.num(r.dt)} s)" if r.dt else "") + f": {r.reference!r}, "
        f"{common.num(args.horizon)} s",
        f"{'ok' if r.success else 'FAILED'} ({r.status_name}): {r.message}",
        verdict,
        f"{common.plural(m['events'], 'event')}{ti}, max |u| {common.num(m['max_abs_u'])} V",
        f"wrote {out}/response.png, response.csv, metrics.json",
    ])


def run(args):
    """Run one simulation, write the files, print the summary; return the exit status."""

    from .._validate import n_samples
    from ..design import Design
    from ..engine.simulation import simulate

    chosen = dsg.design_from_args(args, base=Design(trigger="continuous", dt=None))
    d = chosen.design
    if args.seed is not None and d.sensor is not None:
        d = d.replace(sensor=d.sensor.replace(seed=args.seed))
        chosen.design = d
    if d.trigger == "periodic":
        common.check_dt_horizon(d.dt, args.horizon)
        n_samples(args.horizon, d.dt, rows=common.SIMULATED_ROWS)
    else:
        n_samples(args.horizon, 1e-3, rows=common.SIMULATED_ROWS)
    if d.spec is not None and not d.spec.window_start < args.horizon:
        raise ValueError(f"--horizon {args.horizon:g} s ends before the spec's settling "
                         f"deadline {d.spec.window_start:g} s: nothing to judge the error on")
    reference = common.reference_from_args(args)
    dsg.announce(chosen)
    progress = common.progress_from_args(args)
    r = simulate(d, reference, args.horizon, stage=chosen.stage, max_wall=args.max_wall,
                 progress=progress)
    m = _metrics(r, args, d.sensor, d.spec)
    m["design"] = d.to_dict()
    _write(args.out, r, m)
    print(_summary(r, m, args, args.out, d.spec))
    return 0 if r.success else 1
