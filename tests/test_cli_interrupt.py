"""Ctrl-C at random moments of ``piezo-control reproduce``: status 130, one line, and the
output folder holds the previous complete set, the new complete set, or nothing.

One interrupt runs in the default test run; the random moments (seven runs of the
command) are marked ``slow`` (``python -m pytest -m slow``, run by CI)."""

import json
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]  # run this worktree's code, not an installed copy
FILES = {"fig1.png", "fig2.png", "fig3.png", "fig4.png", "fig5.png",
         "metrics.json", "report.md"}
CMD = [sys.executable, "-m", "piezo_control.cli", "reproduce", "--horizon", "0.1", "--quiet",
       "--out"]
# Before about 0.1 s the interpreter itself is starting (no code of the package has run
# yet, so nothing of it can react); from there on every moment counts, including the
# ~1 s of importing numpy, scipy and python-control.
EARLIEST = 0.15


def _assert_complete(folder):
    import matplotlib.image as mpimg

    assert {p.name for p in folder.iterdir()} == FILES
    for name in sorted(FILES):
        path = folder / name
        if name.endswith(".png"):
            img = mpimg.imread(path)
            assert img.ndim == 3 and img.shape[0] > 100
        elif name.endswith(".json"):
            assert set(json.loads(path.read_text())) == {"step", "sine", "real_stage",
                                                         "against_paper"}
        else:
            assert path.read_text(encoding="utf-8").rstrip().endswith("s")  # run-time list


def test_one_ctrl_c_is_quiet_and_leaves_nothing_half_written(tmp_path):
    # the signal is sent once the run has begun (its first progress line on stderr), so
    # the moment is certain on any machine; the random moments, imports included, are below
    out = tmp_path / "res"
    cmd = [a for a in CMD if a != "--quiet"]
    proc = subprocess.Popen([*cmd, str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    first = proc.stderr.readline()
    assert first.startswith("[step]"), first
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert stderr.splitlines()[-1:] == ["piezo-control: interrupted"]
    assert "Traceback" not in stderr
    assert stdout == ""
    assert not out.exists()                     # nothing half written
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary


@pytest.mark.slow
def test_ctrl_c_at_random_moments(tmp_path):
    out = tmp_path / "res"
    t0 = time.monotonic()
    first = subprocess.run([*CMD, str(out)], cwd=ROOT, capture_output=True, text=True,
                           timeout=120)
    duration = time.monotonic() - t0
    assert first.returncode == 0, first.stderr
    assert first.stderr == ""
    _assert_complete(out)

    rng = random.Random(20261214)
    # one moment inside the imports for sure, five anywhere in the run
    delays = [0.3] + [rng.uniform(EARLIEST, 0.9 * duration) for _ in range(5)]
    interrupted = 0
    for k, delay in enumerate(delays):
        target = out if k % 2 == 0 else tmp_path / f"fresh{k}"  # with and without an old set
        proc = subprocess.Popen([*CMD, str(target)], cwd=ROOT, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        finished = proc.poll() is not None
        if not finished:
            proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
        if finished or (proc.returncode == 0 and stderr == ""):
            # the run beat the signal (a slow machine's first run, say), or the signal came
            # once the command was done, while the interpreter exited (ignored then)
            assert proc.returncode == 0, stderr
            _assert_complete(target)
        else:
            interrupted += 1
            assert proc.returncode == 130, (delay, stderr)
            assert stderr == "piezo-control: interrupted\n", (delay, stderr)
            assert "Traceback" not in stderr
        assert stdout == ""
        if k % 2 == 0:
            _assert_complete(target)  # the old set, or the new one
        elif target.exists():
            _assert_complete(target)  # the new set, or nothing
        # no temporary or backup folder is left behind
        assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert interrupted >= 4


def test_library_import_keeps_python_sigint_handler():
    from piezo_control import _interrupt

    assert not _interrupt.running_cli()  # pytest is not the command line
    assert signal.getsignal(signal.SIGINT) is not _interrupt._quit
