"""Velocity estimators for a stage that measures position only: one pure per-sample step.

Every estimator follows the same protocol, so the loop engine, the python-control blocks
of :mod:`piezo_control.sensing.sensor` and the tests run the same code::

    est = BackwardDifference(dt)   # or LevantDifferentiator, ModelObserver, DisturbanceObserver
    state = est.initial_state(y0, ydot0=0.0, h0=0.0, u0=0.0)
    ydot_hat, state = est.step(state, y_meas, u_applied)     # once per sample t_k

``y_meas`` is the measured position at ``t_k``; ``u_applied`` is the voltage held over the
*previous* interval ``[t_{k-1}, t_k)`` (at ``k = 0``: ``u(0⁻)``), so the estimate at
``t_k`` never needs the command the policy is about to compute. ``step`` is a closure of
floats (no numpy, no validation) built once; ``state`` is a tuple of floats named by
``state_names``. Usually built through :meth:`piezo_control.sensing.sensor.Sensor.estimator`.
"""

from __future__ import annotations

import math

import numpy as np

from .._validate import positive, real
from ..model._mechanics import mechanics, zoh_flow
from ..model.hysteresis import jump_scalar
from ..model.params import PZS001, PZS001_AMPLIFIER, BoucWenParams, as_params

__all__ = [
    "BackwardDifference",
    "DisturbanceObserver",
    "LevantDifferentiator",
    "ModelObserver",
    "LEVANT_LAMBDA0",
    "LEVANT_LAMBDA1",
    "MEASUREMENT_FLOOR",
    "default_levant_L",
    "disturbance_kalman_gain",
    "kalman_gain",
    "luenberger_gain",
]

#: Levant's gains for the first-order differentiator (Levant 2003, λ₀ = 1.1, λ₁ = 1.5).
LEVANT_LAMBDA0 = 1.1
LEVANT_LAMBDA1 = 1.5

#: Measurement standard deviation (µm) the Kalman design assumes for an ideal sensor
#: (1 pm), so that the Riccati equation stays regular.
MEASUREMENT_FLOOR = 1e-6


def _initial(y0, ydot0, h0, u0):
    """The four initial values as floats, validated (once per run, not per sample)."""
    return tuple(real(f"`{n}`", v) for n, v in
                 (("y0", y0), ("ydot0", ydot0), ("h0", h0), ("u0", u0)))


class BackwardDifference:
    """``ẏ̂_k = (y_k - y_{k-1}) / dt``: exact for a ramp, noise gain ``√2 / dt``.

    Parameters
    ----------
    dt : float
        Sampling period, s.

    Notes
    -----
    State ``(y_prev,)``. :meth:`initial_state` sets ``y_prev = y0 - ydot0 dt`` so that the
    first estimate is ``ydot0`` when ``y_meas = y0``. For ``y = sin(ωt)`` the estimate is
    ``2 sin(ω dt/2)/dt · cos(ω (t - dt/2))``: half a sample late, gain ``sinc``.
    """

    name = "backward difference"
    state_names = ("y_prev",)

    def __init__(self, dt):
        self.dt = positive("dt", dt)
        inv = 1.0 / self.dt

        def step(state, y, u):
            v = (y - state[0]) * inv
            return v, (y,)

        self.step = step

    def initial_state(self, y0, ydot0=0.0, h0=0.0, u0=0.0):
        """``(y0 - ydot0 dt,)``; ``h0``, ``u0`` are accepted for the common protocol."""
        y0, ydot0, _, _ = _initial(y0, ydot0, h0, u0)
        return (y0 - ydot0 * self.dt,)

    def __repr__(self):
        return f"BackwardDifference(dt={self.dt!r})"


