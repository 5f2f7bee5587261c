"""One design file from the measured record to the board, and the stage-model files a user
hands in: identify's design file read everywhere, check and export-c with --design, the
export-c harness simulating the design's model (or --stage), the disturbance observer
generated, and a table of bad stage-model files refused with one line."""

import json
import math
import os
import shutil
import subprocess

import numpy as np
import pytest

from piezo_control import (
    ETSMC,
    PZS001,
    Actuator,
    BoucWenParams,
    Design,
    Sensor,
    Sine,
    Step,
    simulate,
)
from piezo_control.analysis.theorems import check_etsmc
from piezo_control.cli import main
from piezo_control.export.ccode import export_c
from piezo_control.identification import IdentificationResult
from piezo_control.io.stagefile import read_stage_model, write_stage_model

CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc or gcc) on PATH")
CFLAGS = ["-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-ffp-contract=off"]

TRACK = ETSMC(c1=50.0, Ks=100.0, sigma=0.5, mu=10.0, L=5.0)
#: The controller's (identified) model: not the PZS001.
MODEL = PZS001.replace(K=55.0, alpha=0.6, gamma=0.1)
LIMITS = Actuator(u_min=0.0, u_max=150.0)

#: A stage-model object written by hand (not by the code under test): P and alpha fitted.
GOOD = {
    "format": "piezo_control.stage_model", "version": 1,
    "params": MODEL.as_dict(), "offset": 0.1, "h0": 0.0,
    "free": ["P", "alpha"],
    "fixed": {"M": MODEL.M, "B": MODEL.B, "K": MODEL.K, "beta": MODEL.beta,
              "gamma": MODEL.gamma, "h0": 0.0},
    "bounds": {"P": [0.01, 0.03], "alpha": [0.2, 0.9]},
    "stderr": {"P": 1e-4, "alpha": 0.01},
    "covariance": [[1e-8, 5e-7], [5e-7, 1e-4]],
    "correlation": [[1.0, 0.5], [0.5, 1.0]],
    "mse": 1e-4, "rmse": 0.01, "rmse_train": 0.01,
    "validation": {"t0": 1.5, "t1": None, "samples": 500, "rmse": 0.011},
    "data": {"file": "rec.csv", "sha256": "ab" * 32, "sha256_of": "file", "samples": 2001,
             "dt": 1e-3, "t_start": 0.0, "t_stop": 2.0},
    "warnings": [], "method": "least_squares", "success": True, "status": "converged",
    "converged": True, "message": "ok", "nfev": 12, "nit": 3, "ndata": 1500, "dt": 1e-3,
    "elapsed": 0.5, "at_bounds": [],
    "uncertainty": {"s2": 1e-4, "rho1": 0.1, "inflation": 1.2, "condition": 10.0,
                    "singular": [], "dof": 1498, "yscale": 20.0},
}


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _one_line(err, *needles):
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])


# ----------------------------------------------------------------------------
# identify --json: a design file, read by every reader of stage-model files
# ----------------------------------------------------------------------------
def test_a_design_file_is_read_wherever_a_stage_model_file_is(tmp_path):
    result = IdentificationResult.from_dict(GOOD)
    path = Design.from_identification(result).save(tmp_path / "fit.json")
    data = json.loads(path.read_text())
    assert data["format"] == "piezo_control.design" and data["model"] == GOOD["params"]
    assert data["fit"]["covariance"] == GOOD["covariance"]   # the uncertainty travels
    m = read_stage_model(path)
    assert m.params == MODEL and m.free == ("P", "alpha") and m.has_uncertainty
    np.testing.assert_array_equal(m.covariance, np.array(GOOD["covariance"]))
    back = IdentificationResult.from_json(path)
    assert back.params == MODEL and back.bounds == {"P": (0.01, 0.03), "alpha": (0.2, 0.9)}
    assert back.validation["t1"] == math.inf and back.offset == 0.1
    # a design without a fit: its model, without uncertainty
    bare = Design(model=MODEL).save(tmp_path / "bare.json")
    m = read_stage_model(bare)
    assert m.params == MODEL and not m.has_uncertainty
    assert IdentificationResult.from_json(bare).params == MODEL
    # the CLI readers of --params-json / --model-json
    from piezo_control.cli._common import load_params_json

    assert load_params_json(path) == MODEL.as_dict() == load_params_json(bare)


