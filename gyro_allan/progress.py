"""A recording's live Allan curves, refits and stop targets (no rclpy: the recorder node wires it).

Every recorded axis has a core.live.LiveAllan fed with each flushed batch, broken into
segments where the batch has a gap (io.timing.StampStream: the analysis' definitions) or motion
(the recorder's static check, the intervals quality.json lists). Every
``live_fit_period_s`` of sensor time, ``evaluate`` fits each live curve
(core.fit.fit_noise_model, the analysis' own fit) and, for every ``stop_when`` target,
plans the remaining length from the fitted model (core.plan.required_duration). The
targets are reached when, on every axis, each listed term is kept, its 68 % half-width
is within its target, and the fit passes its goodness-of-fit gate (FitResult.adequate).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gyro_allan.axes import AXES
from gyro_allan.core.allan import AllanResult
from gyro_allan.core.live import EXACT_M, LiveAllan
from gyro_allan.core.plan import parse_target, required_duration
from gyro_allan.errors import GyroAllanError, InputError
from gyro_allan.io.timing import StampStream, finite_messages


def parse_stop_when(items: list[str]) -> dict[str, float]:
    """The recorder's stop_when strings (TERM:PCT%, empty strings ignored) as {term: fraction}."""
    out: dict[str, float] = {}
    for text in items:
        if text.strip():
            try:
                name, value = parse_target(text)
            except InputError as exc:
                raise GyroAllanError(f"stop_when: {exc}") from None
            out[name] = value
    return out


@dataclass
class LiveAxes:
    """Live curves of the recorded axes ((quantity, axis) pairs, e.g. ('gyro', 'z'))."""

    axes: list[tuple[str, str]]
    targets: dict[str, float]
    fit_period_s: float
    exact_m: int = EXACT_M
    curves: dict[str, LiveAllan] = field(default_factory=dict)
    step_ns: float | None = None
    _stream: StampStream = field(default_factory=StampStream)
    _fitted_at_samples: int = 0
    #: keys of the axes that have carried a sample other than 0 (analysis.unmeasured_axes)
    _measured: set = field(default_factory=set)

    @staticmethod
    def key(quantity: str, axis: str) -> str:
        return f"{quantity}_{axis}"

    def feed(self, stamps: np.ndarray, gyro: np.ndarray, accel: np.ndarray, moving: np.ndarray,
             step_ns: float | None) -> None:
        """One flushed batch (stamps ns, n x 3 each, moving mask) in recording order."""
        if not step_ns or stamps.size == 0:
            return
        if not self.curves:
            self.step_ns = float(step_ns)
            self.curves = {self.key(q, a): LiveAllan(1e9 / self.step_ns, self.exact_m) for q, a in self.axes}
        # brk[i]: sample i does not continue sample i - 1 (a gap; on grid stamps also a step
        # back or the same stamp): io.timing's definitions, jittered stamps included
        brk = self._stream.gaps(stamps, self.step_ns)
        if self._stream.nominal_ns and self._stream.nominal_ns != self.step_ns:
            self.step_ns = self._stream.nominal_ns      # jittered stamps: the slope between gaps
            for c in self.curves.values():
                c.sample_rate_hz = 1e9 / self.step_ns
        moving = np.asarray(moving, bool)
        finite = finite_messages([gyro, accel])
        if finite is not None:          # a message that is not a number is cut out, as check_timing drops it
            moving = moving | ~finite
        edge = brk.copy()
        edge[0] = True
        edge[1:] |= moving[1:] != moving[:-1]
        starts = np.flatnonzero(edge)
        ends = np.append(starts[1:], stamps.size)
        for q, a in self.axes:
            live = self.curves[self.key(q, a)]
            col = (gyro if q == "gyro" else accel)[:, AXES[a]]
            if self.key(q, a) not in self._measured and np.any(np.isfinite(col) & (col != 0)):
                self._measured.add(self.key(q, a))
            for s, e in zip(starts, ends):
                if moving[s]:
                    live.break_segment()        # motion is cut out, as read_recording cuts it
                    continue
                if not np.all(np.isfinite(col[s:e])):
                    live.break_segment()        # a column NaN throughout this batch: not measured
                    continue
                if brk[s]:
                    live.break_segment()
                live.update(col[s:e])

    @property
    def n_samples(self) -> int:
        return max((c.n_samples for c in self.curves.values()), default=0)

    def due(self) -> bool:
        """A refit is due: fit_period_s of sensor time since the last one."""
        if not self.curves or not self.step_ns:
            return False
        return (self.n_samples - self._fitted_at_samples) * self.step_ns * 1e-9 >= self.fit_period_s

    @property
    def not_measured(self) -> list[str]:
        """The axes 0 in every sample so far: a field the IMU does not fill (left out of the
        live fits and the stop targets, as the analysis leaves them out; before, such an axis
        failed every live fit, so stop_when was never reached)."""
        return [k for k in self.curves if k not in self._measured]

    def snapshot(self) -> dict[str, AllanResult]:
        """The curves now (immutable results: a worker thread can fit them while feeding goes
        on), of the measured axes."""
        self._fitted_at_samples = self.n_samples
        out = {}
        for k, c in self.curves.items():
            if k not in self._measured:
                continue
            r = c.result()
            if r is not None:
                out[k] = r
        return out


