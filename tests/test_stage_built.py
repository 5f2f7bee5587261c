"""The stage as it is built: slew limit, transport delay, converter resolution, modes.

Reference: a tight ``solve_ivp`` (DOP853, rtol 1e-12) of the full ODE written out here —
``v' = clip((u_in − v)/τ, −S, S)`` (a ramp at ``S`` without a lag), the rate form (2) of
``h`` driven by ``v'``, ``M ÿ + B ẏ + K y = K (P v − h)`` and each mode ``q'' + 2ζω q' +
ω² q = gain ω² (P v − h)`` as extra states — with terminal events where the right-hand side
has a kink (``h = 0``, the ramp → exponential switch ``|u_in − v| = S τ``, the ramp's end),
the amplifier input changed at ``t_k + D`` from a queue of the commands, the converter's
rounding ``q·floor(u/q + 1/2)`` and the controller (law (8), trigger (21)) written out from
the paper; the controller's internal model by the conftest's integrated jump map.
"""

import math
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from piezo_control import ETSMC, PZS001, Actuator, Sine, Step, simulate
from piezo_control.design import Design
from piezo_control.engine.built import BuiltStage
from piezo_control.model.params import AliasingWarning, BoucWenParams, Mode


def _law(e1, e2, h, xd, xd1, xd2, m, c):
    """Law (8) written out from the paper."""
    a, b, g1 = m.K / m.M, m.B / m.M, m.K * m.P / m.M
    s = c.c1 * e1 + e2
    cf = c.c1 * e2 + (-a * e1 - b * e2)
    return -(cf + c.Ks * np.sign(s) - a * h - xd2 - a * xd - b * xd1) / g1


def _segment(x, t0, t1, u, p, tau, S):
    """The full ODE over ``[t0, t1]`` with the amplifier input ``u`` held (events at kinks)."""
    modes = p.modes
    d0 = np.sign(u - x[3])
    state = {"done": tau is None and (S is None or d0 == 0.0)}

    def vdot_of(v):
        if tau is None:
            return 0.0 if S is None or state["done"] else S * d0
        rate = (u - v) / tau
        return rate if S is None else min(max(rate, -S), S)

    def rhs(t, z):
        y, yd, h, v = z[:4]
        vd = vdot_of(v)
        hd = p.alpha * p.P * vd - p.beta * abs(vd) * h - p.gamma * vd * abs(h)
        F = p.P * v - h
        out = [yd, p.K / p.M * (F - y) - p.B / p.M * yd, hd, vd]
        for i, m in enumerate(modes):
            w = 2 * math.pi * m.freq
            q, qd = z[4 + 2 * i], z[5 + 2 * i]
            out += [qd, -w * w * q - 2 * m.zeta * w * qd + m.gain * w * w * F]
        return out

    def h_zero(t, z):               # the kink of |h| in (2)
        return z[2]

    def switch(t, z):               # ramp -> exponential (|u - v| = S tau), or the ramp's end
        return d0 * (u - z[3]) - (0.0 if tau is None else S * tau)

    h_zero.terminal = switch.terminal = True
    t = t0
    x = np.array(x, dtype=float)
    while t < t1:
        moving = d0 != 0.0 and not state["done"]
        events = ([h_zero] if moving else []) + \
            ([switch] if moving and S is not None and switch(t, x) > 0.0 else [])
        sol = solve_ivp(rhs, (t, t1), x, method="DOP853", rtol=1e-12, atol=1e-15,
                        events=events or None)
        assert sol.success, sol.message
        x, t = sol.y[:, -1].copy(), sol.t[-1]
        if sol.status == 1:
            if tau is None and len(sol.t_events[-1]) and events[-1] is switch:
                x[3], state["done"] = u, True        # the ramp reached the command
                continue
            nxt = min(t1, t + 1e-13)                 # step over the event point
            sol = solve_ivp(rhs, (t, nxt), x, method="DOP853", rtol=1e-12, atol=1e-15)
            x, t = sol.y[:, -1].copy(), nxt
    return x