def test_synth_params_json_takes_the_design_file(tmp_path, capsys):
    path = Design(model=MODEL).save(tmp_path / "d.json")
    out = tmp_path / "s.csv"
    code, _, err = _run(["synth", out, "--params-json", path, "--duration", "0.05",
                         "--excitation", "sine"], capsys)
    assert code == 0, err
    meta = json.loads(out.read_text().splitlines()[0].split(": ", 1)[1])
    assert meta["params"] == MODEL.as_dict()


# ----------------------------------------------------------------------------
# check --design, check_etsmc(design)
# ----------------------------------------------------------------------------
def _lipschitz(p):
    """||[[0, 1], [-K/M, -B/M]]||_2, by its closed form."""
    a, b = p.K / p.M, p.B / p.M
    tr = 1 + a * a + b * b
    return math.sqrt(tr / 2 + math.sqrt(tr * tr / 4 - a * a))


def test_check_runs_the_design_file(tmp_path, capsys):
    heavy = PZS001.replace(M=2 * PZS001.M)
    design = Design(model=heavy, controller=TRACK, actuator=LIMITS)
    path = design.save(tmp_path / "d.json")
    out = tmp_path / "c.json"
    code, text, err = _run(["check", "--design", path, "--horizon", "0.05",
                            "--json", out], capsys)
    assert code == 0, err
    lines = text.splitlines()
    assert lines[0] == f"design: {path}"
    assert "c1=50 Ks=100" in text and "the design's sampling, actuator are not used" in text
    checks = {c["key"]: c for c in json.loads(out.read_text())["checks"]}
    assert checks["lipschitz"]["values"]["lipschitz_constant"] == pytest.approx(
        _lipschitz(heavy))
    # the API: the design form gives the earlier form's numbers
    a = check_etsmc(design, Step(1.0), 0.05)
    b = check_etsmc(heavy, TRACK, Step(1.0), 0.05)
    assert a.as_dict()["checks"] == b.as_dict()["checks"]
    # a stage other than the model is the plant checked
    c = check_etsmc(design, reference=Step(1.0), T=0.05, stage=PZS001)
    assert c["lipschitz"].values["lipschitz_constant"] == pytest.approx(_lipschitz(PZS001))
    d = check_etsmc(heavy, TRACK, Step(1.0), 0.05, stage=PZS001)  # the earlier form too
    assert d["lipschitz"].values["lipschitz_constant"] == pytest.approx(_lipschitz(PZS001))


def test_check_params_json_is_still_the_model(tmp_path, capsys):
    heavy = PZS001.replace(M=2 * PZS001.M)
    p = tmp_path / "m.json"
    p.write_text(json.dumps(heavy.as_dict()))
    out = tmp_path / "c.json"
    code, _, err = _run(["check", "--params-json", p, "--horizon", "0.05", "--json", out],
                        capsys)
    assert code == 0, err
    checks = {c["key"]: c for c in json.loads(out.read_text())["checks"]}
    assert checks["lipschitz"]["values"]["lipschitz_constant"] == pytest.approx(
        _lipschitz(heavy))


