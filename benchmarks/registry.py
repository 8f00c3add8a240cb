"""Every method the benchmark can run, in one list: a new method is one entry.

An entry (`Method`) knows how to build an unfitted learner for a seed and which
table rows its training run fills. The analytic variants come in the three domain
alignment modes of Table II; the original ACIL is a reference row; the neural
baselines come from the optional ``baselines`` package (torch) and are marked
unavailable, with the reason, when it cannot be imported.

Table III (test-time alignment) needs no training run of its own: a method with
``test_time`` modes is built with a `sklearn_acil.SessionAligner` as its first
pipeline step, whose training output is its input, and each fitted learner is
evaluated once per mode: ``"none"`` bypasses the aligner (so it is the Table I /
II evaluation, unchanged, after every task), ``"session"`` and ``"causal"`` align
each test session onto the moments of every training row before the rest of the
pipeline. Those two are evaluated after the last task only: Table III reports the
end of the stream, and evaluating them after every task would double the
prediction time of 20 runs, past the default run's 4-minute budget. How each
evaluation queries the fitted learner is `benchmarks.predictions`.

The module also holds the names the command line takes: row ids, aliases and groups
(`select_rows`, `resolve_row`), and the order of every table, plot and listing
(`row_ranks`).
"""

import difflib
import functools
import importlib
import importlib.util
import logging
import re
from dataclasses import dataclass, field

from .predictions import predict, predict_head, under_test_time

__all__ = [
    "DA_MODES",
    "PAPER_FAMILIES",
    "PLACE_TEST_TIME_MODES",
    "STREAMING_FAMILY",
    "DDA_MODE",
    "TEST_TIME_MODES",
    "VARIANT_ROWS",
    "PROPOSED_ROW",
    "REFERENCE_ROW",
    "BuildContext",
    "Method",
    "default_registry",
    "select_rows",
    "resolve_row",
    "group_names",
    "row_ranks",
    "missing_modules",
    "normalize_name",
    "split_method_list",
]

logger = logging.getLogger(__name__)

DA_MODES = ("No DA", "Vanilla DA", "Analytic A-DDA")
#: Training-time D-DA with style truncation applied at inference: a Table III row only
#: (the paper gives no D-DA numbers, so it is not a column of Table II).
DDA_MODE = "D-DA, style truncation at inference"
_DA_ALIASES = {"No DA": "", "Vanilla DA": "vanilla-da", "Analytic A-DDA": "a-dda", DDA_MODE: "d-da"}

#: Test-time alignment of Table III, i.e. ``SessionAligner`` bypassed or in one of its modes.
TEST_TIME_MODES = ("none", "session", "causal")
#: The test-time modes of the place-recognition table (Table IV).
PLACE_TEST_TIME_MODES = ("none", "session")
#: Families whose rows fill the paper's Tables I-III; the ``"streaming"`` family
#: (retrieval, streaming classifiers, the recommended place recognizer) is reported
#: in Table IV only, so that Tables I-III stay the paper's.
PAPER_FAMILIES = ("baseline", "reference", "variant")
STREAMING_FAMILY = "streaming"

#: Variant name of ``sklearn_acil.make_variant`` -> row name of the paper's tables.
VARIANT_ROWS = {
    "vanilla": "Vanilla",
    "uacil": "UACIL",
    "gmm-acil": "GMM-ACIL",
    "hacil": "HACIL",
    "u+g": "U + G",
    "g+h": "G + H",
    "u+h": "U + H",
    "slam": "SLAM (Full, Proposed)",
}

REFERENCE_ROW = "ACIL (original, one-hot)"
#: The paper's proposed method: drawn boldest, and the default heatmap.
PROPOSED_ROW = VARIANT_ROWS["slam"]


@dataclass(frozen=True)
class BuildContext:
    """What a method's builder may depend on.

    Attributes
    ----------
    random_state : int
        The seed of this run (projection, initialisation, sampling).
    quick : bool
        Few epochs for the neural baselines (``--quick``).
    n_features : int
        Width of the stream's rows.
    projection_dim : int
        Target width of the JL projection (the paper's d = 384). Rows that are
        already at most this wide are not projected.
    selected : dict or None
        Build parameters the method's ``select`` chose on the validation session
        (`Method.select`), None when it has none or chose nothing.
    """

    random_state: int = 0
    quick: bool = False
    n_features: int = 1024
    projection_dim: int = 384
    selected: dict = None

    def projection(self):
        """A fresh unfitted ``GaussianRandomProjection``, or None if it would not compress."""
        if self.n_features <= self.projection_dim:
            return None
        from sklearn.random_projection import GaussianRandomProjection

        return GaussianRandomProjection(self.projection_dim, random_state=self.random_state)


