"""What a closed loop must achieve: :class:`Spec`, the one specification of every study.

A :class:`Spec` states the settling deadline, the error allowed after it, the budget of
control updates, the voltage range and optional limits on the bias and the chattering,
and on the chatter of the stack voltage (ripple, dv/dt, power share above a frequency).
The tuner searches a design that meets it, the studies (:func:`~piezo_control.simulate`,
:func:`~piezo_control.monte_carlo`, :func:`~piezo_control.compare`) assess their runs
against it, and a :class:`~piezo_control.Design` carries it in its design file.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

from .._validate import boolean, extended_real, real

__all__ = ["Spec"]


@dataclass(frozen=True)
class Spec:
    """What a closed loop must achieve, in the worst case over the stages of a study.

    Parameters
    ----------
    settling_time : float, optional
        Latest settling time, s: the last exit of ``x̃1`` from the band
        ``band_fraction · |amplitude|`` (2 % by default). ``inf``: no requirement.
    error : float, optional
        Largest ``|x̃1|`` after the settling deadline, µm: over ``t >= settling_time``
        (or, without a settling requirement, over the second half of the horizon).
    updates_per_s : float, optional
        Budget of control updates per second (over the whole run, or after the deadline
        with ``after_settling=True``).
    u_min, u_max : float, optional
        Range of the commanded voltage, V. Unless the study's actuator is given, the
        tuner's actuator clips the command to this range.
    bias : float, optional
        Largest ``|mean x̃1|`` over the error window, µm (None: no requirement).
    chatter : float, optional
        Largest chattering amplitude (half the peak-to-peak ``x̃1``) over the error
        window, µm (None: no requirement).
    ripple : float, optional
        Largest peak-to-peak of the stack voltage (the amplifier's output) over the error
        window, V (None: no requirement).
    dv_dt : float, optional
        Largest rate of the stack voltage over the error window, V/s (None: no
        requirement); for an ideal amplifier the largest ``|Δu|/Δt`` between consecutive
        updates (:mod:`piezo_control.analysis.chatter`).
    hf_power : float, optional
        Largest share, in ``(0, 1]``, of the stack voltage's AC power (mean removed) above
        ``hf_freq`` over the error window (None: no requirement). Measured from the update
        record: the tuner evaluates a spec that sets it with the scalar engine.
    hf_freq : float, optional
        The frequency of ``hf_power``, Hz (> 0; default 100 Hz).
    band_fraction : float, optional
        Settling band as a fraction of the reference amplitude.
    after_settling : bool, optional
        Count the update rate over the error window only.
    horizon : float, optional
        Length of every run, s. Default: ``settling_time + max(0.7, settling_time)``
        (1 s for a 0.3 s deadline), or 1 s without a settling requirement.

    Raises
    ------
    TypeError, ValueError
        For a non-numeric, NaN, non-positive limit (``u_min``/``u_max`` may be any
        real or infinite, with ``u_min < u_max``), or a horizon that ends before the
        settling deadline.

    Examples
    --------
    >>> from piezo_control import Spec
    >>> spec = Spec(settling_time=0.3, error=0.01, updates_per_s=2000, u_min=0, u_max=150)
    >>> spec.T, spec.window_start
    (1.0, 0.3)
    """

    settling_time: float = math.inf
    error: float = math.inf
    updates_per_s: float = math.inf
    u_min: float = -math.inf
    u_max: float = math.inf
    bias: float | None = None
    chatter: float | None = None
    ripple: float | None = None
    dv_dt: float | None = None
    hf_power: float | None = None
    hf_freq: float = 100.0
    band_fraction: float = 0.02
    after_settling: bool = False
    horizon: float | None = None

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        for name in ("settling_time", "error", "updates_per_s"):
            value = extended_real(f"Spec.{name}", getattr(self, name))
            if not value > 0:
                raise ValueError(f"Spec.{name} must be > 0 (inf: no requirement), got "
                                 f"{getattr(self, name)!r}")
            put(name, value)
        for name in ("u_min", "u_max"):
            put(name, extended_real(f"Spec.{name}", getattr(self, name)))
        if not self.u_min < self.u_max:
            raise ValueError(f"Spec.u_min must be < Spec.u_max, got u_min={self.u_min!r}, "
                             f"u_max={self.u_max!r}")
        for name in ("bias", "chatter", "ripple", "dv_dt", "hf_power"):
            if getattr(self, name) is not None:
                put(name, real(f"Spec.{name}", getattr(self, name), positive=True))
        if self.hf_power is not None and not self.hf_power <= 1:
            raise ValueError(f"Spec.hf_power must lie in (0, 1] (a share of the power), got "
                             f"{self.hf_power!r}")
        put("hf_freq", real("Spec.hf_freq", self.hf_freq, positive=True))
        put("band_fraction", real("Spec.band_fraction", self.band_fraction, positive=True))
        if not self.band_fraction < 1:
            raise ValueError(f"Spec.band_fraction must lie in (0, 1), got "
                             f"{self.band_fraction!r}")
        put("after_settling", boolean("Spec.after_settling", self.after_settling))
        if self.horizon is not None:
            put("horizon", real("Spec.horizon", self.horizon, positive=True))
            if math.isfinite(self.settling_time) and not self.horizon > self.settling_time:
                raise ValueError(f"Spec.horizon must exceed Spec.settling_time = "
                                 f"{self.settling_time!r} s, got {self.horizon!r}")

    @property
    def T(self) -> float:
        """The horizon of every run, s."""
        if self.horizon is not None:
            return self.horizon
        if math.isfinite(self.settling_time):
            return self.settling_time + max(0.7, self.settling_time)
        return 1.0

    @property
    def window_start(self) -> float:
        """Start of the error window, s (the settling deadline, or half the horizon)."""
        return self.settling_time if math.isfinite(self.settling_time) else 0.5 * self.T

    def limit(self, name) -> float | None:
        """The limit of the constraint ``name`` of an assessment: the field of that name,
        or for ``"quiet"`` (a quiet trigger holding an offset) the ``error``."""
        return self.error if name == "quiet" else getattr(self, name)

    def as_dict(self) -> dict:
        """The fields as a dict."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data) -> Spec:
        """The specification of :meth:`as_dict` or of a JSON file (``null``: the default,
        e.g. an open limit written as ``null`` by strict JSON)."""
        if not isinstance(data, dict):
            raise TypeError(f"a Spec needs a dict of its fields, got {type(data).__name__}")
        names = {f.name: f.default for f in fields(cls)}
        unknown = sorted(set(data) - set(names))
        if unknown:
            raise ValueError(f"unknown Spec field(s) {', '.join(map(repr, unknown))}")
        return cls(**{k: (names[k] if v is None else v) for k, v in data.items()})

    def tightened(self, margin) -> Spec:
        """This specification with every limit but the voltage range ``margin`` tighter.

        ``settling_time``, ``error``, ``updates_per_s``, ``bias``, ``chatter``, ``ripple``,
        ``dv_dt`` and ``hf_power`` are multiplied by ``1 - margin`` (``margin`` in
        ``[0, 1)``); the horizon and ``hf_freq`` stay.
        """
        margin = real("margin", margin, nonneg=True)
        if not margin < 1:
            raise ValueError(f"`margin` must lie in [0, 1), got {margin!r}")
        if margin == 0:
            return self
        k = 1.0 - margin
        changes = {name: getattr(self, name) * k for name in
                   ("settling_time", "error", "updates_per_s", "bias", "chatter", "ripple",
                    "dv_dt", "hf_power")
                   if getattr(self, name) is not None}
        return replace(self, horizon=self.T, **changes)

    def describe(self) -> str:
        """The specification in words, one constraint per clause."""
        parts = []
        if math.isfinite(self.settling_time):
            parts.append(f"settling ≤ {self.settling_time:g} s "
                         f"({100 * self.band_fraction:g} % band)")
        if math.isfinite(self.error):
            parts.append(f"|x̃1| ≤ {self.error:g} µm for t ≥ {self.window_start:g} s")
        if math.isfinite(self.updates_per_s):
            parts.append(f"≤ {self.updates_per_s:g} updates/s" +
                         (" after settling" if self.after_settling else ""))
        if math.isfinite(self.u_min) or math.isfinite(self.u_max):
            parts.append(f"u in [{self.u_min:g}, {self.u_max:g}] V")
        if self.bias is not None:
            parts.append(f"|bias| ≤ {self.bias:g} µm")
        if self.chatter is not None:
            parts.append(f"chattering ≤ {self.chatter:g} µm")
        if self.ripple is not None:
            parts.append(f"voltage ripple ≤ {self.ripple:g} V")
        if self.dv_dt is not None:
            parts.append(f"dv/dt ≤ {self.dv_dt:g} V/s")
        if self.hf_power is not None:
            parts.append(f"≤ {100 * self.hf_power:g} % of the voltage's AC power above "
                         f"{self.hf_freq:g} Hz")
        return ", ".join(parts) if parts else "no requirement"
