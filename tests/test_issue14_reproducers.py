"""Every reproducer of the hardening issue ("nothing written half, no success=True on
garbage, no hang, no traceback"), one test each.

The promise checked everywhere: a call gives a clear ``ValueError``/``TypeError`` whose
message names the argument, or ``success=False`` with a status and a message, or a valid
finite result -- never a hang (each risky call runs under a time limit), another exception
type, or NaN/inf with success. Command-line cases run :func:`piezo_control.cli.main` in
this process under a time limit, with Python's default warning filters (as the command
would see them), and check the exit status, ONE line on stderr and no traceback (an
exception escaping ``main``). The real console script, run as a subprocess, is tested in
test_cli_reproduce.py, test_cli_identify.py and test_cli_interrupt.py.
"""

import contextlib
import io
import json
import math
import os
import signal
import subprocess
import warnings
from contextlib import contextmanager

import numpy as np
import pytest

import piezo_control as pc
from piezo_control import ETSMC, PZS001, Step
from piezo_control.cli import main

# The package imports its modules on first use; import them all now, so that the time
# limits below time the calls, not the first import of python-control and the rest.
for _name in pc.__all__:
    getattr(pc, _name)


pytestmark = pytest.mark.usefixtures("compiled_kernel_loaded")

LIMIT = 10  # seconds per risky call


class Hang(Exception):
    """Raised by the alarm when a call exceeds its time limit."""


