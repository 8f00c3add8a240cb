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

* both forms of a component are already allowed by :class:`~._rls.RLSState`
  (``precision`` and ``inverse`` may both be set), so a predict-ready state that
  keeps R and K needs no change here; W stays a derived, cached quantity.

For unlearning (:func:`._call_statistics.remove`) a snapshot also keeps, per call
still in it, its ``eta`` and a fingerprint of a few sums (O(calls) floats, no
rows); ``class_mass`` gives the learned weight of each class. ``reg`` is the
regularizer the components contain; the estimator's ``reg`` acts at solve time:
``weights(reg)`` and the other derived quantities shift the components to it (and
key the cache by it), and the next call rebases the snapshot with
:meth:`AnalyticState.with_reg`.
"""

from dataclasses import dataclass, field, fields, replace

import numpy as np

from . import _rls, _scores, _unlearning
from ._array_api import add_to_diagonal, device, mask_like, namespace, place_columns


def _read_only(array):
    # A fresh C-ordered copy (these arrays are small): the state owns it, and a
    # copy of the state (pickle, deepcopy) is the same state byte for byte,
    # strides included. An array that is already a read-only C-ordered array of
    # its own (one a previous snapshot froze, passed on unchanged) is kept, and so
    # are arrays of other namespaces (no read-only flag).
    if not isinstance(array, np.ndarray) and hasattr(array, "__dlpack__"):
        return array
    if (
        isinstance(array, np.ndarray)
        and not array.flags.writeable
        and array.flags.c_contiguous
        and array.base is None
    ):
        return array
    array = np.array(array, order="C")
    array.setflags(write=False)
    return array


# Calls per block of the call records. A call appends to the last block only, so
# its cost does not grow with the stream (a stream of 10^5 small calls would
# otherwise copy all its records on every call).
CALL_RECORD_BLOCK = 1024


def call_records(etas, fingerprints):
    """The blocks of call records: rows ``[eta, fingerprint...]``, read-only.

    ``etas`` (n,) and ``fingerprints`` (n, FINGERPRINT_SIZE) in call order.
    """
    table = np.column_stack([np.asarray(etas, dtype=np.float64), np.asarray(fingerprints, dtype=np.float64)])
    table = table.reshape(-1, 1 + _unlearning.FINGERPRINT_SIZE)
    return tuple(
        _read_only(table[start : start + CALL_RECORD_BLOCK])
        for start in range(0, len(table), CALL_RECORD_BLOCK)
    )


def appended_record(records, eta, fingerprint):
    """``records`` with one call's ``[eta, fingerprint...]`` appended: O(block), not O(calls)."""
    row = np.empty((1, 1 + len(fingerprint)))
    row[0, 0], row[0, 1:] = eta, fingerprint
    kept = records
    if records and len(records[-1]) < CALL_RECORD_BLOCK:
        kept, row = records[:-1], np.concatenate([records[-1], row])
    # A fresh array of its own, frozen here so that the snapshot keeps it uncopied.
    row.setflags(write=False)
    return kept + (row,)


def _freeze_component(state):
    for array in state.arrays():
        if isinstance(array, np.ndarray):
            array.setflags(write=False)
    return state


