"""Reference trajectories ``x_d(t)`` with analytic derivatives (Assumption 1).

Every reference gives ``x_d``, ``x_d'``, ``x_d''`` (needed by the control law (8)/(14)) and
``x_d'''``, plus global bounds on ``|x_d''|`` and ``|x_d'''|``: the exact event-driven
engine uses them to guarantee that no trigger crossing is missed. Times at which a
derivative jumps are listed in :attr:`Reference.breakpoints`.

Examples
--------
>>> import numpy as np

from ._validate import real
>>> from piezo_control import Sine
>>> ref = Sine(amplitude=2.0, omega=3.0)
>>> ref.evaluate(0.0)
(0.0, 6.0, -0.0, -54.0)
>>> ref.as_inputs(np.array([0.0, 1.0])).shape
(3, 2)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from .._validate import instance, real, real_array

__all__ = ["Reference", "Step", "Sine", "SmoothStep", "Multisine", "FunctionReference"]


def _real(owner, name, value, *, positive=False, nonneg=False):
    return real(f"{owner}: `{name}`", value, positive=positive, nonneg=nonneg)


def _bounds(owner, names, compute):
    """``compute()`` (a tuple of derived bounds), refused naming ``names`` if not finite.

    The derivative bounds of Assumption 1 (and the ends of the motion) must be finite
    floats; ``Sine(1, 1e200)`` or ``SmoothStep(1, 1e-200)`` would overflow them.
    """
    try:
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            values = tuple(float(v) for v in compute())
    except (OverflowError, ZeroDivisionError):
        values = (math.inf,)
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{owner}: the derivative bounds overflow for {names}; use values "
                         "whose derivatives up to the third are finite floats")
    return values


class Reference:
    """Base class of reference trajectories.

    Subclasses implement :meth:`_eval` for a numpy array of times (returning the four
    derivative arrays) and may override :meth:`evaluate` with a fast scalar path.
    """

    #: Times where ``x_d`` or one of its first three derivatives is discontinuous.
    breakpoints: tuple = ()
    #: Global bounds ``(sup |x_d''|, sup |x_d'''|)`` used by the continuous engine.
    derivative_bounds: tuple = (math.inf, math.inf)
    #: Size of the motion, used for settling-time bands (``0.02 |amplitude|``).
    amplitude: float = 1.0

    def _eval(self, t: np.ndarray):  # pragma: no cover - abstract
        raise NotImplementedError

    def evaluate(self, t: float):
        """``(x_d, x_d', x_d'', x_d''')`` at a scalar time ``t`` as floats."""
        vals = self._eval(np.array([float(t)]))
        return tuple(float(v[0]) for v in vals)

    def derivatives(self, t):
        """``(x_d, x_d', x_d'', x_d''')`` at the times ``t`` (array_like) as arrays."""
        t = np.asarray(t, dtype=float)
        vals = self._eval(np.atleast_1d(t))
        return tuple(np.reshape(v, t.shape) for v in vals)

    def __call__(self, t):
        """``x_d(t)``."""
        return self.derivatives(t)[0]

    def as_inputs(self, timepts):
        """Array ``(3, n)`` of ``[x_d, x_d', x_d'']`` for ``ct.input_output_response``.

        The rows match the inputs ``xd, xd_dot, xd_ddot`` of the controller blocks.
        """
        timepts = np.asarray(timepts, dtype=float)
        if timepts.ndim != 1:
            raise ValueError(f"`timepts` must be 1-D, got shape {timepts.shape}")
        xd, v, a, _ = self.derivatives(timepts)
        return np.vstack([xd, v, a])

    def describe(self) -> str:
        """One line describing the reference."""
        return repr(self)


class Step(Reference):
    """Step of ``amplitude`` µm at ``time`` (``x_d = amplitude`` for ``t >= time``).

    Parameters
    ----------
    amplitude : float, optional
        Step height, µm (default 1, the paper's case 1).
    time : float, optional
        Step instant, s (default 0: the reference is ``amplitude`` from the start).
    """

    def __init__(self, amplitude=1.0, *, time=0.0):
        self.amplitude = _real("Step", "amplitude", amplitude)
        self.time = _real("Step", "time", time, nonneg=True)
        self.breakpoints = (self.time,) if self.time > 0 else ()
        self.derivative_bounds = (0.0, 0.0)

    def _eval(self, t):
        xd = np.where(t >= self.time, self.amplitude, 0.0)
        z = np.zeros_like(t)
        return xd, z, z, z

    def evaluate(self, t):
        return (self.amplitude if t >= self.time else 0.0, 0.0, 0.0, 0.0)

    def __repr__(self):
        return f"Step(amplitude={self.amplitude!r}, time={self.time!r})"


class Sine(Reference):
    """Sinusoid ``x_d = offset + amplitude·sin(omega t + phase)``.

    Parameters
    ----------
    amplitude : float, optional
        µm (default 1).
    omega : float, optional
        Angular frequency in rad/s (default 1: ``x_d = sin t``, the paper's case 2 as
        assumed by this toolbox).
    phase : float, optional
        rad.
    offset : float, optional
        µm.
    """

    def __init__(self, amplitude=1.0, omega=1.0, *, phase=0.0, offset=0.0):
        self.amplitude = _real("Sine", "amplitude", amplitude)
        self.omega = _real("Sine", "omega", omega, positive=True)
        self.phase = _real("Sine", "phase", phase)
        self.offset = _real("Sine", "offset", offset)
        a, w = abs(self.amplitude), self.omega
        bounds = _bounds("Sine", f"`amplitude`={self.amplitude!r}, `omega`={w!r}",
                         lambda: (a * w * w, a * w * w * w, self.offset + a, w * w * w))
        self.derivative_bounds = bounds[:2]

    def _eval(self, t):
        a, w = self.amplitude, self.omega
        th = w * t + self.phase
        s, c = np.sin(th), np.cos(th)
        return self.offset + a * s, a * w * c, -a * w * w * s, -a * w ** 3 * c

    def evaluate(self, t):
        a, w = self.amplitude, self.omega
        th = w * t + self.phase
        s, c = math.sin(th), math.cos(th)
        return (self.offset + a * s, a * w * c, -a * w * w * s, -a * w * w * w * c)

    def __repr__(self):
        return (f"Sine(amplitude={self.amplitude!r}, omega={self.omega!r}, "
                f"phase={self.phase!r}, offset={self.offset!r})")


class SmoothStep(Reference):
    """Quintic (minimum-jerk) transition from 0 to ``amplitude`` over ``rise_time``.

    ``x_d = A (10 τ³ - 15 τ⁴ + 6 τ⁵)``, ``τ = (t - time)/rise_time`` clipped to [0, 1]:
    position, velocity and acceleration are continuous (Assumption 1 holds everywhere).
    """

    def __init__(self, amplitude=1.0, rise_time=1.0, *, time=0.0):
        self.amplitude = _real("SmoothStep", "amplitude", amplitude)
        self.rise_time = _real("SmoothStep", "rise_time", rise_time, positive=True)
        self.time = _real("SmoothStep", "time", time, nonneg=True)
        T, A = self.rise_time, abs(self.amplitude)
        self.breakpoints = tuple(b for b in (self.time, self.time + T) if b > 0)
        # sup |acc| at τ = (3 - √3)/6 is 10/√3 A/T²; sup |jerk| = 60 A/T³ at τ = 0, 1
        bounds = _bounds(
            "SmoothStep", f"`amplitude`={self.amplitude!r}, `rise_time`={T!r}, "
            f"`time`={self.time!r}",
            lambda: (10.0 / math.sqrt(3.0) * (A / T) / T, 60.0 * (A / T) / T / T,
                     1.0 / T ** 3, self.time + T))
        self.derivative_bounds = bounds[:2]

    def _eval(self, t):
        A, T = self.amplitude, self.rise_time
        tau = np.clip((t - self.time) / T, 0.0, 1.0)
        inside = ((t - self.time) >= 0) & ((t - self.time) < T)
        x = A * tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)
        v = np.where(inside, A / T * 30 * tau ** 2 * (1 - tau) ** 2, 0.0)
        a = np.where(inside, A / T ** 2 * 60 * tau * (1 - tau) * (1 - 2 * tau), 0.0)
        j = np.where(inside, A / T ** 3 * 60 * (1 - 6 * tau + 6 * tau ** 2), 0.0)
        return x, v, a, j

    def __repr__(self):
        return (f"SmoothStep(amplitude={self.amplitude!r}, rise_time={self.rise_time!r}, "
                f"time={self.time!r})")


class Multisine(Reference):
    """Sum of sinusoids ``Σ a_k sin(ω_k t + φ_k)`` (+ ``offset``).

    Parameters
    ----------
    amplitudes, omegas : sequence of float
        Same length; ``omegas`` in rad/s (> 0).
    phases : sequence of float, optional
        Default zeros.
    offset : float, optional
    """

    def __init__(self, amplitudes: Sequence[float], omegas: Sequence[float], *, phases=None,
                 offset=0.0):
        amps = real_array("Multisine: amplitudes", amplitudes, ndim=None)
        oms = real_array("Multisine: omegas", omegas, ndim=None)
        phs = np.zeros_like(amps) if phases is None else \
            real_array("Multisine: phases", phases, ndim=None)
        if amps.ndim != 1 or amps.size == 0 or amps.shape != oms.shape or amps.shape != phs.shape:
            raise ValueError("Multisine: `amplitudes`, `omegas`, `phases` must be non-empty 1-D "
                             f"sequences of equal length, got shapes {amps.shape}, {oms.shape}, "
                             f"{phs.shape}")
        if np.any(oms <= 0):
            raise ValueError(f"Multisine: `omegas` must be > 0, got {oms.tolist()}")
        self.amplitudes, self.omegas, self.phases = amps, oms, phs
        self.offset = _real("Multisine", "offset", offset)
        a = np.abs(amps)
        bounds = _bounds("Multisine", "`amplitudes`, `omegas`",
                         lambda: (np.sum(a) + abs(self.offset), np.sum(a * oms ** 2),
                                  np.sum(a * oms ** 3), np.max(oms) ** 3))
        self.amplitude = float(np.sum(a))
        self.derivative_bounds = bounds[1:3]

    def _eval(self, t):
        th = np.multiply.outer(t, self.omegas) + self.phases
        s, c = np.sin(th), np.cos(th)
        a, w = self.amplitudes, self.omegas
        return (self.offset + s @ a, c @ (a * w), -(s @ (a * w ** 2)), -(c @ (a * w ** 3)))

    def __repr__(self):
        return (f"Multisine(amplitudes={self.amplitudes.tolist()}, "
                f"omegas={self.omegas.tolist()}, phases={self.phases.tolist()})")


class FunctionReference(Reference):
    """A user-supplied reference from callables.

    Parameters
    ----------
    xd, xd_dot, xd_ddot : callable
        Vectorised functions of time (numpy arrays in, arrays out).
    xd_dddot : callable, optional
        Third derivative; needed only by the continuous engine's bound.
    acc_bound, jerk_bound : float, optional
        Global bounds of ``|x_d''|`` and ``|x_d'''|``. The continuous-trigger engine needs
        both (they guarantee no event is missed) and raises ``ValueError`` without them.
    breakpoints : sequence of float, optional
        Times at which a derivative is discontinuous.
    amplitude : float, optional
        Size of the motion for settling bands (default 1).
    """

    def __init__(self, xd: Callable, xd_dot: Callable, xd_ddot: Callable, *,
                 xd_dddot: Callable | None = None, acc_bound=None, jerk_bound=None,
                 breakpoints=(), amplitude=1.0):
        for name, f in (("xd", xd), ("xd_dot", xd_dot), ("xd_ddot", xd_ddot)):
            if not callable(f):
                raise TypeError(f"FunctionReference: `{name}` must be callable, got {f!r}")
        if xd_dddot is not None and not callable(xd_dddot):
            raise TypeError(f"FunctionReference: `xd_dddot` must be callable, got {xd_dddot!r}")
        self._f = (xd, xd_dot, xd_ddot, xd_dddot)
        acc = math.inf if acc_bound is None else _real("FunctionReference", "acc_bound",
                                                        acc_bound, nonneg=True)
        jerk = math.inf if jerk_bound is None else _real("FunctionReference", "jerk_bound",
                                                          jerk_bound, nonneg=True)
        self.derivative_bounds = (acc, jerk)
        self.breakpoints = tuple(sorted(_real("FunctionReference", "breakpoints", b, nonneg=True)
                                        for b in breakpoints))
        self.amplitude = _real("FunctionReference", "amplitude", amplitude)

    def _eval(self, t):
        out = []
        for f in self._f:
            if f is None:
                out.append(np.full_like(t, np.nan))
            else:
                out.append(np.broadcast_to(np.asarray(f(t), dtype=float), t.shape).copy())
        return tuple(out)

    def __repr__(self):
        return f"FunctionReference({self._f[0]!r})"


def as_reference(value, name: str = "reference"):
    """``value`` if it is a :class:`Reference`, else ``TypeError``."""
    return instance(value, Reference, name, "a piezo_control Reference")
