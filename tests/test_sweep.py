"""contin.sweep and contin.studies: sweeps on any executor, warm starts, files, resume.

References: the k2 = 0 closed form of ``reference.py`` (independent of contin) for every
fold; a single :func:`contin.basins.basins` call on the whole grid for the chunked basin
map (every state is simulated independently, so the blocks must agree exactly).
"""
from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import reference
from contin import basins, cli, studies, sweep
from contin.errors import OptionError

SPEC = sweep.ModelSpec("contin.models.drillstring:pendulum", {"convention": "printed"})
HERE = Path(__file__).resolve().parent
# 12 parameter sets around the base values: 3 chunks of 4
TASKS = [{"c1": c1, "k1": k1} for c1 in (36.0, 40.0, 44.0, 48.0) for k1 in (440.0, 473.0, 510.0)]


def closed_form_fold(task):
    return reference.ClosedForm("printed", **task).fold("Omega2").value


def _check_against_closed_form(res, tasks):
    assert res.n_failed == 0, res.summary()
    for t, r in zip(tasks, res.results):        # input order: each result is its own task's
        assert abs(r["Omega2"] - closed_form_fold(t)) < 1e-9, (t, r)


@pytest.fixture(scope="module")
def serial():
    res = sweep.run(sweep.FoldJob(SPEC, "Omega2", warm=True), TASKS, executor=None, chunk_size=4)
    _check_against_closed_form(res, TASKS)
    return res


def test_warm_starts_agree_with_the_closed_form(serial):
    """Every task is Newton from a neighbour (or from the seed: the first task, located once
    by the driver), all agree with the closed form; a cold sweep (no warm start) gives the
    same folds."""
    methods = [r["method"] for r in serial.results]
    assert methods.count("newton") == 12
    assert all(1 <= r["iterations"] <= 8 for r in serial.results if r["method"] == "newton")
    cold = sweep.run(sweep.FoldJob(SPEC, "Omega2"), TASKS, executor=None, chunk_size=4)   # the default
    assert [r["method"] for r in cold.results] == ["locate"] * len(TASKS)
    assert np.allclose(cold.values("Omega2"), serial.values("Omega2"), rtol=0, atol=1e-11)


def test_process_pool_gives_identical_results(serial):
    with cf.ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        res = sweep.run(sweep.FoldJob(SPEC, "Omega2", warm=True), TASKS, executor=pool, chunk_size=4)
    assert res.results == serial.results and res.failures == serial.failures


def test_dask_local_cluster_gives_identical_results(serial):
    distributed = pytest.importorskip(
        "distributed", reason="dask.distributed is not installed (pip install 'contin[dask]')")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        res = sweep.run(sweep.FoldJob(SPEC, "Omega2", warm=True), TASKS, executor=client.get_executor(),
                        chunk_size=4)
    assert res.results == serial.results and res.failures == serial.failures


def test_failures_are_recorded_and_the_sweep_completes():
    tasks = [{"c1": 40.0}, {"c1": -5.0}, {"bogus": 1.0}, {"c1": 44.0}, "not a dict", {"c1": 42.0}]
    res = sweep.run(sweep.FoldJob(SPEC, "Omega2", bounds=(4.0, 6.0)), tasks, executor=None,
                    chunk_size=3)
    assert [f.index for f in res.failures] == [1, 2, 4]
    assert [f.error for f in res.failures] == ["ParameterError", "ParameterError", "OptionError"]
    assert "c1" in res.failures[0].message and "bogus" in res.failures[1].message
    assert res.failures[0].task == {"c1": -5.0}
    assert list(res.ok) == [True, False, False, True, False, True]
    for i in (0, 3, 5):
        assert abs(res.results[i]["Omega2"] - closed_form_fold(tasks[i])) < 1e-9
    text = res.summary()
    assert "3 of 6 tasks succeeded, 3 failed" in text
    # grouped by reason: out of range, unknown name, not a dict
    assert "1 x ParameterError: parameter c1 = -5.0 is outside" in text
    assert "1 x ParameterError: unknown parameter 'bogus'" in text and "1 x OptionError" in text
    # a fold outside the bounds is a NoSolution of that task only
    far = sweep.run(sweep.FoldJob(SPEC, "Omega2", bounds=(4.0, 6.0)), [{"c1": 42.0}, {"c1": 20.0}],
                    executor=None, chunk_size=2)
    assert [f.error for f in far.failures] == ["NoSolution"] and far.results[0] is not None


