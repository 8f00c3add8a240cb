"""Every way a feature-table file can be unreadable: the error names the file and the problem."""

import re
import zipfile

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from sklearn_acil.datasets import load_feature_table, make_lifelong_vpr, save_feature_table

RANDOM_BYTES = np.random.default_rng(0).bytes(4096)


@pytest.fixture(scope="module")
def frame():
    return make_lifelong_vpr(preset="small", n_features=8, random_state=0).frame


def _empty(frame, path):
    path.write_bytes(b"")


def _random_bytes(frame, path):
    path.write_bytes(RANDOM_BYTES)


def _npy_named_npz(frame, path):
    with open(path, "wb") as handle:
        np.save(handle, frame.filter(like="f0").to_numpy())


def _damaged_npz(frame, path):
    save_feature_table(frame, path)
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        member = archive.infolist()[0]
    # Flip bytes inside the first member's data: the archive still opens, the CRC fails.
    start = member.header_offset + 30 + len(member.filename) + 8
    data[start : start + 16] = bytes(255 - b for b in data[start : start + 16])
    path.write_bytes(bytes(data))


def _duplicate_csv_column(frame, path):
    save_feature_table(frame, path)
    lines = path.read_text().splitlines()
    lines = [lines[0] + ",f0001"] + [line + ",0.5" for line in lines[1:]]
    path.write_text("\n".join(lines) + "\n")


def _duplicate_parquet_column(frame, path):
    table = pa.Table.from_pandas(frame, preserve_index=False)
    pq.write_table(table.append_column("f0001", table.column("f0001")), path)


def _latin1_csv(frame, path):
    save_feature_table(frame, path)
    path.write_bytes(path.read_bytes().replace(b"heading", "h\xe9ading".encode("latin-1")))


def _huge_finite(frame, path):
    save_feature_table(frame.astype({"f0002": "float64"}).assign(f0002=lambda f: f.f0002.where(f.index != 3, 1e300)), path)


def _infinite(frame, path):
    save_feature_table(frame.assign(f0002=lambda f: f.f0002.where(f.index != 3, np.inf)), path)


def _nan_and_infinite(frame, path):
    save_feature_table(
        frame.assign(f0002=lambda f: f.f0002.where(f.index != 3, np.inf), f0005=lambda f: f.f0005.where(f.index != 7, np.nan)),
        path,
    )


@pytest.mark.parametrize(
    "name, write, message",
    [
        ("table.csv", _empty, "the file is empty"),
        ("table.npz", _empty, "the file is empty"),
        ("table.parquet", _empty, "the file is empty"),
        ("table.csv", _random_bytes, "not a UTF-8 text CSV file"),
        ("table.npz", _random_bytes, r"not an NPZ archive \(a zip of .npy arrays"),
        ("table.parquet", _random_bytes, "not a readable Parquet file"),
        ("table.npz", _npy_named_npz, "a single .npy array, not an NPZ archive"),
        ("table.npz", _damaged_npz, "a damaged NPZ archive"),
        ("table.csv", _duplicate_csv_column, "duplicate column names f0001"),
        ("table.parquet", _duplicate_parquet_column, "duplicate column names f0001"),
        ("table.csv", _latin1_csv, r"not a UTF-8 text CSV file \(byte 0xe9"),
        ("table.csv", _huge_finite, r"finite feature values too large for float32 .* e\.g\. 1e\+300 in row 3, column f0002"),
        ("table.parquet", _infinite, r"1 rows contain infinite values \(first in row 3, column f0002\)"),
        ("table.npz", _nan_and_infinite, r"1 rows contain NaN \(missing values\) \(first in row 7, column f0005\); 1 rows contain infinite"),
    ],
    ids=lambda value: value.__name__.strip("_") if callable(value) else None,
)
def test_unreadable_file_names_the_file_and_the_problem(frame, tmp_path, name, write, message):
    path = tmp_path / name
    write(frame, path)
    with pytest.raises(ValueError, match=f"^{re.escape(str(path))}: .*{message}"):
        load_feature_table(path, n_tasks=2)


def test_huge_finite_value_is_not_called_infinite(frame, tmp_path):
    path = tmp_path / "table.csv"
    _huge_finite(frame, path)
    with pytest.raises(ValueError) as info:
        load_feature_table(path, n_tasks=2)
    assert "infinite" not in str(info.value) and "NaN" not in str(info.value)


def test_missing_file_is_not_found(tmp_path):
    path = tmp_path / "nothere.parquet"
    with pytest.raises(FileNotFoundError, match=f"^{re.escape(str(path))}: file not found"):
        load_feature_table(path)


def test_directory_is_not_a_file(tmp_path):
    path = tmp_path / "folder.csv"
    path.mkdir()
    with pytest.raises(ValueError, match=f"^{re.escape(str(path))}: not a file"):
        load_feature_table(path)


def test_too_many_tasks_names_the_file(frame, tmp_path):
    path = tmp_path / "table.parquet"
    save_feature_table(frame, path)
    with pytest.raises(ValueError, match=f"^{re.escape(str(path))}: n_tasks must be between 1 and"):
        load_feature_table(path, n_tasks=10_000)


def test_save_with_a_features_array_round_trips(frame, tmp_path):
    meta = frame.drop(columns=[c for c in frame.columns if c.startswith("f0")])
    features = frame.filter(like="f0").to_numpy()
    save_feature_table(meta, tmp_path / "table.npz", features=features)
    loaded = load_feature_table(tmp_path / "table.npz", n_tasks=2)
    order = frame.sort_values(["session", "timestamp"], kind="stable").index
    np.testing.assert_array_equal(loaded.data, features[order].astype(np.float32))
    with pytest.raises(ValueError, match="one row per table row"):
        save_feature_table(meta, tmp_path / "short.npz", features=features[:-1])