# ----------------------------------------------------------------------------
# export_c(design), export-c --design
# ----------------------------------------------------------------------------
def test_export_c_of_a_design_is_the_earlier_form(tmp_path):
    sensor = Sensor(noise_std=1e-3, velocity="observer", observer="disturbance")
    design = Design(model=MODEL, controller=TRACK, actuator=LIMITS, sensor=sensor, dt=5e-5)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = export_c(design, tmp_path / "a", harness=True)
    b = export_c(TRACK, MODEL, dt=5e-5, directory=tmp_path / "b", actuator=LIMITS,
                 sensor=sensor, harness=True)
    assert a.kind == b.kind == "etsmc+disturbance"
    for f in ("etsmc.h", "etsmc.c", "etsmc_test.c"):
        assert (tmp_path / "a" / f).read_text() == (tmp_path / "b" / f).read_text(), f
    assert "OBS_KD" in a.source.read_text()
    with pytest.raises(ValueError, match="trigger='continuous'"):
        export_c(Design(trigger="continuous", dt=None), tmp_path)
    with pytest.raises(TypeError, match="`dt`"):
        export_c(design, tmp_path, dt=1e-4)
    with pytest.raises(TypeError, match="`directory` is missing"):
        export_c(design)


def test_export_c_generates_the_disturbance_observer(tmp_path, capsys):
    sensor = Sensor(noise_std=1e-3, velocity="observer", observer="disturbance")
    design = Design(controller=TRACK, sensor=sensor)
    path = design.save(tmp_path / "d.json")
    out = tmp_path / "c"
    code, text, err = _run(["export-c", "--design", path, "--dir", out], capsys)
    assert code == 0, err
    assert text.splitlines()[0] == f"design: {path}"
    assert "generates:   etsmc+disturbance" in text
    source = (out / "etsmc.c").read_text()
    assert "OBS_KD" in source and "disturbance" in source
    # the same from the flags alone; plain --velocity observer is still the Kalman observer
    code, text, _ = _run(["export-c", "--dir", tmp_path / "f", "--c1", "50", "--Ks", "100",
                          "--sigma", "0.5", "--mu", "10", "--L", "5", "--noise-std", "1e-3",
                          "--velocity", "observer", "--observer", "disturbance"], capsys)
    assert code == 0 and (tmp_path / "f" / "etsmc.c").read_text() == source
    code, text, _ = _run(["export-c", "--dir", tmp_path / "k", "--velocity", "observer"],
                         capsys)
    assert code == 0 and "etsmc+kalman" in text
    assert "OBS_KD" not in (tmp_path / "k" / "etsmc.c").read_text()


@pytest.mark.parametrize("argv, needle", [
    (["--trigger", "continuous"], "--trigger continuous"),
    (["--law", "boundary"], "got law='boundary'"),
    (["--rule", "relative"], "got rule='relative'"),
])
def test_export_c_refuses_what_it_cannot_generate(tmp_path, capsys, argv, needle):
    out = tmp_path / "c"
    code, _, err = _run(["export-c", "--dir", out, *argv], capsys)
    assert code == 2
    _one_line(err, needle)
    assert not out.exists()


def _harness(out_dir, tmp_path, n, *args):
    exe = tmp_path / "harness"
    subprocess.run([CC, *CFLAGS, str(out_dir / "etsmc_test.c"), str(out_dir / "etsmc.c"),
                    "-o", str(exe), "-lm"], check=True, capture_output=True, text=True)
    res = subprocess.run([str(exe), str(n), *map(str, args)], check=True,
                         capture_output=True, text=True)
    lines = res.stdout.splitlines()
    assert lines[0] == "t,y,ydot,u,event"
    return np.array([[float(x) for x in line.split(",")] for line in lines[1:]])


def _matches(data, r):
    np.testing.assert_array_equal(data[:, 0], r.time)
    assert np.max(np.abs(data[:, 1] - r.output("y"))) <= 1e-9
    np.testing.assert_allclose(data[:, 3], r.output("u"), rtol=1e-12, atol=0)


