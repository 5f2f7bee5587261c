"""A fast, exact sampled-data loop for any per-sample control policy.

A digital controller samples ``[y, y', h(t_k⁻)]`` at ``t_k = k dt``, computes ``u_k`` and
holds it. The plant is then advanced *exactly* (DESIGN facts 1–2): the voltage jump moves
``h`` by the jump map and the mechanics flow in closed form — the one ZOH plant step
:func:`~piezo_control.plant.zoh_step`, which :func:`~piezo_control.sampled_piezo_plant`
also calls — done in a plain scalar Python loop (about 3 µs
per step instead of about 130 µs for ``ct.input_output_response`` of an interconnect,
DESIGN fact 9).

A *policy* is an object with

``initial``
    a tuple, the controller state at ``k = 0``;
``step(state, y, ydot, h, xd, xd_dot, xd_ddot) -> (u, aux, new_state)``
    a pure function (no side effects), so the same code also serves as the output and
    update functions of a python-control block (:func:`policy_block`).
"""

from __future__ import annotations

import math

import control as ct
import numpy as np

from ._validate import as_params, positive
from .params import PZS001, BoucWenParams
from .plant import zoh_step

__all__ = ["SampledResponse", "run_sampled", "policy_block", "SAMPLED_OUTPUTS"]

#: Outputs of a :class:`SampledResponse`, in order.
SAMPLED_OUTPUTS = ("y", "ydot", "e", "edot", "u", "aux", "h")

#: Inputs of every policy block (the plant outputs, then the reference).
POLICY_INPUTS = ("y", "ydot", "h", "xd", "xd_dot", "xd_ddot")


class SampledResponse(ct.TimeResponseData):
    """Samples ``t_k = k dt`` of a sampled loop: a ``ct.TimeResponseData``.

    Outputs ``y, ydot, e (= y - xd), edot, u (= u_k, applied on [t_k, t_k + dt)), aux
    (the policy's second output), h (= h(t_k⁻))``; inputs ``xd, xd_dot, xd_ddot``.

    Attributes
    ----------
    n_updates : int
        Number of samples at which the law was evaluated (every sample).
    dt : float
    policy : object
    """

    def __init__(self, time, outputs, inputs, *, dt, policy, aux_label, success, message):
        labels = list(SAMPLED_OUTPUTS)
        labels[5] = aux_label
        super().__init__(time, outputs, None, inputs, output_labels=labels,
                         input_labels=["xd", "xd_dot", "xd_ddot"],
                         title=f"sampled loop: {getattr(policy, 'name', 'policy')}",
                         success=success, message=message, plot_inputs=False)
        self.dt = dt
        self.policy = policy
        self.n_updates = int(time.size)

    def output(self, name):
        """The output trace called ``name``."""
        try:
            return self.outputs[list(self.output_labels).index(name)]
        except ValueError:
            raise ValueError(f"unknown output {name!r}; outputs are "
                             f"{list(self.output_labels)}") from None


def run_sampled(policy, reference, T, *, dt, params: BoucWenParams = PZS001,
                initial_state=(0.0, 0.0, 0.0, 0.0)) -> SampledResponse:
    """Simulate ``policy`` in closed loop with the exact sampled plant.

    Parameters
    ----------
    policy : object
        ``initial`` and a pure ``step(state, y, ydot, h, xd, xd_dot, xd_ddot)`` returning
        ``(u, aux, new_state)`` (module notes).
    reference : Reference
    T : float
        Horizon, s; samples ``k = 0 .. floor(T/dt)``.
    dt : float
        Sampling period, s.
    params : BoucWenParams, optional
    initial_state : sequence, optional
        ``[y, ydot, h, u(0⁻)]`` of the plant (the state of
        :func:`~piezo_control.sampled_piezo_plant`).

    Returns
    -------
    SampledResponse
        ``success`` is False (and the rest NaN) if the state became non-finite.

    Examples
    --------
    >>> from piezo_control.reference import Step
    >>> from piezo_control._sampled import run_sampled
    >>> class Hold:                      # apply 50 V forever
    ...     initial = ()
    ...     def step(self, state, y, ydot, h, xd, xd1, xd2):
    ...         return 50.0, 0.0, ()
    >>> r = run_sampled(Hold(), Step(0.0), 0.1, dt=1e-3)
    >>> r.n_updates, bool(abs(r.output("u")[-1] - 50.0) < 1e-12)
    (101, True)
    """
    p = as_params(params)
    dt = positive("dt", dt)
    T = positive("T", T)
    if dt > T:
        raise ValueError(f"`dt` must not exceed `T` = {T!r}, got {dt!r}")
    n = int(math.floor(T / dt + 1e-9)) + 1
    t = np.arange(n) * dt
    xd_a, xd1_a, xd2_a, _ = reference.derivatives(t)
    plant_step = zoh_step(p, dt)
    y, v, h, u_prev = (float(x) for x in initial_state)
    state = tuple(policy.initial)
    step = policy.step
    out = np.full((7, n), np.nan)
    xs, x1s, x2s = xd_a.tolist(), xd1_a.tolist(), xd2_a.tolist()
    success, message = True, f"reached the horizon T = {T:g} s ({n} samples)"
    for k in range(n):
        xd, xd1 = xs[k], x1s[k]
        u, aux, state = step(state, y, v, h, xd, xd1, x2s[k])
        out[:, k] = (y, v, y - xd, v - xd1, u, aux, h)
        y, v, h = plant_step(y, v, h, u_prev, u)
        u_prev = u
        if not (math.isfinite(y) and math.isfinite(v) and math.isfinite(u)):
            success = False
            message = f"non-finite state at t = {t[k]:.9g} s"
            break
    return SampledResponse(t, out, np.vstack([xd_a, xd1_a, xd2_a]), dt=dt, policy=policy,
                           aux_label=getattr(policy, "aux_label", "aux"), success=success,
                           message=message)


def policy_block(policy, *, dt, name="controller"):
    """A discrete python-control block running ``policy`` (same ``step`` function).

    Parameters
    ----------
    policy : object
        See the module notes; ``policy.state_names`` names its states (if any).
    dt : float
        Sampling period, s.
    name : str, optional

    Returns
    -------
    control.NonlinearIOSystem
        Discrete (``dt``); inputs ``y, ydot, h, xd, xd_dot, xd_ddot``; outputs ``u`` and
        ``policy.aux_label``. Connect with :func:`~piezo_control.sampled_piezo_plant` of
        the same ``dt`` by signal names. Output and update functions are pure (DESIGN
        fact 5): both call ``policy.step`` on the current state and inputs.
    """
    dt = positive("dt", dt)
    state_names = list(getattr(policy, "state_names", ()))
    aux = getattr(policy, "aux_label", "aux")
    step = policy.step

    def _call(x, u):
        return step(tuple(float(v) for v in x), *(float(v) for v in u))

    def outfcn(t, x, u, prm):
        uu, a, _ = _call(x, u)
        return np.array([uu, a])

    if state_names:
        def updfcn(t, x, u, prm):
            return np.array(_call(x, u)[2], dtype=float)
    else:
        updfcn = None
    kwargs = {"states": state_names} if state_names else {}
    return ct.nlsys(updfcn, outfcn, inputs=list(POLICY_INPUTS), outputs=["u", aux],
                    name=name, dt=dt, **kwargs)
