"""Tests of the data sets: the generated lifelong-VPR stream, feature tables, digits."""

import numpy as np
import pandas as pd
import pytest
from scipy.spatial import cKDTree
from sklearn.linear_model import RidgeClassifier
from sklearn.preprocessing import normalize
from sklearn.utils import Bunch

from sklearn_acil import SpatialQuantizer
from sklearn_acil.datasets import load_digits_stream, load_feature_table, make_lifelong_vpr, save_feature_table

NCLT_SESSIONS = [
    "20120115",
    "20120219",
    "20120331",
    "20120804",
    "20121028",
    "20121104",
    "20121201",
    "20130223",
    "20130405",
]
META = ["session", "split", "timestamp", "x", "y", "heading", "place"]


@pytest.fixture(scope="module")
def small():
    return make_lifelong_vpr(preset="small", random_state=0)


@pytest.fixture(scope="module")
def default():
    return make_lifelong_vpr()


def _rows(bunch, session, split):
    frame = bunch.frame
    return ((frame["session"] == session) & (frame["split"] == split)).to_numpy()


def _joint_ridge_accuracies(bunch):
    """Accuracy per test session of ridge regression on all L2-normalized training rows."""
    train = _rows(bunch, bunch.train_session, "train")
    clf = RidgeClassifier(alpha=0.1).fit(normalize(bunch.data[train]), bunch.target[train])
    return {
        s: clf.score(normalize(bunch.data[_rows(bunch, s, "test")]), bunch.target[_rows(bunch, s, "test")])
        for s in bunch.test_sessions
    }


def _first_visits(bunch):
    """Time of the first nominal frame of each place, in label order."""
    nominal = bunch.frame[bunch.frame["session"] == bunch.train_session]
    return nominal.groupby("place")["timestamp"].min().sort_index()


# --- the generated stream: layout -------------------------------------------------


def test_bunch_layout_and_schema(small):
    assert isinstance(small, Bunch)
    frame = small.frame
    assert list(frame.columns[:7]) == META
    assert list(frame.columns[7:]) == [f"f{i:04d}" for i in range(128)] == small.feature_names
    assert frame["timestamp"].dtype == np.int64 and frame["place"].dtype == np.int64
    assert all(frame[c].dtype == np.float32 for c in small.feature_names)
    assert small.data.dtype == np.float32 and small.data.shape == (len(frame), 128)
    np.testing.assert_array_equal(small.data, frame[small.feature_names].to_numpy())
    np.testing.assert_array_equal(small.target, frame["place"].to_numpy())
    assert set(frame["split"]) == {"train", "test"}
    assert small.train_session == "20120331"
    assert small.test_sessions == NCLT_SESSIONS
    assert list(pd.unique(frame["session"])) == NCLT_SESSIONS
    assert np.all(np.abs(frame["heading"]) <= np.pi)
    assert "20120331" in small.DESCR


def test_sizes_follow_the_preset_and_parameters(small):
    assert _rows(small, "20120331", "train").sum() == 1200
    for session in NCLT_SESSIONS:
        assert _rows(small, session, "test").sum() == 150
    assert not (small.frame["split"] == "train")[small.frame["session"] != "20120331"].any()
    custom = make_lifelong_vpr(
        preset="small", n_places=12, n_tasks=3, n_features=40, n_train=500, n_test=60, random_state=1
    )
    assert custom.data.shape == (500 + 9 * 60, 40)
    assert custom.target_names.tolist() == list(range(12))
    assert [t.tolist() for t in custom.task_classes] == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]


def test_deterministic_by_random_state(small):
    again = make_lifelong_vpr(preset="small", random_state=0)
    pd.testing.assert_frame_equal(small.frame, again.frame)
    other = make_lifelong_vpr(preset="small", random_state=1)
    assert not np.allclose(small.data[:100], other.data[:100])
    same_state = make_lifelong_vpr(preset="small", random_state=np.random.RandomState(5))
    pd.testing.assert_frame_equal(same_state.frame, make_lifelong_vpr(preset="small", random_state=5).frame)


@pytest.mark.parametrize(
    "params, message",
    [
        ({"preset": "huge"}, "preset"),
        ({"n_places": 1}, "n_places"),
        ({"frame_rate": 0.0}, "frame_rate"),
        ({"domain_shift": -1.0}, "domain_shift"),
        ({"preset": "small", "n_tasks": 30}, "n_tasks"),
        ({"preset": "small", "n_train": 10}, "n_train"),
    ],
)
def test_invalid_parameters(params, message):
    with pytest.raises(ValueError, match=message):
        make_lifelong_vpr(**params)


