"""The generated C controller is the toolbox's controller: compiled, loaded and replayed.

Proof of identity: the C code from :func:`piezo_control.export.ccode.export_c` is compiled with
the system C compiler (``-ffp-contract=off``: no fused multiply-adds), loaded through
``ctypes`` and fed the measured signals of ``simulate(..., trigger="periodic")``; it must
fire at the same samples and return the same voltages (≤ 1e-12 relative; in fact to the
last bit). The closed-loop C harness is run and compared with the simulation too.
"""

from __future__ import annotations

import ctypes
import math
import re
import shutil
import subprocess

import numpy as np
import pytest

from piezo_control import (
    ETSMC,
    PZS001,
    Actuator,
    Multisine,
    Sine,
    SmoothStep,
    Step,
    simulate,
)
from piezo_control.blocks.plant import zoh_step
from piezo_control.controllers.smc import LawConstants
from piezo_control.export.ccode import C_KEYWORDS, CExport, c_literal, export_c, exportable

CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(
    CC is None, reason="no C compiler (cc or gcc) on PATH: the generated C cannot be compiled")
CFLAGS = ["-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-ffp-contract=off"]

PAPER = ETSMC()
STIFF = ETSMC(c1=300.0, Ks=400.0, sigma=0.4, mu=2.0, L=20.0)
SLOW = ETSMC(c1=20.0, Ks=50.0, sigma=0.05, mu=0.5, L=5.0)
TRACK = ETSMC(c1=50.0, Ks=100.0, sigma=0.5, mu=10.0, L=5.0)   # events at ~1/4 of the samples


# ----------------------------------------------------------------------------
# Compile, load and drive the generated code
# ----------------------------------------------------------------------------
def compile_shared(out: CExport, tmp_path):
    lib = tmp_path / f"lib{out.name}.so"
    subprocess.run([CC, *CFLAGS, "-fPIC", "-shared", str(out.source), "-o", str(lib), "-lm"],
                   check=True, capture_output=True, text=True)
    return CController(ctypes.CDLL(str(lib)), out.name)


def compile_harness(out: CExport, tmp_path):
    exe = tmp_path / f"{out.name}_test"
    subprocess.run([CC, *CFLAGS, str(out.harness), str(out.source), "-o", str(exe), "-lm"],
                   check=True, capture_output=True, text=True)
    return exe


class CController:
    """The compiled ``NAME_step`` with its state, called from Python."""

    def __init__(self, lib, name):
        self._step = getattr(lib, f"{name}_step")
        self._step.restype = ctypes.c_double
        self._step.argtypes = [ctypes.c_void_p, *[ctypes.c_double] * 5,
                               ctypes.POINTER(ctypes.c_int)]
        size = getattr(lib, f"{name}_state_size")
        size.restype = ctypes.c_size_t
        self.state_size = int(size())
        self._state = ctypes.create_string_buffer(self.state_size)
        self._init = getattr(lib, f"{name}_init")
        self._init.argtypes = [ctypes.c_void_p]
        self._event = ctypes.c_int(-1)
        self.reset()

    def reset(self):
        self._init(self._state)

    def step(self, y, v, xd, xd1, xd2):
        u = self._step(self._state, y, v, xd, xd1, xd2, ctypes.byref(self._event))
        return u, self._event.value

    def replay(self, y, v, xd, xd1, xd2):
        """Feed sampled signals open loop; return ``u`` and the event flags."""
        self.reset()
        n = len(y)
        u, ev = np.empty(n), np.empty(n, dtype=int)
        for i, row in enumerate(zip(y.tolist(), v.tolist(), xd.tolist(), xd1.tolist(),
                                    xd2.tolist(), strict=True)):
            u[i], ev[i] = self.step(*row)
        return u, ev


def periodic_run(reference, T, dt, controller, params=PZS001, **kw):
    r = simulate(reference, T, params=params, controller=controller, trigger="periodic", dt=dt,
                 **kw)
    assert r.success, r.message
    return r


