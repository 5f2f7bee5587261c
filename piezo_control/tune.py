"""Robust tuning of an ETSMC design for a specification: :class:`Spec`, :func:`tune`.

A user states what the loop must do — settle within a time, stay within an error after it,
use at most so many control updates per second, within a voltage range — and on which
stages it must do it: the stages their identification cannot rule out
(:meth:`~piezo_control.identify.IdentificationResult.sample`, or a box of relative errors
around the model, :func:`box_stages`, corners included). :func:`tune` searches the settings
of the ETSMC law (14) and trigger (21) (or a variant of either) for the design that uses
the **fewest updates per second while meeting the specification on every one of those
stages** (the worst case), with the toolbox's own optimiser (aDE-Jaya, the search of
:func:`~piezo_control.identify.identify`) and its exact engine, on any executor.

Every candidate is simulated on every stage and reference, with the actuator (voltage
limits, amplifier lag) and the sensor (noise, estimated velocity) of the study. Its
worst case over those runs is compared with the specification
(:func:`~piezo_control.tune_metrics.violations`): a design that meets every constraint is
*feasible*; among feasible designs the one with the lowest worst-case update rate wins;
if none is feasible, the one with the smallest total violation, and
:attr:`TuneResult.binding` says which constraint it cannot meet. The candidates' worst
cases give the reachable trade-off, :attr:`TuneResult.pareto` (settling time, error and
update rate, none of which can be improved without worsening another).

The search is deterministic for a given ``seed``: the optimiser's random numbers and every
run's noise seed derive from it, and every design is evaluated on the same noise.
"""

from __future__ import annotations

import math
import sys
import time
import warnings

import numpy as np

from . import tune_metrics as ev
from ._validate import (
    as_executor,
    boolean,
    choice,
    integer,
    positive,
    real,
    study_seed,
)
from .identify.optimisers import GLOBAL_METHODS
from .params import ETSMC, Actuator, BoucWenParams, DesignWarning, as_actuator, as_params
from .reference import as_reference
from .sensing import as_sensor, run_seed
from .spec import Spec
from .tune_result import TuneResult, rank

__all__ = ["Spec", "tune", "evaluate", "TuneResult", "box_stages", "DEFAULT_BOUNDS", "TUNABLE",
           "default_parameters"]

#: Search range of each tunable ETSMC setting: ``(low, high, scale)``.
DEFAULT_BOUNDS = {
    "c1": (1.0, 500.0, "log"), "Ks": (1.0, 1e5, "log"), "mu": (1e-3, 1e5, "log"),
    "sigma": (0.05, 0.95, "linear"), "L": (0.1, 1e3, "log"), "ki": (0.0, 1e4, "linear"),
    "ka": (0.0, 1e4, "linear"), "sigma_a": (0.0, 100.0, "linear"),
    "phi": (1e-4, 1e3, "log"), "sigma_r": (0.0, 0.5, "linear"),
    "lam": (1.0, 1e4, "log"), "theta_eta": (1e-4, 1.0, "log"),
    "theta_s": (1e-4, 1e3, "log"), "h_check": (1e-5, 1e-2, "log"),
    "t_min": (0.0, 1e-2, "linear"),
}
#: The ETSMC settings :func:`tune` can search.
TUNABLE = tuple(DEFAULT_BOUNDS)
#: Settings searched by default, per law and rule (in addition to ``c1, Ks, mu``).
_LAW_PARAMETERS = {"integral": ("ki",), "adaptive": ("ka",), "boundary": ("phi",)}
_RULE_PARAMETERS = {"relative": ("sigma_r",), "dynamic": ("lam",), "s_based": ("theta_s",),
                    "dwell": ("t_min",)}
#: Fitness offset of an infeasible design: above any update rate, so that every feasible
#: design is better than every infeasible one (the violation is added to it).
INFEASIBLE = 1e8


def default_parameters(law="paper", rule="paper") -> tuple:
    """The settings :func:`tune` searches by default for a law and a trigger rule.

    ``c1`` (surface (7)), ``Ks`` (switching gain) and ``mu`` (which sets the trigger
    threshold ``σμ/(L‖c‖)`` of (21) with ``σ`` and ``L`` fixed: only their product with
    ``μ`` matters to the law and the trigger), plus the variant's own setting.
    """
    return ("c1", "Ks", "mu") + _LAW_PARAMETERS.get(law, ()) + _RULE_PARAMETERS.get(rule, ())


