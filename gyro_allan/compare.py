"""The seed paper's Table 2, made quantitative: Allan-coefficient model against ARMA.

From one raw recording: identify the terms (Allan-GLS fit); simulate a recording of the
same length and rate from those terms and from an ARMA model fitted to the raw samples
(core.arma); identify the terms again from each simulation with the same fit; tabulate
value, 68 % interval and relative error to the raw value, with the fit and simulation
time of each model.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gyro_allan.core.allan import AllanResult, allan_deviation
from gyro_allan.core.arma import ArmaFit, fit_arma, simulate_arma
from gyro_allan.core.fit import FitResult, fit_noise_model
from gyro_allan.core.model import TERM_BY_NAME
from gyro_allan.core.simulate import simulate

SOURCES = ("raw", "allan-model", "arma")
#: the table's column of each source
SOURCE_NAMES = {"raw": "raw data", "allan-model": "Allan model's simulation", "arma": "ARMA model's simulation"}


@dataclass(frozen=True)
class Identified:
    """One source's Allan curve and fit, with the time spent making and fitting it."""

    allan: AllanResult
    fit: FitResult
    model_fit_time_s: float
    simulation_time_s: float


def identify(y: np.ndarray, sample_rate_hz: float) -> tuple[AllanResult, FitResult, float]:
    """Allan curve (log:10 plus octaves), fit on its octave taus, and the seconds both took."""
    t0 = time.perf_counter()
    res = allan_deviation(y, sample_rate_hz, "log:10", with_octaves=True)
    fit = fit_noise_model(res.octave())
    return res, fit, time.perf_counter() - t0


def compare_models(rate_rad_s: np.ndarray, sample_rate_hz: float, rng: np.random.Generator,
                   bias_instability: str = "gm-sum", arma_max_samples: int = 40_000,
                   arma_criterion: str = "bic", simulation_factor: float = 1.0
                   ) -> tuple[dict[str, Identified], ArmaFit]:
    """Identify the terms from the raw data, an Allan-model simulation and an ARMA simulation.

    Both simulations last simulation_factor times the raw record (1: as in the seed), which
    trades simulation time for less scatter in the reproduced terms.
    """
    y = np.asarray(rate_rad_s, dtype=np.float64)
    duration = simulation_factor * y.size / sample_rate_hz
    res, fit, t_fit = identify(y, sample_rate_hz)
    out = {"raw": Identified(res, fit, t_fit, 0.0)}

    t0 = time.perf_counter()
    sim = simulate(fit.model, duration, sample_rate_hz, rng, bias_instability=bias_instability)
    t_sim = time.perf_counter() - t0
    r, f, _ = identify(sim, sample_rate_hz)
    out["allan-model"] = Identified(r, f, t_fit, t_sim)

    arma = fit_arma(y, sample_rate_hz, criterion=arma_criterion, max_samples=arma_max_samples)
    t0 = time.perf_counter()
    sim = simulate_arma(arma, duration, rng)
    t_sim = time.perf_counter() - t0
    r, f, _ = identify(sim, arma.sample_rate_hz)
    out["arma"] = Identified(r, f, arma.fit_time_s, t_sim)
    return out, arma


