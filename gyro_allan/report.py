"""Write analysis results: allan.csv, model.json, imu.yaml and the terminal table.

Files carry SI units; the terminal table and display fields carry datasheet units.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from gyro_allan import __version__
from gyro_allan.core.allan import AllanResult
from gyro_allan.core.fit import DOMINANCE_SHARE, MAX_CHI2_PER_DOF, P_FIT, SELECTION_CRITERION, FitResult
from gyro_allan.core.model import (ACCEL_TERMS, ALL_TERM_NAMES, FLICKER_ADEV_FACTOR, FLICKER_AVAR_FACTOR, TERM_BY_NAME, TERM_NAMES,
                                   NoiseModel)
from gyro_allan.errors import FitError
from gyro_allan.units import rad_s_to_deg_h

MODEL_METHOD = "allan-wls"


#: allan.csv's unit suffix of the ADEV columns, per quantity (SI)
CSV_UNIT = {"gyro": "rad_s", "accel": "m_s2"}


def write_allan_csv(path: Path, res: AllanResult, quantity: str = "gyro") -> Path:
    """``tau_s,adev_rad_s,adev_lo68_rad_s,adev_hi68_rad_s,n_terms`` (an accelerometer's in
    m/s^2: ``adev_m_s2``; the bounds' level is the curve's ci, in percent)."""
    data = np.column_stack([res.tau_s, res.adev, res.adev_lo, res.adev_hi, res.n_terms])
    u, pct = CSV_UNIT[quantity], int(round(res.ci * 100))
    np.savetxt(path, data, delimiter=",", header=f"tau_s,adev_{u},adev_lo{pct}_{u},adev_hi{pct}_{u},n_terms",
               comments="", fmt=["%.9g", "%.12e", "%.12e", "%.12e", "%d"])
    return Path(path)


def allan_table(res: AllanResult, max_rows: int = 24, quantity: str = "gyro") -> str:
    """A short table of ADEV for the terminal: a gyro's in deg/h, an accelerometer's in ug."""
    pct = int(round(res.ci * 100))
    u, to = ("deg_h", rad_s_to_deg_h) if quantity == "gyro" else ("ug", ACCEL_TERMS["bias_instability"].to_display)
    lines = [f"{'tau_s':>12} {'adev_' + u:>12} {f'lo{pct}_' + u:>12} {f'hi{pct}_' + u:>12} {'n_terms':>10}"]
    idx = np.unique(np.linspace(0, res.tau_s.size - 1, min(max_rows, res.tau_s.size)).astype(int))
    for i in idx:
        lines.append(f"{res.tau_s[i]:12.5g} {to(res.adev[i]):12.5g} {to(res.adev_lo[i]):12.5g} "
                     f"{to(res.adev_hi[i]):12.5g} {res.n_terms[i]:10d}")
    return "\n".join(lines)


def term_names(quantity: str) -> dict[str, tuple[str, str, str, object]]:
    """gyro term name -> (output name, SI unit, display unit, to_display) for the quantity."""
    if quantity == "accel":
        return {n: (a.name, a.unit, a.display_unit, a.to_display) for n, a in ACCEL_TERMS.items()}
    return {n: (n, t.unit, t.display_unit, t.to_display) for n, t in TERM_BY_NAME.items()}


def _accel_words() -> tuple[re.Pattern, dict[str, str]]:
    """The gyro's term words that an accelerometer names otherwise, and one pattern of them."""
    words = {n.replace("_", " "): a.name.replace("_", " ") for n, a in ACCEL_TERMS.items() if a.name != n}
    return re.compile("|".join(sorted(map(re.escape, words), key=len, reverse=True))), words


_ACCEL_WORDS = _accel_words()


def reason_text(why: str, quantity: str) -> str:
    """An omission reason (core.fit names the gyro's terms) in the quantity's words: an
    accelerometer's "rate ramp" is its "acceleration ramp" (one pass, so no word is renamed twice)."""
    if quantity != "accel":
        return why
    pattern, words = _ACCEL_WORDS
    return pattern.sub(lambda m: words[m.group(0)], why)


#: what a fit says of its intervals beside the values (FitResult properties of these names, and
#: model.json keys): the terminal's `note` lines and noise/parameters read them from here
NOTE_KEYS = ("heavy_tail_statement", "quantiser_statement")


