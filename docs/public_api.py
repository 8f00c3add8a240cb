"""The public API in one place: the modules whose ``__all__`` is the public API.

The API reference (``api/index.rst``, written by ``conf.py`` at each build) lists
every name of every module here, and ``tests/test_docs.py`` checks that every
public module of the packages is listed, so a new name or module cannot be left
out of the reference.
"""

import importlib

#: (module, section title, one-line description), in the reference's order.
PUBLIC_MODULES = (
    ("sklearn_acil", "Classifiers, alignment and pipelines", "The analytic estimators and their helpers."),
    (
        "sklearn_acil.alignment",
        "Alignment",
        "The domain aligners (also exported by sklearn_acil) and the frame-by-frame OnlineSession.",
    ),
    ("sklearn_acil.datasets", "Data sets", "The generated lifelong-VPR stream, feature tables, digits."),
    ("sklearn_acil.distributed", "Dask", "The analytic statistics computed on a Dask cluster."),
    ("sklearn_acil.persistence", "Persistence", "Loading skops files of the estimators."),
    ("sklearn_acil.metrics", "Place-recognition metrics", "Recall@N, localization error, precision-recall of accepting."),
    (
        "baselines",
        "Baselines",
        "Streaming baselines without torch (retrieval, class means, streaming LDA, RanPAC) and the neural "
        "continual-learning baselines as skorch classifiers (need torch).",
    ),
)


def public_names(module_name):
    """The sorted ``__all__`` of a module."""
    return sorted(importlib.import_module(module_name).__all__)


def api_reference():
    """The reStructuredText of the API reference."""
    lines = [
        ".. This file is written by conf.py from public_api.py at each build; edit those.",
        "",
        "API reference",
        "=============",
        "",
        "Every public name, by module. The estimators follow scikit-learn's API: ``fit``,",
        "``partial_fit``, ``predict``, ``get_params`` / ``set_params``, ``clone``.",
        "",
    ]
    documented = {}  # id of an object -> the module whose section has its page
    for module, title, text in PUBLIC_MODULES:
        names = public_names(module)
        objects = {name: getattr(importlib.import_module(module), name) for name in names}
        new = [name for name in names if id(objects[name]) not in documented]
        again = [name for name in names if id(objects[name]) in documented]
        lines += [title, "-" * len(title), "", f".. currentmodule:: {module}", "", f"``{module}``: {text}", ""]
        if new:
            lines += [".. autosummary::", "   :toctree: generated/", "   :template: autosummary/public.rst", ""]
            lines += [f"   {name}" for name in new] + [""]
        if again:
            # One page an object: a second page of the same class is a duplicate description.
            homes = sorted({documented[id(objects[name])] for name in again})
            lines += [f"Also exported by ``{'``, ``'.join(homes)}``, whose section has their pages:", ""]
            lines += [".. autosummary::", ""] + [f"   {name}" for name in again] + [""]
        documented.update({id(objects[name]): module for name in new})
    return "\n".join(lines)
