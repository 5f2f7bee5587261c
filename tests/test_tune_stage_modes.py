"""The tuner on the stage as built: structural modes on every stage it draws, and the
settings of the chatter-free laws in its search."""

import warnings

import numpy as np
import pytest

from piezo_control import ETSMC, PZS001, Actuator, Design, Mode, Spec, Step, tune
from piezo_control.studies.tune_stages import StageSource, box_stages
from piezo_control.studies.tuning import DEFAULT_BOUNDS

MODE = Mode(700.0, 0.05, 0.01)


def test_box_draws_carry_the_modes_and_the_model_does_not():
    d = Design(model=PZS001)
    src = StageSource(d, None, 0.2, 4, 8, seed=3, modes=(MODE,))
    plain = StageSource(d, None, 0.2, 4, 8, seed=3)
    assert len(src.training) == 64 + 4 and d.model.modes == ()
    assert all(p.modes == (MODE,) for p in src.training)
    # the same draws as without the modes, only the modes added
    assert [p.replace(modes=()) for p in src.training] == plain.training
    assert src.corners == [p.replace(modes=(MODE,)) for p in box_stages(PZS001, 0.2)]
    stages, _ = src.validation(0)
    assert len(stages) == 64 + 8 and all(p.modes == (MODE,) for p in stages)
    assert [p.replace(modes=()) for p in stages] == plain.validation(0)[0]


def test_given_stages_keep_their_own_modes_and_bad_modes_are_refused():
    d = Design(spec=Spec(settling_time=0.3, error=0.01))
    with pytest.raises(TypeError, match="give the modes on the `stages`"):
        tune(d, stages=[PZS001], references=Step(1.0), stage_modes=[MODE])
    with pytest.raises(TypeError, match=r"`stage_modes\[0\]` must be a Mode"):
        tune(d, box=0.1, references=Step(1.0), stage_modes=[(700.0, 0.05, 0.01)])


def test_the_chatter_free_laws_settings_have_search_ranges():
    for name in ("h_pred", "k1", "k2"):
        lo, hi, scale = DEFAULT_BOUNDS[name]
        assert 0 < lo < hi and scale == "log"


def test_a_small_search_on_the_stage_as_built_is_judged_on_stages_with_the_mode():
    act = Actuator(tau=1e-4, u_min=0.0, u_max=150.0, slew_rate=3e4, delay=1e-4)
    spec = Spec(settling_time=0.05, error=0.05, horizon=0.1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        d = Design(controller=ETSMC(c1=200.0, Ks=5000.0, sigma=0.5, mu=500.0,
                                    law="super_twisting", k1=500.0, k2=5000.0),
                   actuator=act, trigger="periodic", dt=1e-4, spec=spec)
        res = tune(d, box=0.05, n_stages=0, validation=4, rounds=0, references=Step(1.0),
                   budget=8, seed=1, stage_modes=[MODE])
    assert res.design.controller.law == "super_twisting"
    assert set(res.parameters) == {"c1", "mu", "k1", "k2"}
    assert np.isfinite(res.validation.rate)
