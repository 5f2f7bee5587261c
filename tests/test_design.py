"""The loop as one object: Design, its file, and simulate(design, reference, T)."""

import dataclasses
import json
import math
import os

import numpy as np
import pytest

from piezo_control import (
    ETSMC,
    PZS001,
    PZS001_AMPLIFIER,
    Actuator,
    Design,
    Multisine,
    Sensor,
    Sine,
    SmoothStep,
    Spec,
    Step,
    simulate,
)
from piezo_control.identification import identify, synthetic_data
from piezo_control.io.stagefile import write_stage_model
from piezo_control.io.userfile import MAX_BYTES, FileError, read_json

FULL = Design(
    model=PZS001.replace(P=0.0191),
    controller=ETSMC(c1=30.0, Ks=1500.0, sigma=0.5, mu=300.0, L=7.0, law="integral", ki=12.5,
                     rule="relative", sigma_r=0.02),
    actuator=Actuator(tau=1e-4, u_min=0.0, u_max=150.0),
    sensor=Sensor(noise_std=1e-3, quantum=1e-4, velocity="observer", observer="luenberger",
                  seed=7, process_noise=3.0,
                  observer_poles=(complex(0.5, 0.25), complex(0.5, -0.25))),
    disturbance=Multisine([0.1, 0.02], [3.0, 40.0], phases=[0.0, 1.0], offset=0.01),
    trigger="periodic", dt=2e-4,
    spec=Spec(settling_time=0.3, error=0.01, updates_per_s=2000, u_min=0, u_max=150,
              bias=0.005, after_settling=True),
    name="stage 4, bench B",
)


@pytest.fixture(scope="module")
def fit():
    d = synthetic_data(PZS001, duration=2.0, dt=1e-3, noise=0.01, seed=1)
    return identify(d.t, d.u, d.y, method="least_squares", initial=PZS001)


def test_round_trip_of_every_field(tmp_path):
    path = FULL.save(tmp_path / "d.json")
    back = Design.load(path)
    assert back == FULL
    for f in dataclasses.fields(Design):
        if f.name != "disturbance":
            assert getattr(back, f.name) == getattr(FULL, f.name), f.name
    np.testing.assert_array_equal(back.disturbance.omegas, FULL.disturbance.omegas)
    # floats are written exactly (shortest repr) and infinities as strings
    data = json.loads(path.read_text())
    assert data["format"] == "piezo_control.design" and data["version"] == 1
    assert data["spec"]["chatter"] is None and data["spec"]["horizon"] is None
    assert Design.load(FULL.replace(spec=Spec(u_min=-math.inf)).save(tmp_path / "i.json")) \
        .spec.u_min == -math.inf
    assert json.loads((tmp_path / "i.json").read_text())["spec"]["u_max"] == "inf"


@pytest.mark.parametrize("dist", [Step(0.2, time=0.1), Sine(0.1, 5.0, phase=0.3, offset=0.05),
                                  SmoothStep(0.3, 0.2, time=0.05), None])
def test_disturbances_round_trip(tmp_path, dist):
    d = Design(disturbance=dist)
    assert Design.load(d.save(tmp_path / "d.json")) == d
    if dist is not None:
        assert d != Design()


def test_continuous_designs_and_defaults(tmp_path):
    d = Design(trigger="continuous", dt=None)
    assert Design.load(d.save(tmp_path / "c.json")) == d
    assert Design().replace(trigger="continuous").dt is None
    assert d.replace(trigger="periodic").dt == 1e-4
    minimal = tmp_path / "m.json"
    minimal.write_text(json.dumps({"format": "piezo_control.design", "version": 1,
                                   "model": PZS001.as_dict()}))
    assert Design.load(minimal) == Design()


def test_frozen_equality_and_replace():
    with pytest.raises(dataclasses.FrozenInstanceError):
        FULL.dt = 1.0
    assert FULL.replace(name="other") != FULL
    assert FULL.replace(dt=2e-4) == FULL
    with pytest.raises(TypeError):
        hash(FULL)


@pytest.mark.parametrize("kw, match", [
    ({"model": {"P": 1}}, "Design.model"),
    ({"controller": PZS001}, "Design.controller"),
    ({"actuator": 3}, "Design.actuator"),
    ({"sensor": "noise"}, "Design.sensor"),
    ({"trigger": "sometimes"}, "Design.trigger"),
    ({"dt": 0.0}, "Design.dt"),
    ({"dt": math.nan}, "Design.dt"),
    ({"trigger": "continuous", "dt": 1e-4}, "Design.dt"),
    ({"trigger": "continuous", "dt": None, "sensor": Sensor(noise_std=1e-3)}, "Design.sensor"),
    ({"spec": {"error": 1}}, "Design.spec"),
    ({"name": 3}, "Design.name"),
    ({"fit": [1]}, "Design.fit"),
])
def test_construction_validates_each_field(kw, match):
    with pytest.raises((TypeError, ValueError), match=match):
        Design(**kw)


def test_a_fit_travels_with_its_uncertainty(tmp_path, fit):
    d = Design.from_identification(fit, controller=ETSMC(c1=30, Ks=1500, sigma=0.5, mu=300))
    assert d.model == fit.params and d.has_uncertainty
    back = Design.load(d.save(tmp_path / "fit.json"))
    assert back == d
    a, b = fit.sample(6, seed=3), back.sample(6, seed=3)
    assert list(a) == list(b)
    # another model: the identification no longer applies
    assert d.replace(model=PZS001.replace(P=0.02)).fit is None
    with pytest.raises(ValueError, match="another model"):
        Design(model=PZS001.replace(P=0.02), fit=d.fit)


