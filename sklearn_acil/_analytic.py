"""The analytic continual classifier, AnalyticClassifier: ACIL and the SLAM variants in one estimator."""

from dataclasses import replace
from numbers import Integral, Real

import numpy as np
from scipy.special import log_softmax, softmax
from sklearn.base import BaseEstimator, ClassifierMixin, _fit_context, clone
from sklearn.metrics import accuracy_score
from sklearn.utils._array_api import check_same_namespace
from sklearn.utils._param_validation import HasMethods, Interval, StrOptions
from sklearn.utils.validation import (
    _check_sample_weight,
    _is_fitted,
    check_is_fitted,
)

from . import _state
from ._array_api import (
    device,
    input_namespace,
    labels_at,
    mask_like,
    namespace,
    state_dtype,
    to_namespace,
    to_numpy,
)
from ._call_statistics import (
    CallModel,
    absorb,
    capped_records,
    check_labels_learned,
    component_responsibilities,
    features_in_components,
    in_memory_call,
    keeps_feature_statistics,
    learned_positions,
    remove,
    student_rows,
)
from ._mixture import fit_partition, given_partition
from ._scores import FEATURE_KINDS, LOGIT_KINDS, learned_columns, logit_score
from ._state import AnalyticState
from ._targets import eta_hinf
from ._utils import check_call_targets, grow_label_set, rollback_on_error
from ._validation import checked_params, fast_validate_data, fitted_attribute

# The smallest reg: float64's machine epsilon. The rows are L2-normalized, so a
# single row's Gram term has diagonal entries up to 1, and a smaller reg * I is
# lost to rounding next to it (1 + reg == 1): R would be the Gram matrix alone.
MIN_REG = float(np.finfo(np.float64).eps)


