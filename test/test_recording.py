"""Recorder state across restarts, recorder directories as one recording, and the timing check (no ROS)."""

import json

import numpy as np
import pytest

from gyro_allan.errors import InputError
from gyro_allan.io import imu_cdr
from gyro_allan.io.timing import check_timing
from gyro_allan.recording import (Quality, SegmentWriter, StaticCheck, decode_raw, read_recording, restore_checks,
                                  unaccounted, write_quality)

STEP = 10_000_000      # 100 Hz


def _stream(n, seed=0, motion=None, t0=1_000_000_000_000):
    rng = np.random.default_rng(seed)
    st = t0 + STEP * np.arange(n, dtype=np.int64)
    g = 1e-3 * rng.standard_normal((n, 3)) + np.array([0.0, 0.0, 0.02])
    if motion is not None:
        a, b = motion
        g[a:b, 2] += 0.5
    return st, g


def _checks():
    return {2: StaticCheck()}


def test_quality_over_restarts_equals_one_uninterrupted_run(tmp_path):
    st, g = _stream(6000, motion=(2000, 2300))
    whole = Quality()
    checks = _checks()
    for a in range(0, st.size, 100):
        whole.update(st[a:a + 100], g[a:a + 100], checks)
    # the same stream, "killed" after every 700 samples (inside the motion too) and resumed from disk
    q, checks, onsets = Quality(), _checks(), []
    for a in range(0, st.size, 100):
        if a % 700 == 0 and a:
            write_quality(tmp_path, q, {})
            q = Quality.load(tmp_path)
            checks = _checks()
            restore_checks(q, checks)
        onsets += q.update(st[a:a + 100], g[a:a + 100], checks)
    assert q.samples == whole.samples == 6000
    assert q.intervals() == whole.intervals() == [[int(st[2000]), int(st[2300])]]
    assert len(onsets) == 1 and onsets[0][0] == int(st[2000])
    assert q.recorded_s == pytest.approx(60.0)
    assert q.gaps == 0 and q.motion_samples == 300


def test_a_kill_inside_motion_keeps_the_open_interval(tmp_path):
    st, g = _stream(3000, motion=(1000, 1500))
    q, checks = Quality(), _checks()
    q.update(st[:1200], g[:1200], checks)
    write_quality(tmp_path, q, {})
    saved = json.loads((tmp_path / "quality.json").read_text())
    # the interval still open at the kill is on disk, closed at the last stamp
    assert saved["motion_intervals_ns"] == [[int(st[1000]), int(st[1199]) + STEP]]
    q2 = Quality.load(tmp_path)
    c2 = _checks()
    restore_checks(q2, c2)
    assert c2[2].sigma == pytest.approx(checks[2].sigma)
    q2.update(st[1300:], g[1300:], c2)       # 1 s lost at the restart, still moving
    assert q2.intervals() == [[int(st[1000]), int(st[1500])]]
    assert q2.gaps == 1 and q2.samples == 1200 + 1700


def test_unreadable_quality_is_one_line(tmp_path):
    (tmp_path / "quality.json").write_text("{not json")
    with pytest.raises(InputError, match="move it away"):
        Quality.load(tmp_path)


def _write_segment(out, st, g, commit=True, close=True):
    w = SegmentWriter(out, "/imu/data_raw")
    cdr = imu_cdr.encode_cdr(st, g, np.zeros_like(g), "imu_link")
    raws = [cdr[i].tobytes() for i in range(st.size)]
    w.write(st, raws)
    if commit:
        w.commit()
    if close:
        w.close()
    return w


def test_committed_messages_missing_from_quality_are_found(tmp_path):
    st, g = _stream(500)
    _write_segment(tmp_path, st[:300], g[:300])
    q = Quality()
    q.update(st[:200], g[:200], _checks())          # quality.json lags the disk by 100 messages
    got = list(unaccounted(tmp_path, q.last_ns))
    stamps = np.concatenate([s for s, _ in got])
    np.testing.assert_array_equal(stamps, st[200:300])
    dst, dg, _ = decode_raw([r for _, raws in got for r in raws])
    np.testing.assert_array_equal(dst, st[200:300])
    np.testing.assert_allclose(dg, g[200:300])