# --- places and tasks ----------------------------------------------------------------


def test_places_come_from_the_quantizer_on_nominal_positions(small):
    quantizer = small.quantizer
    assert isinstance(quantizer, SpatialQuantizer) and quantizer.n_places_ == 20
    positions = small.frame[["x", "y"]].to_numpy()
    np.testing.assert_array_equal(quantizer.transform(positions)[:, 0], small.target)


def test_places_are_numbered_by_first_visit(default):
    first = _first_visits(default)
    assert first.index.tolist() == list(range(100))
    assert first.is_monotonic_increasing


def test_tasks_are_consecutive_stretches_of_new_route(default):
    first = _first_visits(default)
    assert len(default.task_classes) == 10
    bounds = [(first[t].min(), first[t].max()) for t in default.task_classes]
    for (_, end), (start, _) in zip(bounds[:-1], bounds[1:]):
        assert end < start
    np.testing.assert_array_equal(np.concatenate(default.task_classes), np.arange(100))


def test_task_and_class_sizes_are_uneven_around_1500(default):
    train = _rows(default, "20120331", "train")
    sizes = np.array([np.isin(default.target[train], t).sum() for t in default.task_classes])
    assert sizes.sum() == 15000
    assert np.all((sizes > 700) & (sizes < 3000))
    counts = np.bincount(default.target[train])
    assert counts.min() > 0 and counts.max() > 3 * counts.min()


def test_nominal_test_rows_are_frames_not_used_for_training(default):
    nominal = default.frame[default.frame["session"] == "20120331"]
    assert nominal["timestamp"].is_unique
    assert (nominal["split"] == "test").sum() == 1000
    # Every place keeps training frames; held-out frames come in blocks of 5 s.
    train_places = set(nominal.loc[nominal["split"] == "train", "place"])
    assert train_places == set(range(100))
    held = (nominal["split"] == "test").to_numpy().astype(int)
    assert np.sum(np.diff(held) == 1) <= 1000 / 25 + 1


# --- the route -------------------------------------------------------------------------


def test_route_has_a_realistic_frame_rate_speed_changes_and_stops(default):
    nominal = default.frame[default.frame["session"] == "20120331"]
    dt = np.diff(nominal["timestamp"].to_numpy()) / 1e6
    np.testing.assert_allclose(dt, 0.2, atol=1e-6)
    # Speed over 1 s windows, from the GPS-like positions.
    xy = nominal[["x", "y"]].to_numpy()
    speed = np.linalg.norm(xy[5:] - xy[:-5], axis=1) / 1.0
    assert 0.8 < np.median(speed) < 1.6
    assert np.percentile(speed, 99.5) < 2.5
    assert np.mean(speed < 0.15) > 0.01
    assert speed[speed > 0.3].std() > 0.15
    # The campus is a few hundred metres across and the drive a few kilometres.
    extent = xy.max(axis=0) - xy.min(axis=0)
    assert np.all(extent > 200) and np.all(extent < 1000)
    assert 2000 < np.sum(np.linalg.norm(np.diff(xy[::25], axis=0), axis=1)) < 6000


def test_heading_follows_the_direction_of_travel(default):
    nominal = default.frame[default.frame["session"] == "20120331"]
    xy = nominal[["x", "y"]].to_numpy()
    step = xy[10:] - xy[:-10]
    moving = np.linalg.norm(step, axis=1) > 1.5
    travel = np.arctan2(step[moving, 1], step[moving, 0])
    heading = nominal["heading"].to_numpy()[5:-5][moving]
    error = np.abs(np.angle(np.exp(1j * (travel - heading))))
    assert np.median(error) < np.deg2rad(10)


def test_route_closes_loops_and_drives_branches_out_and_back(default):
    nominal = default.frame[default.frame["session"] == "20120331"]
    place = nominal["place"].to_numpy()
    # A revisit: the drive leaves a place and comes back to it later.
    visits = np.array([np.sum(np.diff(np.flatnonzero(place == p)) > 25) for p in range(100)])
    assert np.sum(visits >= 1) >= 10
    # Out and back: places seen from opposite headings.
    heading = nominal["heading"].to_numpy()
    opposite = 0
    for p in range(100):
        h = heading[place == p]
        spread = np.abs(np.angle(np.exp(1j * (h[:, None] - h[None, :]))))
        opposite += spread.max() > np.deg2rad(150)
    assert opposite >= 10


# --- the descriptors -------------------------------------------------------------------


