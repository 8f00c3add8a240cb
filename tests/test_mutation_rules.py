"""The equivalence rules of ``tools/mutation_score.py`` match what they name and no more.

A rule that matches too much hides a real bug from the mutation score (the first
``lower`` rule also matched ``solve_triangular(..., lower=True)`` dropped), so each
family is tested on a mutant it must take and a near miss it must leave.
"""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("mutation_score", ROOT / "tools" / "mutation_score.py")
mutation_score = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mutation_score)


def _diff(removed, added):
    return f"--- a.py\n+++ a.py\n@@ -1 +1 @@\n-    {removed}\n+    {added}"


@pytest.mark.parametrize(
    ("name", "removed", "added"),
    [
        ("sklearn_acil._rls.x_cholesky_solve__mutmut_3",
         "lapack.dpotrs(factor, rhs, lower=0)", "lapack.dpotrs(factor, rhs, )"),
        ("sklearn_acil._rls.x_in_compute_dtype__mutmut_1",
         "linalg.solve(a, b, check_finite=False)", "linalg.solve(a, b, check_finite=True)"),
        ("sklearn_acil._state.xǁAnalyticStateǁweights__mutmut_1",
         "n = precision.shape[0]", "n = precision.shape[1]"),
        ("sklearn_acil._rls.x_weights_solver__mutmut_21",
         "precision = state.precision_lower if xp is np else state.precision",
         "precision = state.precision_lower if xp is not np else state.precision"),
    ],
)
def test_rules_take_the_mutants_they_name(name, removed, added):
    assert mutation_score.equivalence_reason(name, _diff(removed, added))


@pytest.mark.parametrize(
    ("name", "removed", "added"),
    [
        # _lower_solver's triangular solve: lower=True dropped solves with L^T, a real bug
        ("sklearn_acil._rls.x__lower_solver__mutmut_9",
         "return lambda rhs: linalg.solve_triangular(factor, rhs, lower=True, check_finite=False)",
         "return lambda rhs: linalg.solve_triangular(factor, rhs, check_finite=False)"),
        ("sklearn_acil._rls.x__lower_solver__mutmut_10",
         "return lambda rhs: linalg.solve_triangular(factor, rhs, lower=True, check_finite=False)",
         "return lambda rhs: linalg.solve_triangular(factor, rhs, lower=False, check_finite=False)"),
        # a keyword whose name ends in "lower" is not the lower flag
        ("sklearn_acil._rls.x_f__mutmut_1", "g(x, precision_lower=0)", "g(x, )"),
        # check_finite dropped together with another change
        ("sklearn_acil._rls.x_f__mutmut_2",
         "linalg.solve(a, b, check_finite=False)", "linalg.solve(b, a, check_finite=True)"),
        # weights_solver's branch on the stored form swapped another way than the rule names
        ("sklearn_acil._rls.x_weights_solver__mutmut_8",
         "precision = state.precision_lower if xp is np else state.precision",
         "precision = state.precision if xp is np else state.precision_lower"),
        # shape of a rectangular array
        ("sklearn_acil._rls.x_f__mutmut_3", "n = rows.shape[0]", "n = rows.shape[1]"),
        # the capacitance factor's rule names _lower_solver only
        ("sklearn_acil._rls.x_f__mutmut_4", "n = factor.shape[0]", "n = factor.shape[1]"),
    ],
)
def test_rules_leave_near_misses_to_the_tests(name, removed, added):
    assert mutation_score.equivalence_reason(name, _diff(removed, added)) is None


def test_method_names_match_class_dot_method_patterns():
    diff = _diff("x = 1", "x = 2")
    rule = ("sklearn_acil._state", "AnalyticState.weights", lambda r, a: True, "reason")
    mutation_score.EQUIVALENT.append(rule)
    try:
        assert mutation_score.equivalence_reason("sklearn_acil._state.xǁAnalyticStateǁweights__mutmut_7", diff)
        assert mutation_score.equivalence_reason("sklearn_acil._state.xǁOtherǁweights__mutmut_7", diff) is None
    finally:
        mutation_score.EQUIVALENT.remove(rule)
