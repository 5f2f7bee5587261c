"""``import piezo_control`` and ``piezo-control --help`` are light; every public name works.

The package's ``__init__`` imports its submodules on first use (PEP 562 ``__getattr__``
over a name -> module table), so importing it, or building the command line's parser,
loads neither python-control nor matplotlib nor scipy.signal. These are behavioural
checks (what a fresh interpreter has imported), not timings.
"""

import json
import subprocess
import sys

import pytest

import piezo_control as pc

HEAVY = ("control", "matplotlib", "scipy.signal", "scipy.optimize")


def _fresh(code):
    """Run ``code`` in a fresh interpreter; it prints a JSON value, returned here."""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_import_loads_no_heavy_dependency():
    loaded = _fresh("import sys, json, piezo_control\n"
                    f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))")
    assert loaded == []


def test_help_builds_the_parser_without_heavy_dependencies():
    code = ("import contextlib, io, sys, json\n"
            "from piezo_control.cli import main\n"
            "out = io.StringIO()\n"
            "with contextlib.redirect_stdout(out):\n"
            "    rc = main(['--help'])\n"
            f"print(json.dumps([rc, 'identify' in out.getvalue(), "
            f"[m for m in {HEAVY!r} if m in sys.modules]]))")
    assert _fresh(code) == [0, True, []]


def test_every_public_name_resolves():
    for name in pc.__all__:
        assert getattr(pc, name) is not None, name
    namespace = {}
    exec("from piezo_control import *", namespace)
    assert set(pc.__all__) <= set(namespace)
    assert set(pc.__all__) <= set(dir(pc))
    assert pc.__version__ == "0.1.0"
    with pytest.raises(AttributeError, match="no_such_name"):
        pc.no_such_name  # noqa: B018


def test_identify_package_names_resolve():
    import importlib

    ident = importlib.import_module("piezo_control.identification")
    for name in ident.__all__:
        assert getattr(ident, name) is not None, name
    assert set(ident.__all__) <= set(dir(ident))
    with pytest.raises(AttributeError, match="no_such_name"):
        ident.no_such_name  # noqa: B018


def test_no_public_function_shadows_a_module():
    import importlib.util

    # simulate, identify, compare and tune were once both a function and a module
    for name in ("simulate", "identify", "compare", "tune"):
        assert importlib.util.find_spec(f"piezo_control.{name}") is None
        assert callable(getattr(pc, name)) and not isinstance(getattr(pc, name), type(pc))
    shadowing = [n for n in pc.__all__ if callable(getattr(pc, n))
                 and importlib.util.find_spec(f"piezo_control.{n}") is not None]
    assert shadowing == []


def test_no_public_name_is_a_module():
    import importlib
    import pkgutil

    for info in pkgutil.walk_packages(pc.__path__, "piezo_control."):
        # not __main__ (it runs the command line); not the numba kernels (optional)
        if not info.name.startswith(("piezo_control.cli.__main__",
                                     "piezo_control.engine._batch")):
            importlib.import_module(info.name)
    assert [n for n in pc.__all__ if isinstance(getattr(pc, n), type(pc))] == []


def test_cli_compare_keys_are_the_library_s():
    from piezo_control.cli.compare import KEYS
    from piezo_control.studies.comparison import CONTROLLERS

    assert KEYS == tuple(CONTROLLERS)


def test_the_cli_copies_of_the_identification_names_are_the_library_s():
    from piezo_control.cli import identify as cli_identify
    from piezo_control.identification import EXCITATIONS, PARAM_NAMES

    assert cli_identify.PARAM_NAMES == PARAM_NAMES
    assert cli_identify.EXCITATIONS == EXCITATIONS


def test_the_cli_copy_of_the_c_precisions_is_the_library_s():
    from piezo_control.cli import export_c as cli_export
    from piezo_control.export.ccode import PRECISIONS

    assert cli_export.PRECISIONS == PRECISIONS
