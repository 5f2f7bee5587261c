"""Each equation once: the trigger decision (21), the zero-order-hold step and the clip.

* static: the voltage clip is written only in :func:`piezo_control.model.params.clip_voltage`, the
  ZOH product ``Ad z + Bd w`` only in :func:`piezo_control.model._mechanics.zoh_flow` and the
  comparison of rule (21) only in :func:`piezo_control.controllers.triggers.event_fired` (the
  exported C templates aside);
* each against an independent reference: the ZOH step against ``scipy.linalg.expm`` of the
  augmented system, the clip against ``min``/``max``, the decision against ``sqrt`` of the
  squared error away from the threshold;
* the numba kernel's compiled pieces against the Python functions bit for bit.
"""

import math
import pathlib
import re
import tokenize

import numpy as np
import pytest
from scipy.linalg import expm

import piezo_control as pc
from piezo_control import PZS001
from piezo_control.controllers.triggers import event_error, event_fired
from piezo_control.model._mechanics import mechanics, zoh_flow
from piezo_control.model.params import clip_voltage

PKG = pathlib.Path(pc.__file__).parent
SKIP = {"_export_c_templates.py"}       # the generated C code states them in C


def _code(path):
    """The module's code without its strings and comments (docstrings may cite formulas)."""
    with open(path, "rb") as f:
        toks = [t for t in tokenize.tokenize(f.readline)
                if t.type not in (tokenize.STRING, tokenize.COMMENT)]
    return tokenize.untokenize(toks).decode("utf-8")


def _sources():
    for path in sorted(PKG.rglob("*.py")):
        if path.name not in SKIP:
            yield path.relative_to(PKG).as_posix(), _code(path)


@pytest.mark.parametrize("pattern,home", [
    # u_min if u < u_min else (u_max if u > u_max else u), whatever the names around
    (r"u_min if \w+ < [\w.]*u_min else", ["model/params.py"]),
    # a0 * y + a1 * v + b0 * w (the ZOH product), whatever the names
    (r"\ba0 \* \w+ \+ (\w+\.)?a1 \* \w+ \+ (\w+\.)?b0 \*", ["model/_mechanics.py"]),
    # the comparison of (21) on the event error
    (r"(event_error|error)\([^)]*\) (<|>=) ", ["controllers/triggers.py"]),
])
def test_the_equation_is_written_in_one_place(pattern, home):
    where = [name for name, text in _sources() if re.search(pattern, text)]
    assert where == home


def test_zoh_flow_is_the_exact_discretisation():
    """``expm`` of ``[[A, B], [0, 0]] dt`` (the textbook ZOH), independent of Mechanics."""
    rng = np.random.default_rng(1)
    for p in (PZS001, PZS001.replace(M=4e-4, B=0.52, K=58.9), PZS001.replace(B=0.0)):
        a, b = p.K / p.M, p.B / p.M
        for dt in (1e-5, 1e-4, 1e-3):
            big = expm(np.array([[0.0, 1.0, 0.0], [-a, -b, a], [0.0, 0.0, 0.0]]) * dt)
            ad, bd = mechanics(p).discretize(dt)
            consts = (*ad.ravel().tolist(), *bd.tolist())
            for y, v, w in rng.normal(size=(50, 3)) * (1.0, 100.0, 1.0):
                want = big @ np.array([y, v, w])
                got = zoh_flow(y, v, w, *consts)
                scale = 1.0 + abs(y) + abs(v) * dt + abs(w)
                assert abs(got[0] - want[0]) < 1e-12 * scale
                assert abs(got[1] - want[1]) < 1e-12 * scale / dt
    # on arrays (the numpy batch engine): the same numbers element by element
    ys, vs, ws = rng.normal(size=(3, 40))
    ya, va = zoh_flow(ys, vs, ws, *consts)
    for i in range(40):
        assert (ya[i], va[i]) == zoh_flow(float(ys[i]), float(vs[i]), float(ws[i]), *consts)


def test_clip_voltage_is_min_max_and_keeps_nan_and_signed_zero():
    rng = np.random.default_rng(2)
    for u in rng.normal(size=2000) * 200.0:
        for lo, hi in ((0.0, 150.0), (-math.inf, math.inf), (-10.0, math.inf)):
            assert clip_voltage(float(u), lo, hi) == min(hi, max(lo, float(u)))
    assert math.isnan(clip_voltage(math.nan, 0.0, 150.0))
    assert math.copysign(1.0, clip_voltage(-0.0, 0.0, 150.0)) == -1.0
    assert pc.Actuator(u_min=0.0, u_max=150.0).clip(-3.0) == 0.0


def test_event_fired_is_rule_21():
    rng = np.random.default_rng(3)
    theta = pc.ETSMC().trigger_threshold
    for d in rng.normal(size=(5000, 4)) * theta:
        phi = math.sqrt((d[0] - d[2]) ** 2 + (d[1] - d[3]) ** 2)
        if abs(phi - theta) > 1e-9 * theta:
            assert event_fired(*d.tolist(), theta) == (phi >= theta)
    assert event_fired(math.nan, 0.0, 0.0, 0.0, theta)            # a NaN error fires
    assert not event_fired(1.0, 2.0, 1.0, 2.0, theta)
    assert event_error(3.0, 4.0, 0.0, 0.0) == 5.0


def test_the_kernels_pieces_are_the_python_functions_bit_for_bit():
    nb = pytest.importorskip("piezo_control.engine._batch_numba")
    rng = np.random.default_rng(4)
    ad, bd = mechanics(PZS001).discretize(1e-4)
    consts = (*ad.ravel().tolist(), *bd.tolist())
    specials = [0.0, -0.0, 1e-300, -1e300, math.inf, -math.inf, math.nan]
    for x in [*rng.normal(size=(3000, 3)).tolist(), *([s, 1.0, -s] for s in specials)]:
        got, want = nb.zoh(*x, *consts), zoh_flow(*x, *consts)
        assert np.array_equal(np.array(got), np.array(want), equal_nan=True), x
    for u in [*(rng.normal(size=3000) * 200.0).tolist(), *specials]:
        for lo, hi in ((0.0, 150.0), (-math.inf, math.inf)):
            a, b = nb.clip(u, lo, hi), clip_voltage(u, lo, hi)
            assert (a == b and math.copysign(1, a) == math.copysign(1, b)) or (
                math.isnan(a) and math.isnan(b)), u
    theta = pc.ETSMC().trigger_threshold
    for d in (rng.normal(size=(3000, 4)) * theta).tolist():
        assert nb.rule(*d, theta) == event_fired(*d, theta)
