"""The identification entry point :func:`identify`, composed of small steps.

1. check the options and the record (:func:`_options`, :func:`checked_record`);
2. build the parameter table (:func:`~piezo_control.identification.space.build_table`);
3. global search with the offset profiled (:func:`_global_phase`), or the start point of
   ``least_squares``;
4. local least-squares phase: the polish, or the whole fit (:func:`_local_phase`);
5. result with uncertainty and an honest status (:func:`_result`).
"""

from __future__ import annotations

import hashlib
import math
import time
import warnings
from collections import namedtuple
from dataclasses import dataclass, field

import numpy as np

from .._validate import as_executor, boolean, check_memory, choice, integer, real
from ..io.data import MIN_SAMPLES
from .diagnostics import diagnose
from .model import DT_RTOL, PARAM_NAMES, SampledModel, checked_record
from .optimisers import Problem, global_search, least_squares_fit
from .preprocess import loop_estimate, plan
from .result import IdentificationResult, failed_uncertainty, uncertainty
from .space import build_table

__all__ = ["identify", "METHODS", "NotAtRestWarning", "rest_check", "provenance",
           "JUMP_FRACTION", "MOTION_FRACTION"]

#: A voltage step between two of the first samples larger than this fraction of the
#: record's voltage range means the record does not start at rest (:func:`rest_check`).
JUMP_FRACTION = 0.05
#: Variation of the displacement over the first samples, beyond what the voltage explains,
#: larger than this fraction of the record's displacement range means the stage moves.
MOTION_FRACTION = 0.02


class NotAtRestWarning(UserWarning):
    """The record does not start at rest (:func:`rest_check`); the fit may be biased.

    The model of :func:`identify` starts in static equilibrium with the first sample
    (``y' = 0``); a record cut in the middle of a transient starts elsewhere.
    """


def _head(n):
    """Number of first samples :func:`rest_check` looks at: ``max(10, ceil(n / 1000))``."""
    return min(n, max(10, math.ceil(n / 1000)))


def rest_check(t, u, y):
    """Why a validated record does not start at rest (an empty list if it does).

    Parameters
    ----------
    t, u, y : ndarray, shape (n,)
        The record (s, V, µm), already validated.

    Returns
    -------
    list of str
        One message per failed test.

    Notes
    -----
    The tests look at the first ``m = max(10, ceil(n/1000))`` samples:

    1. *voltage jump*: some step ``|u[k+1] - u[k]|`` with ``k + 1 < m`` exceeds
       :data:`JUMP_FRACTION` (5 %) of the voltage range ``ptp(u)``: the voltage was
       switched as the recording began, so the stage is moving from an unknown state;
    2. *initial motion*: the standard deviation of ``y - s u`` over those samples (the
       displacement beyond what the voltage explains, ``s`` the least-squares slope of
       ``y`` on ``u`` over the record) exceeds :data:`MOTION_FRACTION` (2 %) of
       ``ptp(y)``: the stage is still moving or ringing (a transient after a jump just
       before the record, or creep). A record whose noise alone exceeds 2 % of its range
       also fails this test.

    A record that starts with the voltage held (or moving slowly) and the stage still
    passes; a step of the voltage later in the record is not a start away from rest (the
    model holds each sample exactly).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.arange(100) * 1e-3
    >>> rest_check(t, np.where(t > 0.002, 50.0, 0.0), np.zeros(100) + t)[0][:28]
    'the record does not start at'
    """
    out = []
    m = _head(t.size)
    du = np.abs(np.diff(u[:m]))
    U, Y = float(np.ptp(u)), float(np.ptp(y))
    if du.size and U > 0 and du.max() > JUMP_FRACTION * U:
        k = int(np.argmax(du))
        out.append(f"the record does not start at rest: the voltage jumps by {du[k]:.4g} V "
                   f"({100 * du[k] / U:.3g} % of its range) at t = {t[k + 1]:.6g} s, among "
                   f"the first {m} samples; start the record before the jump or once the "
                   "stage has settled")
    if Y > 0:
        uc = u - u.mean()
        den = float(np.dot(uc, uc))
        s = float(np.dot(uc, y - y.mean()) / den) if den > 0 else 0.0
        moved = float(np.std(y[:m] - s * u[:m]))
        if moved > MOTION_FRACTION * Y:
            out.append(f"the record does not start at rest: the displacement varies by "
                       f"{moved:.4g} µm (standard deviation, {100 * moved / Y:.3g} % of its "
                       f"range) over the first {m} samples beyond what the voltage explains; "
                       "the model starts in static equilibrium (y' = 0): start the record "
                       "where the stage is still")
    return out


