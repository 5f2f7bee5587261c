"""Monte Carlo studies of the ETSMC loop over mismatched stages, on any executor.

:func:`monte_carlo` runs one closed loop per stage (typically drawn by
:func:`~piezo_control.uncertainty.perturbed`) against a fixed controller model and design.
With the periodic trigger the runs go through the vectorised batch engine
(:mod:`piezo_control.engine.batch`) in chunks of lanes; with the continuous trigger each run
goes through :func:`~piezo_control.simulate`. :func:`simulate_batch` is the batch engine
returning one :class:`~piezo_control.EventResponse` per lane.

Executors
---------
``executor=`` takes any :class:`concurrent.futures.Executor`: a
``ProcessPoolExecutor`` (use the ``"spawn"`` context), or Dask's executor, locally::

    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1) as cluster, Client(cluster) as client:
        result = monte_carlo(stages, Step(1.0), 10.0, model=PZS001,
                             executor=client.get_executor())

or on a remote scheduler, with the same code::

    client = Client("tcp://host:8786")        # workers need piezo_control installed
    result = monte_carlo(stages, Step(1.0), 10.0, model=PZS001,
                         executor=client.get_executor())

Every task is a chunk of runs; its arguments must be picklable (references built from
module-level functions). The results do not depend on the executor, the number of workers
or the chunk size: each lane of the batch engine is computed independently of the others,
and each run's noise seed (with a :class:`~piezo_control.Sensor`) is
a pure function of the study seed and the run index
(:func:`piezo_control.run_seed`).
"""

from __future__ import annotations

import concurrent.futures
import math
import sys

import numpy as np

from ._validate import (
    as_actuator,
    as_executor,
    as_params,
    as_reference,
    as_sensor,
    boolean,
    choice,
    integer,
    n_samples,
    positive,
    study_seed,
)
from .engine.batch import (
    Lane,
    kernel_runs,
    lane_runs,
    run_batch,
    settling_times,
)
from .engine.records import STATUS
from .engine.stage import Stage
from .metrics import settling_time, steady_state_error
from .params import ETSMC, IDEAL_AMPLIFIER, PZS001, BoucWenParams
from .response import build_response
from .sensing import run_seed
from .simulate import simulate
from .smc import ETSMCPolicy

__all__ = ["simulate_batch", "batch_lanes", "monte_carlo", "MonteCarloResult", "METRICS"]

#: Per-run metrics of a :class:`MonteCarloResult`, in order.
METRICS = ("settling_time_s", "steady_state_error", "bias", "events", "updates_per_s",
           "max_abs_u", "success", "status")
#: Status of a run whose task raised an exception (recorded, never fatal to the study).
ERROR = -1
#: Fraction of the horizon over which the bias (mean x̃1) is taken.
BIAS_FRACTION = 0.2


def _broadcast(name, value, n, check):
    """``value`` repeated ``n`` times, or the sequence ``value`` (of length ``n``) checked."""
    if isinstance(value, (list, tuple)):
        if len(value) != n:
            raise ValueError(f"`{name}` has {len(value)} entries, expected {n}")
        return [check(v, f"{name}[{i}]") for i, v in enumerate(value)]
    return [check(value, name)] * n


def _as_model(value, name):
    return None if value is None else as_params(value, name)


def _as_design(value, name):
    if not isinstance(value, ETSMC):
        raise TypeError(f"`{name}` must be an ETSMC design, got {type(value).__name__}")
    return value


def _lanes(params, model, controller, actuator, y_limit, sensor=None):
    """Validated lanes from scalars or equal-length lists (the batch's broadcasting)."""
    sizes = {len(v) for v in (params, model, controller, actuator, sensor)
             if isinstance(v, (list, tuple))}
    if len(sizes) > 1:
        raise ValueError(f"the per-lane lists have different lengths {sorted(sizes)}")
    n = sizes.pop() if sizes else 1
    if n == 0:
        raise ValueError("no lanes: the per-lane lists are empty")
    stages = _broadcast("params", params, n, as_params)
    models = _broadcast("model", model, n, _as_model)
    designs = _broadcast("controller", controller, n, _as_design)
    acts = _broadcast("actuator", actuator, n, as_actuator)
    sensors = _broadcast("sensor", sensor, n, as_sensor)
    y_limit = positive("y_limit", y_limit) if y_limit != math.inf else math.inf
    return [Lane(st, st if md is None else md, c, a, y_limit, sn)
            for st, md, c, a, sn in zip(stages, models, designs, acts, sensors, strict=True)
            ], models, acts


