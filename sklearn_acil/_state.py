"""The fitted state of the analytic classifier: one immutable snapshot per call.

An :class:`AnalyticState` holds everything a fitted ``AnalyticClassifier`` has
learned: the label set, which classes are learned, one :class:`~._rls.RLSState`
(R or K, and Q) per mixture component, each component's mass of each class (the
weights of the mixture's shared column norms), the fitted projection and the frozen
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
  components; a downdate subtracts from ``class_mass`` what the call added, as
  from R and Q;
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
    # A fresh C-ordered copy (these arrays are small): the state owns it, and a
    # copy of the state (pickle, deepcopy) is the same state byte for byte,
    # strides included.
    array = np.array(array, order="C")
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
    class_mass : ndarray of shape (n_components, n_classes)
        ``sum w gamma_k`` over the rows of each class learned so far: how much of
        each class each expert saw (it weights the shared column norms of the
        mixture's logits).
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
    class_mass: np.ndarray
    projection: object
    centers: np.ndarray
    n_calls: int
    solved: dict = field(default_factory=dict, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "classes", _read_only(self.classes))
        object.__setattr__(self, "learned_mask", _read_only(self.learned_mask))
        object.__setattr__(self, "class_mass", _read_only(self.class_mass))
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
        class_mass = np.zeros((len(centers), len(classes)))
        return cls(classes, learned, components, class_mass, projection, centers, n_calls=0)

    def widened(self, classes):
        """Components, class mass and learned mask moved to the wider sorted label set.

        Returns new arrays (``components``, ``class_mass``, ``learned``) over
        ``classes``, which must contain every label of this state.
        """
        positions = np.searchsorted(classes, self.classes)
        learned = np.zeros(len(classes), dtype=bool)
        learned[positions] = self.learned_mask
        class_mass = np.zeros((len(self.centers), len(classes)))
        class_mass[:, positions] = self.class_mass
        components = tuple(
            _rls.reindex_classes(s, positions, len(classes)) for s in self.components
        )
        return components, class_mass, learned

    def weights(self):
        """Per-component ``W = R^{-1} Q``, solved on first use and cached."""
        if "weights" not in self.solved:
            self.solved["weights"] = tuple(_rls.solve_weights(s) for s in self.components)
        return self.solved["weights"]

    def logit_weights(self):
        """Per-component columns whose products with a unit row are the logits.

        ``W_k[:, c] / n_c`` with one norm per class shared by the experts, the
        average of the experts' column norms weighted by their mass of the class:
        ``n_c = sum_k pi_kc ||W_k[:, c]||``, ``pi_kc = m_kc / sum_j m_jc``. See
        :meth:`logits` for why. A class never learned keeps zero columns.
        """
        if "logit_weights" not in self.solved:
            weights = self.weights()
            column_norms = np.stack([np.linalg.norm(w, axis=0) for w in weights])
            total_mass = self.class_mass.sum(axis=0)
            share = self.class_mass / np.where(total_mass > 0, total_mass, 1.0)
            shared_norms = (share * column_norms).sum(axis=0)
            shared_norms[shared_norms == 0.0] = 1.0
            self.solved["logit_weights"] = tuple(w / shared_norms for w in weights)
        return self.solved["logit_weights"]

    def logits(self, student, gamma, kappa):
        """The mixture's logits, ``kappa sum_k gamma_k(x) z . W_k[:, c] / n_c``.

        With one component ``n_c = ||W[:, c]||`` and this is Eq. 17 exactly. With
        several, the experts share one norm per class (:meth:`logit_weights`)
        rather than each normalizing its own columns, so that the sharp limit is
        right: as the responsibilities become one-hot, a row is scored by its own
        expert, a class that expert learned gets that expert's cosine logit (its
        norm is the class's norm, the other experts having no mass of it), and a
        class it has not seen gets ``z . W_k[:, c] / n_c``, about 0, since its
        column holds only the expert's tiny share of that class. Normalizing each
        expert's columns instead rescales such a barely-seen column to unit norm,
        and it then competes as an equal with the expert's real classes. In the
        flat limit (equal responsibilities, all experts alike) it is Eq. 17 of the
        common W again. Classes not learned get 0.
        """
        logits = np.zeros((student.shape[0], len(self.classes)))
        for k, weights in enumerate(self.logit_weights()):
            logits += gamma[:, k : k + 1] * (student @ weights)
        logits *= kappa
        logits[:, ~self.learned_mask] = 0.0
        return logits


def merged(first, second, classes, reg, solver):
    """The state that learned the rows of both: R and Q added, the ``reg I`` once.

    ``classes`` is the united sorted label set. Both states must share the
    projection and the partition (the caller checks).
    """
    (mine, my_mass, my_learned), (theirs, their_mass, their_learned) = (
        state.widened(classes) for state in (first, second)
    )
    form = "woodbury" if solver == "woodbury" else "cholesky"
    components = tuple(_rls.merge_states(a, b, reg, form) for a, b in zip(mine, theirs))
    return AnalyticState(
        classes,
        my_learned | their_learned,
        components,
        my_mass + their_mass,
        first.projection,
        first.centers,
        first.n_calls + second.n_calls,
    )
