"""Saving and loading the estimators: pickle, joblib, and skops with a trusted type list.

Every estimator of the package pickles (``pickle``, ``joblib.dump``) mid-stream and,
once loaded, goes on learning exactly as the original would. The numpy estimators
(everything but the torch-based ``DisentangledDomainAdapter``) also load with
``skops.io``, which refuses to build any type it is not told to trust: pass it
:func:`trusted_types`, the package's own types. scikit-learn, numpy and scipy types
inside (a fitted ``projection`` such as ``GaussianRandomProjection``, the steps of an
``IncrementalPipeline``) are trusted by skops by default; a third-party step or
projection needs its own names added (``skops.io.get_untrusted_types`` lists them).
"""

from ._open_set import OpenSetClassifier
from ._analytic import _MOVED_TO_PRESETS, AnalyticClassifier
from ._pipeline import IncrementalPipeline
from ._presets import (
    ACILClassifier,
    GMMACILClassifier,
    HACILClassifier,
    SLAMClassifier,
    UACILClassifier,
)
from ._rls import RLSState
from ._spatial import SpatialQuantizer
from ._subclass import HashedSubclassClassifier, center_rows
from ._state import AnalyticState
from ._teacher import TaskSpecialistTeacher
from .alignment import AnalyticDomainAdapter, MomentAligner, SessionAligner

__all__ = ["TRUSTED_TYPES", "trusted_types"]

# The estimators, and the state records inside the analytic classifiers.
_TRUSTED_CLASSES = (
    AnalyticClassifier,
    ACILClassifier,
    UACILClassifier,
    GMMACILClassifier,
    HACILClassifier,
    SLAMClassifier,
    HashedSubclassClassifier,
    TaskSpecialistTeacher,
    MomentAligner,
    AnalyticDomainAdapter,
    SessionAligner,
    SpatialQuantizer,
    IncrementalPipeline,
    OpenSetClassifier,
    AnalyticState,
    RLSState,
)

# Functions a step may hold (make_place_recognizer's FunctionTransformer).
_TRUSTED_FUNCTIONS = (center_rows,)

# Paths from before the aligners moved to sklearn_acil.alignment and the presets to
# sklearn_acil._presets: files saved then name them, and still load (the old modules
# answer those names).
_MOVED_TYPES = (
    *(f"sklearn_acil._analytic.{name}" for name in sorted(_MOVED_TO_PRESETS)),
    "sklearn_acil._alignment.AnalyticDomainAdapter",
    "sklearn_acil._alignment.MomentAligner",
    "sklearn_acil._session.SessionAligner",
)

TRUSTED_TYPES = tuple(
    sorted(
        [f"{obj.__module__}.{obj.__qualname__}" for obj in _TRUSTED_CLASSES + _TRUSTED_FUNCTIONS]
        + list(_MOVED_TYPES)
    )
)
"""Names of the package's types that a skops file of its estimators may hold."""


def trusted_types():
    """The type names to pass as ``trusted`` to ``skops.io.load`` / ``skops.io.loads``.

    They are exactly the package's own types that ``skops.io.get_untrusted_types``
    reports for its numpy estimators (the analytic classifiers and their state
    records ``AnalyticState`` and ``RLSState``, the teacher, the alignment
    transformers (training- and test-time), the spatial quantizer, the
    incremental pipeline, the open-set classifier, and
    :func:`~sklearn_acil.center_rows`, the function of the place recognizer's
    ``FunctionTransformer``), and the paths the aligners had before they moved to
    ``sklearn_acil.alignment``, which files saved earlier hold. Trusting them
    means trusting the file to hold this package's estimators; review
    ``get_untrusted_types`` of a file from elsewhere before loading it.

    Returns
    -------
    names : list of str
        Fully qualified type names, sorted.

    Examples
    --------
    >>> import numpy as np
    >>> import skops.io as sio
    >>> from sklearn_acil import SLAMClassifier
    >>> from sklearn_acil.persistence import trusted_types
    >>> rng = np.random.default_rng(0)
    >>> X, y = rng.normal(size=(60, 4)), np.repeat([0, 1, 2], 20)
    >>> clf = SLAMClassifier(random_state=0).partial_fit(X[:40], y[:40], classes=[0, 1, 2])
    >>> data = sio.dumps(clf)
    >>> set(sio.get_untrusted_types(data=data)) <= set(trusted_types())
    True
    >>> copy = sio.loads(data, trusted=trusted_types())
    >>> clf = clf.partial_fit(X[40:], y[40:])
    >>> copy = copy.partial_fit(X[40:], y[40:])
    >>> bool(np.array_equal(clf.decision_function(X), copy.decision_function(X)))
    True
    """
    return list(TRUSTED_TYPES)
