"""Sensing on a real stage: noisy, quantised position, and an estimate of the velocity.

The law (8)/(14) and the trigger (21) need ``ẏ`` (and ``h``), but a stage measures its
position only, through a noisy, quantised sensor. A :class:`Sensor` describes that
measurement chain; at every sample ``t_k`` the law and the trigger see

* the measured position ``y_meas = quantise(y + n_k, quantum)``, with seeded Gaussian
  noise ``n_k ~ N(0, noise_std²)`` (noise first, then the converter's quantisation), and
* a velocity ``ydot_meas``: the true ``ẏ`` (``velocity="exact"``, an ideal reference) or
  an estimate from ``y_meas`` (and, for the observer, the applied voltage).

The hysteresis state ``h`` is never measured: the controllers run their own model of it.
:class:`Measurement` is that per-sample path as a pure function of floats; the estimators
themselves are in :mod:`piezo_control.sensing.estimators`. The python-control blocks
:func:`noise_signal`, :func:`quantiser_block`, :func:`differentiator_block` and
:func:`sensor_block` run the same pure steps, bit for bit.

Notes
-----
**Which velocity estimate to use.** The trigger (21) fires when the event error reaches
``σ μ / (L ‖c‖)`` (about 9e-4 for the paper's settings), so a velocity estimate whose noise
exceeds that fires it at nearly every sample. Measured on the PZS001 at ``dt = 1e-4`` s
with ``noise_std = 1e-3`` µm (velocity up to 100 µm/s), the rms velocity errors are about
14 µm/s (difference), 4.6 µm/s (Levant, default ``L``) and 0.026 µm/s (Kalman observer).

``"exact"``
    The true ``ẏ``: a reference for what ideal sensing would achieve, not a real sensor.
``"difference"``
    Backward difference ``(y_k - y_{k-1})/dt``. Model-free, exact for a ramp, half a
    sample late; its noise is ``√2 noise_std / dt`` and a quantum ``q`` gives steps of
    ``q/dt``, so it suits clean sensors and slow sampling only.
``"levant"``
    Levant's robust exact differentiator (the sliding-mode standard). Model-free; exact in
    finite time while ``|ÿ| <= L`` (``levant_L``, default
    :func:`~piezo_control.sensing.estimators.default_levant_L`); error ``O(L dt)`` without noise,
    ``O(√(ε L))`` with noise of magnitude ``ε``. Use it when the model is poor and a bound
    on the acceleration is known.
``"observer"``
    A discrete observer that runs the model (exact ZOH mechanics and the Bouc-Wen jump
    map) with the applied voltage and corrects it with ``y_meas``: a steady-state Kalman
    filter (``observer="kalman"``, from ``noise_std``, ``quantum`` and
    ``process_noise``) or a Luenberger observer (``observer="luenberger"`` with
    ``observer_poles``). By far the least noisy when the model is good; a model error
    biases it (a 1 % error in ``P`` gave a velocity error of about 2 % of the peak
    velocity in a 7 Hz sweep).
    The usual remedy for a trigger that fires on noise.
``"observer"`` with ``observer="disturbance"``
    The Kalman observer with a third state, a force-term error ``d`` that walks at random
    (:class:`~piezo_control.sensing.estimators.DisturbanceObserver`, gain
    :func:`~piezo_control.sensing.estimators.disturbance_kalman_gain` from ``noise_std``,
    ``quantum``, ``process_noise`` and ``disturbance_noise``). A constant model error
    (a wrong ``P`` under a held voltage, a constant load) biases the plain observer's
    velocity, and the ETSMC, which drives ``s = c1 x̃1 + ẏ̂`` to zero, then settles with an
    offset; this observer absorbs it in ``d̂`` and its velocity is unbiased. Measured on
    the PZS001 at ``dt = 1e-4`` s, stage ``P`` 10 % above the model's, 60 V held: the
    plain Kalman observer's velocity bias is -3.9 µm/s; with the default
    ``disturbance_noise`` (:data:`DEFAULT_DISTURBANCE_NOISE`) ``d̂`` is within 10 % of the
    force-term error (0.10 µm) after 7 ms and, with ``noise_std = 1e-3`` µm, the velocity
    error is 0.11 µm/s rms without bias (0.04 µm/s for ``disturbance_noise = 1e-4``,
    absorbed in 27 ms; 0.38 µm/s for ``1e-2``). In the ETSMC step response of
    ``tests/test_disturbance_observer.py`` (P ±10 %) the late error
    ``max |x̃1|`` over ``[0.3, 1]`` s is 0.013 µm, as with the exact velocity, against
    0.047–0.051 µm with the plain Kalman observer (0.023–0.027 µm with
    ``process_noise = 0.1``). The choice when the model's gain is uncertain.

**Reproducible noise.** :meth:`Sensor.noise` draws from
``numpy.random.Generator(PCG64(seed))``: the same seed gives the same samples on every
machine and run. For Monte Carlo studies, :func:`run_seed` derives the seed of run
``index`` from a study seed as ``SeedSequence(study_seed, spawn_key=(index,))`` — the
``index``-th child of ``SeedSequence(study_seed).spawn(...)`` — a pure function of the two
integers, so the noise of a run does not depend on how runs are split over workers.

References
----------
A. Levant, "Robust exact differentiation via sliding mode technique", *Automatica* 34(3),
pp. 379–384, 1998. A. Levant, "Higher-order sliding modes, differentiation and
output-feedback control", *Int. J. Control* 76(9/10), pp. 924–941, 2003.
"""

