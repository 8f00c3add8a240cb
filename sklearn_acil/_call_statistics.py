"""A call's statistics: what one ``partial_fit`` computes from its rows (Eq. 7-16).

One call of the analytic classifier turns its rows into additive sums and takes them
into the state. This module owns that computation for both drivers:
``AnalyticClassifier.partial_fit`` (the call's rows in memory, one block) and
``sklearn_acil.distributed.dask_partial_fit`` (row chunks on a cluster, their records
tree-added). A variant switch lives here once; the drivers only move rows around.

Every pass over a block of rows returns a record whose ``+`` merges two blocks, so a
chunked call gives exactly the sums of the whole call (to rounding):

1. the call's teacher (Eq. 7-8): :func:`teacher_sums` of the L2-normalized teacher
   rows, then :meth:`CallTeacher.solved`;
2. for unscented targets (Eq. 10), :func:`logit_moments` of the teacher's scaled
   logits (weighted mean and squared deviations, merged with Chan et al.'s update),
   then :meth:`CallTeacher.with_spread`;
3. :func:`component_rows`: the targets (:func:`call_targets`: one-hot, or Eq. 9-11
   from the teacher), the responsibilities of the frozen partition, and each
   component's weighted rows ``sqrt(w gamma_k) Z`` and targets ``sqrt(w gamma_k) Y``.
   Their :meth:`ComponentRows.sums`, ``Z^T diag(w gamma_k) Z`` and
   ``Z^T diag(w gamma_k) Y`` (Eq. 15), add over chunks; so do the
   :class:`FeatureSums` of the student rows (their Gram matrix and class sums),
   which a state keeps for the open-set scores when R and Q do not already hold
   them.

:func:`absorb` then takes the call into the state: the label set widened, the call's
classes marked learned, the call's ``eta`` (Eq. 12-14), each component updated. In
memory it gets the rows, so that the Woodbury form updates K through B x B systems
(Eq. 16); from Dask it gets the sums. Both end in one new immutable
:class:`~._state.AnalyticState`, which the driver assigns in one statement.
:func:`remove` is its inverse (``unlearn``): the same statistics of rows passed
again, subtracted with the ``eta`` they were learned with.

What the passes need of the estimator is a :class:`CallModel`: its parameters and
the fitted maps (projection, partition) of the call, small enough to ship to every
chunk task. The state (d x d per component) never leaves the driver.
"""

from dataclasses import dataclass, replace

import numpy as np

from . import _rls, _unlearning
from ._array_api import namespace, to_namespace, to_numpy
from ._array_api import device as _device
from ._mixture import partition_temperature, responsibilities
from ._state import AnalyticState, appended_record, call_records
from ._targets import (
    cosine_logits,
    eta_gmm,
    eta_hinf,
    l2_rows,
    local_positions,
    mix_targets,
    onehot_targets,
    place_columns,
)
from ._teacher import TEACHER_REG, solve_teacher, teacher_statistics


def student_rows(projection, X):
    """The rows R and Q learn from: projected if asked, then L2-normalized (Eq. 15).

    The projection (a scikit-learn transformer fitted on numpy rows) runs on a
    host copy of rows of another namespace; its output goes back to their device.
    """
    if projection is not None:
        xp = namespace(X)
        if xp is np:
            X = np.asarray(projection.transform(X), dtype=np.float64)
        else:
            projected = np.asarray(projection.transform(to_numpy(X)), dtype=np.float64)
            X = to_namespace(projected, xp, _device(X))
    return l2_rows(X)


def component_responsibilities(student, centers, T_base, delta):
    """``gamma_k(x)`` of the frozen partition at ``T_current = T_base (N + delta)``."""
    temperature = partition_temperature(T_base, delta, centers.shape[0])
    return responsibilities(student, centers, temperature)


def call_eta(gmm_scaling, hinf_gamma, n_known, n_total):
    """The combined Gram factor of Eq. 14, ``eta_gmm * eta_hinf`` for those switched on."""
    eta = 1.0
    if gmm_scaling:
        eta *= eta_gmm(n_known, n_total)
    if hinf_gamma is not None:
        eta *= eta_hinf(hinf_gamma)
    return eta


