"""Where MomentAligner and AnalyticDomainAdapter lived before ``sklearn_acil.alignment``.

pickle and skops store a class by its module path: files saved before the move name
this module, and load through it. New code imports from ``sklearn_acil``.
"""

from .alignment._task import AnalyticDomainAdapter, MomentAligner

__all__ = ["AnalyticDomainAdapter", "MomentAligner"]
