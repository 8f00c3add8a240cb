"""The aligners on the array API: torch and array_api_strict inputs give the numpy numbers.

With ``array_api_dispatch=True`` every fitted array and every output lives in the
input's namespace and on its device, and the float64 numbers equal the numpy
path's to 1e-10 (relative, in the Frobenius norm) over streams of calls, in both
session modes, with a warm-up, over OnlineSession chunks and for the A-DDA
projection. ``array_api_strict``'s second device ("device1") stands in for a GPU:
an array left on, or created on, the default device would fail these tests.
"""

import pickle

import numpy as np
import pytest
import sklearn
from numpy.testing import assert_array_equal
from sklearn.base import clone

from sklearn_acil import AnalyticDomainAdapter, MomentAligner, SessionAligner

xps = pytest.importorskip("array_api_strict")
from sklearn.utils._array_api import device, get_namespace, move_estimator_to, move_to  # noqa: E402

RTOL = 1e-10
# Rows per call of the 5-call training streams: a single row is a valid call.
CALL_SIZES = (40, 1, 17, 300, 64)


def _namespaces():
    """(name, make) pairs: ``make(ndarray)`` puts the array in the namespace, on the device."""
    yield "array_api_strict-CPU", lambda a: xps.asarray(a, device=xps.Device("CPU_DEVICE"))
    yield "array_api_strict-device1", lambda a: xps.asarray(a, device=xps.Device("device1"))
    try:
        import torch
    except ImportError:
        return
    yield "torch-cpu", lambda a: torch.asarray(a, device="cpu")


NAMESPACES = list(_namespaces())


@pytest.fixture(params=NAMESPACES, ids=[name for name, _ in NAMESPACES])
def to_xp(request):
    return request.param[1]


@pytest.fixture(autouse=True)
def array_api_dispatch():
    with sklearn.config_context(array_api_dispatch=True):
        yield


def _numpy(array):
    return move_to(array, xp=np, device="cpu")


def _relative_error(actual, expected):
    return np.linalg.norm(_numpy(actual) - expected) / np.linalg.norm(expected)


def _assert_same_place(actual, reference):
    """``actual`` is in ``reference``'s namespace and on its device."""
    assert get_namespace(actual)[0] is get_namespace(reference)[0]
    assert device(actual) == device(reference)


def _assert_matches(actual, expected, reference):
    _assert_same_place(actual, reference)
    assert _numpy(actual).dtype == expected.dtype
    assert _relative_error(actual, expected) <= RTOL


def _rows(n_rows, n_features=6, seed=0, shift=4.0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n_rows, n_features)) * rng.uniform(0.5, 3.0, n_features) + shift


def _stream(seed=0):
    """Five calls of rows and labels, each call shifted and scaled (a new domain)."""
    rng = np.random.default_rng(seed)
    calls = []
    for i, size in enumerate(CALL_SIZES):
        X = _rows(size, seed=seed + i, shift=2.0 * i) * (1.0 + i)
        y = rng.integers(3 * i, 3 * i + 3, size=size)
        calls.append((X, y))
    return calls


def test_session_aligner_streamed_moments_and_both_modes_equal_numpy(to_xp):
    numpy_aligner, xp_aligner = SessionAligner(), SessionAligner()
    for X, _ in _stream():
        X_xp = to_xp(X)
        _assert_matches(xp_aligner.partial_fit_transform(X_xp), X, X_xp)
        numpy_aligner.partial_fit(X)
        assert xp_aligner.n_samples_seen_ == numpy_aligner.n_samples_seen_
        _assert_matches(xp_aligner.mean_, numpy_aligner.mean_, X_xp)
        _assert_matches(xp_aligner.var_, numpy_aligner.var_, X_xp)
    session = _rows(120, seed=9, shift=-3.0) * 2.5
    session_xp = to_xp(session)
    for params in ({"mode": "session"}, {"mode": "causal", "warm_up": 10}, {"mode": "causal", "warm_up": 1}):
        numpy_aligner.set_params(**params)
        xp_aligner.set_params(**params)
        _assert_matches(xp_aligner.transform(session_xp), numpy_aligner.transform(session), session_xp)


def test_session_aligner_fit_and_fit_transform_equal_numpy(to_xp):
    X = _rows(50, seed=3)
    X_xp = to_xp(X)
    expected = SessionAligner().fit(X)
    _assert_matches(SessionAligner().fit(X_xp).var_, expected.var_, X_xp)
    aligner = SessionAligner()
    _assert_matches(aligner.fit_transform(X_xp), X, X_xp)
    _assert_matches(aligner.mean_, expected.mean_, X_xp)


