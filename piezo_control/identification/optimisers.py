"""The optimisers of :func:`~piezo_control.identification.identify`, all on the unit box.

* :func:`ade_jaya` — the hybrid adaptive DE (JADE) / Jaya search (see the Notes of
  :func:`~piezo_control.identification.identify`);
* :func:`scipy_de` — :func:`scipy.optimize.differential_evolution`, whole population per call;
* :func:`least_squares_fit` — the local trust-region refinement (also the polish);
* :func:`global_search` — a global method with independent restarts.

Each global method returns ``(z_best, f_best, nit, converged, message)``; ``converged`` is
False exactly when the evaluation budget ran out first.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
from scipy import optimize

__all__ = ["Problem", "ade_jaya", "scipy_de", "least_squares_fit", "global_search",
           "fd_jacobian", "restart_seeds", "BUDGET_MESSAGE"]

#: The message of a global run stopped by ``max_evals``.
BUDGET_MESSAGE = "maximum number of evaluations reached"


class Problem:
    """Objective (3) over a search space, counting evaluations and keeping the history.

    ``y`` holds the fitted samples: all of the model's output, or those selected by the
    boolean ``mask`` (the rest, e.g. a validation window, is simulated but not fitted).
    Diverging or invalid candidates get a finite ``penalty`` (it keeps the optimisers'
    statistics finite); :attr:`all_penalised` tells whether every candidate so far got it.
    """

    def __init__(self, model, y, space, *, profile_offset=False, offset_bounds=None,
                 progress=False, nfev=0, t0=None, mask=None):
        self.model = model
        self.mask = mask  #: samples of the model output that are fitted (None: all)
        self.y = y
        self.n = y.size
        self.space = space
        self.profile_offset = profile_offset
        self.offset_bounds = offset_bounds
        self.nfev = nfev
        self.history = []  # (nfev, best mse)
        self.best = math.inf
        self.progress = progress
        self.t0 = time.perf_counter() if t0 is None else t0
        self._last_print = -math.inf
        # |y| <= MAX_ABS (checked with the record), so these are finite
        self.penalty = 1e6 * (float(np.var(y)) + float(np.mean(y)) ** 2 + 1.0)
        # absolute tolerance on the objective: noise-free data can reach mse = 0
        self.atol = 1e-12 * float(np.mean(y**2))

    def fresh(self, *, progress=None):
        """A copy with no evaluation counted yet (same data, space and settings)."""
        return Problem(self.model, self.y, self.space, profile_offset=self.profile_offset,
                       offset_bounds=self.offset_bounds,
                       progress=self.progress if progress is None else progress, t0=self.t0,
                       mask=self.mask)

    @property
    def all_penalised(self):
        """True while no candidate has given a finite objective below the penalty."""
        return not self.best < self.penalty

    def outputs(self, z):
        out = self.model.outputs(self.space.theta(z))
        return out if self.mask is None else out[:, self.mask]

    def mse(self, z):
        """Objective (3) for rows ``z`` of the unit box (offset profiled when requested)."""
        z = np.atleast_2d(z)
        r = self.y[None, :] - self.outputs(z)
        with np.errstate(all="ignore"):
            if self.profile_offset:
                lo, hi = self.offset_bounds
                r = r - np.clip(np.mean(r, axis=1), lo, hi)[:, None]
            f = np.mean(r * r, axis=1)
        f = np.where(np.isfinite(f) & (f < self.penalty), f, self.penalty)
        self.nfev += z.shape[0]
        self.record(float(f.min()))
        return f

    def record(self, f):
        """Note an objective value ``f`` after an evaluation: best so far and history."""
        if f < self.best:
            self.best = f
        self.history.append((self.nfev, self.best))
        self.report()

    def profiled_offset(self, z, default):
        """The offset eliminated at ``z`` (``default`` if the response there diverges)."""
        r = self.y - self.outputs(z[None, :])[0]
        lo, hi = self.offset_bounds
        with np.errstate(all="ignore"):
            off = float(np.clip(np.mean(r), lo, hi))
        return off if math.isfinite(off) else default

    def report(self, force=False):
        """Print the progress line to stderr (about once a second, or now if ``force``)."""
        if not self.progress:
            return
        now = time.perf_counter() - self.t0
        if force or now - self._last_print >= 1.0:
            self._last_print = now
            print(f"identify: nfev={self.nfev:7d}  best mse={self.best:.6g}  "
                  f"rmse={math.sqrt(self.best):.6g}  ({now:.1f} s)", file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------
# aDE-Jaya
# ----------------------------------------------------------------------------
def _latin_hypercube(rng, n, d):
    """``n`` points of a Latin hypercube in ``[0, 1]^d``."""
    return (rng.permuted(np.tile(np.arange(n), (d, 1)), axis=1).T + rng.random((n, d))) / n


class _Adaptation:
    """The adapted quantities of aDE-Jaya: JADE's ``mu_F``, ``mu_CR`` and ``P(Jaya)``."""

    C = 0.1  # JADE learning rate

    def __init__(self):
        self.mu_f, self.mu_cr = 0.5, 0.5
        self.p_jaya = 0.5
        self.succ = {"de": 1.0, "jaya": 1.0}
        self.tried = {"de": 2.0, "jaya": 2.0}

    def sample(self, rng, npop):
        """``F ~ Cauchy(mu_F, 0.1)`` in ``(0, 1]`` and ``CR ~ N(mu_CR, 0.1)`` in ``[0, 1]``."""
        F = self.mu_f + 0.1 * rng.standard_cauchy(npop)
        while np.any(F <= 0):
            bad = F <= 0
            F[bad] = self.mu_f + 0.1 * rng.standard_cauchy(int(bad.sum()))
        F = np.minimum(F, 1.0)
        CR = np.clip(rng.normal(self.mu_cr, 0.1, npop), 0.0, 1.0)
        return F, CR

    def update(self, F, CR, better, use_jaya):
        de_ok = better & ~use_jaya
        c = self.C
        if np.any(de_ok):
            sf, scr = F[de_ok], CR[de_ok]
            self.mu_f = (1 - c) * self.mu_f + c * float(np.sum(sf**2) / np.sum(sf))
            self.mu_cr = (1 - c) * self.mu_cr + c * float(np.mean(scr))
        for key, mask in (("jaya", use_jaya), ("de", ~use_jaya)):
            self.succ[key] = 0.9 * self.succ[key] + float(np.sum(better & mask))
            self.tried[key] = 0.9 * self.tried[key] + float(np.sum(mask))
        rate_j = self.succ["jaya"] / self.tried["jaya"]
        rate_d = self.succ["de"] / self.tried["de"]
        self.p_jaya = float(np.clip(rate_j / (rate_j + rate_d + 1e-300), 0.1, 0.9))


