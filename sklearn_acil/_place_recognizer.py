"""The recommended analytic place recognizer: a pipeline of the project's parts and sklearn's,
and the rule that chooses its constants on one validation session."""

import numpy as np
from sklearn.preprocessing import FunctionTransformer
from sklearn.utils import Bunch
from sklearn.utils.validation import check_array, check_X_y

from ._pipeline import make_incremental_pipeline
from ._subclass import HashedSubclassClassifier, center_rows
from .alignment import SessionAligner

__all__ = ["make_place_recognizer", "select_place_recognizer"]

#: The candidates of `select_place_recognizer`: the same 128 hash directions split
#: into 2, 4 or 8 tables (more tables, more learned sub-places and a larger state),
#: each at three regularizations in units of the mean eigenvalue of R's Gram part.
CODES_AND_TABLES = ((64, 2), (32, 4), (16, 8))
RELATIVE_REGS = (4.0, 16.0, 64.0)


def make_place_recognizer(*, n_codes=64, n_tables=2, relative_reg=16.0, kappa=16.0, random_state=0):
    """The analytic place recognizer: session alignment, row centering, hashed sub-places.

    The pipeline has three steps, each set by a rule that reads no label of a
    test session:

    1. :class:`SessionAligner` (``mode="session"``): training rows pass
       unchanged while it accumulates their exact moments; at inference it maps
       each test session (one ``predict`` call, frames in time order) onto them.
       A caller may bypass it (``pipeline[1:]``) to recognize without alignment.
    2. :func:`center_rows` in a :class:`~sklearn.preprocessing.FunctionTransformer`:
       each row minus the mean of its own features (row-wise, no statistic).
    3. :class:`HashedSubclassClassifier`: each place is split into sub-places by
       a data-free hash (the largest of ``n_codes`` random projections of the
       row, directions drawn from the input width and ``random_state``), in
       each of ``n_tables`` independent tables; one analytic classifier
       (recursive ridge on L2-normalized rows, one-hot targets, cosine logits)
       learns the sub-places of all tables, and a place scores its best
       sub-place, averaged over the tables. Its regularization is
       ``reg = relative_reg * n / d`` (``n`` rows learned, counted once per
       table, ``d`` features), i.e. ``relative_reg`` times the mean eigenvalue
       of the Gram part of R, recomputed from the streamed state whenever W is
       solved.

    Every step is either data-free, row-wise, or an exact streamed statistic,
    and ``reg`` acts at solve time: the pipeline streamed over any split of the
    rows into ``partial_fit`` calls equals one call on all of them. Its state
    does not grow with the frames: the aligner's 2 d moments, the d x
    ``n_tables * n_codes`` directions, and the analytic state's d x d precision
    and d x S cross-correlation for S learned sub-places (at most
    ``n_places * n_tables * n_codes``).

    Parameters
    ----------
    n_codes : int, default=64
        Sub-places a place can be split into in one table (the hash's random
        directions).
    n_tables : int, default=2
        Independent hash tables; the update costs one Gram product per table.
    relative_reg : float, default=16.0
        Ridge regularization in units of the mean eigenvalue of the Gram part of R.
    kappa : float, default=16.0
        Logit scale of the cosine logits.
    random_state : int, RandomState instance or None, default=0
        Seeds the hash directions.

    Returns
    -------
    pipeline : IncrementalPipeline
        An unfitted pipeline; its first step is the ``SessionAligner``.

    See Also
    --------
    HashedSubclassClassifier : The classifier of the last step.
    SessionAligner : The test-time alignment of the first step.
    select_place_recognizer : Chooses ``n_codes``, ``n_tables`` and
        ``relative_reg`` on one validation session.

    Notes
    -----
    The defaults are for a stream without a validation session. They were
    chosen on coarse grids (``n_codes`` in 16 to 128, ``n_tables`` in 1 to 4,
    ``relative_reg`` in 0.25 to 128) and checked on streams they were not
    chosen on; the user guide's "Recognizing places" gives the measurements.
    With a labelled session of another condition at hand, let
    :func:`select_place_recognizer` choose them on it, and report the other
    sessions: Table IV of ``python -m benchmarks`` does that on its first test
    session.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_acil import make_place_recognizer
    >>> rng = np.random.default_rng(0)
    >>> views = rng.normal(size=(20, 16)) + 3.0  # two views of each of 10 places
    >>> y = np.repeat(np.arange(10), 30)
    >>> X = views[2 * y + rng.integers(0, 2, size=300)] + 0.3 * rng.normal(size=(300, 16))
    >>> recognizer = make_place_recognizer(n_codes=8)
    >>> for task in range(2):
    ...     rows = (y >= 5 * task) & (y < 5 * task + 5)
    ...     recognizer = recognizer.partial_fit(X[rows], y[rows], classes=np.arange(10))
    >>> [name for name, _ in recognizer.steps]
    ['sessionaligner', 'functiontransformer', 'hashedsubclassclassifier']
    >>> session = 1.5 * X[::3] - 1.0  # another light: gain and offset
    >>> float(np.mean(recognizer.predict(session) == y[::3]))
    1.0
    """
    return make_incremental_pipeline(
        SessionAligner(),
        FunctionTransformer(center_rows, feature_names_out="one-to-one"),
        HashedSubclassClassifier(
            n_codes=n_codes,
            n_tables=n_tables,
            relative_reg=relative_reg,
            kappa=kappa,
            random_state=random_state,
        ),
    )