def _reference_built(ref, T, dt, stage, model, c, act, bw_ref, frac=None):
    """The sampled ETSMC on the built stage, with solve_ivp between amplifier changes.

    Returns the measured position at the samples and the event indices (and, with ``frac``,
    the measured position ``frac dt`` after each sample).
    """
    n = int(math.floor(T / dt + 1e-9)) + 1
    nm = len(stage.modes)
    x = np.zeros(4 + 2 * nm)
    hm, u_held, started, ev = 0.0, 0.0, False, (0.0, 0.0)
    theta = c.sigma * c.mu / (c.L * math.hypot(c.c1, 1.0))
    pending, u_amp = [], 0.0
    ys, events, mids = [], [], []

    def measured(x):
        return (x[0] + sum(x[4 + 2 * i] for i in range(nm)),
                x[1] + sum(x[5 + 2 * i] for i in range(nm)))

    for k in range(n):
        t = k * dt
        xd, xd1, xd2, _ = ref.evaluate(t)
        ym, vm = measured(x)
        ys.append(ym)
        e1, e2 = ym - xd, vm - xd1
        if not started or math.hypot(ev[0] - e1, ev[1] - e2) >= theta:
            u = min(max(_law(e1, e2, hm, xd, xd1, xd2, model, c), act.u_min), act.u_max)
            hm = bw_ref.jump(hm, u_held, u, model)
            u_held, ev, started = u, (e1, e2), True
            events.append(k)
        q = act.dac_step
        pending.append((t + act.delay,
                        u_held if q is None else q * math.floor(u_held / q + 0.5)))
        t_cur, t_end = t, t + dt
        t_mid = None if frac is None else t + frac * dt
        while True:
            while pending and pending[0][0] <= t_cur + 1e-12 * dt:
                u_new = pending.pop(0)[1]
                if act.tau is None and act.slew_rate is None and u_new != x[3]:
                    x[2] = bw_ref.jump(x[2], x[3], u_new, stage)
                    x[3] = u_new
                u_amp = u_new
            t_next = min(t_end, pending[0][0]) if pending else t_end
            if t_end - t_next <= 1e-12 * dt:
                t_next = t_end
            if t_mid is not None and t_cur < t_mid < t_next:
                t_next = t_mid
            x = _segment(x, t_cur, t_next, u_amp, stage, act.tau, act.slew_rate)
            t_cur = t_next
            if t_cur == t_mid:
                mids.append(measured(x)[0])
            if t_cur >= t_end:
                break
    if frac is None:
        return np.array(ys), np.array(events)
    return np.array(ys), np.array(events), np.array(mids)


#: A hidden-style mismatched stage with a 700 Hz mode, and the controller's model.
STAGE = PZS001.replace(P=0.0191, alpha=0.55, beta=0.012, M=0.0062,
                       modes=(Mode(700.0, 0.05, 0.01), Mode(1900.0, 0.02, 0.004)))
MODEL = PZS001
DESIGN = ETSMC(c1=50.0, Ks=1000.0, sigma=0.5, mu=10.0, L=5.0)


@pytest.mark.parametrize("case", ["everything", "slew-no-lag", "delay-instant", "dac-sine",
                                  "mode-only", "delay-whole-samples"])
def test_built_stage_loop_matches_independent_integration(case, bw_ref):
    dt, T, ref = 1e-4, 0.02, Step(1.0)
    stage = STAGE
    if case == "everything":      # mode, fractional delay, lag, slew and limits together
        act = Actuator(tau=1e-4, u_min=0.0, u_max=150.0, slew_rate=3e4, delay=2.37e-4)
    elif case == "slew-no-lag":
        act = Actuator(u_min=0.0, u_max=150.0, slew_rate=2e4)
    elif case == "delay-instant":
        act, stage = Actuator(u_min=-20.0, u_max=100.0, delay=0.61e-4), PZS001
    elif case == "dac-sine":
        act, ref = Actuator(tau=5e-5, u_min=0.0, u_max=150.0, dac_step=150.0 / 4096), \
            Sine(0.5, 60.0, offset=1.0)
    elif case == "mode-only":
        act = Actuator(tau=1e-4)
    else:
        act = Actuator(tau=1e-4, slew_rate=5e4, delay=2 * dt)
    r = simulate(Design(model=MODEL, controller=DESIGN, actuator=act, trigger="periodic",
                        dt=dt), ref, T, stage=stage)
    assert r.success, r.message
    ys, events = _reference_built(ref, T, dt, stage, MODEL, DESIGN, act, bw_ref)
    assert np.max(np.abs(r.output("y") - ys)) <= 1e-8
    assert np.array_equal(np.rint(r.t_events / dt).astype(int), events)
    assert np.ptp(ys) > 0.05                       # the loop moved the stage
    if act.slew_rate is not None:       # a command step beyond S tau: the ramp was used
        jumps = np.abs(np.diff(np.r_[0.0, r.u_events]))
        assert np.max(jumps) > act.slew_rate * (act.tau or 0.0)


