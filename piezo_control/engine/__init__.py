"""The one loop engine: exact sampled stepping for any policy, exact continuous events.

A digital controller is a *policy* (:mod:`piezo_control.engine.policy`): an object with a
pure ``step(state, y, ydot, xd, xd_dot, xd_ddot) -> (u, aux, event, new_state)``. The same
policy runs

* in the exact sampled loop :func:`~piezo_control.engine.sampled.run_sampled` (the voltage
  is held between samples, so the stage is advanced by its exact zero-order-hold step);
* as a discrete python-control block, :func:`~piezo_control.engine.policy.policy_block`;
* for the ETSMC, at the exact event instants of rule (21) found by
  :func:`~piezo_control.engine.continuous.run_continuous`.

Every run records one row per *segment* (a sample, or an event for the continuous trigger):
the stage state at its start, the hysteresis state before and after the voltage jump, the
applied voltage and the policy's auxiliary output. :func:`piezo_control.simulate` turns the
rows into one response class for every loop.
"""

from .policy import POLICY_INPUTS, Policy, policy_block

__all__ = ["Policy", "policy_block", "POLICY_INPUTS"]