def test_a_stage_model_file_is_a_design_of_that_model(tmp_path, fit):
    write_stage_model(tmp_path / "fit.json", fit)
    d = Design.load(tmp_path / "fit.json")
    assert d.model == fit.params and d.has_uncertainty and d.controller == ETSMC()
    write_stage_model(tmp_path / "bare.json", PZS001)
    bare = Design.load(tmp_path / "bare.json")
    assert bare.model == PZS001 and not bare.has_uncertainty


def _file(tmp_path, obj):
    p = tmp_path / "bad.json"
    p.write_text(obj if isinstance(obj, str) else json.dumps(obj))
    return p


def _good():
    return FULL.to_dict()


def _with(path, value):
    d = _good()
    node = d
    for k in path[:-1]:
        node = node[k]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


@pytest.mark.parametrize("content, match", [
    ('{"format": "piezo_control.design", "version": 1, "model": {', "not valid JSON"),
    ("not json at all", "not valid JSON"),
    ('{"format": "piezo_control.design", "version": 1, "model": NaN}', "not valid JSON"),
    (_with(("version",), 2), "version 2"),
    (_with(("version",), "1"), "version '1'"),
    (_with(("format",), "something.else"), "not a design file"),
    (_with(("model",), KeyError), "missing field.*'model'"),
    (_with(("model", "M"), KeyError), "model: missing field.*'M'"),
    (_with(("model", "M"), "big"), "model.M must be a number"),
    (_with(("model", "M"), "inf"), "model.M must be a number"),
    (_with(("model", "M"), -1.0), "model.*M"),
    (_with(("controller", "Ks"), True), "controller.Ks must be a number"),
    (_with(("controller", "law"), 3), "controller.law must be a string"),
    (_with(("controller", "speed"), 3), "controller: unknown field.*'speed'"),
    (_with(("sensor", "seed"), 1.5), "sensor.seed must be an integer"),
    (_with(("sensor", "observer_poles"), 3), "sensor.observer_poles must be an array"),
    (_with(("spec", "after_settling"), 1), "spec.after_settling must be true or false"),
    (_with(("spec", "error"), -1), "spec.*error"),
    (_with(("actuator",), [1]), "actuator must be a JSON object"),
    (_with(("disturbance",), {"kind": "chirp"}), "disturbance must be null or"),
    (_with(("disturbance", "omegas"), KeyError), "disturbance: missing field"),
    (_with(("dt",), "fast"), "dt must be a number"),
    (_with(("trigger",), "sometimes"), "trigger"),
    (_with(("colour",), "blue"), "unknown field.*'colour'"),
    (_with(("fit",), [1]), "fit"),
    ([1, 2], "must be a JSON object"),
])
def test_bad_design_files_name_the_file_and_the_field(tmp_path, content, match):
    path = _file(tmp_path, content)
    with pytest.raises(ValueError, match=match) as info:
        Design.load(path)
    assert str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_files_that_are_not_regular_or_too_big_are_refused(tmp_path):
    with pytest.raises(FileError, match="not a regular file \\(a directory\\)"):
        read_json(tmp_path, "design file")
    link = tmp_path / "zero.json"
    os.symlink("/dev/zero", link)
    with pytest.raises(FileError, match="not a regular file"):
        Design.load(link)
    big = tmp_path / "big.json"
    with open(big, "wb") as fh:
        fh.truncate(MAX_BYTES + 1)
    with pytest.raises(FileError, match="larger than"):
        Design.load(big)
    deep = _file(tmp_path, "[" * 100_000 + "]" * 100_000)
    with pytest.raises(FileError, match="nested deeper"):
        Design.load(deep)
    with pytest.raises(FileError, match="no such design file"):
        Design.load(tmp_path / "missing.json")
    bad = tmp_path / "latin1.json"
    bad.write_bytes(b'{"a": "\xe9"}')
    with pytest.raises(FileError, match="not a UTF-8"):
        Design.load(bad)


def test_a_string_in_a_json_key_does_not_count_as_nesting(tmp_path):
    p = _file(tmp_path, json.dumps({"name": "[" * 100}))
    assert read_json(p) == {"name": "[" * 100}


def test_simulate_a_design_is_the_loop_it_describes():
    d = Design(controller=ETSMC(c1=30, Ks=1500, sigma=0.5, mu=300), actuator=PZS001_AMPLIFIER,
               sensor=Sensor(noise_std=1e-3, velocity="observer", seed=1), dt=1e-4)
    stage = PZS001.replace(P=1.03 * PZS001.P)
    r = simulate(d, Step(1.0), 0.3, stage=stage)
    ref = simulate(Step(1.0), 0.3, params=stage, model=d.model, controller=d.controller,
                   trigger="periodic", dt=1e-4, actuator=PZS001_AMPLIFIER, sensor=d.sensor)
    np.testing.assert_array_equal(r.output("y"), ref.output("y"))
    assert r.plant_params == stage and r.model == d.model and r.trigger == "periodic"
    # the stage defaults to the design's model
    nominal = simulate(d, Step(1.0), 0.3)
    assert nominal.plant_params == d.model
    assert not np.array_equal(nominal.output("y"), r.output("y"))


def test_simulate_design_refuses_what_belongs_to_the_design():
    with pytest.raises(TypeError, match="'dt', 'sensor'.*belong to the design"):
        simulate(Design(), Step(1.0), 0.1, dt=1e-3, sensor=Sensor())
    with pytest.raises(TypeError, match="horizon `T` is missing"):
        simulate(Design(), Step(1.0))
    with pytest.raises(TypeError, match="three positional"):
        simulate(Step(1.0), 0.1, 0.2)
    with pytest.raises(TypeError, match="not both"):
        simulate(Step(1.0), 0.1, stage=PZS001, params=PZS001)
