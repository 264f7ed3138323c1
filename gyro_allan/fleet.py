"""Many recordings, one per-recording function: in this process, or on Dask distributed.

``gyro-allan analyze BAG [BAG ...]`` maps ``analyze_one`` over the bags. Without an engine
the bags run one after another here (each already uses every core for its axes); with
``--workers N`` on a ``distributed.LocalCluster`` of N single-threaded worker processes;
with ``--scheduler tcp://host:8786`` on an existing cluster, whose workers must see the bags
and the output directory at the same paths (a shared file system). Each bag is one task
that reads, analyses and writes its own outputs (all or nothing, outputs.Outputs) and
returns its summary; the fleet summary is written here from what the tasks return.

Outliers across the fleet: per axis and term, the modified z-score of log10(value),
M = 0.6745 (x - median) / MAD, over |M| > 3.5 (B. Iglewicz and D. C. Hoaglin, "How to
Detect and Handle Outliers", ASQC 1993, sec. 3.2; needs three values and a MAD above zero),
and only where the value also lies more than OUTLIER_SE of its own 68 % half-widths from
the fleet median: units that agree within their intervals are not flagged, however tight
the fleet. A term kept in some recordings but not others is counted.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gyro_allan.errors import GyroAllanError, InputError

#: |modified z-score| above which a value is an outlier (Iglewicz & Hoaglin 1993)
OUTLIER_Z = 3.5
#: ... and it must lie this many of its own 68 % half-widths from the fleet median
OUTLIER_SE = 3.0


@dataclass(frozen=True)
class BagJob:
    """One recording of a fleet and where its outputs go."""

    path: str
    out: str
    topic: str | None
    axes: str
    stamps: str = "header"
    plot: bool = True
    taus: str | tuple[float, ...] = "log:10"
    overlapping: bool = True
    ci: float = 0.68
    #: the recording's name in the fleet, unique (recording_names); its file name by default
    name: str = ""
    #: analyse every sample, motion too (analysis.cut_motion not applied)
    keep_motion: bool = False
    #: only the messages of this header.frame_id (io.bag.read_imu)
    frame_id: str | None = None

    @property
    def label(self) -> str:
        return self.name or Path(self.path).name


def recording_names(paths: Sequence[str | Path]) -> list[str]:
    """A unique name per recording: its file name, with as many parent directories as it
    takes to tell apart recordings of the same name (robot1/imu.bag, robot2/imu.bag); the
    same recording given twice is one line."""
    full = [Path(p).resolve() for p in paths]
    seen: dict[Path, str] = {}
    for p, given in zip(full, paths):
        if p in seen:
            raise InputError(f"{given} is given twice (as {seen[p]} too) — give each recording once")
        seen[p] = str(given)
    depth = [1] * len(full)
    while True:
        names = ["/".join(p.parts[-d:]) for p, d in zip(full, depth)]
        clash = {n for n in names if names.count(n) > 1}
        if not clash:
            return names
        depth = [d + 1 if n in clash else d for n, d in zip(names, depth)]


def recording_dirs(names: Sequence[str]) -> list[str]:
    """The output subdirectory of each recording name (recording_names): robot1_imu_bag,
    with _2, _3 ... where two names map to one (imu.bag and imu_bag)."""
    out: list[str] = []
    for name in names:
        d = base = name.replace("/", "_").replace(".", "_")
        k = 1
        while d in out:
            k += 1
            d = f"{base}_{k}"
        out.append(d)
    return out


@dataclass(frozen=True)
class BagResult:
    """What one task returns: the summary, or the one-line error that stopped it."""

    job: BagJob
    summary: dict | None
    error: str | None
    wall_s: float
    worker: str = ""
    #: the traceback of an internal error (a bug), kept for the report
    traceback: str = ""


def _where() -> str:
    """The Dask worker's address when run as a task, else this host's name."""
    try:
        from distributed import get_worker
        return get_worker().address
    except (ImportError, ValueError):
        import socket
        return socket.gethostname()


def analyze_one(job: BagJob, progress=None) -> BagResult:
    """Read, analyse and write one bag (analysis.analyze_bag); a bad bag is an error line, not a failure."""
    from gyro_allan.analysis import analyze_bag

    t0 = time.perf_counter()
    taus = list(job.taus) if isinstance(job.taus, tuple) else job.taus
    try:
        summary = analyze_bag(job.path, job.topic, job.axes, job.stamps, Path(job.out), plot=job.plot,
                              taus=taus, overlapping=job.overlapping, ci=job.ci, progress=progress,
                              keep_motion=job.keep_motion, frame_id=job.frame_id)
        return BagResult(job, summary, None, time.perf_counter() - t0, _where())
    except GyroAllanError as exc:
        return BagResult(job, None, str(exc), time.perf_counter() - t0, _where())
    except Exception as exc:  # noqa: BLE001 - a bug on one bag must not lose the fleet's other results
        import traceback
        return BagResult(job, None, f"internal error ({type(exc).__name__}: {exc}) — a bug in gyro_allan: "
                                    f"please report it with this bag (traceback in fleet_summary.json)",
                         time.perf_counter() - t0, _where(), traceback.format_exc())


def run(jobs: Sequence[BagJob], scheduler: str | None = None, workers: int | None = None,
        progress: Callable[[BagJob], Callable | None] = lambda job: None) -> Iterator[BagResult]:
    """The jobs' results as they finish: in this process when neither engine is named (with
    ``progress(job)`` as each bag's progress callback), else on Dask distributed
    (``scheduler`` address, or a LocalCluster of ``workers`` processes)."""
    if scheduler is None and workers is None:
        for job in jobs:
            yield analyze_one(job, progress(job))
        return
    if workers is not None and workers < 1:
        raise InputError(f"--workers {workers} — give at least 1 worker process")
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise InputError("--scheduler and --workers run on Dask distributed, which is not installed — "
                         "pip install 'dask[distributed]' (or drop the option)") from None
    import logging

    cluster = None
    try:
        if scheduler is not None:
            try:
                client = Client(scheduler, timeout="5s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError(f"cannot reach the Dask scheduler {scheduler} ({type(exc).__name__}: {exc}) — "
                                 f"start one with 'dask scheduler' and 'dask worker {scheduler}', "
                                 f"or use --workers N for a local cluster") from None
        else:
            # one thread per worker: a bag's analysis runs its own threads over the axes
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(cluster)
        with client:
            futures = client.map(analyze_one, list(jobs), pure=False)
            for fut in as_completed(futures):
                yield fut.result()
    finally:
        if cluster is not None:
            cluster.close()


def _rows(results: Sequence[BagResult]) -> dict[tuple[str, str], list[tuple[str, float, float, str]]]:
    """(axis, term) -> [(recording, display value, its 68 % half-width, display unit)] over the analysed bags."""
    rows: dict[tuple[str, str], list[tuple[str, float, float, str]]] = {}
    for r in results:
        if r.summary is None:
            continue
        for key, doc in r.summary["axes"].items():
            for name, t in doc["terms"].items():
                lo, hi = t["display_ci68"]
                rows.setdefault((key, name), []).append((r.job.label, t["display_value"],
                                                         (hi - lo) / 2.0, t["display_unit"]))
    return rows


def outliers(values: Sequence[float]) -> list[float | None]:
    """Modified z-score of log10 of each value (None where it cannot be judged)."""
    v = np.asarray(values, dtype=float)
    if v.size < 3 or np.any(v <= 0):
        return [None] * v.size
    x = np.log10(v)
    med = float(np.median(x))
    mad = float(np.median(np.abs(x - med)))
    if mad == 0.0:
        return [None] * v.size
    return [float(0.6745 * (xi - med) / mad) for xi in x]


def fleet_summary(results: Sequence[BagResult]) -> tuple[str, dict]:
    """fleet_summary.md text and its .json document: a per-axis table of every analysed
    bag, outliers flagged, and the bags that could not be analysed with their reason."""
    analysed = [r for r in results if r.summary is not None]
    failed = [r for r in results if r.summary is None]
    doc: dict = {"recordings": len(results), "analysed": len(analysed), "failed": len(failed),
                 "outlier_rule": f"|modified z-score of log10(value)| > {OUTLIER_Z} (Iglewicz & Hoaglin 1993) "
                                 f"and more than {OUTLIER_SE:g} of its own 68 % half-widths from the fleet median",
                 "terms": [], "outliers": [], "not_analysed": [], "bags": []}
    lines = [f"# Fleet summary: {len(analysed)} of {len(results)} recordings analysed", "",
             f"Outlier: {doc['outlier_rule']}, judged per axis and term over the recordings that keep it.", "",
             "| recording | axis | term | value | unit | fleet median | modified z | outlier |",
             "|---|---|---|---|---|---|---|---|"]
    for (axis, term), vals in sorted(_rows(results).items()):
        zs = outliers([v for _, v, _, _ in vals])
        med = float(np.median([v for _, v, _, _ in vals]))
        for (rec, value, half, unit), z in zip(vals, zs):
            flag = bool(z is not None and abs(z) > OUTLIER_Z and abs(value - med) > OUTLIER_SE * half)
            entry = {"recording": rec, "axis": axis, "term": term, "display_value": value, "display_unit": unit,
                     "fleet_median": med, "modified_z": z, "outlier": flag}
            doc["terms"].append(entry)
            if flag:
                doc["outliers"].append(entry)
            zs_text = "—" if z is None else f"{z:+.2f}"
            lines.append(f"| {rec} | {axis} | {term} | {value:.4g} | {unit} | {med:.4g} | {zs_text} | "
                         f"{'**OUTLIER**' if flag else ''} |")
        if len(vals) < len(analysed):
            lines.append(f"| ({len(analysed) - len(vals)} recordings) | {axis} | {term} | not kept | | | | |")
    for r in failed:
        doc["not_analysed"].append({"recording": r.job.label, "error": r.error,
                                    **({"traceback": r.traceback} if r.traceback else {})})
        lines.append(f"| {r.job.label} | — | not analysed | {r.error} | | | | |")
    for r in results:
        doc["bags"].append({"recording": r.job.label, "path": r.job.path, "out": r.job.out,
                            "wall_s": r.wall_s, "worker": r.worker, "error": r.error})
    # what each recording's own analysis said beside its values: a model that does not
    # describe its curve, motion cut out, an accelerometer not in m/s^2
    doc["warnings"] = [{"recording": r.job.label, "axis": key, "warning": doc_["fit_statement"]}
                       for r in analysed for key, doc_ in r.summary["axes"].items() if doc_.get("fit_statement")]
    doc["warnings"] += [{"recording": r.job.label, "axis": None, "warning": w}
                        for r in analysed for w in r.summary.get("warnings", [])]
    if doc["warnings"]:
        lines += ["", f"{len(doc['warnings'])} warning(s):", ""]
        lines += [f"- {w['recording']}{' ' + w['axis'] if w['axis'] else ''}: {w['warning']}" for w in doc["warnings"]]
    if doc["outliers"]:
        lines += ["", f"{len(doc['outliers'])} outlier(s): "
                  + "; ".join(f"{o['recording']} {o['axis']} {o['term']} {o['display_value']:.4g} {o['display_unit']} "
                              f"(fleet median {o['fleet_median']:.4g})" for o in doc["outliers"])]
    return "\n".join(lines) + "\n", doc
