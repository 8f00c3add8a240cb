"""Kill rate of the last ``mutmut run``, per module, with equivalent mutants set apart.

Run from the project root after ``mutmut run`` (see CONTRIBUTING.md, "Mutation testing")::

    python tools/mutation_score.py            # table + every survivor
    python tools/mutation_score.py --quiet    # table only
    python tools/mutation_score.py "sklearn_acil._rls.*"   # those mutants only

An *equivalent* mutant changes the code but not what it computes, so no test can kill
it. Each rule below recognizes one such family from the mutant's diff and says why it
is equivalent; a survivor that no rule explains is listed and counts against the kill
rate. Kill rate = (killed + timeout) / (mutants - equivalent). The rules are narrow on
purpose (module, function and the exact change): a new survivor is a missing test until
someone shows otherwise. A mutant a rule matches counts as equivalent whether it
survived or was not run (``tools/mutation_run.py`` leaves those out); one a test killed
counts as killed. Reads mutmut 3's result files through its own functions.
"""

import argparse
import fnmatch
import re
import sys
from collections import Counter, defaultdict


def _strip_keyword(line, keyword):
    """The line without ``keyword=...`` (up to the next comma or closing parenthesis)."""
    # \b: ``lower`` must not match the end of ``precision_lower=``.
    return re.sub(rf",?\s*\b{keyword}=[^,)]*", "", line).replace(", )", ")").replace(",)", ")")


def _same_without(keyword):
    def rule(removed, added):
        return _strip_keyword(removed, keyword) == _strip_keyword(added, keyword)

    return rule


def _replaced(old, *new):
    """The mutant replaces the text ``old`` by one of ``new`` and changes nothing else."""

    def rule(removed, added):
        return old in removed and any(added == removed.replace(old, n, 1) for n in new)

    return rule