def measured_signals(r):
    """``y, ydot`` the engine's controller saw at each sample of a periodic run.

    The response's grid trace is the closed-form flow from the last event, which differs
    from the engine's sample-by-sample plant step by rounding (~1e-16 µm); at the events,
    where the law is evaluated, the exact measured values are recorded (``y_events``,
    ``ydot_events``) and are used here.
    """
    idx = np.searchsorted(r.time, r.t_events)
    y, v = r.output("y").copy(), r.output("ydot").copy()
    y[idx], v[idx] = r.y_events, r.ydot_events
    return y, v


def replay_response(ctrl: CController, r):
    """The measured signals of a periodic run, sample by sample, through the C code."""
    return ctrl.replay(*measured_signals(r), *r.inputs)


def event_times(r, flags):
    return r.time[np.flatnonzero(flags)]


def close_loop_with_python_plant(ctrl: CController, reference, T, dt, stage):
    """The C controller driving the toolbox's exact ZOH plant step (plant.zoh_step)."""
    step = zoh_step(stage, dt)
    n = int(math.floor(T / dt + 1e-9)) + 1
    t = np.arange(n) * dt
    xd, xd1, xd2, _ = (a.tolist() for a in reference.derivatives(t))
    y = v = h = u_prev = 0.0
    ctrl.reset()
    times, volts = [], []
    for i in range(n):
        u, ev = ctrl.step(y, v, xd[i], xd1[i], xd2[i])
        if ev:
            times.append(t[i])
            volts.append(u)
        y, v, h, _, _ = step(y, v, h, u_prev, u)
        u_prev = u
    return np.array(times), np.array(volts)


# ----------------------------------------------------------------------------
# The generated text
# ----------------------------------------------------------------------------
def test_constants_are_the_law_constants_of_the_model(tmp_path):
    model = PZS001.replace(K=61.0, beta=0.02)
    out = export_c(STIFF, model, dt=1e-4, directory=tmp_path)
    k = LawConstants(model, STIFF)
    for name in ("a", "b", "g1", "c1", "Ks", "threshold", "ap", "beta", "gamma"):
        assert out.constants[name] == getattr(k, name), name
    # every literal in the code reads back as exactly the toolbox's number
    text = out.source.read_text()
    lits = dict(re.findall(r"static const double (\w+) = ([^;]+);", text))
    expect = {"A_KM": k.a, "B_BM": k.b, "G1": k.g1, "C1": k.c1, "KS": k.Ks,
              "THETA": k.threshold, "AP": k.ap, "BETA": k.beta, "GAMMA": k.gamma}
    assert {n: float(v) for n, v in lits.items()} == expect
    assert "U_MIN" not in text and "U_MAX" not in text     # no limits: no clipping code


def test_generated_code_is_plain_c99_without_state_or_allocation(tmp_path):
    out = export_c(PAPER, PZS001, dt=1e-4, directory=tmp_path, harness=True)
    for path in (out.header, out.source):
        text = path.read_text(encoding="ascii")            # ASCII only
        includes = set(re.findall(r"#include\s*([<\"][^>\"]+[>\"])", text))
        assert includes <= {"<math.h>", "<stddef.h>", '"etsmc.h"'}, includes
        for banned in ("malloc", "calloc", "free(", "printf", "stdio"):
            assert banned not in text, banned
    # the only file-scope data are constants: the controller is reentrant per state
    assert not re.search(r"^static (?!const)[^(]*;", out.source.read_text(), re.M)
    for marker in ("(8)", "(14)", "(21)", "(2)", "sign(0) = 0"):
        assert marker in out.source.read_text(), marker
    assert out.paths == (out.header, out.source, out.harness)
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob(".*"))