def provenance(t, u, y, dt, *, file=None, sha256=None):
    """The ``data`` field of a stage-model file for a validated record.

    ``sha256`` defaults to the SHA-256 of the little-endian float64 bytes of ``t``, then
    ``u``, then ``y`` (``"sha256_of": "arrays"``); give the file's own digest with
    ``file`` to record ``"sha256_of": "file"``.
    """
    if sha256 is None:
        h = hashlib.sha256()
        for a in (t, u, y):
            h.update(np.ascontiguousarray(a, dtype="<f8").tobytes())
        sha256, of = h.hexdigest(), "arrays"
    else:
        of = "file"
    return {"file": None if file is None else str(file), "sha256": sha256, "sha256_of": of,
            "samples": int(t.size), "dt": float(dt), "t_start": float(t[0]),
            "t_stop": float(t[-1])}


#: The methods of :func:`identify`.
METHODS = ("auto", "ade-jaya", "de", "least_squares")
#: Tolerances of the local fit of ``method="auto"``: a relative change of the objective
#: below ``1e-9`` per step is far below what the data determine (the standard errors).
AUTO_TOLERANCES = {"ftol": 1e-9, "xtol": 1e-8}
#: The methods that are a local least-squares fit (no global search).
_LOCAL = ("auto", "least_squares")
#: Bytes one entry of the convergence history may take while the fit runs.
_HISTORY_BYTES = 128

_Options = namedtuple("_Options",
                      "method max_evals restarts tol popsize polish progress executor")


@dataclass
class _Phase:
    """What a phase hands on: the point reached, counters, and how it stopped."""

    z: np.ndarray
    space: object
    nfev: int = 0
    nit: int = 0
    converged: bool = False
    message: str = ""
    history: list = field(default_factory=list)
    t0: float | None = None
    valid: bool = True  #: some candidate of the global search gave a finite response
    polished: bool = False  #: the polish improved the point and converged
    problem: Problem | None = None  #: the local phase's problem (counts, penalty)