def test_a_recorder_directory_is_one_recording_with_motion_and_gaps_cut(tmp_path):
    st, g = _stream(9000, motion=(4000, 4200))
    _write_segment(tmp_path, st[:3000], g[:3000])
    _write_segment(tmp_path, st[3200:6000], g[3200:6000], close=False)     # killed: no metadata.yaml
    _write_segment(tmp_path, st[6150:], g[6150:])
    q = Quality(motion_intervals_ns=[[int(st[4000]), int(st[4200])]])
    write_quality(tmp_path, q, {})
    series, info = read_recording(tmp_path, "imu/data_raw")
    segs = series.timing["segments"]
    # three files, one motion interval (cut 1 s wider on each side): nothing stitched
    assert [b - a for a, b in segs] == [3000, 700, 1700, 2850]
    assert info["motion_samples_excluded"] == 400
    assert series.sample_rate_hz == pytest.approx(100.0)
    for a, b in segs:
        assert np.all(np.diff(series.stamp_ns[a:b]) == STEP)


def test_files_whose_clocks_overlap_stay_separate_segments(tmp_path):
    st, g = _stream(4000)
    _write_segment(tmp_path, st[:2000], g[:2000])
    # a second run whose clock restarted 10 s earlier: it overlaps the first in time
    _write_segment(tmp_path, st[1000:3000] - 0, g[2000:4000])
    series, info = read_recording(tmp_path, "imu/data_raw")
    assert info["overlapping_files"] and len(series.timing["segments"]) == 2
    assert series.sample_rate_hz == pytest.approx(100.0)      # never 200 Hz from interleaving


def test_interleaved_stamps_in_one_record_are_refused_not_fitted_at_twice_the_rate():
    a = 1_000_000_000 + STEP * np.arange(2000, dtype=np.int64)
    b = a[500:1500] + STEP // 2          # a second run whose clock restarted inside the first's time
    st = np.concatenate([a, b])
    with pytest.raises(InputError, match="a clock restarted"):
        check_timing(st, np.zeros(st.size))


def test_stretches_stored_out_of_order_are_sorted_and_keep_their_rate():
    a = 1_000_000_000 + STEP * np.arange(2000, dtype=np.int64)
    st = np.concatenate([a[1000:], a[:1000]])          # later stretch written first, no overlap
    s, v, tm = check_timing(st, np.arange(st.size, dtype=float))
    np.testing.assert_array_equal(s, a)
    assert tm["median_step_ns"] == STEP and tm["segments"] == [(0, 2000)]


def _noise_dir(tmp_path, kill_last=True):
    """A recorder directory: white rate noise (N = 1e-3 rad/s/sqrt(Hz)) in three segments, the
    last killed (no metadata.yaml), a 2 s motion burst listed in quality.json."""
    rng = np.random.default_rng(5)
    n = 60_000
    st = 10**12 + STEP * np.arange(n, dtype=np.int64)
    g = np.zeros((n, 3))
    g[:, 2] = 1e-3 * np.sqrt(RATE) * rng.standard_normal(n)
    g[30_000:30_200, 2] += 0.3
    out = tmp_path / "rec"
    _write_segment(out, st[:20_000], g[:20_000])
    _write_segment(out, st[20_150:45_000], g[20_150:45_000])
    _write_segment(out, st[45_100:], g[45_100:], close=not kill_last)
    write_quality(out, Quality(samples=n - 250, motion_intervals_ns=[[int(st[30_000]), int(st[30_200])]]), {})
    return out


RATE = 100.0


def test_cli_analyzes_a_recorder_directory_and_a_killed_segment(tmp_path, capsys):
    from gyro_allan.cli import main
    from gyro_allan.recording import segments

    out = _noise_dir(tmp_path)
    assert main(["analyze", str(out), "--axes", "z", "--out", str(tmp_path / "a"), "--no-plot"]) == 0
    text = capsys.readouterr().out
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    used = summary["used"]
    assert used["files"] == 3 and used["motion_samples_excluded"] == 400      # 200 flagged, 1 s more each side
    assert used["samples"] == 60_000 - 250 - 400 and used["segments"] == 4
    assert summary["timing_check"]["messages"] == 60_000 - 250          # as read, before the motion cut
    assert "used 59350 samples" in text and "400 motion samples" in text
    model = json.loads((tmp_path / "a" / "gyro_z" / "model.json").read_text())
    assert model["duration_s"] == pytest.approx(593.5)
    lo, hi = model["terms"]["angle_random_walk"]["ci68"]
    assert lo * 0.98 <= 1e-3 <= hi * 1.02
    # one killed segment on its own is a bag (its .db3 without metadata.yaml)
    killed = segments(out)[-1]
    assert not (killed / "metadata.yaml").exists()
    assert main(["analyze", str(killed), "--axes", "z", "--out", str(tmp_path / "b"), "--no-plot"]) == 0
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["used"]["samples"] == 60_000 - 45_100


