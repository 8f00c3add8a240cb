"""Table IV's validation rule on streams it was not designed on, run as a user runs them.

Each stream is written as a feature table (`sklearn_acil.datasets.save_feature_table`)
and given to ``python -m benchmarks --features`` with the retrieval rows and the
analytic place recognizer only (``--methods knn,knn-full,analytic-vpr``): the
benchmark chooses the recognizer's constants on the stream's first test session
(`sklearn_acil.select_place_recognizer`) and reports every row on the other
sessions. The digits stream (no positions) goes through ``--data digits``. Prints,
per stream, the best kNN row's class accuracy and Recall@1 (any k, either input)
beside the recognizer's, without alignment and with each session aligned, the
recognizer's state and the constants chosen; writes the same as ``--out``/streams.csv.
One process per stream, one after the other; each takes a few minutes::

    python -m tools.recognizer_streams --streams seed1 shift1.5 places200
"""

import argparse
import tempfile
from pathlib import Path

import pandas as pd

#: name -> keyword arguments of make_lifelong_vpr (None: the digits stream)
STREAMS = {
    "default": {},
    "seed1": {"random_state": 1},
    "seed2": {"random_state": 2},
    "shift0.5": {"domain_shift": 0.5},
    "shift1.5": {"domain_shift": 1.5},
    "features256": {"n_features": 256},
    "places50": {"n_places": 50},
    "places200": {"n_places": 200},
    "digits": None,
}
METHODS = "knn,knn-full,analytic-vpr"
RECOGNIZER = "Analytic place recognizer"


def _run(name, params, work):
    from benchmarks.__main__ import main
    from sklearn_acil.datasets import make_lifelong_vpr, save_feature_table

    out = work / name
    common = ["--methods", METHODS, "--out", str(out), "--no-progress"]
    if params is None:
        status = main(["--data", "digits", *common])
    else:
        path = work / f"{name}.parquet"
        save_feature_table(make_lifelong_vpr(**({"random_state": 0} | params)).frame, path)
        status = main(["--features", str(path), *common])
    if status != 0:
        raise SystemExit(f"{name}: the benchmark exited with {status}")
    return pd.read_csv(out / "table4.csv"), pd.read_csv(out / "recognizer_selection.csv")


def _summary(name, table, selection):
    geographic = "recall_at_1" in table
    line = {"stream": name}
    for mode in ("none", "session"):
        rows = table[table.test_time == mode]
        knn = rows[rows.method.str.startswith("kNN")]
        mine = rows[rows.method == RECOGNIZER].iloc[0]
        line[f"knn_all_{mode}"] = knn.t_last_all.max()
        line[f"recognizer_all_{mode}"] = mine.t_last_all
        if geographic:
            line[f"knn_r1_{mode}"] = knn.recall_at_1.max()
            line[f"recognizer_r1_{mode}"] = mine.recall_at_1
    line["recognizer_mb"] = table[table.method == RECOGNIZER].state_mb.iloc[0]
    line["knn_mb"] = table[table.method.str.startswith("kNN")].state_mb.max()
    chosen = selection[selection.chosen].iloc[0]
    line["chosen"] = f"{chosen.n_codes}x{chosen.n_tables} reg {chosen.relative_reg:g}"
    line["validation_session"] = chosen.session
    return line


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--streams", nargs="+", choices=tuple(STREAMS), default=[name for name in STREAMS if name != "default"],
                        help="streams to run (default: all but 'default', whose numbers are Table IV's)")
    parser.add_argument("--out", default="results_streams", help="folder of streams.csv (default: results_streams)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lines = []
    with tempfile.TemporaryDirectory() as work:
        for name in args.streams:
            table, selection = _run(name, STREAMS[name], Path(work))
            lines.append(_summary(name, table, selection))
            frame = pd.DataFrame.from_records(lines)
            frame.round(2).to_csv(out / "streams.csv", index=False)
            print(frame.round(2).to_string(index=False), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
