"""Argument parsing shared by the ``piezo-control`` sub-commands.

Only the standard library is imported at module level, so that building the parser is
fast and a Ctrl-C while it happens is caught by :func:`piezo_control.cli.main`.

* Value parsers for ``argparse`` ``type=`` (:func:`real`, :func:`positive`,
  :func:`integer`): they refuse NaN, infinities and values outside documented ranges at
  parse time, so an error names the option (``argument --seed: expected a non-negative
  integer, got '-1'``) and nothing is computed with a value that would overflow.
* Option groups used by several commands: the plant (``--params-json``), the ETSMC
  settings, the reference, the horizon, the sampling period, the seed and the output
  folder, with the functions that turn the parsed values into library objects.
* Small output helpers: :func:`num` (a float for people), :func:`plural`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

__all__ = [
    "HelpFormatter",
    "real",
    "number",
    "positive",
    "integer",
    "add_plant_options",
    "plant_from_args",
    "load_params_json",
    "add_model_option",
    "model_from_args",
    "add_actuator_options",
    "actuator_from_args",
    "add_controller_options",
    "controller_from_args",
    "add_reference_options",
    "reference_from_args",
    "add_horizon_option",
    "add_dt_option",
    "add_seed_option",
    "add_out_option",
    "out_folder",
    "check_dt_horizon",
    "add_json_option",
    "add_lag_option",
    "add_sensor_options",
    "sensor_from_args",
    "add_executor_options",
    "executor_from_args",
    "write_json",
    "num",
    "plural",
    "SIMULATED_ROWS",
    "OMEGA_RANGE",
    "AMPLITUDE_MAX",
    "HORIZON_MIN",
]

#: Reference frequencies accepted by ``--omega``, rad/s (the PZS001 resonates near 100
#: rad/s; beyond 1e6 rad/s a run is all chattering, below 1e-6 rad/s it is a constant).
OMEGA_RANGE = (1e-6, 1e6)
#: Largest reference amplitude accepted, µm (the stack's stroke is tens of µm).
AMPLITUDE_MAX = 1e6
#: Shortest horizon accepted by ``--horizon``, s (longer ones are limited by the sample
#: count, checked up front against the memory budget).
HORIZON_MIN = 0.01
#: Float64 series a simulation stores per sample (time, states, outputs, input): the
#: row count given to the up-front memory check.
SIMULATED_ROWS = 8


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Show ``(default: ...)`` after every option that has a meaningful default."""

    def _get_help_string(self, action):
        text = action.help or ""
        d = action.default
        if ("%(default)" in text or "default:" in text or d is None or isinstance(d, bool)
                or d is argparse.SUPPRESS):
            return text
        return super()._get_help_string(action)


def _fmt_range(lo, hi):
    return f"[{lo:g}, {hi:g}]"


def _float_type(lo, hi, kind, ok):
    """An ``argparse`` type: a finite float with ``ok(value)``, within ``[lo, hi]``."""

    def parse(text):
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not (math.isfinite(v) and ok(v)):
            raise argparse.ArgumentTypeError(f"expected {kind}, got {text!r}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise argparse.ArgumentTypeError(
                f"expected {kind} in {_fmt_range(lo, hi)}, got {text!r}")
        return v

    parse.__name__ = kind
    return parse


def real(lo=None, hi=None, *, nonzero=False):
    """An ``argparse`` type: a finite float, optionally within ``[lo, hi]`` and non-zero."""
    if nonzero:
        return _float_type(lo, hi, "a non-zero number", lambda v: v != 0)
    return _float_type(lo, hi, "a number", lambda v: True)


def positive(lo=None, hi=None):
    """An ``argparse`` type: a finite float ``> 0``, optionally within ``[lo, hi]``."""
    return _float_type(lo, hi, "a positive number", lambda v: v > 0)


def number(text, option):
    """``text`` as a finite float for an option parsed by hand (``NAME=VALUE`` items)."""
    try:
        return real()(text)
    except argparse.ArgumentTypeError as exc:
        raise ValueError(f"{option}: {exc}") from None


