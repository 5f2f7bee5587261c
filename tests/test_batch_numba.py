"""The numba backend of the batch engine: bound to the Python definitions and the scalar engine.

* the compiled law (14), trigger (21), ``hypot`` and jump map against the Python functions,
  bit for bit, on tens of thousands of random inputs (zero crossings, signed zeros, extremes);
* whole lanes against the scalar engine (:func:`run_sampled` with :class:`ETSMCPolicy` and the
  exact ZOH step, and :func:`simulate` for statuses and messages), bit for bit;
* the numba backend against the numpy backend (an independent code path, also checked here
  against the scalar engine) on the same batches, records and metric accumulators.
"""

import itertools
import math

import numpy as np
import pytest

from piezo_control import ETSMC, IDEAL_AMPLIFIER, PZS001, Actuator, Sine, Step, simulate
from piezo_control._validate import n_samples
from piezo_control.controllers.smc import ETSMCPolicy, LawConstants, event_error, law, trigger_fired
from piezo_control.engine import _batch_kernel as nk  # numba: in the `test` extra
from piezo_control.engine import _batch_numba as nb
from piezo_control.engine import batch as batch_mod
from piezo_control.engine.batch import Lane, lane_runs, run_batch
from piezo_control.engine.records import FIELDS
from piezo_control.engine.sampled import run_sampled
from piezo_control.engine.stage import Stage
from piezo_control.model.hysteresis import jump_scalar

DT = 1e-4
MARGIN_P = 7.859e-4     # the P error margin of the robustness notes (stall beyond ~3x)


@pytest.fixture(scope="module", autouse=True)
def compiled_kernel():
    """Compile (or load from numba's cache) the kernel once for the module."""
    run_batch([Lane(PZS001, PZS001, ETSMC(), IDEAL_AMPLIFIER, 1e3)], Step(1.0), 2 * DT, DT,
              backend="numba")


# ----------------------------------------------------------------------------
# The compiled pieces against the single Python definitions, bit for bit
# ----------------------------------------------------------------------------
EXTREMES = [0.0, -0.0, 5e-324, -5e-324, 1e-310, 2.2250738585072014e-308, 1e-300, 1e-20,
            1e-8, 0.5, 1.0, 3.0, 1e20, 1e300, 1.7976931348623157e308, -1.0, -1e300,
            math.inf, -math.inf, math.nan]


def _same(a, b):
    return a == b and math.copysign(1.0, a) == math.copysign(1.0, b) or (
        math.isnan(a) and math.isnan(b))


def _scaled(rng, n, lo=-12, hi=3):
    return rng.normal(size=n) * 10.0 ** rng.integers(lo, hi, n)


def test_hypot_is_cpythons_to_the_last_bit():
    rng = np.random.default_rng(1)
    a, b = _scaled(rng, 40_000, -320, 300), _scaled(rng, 40_000, -320, 300)
    pairs = list(zip(a.tolist(), b.tolist(), strict=True))
    pairs += list(itertools.product(EXTREMES, repeat=2))
    near = rng.normal(size=(20_000, 2)) * 1e-3       # the trigger's scale
    pairs += [tuple(p) for p in near.tolist()]
    bad = [(x, y) for x, y in pairs if not _same(nb.cpython_hypot(x, y), math.hypot(x, y))]
    assert not bad, bad[:5]


def test_trigger_and_event_error_are_the_python_rule_bit_for_bit():
    rng = np.random.default_rng(2)
    k = LawConstants(PZS001, ETSMC())
    kt = nb.LawTuple(k.a, k.b, k.g1, k.c1, k.Ks, k.threshold)
    thr, n = k.threshold, 20_000
    e1, e2 = rng.normal(size=n) * thr, rng.normal(size=n) * thr
    ang = rng.uniform(0, 2 * np.pi, n)        # errors at and within 3 ulp of the threshold
    rad = thr * (1.0 + rng.integers(-3, 4, n) * 2.2e-16)
    e1ev, e2ev = e1 + rad * np.cos(ang), e2 + rad * np.sin(ang)
    rows = list(zip(e1ev.tolist(), e2ev.tolist(), e1.tolist(), e2.tolist(), strict=True))
    rows += [(a, b, 0.0, 0.0) for a, b in itertools.product(EXTREMES, repeat=2)]
    fired = [nb.fired(*r, kt) for r in rows]
    assert fired == [trigger_fired(*r, k) for r in rows]
    assert 0 < sum(fired[:n]) < n, "the inputs must straddle the threshold"
    for r in rows:
        assert _same(nb.error(*r), event_error(*r)), r


