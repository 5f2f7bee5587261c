"""Where the stages of a tuning study come from: :func:`box_stages`, :class:`StageSource`.

The training stages of :func:`~piezo_control.tune` and the validation stages kept apart
from them: the corners of a box of relative errors and uniform draws in it, draws from an
identification's uncertainty (:meth:`~piezo_control.Design.sample`), or a given list.
Every random set has its own seed derived from the study seed (:func:`derived_seed`), so
that the validation draws are never the training ones.
"""

from __future__ import annotations

import numpy as np

from .._validate import integer, real
from ..model.params import BoucWenParams, as_params

__all__ = ["box_stages", "StageSource", "derived_seed", "DEFAULT_VALIDATION",
           "DEFAULT_FIT_STAGES", "DEFAULT_BOX_STAGES"]

#: Fresh random stages of each validation round (a box: in addition to its corners).
DEFAULT_VALIDATION = 64
#: Random draws of the training set by default: from an identification's uncertainty, and
#: inside a box (in addition to its corners).
DEFAULT_FIT_STAGES, DEFAULT_BOX_STAGES = 64, 16


def box_stages(params, rel=0.1, n_random=0, *, names=("P", "alpha", "beta", "gamma", "M", "B"),
               seed=0) -> list:
    """The corners of a box of relative errors around ``params``, and random draws in it.

    Parameters
    ----------
    params : BoucWenParams
        The nominal stage (the model).
    rel : float, optional
        Relative half-width of the box (0.1: ±10 %) for every parameter of ``names``.
    n_random : int, optional
        Uniform draws inside the box, added after the corners.
    names : tuple of str, optional
        The perturbed parameters (default: ``P, alpha, beta, gamma, M, B``: 64 corners).
    seed : int, optional
        Seed of the random draws.

    Returns
    -------
    list of BoucWenParams
        The ``2**len(names)`` valid corners (:func:`~piezo_control.model.uncertainty.perturbed`
        with ``kind="corners"``), then ``n_random`` uniform draws.
    """
    from ..model.uncertainty import perturbed

    rel = real("rel", rel, positive=True)
    spread = dict.fromkeys(names, rel)
    stages = list(perturbed(params, spread, seed=seed, kind="corners"))
    n_random = integer("n_random", n_random, 0)
    if n_random:
        stages += list(perturbed(params, spread, n_random, seed=seed, kind="uniform"))
    return stages


class StageSource:
    """Where the stages of a tuning study come from, and how fresh ones are drawn.

    ``kind``: ``"box"`` (corners of a ±rel box plus uniform draws), ``"fit"`` (draws from
    the identification's uncertainty) or ``"given"`` (a fixed list: validation on the same
    stages with fresh noise, or on the list given as ``validation``).
    """

    def __init__(self, design, stages, box, n_stages, validation, seed, modes=()):
        from ..model.uncertainty import perturbed

        self.model, self.seed = design.model, seed
        self.modes = tuple(modes)
        self.validation_given = None
        if validation is not None and not isinstance(validation, (int, np.integer)):
            if isinstance(validation, BoucWenParams):
                validation = [validation]
            self.validation_given = [as_params(p, f"validation[{i}]")
                                     for i, p in enumerate(validation)]
            if not self.validation_given:
                raise ValueError("`validation` is empty")
            self.n_validation = 0
        else:
            self.n_validation = DEFAULT_VALIDATION if validation is None else \
                integer("validation", validation, 0)
        if n_stages is not None:
            n_stages = integer("n_stages", n_stages, 0)
        if box is not None:
            if stages is not None:
                raise TypeError("give `stages` or `box`, not both")
            self.kind, self.rel = "box", real("box", box, positive=True)
            self.spread = dict.fromkeys(("P", "alpha", "beta", "gamma", "M", "B"), self.rel)
            self._perturbed = perturbed
            n = DEFAULT_BOX_STAGES if n_stages is None else n_stages
            self.corners = self._built(box_stages(self.model, self.rel))
            self.training = self.corners + self._draws(n, derived_seed(seed, 4))
            self.text = (f"the {len(self.corners)} corners of a ±{100 * self.rel:g} % box of "
                         f"P, alpha, beta, gamma, M, B and {n} uniform draws in it")
        elif stages is None and design.has_uncertainty:
            self.kind = "fit"
            self.fit = design.identification()
            n = DEFAULT_FIT_STAGES if n_stages is None else max(1, n_stages)
            self.training = self._built(self.fit.sample(n, seed=derived_seed(seed, 4)))
            if self.validation_given is None and self.n_validation < 1:
                raise ValueError("`validation` must be >= 1: the fresh draws from the fit "
                                 "are the whole validation set")
            self.text = f"{n} draws from the identification's uncertainty"
        else:
            if n_stages is not None:
                raise TypeError("`n_stages` is the number of draws of a box or of the "
                                "design's fit; with `stages` given it has no use")
            if self.modes:
                raise TypeError("`stage_modes` are put on the stages tune draws (a box or "
                                "the design's fit); give the modes on the `stages` you "
                                "give (BoucWenParams(modes=...))")
            self.kind = "given"
            if stages is None:
                stages = [self.model]
            if isinstance(stages, BoucWenParams):
                stages = [stages]
            self.training = [as_params(p, f"stages[{i}]") for i, p in enumerate(stages)]
            if not self.training:
                raise ValueError("`stages` (earlier name `plants`) is empty")
            self.text = ("the design's model alone" if self.training == [self.model] else
                         f"{len(self.training)} given stage(s)")

    @property
    def fresh(self) -> bool:
        """Whether every validation round can draw stages never used for training."""
        return self.kind != "given" and self.validation_given is None

    def _built(self, stages):
        """``stages`` with the structural ``modes`` of the stage as built (none: as drawn)."""
        return [p.replace(modes=self.modes) if self.modes else p for p in stages]

    def _draws(self, n, seed):
        if not n:
            return []
        if self.kind == "fit":
            return self._built(self.fit.sample(n, seed=seed))
        return self._built(self._perturbed(self.model, self.spread, n, seed=seed,
                                           kind="uniform"))

    def validation(self, round_):
        """``(stages, description)`` of validation round ``round_``."""
        if self.validation_given is not None:
            return self.validation_given, f"{len(self.validation_given)} given stage(s)"
        if self.kind == "given":
            return self.training, "the training stages with fresh noise"
        draws = self._draws(self.n_validation, derived_seed(self.seed, 3, round_))
        if self.kind == "box":
            return self.corners + draws, (f"the {len(self.corners)} corners (fresh noise) and "
                                          f"{len(draws)} fresh uniform draws of the box")
        return draws, f"{len(draws)} fresh draws from the identification's uncertainty"


def derived_seed(seed, *key) -> int:
    """A seed derived from the study seed (search 1, validation noise 2, draws 3 and 4)."""
    return int(np.random.SeedSequence([seed, *key]).generate_state(1)[0])