def batch_lanes(params=PZS001, model=None, controller=ETSMC(), actuator=None, sensor=None,
                y_limit=1e3) -> list:
    """Validated lanes of the batch engine, one per entry of the per-lane lists.

    Each argument is one value shared by every lane or a list with one entry per lane (all
    lists of the same length), as for :func:`simulate_batch`. For a population of designs
    × stages, repeat the lists accordingly::

        pairs = [(d, st) for d in designs for st in stages]
        lanes = batch_lanes(params=[st for _, st in pairs], model=PZS001,
                            controller=[d for d, _ in pairs],
                            actuator=Actuator(tau=1e-4, u_min=0.0, u_max=150.0),
                            sensor=[Sensor(noise_std=1e-3, velocity="observer", seed=i)
                                    for i in range(len(pairs))])
        b = run_batch(lanes, Step(1.0), 1.0, 1e-4, window_start=0.5)   # metrics only

    Parameters
    ----------
    params, model : BoucWenParams or list, optional
        Stages and the models of their controllers (None: the stage itself).
    controller : ETSMC or list of ETSMC, optional
    actuator : Actuator or list, optional
    sensor : Sensor or list, optional
    y_limit : float, optional

    Returns
    -------
    list of Lane

    Raises
    ------
    TypeError, ValueError
        For invalid entries (the message names the argument and the lane), lists of
        different lengths, or what the batch engine does not run (:class:`~piezo_control.
        engine.batch.Lane`).
    """
    return _lanes(params, model, controller, actuator, y_limit, sensor)[0]


def _check_horizon(reference, T, dt):
    as_reference(reference)
    T = positive("T", T)
    dt = positive("dt", dt)
    if dt > T:
        raise ValueError(f"`dt` must not exceed the horizon T = {T!r}, got {dt!r}")
    return T, dt


def _responses(batch, lanes, models, acts, reference, T, dt, wall):
    grid = np.arange(n_samples(T, dt, rows=24)) * dt
    out = []
    for lane, md, act, run in zip(lanes, models, acts, lane_runs(batch), strict=True):
        policy = ETSMCPolicy(lane.model, lane.controller, act)
        out.append(build_response(run, grid, Stage(lane.stage, tau=lane.tau), reference,
                                  model=md,
                                  actuator=None if act is IDEAL_AMPLIFIER else act,
                                  policy=policy, controller=lane.controller,
                                  trigger="periodic", dt=dt, wall_time=wall))
    return out


def simulate_batch(reference, T, *, params: BoucWenParams | list = PZS001, model=None,
                   controller=ETSMC(), dt, actuator=None, sensor=None, y_limit=1e3,
                   max_events=5_000_000, progress=False) -> list:
    """The periodic ETSMC loop for many stages and designs at once (the batch engine).

    Each of ``params``, ``model``, ``controller``, ``actuator`` and ``sensor`` is one value
    (shared by every lane) or a list with one entry per lane (all lists of the same length):
    lists of designs and of stages of the same length run one lane per (design, stage)
    pair. Lane ``i`` gives the same response as ``simulate(reference, T, params=params[i],
    model=model[i], controller=controller[i], trigger="periodic", dt=dt,
    actuator=actuator[i], sensor=sensor[i])``: ``y`` to 1e-12 µm (in practice to the last
    bit), the same event instants, status and message (see
    :mod:`piezo_control.engine.batch`). The initial state is at rest. For metrics only
    (no responses) run :func:`~piezo_control.engine.batch.run_batch` on the lanes.

    Parameters
    ----------
    reference : Reference
    T, dt : float
        Horizon and sampling period, s (``dt <= T``).
    params, model : BoucWenParams or list, optional
        Stages, and the models their controllers use (None: the stage itself).
    controller : ETSMC or list of ETSMC, optional
    actuator : Actuator or list, optional
        Voltage limits and amplifier lag (None: none). A lag needs numba.
    sensor : Sensor or list, optional
        What each controller sees (None: exact ``y, ẏ``); noise with ``sensor.seed``, as
        :func:`~piezo_control.simulate` draws it (a shared sensor gives every lane the same
        noise). Velocity ``"exact"``, ``"difference"`` or ``"observer"``; needs numba.
    y_limit : float, optional
        A lane stops as diverged when ``|y|`` reaches it, µm.
    max_events : int, optional
    progress : bool, optional

    Returns
    -------
    list of EventResponse
        One per lane, on the sample instants.

    Raises
    ------
    TypeError, ValueError
        For invalid arguments (the message names the argument and the lane), lists of
        different lengths, or records too large for the memory budget.

    Examples
    --------
    >>> from piezo_control import ETSMC, Step
    >>> rs = simulate_batch(Step(1.0), 0.05, dt=1e-4,
    ...                     controller=[ETSMC(), ETSMC().replace(Ks=2.0)])
    >>> [r.success for r in rs], rs[0].n_events > 10
    ([True, True], True)
    """
    T, dt = _check_horizon(reference, T, dt)
    lanes, models, acts = _lanes(params, model, controller, actuator, y_limit, sensor)
    max_events = integer("max_events", max_events, 1)
    boolean("progress", progress)
    batch = run_batch(lanes, reference, T, dt, max_events=max_events, record="full",
                      progress=progress)
    return _responses(batch, lanes, models, acts, reference, T, dt, batch.wall_time)


