"""Shared fixtures: independent reference implementations for the foundation tests.

Nothing here imports the package's formulas. The Bouc-Wen jump is obtained by integrating
``dh/du`` with ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-12), switching the ``|h|``
branch at an event on ``h = 0``; the sampled mechanics use ``scipy.linalg.expm`` of the
augmented (zero-order-hold) matrix.
"""

import importlib.util
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm


def _reference_jump(h, u0, u1, p, rtol=1e-12, atol=1e-16):
    """h after u moves monotonically from u0 to u1, by integrating (2) divided by u'.

    With d = sign(u1 - u0), r = |u - u0| and g = d h: dg/dr = alpha P - beta g - gamma |g|.
    Each side of g = 0 is integrated with |g| = side * g (a smooth, linear right-hand
    side); a terminal event at g = 0 hands over to the other side.
    """
    h, u0, u1 = float(h), float(u0), float(u1)
    if u1 == u0:
        return h
    d = 1.0 if u1 > u0 else -1.0
    R = abs(u1 - u0)
    ap = p.alpha * p.P
    g, r = d * h, 0.0
    for _ in range(4):
        if g != 0.0:
            side = np.sign(g)
        elif ap != 0.0:
            side = np.sign(ap)
        else:
            return d * g  # h = 0 is an equilibrium when alpha P = 0

        def rhs(_r, x, side=side):
            return [ap - p.beta * x[0] - p.gamma * side * x[0]]

        def hits_zero(_r, x):
            return x[0]

        hits_zero.terminal = True
        hits_zero.direction = -side
        sol = solve_ivp(rhs, (r, R), [g], method="DOP853", rtol=rtol, atol=atol,
                        events=hits_zero)
        assert sol.success, sol.message
        if sol.status == 1:  # crossed zero: continue on the other side
            r, g = float(sol.t_events[0][0]), 0.0
            if R - r <= 0.0:
                return 0.0
            # leave g = 0 on the side the flow goes to
            continue
        return d * float(sol.y[0, -1])
    raise AssertionError("more than one zero crossing: impossible for (2)")


def _reference_zoh(p, dt):
    """Exact ZOH matrices of [y, y']' = A [y, y'] + b w, w = P u - h, from expm."""
    A = np.array([[0.0, 1.0], [-p.K / p.M, -p.B / p.M]])
    b = np.array([0.0, p.K / p.M])
    aug = np.zeros((3, 3))
    aug[:2, :2] = A
    aug[:2, 2] = b
    E = expm(aug * dt)
    return E[:2, :2], E[:2, 2]


def _reference_sampled(p, dt, u, x0=(0.0, 0.0, 0.0), u_prev=0.0):
    """Samples [y, y', h(t_k^-)] of the plant driven by the ZOH voltage sequence ``u``."""
    Ad, Bd = _reference_zoh(p, dt)
    z = np.array(x0[:2], dtype=float)
    h = float(x0[2])
    out = np.empty((3, len(u)))
    for k, uk in enumerate(u):
        out[:, k] = z[0], z[1], h
        h = _reference_jump(h, u_prev, uk, p)
        z = Ad @ z + Bd * (p.P * uk - h)
        u_prev = uk
    return out


@pytest.fixture(scope="session")
def bw_ref():
    """Independent references: ``bw_ref.jump``, ``bw_ref.zoh``, ``bw_ref.sampled``."""
    return SimpleNamespace(jump=_reference_jump, zoh=_reference_zoh, sampled=_reference_sampled)


@pytest.fixture(scope="session")
def compiled_kernel_loaded():
    """Load the numba kernel (compiled once per machine) before timed calls: a periodic
    simulate() runs on it, and a test's time limit is for its calls, not the compilation."""
    from piezo_control import Step, simulate

    simulate(Step(1.0), 0.001, trigger="periodic", dt=1e-4)


@pytest.hookimpl(tryfirst=True)
def pytest_sessionstart(session):
    """With pytest-xdist: compile the numba kernel once, in the controller, before the
    workers start (xdist starts them in its own, last, ``pytest_sessionstart``).

    On a fresh install numba's cache is empty, and each worker would compile the kernel
    (some 45 s of CPU) at its first periodic simulation; compiled here, numba writes its
    cache next to the module and every worker loads it in about a second. The workers'
    tests are unchanged: whatever happens here (numba missing, a compilation error), they
    run the kernel themselves, so nothing is hidden from them.
    """
    config = session.config
    if (hasattr(config, "workerinput") or config.pluginmanager.getplugin("dsession") is None
            or importlib.util.find_spec("numba") is None):
        return
    try:
        from piezo_control import Step, simulate

        simulate(Step(1.0), 0.001, trigger="periodic", dt=1e-4)
    except Exception:       # the workers meet (and report) any error
        pass
