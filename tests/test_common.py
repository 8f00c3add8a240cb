"""scikit-learn's common estimator checks on every public estimator.

``parametrize_with_checks`` runs scikit-learn's API checks. The checks it leaves out
(parameter validation, DataFrame column names, set_output and feature names for the
transformers) are called explicitly. An expected failure is declared here with its
reason (the streaming baselines need none). The neural estimators (D-DA and the
neural baselines) train with torch: their checks are skipped when torch is not
installed.
"""

import pytest
from sklearn.base import clone
from sklearn.linear_model import SGDClassifier
from sklearn.preprocessing import Normalizer, StandardScaler
from sklearn.utils.estimator_checks import (
    check_dataframe_column_names_consistency,
    check_global_output_transform_pandas,
    check_param_validation,
    check_set_output_transform,
    check_set_output_transform_pandas,
    check_transformer_get_feature_names_out,
    check_transformer_get_feature_names_out_pandas,
    _get_check_estimator_ids,
    estimator_checks_generator,
    parametrize_with_checks,
)

from baselines import KNNRetrieval, NearestClassMean, RanPAC, StreamingLDA
from sklearn_acil import (
    ACILClassifier,
    AnalyticClassifier,
    AnalyticDomainAdapter,
    DisentangledDomainAdapter,
    GMMACILClassifier,
    HACILClassifier,
    HashedSubclassClassifier,
    IncrementalPipeline,
    MomentAligner,
    SLAMClassifier,
    SessionAligner,
    SpatialQuantizer,
    TaskSpecialistTeacher,
    UACILClassifier,
    make_incremental_pipeline,
    make_place_recognizer,
)

from _check_instances import (
    CLSLAM_SMALL,
    DDA_SMALL,
    DUALLORA_SMALL,
    HAT_SMALL,
    NET_SMALL,
    PROL_SMALL,
    REPLAY_SMALL,
)

try:
    import torch  # noqa: F401
except ImportError:
    HAS_TORCH = False
else:
    HAS_TORCH = True

try:
    import faiss  # noqa: F401
except ImportError:
    HAS_FAISS = False
else:
    HAS_FAISS = True

needs_torch = pytest.mark.skipif(
    not HAS_TORCH, reason="the neural estimators train with torch, which is not installed"
)


def _check_name(check):
    return check.__name__


def _estimator_name(estimator):
    return type(estimator).__name__


# --- The analytic core -------------------------------------------------------

CORE_ESTIMATORS = [
    AnalyticClassifier(),
    AnalyticClassifier(solver="woodbury"),
    AnalyticClassifier(solver="cholesky", targets="teacher"),
    AnalyticClassifier(compute_dtype="float32", targets="teacher"),
    ACILClassifier(),
    UACILClassifier(),
    GMMACILClassifier(random_state=0),
    HACILClassifier(),
    SLAMClassifier(random_state=0),
    TaskSpecialistTeacher(),
    HashedSubclassClassifier(random_state=0),
    HashedSubclassClassifier(n_codes=1, n_tables=1, relative_reg=0.5),
]


def _core_expected_failures(estimator):
    if isinstance(estimator, HashedSubclassClassifier):
        # Measured with the default 2 tables: 0.75 at n_codes=64, 0.86 at 8 (0.91
        # with n_codes=1); in make_place_recognizer, center_rows leaves 2 features
        # one degree of freedom, whose L2-normalized value is its sign (0.33).
        return estimator._expected_failed_checks()
    if getattr(estimator, "compute_dtype", "float64") == "float32":
        return {
            "check_sample_weight_equivalence_on_dense_data": (
                "compute_dtype='float32' rounds each product in float32: weighted rows and "
                "repeated rows then agree to float32 rounding (3e-5 relative on small "
                "probabilities), not to the check's rtol=1e-7"
            )
        }
    return {}


@parametrize_with_checks(CORE_ESTIMATORS, expected_failed_checks=_core_expected_failures)
def test_sklearn_compatible_estimator(estimator, check):
    check(estimator)


@pytest.mark.parametrize("estimator", CORE_ESTIMATORS, ids=repr)
def test_param_validation(estimator):
    check_param_validation(type(estimator).__name__, estimator)


@pytest.mark.parametrize("estimator", CORE_ESTIMATORS, ids=repr)
def test_dataframe_column_names_consistency(estimator):
    check_dataframe_column_names_consistency(type(estimator).__name__, estimator)


# --- The alignment transformers (Vanilla DA, A-DDA, D-DA) --------------------

# The extra checks of a transformer that keeps its input's feature names.
TRANSFORMER_OUTPUT_CHECKS = [
    check_param_validation,
    check_set_output_transform,
    check_set_output_transform_pandas,
    check_global_output_transform_pandas,
    check_transformer_get_feature_names_out,
    check_transformer_get_feature_names_out_pandas,
    check_dataframe_column_names_consistency,
]

BATCH_SUBSET_REASON = (
    "inference='batch' aligns the given rows with their own moments, so a row's "
    "output depends on the other rows of the batch (by design, as test-time "
    "adaptation); the default inference='identity' is row-wise"
)


