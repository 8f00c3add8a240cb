"""
Calibrating the probabilities
=============================

An analytic classifier's logits come from a least-squares fit, not a likelihood:
``predict`` ranks the classes right, but ``predict_proba`` is too flat or too sharp.
One temperature fitted on held-out rows by
:class:`~sklearn.calibration.CalibratedClassifierCV` around the frozen, streamed
estimator fixes the scale without changing a prediction. The reliability curve plots
the confidence of the top answer against how often it is right.
"""

# %%
import matplotlib.pyplot as plt
import numpy as np
from sklearn.calibration import CalibratedClassifierCV, calibration_curve
from sklearn.frozen import FrozenEstimator
from sklearn.metrics import log_loss

from sklearn_acil import SLAMClassifier

rng = np.random.default_rng(0)
centers = rng.normal(size=(20, 64))


def draw(n):
    """Rows of the same 20 classes."""
    y = rng.integers(0, 20, size=n)
    return centers[y] + 2.0 * rng.normal(size=(n, 64)), y


X, y = draw(2000)
clf = SLAMClassifier(random_state=0)
for task in range(4):  # 4 tasks of 5 new classes each
    rows = (y >= 5 * task) & (y < 5 * (task + 1))
    clf.partial_fit(X[rows], y[rows], classes=np.arange(20))

X_cal, y_cal = draw(1000)  # held out for the temperature
X_test, y_test = draw(2000)
calibrated = CalibratedClassifierCV(FrozenEstimator(clf), method="temperature").fit(X_cal, y_cal)

# %%
# Log-loss and accuracy before and after
# --------------------------------------
for name, model in (("streamed", clf), ("temperature", calibrated)):
    proba = model.predict_proba(X_test)
    print(f"{name:12s} log-loss {log_loss(y_test, proba):.3f}  accuracy {model.score(X_test, y_test):.3f}")

# %%
# Reliability of the top answer
# -----------------------------
fig, ax = plt.subplots(figsize=(4.5, 4.5))
ax.plot([0, 1], [0, 1], color="grey", linestyle=":", label="perfectly calibrated")
for name, model in (("streamed", clf), ("temperature", calibrated)):
    proba = model.predict_proba(X_test)
    right = model.classes_[proba.argmax(axis=1)] == y_test
    observed, confidence = calibration_curve(right, proba.max(axis=1), n_bins=10, strategy="quantile")
    ax.plot(confidence, observed, marker="o", label=name)
ax.set_xlabel("confidence of the top answer")
ax.set_ylabel("fraction right")
ax.legend()
fig.tight_layout()