def identify(t, u, y, *, method="auto", bounds=None, fixed=None, initial=None, seed=None,
             max_evals=30000, offset=True, h0=True, popsize=None, tol=1e-2, restarts=2,
             polish=True, progress=False, dt_rtol=DT_RTOL, validate="auto", executor=None,
             decimate="auto", crop="auto"):
    """Identify the Bouc-Wen parameters by minimising the mean squared error (3).

    ``f = (1/N) sum_i (yr_i - yBW_i)^2``, where ``yBW`` is the exact sampled response
    (:func:`simulate_output`) of the model (1)–(2) to the recorded voltage held between
    samples, started in static equilibrium ``y(t0) = P u(t0) - h0 + offset``,
    ``y'(t0) = 0``, ``h(t0) = h0``.

    Parameters
    ----------
    t, u, y : array_like, shape (n,)
        Uniformly sampled times (s), voltage (V) and measured displacement (µm).
    method : {"auto", "ade-jaya", "de", "least_squares"}, optional
        ``"auto"`` (default): the local least-squares fit (as ``"least_squares"``) started
        from ``initial`` where given, elsewhere from the estimate read off the loop geometry
        (:func:`~piezo_control.identification.preprocess.loop_estimate`: ``P, alpha, beta,
        gamma, h0, offset``; ``M, B`` from PZS001), clipped into the bounds;
        ``"ade-jaya"``: the hybrid adaptive-DE/Jaya global search (see Notes);
        ``"de"``: :func:`scipy.optimize.differential_evolution`, evaluating the whole
        population per call; ``"least_squares"``: local trust-region refinement
        (:func:`scipy.optimize.least_squares`) from ``initial``.
    bounds : dict, optional
        ``name -> (low, high)`` overriding :func:`default_bounds` for any of
        :data:`PARAM_NAMES`. Giving bounds for ``K`` frees ``K`` (it is then not
        identifiable; the report says so).
    fixed : dict, optional
        ``name -> value`` for parameters held fixed. ``K`` is fixed by default at
        ``initial.K`` (or the PZS001 value).
    initial : BoucWenParams or dict, optional
        Start values: the starting point of ``least_squares`` (the centre of the box for
        names not given) and a member of the initial population of the global methods.
    seed : int or numpy.random.Generator, optional
        Seed of the global methods; the same seed gives the same result (whatever the
        ``executor``: run ``k`` is seeded from the seed and ``k``).
    max_evals : int, optional
        Budget of model evaluations (one candidate over the whole record each) of the global
        search, or of ``least_squares``. The polish of a global result adds at most about
        ``200`` evaluations per free parameter, the uncertainty estimate ``2 d``.
    offset, h0 : bool or float, optional
        ``True`` (default) fits the sensor offset / the initial hysteresis state; ``False``
        holds it at 0; a number holds it at that value.
    popsize : int, optional
        Population size of the global methods (default ``max(20, 5 d)`` for ``d`` searched
        parameters).
    tol : float, optional
        The global search stops when the population's objective values agree to this
        relative tolerance.
    restarts : int, optional
        Independent restarts of the global method (fresh population and seed; each run
        has an equal share of ``max_evals``). The best run is kept; the message lists every
        run's best value, so runs ending in different basins are visible. Default 2 (three
        runs).
    polish : bool, optional
        Refine the global result with ``least_squares`` (default True).
    progress : bool, optional
        Print the best objective value to stderr about once a second.
    dt_rtol : float, optional
        Allowed relative deviation of the sampling steps from their mean, in ``(0, 1)``
        (default ``1e-3``). Non-uniform sampling beyond it is rejected (resample onto a
        uniform grid first); :func:`default_bounds` uses the same tolerance.
    validate : "auto", None or tuple (t0, t1), optional
        A validation window: the samples with ``t0 <= t < t1`` (``t1`` may be ``inf``) are
        held out of objective (3). The model is still simulated through them (from the
        first sample: its state is continuous), the fit uses the rest, and the model's RMSE
        on the window (at the record's full rate) goes into
        :attr:`IdentificationResult.validation`. At least 10 samples must remain for the
        fit and one in the window. ``"auto"`` (default): the last 30 % of the usable record
        (none when fewer than 100 samples would remain to fit); ``None``: fit every sample.
    decimate : "auto" or int, optional
        Fit every ``decimate``-th sample (the voltage held is the one at the centre of each
        interval, so the input's delay is that of the full record). ``"auto"`` (default):
        the largest factor leaving at least 4000 samples to fit and 200 per period of the
        voltage's bandwidth (99 % of its energy); short or broadband records are not
        decimated. The validation runs at the full rate.
    crop : "auto" or False, optional
        ``"auto"`` (default): after an isolated voltage jump (from rest into a moving
        excitation; the held steps of a staircase are modelled and kept) the record is cut,
        the longest piece kept and a quarter period of the excitation dropped after the
        jump (the stage's transient there is not in the model). ``False``: every sample.
        What was done is in :attr:`IdentificationResult.preprocess` (``notes``).
    executor : concurrent.futures.Executor, optional
        Where the runs of the global method go (a ``ProcessPoolExecutor`` with the
        ``"spawn"`` context, Dask's ``Client.get_executor()``, ...); None runs them here,
        one after the other. The result is the same either way (the runs are independent
        and seeded from ``seed`` and their index). Ignored by ``"least_squares"``.

    Returns
    -------
    IdentificationResult
        ``success`` is True only for a valid fit (finite objective) that ends at a
        converged optimiser; ``status`` says ``"converged"``, ``"budget exhausted"``
        (``max_evals`` was used up first; with the polish on, the result is then the local
        optimum the polish converged to from the best point found, and ``success`` may be
        True) or ``"failed"`` (every candidate hit the penalty for a diverging or invalid
        response, or the final objective is not finite; ``success`` is False and
        ``message`` says why). ``converged`` is ``status == "converged"``. ``data`` holds
        the record's provenance (SHA-256 of the arrays, samples, ``dt``, time range),
        ``preprocess`` what was cropped, decimated and held out (``dt`` and ``ndata`` are
        those of the fitted samples), and ``warnings`` the messages of
        :class:`NotAtRestWarning` and the named problems of the fit
        (:func:`~piezo_control.identification.diagnostics.diagnose`: a parameter at a bound, no
        hysteresis, a weakly identified direction, no better than a straight line, a
        validation error far above the training error), each with what to do;
        ``degenerate`` is True when one of them makes the model unusable.

    Warns
    -----
    NotAtRestWarning
        When the record does not start at rest (:func:`rest_check`): the model starts in
        static equilibrium, so its first samples would be fitted to the wrong state.

    Raises
    ------
    ValueError
        For invalid records (not finite, unequal lengths, fewer than 10 samples, not
        strictly increasing or not uniformly sampled to ``dt_rtol``, values beyond
        ``1e100``), unknown names, empty or inverted bounds, fixed values outside the
        model's domain, an ``initial`` value outside its bounds, a sampling period too long
        for the default bounds of ``M`` and ``B`` (give them), or a ``popsize`` or
        ``max_evals`` whose arrays would exceed the memory budget (the message gives the
        size).
    TypeError
        For arguments of the wrong type: ``t``, ``u`` or ``y`` that is ``None`` or does not
        hold real numbers (complex included; the message names it), ``dt_rtol`` that is not
        a number, and so on.

    Notes
    -----
    *Identifiability.* Only ``M/K`` and ``B/K`` are identifiable from ``u -> y``: scaling
    ``M, B, K`` together leaves ``y`` unchanged. ``K`` is therefore fixed by default.

    *Offset.* During the global search the offset (a linear parameter) is eliminated exactly:
    for every candidate it is set to the mean residual, clipped to its bounds. The polish
    then refines all free parameters together.

    *aDE-Jaya.* The exact update rules of ref. [10] are not available; this is a documented
    interpretation on the unit box (every parameter mapped to ``[0, 1]``, logarithmically for
    ``M, B, K, P``, by ``asinh`` for ``beta, gamma``): each generation, every individual makes
    either a JADE move (DE/current-to-pbest/1/bin with an archive, ``F ~ Cauchy(mu_F, 0.1)``,
    ``CR ~ N(mu_CR, 0.1)``, ``mu`` updated from successful moves by the Lehmer and the
    arithmetic mean) or a Jaya move ``X' = X + r1 (X_best - |X|) - r2 (X_worst - |X|)``
    (Rao 2016; ``|X| = X`` in the unit box). The probability of a Jaya move adapts to the
    recent success rates of the two moves (clipped to ``[0.1, 0.9]``). A component leaving
    the box is moved half-way from the parent to the bound; selection is greedy.
    All trials of a generation are simulated in one array pass.

    *Uncertainty.* ``covar = (N/N_eff) s² (JᵀJ)⁻¹`` with the Jacobian ``J`` of the model
    output at the optimum (central differences), ``s² = SSR/(N - p)``, and ``N_eff`` the
    effective number of independent residuals (their autocorrelation summed with Bartlett
    weights up to its first zero crossing, a time span:
    :func:`~piezo_control.identification.result.effective_samples`), so that the interval does
    not depend on the sampling rate. It is the spread of the estimate over repeated
    records with residuals of this size and correlation time.
    Directions with singular value below ``1e-6`` of the largest (of the column-scaled
    finite-difference Jacobian, whose precision is about that) are reported as
    unidentifiable (infinite standard error).

    Examples
    --------
    >>> from piezo_control import PZS001
    >>> from piezo_control.identification import identify, synthetic_data
    >>> data = synthetic_data(PZS001, duration=2.0, dt=1e-3, seed=1)
    >>> res = identify(data.t, data.u, data.y, method="least_squares", initial=PZS001,
    ...                offset=False, h0=False)
    >>> res.success, res.rmse < 1e-8
    (True, True)
    >>> round(res.params.alpha, 4)
    0.5724
    """
    started = time.perf_counter()
    opts = _options(method, max_evals, restarts, tol, popsize, polish, progress, executor)
    if y is None:
        raise TypeError("`y` must be an array of real numbers, got None")
    t, u, y, dt = checked_record(t, u, y, dt_rtol=dt_rtol)
    pl = plan(t, u, y, dt, crop=_crop_option(crop), decimate=_decimate_option(decimate),
              validate=_validate_option(validate))
    tw, uw, yw = t[pl.start:pl.stop], u[pl.start:pl.stop], y[pl.start:pl.stop]
    td, ud, yd = decimated(tw, uw, yw, pl.decimate)
    dt_fit = dt * pl.decimate
    fit = _split(td, yd, pl.validate)
    u_fit = ud[:fit.n] if fit.where is None else ud[:fit.n][fit.where]
    table = build_table(u_fit, fit.y, dt_fit, bounds=bounds, fixed=fixed,
                        initial=initial, offset=offset, h0=h0)
    opts = _check_sizes(opts, table, fit.n)
    notes = rest_check(tw, uw, yw)
    for note in notes:
        warnings.warn(note, NotAtRestWarning, stacklevel=2)
    model = SampledModel(ud[:fit.n], dt_fit)
    if opts.method == "auto":
        phase = _auto_start(table, _loop_estimate(u_fit, fit.y))
    elif opts.method == "least_squares":
        phase = _least_squares_start(table)
    else:
        phase = _global_phase(model, fit, table, opts, seed)
    phase = _local_phase(model, fit, table, phase, opts)
    res = _result(model, fit, table, phase, opts, dt_fit, started)
    res.data = provenance(t, u, y, dt)
    res.preprocess = pl.as_dict(t)
    if fit.window is not None:
        full = SampledModel(uw, dt).outputs(phase.space.theta(phase.z))[0]
        window = (tw >= fit.t0) & (tw < fit.t1)
        r = (yw - full)[window]
        with np.errstate(all="ignore"):
            rm = math.sqrt(float(np.mean(r * r)))
        res.validation = {"t0": fit.t0, "t1": fit.t1, "samples": int(window.sum()),
                          "rmse": rm}
    res.warnings = notes + diagnose(res, u_fit, fit.y, uw, yw, window=(
        None if fit.window is None else (tw >= fit.t0) & (tw < fit.t1)), rest_notes=notes)
    res.elapsed = time.perf_counter() - started
    return res