@parametrize_with_checks(
    [
        MomentAligner(),
        AnalyticDomainAdapter(),
        MomentAligner(inference="batch"),
        AnalyticDomainAdapter(inference="batch"),
    ],
    expected_failed_checks=lambda est: (
        {"check_methods_subset_invariance": BATCH_SUBSET_REASON}
        if est.inference == "batch"
        else {}
    ),
)
def test_sklearn_compatible_aligner(estimator, check):
    check(estimator)


@pytest.mark.parametrize("check", TRANSFORMER_OUTPUT_CHECKS, ids=_check_name)
@pytest.mark.parametrize(
    "estimator", [MomentAligner(), AnalyticDomainAdapter()], ids=_estimator_name
)
def test_aligner_output_and_feature_name_checks(estimator, check):
    check(type(estimator).__name__, clone(estimator))


BATCH_GENERAL_REASON = (
    "the reference call's training output is the identity by definition, while "
    "inference='batch' runs the learned adapter, which maps task-1 rows to "
    "themselves only as far as the identity loss was minimised"
)


@needs_torch
@parametrize_with_checks(
    [
        DisentangledDomainAdapter(**DDA_SMALL),
        DisentangledDomainAdapter(inference="batch", **DDA_SMALL),
    ],
    expected_failed_checks=lambda est: (
        {
            "check_transformer_general": BATCH_GENERAL_REASON,
            "check_transformer_data_not_an_array": BATCH_GENERAL_REASON,
        }
        if est.inference == "batch"
        else {}
    ),
)
def test_sklearn_compatible_neural_adapter(estimator, check):
    check(estimator)


@needs_torch
@pytest.mark.parametrize("check", TRANSFORMER_OUTPUT_CHECKS, ids=_check_name)
def test_neural_adapter_output_and_feature_name_checks(check):
    check("DisentangledDomainAdapter", DisentangledDomainAdapter(**DDA_SMALL))


# --- SessionAligner (test-time alignment) -------------------------------------

# Its expected failures (causal mode is not row-wise and order-dependent; session
# mode is not row-wise either, which scikit-learn's subset check cannot see with
# warm_up > 1) are declared by the estimator, with their reasons, for the
# conformance run too.
@parametrize_with_checks(
    [SessionAligner(), SessionAligner(mode="causal")],
    expected_failed_checks=lambda est: est._expected_failed_checks(),
)
def test_sklearn_compatible_session_aligner(estimator, check):
    check(estimator)


@pytest.mark.parametrize("check", TRANSFORMER_OUTPUT_CHECKS, ids=_check_name)
@pytest.mark.parametrize(
    "estimator", [SessionAligner(), SessionAligner(mode="causal")], ids=repr
)
def test_session_aligner_output_and_feature_name_checks(estimator, check):
    check(type(estimator).__name__, clone(estimator))


# --- IncrementalPipeline ------------------------------------------------------

# The same two checks scikit-learn declares as expected failures for its own
# Pipeline (sklearn/utils/_test_common/instance_generator.py): fitting a
# pipeline fits the step objects held in its `steps` parameter.
PIPELINE_XFAIL = {
    "check_dont_overwrite_parameters": (
        "Pipeline fits the estimators held in its `steps` parameter in place, "
        "as scikit-learn's own Pipeline does (declared there too)"
    ),
    "check_estimators_overwrite_params": (
        "Pipeline fits the estimators held in its `steps` parameter in place, "
        "as scikit-learn's own Pipeline does (declared there too)"
    ),
}


PLACE_RECOGNIZER_TRAIN_REASON = (
    "center_rows leaves the check's 2 features one degree of freedom, whose L2-normalized "
    "value is its sign: 0.33 training accuracy against the 0.83 asked; the recognizer is "
    "meant for descriptors of hundreds of features"
)


def _pipeline_expected_failures(est):
    if not isinstance(est[0], SessionAligner):
        return PIPELINE_XFAIL
    return {
        **PIPELINE_XFAIL,
        **{
            check: reason
            for check, reason in est[0]._expected_failed_checks().items()
            if check == "check_methods_subset_invariance"
        },
        **_core_expected_failures(est[-1]),
        **(
            {"check_classifiers_train": PLACE_RECOGNIZER_TRAIN_REASON}
            if isinstance(est[-1], HashedSubclassClassifier)
            else {}
        ),
    }


@parametrize_with_checks(
    [
        make_incremental_pipeline(MomentAligner(), SGDClassifier(random_state=0)),
        make_incremental_pipeline(
            AnalyticDomainAdapter(), Normalizer(), SGDClassifier(random_state=0)
        ),
        make_incremental_pipeline(MomentAligner(), StandardScaler()),
        make_incremental_pipeline(SessionAligner(), SGDClassifier(random_state=0)),
    ],
    expected_failed_checks=_pipeline_expected_failures,
)
def test_sklearn_compatible_pipeline(estimator, check):
    check(estimator)


_RECOGNIZER = make_place_recognizer(n_codes=8)


