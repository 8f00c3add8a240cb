"""Sphinx configuration of the sklearn-acil documentation.

Build (offline, warnings are errors): ``python -m sphinx -W -b html docs docs/_build/html``.
No intersphinx inventories are fetched: the build needs no network.
"""

import os
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
# The checkout's code, not an installed copy of another checkout.
sys.path[:0] = [str(ROOT), str(DOCS)]
# The gallery's torch example needs scipy's array API support, which is read once
# when scipy is first imported: before any example (or autodoc) imports it.
os.environ.setdefault("SCIPY_ARRAY_API", "1")
# One BLAS thread: the examples are small, and the machine may be shared.
for variable in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(variable, "1")

import sklearn_acil  # noqa: E402
from public_api import api_reference  # noqa: E402

project = "sklearn-acil"
author = "The sklearn-acil developers"
copyright = "2026, the sklearn-acil developers"
release = sklearn_acil.__version__
version = ".".join(release.split(".")[:2])

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "**.ipynb_checkpoints", "auto_examples/*.ipynb", "auto_examples/*.py",
                    "auto_examples/*.zip", "auto_examples/*.md5", "auto_examples/*.json"]
templates_path = ["_templates"]

# The API reference is written from the one list of public modules at each build.
(DOCS / "api").mkdir(exist_ok=True)
_reference = api_reference()
_index = DOCS / "api" / "index.rst"
if not _index.exists() or _index.read_text() != _reference:
    _index.write_text(_reference)

autosummary_generate = True
autodoc_default_options = {"members": True, "inherited-members": False}
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks = set()
# numpydoc would turn every type name in Parameters into a cross-reference, and
# names from numpy, scipy or scikit-learn have no target without intersphinx.
numpydoc_xref_param_type = False

myst_enable_extensions = ["dollarmath", "colon_fence"]
myst_heading_anchors = 3

sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "reference_url": {"sklearn_acil": None},
    "doc_module": ("sklearn_acil",),
    "backreferences_dir": None,
    "show_memory": False,
    "capture_repr": ("_repr_html_", "__repr__"),
}

html_theme = "pydata_sphinx_theme"
html_title = f"sklearn-acil {release}"
html_theme_options = {
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
}
html_static_path = []
html_show_sourcelink = False

# Nothing is fetched: no intersphinx, no external images.
intersphinx_mapping = {}


def _skip_metadata_requests(app, what, name, obj, skip, options):
    # scikit-learn generates set_fit_request, set_score_request, ... on every
    # estimator; their docstrings point into scikit-learn's own site (its glossary
    # and user guide), which an offline build cannot link to.
    if name.startswith("set_") and name.endswith("_request"):
        return True
    return None


def setup(app):
    app.connect("autodoc-skip-member", _skip_metadata_requests)