@dataclass(frozen=True)
class Method:
    """One training run of the benchmark and the table rows it fills.

    Attributes
    ----------
    rows : tuple of str
        Table row names (as in the paper) evaluated from one training run.
    da_mode : str
        One of `DA_MODES`, or `DDA_MODE`.
    family : {"baseline", "reference", "variant", "streaming"}
        Section of Table I; only variants in `DA_MODES` enter Table II;
        ``"streaming"`` methods enter none of Tables I-III, only Table IV.
    build : callable
        ``build(context: BuildContext) -> estimator`` with ``partial_fit(X, y,
        classes=...)`` and ``predict``.
    heads : dict of str -> dict, default=None
        ``{row: parameters}`` when one training run has several evaluable heads
        (CL-SLAM's expert and generalizer): each row predicts with a view of the
        fitted final estimator that has these parameters (`predictions.predict_head`); the
        fitted estimator itself is never changed. None: ``estimator.predict`` for
        the single row.
    aliases : dict of str -> tuple of str
        Short names per row accepted by ``--methods``.
    requires : callable or None
        ``requires() -> str or None``: why the method cannot run here (a missing
        optional dependency), None when it can. Called only when the method is
        selected, so that choosing analytic rows never imports torch.
    test_time : tuple of str, default=()
        The `TEST_TIME_MODES` the run is evaluated under (Table III). Non-empty
        means ``build`` returns a pipeline whose first step is a
        ``SessionAligner``; empty means one evaluation, ``"none"``, of the
        learner as built. Modes other than ``"none"`` are evaluated after the
        last task only.
    modules : tuple of str
        Top-level modules the method needs (``torch``, ``skorch``), which
        `missing_modules` looks for without importing them (``--list``).
    every_task : bool, default=True
        Evaluate after every task; False evaluates after the last task only
        (the ``"streaming"`` family, which only the place-recognition table reports).
    select : callable or None, default=None
        ``select(stream, context) -> Bunch or None``: hyper-parameters chosen on
        the place-recognition table's validation session before the run
        (`place.validation_session`); its ``best_params`` reach ``build`` as
        ``context.selected``. Called once per run, outside the timed protocol.
    """

    rows: tuple
    da_mode: str
    family: str
    build: object
    heads: dict = None
    aliases: dict = field(default_factory=dict)
    requires: object = None
    test_time: tuple = ()
    modules: tuple = ()
    every_task: bool = True
    select: object = None

    @property
    def unavailable(self):
        """Why the method cannot run here, or None."""
        return None if self.requires is None else self.requires()

    def row_id(self, row, test_time="none"):
        """Unique name of a row: the table row, qualified by its DA mode unless No DA,
        and by its test-time alignment unless none."""
        name = row if self.da_mode == "No DA" else f"{row} [{self.da_mode}]"
        return name if test_time == "none" else f"{name} [test-time {test_time}]"

    @property
    def row_ids(self):
        return tuple(self.row_id(row) for row in self.rows)

    @property
    def test_time_modes(self):
        """The test-time modes of the run's evaluations (``("none",)`` without a ``SessionAligner``)."""
        return self.test_time or ("none",)

    def predictor(self, row):
        """``f(estimator, X) -> y_pred`` that evaluates ``row`` of a fitted run (its head, if it has several)."""
        if self.heads is None:
            return predict
        return functools.partial(predict_head, params=self.heads[row])

    def evaluations(self, rows):
        """``{(row, test_time): f(estimator, X) -> y_pred}`` for `run_protocol`'s ``predictors``.

        Every row asked for, under every test-time mode of the run: all of them
        evaluations of one training run.
        """
        evaluations = {}
        for row in rows:
            predictor = self.predictor(row)
            for mode in self.test_time_modes:
                evaluations[row, mode] = predictor if not self.test_time else under_test_time(mode, predictor)
        return evaluations

    def final_evaluations(self, rows):
        """The keys of `evaluations` made after the last task only: the test-time aligned ones
        (all of them when the method is not evaluated after every task)."""
        return {(row, mode) for row in rows for mode in self.test_time_modes if mode != "none" or not self.every_task}

    @property
    def in_paper_tables(self):
        """Whether the method's rows belong in Tables I-III (the paper's methods and the ACIL reference)."""
        return self.family in PAPER_FAMILIES

    @property
    def in_place_table(self):
        """Whether the run gets the place-recognition table (Table IV): every method trained
        without training-time DA whose first step is a ``SessionAligner``."""
        return self.da_mode == "No DA" and all(mode in self.test_time_modes for mode in PLACE_TEST_TIME_MODES)