def model_dict(fit: FitResult, axis: str, extra: dict | None = None, quantity: str = "gyro") -> dict:
    """The model.json document (SI ``value``; datasheet ``display_value``).

    quantity ``accel`` names the terms as an accelerometer's (velocity random walk in
    m/s^2/sqrt(Hz) = m/s/sqrt(s), bias instability in m/s^2, acceleration random walk in m/s^3/sqrt(Hz)).
    """
    res = fit.allan
    names = term_names(quantity)
    terms = {}
    for name in ALL_TERM_NAMES:
        if name not in fit.estimates:
            continue
        out_name, unit, display_unit, to_display = names[name]
        e = fit.estimates[name]
        terms[out_name] = {"value": e.value, "ci68": [e.ci68[0], e.ci68[1]], "unit": unit,
                           "display_value": to_display(e.value),
                           "display_ci68": [to_display(e.ci68[0]), to_display(e.ci68[1])],
                           "display_unit": display_unit}
        if name == "bias_instability":
            terms[out_name]["bias_stability_floor"] = bias_stability_floor(e, fit.model, unit, display_unit,
                                                                         to_display)
        param = TERM_BY_NAME[name].param
        if param:
            terms[out_name][param] = e.param
            terms[out_name][f"{param}_ci68"] = list(e.param_ci68)
    var = fit.model.imu_rate_variance(res.sample_rate_hz)
    per_sample = ({"imu_angular_velocity_variance_rad2_s2": var, "imu_angular_velocity_stddev_rad_s": math.sqrt(var)}
                  if quantity == "gyro" else
                  {"imu_linear_acceleration_variance_m2_s4": var, "imu_linear_acceleration_stddev_m_s2": math.sqrt(var)})
    omitted = {names[k][0]: reason_text(v, quantity) for k, v in fit.omitted.items()}
    doc = {"generator": f"gyro_allan {__version__}", "sample_rate_hz": res.sample_rate_hz,
           "duration_s": res.duration_s, "n_samples": res.n_samples, "axis": axis, "quantity": quantity,
           "method": MODEL_METHOD, "terms": terms, "omitted": omitted,
           "readoff": {names[k][0]: v for k, v in fit.readoff.items()},
           "readoff_unit": {names[n][0]: names[n][1] for n in TERM_NAMES},
           **per_sample,
           "bias_instability_tau_s": fit.model.bias_instability_tau_s,
           "tau_range_s": list(fit.model.tau_range_s or ()),
           "fit_chi2_per_dof": fit.chi2_per_dof,
           "fit_model_error_floor": fit.model_error_floor,
           "fit_adequate": fit.adequate,
           "fit_inadequate_taus_s": list(fit.inadequate_taus_s),
           "fit_statement": fit.adequacy_statement,
           "fit_tau_range_s": [float(fit.allan.tau_s[0]), float(fit.allan.tau_s[-1])],
           "fit_tau_range_reason": fit.tau_range_reason,
           "white_noise_excess_kurtosis": fit.allan.white_excess_kurtosis,
           "output_step_to_noise": fit.allan.step_to_noise,
           **{key: getattr(fit, key) for key in NOTE_KEYS},
           "selection": selection_dict(fit, names),
           "ekf": ekf_summary(fit, quantity)}
    if extra:
        doc.update(extra)
    return doc


def bias_stability_floor(e, model: NoiseModel, unit: str, display_unit: str, to_display) -> dict:
    """What datasheets call "bias stability": the Allan-deviation floor 0.664 B, with the tau of
    the curve's minimum where it is read (B itself is 1/0.664 = 1.5 times larger); the factor
    is model.FLICKER_ADEV_FACTOR = sqrt(2 ln2 / pi) (IEEE Std 952-1997, C.1.3)."""
    f = FLICKER_ADEV_FACTOR
    return {"value": f * e.value, "ci68": [f * e.ci68[0], f * e.ci68[1]], "unit": unit,
            "display_value": to_display(f * e.value),
            "display_ci68": [to_display(f * e.ci68[0]), to_display(f * e.ci68[1])], "display_unit": display_unit,
            "tau_s": model.bias_instability_tau_s, "factor_of_b": f}


