"""The abuse cases of issue 21 ("hardening, round 2"), items 5-10: one test each.

API cases check the promise of the earlier rounds (``refused``/``promise`` of
test_issue14_reproducers: a ValueError/TypeError naming the argument within seconds, or a
valid result). Command-line cases run the real command in a fresh interpreter
(``python -m piezo_control.cli``, this worktree's code): exit status 2, one line on stderr
naming the option or field, no traceback, nothing written.
"""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_issue14_reproducers import assert_user_error, refused

import piezo_control as pc
from piezo_control import PZS001, Step

pytestmark = pytest.mark.usefixtures("compiled_kernel_loaded")

ROOT = Path(__file__).resolve().parents[1]  # run this worktree's code, not an installed copy
#: Seconds a fresh command may take to refuse (mostly the imports, on a loaded machine).
REFUSAL = 60


def run_cli(*argv, cwd, timeout=REFUSAL):
    """The command line in a fresh interpreter; its CompletedProcess (text)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "piezo_control.cli", *map(str, argv)],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def assert_nothing_written(folder):
    assert sorted(p.name for p in Path(folder).iterdir()) == []


# -- 5. buffers outside the memory budget ----------------------------------------------------

def test_monte_carlo_million_stages_refused_up_front():
    # 10**6 runs keep 1001 samples of x̃1 each, in the chunk and in the result: 2 x 7.46 GiB
    exc = refused(lambda: pc.monte_carlo([PZS001] * 10**6, Step(1.0), 1.0, model=PZS001),
                  "GiB")
    msg = str(exc)
    assert "1,000,000 runs" in msg and "budget" in msg
    gib = float(msg.split(" would need ")[1].split(" GiB")[0])
    assert gib >= 2 * 1001 * 10**6 * 8 / 2**30        # at least the two e_grid copies


@pytest.mark.parametrize("kw", [{"trigger": "continuous"}, {"keep_responses": True, "T": 20.0},
                                {"grid_points": 10**7, "T": 2000.0}])
def test_monte_carlo_other_buffers_refused(kw):
    kw = {"T": 1.0, **kw}
    n = 10**6 if "trigger" in kw else 1000
    refused(lambda: pc.monte_carlo([PZS001] * n, Step(1.0), kw.pop("T"), model=PZS001, **kw),
            "GiB")


def test_monte_carlo_within_budget_runs():
    mc = pc.monte_carlo([PZS001] * 3, Step(1.0), 0.05, model=PZS001, seed=0)
    assert mc.metrics["success"].all() and mc.e_grid.shape[1] == 3


def test_run_batch_checks_its_buffers():
    from piezo_control.engine.batch import Lane, run_batch
    from piezo_control.model.params import IDEAL_AMPLIFIER

    lane = Lane(PZS001, PZS001, pc.ETSMC(), IDEAL_AMPLIFIER, 1e3)
    # 10**6 lanes x (1001 grid + 512 block) float64 alone are 11 GiB: refused, not allocated
    refused(lambda: run_batch([lane] * 10**6, Step(1.0), 1.0, 1e-4), "GiB", "lanes")


@pytest.mark.parametrize("kind", ["staircase", "mixed"])
def test_excitation_staircase_refused_with_size(kind):
    exc = refused(lambda: pc.identification.excitation(kind, [0.0, 1e9]), "GiB")
    assert "staircase levels" in str(exc) and "`t`" in str(exc)


def test_excitation_long_sine_is_not_a_staircase():
    u = pc.identification.excitation("sine", [0.0, 1e9], frequency=1.0)
    assert u.shape == (2,) and np.all(np.isfinite(u))


def test_cli_robustness_count_bounded(tmp_path):
    proc = run_cli("robustness", "--n", "1000000", "--out", tmp_path / "o", cwd=tmp_path)
    assert_user_error(proc, "--n")
    assert not (tmp_path / "o").exists()


def test_cli_robustness_study_over_budget_refused(tmp_path):
    # 2 variants x (100,000 draws + 64 corners) x 1001 samples of x̃1, twice: over 4 GiB
    proc = run_cli("robustness", "--n", "100000", "--box", "0.1", "--variant", "paper",
                   "--variant", "robust", "--out", tmp_path / "o", cwd=tmp_path)
    assert_user_error(proc, "GiB")
    assert "200,128 runs" in proc.stderr
    assert not (tmp_path / "o").exists()