# Not in the list above: the recognizer's repr holds FunctionTransformer(func=<function
# center_rows at 0x...>), an address that differs between pytest-xdist workers, whose
# collections must name the same tests.
@pytest.mark.parametrize(
    "estimator, check",
    estimator_checks_generator(
        _RECOGNIZER, expected_failed_checks=_pipeline_expected_failures(_RECOGNIZER), mark="xfail"
    ),
    ids=lambda value: (
        "make_place_recognizer(n_codes=8)" if isinstance(value, IncrementalPipeline) else _get_check_estimator_ids(value)
    ),
)
def test_sklearn_compatible_place_recognizer(estimator, check):
    check(estimator)


@pytest.mark.parametrize(
    "check",
    [check_param_validation, check_set_output_transform, check_set_output_transform_pandas],
    ids=_check_name,
)
def test_transformer_pipeline_output_checks(check):
    check("IncrementalPipeline", make_incremental_pipeline(MomentAligner(), StandardScaler()))


# --- SpatialQuantizer ---------------------------------------------------------

SPATIAL_ESTIMATORS = [SpatialQuantizer(random_state=0), SpatialQuantizer(method="grid")]


@parametrize_with_checks(SPATIAL_ESTIMATORS)
def test_sklearn_compatible_spatial_quantizer(estimator, check):
    check(estimator)


@pytest.mark.parametrize("estimator", SPATIAL_ESTIMATORS, ids=["kmeans", "grid"])
@pytest.mark.parametrize(
    "check",
    [
        check_param_validation,
        check_set_output_transform,
        check_global_output_transform_pandas,
        check_dataframe_column_names_consistency,
    ],
    ids=_check_name,
)
def test_spatial_quantizer_output_and_param_checks(estimator, check):
    check(type(estimator).__name__, clone(estimator))


# --- The neural baselines -----------------------------------------------------

if HAS_TORCH:
    from baselines import (
        BaseContinualClassifier,
        CLEARClassifier,
        CLSLAMClassifier,
        DERClassifier,
        DualLoRAClassifier,
        FineTuneClassifier,
        HATClassifier,
        LwFClassifier,
        PROLClassifier,
    )

    # Each baseline in its small configuration...
    BASELINES = [
        BaseContinualClassifier(**NET_SMALL),
        FineTuneClassifier(**NET_SMALL),
        LwFClassifier(**NET_SMALL),
        CLEARClassifier(**REPLAY_SMALL),
        DERClassifier(**REPLAY_SMALL),
        HATClassifier(**HAT_SMALL),
        PROLClassifier(**PROL_SMALL),
        DualLoRAClassifier(**DUALLORA_SMALL),
        CLSLAMClassifier(**CLSLAM_SMALL),
    ]
    # ... and a second one where parameters switch code paths (loss scope, layers, heads).
    BASELINE_VARIANTS = [
        BaseContinualClassifier(**NET_SMALL, ce_scope="task", dropout=0.2),
        HATClassifier(**HAT_SMALL, n_layers=1, ce_scope="seen"),
        PROLClassifier(**PROL_SMALL, top_k=2, ce_scope="seen", freeze_generator=False),
        DualLoRAClassifier(**DUALLORA_SMALL, calibration=0.0, ce_scope="seen", energy=0.8),
        CLSLAMClassifier(**CLSLAM_SMALL, predict_with="expert", ce_scope="task"),
    ]
else:
    BASELINES, BASELINE_VARIANTS = [], []


@needs_torch
@parametrize_with_checks(BASELINES + BASELINE_VARIANTS)
def test_sklearn_compatible_baseline(estimator, check):
    check(estimator)


@needs_torch
@pytest.mark.parametrize(
    "check",
    [check_param_validation, check_dataframe_column_names_consistency],
    ids=_check_name,
)
@pytest.mark.parametrize("estimator", BASELINES, ids=_estimator_name)
def test_baseline_param_and_column_name_checks(estimator, check):
    check(type(estimator).__name__, clone(estimator))


# --- The streaming baselines (no torch) ---------------------------------------

STREAMING_BASELINES = [
    KNNRetrieval(),
    KNNRetrieval(n_neighbors=3, metric="euclidean"),
    NearestClassMean(),
    NearestClassMean(metric="euclidean"),
    StreamingLDA(),
    StreamingLDA(shrinkage=0.0),
    RanPAC(n_components=64, random_state=0),
    RanPAC(n_components=64, reg=1.0, random_state=0),
]
# The optional faiss backend, where faiss-cpu is installed.
if HAS_FAISS:
    STREAMING_BASELINES += [KNNRetrieval(backend="faiss"), KNNRetrieval(n_neighbors=3, backend="faiss")]


@parametrize_with_checks(STREAMING_BASELINES)
def test_sklearn_compatible_streaming_baseline(estimator, check):
    check(estimator)


@pytest.mark.parametrize(
    "check",
    [check_param_validation, check_dataframe_column_names_consistency],
    ids=_check_name,
)
@pytest.mark.parametrize("estimator", STREAMING_BASELINES, ids=repr)
def test_streaming_baseline_param_and_column_name_checks(estimator, check):
    check(type(estimator).__name__, clone(estimator))