def normalize_name(name):
    """Case- and space-insensitive form of a method name, for ``--methods``."""
    return re.sub(r"\s+", "", str(name)).lower()


def split_method_list(text):
    """Split a ``--methods`` value on commas outside brackets.

    Row names contain commas (``SLAM (Full, Proposed)``), so a comma inside
    parentheses or square brackets does not separate names.

    Examples
    --------
    >>> split_method_list("SLAM (Full, Proposed), lwf,slam [a-dda]")
    ['SLAM (Full, Proposed)', 'lwf', 'slam [a-dda]']
    """
    names, depth, current = [], 0, []
    for char in text:
        if char in "([":
            depth += 1
        elif char in ")]":
            depth = max(depth - 1, 0)
        if char == "," and depth == 0:
            names.append("".join(current).strip())
            current = []
        else:
            current.append(char)
    names.append("".join(current).strip())
    return [name for name in names if name]


def _with_session_aligner(test_time, *steps):
    """The learner of ``steps``, behind a ``SessionAligner`` when the run has test-time modes.

    The aligner comes first, before any projection (for the analytic rows the
    projection is inside the classifier, for the baselines a pipeline step), so
    that it sees the rows the data set gives.
    """
    import sklearn_acil

    if test_time:
        steps = (sklearn_acil.SessionAligner(), *steps)
    return steps[0] if len(steps) == 1 else sklearn_acil.make_incremental_pipeline(*steps)


def _training_adapter(da_mode, context):
    import sklearn_acil

    if da_mode == "Vanilla DA":
        return sklearn_acil.MomentAligner()
    if da_mode == "Analytic A-DDA":
        return sklearn_acil.AnalyticDomainAdapter()
    epochs = QUICK_EPOCHS if context.quick else DDA_EPOCHS
    return sklearn_acil.DisentangledDomainAdapter(inference="batch", max_epochs=epochs, random_state=context.random_state)


def _variant_builder(variant, da_mode, test_time=()):
    def build(context):
        import sklearn_acil

        classifier = sklearn_acil.make_variant(
            variant, projection=context.projection(), random_state=context.random_state
        )
        if da_mode == "No DA":
            return _with_session_aligner(test_time, classifier)
        # The adapter sees the unprojected rows; the classifier projects after it,
        # so that its teacher keeps the full width (paper: D = 1024 teacher, d = 384 student).
        return _with_session_aligner(test_time, _training_adapter(da_mode, context), classifier)

    return build


def _reference_builder(context):
    import sklearn_acil

    classifier = sklearn_acil.ACILClassifier(projection=context.projection(), random_state=context.random_state)
    return _with_session_aligner(TEST_TIME_MODES, classifier)


# Table row, class in ``baselines``, short alias; a run with several heads lists, per
# row, its own alias and the parameters that select the head.
_BASELINES = (
    ("Fine-tune", "FineTuneClassifier", "finetune", None),
    (
        "CL-SLAM",
        "CLSLAMClassifier",
        "clslam",
        {
            "CL-SLAM (Expert)": ("clslam-expert", {"predict_with": "expert"}),
            "CL-SLAM (Generalizer)": ("clslam-generalizer", {"predict_with": "generalizer"}),
        },
    ),
    ("CLEAR", "CLEARClassifier", "clear", None),
    ("DER/ER++", "DERClassifier", "der", None),
    ("HAT", "HATClassifier", "hat", None),
    ("LwF", "LwFClassifier", "lwf", None),
    ("PROL", "PROLClassifier", "prol", None),
    ("DualLoRA", "DualLoRAClassifier", "duallora", None),
)