# ----------------------------------------------------------------------------
# Per-run metrics
# ----------------------------------------------------------------------------
def _empty_metrics(n):
    m = {k: np.full(n, np.nan) for k in METRICS}
    m["events"] = np.zeros(n, dtype=np.int64)
    m["success"] = np.zeros(n, dtype=bool)
    m["status"] = np.full(n, ERROR, dtype=np.int64)
    return m


def _batch_metrics(b):
    """Metrics of every lane of a metrics-mode :class:`BatchRun` (failed lanes: NaN)."""
    n = b.status.size
    m = _empty_metrics(n)
    ok = b.status == 0
    m["settling_time_s"][:] = settling_times(b)
    m["steady_state_error"][ok] = b.sse[ok]
    m["bias"][ok] = b.bias_sum[ok] / b.bias_count
    m["events"][:] = b.events
    m["updates_per_s"][:] = b.events / np.where(b.t_end > 0, b.t_end, np.nan)
    m["max_abs_u"][:] = b.max_abs_u
    m["success"][:] = ok
    m["status"][:] = b.status
    return m


def _response_metrics(r, grid, band, window):
    """Metrics of one :class:`EventResponse` (continuous trigger), and x̃1 on ``grid``."""
    t, e = r.time, r.output("e")
    ok = bool(r.success)
    out = {"events": r.n_events, "max_abs_u": float(np.max(np.abs(r.u_events))),
           "updates_per_s": r.n_events / r.t_final if r.t_final > 0 else math.nan,
           "success": ok, "status": r.status}
    if ok:
        ts = settling_time(t, e, band)
        out.update(settling_time_s=ts, steady_state_error=steady_state_error(t, e, window),
                   bias=float(np.mean(e[t >= t[-1] * (1.0 - BIAS_FRACTION)])))
        eg = np.interp(grid, t, e)
    else:
        out.update(settling_time_s=math.nan, steady_state_error=math.nan, bias=math.nan)
        eg = np.full(grid.size, np.nan)
    return out, eg, r.message


# ----------------------------------------------------------------------------
# Tasks (module level: picklable for any executor)
# ----------------------------------------------------------------------------
def _periodic_task(lanes, models, acts, reference, T, dt, opts):
    keep = opts["keep_responses"]
    b = run_batch(lanes, reference, T, dt, max_events=opts["max_events"],
                  record="full" if keep else "metrics", band=opts["band"],
                  window=opts["window"], bias_fraction=BIAS_FRACTION,
                  grid_points=opts["grid_points"])
    out = {"metrics": _batch_metrics(b), "e_grid": b.e_grid, "grid": b.grid,
           "message": list(b.message)}
    if keep:
        out["responses"] = _responses(b, lanes, models, acts, reference, T, dt, b.wall_time)
    return out