class AnalyticClassifier(ClassifierMixin, BaseEstimator):
    """Analytic (closed-form, backprop-free) class-incremental classifier.

    Recursive ridge regression on L2-normalized rows with cosine logits: the state
    of each component is the precision ``R = reg*I + sum_t eta_t X_t^T diag(w) X_t``
    and the cross-correlation ``Q = sum_t X_t^T diag(w) Y_t``; ``W = R^{-1} Q``. Any
    split of a data set into ``partial_fit`` calls gives the same state as learning
    all rows at once (with each call's ``eta`` and targets): learning is immune to
    forgetting by construction. All state is float64 whatever the input dtype.

    The paper's variants are parameters of this one estimator (see
    :func:`make_variant` and the presets :class:`ACILClassifier`,
    :class:`UACILClassifier`, :class:`GMMACILClassifier`, :class:`HACILClassifier`,
    :class:`SLAMClassifier`).

    Parameters
    ----------
    reg : float, default=0.1
        Ridge regularization lambda (the ``reg * I`` of R). It acts when W is
        solved, not when rows are learned (``KNeighborsClassifier.n_neighbors`` is
        the precedent): ``set_params(reg=r)`` on a fitted estimator gives the
        estimator that streamed the same rows with ``reg=r``, in every solver form,
        and the stream goes on from there. :meth:`select_reg` chooses it on
        held-out rows. At least float64's machine epsilon (about 2.2e-16): a
        smaller ``reg * I`` is lost to rounding next to the Gram term of one
        L2-normalized row. Like every parameter, it is validated where it acts
        (the next ``partial_fit``, prediction, ``unlearn``, ``merge``), so a value
        set after fitting that is out of range raises ``InvalidParameterError``
        there and the estimator is unchanged.
    targets : {"onehot", "teacher"}, default="onehot"
        Regression targets. ``"onehot"`` is plain ACIL. ``"teacher"`` fits a
        :class:`TaskSpecialistTeacher` (Eq. 7-9, ``reg=0.1``, cosine logits scaled
        by ``kappa``) on each call's own rows and classes and regresses
        ``softmax(logits / temperature)``, placed in the columns of those classes.
    unscented : bool, default=False
        UACIL (Eq. 10-11): the targets mix the softmax of the teacher's scaled
        logits ``S`` with those of ``S ± unscented_alpha * std(S)`` (population
        std over the call's rows) with weights 0.6, 0.2, 0.2. Implies teacher
        targets, whatever ``targets`` says.
    unscented_alpha : float, default=0.6
        ``alpha_ukf`` of Eq. 10.
    temperature : float, default=2.0
        Distillation temperature T of the teacher's logits.
    hinf_gamma : float or None, default=None
        HACIL (Eq. 13): ``eta_hinf = 1 - hinf_gamma**-2`` scales the Gram term of
        R (Q is not scaled, as Eq. 15 writes it). None switches it off.
    n_components : int, default=1
        Number of analytic experts (GMM-ACIL's topological components). The
        partition is fitted by K-Means on the first call's (student) rows, or
        given as ``partition``, and then frozen; each component keeps its own R
        and Q, updated with row weights ``gamma_k(x)``. The logits are
        ``kappa sum_k gamma_k(x) z . W_k[:, c] / n_c``, with one norm per class
        shared by the experts: the experts' column norms averaged with weights
        their mass of the class (``sum w gamma_k`` over the class's rows). As the
        responsibilities become one-hot, a row is then classified by its own
        expert among the classes that expert learned; normalizing each expert's
        columns separately (the literal reading of the paper) would rescale a
        class an expert barely saw to unit norm, and it would compete with the
        expert's real classes. With 1 component ``n_c = ||W[:, c]||``: Eq. 17,
        the paper's Methodology form. A first call with fewer distinct rows than
        components uses one component per distinct row, and warns. For rows of
        another array namespace than numpy (torch...), K-Means is fitted by
        scikit-learn on a host (numpy) copy of the first call's rows and its
        centers are moved to the rows' device; the responsibilities are computed
        there.
    gmm_scaling : bool, default=False
        Multiply the Gram term by ``eta_gmm = 1 + 0.25 / (1 + 0.5 C_known / C)``
        (Eq. 12), ``C_known`` counting learned classes after the call's classes
        are added and ``C`` the declared label set.
    T_base : float, default=0.01
        Base responsibility temperature. The paper gives only the law
        ``T_current = T_base * (N + delta)`` (N = number of components), not the
        values. Responsibilities are ``softmax_k(-||z - c_k||^2 / T_current)`` on
        L2-normalized rows (squared distances lie in [0, 4]): a small
        ``T_current`` localizes a row in its nearest components, a large one
        spreads it over all of them (equal responsibilities in the limit). The
        default was chosen on the benchmark's data; the method page of the user
        guide gives the values tried and what they gave.
    delta : float, default=1.0
        Offset ``delta`` of the temperature law.
    partition : array-like of shape (n_components, n_student_features), fitted \
            clusterer or None, default=None
        A frozen partition to use instead of K-Means on the first call: the
        centers, or a fitted clusterer with ``cluster_centers_`` (e.g. ``KMeans``
        fitted on a sample, wrapped in ``sklearn.frozen.FrozenEstimator`` so that
        ``clone`` keeps it fitted). Centers live in the space of the student rows
        (projected if there is a projection, then L2-normalized), and there must be
        ``n_components`` of them. For row-at-a-time streaming, where the first call
        is too small to fit a partition; it also lets ``dask_partial_fit`` make
        the first call of a mixture.
    kappa : float, default=16.0
        Logit scale of the cosine logits (Eq. 17).
    projection : transformer or None, default=None
        An unfitted transformer (e.g. ``GaussianRandomProjection(384)``), cloned and
        fitted on the first call. The student (R, Q, W) learns on projected rows
        while the teacher sees the unprojected rows, as in the paper.
    solver : {"auto", "cholesky", "woodbury"}, default="auto"
        ``"woodbury"`` keeps ``K = R^{-1}`` and updates it with Eq. 16;
        ``"cholesky"`` accumulates R and solves W with a Cholesky factor;
        ``"auto"`` picks, for each call, the form with fewer flops for the call's
        row count B against d: without predictions between calls the Gram product
        of the Cholesky form is always cheapest; when the stream predicts after
        every call, W is part of each call's cost (a d^3/3 factorization and a
        d^2 C solve in the Cholesky form, an O(dBC) update in the Woodbury form),
        so small calls (B up to about 85 at d = 384, C = 100) go to the Woodbury form. A
        change of form (a d x d inversion) is amortized over as many calls as the
        stream has run. All give the same W to rounding.
    random_state : int, RandomState instance or None, default=None
        Seeds the K-Means partition (only used when ``n_components > 1``).
    compute_dtype : {"float64", "float32"}, default="float64"
        Precision of a call's big products. ``"float64"`` (the default) computes
        everything in float64, exactly as without this parameter. ``"float32"`` runs the
        products of each component's update on float32 copies of their operands: in the
        Cholesky form the Gram product ``Z^T Z`` (and ``Z^T Y`` for the teacher's soft
        targets; the sums of one-hot targets stay float64), also in the sums
        ``dask_partial_fit`` reduces; in the Woodbury form ``Z K``, ``Z K Z^T``,
        ``L^{-1} Z K``, ``G^T G`` and the products of the W update. Their results are
        cast to float64 and added into the float64 R or K, Q and W, so the state stays
        float64 (and R or K exactly symmetric) and the rounding does not build up as in
        a float32 recursion. The capacitance of the Woodbury form is factored and W is
        solved (Cholesky form) in float64; ``unlearn``, ``merge``, ``select_reg``, the
        call's teacher (Eq. 7) and predictions compute in float64. It trades a few
        digits of W (float32's rounding of each call's products, not accumulated) for
        faster products on large calls; the speed page of the documentation has the
        measured error and speed-up (``python -m tools.float32_error`` and ``python -m
        benchmarks speed`` measure them). Works on array API inputs too (the products
        in float32 on the arrays' device). ``solver="auto"`` chooses the form by
        float64 flop counts either way.
    max_call_records : int or None, default=None
        How many calls' records to keep for :meth:`unlearn` (each call's ``eta``
        and fingerprint, 48 bytes a call): None keeps every call's, an integer
        ``n`` those of the last ``n`` calls (0 keeps none), so that a long stream
        of small calls holds O(d^2 + dC) memory per component and no more. Whole
        calls whose record was dropped cannot be unlearned any more where whole
        calls are the unit (teacher or unscented targets, ``gmm_scaling``):
        their rows raise ValueError as rows of no recorded call. One-hot targets
        without ``gmm_scaling`` unlearn any learned rows without the records.
    keep_feature_statistics : bool, default=False
        Keep the Gram matrix ``sum w z z^T`` and the class sums ``sum_{y=c} w z``
        of the student rows (d^2 + dC floats more, 1.5 MB at d = 384, C = 100, and
        a second Gram product per call), for the feature-space kinds of
        :meth:`score_samples` (``"mahalanobis"``, ``"relative-mahalanobis"``,
        ``"cosine"``). Needed only with teacher or unscented targets or with
        ``gmm_scaling``: with one-hot targets and no ``eta_gmm``, R and Q already
        hold these sums (``sum_k Q_k`` and ``sum_k (R_k - reg I) / eta``) and the
        parameter changes nothing. Kept exact under ``partial_fit``, ``merge``,
        ``unlearn``, ``dask_partial_fit`` and persistence; it takes effect from the
        first call of a stream (``fit``).

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
        Sorted label set: declared by ``classes`` and grown by new labels.
    learned_mask_ : ndarray of bool of shape (n_classes,)
        Which classes have been learned (had rows of positive weight). The others
        get logit 0, probability 0, and are never predicted.
    projection_ : transformer or None
        The fitted ``projection``.
    partition_centers_ : ndarray of shape (n_partitions, n_student_features)
        Centers of the frozen partition (one row when ``n_components=1``).
    n_calls_ : int
        Number of calls learned (``partial_fit`` calls since the last ``fit``;
        :meth:`unlearn` does not change it).
    class_count_ : ndarray of shape (n_classes,)
        Learned weight of each class (its rows, weighted), less what was unlearned.
        A class is learned while its count is positive.
    coef_ : ndarray of shape (n_classes, n_features_learned)
        The ridge weights ``W^T = (R^{-1} Q)^T`` at the current ``reg`` (so it
        follows ``set_params(reg=...)``), one row per class of ``classes_`` (zero
        for a class not learned). ``n_features_learned`` is the width of the rows
        R and Q learn: the output width of ``projection_``, or ``n_features_in_``
        without a projection. The logits are cosine logits of these rows (Eq.
        17): ``kappa * z @ (coef_ / ||coef_||_row).T`` for the L2-normalized
        (projected) row ``z``, 0 for classes not learned. There is no
        ``intercept_``: the model has no bias term. A fresh read-only array at
        each read, in the namespace and on the device of the state (array API).
        Only with ``n_components=1``: a mixture's logits combine its experts by
        responsibility, not one linear map, and reading ``coef_`` then raises
        AttributeError (as ``SVC.coef_`` with a non-linear kernel).
    component_coef_ : ndarray of shape (n_components, n_classes, n_features_learned)
        Each expert's ``W_k^T`` at the current ``reg``, read-only as ``coef_``
        (``coef_`` is ``component_coef_[0]`` with one component).
    n_features_in_ : int
        Number of features seen in the first call.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Names of features seen in the first call, when they are all strings.

    See Also
    --------
    make_variant : The paper's eight variants by name.
    TaskSpecialistTeacher : The teacher behind ``targets="teacher"``.
    HashedSubclassClassifier : One class split into hashed sub-classes.

    Notes
    -----
    The combined factor of Eq. 14, ``eta = eta_gmm * eta_hinf``, multiplies each
    call's Gram term. Memory is O(d^2 + dC) per component, whatever the number of
    rows streamed, plus the call records of :meth:`unlearn`: 48 bytes per call,
    so O(calls) unless ``max_call_records`` caps them.

    Every call builds a new immutable state (label set, learned classes, R or K
    and Q per component, fitted projection and partition) and swaps it in with one
    assignment; W is solved when a prediction first needs it and cached inside
    that state. A ``predict`` running in another thread during ``partial_fit``
    therefore sees the state before or after the call, never a mix. (``fit`` on
    rows of a different width is not covered: ``n_features_in_`` is set when the
    call starts.)

    Once a prediction has asked for W, the next call keeps it up to date
    (predict-ready streaming: the Woodbury form updates W with the call's B x B
    factor, the Cholesky form solves it at the end of the call), so a prediction
    after each call never waits for a solve; a stream without predictions never
    pays for W. A W kept up to date by the Woodbury form equals the W solved from
    the state to rounding, not bit for bit.

    **Array API.** With ``sklearn.set_config(array_api_dispatch=True)`` (or inside
    ``sklearn.config_context(array_api_dispatch=True)``), rows of an array API namespace
    (torch tensors on any device, ``array_api_strict``) are learned in that namespace
    and on that device: R or K, Q, W, the call's teacher, the partition's centers, the
    responsibilities and the class masses live there, and ``decision_function``,
    ``predict_proba``, ``predict_log_proba``, ``novelty_score`` and ``predict`` return
    arrays there (``predict`` returns numpy labels when they are not numbers: the array
    API has no strings). The numbers are the numpy path's to rounding, for every variant
    and solver (see the array API page of the user guide). float32 rows are cast to float64 on their
    device (the state is float64); a device without float64 (Apple MPS) is refused with
    a ValueError. On the host stay the label set, the learned mask and the call records,
    the first call's K-Means (see ``n_components``) and the ``projection`` (a
    scikit-learn transformer, fitted and applied on a host copy, its output moved back
    to the device). One-hot targets are a scipy sparse array on numpy and dense
    elsewhere. ``select_reg`` and ``merge`` (estimators of one namespace and device)
    work; ``unlearn``, ``dask_partial_fit`` and ``dask_unlearn`` need a numpy state and
    raise ValueError otherwise. ``pickle`` keeps the state in its namespace and on its
    device (torch saves a tensor with its device); ``skops`` files hold numpy states
    only (skops cannot write a torch tensor). The one-thread BLAS limits apply to numpy
    only. Rows of another namespace than the state's (numpy rows for a torch state)
    raise ValueError.

    References
    ----------
    H. Zhuang et al., "ACIL: Analytic Class-Incremental Learning with Absolute
    Memorization and Privacy Protection", NeurIPS 2022. "SLAM: Structured and
    Localized Analytic Manifold Adaptation for Forgetting-Immune and Domain-Robust
    Lifelong VPR", Methodology section.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_acil import AnalyticClassifier
    >>> rng = np.random.default_rng(0)
    >>> centers = rng.normal(size=(4, 8))
    >>> y = np.repeat(np.arange(4), 25)
    >>> X = centers[y] + 0.1 * rng.normal(size=(100, 8))
    >>> clf = AnalyticClassifier()
    >>> clf = clf.partial_fit(X[y < 2], y[y < 2], classes=[0, 1, 2, 3])
    >>> clf.predict(X[y >= 2][:3])  # classes 2 and 3 are not learned yet
    array([...])
    >>> clf = clf.partial_fit(X[y >= 2], y[y >= 2])
    >>> clf.score(X, y)
    1.0
    >>> clf.coef_.shape  # W^T: one row per class over the 8 features
    (4, 8)
    """

    # A call never changes an object the estimator holds: it builds a new
    # snapshot and rebinds one attribute (and validate_data rebinds
    # n_features_in_). IncrementalPipeline then saves the attribute dict for its
    # all-or-nothing restore, without a deep copy of the state.
    _rebinds_state = True

    _parameter_constraints = {
        "reg": [Interval(Real, MIN_REG, None, closed="left")],
        "targets": [StrOptions({"onehot", "teacher"})],
        "unscented": ["boolean"],
        "unscented_alpha": [Interval(Real, 0, None, closed="left")],
        "temperature": [Interval(Real, 0, None, closed="neither")],
        "hinf_gamma": [Interval(Real, 1, None, closed="neither"), None],
        "n_components": [Interval(Integral, 1, None, closed="left")],
        "gmm_scaling": ["boolean"],
        "T_base": [Interval(Real, 0, None, closed="neither")],
        "delta": [Interval(Real, 0, None, closed="left")],
        "kappa": [Interval(Real, 0, None, closed="neither")],
        "partition": ["array-like", HasMethods(["fit"]), None],
        "projection": [HasMethods(["fit", "transform"]), None],
        "solver": [StrOptions({"auto", "cholesky", "woodbury"})],
        "random_state": ["random_state"],
        "compute_dtype": [StrOptions({"float64", "float32"})],
        "max_call_records": [Interval(Integral, 0, None, closed="left"), None],
        "keep_feature_statistics": ["boolean"],
    }

    # The parameters each method reads once fitted, validated there (scikit-learn
    # validates them in fit and a first partial_fit only): a later call reads
    # every parameter but the first call's projection, partition and seed.
    _CALL_PARAMS = (
        "reg", "targets", "unscented", "unscented_alpha", "temperature", "hinf_gamma",
        "gmm_scaling", "T_base", "delta", "kappa", "solver", "compute_dtype", "max_call_records",
    )
    _PREDICT_PARAMS = ("reg", "kappa", "T_base", "delta")

    def __init__(
        self,
        reg=0.1,
        targets="onehot",
        unscented=False,
        unscented_alpha=0.6,
        temperature=2.0,
        hinf_gamma=None,
        n_components=1,
        gmm_scaling=False,
        T_base=0.01,
        delta=1.0,
        partition=None,
        kappa=16.0,
        projection=None,
        solver="auto",
        random_state=None,
        compute_dtype="float64",
        max_call_records=None,
        keep_feature_statistics=False,
    ):
        self.reg = reg
        self.targets = targets
        self.unscented = unscented
        self.unscented_alpha = unscented_alpha
        self.temperature = temperature
        self.hinf_gamma = hinf_gamma
        self.n_components = n_components
        self.gmm_scaling = gmm_scaling
        self.T_base = T_base
        self.delta = delta
        self.partition = partition
        self.kappa = kappa
        self.projection = projection
        self.solver = solver
        self.random_state = random_state
        self.compute_dtype = compute_dtype
        self.max_call_records = max_call_records
        self.keep_feature_statistics = keep_feature_statistics

    @_fit_context(prefer_skip_nested_validation=False)
    def fit(self, X, y, sample_weight=None):
        """Drop all learned state and learn all rows as one call.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Training rows.
        y : array-like of shape (n_samples,)
            Labels.
        sample_weight : array-like of shape (n_samples,), default=None
            Non-negative row weights (a weight of 2 counts a row twice).

        Returns
        -------
        self : AnalyticClassifier
            The fitted classifier.
        """
        return self._partial_fit(X, y, None, sample_weight, reset=True)

    @_fit_context(prefer_skip_nested_validation=False)
    def partial_fit(self, X, y, classes=None, sample_weight=None):
        """Learn one call (one task, one batch, or a single row).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            The call's rows.
        y : array-like of shape (n_samples,)
            The call's labels. A label never seen or declared extends the label
            set (class-incremental learning).
        classes : array-like of shape (n_classes,), default=None
            Labels to declare. On the first call it fixes the output width and the
            ``C`` of Eq. 12; on a later call it may add labels but must keep every
            known one.
        sample_weight : array-like of shape (n_samples,), default=None
            Non-negative row weights.

        Returns
        -------
        self : AnalyticClassifier
            The updated classifier.
        """
        return self._partial_fit(X, y, classes, sample_weight, reset=not _is_fitted(self))

    def _partial_fit(self, X, y, classes, sample_weight, reset):
        # The new state is built aside and assigned in one statement at the end, so
        # that a concurrent predict sees the state before or after, and a failed
        # call leaves it untouched (validate_data may set n_features_in_ on a
        # first call: rollback_on_error restores that).
        with rollback_on_error(self):
            if not reset:
                checked_params(self, self._CALL_PARAMS, "partial_fit")
            X, y, sample_weight = self._validated_call(X, y, sample_weight, reset)
            previous = None if reset else self._state_to_continue()
            classes_ = grow_label_set(None if reset else previous.classes, classes, y)
            if reset:
                # A projection is a scikit-learn transformer: fitted on a host copy.
                projection = None if self.projection is None else clone(self.projection).fit(to_numpy(X))
                student = student_rows(projection, X)
                centers = self._first_partition(student, sample_weight)
                previous = AnalyticState.initial(
                    classes_, projection, centers, self.reg, self.solver, keeps_feature_statistics(self)
                )
            else:
                student = student_rows(previous.projection, X)
            model = CallModel.for_call(self, classes_, previous.projection, previous.centers)
            y_indices = model.label_indices(y)
            call = in_memory_call(model, X, student, y_indices, sample_weight)
            positions = learned_positions(y_indices, sample_weight)
            self._snapshot = absorb(previous, model, call, positions, self.solver)
        return self

    def _validated_call(self, X, y, sample_weight, reset):
        """A call's validated rows (float64), host labels and row weights.

        Rows of an array API namespace (with dispatch on) stay in it and on their
        device; labels are label-set bookkeeping and go to the host.
        """
        xp = input_namespace(X)
        X, y = fast_validate_data(self, X, to_numpy(y), reset=reset, dtype=[xp.float64, xp.float32])
        if not reset:
            _check_state_namespace(self, self._snapshot, X, "partial_fit")
        check_call_targets(y)
        # float64 first: a device without it is refused here, with its reason.
        X = _as_state_dtype(X, xp)
        if sample_weight is None:
            # What _check_sample_weight returns for None, without its 20 us of checks.
            return X, y, xp.ones(X.shape[0], dtype=xp.float64, device=device(X))
        sample_weight = _check_sample_weight(
            sample_weight, X, dtype=xp.float64, ensure_non_negative=True
        )
        return X, y, sample_weight

    def _first_partition(self, student, sample_weight):
        """The frozen partition: the user's, or K-Means on the first call's student rows.

        K-Means runs on a host copy of rows of another namespace; the centers are
        then moved to the rows' namespace and device.
        """
        if self.partition is not None:
            centers = given_partition(self.partition, self.n_components, student.shape[1])
        else:
            centers = fit_partition(
                to_numpy(student), self.n_components, to_numpy(sample_weight), self.random_state
            )
        return to_namespace(centers, namespace(student), device(student))

    def __sklearn_is_fitted__(self):
        return "_snapshot" in self.__dict__

    # The fitted attributes are views of the one snapshot (see _state.AnalyticState).

    @property
    def classes_(self):
        return self._fitted_snapshot().classes

    @property
    def learned_mask_(self):
        return self._fitted_snapshot().learned_mask

    @property
    def projection_(self):
        return self._fitted_snapshot().projection

    @property
    def partition_centers_(self):
        return self._fitted_snapshot().centers

    @property
    def n_calls_(self):
        return self._fitted_snapshot().n_calls

    @property
    def class_count_(self):
        return self._fitted_snapshot().class_counts

    @property
    def coef_(self):
        snapshot, params = self._snapshot_and_params(("reg",), "coef_")
        if len(snapshot.components) > 1:
            # AttributeError, as SVC's coef_ with a non-linear kernel: hasattr is False.
            raise AttributeError(
                f"coef_ is only available with n_components=1: this {type(self).__name__} "
                f"mixes {len(snapshot.components)} experts by responsibility, which is not "
                "one linear map. component_coef_ holds the experts' weights."
            )
        return _ridge_coefs(snapshot.weights(params["reg"]))[0, ...]

    @property
    def component_coef_(self):
        snapshot, params = self._snapshot_and_params(("reg",), "component_coef_")
        return _ridge_coefs(snapshot.weights(params["reg"]))

    def _fitted_snapshot(self):
        return fitted_attribute(self, "_snapshot", ": it has no learned state")

    def _state_to_continue(self):
        """The state a learning call goes on from: the snapshot at the current ``reg``.

        ``reg`` acts at solve time, so a ``set_params(reg=...)`` between calls moves
        the prior of the state the next call updates. Used by the in-memory calls and
        by :mod:`sklearn_acil.distributed`.
        """
        return self._snapshot.with_reg(self.reg)

    def _install_state(self, state):
        """Make ``state`` the estimator's, in one assignment (a concurrent predict reads
        the state before or after it, never a mix)."""
        self._snapshot = state

    def _logits(self, X, method):
        """The snapshot read for this prediction, and the rows' logits from it."""
        snapshot, params = self._snapshot_and_params(self._PREDICT_PARAMS, method)
        student, gamma = self._student_and_responsibilities(snapshot, X, method, params)
        return snapshot, snapshot.logits(student, gamma, params["kappa"], params["reg"])

    def _snapshot_and_params(self, names, method):
        """The snapshot and the (validated) parameters ``names``, from one read of the attributes.

        A copy of the attribute dict is one atomic read, the attributes as they
        were at one moment: a ``partial_fit`` (one rebinding of the snapshot)
        followed by ``set_params(reg=...)`` in another thread is seen not at all,
        in part (new state, old reg) or wholly, never as the old state with the
        new reg, a state the estimator never had.
        """
        check_is_fitted(self)
        attributes = vars(self).copy()
        return attributes["_snapshot"], checked_params(self, names, method, attributes)

    def _student_and_responsibilities(self, snapshot, X, method, params=None):
        """Student rows and responsibilities; ``T_base`` and ``delta`` from ``params`` (default: self)."""
        params = vars(self) if params is None else params
        xp = input_namespace(X)
        X = fast_validate_data(self, X, reset=False, dtype=[xp.float64, xp.float32])
        _check_state_namespace(self, snapshot, X, method)
        student = student_rows(snapshot.projection, _as_state_dtype(X, xp))
        return student, component_responsibilities(
            student, snapshot.centers, params["T_base"], params["delta"]
        )

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.array_api_support = True
        return tags

    def decision_function(self, X):
        """Cosine logits over the label set (Eq. 17), 0 for classes not learned.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to score.

        Returns
        -------
        scores : ndarray of shape (n_samples, n_classes) or (n_samples,)
            Logits. In the two-class case, ``logit_1 - logit_0`` as sklearn
            expects; if only one of the two classes is learned, +inf or -inf
            toward it.
        """
        snapshot, logits = self._logits(X, "decision_function")
        if len(snapshot.classes) == 2:
            masked = _learned_or(logits, snapshot.learned_mask, -np.inf)
            with np.errstate(invalid="ignore"):
                return masked[:, 1] - masked[:, 0]
        return logits

    def predict(self, X):
        """Label of the largest logit among learned classes.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to classify.

        Returns
        -------
        y_pred : ndarray of shape (n_samples,)
            Predicted labels (never a class that is not learned). For rows of an
            array API namespace, an array of that namespace on their device when
            the labels are numbers; other labels (strings) as a numpy array.
        """
        snapshot, logits = self._logits(X, "predict")
        return labels_at(snapshot.classes, _learned_argmax(logits, snapshot.learned_mask))

    def predict_proba(self, X):
        """Softmax of the logits over learned classes; 0 for the others.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to score.

        Returns
        -------
        proba : ndarray of shape (n_samples, n_classes)
            Class probabilities in the order of ``classes_``.
        """
        snapshot, logits = self._logits(X, "predict_proba")
        return _softmax_over_learned(softmax, logits, snapshot.learned_mask, 0.0)

    def predict_log_proba(self, X):
        """Logarithm of :meth:`predict_proba` (-inf for classes not learned).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to score.

        Returns
        -------
        log_proba : ndarray of shape (n_samples, n_classes)
            Log-probabilities in the order of ``classes_``.
        """
        snapshot, logits = self._logits(X, "predict_log_proba")
        return _softmax_over_learned(log_softmax, logits, snapshot.learned_mask, -np.inf)

    def unlearn(self, X, y, sample_weight=None):
        """Remove learned rows: the estimator that never learned them, where exact.

        The rows' contribution is computed as when they were learned (the same
        projection, frozen partition, responsibilities and targets) and
        subtracted from R and Q (in the Woodbury form, K is downdated with Eq. 16
        run backwards), with the ``eta`` they were learned with. No rows are kept
        for this: a few sums per call (its ``eta`` and a fingerprint) and the
        learned weight per class.

        What is exact (W to rounding, against never having learned the rows):

        - one-hot targets without ``gmm_scaling``: **any** learned rows, with any
          part of their weights (``sample_weight``), in any grouping or order;
        - teacher, unscented and H-infinity variants without ``gmm_scaling``:
          **whole earlier calls**, passed again with the same labels and weights
          (in any order): the call's teacher, spread and targets are recomputed
          from them and come out the same. Rows that do not match one recorded
          call raise ValueError;
        - ``gmm_scaling`` (GMM-ACIL, U+G, G+H, SLAM): whole calls too, removed
          with their recorded ``eta_gmm``. The partition fitted at the first call
          stays, even if that call is unlearned; later calls keep the
          ``eta_gmm`` they were learned with, which counted the removed call's
          classes. So the result equals never having learned the call when it
          brought no class first learned there, or was the last call; otherwise it
          is the state with exactly that call's contribution removed, not a
          re-run of the stream without it.

        Whole calls are recognized by their records, which ``max_call_records``
        may cap: a call whose record was dropped can no longer be unlearned in
        the last two cases (its rows raise ValueError); the first case needs no
        record.

        Also kept: the projection fitted at the first call, the label set
        (``classes_``), ``n_calls_``. A class whose learned weight
        (``class_count_``) reaches zero is no longer learned: it gets logit 0,
        probability 0 and is never predicted. Rows that were never learned cannot
        be detected in general; labels never learned, a class count that would go
        negative, or a Gram part ``R - reg I`` that would stop being positive
        semi-definite raise ValueError, and the estimator is then unchanged.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows learned before.
        y : array-like of shape (n_samples,)
            Their labels.
        sample_weight : array-like of shape (n_samples,), default=None
            The weights to remove (for whole calls: those they were learned with).

        Returns
        -------
        self : AnalyticClassifier
            The updated classifier.

        Raises
        ------
        ValueError
            For the refusals above, the input errors ``partial_fit`` reports, and
            when nothing would be left learned.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_acil import ACILClassifier
        >>> rng = np.random.default_rng(0)
        >>> y = np.repeat(np.arange(3), 20)
        >>> X = rng.normal(size=(3, 6))[y] + 0.1 * rng.normal(size=(60, 6))
        >>> clf = ACILClassifier().fit(X, y).unlearn(X[y == 2], y[y == 2])
        >>> clf.learned_mask_, clf.class_count_
        (array([ True,  True, False]), array([20., 20.,  0.]))
        >>> never = ACILClassifier().fit(X[y < 2], y[y < 2])
        >>> bool(np.allclose(clf.predict_proba(X)[:, :2], never.predict_proba(X)))
        True
        """
        check_is_fitted(self)
        _check_numpy_state(self, "unlearn")
        with rollback_on_error(self):
            checked_params(self, self._CALL_PARAMS, "unlearn")
            X, y, sample_weight = self._validated_call(X, y, sample_weight, reset=False)
            previous = self._state_to_continue()
            check_labels_learned(previous, np.unique(y))
            model = CallModel.for_call(self, previous.classes, previous.projection, previous.centers)
            student = student_rows(previous.projection, X)
            call = in_memory_call(model, X, student, model.label_indices(y), sample_weight)
            self._snapshot = remove(previous, model, call, self.solver)
        return self

    def novelty_score(self, X):
        """Predictive variance ``z^T R^{-1} z`` of each row: higher is more novel.

        The Kalman reading of the state (the paper's Eq. 16): ``R^{-1}`` is the
        posterior covariance of the weights, and ``z^T R^{-1} z`` the variance of
        the prediction on the L2-normalized (projected) row ``z``, without the
        noise term. It lies in ``[0, 1 / reg]``: small in directions the learned
        rows span, ``1 / reg`` in directions none of them does. With a mixture,
        the components' variances are combined by responsibility,
        ``sum_k gamma_k(x) z^T R_k^{-1} z``. It uses the factor (or K) that
        predictions use, so after a prediction no d x d factorization is made;
        the cost is n d^2 per component.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to score.

        Returns
        -------
        scores : ndarray of shape (n_samples,)
            Predictive variances.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_acil import ACILClassifier
        >>> rng = np.random.default_rng(0)
        >>> X = np.hstack([rng.normal(size=(50, 4)), np.zeros((50, 1))])
        >>> clf = ACILClassifier(reg=0.1).fit(X, np.arange(50) % 2)
        >>> far = np.array([[0.0, 0.0, 0.0, 0.0, 1.0]])  # no learned row points there
        >>> clf.novelty_score(far).round(6), bool(clf.novelty_score(X[:1])[0] < 1)
        (array([10.]), True)
        """
        snapshot, params = self._snapshot_and_params(("reg", "T_base", "delta"), "novelty_score")
        student, gamma = self._student_and_responsibilities(snapshot, X, "novelty_score", params)
        return snapshot.predictive_variance(student, gamma, params["reg"])

    def score_samples(self, X, kind="max-softmax"):
        """Open-set score of each row: higher is more typical of what was learned.

        scikit-learn's outlier convention (``IsolationForest.score_samples``): a
        query of a learned class should score high, one of a class never learned
        (an unvisited place) low. :class:`~sklearn_acil.OpenSetClassifier` turns
        a score into a reject option.

        From the logits over the learned classes (Eq. 17):

        - ``"max-softmax"``: the largest probability of :meth:`predict_proba`
          (Hendrycks and Gimpel 2017);
        - ``"max-logit"``: the largest logit, a cosine times ``kappa``;
        - ``"energy"``: ``logsumexp`` of the logits (the negated free energy, Liu
          et al. 2020).

        From the weights' posterior: ``"variance"``, minus :meth:`novelty_score`
        (the predictive variance ``z^T R^{-1} z``, which grows with novelty), in
        ``[-1 / reg, 0]``.

        From the feature space of the student rows ``z`` (projected if there is a
        projection, then L2-normalized, as R and Q learn them), read from their
        exact streamed sums: the Gram matrix ``G = sum w z z^T``, the class sums
        ``s_c`` and class weights ``n_c`` of the learned classes, ``N = sum n_c``:

        - ``"mahalanobis"``: minus the squared Mahalanobis distance to the
          nearest class mean ``mu_c = s_c / n_c`` under the tied covariance
          ``(G - sum_c s_c s_c^T / n_c + reg I) / N`` (Lee et al. 2018; on
          normalized rows, the "Mahalanobis++" of Mueller and Hein 2025);
        - ``"relative-mahalanobis"``: that distance less the one to the mean of
          all learned rows under their total covariance ``(G - s s^T / N + reg I)
          / N``, negated (Ren et al. 2021);
        - ``"cosine"``: the largest cosine similarity to a class mean.

        With one-hot targets and no ``gmm_scaling`` these sums are read from R and
        Q (``sum_k Q_k`` and ``sum_k (R_k - reg I) / eta``; when only K is stored,
        R comes from one d x d inversion); the other variants need
        ``keep_feature_statistics=True`` from the first call. Everything is
        computed from one state snapshot and cached in it (the d x d factors of
        the feature kinds: d^3 / 3 flops each, once per state and ``reg``); each
        row's score depends on that row only.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to score.
        kind : {"max-softmax", "max-logit", "energy", "variance", "mahalanobis", \
                "relative-mahalanobis", "cosine"}, default="max-softmax"
            The score.

        Returns
        -------
        scores : ndarray of shape (n_samples,)
            Higher is more typical of the learned classes. In the namespace and on
            the device of the rows (array API), as :meth:`decision_function`.

        Raises
        ------
        ValueError
            For an unknown ``kind``, and for a feature-space kind when the state
            holds no feature statistics.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_acil import ACILClassifier
        >>> rng = np.random.default_rng(0)
        >>> centers = rng.normal(size=(4, 16))
        >>> y = np.repeat(np.arange(4), 30)
        >>> X = centers[y] + 0.3 * rng.normal(size=(120, 16))
        >>> clf = ACILClassifier().fit(X[y < 3], y[y < 3])  # class 3 never learned
        >>> scores = clf.score_samples(X, kind="mahalanobis")
        >>> bool(scores[y < 3].min() > scores[y == 3].max())
        True
        """
        if kind not in SCORE_KINDS:
            raise ValueError(f"kind must be one of {list(SCORE_KINDS)}, got {kind!r}.")
        # One read of the snapshot and the parameters, as the predictions do.
        snapshot, params = self._snapshot_and_params(
            ("reg", "kappa", "T_base", "delta", "targets", "unscented", "gmm_scaling", "hinf_gamma"),
            "score_samples",
        )
        student, gamma = self._student_and_responsibilities(snapshot, X, "score_samples", params)
        if kind == "variance":
            return -snapshot.predictive_variance(student, gamma, params["reg"])
        if kind in LOGIT_KINDS:
            logits = snapshot.logits(student, gamma, params["kappa"], params["reg"])
            return logit_score(kind, learned_columns(logits, snapshot.learned_mask))
        model = snapshot.feature_model(params["reg"], _components_gram_factor(params))
        if model is None:
            raise ValueError(
                f"score_samples(kind={kind!r}) reads the Gram matrix and class sums of the "
                "learned rows; with teacher or unscented targets or gmm_scaling they are "
                "kept only with keep_feature_statistics=True from the first call. Refit "
                "with it, or use a kind of the logits."
            )
        return model.score(kind, student)

    def select_reg(self, X_val, y_val, regs=None, sample_weight=None):
        """Choose ``reg`` on held-out rows after learning; set the best one.

        Every candidate is scored by accuracy (as :meth:`score`) on the held-out
        rows with the W it gives, ``(G + r I)^{-1} Q`` with G the Gram part of
        each component: one eigendecomposition per component for all candidates,
        then a matrix product per candidate (no solve). The best candidate is
        set with ``set_params(reg=...)``; ties go to the first in ``regs``. The
        held-out rows must not be rows the estimator learned (their accuracy
        would favour the smallest ``reg``).

        Parameters
        ----------
        X_val : array-like of shape (n_samples, n_features)
            Held-out rows.
        y_val : array-like of shape (n_samples,)
            Their labels.
        regs : array-like of shape (n_candidates,), default=None
            Positive candidates; None means ``np.logspace(-4, 2, 25)``.
        sample_weight : array-like of shape (n_samples,), default=None
            Weights of the held-out rows in the accuracy.

        Returns
        -------
        scores : ndarray of shape (n_candidates,)
            Held-out accuracy of each candidate, in the order of ``regs``.

        Examples
        --------
        >>> import numpy as np
        >>> from sklearn_acil import ACILClassifier
        >>> rng = np.random.default_rng(0)
        >>> y = np.repeat(np.arange(4), 40)
        >>> X = rng.normal(size=(4, 20))[y] + 1.5 * rng.normal(size=(160, 20))
        >>> clf = ACILClassifier().fit(X[::2], y[::2])
        >>> scores = clf.select_reg(X[1::2], y[1::2], regs=[1e-3, 1e-1, 10.0])
        >>> bool(scores.max() == clf.score(X[1::2], y[1::2]))
        True
        """
        snapshot, params = self._snapshot_and_params(("kappa", "T_base", "delta"), "select_reg")
        regs = np.logspace(-4, 2, 25) if regs is None else regs
        regs = np.asarray(regs, dtype=np.float64)
        if regs.ndim != 1 or regs.size == 0 or not np.all(np.isfinite(regs) & (regs >= MIN_REG)):
            raise ValueError(
                f"regs must be a non-empty 1-D array of finite numbers of at least {MIN_REG}, "
                f"got {regs!r}."
            )
        student, gamma = self._student_and_responsibilities(snapshot, X_val, "select_reg", params)
        y_val, sample_weight = to_numpy(y_val), to_numpy(sample_weight)
        check_call_targets(y_val)
        learned = snapshot.learned_mask
        scores = []
        for logit_weights in snapshot.reg_path(regs):
            logits = snapshot.logits(student, gamma, params["kappa"], logit_weights=logit_weights)
            y_pred = snapshot.classes[to_numpy(_learned_argmax(logits, learned))]
            scores.append(accuracy_score(y_val, y_pred, sample_weight=sample_weight))
        scores = np.asarray(scores)
        self.set_params(reg=float(regs[np.argmax(scores)]))
        return scores

    def merge(self, other):
        """Absorb the state of ``other``, an estimator that learned other rows.

        The analytic state is additive: R and Q add (the ``reg * I`` counted once),
        label sets are united and re-indexed. For the same ``eta`` per call the
        result is exactly the estimator that learned both row sets, in any order
        (federated learning, or statistics computed on several machines).

        Parameters
        ----------
        other : AnalyticClassifier
            A fitted estimator of the same class and parameters, with the same
            input width, the same fitted projection and the same partition.

        Returns
        -------
        self : AnalyticClassifier
            This estimator, updated in place.
        """
        check_is_fitted(self)
        check_is_fitted(other)
        checked_params(self, ("reg", "solver", "max_call_records"), "merge")
        _check_mergeable(self, other)
        classes_ = grow_label_set(self.classes_, None, other.classes_)
        merged = _state.merged(self._snapshot, other._snapshot, classes_, self.reg, self.solver)
        records = capped_records(merged.call_records, self.max_call_records)
        self._snapshot = merged if records is merged.call_records else replace(merged, call_records=records)
        return self


