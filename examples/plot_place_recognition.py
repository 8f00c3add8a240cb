"""
Recognizing places: from descriptors with positions to Recall@N
===============================================================

A mapping drive gives descriptors and positions; places are the clusters of its
positions. :func:`~sklearn_acil.make_place_recognizer` learns the drive as it streams
in, with a state that does not grow with the frames, and
:class:`~baselines.KNNRetrieval`, the baseline a place-recognition reviewer runs
first, stores every frame. Both are asked where each frame of a later drive was
taken: a query is a hit at N when one of its N best answers lies within 25 m of it
(:func:`~sklearn_acil.metrics.recall_at_n`). A classifier's answers are places, each
at its centroid (:func:`~sklearn_acil.metrics.place_centroids`); retrieval's are the
stored frames, each at its own position.
"""

# %%
# Stream the mapping drive
# ------------------------
import matplotlib.pyplot as plt
import numpy as np

from baselines import KNNRetrieval
from sklearn_acil import SessionAligner, make_incremental_pipeline, make_place_recognizer
from sklearn_acil.datasets import make_lifelong_vpr
from sklearn_acil.metrics import place_centroids, recall_at_n

data = make_lifelong_vpr(preset="small", random_state=0)
frame, X = data.frame, np.asarray(data.data)
xy, place = frame[["x", "y"]].to_numpy(), frame["place"].to_numpy()
mapping = ((frame["session"] == data.train_session) & (frame["split"] == "train")).to_numpy()
labels, centroids = place_centroids(xy[mapping], place[mapping])

recognizer = make_place_recognizer()
retrieval = make_incremental_pipeline(SessionAligner(), KNNRetrieval(n_neighbors=1))
for stretch in np.array_split(labels, 5):  # five stretches of newly explored route
    rows = mapping & np.isin(place, stretch)
    recognizer.partial_fit(X[rows], place[rows], classes=labels)
    retrieval.partial_fit(X[rows], place[rows], classes=labels)
# retrieval stores the frames in the order they were streamed: stretch by stretch
streamed = np.concatenate([np.flatnonzero(mapping & np.isin(place, s)) for s in np.array_split(labels, 5)])
frame_xy = xy[streamed]

# %%
# Ask both where each later frame was taken
# -----------------------------------------
# Each later drive is one call, its frames in time order; the pipelines' first step
# maps the drive onto the mapping drive's moments.
N = (1, 5, 10)
recalls = {"make_place_recognizer": [], "kNN retrieval": []}
for session in data.test_sessions:
    rows = np.flatnonzero(((frame["session"] == session) & (frame["split"] == "test")).to_numpy())
    rows = rows[np.argsort(frame["timestamp"].to_numpy()[rows], kind="stable")]
    best = recognizer.classes_[np.argsort(-recognizer.decision_function(X[rows]), axis=1)[:, : max(N)]]
    places = centroids[np.searchsorted(labels, best)]
    recalls["make_place_recognizer"].append(recall_at_n(xy[rows], places, n=N, radius=25.0))
    aligned = retrieval[0].transform(X[rows])
    _, nearest = retrieval[-1].kneighbors(aligned, n_neighbors=max(N))
    recalls["kNN retrieval"].append(recall_at_n(xy[rows], frame_xy[nearest], n=N, radius=25.0))

for name, per_session in recalls.items():
    print(name, {n: round(float(np.mean([r[n] for r in per_session])), 3) for n in N})

# %%
# Recall@N, mean over the later drives
# ------------------------------------
fig, ax = plt.subplots(figsize=(5, 3.5))
for name, per_session in recalls.items():
    ax.plot(N, [np.mean([r[n] for r in per_session]) for n in N], marker="o", label=name)
ax.set_xlabel("N")
ax.set_ylabel("Recall@N within 25 m")
ax.set_xticks(N)
ax.legend()
fig.tight_layout()
