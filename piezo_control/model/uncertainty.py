"""Parameter uncertainty: populations of mismatched stages around a nominal parameter set.

:func:`perturbed` draws stages in a box (``kind="uniform"``), from independent normal
laws (``"normal"``) or at the corners of the box (``"corners"``); the result feeds
:func:`piezo_control.monte_carlo`.
"""

from __future__ import annotations

import itertools

import numpy as np

from .._validate import choice, integer, real
from .params import PARAM_NAMES, BoucWenParams, as_params

__all__ = ["Stages", "perturbed"]

_NAMES = PARAM_NAMES
#: Draws allowed per requested stage before giving up (uniform and normal draws).
MAX_DRAWS_PER_STAGE = 20


class Stages(list):
    """A list of :class:`~piezo_control.BoucWenParams` with how they were drawn.

    Attributes
    ----------
    nominal : BoucWenParams
    rel : dict
        Relative spread of each perturbed parameter.
    kind : str
    seed : int or None
    rejected : int
        Invalid draws discarded (uniform/normal: redrawn; corners: left out).
    """

    def __init__(self, stages, *, nominal, rel, kind, seed, rejected):
        super().__init__(stages)
        self.nominal, self.rel, self.kind = nominal, dict(rel), kind
        self.seed, self.rejected = seed, rejected

    def __repr__(self):
        return (f"<Stages: {len(self)} {self.kind} draws around the nominal, rel={self.rel}, "
                f"seed={self.seed}, {self.rejected} rejected>")


def _valid(nominal, values):
    """The parameter set for ``values``, or None if invalid (module notes of perturbed)."""
    try:
        p = BoucWenParams(**values)
    except ValueError:
        return None
    if nominal.has_bounded_hysteresis and not p.has_bounded_hysteresis:
        return None
    return p


def perturbed(params, rel, n=None, *, seed, kind="uniform") -> Stages:
    """Stages with parameters spread around ``params`` (for Monte Carlo studies).

    Parameters
    ----------
    params : BoucWenParams
        The nominal stage.
    rel : dict
        ``{name: spread}`` for some of ``M, B, K, P, alpha, beta, gamma``; ``spread`` is
        relative (``0.1`` = 10 %), finite and ``>= 0``.
    n : int, optional
        Number of stages (required for ``"uniform"`` and ``"normal"``). For ``"corners"``
        it may be omitted; if given it must equal ``2**len(rel)``.
    seed : int or None
        Seed of ``numpy.random.default_rng``: the same seed gives the same stages. ``None``
        draws fresh entropy (not reproducible).
    kind : {"uniform", "normal", "corners"}, optional
        ``"uniform"``: each parameter uniform in ``value·[1 - rel, 1 + rel]``;
        ``"normal"``: ``value·(1 + rel·N(0, 1))`` independently; ``"corners"``: all
        ``2**k`` combinations of ``value·(1 ± rel)`` (``k = len(rel)``), in the order of
        ``itertools.product((-1, +1), ...)`` over the keys of ``rel`` (no randomness).

    Returns
    -------
    Stages
        A ``list`` of :class:`~piezo_control.BoucWenParams` with ``.rejected``, the number
        of invalid draws. A draw is invalid if :class:`~piezo_control.BoucWenParams` refuses
        it (e.g. ``P <= 0``, ``B < 0``) or if it loses the bound on ``|h|`` the nominal has
        (``alpha >= 0``, ``beta >= 0``, ``beta + gamma > 0``). Invalid uniform/normal draws
        are redrawn; invalid corners are left out.

    Raises
    ------
    TypeError, ValueError
        For an unknown parameter name, a negative or non-finite spread, a bad ``n``, or if
        more than ``20 n`` draws were needed to find ``n`` valid stages.

    Examples
    --------
    >>> from piezo_control import PZS001
    >>> from piezo_control.model.uncertainty import perturbed
    >>> st = perturbed(PZS001, {"P": 0.1, "M": 0.05}, 4, seed=1)
    >>> len(st), st.rejected, all(0.9 <= s.P / PZS001.P <= 1.1 for s in st)
    (4, 0, True)
    >>> len(perturbed(PZS001, {"P": 0.1, "M": 0.05}, seed=0, kind="corners"))
    4
    """
    nominal = as_params(params)
    choice("kind", kind, ("uniform", "normal", "corners"))
    if not isinstance(rel, dict) or not rel:
        raise TypeError(f"`rel` must be a non-empty dict {{name: relative spread}}, got "
                        f"{rel!r}")
    spread = {}
    for name, value in rel.items():
        if name not in _NAMES:
            raise ValueError(f"`rel` has unknown parameter {name!r}; allowed: {_NAMES}")
        spread[name] = real(f"`rel[{name!r}]`", value, nonneg=True)
    if seed is not None:
        seed = integer("seed", seed, 0)
    base = nominal.as_dict()
    names = list(spread)
    width = np.array([spread[k] for k in names])
    nom = np.array([base[k] for k in names])

    def make(x):
        return _valid(nominal, {**base, **dict(zip(names, (nom * (1.0 + x)).tolist(),
                                                   strict=True))})

    if kind == "corners":
        k = len(names)
        if n is not None and integer("n", n, 1) != 2 ** k:
            raise ValueError(f"`n` must be omitted or equal 2**{k} = {2 ** k} for "
                             f"kind='corners', got {n!r}")
        out = [make(np.array(c) * width) for c in itertools.product((-1.0, 1.0), repeat=k)]
        stages = [p for p in out if p is not None]
        return Stages(stages, nominal=nominal, rel=spread, kind=kind, seed=seed,
                      rejected=len(out) - len(stages))
    if n is None:
        raise ValueError(f"`n` is required for kind={kind!r}")
    n = integer("n", n, 1)
    rng = np.random.default_rng(seed)
    stages, rejected = [], 0
    while len(stages) < n:
        z = rng.uniform(-1.0, 1.0, width.size) if kind == "uniform" else \
            rng.standard_normal(width.size)
        p = make(z * width)
        if p is None:
            rejected += 1
            if rejected > MAX_DRAWS_PER_STAGE * n:
                raise ValueError(f"more than {MAX_DRAWS_PER_STAGE * n} invalid draws for "
                                 f"n = {n} stages with rel={spread}: the spread is too wide "
                                 "for valid parameters")
        else:
            stages.append(p)
    return Stages(stages, nominal=nominal, rel=spread, kind=kind, seed=seed,
                  rejected=rejected)