def default_levant_L(model: BoucWenParams = PZS001, u_span=None) -> float:
    """The default Lipschitz constant ``L`` of ``ẏ`` for the Levant differentiator, µm/s².

    ``ÿ = -a (y - w) - b ẏ`` (1) with ``a = K/M``, ``b = B/M`` and the held force term
    ``w = P u - h``. While the voltage is held the energy ``E = √(a (y-w)² + ẏ²)`` does not
    grow, and ``|ÿ| <= a |y - w| + b |ẏ| <= (√a + b) E``. A full-range voltage step from rest
    moves ``w`` by at most ``P u_span`` (for the PZS001 ``0 <= dh/du <= αP < P``), so
    ``E <= √a P u_span``, hence the default ``L = (a + b √a) P u_span`` with
    ``u_span = 150 V`` (the PZS001 amplifier's range).

    It bounds the stage's acceleration under a tracking controller, not under an arbitrary
    input (a voltage pumped at resonance can exceed it): set ``Sensor(levant_L=...)`` from a
    bound for your loop. The differentiator is exact only while ``|ÿ| <= L``.

    Parameters
    ----------
    model : BoucWenParams, optional
    u_span : float, optional
        Voltage range, V (default 150).

    Returns
    -------
    float

    Examples
    --------
    >>> from piezo_control.sensing.estimators import default_levant_L
    >>> round(default_levant_L())
    38460
    """
    p = as_params(model, "model")
    if u_span is None:
        u_span = PZS001_AMPLIFIER.u_max - PZS001_AMPLIFIER.u_min
    u_span = positive("u_span", u_span)
    a, b = p.K / p.M, p.B / p.M
    return (a + b * math.sqrt(a)) * abs(p.P) * u_span


class LevantDifferentiator:
    """Levant's first-order robust exact differentiator (1998), explicit-Euler sampled.

    Parameters
    ----------
    dt : float
        Sampling period, s.
    L : float
        Lipschitz constant of the derivative being estimated (a bound on ``|ÿ|``), µm/s²;
        see :func:`default_levant_L`.

    Notes
    -----
    The continuous differentiator (Levant 1998; gains of Levant 2003) is

    ``ż₀ = -λ₁ √L |z₀ - y|^{1/2} sign(z₀ - y) + z₁``,  ``ż₁ = -λ₀ L sign(z₀ - y)``

    with ``λ₀ = 1.1``, ``λ₁ = 1.5``; ``z₁`` converges to ``ẏ`` in finite time whenever
    ``|ÿ| <= L``. It is sampled by explicit Euler at the measurement instants, with
    ``e = z₀ - y_k``:

    ``z₀ ← z₀ + dt (z₁ - λ₁ √(L |e|) sign e)``,  ``z₁ ← z₁ - dt λ₀ L sign e``,

    and the estimate at ``t_k`` is the updated ``z₁``. For exact samples the error after the
    transient is ``O(L dt)`` (a chattering of a few ``λ₀ L dt``); with measurement noise of
    magnitude ``ε`` it is ``O(√(ε L))`` (Levant 1998): a large ``L`` is fast and
    noisy, a small one smooth but wrong whenever ``|ÿ| > L``. State ``(z0, z1)``;
    :meth:`initial_state` starts at ``(y0, ydot0)``. ``u_applied`` is not used.
    """

    name = "Levant differentiator"
    state_names = ("z0", "z1")

    def __init__(self, dt, L):
        self.dt = positive("dt", dt)
        self.L = positive("levant_L", L)
        k1 = LEVANT_LAMBDA1 * math.sqrt(self.L) * self.dt
        k0 = LEVANT_LAMBDA0 * self.L * self.dt
        dt = self.dt
        sqrt = math.sqrt

        def step(state, y, u):
            z0, z1 = state
            e = z0 - y
            if e > 0.0:
                z0 = z0 + dt * z1 - k1 * sqrt(e)
                z1 = z1 - k0
            elif e < 0.0:
                z0 = z0 + dt * z1 + k1 * sqrt(-e)
                z1 = z1 + k0
            else:
                z0 = z0 + dt * z1
            return z1, (z0, z1)

        self.step = step

    def initial_state(self, y0, ydot0=0.0, h0=0.0, u0=0.0):
        """``(y0, ydot0)``; ``h0``, ``u0`` are accepted for the common protocol."""
        y0, ydot0, _, _ = _initial(y0, ydot0, h0, u0)
        return (y0, ydot0)

    def __repr__(self):
        return f"LevantDifferentiator(dt={self.dt!r}, L={self.L!r})"


