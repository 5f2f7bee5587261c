"""Standard plots of the Bouc-Wen piezo model, built on matplotlib and python-control.

Every function draws into an existing matplotlib ``ax`` when one is given (so plots can be
composed into larger figures) and otherwise creates a new figure; it returns what it drew
into (the ``Axes``, or an array of them), never calls ``plt.show()`` and leaves saving to
the caller (``ax.figure.savefig(...)``).

Sections of this module:

* *Model plots* — the quasi-static loops of (1)–(2), rate independence of the element (2),
  Bode diagrams of the branch linearisation.
* *Figure replicas* — the paper's Figures 1–4 (added with the controllers).

Units: displacement and ``h`` in µm, voltage in V, time in s, frequency ``omega`` in rad/s
(python-control's convention) except where a parameter says Hz.
"""

from __future__ import annotations

import math
import numbers

import control as ct
import numpy as np

from ..blocks.plant import piezo_plant, small_signal_tf
from ..model.hysteresis import hysteresis_loop
from ..model.params import PZS001, BoucWenParams

__all__ = [
    "plot_hysteresis_loops",
    "plot_rate_independence",
    "plot_branch_bode",
]

#: Branch labels used in legends: ``+1`` loading (``u' > 0``), ``-1`` unloading (``u' < 0``).
BRANCH_NAMES = {1: "loading", -1: "unloading"}


# ----------------------------------------------------------------------------
# Argument checks and helpers
# ----------------------------------------------------------------------------
def _check_params(params):
    if not isinstance(params, BoucWenParams):
        raise TypeError(f"`params` must be a BoucWenParams, got {type(params).__name__}")
    return params


def _positive_values(name, values):
    """``values`` as a non-empty tuple of positive finite floats, or raise naming ``name``."""
    if isinstance(values, numbers.Real) and not isinstance(values, bool):
        values = (values,)
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"`{name}` must be a sequence of positive numbers, got {values!r}") from exc
    if not out:
        raise ValueError(f"`{name}` must not be empty")
    bad = [v for v in out if not (math.isfinite(v) and v > 0)]
    if bad:
        raise ValueError(f"`{name}` must be positive and finite, got {bad[0]!r}")
    return out


def _new_axes(ax, nrows=1, **subplot_kw):
    """``ax`` itself, or the axes of a new figure with ``nrows`` rows."""
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    _, ax = plt.subplots(nrows, 1, squeeze=nrows == 1, layout="constrained", **subplot_kw)
    return ax


# ----------------------------------------------------------------------------
# Model plots
# ----------------------------------------------------------------------------
def plot_hysteresis_loops(amplitudes=(10.0, 25.0, 50.0, 75.0), params: BoucWenParams = PZS001,
                          *, quantity="y", ax=None):
    """Quasi-static input–output loops of the Bouc-Wen model at several amplitudes.

    For each amplitude ``A`` the input sweeps ``0 → 2A → 0`` V (a unipolar cosine, as with
    a piezo amplifier) and the steady loop of :func:`~piezo_control.hysteresis_loop` is
    drawn: with the mechanics at rest, (1) gives ``y = P u - h`` and ``h`` follows (2).

    Parameters
    ----------
    amplitudes : sequence of float, optional
        Half peak-to-peak input amplitudes, V (> 0).
    params : BoucWenParams, optional
        Model parameters (default :data:`~piezo_control.PZS001`, Table 1).
    quantity : {"y", "h"}, optional
        Plot the displacement ``y = P u - h`` (default) or the hysteresis state ``h``.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; a new figure is created if omitted.

    Returns
    -------
    matplotlib.axes.Axes
        The axes, one line per amplitude (labelled ``"A = ... V"``) in the given order.

    Raises
    ------
    TypeError
        If ``params`` is not a :class:`~piezo_control.BoucWenParams`.
    ValueError
        If an amplitude is not positive and finite, or ``quantity`` is unknown.

    Examples
    --------
    >>> from piezo_control.analysis.plots import plot_hysteresis_loops
    >>> ax = plot_hysteresis_loops([20.0, 50.0])
    >>> len(ax.lines), ax.get_xlabel()
    (2, 'voltage u [V]')
    >>> import matplotlib.pyplot as plt
    >>> plt.close(ax.figure)
    """
    p = _check_params(params)
    amplitudes = _positive_values("amplitudes", amplitudes)
    if quantity not in ("y", "h"):
        raise ValueError(f'`quantity` must be "y" or "h", got {quantity!r}')
    ax = _new_axes(ax)
    for amp in amplitudes:
        u, h, y = hysteresis_loop(amp, params=p)
        ax.plot(u, y if quantity == "y" else h, label=f"A = {amp:g} V")
    ax.set_xlabel("voltage u [V]")
    if quantity == "y":
        ax.set_ylabel("displacement y = P u − h [µm]")
        ax.set_title("Quasi-static hysteresis loops, (1)–(2)")
    else:
        ax.set_ylabel("hysteresis state h [µm]")
        ax.set_title("Bouc-Wen state h, (2)")
    ax.grid(True, alpha=0.3)
    ax.legend(title="amplitude")
    return ax