def ekf_summary(fit: FitResult, quantity: str = "gyro") -> dict:
    """What an EKF asks for, SI: the white-noise density and the bias as a first-order
    Gauss-Markov process (sd, correlation time).

    The bias GM comes from the fitted Markov term with the longest correlation time when
    one is kept ("markov fit"); else, when B is kept, from the single GM whose AVAR peak
    matches the flicker floor at the curve's minimum (its peak is 0.6434 s^2 at
    tau = 1.893 T_c; simulate.gm_peak), an equivalent, not a fit; else none.
    """
    from gyro_allan.core.simulate import gm_peak

    rate = fit.allan.sample_rate_hz
    unit_nd, unit_b = ("m/s^2/sqrt(Hz)", "m/s^2") if quantity == "accel" else ("rad/s/sqrt(Hz)", "rad/s")
    est = fit.estimates
    nd = est["angle_random_walk"].value if "angle_random_walk" in est else math.sqrt(
        fit.model.imu_rate_variance(rate) / rate)
    out: dict = {"white_noise_density": nd, "white_noise_density_unit": unit_nd,
                 "white_noise_source": "angle random walk" if "angle_random_walk" in est else "per-sample variance"}
    markovs = [n for n in ("markov_1", "markov_2") if n in est]
    if markovs:
        n = max(markovs, key=lambda k: est[k].param)
        out.update(bias_gm_sd=est[n].value, bias_gm_correlation_time_s=est[n].param,
                   bias_gm_source=f"{n} fit")
    elif "bias_instability" in est and fit.model.bias_instability_tau_s:
        a_star, v_star = gm_peak()
        b = est["bias_instability"].value
        out.update(bias_gm_sd=math.sqrt(FLICKER_AVAR_FACTOR * b * b / v_star),
                   bias_gm_correlation_time_s=fit.model.bias_instability_tau_s / a_star,
                   bias_gm_source="equivalent of bias instability at the Allan minimum")
    if "bias_gm_sd" in out:
        out["bias_gm_sd_unit"] = unit_b
    return out


def selection_dict(fit: FitResult, names: dict | None = None) -> dict:
    """model.json ``selection``: every subset tried with its statistics, and the winner."""
    sel = fit.selection
    names = names or term_names("gyro")
    if sel is None:
        return {}
    rows = [{"terms": [names[n][0] for n in s.names], "label": s.label, "chi2": s.chi2, "dof": s.dof,
             "p_value": s.p_value, "score": s.score, "identifiable": s.identifiable,
             "parameters": s.params, "chosen": s is sel.chosen} for s in sel.subsets]
    return {"criterion": SELECTION_CRITERION, "p_fit_min": P_FIT, "chi2_per_dof_max": MAX_CHI2_PER_DOF,
            "dominance_share_min": DOMINANCE_SHARE, "a_subset_fits": sel.fits,
            "statement": sel.statement, "chosen": sel.chosen.label,
            "runner_up": sel.runner_up.label if sel.runner_up else None, "subsets": rows}


def selection_lines(selection: dict, with_statement: bool = True) -> list[str]:
    """From model.json ``selection``: the winner and the runner-up, one line each, and the
    no-fit statement when there is one (and with_statement)."""
    rows = {r["label"]: r for r in selection.get("subsets", [])}
    if not rows:
        return []

    def line(r: dict) -> str:
        return f"BIC {r['score']:.1f}, chi2 {r['chi2']:.1f} for {r['dof']} dof (p = {r['p_value']:.2g})"

    c = rows[selection["chosen"]]
    floor = "" if selection.get("a_subset_fits", True) else ", with the model-error floor"
    lines = [f"model      {c['label']}: {line(c)}{floor}"]
    if selection.get("runner_up"):
        r = rows[selection["runner_up"]]
        gap = r["score"] - c["score"]
        lines.append(f"runner-up  {r['label']}: {line(r)}, +{gap:.1f} in BIC"
                     + ("; the data barely tell the two apart" if gap < 2.0 else ""))
    if with_statement and selection.get("statement"):
        lines.append(f"WARNING    {selection['statement']}")
    return lines


def write_model_json(path: Path, doc: dict) -> Path:
    """Write model.json; refuses NaN or infinity anywhere (FitError: one line, nothing written)."""
    try:
        text = json.dumps(doc, indent=2, allow_nan=False)
    except ValueError:
        bad = [k for k, v in doc.items() if isinstance(v, float) and not math.isfinite(v)]
        raise FitError(f"the model has a non-finite value ({', '.join(bad) or 'in a term'}): the samples' scale "
                       f"squared exceeds float64 (about 1e308) — give the samples in a larger unit") from None
    Path(path).write_text(text + "\n")
    return Path(path)


def _accepted_doc(path: str | Path) -> dict:
    """A model.json (or the directory holding it) that load_model_json has accepted."""
    p = Path(path)
    return json.loads((p / "model.json" if p.is_dir() else p).read_text())


def model_quantity(path: str | Path) -> str:
    """gyro or accel: what a model.json (or the directory holding it) describes; call after
    load_model_json has accepted it."""
    return "accel" if _accepted_doc(path).get("quantity") == "accel" else "gyro"