# ----------------------------------------------------------------------------
# Observer gains
# ----------------------------------------------------------------------------
def kalman_gain(model: BoucWenParams, dt, noise_std, process_noise):
    """Steady-state Kalman filter gain of the sampled mechanics, measurement-update form.

    The model is ``z_{k+1} = Ad z_k + Bd (w_k + η_k)``, ``y_k = [1, 0] z_k + n_k`` with the
    exact ZOH ``Ad, Bd`` of (1) (:meth:`Mechanics.discretize`), a force-term disturbance
    ``η ~ N(0, process_noise²)`` (µm, per sample: model error in ``P u - h``) and
    measurement noise ``n ~ N(0, R)``.

    Parameters
    ----------
    model : BoucWenParams
    dt : float
    noise_std : float
        Measurement standard deviation, µm (quantisation included by the caller); values
        below :data:`MEASUREMENT_FLOOR` are raised to it.
    process_noise : float
        Force-term disturbance standard deviation, µm (> 0).

    Returns
    -------
    gain : tuple of float
        ``(k_y, k_v)``: ``ẑ⁺ = ẑ⁻ + gain (y_k - ŷ⁻)``.
    P_prior, P_post : ndarray, shape (2, 2)
        Stationary prior and posterior error covariances.

    Notes
    -----
    ``P_prior`` solves the filter Riccati equation with
    :func:`scipy.linalg.solve_discrete_are` (``a = Adᵀ``, ``b = Cᵀ``); the gain is
    ``P_prior Cᵀ / (C P_prior Cᵀ + R)`` and ``P_post = (I - gain C) P_prior``.
    """
    ad, bd = mechanics(model).discretize(dt)
    gain, p_prior, p_post = _stationary_kalman(ad, [(process_noise, bd)], noise_std)
    return (float(gain[0]), float(gain[1])), p_prior, p_post


#: Standard deviations beyond which the Riccati equation is solved in units of the
#: measurement's (their squares would leave the float range); below, in µm as given.
_SCALE_AT = 1e100


def _stationary_kalman(a, noises, noise_std):
    """Stationary measurement-update Kalman gain of ``z⁺ = a z + η``, ``y = z[0] + n``.

    ``cov η = Σ std² v vᵀ`` over the ``(std, v)`` pairs of ``noises``, ``var n = R =
    max(noise_std, MEASUREMENT_FLOOR)²``; returns the gain (an ndarray), the prior and the
    posterior error covariances.

    The gain depends on the ratios ``std / √R`` only (the Riccati equation is
    homogeneous): when a standard deviation exceeds :data:`_SCALE_AT` the equation is
    solved in units of ``√R``, with the ratios capped at :data:`_SCALE_AT`, so no variance
    is squared out of range (a ``noise_std`` of 1e300 µm gives the gain of a worthless
    measurement, 0); the covariances are scaled back by ``R`` (``inf`` where the variance
    itself exceeds the float range).
    """
    from scipy.linalg import solve_discrete_are

    n = a.shape[0]
    std = max(noise_std, MEASUREMENT_FLOOR)
    unit = std if max(std, *(s for s, _ in noises)) > _SCALE_AT else 1.0
    q = np.zeros((n, n))
    for s, v in noises:
        q += min(s / unit, _SCALE_AT) ** 2 * np.outer(v, v)
    r = (std / unit) ** 2
    c = np.zeros((1, n))
    c[0, 0] = 1.0
    p_prior = solve_discrete_are(a.T, c.T, q, np.array([[r]]))
    gain = p_prior[:, 0] / (p_prior[0, 0] + r)
    p_post = (np.eye(n) - np.outer(gain, c[0])) @ p_prior
    if unit != 1.0:
        with np.errstate(over="ignore"):
            p_prior, p_post = p_prior * unit * unit, p_post * unit * unit
    return gain, p_prior, p_post