#: Epochs per task (per ``partial_fit`` call) of the neural baselines and of D-DA under
#: ``--quick``; a full run keeps each baseline's own default (5, HAT 10).
QUICK_EPOCHS = 2

#: Epochs per task of the D-DA run in a full benchmark. The adapter's default (100) costs
#: about 100 s of CPU on the default data (1024 features), most of the 4-minute budget
#: of the whole run; a budget choice, not tuned to the result.
DDA_EPOCHS = 20


def _baseline_builder(class_name):
    def build(context):
        import baselines

        estimator_class = getattr(baselines, class_name)
        params = {"max_epochs": QUICK_EPOCHS} if context.quick else {}
        network = estimator_class(random_state=context.random_state, **params)
        projection = context.projection()
        steps = (network,) if projection is None else (projection, network)
        return _with_session_aligner(TEST_TIME_MODES, *steps)

    return build


@functools.lru_cache(maxsize=None)
def _import_error(module_name):
    try:
        importlib.import_module(module_name)
    except ImportError as exc:  # torch or skorch missing: the optional extra is not installed
        return str(exc)
    return None


def _baselines_status(class_name):
    error = _import_error("baselines")
    if error is not None:
        return f"the baselines package cannot be imported ({error})"
    if not hasattr(importlib.import_module("baselines"), class_name):
        return f"baselines has no {class_name} (not implemented in this installation)"
    return None


def _requires_baseline(class_name):
    return lambda: _baselines_status(class_name)


def _requires_torch():
    error = _import_error("torch")
    return None if error is None else f"torch cannot be imported ({error})"


_BASELINE_MODULES = ("torch", "skorch")

#: Width of RanPAC's random ReLU layer. The paper uses M = 10,000; its Gram matrix
#: (800 MB) and the M^3 solve do not fit the default run's budget on two cores,
#: so the benchmark uses 2,048 (a budget choice, not tuned to the result).
RANPAC_COMPONENTS = 2048

#: kNN's ``n_neighbors`` of each head of one retrieval run: the database is the same,
#: only the vote of ``predict`` differs.
KNN_HEADS = (1, 10)


def _streaming_builder(class_name, params=(), project=True, seeded=False):
    """A ``baselines`` streaming learner behind a ``SessionAligner``, on the baselines' rows
    (JL-projected like every neural baseline) or, with ``project=False``, on the rows as given."""

    def build(context):
        import baselines

        extra = {"random_state": context.random_state} if seeded else {}
        learner = getattr(baselines, class_name)(**dict(params), **extra)
        projection = context.projection() if project else None
        steps = (learner,) if projection is None else (projection, learner)
        return _with_session_aligner(PLACE_TEST_TIME_MODES, *steps)

    return build


def _recognizer_builder(context):
    import sklearn_acil

    params = context.selected or {"random_state": context.random_state}
    return sklearn_acil.make_place_recognizer(**params)


def _recognizer_selection(stream, context):
    """`sklearn_acil.select_place_recognizer` on Table IV's validation session (None without one)."""
    import sklearn_acil

    from .place import validation_session

    session = validation_session(stream)
    if session is None:
        return None
    X_validation, y_validation = stream.tests[session]
    selection = sklearn_acil.select_place_recognizer(
        stream.X_train, stream.y_train, X_validation, y_validation, random_state=context.random_state
    )
    selection.session = session
    return selection


def _requires_recognizer():
    import sklearn_acil

    if not hasattr(sklearn_acil, "make_place_recognizer"):
        return "sklearn_acil has no make_place_recognizer (not in this installation)"
    return None


def _knn_method(suffix, project, alias):
    rows = {f"kNN retrieval k={k}{suffix}": (f"knn-{k}{alias}", f"knn{alias}") for k in KNN_HEADS}
    return Method(
        rows=tuple(rows),
        da_mode="No DA",
        family=STREAMING_FAMILY,
        build=_streaming_builder("KNNRetrieval", {"n_neighbors": KNN_HEADS[0], "metric": "cosine"}, project=project),
        heads={row: {"n_neighbors": k} for row, k in zip(rows, KNN_HEADS)},
        aliases=rows,
        requires=_requires_baseline("KNNRetrieval"),
        test_time=PLACE_TEST_TIME_MODES,
        every_task=False,
    )


