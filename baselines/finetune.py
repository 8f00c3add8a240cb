"""Fine-tune: plain sequential training, the lower bound of the paper's Table I."""

from ._base import BaseContinualClassifier

__all__ = ["FineTuneClassifier"]


class FineTuneClassifier(BaseContinualClassifier):
    """Sequential fine-tuning: each task trains the network on its own rows, nothing else.

    No memory, no regularizer: the shared base alone (masked cross-entropy over the
    classes seen so far, head over the declared classes). It is the paper's "Fine-tune"
    row, the catastrophic-forgetting lower bound.

    Parameters
    ----------
    module, hidden_units, dropout, ce_scope, criterion, optimizer, lr, max_epochs, \
batch_size, classes, train_split, verbose, random_state, **kwargs
        As in :class:`~baselines.BaseContinualClassifier`. The defaults (MLP
        ``D -> 256 -> ReLU -> C``, Adam, ``lr=1e-3``, 5 epochs of batches of 128 per task)
        are sized for the benchmark's ten tasks of about 1,500 rows of 1024-d features;
        the tables page of the documentation gives the training time of each baseline.

    Attributes
    ----------
    classes_, n_features_in_, feature_names_in_, seen_mask_, task_mask_, old_mask_, \
n_tasks_, n_samples_seen_, seed_, module_
        As in :class:`~baselines.BaseContinualClassifier`.

    See Also
    --------
    LwFClassifier, CLEARClassifier, DERClassifier : the same protocol with a memory.

    Examples
    --------
    >>> import numpy as np
    >>> from baselines import FineTuneClassifier
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(120, 8)) + np.repeat(np.eye(8)[:4] * 4, 30, axis=0)
    >>> y = np.repeat([0, 1, 2, 3], 30)
    >>> clf = FineTuneClassifier(hidden_units=16, max_epochs=20, random_state=0)
    >>> clf = clf.partial_fit(X[:60], y[:60], classes=[0, 1, 2, 3])
    >>> np.unique(clf.predict(X)).tolist()  # classes 2 and 3 are not learned yet
    [0, 1]
    >>> clf = clf.partial_fit(X[60:], y[60:])
    >>> clf.n_tasks_
    2
    """