@contextmanager
def time_limit(seconds=LIMIT):
    def on_alarm(signum, frame):
        raise Hang(f"call did not return within {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _finite(value):
    arr = np.asarray(value)
    return arr.dtype.kind not in "fc" or bool(np.all(np.isfinite(arr)))


def assert_valid(result):
    """A returned value is valid: ``success=False`` with a message, or finite numbers."""
    success = getattr(result, "success", None)
    if success is False:
        message = getattr(result, "message", None)
        assert isinstance(message, str) and message.strip(), "success=False without a message"
        return result
    if success is True:
        for name in ("outputs", "states", "inputs", "mse", "amplitude", "frequency"):
            if hasattr(result, name):
                assert _finite(getattr(result, name)), f"success=True with non-finite {name}"
        return result
    if isinstance(result, (tuple, list)):
        for item in result:
            assert_valid(item)
    elif isinstance(result, (float, int, np.ndarray, np.floating)):
        assert _finite(result), f"non-finite result {result!r}"
    return result


def promise(call, *names, seconds=LIMIT):
    """Run ``call()`` under a time limit and check the promise.

    Returns the result, or the ``ValueError``/``TypeError`` raised (whose message must
    contain one of ``names``, when given).
    """
    with time_limit(seconds), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            result = call()
        except (ValueError, TypeError) as exc:
            msg = str(exc)
            assert msg.strip(), "an error without a message"
            if names:
                assert any(n in msg for n in names), f"message does not name {names}: {msg}"
            return exc
    return assert_valid(result)


def refused(call, *names, exc=(ValueError, TypeError)):
    """``call()`` must raise ``exc`` whose message names one of ``names``."""
    with time_limit(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(exc) as info:
            call()
    msg = str(info.value)
    assert any(n in msg for n in names), f"message does not name {names}: {msg}"
    return info.value


def cli(*argv, timeout=60):
    """Run the command line in this process; return its exit status, stdout and stderr."""
    argv = [str(a) for a in argv]
    out, err = io.StringIO(), io.StringIO()
    with time_limit(timeout), warnings.catch_warnings(), contextlib.redirect_stdout(out), \
            contextlib.redirect_stderr(err):
        warnings.simplefilter("default")            # shown once, as in a fresh interpreter
        warnings.simplefilter("ignore", DeprecationWarning)
        status = main(argv)
    return subprocess.CompletedProcess(["piezo-control", *argv], status, out.getvalue(),
                                       err.getvalue())


def assert_user_error(proc, *names):
    """Exit status 2, one line on stderr naming one of ``names``, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    if names:
        assert any(n in lines[0] for n in names), lines[0]


def _record(n=2001, dt=5e-4):
    t = np.arange(n) * dt
    u = 50 * np.sin(2 * np.pi * t) + 50
    return t, u, pc.simulate_output(t, u)


# -- 1. files written half ---------------------------------------------------------------

def test_failed_model_run_leaves_nothing(tmp_path):
    out = tmp_path / "res"
    proc = cli("model", "--frequencies", "1e-300", "--out", out, timeout=30)
    assert_user_error(proc, "frequencies")
    assert not out.exists() or not list(out.iterdir())


def test_identify_json_after_all_penalised_fit_is_complete_or_absent(tmp_path):
    t, u, y = _record()
    data = tmp_path / "rec.csv"
    pc.write_csv(data, t, u, y)
    out = tmp_path / "fit.json"
    proc = cli("identify", data, "--bound", "alpha=1e300:1e301", "--max-evals", "200",
               "--no-polish", "--json", out, timeout=60)
    assert "Traceback" not in proc.stderr
    assert proc.returncode in (0, 1, 2), proc.stderr
    if out.exists():  # whatever is written is a complete JSON without NaN
        text = out.read_text()
        json.loads(text, parse_constant=lambda c: pytest.fail(f"JSON holds {c}"))


def test_half_written_synth_row_is_refused(tmp_path):
    # synth writes atomically (a temporary name, then a rename: tests/test_io.py), so an
    # interrupted run leaves no file; a file cut inside a row anyway is refused, naming it
    path = tmp_path / "synth.csv"
    proc = cli("synth", path, "--duration", "1", timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["synth.csv"]  # no temporary left
    text = path.read_text()
    half = text[: len(text) // 2]
    path.write_text(half[: half.rfind(",")])  # the last row ends after its first field
    proc = cli("identify", path, "--max-evals", "50", "--no-polish", timeout=60)
    assert_user_error(proc, "synth.csv")
    assert "line" in proc.stderr


# -- 2. success on garbage ---------------------------------------------------------------

@pytest.mark.parametrize("kwargs", [
    {"bounds": {"alpha": (1e300, 1e301)}},
    {"fixed": {"M": 1e-308}},
    {"fixed": {"M": 1e-300}},
    {"bounds": {"beta": (-10.0, -1.0)}},
], ids=["alpha-1e300", "M-1e-308", "M-1e-300", "beta-negative"])
def test_identify_all_penalised_is_not_success(kwargs):
    t, u, y = _record()
    res = promise(lambda: pc.identify(t, u, y, max_evals=300, polish=False, seed=1,
                                      **kwargs), *kwargs[next(iter(kwargs))])
    if not isinstance(res, Exception) and res.success:
        assert math.isfinite(res.mse)


def test_periodic_engine_nan_outputs_are_failure():
    res = promise(lambda: pc.simulate(Step(1.0), 0.07, trigger="periodic", dt=1e-4,
                                      params=PZS001.replace(B=1e155)), "B")
    if not isinstance(res, Exception):
        assert not res.success or np.all(np.isfinite(res.outputs))


def test_finite_blow_up_is_failure():
    res = promise(lambda: pc.simulate(Step(1.0), 0.01, controller=ETSMC(Ks=1e300)), "Ks")
    if not isinstance(res, Exception):
        assert not res.success, "a blow-up to ~1e295 µm reported as success"
        assert res.status != 0 and res.message


def test_simulate_chattering_negative_window():
    res = promise(lambda: pc.simulate_chattering(window=-1), "window")
    assert isinstance(res, Exception) or not res.success or math.isfinite(res.amplitude)


# -- 3. hangs ------------------------------------------------------------------------------

def test_overflowing_safe_step_does_not_hang():
    promise(lambda: pc.simulate(Step(1.0), 0.01, controller=ETSMC(Ks=1e10, mu=1e300)),
            "mu", "Ks")


def test_simulate_chattering_nan_rtol():
    refused(lambda: pc.simulate_chattering(rtol=math.nan), "rtol")


def test_cli_model_tiny_frequency_refused():
    assert_user_error(cli("model", "--frequencies", "1e-300", timeout=30), "frequencies")


def test_cli_identify_fifo_refused_at_once(tmp_path):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    assert_user_error(cli("identify", fifo, timeout=20), "pipe.csv")


def test_cli_identify_dev_zero_refused():
    assert_user_error(cli("identify", "/dev/zero", timeout=20), "/dev/zero")


# -- 4. no size limit ------------------------------------------------------------------------

@pytest.mark.parametrize("argv, name", [
    (("reproduce", "--dt", "1e-12"), "GiB"),
    (("reproduce", "--horizon", "1e9"), "horizon"),
    (("compare", "--dt", "1e-9"), "GiB"),
    (("synth", "{tmp}/s.csv", "--duration", "1e12"), "GiB"),
    (("synth", "{tmp}/s.csv", "--duration", "1e9", "--dt", "1e6"), "levels"),
    (("identify", "{data}", "--popsize", "100000000"), "popsize"),
], ids=["reproduce-dt", "reproduce-horizon", "compare-dt", "synth-duration",
        "synth-levels", "identify-popsize"])
def test_cli_size_refused_up_front(tmp_path, argv, name):
    data = tmp_path / "rec.csv"
    if "{data}" in argv:
        pc.write_csv(data, *_record())
    argv = [a.format(tmp=tmp_path, data=data) for a in argv]
    if argv[0] == "reproduce":
        argv += ["--out", tmp_path / "o"]
    proc = cli(*argv, timeout=60)
    assert_user_error(proc, name, "budget", "too many", "at most", "<=")
    assert not (tmp_path / "s.csv").exists()


def test_simulate_huge_grid_refused_with_size():
    exc = refused(lambda: pc.simulate(Step(1.0), 1e6), "GiB")
    assert "budget" in str(exc)


def test_simulate_periodic_huge_grid_refused_with_size():
    refused(lambda: pc.simulate(Step(1.0), 1e6, trigger="periodic", dt=1e-4), "GiB")


# -- 5. validators that crash ---------------------------------------------------------------

HUGE = 10**400


@pytest.mark.parametrize("make, name", [
    (lambda: PZS001.replace(M=HUGE), "M"),
    (lambda: PZS001.replace(gamma=HUGE), "gamma"),
    (lambda: ETSMC(Ks=HUGE), "Ks"),
    (lambda: ETSMC(c1=HUGE), "c1"),
    (lambda: Step(HUGE), "amplitude"),
    (lambda: Step(1, time=HUGE), "time"),
    (lambda: pc.Sine(HUGE), "amplitude"),
    (lambda: pc.Sine(1, HUGE), "omega"),
    (lambda: pc.SmoothStep(1, HUGE), "rise_time"),
    (lambda: pc.Multisine([HUGE], [1.0]), "amplitudes"),
    (lambda: pc.Multisine([1.0], [HUGE]), "omegas"),
    (lambda: pc.Actuator(tau=HUGE), "tau"),
    (lambda: pc.Actuator(u_max=HUGE), "u_max"),
    (lambda: pc.Sensor(noise_std=HUGE), "noise_std"),
], ids=lambda v: v if isinstance(v, str) else "")
def test_huge_int_field_named(make, name):
    refused(make, name)


@pytest.mark.parametrize("make, name", [
    (lambda: pc.Sine(1, 1e200), "omega"),
    (lambda: pc.Sine(1e300, 1e10), "amplitude"),
    (lambda: pc.SmoothStep(1, 1e-200), "rise_time"),
    (lambda: pc.SmoothStep(1e300, 1e-10), "rise_time"),
    (lambda: pc.Multisine([1.0], [1e200]), "omegas"),
    (lambda: pc.Multisine([1e308, 1e308], [1.0, 1.0]), "amplitudes"),
], ids=["sine-omega", "sine-product", "smoothstep-rise", "smoothstep-product",
        "multisine-omega", "multisine-sum"])
def test_reference_derived_bounds_overflow_refused(make, name):
    refused(make, name)


@pytest.mark.parametrize("fields, name", [
    ({"K": 1e308}, "K"),
    ({"K": 1e-300, "M": 1e100}, "M"),
    ({"M": 1e-308, "K": 1e308}, "K"),
    ({"B": 1e308, "M": 1e-308}, "B"),
], ids=["K-1e308", "K-tiny-M-huge", "M-tiny-K-huge", "B-huge-M-tiny"])
def test_params_with_non_finite_derived_quantities_refused(fields, name):
    exc = refused(lambda: PZS001.replace(**fields), *fields)
    assert "BoucWenParams" in str(exc)


def test_params_derived_quantities_finite_when_accepted():
    p = PZS001.replace(K=1e10, M=1e-10)  # extreme but representable
    for q in (p.natural_frequency, p.damping_ratio, p.g1, *np.ravel(p.state_matrix())):
        assert math.isfinite(q)


@pytest.mark.parametrize("column, factor", [("y", 1e200), ("t", 1e200)])
def test_identify_scaled_record(column, factor):
    t, u, y = _record()
    data = {"t": t, "u": u, "y": y}
    data[column] = data[column] * factor
    promise(lambda: pc.identify(data["t"], data["u"], data["y"], max_evals=200, polish=False,
                                seed=0), f"`{column}`", column)
    promise(lambda: pc.default_bounds(data["t"], data["u"], data["y"]), f"`{column}`", column)


# -- 6. non-finite signals ------------------------------------------------------------------

def test_bouc_wen_rate_nan():
    refused(lambda: pc.bouc_wen_rate(math.nan, 1.0), "`h`")
    refused(lambda: pc.bouc_wen_rate(0.0, math.inf), "`udot`")


@pytest.mark.parametrize("index", range(6))
def test_smc_law_nan(index):
    from piezo_control.controllers.smc import LawConstants

    args = [0.1, 0.2, 0.3, 1.0, 0.0, 0.0]
    args[index] = math.nan
    names = ("e1", "e2", "h", "xd", "xd_dot", "xd_ddot")
    refused(lambda: pc.smc_law(*args, LawConstants()), f"`{names[index]}`")


@pytest.mark.parametrize("index", range(3))
def test_invert_hysteresis_nan(index):
    args = [1.0, 0.1, 0.0]
    args[index] = math.nan
    refused(lambda: pc.invert_hysteresis(*args), f"`{('w', 'h', 'u_prev')[index]}`")


def test_excitation_nan_time():
    refused(lambda: pc.excitation("sine", [0, math.nan, 1]), "`t`")


def test_event_metrics_nan():
    refused(lambda: pc.event_metrics([0, math.nan]), "t_events")


def test_relay_describing_function_nan():
    refused(lambda: pc.RelayNonlinearity(1).describing_function(math.nan), "A")


def test_sampled_plant_with_inf_input():
    import control as ct

    plant = pc.sampled_piezo_plant(dt=1e-4)
    t = np.arange(300) * 1e-4
    u = np.full_like(t, math.inf)
    res = promise(lambda: ct.input_output_response(plant, t, u), "u")
    if not isinstance(res, Exception):
        assert np.all(np.isfinite(res.outputs)), "inf input gave NaN outputs silently"


def test_etsmc_loop_nan_reference():
    import control as ct

    loop = pc.etsmc_loop(dt=1e-4)
    t = np.arange(50) * 1e-4
    U = np.vstack([np.full_like(t, math.nan), 0 * t, 0 * t])
    res = promise(lambda: ct.input_output_response(loop, t, U), "xd")
    if not isinstance(res, Exception):
        assert np.all(np.isfinite(res.outputs))


# -- 7. silent coercion ---------------------------------------------------------------------

def test_identify_complex_u():
    t, u, y = _record(201)
    refused(lambda: pc.identify(t, u + 1j, y, max_evals=50), "`u`")


def test_bouc_wen_jump_complex():
    refused(lambda: pc.bouc_wen_jump(0.0, 0.0, 1.0 + 1j), "`u1`")
    refused(lambda: pc.bouc_wen_jump([0.0], [0.0], [1.0 + 1j]), "`u1`")


def test_initial_state_bool_refused():
    refused(lambda: pc.simulate(Step(1.0), 0.01, initial_state=[True, 0, 0, 0]),
            "initial_state")


def test_hysteresis_loop_cycles_bool_refused():
    refused(lambda: pc.hysteresis_loop(10.0, cycles=True), "cycles")


# -- 8. two code paths disagree at extremes -------------------------------------------------

@pytest.mark.parametrize("h, u0, u1, gamma", [
    (0.0, -1e308, 1e308, None),
    (0.0, 1e308, -1e308, None),
    (0.0, 0.0, 1e308, -1e3),
    (1.0, 0.0, -1e300, -1e3),
    (0.0, -1e308, 1e308, -1e3),
], ids=["overflow-up", "overflow-down", "gamma-neg-up", "gamma-neg-down", "both"])
def test_bouc_wen_jump_scalar_and_array_agree(h, u0, u1, gamma):
    p = PZS001 if gamma is None else PZS001.replace(gamma=gamma)
    outcomes = []
    for call in (lambda: pc.bouc_wen_jump(h, u0, u1, p),
                 lambda: pc.bouc_wen_jump([h], [u0], [u1], p)):
        with time_limit(), warnings.catch_warnings():
            warnings.simplefilter("error")
            try:
                outcomes.append(float(np.ravel(call())[0]))
            except ValueError as exc:
                assert "u" in str(exc)
                outcomes.append("ValueError")
    a, b = outcomes
    assert a == b or (isinstance(a, float) and isinstance(b, float) and np.isclose(a, b)), \
        outcomes
    assert a == "ValueError" or not math.isnan(a)


def test_bouc_wen_path_extreme_moves():
    with time_limit():
        try:
            h = pc.bouc_wen_path([1e308, -1e308])
        except ValueError as exc:
            assert "`u`" in str(exc)
            return
    assert not np.any(np.isnan(h)), h
    # the path agrees with the jump from the same start
    assert h[1] == pytest.approx(pc.bouc_wen_jump(h[0], 1e308, -1e308))


# -- 9. wrong exception types and unclear messages ------------------------------------------

def test_identify_none_arguments():
    t, u, y = _record(201)
    refused(lambda: pc.identify(None, u, y), "`t`")
    refused(lambda: pc.identify(t, u, None), "`y`")


def test_check_etsmc_bad_arguments():
    refused(lambda: pc.check_etsmc(reference=Step(1.0), T=0.01, points_per_hold=0),
            "points_per_hold")
    refused(lambda: pc.check_etsmc(response="x"), "response")


@pytest.mark.parametrize("call, name", [
    (lambda: pc.response_metrics("x"), "resp"),
    (lambda: pc.observed_hold_drift("x"), "resp"),
    (lambda: pc.smc_law(0, 0, 0, 0, 0, 0, k="x"), "`k`"),
], ids=["response_metrics", "observed_hold_drift", "smc_law"])
def test_wrong_object_type(call, name):
    refused(call, name, exc=TypeError)


@pytest.mark.parametrize("call, name", [
    (lambda: pc.chattering_prediction(kh=math.nan), "kh"),
    (lambda: pc.branch_margins(h0=1e308), "h0"),
    (lambda: pc.pid_gains(bandwidth=1e308), "bandwidth"),
], ids=["chattering-kh", "branch-h0", "pid-bandwidth"])
def test_analysis_extremes(call, name):
    promise(call, name)


def test_strings_name_the_argument():
    refused(lambda: pc.simulate(Step(1.0), 0.01, initial_state=["a", 0, 0, 0]),
            "initial_state")
    refused(lambda: pc.simulate(Step(1.0), 0.01, timepts=["a", "b"]), "timepts")
    refused(lambda: pc.Multisine(["a"], [1.0]), "amplitudes")
    refused(lambda: pc.Multisine([1.0], ["a"]), "omegas")
    refused(lambda: pc.Multisine([1.0], [1.0], phases=["a"]), "phases")


def test_hysteresis_loop_offset_nan_blames_offset():
    exc = refused(lambda: pc.hysteresis_loop(10.0, offset=math.nan), "offset")
    assert "`u`" not in str(exc)


def test_dt_rtol_honoured_and_validated():
    t, u, y = _record(201)
    t = t.copy()
    t[100:] += 2e-3 * 5e-4  # a 0.2 % jitter: refused at 1e-3, accepted at 1e-2
    refused(lambda: pc.default_bounds(t, u, y), "dt_rtol", "uniform", "spacing")
    assert isinstance(pc.default_bounds(t, u, y, dt_rtol=0.01), dict)
    for bad in (math.nan, -1.0, "x"):
        refused(lambda bad=bad: pc.default_bounds(t, u, y, dt_rtol=bad), "dt_rtol")
        refused(lambda bad=bad: pc.identify(t, u, y, dt_rtol=bad, max_evals=20), "dt_rtol")


def test_cli_seed_negative_names_option(tmp_path):
    assert_user_error(cli("synth", tmp_path / "s.csv", "--seed", "-1", timeout=30), "--seed")


def test_cli_params_json_binary_names_path(tmp_path):
    binary = tmp_path / "bin.json"
    binary.write_bytes(bytes(range(256)))
    assert_user_error(cli("synth", tmp_path / "s.csv", "--params-json", binary, timeout=30),
                      "bin.json")


@pytest.mark.parametrize("argv, name", [
    (("model", "--frequencies", "1e308"), "frequencies"),
    (("check", "--reference", "sine", "--omega", "1e200"), "omega"),
])
def test_cli_extreme_values_one_line(argv, name):
    assert_user_error(cli(*argv, timeout=30), name)