def select_place_recognizer(
    X, y, X_validation, y_validation, *, codes_and_tables=CODES_AND_TABLES, relative_reg=RELATIVE_REGS, random_state=0
):
    """Choose :func:`make_place_recognizer`'s constants on one validation session.

    The rule: learn the training rows ``X, y`` once per ``(n_codes, n_tables)``
    candidate (one ``partial_fit`` call, which by exactness is the streamed
    pipeline), and score every ``relative_reg`` (it acts when W is solved, so one
    fit serves them all) on the validation session by the mean of two
    accuracies: without alignment (``pipeline[1:]``) and with the session aligned
    (the whole pipeline, the session given as one ``predict`` call). The best
    score wins; a tie goes to the candidate listed first (the smaller state,
    then the smaller ``relative_reg``). No other session is read: report the
    chosen recognizer on the other sessions only, and leave the validation
    session out of every method's means.

    One configuration serves both test-time modes, so that the reported rows
    with and without alignment are one fitted recognizer.

    Parameters
    ----------
    X : array-like of shape (n_samples, n_features)
        Training rows.
    y : array-like of shape (n_samples,)
        Their places.
    X_validation : array-like of shape (n_validation, n_features)
        The validation session's rows, in time order (one session: it is aligned
        as one).
    y_validation : array-like of shape (n_validation,)
        Their places.
    codes_and_tables : sequence of (int, int), default=((64, 2), (32, 4), (16, 8))
        ``(n_codes, n_tables)`` candidates, in order of preference on a tie.
    relative_reg : sequence of float, default=(4.0, 16.0, 64.0)
        ``relative_reg`` candidates, in order of preference on a tie.
    random_state : int, RandomState instance or None, default=0
        Passed to every candidate's :func:`make_place_recognizer`.

    Returns
    -------
    selection : :class:`~sklearn.utils.Bunch`
        ``best_params``: the keyword arguments of :func:`make_place_recognizer`
        chosen (``random_state`` included); ``results``: a dict of arrays, one
        entry per candidate in the order tried, with keys ``n_codes``,
        ``n_tables``, ``relative_reg``, ``accuracy_none``, ``accuracy_session``
        (fractions) and ``score`` (their mean).

    See Also
    --------
    make_place_recognizer : The pipeline whose constants are chosen.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_acil import make_place_recognizer, select_place_recognizer
    >>> rng = np.random.default_rng(0)
    >>> views = rng.normal(size=(20, 16)) + 3.0  # two views of each of 10 places
    >>> y = np.repeat(np.arange(10), 30)
    >>> X = views[2 * y + rng.integers(0, 2, size=300)] + 0.3 * rng.normal(size=(300, 16))
    >>> validation = 1.5 * X[::3] - 1.0  # another light
    >>> selection = select_place_recognizer(
    ...     X, y, validation, y[::3], codes_and_tables=[(8, 1), (4, 2)], relative_reg=[16.0])
    >>> selection.best_params
    {'n_codes': 8, 'n_tables': 1, 'relative_reg': 16.0, 'random_state': 0}
    >>> [float(score) for score in selection.results["score"]]
    [1.0, 1.0]
    >>> recognizer = make_place_recognizer(**selection.best_params)
    """
    X, y = check_X_y(X, y, dtype=[np.float64, np.float32])
    X_validation = check_array(X_validation, dtype=[np.float64, np.float32])
    y_validation = np.asarray(y_validation)
    if X_validation.shape[1] != X.shape[1]:
        raise ValueError(
            f"X_validation has {X_validation.shape[1]} features, the training rows {X.shape[1]}."
        )
    if y_validation.shape != (X_validation.shape[0],):
        raise ValueError(
            f"y_validation must have one label per validation row ({X_validation.shape[0]}), "
            f"got shape {y_validation.shape}."
        )
    if not len(codes_and_tables) or not len(relative_reg):
        raise ValueError("select_place_recognizer needs at least one (n_codes, n_tables) and one relative_reg.")
    results = {key: [] for key in ("n_codes", "n_tables", "relative_reg", "accuracy_none", "accuracy_session")}
    classes = np.unique(y)
    for n_codes, n_tables in codes_and_tables:
        recognizer = make_place_recognizer(n_codes=n_codes, n_tables=n_tables, random_state=random_state)
        recognizer.partial_fit(X, y, classes=classes)
        for reg in relative_reg:
            recognizer.set_params(hashedsubclassclassifier__relative_reg=reg)
            results["n_codes"].append(n_codes)
            results["n_tables"].append(n_tables)
            results["relative_reg"].append(float(reg))
            results["accuracy_none"].append(np.mean(recognizer[1:].predict(X_validation) == y_validation))
            results["accuracy_session"].append(np.mean(recognizer.predict(X_validation) == y_validation))
    results = {key: np.asarray(values) for key, values in results.items()}
    results["score"] = (results["accuracy_none"] + results["accuracy_session"]) / 2
    best = int(np.argmax(results["score"]))  # the first of equal scores
    best_params = {
        "n_codes": int(results["n_codes"][best]),
        "n_tables": int(results["n_tables"][best]),
        "relative_reg": float(results["relative_reg"][best]),
        "random_state": random_state,
    }
    return Bunch(best_params=best_params, results=results)