def test_neighbouring_places_look_alike(default):
    train = _rows(default, "20120331", "train")
    X, y = normalize(default.data[train]), default.target[train]
    means = normalize(np.vstack([X[y == p].mean(axis=0) for p in range(100)]))
    similarity = means @ means.T
    centres = default.quantizer.cluster_centers_
    distance = np.linalg.norm(centres[:, None] - centres[None], axis=2)
    near = (distance > 0) & (distance < 40)
    far = distance > 150
    assert similarity[near].mean() > similarity[far].mean() + 0.05


def test_one_place_varies_with_viewpoint(default):
    nominal = default.frame[default.frame["session"] == "20120331"]
    X = normalize(nominal[default.feature_names].to_numpy())
    xy = nominal[["x", "y"]].to_numpy()
    heading = nominal["heading"].to_numpy()
    pairs = cKDTree(xy).query_pairs(3.0, output_type="ndarray")
    i, j = pairs[np.random.default_rng(0).choice(len(pairs), 20000, replace=False)].T
    turn = np.abs(np.angle(np.exp(1j * (heading[i] - heading[j]))))
    cosine = np.sum(X[i] * X[j], axis=1)
    same_view = turn < np.deg2rad(20)
    other_view = turn > np.deg2rad(120)
    assert same_view.sum() > 100 and other_view.sum() > 20
    assert cosine[same_view].mean() > cosine[other_view].mean() + 0.1


def test_each_session_has_its_own_shift(small):
    nominal = small.data[_rows(small, "20120331", "train")]
    means = {s: small.data[_rows(small, s, "test")].mean(axis=0) for s in small.test_sessions}
    gaps = {s: np.linalg.norm(means[s] - nominal.mean(axis=0)) for s in small.test_sessions}
    shifted = [s for s in small.test_sessions if s != "20120331"]
    assert all(gaps[s] > 3 * gaps["20120331"] for s in shifted)
    # The offsets differ from one session to the next.
    offsets = normalize(np.vstack([means[s] - nominal.mean(axis=0) for s in shifted]))
    cosine = offsets @ offsets.T
    assert np.max(cosine[~np.eye(len(shifted), dtype=bool)]) < 0.9


# --- difficulty, measured ---------------------------------------------------------------


def test_default_difficulty_joint_ridge_between_chance_and_nominal(default):
    accuracy = _joint_ridge_accuracies(default)
    nominal = accuracy.pop("20120331")
    shifted = np.array(list(accuracy.values()))
    assert nominal > 0.65
    assert np.all(shifted > 0.1) and np.all(shifted < nominal - 0.1)
    assert 0.25 < shifted.mean() < 0.6


def test_small_difficulty_joint_ridge_between_chance_and_nominal(small):
    accuracy = _joint_ridge_accuracies(small)
    nominal = accuracy.pop("20120331")
    shifted = np.array(list(accuracy.values()))
    chance = 1 / 20
    assert np.all(shifted > chance) and shifted.mean() > 3 * chance
    assert np.all(shifted < 0.9) and np.all(shifted < nominal)
    assert shifted.mean() < nominal - 0.2


def test_no_per_channel_affine_map_undoes_the_shift(small):
    """Standardizing each session to the nominal moments helps, but far from fully."""
    train = _rows(small, "20120331", "train")
    X_train = small.data[train].astype(np.float64)
    clf = RidgeClassifier(alpha=0.1).fit(normalize(X_train), small.target[train])
    mean, std = X_train.mean(axis=0), X_train.std(axis=0) + 1e-6
    held_out = _rows(small, "20120331", "test")
    nominal = clf.score(normalize(small.data[held_out]), small.target[held_out])
    for session in small.test_sessions:
        if session == "20120331":
            continue
        X = small.data[_rows(small, session, "test")].astype(np.float64)
        aligned = (X - X.mean(axis=0)) / (X.std(axis=0) + 1e-6) * std + mean
        assert clf.score(normalize(aligned), small.target[_rows(small, session, "test")]) < nominal - 0.05


def test_the_difficulty_comes_from_the_session_shifts():
    unshifted = _joint_ridge_accuracies(make_lifelong_vpr(preset="small", domain_shift=0.0, random_state=0))
    nominal = unshifted.pop("20120331")
    assert np.mean(list(unshifted.values())) > nominal - 0.1


# --- feature tables -----------------------------------------------------------------------


