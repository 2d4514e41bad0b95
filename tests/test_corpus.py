"""Issue 12, "Done when": a corpus of mutated design and study files (tests/corpus.py) gives no
traceback, no exit 3, no hang and no partial results folder.

The full corpus, seed 0, 1200 cases (results/fuzz_corpus.md, ``pytest -m slow``): 1543 commands
(``vipopt check`` of 354 designs, ``vipopt run`` of 1181 studies, 8 other command lines); exit 0: 172
(20 of them optimize, pareto or attitude_loop studies with the solver stubbed), exit 1: 41 (40 checks
with a failing requirement, 1 numerical failure), exit 2: 1330, exit 3: 0, tracebacks: 0, hangs
(over 60 s): 0, partial folders: 0, extra stderr lines: 0; 100 to 160 s on 2 cores. Seeds 1 and 2
(1500 cases each) were run as well. The corpus found four defects, fixed with tests in
tests/test_input_limits.py: a symlink loop as a study's design (exit 3), a newline in a path or key
(two error lines), a NumPy warning before a numerical failure (stiffness 5e-324) and a matplotlib
warning from a 2-D sweep of that design.
"""

from collections import Counter

import pytest

import corpus

SEED = 0
FULL = 1200
SAMPLE = 120


def _defects(outcomes):
    return "\n".join(f"case {o.index} ({o.operator}, {o.target}, {o.detail!r}): {o.defects}, exit {o.code}, "
                     f"stderr {o.stderr[-500:]!r}" for o in outcomes if o.defects)


def test_the_corpus_has_every_mutation_of_issue_12():
    """Every operator, every study kind and each of issue 12's bad inputs is among the 1200 cases."""
    cases = corpus.make_corpus(FULL, SEED)
    assert Counter(c.operator for c in cases).keys() == corpus.OPERATORS.keys()
    assert {c.target for c in cases} == {"design"} | {f"study:{k}" for k in corpus.BASE_STUDIES}
    details = " ".join(c.detail for c in cases)
    for fragment in ["zero", "fifo", "binary", "utf16", "latin1", '"zero.toml"', '"fifo.toml"', "array 5000 deep",
                     "inline table 5000 deep", "5000-digit integer", "design.toml\\u0000", "a\\u0000b", '"' + "a" * 30,
                     'name = "a\\nb"', 'name = "   "', 'name = "-rf"', 'name = "*"', 'name = "~x"', "points = 1000000000",
                     "samples = 1000000000", "scan_points = 1000000000000", "duration_s = 1e7",
                     "phase_samples = 1000000000000", "points = 100000 }\ny", '["x", "x"]', "stiffness_n_per_m = 1e308",
                     "[1e308, 0.0, 0.0]", "-> -1", "= 0", "= 1e300", "= nan", "= inf", '= "text"', "= []", "= {}",
                     "= true", "= { a = 1 }", "dropped", " -> ", "no =", "twice", "cut at byte", "' at "]:
        assert fragment in details, fragment
    files = lambda c: tuple(v if isinstance(v, bytes) else (type(v).__name__, str(v)) for v in c.files.values())
    assert len({(c.target, *files(c), *map(tuple, c.commands)) for c in cases}) > 0.9 * FULL  # few repeats


def test_a_sample_of_the_corpus_has_no_defect():
    """The first 220 cases, the 173 listed ones (each of issue 12's bad inputs) and 47 random ones (about
    25 s): no traceback, exit 3, hang, extra stderr line or partial folder."""
    outcomes = corpus.run_corpus(range(SAMPLE), SEED, timeout=60.0)
    assert len({o.index for o in outcomes}) == SAMPLE
    assert not any(o.defects for o in outcomes), _defects(outcomes)


@pytest.mark.slow
def test_the_full_corpus_has_no_defect():
    """All 1200 cases, in two processes (100 to 160 s on 2 cores)."""
    outcomes = corpus.run_parallel(FULL, SEED, jobs=2, timeout=60.0)
    s = corpus.summary(outcomes)
    assert s["cases"] == FULL
    assert s["defective_commands"] == 0, _defects(outcomes)
