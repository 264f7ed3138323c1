"""Fleets: the same per-bag task in this process and on Dask distributed (a real LocalCluster)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gyro_allan.fleet import BagJob, BagResult, fleet_summary, outliers
from gyro_allan.io.bag import write_imu_bag

distributed = pytest.importorskip("distributed", reason="Dask distributed is in requirements.txt")


def cli(*args, timeout=300):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "gyro_allan.cli", *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=env)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """Five 10-minute 100 Hz bags, sqlite3 and mcap; bag3's gyro is ten times noisier; one corrupt."""
    d = tmp_path_factory.mktemp("fleet")
    rng = np.random.default_rng(20261215)
    n = 100 * 600
    st = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 10_000_000
    paths = []
    for k in range(5):
        g = rng.standard_normal((n, 3)) * 1e-2 * (10.0 if k == 3 else 1.0)
        a = rng.standard_normal((n, 3)) * 1e-1 + [0.0, 0.0, 9.80665]
        paths.append(write_imu_bag(d / f"bag{k}", "/imu/data_raw", st, g, a, storage="mcap" if k % 2 else "sqlite3"))
    bad = d / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + os.urandom(4000))
    return d, paths, bad


def _check_fleet(out, paths, bad, engine_word):
    doc = json.loads((out / "fleet_summary.json").read_text())
    assert doc["recordings"] == 6 and doc["analysed"] == 5 and doc["failed"] == 1
    assert engine_word in doc["engine"]
    flagged = {(o["recording"], o["axis"]) for o in doc["outliers"]}
    assert flagged == {("bag3", "gyro_x"), ("bag3", "gyro_y"), ("bag3", "gyro_z")}
    assert [b["recording"] for b in doc["not_analysed"]] == ["bad.mcap"]
    md = (out / "fleet_summary.md").read_text()
    assert "| bag3 | gyro_z | angle_random_walk |" in md and "**OUTLIER**" in md and "| bad.mcap | — | not analysed |" in md
    for p in paths:
        assert (out / p.name / "gyro_z" / "model.json").exists() and (out / p.name / "summary.json").exists()
    assert not (out / "bad_mcap").exists()
    return doc


def test_local_cluster_runs_each_bag_as_one_task_with_the_in_process_answer(bags, tmp_path):
    d, paths, bad = bags
    r = cli("analyze", *paths, bad, "--no-plot", "--workers", "2", "--out", tmp_path / "dask")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 2 and "bad.mcap" in errors[0] and "1 of 6 bags" in errors[1]
    doc = _check_fleet(tmp_path / "dask", paths, bad, "LocalCluster, 2 worker")
    assert len({b["worker"] for b in doc["bags"]}) == 2          # both worker processes took bags
    assert all(b["worker"].startswith("tcp://127.0.0.1:") for b in doc["bags"])
    # the same task in this process gives the same numbers, digit for digit
    r1 = cli("analyze", *paths, bad, "--no-plot", "--out", tmp_path / "here")
    assert r1.returncode == 2
    _check_fleet(tmp_path / "here", paths, bad, "this process")
    for p in paths:
        for axis in ("gyro_x", "gyro_z"):
            a = json.loads((tmp_path / "dask" / p.name / axis / "model.json").read_text())["terms"]
            b = json.loads((tmp_path / "here" / p.name / axis / "model.json").read_text())["terms"]
            assert a == b


