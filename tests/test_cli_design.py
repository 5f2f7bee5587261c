"""One design file through the command line: --design, overrides said on stdout, bad files."""

import json
import os

import numpy as np
import pytest

from piezo_control import ETSMC, PZS001, PZS001_AMPLIFIER, Design, Sensor, Spec, Step, simulate
from piezo_control.cli import main
from piezo_control.io.stagefile import write_stage_model

DESIGN = Design(controller=ETSMC(c1=30.0, Ks=1500.0, sigma=0.5, mu=300.0),
                actuator=PZS001_AMPLIFIER.replace(tau=1e-4),
                sensor=Sensor(noise_std=1e-3, velocity="observer", observer="disturbance",
                              seed=5),
                spec=Spec(settling_time=0.3, error=0.01, u_min=0, u_max=150))


def _csv(path):
    return np.genfromtxt(path, delimiter=",", names=True)


def test_simulate_runs_the_design_file_and_says_what_it_runs(tmp_path, capsys):
    path = DESIGN.save(tmp_path / "design.json")
    out = tmp_path / "sim"
    assert main(["simulate", "--design", str(path), "--horizon", "0.5",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    first = text.splitlines()[:8]
    assert first[0] == f"design: {path}"
    joined = "\n".join(first)
    assert "velocity: observer (disturbance)" in joined and "lag 0.0001 s" in joined
    assert "c1=30 Ks=1500" in joined and "settling ≤ 0.3 s" in joined
    # the very loop the API runs for the same design (the observer travelled with it)
    r = simulate(DESIGN, Step(1.0), 0.5)
    np.testing.assert_array_equal(_csv(out / "response.csv")["y"], r.output("y"))
    assert "meets the spec" in text
    saved = json.loads((out / "metrics.json").read_text())["design"]
    assert Design.from_dict(saved) == DESIGN


def test_options_override_the_file_and_say_so(tmp_path, capsys):
    path = DESIGN.save(tmp_path / "design.json")
    stage = write_stage_model(tmp_path / "stage.json", PZS001.replace(P=1.02 * PZS001.P))
    out = tmp_path / "sim"
    assert main(["simulate", "--design", str(path), "--horizon", "0.5", "--Ks", "2000",
                 "--observer", "kalman", "--stage", str(stage), "--out", str(out)]) in (0, 1)
    text = capsys.readouterr().out
    assert f"--Ks overrides {path}: 1500 -> 2000" in text
    assert f"--observer overrides {path}: 'disturbance' -> 'kalman'" in text
    assert "stage.json: differs from the model: P +2.0%" in text
    want = DESIGN.replace(controller=DESIGN.controller.replace(Ks=2000.0),
                          sensor=DESIGN.sensor.replace(observer="kalman"))
    r = simulate(want, Step(1.0), 0.5, stage=PZS001.replace(P=1.02 * PZS001.P))
    np.testing.assert_array_equal(_csv(out / "response.csv")["y"], r.output("y"))


def test_the_earlier_params_json_is_the_stage_and_the_model(tmp_path, capsys):
    stage = PZS001.replace(P=1.02 * PZS001.P)
    path = write_stage_model(tmp_path / "stage.json", stage)
    out = tmp_path / "sim"
    assert main(["simulate", "--params-json", str(path), "--horizon", "0.1",
                 "--out", str(out)]) == 0
    r = simulate(Step(1.0), 0.1, params=stage)
    np.testing.assert_allclose(_csv(out / "response.csv")["y"],
                               r.output("y")[: len(_csv(out / "response.csv"))], atol=1e-12)


def _bad(tmp_path, text):
    p = tmp_path / "bad.json"
    p.write_text(text)
    return p


@pytest.mark.parametrize("make, match", [
    (lambda d: _bad(d, '{"format": "piezo_control.design", "version": 1, "mo'),
     "not valid JSON"),
    (lambda d: _bad(d, json.dumps({**DESIGN.to_dict(), "version": 9})), "version 9"),
    (lambda d: _bad(d, json.dumps({**DESIGN.to_dict(), "extra": 1})), "unknown field"),
    (lambda d: _bad(d, json.dumps({**DESIGN.to_dict(), "dt": "x"})), "dt must be a number"),
    (lambda d: d, "not a regular file (a directory)"),
    (lambda d: (os.symlink("/dev/zero", d / "z.json"), d / "z.json")[1], "not a regular file"),
])
def test_a_bad_design_file_is_one_line_exit_2_nothing_written(tmp_path, capsys, make, match):
    path = make(tmp_path)
    out = tmp_path / "sim"
    assert main(["simulate", "--design", str(path), "--horizon", "0.1",
                 "--out", str(out)]) == 2
    cap = capsys.readouterr()
    err = cap.err.strip()
    assert len(err.splitlines()) == 1 and match in err and str(path) in err, err
    assert "Traceback" not in err and not out.exists()
