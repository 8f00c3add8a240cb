"""The embedded lifelong-VPR stream: a generated stand-in for the paper's NCLT setting."""

from numbers import Integral, Real

import numpy as np
import pandas as pd
from sklearn.utils import check_random_state
from sklearn.utils._param_validation import Interval, StrOptions, validate_params

from .._spatial import SpatialQuantizer
from . import _route, _scene
from ._feature_table import bunch_from_frame, feature_names

__all__ = ["make_lifelong_vpr", "PRESETS"]

PRESETS = {
    "default": dict(n_places=100, n_tasks=10, n_features=1024, n_train=15000, n_test=1000, frame_rate=5.0),
    "small": dict(n_places=20, n_tasks=5, n_features=128, n_train=1200, n_test=150, frame_rate=1.0),
}

_HOLDOUT_BLOCK = 5.0  # seconds: held-out nominal frames come in blocks this long
_GPS_NOISE = 0.3  # metres, std of the reported positions around the true ones
_HEADING_WOBBLE = 0.05  # radians, std of the heading around the travel direction
_LANE_OFFSET = 1.0  # metres, std of another session's lateral offset from the nominal route
_CONSTRUCTION_RADIUS = 70.0  # metres
_CLUTTER = 0.06  # size of transient clutter (people, cars) in the latent frame
_NOISE = 0.3  # sensor noise std per feature


def _hold_out(rng, place, n_test, block):
    """Mask of nominal frames held out for testing: ``n_test`` frames in blocks of ``block``.

    Blocks are drawn at random; one is skipped when it would leave a place with less
    than half of its frames for training, so every place is learned.
    """
    n = len(place)
    total = np.bincount(place)
    left = total.copy()
    held = np.zeros(n, dtype=bool)
    n_held = 0
    for start in rng.permutation(np.arange(0, n, block)):
        if n_held >= n_test:
            break
        rows = np.arange(start, min(start + block, n))[: n_test - n_held]
        counts = np.bincount(place[rows], minlength=len(total))
        if np.any(left - counts < np.maximum(1, 0.5 * total)):
            continue
        held[rows] = True
        left -= counts
        n_held += len(rows)
    return held


def _start_utime(rng, session):
    """Session start in microseconds since the epoch: the session's date, late morning to afternoon."""
    day = np.datetime64(f"{session[:4]}-{session[4:6]}-{session[6:]}T00:00:00", "us")
    offset = np.timedelta64(int(rng.uniform(10.0, 16.0) * 3600e6), "us")
    return int((day + offset - np.datetime64(0, "us")) / np.timedelta64(1, "us"))


def _nominal_route(seeds, n_frames, frame_rate):
    """Campus, dense route, its headings and junctions, and the nominal drive covering ``n_frames`` frames."""
    campus = _route.make_campus(np.random.default_rng(seeds["campus"]))
    duration = (n_frames - 1) / frame_rate
    length = 1.5 * duration
    while True:
        # The same seeds for every attempt: a longer attempt extends the same route.
        steps = _route.explore(campus, np.random.default_rng(seeds["route"]), length)
        points, edge_ids = _route.route_polyline(campus, steps)
        theta = _route.route_headings(points)
        junctions = np.flatnonzero(np.diff(edge_ids) != 0) + 1
        knots = _route.drive(np.random.default_rng(seeds["nominal"]), theta, junctions)
        if knots[0][-1] >= duration:
            break
        length *= 1.5
    # Keep the route up to the last point the nominal drive reaches.
    last = knots[1][np.searchsorted(knots[0], duration, side="right") - 1] + 2
    stop = min(last, len(points))
    inside = knots[1] < stop
    knots = (knots[0][inside], knots[1][inside])
    return campus, points[:stop], theta[:stop], edge_ids[:stop], junctions[junctions < stop], knots