def box_stages(params, rel=0.1, n_random=0, *, names=("P", "alpha", "beta", "gamma", "M", "B"),
               seed=0) -> list:
    """The corners of a box of relative errors around ``params``, and random draws in it.

    Parameters
    ----------
    params : BoucWenParams
        The nominal stage (the model).
    rel : float, optional
        Relative half-width of the box (0.1: ±10 %) for every parameter of ``names``.
    n_random : int, optional
        Uniform draws inside the box, added after the corners.
    names : tuple of str, optional
        The perturbed parameters (default: ``P, alpha, beta, gamma, M, B``: 64 corners).
    seed : int, optional
        Seed of the random draws.

    Returns
    -------
    list of BoucWenParams
        The ``2**len(names)`` valid corners (:func:`~piezo_control.uncertainty.perturbed`
        with ``kind="corners"``), then ``n_random`` uniform draws.
    """
    from .uncertainty import perturbed

    rel = real("rel", rel, positive=True)
    spread = dict.fromkeys(names, rel)
    stages = list(perturbed(params, spread, seed=seed, kind="corners"))
    n_random = integer("n_random", n_random, 0)
    if n_random:
        stages += list(perturbed(params, spread, n_random, seed=seed, kind="uniform"))
    return stages


class _Space:
    """The unit box ``[0, 1]^d`` mapped to ETSMC settings (log or linear per setting)."""

    def __init__(self, names, bounds):
        self.names = tuple(names)
        self.dim = len(self.names)
        self.bounds = {k: bounds[k] for k in self.names}

    def values(self, z):
        out = {}
        for x, name in zip(np.asarray(z, dtype=float).tolist(), self.names, strict=True):
            lo, hi, scale = self.bounds[name]
            x = min(1.0, max(0.0, x))
            out[name] = lo * (hi / lo) ** x if scale == "log" else lo + (hi - lo) * x
        return out

    def point(self, design):
        """The unit-box point of a design's settings (clipped to the box)."""
        z = []
        for name in self.names:
            lo, hi, scale = self.bounds[name]
            v = getattr(design, name)
            v = lo if v is None else v
            x = math.log(v / lo) / math.log(hi / lo) if scale == "log" and v > 0 else \
                ((v - lo) / (hi - lo) if scale != "log" else 0.0)
            z.append(min(1.0, max(0.0, x)))
        return np.array(z)


def _check_bounds(parameters, bounds):
    table = dict(DEFAULT_BOUNDS)
    if bounds is not None:
        if not isinstance(bounds, dict):
            raise TypeError(f"`bounds` must be a dict {{name: (low, high)}}, got "
                            f"{type(bounds).__name__}")
        for name, b in bounds.items():
            if name not in TUNABLE:
                raise ValueError(f"`bounds` has {name!r}, which is not a tunable setting; "
                                 f"tunable: {', '.join(TUNABLE)}")
            if not isinstance(b, (tuple, list)) or len(b) not in (2, 3):
                raise ValueError(f"`bounds[{name!r}]` must be (low, high) or (low, high, "
                                 f"'log'|'linear'), got {b!r}")
            lo = real(f"bounds[{name!r}][0]", b[0])
            hi = real(f"bounds[{name!r}][1]", b[1])
            scale = b[2] if len(b) == 3 else table[name][2]
            choice(f"bounds[{name!r}][2]", scale, ("log", "linear"))
            if not lo < hi:
                raise ValueError(f"`bounds[{name!r}]` must have low < high, got {b!r}")
            if scale == "log" and not lo > 0:
                raise ValueError(f"`bounds[{name!r}]`: a log scale needs low > 0, got {b!r}")
            table[name] = (lo, hi, scale)
    for name in parameters:
        if name not in TUNABLE:
            raise ValueError(f"`parameters` has {name!r}, which is not a tunable setting; "
                             f"tunable: {', '.join(TUNABLE)}")
    if len(set(parameters)) != len(parameters) or not parameters:
        raise ValueError(f"`parameters` must name distinct settings, got {parameters!r}")
    return table