@dataclass(frozen=True)
class CallModel:
    """The estimator's parameters and fitted maps, as one call's passes need them.

    ``classes`` is the label set after the call; ``projection`` and ``centers`` are
    the fitted projection and frozen partition the call's student rows go through;
    ``compute_dtype`` is the dtype of the component products (the state is float64);
    ``max_call_records`` how many calls' records the state keeps (None: all).
    """

    classes: np.ndarray
    projection: object
    centers: np.ndarray
    T_base: float
    delta: float
    uses_teacher: bool
    unscented_alpha: float | None
    temperature: float
    kappa: float
    gmm_scaling: bool
    hinf_gamma: float | None
    compute_dtype: str = "float64"
    max_call_records: int | None = None
    keeps_features: bool = False

    @classmethod
    def for_call(cls, est, classes, projection, centers):
        """The model of one call of ``est`` (an ``AnalyticClassifier``)."""
        return cls(
            classes=classes,
            projection=projection,
            centers=centers,
            T_base=est.T_base,
            delta=est.delta,
            uses_teacher=est.targets == "teacher" or est.unscented,
            unscented_alpha=est.unscented_alpha if est.unscented else None,
            temperature=est.temperature,
            kappa=est.kappa,
            gmm_scaling=est.gmm_scaling,
            hinf_gamma=est.hinf_gamma,
            compute_dtype=est.compute_dtype,
            max_call_records=est.max_call_records,
            keeps_features=keeps_feature_statistics(est),
        )

    def student_rows(self, X):
        return student_rows(self.projection, X)

    def responsibilities(self, student):
        return component_responsibilities(student, self.centers, self.T_base, self.delta)

    def label_indices(self, y):
        """Rows' positions in the call's label set."""
        return np.searchsorted(self.classes, y)

    def eta(self, n_known):
        return call_eta(self.gmm_scaling, self.hinf_gamma, n_known, len(self.classes))

    def teacher(self, positions):
        """The call's teacher over the classes at ``positions``, not yet solved."""
        return CallTeacher(positions, self.kappa, self.temperature)


# --- pass 1 and 2: the call's teacher and its logits' spread -----------------------

@dataclass(frozen=True)
class TeacherSums:
    """``X^T diag(w) X`` (D x D) and ``X^T diag(w) Y`` (D x C_call) of Eq. 7."""

    gram: np.ndarray
    cross: np.ndarray

    def __add__(self, other):
        return TeacherSums(self.gram + other.gram, self.cross + other.cross)


@dataclass(frozen=True)
class LogitMoments:
    """Weight, weighted mean and weighted squared deviations of the scaled logits."""

    weight: float
    mean: np.ndarray
    squares: np.ndarray

    def __add__(self, other):
        """Chan et al.'s pairwise update of weighted means and squared deviations."""
        if other.weight == 0:
            return self
        if self.weight == 0:
            return other
        weight = self.weight + other.weight
        delta = other.mean - self.mean
        return LogitMoments(
            weight,
            self.mean + delta * (other.weight / weight),
            self.squares + other.squares + delta**2 * (self.weight * other.weight / weight),
        )

    def std(self):
        """Population (ddof=0) standard deviation, with the weights."""
        return namespace(self.squares).sqrt(self.squares / self.weight)


@dataclass(frozen=True)
class CallTeacher:
    """The call's task-specialist teacher (Eq. 7-9) and, for UACIL, its spread.

    ``positions`` are the columns, in the call's label set, of the classes the
    teacher learns (those with rows of positive weight); ``coef`` and ``spread``
    are set once their passes are reduced.
    """

    positions: np.ndarray
    kappa: float
    temperature: float
    coef: np.ndarray | None = None
    spread: np.ndarray | None = None

    def local_indices(self, y_indices):
        return local_positions(self.positions, y_indices)

    def solved(self, sums):
        """The teacher with its weights solved from the call's sums (Eq. 7-8)."""
        return replace(self, coef=solve_teacher(sums.gram, sums.cross, TEACHER_REG))

    def scaled_logits(self, teacher_rows):
        """``S = logits / T`` on L2-normalized teacher rows (Eq. 9)."""
        return cosine_logits(teacher_rows, self.coef, self.kappa) / self.temperature

    def with_spread(self, moments, alpha):
        """The teacher with the whole call's ``alpha * std(S)`` of Eq. 10."""
        return replace(self, spread=alpha * moments.std())

    def targets(self, scaled_logits, n_classes):
        """Soft (or, with a spread, unscented) targets over the label set (Eq. 10-11)."""
        local = mix_targets(scaled_logits, self.spread)
        return place_columns(local, self.positions, n_classes)


