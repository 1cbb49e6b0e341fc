"""Sphinx configuration of the adaptive_tracking docs: MyST Markdown guide pages under guide/,
an API reference under api/ generated from the docstrings (autodoc + autosummary).

Build (warnings are errors, as in CI):

    python -m sphinx -W --keep-going -b html docs docs/_build/html

The API reference documents every name of ``adaptive_tracking.__all__`` through its public path
(``adaptive_tracking.ABTTC``, not the module that defines it), so it survives internal moves; the
local extension ``public_api`` fails the build when a public name has no entry.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
sys.path.insert(0, str(DOCS.parent))        # the checkout's package, also without installing
sys.path.insert(0, str(DOCS / "_ext"))

import adaptive_tracking  # noqa: E402

# Stubs of names that left __all__ would linger (and warn) from an earlier local build.
shutil.rmtree(DOCS / "api" / "generated", ignore_errors=True)

project = "adaptive_tracking"
author = "adaptive_tracking contributors"
copyright = "adaptive_tracking contributors"
version = release = adaptive_tracking.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "public_api",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
templates_path = ["_templates"]

# MyST: heading anchors so guide pages can link to each other's sections (page.md#section)
myst_heading_anchors = 3
myst_enable_extensions = ["deflist"]

# autosummary writes one page per public name into api/generated/ at build time (not committed)
autosummary_generate = True
autosummary_imported_members = True
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_default_options = {"members": True, "show-inheritance": True}
napoleon_google_docstring = True
napoleon_numpy_docstring = True

html_theme = "furo"
html_title = f"adaptive_tracking {release}"