def test_slew_and_delay_change_the_response():
    """Each feature on its own changes the trajectory (the features are not ignored)."""
    d = Design(model=PZS001, controller=DESIGN, actuator=Actuator(tau=1e-4), trigger="periodic",
               dt=1e-4)
    base = simulate(d, Step(1.0), 0.01).output("y")
    for act in (Actuator(tau=1e-4, slew_rate=1e4), Actuator(tau=1e-4, delay=1.3e-4),
                Actuator(tau=1e-4, dac_step=0.5)):
        y = simulate(d.replace(actuator=act), Step(1.0), 0.01).output("y")
        assert np.max(np.abs(y - base)) > 1e-4
    y = simulate(d, Step(1.0), 0.01, stage=PZS001.replace(modes=(Mode(700, 0.05, 0.05),)))
    assert np.max(np.abs(y.output("y") - base)) > 1e-4


def test_output_grid_between_samples_matches_the_reference(bw_ref):
    """Off-sample output times continue the recorded sample exactly (ramp, delay, mode)."""
    dt, T, frac = 1e-4, 0.004, 0.43
    act = Actuator(tau=1e-4, u_min=0.0, u_max=150.0, slew_rate=3e4, delay=1.37e-4)
    n = int(round(T / dt))
    grid = np.arange(n) * dt + frac * dt
    d = Design(model=MODEL, controller=DESIGN, actuator=act, trigger="periodic", dt=dt)
    r = simulate(d, Step(1.0), T, stage=STAGE, timepts=grid)
    ys, _, mids = _reference_built(Step(1.0), T, dt, STAGE, MODEL, DESIGN, act, bw_ref,
                                   frac=frac)
    assert np.max(np.abs(r.output("y") - mids[:n])) <= 1e-8
    assert np.max(np.abs(r.output("y") - ys[:n])) > 1e-6     # not the sample values


def test_hold_of_a_ramp_then_exponential_matches_the_closed_form():
    """A single hold without a controller: v ramps, switches, decays (closed forms)."""
    st = BuiltStage(PZS001, Actuator(tau=1e-4, slew_rate=1e5))
    step = st.zoh(1e-3)
    y1, v1, h1, vs1, hp = step(0.0, 0.0, 0.0, 0.0, 100.0, 0.0)
    # 100 V at 1e5 V/s: ramp to 90 V in 0.9 ms, then 10 e^{-1} V short of u at 1 ms
    assert vs1 == pytest.approx(100.0 - 10.0 * math.exp(-1.0), rel=1e-13)
    x = _segment(np.zeros(4), 0.0, 1e-3, 100.0, PZS001, 1e-4, 1e5)
    assert abs(y1 - x[0]) <= 1e-10 and abs(h1 - x[2]) <= 1e-12 and hp == 0.0


def test_bad_input_is_refused_naming_the_field():
    for kw, field in ((dict(slew_rate=0.0), "slew_rate"), (dict(slew_rate=-1.0), "slew_rate"),
                      (dict(delay=-1e-4), "delay"), (dict(delay=math.inf), "delay"),
                      (dict(dac_step=0.0), "dac_step"), (dict(delay=math.nan), "delay")):
        with pytest.raises(ValueError, match=f"Actuator.{field}"):
            Actuator(**kw)
    with pytest.raises(TypeError, match="Actuator.slew_rate"):
        Actuator(slew_rate="fast")
    for kw, field in ((dict(freq=0.0), "freq"), (dict(freq=-5.0), "freq"),
                      (dict(zeta=-0.1), "zeta"), (dict(gain=-0.01), "gain"),
                      (dict(freq=math.inf), "freq")):
        with pytest.raises(ValueError, match=f"Mode.{field}"):
            Mode(**{**dict(freq=700.0, zeta=0.05, gain=0.01), **kw})
    with pytest.raises(TypeError, match="modes"):
        PZS001.replace(modes=(1.0,))
    with pytest.raises(ValueError, match="modes.0. has unknown"):
        BoucWenParams.from_dict({**PZS001.as_dict(), "modes": [{"freq": 1, "zeta": 0,
                                                                 "gain": 0, "q": 1}]})


