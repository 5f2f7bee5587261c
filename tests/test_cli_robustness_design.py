"""``robustness``, ``compare`` and ``simulate`` with ``--design FILE`` and ``--spec``: the
pass rate, the worst runs and the verdicts equal the library's (in-process, small runs)."""

import json

import matplotlib
import pytest
from scipy.stats import binomtest

from piezo_control import ETSMC, PZS001, Design, Spec, Step, simulate
from piezo_control.cli import main
from piezo_control.cli.robustness import MAX_RUNS
from piezo_control.studies.assessment import assess
from piezo_control.studies.montecarlo import monte_carlo
from piezo_control.studies.tuning import box_stages

matplotlib.use("Agg")
FAST = ["--c1", "30", "--Ks", "1500", "--sigma", "0.5", "--mu", "300"]
SPEC = "settling_time=0.2,error=0.004,horizon=0.35"


def _design(tmp_path, **kw):
    d = Design(controller=ETSMC(c1=30, Ks=1500, sigma=0.5, mu=300),
               spec=Spec(settling_time=0.2, error=0.004, horizon=0.35), **kw)
    path = tmp_path / "design.json"
    d.save(path)
    return d, path


def test_box_study_pass_rate_and_worst_runs_are_the_library_s(tmp_path, capsys):
    out = tmp_path / "rob"
    d, path = _design(tmp_path)
    assert main(["robustness", "--design", str(path), "--box", "0.03", "--n", "2",
                 "--seed", "5", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"design: {path}")
    data = json.loads((out / "robustness.json").read_text(encoding="utf-8"))
    stages = box_stages(PZS001, 0.03, n_random=2, seed=5)
    mc = monte_carlo(d, stages, Step(1.0), seed=5)
    pr = mc.pass_rate()
    got = data["designs"]["design"]["pass_rate"]
    assert data["n"] == len(stages) == 66 and data["horizon"] == 0.35
    assert (got["n"], got["passed"]) == (pr.n, pr.passed)
    assert 0 < pr.passed < pr.n, "the test needs both outcomes"
    ci = binomtest(pr.passed, pr.n).proportion_ci(method="wilson")
    assert got["interval"] == pytest.approx([ci.low, ci.high], abs=1e-12)
    for name, w in got["worst"].items():
        assert w["index"] == pr.worst[name][0]
        assert w["stage"] == stages[w["index"]].as_dict()
    md = (out / "robustness.md").read_text(encoding="utf-8")
    assert md in text and "95 % CI" in md and "worst error: run" in md
    assert f"{100 * pr.rate:.1f} %" in md
    assert (out / "robustness_1_design.png").stat().st_size > 1000


def test_the_paper_design_misses_settling_on_every_run(tmp_path, capsys):
    out = tmp_path / "rob"
    assert main(["robustness", "--box", "0.01", "--n", "1", "--seed", "0",
                 "--spec", "settling_time=0.3,error=0.01,horizon=0.6", "--out",
                 str(out)]) == 0
    got = json.loads((out / "robustness.json").read_text())["designs"]["design"]
    p = got["pass_rate"]
    assert p["passed"] == 0 and p["missed"]["settling_time"] == p["n"] == 65
    assert "| design | 65 | 0 | 0.0 % |" in capsys.readouterr().out


def test_fit_uncertainty_is_required_or_a_box(tmp_path, capsys):
    _, path = _design(tmp_path)
    assert main(["robustness", "--design", str(path), "--n", "2",
                 "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "no fit uncertainty" in err and "--box" in err
    assert main(["robustness", "--n", str(MAX_RUNS + 1)]) == 2
    assert "--n" in capsys.readouterr().err
    assert main(["robustness", "--box", "0.01", "--n", "1", "--horizon", "0.1",
                 "--spec", "settling_time=0.3"]) == 2
    assert "settling deadline" in capsys.readouterr().err


def test_without_a_spec_the_window_is_named(tmp_path, capsys):
    out = tmp_path / "rob"
    assert main(["robustness", "--box", "0.01", "--n", "1", "--horizon", "0.3", *FAST,
                 "--variant", "paper", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "max |x̃1| last 0.15 s" in text and "no spec" in text
    assert "| paper | 65 |" in text


def test_compare_design_file_and_spec(tmp_path, capsys):
    d, path = _design(tmp_path)
    js = tmp_path / "c.json"
    assert main(["compare", "--design", str(path), "--json", str(js)]) == 0
    text = capsys.readouterr().out
    rows = json.loads(js.read_text())["controllers"]
    r = simulate(d, Step(1.0), 0.35, timepts=None)
    a = assess(r, d.spec)
    assert rows["etsmc_sampled"]["outcome"] == a.outcome
    assert rows["etsmc_sampled"]["missed"] == list(a.missed)
    assert "Against the spec" in text and all("outcome" in x for x in rows.values())


def test_compare_library_design_form():
    from piezo_control import compare

    fast = Design(controller=ETSMC(c1=30, Ks=1500, sigma=0.5, mu=300), name="fast")
    spec = Spec(settling_time=0.3, error=0.01, horizon=0.6)
    cmp = compare([fast, Design(name="paper")], Step(1.0), spec=spec,
                  baselines=("periodic_smc",))
    assert list(cmp.rows) == ["fast (checked every 0.0001 s)",
                              "paper (checked every 0.0001 s)", "periodic SMC"]
    r = simulate(fast, Step(1.0), 0.6)
    assert cmp.rows["fast (checked every 0.0001 s)"]["outcome"] == assess(r, spec).outcome
    paper = cmp.rows["paper (checked every 0.0001 s)"]
    assert paper["outcome"] == "misses" and "settling_time" in paper["missed"]
    assert cmp.T == 0.6 and "Against the spec" in str(cmp)
    with pytest.raises(TypeError, match="give `T=`"):
        compare([Design()], Step(1.0))
    with pytest.raises(ValueError, match="unknown baseline"):
        compare([fast], Step(1.0), 0.1, baselines=("pid",))


def test_simulate_spec_verdict_and_named_window(tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", "--out", str(out), "--horizon", "0.4", *FAST, "--trigger",
                 "periodic", "--spec", "settling_time=0.2,error=0.004"]) == 0
    text = capsys.readouterr().out
    m = json.loads((out / "metrics.json").read_text())
    d = Design(controller=ETSMC(c1=30, Ks=1500, sigma=0.5, mu=300),
               spec=Spec(settling_time=0.2, error=0.004))
    a = assess(simulate(d, Step(1.0), 0.4), d.spec)
    assert m["outcome"] == a.outcome and m["assessment"]["missed"] == list(a.missed)
    assert a.describe() in text and "steady-state" not in text
    assert main(["simulate", "--out", str(out), "--horizon", "0.4"]) == 0
    text = capsys.readouterr().out
    assert "over the whole run (0–0.4 s)" in text and "no spec" in text
    assert json.loads((out / "metrics.json").read_text())["outcome"] == "ran"
