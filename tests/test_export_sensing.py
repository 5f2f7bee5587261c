"""The generated C controller with a velocity estimator is the toolbox's sensed controller.

Proof of identity for ``export_c(..., sensor=Sensor(velocity=...))``: the compiled C code
(``-ffp-contract=off``, through ``ctypes``) is fed, sample by sample, the measured position
``quantise(y + noise)`` of ``simulate(..., sensor=..., trigger="periodic")`` — and NaN for
the velocity argument, which it must ignore — and has to fire at the same samples and
return the same voltages, to the last bit, for each estimator (backward difference, Levant,
Kalman, Luenberger and disturbance observers), with noise, quantisation, voltage limits and
a model that differs from the stage. The C harness with the sensor path is compared with
the simulation too.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import scipy.linalg
from test_export import (
    LIMITS,
    MISMATCHED,
    PAPER,
    TRACK,
    compile_harness,
    compile_shared,
    event_times,
    needs_cc,
    run_harness,
)

from piezo_control import PZS001, Actuator, Sensor, Sine, Step, simulate
from piezo_control.blocks.plant import zoh_step
from piezo_control.export.ccode import export_c, exportable
from piezo_control.sensing.estimators import (
    LEVANT_LAMBDA0,
    LEVANT_LAMBDA1,
    BackwardDifference,
    kalman_gain,
    luenberger_gain,
)
from piezo_control.sensing.sensor import quantise


class SensedCase:
    """One identity case: design, reference, horizon, dt, sensor, model, limits."""

    def __init__(self, controller, reference, T, dt, sensor, *, model=None, actuator=None):
        self.controller, self.reference, self.T, self.dt = controller, reference, T, dt
        self.sensor, self.model, self.actuator = sensor, model, actuator

    @property
    def law_model(self):
        return PZS001 if self.model is None else self.model

    def simulate(self):
        r = simulate(self.reference, self.T, params=PZS001, model=self.model,
                     controller=self.controller, trigger="periodic", dt=self.dt,
                     actuator=self.actuator, sensor=self.sensor)
        assert r.success, r.message
        return r

    def export(self, directory, **kw):
        return export_c(self.controller, self.law_model, dt=self.dt, directory=directory,
                        actuator=self.actuator, sensor=self.sensor, **kw)


POLES = (0.6 + 0.2j, 0.6 - 0.2j)
SINE5 = Sine(1.0, omega=2 * np.pi * 5, offset=1.0)
SINE40 = Sine(2.0, omega=40.0, phase=0.3, offset=1.0)
CASES = {
    "difference-noise-quantum": SensedCase(
        TRACK, SINE5, 0.1, 1e-4,
        Sensor(noise_std=2e-4, quantum=1e-4, velocity="difference", seed=1)),
    "difference-clean-mismatch": SensedCase(
        TRACK, SINE5, 0.2, 1e-4, Sensor(velocity="difference"), model=MISMATCHED),
    "levant-noise-limits": SensedCase(
        TRACK, SINE40, 0.3, 1e-4,
        Sensor(noise_std=1e-3, quantum=5e-4, velocity="levant", seed=2), actuator=LIMITS),
    "levant-L-mismatch": SensedCase(
        PAPER, Step(1.0), 0.1, 1e-4,
        Sensor(noise_std=1e-4, velocity="levant", levant_L=5e3, seed=3), model=MISMATCHED),
    "kalman-noise-quantum-mismatch-limits": SensedCase(
        PAPER, Step(2.5), 0.3, 1e-4,
        Sensor(noise_std=1e-3, quantum=1e-3, velocity="observer", seed=4),
        model=MISMATCHED, actuator=Actuator(u_min=-10.0, u_max=120.0)),
    "kalman-sine-50kHz": SensedCase(
        TRACK, Sine(2.0, omega=2 * np.pi * 5, offset=0.5), 0.2, 2e-5,
        Sensor(noise_std=5e-4, velocity="observer", process_noise=0.05, seed=5)),
    "luenberger-noise-mismatch-limits": SensedCase(
        TRACK, SINE40, 0.3, 1e-4,
        Sensor(noise_std=5e-4, quantum=2e-4, velocity="observer", observer="luenberger",
               observer_poles=POLES, seed=6), model=MISMATCHED, actuator=LIMITS),
    "disturbance-noise-quantum-mismatch-limits": SensedCase(
        PAPER, Step(2.5), 0.3, 1e-4,
        Sensor(noise_std=1e-3, quantum=1e-3, velocity="observer", observer="disturbance",
               seed=7), model=MISMATCHED, actuator=Actuator(u_min=-10.0, u_max=120.0)),
    "disturbance-sine-mismatch-limits": SensedCase(
        TRACK, SINE40, 0.3, 1e-4,
        Sensor(noise_std=5e-4, velocity="observer", observer="disturbance",
               disturbance_noise=3e-3, process_noise=0.05, seed=8),
        model=MISMATCHED, actuator=LIMITS),
}


def true_samples(r, stage, dt):
    """The stage's exact ``y, ẏ`` at every sample of a periodic run.

    The response reports ``y`` between events through the closed-form flow from the last
    event, which differs from the engine's sample-by-sample ZOH step by rounding; the
    estimators integrate every sample, so the exact per-sample values are rebuilt here by
    driving the toolbox's ZOH step (:func:`piezo_control.blocks.plant.zoh_step`, the step the
    engine runs) with the run's commands, and checked against the recorded event values.
    """
    step = zoh_step(stage, dt)
    u = r.output("u").tolist()
    y = np.empty(len(u))
    v = np.empty(len(u))
    yk = vk = h = u_prev = 0.0
    for i, ui in enumerate(u):
        y[i], v[i] = yk, vk
        yk, vk, h, _, _ = step(yk, vk, h, u_prev, ui)
        u_prev = ui
    idx = np.searchsorted(r.time, r.t_events)
    np.testing.assert_array_equal(y[idx], r.y_events)       # the engine's values, exactly
    np.testing.assert_array_equal(v[idx], r.ydot_events)
    assert np.max(np.abs(y - r.output("y"))) <= 1e-12 * max(1.0, np.max(np.abs(y)))
    return y, v


def measured_position(r, sensor, stage, dt):
    """What the ADC gives at each sample: ``quantise(y + noise)`` with the run's noise."""
    y, _ = true_samples(r, stage, dt)
    noise = sensor.noise(y.size, seed=sensor.seed)
    return quantise(y + noise, sensor.quantum)