def model_warning(path: str | Path, use: str) -> str | None:
    """A warning when the model.json's own fit says it does not describe its recording's
    curve (its fit_statement), for what ``use`` makes of it; None when it does."""
    statement = _accepted_doc(path).get("fit_statement")
    if not statement:
        return None
    return f"{path}: {statement} — {use} is of this model, not of the recording"


def load_model_json(path: str | Path) -> NoiseModel:
    """Read the kept terms of a model.json into a NoiseModel; one-line errors on bad files."""
    p = Path(path)
    if p.is_dir():
        if not (p / "model.json").is_file():
            axes = sorted(d.name for d in p.iterdir() if (d / "model.json").is_file())
            hint = f"; per-axis models here: {', '.join(str(p / a / 'model.json') for a in axes)}" if axes else ""
            raise FitError(f"model {p} is a directory without model.json — give a model.json file{hint}")
        p = p / "model.json"
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        raise FitError(f"model file {p} does not exist — run gyro-allan analyze --out DIR first") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FitError(f"model file {p} cannot be read ({exc}) — give a model.json from gyro-allan analyze") from None
    except json.JSONDecodeError as exc:
        raise FitError(f"model file {p} is not JSON ({exc.msg} at line {exc.lineno}) — give a model.json from gyro-allan analyze") from None
    terms = doc.get("terms") if isinstance(doc, dict) else None
    if not isinstance(terms, dict) or not terms:
        raise FitError(f"model file {p} has no 'terms' — it must come from gyro-allan analyze")
    def number(v, what: str, positive: bool = False) -> float:
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and (
            v > 0 if positive else v >= 0)
        if not ok:
            raise FitError(f"model file {p}: {what} is {v!r}, not a {'positive' if positive else 'non-negative'} "
                           f"finite number — give a model.json from gyro-allan analyze")
        return float(v)

    coeffs, params = {}, {}
    accel_names = {a.name: n for n, a in ACCEL_TERMS.items()}
    for name, entry in terms.items():
        key = accel_names.get(name, name) if doc.get("quantity") == "accel" else name
        if key not in TERM_BY_NAME:
            raise FitError(f"model file {p}: unknown term {name!r} — terms are {', '.join(ALL_TERM_NAMES)}")
        if not isinstance(entry, dict) or entry.get("value") is None:
            raise FitError(f"model file {p}: term {name!r} has no 'value' — give a model.json from gyro-allan analyze")
        coeffs[key] = number(entry["value"], f"term {name!r} value")
        param = TERM_BY_NAME[key].param
        if param:
            params[key] = number(entry.get(param), f"term {name!r} {param}", positive=True)
    tau_range = doc.get("tau_range_s") or None
    if tau_range is not None:
        if not (isinstance(tau_range, list) and len(tau_range) == 2):
            raise FitError(f"model file {p}: tau_range_s is {tau_range!r}, not [low, high] in s — fix it or drop the key")
        tau_range = tuple(number(t, "tau_range_s", positive=True) for t in tau_range)
    tau_b = doc.get("bias_instability_tau_s")
    tau_b = None if tau_b is None else number(tau_b, "bias_instability_tau_s", positive=True)
    try:
        return NoiseModel(coeffs, bias_instability_tau_s=tau_b, tau_range_s=tau_range, parameters=params)
    except ValueError as exc:
        raise FitError(f"model file {p}: {exc} — give a model.json from gyro-allan analyze") from None


def rrw_bound(res: AllanResult) -> float:
    """Largest K the curve allows: K^2 tau/3 at the upper bound of the longest tau, rad/s^2/sqrt(Hz)."""
    return float(res.adev_hi[-1]) * math.sqrt(3.0 / float(res.tau_s[-1]))     # no square: any finite scale


#: Kalibr imu.yaml field of each (quantity, term), with its unit
KALIBR_FIELDS = {("gyro", "angle_random_walk"): ("gyroscope_noise_density", "rad/s/sqrt(Hz)"),
                 ("gyro", "rate_random_walk"): ("gyroscope_random_walk", "rad/s^2/sqrt(Hz)"),
                 ("accel", "angle_random_walk"): ("accelerometer_noise_density", "m/s^2/sqrt(Hz)"),
                 ("accel", "rate_random_walk"): ("accelerometer_random_walk", "m/s^3/sqrt(Hz)")}