from __future__ import annotations

import functools
import math
import numbers
from dataclasses import dataclass, replace

import numpy as np

from .._validate import (
    block_name,
    check_memory,
    choice,
    instance,
    integer,
    positive,
    real,
    real_array,
)
from ..model.params import MODEL_KEYS, PZS001, BoucWenParams, as_params, model_block_params
from .estimators import (
    BackwardDifference,
    DisturbanceObserver,
    LevantDifferentiator,
    ModelObserver,
    default_levant_L,
    disturbance_kalman_gain,
    kalman_gain,
    luenberger_gain,
)

__all__ = [
    "Sensor",
    "Measurement",
    "quantise",
    "quantise_scalar",
    "run_seed",
    "noise_signal",
    "quantiser_block",
    "differentiator_block",
    "sensor_block",
    "VELOCITY_METHODS",
    "OBSERVER_KINDS",
    "DEFAULT_DISTURBANCE_NOISE",
    "DEFAULT_PROCESS_NOISE",
]

#: The velocity methods of :class:`Sensor`.
VELOCITY_METHODS = ("exact", "difference", "levant", "observer")
#: The observer designs of :class:`Sensor`.
OBSERVER_KINDS = ("kalman", "luenberger", "disturbance")
#: Default force-term disturbance of the Kalman design, µm per sample (about 1 % of the
#: PZS001's force term ``P u`` at 50 V: a model error of the order of a percent).
DEFAULT_PROCESS_NOISE = 0.01
#: Default random-walk increment of the disturbance observer's force-term error ``d``, µm
#: per sample (``observer="disturbance"``): at ``dt = 1e-4`` s it absorbs a 10 % error in
#: the PZS001's ``P`` within about 7 ms, with a velocity noise of about 0.1 µm/s for 1 nm
#: of position noise (module notes).
DEFAULT_DISTURBANCE_NOISE = 1e-3

_TWO52 = 2.0 ** 52


# ----------------------------------------------------------------------------
# Quantisation
# ----------------------------------------------------------------------------
def quantise_scalar(y: float, quantum: float) -> float:
    """:func:`quantise` for floats, unvalidated (the per-sample path).

    Values already on the grid to machine precision (``|y| >= quantum 2⁵²``), ``inf`` and
    ``NaN`` pass unchanged, so a failure stays visible.
    """
    if abs(y) < quantum * _TWO52:
        return quantum * math.floor(y / quantum + 0.5)
    return y