@needs_cc
@pytest.mark.parametrize("case", list(CASES))
def test_replay_with_estimator_matches_the_simulation(case, tmp_path):
    c = CASES[case]
    r = c.simulate()
    assert r.n_events > 5
    ym = measured_position(r, c.sensor, PZS001, c.dt)
    out = c.export(tmp_path)
    assert out.kind == exportable(c.controller, c.sensor) != "etsmc"
    ctrl = compile_shared(out, tmp_path)
    xd, xd1, xd2 = r.inputs
    # the velocity argument is ignored: NaN there would fire the trigger at every sample
    u, ev = ctrl.replay(ym, np.full(ym.size, np.nan), xd, xd1, xd2)
    np.testing.assert_array_equal(event_times(r, ev), r.t_events)
    np.testing.assert_array_equal(u, r.output("u"))           # to the last bit
    # the hold path is exercised too, except with Levant, whose chattering of a few
    # lambda0 L dt exceeds the trigger level at every sample
    assert r.n_events < r.time.size or case.startswith("levant")


@needs_cc
@pytest.mark.parametrize("case", list(CASES))
def test_closed_loop_with_estimator_and_python_plant(case, tmp_path):
    """The C controller behind the sensor path (noise, quantiser) drives the toolbox's
    exact ZOH plant step: the same events and commands as the engine's sensed run."""
    c = CASES[case]
    r = c.simulate()
    ctrl = compile_shared(c.export(tmp_path), tmp_path)
    step = zoh_step(PZS001, c.dt)
    n = r.time.size
    noise = c.sensor.noise(n).tolist()
    xd, xd1, xd2 = (a.tolist() for a in r.inputs)
    y = v = h = u_prev = 0.0
    ctrl.reset()
    us, evs = np.empty(n), np.empty(n, dtype=int)
    for i in range(n):
        us[i], evs[i] = ctrl.step(float(quantise(y + noise[i], c.sensor.quantum)), 0.0,
                                  xd[i], xd1[i], xd2[i])
        y, v, h, _, _ = step(y, v, h, u_prev, us[i])
        u_prev = us[i]
    np.testing.assert_array_equal(event_times(r, evs), r.t_events)
    np.testing.assert_array_equal(us, r.output("u"))