@needs_cc
def test_the_harness_simulates_the_designs_model_or_the_stage(tmp_path, capsys):
    dt, T = 1e-4, 0.2
    n = int(round(T / dt)) + 1
    ref, args = Sine(2.0, omega=40.0, phase=0.3, offset=1.0), ("sine", 2.0, 40.0, 0.3, 1.0)
    design = Design(model=MODEL, controller=TRACK, actuator=LIMITS, dt=dt)
    path = design.save(tmp_path / "d.json")
    on_model = simulate(design, ref, T)
    on_pzs = simulate(design, ref, T, stage=PZS001)
    assert np.max(np.abs(on_model.output("y") - on_pzs.output("y"))) > 1e-3  # tells apart

    out = tmp_path / "m"
    code, text, err = _run(["export-c", "--design", path, "--dir", out, "--harness"], capsys)
    assert code == 0, err
    assert "harness:     simulates the design's model" in text
    _matches(_harness(out, tmp_path, n, *args), on_model)

    stage = write_stage_model(tmp_path / "other.json", PZS001)
    out = tmp_path / "s"
    code, text, err = _run(["export-c", "--design", path, "--dir", out, "--harness",
                            "--stage", stage], capsys)
    assert code == 0, err
    assert f"harness:     simulates --stage {stage} (not the controller's model)" in text
    _matches(_harness(out, tmp_path, n, *args), on_pzs)
    # the law is the design's model in both
    assert (tmp_path / "m" / "etsmc.c").read_text() == (out / "etsmc.c").read_text()


@needs_cc
def test_earlier_model_json_harness_simulates_the_model(tmp_path, capsys):
    """``--model-json model.json --harness`` (no stage): the harness simulates that model,
    not the PZS001 (the stage follows the model unless one is given)."""
    dt, T = 1e-4, 0.1
    n = int(round(T / dt)) + 1
    m = tmp_path / "model.json"
    m.write_text(json.dumps(MODEL.as_dict()))
    out = tmp_path / "c"
    code, text, err = _run(["export-c", "--dir", out, "--c1", "50", "--Ks", "100", "--sigma",
                            "0.5", "--mu", "10", "--L", "5", "--model-json", m, "--harness"],
                           capsys)
    assert code == 0, err
    assert "simulates the design's model" in text
    r = simulate(Design(model=MODEL, controller=TRACK), Step(1.0), T)
    _matches(_harness(out, tmp_path, n, "step", 1.0, 0.0), r)


# ----------------------------------------------------------------------------
# Bad stage-model files: one line naming the file and the field, exit 2, nothing written
# ----------------------------------------------------------------------------
def _nested(depth):
    return "[" * depth + "]" * depth


BAD = [
    ("fixed-array", {"fixed": [1]}, "fixed must be a JSON object"),
    ("no-bounds", {"bounds": None}, "bounds: missing the search bounds"),
    ("bounds-partial", {"bounds": {"P": [0.01, 0.03]}}, "'alpha'"),
    ("bounds-reversed", {"bounds": {"P": [0.03, 0.01], "alpha": [0.2, 0.9]}},
     "bounds.P must have low < high"),
    ("uncertainty-array", {"uncertainty": [1]}, "uncertainty must be a JSON object"),
    ("free-number", {"free": 5}, "free must be an array"),
    ("free-unknown", {"free": ["P", "Q"]}, "free[1]: unknown parameter 'Q'"),
    ("free-and-fixed", {"fixed": {"P": 0.02}}, "also in `free`"),
    ("offset-text", {"offset": "abc"}, "offset must be a number"),
    ("params-text", {"params": dict(MODEL.as_dict(), M="x")}, "params.M must be a number"),
    ("extra-key", {"colour": "red"}, "unknown field(s) 'colour'"),
    ("cov-shape", {"covariance": [[1e-8, 0.0]]}, "`covariance` must be a 2x2 matrix"),
    ("cov-text", {"covariance": [[1e-8, "x"], [0.0, 1e-4]]}, "`covariance`[0][1]"),
    ("cov-asymmetric", {"covariance": [[1e-8, 5e-7], [-5e-7, 1e-4]]}, "not symmetric"),
    ("cov-not-psd", {"covariance": [[1e-8, 2e-6], [2e-6, 1e-4]]},
     "not positive semi-definite"),
    ("cov-negative-variance", {"covariance": [[-1e-8, 0.0], [0.0, 1e-4]]},
     "variance of 'P' is negative"),
    ("stderr-negative", {"stderr": {"P": -1.0, "alpha": 0.01}}, "stderr.P must be >= 0"),
    ("nfev-text", {"nfev": "many"}, "nfev must be a non-negative integer"),
    ("validation-partial", {"validation": {"t0": 1.0}}, "validation: missing field"),
]
FILE_LEVEL = [
    ("nested", lambda p: p.write_text('{"format": "piezo_control.stage_model", "x": '
                                      + _nested(100) + "}"), "nested deeper"),
    ("dev-zero", lambda p: os.symlink("/dev/zero", p), "not a regular file"),
    ("nan", lambda p: p.write_text(json.dumps(GOOD).replace('"offset": 0.1', '"offset": NaN')),
     "not valid JSON"),
]


