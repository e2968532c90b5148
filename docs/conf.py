"""Sphinx configuration of the magcarrier site (``make docs``).

Built from what ``make figures`` produced: the executed notebooks in ``build/notebooks``
(rendered as they are, never re-executed) and ``figures/claims.csv``. The pages generated
from the package and from those outputs are written by ``_ext/magcarrier_docs.py``.
Warnings are errors (``sphinx-build -W --keep-going``).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "_ext"))

from magcarrier_docs import api_entries

from magcarrier import __version__

project = "magcarrier"
author = "magcarrier contributors"
copyright = "magcarrier contributors"
release = __version__
version = __version__

extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
    "sphinxarg.ext",
    "mathml_math",
    "magcarrier_docs",
    "build_speed",  # after numpydoc, whose listeners it changes
]

root_doc = "index"
# generated/ holds fragments that pages include, not pages; so do the two guide pages that
# the rig guide includes (the README's text on calibration, the live view and dataset states)
exclude_patterns = [
    "_build",
    "**.ipynb_checkpoints",
    "_templates",
    "generated",
    "guide/calibration-and-live-view.md",
    "guide/dataset-states.md",
]
templates_path = ["_templates"]

# -- notebooks: rendered as papermill executed them ------------------------------------------
nb_execution_mode = "off"
nb_output_stderr = "remove"  # kernel chatter (warnings of libraries), not part of a study
myst_enable_extensions = ["colon_fence", "deflist"]
myst_heading_anchors = 3

# -- API reference ----------------------------------------------------------------------------
autosummary_generate = True
autosummary_ignore_module_all = False
autosummary_context = {"api_entries": api_entries}
# the tables of contents hold pages and sections (a package's modules), not every function
# and class: with one entry per object, the navigation of every page listed all 2,900 of
# them, and resolving it was a third of the build
toc_object_entries = False
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_preserve_defaults = True
numpydoc_show_class_members = False  # the members are documented by autodoc's :members:
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_validation_checks: set[str] = set()

# -- output -----------------------------------------------------------------------------------
html_math_renderer = "mathml"
# furo: a light theme (one stylesheet, one small script), which keeps the browser test's
# visit of every page short
html_theme = "furo"
html_title = f"magcarrier {release}"
html_show_sourcelink = False
html_copy_source = False

# claims and docstrings are quoted exactly as the report prints them: no typographic quotes
smartquotes = False