# (module, function pattern, rule on the changed line, reason)
EQUIVALENT = [
    ("*", ".*", _same_without("check_finite"),
     "check_finite only adds a NaN/inf scan; every input was validated finite before"),
    # Not solve_triangular(..., lower=True) of _lower_solver: its default is lower=False.
    ("*", ".*", lambda r, a: "lower=0" in r and _same_without("lower")(r, a),
     "lower=0 is the default of scipy's BLAS and LAPACK wrappers (?syrk, ?symm, ?trtri, ?potrf, ?potrs)"),
    ("sklearn_acil.alignment._task", "_solve_positive_definite", _same_without("assume_a"),
     "a general LU solve of the SPD prototype Gram gives the Cholesky solve's answer to rounding"),
    ("sklearn_acil._rls", "woodbury_update", _same_without("assume_a"),
     "a general LU solve of the SPD capacitance I + eta X K X^T gives the Cholesky solve's answer to rounding"),
    ("*", ".*", lambda r, a: re.sub(r"(precision|matrix|gram|capacitance)\.shape\[[01]\]", "S", r)
     == re.sub(r"(precision|matrix|gram|capacitance)\.shape\[[01]\]", "S", a),
     "shape[0] and shape[1] of a square d x d matrix are equal"),
    ("sklearn_acil._rls", "_lower_solver", _replaced("factor.shape[0]", "factor.shape[1]"),
     "the Cholesky factor of the B x B capacitance is square"),
    ("benchmarks.metrics", "_final_task_view", _replaced("a.shape[0]", "a.shape[1]"),
     "the matrix was checked square on the line before"),
    ("*", ".*", _replaced("reset=False", "reset=None"),
     "validate_data branches on `if reset:`, and None is falsy like False"),
    ("*", ".*", _replaced('float("nan")', 'float("NAN")'),
     "float() parses 'nan' case-insensitively"),
    ("*", ".*", _same_without("copy"),
     "astype copy flag: same values (whether a float64 result may share memory with the input is not part of the contract)"),
    ("*", ".*", _replaced("astype(np.float64", "astype(None"),
     "astype(None) converts to float64"),
    ("benchmarks.metrics", "task_accuracies", lambda r, a: _strip_keyword(r, "kind")
     == _strip_keyword(a.replace('"STABLE"', '"stable"'), "kind"),
     "task label sets are disjoint, so the sort has no ties and every sort kind gives one order"),
    ("*", ".*", lambda r, a: "np.clip(np.searchsorted(" in r and a == r.replace("), 0,", "), None,", 1),
     "searchsorted never returns a negative index, so the lower clip bound 0 never acts"),
    ("benchmarks.metrics", "task_accuracies", _replaced("minlength=n_tasks + 1", "minlength=n_tasks + 2"),
     "the extra bin is cut off by the [:n_tasks] slice on the same line"),
    ("benchmarks.metrics", "task_accuracies", lambda r, a: "np.errstate(" in r,
     "hits / maximum(counts, 1) never divides by zero, so the error state never matters"),
    ("benchmarks.metrics", "task_accuracies", _replaced(".astype(float)", ".astype(None)"),
     "astype(None) converts to float64"),
    ("benchmarks.metrics", "average_incremental_accuracy|_final_task_view|mean_and_spread",
     lambda r, a: _strip_keyword(r, "dtype") == _strip_keyword(a, "dtype"),
     "numeric input: mean, max, std and differences promote to float64 whatever the array dtype"),
    ("sklearn_acil._targets", "l2_rows", _replaced('"ij,ij->i"', '"IJ,IJ->I"'),
     "einsum labels are letters of either case: the same contraction"),
    ("sklearn_acil._rls", "predictive_variance",
     _replaced('np.einsum("ij,ij->i",', 'np.einsum("IJ,IJ->I",'),
     "einsum labels are letters of either case: the same contraction"),
    ("sklearn_acil._rls", "predictive_variance",
     _replaced('np.einsum("ij,ij->j",', 'np.einsum("IJ,IJ->J",'),
     "einsum labels are letters of either case: the same contraction"),
    # The namespace branch only: the array-API wrapper reads ``lower`` as ``not lower``.
    ("sklearn_acil._rls", "predictive_variance",
     _replaced("solve_triangular(factor, rows.T, xp, lower=False,", "solve_triangular(factor, rows.T, xp, lower=None,"),
     "off numpy, _array_api.solve_triangular uses lower only as `not lower`: None and False give the same solve"),
    ("sklearn_acil._rls", "woodbury_update",
     _replaced("solve = _lower_solver(factor, xp, compute_dtype)", "solve = _lower_solver(factor, xp, )"),
     "without compute_dtype the float64 factor is applied to the float32 right-hand sides, which numpy and "
     "torch promote to float64: the float32 path runs this product slower and more exactly; speed only "
     "(its error bound is tested whichever precision the product runs at)"),
    ("sklearn_acil._rls", "gram_update", _replaced("updated = gram(X, compute_dtype)", "updated = gram(X, )"),
     "without compute_dtype the multi-thread branch's Gram product runs in float64 when float32 is asked: "
     "slower and more exact; speed only (the float32 error bound is tested whichever precision it runs at)"),
    # The caller passes the solver made for (self.reg, reg): the regs then only choose the
    # carried-W shortcut, and without the solver solve_weights makes that same one again.
    ("sklearn_acil._state", "AnalyticState.weights",
     _replaced("_rls.solve_weights(s, self.reg, reg, solver)", "_rls.solve_weights(s, None, reg, solver)",
               "_rls.solve_weights(s, self.reg, None, solver)", "_rls.solve_weights(s, self.reg, reg, None)",
               "_rls.solve_weights(s, self.reg, reg, )"),
     "the solver given is weights_solver(s, self.reg, reg): with regs that differ, a carried W is not "
     "returned but solved, equal to rounding; without it the same solver is made again (speed only)"),
    ("sklearn_acil._rls", "shift_precision", _replaced("add_to_diagonal(precision + 0.0,", "add_to_diagonal(precision - 0.0,"),
     "the + 0.0 only makes the copy that add_to_diagonal writes into; - 0.0 makes the same copy "
     "(it may keep a -0.0 where + 0.0 gives +0.0, which compare equal and sum alike)"),
    ("sklearn_acil._targets", "l2_rows", _replaced("norms[norms == 0.0] = 1.0", "norms[norms == 0.0] = 2.0"),
     "a zero row divided by any nonzero norm stays zero"),
    ("sklearn_acil._rls", "weighted_rows", lambda r, a: r.startswith("if np.all(sample_weight == 1.0)"),
     "the unit-weight shortcut only skips multiplying by sqrt(1) = 1: the weighted path returns the same rows"),
    ("sklearn_acil._rls", "weighted_rows", _replaced("sparse.issparse(Y)", "sparse.issparse(None)"),
     "a sparse one-hot Y times the root weights gives the same values through the dense branch"),
    # Speed only. These functions choose how many BLAS threads run a product, and the
    # Gram update's path (syrk of a copy, or numpy's X^T X plus R): tests/test_rls_thresholds.py
    # runs every equivalence test through both sides of every threshold, so either choice
    # gives the same numbers.
    ("sklearn_acil._blas_threads", "machine_has_idle_core|is_small_work|blas_threads|_OneBlasThread\\..*",
     lambda r, a: True,
     "chooses the BLAS thread count (and the Gram update's path, both tested equal): speed only"),
    ("sklearn_acil._rls", ".*", lambda r, a: r.startswith("with blas_threads(") and a.startswith("with blas_threads("),
     "the work size given to blas_threads only chooses the BLAS thread count: speed only"),
    ("sklearn_acil._rls", "_solve_threads", lambda r, a: True,
     "the thread context of solving W: the work size and kind only choose the BLAS thread count: speed only"),
    ("sklearn_acil._rls", "cross_product",
     _replaced('if compute_dtype == "float64" or sparse.issparse(Y):',
               'if compute_dtype == "XXfloat64XX" or sparse.issparse(Y):',
               'if compute_dtype == "FLOAT64" or sparse.issparse(Y):'),
     "a float64 product sent down the compute-dtype branch: in_compute_dtype returns float64 operands "
     "as they are and _as_float64 the float64 product as it is, so the same X^T Y (speed only)"),
    ("sklearn_acil._rls", "cross_product",
     lambda r, a: any(_replaced(f"in_compute_dtype({operand}, compute_dtype, xp)",
                                f"in_compute_dtype({operand}, None, xp)")(r, a) for operand in "XY"),
     "this branch runs for compute_dtype 'float32' only, and in_compute_dtype makes a float32 copy of "
     "anything but 'float64': None gives the same copy"),
    ("sklearn_acil._rls", "solve_weights",
     _replaced("weights_solver(state, reg_from, reg_to) if solver is None else solver",
               "weights_solver(state, reg_from, reg_to) if (solver is None) or True else solver"),
     "the solver a caller passes is weights_solver(state, reg_from, reg_to): making it again gives the "
     "same one (speed only)"),
    ("sklearn_acil._rls", "weights_solver",
     _replaced("precision = state.precision_lower if xp is np else state.precision",
               "precision = state.precision_lower if (xp is np) and False else state.precision",
               "precision = state.precision_lower if (xp is np) or True else state.precision",
               "precision = state.precision_lower if xp is not np else state.precision"),
     "R's lower triangle and the full R mirrored from it factor alike: dpotrf reads the lower triangle "
     "(as the transpose's upper one), numpy's and torch's cholesky read the lower one; the branch only "
     "spares mirroring a d x d copy (speed and memory only)"),
    ("sklearn_acil._rls", "weights_solver",
     _replaced("if state.has_inverse and (reg_from == reg_to or not state.has_precision):",
               "if state.has_inverse and (reg_from != reg_to or not state.has_precision):"),
     "with both R and K stored, W of R + (reg_to - reg_from) I comes from K (shifted by one solve) or from "
     "the Cholesky factor of the shifted R: the same W to rounding; which one is a speed choice"),
    ("sklearn_acil._rls", "solve_weights|weights_solver",
     lambda r, a: r.startswith("with _solve_threads(") and a.startswith("with _solve_threads("),
     "which work size solve_weights' thread context is given only chooses the BLAS thread count: speed only"),
    ("sklearn_acil._rls", "gram_update", lambda r, a: r.startswith(("flops = ", "if is_small_work(")),
     "the work size only chooses the thread count and the Gram path, both tested equal: speed only"),
    ("sklearn_acil._rls", "_lower_solver", _replaced("<= EXPLICIT_FACTOR_INVERSE_ROWS", "< EXPLICIT_FACTOR_INVERSE_ROWS"),
     "the explicit inverse and the triangular solve are tested equal on both sides of the threshold: speed only"),
    ("sklearn_acil._rls", "_mirror_lower", lambda r, a: r.startswith("def _mirror_lower(matrix, block=")
     and a.startswith("def _mirror_lower(matrix, block="),
     "the default block size of the triangle copy: any positive block copies the same triangle (tested for blocks around the sizes)"),
    ("sklearn_acil._rls", "_strict_upper", lambda r, a: r.startswith("@functools.lru_cache("),
     "the size of a cache of read-only masks: speed only"),
    ("sklearn_acil._rls", "_plus_gram_of_rows", lambda r, a: _same_without("overwrite_c")(r, a)
     or a == r.replace("overwrite_c=1", "overwrite_c=2"),
     "c is this call's own copy: syrk writing into it or into a new array gives the same numbers"),
    ("sklearn_acil._rls", "woodbury_update", lambda r, a: r.startswith("factor = cholesky(capacitance")
     and _same_without("overwrite")(r, a.replace("overwrite=False", "").replace("overwrite=None", "")),
     "the capacitance is a temporary of this call: factoring it in place or in a copy gives the same factor"),
    ("sklearn_acil._rls", "_upper_factor_of_lower", lambda r, a: _same_without("clean")(r, a) or a == r.replace("clean=0", "clean=1"),
     "dpotrs(lower=0) and the upper triangular solve of the variance read only the factor's upper triangle: "
     "zeroing the other one (clean) changes nothing they read"),
    ("sklearn_acil._rls", "shift_inverse", _same_without("assume_a"),
     "a general LU solve of the symmetric positive definite I + delta K gives the symmetric solve's answer to rounding"),
    ("sklearn_acil._state", "merged", lambda r, a: r.startswith('form = "woodbury" if solver == "woodbury" else "cholesky"')
     and a.startswith('form = "woodbury" if solver == "woodbury" else ') and "cholesky" in a.lower(),
     "merge_states only tests form == 'woodbury': any other value is the Cholesky form"),
    ("sklearn_acil._state", "AnalyticState.initial", _replaced(
        'form = "both" if solver == "auto" else solver',
        'form = "both" if (solver == "auto") and False else solver',
        'form = "XXbothXX" if solver == "auto" else solver', 'form = "BOTH" if solver == "auto" else solver',
        'form = "both" if solver == "XXautoXX" else solver', 'form = "both" if solver == "AUTO" else solver'),
     "_rls.initial_state stores R unless form is 'woodbury' and K unless it is 'cholesky': "
     "'auto' or any other form starts with both, as 'both' does"),
    ("sklearn_acil._state", "AnalyticState.with_reg", lambda r, a: r.startswith("return replace(self, components=components")
     and _same_without("solved")(r, a),
     "every cache entry is keyed by the reg (and gram factor) it was computed at, not by the state's own reg: "
     "the old state's entries are the rebased state's quantities (to the rounding of the shift)"),
    ("sklearn_acil._state", "call_records", lambda r, a: r.startswith("table = np.column_stack(")
     and a.startswith("table = np.column_stack(") and a.count("dtype=np.float64") == 1
     and set(re.findall(r"dtype=([^,)]*)", a)) <= {"np.float64", "None"}
     and _strip_keyword(r, "dtype") == _strip_keyword(a, "dtype"),
     "column_stack promotes the real etas or fingerprints to the other column's float64: the same table"),
    ("sklearn_acil._state", "call_records", _replaced("reshape(-1,", "reshape(-2,"),
     "numpy's reshape infers the dimension given as any negative number, -2 as -1"),
    ("sklearn_acil._state", "_logit_weights", _replaced("xp.where(total_mass > 0, total_mass, 1.0)",
                                                        "xp.where(total_mass > 0, total_mass, 2.0)"),
     "masses are non-negative: a class of total mass 0 has mass 0 in every component, and 0 / 2 = 0 / 1"),
    ("sklearn_acil._state", "_read_only", _replaced('order="C"', 'order="c"'),
     "numpy reads the memory order case-insensitively"),
    ("sklearn_acil._rls", "woodbury_update", lambda r, a: r.startswith("inverse = state.inverse_lower if xp is np")
     and a in (r.replace("xp is np and", "xp is not np and"),
               r.replace("if xp is np and state.has_inverse else", "if (xp is np and state.has_inverse) and False else")),
     "inverse_of gives the full K, whose lower triangle (all the numpy update reads) is inverse_lower's; "
     "off numpy they are one array: the mirrored copy costs time only"),
    ("sklearn_acil._rls", "woodbury_update", _replaced("X if eta == 1.0 else", "X if (eta == 1.0) and False else"),
     "the eta = 1 shortcut only skips multiplying by sqrt(1) = 1"),
    ("sklearn_acil._rls", "woodbury_update", _replaced("if sparse.issparse(Y):", "if sparse.issparse(None):"),
     "a sparse Y minus the dense Z W is the same dense residual, and X^T Y of a sparse Y is float64 anyway: "
     "making Y dense first saves the sparse products' time"),
    ("sklearn_acil._state", "_column_norms", _replaced('"ij,ij->j"', '"IJ,IJ->J"'),
     "einsum labels are letters of either case: the same contraction"),
    ("sklearn_acil._state", "AnalyticState.logit_weights|AnalyticState._solvers|AnalyticState.feature_statistics",
     lambda r, a: r.startswith("key = _cache_key(") and a.startswith("key = _cache_key(")
     and re.search(r'_cache_key\((None|"XX\w+XX"|"[A-Z_]+"), (reg|gram_factor)\)', a) is not None,
     "the cache key is written and read in this method only: under another name it is the same cache"),
    ("sklearn_acil._state", "AnalyticState.feature_statistics", _replaced("add_to_diagonal(gram - 0.0,", "add_to_diagonal(gram + 0.0,"),
     "the - 0.0 only makes the copy that add_to_diagonal writes into; + 0.0 makes the same copy "
     "(it may turn a -0.0 into +0.0, which compares equal and sums alike)"),
    ("sklearn_acil._state", "AnalyticState.feature_statistics",
     _replaced("counts[learned] if xp is np else", "counts[learned] if (xp is np) and False else"),
     "on numpy the portable learned_columns(counts[None, :], learned)[0] is counts[learned]: the numpy branch is a shortcut"),
    ("sklearn_acil._rls", "_mirror_lower", _replaced("range(0, size, block)", "range(0, size, )"),
     "blocks that start at every row overlap, and each copies the same triangle entries: speed only"),
    ("sklearn_acil._rls", "gram_update", _replaced("state.precision_lower if state.has_precision else",
                                                   "state.precision_lower if (state.has_precision) and False else"),
     "precision_of gives the full R, whose lower triangle (all the update reads) is precision_lower's: time only"),
    ("sklearn_acil._mixture", "fit_partition", _same_without("n_init"),
     "n_init='auto' is KMeans' default"),
    ("sklearn_acil._targets", "mix_targets", _same_without("axis"),
     "sklearn's normalize defaults to axis=1"),
    ("sklearn_acil._targets", "cosine_logits", _same_without("norm"),
     "sklearn's normalize defaults to norm='l2'"),
    ("sklearn_acil.alignment._task", "_class_prototypes", _same_without("dtype"),
     "X is always the float64 copy, and np.zeros defaults to float64"),
    ("sklearn_acil.alignment._base", "_TaskAligner._learn_call", _replaced("_learn_first_call(X, y)", "_learn_first_call(X, None)"),
     "the first call stores moments only; no first-call learner reads y"),
    ("sklearn_acil.alignment._task", "_learn_first_call", _replaced("_learn_first_call(X, y)", "_learn_first_call(X, None)"),
     "the first call stores moments only; no first-call learner reads y"),
    ("sklearn_acil._rls", "add_statistics", lambda r, a: r.startswith("def add_statistics(")
     and _strip_keyword(r, "form") == _strip_keyword(a, "form"),
     "the body only tests form == 'woodbury': any other default value means the Cholesky form"),
    ("baselines._buffer", "add", lambda r, a: _strip_keyword(r, "dtype") == _strip_keyword(a, "dtype")
     and "asarray(" in r,
     "rows, labels, logits and scores are copied into arrays preallocated with the storage dtype"),
    ("baselines._buffer", "add", lambda r, a: "np.full(len(y), -1" in r
     and _strip_keyword(r, "dtype") == _strip_keyword(a, "dtype"),
     "np.full with an integer fill value is int64 already"),
    ("baselines._buffer", "add", _replaced("np.full(len(y), np.nan)", "np.full(len(y), None)"),
     "assigning None into the float64 score array stores NaN"),
    ("baselines._buffer", "add", _replaced("slot = -1", "slot = -2"),
     "any negative slot means 'not kept' and is never written to the returned slots"),
    ("baselines._buffer", "remap_classes", lambda r, a: "np.asarray(position" in r
     and _strip_keyword(r, "dtype") == _strip_keyword(a, "dtype"),
     "positions of old classes are integer (searchsorted) and never empty: asarray keeps them int64"),
    ("baselines._buffer", "update_scores", lambda r, a: r.endswith("np.asarray(scores, dtype=float)")
     and a.startswith(r[: r.index("= np.asarray(scores")]) and _strip_keyword(r, "dtype") == _strip_keyword(a, "dtype"),
     "scores are written into the float64 score array, which casts them"),
    ("baselines._buffer", "sample", _replaced("replace=False", "replace=None"),
     "None is falsy: draws without replacement either way"),
]


