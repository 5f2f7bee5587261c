"""Argument validation shared by the whole toolbox: one place for the error messages.

Every public entry point validates its arguments once, here, and every check raises a
built-in exception whose message names the argument and the value, e.g.
``ValueError("`dt` must be > 0, got -1.0")``. Inner layers trust what they are given.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

__all__ = [
    "real",
    "extended_real",
    "positive",
    "integer",
    "boolean",
    "choice",
    "block_name",
    "instance",
    "as_executor",
    "study_seed",
    "real_array",
    "signal",
    "signals",
    "finite_result",
    "n_samples",
    "check_memory",
    "positive_text",
    "MEMORY_BUDGET",
]

#: Largest array allocation (bytes) a single run may ask for before it is refused up front.
MEMORY_BUDGET = 4 * 2**30


def real(label: str, value, *, positive=False, nonneg=False) -> float:
    """``value`` as a finite float, or raise naming ``label``.

    Parameters
    ----------
    label : str
        How the argument is named in messages (e.g. ``"`dt`"`` or ``"ETSMC.mu"``).
    value : object
        The value to check (``bool`` and complex are refused, numpy scalars accepted).
    positive, nonneg : bool, optional
        Also require ``value > 0`` or ``value >= 0``.

    Raises
    ------
    TypeError
        If ``value`` is not a real number.
    ValueError
        If it is not finite (huge integers included) or out of range.
    """
    value = extended_real(label, value, allow_inf=False)
    if positive and value <= 0:
        raise ValueError(f"{label} must be > 0, got {value!r}")
    if nonneg and value < 0:
        raise ValueError(f"{label} must be >= 0, got {value!r}")
    return value


def extended_real(label: str, value, *, allow_inf=True) -> float:
    """``value`` as a float that may be ``±inf`` but not NaN (e.g. a voltage limit)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{label} must be a real number, got {value!r}")
    try:
        value = float(value)
    except OverflowError:
        raise ValueError(f"{label} must be finite, got an integer of "
                         f"{len(str(abs(int(value))))} digits") from None
    if math.isnan(value) or not (allow_inf or math.isfinite(value)):
        raise ValueError(f"{label} must be finite{' or ±inf' if allow_inf else ''}, "
                         f"got {value!r}")
    return value


def positive(name: str, value) -> float:
    """``value`` as a finite float ``> 0``; ``name`` is the bare argument name."""
    return real(f"`{name}`", value, positive=True)


def integer(name: str, value, minimum: int | None = None, maximum: int | None = None) -> int:
    """``value`` as an ``int`` in ``[minimum, maximum]`` (``bool`` refused)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise TypeError(f"`{name}` must be an integer, got {value!r}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ValueError(f"`{name}` must be an integer >= {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ValueError(f"`{name}` must be an integer <= {maximum}, got {value!r}")
    return value


def boolean(name: str, value) -> bool:
    """``value`` as a ``bool`` (only ``True``/``False`` accepted)."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"`{name}` must be True or False, got {value!r}")
    return bool(value)


def choice(name: str, value, options):
    """``value`` if it is one of ``options`` (compared with ``==``), else ``ValueError``."""
    if not isinstance(value, str) or value not in options:
        raise ValueError(f"`{name}` must be one of {', '.join(map(repr, options))}; "
                         f"got {value!r}")
    return value


def block_name(name):
    """A python-control block name: ``None`` or a string."""
    if name is not None and not isinstance(name, str):
        raise TypeError(f"`name` must be a string, got {type(name).__name__}")
    return name


def instance(value, cls, name, what):
    """``value`` if it is a ``cls``, else ``TypeError``: ```name` must be what, got ...``."""
    if not isinstance(value, cls):
        raise TypeError(f"`{name}` must be {what}, got {type(value).__name__}")
    return value