def quantise(y, quantum):
    """Round ``y`` to the nearest multiple of ``quantum`` (ties upwards).

    Parameters
    ----------
    y : float or array_like
        Values, µm (finite).
    quantum : float
        Resolution of the converter, µm (``>= 0``; 0 leaves ``y`` unchanged).

    Returns
    -------
    float or ndarray
        ``quantum · floor(y/quantum + 1/2)``; a float for a scalar ``y``. The error is at
        most ``quantum/2``, and quantising twice changes nothing.

    Raises
    ------
    TypeError
        If ``y`` or ``quantum`` is not real.
    ValueError
        If ``quantum < 0`` or a value is not finite.

    Examples
    --------
    >>> from piezo_control.sensing.sensor import quantise
    >>> quantise(0.26, 0.1), quantise(-0.25, 0.1), quantise(0.26, 0.0)
    (0.30000000000000004, -0.2, 0.26)
    """
    quantum = real("`quantum`", quantum, nonneg=True)
    if isinstance(y, numbers.Real) and not isinstance(y, (bool, np.bool_)):
        return quantise_scalar(real("`y`", y), quantum)
    arr = real_array("y", y, ndim=None)
    if quantum == 0.0:
        return arr
    with np.errstate(over="ignore", invalid="ignore"):
        return np.where(np.abs(arr) < quantum * _TWO52,
                        quantum * np.floor(arr / quantum + 0.5), arr)


# ----------------------------------------------------------------------------
# Seeds
# ----------------------------------------------------------------------------
def _seed(name, value):
    if value is None:
        return None
    return integer(name, value, minimum=0)


def run_seed(study_seed, index) -> int:
    """The noise seed of run ``index`` of a study: a pure function of the two integers.

    Parameters
    ----------
    study_seed : int
        Seed of the whole study (``>= 0``).
    index : int
        Index of the run (``>= 0``).

    Returns
    -------
    int
        The first 64-bit word of ``numpy.random.SeedSequence(study_seed,
        spawn_key=(index,))``, which is the ``index``-th child of
        ``SeedSequence(study_seed).spawn(n)`` for any ``n > index``. Independent of the
        order in which runs are evaluated and of the number of workers.

    Examples
    --------
    >>> from piezo_control.sensing.sensor import run_seed, Sensor
    >>> run_seed(7, 3) == run_seed(7, 3) != run_seed(7, 4)
    True
    >>> noise = Sensor(noise_std=1e-3).noise(5, seed=run_seed(7, 3))
    """
    ss = np.random.SeedSequence(integer("study_seed", study_seed, minimum=0),
                                spawn_key=(integer("index", index, minimum=0),))
    return int(ss.generate_state(1, np.uint64)[0])


# ----------------------------------------------------------------------------
# The sensor
# ----------------------------------------------------------------------------
def _poles(value):
    """``observer_poles`` as a tuple of two stable poles (a complex pair conjugate)."""
    if value is None:
        return None
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise TypeError(f"Sensor.observer_poles must be a pair of numbers, got {value!r}")
    if len(value) != 2:
        raise ValueError(f"Sensor.observer_poles must hold 2 poles (one per state), got "
                         f"{len(value)}")
    out = []
    for p in value:
        if isinstance(p, (bool, np.bool_)) or not isinstance(p, numbers.Number):
            raise TypeError(f"Sensor.observer_poles must hold numbers, got {p!r}")
        p = complex(p)
        if not (math.isfinite(p.real) and math.isfinite(p.imag)):
            raise ValueError(f"Sensor.observer_poles must be finite, got {p!r}")
        if not abs(p) < 1.0:
            raise ValueError(f"Sensor.observer_poles are discrete-time poles and must lie "
                             f"inside the unit circle (|z| < 1), got {p!r}")
        out.append(p.real if p.imag == 0.0 else p)
    if isinstance(out[0], complex) or isinstance(out[1], complex):
        if complex(out[0]).conjugate() != complex(out[1]):
            raise ValueError(f"Sensor.observer_poles: complex poles must form a conjugate "
                             f"pair, got {value!r}")
    return tuple(out)


