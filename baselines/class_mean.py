"""Nearest class mean: the running mean of each class's rows, the nearest mean wins."""

from sklearn.metrics.pairwise import euclidean_distances
from sklearn.preprocessing import normalize
from sklearn.utils._param_validation import StrOptions

from ._streaming import StreamingClassifier, merge_class_means


class NearestClassMean(StreamingClassifier):
    """Streaming nearest-class-mean classifier (NCM).

    Each class is its mean training row, updated exactly at every ``partial_fit`` call
    (the merge of the running mean with the call's mean, weighted by their counts), so
    a stream learned in any number of calls has the class means of the whole stream. A
    query is given the class of the nearest mean.

    Parameters
    ----------
    metric : {"cosine", "euclidean"}, default="cosine"
        ``"cosine"``: rows are L2-normalized before they are averaged, and a query is
        given the class whose mean has the largest cosine similarity with it (the
        usual choice for descriptors compared by angle, such as DINOv2's).
        ``"euclidean"``: raw rows are averaged and the mean at the smallest Euclidean
        distance wins. ``decision_function`` gives the cosine similarity to each mean,
        or minus the Euclidean distance to it (higher is nearer; a row's largest score
        is its confidence).

    Attributes
    ----------
    classes_ : ndarray of shape (n_classes,)
        Sorted labels, declared or met.
    class_count_ : ndarray of shape (n_classes,)
        Training rows of each class (0 for a declared label not met yet).
    means_ : ndarray of shape (n_classes, n_features)
        Mean of each class's (for ``"cosine"``, L2-normalized) training rows; zero for
        a class not met yet.
    n_features_in_ : int
        Number of features.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Column names, when ``X`` was a DataFrame with string column names.

    See Also
    --------
    sklearn.neighbors.NearestCentroid : The batch nearest centroid classifier.
    StreamingLDA : Class means with a shared covariance.

    References
    ----------
    Mensink, Verbeek, Perronnin and Csurka (2013), "Distance-based image classification:
    generalizing to new classes at near-zero cost", IEEE TPAMI 35(11).

    Examples
    --------
    >>> from baselines import NearestClassMean
    >>> ncm = NearestClassMean().partial_fit([[1, 0], [2, 0.2]], ["east", "east"])
    >>> ncm = ncm.partial_fit([[0, 1], [0.1, 3]], ["north", "north"])
    >>> ncm.predict([[5, 1], [1, 4]])
    array(['east', 'north'], dtype='<U5')
    """

    _parameter_constraints: dict = {"metric": [StrOptions({"cosine", "euclidean"})]}

    def __init__(self, metric="cosine"):
        self.metric = metric

    def _rows(self, X):
        return normalize(X) if self.metric == "cosine" else X

    def _update(self, X, codes, position, n_classes):
        means = self._previous("means_", position, n_classes, X.shape[1])
        counts = self._previous_counts(position, n_classes)
        means, *_ = merge_class_means(means, counts, self._rows(X), codes)
        return {"means_": means}

    def _scores(self, X):
        # Cosine similarity (metric="cosine") or minus the Euclidean distance to each
        # mean: higher is nearer, and a row's largest score is its confidence.
        if self.metric == "cosine":
            return normalize(X) @ normalize(self.means_).T
        return -euclidean_distances(X, self.means_)