def real_array(name: str, value, *, ndim=1, finite=True) -> np.ndarray:
    """``value`` as a float array of dimension ``ndim`` (complex, bool, text refused)."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged input
        raise ValueError(f"`{name}` must be an array of real numbers: {exc}") from None
    if arr.dtype == bool or arr.dtype.kind not in "iuf":
        raise TypeError(f"`{name}` must hold real numbers, got dtype {arr.dtype}")
    arr = arr.astype(float)
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"`{name}` must be {ndim}-D, got shape {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"`{name}` must be finite (it holds NaN or inf)")
    return arr


def signal(name: str, value):
    """A finite real number (as ``float``) or array of them (as a float array).

    For the numeric arguments of the element-wise formulas (``bouc_wen_rate``, the law
    (8)): a scalar is checked like :func:`real`, anything else like :func:`real_array`
    of any dimension. NaN and inf are refused, naming ``name``.
    """
    if isinstance(value, (numbers.Number, np.generic)) or value is None \
            or isinstance(value, (str, bytes)):
        return real(f"`{name}`", value)
    return real_array(name, value, ndim=None)


def signals(**named):
    """:func:`signal` of each keyword argument, which must also broadcast together.

    Returns the checked values in the order given.
    """
    values = [signal(name, v) for name, v in named.items()]
    try:
        np.broadcast_shapes(*(np.shape(v) for v in values))
    except ValueError:
        shapes = ", ".join(f"`{n}` {np.shape(v)}" for n, v in zip(named, values, strict=True))
        raise ValueError(f"the arguments must broadcast together, got shapes {shapes}") \
            from None
    return values


def finite_result(value, names: str):
    """``value`` if it is finite (a float or an array), else ``ValueError`` naming ``names``.

    For formulas evaluated on finite but extreme arguments: an overflow to ``±inf`` (or an
    ``inf - inf``) is refused instead of returned.
    """
    with np.errstate(all="ignore"):
        ok = np.all(np.isfinite(value))
    if not ok:
        raise ValueError(f"the result overflows for {names}: use smaller values")
    return value


def check_memory(n_bytes: float, what: str, how: str = "") -> None:
    """Refuse, before allocating, a request larger than :data:`MEMORY_BUDGET`."""
    if n_bytes > MEMORY_BUDGET:
        gib = n_bytes / 2**30
        hint = f"; {how}" if how else ""
        raise ValueError(f"{what} would need {gib:.3g} GiB, more than the "
                         f"{MEMORY_BUDGET / 2**30:g} GiB budget{hint}")


def n_samples(T: float, dt: float, *, rows: int = 1) -> int:
    """Number of samples ``t_k = k dt`` in ``[0, T]``: ``floor(T/dt + 1e-9) + 1``.

    The ``1e-9`` makes ``T`` an exact multiple of ``dt`` count despite rounding. ``rows``
    is the number of float64 series that will be stored: a grid that would exceed
    :data:`MEMORY_BUDGET` is refused with the size it needs.
    """
    ratio = T / dt
    if not math.isfinite(ratio) or ratio > 2**53:
        raise ValueError(f"T/dt = {ratio:.3g} samples is too many (T = {T!r}, dt = {dt!r})")
    n = int(math.floor(ratio + 1e-9)) + 1
    check_memory(8.0 * n * rows, f"{n:,} samples (T = {T:g} s, dt = {dt:g} s)",
                 "use a shorter horizon or a larger dt")
    return n


def positive_text(text: str) -> float:
    """Parse a command-line value that must be a positive finite number."""
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"expected a positive number, got {text!r}")
    return value


def as_executor(value, *, optional=True):
    """``value`` if it is a :class:`concurrent.futures.Executor` (or None when
    ``optional``), else ``TypeError`` naming ``executor``."""
    import concurrent.futures

    if value is None and optional:
        return None
    return instance(value, concurrent.futures.Executor, "executor",
                     "a concurrent.futures.Executor")


def study_seed(seed) -> int:
    """``seed`` as a non-negative int; None draws fresh entropy (kept by the caller)."""
    if seed is None:
        seed = int(np.random.SeedSequence().entropy % 2**63)
    return integer("seed", seed, 0)