@dataclass(frozen=True)
class Sensor:
    """The measurement chain of a stage: position noise, quantisation, velocity estimate.

    Parameters
    ----------
    noise_std : float, optional
        Standard deviation of the white Gaussian position noise, µm (``>= 0``).
    quantum : float, optional
        Resolution of the position converter, µm (``>= 0``; 0 for none).
    velocity : {"exact", "difference", "levant", "observer"}, optional
        How the controller gets ``ẏ`` (module notes).
    seed : int or None, optional
        Seed of the noise (``>= 0``); ``None`` draws fresh entropy (not reproducible).
    levant_L : float, optional
        Lipschitz constant of ``ẏ`` (bound on ``|ÿ|``, µm/s², > 0) for ``"levant"``;
        default :func:`~piezo_control.sensing.estimators.default_levant_L` of the model.
    observer : {"kalman", "luenberger", "disturbance"}, optional
        Design of the ``"observer"``: the Kalman or Luenberger gain of
        :class:`~piezo_control.sensing.estimators.ModelObserver`, or the Kalman gain of
        :class:`~piezo_control.sensing.estimators.DisturbanceObserver`, which also estimates a
        constant force-term model error (module notes).
    observer_poles : pair of complex, optional
        Discrete poles of the Luenberger observer's error dynamics (``|z| < 1``); required
        with ``observer="luenberger"`` and refused otherwise.
    process_noise : float, optional
        Standard deviation (µm per sample, > 0) of the force-term disturbance the Kalman
        design assumes (model error); default :data:`DEFAULT_PROCESS_NOISE`. Used by the
        ``"kalman"`` and ``"disturbance"`` designs.
    disturbance_noise : float, optional
        Standard deviation (µm per sample, > 0) of the random-walk increment of the
        force-term error ``d`` the ``"disturbance"`` design assumes
        (:func:`~piezo_control.sensing.estimators.disturbance_kalman_gain`); default
        :data:`DEFAULT_DISTURBANCE_NOISE`; refused with the other designs. Larger absorbs
        a model error faster, with a noisier velocity.

    Notes
    -----
    The Kalman design's measurement variance is ``noise_std² + quantum²/12`` (uniform
    quantisation error), floored at (1 pm)² so that an ideal sensor still gives a regular
    Riccati equation. Fields are validated on construction; a wrong type raises
    ``TypeError``, a wrong value ``ValueError``, both naming the field.

    Examples
    --------
    >>> from piezo_control.sensing.sensor import Sensor
    >>> s = Sensor(noise_std=1e-3, quantum=1e-3, velocity="observer", seed=1)
    >>> est = s.estimator(dt=1e-4)
    >>> state = est.initial_state(0.0)
    >>> ydot_hat, state = est.step(state, 0.0, 0.0)
    >>> ydot_hat
    0.0
    >>> Sensor(velocity="spline")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
        ...
    ValueError: `Sensor.velocity` must be one of 'exact', 'difference', 'levant', ...
    """

    noise_std: float = 0.0
    quantum: float = 0.0
    velocity: str = "exact"
    seed: int | None = None
    levant_L: float | None = None
    observer: str = "kalman"
    observer_poles: tuple | None = None
    process_noise: float | None = None
    disturbance_noise: float | None = None

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        put("noise_std", real("Sensor.noise_std", self.noise_std, nonneg=True))
        put("quantum", real("Sensor.quantum", self.quantum, nonneg=True))
        choice("Sensor.velocity", self.velocity, VELOCITY_METHODS)
        put("seed", _seed("Sensor.seed", self.seed))
        if self.levant_L is not None:
            put("levant_L", real("Sensor.levant_L", self.levant_L, positive=True))
        choice("Sensor.observer", self.observer, OBSERVER_KINDS)
        put("observer_poles", _poles(self.observer_poles))
        if self.process_noise is not None:
            put("process_noise", real("Sensor.process_noise", self.process_noise,
                                      positive=True))
        if self.observer == "luenberger" and self.observer_poles is None:
            raise ValueError("Sensor.observer='luenberger' needs observer_poles")
        if self.observer != "luenberger" and self.observer_poles is not None:
            raise ValueError(f"Sensor.observer_poles={self.observer_poles!r} are only used "
                             f"with observer='luenberger' (the Kalman gain follows from "
                             f"noise_std and process_noise)")
        if self.disturbance_noise is not None:
            put("disturbance_noise", real("Sensor.disturbance_noise", self.disturbance_noise,
                                          positive=True))
            if self.observer != "disturbance":
                raise ValueError(f"Sensor.disturbance_noise={self.disturbance_noise!r} is only "
                                 f"used with observer='disturbance', got "
                                 f"observer={self.observer!r}")

    # -- derived settings ----------------------------------------------------
    @property
    def is_ideal(self) -> bool:
        """True for exact sensing (no noise, no quantisation, the true velocity): such a
        sensor changes nothing and works with the continuous trigger too."""
        return self.noise_std == 0 and self.quantum == 0 and self.velocity == "exact"

    @property
    def measurement_std(self) -> float:
        """``√(noise_std² + quantum²/12)``: the position error the Kalman design assumes
        (``math.hypot``: finite for every finite setting)."""
        return math.hypot(self.noise_std, self.quantum / math.sqrt(12.0))

    @property
    def process_noise_std(self) -> float:
        """``process_noise``, or :data:`DEFAULT_PROCESS_NOISE` when not set."""
        return DEFAULT_PROCESS_NOISE if self.process_noise is None else self.process_noise

    @property
    def disturbance_noise_std(self) -> float:
        """``disturbance_noise``, or :data:`DEFAULT_DISTURBANCE_NOISE` when not set."""
        return (DEFAULT_DISTURBANCE_NOISE if self.disturbance_noise is None
                else self.disturbance_noise)

    def levant_constant(self, model: BoucWenParams = PZS001) -> float:
        """``levant_L``, or the default
        :func:`~piezo_control.sensing.estimators.default_levant_L`."""
        return default_levant_L(model) if self.levant_L is None else self.levant_L

    def replace(self, **changes) -> Sensor:
        """Return a copy with some fields changed (validated again)."""
        return replace(self, **changes)

    # -- noise -----------------------------------------------------------------
    def noise(self, n, *, seed=None) -> np.ndarray:
        """``n`` samples of the position noise, µm: ``noise_std × N(0, 1)``.

        Parameters
        ----------
        n : int
            Number of samples (``>= 0``).
        seed : int, optional
            Overrides :attr:`seed` (e.g. :func:`run_seed` for one run of a study).

        Returns
        -------
        ndarray, shape (n,)
            ``Generator(PCG64(seed)).standard_normal(n) * noise_std``: identical for the
            same seed on every run (zeros when ``noise_std = 0``).
        """
        n = integer("n", n, minimum=0)
        check_memory(8.0 * n, f"{n:,} noise samples")
        seed = self.seed if seed is None else _seed("seed", seed)
        if self.noise_std == 0.0:
            return np.zeros(n)
        rng = np.random.Generator(np.random.PCG64(seed))
        return rng.standard_normal(n) * self.noise_std

    # -- estimators --------------------------------------------------------------
    def estimator(self, model: BoucWenParams = PZS001, dt=None):
        """The velocity estimator of this sensor for ``model`` sampled at ``dt``.

        Parameters
        ----------
        model : BoucWenParams, optional
            The model the observer runs (and the default ``levant_L`` is computed from).
        dt : float
            Sampling period, s.

        Returns
        -------
        BackwardDifference, LevantDifferentiator, ModelObserver, DisturbanceObserver or None
            An object with ``name``, ``state_names``, ``initial_state(y0, ydot0=0, h0=0,
            u0=0)`` and the pure ``step(state, y_meas, u_applied) -> (ydot_hat,
            new_state)`` (:mod:`piezo_control.sensing.estimators`); ``None`` for
            ``velocity="exact"`` (the true ``ẏ`` is passed).
        """
        model = as_params(model, "model")
        if dt is None:
            raise TypeError("Sensor.estimator() needs the sampling period `dt`")
        dt = positive("dt", dt)
        if self.velocity == "exact":
            return None
        if self.velocity == "difference":
            return BackwardDifference(dt)
        if self.velocity == "levant":
            return LevantDifferentiator(dt, self.levant_constant(model))
        if self.observer == "kalman":
            gain = kalman_gain(model, dt, self.measurement_std, self.process_noise_std)[0]
            return ModelObserver(model, dt, gain, name="Kalman observer")
        if self.observer == "disturbance":
            gain = disturbance_kalman_gain(model, dt, self.measurement_std,
                                           self.process_noise_std,
                                           self.disturbance_noise_std)[0]
            return DisturbanceObserver(model, dt, gain, name="disturbance observer")
        gain = luenberger_gain(model, dt, self.observer_poles)
        return ModelObserver(model, dt, gain, name="Luenberger observer")

    def measurement(self, model: BoucWenParams = PZS001, dt=None) -> Measurement:
        """The whole per-sample measurement chain (:class:`Measurement`)."""
        return Measurement(self, self.estimator(model, dt))