def integer(minimum=0, maximum=None):
    """An ``argparse`` type: an integer ``>= minimum`` (and ``<= maximum``)."""
    kind = {0: "a non-negative integer", 1: "a positive integer"}.get(
        minimum, f"an integer >= {minimum}")
    if maximum is not None:
        kind = f"an integer in [{minimum}, {maximum}]"

    def parse(text):
        try:
            v = int(text, 10)
        except ValueError:
            v = None
        if v is None or v < minimum or (maximum is not None and v > maximum):
            raise argparse.ArgumentTypeError(f"expected {kind}, got {text!r}")
        return v

    parse.__name__ = "integer"
    return parse


def load_model_file(path):
    """``(params, fit)`` of a model file: a design file (its model and fit), a stage-model
    file (its parameters; ``fit`` the file's object), or a JSON object of the seven
    parameters (``fit`` None). Errors name the file and the field."""
    from ..design import FORMAT as DESIGN_FORMAT
    from ..design import Design
    from ..io.stagefile import FORMAT as STAGE_FORMAT
    from ..io.userfile import FileError, read_json
    from ..model.params import BoucWenParams

    data = read_json(path, "model file")
    if isinstance(data, dict) and data.get("format") in (DESIGN_FORMAT, STAGE_FORMAT):
        d = Design.from_dict(data, source=str(path))
        return d.model, d.fit
    if isinstance(data, dict) and isinstance(data.get("params"), dict):
        data = data["params"]
    if not isinstance(data, dict):
        raise FileError(f"{path}: expected a design file, a stage-model file or a JSON "
                        "object of the parameters M, B, K, P, alpha, beta, gamma")
    try:
        return BoucWenParams.from_dict(data), None
    except (TypeError, ValueError) as exc:
        raise FileError(f"{path}: {exc}") from None



# -- plant -------------------------------------------------------------------------------

def add_plant_options(p):
    """``--params-json FILE``: the plant parameters (default: PZS001 of Table 1)."""
    p.add_argument("--params-json", metavar="FILE", default=None,
                   help="a design file ('identify --json'; its model), a stage-model file, or "
                   "a JSON object of the seven Bouc-Wen parameters M, B, K, P, alpha, beta, "
                   "gamma; default: the PZS001 of Table 1")


def load_params_json(path):
    """The seven Bouc-Wen parameters stored in ``path``, as a dict (errors name the file).

    Accepts a design file (:mod:`piezo_control.design`, as written by ``identify --json``;
    its ``model``), a stage-model file (:mod:`piezo_control.io.stagefile`; its ``params``), an
    older ``identify --json`` output with a ``params`` object, or a flat JSON object of the
    parameters. The file is read by :func:`piezo_control.io.userfile.read_json` and checked as
    a whole (:func:`load_model_file`).
    """
    return _load_model(path).as_dict()


def _load_model(path):
    return load_model_file(path)[0]


def plant_from_args(args):
    """The :class:`~piezo_control.BoucWenParams` selected by ``--params-json``."""
    from ..model.params import PZS001

    if getattr(args, "params_json", None) is None:
        return PZS001
    return _load_model(args.params_json)


def add_model_option(p):
    """``--model-json FILE``: the model the controller uses (default: the plant's)."""
    p.add_argument("--model-json", metavar="FILE", default=None,
                   help="JSON of the model the controller is built on (same format as "
                   "--params-json); default: the plant itself, a perfect model")


def model_from_args(args, plant):
    """The model selected by ``--model-json`` (``plant`` when not given)."""
    path = getattr(args, "model_json", None)
    if path is None:
        return plant
    return _load_model(path)


def add_actuator_options(p):
    """``--u-min --u-max [--tau]``: the amplifier's voltage limits (and lag)."""
    g = p.add_argument_group("amplifier")
    g.add_argument("--u-min", type=real(-1e6, 1e6), default=-math.inf, metavar="V",
                   help="lower voltage limit of the command, V (default: none)")
    g.add_argument("--u-max", type=real(-1e6, 1e6), default=math.inf, metavar="V",
                   help="upper voltage limit of the command, V (default: none)")


