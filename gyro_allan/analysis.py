"""From a bag to noise parameters: every selected IMU axis, with one summary.

The orchestration the CLI (``gyro-allan analyze BAG|REC_DIR``) and the analysis node
share: read the Imu topic (io.bag, or recording.read_recording for a recorder directory),
pool every uniform segment between gaps (core.allan), run each axis' Allan passes on
every core (the kernel releases the GIL) and its fit on a thread while the next axis'
passes run, and write per axis
``<quantity>_<axis>/model.json``, ``allan.csv``; for the recording ``summary.json``,
``imu.yaml`` (Kalibr, all four noise fields, the worst axis) and ``allan.png`` (all axes).
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gyro_allan.axes import AXES, parse_axes
from gyro_allan.errors import GyroAllanError, InputError
from gyro_allan.io.bag import ImuSeries, read_imu
from gyro_allan.io.timing import held_text, period_text, stuck_text, usable_samples
from gyro_allan.outputs import Outputs

if TYPE_CHECKING:
    from gyro_allan.core.fit import FitResult
    from gyro_allan.plot import PlotProcess


def _import_analysis() -> None:
    """Import the Allan and fit modules (and so scipy and the compiled kernels); a failed
    import is left to the caller's own import, which reports it."""
    try:
        importlib.import_module("gyro_allan.report")          # core.allan, core.fit (scipy)
    except Exception:  # noqa: BLE001 - reported by the import that needs the module
        pass


def preload() -> threading.Thread:
    """_import_analysis on a daemon thread. Started before a bag is read in this process,
    these imports run while SQLite and the file reads hold no GIL, instead of before them.
    (matplotlib is imported by plot.PlotProcess' child.)"""
    thread = threading.Thread(target=_import_analysis, name="preload", daemon=True)
    thread.start()
    return thread


def _axis_curve(series: ImuSeries, quantity: str, axis: str, taus: str | list[float], overlapping: bool,
                ci: float, angle_buffer: np.ndarray | None = None):
    """The Allan curve of one axis (its passes on every core) and the seconds it took;
    angle_buffer: the angle sums' scratch, shared by the axes of one series."""
    from gyro_allan.core.allan import allan_deviation

    data = series.gyro_rad_s if quantity == "gyro" else series.accel_m_s2
    y = np.ascontiguousarray(data[:, AXES[axis]])     # no copy for a bag's column-major samples
    t0 = time.perf_counter()
    res = allan_deviation(y, series.sample_rate_hz, taus, overlapping=overlapping, ci=ci, with_octaves=True,
                          segments=series.timing["segments"], angle_buffer=angle_buffer)
    return res, time.perf_counter() - t0


def _panel(quantity: str, axis: str, fit: FitResult):
    """One axis' plot panel: its curve and its fit."""
    from gyro_allan.plot import Panel

    return Panel(f"{quantity} {axis}", [(f"{quantity} {axis}", fit.allan)], fit, quantity)


def _axis_fit(series: ImuSeries, quantity: str, axis: str, res, t_allan: float, o: Outputs,
              plot_to: tuple[PlotProcess, int] | None = None) -> tuple[dict, FitResult]:
    """Select and fit one axis' model and write its allan.csv and model.json (and send its
    panel to plot_to's process, to be drawn there at that position)."""
    from gyro_allan import report
    from gyro_allan.core.fit import fit_noise_model

    t1 = time.perf_counter()
    fit = fit_noise_model(res.octave())
    t_fit = time.perf_counter() - t1
    if plot_to is not None:
        plot_to[0].panel(plot_to[1], _panel(quantity, axis, fit))
    key = f"{quantity}_{axis}"
    report.write_allan_csv(o.path(f"{key}/allan.csv"), res, quantity)
    doc = report.model_dict(fit, axis, {"timing_s": {"allan": t_allan, "fit": t_fit}, "topic": series.topic},
                            quantity=quantity)
    report.write_model_json(o.path(f"{key}/model.json"), doc)
    return doc, fit