#: The kinds of :meth:`AnalyticClassifier.score_samples`, in the order its docstring gives them.
SCORE_KINDS = (*LOGIT_KINDS, "variance", *FEATURE_KINDS)


def _as_state_dtype(X, xp):
    """Validated rows as float64 in their namespace: the state is float64 whatever the input dtype."""
    if xp is np:
        return X.astype(np.float64, copy=False)
    return xp.astype(X, state_dtype(xp, device(X)), copy=False)


def _check_state_namespace(est, snapshot, X, method):
    """Raise ValueError unless ``X`` is in the namespace and on the device of the state.

    scikit-learn's ``check_same_namespace`` when dispatch is on; with dispatch off
    rows are numpy, which a state on another namespace cannot take either.
    """
    check_same_namespace(X, est, attribute="partition_centers_", method=method)
    if namespace(X) is np and not isinstance(snapshot.centers, np.ndarray):
        raise ValueError(
            f"Inputs passed to {type(est).__name__}.{method}() must use the same namespace "
            f"and the same device as those passed to fit(): the state is in "
            f"{namespace(snapshot.centers).__name__} on {device(snapshot.centers)}, the "
            "input is numpy. Turn on sklearn.set_config(array_api_dispatch=True) and pass "
            "arrays of that namespace."
        )


