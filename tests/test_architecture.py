"""The structure the toolbox promises: one place per equation, one engine, one response.

Static checks (module size, import cycles, private names across modules, self-standing
docs) and behavioural ones: every python-control block honours ``params=`` overrides;
every loop returns the same response class; every path that uses an equation agrees with
its single function.
"""

import ast
import math
import pathlib
import re

import control as ct
import numpy as np
import pytest

import piezo_control as pc
from piezo_control import (
    ETSMC,
    PZS001,
    BoundaryLayerSMC,
    EventResponse,
    PeriodicSMC,
    PIDInverse,
    Sine,
    Step,
    simulate,
)
from piezo_control.controllers.smc import LawConstants, smc_law
from piezo_control.model.hysteresis import rate

PKG = pathlib.Path(pc.__file__).parent
ROOT = PKG.parent


def _modules():
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        yield ".".join(parts), path


def _resolve(package, node):
    """The absolute module name of an ``ImportFrom`` (relative or absolute)."""
    if not node.level:
        return node.module or ""
    base = package.split(".")
    base = base[:len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(name, path):
    """Package-internal modules imported at module level (resolved absolute names)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    out = []
    for node in tree.body:                      # module level only
        if isinstance(node, ast.ImportFrom) and node.level:
            out.append((_resolve(package, node), [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            out.extend((a.name, []) for a in node.names if a.name.startswith("piezo_control"))
    return out


def _all_imports(name, path):
    """Every import of ``name`` that runs at some point: module level, inside functions and
    classes (``ast.walk``), and a package's lazy table (``_SUBMODULES = {"module": names}``
    of an ``__init__``, imported by its ``__getattr__``). ``if TYPE_CHECKING:`` blocks never
    run and are left out."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    skip = {id(k) for n in ast.walk(tree) if isinstance(n, ast.If)
            and "TYPE_CHECKING" in ast.dump(n.test) for b in n.body for k in ast.walk(b)}
    out = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom):
            out.append((_resolve(package, node), [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            out.extend((a.name, []) for a in node.names)
        elif (isinstance(node, ast.Assign) and path.name == "__init__.py"
              and any(isinstance(t, ast.Name) and t.id == "_SUBMODULES" for t in node.targets)):
            out.extend((f"{package}.{k.value}", []) for k in node.value.keys)
    return out


def test_no_module_over_800_lines():
    long = {n: len(p.read_text(encoding="utf-8").splitlines()) for n, p in _modules()}
    assert {n: k for n, k in long.items() if k > 800} == {}


def _import_graph():
    mods = dict(_modules())
    graph = {}
    for name, path in mods.items():
        deps = set()
        for mod, names in _all_imports(name, path):
            # ``from M import a``: the submodule M.a if there is one, else M itself
            for cand in [f"{mod}.{n}" if f"{mod}.{n}" in mods else mod for n in names] or [mod]:
                while cand and cand not in mods:        # the nearest module of the package
                    cand = cand.rpartition(".")[0]
                if cand and cand != name:
                    deps.add(cand)
        graph[name] = deps
    return graph


def test_no_import_cycle_inside_the_package():
    # every import counts: module level, inside functions, and the lazy tables of the
    # packages' __init__ (a cycle through a function-level import is still a cycle: the
    # modules cannot be understood, tested or moved apart)
    graph = _import_graph()
    state = {}

    def visit(n, stack):
        state[n] = 1
        for d in sorted(graph[n]):
            if state.get(d) == 1:
                raise AssertionError(f"import cycle: {' -> '.join(stack + [n, d])}")
            if d not in state:
                visit(d, stack + [n])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [])


def test_the_import_graph_sees_every_kind_of_import():
    graph = _import_graph()
    # the package's lazy table (PEP 562 __getattr__) and identify's
    assert {"piezo_control.engine.simulation",
            "piezo_control.analysis.theorems"} <= graph["piezo_control"]
    assert "piezo_control.identification.fit" in graph["piezo_control.identification"]
    # a function-level import: cli.model imports the plots inside its run
    assert "piezo_control.analysis.plots" in graph["piezo_control.cli.model"]


def test_no_private_names_imported_across_modules():
    mods = dict(_modules())
    bad = []
    for name, path in _modules():
        for mod, names in _imports(name, path):
            # a private *module* (``from . import _io``) is fine; a private name is not
            bad.extend(f"{name}: {mod}.{n}" for n in names
                       if n.startswith("_") and not n.endswith("__")
                       and f"{mod}.{n}" not in mods)
    assert bad == []


def test_the_documentation_stands_alone():
    files = [*PKG.rglob("*.py"), *(ROOT / "docs").glob("*.rst"), *(ROOT / "examples").glob("*.py"),
             ROOT / "README.md"]
    cite = re.compile(r"DESIGN(\.md|\s+facts?\b)")      # the internal note, cited
    hits = [str(f) for f in files if f.exists() and cite.search(f.read_text(encoding="utf-8"))]
    assert hits == []


# ----------------------------------------------------------------------------
# params= overrides
# ----------------------------------------------------------------------------
DT = 1e-4
T_GRID = np.arange(120) * DT


def _loop_y(block, params=None, plant=None):
    plant = plant or pc.sampled_piezo_plant(dt=DT, name="plant")
    loop = ct.interconnect([plant, block], inputs=["xd", "xd_dot", "xd_ddot"], outputs=["y"],
                           check_unused=False)
    return ct.input_output_response(loop, T_GRID, Sine(1.0, 30.0).as_inputs(T_GRID),
                                    params=params).outputs


@pytest.mark.parametrize("make,override", [
    (lambda: pc.etsmc_controller(dt=DT), {"Ks": 2.0}),
    (lambda: pc.etsmc_controller(dt=DT), {"c1": 5.0}),
    (lambda: pc.etsmc_controller(dt=DT), {"model_P": 0.0186}),
    (lambda: pc.etsmc_controller(dt=DT), {"u_max": 0.01}),
    (lambda: pc.periodic_smc_controller(dt=DT), {"Ks": 2.0}),
    (lambda: pc.boundary_layer_smc_controller(dt=DT), {"phi": 100.0}),
    (lambda: pc.pid_inverse_controller(dt=DT), {"Kp": 1.0}),
])
def test_controller_blocks_honour_params_overrides(make, override):
    block = make()
    assert set(override) <= set(block.params)
    base = _loop_y(block)
    changed = _loop_y(block, params=override)
    assert not np.allclose(base, changed)
    # the override is the same as building the block with that setting
    assert np.array_equal(_loop_y(block, params={k: block.params[k] for k in override}), base)


def test_an_etsmc_override_equals_a_block_built_with_it():
    block = pc.etsmc_controller(dt=DT)
    assert np.array_equal(_loop_y(block, params={"Ks": 2.0}),
                          _loop_y(pc.etsmc_controller(controller=ETSMC(Ks=2.0), dt=DT)))
    model = PZS001.replace(P=0.0186)
    assert np.array_equal(_loop_y(block, params={"model_P": 0.0186}),
                          _loop_y(pc.etsmc_controller(model, dt=DT)))


def test_stage_overrides_leave_the_model_alone():
    # the plant's own P is "P"; the controller's model is "model_P": a mismatch study
    block = pc.etsmc_controller(dt=DT)
    mismatched = _loop_y(block, params={"P": 0.0186})
    en = simulate(Sine(1.0, 30.0), T_GRID[-1], params=PZS001.replace(P=0.0186), model=PZS001,
                  trigger="periodic", dt=DT)
    assert np.array_equal(mismatched[0], en.output("y"))


# ----------------------------------------------------------------------------
# one response class
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("controller", [ETSMC(), PeriodicSMC(), BoundaryLayerSMC(),
                                        PIDInverse(dt=DT)])
def test_every_loop_returns_the_one_response_class(controller):
    r = simulate(Step(1.0), 0.02, controller=controller, trigger="periodic", dt=DT)
    assert type(r) is EventResponse and isinstance(r, ct.TimeResponseData)
    assert r.success and r.status == 0 and r.status_name == "ok"
    assert r.n_updates == r.n_events == r.t_events.size
    assert r.h_events.shape == r.h_plus_events.shape == r.t_events.shape
    # h after each update is the exact jump map of h before it
    u_prev = np.concatenate([[0.0], r.u_events[:-1]])
    expect = [pc.bouc_wen_jump(h, a, b) for h, a, b in zip(r.h_events, u_prev, r.u_events,
                                                           strict=True)]
    np.testing.assert_allclose(r.h_plus_events, expect, rtol=0, atol=1e-15)
    if not isinstance(controller, ETSMC):
        assert r.n_updates == 201                       # every sample is an update


# ----------------------------------------------------------------------------
# one equation, every path
# ----------------------------------------------------------------------------
def test_continuous_plant_block_uses_the_one_rate_form():
    plant = pc.piezo_plant()
    rng = np.random.default_rng(0)
    for _ in range(50):
        x = rng.normal(size=3) * [1.0, 10.0, 0.05]
        u = rng.normal(size=2) * [50.0, 1e3]
        dx = plant.dynamics(0.0, x, u)
        assert dx[2] == rate(x[2], u[1], *PZS001.element)
        assert dx[1] == pytest.approx(PZS001.K / PZS001.M * (PZS001.P * u[0] - x[2] - x[0])
                                      - PZS001.B / PZS001.M * x[1], rel=1e-12)


def test_smc_block_and_engine_use_the_one_law():
    k = LawConstants()
    blk = pc.smc_controller()
    rng = np.random.default_rng(1)
    for _ in range(20):
        y, v, h, xd, xd1, xd2 = rng.normal(size=6)
        out = blk.output(0.0, [], [y, v, h, xd, xd1, xd2])
        assert tuple(out) == smc_law(y - xd, v - xd1, h, xd, xd1, xd2, k)
    # the exact continuous engine: every applied voltage is the law at the event state
    r = simulate(Sine(1.0, 1.0), 0.3)
    ref = np.array([Sine(1.0, 1.0).evaluate(t) for t in r.t_events]).T
    xd, xd1, xd2 = ref[0], ref[1], ref[2]
    u, s = smc_law(r.y_events - xd, r.ydot_events - xd1, r.h_events, xd, xd1, xd2, k)
    np.testing.assert_array_equal(r.u_events, u)
    np.testing.assert_array_equal(r.s_events, s)


def test_sliding_variable_is_one_function_on_the_output_grid():
    r = simulate(Step(1.0), 0.05)
    np.testing.assert_array_equal(r.output("s"), pc.sliding_variable(r.output("e"),
                                                                      r.output("edot"), 0.5))


def test_trigger_rule_is_one_function_in_both_engines():
    # periodic engine: an event exactly where trigger_fired says so
    r = simulate(Sine(1.0, 1.0), 0.2, trigger="periodic", dt=DT)
    k = LawConstants()
    e1, e2 = r.output("e"), r.output("edot")
    fired = np.zeros(r.time.size, dtype=bool)
    last = None
    for i in range(r.time.size):
        if last is None or pc.trigger_fired(e1[last], e2[last], e1[i], e2[i], k):
            fired[i], last = True, i
    idx = np.rint(r.t_events / DT).astype(int)
    assert np.array_equal(np.flatnonzero(fired), idx)
    assert math.isclose(k.threshold, ETSMC().trigger_threshold)


@pytest.mark.parametrize("law,rule", [("integral", "dwell"), ("adaptive", "dynamic"),
                                      ("post_jump", "relative"), ("desired", "petc"),
                                      ("boundary", "s_based")])
def test_law_variants_and_trigger_rules_combine_in_engine_and_block(law, rule):
    c = ETSMC(c1=40.0, Ks=120.0, sigma=0.5, mu=10.0, L=5.0, law=law, rule=rule)
    t = np.arange(200) * DT
    ref = Sine(1.0, 30.0)
    loop = pc.etsmc_loop(PZS001, c, dt=DT)
    blk = ct.input_output_response(loop, t, ref.as_inputs(t))
    en = simulate(ref, t[-1], controller=c, trigger="periodic", dt=DT)
    assert en.success
    assert np.array_equal(blk.outputs[0], en.output("y"))
    assert np.array_equal(blk.outputs[3], en.output("u"))
    ex = simulate(ref, 0.01, controller=c)          # the exact trigger takes it too
    assert ex.success and ex.n_events > 5
