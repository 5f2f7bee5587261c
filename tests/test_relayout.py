"""The layout codemod ``tools/relayout.py``: its map and rewrites, on small sources only.

Nothing here moves a file; the tests hold before and after the move.
"""

import importlib.util
import pathlib

import pytest

TOOL = pathlib.Path(__file__).resolve().parents[1] / "tools" / "relayout.py"
spec = importlib.util.spec_from_file_location("relayout", TOOL)
rl = importlib.util.module_from_spec(spec)
spec.loader.exec_module(rl)

MAPPING = {
    "piezo_control": "piezo_control",
    "piezo_control.params": "piezo_control.model.params",
    "piezo_control._mechanics": "piezo_control.model._mechanics",
    "piezo_control.sensing": "piezo_control.sensing.sensor",
    "piezo_control.tune": "piezo_control.studies.tuning",
    "piezo_control.identify": "piezo_control.identification",
    "piezo_control.identify.fit": "piezo_control.identification.fit",
    "piezo_control.engine": "piezo_control.engine",
    "piezo_control.engine.batch": "piezo_control.engine.batch",
}
PACKAGES = {"piezo_control", "piezo_control.identify", "piezo_control.engine"}
ATTRS = {"piezo_control": {"tune", "identify", "ETSMC"}, "piezo_control.identify": {"identify"}}


@pytest.fixture(scope="module")
def ctx():
    return rl.Context(MAPPING, PACKAGES, ATTRS)


def test_rules_rename_every_module_a_function_shadows():
    shadowed = {"simulate", "compare", "tune", "identify"}
    assert all(rl.RULES[name].rsplit(".", 1)[-1] not in shadowed for name in shadowed)
    targets = list(rl.RULES.values())
    assert len(set(targets)) == len(targets)
    assert not set(rl.RULES) & rl.KEEP
    assert {t.split(".")[0] for t in targets} - {"engine"} <= set(rl.PACKAGE_DOCS) | {
        "identification"}


@pytest.mark.parametrize("pkg,target,expect", [
    ("piezo_control", "piezo_control.model.params", ".model.params"),
    ("piezo_control.engine", "piezo_control.model.params", "..model.params"),
    ("piezo_control.engine", "piezo_control.engine.records", ".records"),
    ("piezo_control.export", "piezo_control", ".."),
    ("piezo_control.studies", "piezo_control.studies", "."),
])
def test_relative(pkg, target, expect):
    assert rl.relative(pkg, target) == expect


def test_relative_imports_follow_the_file_to_its_new_package(ctx):
    src = "from .params import ETSMC  # noqa: F401\nfrom . import tune\n"
    out = rl.rewrite_source(src, ctx, "piezo_control/tune.py")
    # tune.py becomes studies/tuning.py; ``tune`` of the package is the function
    assert out == "from ..model.params import ETSMC  # noqa: F401\nfrom .. import tune\n"


def test_modules_imported_from_a_package_are_split_by_new_parent(ctx):
    src = "from .. import _mechanics, params, sensing\n"
    out = rl.rewrite_source(src, ctx, "piezo_control/engine/batch.py")
    assert out == ("from ..model import _mechanics, params\n"
                   "from ..sensing import sensor as sensing\n")
    src = "from piezo_control import sensing as s, ETSMC\n"
    assert rl.rewrite_source(src, ctx, "tests/test_x.py") == (
        "from piezo_control.sensing import sensor as s\nfrom piezo_control import ETSMC\n")


def test_dotted_references_and_the_functions_that_shadowed_modules(ctx):
    src = ('import piezo_control.tune as t\n'
           'from piezo_control.tune import Spec\n'
           'TARGET = "piezo_control.tune._workers"\n'
           'MODULE = "piezo_control.tune"\n'
           '"""See :func:`~piezo_control.tune` and :mod:`piezo_control.tune`,\n'
           ':func:`piezo_control.identify.identify` and piezo_control/identify/fit.py."""\n'
           'raise TypeError("from piezo_control.tune, got")\n')
    out = rl.rewrite_source(src, ctx, "tests/test_x.py")
    assert out == ('import piezo_control.studies.tuning as t\n'
                   'from piezo_control.studies.tuning import Spec\n'
                   'TARGET = "piezo_control.studies.tuning._workers"\n'
                   'MODULE = "piezo_control.studies.tuning"\n'
                   '"""See :func:`~piezo_control.tune` and :mod:`piezo_control.studies.tuning`,\n'
                   ':func:`piezo_control.identification.identify` and '
                   'piezo_control/identification/fit.py."""\n'
                   'raise TypeError("from piezo_control.tune, got")\n')
    # word boundaries: a longer name, a sub-command module, another package
    same = "piezo_control.tune_x piezo_control.cli.tune my_piezo_control.params\n"
    assert rl.rewrite_source(same, ctx, "docs/x.rst") == same


def test_lazy_table_strings_of_an_init_are_retargeted(ctx):
    src = '_LAZY = {"Spec": ".tune", "fit": ".identify.fit", "x": "piezo_control.params"}\n'
    out = rl.rewrite_source(src, ctx, "piezo_control/__init__.py")
    assert out == ('_LAZY = {"Spec": ".studies.tuning", "fit": ".identification.fit", '
                   '"x": "piezo_control.model.params"}\n')


def test_bound_attributes_of_an_eager_and_a_lazy_init():
    eager = "from . import _interrupt\nfrom .tune import Spec, tune\n__all__ = ['Spec', 'x']\n"
    assert rl.bound_attributes(eager) == {"Spec", "tune", "x"}
    lazy = "_LAZY = {'tune': '.tune'}\ndef __getattr__(name):\n    pass\n"
    assert rl.bound_attributes(lazy) == {"_LAZY", "tune", "__getattr__"}


def test_rewrap_moves_overflow_into_the_paragraph():
    long = "# " + "word " * 19 + "piezo_control.studies.tuning.box_stages and more"
    src = f"{long}\n# the next line\nx = 1\n"
    out = rl.rewrap(src, {0})
    lines = out.split("\n")
    assert all(len(line) <= rl.LINE_LENGTH for line in lines)
    assert " ".join(line.lstrip("# ") for line in lines[:2]).split() == (
        long + " the next line").lstrip("# ").split()
    doc = '    """' + "A " * 45 + 'end."""'
    assert all(len(x) <= rl.LINE_LENGTH for x in rl.rewrap(doc, {0}).split("\n"))
    test = '    """\n    >>> ' + "x" * 110 + '\n    """'
    assert rl.rewrap(test, {1}) == test              # doctest lines are left alone


def test_a_lazy_table_of_bare_module_names_is_retargeted(ctx):
    src = ('_BY_NAME = {"Spec": "tune", "ETSMC": "params"}\n'
           '_BY_MODULE = {"tune": ("Spec", "tune"), "identify": ["identify"]}\n'
           '__all__ = ["tune", "Spec"]\n')
    out = rl.rewrite_source(src, ctx, "piezo_control/__init__.py")
    assert out == ('_BY_NAME = {"Spec": "studies.tuning", "ETSMC": "model.params"}\n'
                   '_BY_MODULE = {"studies.tuning": ("Spec", "tune"), '
                   '"identification": ["identify"]}\n'
                   '__all__ = ["tune", "Spec"]\n')