def comparison_dict(found: dict[str, Identified], arma: ArmaFit, label: str) -> dict:
    """compare.json: per kept raw term and source, SI value, interval, display value, error."""
    raw = found["raw"].fit
    terms = {}
    for name, e_raw in raw.estimates.items():
        t = TERM_BY_NAME[name]
        row = {"unit": t.unit, "display_unit": t.display_unit}
        for src in SOURCES:
            e = found[src].fit.estimates.get(name)
            if e is None:
                row[src] = {"value": None, "omitted": found[src].fit.omitted.get(name, "not kept")}
                continue
            row[src] = {"value": e.value, "ci68": list(e.ci68), "display_value": t.to_display(e.value),
                        "display_ci68": [t.to_display(e.ci68[0]), t.to_display(e.ci68[1])],
                        "relative_error_to_raw": e.value / e_raw.value - 1.0}
        terms[name] = row
    return {"recording": label, "sample_rate_hz": found["raw"].allan.sample_rate_hz,
            "duration_s": found["raw"].allan.duration_s, "terms": terms,
            # where a source's fitted model does not describe its curve (FitResult.adequacy_statement)
            "fit_statements": {src: found[src].fit.adequacy_statement for src in SOURCES
                               if found[src].fit.adequacy_statement},
            "timing_s": {src: {"model_fit": found[src].model_fit_time_s,
                               "simulation": found[src].simulation_time_s} for src in SOURCES},
            "arma": {"order_p_q": list(arma.order), "ar": list(arma.ar), "ma": list(arma.ma),
                     "sigma2_rad2_s2": arma.sigma2, "decimation": arma.decimation,
                     "modelled_rate_hz": arma.sample_rate_hz, "criterion": arma.criterion,
                     "criterion_by_order": arma.tried}}


def comparison_markdown(doc: dict) -> str:
    """The seed's Table 2: raw / Allan model / ARMA per term, datasheet units."""
    head = (f"Recording: {doc['recording']}, {doc['duration_s'] / 3600:.2f} h at {doc['sample_rate_hz']:g} Hz. "
            f"ARMA{tuple(doc['arma']['order_p_q'])} by {doc['arma']['criterion'].upper()}"
            + (f", fitted after block-averaging by {doc['arma']['decimation']} "
               f"({doc['arma']['modelled_rate_hz']:g} Hz)" if doc["arma"]["decimation"] > 1 else ""))
    lines = [head, "", "| term | unit | raw data | Allan model | error | ARMA model | error |",
             "|---|---|---|---|---|---|---|"]
    for name, row in doc["terms"].items():
        cells = []
        for src in SOURCES:
            v = row[src]
            if v["value"] is None:
                cells.append("omitted")
                if src != "raw":
                    cells.append("—")
                continue
            lo, hi = v["display_ci68"]
            cells.append(f"{v['display_value']:.4g} [{lo:.4g}, {hi:.4g}]")
            if src != "raw":
                cells.append(f"{100 * v['relative_error_to_raw']:+.1f} %")
        lines.append(f"| {name.replace('_', ' ')} | {row['display_unit']} | " + " | ".join(cells) + " |")
    for src, statement in doc.get("fit_statements", {}).items():
        lines += ["", f"WARNING ({SOURCE_NAMES.get(src, src)}): {statement}"]
    tm = doc["timing_s"]
    lines += ["", "| model | fit time | simulation time |", "|---|---|---|",
              f"| Allan model | {tm['allan-model']['model_fit']:.2f} s | {tm['allan-model']['simulation']:.2f} s |",
              f"| ARMA model | {tm['arma']['model_fit']:.2f} s | {tm['arma']['simulation']:.2f} s |"]
    return "\n".join(lines)


def write_comparison(out: Path, found: dict[str, Identified], arma: ArmaFit, label: str,
                     plot: bool = True) -> dict:
    """Write compare.json, compare.md and compare.png into out; returns the JSON document."""
    doc = comparison_dict(found, arma, label)
    from gyro_allan.outputs import Outputs
    with Outputs(out) as o:
        o.path("compare.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
        o.path("compare.md").write_text(comparison_markdown(doc) + "\n")
        if plot:
            from gyro_allan.plot import Panel, plot_allan
            plot_allan(o.path("compare.png"), [Panel("raw data, the Allan model's and the ARMA model's simulations",
                                                     [("raw data", found["raw"].allan),
                                                      ("Allan-model simulation", found["allan-model"].allan),
                                                      (f"ARMA{arma.order} simulation", found["arma"].allan)],
                                                     found["raw"].fit, show_terms=False)],
                       title=f"{label}: raw vs Allan model vs ARMA")
    return doc