@needs_cc
def test_estimator_changes_the_commands(tmp_path):
    """Exported without the sensor, the controller (fed the true velocity as ydot) does
    not reproduce a sensed run: the estimator in the C code is what makes it match."""
    c = CASES["kalman-noise-quantum-mismatch-limits"]
    r = c.simulate()
    ym = measured_position(r, c.sensor, PZS001, c.dt)
    _, v = true_samples(r, PZS001, c.dt)
    plain = export_c(c.controller, c.law_model, dt=c.dt, directory=tmp_path, name="plain",
                     actuator=c.actuator)
    u, _ = compile_shared(plain, tmp_path).replay(ym, v, *r.inputs)
    assert np.max(np.abs(u - r.output("u"))) > 1e-3


# ----------------------------------------------------------------------------
# The constants written into the code
# ----------------------------------------------------------------------------
def literals(out):
    text = out.source.read_text()
    return {n: float(v) for n, v in re.findall(r"static const double (\w+) = ([^;]+);", text)}


def test_observer_constants_against_independent_references(tmp_path):
    model = MISMATCHED
    dt = 1e-4
    s = Sensor(noise_std=1e-3, quantum=1e-3, velocity="observer")
    lit = literals(export_c(PAPER, model, dt=dt, directory=tmp_path, sensor=s))
    # Ad = expm(A dt), Bd = (I - Ad)[1, 0]^T of (1), from scipy's matrix exponential
    a, b = model.K / model.M, model.B / model.M
    ad = scipy.linalg.expm(np.array([[0.0, 1.0], [-a, -b]]) * dt)
    bd = (np.eye(2) - ad)[:, 0]
    got_ad = np.array([[lit["AD00"], lit["AD01"]], [lit["AD10"], lit["AD11"]]])
    np.testing.assert_allclose(got_ad, ad, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose([lit["BD0"], lit["BD1"]], bd, rtol=1e-9, atol=1e-16)
    assert lit["OBS_P"] == model.P
    # the Kalman gain of the sensor's design (measurement std sqrt(noise^2 + q^2/12)) ...
    gain = kalman_gain(model, dt, math.sqrt(1e-6 + 1e-6 / 12), 0.01)[0]
    assert (lit["OBS_KY"], lit["OBS_KV"]) == gain
    # ... is the stationary solution: K = P C^T / (C P C^T + R) with P from iterating the
    # Riccati recursion (independent of scipy's DARE solver)
    r_var = 1e-6 + 1e-6 / 12
    q = 0.01 ** 2 * np.outer(bd, bd)
    p = np.eye(2)
    for _ in range(20000):
        k = p[:, 0] / (p[0, 0] + r_var)
        p = ad @ ((np.eye(2) - np.outer(k, [1.0, 0.0])) @ p) @ ad.T + q
    np.testing.assert_allclose(gain, p[:, 0] / (p[0, 0] + r_var), rtol=1e-6)


def test_luenberger_levant_difference_constants(tmp_path):
    dt = 5e-5
    s = Sensor(velocity="observer", observer="luenberger", observer_poles=POLES)
    lit = literals(export_c(TRACK, PZS001, dt=dt, directory=tmp_path, sensor=s, name="lu"))
    gain = np.array([lit["OBS_KY"], lit["OBS_KV"]])
    assert tuple(gain) == luenberger_gain(PZS001, dt, POLES)
    ad = np.array([[lit["AD00"], lit["AD01"]], [lit["AD10"], lit["AD11"]]])
    # the poles of the error dynamics (I - gain C) Ad are the requested ones
    eig = np.linalg.eigvals((np.eye(2) - np.outer(gain, [1.0, 0.0])) @ ad)
    np.testing.assert_allclose(sorted(eig, key=lambda z: z.imag), sorted(POLES,
                               key=lambda z: z.imag), atol=1e-9)
    lev = literals(export_c(TRACK, PZS001, dt=dt, directory=tmp_path, name="lev",
                            sensor=Sensor(velocity="levant", levant_L=2.5e4)))
    assert lev["LEV_DT"] == dt
    assert lev["LEV_K1"] == pytest.approx(1.5 * math.sqrt(2.5e4) * dt, rel=1e-15)
    assert lev["LEV_K0"] == pytest.approx(1.1 * 2.5e4 * dt, rel=1e-15)
    assert (LEVANT_LAMBDA0, LEVANT_LAMBDA1) == (1.1, 1.5)
    diff = literals(export_c(TRACK, PZS001, dt=dt, directory=tmp_path, name="dif",
                             sensor=Sensor(velocity="difference")))
    assert diff["INV_DT"] == 1.0 / dt == 20000.0
    assert BackwardDifference(dt).step((0.0,), 1.0, 0.0)[0] == diff["INV_DT"]


def test_exact_velocity_exports_as_without_sensor(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    plain = export_c(TRACK, PZS001, dt=1e-4, directory=a, harness=True)
    exact = export_c(TRACK, PZS001, dt=1e-4, directory=b, harness=True,
                     sensor=Sensor(noise_std=1e-3, quantum=1e-3, velocity="exact"))
    assert exact.kind == plain.kind == "etsmc"
    assert plain.source.read_text() == exact.source.read_text()
    assert plain.header.read_text() == exact.header.read_text()
    assert "#define etsmc_VELOCITY_ESTIMATED 0" in plain.header.read_text()


def test_header_documents_the_ignored_velocity(tmp_path):
    out = export_c(PAPER, PZS001, dt=1e-4, directory=tmp_path,
                   sensor=Sensor(noise_std=1e-3, velocity="levant"))
    text = out.header.read_text(encoding="ascii")
    assert "#define etsmc_VELOCITY_ESTIMATED 1" in text
    assert "ydot\n * argument is IGNORED" in text or "argument is IGNORED" in text
    assert "neither adds noise nor quantises" in text
    for path in (out.header, out.source):
        assert max(len(line) for line in path.read_text().splitlines()) <= 100


# ----------------------------------------------------------------------------
# The harness with the sensor path (quantiser; no noise)
# ----------------------------------------------------------------------------
HARNESS_SENSORS = {
    "difference": Sensor(velocity="difference", quantum=1e-4),
    "levant": Sensor(velocity="levant", quantum=5e-4),
    "kalman": Sensor(velocity="observer", quantum=1e-3),
    "luenberger": Sensor(velocity="observer", observer="luenberger", observer_poles=POLES,
                         quantum=2e-4),
    "exact-quantised": Sensor(velocity="exact", quantum=1e-3),
    "disturbance": Sensor(velocity="observer", observer="disturbance", quantum=1e-3),
}


@needs_cc
@pytest.mark.parametrize("which", list(HARNESS_SENSORS))
def test_harness_with_sensor_matches_the_simulation(which, tmp_path):
    dt, T = 1e-4, 0.2
    n = int(round(T / dt)) + 1
    sensor = HARNESS_SENSORS[which]
    r = simulate(SINE40, T, params=PZS001, model=MISMATCHED, controller=TRACK,
                 trigger="periodic", dt=dt, actuator=LIMITS, sensor=sensor)
    assert r.success, r.message
    out = export_c(TRACK, MISMATCHED, dt=dt, directory=tmp_path, actuator=LIMITS,
                   harness=True, stage=PZS001, sensor=sensor)
    assert "SENSOR_QUANTUM" in out.harness.read_text()
    data = run_harness(compile_harness(out, tmp_path), n, "sine", 2.0, 40.0, 0.3, 1.0)
    np.testing.assert_array_equal(event_times(r, data[:, 4]), r.t_events)
    np.testing.assert_allclose(data[:, 3], r.output("u"), rtol=1e-12, atol=0)
    assert np.max(np.abs(data[:, 1] - r.output("y"))) <= 1e-9


# ----------------------------------------------------------------------------
# Single precision with an estimator; refusals
# ----------------------------------------------------------------------------
@needs_cc
@pytest.mark.parametrize("velocity", ["difference", "levant", "observer"])
def test_float_precision_with_estimator(velocity, tmp_path):
    dt, T = 1e-4, 1.0
    n = int(round(T / dt)) + 1
    sensor = Sensor(velocity=velocity)
    ref = Sine(1.0, omega=2 * np.pi, offset=1.0)
    r = simulate(ref, T, controller=TRACK, trigger="periodic", dt=dt, sensor=sensor)
    out = export_c(TRACK, PZS001, dt=dt, directory=tmp_path, precision="float",
                   harness=True, sensor=sensor)
    assert "static const float" in out.source.read_text()
    data = run_harness(compile_harness(out, tmp_path), n, "sine", 1.0, 2 * np.pi, 0.0, 1.0)
    dy = np.max(np.abs(data[:, 1] - r.output("y")))
    print(f"\nfloat with {velocity}: max |dy| = {dy:.3g} um over {T:g} s")
    assert dy <= 5e-3


def test_exportable_refuses_what_it_cannot_export(tmp_path):
    est = BackwardDifference(1e-4)
    for bad in (est, "levant", {"velocity": "levant"}):
        with pytest.raises(TypeError, match="`sensor` must be a piezo_control.Sensor"):
            exportable(PAPER, bad)
        with pytest.raises(TypeError, match="`sensor` must be a piezo_control.Sensor"):
            export_c(PAPER, PZS001, dt=1e-4, directory=tmp_path, sensor=bad)
    assert not list(tmp_path.iterdir())
    assert exportable(PAPER, Sensor(velocity="levant")) == "etsmc+levant"
    assert exportable(PAPER, Sensor(velocity="observer", observer="luenberger",
                                    observer_poles=POLES)) == "etsmc+luenberger"
    assert exportable(PAPER, Sensor()) == exportable(PAPER) == "etsmc"


# ----------------------------------------------------------------------------
# Command line
# ----------------------------------------------------------------------------
def _cli(argv):
    from piezo_control.cli import build_parser

    args = build_parser().parse_args(argv)
    return args.func(args)


@pytest.mark.parametrize(
    ("options", "sensor"),
    [
        (["--velocity", "difference"], Sensor(velocity="difference")),
        (["--velocity", "levant", "--levant-L", "2e4"], Sensor(velocity="levant",
                                                               levant_L=2e4)),
        (["--velocity", "levant"], Sensor(velocity="levant")),
        (["--velocity", "observer", "--noise-std", "1e-3", "--quantum", "5e-4"],
         Sensor(noise_std=1e-3, quantum=5e-4, velocity="observer")),
    ],
)
def test_cli_export_c_with_velocity_estimator(options, sensor, tmp_path, capsys):
    out_dir = tmp_path / "cli"
    code = _cli(["export-c", "--dir", str(out_dir), "--dt", "5e-5", "--c1", "50", "--Ks",
                 "100", "--sigma", "0.5", "--mu", "10", "--L", "5", "--harness", *options])
    assert code == 0 and "wrote" in capsys.readouterr().out
    expect = export_c(TRACK, PZS001, dt=5e-5, directory=tmp_path, harness=True,
                      sensor=sensor)
    for f in ("etsmc.h", "etsmc.c", "etsmc_test.c"):
        assert (out_dir / f).read_text() == (tmp_path / f).read_text(), f
    assert "#define etsmc_VELOCITY_ESTIMATED 1" in expect.header.read_text()


def test_cli_export_c_sensing_errors_and_exact(tmp_path):
    with pytest.raises(ValueError, match="--levant-L is only used with --velocity levant"):
        _cli(["export-c", "--dir", str(tmp_path), "--velocity", "observer", "--levant-L", "1"])
    with pytest.raises(SystemExit):
        _cli(["export-c", "--dir", str(tmp_path), "--velocity", "spline"])
    with pytest.raises(SystemExit):
        _cli(["export-c", "--dir", str(tmp_path), "--quantum", "-1"])
    # --velocity exact with a quantum: the controller as without sensing, the harness
    # quantises
    assert _cli(["export-c", "--dir", str(tmp_path / "q"), "--quantum", "1e-3",
                 "--harness"]) == 0
    plain = export_c(PAPER, PZS001, dt=1e-4, directory=tmp_path)
    assert (tmp_path / "q" / "etsmc.c").read_text() == plain.source.read_text()
    assert "SENSOR_QUANTUM = 0.001" in (tmp_path / "q" / "etsmc_test.c").read_text()