@dataclass(frozen=True, eq=False)
class AnalyticState:
    """Everything a fitted analytic classifier has learned, after one call.

    The label bookkeeping (``classes``, ``learned_mask``, the call records) is
    numpy on the host; the math (``components``, ``class_mass``, ``centers``) is in
    the namespace and on the device of the rows learned (numpy, torch...).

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
        Calls learned (``unlearn`` does not change it).
    reg : float
        The ``reg * I`` that every component's R contains.
    call_records : tuple of ndarray
        Per call still in the state, in blocks (:func:`call_records`): the Gram
        factor ``eta`` it was learned with and its
        :func:`~._unlearning.call_fingerprint` (read them as :attr:`call_etas` and
        :attr:`call_fingerprints`).
    solved : dict
        Cache of quantities derived from this state alone (filled on first use).
    feature_gram, feature_class_sums : ndarray of shape (d, d) and (d, n_classes) or None
        The Gram matrix ``sum w z z^T`` and the class sums ``sum_{y=c} w z`` of the
        student rows learned, for the feature-space open-set scores, when the
        estimator keeps them (``keep_feature_statistics``); None otherwise (and in
        a snapshot saved before they existed: the class attribute's default).
    """

    classes: np.ndarray
    learned_mask: np.ndarray
    components: tuple
    class_mass: np.ndarray
    projection: object
    centers: np.ndarray
    n_calls: int
    reg: float
    call_records: tuple
    solved: dict = field(default_factory=dict, repr=False)
    feature_gram: np.ndarray = None
    feature_class_sums: np.ndarray = None

    def __post_init__(self):
        for name in ("classes", "learned_mask", "class_mass", "centers"):
            object.__setattr__(self, name, _read_only(getattr(self, name)))
        for name in ("feature_gram", "feature_class_sums"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _read_only(getattr(self, name)))
        object.__setattr__(self, "call_records", tuple(_read_only(r) for r in self.call_records))
        object.__setattr__(
            self, "components", tuple(_freeze_component(s) for s in self.components)
        )

    @classmethod
    def initial(cls, classes, projection, centers, reg, solver, keep_features=False):
        """The state before any row: ``R = reg I``, ``Q = 0`` in every component.

        Each component starts in the form its solver starts from; "auto" starts
        with both R and K (free here), so that its first call pays no conversion.
        With ``keep_features`` the feature statistics start at zero.
        """
        form = "both" if solver == "auto" else solver
        n_features = centers.shape[1]
        xp, where = namespace(centers), device(centers)
        components = tuple(
            _rls.initial_state(n_features, len(classes), reg, form, xp, where)
            for _ in range(centers.shape[0])
        )
        learned = np.zeros(len(classes), dtype=bool)
        class_mass = xp.zeros((centers.shape[0], len(classes)), dtype=xp.float64, device=where)
        features = {}
        if keep_features:
            features = {
                "feature_gram": xp.zeros((n_features, n_features), dtype=xp.float64, device=where),
                "feature_class_sums": xp.zeros((n_features, len(classes)), dtype=xp.float64, device=where),
            }
        return cls(
            classes, learned, components, class_mass, projection, centers, n_calls=0,
            reg=float(reg), call_records=(), **features,
        )

    @property
    def call_etas(self):
        """The Gram factor ``eta`` of each call still in the state, in call order."""
        return self._record_table()[:, 0]

    @property
    def call_fingerprints(self):
        """Each such call's :func:`~._unlearning.call_fingerprint`, in call order."""
        return self._record_table()[:, 1:]

    def _record_table(self):
        if not self.call_records:
            return np.zeros((0, 1 + _unlearning.FINGERPRINT_SIZE))
        return np.vstack(self.call_records)

    @property
    def class_counts(self):
        """Learned weight of each class: its rows' weights (responsibilities sum to 1)."""
        return namespace(self.class_mass).sum(self.class_mass, axis=0)

    def widened(self, classes):
        """Components, class mass and learned mask moved to the wider sorted label set.

        Returns new arrays (``components``, ``class_mass``, ``learned``) over
        ``classes``, which must contain every label of this state. If a prediction
        solved this state's W, each component carries its W along (re-indexed):
        the next call then keeps W up to date, so that a stream that predicts after
        every call never waits for a d^3 solve (see :func:`._rls.update_state`).
        """
        positions = np.searchsorted(classes, self.classes)
        learned = np.zeros(len(classes), dtype=bool)
        learned[positions] = self.learned_mask
        class_mass = place_columns(self.class_mass, positions, len(classes), namespace(self.class_mass))
        components = self.components
        solved = self.solved.get(_cache_key("weights", self.reg))
        if solved is not None:
            components = tuple(s.replaced(weights=w) for s, w in zip(components, solved))
        components = tuple(_rls.reindex_classes(s, positions, len(classes)) for s in components)
        return components, class_mass, learned

    def widened_features(self, classes):
        """``(feature_gram, feature_class_sums)`` over the wider sorted ``classes``, or None."""
        if self.feature_gram is None:
            return None
        positions = np.searchsorted(classes, self.classes)
        xp = namespace(self.feature_class_sums)
        return self.feature_gram, place_columns(self.feature_class_sums, positions, len(classes), xp)

    def feature_statistics(self, gram_factor=None):
        """The student rows' ``(G, S, n)`` over the learned classes (cached).

        ``G = sum w z z^T`` (d x d), the class sums ``S`` (d x C_learned) and the
        class weights ``n`` (C_learned,). Kept ones if the state has them; else, with
        ``gram_factor`` the constant ``eta`` of every call (one-hot targets without
        ``eta_gmm``), read from the components: ``S = sum_k Q_k`` and ``G = sum_k
        (R_k - reg I) / eta`` (R from K by one inversion when only K is stored).
        Returns None when neither is possible.
        """
        key = _cache_key("feature_statistics", gram_factor)
        if key not in self.solved:
            learned = self.learned_mask
            xp = namespace(self.class_mass)
            counts = self.class_counts
            if self.feature_gram is not None:
                gram, class_sums = self.feature_gram, self.feature_class_sums
            elif gram_factor is not None:
                gram = sum(_rls.precision_of(s) for s in self.components)
                gram = add_to_diagonal(gram - 0.0, -self.reg * len(self.components), xp) / gram_factor
                class_sums = sum(s.cross for s in self.components)
            else:
                return None
            self.solved[key] = (
                (gram + gram.T) / 2,
                _scores.learned_columns(class_sums, learned),
                counts[learned] if xp is np else _scores.learned_columns(counts[None, :], learned)[0, :],
            )
        return self.solved[key]

    def feature_model(self, reg, gram_factor=None):
        """The :class:`~._scores.FeatureModel` of :meth:`feature_statistics` at ``reg`` (cached), or None."""
        key = _cache_key(f"feature_model/{gram_factor!r}", reg)
        if key not in self.solved:
            statistics = self.feature_statistics(gram_factor)
            if statistics is None:
                return None
            model = _scores.FeatureModel.from_statistics(*statistics, reg)
            # Cached as a tuple of arrays: skops saves the cache and knows no FeatureModel.
            self.solved[key] = tuple(getattr(model, f.name) for f in fields(model))
        return _scores.FeatureModel(*self.solved[key])

    def with_reg(self, reg):
        """This state with ``reg * I`` in place of ``self.reg * I`` in every R.

        The state that streaming the same rows with ``reg`` would have given; one
        d x d solve per component in the Woodbury form, a diagonal shift otherwise.
        """
        if reg == self.reg:
            return self
        components = tuple(
            _rls.RLSState(
                precision=_rls.shift_precision(s.precision, self.reg, reg) if s.has_precision else None,
                inverse=_rls.shift_inverse(s.inverse, self.reg, reg) if s.has_inverse else None,
                cross=s.cross,
            )
            for s in self.components
        )
        return replace(self, components=components, reg=float(reg), solved={})

    def _solvers(self, reg):
        """Per component a Cholesky factor or K of ``R`` at ``reg`` (cached): :func:`._rls.weights_solver`."""
        key = _cache_key("solvers", reg)
        if key not in self.solved:
            self.solved[key] = tuple(_rls.weights_solver(s, self.reg, reg) for s in self.components)
        return self.solved[key]

    def weights(self, reg=None):
        """Per-component ``W = (G + reg I)^{-1} Q``, solved on first use and cached.

        ``reg`` defaults to the one the components contain.
        """
        reg = self.reg if reg is None else float(reg)
        key = _cache_key("weights", reg)
        if key not in self.solved:
            if reg == self.reg and all(s.weights is not None for s in self.components):
                # The call kept W up to date (a predict-ready stream): nothing to solve.
                self.solved[key] = tuple(s.weights for s in self.components)
            else:
                self.solved[key] = tuple(
                    _rls.solve_weights(s, self.reg, reg, solver)
                    for solver, s in zip(self._solvers(reg), self.components)
                )
        return self.solved[key]

    def reg_path(self, regs):
        """Per candidate in ``regs``, the :meth:`logit_weights` at that reg.

        One eigendecomposition of each component's Gram part for all candidates,
        then a d x d by d x C product per candidate and component.
        """
        spectra = []
        for s in self.components:
            eigenvalues, vectors = _rls.gram_spectrum(self.reg, s.precision, s.inverse)
            spectra.append((eigenvalues, vectors, vectors.T @ s.cross))
        for reg in regs:
            weights = [
                vectors @ _rls.weights_at_reg(eigenvalues, rotated, reg)
                for eigenvalues, vectors, rotated in spectra
            ]
            yield _logit_weights(weights, self.class_mass)

    def predictive_variance(self, student, gamma, reg=None):
        """``sum_k gamma_k(x) z^T R_k^{-1} z`` at ``reg``: n d^2 per component."""
        reg = self.reg if reg is None else float(reg)
        variance = 0.0
        for k, (factor, inverse) in enumerate(self._solvers(reg)):
            variance += gamma[:, k] * _rls.predictive_variance(student, factor, inverse)
        return variance

    def logit_weights(self, reg=None):
        """The per-component ``W_k`` and the scale ``1 / n_c`` of the logits' columns.

        One norm per class shared by the experts, the average of the experts'
        column norms weighted by their mass of the class:
        ``n_c = sum_k pi_kc ||W_k[:, c]||``, ``pi_kc = m_kc / sum_j m_jc``. See
        :meth:`logits` for why. A class never learned has zero columns (and scale 1).
        The scale multiplies the logits rather than the columns: a new state's
        first prediction of a few rows then costs the column norms, not a scaled
        copy of every W_k as well.
        """
        reg = self.reg if reg is None else float(reg)
        # Not "logit_weights": a snapshot saved before held scaled columns under that key.
        key = _cache_key("logit_scales", reg)
        if key not in self.solved:
            self.solved[key] = _logit_weights(self.weights(reg), self.class_mass)
        return self.solved[key]

    def logits(self, student, gamma, kappa, reg=None, logit_weights=None):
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

        The weights are those at ``reg``, or the given :meth:`logit_weights`
        (:meth:`reg_path`).
        """
        weights, scale = self.logit_weights(reg) if logit_weights is None else logit_weights
        if len(weights) == 1:
            logits = student @ weights[0]
        else:
            logits = sum(gamma[:, k : k + 1] * (student @ w) for k, w in enumerate(weights))
        return namespace(student).where(mask_like(self.learned_mask, student), logits * (scale * kappa), 0.0)


def _logit_weights(weights, class_mass):
    """``(weights, 1 / n_c)`` with the mass-weighted shared norms of :meth:`AnalyticState.logit_weights`."""
    xp = namespace(class_mass)
    if len(weights) == 1:
        # One expert: its own column norms (Eq. 17); a class never learned has a zero column.
        shared_norms = _column_norms(weights[0], xp)
    else:
        column_norms = xp.stack([_column_norms(w, xp) for w in weights])
        total_mass = xp.sum(class_mass, axis=0)
        share = class_mass / xp.where(total_mass > 0, total_mass, 1.0)
        shared_norms = xp.sum(share * column_norms, axis=0)
    return tuple(weights), 1.0 / xp.where(shared_norms == 0.0, 1.0, shared_norms)


def _column_norms(matrix, xp):
    # numpy's vector_norm squares into a temporary first; einsum sums the squares in one pass.
    if xp is np:
        return np.sqrt(np.einsum("ij,ij->j", matrix, matrix))
    return xp.linalg.vector_norm(matrix, axis=0)


def _cache_key(name, reg):
    # String keys: skops serializes dict keys as JSON.
    return f"{name}@reg={reg!r}"


def merged(first, second, classes, reg, solver):
    """The state that learned the rows of both: R and Q added, the ``reg I`` once.

    ``classes`` is the united sorted label set. Both states must share the
    projection and the partition (the caller checks).
    """
    first, second = first.with_reg(reg), second.with_reg(reg)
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
        reg=float(reg),
        call_records=call_records(
            np.concatenate([first.call_etas, second.call_etas]),
            np.vstack([first.call_fingerprints, second.call_fingerprints]),
        ),
        **_merged_features(first, second, classes),
    )


def _merged_features(first, second, classes):
    """The feature statistics of both, if both keep them (the same parameters do)."""
    mine, theirs = first.widened_features(classes), second.widened_features(classes)
    if mine is None or theirs is None:
        return {}
    return {"feature_gram": mine[0] + theirs[0], "feature_class_sums": mine[1] + theirs[1]}
