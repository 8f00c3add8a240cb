"""Run ``mutmut`` on the named mutants, leaving out those a rule already calls equivalent.

Run from the project root (see CONTRIBUTING.md, "Mutation testing")::

    python tools/mutation_run.py "sklearn_acil._rls.*" "sklearn_acil._state.*"
    python tools/mutation_run.py --run-equivalents "sklearn_acil._rls.*"

An equivalent mutant cannot fail a test, so ``mutmut`` runs every test that covers its
function before calling it a survivor: for the core's most used functions that is about
a minute of tests a mutant, and the hundred-odd equivalent mutants of ``_rls`` and
``_state`` were most of the run's time. This command generates the mutants, reads each
one's diff, and hands ``mutmut run`` only those no rule of ``tools/mutation_score.py``
matches; ``mutation_score.py`` then counts the ones left out as equivalent, with the
rule's reason. ``--run-equivalents`` runs them as well, which is how a rule that matches
too much is found (a mutant a rule calls equivalent that a test kills is counted
killed, and the rule should be narrowed).
"""

import argparse
import fnmatch
import subprocess
import sys
from os import makedirs
from pathlib import Path

from mutmut.__main__ import (
    copy_also_copy_files,
    copy_src_dir,
    create_mutants,
    setup_source_paths,
    store_lines_covered_by_tests,
)
from mutmut.configuration import config, get_mutants_dir
from mutmut.mutation.data import SourceFileMutationData
from mutmut.mutation.diff_apply import get_diff_for_mutant
from mutmut.mutation.trampoline import set_mutant_under_test
from mutmut.utils.file_utils import walk_mutatable_files

sys.path.insert(0, str(Path(__file__).parent))
from mutation_score import equivalence_reason  # noqa: E402


def generated_mutants(max_children):
    """Every mutant's name and its source file, generated as ``mutmut run`` does first."""
    set_mutant_under_test("mutant_generation")
    config()
    makedirs(get_mutants_dir(), exist_ok=True)
    copy_src_dir()
    copy_also_copy_files()
    setup_source_paths()
    store_lines_covered_by_tests()
    create_mutants(max_children)
    for path in walk_mutatable_files():
        data = SourceFileMutationData(path=path)
        data.load()
        for name in sorted(data.exit_code_by_key):
            yield name, path


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("patterns", nargs="*", default=["*"],
                        help="mutant name patterns, as for mutmut run (default: every mutant)")
    parser.add_argument("--max-children", type=int, default=2, help="parallel workers (default 2)")
    parser.add_argument("--run-equivalents", action="store_true",
                        help="also run the mutants a rule calls equivalent")
    args = parser.parse_args(argv)

    chosen, left_out = [], 0
    for name, path in generated_mutants(args.max_children):
        if not any(fnmatch.fnmatch(name, pattern) for pattern in args.patterns):
            continue
        if not args.run_equivalents and equivalence_reason(name, get_diff_for_mutant(name, path=path)):
            left_out += 1
            continue
        chosen.append(name)
    print(f"{len(chosen) + left_out} mutants match; {left_out} equivalent by a rule are left out; "
          f"running {len(chosen)}", flush=True)
    if not chosen:
        return 0
    mutmut = [sys.executable, "-c", "from mutmut.__main__ import cli; cli()"]
    return subprocess.call([*mutmut, "run", "--max-children", str(args.max_children), *chosen])


if __name__ == "__main__":
    sys.exit(main())