def test_a_job_that_cannot_start_fails_every_task_and_writes_nothing(tmp_path):
    spec = sweep.ModelSpec("sweep_helpers:broken_factory", {})
    res = sweep.run(sweep.FoldJob(spec, "Omega2"), [{"c1": 1.0}] * 3, executor=None, chunk_size=2,
                    out=tmp_path / "s")
    assert res.n_failed == 3 and {f.error for f in res.failures} == {"RuntimeError"}
    assert not list((tmp_path / "s").glob("chunk-*.json"))     # computed again on resume


def test_killed_sweep_resumes_to_the_same_result(tmp_path):
    """A sweep in a child process is killed (SIGKILL) after some chunks were written; the
    resumed sweep computes only the others and assembles what an uninterrupted run does."""
    tasks = [{"c1": c} for c in np.linspace(36.0, 48.0, 11).tolist()] + [{"c1": -1.0}]
    out = tmp_path / "killed"
    code = textwrap.dedent(f"""
        import sys
        sys.path.insert(0, {str(HERE)!r})
        from contin import sweep
        from sweep_helpers import SlowFoldJob
        spec = sweep.ModelSpec({SPEC.factory!r}, {dict(SPEC.kwargs)!r})
        sweep.run(SlowFoldJob(spec, "Omega2", delay=0.15), {tasks!r}, executor=None,
                  chunk_size=2, out={str(out)!r}, progress=False)
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], env=dict(os.environ))
    try:
        deadline = time.time() + 60
        while len(list(out.glob("chunk-*.json"))) < 2:
            assert proc.poll() is None, "the sweep ended before it was killed"
            assert time.time() < deadline
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    before = {p.name: p.read_bytes() for p in out.glob("chunk-*.json")}
    assert 2 <= len(before) < 6
    assert not list(out.glob(".*.tmp"))            # atomic writes: no partial file left

    from sweep_helpers import SlowFoldJob
    job = SlowFoldJob(SPEC, "Omega2", delay=0.0)
    with pytest.raises(OptionError, match="already holds a sweep"):
        sweep.run(job, tasks, executor=None, chunk_size=2, out=out)
    with pytest.raises(OptionError, match="different sweep"):
        sweep.run(job, tasks[:-1], executor=None, chunk_size=2, out=out, resume=True)
    resumed = sweep.run(job, tasks, executor=None, chunk_size=2, out=out, resume=True)
    assert resumed.reused == len(before) and resumed.computed == 6 - len(before)
    assert {p.name: p.read_bytes() for p in out.glob("chunk-*.json") if p.name in before} == before
    again = sweep.run(job, tasks, executor=None, out=out, resume=True)   # chunk size of the run
    assert again.reused == 6 and again.computed == 0 and again.results == resumed.results
    whole = sweep.run(job, tasks, executor=None, chunk_size=2, out=tmp_path / "whole")
    assert resumed.results == whole.results and resumed.failures == whole.failures
    assert [f.index for f in resumed.failures] == [11]
    _check_against_closed_form(sweep.SweepResult(tasks[:-1], resumed.results[:-1], [], [], []),
                               tasks[:-1])


def test_chunked_basins_equal_one_call_on_the_whole_grid():
    att = [{"kind": "entered", "mode": "stick", "name": "stick-slip"},
           {"kind": "equilibrium", "object": "fixed-point", "tol": 0.3, "name": "fixed point"}]
    kw = dict(t_end=30.0, dt=0.02, mode0="slip", values={"Omega2": 4.0})
    bs = studies.basin_map(SPEC, ("phi", -2.0, 12.0), ("w", -3.0, 8.0), att, resolution=(21, 17),
                           rows_per_task=4, executor=None, **kw)
    assert len(bs.sweep.tasks) == 5 and bs.sweep.n_failed == 0
    m = SPEC.build()
    psi, w = reference.ClosedForm("printed", Omega2=4.0).fixed_point()   # physical twist psi
    fp = (reference.mirror_constant(reference.parameters("printed")) - psi, w)  # printed phi = C - psi
    whole = basins.basins(m, ("phi", -2.0, 12.0), ("w", -3.0, 8.0),
                          [basins.entered("stick", "stick-slip"),
                           basins.near(np.array(fp), 0.3, "fixed point", mode="slip", absorbing=True)],
                          resolution=(21, 17), progress=False, **kw)
    assert bs.names == whole.names
    assert np.array_equal(bs.labels, whole.labels)
    assert 0.05 < bs.fraction("fixed point") < 0.9 and 0.3 < bs.fraction("stick-slip") < 0.95


def test_uncertainty_is_reproducible_and_matches_the_closed_form(tmp_path):
    dists = {"J1": ("normal", 374.0, 15.0), "c1": ("uniform", 38.0, 46.0), "k1": "lognormal:473:0.05"}
    a = studies.uncertainty(SPEC, "Omega2", dists, 16, seed=3, executor=None, chunk_size=8)
    b = studies.uncertainty(SPEC, "Omega2", dists, 16, seed=3, executor=None, chunk_size=8)
    assert a.samples == b.samples and np.array_equal(a.values, b.values)
    assert studies.sample(dists, 16, seed=4) != a.samples
    for s, v in zip(a.samples, a.values):
        assert abs(v - closed_form_fold(s)) < 1e-9
    assert a.quantiles[0.5] == pytest.approx(float(np.median(a.values)), abs=0)
    path = studies.plot_uncertainty(a, tmp_path / "h.png")
    assert Path(path).stat().st_size > 1000


def test_fold_surface_curves_start_at_the_closed_form_fold(tmp_path):
    s = studies.fold_surface(SPEC, "Omega2", "k2", (-0.2, 0.4), "c1", [38.0, 46.0], executor=None)
    assert s.sweep.n_failed == 0
    for c1, c in zip(s.values, s.curves):
        assert abs(c["fold"] - closed_form_fold({"c1": c1})) < 1e-9
        k2, om = c["k2"], c["Omega2"]
        assert k2.min() == pytest.approx(-0.2) and k2.max() == pytest.approx(0.4)
        assert abs(np.interp(0.0, k2, om) - c["fold"]) < 1e-4     # the curve passes the fold
    X, Y, Z = s.grid(11)
    assert np.isfinite(Z).all() and Z.shape == (2, 11)
    assert Path(studies.plot_fold_surface(s, tmp_path / "s.png")).stat().st_size > 1000


def test_encoding_round_trip_is_exact():
    obj = {"a": [0.1, 1 / 3, 1e-300, float("nan"), float("inf")], "b": np.arange(6, dtype=np.int8).reshape(2, 3),
           "c": np.array([np.pi, -0.0]), "d": np.float64(2.5), "e": "x"}
    back = sweep.decode(sweep.encode(obj))
    assert back["a"][:3] == obj["a"][:3] and np.isnan(back["a"][3]) and back["a"][4] == float("inf")
    assert back["b"].dtype == np.int8 and np.array_equal(back["b"], obj["b"])
    assert back["c"].tobytes() == obj["c"].tobytes() and back["d"] == 2.5
    order = sweep.morton_order(np.random.default_rng(0).uniform(size=(50, 3)))
    assert sorted(order) == list(range(50))


def test_bad_arguments_are_refused(tmp_path):
    with pytest.raises(OptionError, match="chunk_size"):
        sweep.run(sweep.FoldJob(SPEC, "Omega2"), TASKS, executor=None, chunk_size=0)
    with pytest.raises(OptionError, match="importable top-level"):
        sweep.run(lambda t: t, [1], executor=None)
    with pytest.raises(OptionError, match="executor"):
        sweep.run(sweep.FoldJob(SPEC, "Omega2"), TASKS, executor=object())
    with pytest.raises(OptionError, match="distribution"):
        studies.sample({"J1": "gauss:1:2"}, 3)
    (tmp_path / "f").write_text("")
    with pytest.raises(Exception, match="not a folder"):
        sweep.run(sweep.FoldJob(SPEC, "Omega2"), TASKS, executor=None, out=tmp_path / "f")


def test_cli_sweep_and_basins(tmp_path, capsys):
    out = tmp_path / "grid"
    code = cli.main(["sweep", "drillstring", "--locate", "Omega2", "--grid", "c1=38:46:3",
                     "--out", str(out), "--workers", "0", "--quiet"])
    text = capsys.readouterr()
    assert code == 0, text.err
    rows = (out / "folds.csv").read_text().splitlines()
    assert rows[0].startswith("c1,Omega2,")
    for row in rows[1:]:
        c1, om = (float(v) for v in row.split(",")[:2])
        assert abs(om - closed_form_fold({"c1": c1})) < 1e-9
    assert "3 of 3 tasks succeeded" in text.out
    # the same folder again: refused without --resume, nothing recomputed with it
    assert cli.main(["sweep", "drillstring", "--locate", "Omega2", "--grid", "c1=38:46:3",
                     "--out", str(out), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert "--resume" in err and len(err.strip().splitlines()) == 1
    assert cli.main(["sweep", "drillstring", "--locate", "Omega2", "--grid", "c1=38:46:3",
                     "--out", str(out), "--workers", "0", "--resume", "--quiet"]) == 0
    assert "0 computed, 3 reused" in capsys.readouterr().out
    for bad in (["--grid", "c1=38:46"], ["--grid", "c1=38:46:3", "--sample", "J1=normal:1:1"],
                ["--grid", "nope=1:2:3"], ["--sample", "J1=normal:374:10"]):
        assert cli.main(["sweep", "drillstring", "--locate", "Omega2", *bad, "--out",
                         str(tmp_path / "bad"), "--workers", "0"]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    code = cli.main(["basins", "drillstring", "--x", "phi=-2:12", "--y", "w=-3:8", "--resolution",
                     "12x10", "--attractor", "entered:stick:stick-slip", "--attractor",
                     "equilibrium:fixed-point:0.3", "--t-end", "20", "--dt", "0.05", "--mode0",
                     "slip", "--set", "Omega2=4", "--out", str(tmp_path / "b"), "--workers", "0",
                     "--quiet", "--no-figure"])
    assert code == 0, capsys.readouterr().err
    with np.load(tmp_path / "b" / "basins.npz") as z:
        assert z["labels"].shape == (10, 12) and list(z["names"]) == ["stick-slip", "fixed-point"]


def test_a_warm_start_that_fails_falls_back_to_a_full_locate():
    """A neighbour whose unknowns are garbage (Newton fails or lands on a virtual orbit):
    the task is located from scratch, with the closed-form answer."""
    from contin import refine
    m = SPEC.build()
    loc = refine.Locator(m, "Omega2")
    good = loc.find({"c1": 42.0})
    bad = refine.Found(good.p, np.full_like(good.u, 50.0), 40.0, "locate", -1, good.point)
    again = loc.find({"c1": 43.0}, [bad])
    assert again.method == "locate"
    assert abs(again.value - closed_form_fold({"c1": 43.0})) < 1e-9
    warm = loc.find({"c1": 43.0}, [good])
    assert warm.method == "newton" and abs(warm.value - again.value) < 1e-11
    assert warm.point.parameters["c1"] == 43.0 and warm.point.parameters["Omega2"] == warm.value
    with pytest.raises(Exception, match="virtual|convergence|singular|non-finite"):
        loc.refiner(good.monitor).refine(dict(m.values, c1=43.0), bad.u, bad.value)


def test_grazing_of_another_model_is_warm_started_too():
    """The impact oscillator's non-impacting orbit grazes the stop x1 = d inside its
    segment where the steady amplitude A / sqrt((k - w^2)^2 + (c w)^2) reaches d:
    A* = d sqrt((k - w^2)^2 + (c w)^2).  The touching point (with its time as unknown) is
    refined by Newton's method from its neighbour as well."""
    spec = sweep.ModelSpec("sweep_helpers:impact_oscillator", {})
    tasks = [{"c": c, "w": w} for c in (0.1, 0.15, 0.2) for w in (0.7, 0.75, 0.8)]
    res = sweep.run(sweep.FoldJob(spec, "A", obj="non-impacting", warm=True), tasks, executor=None,
                    chunk_size=len(tasks))
    assert res.n_failed == 0, res.summary()
    assert [r["method"] for r in res.results].count("newton") == len(tasks)
    for t, r in zip(tasks, res.results):
        assert r["monitor"] == "watch[free:impact]"
        assert abs(r["A"] - 1.0 * np.hypot(1.0 - t["w"] ** 2, t["c"] * t["w"])) < 1e-9


def test_impact_sweep_is_locate_whatever_the_chunks():
    """The impact oscillator's grazing over (w, d): the nearest point to the base value
    A = 1 is the grazing at the end of free.1 for w >= 0.9 and a touching inside free.2
    elsewhere.  A sweep gives, for every task and every chunk size, what a cold locate does
    (warm starts, which follow the neighbour's point, once gave 2.7032 instead of the
    grazing 0.10512 at w = 0.9, d = 0.5 with chunks of 6); where the grazing is the
    nearest point it is the closed form A_g = d hypot(k - w^2, c w)."""
    spec = sweep.ModelSpec("contin.models.impact:model", {})
    tasks = [{"w": w, "d": d} for w in (0.8, 0.9) for d in (0.5, 1.0, 1.5)]
    job = sweep.FoldJob(spec, "A", obj="one-impact", label="grazing")
    one = sweep.run(job, tasks, executor=None, chunk_size=1)
    six = sweep.run(job, tasks, executor=None, chunk_size=len(tasks))
    assert one.n_failed == 0 and six.n_failed == 0
    assert one.results == six.results
    from contin.models import impact
    base = impact.model().values
    for t, r in zip(tasks, one.results):
        assert r["method"] == "locate"
        if t["w"] >= 0.9:
            Ag = t["d"] * math.hypot(base["k"] - t["w"] ** 2, base["c"] * t["w"])
            assert abs(r["A"] - Ag) < 1e-9, (t, r, Ag)