def _crop_option(crop):
    if crop is False or crop is None:
        return False
    if crop == "auto" or crop is True:
        return "auto"
    raise ValueError(f"`crop` must be 'auto' or False, got {crop!r}")


def _decimate_option(decimate):
    if isinstance(decimate, str):
        if decimate != "auto":
            raise ValueError(f"`decimate` must be 'auto' or a positive integer, got "
                             f"{decimate!r}")
        return decimate
    try:
        return integer("decimate", decimate, 1)
    except (TypeError, ValueError):
        raise ValueError(f"`decimate` must be 'auto' or a positive integer, got "
                         f"{decimate!r}") from None


def _validate_option(validate):
    if isinstance(validate, str):
        if validate != "auto":
            raise ValueError(f"`validate` must be 'auto', None or a pair (t0, t1), got "
                             f"{validate!r}")
    elif validate is not None:
        try:
            t0, t1 = validate
        except (TypeError, ValueError):
            raise TypeError(f"`validate` must be a pair (t0, t1), got {validate!r}") from None
    return validate


def decimated(t, u, y, n):
    """Every ``n``-th sample of a record, the voltage taken at the centre of each hold.

    The fitted model holds ``u_k`` over ``[t_k, t_k + n dt)``; holding the sample at the
    centre of that interval (the mean of the two central samples for an even ``n``) keeps
    the input's effective delay that of the full-rate record (half a sample), so the
    parameters fitted at the lower rate predict the full-rate record.
    """
    if n == 1:
        return t, u, y
    m = (t.size - 1) // n + 1
    i = np.arange(m) * n
    a = np.minimum(i + (n - 1) // 2, t.size - 1)
    b = np.minimum(i + n // 2, t.size - 1)
    return t[i], 0.5 * (u[a] + u[b]), y[i]


def _loop_estimate(u, y):
    """:func:`loop_estimate`, or no estimate (``{}``) where the record has no usable loop."""
    try:
        with np.errstate(all="ignore"):
            est = loop_estimate(u, y)
    except (np.linalg.LinAlgError, ValueError, ZeroDivisionError):
        return {}
    return {k: v for k, v in est.items() if math.isfinite(v)}


def _auto_start(table, est):
    """Start of ``method="auto"``: ``initial`` where given, else the loop estimate (clipped
    into the bounds), else the current value (PZS001's ``M``, ``B``) clipped."""
    for n in table.free:
        p = table[n]
        if not p.given:
            v = est.get(n, p.value)
            p.value = float(min(max(v, p.min), p.max))
    space = table.space()
    z = space.to_unit(np.array([table[n].value for n in table.free]))
    return _Phase(z=np.clip(z, 0.0, 1.0), space=space)


#: What :func:`identify` fits: the samples ``[:n]`` simulated, ``where`` of them fitted
#: (None: all), their values ``y``; ``window`` (mask over the whole record) held out.
_Fit = namedtuple("_Fit", "n where y window t0 t1")


def _split(t, y, validate):
    """The fitted samples and the validation window ``validate = (t0, t1)`` (or None)."""
    if validate is None:
        return _Fit(y.size, None, y, None, None, None)
    try:
        t0, t1 = validate
    except (TypeError, ValueError):
        raise TypeError(f"`validate` must be a pair (t0, t1), got {validate!r}") from None
    t0 = real("`validate[0]`", t0)
    if t1 is None or (isinstance(t1, float) and t1 == math.inf):
        t1 = math.inf
    else:
        t1 = real("`validate[1]`", t1)
    if not t0 < t1:
        raise ValueError(f"`validate` must have t0 < t1, got ({t0!r}, {t1!r})")
    window = (t >= t0) & (t < t1)
    train = ~window
    if not window.any():
        raise ValueError(f"`validate` = ({t0!r}, {t1!r}) holds no sample of the record "
                         f"[{t[0]!r}, {t[-1]!r}]")
    if train.sum() < MIN_SAMPLES:
        raise ValueError(f"`validate` = ({t0!r}, {t1!r}) leaves {int(train.sum())} samples to "
                         f"fit; need at least {MIN_SAMPLES}")
    n = int(np.flatnonzero(train)[-1]) + 1
    where = None if train[:n].all() else train[:n]
    return _Fit(n, where, y[:n] if where is None else y[:n][where], window, t0, t1)


def _options(method, max_evals, restarts, tol, popsize, polish, progress, executor):
    """The validated scalar options of :func:`identify`."""
    choice("method", method, METHODS)
    as_executor(executor)
    try:
        max_evals = integer("max_evals", max_evals, 1)
    except (TypeError, ValueError):
        raise ValueError(f"`max_evals` must be a positive integer, got {max_evals!r}") from None
    try:
        restarts = integer("restarts", restarts, 0)
    except (TypeError, ValueError):
        raise ValueError(f"`restarts` must be a non-negative integer, got {restarts!r}") \
            from None
    tol = real("`tol`", tol, positive=True)
    if popsize is not None:
        try:
            popsize = integer("popsize", popsize, 5)
        except (TypeError, ValueError):
            raise ValueError(f"`popsize` must be an integer >= 5, got {popsize!r}") from None
    return _Options(method, max_evals, restarts, tol, popsize, boolean("polish", polish),
                    boolean("progress", progress), executor)


def _check_sizes(opts, table, n):
    """Default ``popsize``; refuse populations or budgets that cannot fit in memory."""
    d = len(table.free)
    d_global = d - (1 if "offset" in table.free and opts.method not in _LOCAL else 0)
    popsize = opts.popsize if opts.popsize is not None else max(20, 5 * max(d_global, 1))
    rows = 2 * d if opts.method in _LOCAL else max(popsize, 2 * d)
    check_memory(8.0 * SampledModel.ARRAYS_PER_PASS * rows * n,
                 f"a population of {rows:,} candidates over {n:,} samples",
                 "use a smaller `popsize` (or a shorter record)")
    # one history entry per population pass of the global search, per least-squares call
    batches = 0 if opts.method in _LOCAL else opts.max_evals / popsize
    calls = (opts.max_evals + 200 * d) / (2 * d + 1) + 10
    check_memory(_HISTORY_BYTES * (batches + calls),
                 f"the convergence history of max_evals = {opts.max_evals:,}",
                 "use a smaller `max_evals`")
    return opts._replace(popsize=popsize)


def _least_squares_start(table):
    """Start of ``least_squares``: ``initial`` where given, elsewhere the box centre."""
    space = table.space()
    free = table.free
    start = space.to_unit(np.array([table[n].value if table[n].given else 1.0 for n in free]))
    return _Phase(z=np.where([table[n].given for n in free], start, 0.5), space=space)


def _global_phase(model, fit, table, opts, seed):
    """The global search, the offset profiled; updates ``table`` with the best point."""
    profile = "offset" in table.free
    g_free = tuple(n for n in table.free if not (profile and n == "offset"))
    g_space = table.space(g_free)
    offset_bounds = (table["offset"].min, table["offset"].max)
    prob = Problem(model, fit.y, g_space, profile_offset=profile, offset_bounds=offset_bounds,
                   progress=opts.progress, mask=fit.where)
    x0 = None
    if any(table[n].given for n in g_free):
        x0 = np.clip(g_space.to_unit(np.array([table[n].value for n in g_free])), 0.0, 1.0)
    if g_free:
        zg, _, nit, converged, message = global_search(
            prob, opts.method, seed, popsize=opts.popsize, max_evals=opts.max_evals,
            restarts=opts.restarts, tol=opts.tol, x0=x0, executor=opts.executor)
    else:  # only the offset is free: the profile eliminates it exactly, nothing to search
        zg, nit, converged = np.empty(0), 0, True
        message = "only the offset is free: set to the mean residual"
        prob.mse(zg[None, :])
    table.set_values(g_free, g_space.to_physical(zg)[0])
    if profile:
        table["offset"].value = prob.profiled_offset(zg, table["offset"].value)
    space = table.space()
    z = np.clip(space.to_unit(np.array([table[n].value for n in table.free])), 0.0, 1.0)
    return _Phase(z=z, space=space, nfev=prob.nfev, nit=nit, converged=converged,
                  message=message, history=list(prob.history), t0=prob.t0,
                  valid=not prob.all_penalised)


def _local_phase(model, fit, table, phase, opts):
    """``least_squares`` from the phase's point: the polish, or the whole fit."""
    lprob = Problem(model, fit.y, phase.space, progress=opts.progress, nfev=phase.nfev,
                    t0=phase.t0, mask=fit.where)
    is_ls = opts.method in _LOCAL
    if opts.method == "auto":
        before = float(lprob.mse(phase.z[None, :])[0])
        if not before < lprob.penalty:  # the start gives no finite response: nowhere to go
            phase.message = ("the start point gives no finite model response; check "
                             "`bounds` and `fixed`")
            phase.valid = False
    if phase.valid and (is_ls or opts.polish):  # nothing to polish if every candidate failed
        before = float(lprob.mse(phase.z[None, :])[0])
        budget = opts.max_evals if opts.method == "auto" else \
            max(opts.max_evals, phase.nfev + 200 * len(table.free))
        tols = AUTO_TOLERANCES if opts.method == "auto" else {}
        zl, fl, lnfev, ok, lmsg = least_squares_fit(lprob, phase.z, max_evals=budget, **tols)
        if is_ls:
            phase.nit, phase.converged, phase.message = lnfev, ok, lmsg
        elif fl <= before:
            phase.message = f"{phase.message}; polished by least_squares ({lmsg})"
            phase.polished = ok
        if fl <= before or is_ls:
            phase.z = np.clip(zl, 0.0, 1.0)
    phase.history += lprob.history
    phase.nfev = lprob.nfev
    lprob.report(force=True)
    phase.problem = lprob
    return phase


def _result(model, fit, table, phase, opts, dt, started):
    """The :class:`IdentificationResult`, with uncertainty and an honest status."""
    free, z, y = table.free, phase.z, fit.y
    table.set_values(free, phase.space.to_physical(z)[0])
    with np.errstate(all="ignore"):
        resid = y - phase.problem.outputs(z[None, :])[0]
        mse = float(np.mean(resid**2))
    lprob = phase.problem
    valid = (phase.valid or opts.method in _LOCAL) and mse < lprob.penalty
    if valid:
        cov, se, corr, info = uncertainty(lprob, z, resid, dt)
        status = "converged" if phase.converged else "budget exhausted"
        success = phase.converged or phase.polished
        message = phase.message
    else:
        cov, se, corr, info = failed_uncertainty(free, {"yscale": float(np.ptp(y))})
        status, success = "failed", False
        none_valid = not phase.valid or lprob.all_penalised
        why = ("no candidate gave a finite model response (every one hit the penalty for a "
               "diverging or invalid response)" if none_valid else
               f"the objective at the final point is not finite ({mse!r})")
        message = f"{why}; check `bounds` and `fixed` [optimiser: {phase.message}]"
    hist = np.array(phase.history, dtype=float).reshape(-1, 2)
    hist[:, 1] = np.minimum.accumulate(hist[:, 1])  # best so far, over both phases
    values = table.values
    return IdentificationResult(
        params=table.model_params(), offset=values["offset"], h0=values["h0"], mse=mse,
        rmse=math.sqrt(mse) if mse >= 0 else math.nan, nfev=int(lprob.nfev),
        nit=int(phase.nit), success=bool(success), message=message, method=opts.method,
        values={n: values[n] for n in PARAM_NAMES}, free=free, fixed=table.fixed,
        bounds=table.bounds(), stderr={n: float(s) for n, s in zip(free, se, strict=True)},
        covar=cov, correl=corr, history=hist,
        at_bounds=tuple(n for n, v in zip(free, z, strict=True) if v < 1e-3 or v > 1 - 1e-3),
        ndata=int(y.size), dt=dt, elapsed=time.perf_counter() - started, uncertainty=info,
        status=status, converged=status == "converged",
    )