def _sine_response(params, amplitude, frequency, cycles, points_per_cycle, solve_ivp_kwargs):
    """Simulate :func:`piezo_plant` (inputs ``u``, ``udot``) for ``u = A (1 - cos ωt)``."""
    omega = 2.0 * np.pi * frequency
    t = np.linspace(0.0, cycles / frequency, cycles * points_per_cycle + 1)
    u = amplitude * (1.0 - np.cos(omega * t))
    udot = amplitude * omega * np.sin(omega * t)
    plant = piezo_plant(params)
    resp = ct.input_output_response(plant, t, [u, udot], solve_ivp_kwargs=solve_ivp_kwargs)
    if not resp.success:  # pragma: no cover - solver failure is not expected here
        raise RuntimeError(f"input_output_response failed at {frequency} Hz: {resp.message}")
    return resp


def plot_rate_independence(frequencies=(0.1, 1.0, 10.0), params: BoucWenParams = PZS001, *,
                           amplitude=50.0, cycles=2, points_per_cycle=400, ax=None):
    """Show that the hysteresis loop ``h(u)`` does not depend on the input frequency.

    The continuous plant :func:`~piezo_control.piezo_plant` (inputs ``u`` and ``udot``) is
    simulated with ``control.input_output_response`` for ``u = A (1 - cos 2π f t)`` at each
    frequency, and the last cycle of ``h`` is drawn against ``u``. Dividing (2) by ``u'``
    gives ``dh/du = αP - β sign(u') h - γ |h|``, free of time, so all loops coincide with
    the quasi-static loop of :func:`~piezo_control.hysteresis_loop`, drawn dashed. (The
    displacement ``y`` of (1) *does* depend on frequency, through the mechanics.)

    Parameters
    ----------
    frequencies : sequence of float, optional
        Input frequencies in **Hz** (> 0).
    params : BoucWenParams, optional
        Model parameters (default :data:`~piezo_control.PZS001`).
    amplitude : float, optional
        Input amplitude ``A``, V (> 0); the input spans ``0 … 2A``.
    cycles : int, optional
        Number of input cycles simulated from rest (``h = 0``); the last one is drawn.
    points_per_cycle : int, optional
        Time points per cycle passed to ``input_output_response``.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; a new figure is created if omitted.

    Returns
    -------
    matplotlib.axes.Axes
        One solid line per frequency (label ``"f = ... Hz"``), in order, then the dashed
        quasi-static reference (label ``"quasi-static"``).

    Raises
    ------
    TypeError
        If ``params`` is not a :class:`~piezo_control.BoucWenParams`.
    ValueError
        If a frequency or the amplitude is not positive and finite, or ``cycles`` /
        ``points_per_cycle`` are not positive integers (``points_per_cycle >= 8``).

    Notes
    -----
    python-control gives an ``nlsys`` no input derivative (:ref:`exact-input-rate`), so ``udot`` is
    supplied as the analytic derivative of the sampled input. ``input_output_response``
    interpolates inputs linearly between time points; the loops therefore agree with the
    exact loop to ``O(1/points_per_cycle²)`` (about 1e-5 µm at the default).

    Examples
    --------
    >>> from piezo_control.analysis.plots import plot_rate_independence
    >>> ax = plot_rate_independence([1.0, 10.0], cycles=1, points_per_cycle=100)
    >>> [line.get_label() for line in ax.lines]
    ['f = 1 Hz', 'f = 10 Hz', 'quasi-static']
    >>> import matplotlib.pyplot as plt
    >>> plt.close(ax.figure)
    """
    p = _check_params(params)
    frequencies = _positive_values("frequencies", frequencies)
    (amplitude,) = _positive_values("amplitude", amplitude)
    for name, value, low in (("cycles", cycles, 1), ("points_per_cycle", points_per_cycle, 8)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
            raise ValueError(f"`{name}` must be an integer >= {low}, got {value!r}")
    cycles, ppc = int(cycles), int(points_per_cycle)
    ax = _new_axes(ax)
    last = slice(ppc * (cycles - 1), None)
    for i, freq in enumerate(frequencies):
        resp = _sine_response(p, amplitude, freq, cycles, ppc, {"rtol": 1e-8, "atol": 1e-11})
        u = resp.inputs[0]
        h = resp.outputs[list(resp.output_labels).index("h")]
        # decreasing widths keep coinciding loops visible
        ax.plot(u[last], h[last], label=f"f = {freq:g} Hz", lw=1.0 + 2.0 * 0.6**i)
    u_qs, h_qs, _ = hysteresis_loop(amplitude, cycles=max(cycles, 2), params=p)
    ax.plot(u_qs, h_qs, "k--", lw=1, label="quasi-static")
    ax.set_xlabel("voltage u [V]")
    ax.set_ylabel("hysteresis state h [µm]")
    ax.set_title("Rate independence of the Bouc-Wen element (2)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    return ax


def plot_branch_bode(params: BoucWenParams = PZS001, *, h0=0.05, omega=None, ax=None):
    """Bode diagram of the small-signal plant on the loading and unloading branches.

    On a branch of the loop, ``h`` follows ``u`` with slope
    ``k_h = αP - β·branch·h0 - γ|h0|`` (from (2)), and (1) gives
    ``G(s) = K (P - k_h) / (M s² + B s + K)`` (:func:`~piezo_control.small_signal_tf`).
    Both branches are drawn with ``control.bode_plot``.

    Parameters
    ----------
    params : BoucWenParams, optional
        Model parameters (default :data:`~piezo_control.PZS001`).
    h0 : float, optional
        Hysteresis state at the operating point, µm. At ``h0 = 0`` both branches coincide;
        the default 0.05 µm (about 0.58 ``z0`` for the PZS001) separates them.
    omega : array_like, optional
        Frequencies in rad/s; default 400 points log-spaced over ``[ωn/100, 100 ωn]``.
    ax : array of matplotlib.axes.Axes, shape (2, 1), optional
        Magnitude and phase axes to draw into (as accepted by ``control.bode_plot``);
        a new figure is created if omitted.

    Returns
    -------
    numpy.ndarray of matplotlib.axes.Axes, shape (2, 1)
        The magnitude (``[0, 0]``) and phase (``[1, 0]``) axes, one line each for the
        loading and the unloading branch, in that order; the labels start with
        ``"loading"`` / ``"unloading"`` and give the DC gain ``P - k_h``.

    Raises
    ------
    TypeError
        If ``params`` is not a :class:`~piezo_control.BoucWenParams`.
    ValueError
        If ``h0`` is not finite or ``omega`` is not a non-empty array of positive values.

    Examples
    --------
    >>> from piezo_control.analysis.plots import plot_branch_bode
    >>> axs = plot_branch_bode(h0=0.05)
    >>> axs.shape
    (2, 1)
    >>> import matplotlib.pyplot as plt
    >>> plt.close(axs[0, 0].figure)
    """
    p = _check_params(params)
    if omega is None:
        wn = p.natural_frequency
        omega = np.logspace(np.log10(wn) - 2, np.log10(wn) + 2, 400)
    else:
        omega = np.asarray(omega, dtype=float)
        if omega.ndim != 1 or omega.size == 0 or not np.all(np.isfinite(omega) & (omega > 0)):
            raise ValueError(
                "`omega` must be a non-empty 1-D array of positive frequencies (rad/s)"
            )
    systems = [small_signal_tf(p, h0=h0, branch=b) for b in (1, -1)]
    labels = [f"{BRANCH_NAMES[b]} (DC gain {float(ct.dcgain(g)):.4g} µm/V)"
              for b, g in zip((1, -1), systems, strict=True)]
    ax = _new_axes(ax, nrows=2, sharex=True)
    cplt = ct.bode_plot(systems, omega, ax=np.asarray(ax).reshape(2, 1), label=labels)
    cplt.axes[0, 0].legend(loc="lower left", fontsize="small")
    cplt.axes[0, 0].set_title(f"Small-signal plant G(s) on both branches, h0 = {h0:g} µm")
    return cplt.axes
