"""The corrected explanations of the reproduction, asserted from simulations.

An independent review found the numbers right but some explanations wrong; these tests pin
the corrected claims (the report and the checking tutorial state them).
"""

import numpy as np

from piezo_control import ETSMC, Sine, Step, check_etsmc, long_run_bias, simulate

PAPER = ETSMC()


def test_theta_sigma_mu_gives_millisecond_inter_event_times_without_sampling():
    # the paper's 5-20 ms need no sampled loop: drop L‖c‖ from (21) (θ = σμ)
    c = PAPER.replace(L=1.0 / PAPER.c_norm)
    assert abs(c.trigger_threshold - PAPER.sigma * PAPER.mu) < 1e-15
    r = simulate(Step(1.0), 5.0, controller=c)
    assert r.success
    assert r.inter_event_times.min() > 1e-3 and r.inter_event_times.max() > 5e-3
    assert PAPER.trigger_threshold < 1e-3 and simulate(Step(1.0), 0.5).inter_event_times.min() \
        < 2e-4


def test_the_5ms_sampled_loop_is_a_periodic_smc():
    r = simulate(Step(1.0), 15.0, trigger="periodic", dt=0.005)
    assert r.n_events >= 0.99 * r.time.size          # 3,000 of 3,001 samples fire


def test_the_step_settles_to_a_bias_not_to_zero():
    r = simulate(Step(1.0), 40.0)
    bias, se = long_run_bias(r.time, r.output("e"), 5.0)
    assert abs(bias + 4.27e-4) < 5e-6 and se < 1e-6
    # at 15 s the "steady-state error" is still larger than the bias: the transient's tail
    assert np.max(np.abs(r.output("e")[(r.time > 14) & (r.time <= 15)])) > 2 * abs(bias)


def test_drift_toward_the_surface_is_not_a_violation_and_post_jump_removes_violations():
    rep = check_etsmc(response=simulate(Sine(1.0, 1.0), 3.0))
    v = rep["sliding"].values
    assert v["observed_max_away"] <= v["observed_max"]
    fixed = check_etsmc(response=simulate(Sine(1.0, 1.0), 3.0,
                                          controller=PAPER.replace(law="post_jump")))
    assert fixed["sliding"].values["fraction_of_holds_violating"] == 0.0