def disturbance_kalman_gain(model: BoucWenParams, dt, noise_std, process_noise,
                            disturbance_noise):
    """Steady-state Kalman gain of the sampled mechanics with a disturbance state.

    The model of :class:`DisturbanceObserver`: the state ``x = [y, ẏ, d]`` with a
    force-term disturbance ``d`` that walks at random,

    ``x_{k+1} = A x_k + [Bd; 0] (w_k + η_k) + [0; 0; ζ_k]``,  ``y_k = [1, 0, 0] x_k + n_k``,
    ``A = [[Ad, Bd], [0, 1]]``,

    with the exact ZOH ``Ad, Bd`` of (1) (:meth:`Mechanics.discretize`), white
    ``η ~ N(0, process_noise²)`` and ``ζ ~ N(0, disturbance_noise²)`` (µm, per sample)
    and measurement noise ``n ~ N(0, R)``: ``Q = process_noise² [Bd; 0][Bd; 0]ᵀ +
    diag(0, 0, disturbance_noise²)``.

    Parameters
    ----------
    model : BoucWenParams
    dt : float
        Sampling period, s.
    noise_std : float
        Measurement standard deviation, µm; values below :data:`MEASUREMENT_FLOOR` are
        raised to it (``R = max(noise_std, MEASUREMENT_FLOOR)²``).
    process_noise : float
        White force-term disturbance standard deviation, µm per sample (> 0).
    disturbance_noise : float
        Standard deviation of the random-walk increment of ``d``, µm per sample (> 0): the
        larger, the faster a model error is absorbed and the noisier the estimate.

    Returns
    -------
    gain : tuple of float
        ``(k_y, k_v, k_d)``: ``x̂⁺ = x̂⁻ + gain (y_k - ŷ⁻)``.
    P_prior, P_post : ndarray, shape (3, 3)
        Stationary prior and posterior error covariances.

    Notes
    -----
    As :func:`kalman_gain`: ``P_prior`` solves the filter Riccati equation
    (:func:`scipy.linalg.solve_discrete_are` with ``a = Aᵀ``, ``b = Cᵀ``), the gain is
    ``P_prior Cᵀ / (C P_prior Cᵀ + R)``, ``P_post = (I - gain C) P_prior``. The
    disturbance mode (eigenvalue 1 of ``A``) is observable because the static gain of
    (1) is 1 (``Bd[0] != 0``), and excited by ``ζ``: the Riccati equation has its
    stabilising solution for ``disturbance_noise > 0``.
    """
    a, b = _augmented(model, dt)
    gain, p_prior, p_post = _stationary_kalman(
        a, [(process_noise, b), (disturbance_noise, np.array([0.0, 0.0, 1.0]))], noise_std)
    return tuple(float(g) for g in gain), p_prior, p_post


def _augmented(model, dt):
    """``A = [[Ad, Bd], [0, 1]]`` and ``[Bd; 0]`` of the mechanics with a disturbance."""
    ad, bd = mechanics(model).discretize(dt)
    a = np.eye(3)
    a[:2, :2] = ad
    a[:2, 2] = bd
    return a, np.append(bd, 0.0)


def luenberger_gain(model: BoucWenParams, dt, poles):
    """Observer gain placing the eigenvalues of ``(I - gain C) Ad`` at ``poles``.

    Ackermann's formula for the pair ``(Ad, C Ad)`` (the measurement-update form of
    :class:`ModelObserver`), so repeated poles (``(0, 0)``: deadbeat) are allowed.

    Parameters
    ----------
    model : BoucWenParams
    dt : float
    poles : pair of complex
        Discrete-time poles (``|z| < 1``; a complex pair conjugate).

    Returns
    -------
    tuple of float
        ``(k_y, k_v)``.
    """
    ad, _ = mechanics(model).discretize(dt)
    p1, p2 = poles
    s, pr = (p1 + p2).real, (p1 * p2).real
    char = ad @ ad - s * ad + pr * np.eye(2)
    obs = np.array([ad[0], ad[0] @ ad])  # rows C Ad and C Ad Ad
    gain = char @ np.linalg.solve(obs, np.array([0.0, 1.0]))
    return (float(gain[0]), float(gain[1]))


