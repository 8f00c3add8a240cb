"""Domain alignment: transformers that learn from a stream of calls and align rows.

At training time, every call (task) is aligned to the first one: moment matching
(:class:`MomentAligner`, "Vanilla DA", Eq. 1-2), moment matching and a closed-form
geometric projection (:class:`AnalyticDomainAdapter`, Analytic A-DDA, Eq. 1-6), a
style-truncating bottleneck trained with torch (:class:`DisentangledDomainAdapter`,
D-DA). At test time, :class:`SessionAligner` maps each session onto the moments of
all training rows, per session or causally; :class:`OnlineSession` is its
frame-by-frame form. The estimators are also exported by :mod:`sklearn_acil`.
"""

from ._neural_adapter import DisentangledDomainAdapter
from ._session import OnlineSession, SessionAligner
from ._task import AnalyticDomainAdapter, MomentAligner

__all__ = [
    "AnalyticDomainAdapter",
    "DisentangledDomainAdapter",
    "MomentAligner",
    "OnlineSession",
    "SessionAligner",
]