def test_a_segment_killed_before_its_first_commit_is_skipped_and_said(tmp_path):
    from gyro_allan.analysis import used_line, used_summary

    st, g = _stream(3000)
    _write_segment(tmp_path, st[:2000], g[:2000])
    SegmentWriter(tmp_path, "/imu/data_raw").commit()          # opened, then killed: no message
    _write_segment(tmp_path, st[2100:], g[2100:])
    series, info = read_recording(tmp_path, "imu/data_raw")
    assert len(info["empty_files"]) == 1 and series.stamp_ns.size == 2900
    line = used_line(used_summary(series))
    assert "from 2 file(s) (and 1 empty, killed before their first commit)" in line


def test_a_recorder_directory_says_what_its_files_and_its_chains_dropped(tmp_path):
    # 300 s at 100 Hz, then 400 s at 50 Hz (the driver reconfigured halfway through the
    # second file), with NaN readings in the third file. A file's own check dropped the
    # stretch at what it took for another rate: the second file, half at each, dropped its
    # 100 Hz half. Now the files drop only their non-finite messages, and the record, whose
    # rate is the one most messages have, drops its stretch at another rate.
    rng = np.random.default_rng(8)
    fast = 1_000_000_000_000 + STEP * np.arange(30_000, dtype=np.int64)
    slow = fast[-1] + 2 * STEP * np.arange(1, 20_001, dtype=np.int64)
    st = np.r_[fast, slow]
    g = 1e-3 * rng.standard_normal((st.size, 3))
    bad = np.arange(42_000, 50_000, 400)
    g[bad, 0] = np.nan
    _write_segment(tmp_path, st[:20_000], g[:20_000])
    _write_segment(tmp_path, st[20_000:40_000], g[20_000:40_000])
    _write_segment(tmp_path, st[40_000:], g[40_000:])
    series, _ = read_recording(tmp_path, "imu/data_raw")
    tm = series.timing
    assert series.sample_rate_hz == pytest.approx(100.0)
    assert tm["non_finite_dropped"] == bad.size
    assert 20_000 - bad.size - 10 <= tm["other_rate_dropped"] <= 20_000 - bad.size
    assert [r["kind"] for r in tm["other_periods"]] == ["rate"]
    assert tm["other_periods"][0]["from_s"] == pytest.approx(300.0, abs=0.1)
    assert series.stamp_ns.size == 30_000 + 20_000 - bad.size - tm["other_rate_dropped"]
    assert np.all(np.diff(series.stamp_ns) == STEP)


@pytest.mark.parametrize("batch", [1, 2, 3, 7, 100, 6000])
def test_departures_shorter_than_three_samples_are_spikes_kept_and_counted_in_any_batching(batch, tmp_path):
    """A heavy-tailed gyro's spikes were cut as motion, each with 1 s more on each side: 43 %
    of a 20-min bag went, and N came out 21 % low. One- and two-sample departures are spikes
    now (counted, with their peak), a three-sample one is motion from its first sample, and
    how the stream is cut into batches does not change what is counted."""
    st, g = _stream(6000)
    for at, width, size in [(1000, 1, 0.05), (1500, 2, -0.08), (2999, 2, 0.2), (4000, 3, 0.05), (5999, 1, 0.05)]:
        g[at:at + width, 2] += size
    q, checks = Quality(), _checks()
    for a in range(0, st.size, batch):
        q.update(st[a:a + batch], g[a:a + batch], checks)
    ((start, stop),) = q.intervals()
    # from its first sample when the batch holds it; else at most 2 samples late, within the pad
    assert stop == int(st[4003]) and int(st[4000]) <= start <= int(st[4002])
    assert start == int(st[4000]) or 4000 // batch != 4002 // batch
    c = checks[2]
    # the spike at the last sample has not ended yet: StaticCheck.close counts it at the record's end
    assert c.spikes == 3 and c.spike_peak_sigma == pytest.approx(0.2 / c.sigma, rel=0.05)
    # what the recorder counted reaches a recorder directory's analysis (its warning line)
    from gyro_allan.analysis import spike_warning
    from gyro_allan.recording import write_quality
    _write_segment(tmp_path, st, g)
    write_quality(tmp_path, q, {})
    series, _ = read_recording(tmp_path, "imu/data_raw")
    assert series.timing["spikes"] == {"z": {"spikes": 3, "peak_sigma": c.spike_peak_sigma}}
    assert "gyro_z 3 (up to" in spike_warning(series)
    c.close()                                       # the record's end: the last sample's spike counts
    assert c.spikes == 4


