"""Benchmark harness of contin: ``python -m bench`` (``make bench``) from the repository root.

Measures, in one process and one run, on the drill-string pendulum (printed convention, base values):

1. the Omega2 branch of the stick-slip cycle from 3 to the fold,
2. the one-parameter fold in Omega2 (``locate_fold``),
3. the (k2, Omega2) fold curve over k2 in [-0.5, 3] (>= 100 points),
4. the same three with a plain scipy baseline (``solve_ivp`` with events inside ``brentq``,
   :mod:`bench.baseline`), with the ratio contin/scipy from the same run,
5. cold start: a fresh ``contin fold drillstring --param Omega2 --json`` process with an empty
   and a warm compiled-function cache (``CONTIN_CACHE_DIR``),

plus the per-point cost of a long branch at 50, 200 and 800 points, memory for each, and a
cProfile of the warm branch and fold curve.  Errors are taken against the closed form for
k2 = 0 (:mod:`bench.closed_form`) and against a tight scipy reference (rtol = atol = 1e-12,
brentq xtol = 1e-13) for k2 != 0.

Warm in-process numbers are medians of repeated runs after one untimed run; before them a child
process fills the compiled-function cache (``CONTIN_COMPILE=sync``; ``--no-prime`` skips it), and
the header says whether the in-process runs used compiled or virtual-machine functions.  Wall and
cpu time are both reported: on a busy machine the cpu rows are the steadier ones.

Output: a table on stdout (progress on stderr) and ``bench/results/latest.json``, written
atomically.  ``--quick`` is a smoke run of a few seconds (fewer repeats, 5 baseline k2 values,
no priming, no profile, ``CONTIN_COMPILE=off`` unless set, so that no background compilation
outlives it), written to ``bench/results/quick.json``; ``--out`` overrides the file.
Targets are printed next to the measurements; they are not asserted.  The exit status is 1 only
when a part of the benchmark failed to run (the others still run and are reported).
"""