def _de_trials(rng, pop, order, archive, F, CR):
    """DE/current-to-pbest/1/bin with an archive (JADE)."""
    npop, d = pop.shape
    n_pbest = max(2, int(math.ceil(0.1 * npop)))
    pbest = pop[order[rng.integers(0, n_pbest, npop)]]
    r1 = (np.arange(npop) + rng.integers(1, npop, npop)) % npop
    union = np.vstack([pop, archive])
    r2 = rng.integers(0, union.shape[0], npop)
    clash = (r2 == np.arange(npop)) | (r2 == r1)
    r2[clash] = (r2[clash] + 1 + rng.integers(0, union.shape[0] - 1, int(clash.sum()))) % \
        union.shape[0]
    mutant = pop + F[:, None] * (pbest - pop) + F[:, None] * (pop[r1] - union[r2])
    cross = rng.random((npop, d)) < CR[:, None]
    cross[np.arange(npop), rng.integers(0, d, npop)] = True
    return np.where(cross, mutant, pop)


def _jaya_trials(rng, pop, best, worst):
    """Jaya move (Rao 2016) ``X + r1 (X_best - |X|) - r2 (X_worst - |X|)``; ``|X| = X``."""
    r_a, r_b = rng.random(pop.shape), rng.random(pop.shape)
    return pop + r_a * (best - pop) - r_b * (worst - pop)


def _stop_reason(problem, f, pop, best_hist, tol, stall=30):
    """Why the search should stop now, or ``None``; appends the best value to ``best_hist``."""
    fmin = float(f.min())
    if float(f.max()) - fmin <= tol * fmin + problem.atol \
            or float(np.ptp(pop, axis=0).max()) < 1e-9:
        return "population converged"
    best_hist.append(fmin)
    if len(best_hist) > stall and best_hist[-stall - 1] - fmin <= tol * fmin + problem.atol:
        return f"best value improved by less than tol over the last {stall} generations"
    return None


