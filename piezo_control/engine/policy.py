"""The policy protocol, and a python-control block that runs any policy.

A policy is the digital controller, written once::

    class MyPolicy:
        name = "my controller"        # display name
        key = "my_controller"         # machine key (JSON, tables)
        aux_label = "s"               # name of the second output
        state_names = ("u_held", "h_model")
        param_keys = (...)            # python-control params it exposes, in order

        def initial_state(self, u0=0.0, h0=0.0) -> tuple: ...
        def step(self, state, y, ydot, xd, xd_dot, xd_ddot):
            return u, aux, event, new_state        # pure: no side effects
        def block_params(self) -> dict: ...         # {key: value} for param_keys
        def with_block_params(self, values) -> "MyPolicy": ...

``u`` is the voltage commanded from this sample on (held until the next sample), ``event``
tells whether the control law was evaluated (an update), ``new_state`` the state at the
next sample. Policies keep their own model of the hysteresis (the stage's ``h`` is not
measured), so stage and model can differ.
"""

from __future__ import annotations

import functools
import math
from typing import Protocol

import control as ct
import numpy as np

from .._validate import block_name, positive

__all__ = ["Policy", "policy_block", "SensedPolicy", "POLICY_INPUTS", "finite_inputs"]

#: Inputs of every policy block: the measured stage outputs, then the reference.
POLICY_INPUTS = ("y", "ydot", "xd", "xd_dot", "xd_ddot")


class Policy(Protocol):
    """The protocol every digital controller implements (module notes)."""

    name: str
    key: str
    aux_label: str
    state_names: tuple
    param_keys: tuple

    def initial_state(self, u0=0.0, h0=0.0) -> tuple: ...

    def step(self, state, y, ydot, xd, xd_dot, xd_ddot): ...

    def block_params(self) -> dict: ...

    def with_block_params(self, values: tuple): ...


def finite_inputs(block, labels, u):
    """The inputs ``u`` of a python-control block as floats, refused if NaN or inf.

    A non-finite signal is never propagated silently through a block (python-control
    would report a misleading "algebraic loop detected" for a NaN in a loop).
    """
    vals = tuple(float(v) for v in u)
    if not all(map(math.isfinite, vals)):
        bad = [f"`{label}` = {v!r}" for label, v in zip(labels, vals, strict=True)
               if not math.isfinite(v)]
        raise ValueError(f"block {block!r}: input {', '.join(bad)} must be finite (a NaN or "
                         "inf in any input of an interconnection reaches all its blocks)")
    return vals


def policy_block(policy, *, dt, name="controller", outputs=None):
    """A discrete python-control block running ``policy`` (the same ``step`` function).

    Parameters
    ----------
    policy : Policy
        The controller (module notes).
    dt : float
        Sampling period, s.
    name : str, optional
    outputs : sequence of str, optional
        Output names; default ``("u", policy.aux_label, "event")``.

    Returns
    -------
    control.NonlinearIOSystem
        Discrete (``dt``); inputs ``y, ydot, xd, xd_dot, xd_ddot``; outputs ``u``, the
        auxiliary output and ``event`` (1 where the law was evaluated). Its ``params`` are
        ``policy.block_params()``; values given to ``ct.input_output_response(...,
        params=...)`` rebuild the policy for that simulation (validated once, cached).
        Output and update functions are pure: both call ``policy.step`` on the current
        state and inputs.
    """
    dt = positive("dt", dt)
    block_name(name)
    keys = tuple(policy.param_keys)
    defaults = policy.block_params()
    default_values = tuple(float(defaults[k]) for k in keys)

    @functools.lru_cache(maxsize=64)
    def resolved(values):
        return policy if values == default_values else policy.with_block_params(values)

    def _call(x, u, prm):
        pol = resolved(tuple(float(prm[k]) for k in keys))
        return pol.step(tuple(float(v) for v in x), *finite_inputs(name, POLICY_INPUTS, u))

    def outfcn(t, x, u, prm):
        uu, aux, event, _ = _call(x, u, prm)
        return np.array([uu, aux, 1.0 if event else 0.0])

    def updfcn(t, x, u, prm):
        return np.array(_call(x, u, prm)[3], dtype=float)

    if outputs is None:
        outputs = ("u", policy.aux_label, "event")
    return ct.nlsys(updfcn, outfcn, inputs=list(POLICY_INPUTS), outputs=list(outputs),
                    states=list(policy.state_names), params=defaults, name=name, dt=dt)


class SensedPolicy:
    """A policy that sees the stage through a sensor: measured ``y``, estimated ``ẏ``.

    At sample ``k`` the measurement chain (:class:`piezo_control.sensing.sensor.Measurement`)
    turns the true ``y, ẏ`` and the noise sample ``noise[k]`` into ``y_meas, ẏ_meas``
    (its estimator is driven by the voltage commanded at the previous sample), and the
    wrapped policy runs on those. Pure like every policy: state
    ``(policy_state, measurement_state, k, u_previous)``.
    """

    def __init__(self, inner, measurement, noise, *, y0=0.0, ydot0=0.0):
        self.inner = inner
        self.measurement = measurement
        self.noise = list(noise)
        self.name, self.key = inner.name, inner.key
        self.aux_label = inner.aux_label
        self.controller = getattr(inner, "controller", None)
        self._y0, self._v0 = y0, ydot0

    def initial_state(self, u0=0.0, h0=0.0):
        """The inner policy's and the estimator's initial states."""
        return (self.inner.initial_state(u0, h0),
                self.measurement.initial_state(self._y0, self._v0, h0, u0), 0, float(u0))

    def step(self, state, y, ydot, xd, xd1, xd2):
        """Measure, then run the inner policy: ``(u, aux, event, new_state)``."""
        ps, ms, k, u_prev = state
        ym, vm, ms = self.measurement.step(ms, y, ydot, self.noise[k], u_prev)
        u, aux, event, ps = self.inner.step(ps, ym, vm, xd, xd1, xd2)
        return u, aux, event, (ps, ms, k + 1, u)
