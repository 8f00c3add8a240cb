"""Continual-learning baselines: streaming ones without torch, neural ones as skorch estimators.

The streaming baselines (retrieval, class means, streaming LDA, RanPAC) need only numpy,
scipy and scikit-learn and are imported with the package. The neural ones need torch and
skorch; they are imported on first use (``from baselines import LwFClassifier``), so that
``import baselines`` does not start torch for a user of the streaming ones.
"""

import importlib

from ._buffer import ReplayBuffer
from .class_mean import NearestClassMean
from .ranpac import RanPAC
from .retrieval import KNNRetrieval
from .streaming_lda import StreamingLDA

# Public name -> the submodule that defines it (imported when the name is first used).
_LAZY = {
    "BaseContinualClassifier": "._base",
    "CLEARClassifier": ".clear",
    "CLSLAMClassifier": ".clslam",
    "DERClassifier": ".der",
    "DualLoRAClassifier": ".duallora",
    "FineTuneClassifier": ".finetune",
    "HATClassifier": ".hat",
    "LwFClassifier": ".lwf",
    "PROLClassifier": ".prol",
}

__all__ = sorted(
    ["KNNRetrieval", "NearestClassMean", "RanPAC", "ReplayBuffer", "StreamingLDA", *_LAZY]
)


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
