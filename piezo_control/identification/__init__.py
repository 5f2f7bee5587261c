"""Parameter identification of the Bouc-Wen model: objective (3), aDE-Jaya, scipy optimisers.

The identified model is the plant (1)–(2) driven by a *sampled* voltage held between samples
(zero-order hold), started in static equilibrium with the first sample::

    y(t0) = P u(t0) - h0 + offset,   y'(t0) = 0,   h(t0) = h0.

Its output at the sample instants is computed exactly, without an ODE solver, and for a
whole population of candidate parameter sets in one array pass:

1. the hysteresis sequence depends on ``u`` only. On each monotone run of the samples,
   ``h_k = J(h_start, u_start, u_k)`` with the exact jump map ``J`` of
   :mod:`piezo_control.model.hysteresis` (it is a flow in ``u``), evaluated as one
   ``(population x run length)`` array;
2. the mechanics are a linear second-order system driven by ``w_k = P u_k - h_k``, held over
   ``[t_k, t_{k+1})``. Its exact zero-order-hold discretisation (from
   :class:`piezo_control.model._mechanics.Mechanics`) is a second-order IIR filter from ``w`` to
   ``y``, applied per candidate with :func:`scipy.signal.lfilter`.

The objective is the mean squared error (3) of the paper,
``f = (1/N) sum_i (yr_i - yBW_i)^2``, minimised by :func:`identify`.

Identifiability
---------------
From ``u -> y`` only ``K/M`` and ``B/M`` of the mechanics are identifiable: multiplying
``M, B, K`` by one factor leaves ``y`` unchanged (divide (1) by ``K``). :func:`identify`
therefore holds ``K`` fixed by default (at ``initial.K`` or the PZS001 value) and fits the
other six parameters, plus the sensor ``offset`` and the initial hysteresis state ``h0``.

The package's modules:

:mod:`~piezo_control.identification.model`
    the exact batch model, :func:`simulate_output` and objective (3) :func:`mse_objective`;
:mod:`~piezo_control.identification.space`
    the parameter table, :func:`default_bounds` and the unit-box search space;
:mod:`~piezo_control.identification.optimisers`
    aDE-Jaya, scipy's differential evolution, least squares (the polish);
:mod:`~piezo_control.identification.result`
    :class:`IdentificationResult`: report, uncertainty, status, JSON;
:mod:`~piezo_control.identification.synthetic`
    :func:`excitation`, :func:`synthetic_data`, :class:`SyntheticData`;
:mod:`~piezo_control.identification.preprocess`
    the automatic choices of :func:`identify` (crop, decimation, validation window) and the
    start point read off the loop geometry;
:mod:`~piezo_control.identification.diagnostics`
    the named warnings of a fit and what makes it degenerate;
:mod:`~piezo_control.identification.fit`
    :func:`identify`;
:mod:`~piezo_control.identification.pi_fit`
    :func:`identify_pi`: a Prandtl–Ishlinskii model with creep, by one bounded linear
    least-squares solve, and :class:`PIFitResult`.
"""

from .. import _lazy

#: The submodule that defines each public name (imported when the name is first used, so
#: that ``piezo_control.identification.model`` and the command line's ``--help`` stay light).
_SUBMODULES = {
    "fit": ("METHODS", "NotAtRestWarning", "identify", "rest_check"),
    "model": ("DT_RTOL", "MODEL_NAMES", "PARAM_NAMES", "mse_objective", "simulate_output"),
    "result": ("IdentificationResult",),
    "pi_fit": ("identify_pi", "PIFitResult"),
    "space": ("default_bounds",),
    "synthetic": ("EXCITATIONS", "SyntheticData", "excitation", "synthetic_data"),
}
_LAZY = {name: module for module, names in _SUBMODULES.items() for name in names}

__all__ = [
    "identify",
    "identify_pi",
    "PIFitResult",
    "IdentificationResult",
    "NotAtRestWarning",
    "rest_check",
    "simulate_output",
    "mse_objective",
    "default_bounds",
    "synthetic_data",
    "excitation",
    "SyntheticData",
    "MODEL_NAMES",
    "PARAM_NAMES",
    "EXCITATIONS",
    "DT_RTOL",
    "METHODS",
]


__getattr__, __dir__ = _lazy.attach(__name__, _LAZY, __all__)