def test_c_literal_round_trips():
    for x in (0.1, 1 / 3, 8.0, -2.5e-300, 5e-324, 1.7976931348623157e308, 0.0, -0.0, 1e22):
        lit = c_literal(x)
        assert float(lit) == x and math.copysign(1, float(lit)) == math.copysign(1, x)
        assert re.fullmatch(r"-?\d+(\.\d*)?(e[+-]\d+)?", lit) and ("." in lit or "e" in lit)
    assert c_literal(0.5, "float") == "0.5f"
    with pytest.raises(ValueError, match="non-finite"):
        c_literal(math.inf)


# ----------------------------------------------------------------------------
# Identity with the simulation
# ----------------------------------------------------------------------------
MISMATCHED = PZS001.replace(K=55.0, alpha=0.6, gamma=0.1)   # the law's model ≠ the stage
LIMITS = Actuator(u_min=0.0, u_max=150.0)


class Case:
    """One identity case: design, reference, horizon, sampling period, model, limits."""

    def __init__(self, controller, reference, T, dt, *, model=None, actuator=None):
        self.controller, self.reference, self.T, self.dt = controller, reference, T, dt
        self.model, self.actuator = model, actuator

    def simulate(self):
        return periodic_run(self.reference, self.T, self.dt, self.controller, model=self.model,
                            actuator=self.actuator)

    def export(self, directory, **kw):
        return export_c(self.controller, PZS001 if self.model is None else self.model,
                        dt=self.dt, directory=directory, actuator=self.actuator, **kw)


CASES = {
    "paper-step": Case(PAPER, Step(1.0), 0.05, 1e-4),
    "paper-sine-5Hz": Case(PAPER, Sine(2.0, omega=2 * np.pi * 5, offset=0.5), 0.4, 1e-4),
    "stiff-multisine": Case(STIFF, Multisine([1.0, 0.4], [2 * np.pi * 3, 2 * np.pi * 17]),
                            0.3, 5e-5),
    "slow-smoothstep-100kHz": Case(SLOW, SmoothStep(3.0, rise_time=0.02), 0.06, 1e-5),
    "track-sine-limits": Case(TRACK, Sine(2.0, omega=40.0, phase=0.3, offset=1.0), 0.3, 1e-4,
                              actuator=LIMITS),
    "track-sine-model-mismatch": Case(TRACK, Sine(1.0, omega=2 * np.pi * 5, offset=1.0), 0.3,
                                      1e-4, model=MISMATCHED),
    "paper-step-mismatch-limits": Case(PAPER, Step(2.5), 0.3, 1e-4, model=MISMATCHED,
                                       actuator=Actuator(u_min=-10.0, u_max=120.0)),
}


@needs_cc
@pytest.mark.parametrize("case", list(CASES))
def test_replay_matches_the_simulation(case, tmp_path):
    c = CASES[case]
    r = c.simulate()
    ctrl = compile_shared(c.export(tmp_path), tmp_path)
    u, ev = replay_response(ctrl, r)
    np.testing.assert_array_equal(event_times(r, ev), r.t_events)
    assert r.n_events > 5
    np.testing.assert_array_equal(u, r.output("u"))           # to the last bit
    # the plain grid traces (closed-form flow, rounding-level different inputs) give the
    # same events and the same commands to 1e-12 of the command range
    u_grid, ev_grid = ctrl.replay(r.output("y"), r.output("ydot"), *r.inputs)
    np.testing.assert_array_equal(ev_grid, ev)
    assert np.max(np.abs(u_grid - u)) <= 1e-12 * np.max(np.abs(u))


@needs_cc
@pytest.mark.parametrize("case", list(CASES))
def test_closed_loop_with_the_python_plant_is_bit_identical(case, tmp_path):
    c = CASES[case]
    r = c.simulate()
    ctrl = compile_shared(c.export(tmp_path), tmp_path)
    t_ev, u_ev = close_loop_with_python_plant(ctrl, c.reference, c.T, c.dt, PZS001)
    np.testing.assert_array_equal(t_ev, r.t_events)
    np.testing.assert_array_equal(u_ev, r.u_events)        # to the last bit


