"""The Bouc-Wen element: exact jump map against an integrated reference, properties, paths.

The reference (``bw_ref.jump`` in conftest) integrates ``dh/du`` with ``solve_ivp`` (DOP853,
rtol 1e-12); nothing here reuses the module's closed form.
"""

import math

import numpy as np
import pytest
from hypothesis import given, reject, settings
from hypothesis import strategies as st

from piezo_control import (
    PZS001,
    BoucWenParams,
    bouc_wen_jump,
    bouc_wen_path,
    bouc_wen_rate,
    hysteresis_loop,
)

# Parameter sets covering every sign of k+ = beta + gamma and k- = beta - gamma, and of alpha.
PARAM_SETS = {
    "PZS001": PZS001,  # k+ > 0, k- < 0
    "beta>gamma": PZS001.replace(alpha=0.6, beta=0.2, gamma=0.05),  # k- > 0
    "beta=gamma": PZS001.replace(beta=0.06, gamma=0.06),  # k- = 0: linear growth
    "beta<<gamma": PZS001.replace(beta=0.01, gamma=0.3),  # strongly negative k-
    "softening": PZS001.replace(beta=0.15, gamma=-0.05),  # gamma < 0
    "beta=-gamma": PZS001.replace(beta=0.05, gamma=-0.05),  # k+ = 0
    "alpha<0": PZS001.replace(alpha=-0.4),  # the flow crosses zero the other way
    "alpha=0": PZS001.replace(alpha=0.0),  # no forcing: h = 0 is an equilibrium
    "beta<0": PZS001.replace(beta=-0.02, gamma=0.1),
}


def _scale(p):
    """A typical |h| for the parameter set (z0 where it applies)."""
    ap = abs(p.alpha * p.P)
    return ap / (abs(p.beta) + abs(p.gamma)) if ap > 0 else 0.1


def _cases(p, n, seed):
    """Random (h, u0, u1), both directions, including h = 0 and zero-length moves."""
    rng = np.random.default_rng(seed)
    s = _scale(p)
    h = rng.uniform(-1.5 * s, 1.5 * s, n)
    h[:4] = 0.0
    h[4:8] = [s, -s, 0.5 * s, -0.5 * s]
    u0 = rng.uniform(-60.0, 60.0, n)
    du = rng.uniform(-100.0, 100.0, n)
    du[8:10] = 0.0
    du[10:14] = [1e-9, -1e-9, 1e-3, -1e-3]
    return h, u0, u0 + du


def _assert_close(got, want, tol=1e-10):
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    err = np.abs(got - want)
    bound = tol * np.maximum(1.0, np.abs(want))  # absolute 1e-10 for |h| <= 1
    assert np.all(err <= bound), f"max error {err.max():.3e} (at {np.argmax(err / bound)})"


# ---------------------------------------------------------------------------
# Jump map against the integrated reference
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("name", list(PARAM_SETS))
def test_jump_scalar_and_array_match_reference(name, bw_ref):
    p = PARAM_SETS[name]
    h, u0, u1 = _cases(p, 50, seed=len(name))
    want = np.array([bw_ref.jump(a, b, c, p) for a, b, c in zip(h, u0, u1, strict=True)])
    scalar = [bouc_wen_jump(float(a), float(b), float(c), p)
              for a, b, c in zip(h, u0, u1, strict=True)]
    assert all(type(v) is float for v in scalar)
    _assert_close(scalar, want)
    arr = bouc_wen_jump(h, u0, u1, p)
    assert isinstance(arr, np.ndarray) and arr.shape == h.shape
    _assert_close(arr, want)


def test_jump_cases_exercise_zero_crossings_in_both_directions(bw_ref):
    # guard for the test above: the PZS001 cases really contain crossings of h = 0
    # while loading and while unloading
    h, u0, u1 = _cases(PZS001, 50, seed=len("PZS001"))
    want = np.array([bw_ref.jump(a, b, c, PZS001) for a, b, c in zip(h, u0, u1, strict=True)])
    crossed = (np.sign(want) * np.sign(h)) < 0
    assert np.sum(crossed & (u1 > u0)) >= 3
    assert np.sum(crossed & (u1 < u0)) >= 3


