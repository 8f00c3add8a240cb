"""Feature tables: the on-disk form of a lifelong-VPR stream, and the Bunch built from it.

A feature table has one row per frame and the columns ``session``, ``split``
("train" or "test"), ``timestamp``, the descriptor ``f0000 .. f{D-1}``, and either
``place`` (the label of each frame) or the positions ``x``, ``y`` (and ``heading``)
from which places are quantized. It is stored as Parquet, CSV or NPZ.
"""

import csv
import re
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
from sklearn.utils import Bunch

from .._spatial import SpatialQuantizer

__all__ = ["load_feature_table", "save_feature_table"]

META_COLUMNS = ("session", "split", "timestamp", "x", "y", "heading")
#: Columns every table has; the positions are needed only when ``place`` is absent.
REQUIRED_COLUMNS = ("session", "split", "timestamp")
POSITION_COLUMNS = ("x", "y", "heading")
SPLITS = ("train", "test")
_FEATURE = re.compile(r"^f(\d+)$")
_SUFFIXES = {".parquet": "parquet", ".pq": "parquet", ".csv": "csv", ".npz": "npz"}


def feature_names(n_features):
    """Column names ``f0000, f0001, ...`` (at least four digits)."""
    width = max(4, len(str(n_features - 1)))
    return [f"f{i:0{width}d}" for i in range(n_features)]


def _format(path):
    fmt = _SUFFIXES.get(Path(path).suffix.lower())
    if fmt is None:
        raise ValueError(
            f"{path}: unsupported feature-table format {Path(path).suffix!r}; "
            f"use one of {sorted(_SUFFIXES)} (Parquet, CSV or NPZ)."
        )
    return fmt


def _preview(items, n=5):
    items = list(items)
    shown = ", ".join(map(str, items[:n]))
    return shown + (f", ... ({len(items)} in all)" if len(items) > n else "")


def _feature_columns(frame, source):
    """The descriptor columns in index order, after checking they form f0 .. f{D-1}."""
    indexed = [(int(m.group(1)), c) for c in frame.columns if (m := _FEATURE.match(str(c)))]
    if not indexed:
        raise ValueError(f"{source}: no feature columns; descriptors go in columns named f0000, f0001, ...")
    indices = np.array([i for i, _ in indexed])
    values, counts = np.unique(indices, return_counts=True)
    if (counts > 1).any():
        clash = [[c for i, c in indexed if i == v] for v in values[counts > 1]]
        raise ValueError(
            f"{source}: inconsistent feature columns, several columns name one feature: {_preview(clash)}."
        )
    missing = np.setdiff1d(np.arange(values.max() + 1), values)
    if missing.size:
        raise ValueError(
            f"{source}: inconsistent feature columns: {len(values)} columns up to "
            f"f{values.max()} but features {_preview(missing.tolist())} are missing."
        )
    return [c for _, c in sorted(indexed)]


def _check_features(frame, columns, source):
    non_numeric = [c for c in columns if not pd.api.types.is_numeric_dtype(frame[c]) or frame[c].dtype == bool]
    if non_numeric:
        raise ValueError(f"{source}: non-numeric feature columns: {_preview(non_numeric)}.")
    values = frame[columns].to_numpy(dtype=np.float64)
    finite = np.isfinite(values)
    if finite.all():
        _check_float32_range(values, columns, source)
        return
    # Tables of two extractions with different backbones, stacked, leave the
    # shorter descriptors padded with missing values: say so rather than "NaN".
    width = finite.sum(axis=1)
    prefix = np.all(finite == (np.arange(values.shape[1])[None, :] < width[:, None]), axis=1)
    widths, counts = np.unique(width, return_counts=True)
    if prefix.all() and len(widths) > 1 and np.isnan(values[~finite]).all():
        detail = ", ".join(f"{n} rows have {w}" for w, n in zip(widths, counts))
        raise ValueError(
            f"{source}: mixed feature dimensions: {detail} features. One table holds one descriptor size."
        )
    problems = [
        _where(mask, what, columns)
        for mask, what in ((np.isnan(values), "NaN (missing values)"), (np.isinf(values), "infinite values"))
        if mask.any()
    ]
    raise ValueError(f"{source}: the features of {'; '.join(problems)}; features must be finite numbers.")