def _gain(gain, n):
    """``gain`` as a tuple of ``n`` finite floats, or raise naming it."""
    if isinstance(gain, (str, bytes)) or not hasattr(gain, "__len__"):
        raise TypeError(f"`gain` must be a sequence of {n} numbers, got {gain!r}")
    if len(gain) != n:
        raise ValueError(f"`gain` must hold {n} numbers (one per state), got {len(gain)}")
    return tuple(real(f"gain[{i}]", g) for i, g in enumerate(gain))


class _ModelBased:
    """What the model observers share: the model, its exact ZOH mechanics, the gain."""

    #: The estimated states (the rest of ``state_names`` is the model's ``h``, ``u``).
    n_estimated = 2

    def __init__(self, model: BoucWenParams, dt, gain, *, name="observer"):
        self.model = as_params(model, "model")
        self.dt = positive("dt", dt)
        self.gain = _gain(gain, self.n_estimated)
        self.name = name
        ad, bd = mechanics(self.model).discretize(self.dt)
        self._ad, self._bd = ad, bd
        self.step = self._build_step(*ad.ravel().tolist(), *bd.tolist(), self.model.P,
                                     *self.model.element, jump_scalar)

    def _matrix(self):
        return self._ad

    @property
    def error_matrix(self):
        """``(I - gain C) A``: the error dynamics (its eigenvalues are the observer poles).

        ``A`` is ``Ad`` (:class:`ModelObserver`) or the augmented ``[[Ad, Bd], [0, 1]]``
        (:class:`DisturbanceObserver`), ``C = [1, 0, ...]``.
        """
        k = np.array(self.gain)
        c = np.zeros(k.size)
        c[0] = 1.0
        return (np.eye(k.size) - np.outer(k, c)) @ self._matrix()

    def initial_state(self, y0, ydot0=0.0, h0=0.0, u0=0.0):
        """The state one sample before ``t_0`` that the model carries to ``(y0, ydot0)``
        (with a zero disturbance estimate for :class:`DisturbanceObserver`)."""
        y0, ydot0, h0, u0 = _initial(y0, ydot0, h0, u0)
        w = self.model.P * u0 - h0
        prev = np.linalg.solve(self._ad, np.array([y0, ydot0]) - self._bd * w)
        extra = (0.0,) * (self.n_estimated - 2)
        return (float(prev[0]), float(prev[1]), *extra, h0, u0)

    def __repr__(self):
        return (f"{type(self).__name__}(model={self.model!r}, dt={self.dt!r}, "
                f"gain={self.gain!r})")


class ModelObserver(_ModelBased):
    """Discrete observer of ``[y, ẏ]`` that runs the model with the applied voltage.

    Parameters
    ----------
    model : BoucWenParams
        The model of the stage (mechanics (1) and Bouc-Wen element (2)).
    dt : float
        Sampling period, s.
    gain : pair of float
        Measurement-update gain ``(k_y, k_v)`` (:func:`kalman_gain`, :func:`luenberger_gain`).
    name : str, optional

    Notes
    -----
    State ``(y_hat, ydot_hat, h_model, u_model)``: the estimate at ``t_{k-1}``, the
    model's ``h(t_{k-1}⁻)`` and the voltage before ``t_{k-1}``. A step with ``y_k`` and
    ``u_applied = u_{k-1}``:

    1. the model's hysteresis jumps, ``h⁺ = J(h_model, u_{k-1} - u_model)`` (exact jump
       map of (2)), and forms the held force term ``w = P u_{k-1} - h⁺``;
    2. predict with the exact ZOH mechanics, ``ẑ⁻ = Ad ẑ + Bd w``;
    3. correct, ``ẑ = ẑ⁻ + gain (y_k - ŷ⁻)``; the estimate is ``ẑ[1]``.

    With the model equal to the stage the estimation error obeys
    ``e_k = (I - gain C) Ad e_{k-1} + gain n_k``, independent of the input: it decays to the
    noise-limited level. :meth:`initial_state` back-propagates ``(y0, ydot0)`` by one sample
    under ``u0`` so that the first prediction is exactly the given state.
    """

    state_names = ("y_hat", "ydot_hat", "h_model", "u_model")

    def _build_step(self, a0, a1, a2, a3, b0, b1, P, ap, beta, gamma, jump):
        update = _predict_correct(a0, a1, a2, a3, b0, b1, *self.gain)

        def step(state, y, u):
            yh, vh, hm, um = state
            hp = jump(hm, u - um, ap, beta, gamma) if u != um else hm
            yn, vn, _ = update(yh, vh, P * u - hp, y)
            return vn, (yn, vn, hp, u)

        return step


