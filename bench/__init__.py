"""Benchmark harness of contin: ``python -m bench`` (``make bench``) from the repository root.

One process, one run; every figure is printed with its issue-11 target beside it and the
closing summary says which targets are met.  Jobs (one module each, run in this order):

``branch``      the Omega2 branch of the pendulum's stick-slip cycle from 3 to the fold, with
                a plain scipy baseline (one simulated period per point, :mod:`bench.baseline`);
``fold``        one fold located in Omega2 (``locate_fold``), against brentq on the scipy
                baseline;
``fold_curve``  the (k2, Omega2) fold curve over k2 in [-0.5, 3] (>= 100 points), against the
                brentq fold at 50 k2 values;
``scaling``     per-point cost of a long branch (50, 200, 800 points), and the lumped
                drill-string with N = 1, 2, 4, 8, 16 elements: build, per point, per fold
                against N, with the fitted exponent and a profile per N;
``profile``     cProfile of the warm branch and fold curve (own time by kind, contin's
                functions by cumulative time);
``models``      start-up inside fresh interpreters: ``import contin``, ``import contin.cli``,
                model, first problem, first and second locate; ``-X importtime``;
``cold``        ``contin fold drillstring --param Omega2 --json`` as a whole process with an
                empty and a warm compiled-function cache;
``auto``        AUTO-07p side by side on the same jobs, when ``CONTIN_AUTO_DIR`` names an
                AUTO-07p build (skipped with a note otherwise; see :mod:`bench.auto`);
``sweep``       ``bench/sweep.py`` when present (its ``run()`` returns rows).

Ratios (contin/scipy, contin/AUTO) are measured in the same run.  Errors are taken against
the closed form for k2 = 0 (:mod:`bench.closed_form`) and a tight scipy reference (rtol =
atol = 1e-12, brentq xtol = 1e-13) for k2 != 0.  Warm in-process numbers are medians of
repeated runs after one untimed run; before them a child process fills the compiled-function
cache (``CONTIN_COMPILE=sync``; ``--no-prime`` skips it).

Output: the tables on stdout (progress on stderr) and ``bench/results/latest.json``, written
atomically.  ``--quick`` is a smoke run (fewer repeats, no priming, no profile,
``CONTIN_COMPILE=off`` unless set) written to ``bench/results/quick.json``; ``--out``
overrides the file, ``--only branch,fold`` runs some jobs, ``--no-cold``, ``--no-auto``,
``--no-profile``, ``--no-scaling`` skip one.  Targets are never asserted; the exit status is 1
only when a job failed to run (the others still run and are reported).  See bench/README.md.
"""