def _where(mask, what, columns):
    """``"N rows contain WHAT (first in row r, column c)"`` for a boolean mask over the features."""
    rows = np.flatnonzero(mask.any(axis=1))
    first_column = columns[int(np.flatnonzero(mask[rows[0]])[0])]
    return f"{rows.size} rows contain {what} (first in row {int(rows[0])}, column {first_column})"


def _check_float32_range(values, columns, source):
    """Finite values beyond float32's range would silently become infinite when stored as float32."""
    limit = np.finfo(np.float32).max
    too_large = np.abs(values) > limit
    if too_large.any():
        row, col = np.argwhere(too_large)[0]
        raise ValueError(
            f"{source}: {int(too_large.any(axis=1).sum())} rows have finite feature values too large for "
            f"float32 (|x| > {limit:.3g}), e.g. {values[row, col]:.6g} in row {int(row)}, column {columns[col]}; "
            "rescale the descriptors."
        )


def _check_meta(frame, source):
    has_place = "place" in frame.columns
    # With place labels the positions only feed the metrics that measure distances;
    # without them, x and y are what the places are made from.
    required = REQUIRED_COLUMNS if has_place else META_COLUMNS
    missing = [c for c in required if c not in frame.columns]
    if missing:
        raise ValueError(
            f"{source}: missing required columns {missing}; a feature table has the columns "
            f"{', '.join(REQUIRED_COLUMNS)}, f0000, f0001, ..., and either place or the positions "
            f"{', '.join(POSITION_COLUMNS)} (the positions are optional when place is given)."
        )
    if has_place and (("x" in frame.columns) != ("y" in frame.columns)):
        given, absent = ("x", "y") if "x" in frame.columns else ("y", "x")
        raise ValueError(f"{source}: column {given!r} without {absent!r}; positions need both x and y.")
    if len(frame) == 0:
        raise ValueError(f"{source}: the table has no rows.")
    if frame["session"].isna().any():
        raise ValueError(f"{source}: {int(frame['session'].isna().sum())} rows have no session.")
    split = frame["split"].astype(str).str.strip().str.lower()
    unknown = sorted(set(split) - set(SPLITS))
    if unknown:
        raise ValueError(f"{source}: unknown split values {unknown}; split is 'train' or 'test'.")
    timestamp = frame["timestamp"]
    if not (pd.api.types.is_numeric_dtype(timestamp) or pd.api.types.is_datetime64_any_dtype(timestamp)):
        raise ValueError(f"{source}: timestamp must be numbers or datetimes; got dtype {timestamp.dtype}.")
    if timestamp.isna().any():
        raise ValueError(f"{source}: {int(timestamp.isna().sum())} rows have no timestamp.")
    for c in (c for c in POSITION_COLUMNS if c in frame.columns):
        if not pd.api.types.is_numeric_dtype(frame[c]) or frame[c].dtype == bool:
            raise ValueError(f"{source}: column {c!r} must be numeric; got dtype {frame[c].dtype}.")
    return split


def _check_place(place, source):
    """The labels as int64 when they are whole numbers, else as strings (what the estimators accept)."""
    if place.isna().any():
        raise ValueError(f"{source}: {int(place.isna().sum())} rows have no place label.")
    if place.dtype == bool:
        raise ValueError(f"{source}: column 'place' holds booleans; place labels are integers or strings.")
    if pd.api.types.is_numeric_dtype(place):
        values = place.to_numpy(dtype=np.float64)
        if not np.isfinite(values).all():
            raise ValueError(f"{source}: {int((~np.isfinite(values)).sum())} rows have an infinite place label.")
        if not np.array_equal(values, np.round(values)):
            raise ValueError(
                f"{source}: column 'place' must hold integer or string labels; it has fractional values "
                "(scikit-learn reads those as a continuous target, not as classes)."
            )
        return values.astype(np.int64)
    kinds = sorted({type(v).__name__ for v in place})
    if kinds != ["str"]:
        raise ValueError(
            f"{source}: column 'place' mixes label types ({', '.join(kinds)}); use integers or strings throughout."
        )
    return place.to_numpy(dtype=object)


