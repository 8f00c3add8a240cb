"""Test-time session alignment: map each test session onto the moments of all training rows.

Training rows pass unchanged; the aligner only accumulates their exact mean and
population variance (Chan's merge, O(D) memory). At inference a session, in time
order, is standardised with its own moments (``mode="session"``) or with the
moments of its rows so far (``mode="causal"``) and rescaled to the reference, in
the form of Eq. 1-2. The maths lives in the module-level functions, on arrays
of any array-API namespace: with ``sklearn.set_config(array_api_dispatch=True)``
the reference moments live in the input's namespace and on its device.
"""

import warnings
from numbers import Integral, Real

from sklearn.utils._array_api import check_same_namespace
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils._set_output import _wrap_data_with_container
from sklearn.utils.validation import check_is_fitted, validate_data

from .._array_api import input_namespace, namespace
from .._validation import checked_params
from ._base import _as_float, _StreamingAligner
from ._moments import (
    _merge_moments,
    _moment_align,
    _running_moments,
    _source_moments,
    check_finite_moments,
)

__all__ = ["SessionAligner", "OnlineSession"]


def _causal_align(X, reference_mean, reference_var, eps, warm_up, state=(0, None, None)):
    """Align each row with the moments of the session's rows up to it (Eq. 1-2 form).

    Row ``i`` (``i`` counted from the start of the session, including the
    ``state[0]`` rows seen in earlier chunks) is standardised with the mean and
    population variance of rows ``0..i`` and rescaled to the reference. Rows
    with ``i + 1 < warm_up`` pass unchanged: their moments come from fewer than
    ``warm_up`` rows (one row has variance 0). Returns the rows and the state
    after them.
    """
    xp = namespace(X)
    means, variances, new_state = _running_moments(X, *state, xp=xp)
    check_finite_moments(xp, means, variances)
    aligned = _moment_align(X, means, variances + eps, reference_mean, reference_var, eps, xp=xp)
    # Row i of the chunk is row state[0] + i of the session: the warming rows
    # are a prefix of the chunk.
    n_warming = min(X.shape[0], max(0, warm_up - 1 - state[0]))
    if n_warming:
        aligned[:n_warming, :] = X[:n_warming, :]
    return aligned, new_state