def _matches(pattern, text):
    return pattern == "*" or re.fullmatch(pattern, text) is not None


def _changed_lines(diff):
    removed = [line[1:].strip() for line in diff.splitlines() if line.startswith("-") and not line.startswith("---")]
    added = [line[1:].strip() for line in diff.splitlines() if line.startswith("+") and not line.startswith("+++")]
    return " ".join(removed), " ".join(added)


def equivalence_reason(mutant_name, diff):
    module, _, rest = mutant_name.partition(".x")
    rest = re.sub(r"__mutmut_\d+$", "", rest)
    # mutmut names a function x_<name> and a method xǁ<class>ǁ<name>; a rule's function
    # pattern matches <name>, or <class>.<name> for a method.
    parts = rest.split("ǁ")
    names = [parts[-1], f"{parts[1]}.{parts[2]}"] if len(parts) == 3 else [rest[1:]]
    removed, added = _changed_lines(diff)
    for rule_module, function_pattern, rule, reason in EQUIVALENT:
        if (_matches(rule_module, module) and any(_matches(function_pattern, n) for n in names)
                and rule(removed, added)):
            return reason
    return None


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("patterns", nargs="*", default=["*"],
                        help="mutant name patterns, as for mutmut run (default: every mutant)")
    parser.add_argument("--quiet", action="store_true", help="print the table only")
    args = parser.parse_args(argv)
    # Imported here: the rules above are plain Python, testable without mutmut.
    from mutmut.__main__ import SourceFileMutationData, status_by_exit_code, walk_mutatable_files
    from mutmut.configuration import config
    from mutmut.mutation.diff_apply import get_diff_for_mutant

    config()
    counts = defaultdict(Counter)
    equivalents, survivors = [], []
    not_run = 0
    for path in walk_mutatable_files():
        data = SourceFileMutationData(path=path)
        data.load()
        module = str(path).removesuffix(".py").replace("/", ".")
        for name, exit_code in sorted(data.exit_code_by_key.items()):
            if not any(fnmatch.fnmatch(name, pattern) for pattern in args.patterns):
                continue
            status = status_by_exit_code[exit_code]
            if status in ("survived", "no tests", "not checked"):
                diff = get_diff_for_mutant(name, path=path)
                reason = equivalence_reason(name, diff)
                if reason:
                    not_run += status == "not checked"
                    status = "equivalent"
                    equivalents.append((name, reason, diff))
                elif status != "not checked":
                    survivors.append((name, diff))
            counts[module][status] += 1

    header = f"{'module':28s} {'mutants':>7s} {'killed':>6s} {'timeout':>7s} {'equiv.':>6s} {'surv.':>5s} {'other':>5s} {'kill rate':>9s}"
    print(header)
    total = Counter()
    for module in sorted(counts):
        total.update(counts[module])
        print(_row(module, counts[module]))
    print(_row("all", total))
    if not_run:
        print(f"({not_run} of the equivalent mutants were not run: tools/mutation_run.py leaves out what a rule matches)")
    if not args.quiet:
        print(f"\nEquivalent mutants ({len(equivalents)}):")
        for name, reason, _ in equivalents:
            print(f"  {name}: {reason}")
        print(f"\nSurvivors ({len(survivors)}):")
        for name, diff in survivors:
            print(f"  {name}")
            print("\n".join("      " + line for line in diff.splitlines() if line[:1] in "+-" and line[:3] not in ("+++", "---")))
    return 0


def _row(module, c):
    n = sum(c.values())
    detected = c["killed"] + c["timeout"]
    other = n - detected - c["equivalent"] - c["survived"] - c["no tests"]
    denominator = n - c["equivalent"]
    rate = f"{100 * detected / denominator:.1f}%" if denominator else "-"
    return (f"{module:28s} {n:7d} {c['killed']:6d} {c['timeout']:7d} {c['equivalent']:6d} "
            f"{c['survived'] + c['no tests']:5d} {other:5d} {rate:>9s}")


if __name__ == "__main__":
    sys.exit(main())