def _resolve_sessions(frame, train_session, test_sessions, source):
    """The training session and the test sessions, checked against the table."""
    sessions = frame["session"]
    names = set(sessions)
    train_rows = frame["split"] == "train"
    if train_session is None:
        with_train = sorted(set(sessions[train_rows]))
        if not with_train:
            raise ValueError(f"{source}: no training session: no row has split == 'train'.")
        if len(with_train) > 1:
            raise ValueError(
                f"{source}: training rows come from several sessions {with_train}; "
                "pass train_session= to choose the nominal one."
            )
        train_session = with_train[0]
    else:
        train_session = str(train_session)
        if train_session not in names:
            raise ValueError(f"{source}: unknown session {train_session!r}; the table has sessions {sorted(names)}.")
        if not (train_rows & (sessions == train_session)).any():
            raise ValueError(f"{source}: no training session: session {train_session!r} has no split == 'train' rows.")
    test_rows = frame["split"] == "test"
    if test_sessions is None:
        test_sessions = sorted(set(sessions[test_rows]))
    else:
        test_sessions = [str(s) for s in test_sessions]
        unknown = [s for s in test_sessions if s not in names]
        if unknown:
            raise ValueError(f"{source}: unknown session(s) {unknown}; the table has sessions {sorted(names)}.")
        empty = [s for s in test_sessions if not (test_rows & (sessions == s)).any()]
        if empty:
            raise ValueError(f"{source}: test session(s) {empty} have no split == 'test' rows.")
    if not test_sessions:
        raise ValueError(f"{source}: no test session: no row has split == 'test'.")
    return train_session, list(test_sessions)


def bunch_from_frame(frame, *, train_session, test_sessions, n_tasks, descr, source=None, **extra):
    """The Bunch of a checked frame (``place`` present, features float32); ``source`` prefixes errors."""
    columns = sorted((c for c in frame.columns if _FEATURE.match(str(c))), key=lambda c: int(c[1:]))
    data = frame[columns].to_numpy(dtype=np.float32)
    place = frame["place"]
    target = place.to_numpy(dtype=np.int64 if pd.api.types.is_numeric_dtype(place) else object)
    train = ((frame["session"] == train_session) & (frame["split"] == "train")).to_numpy()
    classes = np.unique(target[train])
    if not 1 <= n_tasks <= classes.size:
        raise ValueError(
            ("" if source is None else f"{source}: ")
            + f"n_tasks must be between 1 and the number of training classes ({classes.size}); got {n_tasks}."
        )
    return Bunch(
        frame=frame,
        data=data,
        target=target,
        feature_names=columns,
        target_names=classes,
        train_session=train_session,
        test_sessions=list(test_sessions),
        n_tasks=n_tasks,
        task_classes=[np.asarray(t) for t in np.array_split(classes, n_tasks)],
        has_positions=all(c in frame.columns for c in ("x", "y")),
        DESCR=descr,
        **extra,
    )


_NPY_MAGIC = b"\x93NUMPY"


def _duplicates(names):
    seen, repeated = set(), []
    for name in names:
        if name in seen and name not in repeated:
            repeated.append(name)
        seen.add(name)
    return repeated


def _refuse_duplicates(names, source):
    repeated = _duplicates(str(name) for name in names)
    if repeated:
        raise ValueError(
            f"{source}: duplicate column names {_preview(repeated)}; every column of a feature table "
            "has its own name (a repeated feature column would otherwise be dropped or shadow the other)."
        )