def _check_numpy_state(est, method):
    """Raise ValueError if the state is not numpy: ``method`` is numpy-only."""
    centers = est._snapshot.centers
    if not isinstance(centers, np.ndarray):
        raise ValueError(
            f"{type(est).__name__}.{method}() works on a numpy state only; this estimator "
            f"learned {namespace(centers).__name__} arrays on {device(centers)}. Learn the "
            "stream from numpy arrays to use it."
        )


def _ridge_coefs(weights):
    """The components' ``W_k^T`` stacked, ``(n_components, n_classes, n_features)``.

    A fresh array in the weights' namespace and on their device (read-only on numpy),
    so that no reader can change the state's cached W through it.
    """
    xp = namespace(*weights)
    coefs = xp.stack([w.T for w in weights])
    if xp is np:
        coefs.setflags(write=False)
    return coefs


def _learned_or(logits, learned_mask, fill):
    """``logits`` where the class is learned, ``fill`` elsewhere (a new array)."""
    return namespace(logits).where(mask_like(learned_mask, logits), logits, fill)


def _softmax_over_learned(function, logits, learned_mask, fill):
    """``function`` (softmax or log_softmax) over the learned classes' columns, ``fill`` elsewhere.

    On numpy only the learned columns are computed; in another namespace (no
    integer-array assignment) the others are masked to -inf first, which gives
    ``fill`` there.
    """
    if namespace(logits) is not np:
        return function(_learned_or(logits, learned_mask, -np.inf), axis=1)
    result = np.full_like(logits, fill)
    result[:, learned_mask] = function(logits[:, learned_mask], axis=1)
    return result