class Measurement:
    """The per-sample path of a :class:`Sensor`: noise, quantiser, velocity estimate.

    ``state = m.initial_state(y0, ydot0=0, h0=0, u0=0)`` then, at every sample,
    ``y_meas, ydot_meas, state = m.step(state, y, ydot, noise, u_applied)`` with the true
    ``y, ẏ`` of the stage, the noise sample (from :meth:`Sensor.noise`) and the voltage
    held over the previous interval. ``y_meas = quantise(y + noise)``; ``ydot_meas`` is
    ``ydot`` for ``velocity="exact"``, else the estimator's ``step`` on ``y_meas``. Pure
    floats; the loop engine and :func:`sensor_block` run this ``step``.
    """

    def __init__(self, sensor: Sensor, estimator):
        self.sensor = sensor
        self.estimator = estimator
        self.state_names = () if estimator is None else tuple(estimator.state_names)
        self.name = "exact velocity" if estimator is None else estimator.name
        q = sensor.quantum
        quant = quantise_scalar
        if estimator is None:
            def step(state, y, ydot, noise, u):
                return quant(y + noise, q), ydot, state
        else:
            est_step = estimator.step

            def step(state, y, ydot, noise, u):
                ym = quant(y + noise, q)
                v, new = est_step(state, ym, u)
                return ym, v, new

        self.step = step

    def initial_state(self, y0, ydot0=0.0, h0=0.0, u0=0.0) -> tuple:
        """The estimator's initial state (``()`` for the exact velocity)."""
        if self.estimator is None:
            return ()
        return self.estimator.initial_state(y0, ydot0, h0, u0)

    def __repr__(self):
        return f"Measurement({self.sensor!r}, {self.estimator!r})"


