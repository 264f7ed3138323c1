"""Allan deviation plots: the one plot path of the package (matplotlib, imported only here and
only when a plot is made).

Every plot is a grid of panels, one per axis (a single file is one panel): each panel
shows the measured curve with its interval band, and, with a fit, the fitted total, each
kept term with its value and 68 % interval in the legend (bias instability labelled as its
Allan-deviation plateau 0.664 B, what datasheets call bias stability), read-off markers of
the kept terms only, the taus with fewer than MIN_AVERAGES independent averages as
unreliable, the taus where the model leaves the data's band, and the fit's statement.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gyro_allan.units import rad_s_to_deg_h

if TYPE_CHECKING:
    from gyro_allan.core.allan import AllanResult
    from gyro_allan.core.fit import FitResult

#: a tau with fewer independent averages (N / m) than this is drawn as unreliable: its
#: interval rests on fewer than ~10 clusters (IEEE Std 952-1997, C.2: the error grows as 1/sqrt(N/m))
MIN_AVERAGES = 10
_G = 9.80665
#: the y axis of each quantity: ADEV scale from SI and its label
Y_AXIS = {"gyro": (rad_s_to_deg_h, "Allan deviation (deg/h)"),
          "accel": (lambda v: np.asarray(v) / _G * 1e6, "Allan deviation (ug)")}


@dataclass
class Panel:
    """One axis: its curves (label, AllanResult in SI), optionally the fit of the first."""

    title: str
    curves: list[tuple[str, AllanResult]]
    fit: FitResult | None = None
    quantity: str = "gyro"
    show_terms: bool = True


def term_label(name: str, e, quantity: str, tau_floor_s: float | None) -> str:
    """Legend text of a kept term: symbol = value [ci68] in datasheet units (and its parameter)."""
    from gyro_allan.core.model import ACCEL_TERMS, FLICKER_ADEV_FACTOR, TERM_BY_NAME

    t = TERM_BY_NAME[name]
    conv, unit = (ACCEL_TERMS[name].to_display, ACCEL_TERMS[name].display_unit) if quantity == "accel" else (
        t.to_display, t.display_unit)
    text = f"{t.symbol} = {conv(e.value):.4g} {unit} [{conv(e.ci68[0]):.4g}, {conv(e.ci68[1]):.4g}]"
    if t.param:
        text += f", {t.param} {e.param:.3g}"
    if name == "bias_instability":
        tau = f" at tau {tau_floor_s:.3g} s" if tau_floor_s else ""
        text += f"; plateau 0.664 B = {conv(FLICKER_ADEV_FACTOR * e.value):.4g} {unit}{tau}"
    return text


def _draw(ax, panel: Panel) -> None:
    scale, ylabel = Y_AXIS[panel.quantity]
    for label, res in panel.curves:
        few = res.n_samples / res.m < MIN_AVERAGES
        line, = ax.loglog(res.tau_s, scale(res.adev), marker=".", lw=1.2,
                          label=f"{label} ({'overlapping' if res.overlapping else 'non-overlapping'})")
        ax.fill_between(res.tau_s, scale(res.adev_lo), scale(res.adev_hi), color=line.get_color(), alpha=0.2,
                        lw=0, label=f"{label}: {int(round(res.ci * 100))} % interval")
        if few.any():
            ax.plot(res.tau_s[few], scale(res.adev[few]), "o", mfc="white", mec=line.get_color(), ms=6,
                    label=f"unreliable: < {MIN_AVERAGES} averages")
    fit = panel.fit
    if fit is not None:
        from gyro_allan.core.model import TERM_BY_NAME

        tau = np.logspace(np.log10(fit.allan.tau_s[0]), np.log10(fit.allan.tau_s[-1]), 200)
        ax.loglog(tau, scale(fit.model.adev(tau)), "k-", lw=1.5, label="fit: total")
        for name in fit.model.names if panel.show_terms else ():
            ax.loglog(tau, scale(fit.model.term_adev(name, tau)), "--", lw=1,
                      label=term_label(name, fit.estimates[name], panel.quantity, fit.model.bias_instability_tau_s))
        kept_points = {n: p for n, p in fit.readoff_points.items() if n in fit.model.names}
        for name, (tau_r, adev_r) in (kept_points if panel.show_terms else {}).items():
            ax.plot([tau_r], [scale(adev_r)], "s", mfc="none", ms=8, label=f"read-off: {TERM_BY_NAME[name].symbol}")
        if fit.tau_range_reason:
            ax.axvspan(min(r.tau_s[0] for _, r in panel.curves) * 0.8, fit.allan.tau_s[0] * 0.9, color="0.85",
                       zorder=0, label="outside the fit range")
        if fit.inadequate_taus_s:
            bad = np.isin(fit.allan.tau_s, fit.inadequate_taus_s)
            ax.plot(fit.allan.tau_s[bad], scale(fit.allan.adev[bad]), "rx", ms=9, mew=2,
                    label="model outside the data's 95 % band")
        statement = fit.adequacy_statement
        if statement:
            import textwrap
            ax.text(0.01, 0.01, "\n".join(textwrap.wrap(statement, 110)), transform=ax.transAxes,
                    fontsize=6.5, color="darkred", va="bottom", ha="left",
                    bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "darkred"})
    ax.set_xlabel("averaging time tau (s)")
    ax.set_ylabel(ylabel)
    ax.set_title(panel.title, fontsize=10, y=1.0)      # a fixed y: no layout pass to place it
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=6.5, loc="best")


class _Ref:
    """A recorded call's result, or an attribute of the axes, resolved when replayed."""

    def __init__(self, call: int | None, attr: str = "") -> None:
        self.call, self.attr = call, attr

    def __iter__(self):
        yield _Ref(self.call, "[0]")              # ``line, = ax.loglog(...)``

    def get_color(self) -> _Ref:
        return _Ref(self.call, self.attr + ".get_color")