@needs_cc
def test_jump_map_crossing_zero_is_reproduced(tmp_path):
    """A run where a single voltage jump carries h across zero (the crossing branch)."""
    c = CASES["paper-sine-5Hz"]
    r = c.simulate()
    idx = np.searchsorted(r.time, r.t_events)
    h_before, h_after = r.h_events, r.output("h")[idx]
    crossed = np.flatnonzero(np.sign(h_before) * np.sign(h_after) < 0)
    assert crossed.size >= 2, "the test run must cross h = 0 inside a jump"
    ctrl = compile_shared(c.export(tmp_path), tmp_path)
    u, ev = replay_response(ctrl, r)
    np.testing.assert_array_equal(event_times(r, ev), r.t_events)
    # the command after each crossing (which depends on the crossed h) is the toolbox's
    after = idx[np.minimum(crossed + 1, idx.size - 1)]
    np.testing.assert_array_equal(u[after], r.output("u")[after])


@needs_cc
@pytest.mark.parametrize("case", ["track-sine-limits", "paper-step-mismatch-limits"])
def test_voltage_limits_are_reproduced(case, tmp_path):
    c = CASES[case]
    r = c.simulate()
    lo, hi = c.actuator.u_min, c.actuator.u_max
    n_lo, n_hi = int(np.sum(r.u_events == lo)), int(np.sum(r.u_events == hi))
    assert n_hi > 0 and (n_lo > 0 or case != "track-sine-limits"), "the limits must bite"
    # without limits the law's commands leave [lo, hi]
    free = periodic_run(c.reference, c.T, c.dt, c.controller, model=c.model)
    assert np.min(free.u_events) < lo or np.max(free.u_events) > hi
    out = c.export(tmp_path)
    assert "U_MIN" in out.source.read_text() and "U_MAX" in out.source.read_text()
    u, ev = replay_response(compile_shared(out, tmp_path), r)
    np.testing.assert_array_equal(event_times(r, ev), r.t_events)
    np.testing.assert_array_equal(u, r.output("u"))
    assert np.min(u) >= lo and np.max(u) <= hi


@needs_cc
def test_model_differs_from_stage(tmp_path):
    """The exported law uses the model it is given: exported with the stage instead, it
    would not reproduce a run whose model differs from the stage."""
    c = CASES["track-sine-model-mismatch"]
    r = c.simulate()
    wrong = export_c(c.controller, PZS001, dt=c.dt, directory=tmp_path, name="wrong")
    u, _ = replay_response(compile_shared(wrong, tmp_path), r)
    assert np.max(np.abs(u - r.output("u"))) > 1e-3
    right = compile_shared(c.export(tmp_path), tmp_path)
    u, _ = replay_response(right, r)
    np.testing.assert_array_equal(u, r.output("u"))


# ----------------------------------------------------------------------------
# The C harness: closed loop with the stage in C
# ----------------------------------------------------------------------------
def run_harness(exe, n, *args):
    res = subprocess.run([str(exe), str(n), *map(str, args)], check=True,
                         capture_output=True, text=True)
    lines = res.stdout.splitlines()
    assert lines[0] == "t,y,ydot,u,event"
    data = np.array([[float(x) for x in line.split(",")] for line in lines[1:]])
    assert data.shape == (n, 5)
    return data


@needs_cc
@pytest.mark.parametrize("which", ["step", "sine", "sine-limits-mismatch"])
def test_harness_matches_the_simulation(which, tmp_path):
    dt, T = 1e-4, 0.2
    n = int(round(T / dt)) + 1
    controller, model, actuator = STIFF, None, None
    if which == "step":
        ref, args = Step(1.5, time=0.01), ("step", 1.5, 0.01)
    else:
        ref, args = Sine(2.0, omega=40.0, phase=0.3, offset=1.0), ("sine", 2.0, 40.0, 0.3, 1.0)
    if which == "sine-limits-mismatch":
        controller, model, actuator = TRACK, MISMATCHED, LIMITS
    r = periodic_run(ref, T, dt, controller, model=model, actuator=actuator)
    out = export_c(controller, PZS001 if model is None else model, dt=dt, directory=tmp_path,
                   actuator=actuator, harness=True, stage=PZS001)
    data = run_harness(compile_harness(out, tmp_path), n, *args)
    np.testing.assert_array_equal(data[:, 0], r.time)
    np.testing.assert_array_equal(event_times(r, data[:, 4]), r.t_events)
    assert np.max(np.abs(data[:, 1] - r.output("y"))) <= 1e-9
    assert np.max(np.abs(data[:, 2] - r.output("ydot"))) <= 1e-9 * max(
        1.0, np.max(np.abs(r.output("ydot"))))
    np.testing.assert_allclose(data[:, 3], r.output("u"), rtol=1e-12, atol=0)


