"""The ``gyro-allan`` command line: one function per subcommand.

Errors of the package (GyroAllanError) print one line, ``error: <what> — <how to fix>``,
and exit with status 2; anything else is a bug and shows its traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

# One BLAS thread: the fits solve ~20x20 systems a thousand times a curve, where OpenBLAS'
# threads only add hand-overs, and the axes already run on every core (`/usr/bin/time
# gyro-allan analyze` on bench_end_to_end's 3 h 6-axis bag: 12.6 -> 8.7 CPU-s). Set before
# numpy loads it.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402 - after the BLAS thread count

from gyro_allan.errors import GyroAllanError, InputError
from gyro_allan.outputs import Outputs, check_writable

EXIT_USAGE = 2


class Progress:
    """Prints ``label: i/n`` to stderr, but only once a run has taken more than ``after_s``."""

    #: seconds between two updates of the line (a 10 h bag calls once per chunk, 12 000 times)
    EVERY_S = 0.1

    def __init__(self, label: str, after_s: float = 2.0, unit: str = "taus") -> None:
        self.label = label
        self.unit = unit
        self.after_s = after_s
        self.t0 = time.monotonic()
        self.shown = False
        self.last = -math.inf

    def __call__(self, done: int, total: int) -> None:
        elapsed = time.monotonic() - self.t0
        if elapsed < self.after_s and done < total:
            return
        if done < total and elapsed - self.last < self.EVERY_S:
            return
        if elapsed >= self.after_s or self.shown:
            self.shown = True
            self.last = elapsed
            end = "\n" if done >= total else ""
            print(f"\r{self.label}: {done}/{total} {self.unit}, {elapsed:.1f} s", end=end, file=sys.stderr, flush=True)


def _parse_taus(spec: str) -> str | list[float]:
    if "," in spec or spec.replace(".", "", 1).replace("e", "", 1).replace("-", "").isdigit():
        try:
            return [float(t) for t in spec.split(",") if t.strip()]
        except ValueError:
            raise InputError(f"--taus {spec!r} is neither a grid name nor a list of seconds — use octave, decade, log:K or e.g. 0.1,1,10") from None
    return spec


def _out_dir(path: str) -> Path:
    """--out checked, not created: outputs.Outputs creates it when every file is complete."""
    return check_writable(Path(path))


def analyze_samples(samples_si: np.ndarray, sample_rate_hz: float, out: Path, *, taus: str | list[float],
                    overlapping: bool, ci: float, axis: str, rostopic: str, label: str,
                    plot: bool = True, truth=None, quiet: bool = False, also=None,
                    timing: dict | None = None, quantity: str = "gyro") -> dict:
    """Allan curve, fit and every output file for one channel (a gyro's rate in rad/s, or
    with quantity accel an accelerometer's m/s^2); returns the model.json dict.

    ``also(outputs)`` writes further files into the same all-or-nothing set (the demo's recording).
    ``timing``: io.timing.check_timing's report of the file's time column; its gap-free
    segments are analysed (none is stitched across a gap) and it goes into model.json."""
    from gyro_allan import report
    from gyro_allan.core.allan import allan_deviation
    from gyro_allan.core.fit import fit_noise_model

    t0 = time.perf_counter()
    res = allan_deviation(samples_si, sample_rate_hz, taus, overlapping=overlapping, ci=ci,
                          progress=Progress("allan"), with_octaves=True,
                          segments=timing["segments"] if timing is not None else None)
    t_allan = time.perf_counter() - t0
    display = res
    if not isinstance(taus, str) or taus != "octave":
        # the display grid is what the user asked for; the fit uses its octave points
        from gyro_allan.core.allan import tau_grid
        wanted = tau_grid(taus, res.n_samples, sample_rate_hz)
        display = res.subset(np.isin(res.m, wanted))
    t1 = time.perf_counter()
    fit = fit_noise_model(res.octave())
    t_fit = time.perf_counter() - t1
    extra = {"timing_s": {"allan": t_allan, "fit": t_fit}}
    if timing is not None:      # a time column's check, or the rows' (non-finite samples as gaps)
        extra["time_column" if timing["column"] else "row_timing"] = (
            {k: v for k, v in timing.items() if k != "segments"} | {"segments": len(timing["segments"])})
    doc = report.model_dict(fit, axis, extra, quantity=quantity)
    with Outputs(out) as o:
        report.write_allan_csv(o.path("allan.csv"), display, quantity)
        report.write_model_json(o.path("model.json"), doc)
        report.write_kalibr_yaml(o.path("imu.yaml"), {(quantity, axis): fit}, rostopic,
                                 f"{label}, {res.duration_s:.1f} s at {sample_rate_hz:g} Hz")
        written = ["allan.csv", "model.json", "imu.yaml"]
        if also is not None:
            written.append(also(o))
        if plot:
            from gyro_allan.plot import Panel, plot_allan
            if plot_allan(o.path("allan.png"), [Panel(f"{quantity} {axis}", [(label, display)], fit, quantity)],
                          title=f"{label}: {res.duration_s / 3600:.2f} h at {sample_rate_hz:g} Hz"):
                written.append("allan.png")
    if not quiet:
        print(f"{label}: {res.n_samples} samples, {res.duration_s:.1f} s at {sample_rate_hz:.6g} Hz"
              + (f" (from its time column {timing['column']})" if timing is not None and timing["column"] else "")
              + f"; Allan {t_allan:.2f} s, fit {t_fit:.2f} s")
        if timing is not None:
            print(timing_line(timing) + f"; {len(timing['segments'])} gap-free segment(s) analysed")
        print(report.allan_table(display, quantity=quantity))
        print()
        print(report.fit_table(fit, truth, quantity))
        print()
        print("wrote " + ", ".join(str(out / f) for f in written))
    return doc


#: a sample file's physical units: a gyro's rate, an accelerometer's acceleration (units.sample_unit)
PHYSICAL_UNITS = ["rad/s", "deg/s", "deg/h", "m/s^2", "g", "mg"]
#: ... or raw sensor counts with --scale
UNITS = [*PHYSICAL_UNITS, "counts"]


#: a --rate and the rate a file states (fs_hz, its time column) must agree this closely
RATE_TOLERANCE = 0.01


def timing_line(tm: dict) -> str:
    """io.timing.check_timing's report in one line (bags and sample files' time columns)."""
    def where(key: str) -> str:
        return f" (first at {tm[key]})" if tm[key] else ""

    parts = [f"timing: {tm['out_of_order']} out of order{where('out_of_order_at')}"]
    if tm.get("jittered_back"):
        parts.append(f"{tm['jittered_back']} stamps less than a period behind the one before"
                     f"{where('jittered_back_at')} (stamp jitter: kept in recorded order)")
    jittered = tm.get("nominal_from", "median step") != "median step"
    if tm.get("repeated_stamps"):
        parts.append(f"{tm['repeated_stamps']} stamps repeat the one before with another sample"
                     f"{where('repeated_stamps_at')} ("
                     + ("a stamp clock coarser than the period: " if jittered else "") + "kept in recorded order)")
    parts.append(f"{tm['duplicates_dropped']} duplicate messages dropped{where('duplicates_at')}")
    if tm.get("held_dropped"):
        parts.append(f"{tm['held_dropped']} held repeats dropped (each sample published {tm['held']['repeats']} times)")
    if tm.get("non_finite_dropped"):
        parts.append(f"{tm['non_finite_dropped']} messages with non-finite values dropped as gaps{where('non_finite_at')}")
    if tm.get("stuck_dropped"):
        parts.append(f"{tm['stuck_dropped']} repeats of a stuck output dropped as gaps{where('stuck_at')}")
    if tm.get("other_rate_dropped"):
        parts.append(f"{tm['other_rate_dropped']} messages at another sample rate left out")
    parts.append(f"{tm['gaps']} gaps ({tm['gap_seconds']:.3f} s"
                 + (f", first at {tm['gaps_at']}" if tm["gaps_at"] else "") + ")")
    if tm.get("corrupt_messages"):
        parts.append(f"{tm['corrupt_messages']} corrupt messages skipped as gaps (first at {tm['corrupt_at']})")
    if jittered:
        parts.append(f"period {tm['nominal_step_ns'] * 1e-6:.6g} ms from the {tm['nominal_from']}")
    parts.append(f"step jitter between gaps {tm['step_jitter_relative']:.2%}"
                 + ("; the samples are taken as uniform, the stamps as jittered" if jittered else
                    "; NON-UNIFORM sampling" if tm["non_uniform"] else ""))
    return ", ".join(parts)


def _load_rate(args: argparse.Namespace) -> tuple[np.ndarray, float, str, dict | None, str]:
    """Samples in SI (a gyro's rad/s, an accelerometer's m/s^2), their rate in Hz, a label,
    the time column's timing report (None without one) and the quantity (gyro, accel), from
    INPUT --units [--scale [--scale-unit]] --rate.

    The rate a file states wins over none and must agree with a given --rate: an .npz's
    fs_hz, or a text file's time column (its nominal step, io.timing, which also sorts the
    samples, drops duplicate stamps and finds the gaps)."""
    from gyro_allan.io.series import load_series
    from gyro_allan.io.timing import (check_timing, drop_held, finite_messages, held_text, period_text,
                                      stuck_messages, stuck_text)
    from gyro_allan.units import sample_unit

    if args.units == "counts":
        if not (args.scale and math.isfinite(args.scale) and args.scale > 0):
            raise InputError("--units counts needs the sensor's sensitivity — give --scale LSB_PER_UNIT "
                             "(e.g. --scale 96 --scale-unit deg/s for a CRM100 at +-75 deg/s)")
        factor, quantity = sample_unit(args.scale_unit)
        factor /= args.scale
    else:
        if args.scale is not None:
            raise InputError(f"--scale applies to --units counts only — drop it (the samples are in {args.units})")
        factor, quantity = sample_unit(args.units)
    series = load_series(args.input, column=args.column, key=args.key)
    if args.rate is not None:
        from gyro_allan.core.allan import check_sample_rate
        check_sample_rate(args.rate)        # itself, before it is compared with the file's
    values = np.asarray(series.values)      # real numbers: load_series refuses the rest
    timing = None
    given = args.rate
    if series.stamp_ns is not None:
        where = f"{series.source}: the time column {series.time_column}"
        _, values, timing = check_timing(series.stamp_ns, values, source=where)
        step = timing["nominal_step_ns"]
        if not step > 0:
            raise InputError(f"{where} does not advance — fix the column, or rename it and pass --rate HZ")
        stated, what = 1e9 / step, f"{where} steps {step * 1e-6:.6g} ms"
        timing["column"] = series.time_column
        held = timing.get("held")
        if held and given is not None and abs(given * held["published_step_ns"] * 1e-9 - 1) <= RATE_TOLERANCE:
            given = stated                  # --rate named the rate the samples are published at
    else:
        stated, what = series.sample_rate_hz, f"{series.source} states fs_hz"
    if given is not None and stated is not None and abs(given / stated - 1) > RATE_TOLERANCE:
        raise InputError(f"--rate {given:g} Hz disagrees with the file: {what}, {stated:.6g} Hz — drop --rate "
                         f"(the file gives the rate), or fix the file"
                         + (" (a time column's unit goes in its header: time_ms, stamp_ns)" if timing else ""))
    rate = stated if stated is not None else given
    if rate is None:
        raise InputError(f"{args.input} does not state its sample rate — pass --rate HZ")
    if timing is None and (finite_messages([values]) is not None or stuck_messages([values]) is not None):
        # no time column, and samples that are not numbers or repeat a stuck value: the row is
        # the clock, so each is a gap at its row (check_timing on row numbers, its times then
        # scaled to the rate)
        _, values, timing = check_timing(np.arange(values.shape[0], dtype=np.int64), values,
                                         source=f"{series.source}: its rows")
        held = timing.get("held")
        step = timing["nominal_step_ns"]          # rows
        if not step > 0:
            raise InputError(f"{series.source}: {timing['non_finite_dropped']} of {timing['messages']} samples are "
                             f"not finite numbers, and no two of the rest are consecutive — give finite samples")
        if held:
            held["published_step_ns"] = 1e9 / rate
            rate /= step
        timing.update(column=None, gap_seconds=timing["gap_seconds"] * 1e9 / (rate * step),
                      nominal_step_ns=1e9 / rate, median_step_ns=1e9 / rate, span_ns=timing["span_ns"] * 1e9 / rate)
    elif timing is None:
        # no time column: the samples' index is their stamp (held samples are found the same way)
        _, (values,), _, held = drop_held(np.arange(values.shape[0]), [values], 1.0)
        if held:
            held["published_step_ns"] = 1e9 / rate
            rate /= held["repeats"]           # the mean run (the median step, 2 or 3, for runs of 2 and 3)
    name = Path(series.source).name
    for notice in (held_text({"held": held, "nominal_step_ns": 1e9 / rate} if held else {}, name),
                   stuck_text(timing, name) if timing is not None else None,
                   period_text(timing, name) if timing is not None else None):
        if notice:
            print(f"warning: {notice}", file=sys.stderr)
    if timing is not None and timing["column"] and not 1.0 <= rate <= 1e6:
        print(f"warning: {where} gives {rate:.4g} Hz — if its unit is not "
              f"{series.time_column.rsplit('(', 1)[-1].rstrip(')')}, name it in the header (time_ms, stamp_ns)",
              file=sys.stderr)
    if args.units != "counts" and values.size and _looks_like_counts(values):
        print(f"warning: every sample of {series.source} is an integer (up to {np.max(np.abs(values)):.0f}) — "
              f"if these are raw sensor counts, give --units counts --scale LSB_PER_UNIT; analysing them as "
              f"{args.units}", file=sys.stderr)
    return values.astype(np.float64) * factor, float(rate), Path(series.source).name, timing, quantity


def _looks_like_counts(values: np.ndarray) -> bool:
    """Integer dtype, or float samples that are all whole numbers with more than a few levels."""
    if np.issubdtype(values.dtype, np.integer):
        return True
    v = values[: 100_000]
    return bool(np.all(v == np.round(v)) and np.unique(v).size > 3)


def cmd_analyze(args: argparse.Namespace) -> int:
    """gyro-allan analyze INPUT --rate HZ --units U --out DIR, or analyze BAG [BAG ...] --topic T."""
    from gyro_allan.io.bag import is_bag
    from gyro_allan.recording import is_recording_dir

    if any(is_bag(p) or is_recording_dir(p) for p in args.input):
        return _analyze_bags(args)
    if len(args.input) != 1:
        raise InputError(f"{len(args.input)} inputs given — several inputs must all be bags")
    args.input = args.input[0]
    if args.workers is not None or args.scheduler is not None:
        raise InputError(f"--workers/--scheduler spread bags over a Dask cluster; {args.input} is a sample file — "
                         f"drop the option")
    if args.frame_id is not None or args.keep_motion:
        option = "--frame-id" if args.frame_id is not None else "--keep-motion"
        raise InputError(f"{option} applies to bags (a sample file has no frames and no motion check); "
                         f"{args.input} is a sample file — drop the option")
    if args.units is None:
        raise InputError(f"{args.input} is a sample file — say its unit with --units {'|'.join(UNITS)}")
    out = _out_dir(args.out)
    y, rate, label, timing, quantity = _load_rate(args)
    analyze_samples(y, rate, out, taus=_parse_taus(args.taus), overlapping=args.overlap,
                    ci=args.ci, axis=args.axis, rostopic=args.rostopic, label=label,
                    plot=not args.no_plot, timing=timing, quantity=quantity)
    return 0


#: sample-file options a bag cannot use: its stamps give the rate, its message type the units
_NOT_FOR_BAGS = {"rate": "--rate (a bag's stamps give the rate)", "units": "--units (sensor_msgs/Imu is SI)",
                 "scale": "--scale", "column": "--column (use --axes)", "key": "--key"}


def _analyze_bags(args: argparse.Namespace) -> int:
    from gyro_allan.analysis import analyze_bag
    from gyro_allan.io.bag import is_bag
    from gyro_allan.recording import is_recording_dir

    not_bags = [p for p in args.input if not (is_bag(p) or is_recording_dir(p))]
    if not_bags:
        raise InputError(f"{not_bags[0]} is not a bag — give only bags (.bag, rosbag2 directories, .mcap/.db3) "
                         f"or recorder output directories")
    given = [why for name, why in _NOT_FOR_BAGS.items() if getattr(args, name) is not None]
    if given:
        raise InputError(f"{given[0]} does not apply to bags — drop it")
    from gyro_allan.axes import parse_axes
    parse_axes(args.axes)                     # a bad --axes is refused before any bag is read
    out = _out_dir(args.out)
    engine = args.scheduler is not None or args.workers is not None
    if args.scheduler is not None and args.workers is not None:
        raise InputError("--scheduler and --workers both given — use --scheduler ADDRESS for a running "
                         "cluster or --workers N for a local one")
    if len(args.input) == 1 and not engine:
        t0 = time.perf_counter()
        summary = analyze_bag(args.input[0], args.topic, args.axes, args.stamps, out, plot=not args.no_plot,
                              taus=_parse_taus(args.taus), overlapping=args.overlap, ci=args.ci,
                              keep_motion=args.keep_motion, frame_id=args.frame_id,
                              progress=Progress(f"reading {Path(args.input[0]).name}", unit="messages"))
        _print_bag(args.input[0], summary, time.perf_counter() - t0, args, out)
        return 0
    from gyro_allan import fleet

    taus = _parse_taus(args.taus)
    names = fleet.recording_names(args.input)
    jobs = [fleet.BagJob(str(path), str(out / sub), args.topic, args.axes,
                         args.stamps, not args.no_plot, tuple(taus) if isinstance(taus, list) else taus,
                         args.overlap, args.ci, name, args.keep_motion, args.frame_id)
            for path, name, sub in zip(args.input, names, fleet.recording_dirs(names))]
    t0 = time.perf_counter()
    results = []
    for r in fleet.run(jobs, args.scheduler, args.workers,
                       progress=lambda job: Progress(f"reading {job.label}", unit="messages")):
        if r.summary is None:
            print(f"error: {r.job.path}: {r.error}", file=sys.stderr)
        else:
            _print_bag(r.job.path, r.summary, r.wall_s, args, Path(r.job.out))
        results.append(r)
    wall = time.perf_counter() - t0
    order = {job.path: i for i, job in enumerate(jobs)}
    results.sort(key=lambda r: order[r.job.path])
    text, doc = fleet.fleet_summary(results)
    doc["wall_s"] = wall
    doc["engine"] = (f"dask scheduler {args.scheduler}" if args.scheduler else
                     f"dask LocalCluster, {args.workers} worker processes" if args.workers else "this process")
    with Outputs(out) as o:
        for r in results:
            if r.summary is not None:        # each bag's directory is this run's (outputs.Outputs.adopt)
                o.adopt(Path(r.job.out).relative_to(out))
        o.path("fleet_summary.md").write_text(text)
        o.path("fleet_summary.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    failed = [r for r in results if r.summary is None]
    print(f"wrote {out / 'fleet_summary.md'} and .json ({len(results) - len(failed)} recordings analysed, "
          f"{len(failed)} failed, {len(doc['outliers'])} outlier values, {len(doc['warnings'])} warnings) in "
          f"{wall:.2f} s on {doc['engine']}")
    if failed:
        print(f"error: {len(failed)} of {len(results)} bags could not be analysed "
              f"({', '.join(r.job.label for r in failed)}) — see the lines above; the others are written",
              file=sys.stderr)
        return EXIT_USAGE
    return 0


def _print_bag(path: str, summary: dict, total_s: float, args: argparse.Namespace, where: Path) -> None:
    """What a bag's analysis prints: source, timing check, what was used, the terms, the files."""
    from gyro_allan.analysis import summary_table, used_line

    tm = summary["timing_check"]
    print(f"{path}: {summary['topic']} [{summary['frame_id']}], {tm['messages']} messages, "
          f"{summary['sample_rate_hz']:.6g} Hz ({args.stamps} stamps); read {summary['read_s']:.2f} s, "
          f"axes {summary['axes_s']:.2f} s, total {total_s:.2f} s")
    print(timing_line(tm))
    print(used_line(summary["used"]))
    for w in summary.get("warnings", []):
        print(f"warning: {w}", file=sys.stderr)
    print(summary_table(summary))
    print(f"wrote {where}/summary.json, imu.yaml" + ("" if args.no_plot else ", allan.png")
          + " and one model.json per axis")