def ade_jaya(problem, rng, *, popsize, max_evals, tol, x0=None):
    """aDE-Jaya on the unit box: adaptive DE (JADE) hybridised with Jaya moves.

    Returns ``(z_best, f_best, nit, converged, message)``.
    """
    npop = popsize
    pop = _latin_hypercube(rng, npop, problem.space.dim)
    if x0 is not None:
        pop[0] = x0
    f = problem.mse(pop)
    adapt = _Adaptation()
    archive = np.empty((0, pop.shape[1]))
    nit, best_hist = 0, []
    message, converged = BUDGET_MESSAGE, False
    while problem.nfev + npop <= max_evals:
        nit += 1
        order = np.argsort(f, kind="stable")
        F, CR = adapt.sample(rng, npop)
        trial_de = _de_trials(rng, pop, order, archive, F, CR)
        trial_jaya = _jaya_trials(rng, pop, pop[order[0]], pop[order[-1]])
        use_jaya = rng.random(npop) < adapt.p_jaya
        trial = np.where(use_jaya[:, None], trial_jaya, trial_de)
        # bounds: move half-way from the parent to the violated bound
        trial = np.where(trial < 0.0, 0.5 * pop, trial)
        trial = np.where(trial > 1.0, 0.5 * (pop + 1.0), trial)
        ft = problem.mse(trial)
        # greedy selection and adaptation
        better, keep = ft < f, ft <= f
        adapt.update(F, CR, better, use_jaya)
        archive = np.vstack([archive, pop[better]])
        if archive.shape[0] > npop:
            archive = archive[rng.choice(archive.shape[0], npop, replace=False)]
        pop = np.where(keep[:, None], trial, pop)
        f = np.where(keep, ft, f)
        reason = _stop_reason(problem, f, pop, best_hist, tol)
        if reason is not None:
            message, converged = reason, True
            break
    i = int(np.argmin(f))
    return pop[i].copy(), float(f[i]), nit, converged, message