@needs_cc
def test_harness_rejects_bad_arguments(tmp_path):
    out = export_c(PAPER, PZS001, dt=1e-4, directory=tmp_path, harness=True)
    exe = compile_harness(out, tmp_path)
    for args in ([], ["10"], ["x", "step", "1"], ["10", "ramp", "1"], ["10", "step", "abc"],
                 ["10", "sine", "1"], ["0", "step", "1"], ["10", "step", "nan"]):
        res = subprocess.run([str(exe), *args], capture_output=True, text=True)
        assert res.returncode == 2 and "usage" in res.stderr, args


# ----------------------------------------------------------------------------
# Single precision: measured deviations over a 10 s run
# ----------------------------------------------------------------------------
FLOAT_T, FLOAT_DT = 10.0, 1e-4
FLOAT_REF = Sine(1.0, omega=2 * np.pi, offset=1.0)


# Bounds measured with gcc 12 on x86-64 (the measured values in the comments), with margin.
FLOAT_BOUNDS = {
    # open loop: max |du| at the events both fire (V), all samples (V), mismatched events
    # closed loop: max |dy| (um), steady tracking error over double's, event-count change
    "paper": {"du_common": 0.15, "du_all": 0.3, "mismatch": 0.15,          # 0.048, 0.114, 8 %
              "dy": 5e-3, "err_ratio": 1.1, "n_change": 0.01},          # 1.6e-3, 1.00, 0.02 %
    "track": {"du_common": 0.15, "du_all": 3.0, "mismatch": 0.01,          # 0.053, 1.12, 2 ev.
              "dy": 2e-3, "err_ratio": 1.3, "n_change": 0.01},          # 4.5e-4, 1.06, 0.16 %
}
FLOAT_DESIGNS = {"paper": PAPER, "track": TRACK}


@needs_cc
@pytest.mark.parametrize("design", list(FLOAT_DESIGNS))
def test_float_precision_deviation_open_loop(design, tmp_path):
    bounds = FLOAT_BOUNDS[design]
    r = periodic_run(FLOAT_REF, FLOAT_T, FLOAT_DT, FLOAT_DESIGNS[design])
    out = export_c(FLOAT_DESIGNS[design], PZS001, dt=FLOAT_DT, directory=tmp_path,
                   precision="float", name="etsmc_f")
    assert "static const float" in out.source.read_text()
    ctrl = compile_shared(out, tmp_path)
    u, ev = replay_response(ctrl, r)
    ref_u = r.output("u")
    ev_ref = np.zeros(r.time.size, dtype=bool)
    ev_ref[np.searchsorted(r.time, r.t_events)] = True
    common = ev_ref & ev.astype(bool)
    # at the events both fire: the law in single precision, with the internal model's h
    # after a (slightly) different voltage history; overall: also the commands held from
    # events shifted by one sample (up to 2 Ks / g1 when sign(s) differs)
    du_common = np.max(np.abs(u - ref_u)[common])
    du_all = np.max(np.abs(u - ref_u))
    mismatch = int(np.sum(ev_ref != ev.astype(bool)))
    print(f"\nfloat ({design}), open-loop replay of {FLOAT_T:g} s: max |du| = {du_common:.3g} V "
          f"at common events, {du_all:.3g} V overall (max |u| = {np.max(np.abs(ref_u)):.3g} V);"
          f" {mismatch} event mismatches out of {r.n_events} events, {r.time.size} samples")
    assert du_common <= bounds["du_common"]
    assert du_all <= bounds["du_all"]
    assert mismatch <= bounds["mismatch"] * r.n_events