def _check_file(path):
    """The path as a Path after checking that it is a non-empty regular file."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: file not found.")
    if not path.is_file():
        raise ValueError(f"{path}: not a file (a feature table is one .parquet, .csv or .npz file).")
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: the file is empty (0 bytes).")
    return path


def _read_parquet(path):
    source = str(path)
    try:
        import pyarrow.parquet as pq
    except ImportError:  # pandas' own error names the missing engine
        return pd.read_parquet(path)
    try:
        # The schema first: pyarrow refuses a table with repeated names only deep
        # inside the pandas conversion, with a message that does not say which file.
        _refuse_duplicates(pq.read_schema(path).names, source)
        return pq.read_table(path).to_pandas()
    except (OSError, ArithmeticError, TypeError, NotImplementedError) as exc:  # pyarrow's ArrowInvalid is a ValueError
        raise ValueError(f"{source}: not a readable Parquet file ({type(exc).__name__}: {exc}).") from exc
    except ValueError as exc:
        if str(exc).startswith(source):
            raise
        raise ValueError(f"{source}: not a readable Parquet file ({exc}).") from exc


def _read_csv(path):
    source = str(path)
    try:
        with open(path, newline="", encoding="utf-8") as handle:
            header = next(csv.reader(handle), [])
        # pandas renames a repeated column ("f0001.1") and the feature check would then drop it.
        _refuse_duplicates([name.strip() for name in header], source)
        # Session names such as 20120331 stay strings, not integers.
        return pd.read_csv(path, dtype={"session": str, "split": str})
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"{source}: not a UTF-8 text CSV file (byte {exc.object[exc.start]:#04x} at offset {exc.start} "
            "cannot be decoded); is it a binary file with a .csv name?"
        ) from exc
    except (pd.errors.EmptyDataError, pd.errors.ParserError, csv.Error) as exc:
        raise ValueError(f"{source}: not a readable CSV file ({exc}).") from exc


def _read_npz(path):
    source = str(path)
    with open(path, "rb") as handle:
        head = handle.read(len(_NPY_MAGIC))
    if head == _NPY_MAGIC:
        raise ValueError(
            f"{source}: a single .npy array, not an NPZ archive; an NPZ feature table holds one array per "
            "column (write it with save_feature_table or numpy.savez)."
        )
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{source}: not an NPZ archive (a zip of .npy arrays, as numpy.savez writes).")
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {key: archive[key] for key in archive.files}
    except (zipfile.BadZipFile, EOFError, OSError) as exc:
        raise ValueError(f"{source}: a damaged NPZ archive ({type(exc).__name__}: {exc}).") from exc
    except ValueError as exc:
        raise ValueError(
            f"{source}: cannot read an array ({exc}); an NPZ feature table holds numbers and strings only, "
            "with one 2-D 'features' array or one 1-D array per feature column."
        ) from exc
    columns = {}
    features = arrays.pop("features", None)
    if features is not None:
        if features.ndim != 2:
            raise ValueError(
                f"{source}: 'features' must be a 2-D array (rows x features); got shape {features.shape}."
            )
        clash = [k for k in arrays if _FEATURE.match(k)]
        if clash:
            raise ValueError(
                f"{source}: inconsistent feature columns: both a 'features' array and columns {_preview(clash)}."
            )
        columns.update(zip(feature_names(features.shape[1]), features.T))
    for key, value in arrays.items():
        if value.ndim != 1:
            raise ValueError(f"{source}: array {key!r} must be 1-D (one value per row); got shape {value.shape}.")
        columns[key] = value
    lengths = {k: len(v) for k, v in columns.items()}
    if len(set(lengths.values())) > 1:
        counts = {}
        for k, n in lengths.items():
            counts.setdefault(n, []).append(k)
        detail = "; ".join(f"{n} rows: {_preview(keys, 3)}" for n, keys in sorted(counts.items()))
        raise ValueError(f"{source}: arrays have different lengths ({detail}).")
    return pd.DataFrame(columns)


def read_table(path):
    """Read a feature table file into a DataFrame, checking only that it is a readable table.

    Raises ``FileNotFoundError`` for a missing file and ``ValueError``, naming the
    file, for an empty, unreadable or corrupt one or repeated column names.
    """
    fmt = _format(path)
    path = _check_file(path)
    frame = {"parquet": _read_parquet, "csv": _read_csv, "npz": _read_npz}[fmt](path)
    _refuse_duplicates(frame.columns, str(path))
    return frame


def check_frame(frame, source, *, train_session=None, test_sessions=None, quantizer=None):
    """Validate a feature-table frame and return it in canonical form with its sessions.

    Canonical form: string sessions, lower-case splits, places as int64 (whole
    numbers) or strings (quantized with ``quantizer`` fitted on the training
    session's positions when the table has none), float32 features, rows ordered by
    session and timestamp.
    """
    split = _check_meta(frame, source)
    columns = _feature_columns(frame, source)
    _check_features(frame, columns, source)
    frame = frame.copy()
    frame["session"] = frame["session"].astype(str)
    frame["split"] = split
    train_session, test_sessions = _resolve_sessions(frame, train_session, test_sessions, source)
    if "place" in frame.columns:
        frame["place"] = _check_place(frame["place"], source)
    else:
        positions = frame[["x", "y"]].to_numpy(dtype=np.float64)
        if not np.isfinite(positions).all():
            raise ValueError(f"{source}: x and y must be finite to quantize places (the table has no place column).")
        nominal = (frame["session"] == train_session).to_numpy()
        quantizer.fit(positions[nominal], timestamps=frame["timestamp"].to_numpy()[nominal])
        frame["place"] = quantizer.transform(positions)[:, 0]
    frame[columns] = frame[columns].astype(np.float32)
    meta = [c for c in (*META_COLUMNS, "place") if c in frame.columns]
    others = [c for c in frame.columns if c not in meta and c not in columns]
    frame = frame[meta + others + columns].sort_values(["session", "timestamp"], kind="stable")
    return frame.reset_index(drop=True), train_session, test_sessions


def load_feature_table(
    path, *, train_session=None, test_sessions=None, n_tasks=10, n_places=100, method="kmeans", random_state=0
):
    """Load a user's feature table (Parquet, CSV or NPZ) as a lifelong-VPR Bunch.

    The table has one row per frame and the columns ``session``, ``split``
    ("train" or "test"), ``timestamp``, the descriptor ``f0000 .. f{D-1}``, and
    ``place`` or the positions ``x``, ``y``, ``heading``. ``place`` holds any
    class labels the estimators accept: integers or strings. Without ``place``,
    places are made by :class:`~sklearn_acil.SpatialQuantizer` fitted on the
    training session's positions (numbered by first visit in timestamp order) and
    applied to every row. With ``place``, the positions are optional; without
    them the Bunch says so (``has_positions=False``) and the metrics that measure
    distances between positions cannot be computed.
    The stream it gives is the training session's ``split == "train"`` rows, cut into
    ``n_tasks`` tasks in label order, and each test session's ``split == "test"``
    rows.

    Parameters
    ----------
    path : str or path-like
        A ``.parquet`` (or ``.pq``), ``.csv`` or ``.npz`` file. An NPZ file holds one
        1-D array per column, or the metadata columns and one 2-D ``features`` array;
        :func:`save_feature_table` writes that form.
    train_session : str, default=None
        The nominal session whose ``split == "train"`` rows are learned. ``None``
        takes the only session that has training rows.
    test_sessions : list of str, default=None
        Sessions evaluated, in report order. ``None`` takes every session with
        ``split == "test"`` rows, sorted by name.
    n_tasks : int, default=10
        Number of tasks the training classes are cut into (``task_classes``).
    n_places : int, default=100
        Places made when the table has no ``place`` column.
    method : {"kmeans", "grid"}, default="kmeans"
        Quantization method when the table has no ``place`` column.
    random_state : int, RandomState instance or None, default=0
        Seeds the quantizer.

    Returns
    -------
    bunch : :class:`~sklearn.utils.Bunch`
        ``frame`` (the table, rows ordered by session and timestamp, features
        float32), ``data`` (n_rows, D) float32, ``target`` (place of each row),
        ``feature_names``, ``target_names`` (training classes), ``train_session``,
        ``test_sessions``, ``n_tasks``, ``task_classes``, ``quantizer`` (the fitted
        quantizer, or None when the table had places), ``has_positions`` (whether
        the table has ``x`` and ``y``) and ``DESCR``.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    ValueError
        Every message starts with the path. For an unsupported format; a file that
        is empty, not a file of its format (random bytes, a ``.npy`` array named
        ``.npz``, a binary file named ``.csv``) or damaged; repeated column names
        (an error rather than a silent drop of the copy); a malformed table:
        missing columns (the positions when there is no ``place``), feature
        columns that skip an index, mixed feature dimensions, non-numeric values,
        NaN or infinite values, finite values too large for float32 (told apart
        from infinite ones), missing, fractional or mixed-type place labels,
        unknown split values, no
        training session, several training sessions without ``train_session``, an
        unknown session, more tasks than training classes.

    See Also
    --------
    save_feature_table : Write a frame or Bunch in one of these formats.
    make_lifelong_vpr : The generated stream with the same layout.

    Examples
    --------
    >>> import tempfile, os
    >>> from sklearn_acil.datasets import make_lifelong_vpr, save_feature_table, load_feature_table
    >>> stream = make_lifelong_vpr(preset="small", random_state=0)
    >>> path = os.path.join(tempfile.mkdtemp(), "features.npz")
    >>> save_feature_table(stream, path)
    >>> loaded = load_feature_table(path, n_tasks=stream.n_tasks)
    >>> loaded.train_session, loaded.data.shape == stream.data.shape
    ('20120331', True)

    Places named by strings, and no positions:

    >>> frame = stream.frame.drop(columns=["x", "y", "heading"])
    >>> frame["place"] = "place-" + frame["place"].astype(str)
    >>> save_feature_table(frame, path)
    >>> named = load_feature_table(path, n_tasks=stream.n_tasks)
    >>> named.target[:2].tolist(), named.has_positions
    (['place-0', 'place-0'], False)
    """
    source = str(path)
    quantizer = SpatialQuantizer(method=method, n_places=n_places, random_state=random_state)
    frame = read_table(path)
    frame, train_session, test_sessions = check_frame(
        frame, source, train_session=train_session, test_sessions=test_sessions, quantizer=quantizer
    )
    fitted = quantizer if hasattr(quantizer, "n_places_") else None
    n_rows = {s: int((frame["session"] == s).sum()) for s in sorted(set(frame["session"]))}
    descr = (
        f"Feature table {source}: {len(frame)} frames, "
        f"{sum(bool(_FEATURE.match(str(c))) for c in frame.columns)} features; "
        f"training session {train_session}; test sessions {', '.join(test_sessions)}; rows per session {n_rows}."
        + (f" Places quantized by {fitted!r} on the training session." if fitted is not None else "")
    )
    return bunch_from_frame(
        frame,
        train_session=train_session,
        test_sessions=test_sessions,
        n_tasks=n_tasks,
        descr=descr,
        source=source,
        quantizer=fitted,
    )


def save_feature_table(table, path, *, features=None):
    """Write a feature table (a frame, or a Bunch with ``frame``) as Parquet, CSV or NPZ.

    The format follows the suffix of ``path``. NPZ stores the metadata columns as
    1-D arrays and the descriptor as one 2-D float32 ``features`` array.

    Parameters
    ----------
    table : pandas.DataFrame or Bunch
        A feature-table frame, or a Bunch from :func:`make_lifelong_vpr` or
        :func:`load_feature_table`. With ``features``, the metadata columns only.
    path : str or path-like
        Destination, ending in ``.parquet``, ``.pq``, ``.csv`` or ``.npz``.
    features : array-like of shape (n_rows, n_features), default=None
        The descriptors, one row per row of ``table``, written as the columns
        ``f0000, f0001, ...`` after the metadata (what a feature extractor has:
        metadata in a frame, descriptors in an array). None: ``table`` already
        holds the feature columns.

    Examples
    --------
    >>> import tempfile, os
    >>> from sklearn_acil.datasets import make_lifelong_vpr, save_feature_table
    >>> stream = make_lifelong_vpr(preset="small", random_state=0)
    >>> save_feature_table(stream, os.path.join(tempfile.mkdtemp(), "features.parquet"))
    """
    frame = table.frame if isinstance(table, Bunch) else table
    fmt = _format(path)
    if features is not None:
        features = np.asarray(features, dtype=np.float32)
        if features.ndim != 2 or features.shape[0] != len(frame):
            raise ValueError(
                f"{path}: features must be a 2-D array with one row per table row ({len(frame)}); "
                f"got shape {features.shape}."
            )
        descriptor = pd.DataFrame(features, columns=feature_names(features.shape[1]))
        frame = pd.concat([frame.reset_index(drop=True), descriptor], axis=1)
    if fmt == "parquet":
        frame.to_parquet(path, index=False)
    elif fmt == "csv":
        frame.to_csv(path, index=False)
    else:
        columns = _feature_columns(frame, str(path))
        arrays = {}
        for c in frame.columns:
            if c in columns:
                continue
            series = frame[c]
            numeric = pd.api.types.is_numeric_dtype(series) or pd.api.types.is_datetime64_any_dtype(series)
            arrays[str(c)] = series.to_numpy() if numeric else series.to_numpy(dtype=str)
        arrays["features"] = frame[columns].to_numpy(dtype=np.float32)
        np.savez(path, **arrays)
