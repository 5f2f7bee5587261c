"""The result of :func:`~piezo_control.identification.identify`: values, uncertainty, report, JSON.

Outcome attributes (modelled on scipy's ``OptimizeResult`` and lmfit's ``MinimizerResult``):

``status``
    ``"converged"``: the search met its tolerance within the budget;
    ``"budget exhausted"``: it used all of ``max_evals`` first (the result is the best point
    found, refined by the polish when that is on);
    ``"failed"``: no candidate gave a finite model response (every one hit the penalty), or
    the final objective is not finite.
``converged``
    ``status == "converged"``.
``success``
    The fit is valid (finite objective, some candidate valid) **and** ends at a converged
    optimiser: the search itself, or the least-squares polish that refined a budget-limited
    search (a local optimum near the best point found). Never True with a non-finite ``mse``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .._validate import integer
from ..io.stagefile import decode, encode, load_json, stage_object, write_stage_model
from ..model.params import BoucWenParams
from ..model.uncertainty import MAX_DRAWS_PER_STAGE, Stages
from .model import MODEL_NAMES, PARAM_NAMES, simulate_output
from .optimisers import fd_jacobian

__all__ = ["IdentificationResult", "uncertainty", "failed_uncertainty", "STATUSES",
           "effective_samples", "autocorrelation"]

#: The values of :attr:`IdentificationResult.status`.
STATUSES = ("converged", "budget exhausted", "failed")
_RCOND = 1e-6  # relative singular value (of a finite-difference Jacobian) counted as zero
_DEGENERATE = "degenerate fit: "  # = diagnostics.DEGENERATE (not imported: no cycle)


# ----------------------------------------------------------------------------
# Uncertainty
# ----------------------------------------------------------------------------
def failed_uncertainty(free, info):
    """``(covar, stderr, correl, info)`` when no standard error can be computed."""
    p = len(free)
    cov = np.full((p, p), np.nan)
    np.fill_diagonal(cov, np.inf)
    info["singular"] = list(free)
    return cov, np.full(p, np.inf), np.full((p, p), np.nan), info


def autocorrelation(r):
    """Autocorrelation ``rho_l`` (``l = 0 .. n-1``) of ``r - mean(r)`` (biased estimate)."""
    rc = r - r.mean()
    n = rc.size
    f = np.fft.rfft(rc, 2 * n)
    acov = np.fft.irfft(f * np.conj(f), 2 * n)[:n]
    return acov / acov[0] if acov[0] > 0 else np.zeros(n)


def effective_samples(resid):
    """``(n_eff, lag)``: the effective number of independent residuals and the lag used.

    ``n / n_eff = 1 + 2 sum_{l=1}^{L} (1 - l/(L+1)) rho_l`` (Bartlett weights), with
    ``rho_l`` the residual autocorrelation and ``L`` its first zero crossing (at most
    ``n/4``): the lag beyond which the residuals no longer resemble each other. ``L`` is a
    *time* span (the residuals' correlation time), so ``n_eff`` counts the same independent
    stretches of record whatever the sampling rate.
    """
    n = resid.size
    rho = autocorrelation(resid)
    neg = np.flatnonzero(rho[1 : max(2, n // 4)] <= 0)
    lag = int(neg[0]) if neg.size else max(1, n // 4 - 1)
    if lag < 1:
        return float(n), 0
    w = 1.0 - np.arange(1, lag + 1) / (lag + 1)
    factor = 1.0 + 2.0 * float(np.dot(w, rho[1 : lag + 1]))
    return float(n / max(factor, 1.0)), lag


def _residual_stats(resid, p, dt=None):
    n = resid.size
    dof = max(n - p, 1)
    s2 = float(np.dot(resid, resid)) / dof
    rc = resid - resid.mean()
    denom = float(np.dot(rc, rc))
    rho = float(np.dot(rc[1:], rc[:-1]) / denom) if denom > 0 else 0.0
    n_eff, lag = effective_samples(resid) if denom > 0 else (float(n), 0)
    return {"s2": s2, "rho1": rho, "inflation": n / n_eff, "n_eff": n_eff,
            "correlation_lag": lag,
            "correlation_time": None if dt is None else lag * float(dt),
            "condition": math.inf, "singular": [], "dof": dof}


def uncertainty(problem, z, resid, dt=None):
    """Covariance ``(n/n_eff) s² (JᵀJ)⁻¹`` in physical units at ``z`` (free parameters).

    Returns ``(covar, stderr, correl, info)``. Parameters along a (numerically) singular
    direction of ``J`` get infinite standard errors and ``nan`` correlations.

    What the interval means: ``stderr`` is the standard deviation of the estimate if the
    record were repeated with residuals of the same size *and correlation time*: the
    residuals of a real stage are mostly model error, correlated over a good part of a
    period, so ``N`` samples carry the information of about ``n_eff``
    (:func:`effective_samples`) independent ones, and ``s² (JᵀJ)⁻¹`` is multiplied by
    ``n/n_eff`` (``info["inflation"]``). The correlation time is measured in seconds, so
    the interval does not depend on the sampling rate (it did with the former lag-1 factor
    ``(1 + rho1)/(1 - rho1)``, which saturates, and misreads a smooth model error under
    white noise). It is a local (linearised) interval of the parameters *of this model*: it
    does not cover the model error itself.
    """
    space = problem.space
    p = space.dim
    info = dict(_residual_stats(resid, p, dt), yscale=float(np.ptp(problem.y)))
    with np.errstate(all="ignore"):
        jz = fd_jacobian(problem.outputs, z)
        jac = jz / space.dphys_dunit(space.to_physical(z)[0])[None, :]
        scale = np.linalg.norm(jac, axis=0)
    problem.nfev += 2 * p
    if not np.all(np.isfinite(jac)) or np.any(scale == 0) or not np.all(np.isfinite(scale)):
        return failed_uncertainty(space.free, info)
    _, sv, vt = np.linalg.svd(jac / scale, full_matrices=False)
    info["condition"] = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    good = sv > _RCOND * sv[0]
    v = vt.T
    cov_s = (v[:, good] / sv[good] ** 2) @ v[:, good].T
    cov = info["s2"] * info["inflation"] * cov_s / np.outer(scale, scale)
    stderr = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    null = np.abs(v[:, ~good]).max(axis=1) > 1e-6 if np.any(~good) else np.zeros(p, bool)
    stderr[null] = np.inf
    cov[null, :] = np.nan
    cov[:, null] = np.nan
    cov[null, null] = np.inf
    with np.errstate(invalid="ignore", divide="ignore"):
        correl = cov / np.outer(stderr, stderr)
    correl[null, :] = np.nan
    correl[:, null] = np.nan
    np.fill_diagonal(correl, 1.0)
    info["singular"] = [space.free[i] for i in np.flatnonzero(null)]
    return cov, stderr, correl, info


# ----------------------------------------------------------------------------
# Result
# ----------------------------------------------------------------------------
def _stage(base, names, row):
    """The parameter set ``base`` with ``names`` set to ``row``, or None if refused."""
    try:
        return BoucWenParams(**dict(base, **dict(zip(names, row, strict=True))))
    except ValueError:
        return None


@dataclass
class IdentificationResult:
    """The outcome of :func:`identify` (modelled on lmfit's ``MinimizerResult``).

    Attributes
    ----------
    params : BoucWenParams
        The identified model parameters (fixed ones at their fixed values).
    offset, h0 : float
        The identified (or fixed) sensor offset and initial hysteresis state, µm.
    mse, rmse : float
        Objective (3) at the optimum, µm², and its square root, µm (``nan`` when the fit
        failed).
    nfev : int
        Number of model evaluations (one candidate over the whole record each).
    nit : int
        Iterations (generations) of the global method, or of ``least_squares``.
    success : bool
        The fit is valid and ends at a converged optimiser: the global search, or the
        polish that refined it (a budget-limited search whose polish converged succeeds,
        with ``status == "budget exhausted"`` saying so). Never True with a non-finite
        ``mse``.
    message : str
        The optimisers' messages (and, for a failed fit, why it failed).
    method : str
        ``"ade-jaya"``, ``"de"`` or ``"least_squares"``.
    values : dict
        All of :data:`PARAM_NAMES` -> value.
    free : tuple of str
        The fitted names, in the order of ``covar`` and ``correl``.
    fixed : dict
        Fixed names -> value.
    bounds : dict
        Search bounds of the free names.
    stderr : dict
        Standard errors of the free names (``inf`` where not identifiable).
    covar, correl : ndarray
        Covariance and correlation matrices of the free names (``nan`` rows for
        unidentifiable ones).
    history : ndarray, shape (m, 2)
        Convergence history: columns ``nfev`` and best objective value so far.
    at_bounds : tuple of str
        Free names that ended within 0.1 % (of the search box) of a bound.
    ndata : int
        Number of samples.
    dt : float
        Sampling period, s.
    elapsed : float
        Wall-clock time, s.
    uncertainty : dict
        ``s2`` (residual variance), ``rho1`` (lag-1 autocorrelation of the residuals),
        ``inflation`` (the covariance factor ``N/n_eff``), ``n_eff`` (effective independent
        residuals, :func:`effective_samples`), ``correlation_lag`` and ``correlation_time``
        (samples, s: the span the residuals are correlated over), ``condition``
        (of the column-scaled Jacobian), ``singular`` (unidentifiable names), ``dof``.
    status : str
        ``"converged"``, ``"budget exhausted"`` (the search used all of ``max_evals``
        before meeting its tolerance) or ``"failed"`` (no valid candidate, or a non-finite
        objective); see :mod:`piezo_control.identification.result`.
    converged : bool
        ``status == "converged"``: the search met its tolerance within the budget.
    validation : dict or None
        ``{"t0", "t1", "samples", "rmse"}``: the window held out of the fit (``validate=``
        of :func:`identify`) and the model's RMSE on it, µm.
    data : dict or None
        Provenance of the record (see :mod:`piezo_control.io.stagefile`).
    warnings : list of str
        Messages about the record (:class:`NotAtRestWarning`) and the named problems of the
        fit, each with what to do (:func:`~piezo_control.identification.diagnostics.diagnose`);
        those starting with ``"degenerate fit: "`` make :attr:`degenerate` True.
    preprocess : dict or None
        What :func:`identify` did to the record before fitting (``t_start``, ``t_stop``,
        ``decimate``, ``validate``, the voltage ``jumps`` and ``rest`` spans found, and
        ``notes``, one sentence per automatic choice). Simulate from ``t_start`` to
        reproduce the fit.
    degenerate : bool
        See :attr:`degenerate` (a property, computed from ``status`` and ``warnings``).
    """

    params: BoucWenParams
    offset: float
    h0: float
    mse: float
    rmse: float
    nfev: int
    nit: int
    success: bool
    message: str
    method: str
    values: dict
    free: tuple
    fixed: dict
    bounds: dict
    stderr: dict
    covar: np.ndarray
    correl: np.ndarray
    history: np.ndarray
    at_bounds: tuple
    ndata: int
    dt: float
    elapsed: float
    uncertainty: dict = field(default_factory=dict)
    status: str = "converged"
    converged: bool = True
    validation: dict | None = None
    data: dict | None = None
    warnings: list = field(default_factory=list)
    preprocess: dict | None = None

    @property
    def degenerate(self):
        """True for a fit that is not a usable model: it failed, or one of its
        :attr:`warnings` starts with ``"degenerate fit: "`` (a model parameter at a bound,
        no hysteresis, no better than a straight line, a validation error far above the
        training error, a model parameter not identifiable; see
        :mod:`piezo_control.identification.diagnostics`)."""
        return self.status == "failed" or any(
            str(w).startswith(_DEGENERATE) for w in self.warnings)

    def degenerate_reasons(self):
        """The warnings that make the fit degenerate (without their prefix)."""
        out = [str(w)[len(_DEGENERATE):] for w in self.warnings
               if str(w).startswith(_DEGENERATE)]
        if self.status == "failed":
            out.insert(0, f"the fit failed ({self.message})")
        return out

    def simulate(self, t, u):
        """The identified model's displacement for the record ``t, u``.

        The model starts, at ``t[0]``, in static equilibrium with ``h = h0`` (the fitted
        initial state) and includes the fitted ``offset``; to validate on later data,
        simulate from the start of the training record through the validation window.
        """
        return simulate_output(t, u, self.params, h0=self.h0, offset=self.offset)

    def predict(self, t, u):
        """The model's displacement on a record, simulated as the fit was.

        From the first sample at or after the fitted record's start
        (``preprocess["t_start"]``; the whole record for a result without it) with
        :meth:`simulate`; ``nan`` before it.
        """
        t = np.asarray(t, dtype=float)
        u = np.asarray(u, dtype=float)
        t0 = (self.preprocess or {}).get("t_start")
        k = 0 if t0 is None else int(np.searchsorted(t, t0 - 1e-9 * max(abs(t0), 1.0)))
        out = np.full(t.shape, np.nan)
        if t.size - k >= 10:
            out[k:] = self.simulate(t[k:], u[k:])
        return out

    def _scale(self, name):
        """The size a standard error of ``name`` is compared with."""
        v = abs(self.values[name])
        if name in ("offset", "h0"):  # may legitimately be 0: compare with the data range
            v = max(v, 0.01 * self.uncertainty.get("yscale", 0.0))
        return v

    def poorly_determined(self, rel=0.5):
        """Free names whose standard error exceeds ``rel`` times their size (or is inf).

        The size is ``|value|``; for ``offset`` and ``h0`` (which may be 0) at least 1 % of
        the measured displacement range.
        """
        return [n for n in self.free
                if not np.isfinite(self.stderr[n]) or self.stderr[n] > rel * self._scale(n)]

    def strong_correlations(self, threshold=0.95):
        """Pairs ``(a, b, r)`` of free names with ``|corr| >= threshold``."""
        pairs = []
        for i, a in enumerate(self.free):
            for j in range(i + 1, len(self.free)):
                r = self.correl[i, j]
                if np.isfinite(r) and abs(r) >= threshold:
                    pairs.append((a, self.free[j], float(r)))
        return pairs

    def to_dict(self):
        """The stage-model object of :mod:`piezo_control.io.stagefile` (format version 1).

        JSON-ready: every non-finite number (an unidentifiable standard error, the ``mse``
        of a failed fit) becomes ``None`` (JSON ``null``); a failed fit has
        ``"success": false`` and ``"status": "failed"``. The dict passes
        ``json.dumps(..., allow_nan=False)``, and :meth:`from_dict` reads it back.
        """
        return encode({
            "params": self.params.as_dict(),
            "offset": self.offset,
            "h0": self.h0,
            "free": list(self.free),
            "fixed": dict(self.fixed),
            "bounds": {k: list(v) for k, v in self.bounds.items()},
            "stderr": dict(self.stderr),
            "covariance": self.covar,
            "correlation": self.correl,
            "mse": self.mse,
            "rmse": self.rmse,
            "rmse_train": self.rmse,
            "validation": self.validation,
            "data": self.data,
            "warnings": list(self.warnings),
            "method": self.method,
            "success": self.success,
            "status": self.status,
            "converged": self.converged,
            "message": self.message,
            "nfev": self.nfev,
            "nit": self.nit,
            "ndata": self.ndata,
            "dt": self.dt,
            "elapsed": self.elapsed,
            "at_bounds": list(self.at_bounds),
            "uncertainty": dict(self.uncertainty),
            "preprocess": self.preprocess,
            "degenerate": self.degenerate,
        })

    def to_json(self, path):
        """Write the stage-model file (:meth:`to_dict`) to ``path``, atomically.

        The text is produced first (strict JSON: non-finite numbers are ``null``), written
        to a temporary file in the destination folder and moved onto ``path`` with
        :func:`os.replace`, so ``path`` is either the old file or the complete new one,
        never half-written. See :func:`piezo_control.io.stagefile.write_stage_model`.

        Parameters
        ----------
        path : str or os.PathLike

        Raises
        ------
        OSError
            If the folder does not exist or is not writable.
        """
        write_stage_model(path, self)

    @classmethod
    def from_dict(cls, data, *, source="<stage model>"):
        """The result stored in a stage-model object (the inverse of :meth:`to_dict`).

        The convergence history is not stored: it comes back empty. ``null`` values come
        back as documented in :mod:`piezo_control.io.stagefile` (an infinite standard error
        or variance, otherwise ``nan``).

        Raises
        ------
        ValueError
            If ``data`` is not a stage-model object (the message names ``source``).
        """
        m = decode(data, source)
        fit = m.fit
        values = dict(m.params.as_dict(), offset=m.offset, h0=m.h0)
        mse = math.nan if fit.get("mse") is None else float(fit["mse"])
        unc = {k: (math.inf if v is None and k == "condition" else v)
               for k, v in (fit.get("uncertainty") or {}).items()}
        status = fit.get("status") or "converged"
        return cls(
            params=m.params, offset=m.offset, h0=m.h0, mse=mse, rmse=m.rmse,
            nfev=int(fit.get("nfev") or 0), nit=int(fit.get("nit") or 0),
            success=bool(fit.get("success", True)), message=str(fit.get("message") or ""),
            method=str(fit.get("method") or "given"), values=values, free=m.free,
            fixed=m.fixed, bounds=m.bounds, stderr=m.stderr, covar=m.covariance,
            correl=m.correlation, history=np.zeros((0, 2)),
            at_bounds=tuple(fit.get("at_bounds") or ()), ndata=int(fit.get("ndata") or 0),
            dt=math.nan if fit.get("dt") is None else float(fit["dt"]),
            elapsed=float(fit.get("elapsed") or 0.0), uncertainty=unc, status=status,
            converged=bool(fit.get("converged", status == "converged")),
            validation=m.validation, data=m.data, warnings=list(fit.get("warnings") or ()),
            preprocess=fit.get("preprocess"))

    @classmethod
    def from_json(cls, path):
        """Read a stage-model file written by :meth:`to_json`, or a design file (written by
        ``identify --json`` or :meth:`piezo_control.Design.save`): its ``fit``.

        Parameters
        ----------
        path : str or os.PathLike

        Returns
        -------
        IdentificationResult
            With the same numbers as the result that wrote the file (floats round-trip
            exactly), an empty ``history``. A design file without a fit gives the bare
            result of its model (``method = "given"``, no uncertainty).

        Raises
        ------
        ValueError
            If the file cannot be read, is not a stage-model or design file, or a field is
            malformed (the message names the file and the field).
        """
        import os

        name = os.fspath(path)
        return cls.from_dict(stage_object(load_json(path), name), source=name)

    def sample(self, n, *, seed) -> Stages:
        """Stages drawn from the fit's uncertainty: ``N(values, covar)`` of the fitted names.

        Parameters
        ----------
        n : int
            Number of stages (``>= 1``).
        seed : int or None
            Seed of ``numpy.random.default_rng``: the same seed gives the same stages.

        Returns
        -------
        Stages
            ``n`` :class:`~piezo_control.BoucWenParams`; ``.nominal`` is :attr:`params`,
            ``.rel`` the relative standard error of each varied parameter, ``.kind``
            ``"covariance"`` and ``.rejected`` the draws discarded.

        Raises
        ------
        ValueError
            If the fit is :attr:`degenerate` (the message gives its reasons and what to
            do), no model parameter was fitted, a fitted one is not identifiable (infinite
            standard error: fix it or give a richer record), or more than ``20 n`` draws
            were needed (the message suggests sampling a box, ``--box REL``, or narrowing
            the uncertainty).

        Notes
        -----
        The fitted model parameters (of ``M, B, K, P, alpha, beta, gamma``; the sensor
        ``offset`` and ``h0`` do not define a stage) are drawn jointly from the normal law
        with the fit's mean and the corresponding block of :attr:`covar` (so their
        correlations are kept: the block is the marginal of the full law); the fixed ones
        keep their values exactly. A draw is rejected, counted in ``.rejected`` and
        replaced, when a drawn value leaves the fit's search bounds, when
        :class:`~piezo_control.BoucWenParams` refuses it, or when it loses the bound on
        ``|h|`` the fit has (``alpha >= 0``, ``beta >= 0``, ``beta + gamma > 0``). Draws
        are made in blocks of ``n`` (``z = mean + A ξ`` with ``A = V sqrt(Λ)`` from the
        eigen-decomposition of the covariance block, ``ξ`` standard normal), so the stages
        depend only on ``seed`` and ``n``.

        Examples
        --------
        >>> from piezo_control import PZS001
        >>> from piezo_control.identification import identify, synthetic_data
        >>> d = synthetic_data(PZS001, duration=2.0, dt=1e-3, noise=0.01, seed=1)
        >>> res = identify(d.t, d.u, d.y, method="least_squares", initial=PZS001)
        >>> st = res.sample(5, seed=0)
        >>> len(st), all(s.K == PZS001.K for s in st)
        (5, True)
        """
        n = integer("n", n, 1)
        if seed is not None:
            seed = integer("seed", seed, 0)
        if self.degenerate:
            raise ValueError("cannot sample stages from a degenerate fit: "
                             + "; ".join(self.degenerate_reasons()))
        names = [k for k in self.free if k in MODEL_NAMES]
        if not names:
            raise ValueError("cannot sample stages: no model parameter was fitted")
        bad = [k for k in names if not math.isfinite(self.stderr.get(k, math.inf))]
        if bad:
            raise ValueError(f"cannot sample stages: {', '.join(bad)} not identifiable "
                             "(infinite standard error); fix them or fit a richer record")
        idx = [self.free.index(k) for k in names]
        cov = np.asarray(self.covar, dtype=float)[np.ix_(idx, idx)]
        lam, vec = np.linalg.eigh(0.5 * (cov + cov.T))
        a = vec * np.sqrt(np.clip(lam, 0.0, None))
        mean = np.array([self.values[k] for k in names])
        lo = np.array([self.bounds[k][0] for k in names])
        hi = np.array([self.bounds[k][1] for k in names])
        base = self.params.as_dict()
        bounded = self.params.has_bounded_hysteresis
        rng = np.random.default_rng(seed)
        stages, rejected = [], 0
        while len(stages) < n:
            z = mean + rng.standard_normal((n, len(names))) @ a.T
            inside = np.all((z >= lo) & (z <= hi), axis=1)
            for row, ok in zip(z.tolist(), inside.tolist(), strict=True):
                if len(stages) == n:
                    break
                p = _stage(base, names, row) if ok else None
                if p is None or (bounded and not p.has_bounded_hysteresis):
                    rejected += 1
                else:
                    stages.append(p)
            if rejected > MAX_DRAWS_PER_STAGE * n:
                worst = max(names, key=lambda k: self.stderr[k] / max(abs(self.values[k]),
                                                                       1e-300))
                raise ValueError(
                    f"more than {MAX_DRAWS_PER_STAGE * n} draws rejected for n = {n} stages: "
                    "the fit's uncertainty reaches far outside its bounds or the model's "
                    f"domain (largest: {worst} +/- "
                    f"{100 * self.stderr[worst] / max(abs(self.values[worst]), 1e-300):.3g} "
                    "%); sample a box around the nominal instead (--box REL, e.g. --box "
                    "0.1), or narrow the uncertainty (record several amplitudes, fix the "
                    "weakly identified parameters)")
        rel = {k: self.stderr[k] / abs(self.values[k]) if self.values[k] else math.inf
               for k in names}
        return Stages(stages, nominal=self.params, rel=rel, kind="covariance", seed=seed,
                      rejected=rejected)

    def fit_report(self, correl_threshold=0.5):
        """A readable report: fit statistics, values ± standard errors, correlations."""
        lines = self._statistics_lines() + self._variable_lines()
        pairs = self.strong_correlations(correl_threshold)
        if pairs:
            lines.append(f"[[Correlations]] (|corr| >= {correl_threshold})")
            for a, b, r in sorted(pairs, key=lambda p: -abs(p[2])):
                lines.append(f"    C({a}, {b}) = {r:+.4f}")
        warnings = self._warnings()
        if warnings:
            lines += ["[[Warnings]]"] + [f"    {w}" for w in warnings]
        lines += [
            "[[Notes]]",
            "    standard errors: (N/N_eff) s² (JᵀJ)⁻¹ at the optimum (J = Jacobian of the model",
            "    output, N_eff the independent samples given the residuals' correlation time:",
            "    independent of the sampling rate). They describe the local curvature of",
            "    objective (3) only: optimistic where the model is wrong or the excitation poor.",
        ]
        return "\n".join(lines)

    def _status_text(self):
        if self.status == "converged":
            return "converged"
        if self.status == "failed":
            return "failed: no valid fit"
        if self.success:
            return ("budget exhausted: the search used max_evals before meeting its "
                    "tolerance; the polish converged from its best point (a local optimum; "
                    "raise max_evals to search further)")
        return "budget exhausted: max_evals was used before the search converged"

    def _statistics_lines(self):
        u = self.uncertainty
        lines = ["[[Fit statistics]]",
                 f"    method             = {self.method}",
                 f"    success            = {self.success}",
                 f"    status             = {self._status_text()}",
                 f"    message            = {self.message}",
                 f"    # data points      = {self.ndata} (dt = {self.dt:.6g} s)",
                 f"    # variables        = {len(self.free)}",
                 f"    # evaluations      = {self.nfev}",
                 f"    elapsed            = {self.elapsed:.2f} s",
                 f"    mse (objective 3)  = {self.mse:.6g} µm²",
                 f"    rmse               = {self.rmse:.6g} µm"]
        v = self.validation
        if v:
            rm = v.get("rmse")
            lines.append(f"    rmse (validation)  = {math.nan if rm is None else rm:.6g} µm "
                         f"on t in [{v['t0']:.6g}, {v['t1']:.6g}) s ({v['samples']} samples, "
                         "not fitted)")
        if "rho1" in u:  # not for a failed fit
            lines.append(f"    residual lag-1 autocorrelation = {u.get('rho1', 0.0):.3f} "
                         f"(covariance inflated x{u.get('inflation', 1.0):.3g})")
            if u.get("n_eff") is not None:
                ct = u.get("correlation_time")
                lines.append(f"    effective independent samples  = {u['n_eff']:.4g} "
                             + ("" if ct is None else f"(residual correlation time {ct:.3g} s)"))
            lines.append(f"    Jacobian condition number      = {u.get('condition', math.nan):.3g}")
        return lines

    def _variable_lines(self):
        lines = ["[[Variables]]"]
        width = max(len(n) for n in PARAM_NAMES)
        for n in PARAM_NAMES:
            v = self.values[n]
            if n in self.fixed:
                note = "(fixed)"
                if n == "K":
                    note = "(fixed: only M/K and B/K are identifiable from u -> y)"
                lines.append(f"    {n:<{width}} = {v: .7g} {note}")
                continue
            se = self.stderr[n]
            if not np.isfinite(se):
                err = "+/- inf (not identifiable)"
            else:
                rel = abs(se / v) * 100 if v != 0 else math.inf
                err = f"+/- {se:.3g} ({rel:.3g}%)" if math.isfinite(rel) else f"+/- {se:.3g}"
                if se > 0.5 * self._scale(n):
                    err += "  POORLY DETERMINED"
            lo, hi = self.bounds[n]
            extra = "  AT BOUND" if n in self.at_bounds else ""
            lines.append(f"    {n:<{width}} = {v: .7g} {err}{extra}  [bounds {lo:.4g}, {hi:.4g}]")
        return lines

    def _warnings(self):
        out = list(self.warnings)
        if self.status == "failed":
            out.append("the fit failed: the values are not a fit (see message)")
        elif self.uncertainty.get("singular") and not any(
                "singular Jacobian" in str(w) for w in out):
            out.append("singular Jacobian: not identifiable from this record: "
                       + ", ".join(self.uncertainty["singular"]))
        return out

    def __repr__(self):
        return (f"IdentificationResult(method={self.method!r}, success={self.success}, "
                f"status={self.status!r}, rmse={self.rmse:.4g}, nfev={self.nfev}, "
                f"params={self.params!r})")