@pytest.mark.parametrize("warm_up", [1, 4, 10])
def test_online_session_chunks_equal_numpy(to_xp, warm_up):
    train = _rows(200, seed=1)
    session = _rows(90, seed=2, shift=-1.0) * 3.0
    numpy_online = SessionAligner(mode="causal", warm_up=warm_up).fit(train).new_session()
    xp_online = SessionAligner(mode="causal", warm_up=warm_up).fit(to_xp(train)).new_session()
    start = 0
    for size in (1, 2, 5, 30, 52):
        chunk = session[start : start + size]
        chunk_xp = to_xp(chunk)
        _assert_matches(xp_online.transform(chunk_xp), numpy_online.transform(chunk), chunk_xp)
        start += size
    assert start == len(session)
    assert xp_online.n_frames_seen_ == numpy_online.n_frames_seen_ == len(session)


@pytest.mark.parametrize("inference", ["identity", "batch"])
def test_moment_aligner_stream_equals_numpy(to_xp, inference):
    numpy_aligner, xp_aligner = MomentAligner(inference=inference), MomentAligner(inference=inference)
    for X, _ in _stream():
        X_xp = to_xp(X)
        _assert_matches(xp_aligner.partial_fit_transform(X_xp), numpy_aligner.partial_fit_transform(X), X_xp)
        _assert_matches(xp_aligner.transform(X_xp), numpy_aligner.transform(X), X_xp)
    _assert_matches(xp_aligner.reference_mean_, numpy_aligner.reference_mean_, X_xp)
    _assert_matches(xp_aligner.reference_var_, numpy_aligner.reference_var_, X_xp)
    assert xp_aligner.n_calls_ == numpy_aligner.n_calls_ == len(CALL_SIZES)


@pytest.mark.parametrize("labels_in_namespace", [True, False], ids=["y-in-namespace", "y-numpy"])
def test_adda_stream_projection_equals_numpy(to_xp, labels_in_namespace):
    numpy_adda = AnalyticDomainAdapter(alpha=0.3, inference="batch")
    xp_adda = AnalyticDomainAdapter(alpha=0.3, inference="batch")
    for i, (X, y) in enumerate(_stream()):
        X_xp = to_xp(X)
        y_xp = to_xp(y) if labels_in_namespace else y
        expected = numpy_adda.partial_fit_transform(X, y)
        _assert_matches(xp_adda.partial_fit_transform(X_xp, y_xp), expected, X_xp)
        _assert_matches(xp_adda.geometric_projection_, numpy_adda.geometric_projection_, X_xp)
        _assert_matches(xp_adda.transform(X_xp), numpy_adda.transform(X), X_xp)
        if i > 0:
            # A later call's projection is not the identity: the solve was exercised.
            assert not np.allclose(numpy_adda.geometric_projection_, np.eye(X.shape[1]))


def test_adda_string_labels_stay_in_numpy(to_xp):
    X, y = _stream()[1]
    labels = np.array(["place-%d" % v for v in y])
    first_X, first_y = _stream()[0]
    numpy_adda = AnalyticDomainAdapter().partial_fit(first_X, first_y).partial_fit(X, labels)
    xp_adda = AnalyticDomainAdapter().partial_fit(to_xp(first_X), first_y)
    xp_adda.partial_fit(to_xp(X), labels)
    _assert_matches(xp_adda.geometric_projection_, numpy_adda.geometric_projection_, to_xp(X))


@pytest.mark.parametrize("Estimator", [MomentAligner, AnalyticDomainAdapter, SessionAligner])
def test_float32_input_keeps_float32_output_and_float64_state(to_xp, Estimator):
    calls = _stream()[:2]
    estimator = Estimator(inference="batch") if Estimator is not SessionAligner else Estimator()
    for X, y in calls:
        X32 = to_xp(X.astype(np.float32))
        out = estimator.partial_fit_transform(X32, y)
        _assert_same_place(out, X32)
        assert _numpy(out).dtype == np.float32
    # The first call's 40 rows: a session of fewer than warm_up rows (the second
    # call's one) would pass a SessionAligner unchanged, not aligned in float64.
    session32 = to_xp(calls[0][0].astype(np.float32))
    transformed = estimator.transform(session32)
    _assert_same_place(transformed, session32)
    assert _numpy(transformed).dtype == np.float32
    state = estimator.mean_ if Estimator is SessionAligner else estimator.reference_mean_
    _assert_same_place(state, X32)
    assert _numpy(state).dtype == np.float64