def analyze_series(series: ImuSeries, axes: list[tuple[str, str]], out: Path, *, plot: bool = True,
                   label: str = "", taus: str | list[float] = "log:10",
                   overlapping: bool = True, ci: float = 0.68, plotter: PlotProcess | None = None) -> dict:
    """Fit every axis of an Imu series; write the per-axis and summary files into out (all
    of them or, on a failure, none: outputs.Outputs)."""
    with Outputs(out) as o:
        return _analyze_series(series, axes, o, plot, label, taus, overlapping, ci, plotter)


#: standard gravity, m/s^2 (units.G_M_S2); a static accelerometer's mean |a| lies within
#: GRAVITY_TOLERANCE of it (local gravity 9.78-9.83, a MEMS part's bias and scale errors)
GRAVITY_TOLERANCE = 0.05


def gravity_warning(series: ImuSeries) -> str | None:
    """A static recording's accelerometer should read gravity, 9.81 m/s^2 (sensor_msgs/Imu is
    m/s^2): a mean |a| near 1 or 1000 is g or mg published as m/s^2, which makes every
    accelerometer term 9.81x (or 1/102x) off; other values, a scale or a recording that was
    not static. Near 0 (gravity removed by the driver) says nothing."""
    from gyro_allan.units import G_M_S2

    a = series.accel_m_s2
    if a.size == 0:
        return None
    g = float(np.linalg.norm(a.mean(axis=0)))
    if g < 0.5 or not math.isfinite(g):       # gravity removed, or a field the IMU fills with NaN
        return None
    if abs(g / G_M_S2 - 1) <= GRAVITY_TOLERANCE:
        return None
    for unit, factor in (("g", G_M_S2), ("mg", G_M_S2 * 1e-3)):
        if abs(g * factor / G_M_S2 - 1) <= GRAVITY_TOLERANCE:
            off = f"{factor:.4g}x too small" if factor > 1 else f"{1 / factor:.4g}x too large"
            return (f"{series.topic}: the accelerometer's mean |a| is {g:.4g} — gravity in {unit}, not in m/s^2 as "
                    f"sensor_msgs/Imu has it (REP 103): every accelerometer term is {off}; publish m/s^2 from "
                    f"the driver")
    return (f"{series.topic}: the accelerometer's mean |a| is {g:.4g} m/s^2, not gravity's {G_M_S2:.4g}: its scale "
            f"is off, or the IMU was not static; the accelerometer terms are of what was published")


def unmeasured_axes(series: ImuSeries, axes: list[tuple[str, str]]) -> dict[str, str]:
    """The axes that are 0 (or NaN) in every message, each with why it is left out: an Imu field the
    IMU does not fill (a single-axis gyro's other two axes, an IMU without accelerometer:
    sensor_msgs/Imu has no "absent" value but covariance -1, and drivers publish 0). Such an
    axis has no curve to fit; it is named, not reported as a failed fit. A constant that is
    not 0 (a stuck sensor) stays an error of the fit."""
    out = {}
    for q, a in axes:
        data = series.gyro_rad_s if q == "gyro" else series.accel_m_s2
        col = data[:, AXES[a]]
        if data.shape[0] and not np.any(col):
            out[f"{q}_{a}"] = (f"0 in every one of {data.shape[0]} messages: a field this IMU does not fill "
                               f"(or a signal that never moved by one step); left out")
        elif data.shape[0] and not np.any(np.isfinite(col)):
            out[f"{q}_{a}"] = (f"not a finite number in any of {data.shape[0]} messages: a field this IMU "
                               f"does not fill (NaN); left out")
    return out