def test_mode_above_nyquist_warns_and_continuous_or_compiled_off_samples_refuse():
    stage = PZS001.replace(modes=(Mode(7000.0, 0.05, 0.01),))
    d = Design(model=PZS001, controller=DESIGN, trigger="periodic", dt=1e-4)
    with pytest.warns(AliasingWarning, match="modes.0..freq = 7000.0 Hz"):
        simulate(d, Step(1.0), 0.002, stage=stage)
    with warnings.catch_warnings():
        warnings.simplefilter("error", AliasingWarning)
        simulate(d, Step(1.0), 0.002, stage=PZS001.replace(modes=(Mode(700.0, 0.05, 0.01),)))
    with pytest.raises(ValueError, match="BoucWenParams.modes"):
        simulate(d.replace(trigger="continuous", dt=None), Step(1.0), 0.002, stage=stage)
    with pytest.raises(ValueError, match="Actuator.slew_rate=30000.0.*timepts"):
        simulate(d.replace(actuator=Actuator(slew_rate=3e4)), Step(1.0), 0.002,
                 engine="compiled", timepts=[0.5e-4, 1.5e-4])


def test_modes_and_actuator_round_trip_through_dicts_and_old_dicts_still_load():
    p = STAGE
    assert BoucWenParams.from_dict(p.as_dict()) == p
    assert "modes" not in PZS001.as_dict() and BoucWenParams.from_dict(PZS001.as_dict()) == \
        PZS001
    a = Actuator(tau=1e-4, slew_rate=3e4, delay=1e-4, dac_step=0.01)
    assert Actuator(**a.as_dict()) == a
    assert set(Actuator(tau=1e-4).as_dict()) == {"tau", "u_min", "u_max"}


def test_stage_model_and_design_files_round_trip_modes(tmp_path):
    from piezo_control.io.stagefile import read_stage_model, write_stage_model
    from piezo_control.io.userfile import FileError

    path = write_stage_model(tmp_path / "stage.json", STAGE)
    assert read_stage_model(path).params == STAGE
    act = Actuator(tau=1e-4, u_min=0.0, u_max=150.0, slew_rate=3e4, delay=2.37e-4,
                   dac_step=150.0 / 4096)
    d = Design(model=STAGE, controller=DESIGN, actuator=act, trigger="periodic", dt=1e-4)
    d.save(tmp_path / "d.json")
    back = Design.load(tmp_path / "d.json")
    assert back == d and back.model.modes == STAGE.modes and back.actuator == act
    old = Design(model=PZS001, actuator=Actuator(tau=1e-4)).to_dict()   # a file without them
    assert "modes" not in old["model"] and "slew_rate" not in old["actuator"]
    assert Design.from_dict(old).model.modes == ()
    bad = d.to_dict()
    bad["model"]["modes"][0]["zeta"] = -1.0
    with pytest.raises(FileError, match=r"model.modes\[0\].*Mode.zeta"):
        Design.from_dict(bad)


def test_monte_carlo_runs_built_stages_and_the_continuous_block_refuses_modes(bw_ref):
    from piezo_control import monte_carlo, piezo_plant

    act = Actuator(tau=1e-4, u_min=0.0, u_max=150.0, slew_rate=3e4, delay=1.37e-4)
    d = Design(model=MODEL, controller=DESIGN, actuator=act, trigger="periodic", dt=1e-4)
    mc = monte_carlo(d, [STAGE, STAGE.replace(P=0.018)], Step(1.0), 0.004, keep_responses=True)
    ys, _ = _reference_built(Step(1.0), 0.004, 1e-4, STAGE, MODEL, DESIGN, act, bw_ref)
    assert np.max(np.abs(mc.responses[0].output("y") - ys)) <= 1e-8
    with pytest.raises(ValueError, match="piezo_plant does not model BoucWenParams.modes"):
        piezo_plant(STAGE)


