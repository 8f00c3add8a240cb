"""
Streaming tasks through ``partial_fit``
=======================================

The generated lifelong-VPR stream (its small preset: 20 places in 5 tasks, 128-d
descriptors, nine test sessions with their own appearance) is learned one task at a
time. After each task every test session is predicted, and the accuracy over the
places learned so far is averaged over the sessions. An analytic classifier's state
after the stream equals the ridge fit of all rows at once: it forgets nothing, where
``SGDClassifier.partial_fit`` on the same calls does.
"""

# %%
# The stream and three learners
# -----------------------------
import matplotlib.pyplot as plt
import numpy as np
from sklearn.linear_model import SGDClassifier

from sklearn_acil import ACILClassifier, SLAMClassifier
from sklearn_acil.datasets import make_lifelong_vpr

stream = make_lifelong_vpr(preset="small", random_state=0)
frame = stream.frame
train = ((frame["session"] == stream.train_session) & (frame["split"] == "train")).to_numpy()
test = (frame["split"] == "test").to_numpy()
sessions = frame["session"].to_numpy()
classes = stream.target_names

learners = {
    "SLAM": SLAMClassifier(random_state=0),
    "ACIL": ACILClassifier(),
    "SGDClassifier": SGDClassifier(random_state=0),
}
curves = {name: [] for name in learners}
for t, task in enumerate(stream.task_classes):
    rows = train & np.isin(stream.target, task)
    seen = np.isin(stream.target, np.concatenate(stream.task_classes[: t + 1]))
    for name, learner in learners.items():
        learner.partial_fit(stream.data[rows], stream.target[rows], classes=classes)
        scores = [
            learner.score(stream.data[test & seen & (sessions == s)], stream.target[test & seen & (sessions == s)])
            for s in stream.test_sessions
        ]
        curves[name].append(np.mean(scores))

for name, curve in curves.items():
    print(f"{name:14s}", " ".join(f"{a:.2f}" for a in curve))

# %%
# Accuracy on the places seen so far
# ----------------------------------
fig, ax = plt.subplots(figsize=(6, 3.5))
tasks = np.arange(1, len(stream.task_classes) + 1)
for name, curve in curves.items():
    ax.plot(tasks, curve, marker="o", label=name)
ax.set_xlabel("tasks learned")
ax.set_ylabel("accuracy on seen places")
ax.set_xticks(tasks)
ax.set_ylim(0, 1)
ax.legend()
fig.tight_layout()

# %%
# The stream equals one fit on all rows
# -------------------------------------
# ACIL's state is a sum over rows: five calls give the ridge solution of all
# training rows at once.
joint = ACILClassifier().fit(stream.data[train], stream.target[train])
streamed = learners["ACIL"].decision_function(stream.data[test])
print("largest difference:", np.abs(streamed - joint.decision_function(stream.data[test])).max())