def test_the_kernels_shortcut_decides_as_the_python_rule():
    # decide(): the squared-error shortcut, then event_error; at, around and far from the
    # threshold, for thresholds whose square is tiny, huge or subnormal, and non-finite errors
    rng = np.random.default_rng(6)
    n = 6000
    for thr in (LawConstants().threshold, 1.0, 3e-140, 1e-160, 1e150, 1e170):
        k = LawConstants()
        k.threshold = thr
        low = nb.certainly_below(thr)
        e1, e2 = rng.normal(size=n) * thr, rng.normal(size=n) * thr
        ang = rng.uniform(0, 2 * np.pi, n)
        rad = thr * (1.0 + rng.integers(-4, 5, n) * 2.2e-16) * np.where(
            np.arange(n) % 3 == 0, 1.0 - rng.uniform(0, 1e-8, n), 1.0)
        e1ev, e2ev = e1 + rad * np.cos(ang), e2 + rad * np.sin(ang)
        rows = list(zip(e1ev.tolist(), e2ev.tolist(), e1.tolist(), e2.tolist(), strict=True))
        rows += [(a, b, 0.0, 0.0) for a, b in itertools.product(EXTREMES, repeat=2)]
        got = [nb.decide(*r, thr, low) for r in rows]
        # ETSMCPolicy.step's test (a NaN error fires), = trigger_fired where it is a number
        assert got == [not event_error(*r) < thr for r in rows], thr
        assert got[:n] == [trigger_fired(*r, k) for r in rows[:n]]
        assert 0 < sum(got[:n]) < n


def test_law_is_the_law_bit_for_bit_including_s_equal_zero():
    rng = np.random.default_rng(3)
    for model, ctrl in ((PZS001, ETSMC()), (PZS001.replace(M=0.7 * PZS001.M), ETSMC(c1=0.37))):
        k = LawConstants(model, ctrl)
        kt = nb.LawTuple(k.a, k.b, k.g1, k.c1, k.Ks, k.threshold)
        x = _scaled(rng, 6 * 10_000, -9, 3).reshape(-1, 6)
        x[::3, 1] = -(k.c1 * x[::3, 0])      # s = c1 e1 + e2 exactly 0: sign(0) = 0
        x[1::7, :2] = 0.0
        x[2::11, 1] = -0.0
        rows = [tuple(r) for r in x.tolist()] + [(e, -e, 0.1, 1.0, 0.0, 0.0) for e in EXTREMES]
        for r in rows:
            got, want = nb.law(*r, kt), law(*r, k)   # the unchecked law the engines run
            assert _same(got[0], want[0]) and _same(got[1], want[1]), r
        assert nb.sliding(0.3, -0.2, k.c1) == 0.3 * k.c1 - 0.2


def test_jump_map_is_jump_scalar_bit_for_bit():
    rng = np.random.default_rng(4)
    ap, beta, gamma = PZS001.element
    n = 12_000
    h = np.concatenate([_scaled(rng, n, -8, 0), [0.0, -0.0, 1e-300, -1e-300]])
    du = np.concatenate([_scaled(rng, n, -8, 3), [0.0, -0.0, 1e-300, 200.0]])
    # elements: PZS001, a crossing with k = 0 (beta = gamma), both k < 0, ap < 0, ap = 0, and
    # diverging branches (a long move on k < 0 overflows: inf, as the Python OverflowError path)
    elements = [(ap, beta, gamma), (ap, gamma, gamma), (ap, -beta, gamma), (-ap, beta, gamma),
                (0.0, beta, gamma), (ap, -0.5, 0.1), (ap, beta, -gamma)]
    crossings = 0
    for (a, b, g), hh, dd in zip(itertools.cycle(elements), h.tolist(), du.tolist()):
        for s in (1.0, -1.0):
            want = jump_scalar(hh, s * dd, a, b, g)
            assert _same(nb.jump(hh, s * dd, a, b, g), want), (hh, s * dd, a, b, g)
            crossings += (want > 0) != (hh > 0) and hh != 0.0
    for du_long in (1e4, 1e308):       # overflow to +-inf on k < 0
        want = jump_scalar(-1e-3, du_long, ap, -0.5, 0.1)
        assert math.isinf(want) and _same(nb.jump(-1e-3, du_long, ap, -0.5, 0.1), want)
    assert crossings > 1000, "the inputs must cross zero"


