"""The one assessment of a run against a :class:`~piezo_control.Spec`, and pass rates.

Every study judges its runs here, with one vocabulary: a run **ran** (or *failed to run*,
with why: the engine refused it) and then **meets** or **misses** the specification,
naming each missed constraint with its value and its limit. A run that diverged, whose
trigger fell silent or that stopped early for another reason *misses* the specification
(every metric at its worst), with that reason.

The metrics are those of the tuner (:func:`piezo_control.studies.tune_metrics.run_metrics`):
settling time (last exit from the band ``band_fraction · |amplitude|``), the largest
``|x̃1|`` after the settling deadline, the update rate, the range of the commanded
voltage, the bias and the chattering after the deadline, and the chatter of the stack
voltage after it (ripple, dv/dt, AC power share above a frequency: exact, from the update
record, :mod:`piezo_control.analysis.chatter`). A **quiet trigger** is a miss of its own
(``"quiet"``): a hold longer than :data:`~piezo_control.engine.records.QUIET_GAP_S`
during which ``|x̃1|`` exceeds the spec's ``error`` in the window (the trigger (21) on the
mixed (µm, µm/s) error cannot see a position offset once the velocity has settled), named
``"quiet trigger with |x̃1| = 0.013 µm > 0.01 µm"``; a run that meets ``error`` cannot
have it. :func:`pass_rate` gives the
share of runs that meet the specification with its 95 % Wilson interval and the worst run
of each constraint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import tune_metrics as tm
from .spec import Spec

__all__ = ["Assessment", "assess", "assess_metrics", "failed_to_run", "PassRate", "pass_rate",
           "wilson_interval", "OUTCOMES"]

#: The outcomes of a run against a specification.
OUTCOMES = ("meets", "misses", "failed to run")

#: Per constraint: the metric, its unit, the words of a miss.
_WORDS = {
    "settling_time": ("settling_time_s", "s", "settling"),
    "error": ("error_um", "µm", "|x̃1| after the deadline"),
    "updates_per_s": ("updates_per_s", "/s", "updates"),
    "u_min": ("u_min_V", "V", "lowest command"),
    "u_max": ("u_max_V", "V", "highest command"),
    "bias": ("bias_um", "µm", "|bias|"),
    "chatter": ("chatter_um", "µm", "chattering"),
    "ripple": ("ripple_V", "V", "voltage ripple"),
    "dv_dt": ("dv_dt_V_s", "V/s", "dv/dt"),
    "hf_power": ("hf_power", "", "AC power share above hf_freq"),
    "quiet": ("quiet_error_um", "µm", "quiet trigger with |x̃1| ="),
}


def _g(x):
    x = float(x)
    return "never" if math.isinf(x) and x > 0 else f"{x:.4g}"


@dataclass(frozen=True)
class Assessment:
    """One run judged against a specification.

    Attributes
    ----------
    spec : Spec
    ran : bool
        False when the run could not be simulated at all (``reason`` says why).
    stopped : str or None
        The status of a run that ran but stopped before its horizon (``"diverged"``,
        ``"stalled"`` (a silent trigger), ``"zeno"``, ...), else None.
    reason : str
        Why it failed to run, or why it stopped early ("" otherwise).
    metrics : dict
        :data:`piezo_control.studies.tune_metrics.RUN_METRICS` (the worst values when it stopped).
    violations : dict
        ``{constraint: relative excess}`` of the constraints the spec sets (0: met).
    """

    spec: Spec
    ran: bool
    stopped: str | None
    reason: str
    metrics: dict = field(default_factory=dict)
    violations: dict = field(default_factory=dict)

    @property
    def meets(self) -> bool:
        """True when the run ran to its horizon and meets every constraint."""
        return self.ran and self.stopped is None and not self.missed

    @property
    def missed(self) -> tuple:
        """The constraints the run misses (a run that stopped early misses them all)."""
        return tuple(k for k, v in self.violations.items() if v > 0)

    @property
    def outcome(self) -> str:
        """``"meets"``, ``"misses"`` or ``"failed to run"`` (:data:`OUTCOMES`)."""
        if not self.ran:
            return "failed to run"
        return "meets" if self.meets else "misses"

    def miss_text(self, name) -> str:
        """``"settling 0.99 s > 0.3 s"``: the value and the limit of one constraint
        (``"settling never > 0.3 s"``; ``≤``, or ``≥`` for ``u_min``, where it is met)."""
        metric, unit, words = _WORDS[name]
        value = self.metrics.get(metric, math.nan)
        limit = self.spec.limit(name)
        if name == "bias":
            value = abs(value)
        missed = self.violations.get(name, 0) > 0
        op = ("<" if missed else "≥") if name == "u_min" else (">" if missed else "≤")
        if name == "hf_power":
            words = f"AC power share above {self.spec.hf_freq:g} Hz"
            return f"{words} {100 * value:.4g} % {op} {100 * limit:.4g} %"
        shown = _g(value)
        shown = shown if shown == "never" else f"{shown} {unit}"
        return f"{words} {shown} {op} {_g(limit)} {unit}"

    def describe(self) -> str:
        """The outcome in words: ``"meets the spec"``, ``"misses: error 0.012 µm > 0.01
        µm"``, ``"misses (diverged: ...)"`` or ``"failed to run: ..."``."""
        if not self.ran:
            return f"failed to run: {self.reason}"
        if self.meets:
            return "meets the spec"
        if self.stopped is not None:
            reason = self.reason
            if reason.startswith(f"{self.stopped}:"):     # the engine's message names it
                reason = reason[len(self.stopped) + 1:].lstrip()
            return f"misses ({self.stopped}: {reason})"
        return "misses: " + "; ".join(self.miss_text(k) for k in self.missed)

    def voltage_text(self) -> str:
        """The stack voltage's chatter over the error window in words: ``"stack voltage
        after 0.3 s: ripple 42.02 V, dv/dt 3.479e+05 V/s, 99.99 % of its AC power above
        100 Hz"`` (the share where it was measured); "" for a run that did not run."""
        m = self.metrics
        if not self.ran or "ripple_V" not in m or self.stopped is not None:
            return ""
        text = (f"stack voltage after {self.spec.window_start:g} s: ripple "
                f"{_g(m['ripple_V'])} V, dv/dt {_g(m['dv_dt_V_s'])} V/s")
        if "hf_power" in m:
            text += (f", {100 * m['hf_power']:.4g} % of its AC power above "
                     f"{self.spec.hf_freq:g} Hz")
        return text

    def as_dict(self) -> dict:
        """JSON-ready: outcome, missed constraints, reason and metrics (inf -> None)."""
        from ..io.stagefile import json_ready

        return json_ready({"outcome": self.outcome, "meets": self.meets,
                           "missed": list(self.missed), "stopped": self.stopped,
                           "reason": self.reason, "metrics": dict(self.metrics),
                           "violations": dict(self.violations)})