class SessionAligner(_StreamingAligner):
    """Test-time alignment of each session to the moments of all training rows.

    Training (``partial_fit``) accumulates the exact mean and population variance
    (ddof=0) of every training row, merged call by call (Chan's formulas, O(D)
    memory, no row kept); the training output is the rows unchanged.
    ``transform(X)`` treats ``X`` as one session in time order and maps it onto
    that reference, in the form of Eq. 1-2::

        x_out = (x - mu_s) / sqrt(var_s + eps) * sqrt(var_ + eps) + mean_

    where ``mu_s, var_s`` are, with ``mode="session"``, the moments of all rows
    of ``X`` and, with ``mode="causal"``, those of rows ``0..i`` for row ``i``
    (cumulative, ddof=0). Either way the moments of fewer than ``warm_up`` rows
    are not used: such rows pass unchanged. Place it before the projection in an
    :class:`IncrementalPipeline`; call ``predict`` once per test session.

    Parameters
    ----------
    mode : {"session", "causal"}, default="session"
        Which moments standardise a session at inference: all of its rows
        (the session is available as a whole), or the rows up to each one (a
        robot aligning frame by frame; see :meth:`new_session`).
    eps : float, default=1e-5
        Stabilising constant added once to each variance, as Eq. 1-2 write it.
    warm_up : int, default=10
        The fewest rows whose moments standardise a row. The moments of a few
        rows are too noisy to standardise with (one row has variance 0, which
        would scale by ``1 / sqrt(eps)`` and map every one-row session to the
        reference mean). With ``mode="causal"`` rows ``0..warm_up - 2`` of a
        session pass unchanged (as without alignment), and row ``i`` is aligned
        once ``i + 1 >= warm_up`` rows are seen; passing the first rows unchanged
        needs no look-ahead, so each frame still gets its output at once. With
        ``mode="session"`` a session of fewer than ``warm_up`` rows passes
        unchanged, as causal mode passes them, with a ``UserWarning``. ``1``
        aligns every row, whatever the session's length.

    Attributes
    ----------
    mean_ : array of shape (n_features,)
        Mean of all training rows seen (float64), in the input's namespace
        and on its device.
    var_ : array of shape (n_features,)
        Population variance (ddof=0) of all training rows seen, without ``eps``
        (float64).
    n_samples_seen_ : int
        Number of training rows seen.
    n_features_in_ : int
        Number of features seen during the first call.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Names of features seen during the first call, when they are all strings.

    See Also
    --------
    MomentAligner : Training-time moment matching to task 1 (the paper's §V).
    sklearn_acil.alignment.OnlineSession : The frame-by-frame form of ``mode="causal"``.
    sklearn.preprocessing.StandardScaler : Same running moments, row-wise output.
    sklearn.preprocessing.TargetEncoder : Another transformer whose training
        output differs from ``transform``.

    Notes
    -----
    ``transform`` is not row-wise: a row's output depends on the other rows of
    its session (``"session"``) or on those before it (``"causal"``). So give
    it one session at a time, in time order; never several sessions in one call.

    To evaluate one fitted pipeline without alignment, with session and with
    causal alignment, without changing it, build evaluation pipelines that
    share every fitted step but the aligner. ``Pipeline.set_params`` with a step
    name replaces the step in a new ``steps`` list, so on a shallow copy it
    leaves the original pipeline as it was::

        import copy
        name = "sessionaligner"
        fitted = pipe.named_steps[name]
        no_alignment = copy.copy(pipe).set_params(**{name: "passthrough"})
        causal = copy.copy(pipe).set_params(
            **{name: copy.copy(fitted).set_params(mode="causal")}
        )

    ``transform`` never changes the aligner, so the copies may share its
    fitted arrays. Training output and inference output differ by design, as in
    :class:`~sklearn.preprocessing.TargetEncoder`; with ``mode="session"`` the
    training rows as one session map to themselves, so ``fit(X).transform(X)``
    equals ``fit_transform(X)`` up to rounding.

    Array API: with ``sklearn.set_config(array_api_dispatch=True)`` the rows may
    be any array-API array (torch tensors on any device, ``array_api_strict``).
    The fitted arrays then live in the namespace and on the device of the first
    call's rows, and the outputs come back there; later calls and ``transform``
    must use the same namespace and device (a ``ValueError`` says so otherwise).
    The statistics are float64 there too (float32 on a device without float64,
    such as Apple's MPS). numpy rows run the same numpy code, dispatch or not.
    pickle and joblib keep the arrays where they are; scikit-learn's
    ``sklearn.utils._array_api.move_estimator_to(aligner, numpy, "cpu")`` (the
    move its error message suggests) gives the numpy aligner, for skops say. An
    :class:`~sklearn_acil.alignment.OnlineSession` follows its aligner's namespace
    and device.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_acil import SessionAligner
    >>> rng = np.random.default_rng(0)
    >>> train = rng.normal(0.0, 1.0, size=(500, 3))
    >>> session = 2.0 * rng.normal(0.0, 1.0, size=(200, 3)) + 5.0
    >>> aligner = SessionAligner().fit(train)
    >>> np.allclose(aligner.fit_transform(train), train)
    True
    >>> aligned = aligner.transform(session)
    >>> np.allclose(aligned.mean(axis=0), aligner.mean_)
    True
    >>> online = aligner.set_params(mode="causal").new_session()
    >>> frames = np.vstack([online.transform(session[i : i + 1]) for i in range(200)])
    >>> np.allclose(frames, aligner.transform(session))
    True
    """

    _parameter_constraints: dict = {
        "mode": [StrOptions({"session", "causal"})],
        "eps": [Interval(Real, 0, None, closed="neither")],
        "warm_up": [Interval(Integral, 1, None, closed="left")],
    }
    _TRANSFORM_PARAMS = ("mode", "eps", "warm_up")
    _reference_attribute = "mean_"

    # Read by IncrementalPipeline: the training output is the rows unchanged,
    # so what later steps learned stays valid while the reference keeps growing.
    _stream_safe = True

    def __init__(self, mode="session", eps=1e-5, warm_up=10):
        self.mode = mode
        self.eps = eps
        self.warm_up = warm_up

    def _later_call_params(self):
        # Training only accumulates the moments of the rows: it reads no parameter.
        return ()

    def _learn_call(self, X, y, first_call):
        xp = namespace(X)
        if first_call:
            moments = _merge_moments(0, None, None, X)
        else:
            moments = _merge_moments(self.n_samples_seen_, self.mean_, self.var_, X)
        check_finite_moments(xp, *moments[1:])
        # The training output is a copy of the rows: they pass unchanged.
        return xp.asarray(X, copy=True), dict(zip(("n_samples_seen_", "mean_", "var_"), moments))

    def _passes_unchanged(self, X):
        if self.mode == "session" and X.shape[0] < self.warm_up:
            warnings.warn(
                f"SessionAligner(mode='session'): this session has {X.shape[0]} rows, "
                f"fewer than warm_up={self.warm_up}; its moments are too noisy to "
                "standardise with, so it passes unchanged (as causal mode passes its "
                "first rows). Lower warm_up to align such sessions anyway.",
                UserWarning,
            )
            return True
        return False

    def _align_batch(self, X):
        """Map one session, rows in time order, onto the reference moments.

        Raises ValueError if the session's moments overflow float64 (entries of
        about 1e154 or more): rescale the features.
        """
        if self.mode == "session":
            source_mean, source_var = _source_moments(X, self.eps)
            return _moment_align(X, source_mean, source_var, self.mean_, self.var_, self.eps)
        aligned, _ = _causal_align(X, self.mean_, self.var_, self.eps, self.warm_up)
        return aligned

    def new_session(self):
        """Start aligning a session frame by frame (``mode="causal"`` online).

        Returns
        -------
        session : OnlineSession
            A helper whose ``transform(frames)`` keeps the session's running
            moments across calls, against the reference moments as they are now.
        """
        check_is_fitted(self)
        return OnlineSession(self)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.array_api_support = True
        return tags

    def _expected_failed_checks(self):
        """scikit-learn common checks this aligner fails by design, ``{check: reason}``.

        Read by ``tests/test_common.py`` and ``python -m benchmarks conformance``.
        """
        expected = {}
        # The check compares transform of the training rows with transform of
        # each row alone. In session mode a lone row passes unchanged (fewer than
        # warm_up rows) and the training rows as one session map to themselves,
        # so the check passes there unless warm_up=1, though a row's output does
        # depend on its session's other rows.
        if self.mode == "causal" or self.warm_up <= 1:
            expected["check_methods_subset_invariance"] = (
                "transform treats its rows as one session: mode='session' "
                "standardises them with their own moments and mode='causal' with "
                "the moments of the rows up to each one, so a row's output "
                "depends on the other rows (by design)"
            )
        if self.mode == "causal":
            order = (
                "mode='causal' aligns row i with the moments of rows 0..i, so the "
                "rows' order changes the output (the session's time order is the input)"
            )
            training_output = (
                "the training output is the rows unchanged, while mode='causal' "
                "aligns each row with the moments of the rows up to it, which differ "
                "from the reference moments; mode='session' maps the training rows "
                "to themselves"
            )
            expected.update(
                check_methods_sample_order_invariance=order,
                check_transformer_general=training_output,
                check_transformer_data_not_an_array=training_output,
            )
        return expected