def cmd_compare(args: argparse.Namespace) -> int:
    """gyro-allan compare INPUT --units U [--rate HZ] --out DIR: Allan model against ARMA."""
    from gyro_allan.compare import compare_models, comparison_markdown, write_comparison

    if not args.arma_max_samples >= 100:
        raise InputError(f"--arma-max-samples {args.arma_max_samples} is too few for an ARMA fit — give at least "
                         f"100 (default 40000)")
    y, rate, label, timing, quantity = _load_rate(args)
    if quantity != "gyro":
        raise InputError(f"compare models a gyro's rate; --units {args.units} is an accelerometer's — "
                         f"analyze it instead (gyro-allan analyze {args.input} --units {args.units})")
    if timing is not None and len(timing["segments"]) > 1:
        dropped = " and ".join(f"{k} {what}" for k, what in ((timing["non_finite_dropped"], "non-finite sample(s)"),
                                                           (timing.get("stuck_dropped", 0), "repeats of a stuck output"))
                               if k)
        shows = (f"its time column shows {timing['gaps']} gap(s)" if timing["column"] else
                 f"its {dropped} leave {timing['gaps']} gap(s)")
        raise InputError(f"{args.input}: {shows}, and the ARMA fit needs "
                         f"gap-free samples — compare a gap-free stretch, or use analyze (it pools the segments)")
    out = _out_dir(args.out)
    found, arma = compare_models(y, rate, np.random.default_rng(args.seed),
                                 bias_instability=args.bias_instability,
                                 arma_max_samples=args.arma_max_samples, arma_criterion=args.criterion,
                                 simulation_factor=args.simulation_factor)
    doc = write_comparison(out, found, arma, label, plot=not args.no_plot)
    print(comparison_markdown(doc))
    print(f"\nwrote {out / 'compare.md'}, {out / 'compare.json'}" + ("" if args.no_plot else f", {out / 'compare.png'}"))
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    """gyro-allan simulate --model model.json --duration S --rate HZ --out FILE."""
    from gyro_allan.core.simulate import simulate
    from gyro_allan.report import load_model_json, model_quantity, model_warning

    out = Path(args.out)
    if out.suffix not in (".npy", ".csv", ".txt"):
        raise InputError(f"output {out} must end in .npy, .csv or .txt — rename --out")
    if not out.parent.is_dir():
        raise InputError(f"the directory of --out {out} does not exist — create it or choose another path")
    if out.is_dir():
        raise InputError(f"--out {out} is a directory — give a file name ending in .npy or .csv")
    check_writable(out.parent)
    model = load_model_json(args.model)
    if not (math.isfinite(args.duration) and math.isfinite(args.rate) and args.duration > 0 and args.rate > 0):
        raise InputError(f"--duration {args.duration} s and --rate {args.rate} Hz must be positive — give finite positive numbers")
    rate_needed = 1.0 / model.tau_range_s[0] if model.tau_range_s else None
    if rate_needed and args.rate < 0.999 * rate_needed and "quantization" in model.coefficients:
        raise InputError(f"--rate {args.rate} Hz cannot resolve quantization identified at "
                         f"tau {model.tau_range_s[0]:g} s — use at least {rate_needed:g} Hz")
    if args.duration * args.rate > 5e8:
        raise InputError(f"{args.duration:g} s at {args.rate:g} Hz is over 5e8 samples — write shorter pieces")
    if args.duration * args.rate < 1:
        raise InputError(f"{args.duration:g} s at {args.rate:g} Hz is not one sample — simulate longer")
    warning = model_warning(args.model, "the simulated noise")     # the input is good: say it, then simulate
    if warning:
        print(f"warning: {warning}", file=sys.stderr)
    t0 = time.monotonic()
    y = simulate(model, args.duration, args.rate, np.random.default_rng(args.seed),
                 bias_instability=args.bias_instability, rate_ramp=args.rate_ramp,
                 ramp_omega0_rad_s=args.ramp_omega0)
    if time.monotonic() - t0 > 2.0:
        print(f"simulate: {y.size} samples in {time.monotonic() - t0:.1f} s", file=sys.stderr)
    accel = model_quantity(args.model) == "accel"
    unit, header = ("m/s^2", "accel_m_s2") if accel else ("rad/s", "rate_rad_s")
    with Outputs(out.parent, replace=False) as o:     # one named file in a shared directory
        if out.suffix == ".npy":
            np.save(o.path(out.name), y)
        else:
            np.savetxt(o.path(out.name), y, header=header, comments="", fmt="%.12e")
    print(f"wrote {y.size} samples ({args.duration:g} s at {args.rate:g} Hz, {unit}) to {out}; "
          f"terms: {', '.join(model.names)}")
    return 0


