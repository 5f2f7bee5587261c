"""Property-based abuse of the public entry points and the command line (hypothesis).

Every call gets hostile arguments (0, negatives, NaN, ±inf, integers of 400 digits, tiny
floats, text, None, complex, bool, numpy scalars, arrays of the wrong shape) mixed with
valid ones, and must keep the promise: a ``ValueError``/``TypeError`` whose message names
one of the call's arguments, or a valid finite result, or ``success=False`` with a
message. Never another exception type (numpy's RuntimeWarnings are errors here too),
never NaN with success, never a hang (each example runs under an alarm). Horizons and
budgets are tiny so the whole file stays well under a minute.
"""

import contextlib
import io
import math
import signal
import tempfile
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import piezo_control as pc
from piezo_control import ETSMC, PZS001

# The package imports its modules on first use; import them all now, so that the deadlines
# and alarms below time the calls, not the first import of python-control and the rest.
for _name in pc.__all__:
    getattr(pc, _name)


pytestmark = pytest.mark.usefixtures("compiled_kernel_loaded")

FAST = settings(max_examples=50, deadline=2000, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                       HealthCheck.data_too_large])
SLOW = settings(FAST, max_examples=20, deadline=None)
ALARM = 8  # seconds of this process's CPU time per example (not wall time: the machine is shared)


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang(f"no answer within {ALARM} s of CPU time ({WALL_FACTOR * ALARM} s wall)")


WALL_FACTOR = 15  # a call blocked without using CPU (a read that never ends) is a hang too


def _arm(seconds):
    """Raise :class:`Hang` after ``seconds`` of this process's CPU time, or ``WALL_FACTOR``
    times as much wall time (0: disarm both)."""
    for sig, timer, limit in ((signal.SIGPROF, signal.ITIMER_PROF, seconds),
                              (signal.SIGALRM, signal.ITIMER_REAL, WALL_FACTOR * seconds)):
        if seconds:
            signal.signal(sig, _alarm)
        signal.setitimer(timer, limit)


# -- hostile values -----------------------------------------------------------------------

BAD_SCALARS = st.sampled_from([
    0, 0.0, -0.0, -1, -1.5, math.nan, math.inf, -math.inf, 10**400, -10**400, 5e-324,
    1e-300, 1e300, 1.7e308, -1.7e308, "1", "x", "", None, 1j, 1 + 0j, True, False,
    np.float32(1.5), np.int64(3), np.float64(math.nan), np.bool_(True), [1.0], (1.0, 2.0),
    np.zeros((2, 2)), np.array([]), object(),
])


def near(lo, hi):
    """A valid value in ``[lo, hi]`` or a hostile one."""
    return st.one_of(st.floats(lo, hi), BAD_SCALARS)


def any_float():
    return st.one_of(st.floats(allow_nan=True, allow_infinity=True), BAD_SCALARS)


def _names_argument(msg, names):
    return any(n in msg for n in names)


def _finite(value):
    arr = np.asarray(value)
    return arr.dtype.kind not in "fc" or bool(np.all(np.isfinite(arr)))


def valid(result):
    """A result is valid: ``success=False`` with a message, or finite numbers."""
    success = getattr(result, "success", None)
    if success is False:
        assert isinstance(result.message, str) and result.message.strip()
        return
    for name in ("outputs", "states", "mse", "amplitude"):
        if success is True and hasattr(result, name):
            assert _finite(getattr(result, name)), f"success=True with non-finite {name}"
    if isinstance(result, (tuple, list)):
        for item in result:
            valid(item)
    elif isinstance(result, (float, int, np.ndarray, np.floating)):
        assert _finite(result), f"non-finite result {result!r}"


def keeps_promise(call, names):
    """Run ``call()``; an error must be Value/TypeError naming one of ``names``."""
    _arm(ALARM)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            warnings.simplefilter("ignore", pc.DesignWarning)
            try:
                result = call()
            except (ValueError, TypeError) as exc:
                msg = str(exc)
                assert msg.strip(), "an error without a message"
                assert _names_argument(msg, names), f"{type(exc).__name__} names none of " \
                    f"{names}: {msg}"
                return None
        valid(result)
        return result
    finally:
        _arm(0)


# -- parameter classes ------------------------------------------------------------------------