class _Recorder:
    """Stands in for a matplotlib Axes: _draw's calls are recorded as plain data (numpy
    arrays, strings, _Ref), so a panel is described where its fit lives and drawn by
    _replay wherever matplotlib is, even in another process (PlotProcess)."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, tuple, dict]] = []

    @property
    def transAxes(self) -> _Ref:  # noqa: N802 - matplotlib's name
        return _Ref(None, "transAxes")

    def __getattr__(self, name: str):
        def call(*args, **kwargs) -> _Ref:
            self.calls.append((name, args, kwargs))
            return _Ref(len(self.calls) - 1)
        return call


def describe(panel: Panel) -> list[tuple[str, tuple, dict]]:
    """The drawing calls of one panel, as plain data (see _Recorder)."""
    rec = _Recorder()
    _draw(rec, panel)
    return rec.calls


def _replay(ax, calls: list[tuple[str, tuple, dict]]) -> None:
    done: list = []

    def resolve(v):
        if not isinstance(v, _Ref):
            return v
        if v.call is None:
            return getattr(ax, v.attr)
        out = done[v.call]
        for step in filter(None, v.attr.split(".")):
            out = out[0] if step == "[0]" else getattr(out, step)()
        return out

    for name, args, kwargs in calls:
        done.append(getattr(ax, name)(*map(resolve, args), **{k: resolve(v) for k, v in kwargs.items()}))
    _log_ticks(ax)


_SUPERSCRIPT = str.maketrans("-0123456789", "\u207b\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079")


def _decade_label(v: float, _pos=None) -> str:
    """A log tick's label as plain text, 10 with a Unicode superscript: matplotlib's own
    (mathtext, $10^{k}$) was a quarter of each panel's drawing time, in its parser."""
    if not v > 0:
        return ""
    k = math.log10(v)
    return "10" + str(round(k)).translate(_SUPERSCRIPT) if abs(k - round(k)) < 1e-9 else f"{v:g}"


def _log_ticks(ax) -> None:
    """Major ticks only, with the minor grid (2 and 5 of each decade) as one line collection:
    every tick is an artist with its own text, and matplotlib's eight minor ticks per decade
    on both log axes made ticks most of a six-panel figure's drawing time."""
    from matplotlib.collections import LineCollection
    from matplotlib.ticker import FuncFormatter, NullLocator

    ax.xaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_minor_locator(NullLocator())
    ax.xaxis.set_major_formatter(FuncFormatter(_decade_label))
    ax.yaxis.set_major_formatter(FuncFormatter(_decade_label))
    ax.autoscale_view()
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()

    def minor(lo: float, hi: float) -> list[float]:
        decades = range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1)
        return [m * 10.0**d for d in decades for m in (2.0, 5.0) if lo < m * 10.0**d < hi]

    segs = [[(x, y0), (x, y1)] for x in minor(x0, x1)] + [[(x0, y), (x1, y)] for y in minor(y0, y1)]
    ax.add_collection(LineCollection(segs, colors="0.5", linewidths=0.5, alpha=0.15, zorder=0.5), autolim=False)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)