def _continuous_task(kwargs_list, grid, opts):
    n = len(kwargs_list)
    m = _empty_metrics(n)
    eg = np.full((grid.size, n), np.nan)
    msgs, resps = [], []
    for j, kw in enumerate(kwargs_list):
        try:
            r = simulate(**kw)
            vals, eg[:, j], msg = _response_metrics(r, grid, opts["band"], opts["window"])
            for k, val in vals.items():
                m[k][j] = val
        except Exception as exc:   # a failing run is recorded, never fatal to the study
            r, msg = None, f"{type(exc).__name__}: {exc}"
        msgs.append(msg)
        resps.append(r if opts["keep_responses"] else None)
    out = {"metrics": m, "e_grid": eg, "grid": grid, "message": msgs}
    if opts["keep_responses"]:
        out["responses"] = resps
    return out


def _failed_chunk(n, grid, exc, keep):
    out = {"metrics": _empty_metrics(n), "e_grid": np.full((grid.size, n), np.nan),
           "grid": grid, "message": [f"{type(exc).__name__}: {exc}"] * n}
    if keep:
        out["responses"] = [None] * n
    return out


def _batch_runs(controller, act, sensor) -> bool:
    """Whether the periodic runs go through the batch engine (else per-run simulate()).

    The plain loop always does (numpy or numba); a lag, a sensor or the law ``"desired"``
    need numba and an estimator the kernel runs.
    """
    if act.tau is None and sensor is None and controller.law == "paper":
        return True
    return kernel_runs(controller, sensor)


class _Bar:
    """``monte carlo: k/N runs`` on stderr, rewritten in place (no dependency)."""

    def __init__(self, enabled, total):
        self.enabled, self.total, self.done = enabled, total, 0

    def add(self, k):
        self.done += k
        if self.enabled:
            end = "\n" if self.done >= self.total else ""
            print(f"\r  monte carlo: {self.done}/{self.total} runs", end=end, file=sys.stderr,
                  flush=True)