PARAM_FIELDS = ("M", "B", "K", "P", "alpha", "beta", "gamma")


@FAST
@given(st.dictionaries(st.sampled_from(PARAM_FIELDS), any_float(), max_size=3))
def test_bouc_wen_params(changes):
    p = keeps_promise(lambda: PZS001.replace(**changes), PARAM_FIELDS)
    if p is not None:
        for q in (p.natural_frequency, p.damping_ratio, p.g1, *np.ravel(p.state_matrix())):
            assert math.isfinite(q)


@FAST
@given(st.dictionaries(st.sampled_from(("c1", "Ks", "sigma", "mu", "L")), any_float(),
                       max_size=3))
def test_etsmc(changes):
    c = keeps_promise(lambda: ETSMC(**changes), ("c1", "Ks", "sigma", "mu", "L"))
    if c is not None:
        assert math.isfinite(c.trigger_threshold) and c.trigger_threshold >= 0


@FAST
@given(near(1e-6, 1.0), near(-200, 0), near(0, 200))
def test_actuator(tau, u_min, u_max):
    keeps_promise(lambda: pc.Actuator(tau=tau, u_min=u_min, u_max=u_max),
                  ("tau", "u_min", "u_max", "limits"))


@FAST
@given(near(0, 1.0), near(0, 1.0), st.one_of(st.sampled_from(["exact", "levant", "kalman",
                                                               "x"]), BAD_SCALARS),
       st.one_of(st.none(), st.integers(0, 10), BAD_SCALARS))
def test_sensor(noise_std, quantum, velocity, seed):
    keeps_promise(lambda: pc.Sensor(noise_std=noise_std, quantum=quantum, velocity=velocity,
                                    seed=seed),
                  ("noise_std", "quantum", "velocity", "seed", "levant", "observer"))


# -- references -------------------------------------------------------------------------------

TIMES = np.array([0.0, 0.3, 1.0, 7.5])


def _evaluates(ref):
    if ref is not None:
        for row in ref.derivatives(TIMES):
            assert np.all(np.isfinite(row))
        assert all(math.isfinite(b) for b in ref.derivative_bounds)


@FAST
@given(any_float(), near(0, 10))
def test_step(amplitude, time):
    _evaluates(keeps_promise(lambda: pc.Step(amplitude, time=time), ("amplitude", "time")))


@FAST
@given(any_float(), any_float(), near(-3, 3), near(-10, 10))
def test_sine(amplitude, omega, phase, offset):
    _evaluates(keeps_promise(lambda: pc.Sine(amplitude, omega, phase=phase, offset=offset),
                             ("amplitude", "omega", "phase", "offset")))


@FAST
@given(any_float(), any_float(), near(0, 10))
def test_smooth_step(amplitude, rise_time, time):
    _evaluates(keeps_promise(lambda: pc.SmoothStep(amplitude, rise_time, time=time),
                             ("amplitude", "rise_time", "time")))


ARRAYS = st.one_of(
    st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=0, max_size=3),
    st.lists(BAD_SCALARS, min_size=1, max_size=2), BAD_SCALARS)


@FAST
@given(ARRAYS, ARRAYS, st.one_of(st.none(), ARRAYS))
def test_multisine(amplitudes, omegas, phases):
    _evaluates(keeps_promise(lambda: pc.Multisine(amplitudes, omegas, phases=phases),
                             ("amplitudes", "omegas", "phases")))


# -- the element and the law ------------------------------------------------------------------

SIGNALS = st.one_of(st.floats(-1e308, 1e308), any_float(),
                    st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=3))


@FAST
@given(SIGNALS, SIGNALS)
def test_bouc_wen_rate(h, udot):
    keeps_promise(lambda: pc.bouc_wen_rate(h, udot), ("`h`", "`udot`"))