def evaluate(snapshot: dict[str, AllanResult], targets: dict[str, float], recorded_s: float,
             cap_s: float) -> tuple[dict, dict]:
    """Fit every live curve and plan what each target still needs: (progress JSON, fits)."""
    from gyro_allan.core.fit import FitError, fit_noise_model
    from gyro_allan.report import term_names

    axes_doc: dict[str, dict] = {}
    fits = {}
    reached_all = bool(targets) and bool(snapshot)
    remaining_all = 0.0
    for key, res in snapshot.items():
        t0 = time.perf_counter()
        try:
            fit = fit_noise_model(res)
        except FitError as exc:
            axes_doc[key] = {"fit": None, "reason": str(exc), "targets_reached": False}
            reached_all = False
            remaining_all = math.inf
            continue
        fits[key] = fit
        # the quantity's own names and datasheet units (an accelerometer's N is a velocity random walk)
        names = term_names(key.split("_")[0])
        terms = {}
        for name, e in fit.estimates.items():
            label, _, unit, conv = names[name]
            half = (e.ci68[1] - e.ci68[0]) / (2 * e.value) if e.value > 0 else math.inf
            terms[name] = {"name": label, "value": conv(e.value), "ci68": [conv(e.ci68[0]), conv(e.ci68[1])],
                           "unit": unit, "half_width_relative": half}
        axis_reached = fit.adequate
        for name, target in targets.items():
            entry = terms.setdefault(name, {"name": names[name][0], "value": None, "unit": names[name][2],
                                            "half_width_relative": None})
            entry["target_relative"] = target
            if name not in fit.estimates:
                entry["reached"] = False
                entry["remaining_s"] = None
                entry["why"] = fit.omitted.get(name, "not kept by the live fit")
                axis_reached = False
                remaining_all = math.inf
                continue
            need = required_duration(fit.model, res.sample_rate_hz, name, target, cap_s=max(cap_s, 1.0))
            entry["reached"] = entry["half_width_relative"] <= target
            entry["planned_total_s"] = need
            entry["remaining_s"] = None if need is None else max(0.0, need - recorded_s)
            axis_reached &= entry["reached"]
            remaining_all = max(remaining_all, math.inf if need is None else max(0.0, need - recorded_s))
        reached_all &= axis_reached
        axes_doc[key] = {"n_samples": res.n_samples, "segments": len(res.segment_samples),
                         "adequate": fit.adequate, "adequacy": fit.adequacy_statement, "terms": terms,
                         "targets_reached": axis_reached, "fit_s": time.perf_counter() - t0}
    doc = {"recorded_s": recorded_s, "cap_s": cap_s, "targets": targets, "axes": axes_doc,
           "targets_reached": reached_all,
           "remaining_s": None if not targets or math.isinf(remaining_all) else remaining_all}
    return doc, fits


def plot(path: Path, snapshot: dict[str, AllanResult], fits: dict, title: str) -> None:
    """live_allan.png through the one plot path (plot.plot_allan), one panel per axis."""
    from gyro_allan.plot import Panel, plot_allan

    panels = [Panel(key, [("live", res)], fits.get(key), quantity=key.split("_")[0]) for key, res in snapshot.items()]
    if panels:
        plot_allan(path, panels, title)