def actuator_from_args(args):
    """The :class:`~piezo_control.Actuator` of the parsed options, or None (ideal)."""
    from ..model.params import Actuator

    tau = getattr(args, "tau", None)
    if math.isinf(args.u_min) and math.isinf(args.u_max) and tau is None:
        return None
    return Actuator(tau=tau, u_min=args.u_min, u_max=args.u_max)


# -- controller --------------------------------------------------------------------------

#: ETSMC settings: option name, the paper's value, what it is.
CONTROLLER_OPTIONS = (
    ("c1", 0.5, "sliding-surface slope c1 of s = c1 e + e' (7)"),
    ("Ks", 8.0, "switching gain Ks (8), µm/s²"),
    ("sigma", 0.1, "trigger parameter sigma of (21), 0 < sigma < 1"),
    ("mu", 0.1, "trigger parameter mu of (15)/(21)"),
    ("L", 10.0, "Lipschitz constant L used by the trigger (21)"),
)


def add_controller_options(p):
    """``--c1 --Ks --sigma --mu --L``: the ETSMC settings (default: the paper's)."""
    g = p.add_argument_group("ETSMC settings (default: the paper's)")
    for name, default, what in CONTROLLER_OPTIONS:
        g.add_argument(f"--{name}", type=positive(hi=1e12), default=default, metavar="X",
                       help=what)


def controller_from_args(args):
    """The :class:`~piezo_control.ETSMC` of the parsed controller options."""
    from ..model.params import ETSMC

    return ETSMC(**{name: getattr(args, name) for name, _, _ in CONTROLLER_OPTIONS})


# -- reference, horizon, dt, seed, out ---------------------------------------------------

def add_reference_options(p):
    """``--reference {step,sine} --amplitude --omega``."""
    p.add_argument("--reference", choices=("step", "sine"), default="step",
                   help="reference trajectory x_d: a step, or amplitude*sin(omega t)")
    p.add_argument("--amplitude", type=real(-AMPLITUDE_MAX, AMPLITUDE_MAX, nonzero=True),
                   default=1.0, metavar="UM",
                   help=f"step height / sine amplitude in µm, non-zero, |A| <= "
                   f"{AMPLITUDE_MAX:g}")
    p.add_argument("--omega", type=positive(*OMEGA_RANGE), default=1.0, metavar="RAD_S",
                   help=f"sine frequency in rad/s, within {_fmt_range(*OMEGA_RANGE)}")


def reference_from_args(args):
    """The :class:`~piezo_control.Reference` of the parsed reference options."""
    from ..model.reference import Sine, Step

    if args.reference == "step":
        return Step(args.amplitude)
    return Sine(args.amplitude, args.omega)


def add_horizon_option(p, default, why="", hi=None):
    """``--horizon T`` in s, at least :data:`HORIZON_MIN` (and at most ``hi``)."""
    limit = f"at least {HORIZON_MIN:g}" if hi is None else \
        f"within {_fmt_range(HORIZON_MIN, hi)}"
    p.add_argument("--horizon", type=positive(HORIZON_MIN, hi), default=default, metavar="T",
                   help=f"simulated time in s, {limit}{why}")


def add_dt_option(p, default, what):
    """``--dt`` in s."""
    p.add_argument("--dt", type=positive(hi=1e3), default=default, metavar="DT",
                   help=f"{what} in s")


def add_seed_option(p):
    """``--seed N`` (a non-negative integer; default: fresh randomness)."""
    p.add_argument("--seed", type=integer(0), default=None, metavar="N",
                   help="seed of the random numbers, a non-negative integer (default: none, "
                   "a different result each run)")


def add_progress_options(p):
    """``--progress`` / ``--no-progress`` (default: progress when stderr is a terminal)."""
    prog = p.add_mutually_exclusive_group()
    prog.add_argument("--progress", dest="progress", action="store_true", default=None,
                      help="print progress to stderr (default: when stderr is a terminal)")
    prog.add_argument("--no-progress", dest="progress", action="store_false",
                      help="do not print progress")


def progress_from_args(args) -> bool:
    """Whether to print progress: the option given, else whether stderr is a terminal."""
    return sys.stderr.isatty() if args.progress is None else bool(args.progress)