def monte_carlo(plants, reference, T, *, model, controller=ETSMC(), trigger="periodic",
                dt=1e-4, actuator=None, sensor=None, executor=None, chunksize=None, seed=None,
                progress=False, keep_responses=False, y_limit=1e3, max_events=5_000_000,
                band_fraction=0.02, window=1.0, grid_points=1000) -> MonteCarloResult:
    """Run the ETSMC loop on every stage of ``plants``; metrics per run, and their spread.

    Parameters
    ----------
    plants : sequence of BoucWenParams
        The stages (e.g. :func:`~piezo_control.uncertainty.perturbed`).
    reference : Reference
    T : float
        Horizon of every run, s.
    model : BoucWenParams or None
        The model the controller uses in every run (the nominal stage, typically); None
        gives each run a perfect model of its own stage.
    controller : ETSMC, optional
    trigger : {"periodic", "continuous"}, optional
        ``"periodic"`` (at ``t = k dt``) runs through the batch engine; ``"continuous"``
        (exact event instants) runs one :func:`~piezo_control.simulate` per stage.
    dt : float, optional
        Sampling period of the periodic trigger, s (ignored by the continuous trigger).
    actuator : Actuator, optional
        Voltage limits and amplifier lag.
    sensor : Sensor, optional
        Position noise, quantisation and velocity estimate; run ``i`` draws its noise with
        the seed :func:`~piezo_control.run_seed` ``(seed, i)``, so results do not depend on
        the executor. With a sensor or an amplifier lag the periodic runs go through the
        numba batch kernel when numba is installed and the batch engine runs the
        velocity estimate and the law (:mod:`piezo_control.engine.batch`), else through
        :func:`~piezo_control.simulate`: the same results either way.
    executor : concurrent.futures.Executor, optional
        Where the chunks run (module notes); None runs them in this process.
    chunksize : int, optional
        Runs per task. Default: all runs in one task serially; with an executor, half of
        the runs per task (periodic: the batch engine's cost per sample is mostly fixed,
        so few large chunks are fastest) or an eighth (continuous).
    seed : int, optional
        Study seed of the per-run noise seeds :func:`~piezo_control.run_seed` (default:
        fresh entropy, kept
        in ``.seed``).
    progress : bool, optional
        A progress line on stderr.
    keep_responses : bool, optional
        Also keep every run's :class:`~piezo_control.EventResponse` (memory: seven
        float64 series per sample and run); by default only the metrics are kept.
    y_limit, max_events : optional
        As for :func:`~piezo_control.simulate`.
    band_fraction, window : float, optional
        Settling band (fraction of ``|reference.amplitude|``) and steady-state window, s,
        as in :func:`~piezo_control.response_metrics`.
    grid_points : int, optional
        About this many points of ``x̃1`` kept per run for :meth:`MonteCarloResult.plot`.

    Returns
    -------
    MonteCarloResult

    Raises
    ------
    TypeError, ValueError
        For invalid arguments, before anything runs. A run that fails (diverges, or raises)
        is recorded in :attr:`MonteCarloResult.failures`.

    Notes
    -----
    The metrics, per run (:data:`METRICS`): ``settling_time_s`` and
    ``steady_state_error`` as :func:`~piezo_control.response_metrics` defines them on the
    sample instants (periodic) or the 1 ms grid (continuous), with ``inf`` for a run that
    never settles; ``bias``, the mean of ``x̃1`` over the last 20 % of the horizon (a
    constant offset the steady-state error's ``max |x̃1|`` would not tell apart from
    chattering); ``events`` (updates, ``t = 0`` included) and ``updates_per_s``;
    ``max_abs_u`` (V); ``success`` and ``status`` (0–4 as for
    :class:`~piezo_control.EventResponse`, -1 if the run raised). A failed run has NaN
    tracking metrics.

    Examples
    --------
    >>> from piezo_control import PZS001, Step
    >>> from piezo_control.uncertainty import perturbed
    >>> st = perturbed(PZS001, {"P": 0.1, "alpha": 0.1}, 4, seed=0)
    >>> mc = monte_carlo(st, Step(1.0), 0.2, model=PZS001, seed=1)
    >>> bool(mc.metrics["success"].all()), mc.metrics["events"].shape
    (True, (4,))
    """
    plants = list(plants) if not isinstance(plants, BoucWenParams) else [plants]
    if not plants:
        raise ValueError("`plants` is empty")
    stages = [as_params(p, f"plants[{i}]") for i, p in enumerate(plants)]
    as_reference(reference)
    T = positive("T", T)
    model = _as_model(model, "model")
    _as_design(controller, "controller")
    choice("trigger", trigger, ("periodic", "continuous"))
    act = as_actuator(actuator, "actuator")
    progress = boolean("progress", progress)
    keep = boolean("keep_responses", keep_responses)
    max_events = integer("max_events", max_events, 1)
    band = positive("band_fraction", band_fraction) * abs(reference.amplitude)
    if not band > 0:
        raise ValueError(f"the reference amplitude is {reference.amplitude!r}: no settling band")
    window = positive("window", window)
    grid_points = integer("grid_points", grid_points, 2)
    seed = study_seed(seed)
    executor = as_executor(executor)
    n = len(stages)
    if chunksize is None:
        chunksize = n if executor is None else max(1, math.ceil(n / (2 if trigger ==
                                                                     "periodic" else 8)))
    chunksize = integer("chunksize", chunksize, 1)
    opts = {"keep_responses": keep, "max_events": max_events, "band": band,
            "window": window, "grid_points": grid_points}
    starts = list(range(0, n, chunksize))
    tasks = []
    as_sensor(sensor, "sensor")
    per_run = trigger == "continuous" or not _batch_runs(controller, act, sensor)
    if not per_run:
        T, dt = _check_horizon(reference, T, dt)
        sensors = None if sensor is None else [sensor.replace(seed=run_seed(seed, i))
                                               for i in range(n)]
        lanes, models, acts = _lanes(stages, model, controller, act, y_limit, sensors)
        grid = np.arange(n_samples(T, dt))[::max(1, n_samples(T, dt) // grid_points)] * dt
        for s0 in starts:
            sl = slice(s0, s0 + chunksize)
            tasks.append((_periodic_task, (lanes[sl], models[sl], acts[sl], reference, T, dt,
                                           opts)))
    else:
        y_limit = positive("y_limit", y_limit) if y_limit != math.inf else math.inf
        common = {"reference": reference, "model": model, "controller": controller,
                  "trigger": trigger, "actuator": actuator, "y_limit": y_limit,
                  "max_events": max_events}
        if trigger == "periodic":
            T, dt = _check_horizon(reference, T, dt)
            common["dt"] = dt
            grid = np.arange(n_samples(T, dt))[::max(1, n_samples(T, dt) // grid_points)] * dt
        else:
            grid = np.linspace(0.0, T, grid_points + 1)
        kws = [{**common, "T": T, "params": st,
                **({} if sensor is None else {"sensor": sensor.replace(seed=run_seed(seed, i))})}
               for i, st in enumerate(stages)]
        for s0 in starts:
            tasks.append((_continuous_task, (kws[s0:s0 + chunksize], grid, opts)))
    bar = _Bar(progress, n)
    sizes = [min(chunksize, n - s0) for s0 in starts]
    parts = [None] * len(tasks)
    if executor is None:
        for i, (fn, args) in enumerate(tasks):
            try:
                parts[i] = fn(*args)
            except Exception as exc:   # recorded, never fatal
                parts[i] = _failed_chunk(sizes[i], grid, exc, keep)
            bar.add(sizes[i])
    else:
        futures = {executor.submit(fn, *args): i for i, (fn, args) in enumerate(tasks)}
        for f in concurrent.futures.as_completed(futures):
            i = futures[f]
            try:
                parts[i] = f.result()
            except Exception as exc:   # a lost worker, an unpicklable result: recorded
                parts[i] = _failed_chunk(sizes[i], grid, exc, keep)
            bar.add(sizes[i])
    return MonteCarloResult(parts, stages, grid, seed=seed, trigger=trigger, dt=dt if
                            trigger == "periodic" else None, reference=reference, T=T)


class MonteCarloResult:
    """What :func:`monte_carlo` returns.

    Attributes
    ----------
    metrics : dict of ndarray
        One array per name of :data:`METRICS`, one entry per run (in the order of
        ``plants``).
    plants : list of BoucWenParams
    grid : ndarray
        Common time grid of :attr:`e_grid`.
    e_grid : ndarray, shape (len(grid), runs)
        ``x̃1`` of every run on ``grid`` (NaN after a run stopped).
    messages : list of str
    responses : list of EventResponse or None
        With ``keep_responses=True`` (None for a run that raised).
    seed : int
        The study seed (see :func:`run_seed`).
    trigger, dt, reference, T
        The study's settings.
    """

    def __init__(self, parts, plants, grid, *, seed, trigger, dt, reference, T):
        self.plants, self.grid, self.seed = plants, grid, seed
        self.trigger, self.dt, self.reference, self.T = trigger, dt, reference, T
        self.metrics = {k: np.concatenate([p["metrics"][k] for p in parts]) for k in METRICS}
        self.e_grid = np.concatenate([p["e_grid"] for p in parts], axis=1)
        self.messages = [m for p in parts for m in p["message"]]
        self.responses = ([r for p in parts for r in p["responses"]]
                          if "responses" in parts[0] else None)

    def __len__(self):
        return len(self.plants)

    def run_seed(self, index) -> int:
        """The noise seed of run ``index`` (:func:`~piezo_control.run_seed` of the study's)."""
        return run_seed(self.seed, index)

    @property
    def failures(self) -> list:
        """Failed runs: ``{"index", "status", "status_name", "message"}`` each."""
        st = self.metrics["status"]
        return [{"index": i, "status": int(st[i]),
                 "status_name": STATUS.get(int(st[i]), "error"), "message": self.messages[i]}
                for i in np.flatnonzero(~self.metrics["success"]).tolist()]

    def worst(self) -> int | None:
        """Index of the worst successful run: the largest steady-state error (ties: the
        longer settling time); None if no run succeeded."""
        ok = np.flatnonzero(self.metrics["success"])
        if ok.size == 0:
            return None
        key = np.lexsort((self.metrics["settling_time_s"][ok],
                          self.metrics["steady_state_error"][ok]))
        return int(ok[key[-1]])

    def summary(self, quantiles=(0.05, 0.5, 0.95)) -> dict:
        """Failure and divergence rates, quantiles of each metric, the worst stage.

        Returns
        -------
        dict
            ``runs``; ``failure_rate`` (runs with ``success=False``, any reason);
            ``divergence_rate`` (status 3 or 4: non-finite or ``|y| >= y_limit``);
            ``metrics``: for each numeric metric, ``min``, ``max`` and the ``quantiles``
            over the successful runs (an infinite settling time counts as the largest);
            ``worst``: the run of :meth:`worst` with its index, stage and metrics.
        """
        m = self.metrics
        ok = m["success"]
        out = {"runs": len(self), "failure_rate": float(np.mean(~ok)),
               "divergence_rate": float(np.mean(np.isin(m["status"], (3, 4)))),
               "metrics": {}}
        for k in ("settling_time_s", "steady_state_error", "bias", "events",
                  "updates_per_s", "max_abs_u"):
            v = np.asarray(m[k][ok], dtype=float)
            if v.size == 0:
                continue
            row = {"min": float(v.min()), "max": float(v.max())}
            row.update({f"q{round(100 * q):02d}": float(np.quantile(v, q, method="linear"))
                        if np.all(np.isfinite(v)) else float(np.sort(v)[
                            min(v.size - 1, int(round(q * (v.size - 1))))])
                        for q in quantiles})
            out["metrics"][k] = row
        w = self.worst()
        out["worst"] = None if w is None else {
            "index": w, "stage": self.plants[w].as_dict(),
            **{k: m[k][w].item() for k in METRICS}}
        return out

    def to_pandas(self):
        """The metrics and each run's stage parameters as a ``pandas.DataFrame``.

        Raises
        ------
        ImportError
            If pandas is not installed.
        """
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("MonteCarloResult.to_pandas() needs pandas: "
                              "pip install pandas") from None
        df = pd.DataFrame({k: self.metrics[k] for k in METRICS})
        stages = pd.DataFrame([p.as_dict() for p in self.plants])
        df = pd.concat([df, stages], axis=1)
        df["message"] = self.messages
        df.index.name = "run"
        return df

    def plot(self, *, worst=3, quantile=0.05):
        """Envelope of ``x̃1`` over the runs, the worst runs, and histograms of the metrics.

        Parameters
        ----------
        worst : int, optional
            Number of worst runs (largest steady-state error) drawn.
        quantile : float, optional
            The shaded inner band is the ``[quantile, 1 - quantile]`` range at each time.

        Returns
        -------
        matplotlib.figure.Figure
            Top: min-max band, quantile band and median of ``x̃1`` over the successful runs
            on the common grid, with the worst runs; bottom: histograms of the settling
            time, the steady-state error and the update rate.
        """
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=(9, 6), layout="constrained")
        gs = fig.add_gridspec(2, 3)
        ax = fig.add_subplot(gs[0, :])
        ok = self.metrics["success"]
        e = self.e_grid[:, ok]
        if e.shape[1]:
            ax.fill_between(self.grid, e.min(axis=1), e.max(axis=1), color="C0", alpha=0.15,
                            label="min–max")
            lo, med, hi = np.quantile(e, [quantile, 0.5, 1.0 - quantile], axis=1)
            ax.fill_between(self.grid, lo, hi, color="C0", alpha=0.35,
                            label=f"{100 * quantile:g}–{100 * (1 - quantile):g} %")
            ax.plot(self.grid, med, color="C0", lw=1.0, label="median")
            sse = np.where(ok, self.metrics["steady_state_error"], -np.inf)
            for i in np.argsort(sse)[::-1][:min(worst, e.shape[1])].tolist():
                ax.plot(self.grid, self.e_grid[:, i], lw=0.8, label=f"run {i}")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("x̃1 [µm]")
        nfail = int((~ok).sum())
        ax.set_title(f"{len(self)} runs ({self.trigger} trigger), {nfail} failed",
                     fontsize="medium")
        ax.legend(loc="best", fontsize="small")
        for j, (k, label) in enumerate((("settling_time_s", "settling time [s]"),
                                        ("steady_state_error", "steady-state error [µm]"),
                                        ("updates_per_s", "updates per s"))):
            a = fig.add_subplot(gs[1, j])
            v = self.metrics[k][ok]
            v = v[np.isfinite(v)]
            if v.size:
                a.hist(v, bins=min(30, max(5, v.size // 5)), color="C1")
            a.set_xlabel(label)
        return fig

    def __repr__(self):
        return (f"<MonteCarloResult: {len(self)} runs ({self.trigger}), "
                f"{len(self.failures)} failed>")
