"""The fitted state of the analytic classifier: one immutable snapshot per call.

An :class:`AnalyticState` holds everything a fitted ``AnalyticClassifier`` has
learned: the label set, which classes are learned, one :class:`~._rls.RLSState`
(R or K, and Q) per mixture component, the fitted projection and the frozen
partition, and the number of calls. A call never modifies a snapshot: it builds the
next one from the call's statistics (:func:`._call_statistics.absorb`) and the
estimator swaps it in by ONE attribute assignment. A reader (``predict`` in another
thread) takes the estimator's snapshot once and computes everything from it, so it
sees the state before or after a call, never a mix of the two. The snapshot's
arrays are flagged read-only to keep it so.

Anything derived from a state alone (the solved W, the logit weights of the
mixture) is cached inside that snapshot (``solved``): a slow reader can only fill
the cache of the snapshot it read, never put an old W into a newer state's cache.

Extending the snapshot (a design note for the features built on it):

* more per-call records (e.g. the statistics of each call, for an exact
  ``unlearn`` of whole calls) are one more tuple field, carried over and extended
  by ``absorb`` and re-indexed by :meth:`AnalyticState.widened` like the
  components;
* both forms of a component are already allowed by :class:`~._rls.RLSState`
  (``precision`` and ``inverse`` may both be set), so a predict-ready state that
  keeps R and K needs no change here; W stays a derived, cached quantity;
* a regularizer applied at solve time changes only how ``weights`` are solved from
  the stored sums, and keys the cache by it.
"""

from dataclasses import dataclass, field

import numpy as np

from . import _rls


def _read_only(array):
    array = np.asarray(array)
    array.setflags(write=False)
    return array


def _freeze_component(state):
    for array in (state.precision, state.inverse, state.cross):
        if array is not None:
            array.setflags(write=False)
    return state


@dataclass(frozen=True, eq=False)
class AnalyticState:
    """Everything a fitted analytic classifier has learned, after one call.

    Attributes
    ----------
    classes : ndarray of shape (n_classes,)
        Sorted label set.
    learned_mask : ndarray of bool of shape (n_classes,)
        Classes learned (rows of positive weight) so far.
    components : tuple of RLSState
        One state (R or K, and Q of width n_classes) per mixture component.
    projection : transformer or None
        The fitted projection of the student rows.
    centers : ndarray of shape (n_components, n_student_features)
        The frozen partition.
    n_calls : int
        Calls learned.
    solved : dict
        Cache of quantities derived from this state alone (filled on first use).
    """

    classes: np.ndarray
    learned_mask: np.ndarray
    components: tuple
    projection: object
    centers: np.ndarray
    n_calls: int
    solved: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "classes", _read_only(self.classes))
        object.__setattr__(self, "learned_mask", _read_only(self.learned_mask))
        object.__setattr__(self, "centers", _read_only(self.centers))
        object.__setattr__(
            self, "components", tuple(_freeze_component(s) for s in self.components)
        )

    @classmethod
    def initial(cls, classes, projection, centers, reg, solver):
        """The state before any row: ``R = reg I``, ``Q = 0`` in every component.

        Each component starts in the form its solver starts from ("auto" starts
        from R).
        """
        form = "woodbury" if solver == "woodbury" else "cholesky"
        n_features = centers.shape[1]
        components = tuple(
            _rls.initial_state(n_features, len(classes), reg, form) for _ in range(len(centers))
        )
        learned = np.zeros(len(classes), dtype=bool)
        return cls(classes, learned, components, projection, centers, n_calls=0)

    def widened(self, classes):
        """Components and learned mask moved to the wider sorted label set ``classes``."""
        positions = np.searchsorted(classes, self.classes)
        learned = np.zeros(len(classes), dtype=bool)
        learned[positions] = self.learned_mask
        components = tuple(
            _rls.reindex_classes(s, positions, len(classes)) for s in self.components
        )
        return components, learned

    def weights(self):
        """Per-component ``W = R^{-1} Q``, solved on first use and cached."""
        if "weights" not in self.solved:
            self.solved["weights"] = tuple(_rls.solve_weights(s) for s in self.components)
        return self.solved["weights"]

    def logit_weights(self):
        """Per-component columns whose products with a unit row are the cosine logits.

        ``W_k`` with each column scaled to unit norm (Eq. 17); a zero column (a
        class never learned) stays zero.
        """
        if "logit_weights" not in self.solved:
            self.solved["logit_weights"] = tuple(
                _unit_columns(weights) for weights in self.weights()
            )
        return self.solved["logit_weights"]

    def logits(self, student, gamma, kappa):
        """``kappa sum_k gamma_k(x) z @ logit_weights_k``, 0 for classes not learned."""
        logits = np.zeros((student.shape[0], len(self.classes)))
        for k, weights in enumerate(self.logit_weights()):
            logits += gamma[:, k : k + 1] * (student @ weights)
        logits *= kappa
        logits[:, ~self.learned_mask] = 0.0
        return logits


def _unit_columns(weights):
    norms = np.linalg.norm(weights, axis=0)
    norms[norms == 0.0] = 1.0
    return weights / norms


def merged(first, second, classes, reg, solver):
    """The state that learned the rows of both: R and Q added, the ``reg I`` once.

    ``classes`` is the united sorted label set. Both states must share the
    projection and the partition (the caller checks).
    """
    parts = [state.widened(classes) for state in (first, second)]
    form = "woodbury" if solver == "woodbury" else "cholesky"
    components = tuple(
        _rls.merge_states(mine, theirs, reg, form)
        for mine, theirs in zip(parts[0][0], parts[1][0])
    )
    return AnalyticState(
        classes,
        parts[0][1] | parts[1][1],
        components,
        first.projection,
        first.centers,
        first.n_calls + second.n_calls,
    )
