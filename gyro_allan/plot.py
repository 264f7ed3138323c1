"""Allan deviation plots (matplotlib, imported only here and only when a plot is made)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from gyro_allan.units import rad_s_to_deg_h

if TYPE_CHECKING:
    from gyro_allan.core.allan import AllanResult
    from gyro_allan.core.fit import FitResult


def plot_allan(path: Path, curves: list[tuple[str, AllanResult]], fit: FitResult | None = None,
               title: str = "Allan deviation", show_terms: bool = True) -> Path:
    """Log-log ADEV in deg/h with CI bands; the fitted total and, with show_terms, each kept
    term and the read-off points."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5.5), dpi=110)
    for label, res in curves:
        line, = ax.loglog(res.tau_s, rad_s_to_deg_h(res.adev), marker=".", lw=1.2,
                          label=f"{label} ({'overlapping' if res.overlapping else 'non-overlapping'})")
        ax.fill_between(res.tau_s, rad_s_to_deg_h(res.adev_lo), rad_s_to_deg_h(res.adev_hi),
                        color=line.get_color(), alpha=0.2, lw=0,
                        label=f"{int(round(res.ci * 100))} % interval")
    if fit is not None:
        tau = np.logspace(np.log10(fit.allan.tau_s[0]), np.log10(fit.allan.tau_s[-1]), 200)
        ax.loglog(tau, rad_s_to_deg_h(fit.model.adev(tau)), "k-", lw=1.5, label="fit: total")
        for name in fit.model.names if show_terms else ():
            ax.loglog(tau, rad_s_to_deg_h(fit.model.term_adev(name, tau)), "--", lw=1,
                      label=f"fit: {name.replace('_', ' ')}")
        kept_points = {n: p for n, p in fit.readoff_points.items() if n in fit.model.names}
        for name, (tau_r, adev_r) in (kept_points if show_terms else {}).items():
            ax.plot([tau_r], [rad_s_to_deg_h(adev_r)], "s", mfc="none", ms=8,
                    label=f"read-off: {name.replace('_', ' ')}")
        if fit.tau_range_reason:
            ax.axvspan(min(r.tau_s[0] for _, r in curves) * 0.8, fit.allan.tau_s[0] * 0.9, color="0.85",
                       zorder=0, label="outside the fit range")
        if fit.inadequate_taus_s:
            bad = np.isin(fit.allan.tau_s, fit.inadequate_taus_s)
            ax.plot(fit.allan.tau_s[bad], rad_s_to_deg_h(fit.allan.adev[bad]), "rx", ms=9, mew=2,
                    label="model outside the data's 95 % band")
        statement = fit.adequacy_statement
        if statement:
            import textwrap
            ax.text(0.01, 0.01, "\n".join(textwrap.wrap(statement, 110)), transform=ax.transAxes,
                    fontsize=6.5, color="darkred", va="bottom", ha="left",
                    bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "darkred"})
    ax.set_xlabel("averaging time tau (s)")
    ax.set_ylabel("Allan deviation (deg/h)")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_axes(path: Path, curves: list[tuple[str, str, AllanResult]], title: str) -> Path:
    """Every axis of a recording: gyro ADEV in deg/h on the left, accelerometer ADEV in ug
    on the right (only the panels that have curves)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    quantities = [q for q in ("gyro", "accel") if any(c[1] == q for c in curves)]
    fig, axes = plt.subplots(1, len(quantities), figsize=(7 * len(quantities), 5), dpi=110, squeeze=False)
    for ax, q in zip(axes[0], quantities):
        scale = rad_s_to_deg_h if q == "gyro" else (lambda v: np.asarray(v) / 9.80665 * 1e6)
        for label, quantity, res in curves:
            if quantity != q:
                continue
            line, = ax.loglog(res.tau_s, scale(res.adev), marker=".", lw=1.2, label=label)
            ax.fill_between(res.tau_s, scale(res.adev_lo), scale(res.adev_hi), color=line.get_color(),
                            alpha=0.2, lw=0)
        ax.set_xlabel("averaging time tau (s)")
        ax.set_ylabel("Allan deviation (deg/h)" if q == "gyro" else "Allan deviation (ug)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return Path(path)