def teacher_sums(teacher, teacher_rows, y_indices, sample_weight):
    """A block's share of the teacher's sums (Eq. 7), rows L2-normalized."""
    local = onehot_targets(teacher.local_indices(y_indices), len(teacher.positions), like=teacher_rows)
    return TeacherSums(*teacher_statistics(teacher_rows, local, sample_weight))


def logit_moments(scaled_logits, sample_weight):
    """A block's :class:`LogitMoments` of the teacher's scaled logits."""
    xp = namespace(sample_weight)
    weight = float(xp.sum(sample_weight))
    if weight == 0:
        zeros = xp.zeros(scaled_logits.shape[1], dtype=xp.float64, device=_device(scaled_logits))
        return LogitMoments(0.0, zeros, zeros)
    mean = sample_weight @ scaled_logits / weight
    return LogitMoments(weight, mean, sample_weight @ (scaled_logits - mean) ** 2)


# --- pass 3: the component sums --------------------------------------------------

def features_in_components(targets, unscented, gmm_scaling):
    """Whether R and Q already hold the feature statistics of the student rows.

    With one-hot targets ``sum_k Q_k`` is the class sums ``sum_{y=c} w z`` and,
    without ``eta_gmm`` (whose factor changes from call to call), ``sum_k (R_k -
    reg I)`` is the constant ``eta`` times the Gram matrix ``sum w z z^T``.
    """
    return targets == "onehot" and not unscented and not gmm_scaling


def keeps_feature_statistics(est):
    """Whether a call of ``est`` adds its :class:`FeatureSums` to the state's own copy."""
    return bool(est.keep_feature_statistics) and not features_in_components(
        est.targets, est.unscented, est.gmm_scaling
    )


@dataclass(frozen=True)
class FeatureSums:
    """``Z^T diag(w) Z`` (d x d) and the class sums ``Z^T diag(w) onehot(y)`` (d x C).

    The sufficient statistics of the student rows themselves (no responsibility,
    no ``eta``, no targets), for the feature-space open-set scores: kept by the
    variants whose R and Q do not already hold them (:func:`features_in_components`).
    Always float64, whatever ``compute_dtype``: the scores read them as exact sums.
    """

    gram: np.ndarray
    class_sums: np.ndarray

    def __add__(self, other):
        return FeatureSums(self.gram + other.gram, self.class_sums + other.class_sums)


def feature_sums(student, y_indices, sample_weight, n_classes):
    """A block's :class:`FeatureSums` of its student rows."""
    xp = namespace(student)
    weighted = student * sample_weight[:, None]
    gram = weighted.T @ student
    onehot = onehot_targets(y_indices, n_classes, as_sparse=xp is np, like=None if xp is np else student)
    # onehot^T (w Z) costs B d flops with the sparse one-hot (numpy), then transposed.
    class_sums = (onehot.T @ weighted).T
    # Exactly symmetric: (w Z)^T Z rounds its two triangles apart.
    return FeatureSums((gram + gram.T) / 2, class_sums)


# Up to this many flops (2 B d C) a block's one-hot targets are dense: scipy's
# sparse product has a fixed cost whatever its size, which the dense X^T Y reaches
# at about 2 B d C = 5e6 (measured: the docs' speed page).
DENSE_ONEHOT_FLOPS = 5e6


def call_targets(model, teacher, y_indices, scaled_logits=None, like=None):
    """Targets ``Y`` (B x C) of a block: one-hot, or the solved teacher's (Eq. 9-11).

    ``scaled_logits`` are the teacher's on the block (None for one-hot targets).
    One-hot targets are a sparse array, so that ``X^T Y`` costs B d flops, not
    2 B d C, except for a small block (:data:`DENSE_ONEHOT_FLOPS`, ``like`` giving
    d), where the dense product is faster; dense in the namespace of ``like``
    (the block's rows) if it is not numpy.
    """
    n_classes = len(model.classes)
    if teacher is None:
        n_features = 1 if like is None else like.shape[1]
        small = 2.0 * y_indices.shape[0] * n_features * n_classes <= DENSE_ONEHOT_FLOPS
        return onehot_targets(y_indices, n_classes, as_sparse=not small, like=like)
    return teacher.targets(scaled_logits, n_classes)


