"""
A pipeline with test-time alignment
===================================

Each test session of the generated data set has its own feature offsets, gains and
camera response. A :class:`~sklearn_acil.SessionAligner` at the head of an
:class:`~sklearn_acil.IncrementalPipeline` records the moments of the training rows
while the stream is learned, and at test time maps each session onto them: with the
session's own moments (``mode="session"``) or, frame by frame, with the moments of
the frames so far (``mode="causal"``, what a robot can run while it drives). The
classifier is the same in every row of the comparison; only the alignment differs.
"""

# %%
# Train one pipeline, task by task
# --------------------------------
import matplotlib.pyplot as plt
import numpy as np
from sklearn.random_projection import GaussianRandomProjection

from sklearn_acil import SessionAligner, SLAMClassifier, make_incremental_pipeline
from sklearn_acil.datasets import make_lifelong_vpr

stream = make_lifelong_vpr(preset="small", random_state=0)
frame = stream.frame
train = ((frame["session"] == stream.train_session) & (frame["split"] == "train")).to_numpy()

pipe = make_incremental_pipeline(
    SessionAligner(),
    SLAMClassifier(projection=GaussianRandomProjection(64, random_state=0), random_state=0),
)
for task in stream.task_classes:
    rows = train & np.isin(stream.target, task)
    pipe.partial_fit(stream.data[rows], stream.target[rows], classes=stream.target_names)

# %%
# Predict each session, one call per session in time order
# --------------------------------------------------------
classifier = pipe[1:]  # every step after the aligner
accuracy = {"none": [], "session": [], "causal": []}
for session in stream.test_sessions:
    rows = ((frame["session"] == session) & (frame["split"] == "test")).to_numpy()
    X, y = stream.data[rows], stream.target[rows]
    accuracy["none"].append(classifier.score(X, y))
    for mode in ("session", "causal"):
        pipe.set_params(sessionaligner__mode=mode)
        accuracy[mode].append(pipe.score(X, y))
for mode, values in accuracy.items():
    print(f"{mode:8s} mean accuracy {np.mean(values):.3f}")

# %%
fig, ax = plt.subplots(figsize=(7, 3.5))
positions = np.arange(len(stream.test_sessions))
for i, (mode, values) in enumerate(accuracy.items()):
    ax.bar(positions + (i - 1) * 0.27, values, width=0.27, label=mode)
ax.set_xticks(positions, stream.test_sessions, rotation=45, ha="right")
ax.set_ylabel("accuracy")
ax.set_title("test-time alignment, per session")
ax.legend(title="alignment")
fig.tight_layout()

# %%
# The fitted pipeline
# -------------------
# Its HTML representation links each step to its page of the API reference.
pipe