def out_folder(text):
    """An ``argparse`` type: an output folder that can be written (checked at once, so a
    command refuses it before any work, naming the folder given)."""
    from ..io._atomic import check_output_folder

    try:
        check_output_folder(text)
    except OSError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def add_out_option(p, default="results"):
    """``--out DIR``: the output folder, replaced as a whole only on success."""
    p.add_argument("--out", type=out_folder, default=default, metavar="DIR",
                   help="output folder, created if needed; written only when the whole set "
                   "is ready (an interrupted or failed run leaves the previous set)")


def add_lag_option(p):
    """``--tau S``: the amplifier lag (read by :func:`actuator_from_args`)."""
    p.add_argument("--tau", type=positive(hi=1e3), default=None, metavar="S",
                   help="amplifier lag, s (default: none)")


#: Velocity estimates of ``--velocity`` and observer designs of ``--observer``.
VELOCITY_CHOICES = ("exact", "difference", "levant", "observer")


def add_sensor_options(p, observers=("kalman",)):
    """``--noise-std --velocity [--observer]``: the position sensor and velocity estimate."""
    g = p.add_argument_group("sensor")
    g.add_argument("--noise-std", type=real(0.0, 1e6), default=0.0, metavar="UM",
                   help="position noise standard deviation, µm (per-run seeds from --seed)")
    g.add_argument("--velocity", choices=VELOCITY_CHOICES, default="exact",
                   help="how the controller gets the velocity")
    if len(observers) > 1:
        g.add_argument("--observer", choices=observers, default=observers[0],
                       help="observer design for --velocity observer")


def sensor_from_args(args):
    """The :class:`~piezo_control.Sensor` of the parsed options, or None (exact sensing)."""
    if args.noise_std == 0 and args.velocity == "exact":
        return None
    from ..sensing.sensor import Sensor

    extra = {}
    if args.velocity == "observer" and getattr(args, "observer", None) is not None:
        extra["observer"] = args.observer
    return Sensor(noise_std=args.noise_std, velocity=args.velocity, **extra)


def add_executor_options(p):
    """``--workers N`` | ``--scheduler ADDRESS``: where the runs go."""
    ex = p.add_mutually_exclusive_group()
    ex.add_argument("--workers", type=integer(1, 1024), default=None, metavar="N",
                    help="run on a spawn process pool of N workers (default: in this process)")
    ex.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run on the Dask scheduler at ADDRESS (e.g. tcp://host:8786)")


def executor_from_args(args, stack):
    """The executor of ``--workers`` / ``--scheduler`` (closed with ``stack``), or None."""
    if args.workers is not None:
        import concurrent.futures
        import multiprocessing

        return stack.enter_context(concurrent.futures.ProcessPoolExecutor(
            args.workers, mp_context=multiprocessing.get_context("spawn")))
    if args.scheduler is not None:
        try:
            import distributed
        except ImportError:
            raise ValueError("--scheduler needs Dask: pip install "
                             "\"piezo_control[distributed]\"") from None
        client = stack.enter_context(distributed.Client(args.scheduler))
        return client.get_executor()
    return None


def add_json_option(p):
    """``--json FILE``: also write the result as JSON (atomically)."""
    p.add_argument("--json", default=None, metavar="FILE",
                   help="also write the result as JSON to FILE (default: do not)")


def check_dt_horizon(dt, T):
    """``--dt`` must not exceed ``--horizon``."""
    if dt > T:
        raise ValueError(f"--dt ({dt:g} s) must not exceed --horizon ({T:g} s)")


def write_json(path, data):
    """Write ``data`` as indented JSON, atomically (never a truncated file).

    The folder of ``path`` is created if needed.
    """
    from pathlib import Path

    from ..io._atomic import atomic_write_text

    Path(path).absolute().parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


# -- printing ----------------------------------------------------------------------------

def num(x, digits=3):
    """``x`` for people: ``7.86``, ``0.00123``, ``1.5e+05``; ``n/a`` for None/NaN/inf."""
    if x is None:
        return "n/a"
    x = float(x)
    if not math.isfinite(x):
        return "n/a"
    return f"{x:.{digits}g}"


def plural(n, word, words=None):
    """``1 event``, ``2 events``, ``1,234 events``."""
    return f"{n:,} {word if n == 1 else (words or word + 's')}"