class OnlineSession:
    """Frame-by-frame causal alignment of one session, from :meth:`SessionAligner.new_session`.

    Keeps the count, mean and sum of squared deviations of the session's frames
    so far (O(D) memory, no frame kept). ``transform(frames)`` aligns the new
    frames with the moments of every frame up to each one and returns them at
    once: the concatenated outputs equal ``SessionAligner(mode="causal")``'s
    ``transform`` of the concatenated frames, whatever the chunk sizes, warm-up
    included. It uses the aligner's reference moments, ``eps`` and ``warm_up``
    as they are when the session starts; a later ``partial_fit`` of the aligner
    does not change a session under way.

    Parameters
    ----------
    aligner : SessionAligner
        A fitted aligner.

    Attributes
    ----------
    n_frames_seen_ : int
        Number of frames of the session aligned so far.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_acil import SessionAligner
    >>> rng = np.random.default_rng(0)
    >>> aligner = SessionAligner().fit(rng.normal(size=(100, 2)))
    >>> online = aligner.new_session()
    >>> online.transform(rng.normal(size=(4, 2))).shape
    (4, 2)
    >>> online.n_frames_seen_
    4
    """

    def __init__(self, aligner):
        check_is_fitted(aligner)
        params = checked_params(aligner, ("eps", "warm_up"), "new_session")
        self.aligner = aligner
        # The aligner replaces its arrays on each call, never edits them in
        # place, so holding them fixes the reference for this session.
        self._reference_mean = aligner.mean_
        self._reference = (aligner.mean_, aligner.var_, params["eps"], params["warm_up"])
        self._state = (0, None, None)

    @property
    def n_frames_seen_(self):
        return self._state[0]

    def transform(self, frames):
        """Align the session's next frames, in time order.

        Parameters
        ----------
        frames : array-like of shape (n_frames, n_features)
            The next frames of the session (one or more).

        Returns
        -------
        frames_out : array of shape (n_frames, n_features)
            The aligned frames, in the input's float dtype, namespace and device.
        """
        check_same_namespace(frames, self, attribute="_reference_mean", method="transform")
        xp = input_namespace(frames)
        X = validate_data(self.aligner, frames, reset=False, dtype=[xp.float64, xp.float32])
        aligned, self._state = _causal_align(_as_float(X, xp), *self._reference, self._state)
        return _wrap_data_with_container(
            "transform", xp.astype(aligned, X.dtype, copy=False), frames, self.aligner
        )
