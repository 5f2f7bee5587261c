"""Describing functions: the Bouc-Wen actuator nonlinearity and SMC chattering.

:class:`BoucWenNonlinearity`
    The actuator nonlinearity ``Φ(u) = P u - h(u)`` of (1)–(2) (the quasi-static
    displacement, ``y = Φ(u)`` at rest) as a ``ct.DescribingFunctionNonlinearity``. It has
    memory, so ``_isstatic()`` is False and :meth:`~BoucWenNonlinearity.describing_function`
    computes the *steady* loop itself (its turning point solves ``J(h, 2A) = -h``) instead
    of relying on the order in which amplitudes are visited and on warm-up cycles. The
    element is rate-independent, so ``N`` depends on the amplitude ``A`` only, not on the
    frequency.

:func:`chattering_prediction` and :func:`simulate_chattering`
    The first-harmonic balance of the continuous SMC (8) with an amplifier lag (and an
    optional delay of the switching term), compared with an exact switching simulation.
    The simulation evaluates the paper's equations through their single implementations:
    the law (8) and the sliding variable (7) (:func:`~piezo_control.control.smc_law`,
    :func:`~piezo_control.control.sliding_variable`), the mechanics (1)
    (:class:`~piezo_control.model._mechanics.Mechanics`) and the rate form (2)
    (:func:`~piezo_control.model.hysteresis.bouc_wen_rate`).

Sign convention (python-control, ``control/descfcn.py``): for an input ``A sin θ`` with
output first harmonic ``a1 cos θ + b1 sin θ``, ``N(A) = (b1 + j a1)/A``; a limit cycle of
``H`` in negative feedback with ``F`` is predicted where ``H(jω) N(A) = -1``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from .._validate import integer, positive, real
from ..blocks.plant import branch_slope
from ..controllers.smc import LawConstants, law, surface
from ..model._mechanics import Mechanics
from ..model.hysteresis import bouc_wen_rate, jump_array, jump_scalar
from ..model.params import ETSMC, PZS001, BoucWenParams, as_controller, as_params

#: The paper's Section IV design, the default everywhere (frozen, so safe to share).
_PAPER = ETSMC()

__all__ = [
    "BoucWenNonlinearity",
    "RelayNonlinearity",
    "smc_switching_tf",
    "ChatteringPrediction",
    "chattering_prediction",
    "ChatteringSimulation",
    "simulate_chattering",
]


class BoucWenNonlinearity(ct.DescribingFunctionNonlinearity):
    """``Φ(u) = P u - h(u)``: the Bouc-Wen actuator nonlinearity of (1)–(2).

    Calling the object applies one input value: the element moves monotonically from the
    previous input to ``u`` (exact jump map) and returns ``P u - h``. It therefore keeps a
    state (``h`` and the last input); :meth:`reset` restores it.

    Parameters
    ----------
    params : BoucWenParams, optional
        Model parameters (default Table 1).

    Examples
    --------
    >>> import control as ct
    >>> from piezo_control import PZS001
    >>> from piezo_control.analysis.describing import BoucWenNonlinearity
    >>> F = BoucWenNonlinearity(PZS001)
    >>> N = ct.describing_function(F, [0.01, 100.0])    # uses F.describing_function
    >>> bool(abs(N[0] - PZS001.P * (1 - PZS001.alpha)) < 1e-5)   # small A: slope P(1-α)
    True
    >>> bool(N[1].imag < 0)          # the output lags: a counter-clockwise loop
    True
    """

    def __init__(self, params: BoucWenParams = PZS001):
        super().__init__()
        self.params = as_params(params)
        p = self.params
        self._c = (p.alpha * p.P, p.beta, p.gamma)
        self.reset()

    def reset(self, h=0.0, u=0.0):
        """Set the state: hysteresis ``h`` and last input ``u`` (default the virgin state)."""
        self.h = float(h)
        self.u = float(u)

    def __call__(self, x):
        x = float(np.squeeze(x))
        self.h = jump_scalar(self.h, x - self.u, *self._c)
        self.u = x
        return self.params.P * x - self.h

    def _isstatic(self):
        return False

    def steady_turning_point(self, A):
        """``h`` at ``u = -A`` on the steady loop of ``u = A sin θ``.

        The model is odd (``J(-h, -Δ) = -J(h, Δ)``), so the steady loop is symmetric:
        ``h(A) = -h(-A)``. The root of ``J(h, 2A) + h = 0`` (increasing in ``h``) is
        bracketed by ``[-z0, 0]``.
        """
        A = float(A)
        ap, beta, gamma = self._c
        if A == 0.0 or ap == 0.0:
            return 0.0

        def f(h):
            return jump_scalar(h, 2.0 * A, ap, beta, gamma) + h

        if self.params.has_bounded_hysteresis:
            lo = -self.params.hysteresis_bound
            if f(lo) >= 0.0:  # saturated loop: the root is -z0 to rounding
                return lo
        else:  # no invariant bound: widen until the sign changes
            lo = -abs(ap) * 2.0 * A
            while f(lo) > 0:
                lo *= 2.0
        if f(0.0) <= 0.0:
            return 0.0
        return brentq(f, lo, 0.0, xtol=1e-16, rtol=4 * np.finfo(float).eps)

    def steady_cycle(self, A, num_points=1024):
        """Input and output samples over one steady cycle of ``u = A sin θ``.

        Parameters
        ----------
        A : float
            Amplitude (>= 0).
        num_points : int, optional
            Samples ``θ_k = 2πk/N`` (``endpoint=False``, as in ``ct.describing_function``).

        Returns
        -------
        theta, u, y : ndarray
            ``y_k = Φ(u_k) = P u_k - h_k`` on the steady loop, exact at every sample
            (rate independence: each monotone half-cycle is one jump-map flow from its
            turning point).
        """
        A = real("`A`", A, nonneg=True)
        n = integer("num_points", num_points, minimum=8)
        theta = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
        u = A * np.sin(theta)
        h_low = self.steady_turning_point(A)
        ap, beta, gamma = self._c
        rising = np.cos(theta) >= 0.0
        h = np.where(rising, jump_array(h_low, u + A, ap, beta, gamma),
                     jump_array(-h_low, u - A, ap, beta, gamma))
        return theta, u, self.params.P * u - h

    def describing_function(self, A, num_points=1024):
        """Describing function ``N(A) = (b1 + j a1)/A`` of the steady loop.

        Parameters
        ----------
        A : float
            Input amplitude, V (>= 0).
        num_points : int, optional
            Quadrature points over the cycle (rectangle rule, exact samples). A multiple
            of 4 puts the turning points ``±A`` on the grid.

        Returns
        -------
        complex
            ``N(0) = P (1 - α)``, the small-signal slope at the virgin state ``h = 0``.
            For ``A → ∞``, ``N → P`` (``h`` saturates at ``±z0``).

        Notes
        -----
        The state is reset, the steady loop is found exactly (its turning point solves
        ``J(h, 2A) = -h``; this replaces warming up over many cycles) and
        the output is projected onto ``sin θ`` and ``cos θ``. Afterwards the object is left
        on the steady loop at the last sample, so python-control's generic
        ``ct.describing_function(F, A, try_method=False, num_points=N)`` (which warms up
        over one cycle) reproduces this value.
        """
        A = real("`A`", A, nonneg=True)
        p = self.params
        if A == 0.0:
            self.reset()
            return complex(p.P - branch_slope(p, h0=0.0, branch=1))
        theta, u, y = self.steady_cycle(A, num_points)
        scale = 2.0 / (theta.size * A)
        b1 = float(y @ np.sin(theta)) * scale
        a1 = float(y @ np.cos(theta)) * scale
        # leave the element on the steady loop, at the last sample of the cycle
        self.reset(h=p.P * u[-1] - y[-1], u=u[-1])
        return complex(b1, a1)


class RelayNonlinearity(ct.DescribingFunctionNonlinearity):
    """The switching term ``Ks sign(s)`` of (8): ``N(A) = 4 Ks/(π A)`` (real)."""

    def __init__(self, Ks):
        super().__init__()
        self.Ks = positive("Ks", Ks)

    def __call__(self, x):
        x = float(np.squeeze(x))
        return self.Ks * ((x > 0) - (x < 0))

    def _isstatic(self):
        return True

    def describing_function(self, A):
        """``4 Ks/(π A)`` (``inf`` at ``A = 0``).

        Raises
        ------
        TypeError, ValueError
            If ``A`` is not a finite real number ``>= 0``.
        """
        A = real("`A`", A, nonneg=True)
        return math.inf if A == 0 else 4.0 * self.Ks / (math.pi * A)


# ----------------------------------------------------------------------------
# chattering of the continuous SMC with an amplifier lag
# ----------------------------------------------------------------------------
def smc_switching_tf(params: BoucWenParams = PZS001, controller: ETSMC = _PAPER, *,
                     actuator_tau=1e-4, kh=None):
    """Linear loop seen by the switching term of (8): ``H(s) = -S(s)/W(s)``.

    With ``w = Ks sign(s)`` the law is ``u = -(1/g1)(cᵀA x̃ - (K/M) h - r + w)``; the
    amplifier ``v' = (u - v)/τ`` drives the stage and the hysteresis is linearised as
    ``h = k_h v``. Eliminating ``u, v, y`` gives

    ``S/W = -(c1 + s) G / (aP(τs + 1) - a k_h - (a - (c1 - b) s) G)``,
    ``G = a (P - k_h)/(s² + b s + a)``, ``a = K/M``, ``b = B/M``,

    which is ``-1/s`` for ``τ = 0`` (ideal sliding, ``ṡ = -w``). The returned ``H = -S/W``
    closes the loop as python-control's describing-function analysis expects (negative
    feedback through ``F = Ks sign``).

    Parameters
    ----------
    params : BoucWenParams, optional
    controller : ETSMC, optional
        ``c1`` is used.
    actuator_tau : float, optional
        Amplifier time constant τ, s.
    kh : float, optional
        Small-signal slope of ``h`` (default ``αP``, minor loops around ``h = 0``).

    Returns
    -------
    control.TransferFunction
        Input ``w`` (sign flipped), output ``s``.

    Raises
    ------
    TypeError, ValueError
        If ``actuator_tau`` is not positive and finite or ``kh`` not a finite real number.
    """
    p = as_params(params)
    c = as_controller(controller)
    tau = positive("actuator_tau", actuator_tau)
    k = branch_slope(p, h0=0.0, branch=1) if kh is None else real("`kh`", kh)
    a, b, P = p.K / p.M, p.B / p.M, p.P
    s = ct.tf("s")
    try:
        with np.errstate(all="ignore"):
            G = a * (P - k) / (s ** 2 + b * s + a)
            D = a * P * (tau * s + 1) - a * k - (a - (c.c1 - b) * s) * G
            H = ct.minreal((c.c1 + s) * G / D, verbose=False)
        finite = np.all(np.isfinite(np.concatenate([np.ravel(H.num_array[0, 0]),
                                                    np.ravel(H.den_array[0, 0])])))
    except (ArithmeticError, np.linalg.LinAlgError):
        finite = False
    if not finite:
        raise ValueError(f"the switching loop overflows for `actuator_tau`={tau!r}, "
                         f"`kh`={k!r} with this stage: its coefficients are not finite")
    return ct.tf(H.num, H.den, inputs="w", outputs="s", name="switching loop")


@dataclass(frozen=True)
class ChatteringPrediction:
    """First-harmonic prediction of the chattering limit cycle.

    Attributes
    ----------
    amplitude : float
        Amplitude of the first harmonic of ``s`` (``nan`` if no limit cycle is predicted).
    omega : float
        Angular frequency, rad/s (``nan`` if none).
    exists : bool
        Whether ``H(jω) e^{-jωτd} N(A) = -1`` has a solution.
    omega_python_control, amplitude_python_control : float
        The same from ``ct.describing_function_response`` with a Padé approximant of the
        delay (``nan`` if it found no intersection).
    """

    amplitude: float
    omega: float
    exists: bool
    omega_python_control: float
    amplitude_python_control: float

    @property
    def frequency_hz(self) -> float:
        """``ω/2π``."""
        return self.omega / (2 * math.pi)


def chattering_prediction(params: BoucWenParams = PZS001, controller: ETSMC = _PAPER, *,
                          actuator_tau=1e-4, delay=0.0, kh=None, pade_order=4):
    """Describing-function prediction of the SMC chattering (amplitude, frequency).

    The relay ``Ks sign(s)`` (DF ``4Ks/(πA)``, real) closes the loop through
    ``H(s) e^{-s τd}`` (:func:`smc_switching_tf`, ``τd = delay`` on the switching term).
    A limit cycle needs ``arg H(jω) - ω τd = -180°``; its amplitude is then
    ``A = 4 Ks |H(jω)|/π``.

    Parameters
    ----------
    params, controller : optional
    actuator_tau : float, optional
        Amplifier lag τ, s.
    delay : float, optional
        Delay of the switching term, s (>= 0), e.g. half a sampling period.
    kh : float, optional
        See :func:`smc_switching_tf`.
    pade_order : int, optional
        Order of the Padé approximant used for python-control's
        ``ct.describing_function_response`` cross-check.

    Returns
    -------
    ChatteringPrediction
        With ``delay = 0`` the loop has relative degree 2 (an integrator and the lag), its
        phase only tends to -180°, and no finite limit cycle is predicted: the ideal
        continuous SMC with a first-order lag switches ever faster with shrinking
        amplitude. ``exists`` is then False.

    Raises
    ------
    TypeError, ValueError
        For a non-finite or out-of-range ``actuator_tau``, ``delay``, ``kh`` or
        ``pade_order`` (an integer >= 1).

    Examples
    --------
    >>> from piezo_control.analysis.describing import chattering_prediction
    >>> chattering_prediction(delay=0.0).exists
    False
    >>> pr = chattering_prediction(delay=5e-5)
    >>> pr.exists, round(pr.omega, -2)
    (True, 9000.0)
    """
    c = as_controller(controller)
    H = smc_switching_tf(params, c, actuator_tau=actuator_tau, kh=kh)
    delay = real("`delay`", delay, nonneg=True)
    pade_order = integer("pade_order", pade_order, minimum=1, maximum=20)
    if delay > 0.0:  # the Padé approximant (and the crossing frequency ~1/delay) overflow
        try:
            with np.errstate(all="ignore"):
                pade_ok = np.all(np.isfinite(np.concatenate(ct.pade(delay, pade_order))))
        except (ZeroDivisionError, OverflowError):
            pade_ok = False
        if not pade_ok or delay < 1e-150:  # 1/delay² must stay a finite float
            raise ValueError(f"`delay`={delay!r} is too small for this analysis (its Padé "
                             f"approximant of order {pade_order} overflows)")

    try:
        return _predict(H, c, delay, pade_order)
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
        raise ValueError(f"no chattering prediction for `actuator_tau`={actuator_tau!r}, "
                         f"`delay`={delay!r}, `kh`={kh!r}: the analysis fails "
                         f"({type(exc).__name__}: {exc})") from None


def _predict(H, c, delay, pade_order):
    def phase(w):
        return float(np.angle(H(1j * w))) - w * delay  # H's phase stays in (-180°, 0)

    nan = float("nan")
    if delay == 0.0:
        return ChatteringPrediction(nan, nan, False, nan, nan)
    # phase(w) + π changes sign once between a low and a high frequency
    lo, hi = 1.0, 1.0
    while phase(hi) > -math.pi:
        hi *= 2.0
    w0 = brentq(lambda w: phase(w) + math.pi, lo, hi, xtol=1e-10, rtol=1e-14)
    A0 = 4.0 * c.Ks * abs(H(1j * w0)) / math.pi
    # python-control's own analysis, with a Padé approximant of the delay
    # python-control 0.10.2 rejects segment pairs whose cross product is below an absolute
    # 1e-8 (``_find_intersection``); |H| is ~1e-4 here, so the loop is rescaled first:
    # (κH)(N/κ) = HN, and N/κ is the DF of the relay with gain Ks/κ (same amplitudes).
    num, den = ct.pade(delay, pade_order)
    kappa = 1.0 / abs(H(1j * w0))
    Hp = kappa * H * ct.tf(num, den)
    amps = A0 * np.logspace(-1, 1, 41)
    omega = w0 * np.logspace(-1, 1, 401)
    resp = ct.describing_function_response(Hp, RelayNonlinearity(c.Ks / kappa), amps,
                                           omega=omega, refine=False)
    if len(resp.intersections):
        a_pc, w_pc = min(resp.intersections, key=lambda aw: abs(aw[1] - w0))
    else:  # pragma: no cover - the sampled curves always cross when w0 exists
        a_pc = w_pc = nan
    return ChatteringPrediction(float(A0), float(w0), True, float(w_pc), float(a_pc))


@dataclass(frozen=True)
class ChatteringSimulation:
    """Chattering measured in :func:`simulate_chattering`.

    Attributes
    ----------
    t, s : ndarray
        Time and sliding variable (dense output of the solver).
    switch_times : ndarray
        Instants at which the applied relay output changed sign.
    amplitude : float
        Half the peak-to-peak of ``s`` over the measurement window.
    first_harmonic : float
        Amplitude of the first harmonic of ``s`` at the measured frequency.
    omega : float
        Measured angular frequency (from the switching instants), rad/s.
    success : bool
        True when the run reached the horizon and amplitude, first harmonic and frequency
        were all measured (finite); otherwise False and :attr:`message` says why.
    message : str
        What happened.
    """

    t: np.ndarray
    s: np.ndarray
    switch_times: np.ndarray
    amplitude: float
    first_harmonic: float
    omega: float
    success: bool
    message: str = ""


def simulate_chattering(params: BoucWenParams = PZS001, controller: ETSMC = _PAPER, *,
                        actuator_tau=1e-4, delay=0.0, T=0.02, window=0.5, s0=1e-3,
                        rtol=1e-10, atol=1e-13, max_switches=20000):
    """Exact switching simulation of the continuous SMC (8) with an amplifier lag.

    The stage (1)–(2) is driven by ``v' = (u - v)/τ`` (as in :func:`~piezo_control.
    smc_loop`), the reference is ``xd = 0`` and the loop starts at rest with ``x̃2 = s0``
    (a kick off the surface). The relay output ``Ks sign(s)`` is held constant between
    switchings, so the right-hand side is smooth on each segment and ``solve_ivp``
    (DOP853, tight tolerances) integrates it exactly to tolerance; the zero crossings of
    ``s`` are located as events and the relay switches ``delay`` seconds after each.

    Parameters
    ----------
    params, controller : optional
    actuator_tau, delay : float, optional
        As in :func:`chattering_prediction`.
    T : float, optional
        Horizon, s.
    window : float, optional
        Fraction of the horizon, at its end, over which amplitude and frequency are
        measured (``0 < window <= 1``).
    s0 : float, optional
        Initial ``x̃2`` (µm/s).
    rtol, atol : float, optional
        Solver tolerances (> 0).
    max_switches : int, optional
        Stop (``success=False``) after this many switchings; with ``delay = 0`` the
        switching accelerates without bound.

    Returns
    -------
    ChatteringSimulation

    Raises
    ------
    TypeError, ValueError
        For an argument of the wrong type, not finite or out of range (each message names
        the argument).

    Notes
    -----
    The right-hand side is the law (8) with ``xd = 0`` and the held relay sign in place of
    ``sign(s)`` (:func:`~piezo_control.control.smc_law`), the amplifier lag, the mechanics
    (1) (:meth:`~piezo_control.model._mechanics.Mechanics.acceleration` with ``w = P v - h``)
    and the rate form (2) (:func:`~piezo_control.model.hysteresis.bouc_wen_rate`).
    """
    p = as_params(params)
    c = as_controller(controller)
    tau = positive("actuator_tau", actuator_tau)
    T = positive("T", T)
    delay = real("`delay`", delay, nonneg=True)
    window = positive("window", window)
    if window > 1.0:
        raise ValueError(f"`window` must be a fraction of the horizon in (0, 1], got {window!r}")
    s0 = real("`s0`", s0)
    rtol = positive("rtol", rtol)
    if rtol < 1e-13:  # below this scipy silently raises it (and warns)
        raise ValueError(f"`rtol` must be >= 1e-13, got {rtol!r}")
    atol = positive("atol", atol)
    max_switches = integer("max_switches", max_switches, minimum=1)
    k = LawConstants(p, c)
    mech = Mechanics(p)

    def rhs(t, x, relay):
        y, yd, v, h = x
        u, _ = law(y, yd, h, 0.0, 0.0, 0.0, k, switch=lambda _s: relay)  # (8), xd = 0
        vd = (u - v) / tau
        return [yd, mech.acceleration(y, yd, p.P * v - h), vd, bouc_wen_rate(h, vd, p)]

    def crossing(t, x, relay):
        return surface(x[0], x[1], k.c1)

    x = np.array([0.0, s0, 0.0, 0.0])
    t = 0.0
    sgn_s = 1.0 if crossing(t, x, 0.0) >= 0 else -1.0
    relay = sgn_s  # the applied sign: the relay output is Ks * relay
    pending = []  # (time, new relay sign), in time order
    ts, ss, switches = [np.array([0.0])], [np.array([crossing(t, x, relay)])], []
    success, message = True, "horizon reached"
    crossing.terminal = True
    while t < T:
        t_end = min(pending[0][0], T) if pending else T
        # the next zero of s goes from sign(s) to -sign(s): excludes the crossing just left
        crossing.direction = -sgn_s
        sol = solve_ivp(rhs, (t, t_end), x, method="DOP853", args=(relay,), events=crossing,
                        rtol=rtol, atol=atol, max_step=tau / 4.0)
        if not sol.success:
            success, message = False, f"solver failed at t = {t:.6g} s: {sol.message}"
            break
        ts.append(sol.t[1:])
        ss.append(surface(sol.y[0, 1:], sol.y[1, 1:], k.c1))
        x = sol.y[:, -1].copy()
        t = float(sol.t[-1])
        if sol.status == 1:
            sgn_s = -sgn_s
            if delay == 0.0:
                relay = sgn_s
                switches.append(t)
            else:
                pending.append((t + delay, sgn_s))
            if len(switches) + len(pending) > max_switches:
                # ever faster switching (delay = 0): stop
                success = False
                message = f"more than {max_switches} switchings by t = {t:.6g} s"
                break
            continue
        while pending and pending[0][0] <= t:
            _, sgn = pending.pop(0)
            if sgn * relay < 0:
                switches.append(t)
            relay = sgn
    tt = np.concatenate(ts)
    sv = np.concatenate(ss)
    sw = np.asarray(switches)
    t0 = T * (1.0 - window)
    sel = tt >= t0
    amp = 0.5 * float(np.ptp(sv[sel])) if np.any(sel) else float("nan")
    late = sw[sw >= t0]
    if late.size >= 3:
        period = 2.0 * float(np.mean(np.diff(late)))
        omega = 2 * math.pi / period
        # first harmonic by projection over whole periods of the window
        n_per = int((tt[-1] - late[0]) / period)
        if n_per >= 1:
            m = (tt >= late[0]) & (tt <= late[0] + n_per * period)
            tm, sm = tt[m], sv[m]
            cs = np.trapezoid(sm * np.cos(omega * tm), tm)
            sn = np.trapezoid(sm * np.sin(omega * tm), tm)
            fh = 2.0 / (n_per * period) * math.hypot(cs, sn)
        else:
            fh = float("nan")
    else:
        omega = fh = float("nan")
    if success and not all(map(math.isfinite, (amp, fh, omega))):
        success = False
        message = (f"only {late.size} switchings in the measurement window: amplitude and "
                   f"frequency not measured (use a longer T or a larger window)")
    return ChatteringSimulation(tt, sv, sw, amp, float(fh), float(omega), success, message)