@pytest.mark.parametrize("name", ["PZS001", "beta>gamma", "alpha<0", "beta=gamma"])
def test_jump_broadcasting(name, bw_ref):
    p = PARAM_SETS[name]
    s = _scale(p)
    h = np.linspace(-s, s, 4).reshape(4, 1)
    u0 = 10.0
    u1 = np.array([[-80.0, -5.0, 10.0, 12.0, 90.0]])
    got = bouc_wen_jump(h, u0, u1, p)
    assert got.shape == (4, 5)
    want = np.array([[bw_ref.jump(a, u0, b, p) for b in u1[0]] for a in h[:, 0]])
    _assert_close(got, want)
    # lists broadcast like arrays; 0-d arrays give a 0-d result
    got_list = bouc_wen_jump(h[:, 0].tolist(), [u0] * 4, u1[0, :4].tolist(), p)
    _assert_close(got_list, np.diag(want[:, :4]))
    got0 = bouc_wen_jump(np.float64(0.01), np.array(0.0), np.array(30.0), p)
    assert np.shape(got0) == ()
    _assert_close(got0, bw_ref.jump(0.01, 0.0, 30.0, p))


@pytest.mark.parametrize("cast", [float, np.float64, np.float32, int, np.int64])
def test_jump_of_scalars_is_a_float(cast, bw_ref):
    got = bouc_wen_jump(cast(0), cast(-3), cast(40))
    assert type(got) is float
    _assert_close(got, bw_ref.jump(0.0, -3.0, 40.0, PZS001))


def test_jump_known_values(bw_ref):
    # docstring example, and the fixed points: z0 on loading, -z0 on unloading
    z0 = PZS001.hysteresis_bound
    assert bouc_wen_jump(z0, 0.0, 500.0) == pytest.approx(z0, rel=1e-13)
    assert bouc_wen_jump(-z0, 0.0, -500.0) == pytest.approx(-z0, rel=1e-13)
    h1 = bouc_wen_jump(0.0, 0.0, 50.0)
    # virgin curve from 0: z0 (1 - exp(-(beta + gamma) u)) (solves dh/du = alpha P - k h)
    assert h1 == pytest.approx(z0 * -math.expm1(-(PZS001.beta + PZS001.gamma) * 50.0), rel=1e-13)
    _assert_close(bouc_wen_jump(h1, 50.0, 0.0), bw_ref.jump(h1, 50.0, 0.0, PZS001))


def test_jump_small_move_follows_the_rate_form():
    # dh/du = h'/u' of (2) for a tiny move, on each branch and each sign of h
    for h in (-0.05, -1e-3, 1e-3, 0.07):
        for d in (1.0, -1.0):
            du = d * 1e-7
            slope = float(bouc_wen_rate(h, d, PZS001)) / d
            assert bouc_wen_jump(h, 3.0, 3.0 + du) == pytest.approx(h + slope * du,
                                                                    abs=1e-16)


def test_rate_form_closed_form():
    ap = PZS001.alpha * PZS001.P
    h = np.array([-0.08, -0.01, 0.0, 0.02, 0.085])
    for ud in (-3.0, 0.0, 2.5):
        want = ap * ud - PZS001.beta * abs(ud) * h - PZS001.gamma * ud * np.abs(h)
        np.testing.assert_allclose(bouc_wen_rate(h, ud, PZS001), want, rtol=1e-15, atol=0)
    assert bouc_wen_rate(0.03, 0.0) == 0.0
    # array_like in either argument (lists too), broadcasting
    np.testing.assert_allclose(bouc_wen_rate(0.02, [1.0, -2.0]),
                               [ap - PZS001.beta * 0.02 - PZS001.gamma * 0.02,
                                -2 * ap - 2 * PZS001.beta * 0.02 + 2 * PZS001.gamma * 0.02],
                               rtol=1e-15)
    assert bouc_wen_rate([[0.0], [0.01]], [1.0, 2.0, 3.0]).shape == (2, 3)


