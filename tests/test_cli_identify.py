"""End-to-end tests of ``piezo-control synth`` and ``piezo-control identify``."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from piezo_control.cli import main
from piezo_control.io.data import read_csv
from piezo_control.model.params import PZS001

TRUE = dict(M=0.0065, B=0.25, P=0.0195, alpha=0.53, beta=0.012, gamma=0.105)


@pytest.fixture(scope="module")
def synth_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "synth.csv"
    args = ["synth", str(path), "--duration", "5", "--dt", "1e-3", "--noise", "0.01",
            "--seed", "3"]
    for k, v in TRUE.items():
        args += ["--param", f"{k}={v}"]
    assert main(args) == 0
    return path


def one_line_error(capsys, argv, *, contains):
    assert main(argv) == 2
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert contains in lines[0], lines[0]
    return lines[0]


def test_synth_writes_a_valid_record(synth_csv):
    rec = read_csv(synth_csv)
    assert len(rec) == 5001
    first = synth_csv.read_text().splitlines()[0]
    assert first.startswith("# synthetic piezo_control record: ")
    meta = json.loads(first.split(": ", 1)[1])
    assert meta["params"]["alpha"] == TRUE["alpha"] and meta["noise"] == 0.01


def test_identify_end_to_end(synth_csv, tmp_path, capsys):
    out_json, out_png = tmp_path / "fit.json", tmp_path / "fit.png"
    code = main(["identify", str(synth_csv), "--fix", f"K={PZS001.K}", "--seed", "1",
                 "--json", str(out_json), "--plot", str(out_png), "--no-progress"])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "[[Variables]]" in out and "(fixed" in out
    assert "success" not in out and "status             = " in out
    design = json.loads(out_json.read_text())
    assert design["format"] == "piezo_control.design"
    d = design["fit"]  # what the stage-model file held
    assert design["model"] == d["params"]
    for k, v in TRUE.items():
        assert d["params"][k] == pytest.approx(v, rel=0.03), k
    assert d["params"]["K"] == PZS001.K
    assert 0.9e-4 < d["mse"] < 1.1e-4 and d["rmse"] == pytest.approx(d["mse"] ** 0.5)
    assert "offset" in d and "h0" in d
    assert out_png.stat().st_size > 10_000 and out_png.read_bytes()[:4] == b"\x89PNG"


def test_identify_options(synth_csv, tmp_path, capsys):
    out_json = tmp_path / "ls.json"
    args = ["identify", str(synth_csv), "--method", "least_squares", "--no-offset", "--no-h0",
            "--t-start", "0.5", "--json", str(out_json), "--bound", "alpha=0.2:0.9"]
    args += [f"--initial={k}={v * 1.05}" for k, v in TRUE.items()]
    assert main(args) == 0
    d = json.loads(out_json.read_text())["fit"]
    assert d["method"] == "least_squares" and d["offset"] == 0.0 and d["h0"] == 0.0
    assert d["bounds"]["alpha"] == [0.2, 0.9]
    assert d["params"]["alpha"] == pytest.approx(TRUE["alpha"], rel=0.03)
    assert "offset" not in d["free"]


def test_identify_malformed_csv(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,u,y\n" + "".join(f"{k * 0.01},1,2\n" for k in range(12)) + "0.5,oops,1\n")
    line = one_line_error(capsys, ["identify", str(bad)], contains="line 14, column 'u'")
    assert line.startswith("piezo-control identify: error: ")


@pytest.mark.parametrize(
    "extra, contains",
    [
        (["--fix", "K"], "--fix expects NAME=VALUE"),
        (["--fix", "Q=1"], "unknown parameter 'Q'"),
        (["--fix", "K=abc"], "--fix K: expected a number, got 'abc'"),
        (["--bound", "alpha=1"], "--bound expects NAME=LOW:HIGH"),
        (["--bound", "alpha=0.9:0.1"], "must have low < high"),
        (["--max-evals", "0"], "argument --max-evals: expected a positive integer, got '0'"),
        (["--seed", "-1"], "argument --seed: expected a non-negative integer, got '-1'"),
        (["--popsize", "100000000"], "use a smaller --popsize"),
        (["--t-start", "100"], "leave 0 samples"),
    ],
)
def test_identify_bad_options(synth_csv, capsys, extra, contains):
    one_line_error(capsys, ["identify", str(synth_csv), *extra], contains=contains)


def test_missing_files_and_bad_synth(tmp_path, capsys):
    one_line_error(capsys, ["identify", str(tmp_path / "nope.csv")], contains="nope.csv")
    one_line_error(capsys, ["synth", str(tmp_path / "x.csv"), "--param", "M=-1"],
                   contains="BoucWenParams.M must be > 0")
    one_line_error(capsys, ["synth", str(tmp_path / "no" / "x.csv")],
                   contains="output folder does not exist")
    bad_json = tmp_path / "p.json"
    bad_json.write_text("{not json")
    one_line_error(capsys, ["synth", str(tmp_path / "x.csv"), "--params-json", str(bad_json)],
                   contains="not valid JSON")


def test_synth_from_identify_json(tmp_path, capsys):
    fit = {"params": dict(PZS001.as_dict(), alpha=0.6), "mse": 1.0}
    p = tmp_path / "fit.json"
    p.write_text(json.dumps(fit))
    out = tmp_path / "s.csv"
    assert main(["synth", str(out), "--params-json", str(p), "--duration", "0.1",
                 "--excitation", "sine"]) == 0
    assert '"alpha": 0.6' in out.read_text().splitlines()[0]


def test_real_entry_point_subprocess(tmp_path):
    exe = Path(sys.executable).with_name("piezo-control")
    assert exe.exists(), f"console script not installed next to {sys.executable}"
    bad = tmp_path / "bad.csv"
    bad.write_text("t,u\n0,1\n")
    proc = subprocess.run([str(exe), "identify", str(bad)], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "missing 'y'" in proc.stderr
