"""`piezo-control reproduce` end to end on a short horizon."""

import json
import subprocess
import sys

import numpy as np
import pytest

from piezo_control import Sine, Step, simulate
from piezo_control.cli import main


def test_reproduce_writes_everything(tmp_path, capsys):
    out = tmp_path / "res"
    assert main(["reproduce", "--out", str(out), "--horizon", "1.0", "--dt", "1e-4"]) == 0
    for name in ("fig1.png", "fig2.png", "fig3.png", "fig4.png", "metrics.json", "report.md"):
        assert (out / name).stat().st_size > 1000 or name == "metrics.json"
    m = json.loads((out / "metrics.json").read_text())
    assert set(m) == {"step", "sine"}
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
    err = capsys.readouterr().err
    assert "[step] continuous trigger" in err  # progress is shown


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


def test_console_script_runs(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "piezo_control.cli", "reproduce", "--out",
                           str(tmp_path), "--horizon", "0.2", "--quiet"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "metrics.json").exists()
    bad = subprocess.run([sys.executable, "-m", "piezo_control.cli", "reproduce", "--horizon",
                          "x"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