def _bad_file(tmp_path, change):
    path = tmp_path / "bad.json"
    data = dict(GOOD)
    for k, v in change.items():
        if v is None:
            data.pop(k)
        else:
            data[k] = v
    path.write_text(json.dumps(data))
    return path


def test_the_hand_written_file_is_good(tmp_path):
    path = tmp_path / "good.json"
    path.write_text(json.dumps(GOOD))
    assert read_stage_model(path).params == MODEL
    assert Design.load(path).model == MODEL and Design.load(path).has_uncertainty


@pytest.mark.parametrize("change, needle", [c[1:] for c in BAD], ids=[c[0] for c in BAD])
def test_a_bad_stage_model_file_is_refused_by_the_api(tmp_path, change, needle):
    path = _bad_file(tmp_path, change)
    for read in (read_stage_model, Design.load, IdentificationResult.from_json):
        with pytest.raises(ValueError) as exc:
            read(path)
        msg = str(exc.value)
        assert str(path) in msg and needle in msg and "\n" not in msg, (read, msg)
    # inside a design file, as its fit: the field is named under `fit`
    design = Design(model=MODEL).to_dict()
    design["fit"] = json.loads(path.read_text())
    if "params" in change:
        design["fit"]["params"] = change["params"]
    dpath = tmp_path / "design.json"
    dpath.write_text(json.dumps(design))
    with pytest.raises(ValueError) as exc:
        Design.load(dpath)
    assert str(dpath) in str(exc.value) and "fit" in str(exc.value)


@pytest.mark.parametrize("make, needle", [c[1:] for c in FILE_LEVEL],
                         ids=[c[0] for c in FILE_LEVEL])
def test_a_bad_file_is_refused_before_it_is_parsed(tmp_path, make, needle):
    path = tmp_path / "bad.json"
    make(path)
    for read in (read_stage_model, Design.load, IdentificationResult.from_json):
        with pytest.raises(ValueError, match=needle) as exc:
            read(path)
        assert str(path) in str(exc.value)


CLI_CASES = [(c[0], c[1], c[2]) for c in BAD[::3]]


@pytest.mark.parametrize("option", ["--model", "--params-json", "--design", "--stage"])
@pytest.mark.parametrize("change, needle", [c[1:] for c in CLI_CASES],
                         ids=[c[0] for c in CLI_CASES])
def test_a_bad_stage_model_file_on_the_command_line(tmp_path, capsys, option, change,
                                                    needle):
    path = _bad_file(tmp_path, change)
    out = tmp_path / "c"
    code, _, err = _run(["export-c", "--dir", out, "--harness", option, path], capsys)
    assert code == 2
    _one_line(err, str(path), needle)
    assert not out.exists()


@pytest.mark.parametrize("make, needle", [c[1:] for c in FILE_LEVEL],
                         ids=[c[0] for c in FILE_LEVEL])
def test_a_bad_file_on_the_command_line(tmp_path, capsys, make, needle):
    path = tmp_path / "bad.json"
    make(path)
    for argv in (["export-c", "--dir", tmp_path / "c", "--design", path],
                 ["check", "--horizon", "0.01", "--params-json", path, "--json",
                  tmp_path / "c.json"]):
        code, _, err = _run(argv, capsys)
        assert code == 2
        _one_line(err, str(path), needle)
        assert not (tmp_path / "c").exists() and not (tmp_path / "c.json").exists()