@FAST
@given(SIGNALS, SIGNALS, SIGNALS, st.sampled_from([PZS001, PZS001.replace(gamma=-1e3)]))
def test_bouc_wen_jump(h, u0, u1, params):
    inside = params.has_bounded_hysteresis and np.all(
        np.abs(np.asarray(h, dtype=float)) <= params.hysteresis_bound) \
        if isinstance(h, (float, list)) else False
    if inside:
        res = keeps_promise(lambda: pc.bouc_wen_jump(h, u0, u1, params),
                            ("`h`", "`u0`", "`u1`"))
    else:  # outside the invariant set a branch may diverge: ±inf (documented), never NaN
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            try:
                res = pc.bouc_wen_jump(h, u0, u1, params)
            except (ValueError, TypeError) as exc:
                assert any(n in str(exc) for n in ("`h`", "`u0`", "`u1`", "broadcast")), exc
                return
        assert not np.any(np.isnan(res))
    if res is None:
        return
    # the scalar and the array drivers agree (also on ±inf)
    if all(isinstance(v, float) for v in (h, u0, u1)):
        arr = pc.bouc_wen_jump([h], [u0], [u1], params)[0]
        assert arr == pytest.approx(res, rel=1e-9, abs=1e-12)


@FAST
@given(st.one_of(st.lists(st.floats(-1e308, 1e308), min_size=0, max_size=6), ARRAYS),
       near(-0.1, 0.1))
def test_bouc_wen_path(u, h0):
    if isinstance(h0, float) and abs(h0) <= PZS001.hysteresis_bound:
        keeps_promise(lambda: pc.bouc_wen_path(u, h0=h0), ("`u`", "`h0`"))
        return
    # from outside the invariant set a branch may diverge: ±inf (documented), never NaN
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            h = pc.bouc_wen_path(u, h0=h0)
        except (ValueError, TypeError) as exc:
            assert any(n in str(exc) for n in ("`u`", "`h0`")), exc
            return
    assert not np.any(np.isnan(h))


@FAST
@given(near(1e-3, 100), st.one_of(st.none(), near(-100, 100)),
       st.one_of(st.integers(-1, 3), BAD_SCALARS), st.one_of(st.integers(0, 50), BAD_SCALARS))
def test_hysteresis_loop(amplitude, offset, cycles, points):
    keeps_promise(lambda: pc.hysteresis_loop(amplitude, offset=offset, cycles=cycles,
                                             points_per_cycle=points),
                  ("amplitude", "offset", "cycles", "points_per_cycle"))


@FAST
@given(st.lists(st.one_of(st.floats(-1e3, 1e3), BAD_SCALARS), min_size=6, max_size=6),
       st.sampled_from(["ok", "x", None]))
def test_smc_law(args, k):
    from piezo_control.controllers.smc import LawConstants

    k = LawConstants() if k == "ok" else k
    keeps_promise(lambda: pc.smc_law(*args, k),
                  ("`e1`", "`e2`", "`h`", "`xd`", "`xd_dot`", "`xd_ddot`", "`k`"))


@FAST
@given(SIGNALS, SIGNALS, near(1e-3, 10))
def test_sliding_variable(e1, e2, c1):
    keeps_promise(lambda: pc.sliding_variable(e1, e2, c1), ("`e1`", "`e2`", "`c1`"))


@FAST
@given(near(-10, 10), near(-1, 1), near(-100, 100))
def test_invert_hysteresis(w, h, u_prev):
    keeps_promise(lambda: pc.invert_hysteresis(w, h, u_prev), ("`w`", "`h`", "`u_prev`"))


@FAST
@given(st.one_of(st.lists(st.floats(0, 10), max_size=5), ARRAYS))
def test_event_metrics(t_events):
    keeps_promise(lambda: pc.event_metrics(t_events), ("t_events",))


# -- engines and studies (tiny horizons) --------------------------------------------------

def one_bad(**valid):
    """Keyword arguments drawn from ``valid``, except (most of the time) one hostile one."""
    def build(bad):
        return st.fixed_dictionaries({k: BAD_SCALARS if k == bad else v
                                      for k, v in valid.items()})
    return st.sampled_from([None, *sorted(valid)]).flatmap(build)


REFS = st.sampled_from([pc.Step(1.0), pc.Sine(1.0, 5.0), pc.SmoothStep(2.0, 0.005)])
with warnings.catch_warnings():
    warnings.simplefilter("ignore", pc.DesignWarning)  # designs violating (16) on purpose
    CONTROLLERS = st.sampled_from([ETSMC(), ETSMC(Ks=1e300), ETSMC(Ks=1e10, mu=1e300),
                                   ETSMC(Ks=0.05), ETSMC(Ks=1e3, sigma=0.9)])