def _learned_argmax(logits, learned_mask):
    """Per row, the column of the largest logit among learned classes."""
    xp = namespace(logits)
    if xp is np:
        logits[:, ~learned_mask] = -np.inf
        return np.argmax(logits, axis=1)
    return xp.argmax(_learned_or(logits, learned_mask, -np.inf), axis=1)


def _check_mergeable(first, second):
    """Raise ValueError unless two fitted estimators describe the same model family."""
    if type(first) is not type(second):
        raise ValueError(
            f"Cannot merge a {type(second).__name__} into a {type(first).__name__}."
        )
    params_a, params_b = first.get_params(deep=True), second.get_params(deep=True)
    differing = sorted(
        name
        for name in params_a
        # The fitted projection and partition are compared below, as fitted.
        if name not in ("projection", "partition")
        and not _same_value(params_a[name], params_b.get(name))
    )
    if differing:
        raise ValueError(f"Cannot merge estimators whose parameters differ: {differing}.")
    if first.n_features_in_ != second.n_features_in_:
        raise ValueError(
            f"Cannot merge estimators of {first.n_features_in_} and "
            f"{second.n_features_in_} input features."
        )
    if not _same_fitted_projection(first.projection_, second.projection_):
        raise ValueError("Cannot merge estimators with different fitted projections.")
    centers_a, centers_b = first.partition_centers_, second.partition_centers_
    namespace_a, namespace_b = namespace(centers_a), namespace(centers_b)
    if namespace_a is not namespace_b or device(centers_a) != device(centers_b):
        raise ValueError(
            f"Cannot merge an estimator whose state is in {namespace_b.__name__} on "
            f"{device(centers_b)} into one in {namespace_a.__name__} on {device(centers_a)}."
        )
    centers_a, centers_b = to_numpy(centers_a), to_numpy(centers_b)
    # A single component gives every row responsibility 1, whatever its center.
    single = len(centers_a) == 1 and len(centers_b) == 1
    if not single and (
        centers_a.shape != centers_b.shape or not np.array_equal(centers_a, centers_b)
    ):
        raise ValueError(
            "Cannot merge estimators with different GMM partitions; fit one and copy "
            "it (e.g. fit both from a clone that learned the same first call)."
        )