def _predict_correct(a0, a1, a2, a3, b0, b1, k0, k1, *_):
    """``(y_hat, ydot_hat, w, y) -> (y_new, ydot_new, r)``: the ZOH prediction of (1) under
    the held force term ``w`` and its correction by the residual ``r = y - y_pred``."""

    def update(yh, vh, w, y):
        yp, vp = zoh_flow(yh, vh, w, a0, a1, a2, a3, b0, b1)
        r = y - yp
        vn = vp + k1 * r
        return yp + k0 * r, vn, r

    return update


class DisturbanceObserver(_ModelBased):
    """Observer of ``[y, ẏ]`` and of a constant force-term error ``d`` (extended state).

    Parameters
    ----------
    model, dt, name
        As for :class:`ModelObserver`: the model of the stage and the sampling period, s.
    gain : triple of float
        Measurement-update gain ``(k_y, k_v, k_d)`` (:func:`disturbance_kalman_gain`).

    Notes
    -----
    :class:`ModelObserver` with the model's held force term ``P u - h`` corrected by an
    estimated disturbance ``d`` (µm, constant between corrections), i.e. the model
    ``ÿ = (K/M)(P u - h + d - y) - (B/M) ẏ`` of (1) with ``ḋ = 0``. State ``(y_hat,
    ydot_hat, d_hat, h_model, u_model)``. A step with ``y_k`` and ``u_applied =
    u_{k-1}``:

    1. ``h⁺ = J(h_model, u_{k-1} - u_model)`` (exact jump map of (2)) and
       ``w = P u_{k-1} - h⁺ + d̂``;
    2. predict ``ŷ⁻ = Ad[0] [ŷ, ẏ̂] + Bd[0] w``, ``ẏ̂⁻ = Ad[1] [ŷ, ẏ̂] + Bd[1] w``,
       ``d̂⁻ = d̂``;
    3. correct with ``r = y_k - ŷ⁻``: ``[ŷ, ẏ̂, d̂] = [ŷ⁻, ẏ̂⁻, d̂⁻] + gain r``; the
       estimate is ``ẏ̂``.

    A model error that is a constant offset of the force term (a wrong ``P`` under a held
    voltage, a wrong ``h``, a constant load) is an equilibrium of the augmented model:
    at rest the estimates converge to ``ẏ̂ = 0`` and ``d̂ = `` the force-term error, where
    :class:`ModelObserver` keeps a velocity bias. With the stage equal to the model plus
    a constant ``d`` the error ``e = x - x̂`` obeys ``e_k = (I - gain C) A e_{k-1} + …``
    (:attr:`error_matrix`), independent of the input. :meth:`initial_state` is
    :class:`ModelObserver`'s with ``d̂ = 0``.
    """

    state_names = ("y_hat", "ydot_hat", "d_hat", "h_model", "u_model")
    n_estimated = 3

    def _matrix(self):
        return _augmented(self.model, self.dt)[0]

    def _build_step(self, a0, a1, a2, a3, b0, b1, P, ap, beta, gamma, jump):
        update = _predict_correct(a0, a1, a2, a3, b0, b1, *self.gain)
        k2 = self.gain[2]

        def step(state, y, u):
            yh, vh, dh, hm, um = state
            hp = jump(hm, u - um, ap, beta, gamma) if u != um else hm
            yn, vn, r = update(yh, vh, P * u - hp + dh, y)
            return vn, (yn, vn, dh + k2 * r, hp, u)

        return step