@SLOW
@given(REFS, st.sampled_from(["continuous", "periodic"]), one_bad(
    T=st.floats(1e-4, 0.01), controller=CONTROLLERS,
    initial_state=st.one_of(st.none(), st.lists(st.floats(-1, 1), min_size=4, max_size=4))))
def test_simulate(ref, trigger, kw):
    dt = 1e-4 if trigger == "periodic" else None
    keeps_promise(lambda: pc.simulate(ref, trigger=trigger, dt=dt, **kw),
                  ("`T`", "controller", "dt", "initial_state", "samples"))


@SLOW
@given(st.dictionaries(st.sampled_from(("M", "B", "K", "P", "gamma")),
                       st.sampled_from([1e-6, 1e3, 1e155, 1e-100, 1e100]), max_size=2))
def test_simulate_periodic_odd_stage(changes):
    try:
        params = PZS001.replace(**changes)
    except ValueError:
        return
    keeps_promise(lambda: pc.simulate(pc.Step(1.0), 0.005, params=params, trigger="periodic",
                                      dt=1e-4), ("params",))


@SLOW
@given(one_bad(T=st.floats(1e-3, 0.01), points_per_hold=st.integers(-1, 8),
               controller=CONTROLLERS))
def test_check_etsmc(kw):
    keeps_promise(lambda: pc.check_etsmc(reference=pc.Step(1.0), **kw),
                  ("`T`", "T =", "points_per_hold", "controller"))


@SLOW
@given(st.sampled_from([None, "x", 3, pc.PZS001]))
def test_check_etsmc_response(response):
    keeps_promise(lambda: pc.check_etsmc(response=response), ("response", "resp"))


@SLOW
@given(one_bad(T=st.floats(1e-3, 4e-3), dt=st.floats(2e-4, 5e-4),
               band_fraction=st.floats(1e-3, 0.5), controller=CONTROLLERS))
def test_compare(kw):
    T = kw.pop("T")
    keeps_promise(lambda: pc.compare(pc.Step(1.0), T, **kw),
                  ("`T`", "dt", "T", "band_fraction", "controller"))


_T = np.arange(201) * 5e-4
_U = 50 * np.sin(2 * np.pi * _T) + 50
_Y = pc.simulate_output(_T, _U)
RECORD = st.sampled_from(["ok", "ok", "ok", "nan", "complex", "short", "none", "2d", "text"])


def _column(kind, good):
    return {"ok": good, "nan": np.where(np.arange(good.size) == 7, np.nan, good),
            "complex": good + 1j, "short": good[:3], "none": None, "2d": good[None, :],
            "text": ["a"] * good.size}[kind]


@SLOW
@given(RECORD, RECORD, RECORD, one_bad(
    max_evals=st.integers(-1, 60), method=st.sampled_from(["ade-jaya", "de", "least_squares"]),
    bounds=st.sampled_from([None, {"alpha": (1e300, 1e301)}, {"beta": (-10.0, -1.0)},
                            {"K": (2.0, 1.0)}, {"zz": (0, 1)}, {"M": (1e-308, 1e-300)}]),
    popsize=st.one_of(st.none(), st.integers(0, 10))))
def test_identify(t, u, y, kw):
    keeps_promise(lambda: pc.identify(_column(t, _T), _column(u, _U), _column(y, _Y),
                                      polish=False, seed=0, **kw),
                  ("`t`", "`u`", "`y`", "max_evals", "method", "bounds", "alpha", "beta",
                   "K", "zz", "popsize", "M"))


@FAST
@given(st.one_of(near(0, 0.5), BAD_SCALARS), st.one_of(st.none(), st.integers(-1, 5),
                                                       BAD_SCALARS),
       st.one_of(st.integers(0, 10), BAD_SCALARS), st.sampled_from(["uniform", "normal",
                                                                    "x"]))
def test_perturbed(rel, n, seed, kind):
    stages = keeps_promise(lambda: pc.perturbed(PZS001, rel, n, seed=seed, kind=kind),
                           ("rel", "`n`", "seed", "kind"))
    for stage in stages or ():
        assert isinstance(stage, pc.BoucWenParams)


@SLOW
@given(one_bad(n_points=st.integers(2, 50), max_error=st.floats(1e-3, 10),
               T=st.one_of(st.none(), st.floats(1e-3, 0.05)), controller=CONTROLLERS))
