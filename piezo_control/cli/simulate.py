"""``piezo-control simulate``: one exact run of the ETSMC on a stage, model, amplifier, sensor.

Runs :func:`piezo_control.simulate` and writes, as one set into ``--out``:
``response.png`` (the :meth:`~piezo_control.EventResponse.plot` figure), ``response.csv``
(time, the reference and every output, one row per grid time) and ``metrics.json``
(:func:`~piezo_control.metrics.response_metrics`, the outcome, ``success``, ``status``,
``message``, ``max |u|`` and the settings). Exit status 0 for a run that reached the
horizon, 1 for a run that stopped early (diverged, stalled, Zeno, ...: the files are
written and the message printed), 2 for a user error.
"""

from __future__ import annotations

import math

from . import _common as common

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
        description="Simulate the ETSMC loop exactly on a stage (--params-json) with the "
        "controller built on a model (--model-json), an amplifier with voltage limits and "
        "lag, a sensor (noise, quantisation, velocity estimate) and an input disturbance. "
        "Exit status 0 when the run reaches the horizon, 1 when it stops early (diverged, "
        "stalled, ...; the files are still written), 2 on a user error.",
    )
    common.add_reference_options(p)
    common.add_horizon_option(p, DEFAULT_HORIZON, hi=1e4)
    p.add_argument("--trigger", choices=("continuous", "periodic"), default="continuous",
                   help="exact event instants of (21), or the controller run every --dt")
    common.add_dt_option(p, None, f"sampling period of --trigger periodic (default {DEFAULT_DT:g})")
    common.add_plant_options(p)
    common.add_model_option(p)
    common.add_controller_options(p)
    common.add_actuator_options(p)
    p.add_argument("--tau", type=common.positive(1e-12, 1e3), default=None, metavar="S",
                   help="time constant of the amplifier lag v' = (u - v)/tau, s (default: "
                   "none, v = u)")
    g = p.add_argument_group("sensor (sampled: needs --trigger periodic)")
    g.add_argument("--noise-std", type=common.real(0.0, 1e3), default=0.0, metavar="UM",
                   help="standard deviation of the white position noise, µm")
    g.add_argument("--quantum", type=common.real(0.0, 1e3), default=0.0, metavar="UM",
                   help="resolution of the position converter, µm (0: none)")
    g.add_argument("--velocity", choices=VELOCITY_CHOICES, default="exact",
                   help="how the controller gets the velocity: exact, backward difference, "
                   "Levant differentiator or Kalman observer")
    common.add_seed_option(g)
    p.add_argument("--disturbance-sine", default=None, metavar="AMP:OMEGA",
                   help="input-equivalent disturbance d(t) = AMP sin(OMEGA t), µm and rad/s "
                   "(default: none)")
    common.add_out_option(p, "simulation")
    p.set_defaults(func=run)
    return p


def parse_disturbance(text):
    """``"AMP:OMEGA"`` as a :class:`~piezo_control.Sine` (None for None).

    Raises
    ------
    ValueError
        If ``text`` is not two numbers separated by ``:``, or ``OMEGA`` is not in the
        accepted range.
    """
    if text is None:
        return None
    from ..reference import Sine

    parts = text.split(":")
    if len(parts) != 2:
        raise ValueError(f"--disturbance-sine: expected AMP:OMEGA, got {text!r}")
    amp = common.number(parts[0], "--disturbance-sine AMP")
    omega = common.number(parts[1], "--disturbance-sine OMEGA")
    lo, hi = common.OMEGA_RANGE
    if not lo <= omega <= hi:
        raise ValueError(f"--disturbance-sine: OMEGA must lie in [{lo:g}, {hi:g}] rad/s, got "
                         f"{parts[1]!r}")
    return Sine(amp, omega)


def _sensor(args):
    from ..sensing import Sensor

    sensed = args.noise_std > 0 or args.quantum > 0 or args.velocity != "exact"
    if sensed and args.trigger != "periodic":
        raise ValueError("--noise-std, --quantum and --velocity are sampled sensing: use "
                         "--trigger periodic")
    if not sensed:
        return None
    return Sensor(noise_std=args.noise_std, quantum=args.quantum, velocity=args.velocity,
                  seed=args.seed)


def _clean(value):
    """JSON-safe: non-finite floats become None."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def _metrics(r, args, sensor):
    import numpy as np

    from ..metrics import response_metrics
    from ..robustness import classify_run

    u = np.asarray(r.u_events, dtype=float)
    u = u[np.isfinite(u)]
    return _clean({
        **response_metrics(r), "outcome": classify_run(r), "status": int(r.status),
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

    from .._io import atomic_savefig, atomic_write_text, output_folder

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


def _summary(r, m, args, out):
    tmin, tmax = m["inter_event_min_s"], m["inter_event_max_s"]
    ti = (f", T_i {common.num(tmin * 1e3)}–{common.num(tmax * 1e3)} ms" if tmin is not None and
          tmax is not None else "")
    settling = "not reached" if m["settling_time_s"] is None else \
        f"{common.num(m['settling_time_s'])} s"
    stage = args.params_json or "PZS001 (Table 1)"
    model = args.model_json or "the stage itself"
    return "\n".join([
        f"{r.controller_name}, {r.trigger} trigger"
        + (f" (dt = {common.num(r.dt)} s)" if r.dt else "") + f": {r.reference!r}, "
        f"{common.num(args.horizon)} s",
        f"stage: {stage}; model: {model}",
        f"{'ok' if r.success else 'FAILED'} ({r.status_name}): {r.message}",
        f"outcome {m['outcome']}: settling {settling}, steady-state error "
        f"{common.num(m['steady_state_error'])} µm, {common.plural(m['events'], 'event')}{ti}, "
        f"max |u| {common.num(m['max_abs_u'])} V",
        f"wrote {out}/response.png, response.csv, metrics.json",
    ])


def run(args):
    """Run one simulation, write the files, print the summary; return the exit status."""
    from .._validate import n_samples

    periodic = args.trigger == "periodic"
    if args.dt is not None and not periodic:
        raise ValueError("--dt is only used with --trigger periodic")
    dt = (DEFAULT_DT if args.dt is None else args.dt) if periodic else None
    if periodic:
        common.check_dt_horizon(dt, args.horizon)
        n_samples(args.horizon, dt, rows=common.SIMULATED_ROWS)
    else:
        n_samples(args.horizon, 1e-3, rows=common.SIMULATED_ROWS)
    stage = common.plant_from_args(args)
    model = common.model_from_args(args, stage)
    controller = common.controller_from_args(args)
    reference = common.reference_from_args(args)
    actuator = common.actuator_from_args(args)
    sensor = _sensor(args)
    disturbance = parse_disturbance(args.disturbance_sine)

    from ..simulate import simulate

    r = simulate(reference, args.horizon, params=stage, model=model, controller=controller,
                 trigger=args.trigger, dt=dt, actuator=actuator, sensor=sensor,
                 disturbance=disturbance)
    m = _metrics(r, args, sensor)
    _write(args.out, r, m)
    print(_summary(r, m, args, args.out))
    return 0 if r.success else 1