def failed_to_run(spec, reason) -> Assessment:
    """The assessment of a run that could not be simulated (``reason``: why)."""
    metrics = tm.failed_metrics()
    return Assessment(spec, False, None, str(reason), metrics, tm.violations(spec, metrics))


def assess_metrics(metrics, spec, *, stopped=None, reason="") -> Assessment:
    """The assessment of a run's :data:`~piezo_control.studies.tune_metrics.RUN_METRICS`.

    ``stopped`` (the status name) marks a run that ended before its horizon.
    """
    if not isinstance(spec, Spec):
        raise TypeError(f"`spec` must be a Spec, got {type(spec).__name__}")
    if stopped is not None:
        metrics = tm.failed_metrics()
    return Assessment(spec, True, stopped, reason, dict(metrics),
                      tm.violations(spec, metrics))


def assess(response, spec) -> Assessment:
    """Judge one run of :func:`~piezo_control.simulate` against ``spec``.

    Parameters
    ----------
    response : EventResponse
        A closed-loop run (its true error ``e = x̃1``, events and commanded voltages).
    spec : Spec

    Returns
    -------
    Assessment
        ``.outcome`` (``"meets"``/``"misses"``), ``.missed`` and ``.describe()``.

    Raises
    ------
    TypeError
        If ``spec`` is not a :class:`~piezo_control.Spec`.
    ValueError
        If the run ends before the settling deadline (the error window would be empty).

    Notes
    -----
    The settling time is the last exit of ``x̃1`` from the band ``band_fraction ·
    |amplitude|`` of the reference; the error, bias and chattering are taken over ``t >=
    spec.window_start`` (the settling deadline) to the end of the run; the update rate
    over the whole run (or the window, ``after_settling``). The same definitions as the
    tuner's (:func:`piezo_control.studies.tune_metrics.run_metrics`).

    Examples
    --------
    >>> from piezo_control import ETSMC, Design, Spec, Step, simulate
    >>> from piezo_control.studies.assessment import assess
    >>> d = Design(controller=ETSMC(c1=30, Ks=1500, sigma=0.5, mu=300))
    >>> a = assess(simulate(d, Step(1.0), 1.0), Spec(settling_time=0.3, error=0.01))
    >>> a.outcome, a.missed
    ('meets', ())
    >>> assess(simulate(d, Step(1.0), 1.0), Spec(settling_time=0.01)).describe()
    'misses: settling 0.1368 s > 0.01 s'
    """
    if not isinstance(spec, Spec):
        raise TypeError(f"`spec` must be a Spec, got {type(spec).__name__}")
    if not response.success:
        return assess_metrics({}, spec, stopped=response.status_name,
                              reason=response.message)
    band = spec.band_fraction * abs(response.reference.amplitude)
    u = np.asarray(response.u_events, dtype=float)
    metrics = tm.run_metrics(np.asarray(response.time), np.asarray(response.output("e")),
                             np.asarray(response.t_events), u, success=True, band=band,
                             window_start=spec.window_start,
                             after_settling=spec.after_settling,
                             actuator=getattr(response, "actuator", None),
                             hf_freq=spec.hf_freq)
    return assess_metrics(metrics, spec)