def streaming_methods():
    """The ``"streaming"`` family: retrieval, streaming classifiers and the analytic place recognizer.

    Each is behind a ``SessionAligner`` like every Table III method and is evaluated
    after the last task only, without and with each test session aligned: Table IV
    reports them, Tables I-III do not. kNN runs twice: on the rows every baseline
    gets (JL-projected when the data is wider than the projection) and on the rows
    as given (the full descriptors); the recognizer takes the rows as given.
    """
    methods = [_knn_method("", True, ""), _knn_method(" (unprojected)", False, "-full")]
    for row, class_name, alias, params, seeded in (
        ("Nearest class mean", "NearestClassMean", "ncm", {"metric": "cosine"}, False),
        ("Streaming LDA", "StreamingLDA", "slda", {"shrinkage": 1e-4}, False),
        ("RanPAC", "RanPAC", "ranpac", {"n_components": RANPAC_COMPONENTS}, True),
    ):
        methods.append(
            Method(
                rows=(row,),
                da_mode="No DA",
                family=STREAMING_FAMILY,
                build=_streaming_builder(class_name, params, seeded=seeded),
                aliases={row: (alias, class_name.lower())},
                requires=_requires_baseline(class_name),
                test_time=PLACE_TEST_TIME_MODES,
                every_task=False,
            )
        )
    methods.append(
        Method(
            rows=("Analytic place recognizer",),
            da_mode="No DA",
            family=STREAMING_FAMILY,
            build=_recognizer_builder,
            aliases={"Analytic place recognizer": ("analytic-vpr", "make_place_recognizer")},
            requires=_requires_recognizer,
            test_time=PLACE_TEST_TIME_MODES,
            every_task=False,
            select=_recognizer_selection,
        )
    )
    return methods


def missing_modules(method):
    """The modules of ``method.modules`` that are not installed, found without importing anything."""
    return [name for name in method.modules if importlib.util.find_spec(name) is None]


def default_registry():
    """All methods of the paper's two tables and of Table III, in report order.

    Returns
    -------
    list of Method
        Baselines (Table I, No DA), the ACIL reference row, then the eight analytic
        variants in each DA mode (Table I holds the No DA ones, Table II all), then
        SLAM with D-DA. Table III evaluates the baselines, the reference, the No DA
        variants and SLAM in every training-time DA mode under each test-time mode.
    """
    methods = []
    for row, class_name, alias, heads in _BASELINES:
        if heads is None:
            rows, aliases = (row,), {row: (alias, class_name.lower())}
        else:
            rows = tuple(heads)
            aliases = {head: (head_alias, alias) for head, (head_alias, _) in heads.items()}
            heads = {head: params for head, (_, params) in heads.items()}
        methods.append(
            Method(
                rows=rows,
                da_mode="No DA",
                family="baseline",
                build=_baseline_builder(class_name),
                heads=heads,
                aliases=aliases,
                requires=_requires_baseline(class_name),
                modules=_BASELINE_MODULES,
                test_time=TEST_TIME_MODES,
            )
        )
    methods.append(
        Method(
            rows=(REFERENCE_ROW,),
            da_mode="No DA",
            family="reference",
            build=_reference_builder,
            aliases={REFERENCE_ROW: ("acil", "acilclassifier")},
            test_time=TEST_TIME_MODES,
        )
    )
    for da_mode in (*DA_MODES, DDA_MODE):
        for variant, row in VARIANT_ROWS.items():
            if da_mode == DDA_MODE and variant != "slam":
                continue
            # Table III: every variant without training-time DA, SLAM with each DA mode.
            test_time = TEST_TIME_MODES if da_mode == "No DA" or variant == "slam" else ()
            suffix = _DA_ALIASES[da_mode]
            alias = variant if not suffix else f"{variant}[{suffix}]"
            methods.append(
                Method(
                    rows=(row,),
                    da_mode=da_mode,
                    family="variant",
                    build=_variant_builder(variant, da_mode, test_time),
                    aliases={row: (alias,)},
                    requires=_requires_torch if da_mode == DDA_MODE else None,
                    test_time=test_time,
                )
            )
    return methods + streaming_methods()