@dataclass(frozen=True)
class ComponentSums:
    """Per component ``Z^T diag(w gamma_k) Z`` and ``Z^T diag(w gamma_k) Y`` (Eq. 15).

    ``class_mass[k, c]`` is ``sum w gamma_k`` over the rows labelled c (each
    expert's mass of each class, for the mixture's logits). Also the call's row
    count and the weighted sum and total weight of its student rows (the single
    center of a first call's one-component partition), and, when the state keeps
    them, the call's :class:`FeatureSums`.
    """

    grams: tuple
    crosses: tuple
    class_mass: np.ndarray
    n_rows: int
    row_sum: np.ndarray
    weight: float
    features: FeatureSums | None = None

    def __add__(self, other):
        return ComponentSums(
            tuple(a + b for a, b in zip(self.grams, other.grams)),
            tuple(a + b for a, b in zip(self.crosses, other.crosses)),
            self.class_mass + other.class_mass,
            self.n_rows + other.n_rows,
            self.row_sum + other.row_sum,
            self.weight + other.weight,
            None if self.features is None else self.features + other.features,
        )

    def update(self, k, state, eta, solver, horizon=1):
        """Component ``k``'s state plus these sums, in the form ``solver`` picks."""
        form = _rls.choose_form(state, self.n_rows, solver, horizon=horizon)
        return _rls.add_statistics(state, self.grams[k], self.crosses[k], eta, form)

    def downdate(self, k, state, eta, reg, solver):
        """Component ``k``'s state minus these sums, in the form ``solver`` picks."""
        form = _rls.choose_form(state, self.n_rows, solver)
        precision = _unlearning.downdate_precision(_rls.precision_of(state), self.grams[k], eta, reg)
        removed = _rls.RLSState(precision=precision, inverse=None, cross=state.cross - self.crosses[k])
        if form == "woodbury":
            return _rls.RLSState(precision=None, inverse=_rls.inverse_of(removed), cross=removed.cross)
        return removed


@dataclass(frozen=True)
class ComponentRows:
    """Per component the weighted rows ``sqrt(w gamma_k) Z`` and targets ``sqrt(w gamma_k) Y``.

    ``compute_dtype`` is the dtype the call's products of these rows run in
    (:func:`~._rls.gram`), ``cross_dtype`` that of their products with the
    targets (float64 for one-hot targets, whose sums are exact); their results,
    and the state, are float64. Removing rows (:meth:`downdate`) computes in float64.
    """

    rows: tuple
    targets: tuple
    class_mass: np.ndarray
    row_sum: np.ndarray
    weight: float
    compute_dtype: str = "float64"
    cross_dtype: str = "float64"
    features: FeatureSums | None = None

    def sums(self):
        """The additive :class:`ComponentSums` of these rows (float64, products in ``compute_dtype``)."""
        return ComponentSums(
            tuple(_rls.gram(rows, self.compute_dtype) for rows in self.rows),
            tuple(
                _rls.cross_product(rows, targets, self.cross_dtype)
                for rows, targets in zip(self.rows, self.targets)
            ),
            self.class_mass,
            self.rows[0].shape[0],
            self.row_sum,
            self.weight,
            self.features,
        )

    def update(self, k, state, eta, solver, horizon=1):
        """Component ``k``'s state updated with these rows (Eq. 15 or Eq. 16)."""
        return _rls.update_state(
            state, self.rows[k], self.targets[k], eta, solver, horizon, self.compute_dtype, self.cross_dtype
        )

    def downdate(self, k, state, eta, reg, solver):
        """Component ``k``'s state without these rows: Eq. 15 or Eq. 16 backwards."""
        rows = self.rows[k]
        cross = state.cross - rows.T @ self.targets[k]
        if _rls.choose_form(state, rows.shape[0], solver) == "woodbury":
            inverse = _unlearning.downdate_inverse(_rls.inverse_of(state), rows, eta, reg)
            return _rls.RLSState(precision=None, inverse=inverse, cross=cross)
        precision = _unlearning.downdate_precision(_rls.precision_of(state), rows.T @ rows, eta, reg)
        return _rls.RLSState(precision=precision, inverse=None, cross=cross)