#: one panel: inches and dots per inch; the axes' margins inside it (fractions)
PANEL_IN, DPI = (8.0, 5.5), 110
_MARGINS = {"left": 0.1, "right": 0.98, "bottom": 0.1, "top": 0.93}
#: the title strip above the panels, inches
_TITLE_IN = 0.45


#: the one panel canvas render_panel draws on, kept between panels: (canvas, axes),
#: and the lock that gives it to one panel at a time (a node may plot from several threads)
_CANVAS: list = []
_CANVAS_LOCK = threading.Lock()


def _canvas():
    """render_panel's canvas and axes: made once, emptied of the last panel's artists
    before each panel. A fresh figure and axes per panel built every tick again (each tick is
    a Tick with two lines and two texts) and the axes themselves: six panels of the 3 h bench
    bag took 0.71-0.78 s that way against 0.53-0.57 s on one canvas (timed by hand, three
    runs each). Every panel's pixels are those it has on a fresh figure, whatever was drawn
    before it (test_plot.py compares the bytes)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not _CANVAS:
        fig = Figure(figsize=PANEL_IN, dpi=DPI)
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_subplot()
        fig.subplots_adjust(**_MARGINS)     # fixed margins: tight_layout would draw every label twice
        _CANVAS.extend((canvas, ax))
        return canvas, ax
    canvas, ax = _CANVAS
    for artist in [*ax.lines, *ax.collections, *ax.patches, *ax.texts]:
        artist.remove()
    if ax.legend_ is not None:
        ax.legend_.remove()
    ax.relim()                              # no artists: empty data limits, as a fresh axes has
    ax.set_prop_cycle(None)                 # colours from the first of the cycle again
    ax.set_autoscale_on(True)               # _log_ticks fixed the last panel's limits
    return canvas, ax


def render_panel(calls: list[tuple[str, tuple, dict]]) -> np.ndarray:
    """One panel (describe() data) drawn on the panel canvas (_canvas): RGBA pixels, (h, w, 4) uint8.

    Panels are drawn one by one and pasted into the figure (compose), so a panel is drawn
    as soon as its fit exists (PlotProcess) instead of all of them at the end."""
    with _CANVAS_LOCK:
        canvas, ax = _canvas()
        _replay(ax, calls)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba()).copy()


def compose(path: Path, images: list[np.ndarray], title: str) -> Path:
    """The panels' pixels, three per row under a title strip, as one PNG."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from PIL import Image

    ncols = min(3, len(images))
    nrows = math.ceil(len(images) / ncols)
    h, w = images[0].shape[:2]
    strip = Figure(figsize=(PANEL_IN[0] * ncols, _TITLE_IN), dpi=DPI)
    canvas = FigureCanvasAgg(strip)
    strip.text(0.5, 0.5, title, ha="center", va="center", fontsize=12)
    canvas.draw()
    head = np.asarray(canvas.buffer_rgba())
    out = np.full((head.shape[0] + nrows * h, ncols * w, 4), 255, np.uint8)
    out[:head.shape[0], :head.shape[1]] = head[:, :ncols * w]
    for i, img in enumerate(images):
        r, c = divmod(i, ncols)
        out[head.shape[0] + r * h:head.shape[0] + (r + 1) * h, c * w:(c + 1) * w] = img
    path = Path(path)
    # zlib level 1: half of level 6's encoding time for a six-panel figure (0.22 -> 0.10 s)
    Image.fromarray(out, "RGBA").save(path, compress_level=1)
    return path


def _matplotlib_missing(path: Path) -> bool:
    try:
        import matplotlib
    except ImportError:
        import sys
        print(f"note: {Path(path).name} not written: matplotlib is not installed — pip install matplotlib",
              file=sys.stderr)
        return True
    matplotlib.use("Agg")
    return False


def plot_allan(path: Path, panels: list[Panel] | list[list], title: str) -> Path | None:
    """Write the panels (up to three per row) as one figure; None (and one note on stderr)
    when matplotlib is missing: every other output is still written. A panel is a Panel
    or what describe() made of one."""
    if _matplotlib_missing(path):
        return None
    return compose(path, [render_panel(describe(p) if isinstance(p, Panel) else p) for p in panels], title)