def _block_reference(stage, act, dt, u_seq):
    """The built stage driven by the commands ``u_seq`` held for ``dt`` each: the command
    clipped and rounded to the converter's step reaches the amplifier ``delay`` later; the
    full ODE between the changes of the amplifier input by a tight ``solve_ivp``
    (:func:`_segment`). Returns the measured ``y + Σ q`` at each sample."""
    q = act.dac_step
    arrivals = [(k * dt + act.delay,
                 (lambda c: c if q is None else q * math.floor(c / q + 0.5))(
                     min(max(u, act.u_min), act.u_max)))
                for k, u in enumerate(u_seq)]
    x = np.zeros(4 + 2 * len(stage.modes))
    u_amp, t, out = 0.0, 0.0, []
    for k in range(len(u_seq)):
        tk = k * dt
        out.append(x[0] + sum(x[4 + 2 * i] for i in range(len(stage.modes))))
        cuts = sorted({tk + dt} | {ta for ta, _ in arrivals if tk < ta < tk + dt})
        for ta in cuts:
            for tb, ub in arrivals:          # the input that holds from t on
                if tb <= t + 1e-15:
                    u_amp = ub
            x = _segment(x, t, ta, u_amp, stage, act.tau, act.slew_rate)
            t = ta
    return np.array(out)


@pytest.mark.parametrize("delay", [0.0, 1.0e-4, 2.37e-4])
def test_sampled_block_of_the_built_stage_matches_the_independent_integration(delay):
    """sampled_piezo_plant with modes, slew, lag, delay and a converter step, driven by a
    command sequence through ct.input_output_response, against the full ODE."""
    import control as ct

    from piezo_control import sampled_piezo_plant

    dt = 1e-4
    stage = STAGE
    act = Actuator(tau=1e-4, u_min=0.0, u_max=150.0, slew_rate=3e4, delay=delay,
                   dac_step=150.0 / 4096)
    rng = np.random.default_rng(4)
    u = np.concatenate([np.full(5, 60.0), rng.uniform(-10.0, 160.0, 35)])
    plant = sampled_piezo_plant(stage, dt=dt, actuator=act)
    n_pending = sum(lbl.startswith("pending") for lbl in plant.state_labels)
    assert n_pending == math.floor(delay / dt + 1e-9) + 1
    t = np.arange(u.size) * dt
    resp = ct.input_output_response(plant, t, u)
    want = _block_reference(stage, act, dt, u)
    assert np.max(np.abs(resp.outputs[0] - want)) <= 1e-8
    assert np.max(np.abs(want)) > 0.02                       # it moved (4 ms)


def test_sampled_block_closes_the_loop_as_simulate_does():
    """The built block in ct.interconnect with the ETSMC block: the sampled engine's run."""
    import control as ct

    from piezo_control import Design, Step, etsmc_controller, sampled_piezo_plant, simulate

    dt = 1e-4
    act = Actuator(tau=1e-4, u_min=0.0, u_max=150.0, slew_rate=3e4, delay=1.5e-4)
    plant = sampled_piezo_plant(STAGE, dt=dt, actuator=act, name="stage")
    ctrl = etsmc_controller(MODEL, controller=DESIGN, dt=dt, actuator=act)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loop = ct.interconnect([plant, ctrl], inputs=["xd", "xd_dot", "xd_ddot"],
                               outputs=["y", "u"])
    n = 300
    t = np.arange(n) * dt
    r = ct.input_output_response(loop, t, Step(1.0).as_inputs(t))
    d = Design(model=MODEL, controller=DESIGN, actuator=act, trigger="periodic", dt=dt)
    ref = simulate(d, Step(1.0), t[-1], stage=STAGE, engine="python")
    assert np.max(np.abs(r.outputs[0] - ref.output("y"))) <= 1e-12
    assert np.max(np.abs(r.outputs[1] - ref.output("u"))) <= 1e-12