@pytest.mark.parametrize(
    "estimator",
    [SessionAligner(), SessionAligner(mode="causal"), MomentAligner(inference="batch"), AnalyticDomainAdapter(inference="batch")],
    ids=repr,
)
def test_numpy_under_dispatch_gives_the_numbers_without_dispatch(estimator):
    estimator = clone(estimator)
    numpy_calls = [estimator.partial_fit_transform(X, y) for X, y in _stream()]
    numpy_out = estimator.transform(_stream()[2][0])
    with sklearn.config_context(array_api_dispatch=False):
        plain = clone(estimator)
        plain_calls = [plain.partial_fit_transform(X, y) for X, y in _stream()]
        plain_out = plain.transform(_stream()[2][0])
    for dispatched, without in zip(numpy_calls + [numpy_out], plain_calls + [plain_out]):
        assert type(dispatched) is np.ndarray
        assert_array_equal(dispatched, without)


@pytest.mark.parametrize(
    "estimator, attribute",
    [(SessionAligner(), "mean_"), (MomentAligner(), "reference_mean_"), (AnalyticDomainAdapter(), "reference_mean_")],
    ids=["SessionAligner", "MomentAligner", "AnalyticDomainAdapter"],
)
def test_other_namespace_after_fit_is_refused_and_changes_nothing(to_xp, estimator, attribute):
    (X, y), (X_next, y_next) = _stream()[:2]
    estimator = clone(estimator)
    estimator.partial_fit(to_xp(X), y)
    before = dict(vars(estimator))
    for method in ("partial_fit", "transform"):
        call = getattr(estimator, method)
        with pytest.raises(ValueError, match=rf"{type(estimator).__name__}\.{method}\(\) must use the same namespace"):
            call(X_next, y_next) if method == "partial_fit" else call(X_next)
    assert vars(estimator).keys() == before.keys()
    assert all(vars(estimator)[key] is value for key, value in before.items())
    _assert_same_place(getattr(estimator, attribute), to_xp(X))


def test_online_session_refuses_another_namespace(to_xp):
    online = SessionAligner(mode="causal").fit(to_xp(_rows(30))).new_session()
    with pytest.raises(ValueError, match=r"OnlineSession\.transform\(\) must use the same namespace"):
        online.transform(_rows(3))
    assert online.n_frames_seen_ == 0


def test_pickled_torch_aligner_continues_identically():
    torch = pytest.importorskip("torch")
    calls = _stream()
    adda = AnalyticDomainAdapter(inference="batch").partial_fit(torch.asarray(calls[0][0]), calls[0][1])
    copy = pickle.loads(pickle.dumps(adda))
    X, y = torch.asarray(calls[1][0]), calls[1][1]
    assert torch.equal(adda.partial_fit_transform(X, y), copy.partial_fit_transform(X, y))
    assert torch.equal(adda.geometric_projection_, copy.geometric_projection_)


@pytest.mark.parametrize("Estimator", [SessionAligner, MomentAligner, AnalyticDomainAdapter])
def test_aligner_moved_to_numpy_streams_on_as_the_numpy_one(to_xp, Estimator):
    calls = _stream()
    params = {"mode": "causal"} if Estimator is SessionAligner else {"inference": "batch"}
    numpy_aligner, xp_aligner = Estimator(**params), Estimator(**params)
    for X, y in calls[:3]:
        numpy_aligner.partial_fit(X, y)
        xp_aligner.partial_fit(to_xp(X), y)
    moved = move_estimator_to(xp_aligner, np, "cpu")
    for X, y in calls[3:]:
        expected = numpy_aligner.partial_fit_transform(X, y)
        out = moved.partial_fit_transform(X, y)
        assert type(out) is np.ndarray
        assert _relative_error(out, expected) <= RTOL
    assert _relative_error(moved.transform(calls[0][0]), numpy_aligner.transform(calls[0][0])) <= RTOL


@pytest.mark.parametrize("Aligner", [SessionAligner, MomentAligner])
def test_pipeline_streams_array_api_rows_through_aligner_and_classifier(to_xp, Aligner):
    from sklearn.utils import get_tags

    from sklearn_acil import ACILClassifier, make_incremental_pipeline

    if not get_tags(ACILClassifier()).array_api_support:
        pytest.skip("ACILClassifier does not take array-API inputs yet (issue 15, deliverable 1)")
    calls = _stream()
    classes = np.arange(3 * len(calls))
    numpy_pipe = make_incremental_pipeline(Aligner(), ACILClassifier())
    xp_pipe = make_incremental_pipeline(Aligner(), ACILClassifier())
    for X, y in calls:
        numpy_pipe.partial_fit(X, y, classes=classes)
        xp_pipe.partial_fit(to_xp(X), to_xp(y), classes=classes)
    session = to_xp(_rows(50, seed=7))
    scores = xp_pipe.decision_function(session)
    _assert_same_place(scores, session)
    assert _relative_error(scores, numpy_pipe.decision_function(_numpy(session))) <= RTOL