def component_rows(model, student, targets, y_indices, sample_weight):
    """The block's weighted rows per component, with the frozen partition's ``gamma_k``."""
    gamma = model.responsibilities(student)
    n_classes = len(model.classes)
    xp = namespace(student)
    rows, weighted_targets = [], []
    class_mass = np.empty((gamma.shape[1], n_classes)) if xp is np else []
    for k in range(gamma.shape[1]):
        row_weight = sample_weight * gamma[:, k]
        rows_k, targets_k = _rls.weighted_rows(student, targets, row_weight)
        rows.append(rows_k)
        weighted_targets.append(targets_k)
        if xp is np:
            class_mass[k] = np.bincount(y_indices, weights=row_weight, minlength=n_classes)
        else:
            class_mass.append(row_weight)
    if xp is not np:
        # No bincount in the standard: each expert's row weights times the one-hot.
        class_mass = xp.stack(class_mass) @ onehot_targets(y_indices, n_classes, like=student)
    return ComponentRows(
        tuple(rows),
        tuple(weighted_targets),
        class_mass,
        sample_weight @ student,
        float(xp.sum(sample_weight)),
        model.compute_dtype,
        model.compute_dtype if model.uses_teacher else "float64",
        feature_sums(student, y_indices, sample_weight, n_classes) if model.keeps_features else None,
    )


def in_memory_call(model, X, student, y_indices, sample_weight):
    """All passes of a call whose rows are in memory, as one block.

    ``X`` are the call's validated float64 rows (the teacher's input), ``student``
    their student rows. Returns the call's :class:`ComponentRows`.
    """
    teacher, scaled = None, None
    if model.uses_teacher:
        # Without a projection the student rows are the teacher's normalized rows.
        teacher_rows = student if model.projection is None else l2_rows(X)
        teacher = model.teacher(learned_positions(y_indices, sample_weight))
        teacher = teacher.solved(teacher_sums(teacher, teacher_rows, y_indices, sample_weight))
        scaled = teacher.scaled_logits(teacher_rows)
        if model.unscented_alpha is not None:
            moments = logit_moments(scaled, sample_weight)
            teacher = teacher.with_spread(moments, model.unscented_alpha)
    targets = call_targets(model, teacher, y_indices, scaled, like=student)
    return component_rows(model, student, targets, y_indices, sample_weight)


def learned_positions(y_indices, sample_weight):
    """The call's classes that it learns: those with rows of positive weight.

    ``y_indices`` is a host array; ``sample_weight`` may be on a device.
    """
    # Counting, not sorting: the positions are small non-negative integers.
    return np.flatnonzero(np.bincount(y_indices[to_numpy(sample_weight) > 0]))


def absorb(previous, model, call, positions, solver):
    """The state after a call: ``previous`` with the call's rows or sums taken in.

    ``positions`` are the call's learned classes in ``model.classes``; ``eta`` is
    computed with them counted (Eq. 12). Returns a new :class:`AnalyticState`.
    """
    components, class_mass, learned = previous.widened(model.classes)
    learned[positions] = True
    eta = model.eta(int(learned.sum()))
    # "auto" amortizes a change of form over as many calls as the stream has run.
    components = tuple(
        call.update(k, state, eta, solver, horizon=previous.n_calls)
        for k, state in enumerate(components)
    )
    return AnalyticState(
        model.classes,
        learned,
        components,
        class_mass + call.class_mass,
        previous.projection,
        previous.centers,
        previous.n_calls + 1,
        reg=previous.reg,
        call_records=capped_records(
            appended_record(previous.call_records, eta, _fingerprint(model, call)),
            model.max_call_records,
        ),
        **_plus_features(previous.widened_features(model.classes), call.features),
    )


def capped_records(records, max_calls):
    """``records`` (blocks, oldest first) without the oldest calls beyond ``max_calls``.

    None keeps them all. Whole blocks are dropped and the first one kept is
    sliced (a copy of its own: the state owns its arrays), so the cost is that
    of one block, whatever the stream's length.
    """
    if max_calls is None:
        return records
    excess = sum(len(block) for block in records) - max_calls
    while excess > 0:
        first = records[0]
        if len(first) <= excess:
            records, excess = records[1:], excess - len(first)
        else:
            kept = np.array(first[excess:])
            kept.setflags(write=False)
            records, excess = (kept,) + records[1:], 0
    return records