def _same_value(a, b):
    if isinstance(a, BaseEstimator) or isinstance(b, BaseEstimator):
        return type(a) is type(b)
    return a == b


def _same_fitted_projection(a, b):
    if a is None or b is None:
        return a is None and b is None
    if type(a) is not type(b):
        return False
    fitted_a = {k: v for k, v in vars(a).items() if k.endswith("_")}
    fitted_b = {k: v for k, v in vars(b).items() if k.endswith("_")}
    if fitted_a.keys() != fitted_b.keys():
        return False
    for name, value in fitted_a.items():
        other = fitted_b[name]
        if hasattr(value, "toarray"):
            value, other = value.toarray(), other.toarray()
        if not np.array_equal(np.asarray(value), np.asarray(other)):
            return False
    return True


def _components_gram_factor(params):
    """The ``eta`` of every call when R and Q hold the feature sums, else None."""
    if not features_in_components(params["targets"], params["unscented"], params["gmm_scaling"]):
        return None
    return 1.0 if params["hinf_gamma"] is None else eta_hinf(params["hinf_gamma"])


# The preset classes live in _presets; pickles written before they moved there name
# them sklearn_acil._analytic.<Preset>, so this module still answers those names
# (imported on first use: _presets imports this module).
_MOVED_TO_PRESETS = frozenset(
    {"ACILClassifier", "GMMACILClassifier", "HACILClassifier", "SLAMClassifier", "UACILClassifier"}
)


def __getattr__(name):
    if name in _MOVED_TO_PRESETS:
        from . import _presets

        return getattr(_presets, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