class PlotProcess:
    """plot_allan in a child process started before the data exist.

    The child imports numpy and matplotlib (half a second) on another core while the
    parent reads; ``panel`` sends it one panel as describe() data (no fit objects, so the
    child imports nothing else) as soon as that axis' fit exists, and the child draws it
    while the parent works on; ``finish`` has it compose the figure, ``wait`` returns the
    path (None when matplotlib is missing). A context manager: leaving it early stops the
    child. Its stderr is the parent's.
    """

    def __init__(self) -> None:
        import os
        import subprocess
        import sys

        # the parent's module path, so the child imports this very gyro_allan
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
        self._proc = subprocess.Popen([sys.executable, "-c", "from gyro_allan.plot import _serve; _serve()"],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)

    def _send(self, message: tuple) -> None:
        import pickle

        pickle.dump(message, self._proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
        self._proc.stdin.flush()

    def panel(self, index: int, panel: Panel) -> None:
        """Describe one panel here and send it to be drawn at position ``index``."""
        self._send(("panel", index, describe(panel)))

    def finish(self, path: Path, order: list[int], title: str) -> None:
        """Compose the panels sent at these positions, in this order, into ``path``."""
        self._send(("finish", Path(path), list(order), title))
        self._proc.stdin.close()

    def wait(self) -> Path | None:
        """The path written, or None when matplotlib is missing; a child that failed raises."""
        out = self._proc.stdout.read().decode().strip()
        if self._proc.wait() != 0:
            raise RuntimeError(f"the plot process failed (exit {self._proc.returncode}); its traceback is above")
        return Path(out) if out else None

    def __enter__(self) -> PlotProcess:
        return self

    def __exit__(self, *exc) -> None:
        if self._proc.poll() is None:
            self._proc.kill()
        self._proc.wait()
        for f in (self._proc.stdin, self._proc.stdout):
            if not f.closed:
                f.close()


def _serve() -> None:
    """PlotProcess' child: import matplotlib now, draw each panel as it comes, then compose."""
    import os
    import pickle
    import sys

    try:
        import matplotlib
        matplotlib.use("Agg")
        # while the parent reads: the imports, then one small log-log panel with a legend and a
        # title, which loads the fonts the real panels need
        render_panel([("loglog", ([1e-2, 1e3], [1.0, 1e2]), {"label": "warm-up"}),
                      ("set_title", ("warm-up",), {}), ("legend", (), {"fontsize": 6.5})])
    except ImportError:
        pass                                       # said once, when the figure is composed
    images: dict[int, np.ndarray] = {}
    while True:
        try:
            message = pickle.load(sys.stdin.buffer)
        except EOFError:
            return                                 # the parent stopped before finishing
        if message[0] == "panel":
            if "matplotlib" in sys.modules:
                images[message[1]] = render_panel(message[2])
            continue
        _, path, order, title = message
        if _matplotlib_missing(path):
            return
        compose(path, [images[i] for i in order], title)
        sys.stdout.write(str(path))
        sys.stdout.flush()
        # the PNG is written and closed: end without the interpreter's teardown of
        # matplotlib's modules, 0.13-0.20 s the parent's wait() spent on every run (three
        # runs by hand against 0.007-0.009 s, as gyro-allan's own os._exit)
        os._exit(0)


def plot_plan(path: Path, plan, model, names: dict[str, str] | None = None) -> Path:
    """plan.png: each term's predicted 68 % half-width against recording length, targets
    marked; names: how the legend names each term (an accelerometer's own names)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from gyro_allan.core.model import TERM_BY_NAME
    from gyro_allan.core.plan import halfwidths

    lo = min([60.0] + [v for v in plan.per_term_s.values() if v]) / 2
    hi = max([plan.table_s[-1]] + [v for v in plan.per_term_s.values() if v]) * 2
    lengths = np.geomspace(lo, hi, 60)
    rows = [halfwidths(model, t, plan.sample_rate_hz) for t in lengths]
    fig, ax = plt.subplots(figsize=(7.5, 5))
    for i, name in enumerate(model.names):
        color = f"C{i}"
        ax.loglog(lengths / 3600.0, [100 * r[name] for r in rows], color=color,
                  label=f"{TERM_BY_NAME[name].symbol} ({(names or {}).get(name, name)})")
        if name in plan.targets:
            ax.axhline(100 * plan.targets[name], color=color, ls=":", lw=1)
            need = plan.per_term_s[name]
            if need:
                ax.plot([need / 3600.0], [100 * plan.targets[name]], "o", color=color)
                ax.annotate(f"{need / 3600:.3g} h", (need / 3600.0, 100 * plan.targets[name]),
                            textcoords="offset points", xytext=(5, 5), color=color)
    ax.set_xlabel("recording length (h)")
    ax.set_ylabel("predicted 68 % half-width (%)")
    title = f"how long to record at {plan.sample_rate_hz:g} Hz"
    if plan.duration_s:
        title += f": {plan.duration_s / 3600:.3g} h for every target"
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