def _analyze_series(series: ImuSeries, axes: list[tuple[str, str]], o: Outputs, plot: bool,
                    label: str, taus: str | list[float], overlapping: bool, ci: float,
                    plotter: PlotProcess | None) -> dict:
    if series.sample_rate_hz <= 0:
        other = "receive" if series.stamps == "header" else "header"
        raise InputError(f"{series.topic}: its {series.stamps} stamps do not advance (all "
                         f"{series.timing.get('used', 0)} equal), so they give no sample rate — use "
                         f"--stamps {other} or stamp the messages in the driver")
    segs = series.timing["segments"]
    longest = series.timing["longest_segment_samples"]
    if longest < 100:
        tm = series.timing
        mean_step = tm.get("span_ns", 0) / max(tm["used"] - 1, 1)
        if len(segs) > 10 and tm["nominal_step_ns"] < 0.5 * mean_step:
            # a gap every few messages and a median step far below the mean: bursts of arrivals
            raise InputError(f"{series.topic}: the stamps come in bursts (median step {tm['nominal_step_ns'] * 1e-6:.4g} "
                             f"ms, mean step {mean_step * 1e-6:.4g} ms; {len(segs)} stretches of at most {longest} "
                             f"messages): they are arrival times, not sample times, and give no sample rate — "
                             f"stamp the messages with the sensor's clock in the driver")
        raise InputError(f"{series.topic}: the longest gap-free stretch has only {longest} samples "
                         f"({len(segs)} segments between gaps) — record longer without interruption")
    n_used = usable_samples(segs)
    warnings = [w for w in [held_text(series.timing, series.topic), stuck_text(series.timing, series.topic),
                            period_text(series.timing, series.topic),
                            motion_warning(series), spike_warning(series)] if w]
    warnings += [w for w in [gravity_warning(series)] if w] if any(q == "accel" for q, _ in axes) else []
    t0 = time.perf_counter()
    # One axis' Allan passes at a time, on every core (the kernel releases the GIL), so one
    # angle record is alive beside the samples (one buffer, faulted in once for all axes);
    # each fit (GIL-bound) runs on its own thread while the next axis' passes run.
    results, errors, jobs = {}, {}, {}
    angle = np.empty(longest + 1)
    unmeasured = unmeasured_axes(series, axes)
    if unmeasured and len(unmeasured) == len(axes):
        raise InputError(f"{series.topic}: {', '.join(unmeasured)} {'is' if len(axes) == 1 else 'are'} 0 in every "
                         f"message — nothing to analyse; choose the axes the IMU measures (--axes, parameter axes)")
    with ThreadPoolExecutor(max_workers=1) as fits:
        for q, a in axes:
            if f"{q}_{a}" in unmeasured:
                continue
            try:
                res, t_allan = _axis_curve(series, q, a, taus, overlapping, ci, angle)
            except GyroAllanError as exc:
                errors[f"{q}_{a}"] = str(exc)
                continue
            jobs[(q, a)] = fits.submit(_axis_fit, series, q, a, res, t_allan, o,
                                       (plotter, len(jobs)) if plot and plotter is not None else None)
            del res
        for key, job in jobs.items():
            try:
                results[key] = job.result()
            except GyroAllanError as exc:
                errors[f"{key[0]}_{key[1]}"] = str(exc)
    del angle
    t_axes = time.perf_counter() - t0
    if not results:
        key, why = next(iter(errors.items())) if errors else ("", "no axes selected")
        raise InputError(f"no axis of {series.topic} could be analysed ({key}: {why.split(' — ')[0]}) — "
                         f"{why.split(' — ')[-1] if ' — ' in why else 'check the recording'}")
    if plot:
        title = (f"{label or series.topic}: {n_used / series.sample_rate_hz / 3600:.2f} h at "
                 f"{series.sample_rate_hz:.4g} Hz")
        if plotter is not None:
            # the panels were sent by the fits, numbered in the order of the axes submitted
            position = {key: i for i, key in enumerate(jobs)}
            plotter.finish(o.path("allan.png"), [position[key] for key in results], title)
        else:
            from gyro_allan.plot import plot_allan
            plot_allan(o.path("allan.png"), [_panel(q, a, fit) for (q, a), (_, fit) in results.items()], title)
    summary = {"recording": label or series.topic, "topic": series.topic, "frame_id": series.frame_id,
               "stamps": series.stamps, "sample_rate_hz": series.sample_rate_hz, "timing_check": series.timing,
               "used": used_summary(series),
               "read_s": series.read_s, "axes_s": t_axes, "decoded_fast": series.decoded_fast,
               "decoded_slow": series.decoded_slow, "axes": {f"{q}_{a}": doc for (q, a), (doc, _) in results.items()},
               "errors": errors, "not_measured": unmeasured, "warnings": warnings}
    o.path("summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    from gyro_allan import report
    report.write_kalibr_yaml(o.path("imu.yaml"), {k: fit for k, (_, fit) in results.items()}, series.topic,
                             f"{label or series.topic}, topic {series.topic}, frame {series.frame_id}, "
                             f"{n_used / series.sample_rate_hz:.1f} s at {series.sample_rate_hz:.6g} Hz")
    if plot and plotter is not None:
        plotter.wait()
    return summary


def summary_table(summary: dict) -> str:
    """One line per axis, datasheet units."""
    from gyro_allan.report import NOTE_KEYS

    rows = [f"{'axis':<9} {'term':<26} {'value':>11} {'ci68_lo':>11} {'ci68_hi':>11}  unit"]
    for key, doc in summary["axes"].items():
        for name, t in doc["terms"].items():
            lo, hi = t["display_ci68"]
            rows.append(f"{key:<9} {name:<26} {t['display_value']:11.4g} {lo:11.4g} {hi:11.4g}  {t['display_unit']}")
            floor = t.get("bias_stability_floor")
            if floor:
                flo, fhi = floor["display_ci68"]
                rows.append(f"{key:<9} {'  bias stability (floor)':<26} {floor['display_value']:11.4g} {flo:11.4g} "
                            f"{fhi:11.4g}  {floor['display_unit']}  = 0.664 B, at tau {floor['tau_s']:.4g} s")
        if doc.get("fit_statement"):
            # the values above are not a model of this axis' curve: said beside them, never only in model.json
            rows.append(f"{key:<9} WARNING: {doc['fit_statement']}")
        for note in NOTE_KEYS:
            if doc.get(note):
                rows.append(f"{key:<9} note: {doc[note]}")
    same: dict[str, list[str]] = {}
    for key, why in summary.get("not_measured", {}).items():
        same.setdefault(why, []).append(key)
    rows += [f"{', '.join(keys)}: not measured — {why}" for why, keys in same.items()]
    for key, why in summary["errors"].items():
        rows.append(f"{key:<9} error: {why}")
    return "\n".join(rows)


def read_source(path: str | Path, topic: str | None, stamps: str = "header", progress=None,
                keep_motion: bool = False, frame_id: str | None = None) -> ImuSeries:
    """A bag (io.bag) or a recorder output directory (recording.read_recording) as one
    series; topic None: its only sensor_msgs/Imu topic (io.bag.imu_topic); frame_id: only
    the messages of that header.frame_id (io.bag.read_imu). A bag's motion
    is cut out as the recorder cuts it (cut_motion) unless keep_motion; a recorder
    directory's was cut by its recorder (quality.json)."""
    from gyro_allan.recording import is_recording_dir, read_recording

    if is_recording_dir(path):
        return read_recording(path, topic, stamps, progress=progress, frame_id=frame_id)[0]
    series = read_imu(path, topic, stamps, progress=progress, frame_id=frame_id)
    return series if keep_motion else cut_motion(series)


#: the timing report's counts of what the first check found, kept when motion is cut
_FIRST_CHECK = ("messages", "out_of_order", "out_of_order_at", "duplicates_dropped", "duplicates_at",
                "jittered_back", "jittered_back_at", "repeated_stamps", "repeated_stamps_at",
                "corrupt_messages", "corrupt_at", "held", "held_dropped", "non_finite_dropped", "non_finite_at",
                "stuck_dropped", "stuck_at", "stuck_runs", "stuck_longest")
#: ... and what it found that the re-check adds to (its stretches at another period were cut)
_FIRST_FOUND = ("other_periods", "other_rate_dropped")


def cut_motion(series: ImuSeries) -> ImuSeries:
    """The series without the samples the recorder's static check flags (recording.find_motion:
    a gyro rate over 10 sigma from its followed static reference), re-checked so each cut is
    a gap; the intervals go into timing["motion"] and a warning (motion_warning). Before, a
    bag with a 10 s turn at 0.5 rad/s in 30 min of 200 Hz noise was fitted as a bias
    instability of 4247 deg/h with no angle random walk, without a word."""
    from gyro_allan.io.timing import check_timing
    from gyro_allan.recording import MOTION_K_SIGMA, MOTION_PAD_S, find_motion, in_motion

    if series.stamp_ns.size < 2 or series.sample_rate_hz <= 0:
        return series
    intervals, peak, spikes = find_motion(series.stamp_ns, series.gyro_rad_s, series.sample_rate_hz)
    if not intervals:
        return dataclasses.replace(series, timing={**series.timing, "spikes": spikes}) if spikes else series
    st = series.stamp_ns
    keep = ~in_motion(st, intervals)
    if np.count_nonzero(keep) < 2:
        # before, the empty rest gave "its header stamps do not advance (all 0 equal)"
        worst = ", ".join(f"{k} {v:.3g}" for k, v in peak.items() if v > MOTION_K_SIGMA)
        raise InputError(f"{series.topic}: the static check took all {st.size} samples for motion (the gyro "
                         f"left its static level by over {MOTION_K_SIGMA:g} sigma in {len(intervals)} interval(s) "
                         f"covering the record; peaks in sigma: {worst}) — record the IMU still")
    first = series.timing
    st, gyro, accel, tm = check_timing(st[keep], series.gyro_rad_s[keep], series.accel_m_s2[keep],
                                       source=f"{series.topic}: the stamps left after the motion cut")
    tm.update({k: first[k] for k in _FIRST_CHECK if k in first})
    tm.update({k: first[k] + tm[k] for k in _FIRST_FOUND if k in first})
    t0 = int(series.stamp_ns[0])
    tm["motion_samples_excluded"] = int((~keep).sum())
    tm["motion"] = {"intervals_s": [[(a - t0) * 1e-9, (b - a) * 1e-9] for a, b in intervals],
                    "peak_sigma": peak, "threshold_sigma": MOTION_K_SIGMA, "pad_s": MOTION_PAD_S}
    if spikes:
        tm["spikes"] = spikes
    return dataclasses.replace(series, stamp_ns=st, gyro_rad_s=gyro, accel_m_s2=accel,
                               sample_rate_hz=1e9 / tm["nominal_step_ns"] if tm["nominal_step_ns"] else 0.0,
                               timing=tm)


def spike_warning(series: ImuSeries) -> str | None:
    """One line on the spikes the motion check kept (departures over its threshold shorter
    than MOTION_MIN_SAMPLES), or None."""
    from gyro_allan.recording import MOTION_K_SIGMA, MOTION_MIN_SAMPLES

    spikes = series.timing.get("spikes")
    if not spikes:
        return None
    axes = ", ".join(f"gyro_{a} {v['spikes']} (up to {v['peak_sigma']:.0f} sigma)" for a, v in spikes.items())
    return (f"{series.topic}: spikes over {MOTION_K_SIGMA:g} sigma of the noise, shorter than "
            f"{MOTION_MIN_SAMPLES} samples: {axes}; kept as noise, not cut as motion — they are part of the "
            f"variance N reports (a heavy-tail note says what they do to its interval); if they are "
            f"glitches of the sensor or its link, fix them there")


def motion_warning(series: ImuSeries) -> str | None:
    """One line on the motion cut_motion took out, or None."""
    m = series.timing.get("motion")
    if not m:
        return None
    iv = m["intervals_s"]
    total = sum(d for _, d in iv)
    start, longest = max(iv, key=lambda x: x[1])
    axis, sigma = max(m["peak_sigma"].items(), key=lambda x: x[1])
    cut_s = series.timing["motion_samples_excluded"] / series.sample_rate_hz
    return (f"{series.topic}: the gyro rate left its static level (motion, or spikes) — {len(iv)} interval(s), "
            f"{total:.3f} s in all (the longest {longest:.3f} s from {start:.3f} s into the record, gyro_{axis} "
            f"up to {sigma:.0f} sigma of its noise from the static reference); "
            f"{series.timing['motion_samples_excluded']} samples ({cut_s:.3f} s) cut out as the recorder cuts "
            f"motion (over {m['threshold_sigma']:g} sigma, {m['pad_s']:g} s more on each side); the terms are of "
            f"the static stretches — --keep-motion to analyse every sample")


def used_summary(series: ImuSeries) -> dict:
    """What the analysis used of a series: segments, samples, seconds, and what it left out."""
    tm = series.timing
    segs = tm["segments"]
    n_used = usable_samples(segs)
    rate = series.sample_rate_hz
    return {"segments": len(segs), "samples": n_used, "duration_s": n_used / rate,
            "longest_segment_s": tm["longest_segment_samples"] / rate, "gaps": tm["gaps"],
            "gap_s": tm["gap_seconds"], "messages": tm["messages"],
            "duplicates_dropped": tm["duplicates_dropped"], "held_dropped": tm.get("held_dropped", 0),
            "other_rate_dropped": tm.get("other_rate_dropped", 0), "non_finite_dropped": tm.get("non_finite_dropped", 0),
            "stuck_dropped": tm.get("stuck_dropped", 0), "corrupt_messages": tm.get("corrupt_messages", 0),
            "lone_samples": sum(b - a for a, b in segs) - n_used,
            "motion_samples_excluded": tm.get("motion_samples_excluded", 0), "files": tm.get("files", 1),
            "empty_files": tm.get("empty_files", 0)}


def used_line(used: dict) -> str:
    """The used summary in one line, for terminals and logs."""
    return (f"used {used['samples']} samples ({used['duration_s']:.1f} s) in {used['segments']} uniform "
            f"segment(s) between {used['gaps']} gap(s) ({used['gap_s']:.3f} s without samples, motion cuts included), "
            f"from {used['files']} file(s)"
            + (f" (and {used['empty_files']} empty, killed before their first commit)" if used["empty_files"] else "")
            + f"; longest segment {used['longest_segment_s']:.1f} s; excluded: "
            f"{used['motion_samples_excluded']} motion samples, {used['duplicates_dropped']} duplicates, "
            + (f"{used['held_dropped']} held repeats, " if used.get("held_dropped") else "")
            + (f"{used['other_rate_dropped']} messages at another sample rate, " if used.get("other_rate_dropped") else "")
            + (f"{used['non_finite_dropped']} messages with non-finite values, " if used.get("non_finite_dropped") else "")
            + (f"{used['stuck_dropped']} repeats of a stuck output, " if used.get("stuck_dropped") else "")
            + (f"{used['lone_samples']} lone samples between two gaps, " if used.get("lone_samples") else "")
            + f"{used['corrupt_messages']} corrupt messages")


def analyze_bag(path: str | Path, topic: str | None, axes: str, stamps: str, out: Path, plot: bool = True,
                taus: str | list[float] = "log:10", overlapping: bool = True, ci: float = 0.68,
                progress=None, keep_motion: bool = False, frame_id: str | None = None) -> dict:
    """read_source + analyze_series for one bag or recorder directory, with the analysis'
    imports while it is read: in a fresh single-threaded process the read runs in a forked
    child (io.read_ahead) and the plot child (plot.PlotProcess) starts once the imports are
    done; elsewhere the read runs beside the imports' thread (preload) and the plot child's."""
    from contextlib import nullcontext

    from gyro_allan.io import read_ahead
    from gyro_allan.plot import PlotProcess

    def read() -> ImuSeries:
        series = read_source(path, topic, stamps, progress=progress, keep_motion=keep_motion, frame_id=frame_id)
        # the stamps' work is done once their segments are known: the Allan passes' angle
        # record takes their memory instead of adding to it
        return dataclasses.replace(series, stamp_ns=np.zeros(0, np.int64))

    def analyze(series: ImuSeries, plotter: PlotProcess | None) -> dict:
        return analyze_series(series, parse_axes(axes), out, plot=plot, label=Path(path).name, taus=taus,
                              overlapping=overlapping, ci=ci, plotter=plotter)

    forked = read_ahead.ForkedRead(read) if read_ahead.worth_forking() else None
    if forked is None:
        with PlotProcess() if plot else nullcontext() as plotter:
            loading = preload()
            series = read()
            loading.join()
            return analyze(series, plotter)
    try:
        # the read's child and these imports have the cores to themselves; the plot child (its
        # own imports, 0.6 CPU-s) starts once the imports are done, beside the read's end and
        # the first Allan passes, instead of slowing both from the start
        _import_analysis()
        with PlotProcess() if plot else nullcontext() as plotter:
            return analyze(forked.result(), plotter)
    finally:
        forked.close()