@pytest.mark.parametrize("suffix", [".parquet", ".csv", ".npz"])
def test_feature_table_round_trip(small, tmp_path, suffix):
    path = tmp_path / f"features{suffix}"
    save_feature_table(small, path)
    loaded = load_feature_table(path, n_tasks=small.n_tasks)
    pd.testing.assert_frame_equal(loaded.frame, small.frame, check_dtype=True)
    np.testing.assert_array_equal(loaded.data, small.data)
    np.testing.assert_array_equal(loaded.target, small.target)
    assert loaded.train_session == "20120331"
    assert loaded.test_sessions == NCLT_SESSIONS
    assert [t.tolist() for t in loaded.task_classes] == [t.tolist() for t in small.task_classes]
    assert loaded.quantizer is None


def test_feature_table_without_place_is_quantized(small, tmp_path):
    path = tmp_path / "features.parquet"
    save_feature_table(small.frame.drop(columns="place"), path)
    loaded = load_feature_table(path, n_places=20, n_tasks=5)
    assert isinstance(loaded.quantizer, SpatialQuantizer)
    nominal = loaded.frame[loaded.frame["session"] == "20120331"]
    first = nominal.groupby("place")["timestamp"].min().sort_index()
    assert first.index.tolist() == list(range(20)) and first.is_monotonic_increasing
    # The same positions make nearly the same places as the generator's own quantizer.
    from sklearn.metrics import adjusted_rand_score

    assert adjusted_rand_score(small.target, loaded.target) > 0.7


@pytest.mark.parametrize("suffix", [".parquet", ".csv", ".npz"])
def test_feature_table_with_string_places_and_no_positions(small, tmp_path, suffix):
    frame = small.frame.drop(columns=["x", "y", "heading"])
    frame["place"] = "p" + frame["place"].map("{:03d}".format)
    path = tmp_path / f"features{suffix}"
    save_feature_table(frame, path)
    loaded = load_feature_table(path, n_tasks=small.n_tasks)
    assert not loaded.has_positions and loaded.quantizer is None
    assert loaded.target.dtype == object
    np.testing.assert_array_equal(loaded.target, frame["place"].to_numpy())
    # Label order is the same (zero-padded names), so the tasks hold the same places.
    assert [[int(p[1:]) for p in t] for t in loaded.task_classes] == [t.tolist() for t in small.task_classes]
    assert load_feature_table(tmp_path / f"features{suffix}", n_tasks=2).has_positions is False
    save_feature_table(small, path)
    assert load_feature_table(path, n_tasks=2).has_positions


def test_feature_table_session_choice(small, tmp_path):
    path = tmp_path / "features.npz"
    save_feature_table(small, path)
    loaded = load_feature_table(path, train_session="20120331", test_sessions=["20130405", "20120115"], n_tasks=2)
    assert loaded.test_sessions == ["20130405", "20120115"] and len(loaded.task_classes) == 2


def _write(frame, path):
    if path.suffix == ".csv":
        frame.to_csv(path, index=False)
    else:
        frame.to_parquet(path, index=False)
    return path


@pytest.fixture
def table(small):
    """A few hundred rows of the small stream: training rows and two test sessions."""
    frame = small.frame
    keep = (frame["session"] == "20120331") | frame["session"].isin(["20120115", "20130405"])
    return frame[keep].reset_index(drop=True)


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
@pytest.mark.parametrize(
    "corrupt, message",
    [
        (lambda f: f.drop(columns=["heading", "timestamp"]), r"missing required columns \['timestamp'\]"),
        (lambda f: f.drop(columns=["place", "heading", "timestamp"]),
         r"missing required columns \['timestamp', 'heading'\].*optional when place is given"),
        (lambda f: f.drop(columns=["y"]), "column 'x' without 'y'"),
        (lambda f: f.drop(columns=[c for c in f.columns if c.startswith("f")]), "no feature columns"),
        (lambda f: f.drop(columns=["f0005", "f0010"]), "inconsistent feature columns.*missing"),
        (lambda f: f.rename(columns={"f0127": "f3"}), "inconsistent feature columns, several columns name one"),
        (lambda f: f.assign(**{f"f{i:04d}": np.where(f.index < 40, np.nan, f[f"f{i:04d}"]) for i in range(64, 128)}),
         "mixed feature dimensions: 40 rows have 64, .* rows have 128"),
        (lambda f: f.assign(f0007=np.where(f.index == 3, np.nan, f["f0007"])), "1 rows contain NaN"),
        (lambda f: f.assign(f0002="bright"), r"non-numeric feature columns: f0002"),
        (lambda f: f.assign(split="test"), "no training session"),
        (lambda f: f.assign(split=np.where(f["session"] == "20120115", "train", f["split"])),
         "training rows come from several sessions"),
        (lambda f: f.assign(split=np.where(f.index == 0, "validation", f["split"])), "unknown split values"),
        (lambda f: f.assign(place=np.where(f.index == 0, 0.5, f["place"])), "integer or string labels.*fractional"),
        (lambda f: f.assign(place=np.where(f.index == 0, None, f["place"])), "1 rows have no place label"),
        (lambda f: f.iloc[:0], "no rows"),
    ],
    ids=[
        "missing-columns",
        "no-place-no-positions",
        "x-without-y",
        "no-features",
        "feature-gap",
        "feature-clash",
        "mixed-widths",
        "nan",
        "non-numeric",
        "no-train-session",
        "two-train-sessions",
        "bad-split",
        "fractional-place",
        "missing-place",
        "empty",
    ],
)
def test_malformed_feature_tables(table, tmp_path, suffix, corrupt, message):
    path = _write(corrupt(table), tmp_path / f"bad{suffix}")
    with pytest.raises(ValueError, match=message):
        load_feature_table(path, n_tasks=2)


