"""Analytic class-incremental learning as scikit-learn estimators.

Public names are re-exported here; the implementation lives in private modules.
"""

from ._analytic import AnalyticClassifier
from ._doc_link import link_to_api_pages
from ._open_set import OpenSetClassifier
from ._pipeline import IncrementalPipeline, make_incremental_pipeline
from ._place_recognizer import make_place_recognizer, select_place_recognizer
from ._presets import (
    VARIANT_NAMES,
    ACILClassifier,
    GMMACILClassifier,
    HACILClassifier,
    SLAMClassifier,
    UACILClassifier,
    make_variant,
)
from ._spatial import SpatialQuantizer
from ._subclass import HashedSubclassClassifier, center_rows
from ._teacher import TaskSpecialistTeacher
from .alignment import (
    AnalyticDomainAdapter,
    DisentangledDomainAdapter,
    MomentAligner,
    SessionAligner,
)

__version__ = "0.1.0"

__all__ = [
    "ACILClassifier",
    "AnalyticClassifier",
    "AnalyticDomainAdapter",
    "DisentangledDomainAdapter",
    "GMMACILClassifier",
    "HACILClassifier",
    "HashedSubclassClassifier",
    "IncrementalPipeline",
    "MomentAligner",
    "OpenSetClassifier",
    "SLAMClassifier",
    "SessionAligner",
    "SpatialQuantizer",
    "TaskSpecialistTeacher",
    "UACILClassifier",
    "VARIANT_NAMES",
    "center_rows",
    "make_incremental_pipeline",
    "make_place_recognizer",
    "select_place_recognizer",
    "make_variant",
]

link_to_api_pages({name: globals()[name] for name in __all__})