def test_an_existing_scheduler_is_used_and_a_missing_one_is_one_line(bags, tmp_path):
    d, paths, bad = bags
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                                  processes=True) as cluster:
        r = cli("analyze", *paths[:3], "--no-plot", "--scheduler", cluster.scheduler_address, "--out", tmp_path / "s")
        assert r.returncode == 0, r.stderr
        doc = json.loads((tmp_path / "s" / "fleet_summary.json").read_text())
        assert doc["analysed"] == 3 and cluster.scheduler_address in doc["engine"]
        workers = set(cluster.scheduler_info["workers"])
        assert {b["worker"] for b in doc["bags"]} <= workers
    r = cli("analyze", *paths[:2], "--no-plot", "--scheduler", "tcp://127.0.0.1:9", "--out", tmp_path / "x",
            timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and r.stderr.startswith("error: cannot reach the Dask scheduler")
    assert not (tmp_path / "x").exists()
    r = cli("analyze", *paths[:2], "--no-plot", "--workers", "0", "--out", tmp_path / "y")
    assert r.returncode == 2 and r.stderr.startswith("error: --workers 0")
    r = cli("analyze", *paths[:2], "--workers", "2", "--scheduler", "tcp://127.0.0.1:9", "--out", tmp_path / "z")
    assert r.returncode == 2 and "both given" in r.stderr


def _result(name, values, halfwidth=0.01):
    terms = {"angle_random_walk": {"display_value": v, "display_ci68": [v - halfwidth * v, v + halfwidth * v],
                                   "display_unit": "deg/sqrt(h)"} for v in values[:1]}
    return BagResult(BagJob(name, "o/" + name, "/imu", "gyro"), {"axes": {"gyro_z": {"terms": terms}}}, None, 1.0)


def test_an_outlier_needs_both_the_fleet_spread_and_its_own_interval():
    # the modified z-score of log10 values (Iglewicz & Hoaglin): the median and MAD by hand
    z = outliers([1.0, 1.0, 1.1, 10.0])
    x = np.log10([1.0, 1.0, 1.1, 10.0])
    mad = np.median(np.abs(x - np.median(x)))
    assert z[3] == pytest.approx(0.6745 * (1.0 - np.median(x)) / mad)
    assert outliers([1.0, 2.0]) == [None, None] and outliers([1.0, 1.0, 1.0]) == [None] * 3
    # a tight fleet: 1.02 is 10 MADs out but within 3 of its own half-widths (1 % each): not flagged
    _, doc = fleet_summary([_result(f"b{i}", [v]) for i, v in enumerate([1.0, 1.001, 0.999, 1.0005, 1.02])])
    assert doc["outliers"] == []
    _, doc = fleet_summary([_result(f"b{i}", [v]) for i, v in enumerate([1.0, 1.001, 0.999, 1.0005, 1.2])])
    assert [o["recording"] for o in doc["outliers"]] == ["b4"]
    failed = BagResult(BagJob("gone", "o/gone", "/imu", "gyro"), None, "bag gone does not exist — check the path", 0.1)
    text, doc = fleet_summary([_result("a", [1.0]), failed])
    assert doc["not_analysed"] == [{"recording": "gone", "error": "bag gone does not exist — check the path"}]
    assert "| gone | — | not analysed |" in text


def test_what_a_recordings_analysis_said_beside_its_values_is_in_the_fleet_summary():
    # a model that does not describe its curve, and motion cut out, were only in each bag's
    # own files: the fleet table showed their values like any other
    bad = _result("b", [1.0])
    bad.summary["axes"]["gyro_z"]["fit_statement"] = "no subset of the terms fits this curve: ..."
    moved = _result("c", [1.0])
    moved.summary["warnings"] = ["/imu: the gyro rate left its static level (motion, or spikes) — ..."]
    text, doc = fleet_summary([_result("a", [1.0]), bad, moved])
    assert [(w["recording"], w["axis"]) for w in doc["warnings"]] == [("b", "gyro_z"), ("c", None)]
    assert "2 warning(s):" in text and "- b gyro_z: no subset of the terms fits this curve" in text
    assert "- c: /imu: the gyro rate left its static level" in text


def test_a_bug_on_one_bag_is_reported_and_the_others_are_kept(bags, tmp_path, monkeypatch):
    from gyro_allan import analysis, fleet

    d, paths, _ = bags
    real = analysis.analyze_bag

    def flaky(path, *a, **kw):
        if Path(path).name == "bag1":
            raise KeyError("rate_ramp")
        return real(path, *a, **kw)

    monkeypatch.setattr(analysis, "analyze_bag", flaky)
    jobs = [BagJob(str(p), str(tmp_path / p.name), "/imu/data_raw", "z", plot=False) for p in paths[:3]]
    results = list(fleet.run(jobs))
    assert [r.summary is None for r in results] == [False, True, False]
    assert results[1].error.startswith("internal error (KeyError: 'rate_ramp') — a bug in gyro_allan")
    _, doc = fleet_summary(results)
    assert doc["not_analysed"][0]["recording"] == "bag1" and "KeyError" in doc["not_analysed"][0]["traceback"]