def test_robustness_margin(kw):
    keeps_promise(lambda: pc.robustness_margin(reference=pc.Step(1.0), parameters=("P", "K"),
                                               **kw),
                  ("n_points", "max_error", "`T`", "T", "controller"))


@FAST
@given(near(1e-5, 1e-3), st.one_of(st.sampled_from(["etsmc", "my_ctrl", "1bad", "a-b", ""]),
                                   BAD_SCALARS),
       st.one_of(st.sampled_from(["double", "float", "x"]), BAD_SCALARS))
def test_export_c_arguments(dt, name, precision):
    with tempfile.TemporaryDirectory() as folder:
        keeps_promise(lambda: pc.export_c(ETSMC(), PZS001, dt=dt, directory=folder,
                                          name=name, precision=precision),
                      ("dt", "name", "precision"))


# -- the command line, in process -----------------------------------------------------------

CLI_VALUES = st.sampled_from(["nan", "inf", "-inf", "-1", "0", "1e400", "1e-300", "1e308",
                              "abc", "", "1", "0.5", "-0", "1e-12", "100000000"])
CLI_CASES = {
    "check": (["--horizon", "0.005"], ["--horizon", "--omega", "--amplitude", "--Ks",
                                       "--mu", "--sigma", "--reference", "--seed"]),
    "compare": (["--horizon", "0.004"], ["--horizon", "--dt", "--amplitude", "--phi",
                                         "--omega"]),
    "model": (["--amplitudes", "10", "--frequencies", "1"], ["--amplitudes", "--frequencies",
                                                              "--h0"]),
    "synth": (["{dir}/s.csv", "--duration", "0.05"], ["--duration", "--dt", "--amplitude",
                                                      "--frequency", "--noise", "--seed",
                                                      "--param"]),
    "export-c": (["--dir", "{dir}"], ["--dt", "--name", "--precision", "--Ks", "--u-max"]),
}


def _run_cli(argv):
    from piezo_control.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code
    return code, err.getvalue()


@SLOW
@given(st.sampled_from(sorted(CLI_CASES)), st.data())
def test_cli_argv(command, data):
    base, options = CLI_CASES[command]
    option = data.draw(st.sampled_from(options))
    value = data.draw(CLI_VALUES)
    with tempfile.TemporaryDirectory() as folder:
        argv = [command, *(a.format(dir=folder) for a in base)]
        if command in ("check", "compare", "model"):
            argv += ["--out", folder] if command != "compare" else []
        argv += [option, value]
        _arm(ALARM)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", pc.DesignWarning)
                code, err = _run_cli(argv)
        finally:
            _arm(0)
    assert code in (0, 1, 2), (argv, code, err)
    assert "Traceback" not in err, (argv, err)
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1, (argv, err)


# -- the other numeric entry points, one hostile keyword at a time -----------------------------