class _Study:
    """The fixed part of a tuning study: stages, references, engine settings, executor."""

    def __init__(self, *, model, plants, references, spec, actuator, sensor, trigger, dt,
                 y_limit, executor, chunksize, seed, progress, engine):
        self.model, self.plants, self.references, self.spec = model, plants, references, spec
        self.sensor, self.executor, self.progress = sensor, executor, progress
        self.actuator, self.trigger, self.dt = actuator, trigger, dt
        self.seed = seed
        n_refs = len(references)
        self.sensors = [None if sensor is None else sensor.replace(
            seed=run_seed(seed, i * n_refs + j))
            for i in range(len(plants)) for j in range(n_refs)]
        self.common = {"T": spec.T, "dt": dt, "trigger": trigger, "model": model,
                       "actuator": actuator, "y_limit": y_limit, "max_events": 5_000_000,
                       "engine": engine, "opts": {"band_fraction": spec.band_fraction,
                                "window_start": spec.window_start,
                                "after_settling": spec.after_settling}}
        self.runs_per_design = len(plants) * n_refs
        self.chunksize = chunksize
        self.n_runs = 0
        self.run_time = 0.0

    def jobs(self, design):
        refs = self.references
        return [(design, st, ref, self.sensors[i * len(refs) + j])
                for i, st in enumerate(self.plants) for j, ref in enumerate(refs)]

    def evaluate(self, designs):
        """Per design: the list of its run metrics (stages × references, in order)."""
        t0 = time.perf_counter()
        jobs = [job for d in designs for job in self.jobs(d)]
        n = len(jobs)
        if self.executor is None:
            rows = ev.evaluate_chunk(jobs, self.common)
        else:
            per = 1 if ev.use_batch(self.common) else 4    # the batch engine: big chunks
            size = self.chunksize or max(1, math.ceil(n / (per * _workers(self.executor))))
            parts = [self.executor.submit(ev.evaluate_chunk, jobs[i:i + size], self.common)
                     for i in range(0, n, size)]
            rows = [m for f in parts for m in f.result()]
        self.n_runs += n
        self.run_time += time.perf_counter() - t0
        k = self.runs_per_design
        return [rows[i * k:(i + 1) * k] for i in range(len(designs))]


def _workers(executor):
    """Workers of a process or thread pool (its ``_max_workers``); 2 for other executors."""
    n = getattr(executor, "_max_workers", None)
    return n if isinstance(n, int) and n > 0 else 2


class _Problem:
    """The optimiser's view of a study: a batch objective on the unit box.

    Duck-types :class:`~piezo_control.identify.optimisers.Problem` for
    :func:`~piezo_control.identify.optimisers.ade_jaya` (``space.dim``, ``mse``,
    ``nfev``, ``atol``); every evaluation is recorded in :attr:`history`.
    """

    atol = 0.0

    def __init__(self, study, space, base, budget, t0):
        self.study, self.space, self.base = study, space, base
        self.budget, self.t0 = budget, t0
        self.nfev = 0
        self.generation = 0
        self.history = []

    def design(self, z):
        with warnings.catch_warnings():   # (16) is checked by TuneResult.check, not here
            warnings.simplefilter("ignore", DesignWarning)
            return self.base.replace(**self.space.values(z))

    def mse(self, z):
        z = np.atleast_2d(z)
        designs = [self.design(row) for row in z]
        results = self.study.evaluate(designs)
        f = np.empty(len(designs))
        for i, (d, rows) in enumerate(zip(designs, results, strict=True)):
            rec = _record(d, rows, self.study.spec, self.space.names, self.generation)
            self.history.append(rec)
            f[i] = rec["fitness"]
        self.nfev += len(designs)
        self.generation += 1
        if self.study.progress:
            feas = sum(r["feasible"] for r in self.history)
            best = min(self.history, key=rank)
            print(f"tune: {self.nfev}/{self.budget} designs, {feas} feasible, best "
                  f"{_fitness_text(best)} ({time.perf_counter() - self.t0:.1f} s)",
                  file=sys.stderr, flush=True)
        return f


def _fitness_text(rec):
    if rec["feasible"]:
        return f"{rec['updates_per_s']:.0f} updates/s (feasible)"
    return f"violation {rec['violation']:.3g} ({rec['binding']})"


