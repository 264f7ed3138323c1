"""io.read_ahead: a bag read in a forked child reaches the parent whole, without a copy, and
its errors as the child raised them. Each check runs in a fresh single-threaded process,
as the CLI's analysis is (forking pytest's own process, with its threads, is what
worth_forking refuses)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from gyro_allan.io.bag import write_imu_bag

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="memfd and SCM_RIGHTS are Linux's")


def _run(script: str, *args: str) -> dict:
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(script), *args], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def _bag(tmp_path, disorder: bool):
    # 400 000 messages: gyro and accel (9.6 MB each) are mapped sample arrays, the stamps
    # too; the timing check's sort of an out-of-order record makes copies in private memory
    n = 400_000
    rng = np.random.default_rng(3)
    st = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 5_000_000
    if disorder:
        st[1000:1010] = st[1000:1010][::-1]
    path = tmp_path / "imu"
    write_imu_bag(path, "/imu/data_raw", st, rng.standard_normal((n, 3)) * 1e-3,
                  rng.standard_normal((n, 3)) * 1e-2 + [0, 0, 9.81], storage="mcap")
    return path


@pytest.fixture
def imu_bag(tmp_path):
    return _bag(tmp_path, disorder=False)


@pytest.mark.parametrize("disorder", [False, True])
def test_a_forked_read_hands_over_the_same_series_on_shared_pages(tmp_path, disorder):
    imu_bag = _bag(tmp_path, disorder)
    out = _run("""
        import json, mmap, os, sys
        import numpy as np
        from gyro_allan.analysis import read_source
        from gyro_allan.io import read_ahead
        assert read_ahead.worth_forking()
        forked = read_ahead.ForkedRead(read_source, sys.argv[1], None).result()
        here = read_source(sys.argv[1], None)
        same = {f: bool(np.array_equal(getattr(forked, f), getattr(here, f)))
                for f in ("stamp_ns", "gyro_rad_s", "accel_m_s2")}
        try:
            os.waitpid(-1, os.WNOHANG)
            reaped = False
        except ChildProcessError:
            reaped = True
        base = forked.gyro_rad_s.base
        while base is not None and not isinstance(base, mmap.mmap):
            base = base.base
        print(json.dumps({"same": same, "timing": forked.timing == here.timing,
                          "rest": [forked.topic == here.topic, forked.frame_id == here.frame_id,
                                   forked.sample_rate_hz == here.sample_rate_hz, forked.frame_ids == here.frame_ids],
                          "layout": [bool(forked.gyro_rad_s.flags.f_contiguous), bool(here.gyro_rad_s.flags.f_contiguous)],
                          "shared": isinstance(base, mmap.mmap), "reaped": reaped,
                          "out_of_order": here.timing["out_of_order"], "n": int(forked.gyro_rad_s.shape[0])}))
    """, str(imu_bag))
    assert out["same"] == {"stamp_ns": True, "gyro_rad_s": True, "accel_m_s2": True}
    assert out["timing"] and all(out["rest"]) and out["n"] == 400_000
    # an ordered record's channels are the decoder's column-major arrays; an out-of-order one's
    # the timing check's sorted copies, in private memory: copied to shared pages in their layout
    assert out["out_of_order"] > 0 if disorder else out["out_of_order"] == 0
    assert out["layout"] == ([False, False] if disorder else [True, True])
    assert out["shared"] and out["reaped"]


def test_the_childs_errors_are_raised_here_as_it_raised_them(imu_bag):
    out = _run("""
        import json, os, sys
        from gyro_allan.errors import InputError
        from gyro_allan.analysis import read_source
        from gyro_allan.io import read_ahead

        def outcome(read, *args):
            try:
                read_ahead.ForkedRead(read, *args).result()
            except Exception as exc:
                return [type(exc).__name__, str(exc)]
            return None

        def killed():
            os.kill(os.getpid(), 9)

        def bug():
            return 1 / 0

        print(json.dumps({"topic": outcome(read_source, sys.argv[1], "/nope"), "killed": outcome(killed),
                          "bug": outcome(bug)}))
    """, str(imu_bag))
    assert out["topic"][0] == "InputError" and out["topic"][1].startswith("topic /nope is not in")
    assert out["killed"][0] == "InputError" and "signal 9" in out["killed"][1] and " — " in out["killed"][1]
    assert out["bug"][0] == "ZeroDivisionError"


def test_only_a_fresh_single_threaded_process_forks():
    out = _run("""
        import json, threading
        from gyro_allan.io import read_ahead
        fresh = read_ahead.worth_forking()
        stop = threading.Event()
        t = threading.Thread(target=stop.wait)
        t.start()
        threaded = read_ahead.worth_forking()
        stop.set(); t.join()
        import gyro_allan.core.fit
        print(json.dumps([fresh, threaded, read_ahead.worth_forking()]))
    """)
    assert out == [True, False, False]


def test_the_cli_analysis_through_the_forked_read_equals_the_in_process_one(imu_bag, tmp_path):
    out = _run("""
        import json, sys
        from pathlib import Path
        from gyro_allan import analysis
        from gyro_allan.io import read_ahead
        used = []
        real = read_ahead.ForkedRead
        read_ahead.ForkedRead = lambda *a, **k: used.append(1) or real(*a, **k)
        first = analysis.analyze_bag(sys.argv[1], None, "all", "header", Path(sys.argv[2]) / "a", plot=False)
        second = analysis.analyze_bag(sys.argv[1], None, "all", "header", Path(sys.argv[2]) / "b", plot=False)
        terms = lambda s: {k: v["terms"] for k, v in s["axes"].items()}
        print(json.dumps({"forked": len(used), "same": terms(first) == terms(second),
                          "timing": first["timing_check"] == second["timing_check"]}))
    """, str(imu_bag), str(tmp_path))
    # the first bag of a fresh process is read in the child, the second here (the analysis is imported)
    assert out == {"forked": 1, "same": True, "timing": True}