# ----------------------------------------------------------------------------
# python-control blocks
# ----------------------------------------------------------------------------
def noise_signal(sensor: Sensor, timepts) -> np.ndarray:
    """The sensor's seeded noise on ``timepts``, as an input of ``ct.input_output_response``.

    Parameters
    ----------
    sensor : Sensor
    timepts : array_like
        Sample instants (1-D, finite); only their number is used.

    Returns
    -------
    ndarray, shape (len(timepts),)
        ``sensor.noise(len(timepts))``: sample ``k`` is the noise at ``timepts[k]``.
    """
    sensor = as_sensor(sensor, optional=False)
    return sensor.noise(real_array("timepts", timepts).size)


def _estimator_params(sensor, model, *, with_quantum):
    """Block ``params`` of a sensor's estimator (and quantiser) that a call may override."""
    prm = {"quantum": sensor.quantum} if with_quantum else {}
    if sensor.velocity == "levant":
        prm["levant_L"] = sensor.levant_constant(model)
    elif sensor.velocity == "observer":
        prm.update(model_block_params(model))
        if sensor.observer in ("kalman", "disturbance"):
            prm.update(noise_std=sensor.noise_std, process_noise=sensor.process_noise_std)
        if sensor.observer == "disturbance":
            prm["disturbance_noise"] = sensor.disturbance_noise_std
    return prm


