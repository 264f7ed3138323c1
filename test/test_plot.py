"""The one plot path: panels described as data, drawn here or by PlotProcess' child alike."""

from __future__ import annotations

import dataclasses

import numpy as np

from gyro_allan.core.allan import allan_deviation
from gyro_allan.core.fit import fit_noise_model
from gyro_allan.plot import Panel, PlotProcess, describe, plot_allan


def _panels():
    rng = np.random.default_rng(8)
    out = []
    for k in range(2):
        y = rng.standard_normal(200_000) * 0.01 + np.cumsum(rng.standard_normal(200_000)) * 2e-5 * k
        res = allan_deviation(y, 100.0, "log:10", with_octaves=True)
        out.append(Panel(f"gyro {k}", [(f"gyro {k}", res)], fit_noise_model(res.octave())))
    return out


def test_the_child_process_draws_the_same_png_as_this_process(tmp_path):
    panels = _panels()
    here = plot_allan(tmp_path / "here.png", panels, "title")
    with PlotProcess() as child:
        for i in (1, 0):                               # panels arrive as their fits finish
            child.panel(i, panels[i])
        child.finish(tmp_path / "child.png", [0, 1], "title")
        there = child.wait()
    assert there == tmp_path / "child.png"
    assert here.read_bytes() == there.read_bytes() and there.stat().st_size > 10_000
    # the description is plain data: arrays, strings and numbers, no fit objects
    calls = describe(panels[1])
    assert [c[0] for c in calls][:3] == ["loglog", "fill_between", "plot"]
    assert all(type(a).__module__ in ("builtins", "numpy") or type(a).__name__ == "_Ref"
               for _, args, kw in calls for a in (*args, *kw.values()))


def test_a_panel_has_the_pixels_of_a_fresh_figure_whatever_was_drawn_before():
    # render_panel keeps one canvas between panels (plot._canvas): nothing of a panel drawn
    # before (its lines, band, legend, limits, colour cycle, statement) may show in the next
    from gyro_allan import plot

    panels = [describe(p) for p in _panels()]
    # a panel whose fit leaves the data's band carries the statement text and red crosses
    stated = _panels()[0]
    stated.fit = dataclasses.replace(stated.fit, inadequate_taus_s=tuple(stated.fit.allan.tau_s[-2:].tolist()))
    panels.append(describe(stated))
    fresh = []
    for calls in panels:
        plot._CANVAS.clear()                          # a new figure for each: the reference
        fresh.append(plot.render_panel(calls))
    assert not np.array_equal(fresh[0], fresh[1]) and not np.array_equal(fresh[0], fresh[2])
    plot._CANVAS.clear()
    for i in (2, 0, 1, 1, 2, 0):
        assert np.array_equal(plot.render_panel(panels[i]), fresh[i]), f"panel {i} differs after the others"


def test_a_child_left_before_drawing_ends_and_writes_nothing(tmp_path):
    with PlotProcess() as child:
        proc = child._proc
    assert proc.poll() is not None
    assert list(tmp_path.iterdir()) == []