def _poses(rng, knots, points, theta, frames, frame_rate):
    """True pose and reported (GPS-like) position of the given frame indices of a drive."""
    n_frames = frames[-1] + 1
    x, y, heading = _route.sample_poses(knots, points, theta, frames / frame_rate)
    heading = heading + _route.ar1_noise(rng, n_frames, 1.5 * frame_rate, _HEADING_WOBBLE)[frames]
    gps_x = x + _route.ar1_noise(rng, n_frames, 5.0 * frame_rate, _GPS_NOISE)[frames]
    gps_y = y + _route.ar1_noise(rng, n_frames, 5.0 * frame_rate, _GPS_NOISE)[frames]
    return x, y, heading, gps_x, gps_y


@validate_params(
    {
        "preset": [StrOptions(set(PRESETS))],
        "n_places": [Interval(Integral, 2, None, closed="left"), None],
        "n_tasks": [Interval(Integral, 1, None, closed="left"), None],
        "n_features": [Interval(Integral, 1, None, closed="left"), None],
        "n_train": [Interval(Integral, 1, None, closed="left"), None],
        "n_test": [Interval(Integral, 1, None, closed="left"), None],
        "frame_rate": [Interval(Real, 0, None, closed="neither"), None],
        "domain_shift": [Interval(Real, 0, None, closed="left")],
        "random_state": ["random_state"],
    },
    prefer_skip_nested_validation=True,
)
def make_lifelong_vpr(
    preset="default",
    *,
    n_places=None,
    n_tasks=None,
    n_features=None,
    n_train=None,
    n_test=None,
    frame_rate=None,
    domain_shift=1.0,
    random_state=0,
):
    """Generate the embedded lifelong-VPR stream, a stand-in for the paper's NCLT benchmark.

    A robot drives a campus road map (about 600 m x 450 m; streets, footpaths and
    dead-end branches): the route explores new streets, closes loops through known
    ones and drives branches out and back, at a walking pace that drifts, slows in
    turns and stops now and then, seen by a forward camera at ``frame_rate`` Hz. Each
    frame has a GPS-like position (true position plus 0.3 m of correlated noise), a
    heading and a descriptor.

    Descriptors are built from landmarks standing along the streets (buildings,
    trees, poles, ground marks, and large buildings seen from afar), each with its
    own front and back embedding; a frame pools the embeddings of the landmarks in
    view, weighted by distance and by the angle off the camera axis, then a fixed
    random map gives ``n_features`` channels, plus clutter and sensor noise. So
    neighbouring places look alike and one place changes with the viewpoint.

    Sessions carry the paper's NCLT dates. The nominal session ``20120331`` is the
    training session; ``n_train`` of its frames are the training rows and
    ``n_test`` others, in 5 s blocks, are its test rows. The eight other sessions
    drive the same route (another lane offset, their own speed and stops); ``n_test``
    of their frames, drawn at random, are test rows. Each has its own season and
    light: snow hides ground marks and frosts the rest, foliage changes trees and
    hides buildings behind them, a construction zone changes from autumn 2012 on,
    transient clutter hides a few landmarks, and the camera response gets a shared
    style offset drifting with the light, per-channel gains and a saturating
    non-linearity. ``domain_shift`` scales all of these.

    Places are made by :class:`~sklearn_acil.SpatialQuantizer` (K-Means) on the
    nominal session's reported positions, numbered in the order the nominal drive
    first reaches them, so that cutting the labels into ``n_tasks`` consecutive
    ranges gives tasks that are consecutive stretches of newly explored route.
    Every session's frames are labelled with the same quantizer.

    Parameters
    ----------
    preset : {"default", "small"}, default="default"
        Sizes: ``"default"`` has 100 places, 10 tasks, 1024 features, 15,000
        training rows and 1,000 test rows per session at 5 Hz; ``"small"`` (for
        tests and quick runs) has 20 places, 5 tasks, 128 features, 1,200 training
        rows and 150 test rows per session at 1 Hz. The parameters below override it.
    n_places : int, default=None
        Number of places (classes).
    n_tasks : int, default=None
        Number of tasks the classes are cut into (``task_classes``).
    n_features : int, default=None
        Descriptor dimension.
    n_train : int, default=None
        Training rows (nominal frames used for training).
    n_test : int, default=None
        Test rows per test session.
    frame_rate : float, default=None
        Camera frame rate in Hz; with ``n_train + n_test`` it sets the length of
        the nominal drive.
    domain_shift : float, default=1.0
        Scale of every session's changes; 0 makes all sessions look like the
        nominal one (up to viewpoint, clutter and noise).
    random_state : int, RandomState instance or None, default=0
        Seeds everything; the default gives the benchmark's fixed data set.

    Returns
    -------
    bunch : :class:`~sklearn.utils.Bunch`
        With the fields

        frame : pandas.DataFrame
            One row per frame, sessions in date order and frames in time order,
            columns ``session`` (str), ``split`` ("train" or "test"),
            ``timestamp`` (int64 microseconds since the epoch, as NCLT's utime),
            ``x``, ``y`` (metres), ``heading`` (radians, in (-pi, pi]), ``place``
            (int64) and ``f0000 ..`` (float32).
        data : ndarray of shape (n_rows, n_features), float32
            The descriptors of ``frame``.
        target : ndarray of shape (n_rows,), int64
            The place of each row.
        feature_names : list of str
            ``f0000 ..``, the descriptor's columns.
        target_names : ndarray
            The place labels, ``0 .. n_places - 1``.
        train_session : str
            ``"20120331"``.
        test_sessions : list of str
            The nine test sessions, in date order.
        n_tasks : int
            Number of tasks.
        task_classes : list of ndarray
            The classes of each task, in label order.
        quantizer : SpatialQuantizer
            The fitted quantizer of the places.
        frame_rate : float
            Frames per second of the generated drives.
        has_positions : bool
            True: the frame has positions ``x``, ``y``.
        DESCR : str
            A description of the data set.

    See Also
    --------
    load_feature_table : The same layout from a user's own features.
    load_digits_stream : A small real-data stream in the same layout.

    Examples
    --------
    >>> from sklearn_acil.datasets import make_lifelong_vpr
    >>> stream = make_lifelong_vpr(preset="small", random_state=0)
    >>> stream.train_session, len(stream.test_sessions), stream.data.shape[1]
    ('20120331', 9, 128)
    >>> train = (stream.frame.split == "train").to_numpy()
    >>> int(train.sum()), stream.task_classes[0].tolist()
    (1200, [0, 1, 2, 3])
    """
    given = dict(
        n_places=n_places,
        n_tasks=n_tasks,
        n_features=n_features,
        n_train=n_train,
        n_test=n_test,
        frame_rate=frame_rate,
    )
    sizes = {**PRESETS[preset], **{k: v for k, v in given.items() if v is not None}}
    n_places, n_tasks, n_features = sizes["n_places"], sizes["n_tasks"], sizes["n_features"]
    n_train, n_test, frame_rate = sizes["n_train"], sizes["n_test"], float(sizes["frame_rate"])
    if n_train < n_places:
        raise ValueError(f"n_train ({n_train}) must be at least n_places ({n_places}).")
    if n_tasks > n_places:
        raise ValueError(f"n_tasks ({n_tasks}) must be at most n_places ({n_places}).")

    seed = check_random_state(random_state).randint(np.iinfo(np.int32).max)
    names = ["campus", "route", "nominal", "poses", "holdout", "scene", "camera", "quantizer", *_scene.SESSIONS]
    seeds = dict(zip(names, np.random.SeedSequence(seed).spawn(len(names))))

    n_nominal = n_train + n_test
    campus, points, theta, edge_ids, junctions, knots = _nominal_route(seeds, n_nominal, frame_rate)
    frames = np.arange(n_nominal)
    x, y, heading, gps_x, gps_y = _poses(np.random.default_rng(seeds["poses"]), knots, points, theta, frames, frame_rate)
    quantizer = SpatialQuantizer(
        n_places=n_places, random_state=int(np.random.default_rng(seeds["quantizer"]).integers(2**31))
    )
    quantizer.fit(np.column_stack([gps_x, gps_y]), timestamps=frames)
    place = quantizer.transform(np.column_stack([gps_x, gps_y]))[:, 0]
    held = _hold_out(
        np.random.default_rng(seeds["holdout"]), place, n_test, max(1, int(round(_HOLDOUT_BLOCK * frame_rate)))
    )

    scene_rng = np.random.default_rng(seeds["scene"])
    landmarks = _scene.make_landmarks(scene_rng, [campus.paths[e] for e in np.unique(edge_ids)])
    zone = (points[scene_rng.integers(len(points))], _CONSTRUCTION_RADIUS)
    background = _scene.unit_vector(scene_rng, _scene.LATENT_DIM)
    camera_rng = np.random.default_rng(seeds["camera"])
    camera = _scene.make_camera(camera_rng, n_features)

    columns = feature_names(n_features)
    parts = []
    for session in _scene.SESSIONS:
        rng = np.random.default_rng(seeds[session])
        condition = _scene.CONDITIONS[session]
        if session == _scene.NOMINAL:
            sx, sy, sh, rx, ry = x, y, heading, gps_x, gps_y
            times, split = frames / frame_rate, np.where(held, "test", "train")
            labels = place
            visibility, front, back = np.ones(len(landmarks.kind), np.float32), landmarks.front, landmarks.back
            response = None
        else:
            lane = _route.lateral_offset(rng, points, theta, _LANE_OFFSET)
            lane_theta = _route.route_headings(lane)
            drive = _route.drive(rng, lane_theta, junctions)
            n_frames = int(drive[0][-1] * frame_rate) + 1
            picked = np.sort(rng.choice(n_frames, size=min(n_test, n_frames), replace=False))
            sx, sy, sh, rx, ry = _poses(rng, drive, lane, lane_theta, picked, frame_rate)
            times, split = picked / frame_rate, np.full(len(picked), "test")
            labels = quantizer.transform(np.column_stack([rx, ry]))[:, 0]
            visibility, front, back = _scene.session_scene(rng, landmarks, condition, zone, domain_shift)
            response = _scene.session_response(rng, condition, n_features, len(picked), domain_shift)
        latent = _scene.render_latent(sx, sy, sh, landmarks, visibility, front, back, background)
        features = _scene.render_features(rng, latent, camera, response, _CLUTTER, _NOISE)
        meta = pd.DataFrame(
            {
                "session": session,
                "split": split,
                "timestamp": _start_utime(rng, session) + np.round(times * 1e6).astype(np.int64),
                "x": rx,
                "y": ry,
                "heading": _route.wrap_angle(sh),
                "place": labels.astype(np.int64),
            }
        )
        parts.append(pd.concat([meta, pd.DataFrame(features, columns=columns)], axis=1))
    frame = pd.concat(parts, ignore_index=True)

    counts = frame.groupby(["session", "split"]).size()
    descr = _DESCR.format(
        n_places=n_places,
        n_tasks=n_tasks,
        n_features=n_features,
        frame_rate=frame_rate,
        length=_route.STEP * (len(points) - 1),
        counts="\n".join(f"    {s} {sp:>5}: {n:6d}" for (s, sp), n in counts.items()),
    )
    return bunch_from_frame(
        frame,
        train_session=_scene.NOMINAL,
        test_sessions=list(_scene.SESSIONS),
        n_tasks=n_tasks,
        descr=descr,
        quantizer=quantizer,
        frame_rate=frame_rate,
    )


_DESCR = """\
Generated lifelong visual place recognition stream (sklearn_acil.datasets.make_lifelong_vpr)
=========================================================================================

A stand-in for the paper's NCLT benchmark: a robot's drive over a campus road map
(nominal route {length:.0f} m, camera at {frame_rate:g} Hz), {n_features}-d descriptors pooled
from landmarks in view, {n_places} places by spatial quantization of the nominal session's
GPS-like positions numbered by first visit, {n_tasks} tasks of consecutive places.
Training rows: the nominal session 20120331 (split == "train"). Test rows: held-out
nominal frames and eight other sessions with their own season, light and construction.

Rows per session and split:
{counts}
"""
