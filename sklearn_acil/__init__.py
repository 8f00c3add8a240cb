"""Analytic class-incremental learning as scikit-learn estimators.

Public names are re-exported here; the implementation lives in private modules.
"""

from ._alignment import AnalyticDomainAdapter, MomentAligner
from ._analytic import (
    VARIANT_NAMES,
    ACILClassifier,
    AnalyticClassifier,
    GMMACILClassifier,
    HACILClassifier,
    SLAMClassifier,
    UACILClassifier,
    make_variant,
)
from ._neural_adapter import DisentangledDomainAdapter
from ._pipeline import IncrementalPipeline, make_incremental_pipeline
from ._place_recognizer import make_place_recognizer
from ._session import SessionAligner
from ._spatial import SpatialQuantizer
from ._subclass import HashedSubclassClassifier, center_rows
from ._teacher import TaskSpecialistTeacher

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
    "SLAMClassifier",
    "SessionAligner",
    "SpatialQuantizer",
    "TaskSpecialistTeacher",
    "UACILClassifier",
    "VARIANT_NAMES",
    "center_rows",
    "make_incremental_pipeline",
    "make_place_recognizer",
    "make_variant",
]
