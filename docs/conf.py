"""Sphinx configuration of the sb3-xddpg documentation (``sphinx-build -W docs docs/_build``)."""

import os
import sys

sys.path.insert(0, os.path.abspath(".."))
from sb3_xddpg.version import __version__

project = "sb3-xddpg"
author = "sb3-xddpg developers"
copyright = author  # the footer said "Copyright ." without it
release = version = __version__
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.viewcode", "myst_parser"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
# study_*/: the runners' data folders (study_data, study_300k, study_swimmer_1m, study_allocation, ...), not pages.
exclude_patterns = ["_build", "study_*"]
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"show-inheritance": True}
# The Read the Docs theme, as SB3 and sb3-contrib use (in the [docs] extra).
html_theme = "sphinx_rtd_theme"
html_static_path = ["_static"]
html_css_files = ["custom.css"]
myst_heading_anchors = 3