# ----------------------------------------------------------------------------
# Whole lanes against the scalar engine
# ----------------------------------------------------------------------------
def _mixed():
    """Ten lanes: mismatched stages (some diverge), designs, limits, models, a stall."""
    stages = [PZS001, PZS001.replace(P=PZS001.P * 1.08, M=PZS001.M * 0.93),
              PZS001.replace(alpha=PZS001.alpha * 0.9, M=PZS001.M * 1.1),
              PZS001.replace(beta=PZS001.beta * 1.1, B=PZS001.B * 0.9),
              PZS001.replace(M=PZS001.M * 1.1), PZS001.replace(K=PZS001.K * 0.95),
              PZS001.replace(gamma=PZS001.gamma * 0.9), PZS001, PZS001, PZS001]
    models = [None, PZS001, PZS001, PZS001, PZS001, None, PZS001, PZS001.replace(P=0.02),
              PZS001.replace(P=PZS001.P * (1 + 3 * MARGIN_P)), None]
    designs = [ETSMC(), ETSMC().replace(Ks=2.0), ETSMC(), ETSMC().replace(c1=0.5),
               ETSMC(), ETSMC().replace(sigma=0.5), ETSMC(), ETSMC(), ETSMC(),
               ETSMC().replace(sigma=0.9, mu=0.2)]
    acts = [None, None, Actuator(u_min=-20, u_max=60), None, None,
            Actuator(u_min=0.0, u_max=10.0), None, None, None, Actuator(u_min=-5, u_max=5)]
    return stages, models, designs, acts


def _lanes(stages, models, designs, acts, y_limit=5.0):
    return [Lane(st, st if md is None else md, c, IDEAL_AMPLIFIER if a is None else a, y_limit)
            for st, md, c, a in zip(stages, models, designs, acts, strict=True)]


def _scalar_run(lane, ref, T, **kw):
    """The scalar engine's raw record of one lane (what simulate() runs, before liveness)."""
    t = np.arange(n_samples(T, DT, rows=12)) * DT
    xd, xd1, xd2, _ = (a.tolist() for a in ref.derivatives(t))
    policy = ETSMCPolicy(lane.model, lane.controller, lane.actuator)
    return run_sampled(policy, Stage(lane.stage).zoh(DT), t.tolist(), xd, xd1, xd2,
                       0.0, 0.0, 0.0, 0.0, y_limit=lane.y_limit, **kw).arrays()


@pytest.mark.parametrize("ref", [Step(1.0), Sine(amplitude=2.0, omega=20.0)])
def test_numba_lanes_equal_the_scalar_engine_bit_for_bit(ref):
    stages, models, designs, acts = _mixed()
    T = 1.0
    lanes = _lanes(stages, models, designs, acts)
    b = run_batch(lanes, ref, T, DT, record="full", backend="numba")
    np_b = run_batch(lanes, ref, T, DT, record="full", backend="numpy")
    statuses = set()
    for i, (lane, md, act, run) in enumerate(zip(lanes, models, acts, lane_runs(b),
                                                 strict=True)):
        r = simulate(ref, T, params=lane.stage, model=md, controller=lane.controller,
                     actuator=act, trigger="periodic", dt=DT, y_limit=lane.y_limit)
        statuses.add(r.status)
        assert (run.status, run.message, run.t_end) == (r.status, r.message, r.t_final), i
        want, got = _scalar_run(lane, ref, T), run.arrays()
        assert got["t"].size == want["t"].size
        for f in FIELDS:
            if f != "vs":         # the batch keeps no stack voltage (no amplifier lag)
                np.testing.assert_array_equal(got[f], want[f], err_msg=f"lane {i} {f}")
        # the numpy backend: the same decisions, y within 1e-12 µm
        nr = lane_runs(np_b)[i]
        assert (nr.status, nr.message, nr.t_end) == (run.status, run.message, run.t_end)
        other = nr.arrays()
        np.testing.assert_array_equal(other["event"], got["event"])
        assert np.nanmax(np.abs(other["y"] - got["y"])) <= 1e-12
    if isinstance(ref, Step):
        assert {0, 4, 5} <= statuses, "the batch must mix tracking, diverging, stalled lanes"