def _measurement_resolver(sensor, model, dt, defaults):
    """``values -> Measurement`` for the block params (validated once per values, cached)."""
    keys = tuple(defaults)
    default_values = tuple(float(v) for v in defaults.values())
    base = sensor.measurement(model, dt)

    @functools.lru_cache(maxsize=64)
    def resolved(values):
        if values == default_values:
            return base
        given = dict(zip(keys, values, strict=True))
        m = model
        if MODEL_KEYS[0] in given:
            m = BoucWenParams(*(given.pop(k) for k in MODEL_KEYS))
        return sensor.replace(**given).measurement(m, dt)

    def from_params(prm):
        return resolved(tuple(float(prm[k]) for k in keys))

    return from_params


def quantiser_block(quantum, dt, *, name="quantiser"):
    """The position converter as a static discrete block: ``y_meas = quantise(y, quantum)``.

    Parameters
    ----------
    quantum : float
        Resolution, µm (``>= 0``).
    dt : float
        Sampling period, s.
    name : str, optional

    Returns
    -------
    control.NonlinearIOSystem
        Discrete, no states; input ``y``, output ``y_meas``; ``params={"quantum": ...}``
        (overridable per simulation).
    """
    quantum = real("`quantum`", quantum, nonneg=True)
    dt = positive("dt", dt)
    block_name(name)
    checked = functools.lru_cache(maxsize=64)(lambda q: real("`quantum`", q, nonneg=True))

    def outfcn(t, x, u, prm):
        return np.array([quantise_scalar(float(u[0]), checked(float(prm["quantum"])))])

    import control as ct

    return ct.nlsys(None, outfcn, inputs=["y"], outputs=["y_meas"],
                    params={"quantum": quantum}, name=name, dt=dt)


def _estimator_block(sensor, dt, model, name, *, with_quantum, inputs, outputs, call):
    """A discrete block running a :class:`Measurement` and holding ``u`` for one sample.

    ``call(measurement, state, u_vector, u_prev) -> (outputs, new_state)``; the block's
    last state is the voltage input of the previous sample (``u_applied``), so the outputs
    never depend on the current ``u`` (no algebraic loop with the controller).
    """
    sensor = as_sensor(sensor, optional=False)
    model = as_params(model, "model")
    dt = positive("dt", dt)
    block_name(name)
    defaults = _estimator_params(sensor, model, with_quantum=with_quantum)
    resolve = _measurement_resolver(sensor, model, dt, defaults)
    est_states = sensor.measurement(model, dt).state_names
    n_est = len(est_states)
    iu = inputs.index("u")

    def _call(x, u, prm):
        xs = tuple(float(v) for v in x)
        return call(resolve(prm), xs[:n_est], u, xs[n_est])

    def outfcn(t, x, u, prm):
        return np.array(_call(x, u, prm)[0])

    def updfcn(t, x, u, prm):
        return np.array([*_call(x, u, prm)[1], float(u[iu])])

    import control as ct

    states = [*est_states, "u_last"]
    return ct.nlsys(updfcn, outfcn, inputs=list(inputs), outputs=list(outputs),
                    states=states, params=defaults, name=name, dt=dt)


