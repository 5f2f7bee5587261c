"""``piezo-control robustness`` end to end: serial, a 2-worker process pool, a Dask cluster."""

import json

import matplotlib
import pytest

from piezo_control import PZS001, Actuator, Step
from piezo_control.cli import main
from piezo_control.cli.robustness import DESIGNS, parse_design
from piezo_control.identification import IdentificationResult, identify, synthetic_data
from piezo_control.model.params import ETSMC
from piezo_control.studies.montecarlo import monte_carlo

matplotlib.use("Agg")

N, HORIZON = 6, 1.5
ARGS = ["--n", str(N), "--horizon", str(HORIZON), "--dt", "1e-4", "--seed", "3",
        "--variant", "paper", "--variant", "c1=40,Ks=120,sigma=0.5,mu=10,L=5",
        "--u-min", "0", "--u-max", "150"]


@pytest.fixture(scope="module")
def fit_json(tmp_path_factory):
    rec = synthetic_data(PZS001, duration=2.0, dt=1e-3, noise=0.01, seed=21)
    res = identify(rec.t, rec.u, rec.y, method="least_squares", initial=PZS001)
    path = tmp_path_factory.mktemp("fit") / "fit.json"
    res.to_json(path)
    return path


def run(fit_json, out, extra=(), capsys=None):
    code = main(["robustness", "--model-json", str(fit_json), "--out", str(out), *ARGS,
                 *extra])
    assert code == 0
    return json.loads((out / "robustness.json").read_text(encoding="utf-8"))


def test_serial_outputs_and_numbers(fit_json, tmp_path, capsys):
    out = tmp_path / "rob"
    d = run(fit_json, out)
    text = capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == [
        "robustness.json", "robustness.md", "robustness_1_paper.png",
        "robustness_2_c1_40_Ks_120_sigma_0_5_mu_10_L_5.png"]
    md = (out / "robustness.md").read_text(encoding="utf-8")
    assert "| variant | runs | stopped early |" in md and "| paper | 6 |" in md and md in text
    assert d["n"] == N and d["seed"] == 3 and d["actuator"]["u_max"] == 150
    # the same study run directly: stages from the fit, the fitted model in the controller
    fit = IdentificationResult.from_json(fit_json)
    stages = fit.sample(N, seed=3)
    assert d["rejected"] == stages.rejected
    for name, design in (("paper", ETSMC()),
                         ("c1=40,Ks=120,sigma=0.5,mu=10,L=5", ETSMC(**DESIGNS["robust"]))):
        mc = monte_carlo(stages, Step(1.0), HORIZON, model=fit.params, controller=design,
                         dt=1e-4, actuator=Actuator(u_min=0.0, u_max=150.0), seed=3,
                         window=HORIZON / 2)
        s = d["designs"][name]["summary"]
        assert s["runs"] == N and s["failure_rate"] == mc.summary()["failure_rate"]
        assert s["worst"]["index"] == mc.worst()
        assert s["worst"]["stage"] == stages[mc.worst()].as_dict()
        assert d["designs"][name]["controller"] == design.as_dict()


@pytest.mark.slow  # long end to end: CI's second step (pytest -m slow)
def test_process_pool_gives_the_same_study(fit_json, tmp_path, capsys):
    serial = run(fit_json, tmp_path / "a")
    pooled = run(fit_json, tmp_path / "b", ["--workers", "2"])
    assert pooled == serial


@pytest.mark.slow  # long end to end: CI's second step (pytest -m slow)
def test_dask_scheduler_gives_the_same_study(fit_json, tmp_path, capsys):
    distributed = pytest.importorskip("distributed")
    serial = run(fit_json, tmp_path / "a")
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                  dashboard_address=":0") as cluster:
        dask = run(fit_json, tmp_path / "b", ["--scheduler", cluster.scheduler_address])
    assert dask == serial


def test_parse_design():
    assert parse_design("paper") == ("paper", ETSMC())
    name, d = parse_design("Ks=20,mu=0.5")
    assert d == ETSMC(Ks=20.0, mu=0.5) and name == "Ks=20,mu=0.5"
    with pytest.raises(ValueError, match="--variant expects"):
        parse_design("Q=1")
    with pytest.raises(ValueError, match="--variant Ks: expected a positive number"):
        parse_design("Ks=-1")


def test_errors_are_one_line(fit_json, tmp_path, capsys):
    flat = tmp_path / "flat.json"
    flat.write_text(json.dumps(PZS001.as_dict()), encoding="utf-8")
    code = main(["robustness", "--model-json", str(flat), "--n", "2",
                 "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2 and "no fit uncertainty" in err and not (tmp_path / "x").exists()
    code = main(["robustness", "--model-json", str(fit_json), "--workers", "2",
                 "--scheduler", "tcp://x:1"])
    assert code == 2 and "not allowed with argument" in capsys.readouterr().err


@pytest.mark.parametrize("flag, shown", [("--progress", True), ("--no-progress", False)])
def test_progress_is_shown_on_request(fit_json, tmp_path, capsys, flag, shown):
    out = tmp_path / "rob"
    assert main(["robustness", "--design", str(fit_json), "--n", "3", "--horizon", "0.05",
                 "--seed", "1", flag, "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert ("runs" in err) == shown, err
