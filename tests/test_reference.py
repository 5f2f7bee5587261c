"""References: analytic derivatives against finite differences, bounds, validation."""

import numpy as np
import pytest

from piezo_control import FunctionReference, Multisine, Sine, SmoothStep, Step

REFS = [
    Sine(1.3, 2.5, phase=0.4, offset=-0.2),
    SmoothStep(2.0, 0.7, time=0.3),
    Multisine([0.5, 0.2, 0.1], [1.0, 7.0, 30.0], phases=[0.0, 1.0, 2.0]),
    FunctionReference(lambda t: t**3, lambda t: 3 * t**2, lambda t: 6 * t,
                      xd_dddot=lambda t: 6 + 0 * t, acc_bound=12.0, jerk_bound=6.0),
]


@pytest.mark.parametrize("ref", REFS, ids=lambda r: type(r).__name__)
def test_derivatives_against_central_differences(ref):
    t = np.linspace(0.05, 1.95, 97)
    t = t[np.all(np.abs(t[:, None] - np.array(ref.breakpoints or [-1.0])) > 1e-3, axis=1)]
    d = ref.derivatives(t)
    h = 1e-5
    for k in range(3):
        num = (ref.derivatives(t + h)[k] - ref.derivatives(t - h)[k]) / (2 * h)
        scale = 1 + np.abs(d[k + 1]).max()
        np.testing.assert_allclose(d[k + 1], num, rtol=1e-5, atol=1e-5 * scale)


@pytest.mark.parametrize("ref", REFS, ids=lambda r: type(r).__name__)
def test_bounds_hold_and_scalar_path_agrees(ref):
    t = np.linspace(0, 2.0, 4001)
    _, _, acc, jerk = ref.derivatives(t)
    acc_b, jerk_b = ref.derivative_bounds
    assert np.max(np.abs(acc)) <= acc_b * (1 + 1e-12)
    assert np.max(np.abs(jerk)) <= jerk_b * (1 + 1e-12)
    for ti in (0.0, 0.31, 1.7):
        np.testing.assert_allclose(ref.evaluate(ti), [v[0] for v in ref.derivatives([ti])],
                                   rtol=1e-13, atol=1e-15)


def test_closed_forms():
    s = Sine(2.0, 3.0)
    assert s.evaluate(0.0) == (0.0, 6.0, -0.0, -54.0)
    assert s.derivative_bounds == (18.0, 54.0)
    st = Step(1.5, time=0.2)
    assert st.evaluate(0.1)[0] == 0.0 and st.evaluate(0.2)[0] == 1.5
    assert st.breakpoints == (0.2,)
    assert Step(1.0).breakpoints == ()
    ss = SmoothStep(1.0, 2.0)
    assert ss(np.array([0.0, 1.0, 2.0, 3.0])).tolist() == pytest.approx([0.0, 0.5, 1.0, 1.0])
    # the quintic's acceleration bound 10/sqrt(3) A/T^2 is attained
    t = np.linspace(0, 2, 200001)
    assert np.max(np.abs(ss.derivatives(t)[2])) == pytest.approx(ss.derivative_bounds[0],
                                                                 rel=1e-6)
    inputs = s.as_inputs(np.array([0.0, 0.5]))
    assert inputs.shape == (3, 2)
    np.testing.assert_allclose(inputs[:, 1], [2 * np.sin(1.5), 6 * np.cos(1.5),
                                              -18 * np.sin(1.5)])


@pytest.mark.parametrize(
    "make, exc, match",
    [
        (lambda: Sine(omega=0.0), ValueError, "omega"),
        (lambda: Sine(amplitude=float("nan")), ValueError, "amplitude"),
        (lambda: Step("1"), TypeError, "amplitude"),
        (lambda: Step(1.0, time=-1.0), ValueError, "time"),
        (lambda: SmoothStep(1.0, 0.0), ValueError, "rise_time"),
        (lambda: Multisine([1.0], [1.0, 2.0]), ValueError, "equal length"),
        (lambda: Multisine([1.0], [-1.0]), ValueError, "omegas"),
        (lambda: FunctionReference(1.0, np.cos, np.sin), TypeError, "xd"),
        (lambda: FunctionReference(np.sin, np.cos, np.sin, acc_bound=-1.0), ValueError,
         "acc_bound"),
    ],
)
def test_validation(make, exc, match):
    with pytest.raises(exc, match=match):
        make()


def test_as_inputs_shape_check():
    with pytest.raises(ValueError, match="timepts"):
        Sine().as_inputs(np.zeros((2, 2)))
