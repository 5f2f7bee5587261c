"""Argument validation shared by the whole toolbox: one place for the error messages.

Every check raises a built-in exception whose message names the argument (``label``) and
the value, e.g. ``ValueError("`dt` must be > 0, got -1.0")``.
"""

from __future__ import annotations

import math
import numbers

__all__ = ["real", "positive_text"]


def real(label: str, value, *, positive=False, nonneg=False) -> float:
    """``value`` as a finite float, or raise naming ``label``.

    Parameters
    ----------
    label : str
        How the argument is named in messages (e.g. ``"`dt`"`` or ``"ETSMC.mu"``).
    value : object
        The value to check (``bool`` is refused, numpy scalars are accepted).
    positive, nonneg : bool, optional
        Also require ``value > 0`` or ``value >= 0``.

    Raises
    ------
    TypeError
        If ``value`` is not a real number.
    ValueError
        If it is not finite or out of range.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{label} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{label} must be finite, got {value!r}")
    if positive and value <= 0:
        raise ValueError(f"{label} must be > 0, got {value!r}")
    if nonneg and value < 0:
        raise ValueError(f"{label} must be >= 0, got {value!r}")
    return value


def positive_text(text: str) -> float:
    """Parse a command-line value that must be a positive finite number."""
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"expected a positive number, got {text!r}")
    return value
