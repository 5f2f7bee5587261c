"""The stage-model file: format, exact round trip, readers, and every command reading it."""

import argparse
import hashlib
import json
import math
import struct

import numpy as np
import pytest

from piezo_control import PZS001, BoucWenParams
from piezo_control.cli import main
from piezo_control.cli._common import load_params_json, model_from_args, plant_from_args
from piezo_control.identification import IdentificationResult, identify, synthetic_data
from piezo_control.io.data import write_csv
from piezo_control.io.stagefile import FORMAT, VERSION, read_stage_model, write_stage_model


def bits(x):
    return struct.pack("<d", x)


@pytest.fixture(scope="module")
def rec():
    return synthetic_data(PZS001, duration=2.0, dt=1e-3, noise=0.01, offset=0.2, seed=3)


@pytest.fixture(scope="module")
def fit(rec):
    return identify(rec.t, rec.u, rec.y, method="least_squares", initial=PZS001,
                    validate=(1.5, 2.0))


@pytest.fixture(scope="module")
def unidentifiable(rec):
    # K free: M, B, K scale together, so K's standard error is infinite (null in JSON)
    return identify(rec.t, rec.u, rec.y, method="least_squares", initial=PZS001,
                    bounds={"K": (10.0, 200.0)})


def test_format_fields(fit, tmp_path):
    path = tmp_path / "fit.json"
    fit.to_json(path)
    d = json.loads(path.read_text(encoding="utf-8"))  # strict JSON
    assert list(d)[:2] == ["format", "version"]
    assert d["format"] == FORMAT == "piezo_control.stage_model" and d["version"] == VERSION == 1
    assert d["free"] == list(fit.free)  # the order of the matrices
    p = len(d["free"])
    assert len(d["covariance"]) == p and all(len(r) == p for r in d["covariance"])
    assert len(d["correlation"]) == p
    assert set(d["fixed"]) == {"K"} and d["fixed"]["K"] == PZS001.K
    assert d["bounds"]["alpha"] == list(fit.bounds["alpha"])
    assert d["rmse_train"] == d["rmse"] == fit.rmse
    v = d["validation"]
    assert v["t0"] == 1.5 and v["t1"] == 2.0 and v["samples"] == 500
    assert d["data"]["samples"] == 2001 and d["data"]["sha256_of"] == "arrays"
    assert d["data"]["t_start"] == 0.0 and d["data"]["t_stop"] == pytest.approx(2.0)


def test_exact_round_trip(fit, tmp_path):
    path = tmp_path / "fit.json"
    fit.to_json(path)
    back = IdentificationResult.from_json(path)
    for name in ("offset", "h0", "mse", "rmse", "dt"):
        assert bits(getattr(back, name)) == bits(getattr(fit, name)), name
    assert back.params == fit.params
    assert back.free == fit.free and back.fixed == fit.fixed and back.bounds == fit.bounds
    assert back.stderr == fit.stderr and back.validation == fit.validation
    assert back.data == fit.data and back.status == fit.status
    assert np.array_equal(back.covar, fit.covar) and np.array_equal(back.correl, fit.correl)
    # and the file written again from what was read is the same text
    path2 = tmp_path / "again.json"
    back.to_json(path2)
    assert path2.read_text(encoding="utf-8") == path.read_text(encoding="utf-8")
    # the plain reader gives the same numbers
    m = read_stage_model(path)
    assert m.params == fit.params and m.has_uncertainty
    assert np.array_equal(m.covariance, fit.covar) and m.free == fit.free


def test_round_trip_of_awkward_floats(tmp_path):
    """``repr`` round trip: the shortest text that reads back as the same double."""
    p = BoucWenParams(M=0.1 + 0.2, B=1 / 3, K=1.7976931348623157e300, P=5e-324,
                      alpha=2.0 ** -52, beta=1e-300, gamma=-0.1)
    path = write_stage_model(tmp_path / "p.json", p, offset=math.pi, h0=-math.e)
    m = read_stage_model(path)
    for name in ("M", "B", "K", "P", "alpha", "beta", "gamma"):
        assert bits(getattr(m.params, name)) == bits(getattr(p, name)), name
    assert bits(m.offset) == bits(math.pi) and bits(m.h0) == bits(-math.e)
    assert not m.has_uncertainty and m.covariance.shape == (0, 0)
    assert m.fixed == p.as_dict()