# ----------------------------------------------------------------------------
# scipy's differential evolution
# ----------------------------------------------------------------------------
def scipy_de(problem, rng, *, popsize, max_evals, tol, x0=None):
    """scipy's differential_evolution, whole population per call (``vectorized=True``)."""
    d = problem.space.dim
    mult = max(1, int(math.ceil(popsize / d)))
    maxiter = max(1, (max_evals - problem.nfev) // (mult * d) - 1)

    def func(zt):  # zt has shape (d, S)
        return problem.mse(np.asarray(zt).T)

    res = optimize.differential_evolution(
        func, [(0.0, 1.0)] * d, popsize=mult, maxiter=maxiter, tol=tol, atol=problem.atol,
        polish=False, init="latinhypercube", updating="deferred", vectorized=True,
        x0=x0, rng=rng,
    )
    message = str(res.message)
    if not res.success and "maximum number of iterations" in message.lower():
        message = BUDGET_MESSAGE + f" ({message})"
    return np.clip(res.x, 0.0, 1.0), float(res.fun), int(res.nit), bool(res.success), message


#: The global methods by name.
GLOBAL_METHODS = {"ade-jaya": ade_jaya, "de": scipy_de}


def restart_seeds(seed, runs):
    """The :class:`numpy.random.SeedSequence` of each of ``runs`` global runs.

    Run ``k`` is seeded by child ``k`` of ``SeedSequence(seed)`` (a pure function of the
    study seed and the run index). ``seed`` may be an int, None (fresh entropy) or a
    :class:`numpy.random.Generator` (one integer is drawn from it as the study seed).
    """
    if isinstance(seed, np.random.Generator):
        seed = int(seed.integers(2**63))
    return np.random.SeedSequence(seed).spawn(runs)


def _global_run(problem, method, seed_seq, popsize, max_evals, tol, x0):
    """One global run on a fresh copy of ``problem`` (picklable: runs on any executor).

    Returns ``(z, f, nit, converged, message, nfev, history)``; ``nfev`` and the history's
    counts are those of this run alone.
    """
    problem = problem.fresh()
    z, f, nit, converged, message = GLOBAL_METHODS[method](
        problem, np.random.default_rng(seed_seq), popsize=popsize, max_evals=max_evals,
        tol=tol, x0=x0)
    return z, f, nit, converged, message, problem.nfev, problem.history


def global_search(problem, method, seed, *, popsize, max_evals, restarts, tol, x0=None,
                  executor=None):
    """A global method with independent restarts (fresh population each), best run kept.

    The ``restarts + 1`` runs (fewer if ``max_evals`` cannot give each at least two
    populations' worth) each get an equal share of ``max_evals`` and their own seed
    (:func:`restart_seeds`); run 0 starts from ``x0`` when given. The runs are independent,
    so they give the same result whether they run here one after the other or on an
    ``executor`` (any :class:`concurrent.futures.Executor`). ``problem`` counts the
    evaluations of all runs and keeps their history (in run order). Returns
    ``(z_best, f_best, nit, converged, message)``; the message lists every run's best value.
    """
    runs = max(1, min(restarts + 1, max_evals // (2 * popsize)))
    share = max_evals // runs
    seeds = restart_seeds(seed, runs)
    args = [(problem, method, seeds[k], popsize, share, tol, x0 if k == 0 else None)
            for k in range(runs)]
    if executor is None:
        outs = [_global_run(*a) for a in args]
    else:
        quiet = problem.fresh(progress=False)
        futures = [executor.submit(_global_run, quiet, *a[1:]) for a in args]
        outs = [f.result() for f in futures]
    best = min(range(runs), key=lambda k: (outs[k][1], k))
    for out in outs:
        problem.history += [(problem.nfev + c, v) for c, v in out[6]]
        problem.nfev += out[5]
        problem.record(float(out[1]))
    zg, fg, _, converged, message = outs[best][:5]
    nit = sum(o[2] for o in outs)
    message = f"{message} (best of {runs} run(s): " + \
        ", ".join(f"{o[1]:.4g}" for o in outs) + ")"
    return zg, fg, nit, converged, message


# ----------------------------------------------------------------------------
# Local refinement
# ----------------------------------------------------------------------------
def fd_jacobian(func, z, step=1e-5):
    """Central-difference Jacobian of the batch function ``func`` at ``z`` (one batch call).

    Points are clipped to the unit box, so the stencil becomes one-sided at a bound.
    """
    d = z.size
    up = np.clip(z + step * np.eye(d), 0.0, 1.0)
    dn = np.clip(z - step * np.eye(d), 0.0, 1.0)
    vals = func(np.vstack([up, dn]))
    h = (up - dn)[np.arange(d), np.arange(d)]
    return ((vals[:d] - vals[d:]) / h[:, None]).T


def least_squares_fit(problem, z0, *, max_evals, xtol=1e-10, ftol=1e-12):
    """Local least-squares refinement (trust-region reflective) on the unit box.

    Returns ``(z, f, nfev, converged, message)``; ``converged`` is False when scipy stopped
    at its evaluation budget (or failed).
    """
    sq = math.sqrt(problem.n)
    cap = math.sqrt(problem.penalty)  # |residual| of a diverging candidate (finite sums)

    def batch_res(z):
        yhat = problem.outputs(z)
        problem.nfev += z.shape[0]
        with np.errstate(all="ignore"):
            r = (yhat - problem.y[None, :]) / sq
            return np.where(np.abs(r) < cap, r, cap)

    def fun(z):
        r = batch_res(z[None, :])[0]
        problem.record(float(np.dot(r, r)))
        return r

    def jac(z):
        return fd_jacobian(batch_res, z)

    z0 = np.clip(z0, 0.0, 1.0)
    budget = max(10, (max_evals - problem.nfev) // (2 * z0.size + 1))
    res = optimize.least_squares(fun, z0, jac=jac, bounds=(0.0, 1.0), method="trf",
                                 x_scale="jac", xtol=xtol, ftol=ftol, gtol=1e-12,
                                 max_nfev=budget)
    message = str(res.message)
    if res.status == 0:
        message = f"{BUDGET_MESSAGE} ({message})"
    return res.x, float(2 * res.cost), int(res.nfev), res.status > 0, message