def test_y_limit_and_max_events_stop_lanes_as_the_scalar_engine_does():
    stages = [PZS001, PZS001.replace(P=0.02), PZS001.replace(K=PZS001.K * 0.9)]
    for y_limit, max_events in ((0.05, 5_000_000), (1e3, 17), (1e3, 400)):
        lanes = _lanes(stages, [None] * 3, [ETSMC()] * 3, [None] * 3, y_limit)
        b = run_batch(lanes, Step(1.0), 0.2, DT, record="full", max_events=max_events,
                      backend="numba")
        for lane, run in zip(lanes, lane_runs(b), strict=True):
            r = simulate(Step(1.0), 0.2, params=lane.stage, trigger="periodic", dt=DT,
                         y_limit=y_limit, max_events=max_events)
            assert (run.status, run.message, run.t_end) == (r.status, r.message, r.t_final)
            want = _scalar_run(lane, Step(1.0), 0.2, max_events=max_events)
            np.testing.assert_array_equal(run.arrays()["y"], want["y"])
            np.testing.assert_array_equal(run.arrays()["event"], want["event"])


def test_numba_and_numpy_backends_give_the_same_metrics():
    stages, models, designs, acts = _mixed()
    rng = np.random.default_rng(7)
    extra = [PZS001.replace(P=PZS001.P * (1 + 0.1 * x), M=PZS001.M * (1 + 0.1 * z))
             for x, z in rng.uniform(-1, 1, size=(14, 2)).tolist()]
    lanes = _lanes(stages + extra, models + [PZS001] * 14, designs + [ETSMC()] * 14,
                   acts + [None] * 14, 1e3)
    kw = {"band": 0.6, "window": 0.3, "bias_fraction": 0.2, "grid_points": 300, "block": 64}
    a = run_batch(lanes, Step(1.0), 1.2, DT, backend="numba", **kw)
    b = run_batch(lanes, Step(1.0), 1.2, DT, backend="numpy", **kw)
    np.testing.assert_array_equal(a.status, b.status)
    assert a.message == b.message
    for f in ("t", "t_end", "n_rows", "events", "grid"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)
    np.testing.assert_allclose(a.max_abs_u, b.max_abs_u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.e_grid, b.e_grid, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(np.isnan(a.e_grid), np.isnan(b.e_grid))
    done = a.status == 0        # the accumulators the metrics read (lanes at the horizon)
    assert done.sum() >= 10 and (a.status == 4).any()
    np.testing.assert_array_equal(a.settle["last"][done], b.settle["last"][done])
    settled = done & (a.settle["last"] < a.t.size - 1)     # a_next: only where one follows
    assert 3 <= settled.sum() < done.sum()
    np.testing.assert_allclose(a.settle["a_last"][done], b.settle["a_last"][done], rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(a.settle["a_next"][settled], b.settle["a_next"][settled],
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.sse[done], b.sse[done], rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.bias_sum[done], b.bias_sum[done], rtol=0, atol=1e-9)
    assert a.bias_count == b.bias_count


def test_backend_argument():
    lanes = _lanes([PZS001], [None], [ETSMC()], [None])
    with pytest.raises(ValueError, match="backend"):
        run_batch(lanes, Step(1.0), 0.01, DT, backend="cuda")


def test_without_numba_auto_runs_numpy_and_numba_is_refused(monkeypatch):
    lanes = _lanes([PZS001], [None], [ETSMC()], [None])
    with_numba = run_batch(lanes, Step(1.0), 0.05, DT, backend="auto", record="full")
    monkeypatch.setattr(batch_mod, "numba_available", lambda: False)

    def fail(*args, **kwargs):
        raise AssertionError("the numba kernel must not run")

    monkeypatch.setattr(nk, "run_lanes", fail)
    plain = run_batch(lanes, Step(1.0), 0.05, DT, backend="auto", record="full")
    assert plain.events.tolist() == with_numba.events.tolist()
    assert np.max(np.abs(plain.rows["y"] - with_numba.rows["y"])) <= 1e-12
    with pytest.raises(ImportError, match="numba"):
        run_batch(lanes, Step(1.0), 0.05, DT, backend="numba")


def test_progress_reports_lane_chunks(capsys):
    lanes = _lanes([PZS001] * 3, [None] * 3, [ETSMC()] * 3, [None] * 3)
    run_batch(lanes, Step(1.0), 0.01, DT, backend="numba", progress=True)
    assert "3/3 lanes" in capsys.readouterr().err
