"""`piezo-control reproduce` end to end on a short horizon."""

import json
import subprocess
import sys

import numpy as np
import pytest

from piezo_control import Sine, Step, simulate
from piezo_control.cli import main


@pytest.mark.slow  # long end to end: CI's second step (pytest -m slow)
def test_reproduce_writes_everything(tmp_path, capsys):
    out = tmp_path / "res"
    assert main(["reproduce", "--out", str(out), "--horizon", "1.0", "--dt", "1e-4"]) == 0
    for name in ("fig1.png", "fig2.png", "fig3.png", "fig4.png", "fig5.png", "metrics.json",
                 "report.md"):
        assert (out / name).stat().st_size > 1000 or name == "metrics.json"
    m = json.loads((out / "metrics.json").read_text())
    assert set(m) == {"step", "sine", "real_stage", "against_paper"}
    # a 1 s horizon ends before the paper's 9 s / 7 s settling claims: said, not judged
    assert m["against_paper"]["step"]["continuous"] == (
        "not assessed: the horizon 1 s ends before the paper's 9 s settling time")
    stage = m["real_stage"]
    assert set(stage) == {"settings", "margins", "cases"}
    assert set(stage["cases"]) == {"step", "sine"}
    row = stage["cases"]["step"]["P+5% periodic"]                 # diverged at 0.57 s
    assert row["outcome"] == "misses" and row["verdict"].startswith("misses (diverged: ")
    # a run that reached the 1 s horizon is not judged against the 9 s claim
    assert stage["cases"]["step"]["lag"]["outcome"] == "not assessed"
    assert stage["cases"]["sine"]["P+5% periodic"]["status_name"] == "diverged"
    assert m["step"]["paper"] == {"settling_time_s": 9.0, "steady_state_error": 3e-3,
                                  "inter_event_min_s": 0.005, "inter_event_max_s": 0.02,
                                  "events": None}
    assert m["sine"]["paper"]["inter_event_max_s"] == 0.0015
    for case, ref in (("step", Step(1.0)), ("sine", Sine(1.0, 1.0))):
        for trig, dt in (("continuous", None), ("periodic", 1e-4)):
            got = m[case][trig]
            r = simulate(ref, 1.0, trigger=trig, dt=dt)
            assert got["events"] == r.n_events
            d = np.diff(r.t_events)
            assert got["inter_event_min_s"] == pytest.approx(d.min())
            assert got["inter_event_max_s"] == pytest.approx(d.max())
            e = np.abs(r.output("e"))
            assert got["steady_state_error"] == pytest.approx(e[r.time >= 0.0].max())
    report = (out / "report.md").read_text()
    assert "| metric | paper | continuous (exact) | periodic (10 kHz) |" in report
    assert "Lipschitz" in report and "sin(t)" in report
    assert "## The paper's design on a real stage" in report
    assert report.index("## Stability checks") < report.index("real stage") < \
        report.index("## Run time")
    captured = capsys.readouterr()
    assert "[step] continuous trigger" in captured.err  # progress is shown
    assert "[real stage, sine] amplifier lag" in captured.err
    assert "step on a real stage: " in captured.out and "(report.md, fig5.png)" in captured.out


@pytest.mark.parametrize(
    "args, match",
    [
        (["--horizon", "-1"], "positive"),
        (["--horizon", "abc"], "positive"),
        (["--dt", "0"], "positive"),
        (["--horizon", "0.5", "--dt", "1"], "must not exceed"),
    ],
)
def test_reproduce_bad_arguments(tmp_path, capsys, args, match):
    assert main(["reproduce", "--out", str(tmp_path), "--quiet", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err and "Traceback" not in err


@pytest.mark.slow  # long end to end: CI's second step (pytest -m slow)
def test_console_script_runs(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "piezo_control.cli", "reproduce", "--out",
                           str(tmp_path), "--horizon", "0.2", "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "metrics.json").exists()
    bad = subprocess.run([sys.executable, "-m", "piezo_control.cli", "reproduce", "--horizon",
                          "x"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr


@pytest.mark.parametrize(
    "args, match",
    [
        (["--dt", "1e-12"], "GiB"),          # 1.5e13 samples
        (["--horizon", "1e9"], "GiB"),       # 1e13 samples
        (["--seed", "1"], "unrecognized"),   # reproduce has no randomness
    ],
)
def test_reproduce_refuses_huge_runs_at_once(tmp_path, capsys, args, match):
    import time

    t0 = time.perf_counter()
    assert main(["reproduce", "--out", str(tmp_path / "r"), "--quiet", *args]) == 2
    assert time.perf_counter() - t0 < 2.0
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and match in err
    if match == "GiB":
        assert "shorter horizon or a larger dt" in err
    assert not (tmp_path / "r").exists()


@pytest.mark.slow  # long end to end: CI's second step (pytest -m slow)
def test_interrupted_reproduce_keeps_the_old_set(tmp_path, capsys, monkeypatch):
    import piezo_control.reproduce.paper as rep

    out = tmp_path / "res"
    out.mkdir()
    (out / "metrics.json").write_text('{"old": true}')

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(rep, "check_etsmc", interrupt)
    assert main(["reproduce", "--out", str(out), "--horizon", "0.05", "--quiet"]) == 130
    assert capsys.readouterr().err == "piezo-control: interrupted\n"
    assert [p.name for p in out.iterdir()] == ["metrics.json"]
    assert json.loads((out / "metrics.json").read_text()) == {"old": True}
    assert [p.name for p in tmp_path.iterdir()] == ["res"]


def test_summary_line_formats_numbers_and_plurals():
    from piezo_control.cli.reproduce import summary_line

    paper = {"settling_time_s": 9.0, "steady_state_error": 3e-3}
    m = {"paper": paper, "continuous": {"settling_time_s": 7.855207399448108,
                                        "steady_state_error": 0.0012345678,
                                        "events": 1, "inter_event_min_s": None}}
    line = summary_line("step", m)
    assert line == ("step: settling 7.86 s, steady-state error 0.00123 µm, 1 event, min T_i "
                    "n/a (fewer than 2 events) (paper: settling 9 s, error 0.003 µm)")
    m["continuous"].update(events=12345, inter_event_min_s=1.234e-4, settling_time_s=None)
    line = summary_line("step", m)
    assert "settling not reached" in line and "12,345 events" in line
    assert "min T_i 0.123 ms" in line


def test_the_paper_s_claims_are_judged_by_the_one_assessment():
    from piezo_control.reproduce.paper import assess_against_paper

    r = simulate(Step(1.0), 12.0, trigger="periodic", dt=1e-4)
    verdict = assess_against_paper("step", {"periodic": r}, 12.0)["periodic"]
    # independently: the last exit from the 2 % band, and max |x̃1| from 9 s on
    t, e = np.asarray(r.time), np.abs(np.asarray(r.output("e")))
    outside = np.nonzero(e > 0.02)[0]
    settled = t[outside[-1] + 1] if outside.size else 0.0
    worst = e[t >= 9.0].max()
    assert (settled <= 9.0 and worst <= 3e-3) == (verdict == "meets the spec"), verdict
    if worst > 3e-3:
        assert f"{worst:.4g}" in verdict or "error" in verdict, verdict