def write_kalibr_yaml(path: Path, fits: dict[tuple[str, str], FitResult], rostopic: str, source: str) -> Path:
    """Kalibr's imu.yaml from the fits of one recording, keyed (quantity, axis).

    Each field is the worst (largest) axis, every axis is listed in a comment: a kept N is
    the noise density, else sqrt(per-sample variance / rate); a kept K is the random walk,
    else the conservative bound K = sqrt(3 adev_hi(tau_max)^2 / tau_max) (rrw_bound), said so.
    An axis whose model does not describe its curve (FitResult.adequate) gets a WARNING
    comment with its adequacy_statement, and its values point to it.
    A quantity with no fitted axis (a gyro-only recording) has no fields.
    """
    rate = next(iter(fits.values())).allan.sample_rate_hz
    lines = ["# Kalibr IMU noise parameters written by gyro_allan (IEEE Std 952 Allan fit); each field is",
             "# the worst (largest) axis; an omitted rate random walk is replaced by its conservative bound",
             f"# recording: {source}"]
    # an axis whose model does not describe its curve says so here too, not only in its model.json
    lines += [f"# WARNING {q}_{a}: {fit.adequacy_statement}" for (q, a), fit in fits.items() if not fit.adequate]
    values = {}
    for (quantity, term), (key, unit) in KALIBR_FIELDS.items():
        per_axis = {}
        for (q, a), fit in fits.items():
            if q != quantity:
                continue
            e = fit.estimates.get(term)
            if e is not None:
                per_axis[a] = (e.value, "fit")
            elif term == "rate_random_walk":
                why = reason_text(fit.omitted.get(term, "not kept").split(":", 1)[-1].strip(), quantity)
                per_axis[a] = (rrw_bound(fit.allan), f"bound; omitted: {why}")
            else:
                per_axis[a] = (math.sqrt(fit.model.imu_rate_variance(rate) / rate), "from the per-sample variance")
            if not fit.adequate:
                per_axis[a] = (per_axis[a][0], f"{per_axis[a][1]}; see the WARNING above")
        if per_axis:
            worst = max(per_axis, key=lambda k: per_axis[k][0])
            values[key] = (per_axis[worst][0], unit)
            lines.append(f"# {key} per axis ({unit}): "
                         + ", ".join(f"{a} {v:.4e} ({how})" for a, (v, how) in per_axis.items()))
    lines += [f"rostopic: {rostopic}", f"update_rate: {rate:.6g}"]
    lines += [f"{key}: {v:.6e}  # {unit}" for key, (v, unit) in values.items()]
    Path(path).write_text("\n".join(lines) + "\n")
    return Path(path)


def fit_table(fit: FitResult, truth: NoiseModel | None = None, quantity: str = "gyro") -> str:
    """Kept terms with intervals in datasheet units (an accelerometer's by its own names),
    then what was omitted and why."""
    names = term_names(quantity)
    lines = [f"{'term':<24} {'value':>12} {'ci68_lo':>12} {'ci68_hi':>12}  {'unit':<14}"
             + (f" {'truth':>12} {'error':>8}" if truth else "") + f" {'read-off':>12}"]
    for name, e in fit.estimates.items():
        label, unit, display_unit, to_display = names[name]
        param = TERM_BY_NAME[name].param
        row = (f"{label:<24} {to_display(e.value):12.5g} {to_display(e.ci68[0]):12.5g} "
               f"{to_display(e.ci68[1]):12.5g}  {display_unit:<14}")
        if param:
            row += f" {param} {e.param:.4g} [{e.param_ci68[0]:.4g}, {e.param_ci68[1]:.4g}]"
        if truth:
            tv = truth.coefficients.get(name)
            row += (f" {to_display(tv):12.5g} {e.value / tv - 1:+8.2%}" if tv else f" {'(none)':>12} {'':>8}")
        ro = fit.readoff.get(name)
        row += f" {to_display(ro):12.5g}" if ro is not None else f" {'n/a':>12}"
        lines.append(row)
        if name == "bias_instability":
            fl = bias_stability_floor(e, fit.model, unit, display_unit, to_display)
            lines.append(f"{'  bias stability':<24} {fl['display_value']:12.5g} {fl['display_ci68'][0]:12.5g} "
                         f"{fl['display_ci68'][1]:12.5g}  {display_unit:<14} the ADEV floor 0.664 B "
                         f"(datasheets' figure), at tau {fl['tau_s']:.4g} s")
    for name, why in fit.omitted.items():
        lines.append(f"omitted  {reason_text(why, quantity)}")
    lines += selection_lines(selection_dict(fit))
    if fit.band_statement:
        lines.append(f"WARNING    {fit.band_statement}")
    if fit.tau_range_reason:
        lines.append(f"fit range  {fit.tau_range_reason}")
    for key in NOTE_KEYS:
        if getattr(fit, key):
            lines.append(f"note       {getattr(fit, key)}")
    return "\n".join(lines)