_TS = np.linspace(0.0, 1.0, 101)
_ES = np.exp(-5 * _TS)
ENTRY_POINTS = {  # name: (function, {keyword: valid strategy})
    "small_signal_tf": (pc.small_signal_tf, {"h0": st.floats(-0.05, 0.05),
                                             "branch": st.sampled_from([1, -1])}),
    "branch_slope": (pc.branch_slope, {"h0": st.floats(-0.05, 0.05),
                                       "branch": st.sampled_from([1, -1])}),
    "piezo_plant": (pc.piezo_plant, {"actuator_tau": st.one_of(st.none(),
                                                               st.floats(1e-6, 1e-2))}),
    "branch_margins": (pc.branch_margins, {"h0": st.floats(-0.05, 0.05)}),
    "pid_gains": (pc.pid_gains, {"bandwidth": st.floats(1.0, 1e4)}),
    "chattering_prediction": (pc.chattering_prediction, {
        "actuator_tau": st.floats(1e-5, 1e-3), "delay": st.floats(0.0, 1e-4),
        "kh": st.one_of(st.none(), st.floats(0.0, 1.0)), "pade_order": st.integers(1, 6)}),
    "simulate_chattering": (pc.simulate_chattering, {
        "T": st.floats(2e-3, 5e-3), "window": st.floats(0.1, 0.9),
        "rtol": st.floats(1e-8, 1e-4), "max_switches": st.integers(10, 2000)}),
    "quantise": (pc.quantise, {"y": st.floats(-10, 10), "quantum": st.floats(1e-6, 1.0)}),
    "run_seed": (pc.run_seed, {"study_seed": st.integers(0, 2**32),
                               "index": st.integers(0, 100)}),
    "inter_event_lower_bound": (pc.inter_event_lower_bound, {
        "xtilde_norm": st.floats(0.0, 1.0), "L": st.one_of(st.none(), st.floats(1.0, 1e3))}),
    "hold_drift": (pc.hold_drift, {"T": st.floats(1e-3, 0.1), "max_hold": st.floats(0, 1e-3)}),
    "sliding_settling_time": (pc.sliding_settling_time, {"e1_0": st.floats(-10, 10),
                                                         "band": st.floats(1e-4, 1.0)}),
    "settling_time": (pc.settling_time, {"t": st.just(_TS), "e": st.just(_ES),
                                         "band": st.floats(1e-3, 1.0)}),
    "steady_state_error": (pc.steady_state_error, {"t": st.just(_TS), "e": st.just(_ES),
                                                   "window": st.floats(1e-3, 1.0)}),
    "excitation": (pc.excitation, {"kind": st.sampled_from(["sine", "mixed", "staircase"]),
                                   "t": st.just(_TS), "amplitude": st.floats(1e-3, 150),
                                   "frequency": st.floats(0.1, 100)}),
    "synthetic_data": (pc.synthetic_data, {"duration": st.floats(1e-2, 0.1),
                                           "dt": st.floats(1e-4, 1e-3),
                                           "noise": st.floats(0, 1), "offset": st.floats(-1, 1),
                                           "h0": st.floats(-0.05, 0.05)}),
    "simulate_output": (pc.simulate_output, {"t": st.just(_T), "u": st.just(_U),
                                             "h0": st.floats(-0.05, 0.05),
                                             "offset": st.floats(-1, 1),
                                             "dt_rtol": st.floats(1e-6, 0.1)}),
    "mse_objective": (pc.mse_objective, {"t": st.just(_T), "u": st.just(_U), "y": st.just(_Y),
                                         "h0": st.floats(-0.05, 0.05)}),
    "default_bounds": (pc.default_bounds, {"t": st.just(_T), "u": st.just(_U),
                                           "y": st.just(_Y), "K": st.floats(1.0, 1e3),
                                           "dt_rtol": st.floats(1e-6, 0.1)}),
    "smc_switching_tf": (pc.smc_switching_tf, {"actuator_tau": st.floats(1e-5, 1e-3),
                                               "kh": st.one_of(st.none(), st.floats(0, 1))}),
    "quantiser_block": (pc.quantiser_block, {"quantum": st.floats(1e-6, 1.0),
                                             "dt": st.floats(1e-5, 1e-2)}),
    "etsmc_controller": (pc.etsmc_controller, {"dt": st.floats(1e-5, 1e-2),
                                               "controller": CONTROLLERS}),
    "periodic_smc_controller": (pc.periodic_smc_controller, {"dt": st.floats(1e-5, 1e-2)}),
    "baseline_open_loops": (pc.baseline_open_loops, {"h0": st.floats(-0.05, 0.05)}),
    "ultimate_band": (pc.ultimate_band, {"controller": CONTROLLERS}),
    "sliding_dynamics": (pc.sliding_dynamics, {"controller": CONTROLLERS}),
    "lipschitz_constant": (pc.lipschitz_constant, {"params": st.sampled_from(
        [PZS001, PZS001.replace(K=1e10, M=1e-10)])}),
}


@pytest.mark.parametrize("name", sorted(ENTRY_POINTS))
@settings(FAST, max_examples=15, deadline=None)
@given(data=st.data())
def test_entry_point(name, data):
    func, valid_kw = ENTRY_POINTS[name]
    kw = data.draw(one_bad(**valid_kw))
    if name == "settling_time" and kw["t"] is _TS and kw["e"] is _ES \
            and isinstance(kw["band"], float) and 0 < kw["band"] < math.inf:
        # inf means "never settles" (documented)
        assert pc.settling_time(**kw) >= 0
        return
    keeps_promise(lambda: func(**kw), (*kw, *(f"`{k}`" for k in kw), "params", "T =",
                                       "controller"))
