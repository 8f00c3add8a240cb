"""Where DisentangledDomainAdapter lived before ``sklearn_acil.alignment``.

pickle stores a class by its module path: files saved before the move name this
module, and load through it. New code imports from ``sklearn_acil``.
"""

from .alignment._neural_adapter import DisentangledDomainAdapter

__all__ = ["DisentangledDomainAdapter"]