def test_unknown_sessions(table, tmp_path):
    path = _write(table, tmp_path / "table.parquet")
    with pytest.raises(ValueError, match="unknown session '20991231'"):
        load_feature_table(path, train_session="20991231")
    with pytest.raises(ValueError, match=r"unknown session\(s\) \['20991231'\]"):
        load_feature_table(path, test_sessions=["20120115", "20991231"])
    with pytest.raises(ValueError, match="have no split == 'test' rows"):
        train_only = _write(table[table["split"] == "train"], tmp_path / "t.parquet")
        load_feature_table(train_only, test_sessions=["20120331"])


def test_malformed_npz_tables(table, tmp_path):
    meta = {c: table[c].to_numpy(dtype=str if c in ("session", "split") else None) for c in META}
    features = table[[c for c in table.columns if c.startswith("f")]].to_numpy()
    np.savez(tmp_path / "ragged.npz", **meta, features=np.array([features[0], features[1][:5]], dtype=object))
    with pytest.raises(ValueError, match="numbers and strings only"):
        load_feature_table(tmp_path / "ragged.npz")
    np.savez(tmp_path / "short.npz", **meta, features=features[:-3])
    with pytest.raises(ValueError, match="arrays have different lengths"):
        load_feature_table(tmp_path / "short.npz")
    np.savez(tmp_path / "both.npz", **meta, features=features, f0000=features[:, 0])
    with pytest.raises(ValueError, match="both a 'features' array and columns f0000"):
        load_feature_table(tmp_path / "both.npz")
    np.savez(tmp_path / "flat.npz", **meta, features=features.ravel())
    with pytest.raises(ValueError, match="'features' must be a 2-D array"):
        load_feature_table(tmp_path / "flat.npz")


def test_unsupported_format(table, tmp_path):
    with pytest.raises(ValueError, match="unsupported feature-table format '.xlsx'"):
        load_feature_table(tmp_path / "features.xlsx")
    with pytest.raises(ValueError, match="unsupported feature-table format"):
        save_feature_table(table, tmp_path / "features.json")


# --- digits --------------------------------------------------------------------------------


def test_digits_stream_layout_and_shifts():
    stream = load_digits_stream(random_state=0)
    frame = stream.frame
    assert list(frame.columns[:7]) == META and stream.data.shape[1] == 64
    assert stream.train_session == "clean"
    assert stream.test_sessions == ["clean", "noisy", "shifted", "gamma"]
    assert [t.tolist() for t in stream.task_classes] == [[0, 1], [2, 3], [4, 5], [6, 7], [8, 9]]
    train = _rows(stream, "clean", "train")
    assert train.sum() + _rows(stream, "clean", "test").sum() == 1797
    # Every test session holds the same held-out images.
    stamps = [frame.loc[_rows(stream, s, "test"), "timestamp"].to_numpy() for s in stream.test_sessions]
    assert all(np.array_equal(stamps[0], s) for s in stamps[1:])
    assert not np.intersect1d(stamps[0], frame.loc[train, "timestamp"]).size
    accuracy = _joint_ridge_accuracies(stream)
    assert accuracy["clean"] > 0.9
    assert accuracy["shifted"] < accuracy["noisy"] < accuracy["clean"]
    pd.testing.assert_frame_equal(frame, load_digits_stream(random_state=0).frame)


def test_digits_stream_through_a_feature_table(tmp_path):
    stream = load_digits_stream(random_state=0)
    save_feature_table(stream, tmp_path / "digits.parquet")
    loaded = load_feature_table(tmp_path / "digits.parquet", test_sessions=stream.test_sessions, n_tasks=5)
    np.testing.assert_array_equal(np.sort(loaded.target), np.sort(stream.target))
    assert loaded.train_session == "clean"