# ---------------------------------------------------------------------------
# Property tests (hypothesis)
# ---------------------------------------------------------------------------
finite_u = st.floats(-150.0, 150.0, allow_nan=False)


@st.composite
def bounded_params(draw, min_beta=1e-3):
    """Parameter sets for which |h| <= z0 is invariant (alpha >= 0, beta >= 0, beta+gamma > 0).

    beta stays away from 0: at beta = 0 the edge -z0 of the unloading branch is itself the
    unstable equilibrium alpha P / (beta - gamma), so after a saturating move the return is
    decided by the rounding of h (ill-conditioned in any floating-point implementation).
    """
    beta = draw(st.floats(min_beta, 0.5))
    kplus = draw(st.floats(0.01, 0.6))
    alpha = draw(st.floats(0.05, 1.0))
    P = draw(st.floats(0.005, 0.05))
    return PZS001.replace(alpha=alpha, beta=beta, gamma=kplus - beta, P=P)


@st.composite
def any_params(draw):
    try:
        return PZS001.replace(alpha=draw(st.floats(-1.0, 1.0)),
                              beta=draw(st.floats(-0.2, 0.3)), gamma=draw(st.floats(-0.2, 0.3)))
    except ValueError:  # refused: a derived quantity overflows (z0 for beta + gamma = 5e-324)
        reject()


def _close(a, b, rel=1e-9, abs_=1e-10):
    return abs(a - b) <= abs_ + rel * max(abs(a), abs(b))


@settings(max_examples=150, deadline=None)
@given(p=bounded_params(), frac=st.floats(-1.0, 1.0), us=st.lists(finite_u, min_size=1,
                                                                   max_size=12))
def test_property_bounded(p, frac, us):
    z0 = p.hysteresis_bound
    h = frac * z0
    u_prev = 0.0
    hs = []
    for u in us:
        h = bouc_wen_jump(h, u_prev, u, p)
        hs.append(h)
        u_prev = u
        assert abs(h) <= z0 * (1 + 1e-12)
    path = bouc_wen_path(np.array([0.0, *us]), h0=frac * z0, params=p)
    assert np.all(np.abs(path) <= z0 * (1 + 1e-12))


@settings(max_examples=60, deadline=None)
@given(p=bounded_params(min_beta=0.005), frac=st.floats(0.0, 1.0), u0=finite_u,
       r=st.floats(0.1, 150.0), d=st.sampled_from([1.0, -1.0]))
def test_property_reversal_follows_the_other_branch(p, frac, u0, r, d, bw_ref):
    # Start on the side g = d h >= 0 (between 0 and the bound): the loading curve then
    # stays on that side and the return (on the other branch, whose slope differs by
    # 2 beta h) cannot meet it again, so the return ends strictly inside the loop.
    z0 = p.hysteresis_bound
    h0 = d * frac * z0
    u1 = u0 + d * r
    h1 = bouc_wen_jump(h0, u0, u1, p)
    h2 = bouc_wen_jump(h1, u1, u0, p)
    assert d * (h2 - h0) < 0  # not back to the start
    assert abs(h2 - bw_ref.jump(h1, u1, u0, p)) <= 1e-10  # the other branch, exactly


def test_reversal_without_beta_is_reversible(bw_ref):
    # control case: with beta = 0 both branches coincide (dh/du = alpha P - gamma |h|)
    p = PZS001.replace(beta=0.0)
    h1 = bouc_wen_jump(0.02, 0.0, 40.0, p)
    assert bouc_wen_jump(h1, 40.0, 0.0, p) == pytest.approx(0.02, abs=1e-13)


@settings(max_examples=100, deadline=None)
@given(p=any_params(), h=st.floats(-1.0, 1.0), u=finite_u)
def test_property_zero_length_move(p, h, u):
    assert bouc_wen_jump(h, u, u, p) == h
    np.testing.assert_array_equal(bouc_wen_jump(np.array([h, -h]), u, u, p), [h, -h])
    np.testing.assert_array_equal(bouc_wen_path(np.full(5, u), h0=h, params=p), np.full(5, h))


