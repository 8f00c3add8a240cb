"""CL-SLAM: expert restarted from the generalizer, generalizer replays, both evaluable."""

from functools import partial

import numpy as np
import torch

from baselines import CLSLAMClassifier

from _check_instances import CLSLAM_SMALL
from _streams import (
    blobs,
    check_pickle_mid_stream_continues_identically,
    check_seeded_runs_are_identical,
)


small = partial(CLSLAMClassifier, **CLSLAM_SMALL)


stream = partial(blobs, n_classes=9, n_per_class=60, scale=2.5)


def tasks(y, n_tasks=3, per_task=3):
    return [(y >= per_task * t) & (y < per_task * (t + 1)) for t in range(n_tasks)]


def test_expert_forgets_task_one_more_than_the_generalizer():
    X, y = stream(n_per_class=120)
    X, y, X_test, y_test = X[::2], y[::2], X[1::2], y[1::2]
    clf = small(max_epochs=15, buffer_size=200)
    for rows in tasks(y):
        clf.partial_fit(X[rows], y[rows], classes=np.arange(9))
    first = y_test < 3
    generalizer = clf.set_params(predict_with="generalizer").score(X_test[first], y_test[first])
    expert = clf.set_params(predict_with="expert").score(X_test[first], y_test[first])
    assert generalizer > expert + 0.3, (generalizer, expert)
    # Both are trained on the last task: the expert is not merely broken.
    last = y_test >= 6
    assert clf.set_params(predict_with="expert").score(X_test[last], y_test[last]) > 0.8


def test_expert_restarts_from_the_generalizer_at_each_task():
    starts = []

    class Recording(CLSLAMClassifier):
        def begin_task(self, X, y):
            super().begin_task(X, y)
            net = self.module_
            starts.append(
                all(
                    torch.equal(a, b)
                    for a, b in zip(net.expert.parameters(), net.generalizer.parameters())
                )
            )

    X, y = stream()
    clf = Recording(hidden_units=16, max_epochs=2, random_state=0)
    for rows in tasks(y):
        clf.partial_fit(X[rows], y[rows])
    assert starts == [True, True, True]
    # During a task the two networks drift apart (different data).
    expert = torch.cat([p.flatten() for p in clf.module_.expert.parameters()])
    generalizer = torch.cat([p.flatten() for p in clf.module_.generalizer.parameters()])
    assert not torch.equal(expert, generalizer)


def test_buffer_holds_earlier_rows_for_the_generalizer():
    X, y = stream()
    clf = small(max_epochs=1, buffer_size=50)
    first, second, _ = tasks(y)
    clf.partial_fit(X[first], y[first])
    assert len(clf.buffer_) == 50 and set(clf.buffer_.y) <= {0, 1, 2}
    clf.partial_fit(X[second], y[second])
    assert clf.buffer_.n_seen == first.sum() + second.sum()
    assert set(clf.buffer_.tasks) <= {0, 1}


def test_predict_with_chooses_the_network():
    X, y = stream()
    clf = small()
    for rows in tasks(y):
        clf.partial_fit(X[rows], y[rows])
    Xt = torch.as_tensor(X, dtype=torch.float32)
    for name in ("expert", "generalizer"):
        with torch.no_grad():
            sub = getattr(clf.module_.eval(), name)(Xt).argmax(1).numpy()
        predicted = clf.set_params(predict_with=name).predict(X)
        np.testing.assert_array_equal(predicted, clf.classes_[sub])


def test_seeded_runs_are_identical():
    X, y = stream()
    check_seeded_runs_are_identical(small, X, y, tasks(y))


def test_pickle_mid_stream_continues_identically():
    X, y = stream()
    first, second, _ = tasks(y)
    check_pickle_mid_stream_continues_identically(small, X, y, first, [second])