@needs_cc
@pytest.mark.parametrize("design", list(FLOAT_DESIGNS))
def test_float_precision_deviation_closed_loop(design, tmp_path):
    bounds = FLOAT_BOUNDS[design]
    n = int(round(FLOAT_T / FLOAT_DT)) + 1
    r = periodic_run(FLOAT_REF, FLOAT_T, FLOAT_DT, FLOAT_DESIGNS[design])
    out = export_c(FLOAT_DESIGNS[design], PZS001, dt=FLOAT_DT, directory=tmp_path,
                   precision="float", harness=True)
    data = run_harness(compile_harness(out, tmp_path), n, "sine", 1.0, 2 * np.pi, 0.0, 1.0)
    dy = np.max(np.abs(data[:, 1] - r.output("y")))
    steady = r.time >= 1.0
    err_f = np.max(np.abs(data[steady, 1] - r.inputs[0][steady]))
    err_d = np.max(np.abs(r.output("e")[steady]))
    n_f, n_d = int(data[:, 4].sum()), r.n_events
    print(f"\nfloat ({design}), closed loop {FLOAT_T:g} s: max |dy| = {dy:.3g} um; max "
          f"tracking error after 1 s {err_f:.4g} um (double: {err_d:.4g} um); events {n_f} "
          f"(double: {n_d})")
    assert dy <= bounds["dy"]
    assert err_f <= bounds["err_ratio"] * err_d
    assert abs(n_f - n_d) <= bounds["n_change"] * n_d


# ----------------------------------------------------------------------------
# Bad arguments
# ----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"dt": 0.0}, ValueError, "`dt` must be > 0"),
        ({"dt": -1e-4}, ValueError, "`dt` must be > 0"),
        ({"dt": math.nan}, ValueError, "`dt` must be finite"),
        ({"dt": math.inf}, ValueError, "`dt` must be finite"),
        ({"dt": "1e-4"}, TypeError, "`dt` must be a real number"),
        ({"precision": "half"}, ValueError, "`precision` must be one of 'double', 'float'"),
        ({"name": "1abc"}, ValueError, "`name` must be a C identifier"),
        ({"name": "my-ctrl"}, ValueError, "`name` must be a C identifier"),
        ({"name": "_etsmc"}, ValueError, "`name` must be a C identifier"),
        ({"name": ""}, ValueError, "`name` must be a C identifier"),
        ({"name": "double"}, ValueError, "`name` must not be a C keyword"),
        ({"name": "x" * 21}, ValueError, "at most 20 characters"),
        ({"name": 3}, TypeError, "`name` must be a string"),
        ({"actuator": (0.0, 150.0)}, TypeError, "`actuator` must be an Actuator"),
        ({"harness": 1}, TypeError, "`harness` must be True or False"),
        ({"stage": {"M": 1}}, TypeError, "`stage` must be a BoucWenParams"),
    ],
)
def test_bad_arguments(kwargs, exc, match, tmp_path):
    args = {"dt": 1e-4, "directory": tmp_path, **kwargs}
    with pytest.raises(exc, match=re.escape(match)):
        export_c(PAPER, PZS001, **args)
    assert not list(tmp_path.iterdir())


def test_bad_directory(tmp_path):
    with pytest.raises(ValueError, match="`directory` does not exist"):
        export_c(PAPER, PZS001, dt=1e-4, directory=tmp_path / "missing")
    afile = tmp_path / "file.txt"
    afile.write_text("x")
    with pytest.raises(ValueError, match="`directory` is not a directory"):
        export_c(PAPER, PZS001, dt=1e-4, directory=afile)
    with pytest.raises(TypeError, match="`directory` must be a path"):
        export_c(PAPER, PZS001, dt=1e-4, directory=None)