@st.composite
def settings_and_state(draw):
    """(params, h, umax): physical sets from inside the bound over long moves, or any
    finite shape coefficients over moves short enough that exp(|k| r) stays moderate
    (outside the bound h can grow like exp(|beta - gamma| r), and a round trip through
    such growth is ill-conditioned in any floating-point implementation)."""
    if draw(st.booleans()):
        p = draw(bounded_params())
        return p, draw(st.floats(-1.0, 1.0)) * p.hysteresis_bound, 150.0
    return draw(any_params()), draw(st.floats(-0.2, 0.2)), 10.0


@settings(max_examples=150, deadline=None)
@given(case=settings_and_state(), data=st.data(), d=st.sampled_from([1.0, -1.0]))
def test_property_composition(case, data, d):
    p, h, umax = case
    us = data.draw(st.lists(st.floats(-umax, umax), min_size=3, max_size=3))
    u0, u1, u2 = sorted(us, key=lambda v: d * v)  # monotone in direction d
    two_steps = bouc_wen_jump(bouc_wen_jump(h, u0, u1, p), u1, u2, p)
    assert _close(two_steps, bouc_wen_jump(h, u0, u2, p))
    arr = bouc_wen_jump(bouc_wen_jump(np.array([h]), u0, u1, p), u1, u2, p)
    assert _close(float(arr[0]), bouc_wen_jump(h, u0, u2, p))


@settings(max_examples=100, deadline=None)
@given(case=settings_and_state(), data=st.data())
def test_property_path_is_sequential_jumps(case, data):
    p, h0, umax = case
    us = data.draw(st.lists(st.floats(-umax, umax), min_size=1, max_size=25))
    got = bouc_wen_path(us, h0=h0, params=p)
    assert got.shape == (len(us),)
    h = h0
    assert got[0] == h0
    for k in range(1, len(us)):
        h = bouc_wen_jump(h, us[k - 1], us[k], p)
        assert _close(got[k], h), k


# ---------------------------------------------------------------------------
# Paths and loops
# ---------------------------------------------------------------------------
def test_path_matches_reference_on_a_random_path(bw_ref):
    rng = np.random.default_rng(7)
    u = np.concatenate([[0.0], np.cumsum(rng.normal(0.0, 15.0, 40))])
    u[10:13] = u[10]  # a flat stretch
    h = 0.03
    want = [h]
    for a, b in zip(u[:-1], u[1:], strict=True):
        h = bw_ref.jump(h, a, b, PZS001)
        want.append(h)
    _assert_close(bouc_wen_path(u, h0=0.03), want)


def test_path_is_exact_between_vertices():
    # a finely sampled triangle wave gives, at its vertices, what the vertices alone give
    vertices = np.array([0.0, 80.0, 20.0, 60.0, -10.0, 5.0])
    fine = np.concatenate([np.linspace(a, b, 37)[:-1]
                           for a, b in zip(vertices[:-1], vertices[1:], strict=True)])
    fine = np.append(fine, vertices[-1])
    h_fine = bouc_wen_path(fine)
    h_vert = bouc_wen_path(vertices)
    np.testing.assert_allclose(h_fine[::36], h_vert, rtol=0, atol=1e-14)


def test_path_single_sample_and_return_type():
    out = bouc_wen_path([5.0], h0=0.01)
    assert isinstance(out, np.ndarray) and out.tolist() == [0.01]


def test_hysteresis_loop_against_reference(bw_ref):
    amp, cycles = 40.0, 3
    u, h, y = hysteresis_loop(amp, cycles=cycles, points_per_cycle=200)
    assert u.shape == h.shape == y.shape == (201,)
    np.testing.assert_allclose(y, PZS001.P * u - h, rtol=0, atol=1e-15)
    # unipolar sweep 0 .. 2 amp, starting at the bottom
    assert u[0] == pytest.approx(0.0, abs=1e-12) and u.max() == pytest.approx(2 * amp)
    # reference: half-cycles as monotone moves from h = 0 at u = 0
    hr = 0.0
    for _ in range(cycles - 1):
        hr = bw_ref.jump(bw_ref.jump(hr, 0.0, 2 * amp, PZS001), 2 * amp, 0.0, PZS001)
    _assert_close(h[0], hr)
    peak = bw_ref.jump(hr, 0.0, 2 * amp, PZS001)
    _assert_close(h[100], peak)
    _assert_close(h[-1], bw_ref.jump(peak, 2 * amp, 0.0, PZS001))
    # steady: the last cycle is closed to within the (fast) transient decay
    assert abs(h[-1] - h[0]) < 1e-9
    # an offset loop is the same loop shifted in u (h depends on moves only)
    u2, h2, _ = hysteresis_loop(amp, offset=0.0, cycles=cycles, points_per_cycle=200)
    np.testing.assert_allclose(u2, u - amp, atol=1e-12)
    np.testing.assert_allclose(h2, h, rtol=0, atol=1e-13)


