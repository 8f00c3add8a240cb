"""The contestants of the side-by-side comparison: our streaming paths and the public form, by name.

A contestant is a maker ``make(stream, n_classes) -> step``: ``step(i)`` streams the
stream's ``i``-th batch into the contestant's own state (and, predict-ready, predicts
one row after it). :data:`CONTESTANTS` run on numpy (ours) and torch on the CPU (the
public form); :data:`DEVICE_CONTESTANTS` run on a torch device, every input a
tensor there.
"""

from .public_form import PublicRecursiveForm

__all__ = [
    "CONTESTANTS",
    "DEVICE_CONTESTANTS",
    "OURS_READY",
    "OURS_READY_F32",
    "OURS_READY_F32_COMPUTE",
    "PUBLIC_F32",
    "PUBLIC_F64",
]

OURS_READY, PUBLIC_F64, PUBLIC_F32 = "ours auto, predict-ready", "public form float64", "public form float32"
OURS_READY_F32 = "ours auto, predict-ready, float32 input"
# compute_dtype="float32": float32 products, float64 state. Its goal is twice the
# public form's float32 rate (targets.F32_COMPUTE_GOAL).
OURS_READY_F32_COMPUTE = "ours auto, predict-ready, float32 compute"


def _ours(solver, predict_ready, compute_dtype="float64", tensor_dtype=None):
    """Our estimator fed the stream's raw rows: numpy arrays, or ``tensor_dtype`` tensors on its device.

    With ``tensor_dtype`` (``"float64"``, ``"float32"``) the rows are torch tensors
    made on the stream's device before any timing; the run has array_api_dispatch on.
    """

    def make(stream, n_classes):
        from sklearn_acil import AnalyticClassifier

        estimator = AnalyticClassifier(solver=solver, targets="onehot", compute_dtype=compute_dtype)
        if tensor_dtype is None:
            items = stream.raw.items
        else:
            import torch

            items = stream.raw_tensors(getattr(torch, tensor_dtype))

        def step(i):
            X, y = items[i % len(items)]
            estimator.partial_fit(X, y, classes=stream.classes)
            if predict_ready:
                estimator.decision_function(X[:1])

        step.estimator = estimator  # what the contestant streams into, for inspection
        return step

    return make


def _public(dtype_name):
    def make(stream, n_classes):
        import torch

        dtype = getattr(torch, dtype_name)
        form = PublicRecursiveForm(stream.raw.items[0][0].shape[1], n_classes, dtype=dtype, device=stream.device)
        items = stream.tensors(dtype)

        def step(i):
            X, Y = items[i % len(items)]
            form.partial_fit(X, Y)
            form.decision_function(X[:1])

        return step

    return make


# name -> (maker, needs torch). "predict-ready": the model can predict after every call.
CONTESTANTS = {
    "ours auto": (_ours("auto", predict_ready=False), False),
    OURS_READY: (_ours("auto", predict_ready=True), False),
    "ours woodbury, predict-ready": (_ours("woodbury", predict_ready=True), False),
    OURS_READY_F32_COMPUTE: (_ours("auto", predict_ready=True, compute_dtype="float32"), False),
    PUBLIC_F64: (_public("float64"), True),
    PUBLIC_F32: (_public("float32"), True),
}

# The contestants of a run on a torch device (all need torch): every input is a
# tensor on the device, ours with array_api_dispatch on. Ours keeps its state in
# float64 for float32 input too, so its float32 row differs in the input only.
DEVICE_CONTESTANTS = {
    "ours auto": (_ours("auto", predict_ready=False, tensor_dtype="float64"), True),
    OURS_READY: (_ours("auto", predict_ready=True, tensor_dtype="float64"), True),
    OURS_READY_F32: (_ours("auto", predict_ready=True, tensor_dtype="float32"), True),
    OURS_READY_F32_COMPUTE: (_ours("auto", predict_ready=True, compute_dtype="float32", tensor_dtype="float64"), True),
    PUBLIC_F64: (_public("float64"), True),
    PUBLIC_F32: (_public("float32"), True),
}