def test_non_finite_entries_round_trip(unidentifiable, tmp_path):
    res = unidentifiable
    assert math.isinf(res.stderr["K"])
    path = tmp_path / "k.json"
    res.to_json(path)
    d = json.loads(path.read_text(encoding="utf-8"))
    assert d["stderr"]["K"] is None
    back = IdentificationResult.from_json(path)
    assert back.stderr == res.stderr  # inf comes back as inf
    # NaN == NaN here: same positions of inf and nan, same finite values
    np.testing.assert_array_equal(back.covar, res.covar)
    np.testing.assert_array_equal(back.correl, res.correl)
    i = res.free.index("K")
    assert math.isinf(back.covar[i, i]) and np.isnan(back.covar[i, (i + 1) % len(res.free)])


@pytest.mark.parametrize("content, match", [
    ('{"M": 1}', "not a stage-model file"),
    ('{"format": "piezo_control.stage_model", "version": 2, "params": {}}',
     "unsupported stage-model version 2"),
    ('{"format": "piezo_control.stage_model", "version": 1, "params": {"M": 1}}',
     "missing BoucWenParams"),
    ("[1, 2", "not valid JSON"),
])
def test_reader_errors_name_the_file(tmp_path, content, match):
    path = tmp_path / "bad.json"
    path.write_text(content, encoding="utf-8")
    with pytest.raises(ValueError, match=match) as exc:
        read_stage_model(path)
    assert "bad.json" in str(exc.value)


def test_malformed_matrix(fit, tmp_path):
    d = fit.to_dict()
    d["covariance"] = d["covariance"][:-1]
    path = tmp_path / "m.json"
    path.write_text(json.dumps(d), encoding="utf-8")
    with pytest.raises(ValueError, match="`covariance` must be a 8x8 matrix"):
        read_stage_model(path)


def test_write_refuses_other_objects(tmp_path):
    with pytest.raises(TypeError, match="IdentificationResult or a BoucWenParams"):
        write_stage_model(tmp_path / "x.json", {"M": 1.0})


def test_load_params_json_reads_every_form(fit, tmp_path):
    stage = tmp_path / "stage.json"
    fit.to_json(stage)
    flat = tmp_path / "flat.json"
    flat.write_text(json.dumps(PZS001.as_dict()), encoding="utf-8")
    old = tmp_path / "old.json"  # the earlier identify --json output: params inside
    old.write_text(json.dumps({"params": PZS001.as_dict(), "mse": 1.0}), encoding="utf-8")
    assert load_params_json(stage) == fit.params.as_dict()
    assert load_params_json(flat) == PZS001.as_dict() == load_params_json(old)
    args = argparse.Namespace(params_json=str(stage), model_json=str(stage))
    assert plant_from_args(args) == fit.params
    assert model_from_args(args, PZS001) == fit.params


def test_commands_read_the_stage_file(fit, tmp_path, capsys):
    """A command taking --params-json / --model-json reads an identify --json file."""
    stage = tmp_path / "stage.json"
    fit.to_json(stage)
    out = tmp_path / "synth.csv"
    assert main(["synth", str(out), "--params-json", str(stage), "--duration", "0.5",
                 "--dt", "1e-3", "--seed", "0"]) == 0
    meta = json.loads(out.read_text().splitlines()[0].split(": ", 1)[1])
    assert meta["params"] == fit.params.as_dict()
    capsys.readouterr()


def test_cli_identify_writes_provenance(rec, tmp_path, capsys):
    csv = tmp_path / "rec.csv"
    write_csv(csv, rec.t, rec.u, rec.y)
    out = tmp_path / "fit.json"
    code = main(["identify", str(csv), "--method", "least_squares", "--initial",
                 f"alpha={PZS001.alpha}", "--t-start", "0.5", "--validate", "1.5:",
                 "--json", str(out), "--no-progress"])
    assert code == 0
    text = capsys.readouterr().out
    assert "rmse (validation)" in text
    m = read_stage_model(out)
    assert m.data["file"] == "rec.csv" and m.data["sha256_of"] == "file"
    assert m.data["sha256"] == hashlib.sha256(csv.read_bytes()).hexdigest()
    assert m.data["samples"] == 1501 and m.data["t_start"] == pytest.approx(0.5)
    assert m.data["dt"] == pytest.approx(1e-3)
    design = json.loads(out.read_text())  # a design file: the stage model is its fit
    assert design["format"] == "piezo_control.design"
    assert design["fit"]["validation"]["t1"] is None  # open window: null
    assert m.validation["t0"] == 1.5 and m.validation["t1"] == math.inf
    assert m.validation["samples"] == 501
    assert m.fit["ndata"] == 1000