def _record(design, rows, spec, names, generation):
    worst = ev.worst_case(rows)
    viol = ev.violations(spec, worst)
    total = float(sum(viol.values()))
    feasible = total == 0.0
    rate = worst["updates_per_s"]
    fitness = (rate if math.isfinite(rate) else INFEASIBLE) if feasible else INFEASIBLE + total
    binding = _binding(spec, worst, viol)
    rec = {name: getattr(design, name) for name in names}
    rec.update(worst)
    rec.update(feasible=feasible, violation=total, fitness=fitness, binding=binding,
               violations=viol, generation=generation, design=design)
    return rec


def _binding(spec, worst, viol):
    """The constraint that limits the design: the worst violated one, else the tightest."""
    bad = {k: v for k, v in viol.items() if v > 0}
    if bad:
        return max(bad, key=lambda k: (bad[k], k))
    ratios = {}
    for field, metric, sense in ev.CONSTRAINTS:
        if field not in viol or field in ("u_min", "u_max"):
            continue
        limit, value = getattr(spec, field), worst[metric]
        ratios[field] = (abs(value) if sense == "abs" else value) / limit
    return max(ratios, key=lambda k: (ratios[k], k)) if ratios else None


def _study(model, plants, references, spec, actuator, sensor, trigger, dt, seed, executor,
           chunksize, y_limit, progress, engine):
    """The validated :class:`_Study` of :func:`tune` and :func:`evaluate`."""
    model = as_params(model, "model")
    if plants is None:
        plants = [model]
    if isinstance(plants, BoucWenParams):
        plants = [plants]
    plants = [as_params(p, f"plants[{i}]") for i, p in enumerate(plants)]
    if not plants:
        raise ValueError("`plants` is empty")
    refs = list(references) if isinstance(references, (list, tuple)) else [references]
    if not refs:
        raise ValueError("`references` is empty")
    for i, r in enumerate(refs):
        as_reference(r, f"references[{i}]")
        if not abs(r.amplitude) > 0:
            raise ValueError(f"`references[{i}]` has amplitude {r.amplitude!r}: no settling "
                             "band")
    if not isinstance(spec, Spec):
        raise TypeError(f"`spec` must be a Spec, got {type(spec).__name__}")
    if actuator is None and (math.isfinite(spec.u_min) or math.isfinite(spec.u_max)):
        actuator = Actuator(u_min=spec.u_min, u_max=spec.u_max)
    actuator = as_actuator(actuator)
    sensor = as_sensor(sensor)
    choice("trigger", trigger, ("periodic", "continuous"))
    dt = positive("dt", dt)
    if trigger == "periodic" and dt >= spec.T:
        raise ValueError(f"`dt` must be below the horizon {spec.T!r} s, got {dt!r}")
    seed = study_seed(seed)
    executor = as_executor(executor)
    if chunksize is not None:
        chunksize = integer("chunksize", chunksize, 1)
    y_limit = positive("y_limit", y_limit)
    progress = boolean("progress", progress)

    choice("engine", engine, ev.ENGINES)
    study = _Study(model=model, plants=plants, references=refs, spec=spec, actuator=actuator,
                   sensor=sensor, trigger=trigger, dt=dt, y_limit=y_limit, executor=executor,
                   chunksize=chunksize, seed=seed, progress=progress, engine=engine)
    ev.use_batch(study.common)          # engine="batch" that cannot run: the error now
    return study


def evaluate(design, model, *, plants=None, references, spec, actuator=None, sensor=None,
             trigger="periodic", dt=1e-4, seed=0, executor=None, chunksize=None,
             y_limit=1e3, engine="auto") -> dict:
    """One design's metrics on every run of a study, their worst case and the verdict.

    The evaluation :func:`tune` applies to each candidate, for any design: use it to check
    a chosen design on other stages (a hidden set), another sensor seed or a longer
    horizon (``Spec(horizon=...)``).

    Parameters
    ----------
    design : ETSMC
    model, plants, references, spec, actuator, sensor, trigger, dt, executor, chunksize, \
y_limit, engine
        As for :func:`tune`.
    seed : int, optional
        Study seed of the noise (run ``(i, j)``: ``run_seed(seed, i · len(references) +
        j)``); ``TuneResult.seed`` reproduces the tuner's runs.

    Returns
    -------
    dict
        ``runs`` (one metrics dict per stage × reference, stage-major), ``worst`` (their
        worst case, :func:`~piezo_control.tune_metrics.worst_case`), ``violations`` (relative
        excess per constraint), ``feasible`` and ``binding``.

    Examples
    --------
    >>> from piezo_control import ETSMC, PZS001, Spec, Step
    >>> from piezo_control.tune import evaluate
    >>> out = evaluate(ETSMC(c1=30, Ks=1500, sigma=0.5, mu=300), PZS001,
    ...                references=Step(1.0), spec=Spec(settling_time=0.3, error=0.01))
    >>> out["feasible"], len(out["runs"])
    (True, 1)
    """
    if not isinstance(design, ETSMC):
        raise TypeError(f"`design` must be an ETSMC design, got {type(design).__name__}")
    study = _study(model, plants, references, spec, actuator, sensor, trigger, dt, seed,
                   executor, chunksize, y_limit, False, engine)
    runs = study.evaluate([design])[0]
    rec = _record(design, runs, study.spec, (), 0)
    return {"runs": runs, "worst": {k: rec[k] for k in ev.RUN_METRICS},
            "violations": rec["violations"], "feasible": rec["feasible"],
            "binding": rec["binding"]}