def test_wrong_controller_and_model_types(tmp_path):
    from piezo_control import BoundaryLayerSMC

    with pytest.raises(TypeError, match="`controller` must be an ETSMC.*BoundaryLayerSMC"):
        export_c(BoundaryLayerSMC(), PZS001, dt=1e-4, directory=tmp_path)
    with pytest.raises(TypeError, match="`controller` must be an ETSMC"):
        exportable("etsmc")
    assert exportable(PAPER) == "etsmc"
    with pytest.raises(TypeError, match="`model` must be a BoucWenParams, got dict"):
        export_c(PAPER, PZS001.as_dict(), dt=1e-4, directory=tmp_path)


def test_c_keywords_cover_c99():
    for kw in ("int", "restrict", "inline", "_Bool", "static", "while", "sizeof"):
        assert kw in C_KEYWORDS


def test_overwrite_is_atomic_and_leaves_no_temporary_files(tmp_path):
    first = export_c(PAPER, PZS001, dt=1e-4, directory=tmp_path)
    text1 = first.source.read_text()
    second = export_c(STIFF, PZS001, dt=1e-4, directory=tmp_path)
    assert second.source.read_text() != text1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["etsmc.c", "etsmc.h"]


# ----------------------------------------------------------------------------
# Command line
# ----------------------------------------------------------------------------
def _cli(argv):
    from piezo_control.cli import build_parser

    args = build_parser().parse_args(argv)
    return args.func(args)


def test_cli_export_c(tmp_path, capsys):
    import json

    model = PZS001.replace(K=60.0)
    (tmp_path / "m.json").write_text(json.dumps(model.as_dict()))
    (tmp_path / "stage.json").write_text(json.dumps(model.as_dict()))
    out_dir = tmp_path / "out" / "c"
    code = _cli(["export-c", "--dir", str(out_dir), "--name", "stage_x", "--dt", "5e-5",
                 "--c1", "50", "--Ks", "100", "--sigma", "0.5", "--mu", "10", "--L", "5",
                 "--model-json", str(tmp_path / "m.json"), "--u-min", "0", "--u-max", "150",
                 "--params-json", str(tmp_path / "stage.json"),
                 "--harness", "--precision", "float"])
    assert code == 0
    assert sorted(p.name for p in out_dir.iterdir()) == ["stage_x.c", "stage_x.h",
                                                         "stage_x_test.c"]
    assert "wrote" in capsys.readouterr().out
    text = (out_dir / "stage_x.c").read_text()
    expect = export_c(TRACK, model, dt=5e-5, directory=tmp_path, name="stage_x",
                      precision="float", actuator=Actuator(u_min=0.0, u_max=150.0),
                      harness=True)
    assert text == expect.source.read_text()
    assert "#define stage_x_DT 5.0000000000000002e-05" in (out_dir / "stage_x.h").read_text()


def test_cli_export_c_defaults_and_errors(tmp_path):
    assert _cli(["export-c", "--dir", str(tmp_path / "cli")]) == 0
    expect = export_c(PAPER, PZS001, dt=1e-4, directory=tmp_path)
    assert (tmp_path / "cli" / "etsmc.c").read_text() == expect.source.read_text()
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        _cli(["export-c", "--dir", str(tmp_path), "--model-json", str(tmp_path / "bad.json")])
    (tmp_path / "few.json").write_text('{"M": 1.0}')
    with pytest.raises(ValueError, match="missing BoucWenParams field"):
        _cli(["export-c", "--dir", str(tmp_path), "--model-json", str(tmp_path / "few.json")])
    with pytest.raises(ValueError, match="ETSMC.sigma"):
        _cli(["export-c", "--dir", str(tmp_path), "--sigma", "2"])
    with pytest.raises(ValueError, match="`name` must be a C identifier"):
        _cli(["export-c", "--dir", str(tmp_path), "--name", "a-b"])
