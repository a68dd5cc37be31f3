"""Sphinx configuration of the frictionstage manual (``python -m sphinx -W docs docs/_build``).

The pages are Markdown (MyST); the tutorials are MyST notebooks, executed on every build;
the API reference comes from the docstrings (NumPy style).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

project = "frictionstage"
author = "the frictionstage developers"
copyright = "2026, the frictionstage developers"  # noqa: A001 - Sphinx's name

extensions = [
    "myst_nb",
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
]

# the tutorials run on every build; a cell that raises fails it
nb_execution_mode = os.environ.get("FRICTIONSTAGE_DOCS_EXECUTE", "force")
nb_execution_timeout = 900
nb_execution_raise_on_error = True
nb_execution_show_tb = True
nb_merge_streams = True

myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": False}
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
napoleon_use_ivar = True  # Attributes as fields: a NamedTuple's are not described twice

source_suffix = {".md": "myst-nb"}
exclude_patterns = ["_build", "**.ipynb_checkpoints", "jupyter_execute"]
html_theme = "furo"
html_title = "frictionstage"
html_static_path: list[str] = []
# "ref.python": a short name in a docstring that several classes define (``n_actuators``,
# ``FrictionLaw`` re-exported by frictionstage.friction) links to one of them
suppress_warnings = ["myst.header", "ref.python"]
