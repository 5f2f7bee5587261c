"""Sphinx configuration of the piezo_control documentation.

Build (warnings are errors, tutorials are executed)::

    python -m sphinx -W --keep-going -b html docs docs/_build/html

The build works offline: no intersphinx inventories are fetched.
"""

import os
import sys
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import piezo_control  # noqa: E402

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS))  # gallery_order, the tutorials' sort key

# -- Project ---------------------------------------------------------------
project = "piezo_control"
author = "piezo_control developers"
copyright = "piezo_control developers"  # noqa: A001
release = piezo_control.__version__
version = release

# -- General ---------------------------------------------------------------
extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]
templates_path = ["_templates"]
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints"]
default_role = "literal"

# -- API reference (autosummary + numpydoc) --------------------------------
autosummary_generate = True
autosummary_imported_members = False
autodoc_typehints = "none"  # types are in the numpydoc "Parameters" sections
autodoc_member_order = "bysource"
numpydoc_show_class_members = False  # members are documented by the class template
numpydoc_class_members_toctree = False
numpydoc_validation_checks = set()

# -- Gallery (examples/ -> auto_examples/, every plot_*.py executed) --------
sphinx_gallery_conf = {
    "examples_dirs": str(DOCS.parent / "examples"),
    "gallery_dirs": str(DOCS / "auto_examples"),
    "filename_pattern": r"/plot_.*\.py$",  # execute every plot_*.py
    "ignore_pattern": r"__init__\.py",
    "within_subsection_order": "gallery_order.TutorialNumber",  # plot_10 after plot_9
    "image_scrapers": ("matplotlib",),
    "remove_config_comments": True,
    "only_warn_on_example_error": False,  # a failing tutorial fails the build
    "doc_module": ("piezo_control",),
    "reference_url": {"piezo_control": None},  # link code in examples to the API pages
    "backreferences_dir": None,
    "show_memory": False,
    "download_all_examples": False,
}

# -- HTML ------------------------------------------------------------------
html_theme = "pydata_sphinx_theme"
html_title = f"piezo_control {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc", "sourcelink"],
}
html_sidebars = {"index": [], "getting_started": []}
