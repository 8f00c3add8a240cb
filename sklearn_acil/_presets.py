"""The paper's named variants: make_variant, the variant table and the preset classes.

Variants are parameters of one estimator, :class:`~._analytic.AnalyticClassifier`;
each preset class and each row of the variant table only changes its defaults.
"""

import inspect

from ._analytic import AnalyticClassifier

VARIANT_NAMES = ("vanilla", "uacil", "gmm-acil", "hacil", "u+g", "g+h", "u+h", "slam")

_UNSCENTED = {"unscented": True}
_GMM = {"n_components": 8, "gmm_scaling": True}
_HINF = {"hinf_gamma": 5.0}

# All eight are rows of the paper's unified classifier fed by the teacher's logits.
_VARIANTS = {
    "vanilla": {},
    "uacil": _UNSCENTED,
    "gmm-acil": _GMM,
    "hacil": _HINF,
    "u+g": {**_UNSCENTED, **_GMM},
    "g+h": {**_GMM, **_HINF},
    "u+h": {**_UNSCENTED, **_HINF},
    "slam": {**_UNSCENTED, **_GMM, **_HINF},
}


def make_variant(name, **params):
    """One of the paper's eight analytic variants, by name.

    Parameters
    ----------
    name : {"vanilla", "uacil", "gmm-acil", "hacil", "u+g", "g+h", "u+h", "slam"}
        The variant: letters switch on the unscented targets (U), the GMM mixture
        of 8 experts with ``eta_gmm`` (G) and the H-infinity factor with gamma=5
        (H). All eight learn from the task-specialist teacher's targets.
    **params
        Other :class:`AnalyticClassifier` parameters, overriding the variant's.

    Returns
    -------
    estimator : AnalyticClassifier
        An unfitted classifier.

    Examples
    --------
    >>> from sklearn_acil import make_variant
    >>> make_variant("u+h", random_state=0)
    AnalyticClassifier(hinf_gamma=5.0, random_state=0, targets='teacher',
                       unscented=True)
    """
    if name not in _VARIANTS:
        raise ValueError(f"Unknown variant {name!r}; choose one of {list(VARIANT_NAMES)}.")
    return AnalyticClassifier(**{"targets": "teacher", **_VARIANTS[name], **params})


def _with_defaults(defaults):
    """An ``__init__`` with AnalyticClassifier's parameters and other defaults.

    scikit-learn reads an estimator's parameters from its ``__init__`` signature, so a
    preset needs a signature of its own; building it from the base signature keeps the
    parameter list in one place.
    """
    base = inspect.signature(AnalyticClassifier.__init__)

    def __init__(self, **params):
        AnalyticClassifier.__init__(self, **{**defaults, **params})

    __init__.__signature__ = base.replace(
        parameters=[
            p.replace(default=defaults.get(p.name, p.default)) for p in base.parameters.values()
        ]
    )
    return __init__


class _Preset(AnalyticClassifier):
    """Base of the named presets: AnalyticClassifier with other defaults only."""

    _defaults = {}

    def __init_subclass__(cls, **kwargs):
        cls.__init__ = _with_defaults(cls._defaults)
        super().__init_subclass__(**kwargs)


class ACILClassifier(_Preset):
    """The original ACIL of Zhuang et al.: one-hot targets, no teacher.

    :class:`AnalyticClassifier` with its default parameters; see it for the
    parameters and attributes. Recursive ridge regression on L2-normalized rows,
    whatever the split into calls equal to ridge regression on all rows at once.

    Examples
    --------
    >>> from sklearn.datasets import load_iris
    >>> from sklearn_acil import ACILClassifier
    >>> X, y = load_iris(return_X_y=True)
    >>> clf = ACILClassifier().partial_fit(X[y < 2], y[y < 2], classes=[0, 1, 2])
    >>> clf = clf.partial_fit(X[y == 2], y[y == 2])
    >>> round(clf.score(X, y), 2)
    0.79
    """

    _defaults = {"targets": "onehot"}


class UACILClassifier(_Preset):
    """UACIL: teacher targets with unscented perturbation (Eq. 10-11).

    :class:`AnalyticClassifier` with ``targets="teacher", unscented=True``.

    Examples
    --------
    >>> from sklearn.datasets import load_iris
    >>> from sklearn_acil import UACILClassifier
    >>> X, y = load_iris(return_X_y=True)
    >>> clf = UACILClassifier().fit(X, y)
    >>> clf.predict(X[:2])
    array([0, 0])
    """

    _defaults = {"targets": "teacher", "unscented": True}


class GMMACILClassifier(_Preset):
    """GMM-ACIL: a mixture of 8 analytic experts on a frozen partition, with eta_gmm.

    :class:`AnalyticClassifier` with ``targets="teacher", n_components=8,
    gmm_scaling=True``.

    Examples
    --------
    >>> from sklearn.datasets import load_iris
    >>> from sklearn_acil import GMMACILClassifier
    >>> X, y = load_iris(return_X_y=True)
    >>> clf = GMMACILClassifier(random_state=0).fit(X, y)
    >>> clf.partition_centers_.shape
    (8, 4)
    """

    _defaults = {"targets": "teacher", **_GMM}


class HACILClassifier(_Preset):
    """HACIL: teacher targets and the H-infinity Gram factor ``1 - 5**-2`` (Eq. 13).

    :class:`AnalyticClassifier` with ``targets="teacher", hinf_gamma=5.0``.

    Examples
    --------
    >>> from sklearn.datasets import load_iris
    >>> from sklearn_acil import HACILClassifier
    >>> X, y = load_iris(return_X_y=True)
    >>> clf = HACILClassifier().fit(X, y)
    >>> clf.predict(X[-2:])
    array([2, 2])
    """

    _defaults = {"targets": "teacher", **_HINF}


class SLAMClassifier(_Preset):
    """SLAM: unscented targets, GMM mixture with eta_gmm and H-infinity factor together.

    :class:`AnalyticClassifier` with ``targets="teacher", unscented=True,
    n_components=8, gmm_scaling=True, hinf_gamma=5.0``: the paper's full model.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_acil import SLAMClassifier
    >>> rng = np.random.default_rng(0)
    >>> centers = rng.normal(size=(6, 16))
    >>> y = np.repeat(np.arange(6), 30)
    >>> X = centers[y] + 0.2 * rng.normal(size=(180, 16))
    >>> clf = SLAMClassifier(random_state=0)
    >>> for task in range(3):
    ...     rows = (y // 2) == task
    ...     clf = clf.partial_fit(X[rows], y[rows], classes=np.arange(6))
    >>> clf.score(X, y) > 0.9
    True
    """

    _defaults = {"targets": "teacher", **_UNSCENTED, **_GMM, **_HINF}
