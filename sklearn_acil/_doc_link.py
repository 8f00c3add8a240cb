"""The documentation link of the estimators' HTML representation.

scikit-learn's HTML repr (a fitted estimator shown in Jupyter, or in the examples
gallery) puts a "?" in the corner of each estimator that links to its API page,
through the ``_doc_link_*`` hooks of ``BaseEstimator``. Our API pages are
``api/generated/sklearn_acil.<Name>.html`` of the documentation site built from
``docs/``. The base address is read from the environment variable
``SKLEARN_ACIL_DOCS_URL`` each time a repr is drawn (for example
``https://example.org/sklearn-acil/`` where the site is served, or
``file:///path/to/docs/_build/html/``); without it the link is relative,
``../api/generated/...``, which resolves from the pages of the built site's
examples gallery.
"""

import os

from sklearn.base import BaseEstimator

DOCS_URL_VARIABLE = "SKLEARN_ACIL_DOCS_URL"
#: From a page one level below the site's root (the examples gallery).
RELATIVE_DOCS_URL = "../"


def docs_url():
    """The documentation site's base address, ending in ``/``."""
    base = os.environ.get(DOCS_URL_VARIABLE) or RELATIVE_DOCS_URL
    return base if base.endswith("/") else base + "/"


def _url_parameters(estimator):
    # The page of the name the package exports (sklearn_acil.MomentAligner), wherever
    # the class is defined (sklearn_acil.alignment._task).
    return {
        "base": docs_url(),
        "estimator_module": estimator._doc_link_module,
        "estimator_name": type(estimator).__name__,
    }


def link_to_api_pages(namespace):
    """Give every estimator class in ``namespace`` (a module's globals) the link to its API page.

    Done once, where the public names are exported, so that a new public estimator
    gets its link by being exported.
    """
    for value in namespace.values():
        if isinstance(value, type) and issubclass(value, BaseEstimator):
            value._doc_link_module = "sklearn_acil"
            value._doc_link_template = "{base}api/generated/{estimator_module}.{estimator_name}.html"
            value._doc_link_url_param_generator = _url_parameters