def _length_text(seconds: float | None) -> str:
    if seconds is None:
        return "not reachable"
    if seconds < 3600.0:
        return f"{seconds / 60.0:.3g} min"
    return f"{seconds / 3600.0:.3g} h"


def _model_json_number(path: str, key: str) -> float | None:
    """A finite number of a model.json (or of DIR/model.json), or None."""
    p = Path(path)
    p = p / "model.json" if p.is_dir() else p
    try:
        v = json.loads(p.read_text()).get(key)
    except (OSError, ValueError, AttributeError):
        return None
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    return float(v) if ok else None


def _model_json_rate(path: str) -> float | None:
    """sample_rate_hz of a model.json (or of DIR/model.json), or None."""
    v = _model_json_number(path, "sample_rate_hz")
    return v if v is not None and v > 0 else None


def cmd_plan(args: argparse.Namespace) -> int:
    """gyro-allan plan (--model M | --term NAME=VALUE UNIT ...) --target TERM:PCT ... [--rate HZ]."""
    from gyro_allan.core.model import NoiseModel, TERM_BY_NAME
    from gyro_allan.core.fit import HEAVY_TAIL_STATED
    from gyro_allan.core.plan import CAP_S, EDGE_HALF_WIDTH, halfwidths, parse_target, parse_term, plan
    from gyro_allan.report import load_model_json, model_quantity, model_warning, term_names

    if bool(args.model) == bool(args.term):
        raise InputError("no model, or two — give --model MODEL.json or --term NAME=VALUE UNIT (one per term)")
    quantity = "gyro"
    if args.model:
        model = load_model_json(args.model)
        quantity = model_quantity(args.model)      # an accelerometer's terms by its names and units
    else:
        terms = dict(parse_term(t) for t in args.term)
        model = NoiseModel(terms)
    rate = args.rate
    if rate is None:
        # the rate the model's recording had (model.json's sample_rate_hz), never guessed from
        # its taus: a fit range that starts above tau0 would give a wrong rate
        rate = _model_json_rate(args.model) if args.model else None
        if rate is None:
            raise InputError("the sample rate is unknown — give --rate HZ")
    targets = dict(parse_target(t) for t in args.target)
    out = _out_dir(args.out) if args.out else None
    # heavy-tailed white noise, as the recording showed it: N's planned interval widens as the fit's does
    kurtosis = max(_model_json_number(args.model, "white_noise_excess_kurtosis") or 0.0, 0.0) if args.model else 0.0
    p = plan(model, rate, targets, white_excess_kurtosis=kurtosis)
    warning = model_warning(args.model, "the plan") if args.model else None
    if warning:
        print(f"warning: {warning}", file=sys.stderr)
    names = term_names(quantity)
    label = {n: names[n][0] for n in names}
    doc = {"quantity": quantity, "sample_rate_hz": p.sample_rate_hz, "cap_s": CAP_S,
           "targets": {label[n]: v for n, v in p.targets.items()},
           "duration_s": p.duration_s, "per_term": {label[n]: v for n, v in p.per_term_s.items()},
           "table": {"length_s": list(p.table_s),
                     "half_width_relative": {label[n]: list(v) for n, v in p.table.items()}},
           "model_si": {label[n]: v for n, v in model.coefficients.items()},
           "model_si_unit": {label[n]: names[n][1] for n in model.coefficients},
           "may_be_left_out": [label[n] for n in p.at_the_edge], "white_noise_excess_kurtosis": kurtosis}
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        print(f"plan at {rate:g} Hz — predicted 68 % half-width of each term against recording length")
        arw = "angle_random_walk"
        if kurtosis > 0 and arw in p.table:
            wider = p.table[arw][-1] / halfwidths(model, p.table_s[-1], rate)[arw]
            if wider >= HEAVY_TAIL_STATED:
                print(f"the model's white noise is heavy-tailed (excess kurtosis {kurtosis:.3g}, from its "
                      f"model.json): {label[arw]}'s half-width is {wider:.2g}x the Gaussian one")
        head = f"{'term':<34}" + "".join(f"{h / 3600:>9g} h" for h in p.table_s)
        print(head)
        for n, row in p.table.items():
            _, _, display_unit, to_display = names[n]
            text = f"{TERM_BY_NAME[n].symbol} = {to_display(model.coefficients[n]):.4g} {display_unit}"
            print(f"{text:<34}" + "".join(f"{100 * v:>9.3g} %" for v in row))
        for n, target in p.targets.items():
            need = p.per_term_s[n]
            if need is not None:
                print(f"{label[n]} to {100 * target:g} %: record {_length_text(need)} ({need:.0f} s)")
        if p.duration_s is not None:
            print(f"every target: record {_length_text(p.duration_s)} ({p.duration_s:.0f} s) of static data")
        for n in p.at_the_edge:
            print(f"note: {label[n]} to {100 * p.targets[n]:g} % is looser than {100 * EDGE_HALF_WIDTH:g} %: at that "
                  f"length the model selection may leave {label[n]} out (up to 10 % of recordings in "
                  f"bench/bench_plan.py); plan {label[n]}:{100 * EDGE_HALF_WIDTH:g}% or tighter to have it kept",
                  file=sys.stderr)
    never = [n for n, v in p.per_term_s.items() if v is None]
    if never:
        # an answer the model cannot give is refused, not returned as the longest length tried
        said = "; ".join(f"{label[n]} to {100 * p.targets[n]:g} % (predicted "
                         f"{100 * halfwidths(model, CAP_S, rate, kurtosis)[n]:.3g} % after {CAP_S / 3600:g} h)" for n in never)
        raise InputError(f"not reachable within {CAP_S / 3600:g} h: {said} — ask for a looser target")
    if out is not None:
        from gyro_allan.plot import plot_plan

        with Outputs(out) as o:
            (o.path("plan.json")).write_text(json.dumps(doc, indent=2) + "\n")
            plot_plan(o.path("plan.png"), p, model, label)
        if not args.json:
            print(f"wrote {out / 'plan.json'}, {out / 'plan.png'}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """gyro-allan demo: generate a CRM100-like recording and analyse it (no hardware)."""
    from gyro_allan.core.simulate import simulate
    from gyro_allan.crm100 import crm100_truth, quantize_lsb

    from gyro_allan.core.allan import MAX_RATE_HZ, MIN_RATE_HZ

    out = _out_dir(args.out)
    if not (math.isfinite(args.duration) and math.isfinite(args.rate) and args.duration > 0
            and MIN_RATE_HZ <= args.rate <= MAX_RATE_HZ and args.duration * args.rate >= 100):
        raise InputError(f"--duration {args.duration:g} s at --rate {args.rate:g} Hz must be finite, positive and "
                         f"give at least 100 samples — e.g. --duration 3600 --rate 100")
    if args.duration * args.rate > 5e8:
        raise InputError(f"--duration {args.duration:g} s at {args.rate:g} Hz is over 5e8 samples — shorten it")
    if not math.isfinite(args.bias_dps):
        raise InputError(f"--bias-dps {args.bias_dps} is not a number — give deg/s, e.g. 0.35")
    truth = crm100_truth()
    rng = np.random.default_rng(args.seed)
    y = simulate(truth, args.duration, args.rate, rng)
    y = quantize_lsb(y + math.radians(args.bias_dps), range_dps=75.0)
    rec = out / "crm100_like_rad_s.npy"
    print(f"generated {rec.name}: {args.duration:g} s at {args.rate:g} Hz, CRM100-like "
          f"(N = 0.2209 deg/sqrt(h), B = 24.4691 deg/h, bias {args.bias_dps} deg/s, 16-bit output)")

    def recording(o: Outputs) -> str:
        np.save(o.path(rec.name), y)
        return rec.name
    analyze_samples(y, args.rate, out, taus="log:10", overlapping=True, ci=0.68, axis="z",
                    rostopic="/imu/data_raw", label="CRM100-like", truth=truth, also=recording)
    return 0


def _input_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", help="CSV/TXT, .npy or .npz file of rate samples")
    p.add_argument("--rate", type=float, help="sample rate, Hz (a text file's time column or an .npz fs_hz array gives it; a --rate must agree with them within 1 %%)")
    p.add_argument("--units", required=True, choices=UNITS, help="unit of the samples (counts: raw, with --scale)")
    _scale_args(p)
    p.add_argument("--column", help="column index (0-based) or header name")
    p.add_argument("--key", help="array name inside an .npz")


def _scale_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scale", type=float, help="--units counts: the sensitivity, LSB per --scale-unit")
    p.add_argument("--scale-unit", default="deg/s", choices=PHYSICAL_UNITS,
                   help="the unit --scale is per (default deg/s, as datasheets give LSB/(deg/s); "
                        "an accelerometer's LSB/g: g)")


class Parser(argparse.ArgumentParser):
    """argparse with the package's error contract: one line ``error: ... — ...``, exit 2."""

    def error(self, message: str):  # noqa: D102 - argparse's hook
        print(f"error: {message} — see {self.prog} --help", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    from gyro_allan import __version__

    p = Parser(prog="gyro-allan", description="Allan-deviation noise identification for gyros (IEEE Std 952).")
    p.add_argument("--version", action="version", version=f"gyro-allan {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    a = sub.add_parser("analyze", help="Allan curve, noise terms and Kalibr yaml from a recording or bags")
    a.add_argument("input", nargs="+", help="CSV/TXT, .npy or .npz file of rate samples; or one or more bags "
                   "(ROS 1 .bag, rosbag2 directory, .mcap, .db3)")
    a.add_argument("--rate", type=float, help="sample rate, Hz (a text file's time column or an .npz fs_hz array gives it; a --rate must agree with them within 1 %%)")
    a.add_argument("--units", choices=UNITS, help="unit of the samples (sample files): a gyro's rate, an accelerometer's m/s^2, g or mg; counts: raw, with --scale")
    _scale_args(a)
    a.add_argument("--column", help="column index (0-based) or header name")
    a.add_argument("--key", help="array name inside an .npz")
    a.add_argument("--topic", help="bags: the sensor_msgs/Imu topic (default: the bag's only Imu topic)")
    a.add_argument("--axes", default="gyro", help="bags: gyro, accel, all or a list such as x,z or accel:z")
    a.add_argument("--stamps", default="header", choices=["header", "receive"], help="bags: which time stamps")
    a.add_argument("--frame-id", default=None,
                   help="bags: only the messages of this header.frame_id (a topic that carries several IMUs)")
    a.add_argument("--keep-motion", action="store_true",
                   help="bags: analyse every sample (motion is cut out by default, as the recorder cuts it)")
    a.add_argument("--taus", default="log:10", help="octave, decade, log:K or a comma list of seconds, each rounded to whole samples (default log:10)")
    a.add_argument("--overlap", dest="overlap", action="store_true", default=True, help="overlapping estimator (default)")
    a.add_argument("--no-overlap", dest="overlap", action="store_false", help="non-overlapping estimator")
    a.add_argument("--ci", type=float, default=0.68,
                   help="confidence level of the Allan curve's band (allan.csv's adev_lo/hi columns, allan.png; "
                        "default 0.68); the terms' intervals are 68 %% whatever it is (ci68 in model.json)")
    a.add_argument("--axis", default="z", help="axis label written to model.json (default z)")
    a.add_argument("--rostopic", default="/imu/data_raw", help="topic written to imu.yaml")
    a.add_argument("--no-plot", action="store_true", help="skip allan.png (no matplotlib needed)")
    a.add_argument("--out", required=True, help="output directory")
    a.add_argument("--workers", type=int, help="bags: analyse them on a local Dask cluster of N worker processes")
    a.add_argument("--scheduler", help="bags: analyse them on the Dask cluster at this address (tcp://host:8786); "
                                       "its workers must see the bags and --out at the same paths")
    a.set_defaults(func=cmd_analyze)

    s = sub.add_parser("simulate", help="samples from a model.json: a gyro's rate (rad/s), an accelerometer's m/s^2")
    s.add_argument("--model", required=True)
    s.add_argument("--duration", type=float, required=True, help="seconds")
    s.add_argument("--rate", type=float, required=True, help="Hz")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--bias-instability", choices=["gm-sum", "first-order"], default="gm-sum",
                   help="flicker as a sum of Gauss-Markov processes (default) or the seed's single first-order filter")
    s.add_argument("--rate-ramp", choices=["deterministic", "second-order"], default="deterministic",
                   help="R t (default) or the seed's second-order filter")
    s.add_argument("--ramp-omega0", type=float, help="corner of the second-order ramp filter, rad/s "
                   "(default 0.1 / longest tau of the model; the seed used 0.05)")
    s.add_argument("--out", required=True, help="FILE.npy or FILE.csv")
    s.set_defaults(func=cmd_simulate)

    c = sub.add_parser("compare", help="Allan-coefficient model against an ARMA model (the seed's Table 2)")
    _input_args(c)
    c.add_argument("--seed", type=int, default=0, help="seed of both simulations")
    c.add_argument("--bias-instability", choices=["gm-sum", "first-order"], default="gm-sum")
    c.add_argument("--criterion", choices=["bic", "aic"], default="bic", help="ARMA order criterion")
    c.add_argument("--arma-max-samples", type=int, default=40_000,
                   help="block-average longer records to this many samples before the ARMA fit")
    c.add_argument("--simulation-factor", type=float, default=1.0,
                   help="each simulation lasts this many times the recording (default 1, as the seed)")
    c.add_argument("--no-plot", action="store_true")
    c.add_argument("--out", required=True, help="output directory")
    c.set_defaults(func=cmd_compare)

    pl = sub.add_parser("plan", help="how long to record: each term's 68 %% half-width against length")
    pl.add_argument("--model", help="model.json from gyro-allan analyze")
    pl.add_argument("--term", action="append", default=[],
                    help="a term of a datasheet model, NAME=VALUE UNIT, e.g. angle_random_walk=0.22deg/sqrt(h) "
                         "(repeat per term; N, B, K, Q, R also work as names)")
    pl.add_argument("--target", action="append", required=True,
                    help="TERM:PCT%%, the relative 68 %% half-width wanted, e.g. bias_instability:3%% (repeatable)")
    pl.add_argument("--rate", type=float, help="sample rate, Hz (default: the model.json's sample_rate_hz)")
    pl.add_argument("--json", action="store_true", help="print the plan as JSON on stdout")
    pl.add_argument("--out", help="directory for plan.json and plan.png")
    pl.set_defaults(func=cmd_plan)

    d = sub.add_parser("demo", help="analyse a generated CRM100-like recording (no hardware)")
    d.add_argument("--out", default="gyro_allan_demo", help="output directory")
    d.add_argument("--duration", type=float, default=3600.0, help="seconds (default 3600)")
    d.add_argument("--rate", type=float, default=100.0, help="Hz (default 100)")
    d.add_argument("--bias-dps", type=float, default=0.35, help="constant bias, deg/s")
    d.add_argument("--seed", type=int, default=2024)
    d.set_defaults(func=cmd_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``gyro-allan``."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except GyroAllanError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE


class _PipeSafe:
    """A text stream whose reader may go away (``gyro-allan analyze ... | head``): from the
    first BrokenPipeError on, what is written is dropped, so the command still writes its
    files (before, the traceback ended it inside its Outputs, which then wrote nothing)."""

    def __init__(self, stream) -> None:
        self._stream, self._gone = stream, False

    def write(self, text: str) -> int:
        if not self._gone:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._gone = True
        return len(text)

    def flush(self) -> None:
        if not self._gone:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._gone = True

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


def run() -> None:
    """The ``gyro-allan`` console script: main(), then the process ends without the
    interpreter's teardown. Every output is closed by then (outputs.Outputs, the plot child
    waited for, a Dask cluster closed); the teardown of numba's and scipy's module graphs
    alone took 0.33 s of every run (start plus exit of a process that loads the analysis'
    modules and kernels: 0.38 s -> 0.05 s, measured by hand while the kernels were numba's)."""
    sys.stdout = _PipeSafe(sys.stdout)
    rc = main()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)


if __name__ == "__main__":
    run()