def test_sampling_refuses_a_covariance_that_is_not_one(tmp_path):
    """Negative variances were silently clipped by sampling: the file is now refused, and
    a good file samples within its bounds."""
    path = _bad_file(tmp_path, {"covariance": [[1e-8, 2e-6], [2e-6, 1e-4]]})
    with pytest.raises(ValueError, match="not positive semi-definite"):
        Design.load(path).sample(3, seed=0)
    good = tmp_path / "good.json"
    good.write_text(json.dumps(GOOD))
    stages = Design.load(good).sample(20, seed=1)
    assert all(isinstance(s, BoucWenParams) and 0.01 <= s.P <= 0.03 for s in stages)


@pytest.mark.parametrize("command", ["robustness", "tune"])
@pytest.mark.parametrize("change, needle", [
    ({"bounds": None}, "bounds: missing the search bounds"),   # was KeyError 'M'
    ({"fixed": [1]}, "fixed must be a JSON object"),
    ({"covariance": [[-1e-8, 0.0], [0.0, 1e-4]]}, "variance of 'P' is negative"),
], ids=["no-bounds", "fixed-array", "negative-variance"])
def test_the_studies_refuse_a_bad_fit_file(tmp_path, capsys, command, change, needle):
    path = _bad_file(tmp_path, change)
    out = tmp_path / "out"
    extra = ["--spec", "settling_time=0.3,error=0.01"] if command == "tune" else []
    code, _, err = _run([command, "--model-json", path, "--out", out, *extra], capsys)
    assert code == 2
    _one_line(err, str(path), needle)
    assert not out.exists()


@pytest.mark.parametrize("command", ["robustness", "tune"])
def test_the_studies_take_the_design_file_of_identify(tmp_path, command):
    """What robustness and tune read from ``--model-json``: the design file's fit."""
    path = Design.from_identification(IdentificationResult.from_dict(GOOD)).save(
        tmp_path / "fit.json")
    fit = IdentificationResult.from_json(path)
    assert fit.params == MODEL and fit.free == ("P", "alpha")
    stages = fit.sample(8, seed=0)
    assert len(stages) == 8 and all(0.2 <= s.alpha <= 0.9 for s in stages)


def test_from_the_measured_record_to_the_board(tmp_path, capsys):
    """identify --json FIT.json, then export-c --design FIT.json: the exported law is the
    identified model's, and export-c says so first."""
    rec = tmp_path / "rec.csv"
    truth = PZS001.replace(alpha=0.6)
    code, _, err = _run(["synth", rec, "--duration", "1", "--dt", "1e-3", "--noise", "0.005",
                         "--seed", "2", "--param", "alpha=0.6"], capsys)
    assert code == 0, err
    fit = tmp_path / "fit.json"
    code, text, err = _run(["identify", rec, "--method", "least_squares", "--no-progress",
                            "--json", fit, *[f"--initial={k}={v}" for k, v in
                                             truth.as_dict().items() if k != "K"]], capsys)
    assert code == 0, err
    assert f"wrote {fit}" in text
    design = Design.load(fit)
    assert design.has_uncertainty and design.model.alpha == pytest.approx(0.6, rel=0.05)
    out = tmp_path / "board"
    code, text, err = _run(["export-c", "--design", fit, "--dir", out, "--c1", "50", "--Ks",
                            "100", "--sigma", "0.5", "--mu", "10", "--L", "5"], capsys)
    assert code == 0, err
    assert text.splitlines()[0] == f"design: {fit}"
    assert f"--c1 overrides {fit}: 0.5 -> 50" in text and "(identified" in text
    (tmp_path / "api").mkdir()
    want = export_c(design.replace(controller=TRACK), tmp_path / "api")
    assert (out / "etsmc.c").read_text() == want.source.read_text()