def _plus_features(features, call_features):
    """The state's feature statistics (``(gram, class_sums)`` or None) plus a call's."""
    # A state that keeps none ignores a call's (and a call of an estimator that keeps
    # none brings none).
    if features is None or call_features is None:
        return {}
    gram, class_sums = features
    return {"feature_gram": gram + call_features.gram, "feature_class_sums": class_sums + call_features.class_sums}


def _fingerprint(model, call):
    # Only the call's classes weigh in the label sums: code just those. Fingerprints
    # are host bookkeeping (a few floats a call), whatever the state's device.
    class_weights = to_numpy(namespace(call.class_mass).sum(call.class_mass, axis=0))
    present = np.flatnonzero(class_weights)
    return _unlearning.call_fingerprint(
        to_numpy(call.row_sum), class_weights[present], _unlearning.label_codes(model.classes[present])
    )


def must_unlearn_whole_calls(model):
    """Whether only whole calls can be removed exactly.

    With teacher targets a call's targets depend on all its rows (its teacher, the
    unscented spread); with ``eta_gmm`` its Gram factor is its own. Either way the
    rows must be passed again as the call had them, to be recognized.
    """
    return model.uses_teacher or model.gmm_scaling


def check_labels_learned(previous, labels):
    """Raise :class:`~._unlearning.DowndateError` for labels the state never learned."""
    known = np.isin(labels, previous.classes)
    if known.all():
        known[known] = previous.learned_mask[np.searchsorted(previous.classes, labels[known])]
    if not known.all():
        raise _unlearning.DowndateError(
            f"Cannot unlearn labels {np.asarray(labels)[~known].tolist()}: they were never "
            "learned (or are already unlearned). The state is unchanged."
        )


def remove(previous, model, call, solver):
    """The state without a call's rows: the inverse of :func:`absorb` (``unlearn``).

    ``call`` holds the statistics of the rows to remove, computed as when they were
    learned (same teacher, targets and responsibilities: ``model.classes`` is the
    state's label set). They are subtracted with the ``eta`` they were learned
    with: the recorded one of the matching call when only whole calls can be
    removed (:func:`must_unlearn_whole_calls`), else the variant's constant
    ``eta``. Classes left with no learned weight are no longer learned and their Q
    columns and class mass are set to exactly zero. Raises ValueError if the rows match no
    recorded call when they must, or if nothing would be left learned, and
    :class:`~._unlearning.DowndateError` if a class or a component's Gram part
    would go negative; the caller's state is then unchanged.
    """
    match = _unlearning.matching_call(previous.call_fingerprints, _fingerprint(model, call))
    if must_unlearn_whole_calls(model):
        if match is None:
            raise ValueError(
                "With teacher targets or gmm_scaling, unlearn removes whole calls: pass "
                "the rows, labels and sample weights of one earlier partial_fit call, "
                f"as learned (in any order). These rows match none of the "
                f"{len(previous.call_etas)} calls in the state."
            )
        eta = previous.call_etas[match]
    else:
        eta = model.eta(0)  # the same for every call without eta_gmm
    counts = _unlearning.downdate_class_counts(previous.class_counts, call.class_mass.sum(axis=0))
    learned = counts > 0
    if not learned.any():
        raise ValueError(
            "These rows are all the estimator learned: unlearning them would leave no "
            "learned class. Start a new estimator instead. The state is unchanged."
        )
    components = []
    for k, state in enumerate(previous.components):
        state = call.downdate(k, state, eta, previous.reg, solver)
        cross = state.cross.copy()
        cross[:, ~learned] = 0.0
        components.append(state.replaced(cross=cross))
    kept = np.ones(len(previous.call_etas), dtype=bool)
    if match is not None:
        kept[match] = False
    # Each expert's mass of an emptied class is rounding: make it exactly 0.
    class_mass = previous.class_mass - call.class_mass
    class_mass[:, ~learned] = 0.0
    features = {}
    if previous.feature_gram is not None and call.features is not None:
        class_sums = previous.feature_class_sums - call.features.class_sums
        class_sums[:, ~learned] = 0.0
        features = {"feature_gram": previous.feature_gram - call.features.gram, "feature_class_sums": class_sums}
    return AnalyticState(
        previous.classes,
        learned,
        tuple(components),
        class_mass,
        previous.projection,
        previous.centers,
        previous.n_calls,
        reg=previous.reg,
        call_records=call_records(previous.call_etas[kept], previous.call_fingerprints[kept]),
        **features,
    )
