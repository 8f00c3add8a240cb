"""The recommended analytic place recognizer: a pipeline of the project's parts and sklearn's."""

from sklearn.preprocessing import FunctionTransformer

from ._pipeline import make_incremental_pipeline
from ._subclass import HashedSubclassClassifier, center_rows
from .alignment import SessionAligner

__all__ = ["make_place_recognizer"]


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

    Notes
    -----
    The constants were chosen on coarse grids (``n_codes`` in 16 to 128,
    ``n_tables`` in 1 to 4, ``relative_reg`` in 0.25 to 128) and checked on
    streams they were not chosen on; the user guide's "Recognizing places"
    gives the measurements.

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
