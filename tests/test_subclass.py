"""HashedSubclassClassifier: the hash, the pooling, the reg rule and the closed form."""

import copy

import numpy as np
import pytest

from sklearn_acil import ACILClassifier, HashedSubclassClassifier, center_rows
from sklearn_acil._subclass import hash_codes, pool_subclasses, subclass_labels


def _views(seed=0, n=240, d=12, n_classes=4):
    """Each class seen from two views: two modes per class."""
    rng = np.random.default_rng(seed)
    y = np.repeat(np.arange(n_classes), n // n_classes)
    modes = rng.normal(size=(2 * n_classes, d))
    X = modes[2 * y + rng.integers(0, 2, size=n)] + 0.4 * rng.normal(size=(n, d))
    return X, y


def test_hash_codes_by_hand():
    directions = np.array([[1.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    X = np.array([[2.0, 1.0], [0.1, 3.0], [-1.0, 0.0], [4.0, 4.0]])
    # projections: [2, 1, -2], [0.1, 3, -0.1], [-1, 0, 1], [4, 4, -4] (a tie goes to the first)
    np.testing.assert_array_equal(hash_codes(X, directions), [[0, 1, 2, 0]])
    # a positive scale of a row keeps its code
    np.testing.assert_array_equal(hash_codes(5.0 * X, directions), [[0, 1, 2, 0]])
    # two tables of two directions: [x0, x1] then [-x0, x1]
    two = np.array([[1.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 1.0]])
    np.testing.assert_array_equal(hash_codes(X, two, n_tables=2), [[0, 1, 1, 0], [1, 1, 0, 1]])


def test_subclass_labels_and_pooling_by_hand():
    # class ids 0, 0, 2; two tables of 4 codes: label = (id * 2 + table) * 4 + code
    codes = np.array([[1, 3, 0], [2, 2, 1]])
    labels = subclass_labels([0, 0, 2], codes, n_codes=4)
    np.testing.assert_array_equal(labels, [[1, 3, 16], [6, 6, 21]])
    sub_labels = np.array([1, 3, 6, 16, 21])  # sorted learned sub-classes
    logits = np.array([[0.2, 0.7, 0.1, -0.1, 0.5], [0.9, -0.5, 0.3, 0.3, -0.3]])
    pooled = pool_subclasses(logits, sub_labels, n_codes=4, n_tables=2, n_ids=3)
    # class 0: table 0 max(0.2, 0.7), table 1: 0.1; class 2: table 0 -0.1, table 1 0.5
    np.testing.assert_allclose(pooled, [[0.4, -np.inf, 0.2], [0.6, -np.inf, 0.0]])


def test_center_rows_by_hand():
    np.testing.assert_allclose(center_rows([[1.0, 2.0, 6.0]]), [[-2.0, -1.0, 3.0]])


@pytest.mark.parametrize("n_tables", [1, 3])
def test_incremental_equals_closed_form_ridge_on_subclasses(n_tables):
    X, y = _views()
    clf = HashedSubclassClassifier(
        n_codes=8, n_tables=n_tables, relative_reg=2.0, kappa=3.0, random_state=0
    )
    for rows in np.array_split(np.random.default_rng(1).permutation(len(y)), [5, 6, 100]):
        clf.partial_fit(X[rows], y[rows], classes=np.arange(4))
    # The closed form, table by table: ridge on the L2-normalized rows with one-hot
    # sub-class targets at reg = relative_reg * rows / features, then per class the
    # best sub-class logit, averaged over the tables.
    Z = X / np.linalg.norm(X, axis=1, keepdims=True)
    reg = 2.0 * len(y) / X.shape[1]
    R = Z.T @ Z + reg * np.eye(X.shape[1])
    expected = np.zeros((len(y), 4))
    for t in range(n_tables):
        sub = y * 8 + np.argmax(X @ clf.directions_[:, 8 * t : 8 * (t + 1)], axis=1)
        labels = np.unique(sub)
        W = np.linalg.solve(R, Z.T @ (sub[:, None] == labels[None, :]))
        logits = 3.0 * (Z @ W) / np.linalg.norm(W, axis=0)
        best = np.full((len(y), 4), -np.inf)
        for column, label in enumerate(labels):
            best[:, label // 8] = np.maximum(best[:, label // 8], logits[:, column])
        expected += best / n_tables
    assert clf.reg_ == pytest.approx(n_tables * reg, rel=1e-15)
    np.testing.assert_allclose(clf.decision_function(X), expected, rtol=0, atol=1e-10)


def test_one_code_is_acil_at_the_rule_reg():
    X, y = _views(seed=2)
    clf = HashedSubclassClassifier(n_codes=1, n_tables=1, relative_reg=0.5).fit(X, y)
    acil = ACILClassifier(reg=0.5 * len(y) / X.shape[1]).fit(X, y)
    np.testing.assert_allclose(clf.decision_function(X), acil.decision_function(X), rtol=0, atol=1e-10)


def test_subclasses_separate_classes_with_two_views():
    X, y = _views(seed=3)
    assert HashedSubclassClassifier(n_codes=16, random_state=0).fit(X, y).score(X, y) > ACILClassifier().fit(X, y).score(X, y)


def test_relative_reg_applies_at_solve_time():
    X, y = _views(seed=4)
    fitted = HashedSubclassClassifier(relative_reg=4.0, random_state=0).fit(X, y)
    changed = copy.deepcopy(fitted).set_params(relative_reg=1.0)
    direct = HashedSubclassClassifier(relative_reg=1.0, random_state=0).fit(X, y)
    np.testing.assert_allclose(changed.decision_function(X), direct.decision_function(X), rtol=0, atol=1e-10)


def test_new_class_keeps_the_learned_subclasses():
    X, y = _views(seed=5)
    first = np.isin(y, [1, 3])
    streamed = HashedSubclassClassifier(random_state=0).partial_fit(X[first], y[first])
    streamed.partial_fit(X[~first], y[~first])
    joint = HashedSubclassClassifier(random_state=0).fit(X, y)
    np.testing.assert_array_equal(streamed.classes_, joint.classes_)
    np.testing.assert_allclose(streamed.decision_function(X), joint.decision_function(X), rtol=0, atol=1e-9)


def test_merge_equals_learning_both():
    X, y = _views(seed=6)
    half = np.arange(len(y)) % 2 == 0
    a = HashedSubclassClassifier(random_state=0).partial_fit(X[half], y[half], classes=np.arange(4))
    b = HashedSubclassClassifier(random_state=0).partial_fit(X[~half], y[~half], classes=np.arange(4))
    joint = HashedSubclassClassifier(random_state=0).partial_fit(X, y, classes=np.arange(4))
    a.merge(b)
    np.testing.assert_allclose(a.decision_function(X), joint.decision_function(X), rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="same parameters"):
        a.merge(HashedSubclassClassifier(random_state=1).fit(X, y))


def test_failed_call_changes_nothing():
    X, y = _views(seed=7)
    clf = HashedSubclassClassifier(random_state=0).fit(X, y)
    before = clf.decision_function(X)
    state = dict(vars(clf))
    with pytest.raises(ValueError):
        clf.partial_fit(X[:, :5], y)
    with pytest.raises(ValueError):
        clf.partial_fit(X, y, sample_weight=-np.ones(len(y)))
    assert vars(clf).keys() == state.keys() and all(vars(clf)[k] is v for k, v in state.items())
    np.testing.assert_array_equal(clf.decision_function(X), before)


@pytest.mark.parametrize("n_tables", [1, 3])
def test_one_code_coef_is_acil_ridge_at_the_rule_reg(n_tables):
    X, y = _views(seed=6)
    clf = HashedSubclassClassifier(n_codes=1, n_tables=n_tables, relative_reg=0.5)
    clf = clf.partial_fit(X[y != 2], y[y != 2], classes=np.unique(y))
    Z = X[y != 2] / np.linalg.norm(X[y != 2], axis=1, keepdims=True)
    # Every table learns each row: n_tables times the Gram, each column its rows once.
    targets = (y[y != 2][:, None] == np.unique(y)[None, :]).astype(float)
    expected = np.linalg.solve(n_tables * Z.T @ Z + clf.reg_ * np.eye(Z.shape[1]), Z.T @ targets).T
    np.testing.assert_allclose(clf.coef_, expected, rtol=1e-9, atol=1e-12)
    assert not clf.coef_.flags.writeable and np.all(clf.coef_[np.unique(y) == 2] == 0.0)


def test_hashed_subclasses_have_no_coef():
    X, y = _views(seed=7)
    clf = HashedSubclassClassifier(n_codes=8, random_state=0).fit(X, y)
    assert not hasattr(clf, "coef_")
    with pytest.raises(AttributeError, match="n_codes=1"):
        clf.coef_