def wilson_interval(k, n, z=1.959963984540054) -> tuple:
    """The Wilson score interval of a proportion ``k/n`` (95 % for the default ``z``).

    Examples
    --------
    >>> lo, hi = wilson_interval(300, 300)
    >>> round(lo, 4), hi
    (0.9874, 1.0)
    """
    if n <= 0:
        return (0.0, 1.0)
    p = k / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


@dataclass(frozen=True)
class PassRate:
    """How many runs of a study meet the specification.

    Attributes
    ----------
    n, passed, failed_to_run : int
    rate : float
        ``passed / n``.
    interval : tuple of float
        95 % Wilson interval of the rate.
    worst : dict
        ``{constraint: (index, value)}``: the run with the worst value of each constraint
        the spec sets, and that value.
    missed : dict
        ``{constraint: number of runs that miss it}``, plus ``"stopped"``: runs that
        stopped early (diverged, silent trigger, ...).
    """

    n: int
    passed: int
    failed_to_run: int
    rate: float
    interval: tuple
    worst: dict
    missed: dict

    def describe(self) -> str:
        """``"meets the spec on 287 of 300 runs (95.7 %, 95 % CI 92.7-97.5 %)"``."""
        lo, hi = self.interval
        text = (f"meets the spec on {self.passed:,} of {self.n:,} runs "
                f"({100 * self.rate:.1f} %, 95 % CI {100 * lo:.1f}-{100 * hi:.1f} %)")
        if self.failed_to_run:
            text += f"; {self.failed_to_run:,} failed to run"
        return text


def pass_rate(assessments) -> PassRate:
    """The :class:`PassRate` of a sequence of :class:`Assessment` (one per run)."""
    items = list(assessments)
    n = len(items)
    passed = sum(a.meets for a in items)
    worst, missed = {}, {}
    for name, (metric, _, _) in _WORDS.items():
        limit_set = any(name in a.violations for a in items)
        if not limit_set:
            continue
        vals = np.array([a.metrics[metric] for a in items], dtype=float)
        if name == "bias":
            vals = np.abs(vals)
        i = int(np.argmin(vals)) if name == "u_min" else int(np.argmax(vals))
        worst[name] = (i, float(vals[i]))
        missed[name] = sum(a.violations.get(name, 0) > 0 for a in items)
    missed["stopped"] = sum(a.ran and a.stopped is not None for a in items)
    return PassRate(n=n, passed=passed, failed_to_run=sum(not a.ran for a in items),
                    rate=passed / n if n else math.nan, interval=wilson_interval(passed, n),
                    worst=worst, missed=missed)