def differentiator_block(sensor: Sensor, dt, *, model: BoucWenParams = PZS001,
                         name="differentiator"):
    """The sensor's velocity estimator as a discrete python-control block.

    Parameters
    ----------
    sensor : Sensor
        Its ``velocity`` must not be ``"exact"``.
    dt : float
        Sampling period, s.
    model : BoucWenParams, optional
        The model (observer; default ``levant_L``).
    name : str, optional

    Returns
    -------
    control.NonlinearIOSystem
        Discrete (``dt``). Inputs ``y_meas`` (measured position) and ``u`` (the voltage
        commanded at this sample); output ``ydot_hat``. States: the estimator's, then
        ``u_last``, the voltage of the previous sample, which is what the estimator's
        ``step`` receives as ``u_applied`` (initial state: the estimator's
        ``initial_state(...)`` followed by ``u(0⁻)``). ``params``: ``levant_L`` (Levant);
        ``model_M, …, model_gamma`` and, for the Kalman designs, ``noise_std``,
        ``process_noise`` (observer) and ``disturbance_noise`` (``"disturbance"``).

    Raises
    ------
    ValueError
        For ``velocity="exact"`` (there is nothing to estimate).
    """
    if as_sensor(sensor, optional=False).velocity == "exact":
        raise ValueError("differentiator_block needs a sensor whose velocity is estimated, "
                         "got velocity='exact'")

    def call(meas, xs, u, u_prev):
        v, new = meas.estimator.step(xs, float(u[0]), u_prev)
        return (v,), new

    return _estimator_block(sensor, dt, model, name, with_quantum=False,
                            inputs=("y_meas", "u"), outputs=("ydot_hat",), call=call)


def sensor_block(sensor: Sensor, dt, *, model: BoucWenParams = PZS001, name="sensor"):
    """The whole measurement chain as a discrete block: noise, quantiser, velocity.

    Parameters
    ----------
    sensor : Sensor
    dt : float
        Sampling period, s.
    model : BoucWenParams, optional
        The model of the observer (and the default ``levant_L``).
    name : str, optional

    Returns
    -------
    control.NonlinearIOSystem
        Discrete (``dt``). Inputs ``y, ydot`` (the stage's true outputs), ``noise`` (the
        noise sample, µm: give :func:`noise_signal`) and ``u`` (the voltage commanded at
        this sample); outputs ``y_meas = quantise(y + noise)`` and ``ydot_meas``. States:
        the estimator's (none for ``"exact"``) and ``u_last`` (see
        :func:`differentiator_block`). ``params``: ``quantum`` and the estimator's. In a
        ``params`` override ``noise_std`` changes the Kalman gain only: the noise itself
        is the ``noise`` input.

    Examples
    --------
    >>> import control as ct, numpy as np
    >>> from piezo_control.sensing.sensor import Sensor, sensor_block, noise_signal
    >>> s = Sensor(noise_std=1e-3, velocity="difference", seed=0)
    >>> t = np.arange(5) * 1e-4
    >>> blk = sensor_block(s, 1e-4)
    >>> resp = ct.input_output_response(blk, t, [t, 1 + 0 * t, noise_signal(s, t), 0 * t])
    >>> resp.outputs.shape
    (2, 5)
    """

    def call(meas, xs, u, u_prev):
        ym, v, new = meas.step(xs, float(u[0]), float(u[1]), float(u[2]), u_prev)
        return (ym, v), new

    return _estimator_block(sensor, dt, model, name, with_quantum=True,
                            inputs=("y", "ydot", "noise", "u"),
                            outputs=("y_meas", "ydot_meas"), call=call)


def as_sensor(value, name: str = "sensor", *, optional=True):
    """``value`` if it is a :class:`Sensor` (or None when ``optional``), else
    ``TypeError``."""
    return None if value is None and optional else instance(value, Sensor, name, "a Sensor")