def tune(model, *, plants=None, references, spec, actuator=None, sensor=None, law="paper",
         rule="paper", trigger="periodic", dt=1e-4, base=None, parameters=None, bounds=None,
         budget=200, popsize=None, start=None, baseline=None, seed=None, executor=None,
         chunksize=None, y_limit=1e3, margin=0.0, engine="auto", method="ade-jaya",
         progress=False) -> TuneResult:
    """Search the ETSMC settings that meet ``spec`` on every stage with the fewest updates.

    Parameters
    ----------
    model : BoucWenParams
        The stage model the controller uses (the identified one).
    plants : sequence of BoucWenParams, optional
        The stages the design must work on (worst case), e.g.
        :meth:`~piezo_control.identify.IdentificationResult.sample` or
        :func:`box_stages`; default ``[model]`` alone (a nominal design).
    references : Reference or sequence of Reference
        The commands of the study (e.g. ``Step(1.0)``); the worst case is over stages ×
        references.
    spec : Spec
    actuator : Actuator, optional
        Voltage limits and amplifier lag of the stage; default: an ideal amplifier
        clipping to ``[spec.u_min, spec.u_max]``.
    sensor : Sensor, optional
        Position noise, quantisation, velocity estimate (default: exact ``y`` and ``ẏ``).
        Run ``(stage i, reference j)`` uses the noise seed
        ``run_seed(study seed, i · len(references) + j)`` for every design.
    law, rule : str, optional
        The law variant and trigger rule of the designs (:class:`~piezo_control.ETSMC`).
    trigger : {"periodic", "continuous"}, optional
        The controller checked at ``t = k dt`` (an implementation on a board), or the
        exact event instants (``dt`` unused).
    dt : float, optional
        Sampling period, s.
    base : ETSMC, optional
        The settings that are not searched (default: the paper's, with ``σ = 0.5``).
    parameters : sequence of str, optional
        The searched settings (:func:`default_parameters` of the law and rule).
    bounds : dict, optional
        ``{name: (low, high[, "log"|"linear"])}`` overriding :data:`DEFAULT_BOUNDS`.
    budget : int, optional
        Designs evaluated by the search (each on every stage and reference).
    popsize : int, optional
        Population of aDE-Jaya (default ``max(8, 4 · len(parameters))``, at most
        ``budget // 2``).
    start : ETSMC, optional
        A design placed in the first population (clipped to the bounds).
    baseline : ETSMC, optional
        A design evaluated on the same runs for comparison (default: the paper's,
        :class:`~piezo_control.ETSMC()` with the study's law and rule).
    seed : int, optional
        Seed of the search and of the noise (default: fresh entropy, kept in
        :attr:`TuneResult.seed`).
    executor : concurrent.futures.Executor, optional
        Where the runs go (a spawn process pool, Dask's ``client.get_executor()``);
        None: in this process. The result does not depend on it.
    chunksize : int, optional
        Runs per task on the executor (default: a generation shared out in one task per
        worker with the batch engine, four per worker with :func:`~piezo_control.simulate`).
    y_limit : float, optional
        A run with ``|y| >= y_limit`` µm is stopped as diverged (failed).
    method : {"ade-jaya", "de"}, optional
        The optimiser: aDE-Jaya (adaptive differential evolution hybridised with Jaya, the
        default of :func:`~piezo_control.identify.identify`) or scipy's
        :func:`~scipy.optimize.differential_evolution` (whole generations per call).
    engine : {"auto", "batch", "scalar"}, optional
        How the runs are simulated: the numba batch engine
        (:mod:`piezo_control.engine.batch`, periodic trigger) for every run it supports and
        :func:`~piezo_control.simulate` for the others (``"auto"``); the batch engine only
        (an error if a run needs another); or :func:`~piezo_control.simulate` for every run.
        The metrics are the same (the bias to about 1e-15 relative); the batch engine is
        about 100 times faster with a lag and a sensor.
    margin : float, optional
        Safety margin in ``[0, 1)``: the search meets ``spec.tightened(margin)`` (every
        limit but the voltage range ``margin`` tighter), so that the chosen design keeps
        room on stages and noise it was not tuned on. :attr:`TuneResult.spec` is the
        tightened specification, :attr:`TuneResult.target` the one given.
    progress : bool, optional
        One line per generation on stderr.

    Returns
    -------
    TuneResult

    Raises
    ------
    TypeError, ValueError
        For invalid arguments, before anything runs.

    Notes
    -----
    The objective, in the worst case over the runs: with ``V`` the sum of the relative
    excesses over the constraints (:func:`~piezo_control.tune_metrics.violations`), a
    design's fitness is its update rate if ``V = 0``, else ``1e8 + V``. aDE-Jaya keeps a
    trial only if it is at least as fit as its parent, so the search first reaches
    feasibility, then lowers the update rate. A failed run (divergence, non-finite
    state, stalled trigger, engine refusal) counts as the worst value of every metric.

    Examples
    --------
    >>> from piezo_control import PZS001, Spec, Step, tune
    >>> res = tune(PZS001, references=Step(1.0), spec=Spec(settling_time=0.2, horizon=0.4),
    ...            budget=8, seed=0)
    >>> res.n_designs, res.best.law
    (8, 'paper')
    """
    t_start = time.perf_counter()
    if not isinstance(spec, Spec):
        raise TypeError(f"`spec` must be a Spec, got {type(spec).__name__}")
    target, spec = spec, spec.tightened(margin)
    study = _study(model, plants, references, spec, actuator, sensor, trigger, dt, seed,
                   executor, chunksize, y_limit, progress, engine)
    base = ETSMC(sigma=0.5, law=law, rule=rule) if base is None else base
    if not isinstance(base, ETSMC):
        raise TypeError(f"`base` must be an ETSMC design, got {type(base).__name__}")
    if base.law != law or base.rule != rule:
        base = base.replace(law=law, rule=rule)
    parameters = tuple(default_parameters(law, rule) if parameters is None else parameters)
    table = _check_bounds(parameters, bounds)
    space = _Space(parameters, table)
    choice("method", method, tuple(GLOBAL_METHODS))
    budget = integer("budget", budget, 4)
    if popsize is None:
        popsize = max(8, 4 * space.dim)
    popsize = min(integer("popsize", popsize, 4), max(4, budget // 2))
    for name, d in (("start", start), ("baseline", baseline)):
        if d is not None and not isinstance(d, ETSMC):
            raise TypeError(f"`{name}` must be an ETSMC design, got {type(d).__name__}")
    baseline = ETSMC(law=law, rule=rule) if baseline is None else baseline
    search_seed = np.random.SeedSequence([study.seed, 1]).generate_state(1)[0]
    problem = _Problem(study, space, base, budget, t_start)
    x0 = None if start is None else space.point(start.replace(law=law, rule=rule))
    rng = np.random.default_rng(int(search_seed))
    _, _, _, converged, message = GLOBAL_METHODS[method](
        problem, rng, popsize=popsize, max_evals=budget, tol=0.0, x0=x0)
    base_rec = _record(baseline, study.evaluate([baseline])[0], study.spec, parameters, -1)
    return TuneResult(problem.history, base_rec, spec=study.spec, model=study.model,
                      plants=study.plants, references=study.references,
                      actuator=study.actuator, sensor=study.sensor, trigger=study.trigger,
                      dt=study.dt, parameters=parameters, bounds=space.bounds,
                      seed=study.seed, n_runs=study.n_runs, run_time=study.run_time,
                      wall_time=time.perf_counter() - t_start, generations=problem.generation,
                      target=target,
                      message=message if converged else f"budget of {budget} designs used")