_GROUPS = {
    "all": lambda method: True,
    "analytic": lambda method: method.family in ("variant", "reference"),
    "baselines": lambda method: method.family == "baseline",
    "table1": lambda method: method.in_paper_tables and method.da_mode == "No DA",
    "table2": lambda method: method.family == "variant" and method.da_mode in DA_MODES,
    "table3": lambda method: method.in_paper_tables and bool(method.test_time),
    "streaming": lambda method: method.family == STREAMING_FAMILY,
    "table4": lambda method: method.in_place_table,
}


def row_ranks(methods=None):
    """``{row id: rank}`` in registry order: the order of every table, plot and listing.

    A run's test-time evaluations (Table III) follow its row, in `TEST_TIME_MODES` order.
    """
    methods = default_registry() if methods is None else methods
    ids = [m.row_id(row, mode) for m in methods for row in m.rows for mode in m.test_time_modes]
    return {row_id: rank for rank, row_id in enumerate(ids)}


def group_names():
    """The group names ``--methods`` takes (``all``, ``analytic``, ...)."""
    return tuple(_GROUPS)


def _names(methods):
    """``{normalized name: name as shown}`` of every row id, alias and group."""
    shown = {normalize_name(group): group for group in _GROUPS}
    for m in methods:
        for row in m.rows:
            for name in (m.row_id(row), *m.aliases.get(row, ())):
                shown.setdefault(normalize_name(name), name)
    return shown


def _unknown_name_message(name, methods, option):
    shown = _names(methods)
    close = difflib.get_close_matches(normalize_name(name), list(shown), n=4, cutoff=0.6)
    hint = f" Did you mean {' or '.join(repr(shown[c]) for c in close)}?" if close else ""
    return f"{option}: unknown method {name!r}.{hint} 'python -m benchmarks --list' shows every name."


def select_rows(methods, names=None, option="--methods"):
    """Resolve ``--methods`` names to the rows to run.

    Parameters
    ----------
    methods : list of Method
    names : list of str or None
        Row ids (``"SLAM (Full, Proposed) [Vanilla DA]"``), aliases (``slam``,
        ``slam[a-dda]``, ``lwf``) or groups (``all``, ``analytic``, ``baselines``,
        ``table1``, ``table2``, ``table3``), matched without regard to case or
        spaces. None selects every method. A run with test-time modes is always
        evaluated under all of them (they cost no training).
    option : str, default="--methods"
        The option named in error messages.

    Returns
    -------
    list of (Method, tuple of str)
        Each selected method with the rows asked of it, in registry order.

    Raises
    ------
    ValueError
        If ``names`` is empty, or a name matches nothing; the message suggests the
        closest names (``difflib``).
    """
    if names is None:
        return [(method, method.rows) for method in methods]
    if not names:
        raise ValueError(f"{option} names no method; give at least one name, alias or group (see --list).")
    wanted = {}
    for name in names:
        key = normalize_name(name)
        hits = []
        if key in _GROUPS:
            hits = [(m, row) for m in methods if _GROUPS[key](m) for row in m.rows]
        else:
            for m in methods:
                for row in m.rows:
                    candidates = {normalize_name(m.row_id(row))} | {normalize_name(a) for a in m.aliases.get(row, ())}
                    if key in candidates:
                        hits.append((m, row))
        if not hits:
            raise ValueError(_unknown_name_message(name, methods, option))
        for m, row in hits:
            wanted.setdefault(id(m), set()).add(row)
    return [(m, tuple(row for row in m.rows if row in wanted[id(m)])) for m in methods if id(m) in wanted]


def resolve_row(methods, name, option="--heatmap"):
    """The row id that one name (row id or alias, as ``--methods`` takes them) stands for.

    Raises
    ------
    ValueError
        If the name matches nothing (with suggestions) or several rows (a group,
        or ``clslam`` for CL-SLAM's two heads).
    """
    rows = [m.row_id(row) for m, selected in select_rows(methods, [name], option) for row in selected]
    if len(rows) > 1:
        raise ValueError(f"{option} takes one row; {name!r} names {len(rows)}: {', '.join(rows[:5])}{', ...' if len(rows) > 5 else ''}.")
    return rows[0]