def _find_motion_batch_by_batch(st, g, rate_hz, batch_s=10.0):
    """recording.find_motion as it was before its quiet batches were skipped: every batch
    through Quality.track_motion and StaticCheck.update."""
    q, checks = Quality(), {k: StaticCheck() for k in range(3)}
    step, peak = max(1, int(round(batch_s * rate_hz))), {k: 0.0 for k in range(3)}
    for a in range(0, st.size, step):
        known = {k: (c.sigma, c.reference) for k, c in checks.items() if c.sigma is not None}
        q.track_motion(st[a:a + step], g[a:a + step], checks)
        for k, (sigma, ref) in known.items():
            peak[k] = max(peak[k], float(np.max(np.abs(g[a:a + step, k] - ref))) / sigma)
    if q.motion_since_ns is not None:
        q.motion_intervals_ns.append([q.motion_since_ns, int(st[-1]) + 1])
    for c in checks.values():
        c.close()
    return (q.motion_intervals_ns, {"xyz"[k]: v for k, v in peak.items()},
            {"xyz"[k]: {"spikes": c.spikes, "peak_sigma": c.spike_peak_sigma} for k, c in checks.items() if c.spikes},
            [(c.sigma, c.reference) for c in checks.values()])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_motion_check_skipping_quiet_batches_finds_exactly_what_judging_every_batch_finds(seed, monkeypatch):
    """find_motion judges a batch with no sample over k sigma by its extremes and median
    alone (0.45 s of a 3 h bag's analysis): motions, spikes (also across batch ends), peaks
    and the followed references are the same to the last bit as judging every sample."""
    from gyro_allan.recording import find_motion

    rng = np.random.default_rng(seed)
    n, rate = 200_000 + int(rng.integers(0, 999)), 100.0          # a partial last batch
    st = 1_000_000_000_000 + STEP * np.arange(n, dtype=np.int64)
    g = 1e-3 * rng.standard_normal((n, 3)) + np.array([0.5, -3.0, 0.02]) + np.cumsum(
        1e-6 * rng.standard_normal((n, 3)), axis=0)                # a bias that drifts: the reference follows
    for at in rng.integers(1000, n - 10, 40):                      # spikes of 1-2 samples, some on batch ends
        g[at:at + int(rng.integers(1, 3)), int(rng.integers(0, 3))] += 0.05 * rng.choice([-1, 1])
    g[[999, 1000, 49_999, 50_000], 2] += 0.03                      # two-sample spikes across batch ends
    g[30_000:30_500, 0] += 0.5                                     # a turn inside a batch
    g[79_990:81_300, 1] -= 0.2                                     # one across two batch ends
    g[-2:, 2] += 0.05                                              # a departure at the record's end
    seen = []
    monkeypatch.setattr(StaticCheck, "close", lambda self, f=StaticCheck.close: (f(self), seen.append(
        (self.sigma, self.reference)))[0])
    got = find_motion(st, g, rate)
    want = _find_motion_batch_by_batch(st, g, rate)
    assert got == want[:3] and seen[-3:] == want[3]
    assert len(got[0]) == 2 and got[2]["x"]["spikes"] + got[2]["y"]["spikes"] + got[2]["z"]["spikes"] >= 40
    # float32 rates are judged in float32 by update(): they take the batch-by-batch path
    g32 = g.astype(np.float32)
    assert find_motion(st, g32, rate)[:2] == _find_motion_batch_by_batch(st, g32, rate)[:2]