# ---------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("bad", [PZS001.as_dict(), None, (0.0059, 0.2336)])
def test_wrong_params_type(bad):
    for call in (lambda: bouc_wen_jump(0.0, 0.0, 1.0, bad),
                 lambda: bouc_wen_jump(np.zeros(2), 0.0, 1.0, bad),
                 lambda: bouc_wen_path([0.0, 1.0], params=bad),
                 lambda: bouc_wen_rate(0.0, 1.0, bad),
                 lambda: hysteresis_loop(10.0, params=bad)):
        with pytest.raises(TypeError, match="`params`"):
            call()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("which", ["h", "u0", "u1"])
def test_jump_non_finite(bad, which):
    args = {"h": 0.0, "u0": 0.0, "u1": 1.0}
    with pytest.raises(ValueError, match=rf"`{which}`"):
        bouc_wen_jump(**{**args, which: bad})
    arrs = {k: np.array([v, v]) for k, v in args.items()}
    arrs[which] = np.array([0.5, bad])
    with pytest.raises(ValueError, match=rf"`{which}`"):
        bouc_wen_jump(**arrs)


def test_jump_shape_mismatch():
    with pytest.raises(ValueError, match=r"`h`, `u0`, `u1`.*broadcast.*\(3,\).*\(4,\)"):
        bouc_wen_jump(np.zeros(3), np.zeros(4), 1.0)
    with pytest.raises(ValueError, match="broadcast"):
        bouc_wen_jump(np.zeros((2, 3)), 0.0, np.zeros(2))


@pytest.mark.parametrize("u, match", [
    (np.zeros((3, 2)), r"`u`.*1-D.*\(3, 2\)"),
    (np.zeros(0), r"`u`.*non-empty"),
    (5.0, r"`u`.*1-D"),
    ([0.0, math.nan, 1.0], r"`u`.*finite"),
    ([0.0, math.inf], r"`u`.*finite"),
])
def test_path_bad_u(u, match):
    with pytest.raises(ValueError, match=match):
        bouc_wen_path(u)


@pytest.mark.parametrize("h0", [math.nan, math.inf, np.zeros(2), [0.0, 0.1]])
def test_path_bad_h0(h0):
    with pytest.raises((ValueError, TypeError), match="`h0`"):
        bouc_wen_path([0.0, 1.0], h0=h0)


@pytest.mark.parametrize("kwargs, match", [
    ({"amplitude": 0.0}, "`amplitude`"),
    ({"amplitude": -1.0}, "`amplitude`"),
    ({"amplitude": math.nan}, "`amplitude`"),
    ({"amplitude": 1.0, "cycles": 0}, "`cycles`"),
    ({"amplitude": 1.0, "cycles": 1.5}, "`cycles`"),
    ({"amplitude": 1.0, "points_per_cycle": 4}, "`points_per_cycle`"),
])
def test_loop_bad_arguments(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        hysteresis_loop(**kwargs)


def test_params_other_than_pzs001_are_not_mutated():
    p = BoucWenParams(M=1.0, B=0.1, K=2.0, P=0.5, alpha=0.5, beta=0.1, gamma=0.2)
    bouc_wen_path([0.0, 5.0, -5.0], params=p)
    assert p == BoucWenParams(M=1.0, B=0.1, K=2.0, P=0.5, alpha=0.5, beta=0.1, gamma=0.2)
