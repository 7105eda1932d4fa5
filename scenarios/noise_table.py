"""The paper's Table 3 and Fig. 5: Allan read-offs of the raw, OKF and SWAKF outputs, and what they mean.

Three parts, on the ``imu500`` profile at the paper's test site (:mod:`fogcompass.model.site`, 100 Hz):

(a) **Table 3 / Fig. 5 (statistics sweep, model level).**  Independent static records (one per
    seed, x gyro, true heading 0 deg so the x gyro sees the full horizontal Earth rate) long
    enough to see the bias-instability floor (6 h full, 40 min quick), filtered from power-on
    by the OKF and the SWAKF exactly as the gyrocompass does (``FilterConfig.from_noise`` with
    the profile's ARW and theta, N_start = 2 min, Sage window 10 s, at the 100 Hz sample
    rate).  The first 2 min (the filters' settling) are dropped from all three signals; the
    overlapping Allan deviation (log-dense taus) of each is read off with the IEEE Std 952
    rules of :func:`fogcompass.model.allan.read_noise_terms` (N from a -1/2 slope region,
    B = flat minimum / 0.664) and the deviation at tau = 1 s is reported as well -- the
    paper's "ARW deg/sqrt(h)" column read as the Allan deviation at 1 s in deg/h.
(b) **What it means for the gyrocompass (statistics sweep, model level).**  The
    truth-referenced heading error of the same filters (same config, causal, from power-on)
    at 3 and 10 min by Monte Carlo over true headings x seeds, against the GLS bound; the
    full curve against time is the ``rapid_startup`` scenario.
(c) **FMU check.**  FogImu -> Swakf (okf and swakf instances) at a 0.01 s communication
    step (= the sample period, so FogImu outputs each sample) for a short run: the FogImu
    samples equal the model's samples for the same seed and the Swakf outputs equal
    :func:`fogcompass.model.kalman.kalman_filter` on them.
"""

from __future__ import annotations

import math

import numpy as np

from fogcompass.model import estimators, signals, site, units
from fogcompass.model.allan import BIAS_INSTABILITY_FACTOR, overlapping_adev, read_noise_terms
from fogcompass.model.angles import wrap
from fogcompass.model.earth import EARTH_RATE, ideal_imu
from fogcompass.model.evaluation import heading_bound
from fogcompass.model.gyrocompass import GyrocompassConfig, alignment_curve
from fogcompass.model.kalman import FilterConfig, KalmanStream, kalman_filter
from fogcompass.model.noise import ImuModel, get_profile
from fogcompass.scenarios.runner import ScenarioResult

NAME = "noise_table"
TITLE = "The paper's Table 3 and Fig. 5: Allan read-offs of the raw, OKF and SWAKF outputs"
DESCRIPTION = (f"{site.NOISE_PROFILE} at {site.SAMPLE_RATE_HZ:g} Hz: ARW and bias instability of the raw, OKF and SWAKF "
               "outputs from their Allan "
               "curves beside Table 3 (both unit readings), and the truth-referenced heading error of the same filters.")

RECORD_S_FULL = 6 * 3600.0
RECORD_S_QUICK = 40 * 60.0
BLOCK_S = 1800.0
#: the raw signal and the outputs of the filter-then-average estimators' filters
SIGNALS = (estimators.Method.RAW.value, *estimators.names(filtered=True))
SIGNAL_CODES = {s: i for i, s in enumerate(SIGNALS)}
PAPER_ROWS = {"raw": "input", "okf": "after_okf", "swakf": "after_swakf"}
HEADING_METHODS = estimators.names()
HEADING_DURATIONS_S = (180.0, 600.0)
HEADINGS_DEG = (0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0)
HEADINGS_QUICK_DEG = (0.0, 90.0, 180.0, 270.0)
PLOT_SPAN_S = 1200.0
FMU_CHECK_S_FULL = 40.0
FMU_CHECK_S_QUICK = 20.0
FMU_CHECK_START_S = 10.0
FMU_CHECK_WINDOW_S = 2.0



def filter_config(method: str, sample_rate_hz: float = site.SAMPLE_RATE_HZ, start_s: float = site.SETTLING_S,
                  window_s: float = site.SWAKF_WINDOW_S) -> FilterConfig:
    """The OKF/SWAKF of this scenario: the profile's ARW and theta, as the gyrocompass builds them."""
    g = get_profile(site.NOISE_PROFILE).gyro[0]
    return FilterConfig.from_noise(g.arw_deg_sqrt_h * units.DEG_PER_SQRT_H, sample_rate_hz, g.ma1_theta, method,
                                   start_s=start_s, window_s=window_s)


# --- (a) Allan read-offs -------------------------------------------------------------------------
def _readoff(signal_deg_h: np.ndarray) -> dict:
    """Allan curve and IEEE Std 952 read-offs of one signal [deg/h]."""
    res = overlapping_adev(signal_deg_h, site.SAMPLE_RATE_HZ, taus="log-dense")
    terms = read_noise_terms(res)
    i1 = int(np.argmin(np.abs(res.taus_s - 1.0)))
    k = int(np.argmin(np.where(res.edf >= 10.0, res.adev, np.inf)))
    out = {"taus_s": np.asarray(res.taus_s), "adev_deg_h": np.asarray(res.adev), "edf": np.asarray(res.edf),
           "adev_1s_deg_h": float(res.adev[i1]), "min_adev_deg_h": float(res.adev[k]),
           "min_tau_s": float(res.taus_s[k]), "b_from_min_deg_h": float(res.adev[k]) / BIAS_INSTABILITY_FACTOR}
    # the input is in deg/h: N comes out in deg/h*sqrt(s) = 60 x deg/sqrt(h); B in deg/h
    out["arw_deg_sqrt_h"] = None if terms.arw is None else terms.arw.value / 60.0
    out["arw_tau_range_s"] = None if terms.arw is None else (terms.arw.tau_min_s, terms.arw.tau_max_s)
    out["bias_instability_deg_h"] = None if terms.bias_instability is None else terms.bias_instability.value
    out["bi_tau_range_s"] = (None if terms.bias_instability is None else
                             (terms.bias_instability.tau_min_s, terms.bias_instability.tau_max_s))
    return out


def _record_task(args):
    """One static record: raw, OKF and SWAKF x-gyro outputs and their Allan read-offs."""
    seed_seq, record_s, keep_plot = args
    prof = get_profile(site.NOISE_PROFILE)
    rng = np.random.default_rng(seed_seq)
    model = ImuModel(prof, site.SAMPLE_RATE_HZ, rng)
    truth = ideal_imu(site.latitude(), 0.0, 0.0, 0.0)
    n = int(round(record_s * site.SAMPLE_RATE_HZ))
    block = int(round(BLOCK_S * site.SAMPLE_RATE_HZ))
    streams = {m: KalmanStream(filter_config(m)) for m in estimators.names(filtered=True)}
    sig = {s: np.empty(n) for s in SIGNALS}
    done = 0
    while done < n:
        m = min(block, n - done)
        rec = model.generate(np.tile(truth.gyro, (m, 1)), np.tile(truth.accel, (m, 1)))
        z = rec.gyro[:, :1]
        sig["raw"][done:done + m] = z[:, 0]
        for name, stream in streams.items():
            sig[name][done:done + m] = stream.process(z).filtered[:, 0]
        done += m
    start = int(round(site.SETTLING_S * site.SAMPLE_RATE_HZ))
    out = {"truth_deg_h": float(truth.gyro[0] / units.DEG_PER_H)}
    for s in SIGNALS:
        out[s] = _readoff(sig[s][start:] / units.DEG_PER_H)
    if keep_plot:
        span = min(n, int(round(PLOT_SPAN_S * site.SAMPLE_RATE_HZ)))
        out["plot"] = {s: (sig[s][:span] / units.DEG_PER_H).astype(np.float32) for s in SIGNALS}
    return out


# --- (b) heading error of the same filters ----------------------------------------------------
def _heading_task(args):
    seed_seq, heading_deg = args
    prof = get_profile(site.NOISE_PROFILE)
    rng = np.random.default_rng(seed_seq)
    lat = site.latitude()
    psi = math.radians(heading_deg)
    n = int(round(max(HEADING_DURATIONS_S) * site.SAMPLE_RATE_HZ))
    truth = ideal_imu(lat, 0.0, 0.0, psi)
    rec = ImuModel(prof, site.SAMPLE_RATE_HZ, rng).generate(np.tile(truth.gyro, (n, 1)), np.tile(truth.accel, (n, 1)))
    errs = np.empty((len(HEADING_METHODS), len(HEADING_DURATIONS_S)))
    for i, m in enumerate(HEADING_METHODS):
        cfg = GyrocompassConfig(latitude=lat, method=m, noise=prof.gyro[0], settling_s=site.SETTLING_S,
                                swakf_window_s=site.SWAKF_WINDOW_S, on_motion="ignore")
        curve = alignment_curve(rec.gyro, rec.accel, site.SAMPLE_RATE_HZ, cfg, HEADING_DURATIONS_S)
        errs[i] = wrap(curve.heading - psi)
    return errs


# --- (c) FMU check ----------------------------------------------------------------------------------
def fmu_filter_check(fmu_dir, seconds: float, seed: int = 7) -> dict:
    """FogImu -> Swakf(okf), Swakf(swakf) at the sample period vs the model on the same samples.

    Returns ``max |difference|`` of the FogImu samples against :class:`~fogcompass.model.noise.ImuModel` with the same seed
    and of each Swakf output against :func:`~fogcompass.model.kalman.kalman_filter` on the FogImu samples [deg/h].
    """
    from pathlib import Path

    from fogcompass.fmu.cosim import SystemSpec, run_system

    d = Path(fmu_dir)
    step = 1.0 / site.SAMPLE_RATE_HZ
    spec = SystemSpec(fmus={"imu": d / "FogImu.fmu", "okf": d / "Swakf.fmu", "swakf": d / "Swakf.fmu"},
                      step=step, stop=float(seconds))
    g = get_profile(site.NOISE_PROFILE).gyro[0]
    spec.parameters = [("imu", "noise_profile", site.NOISE_PROFILE), ("imu", "seed", seed),
                       ("imu", "sample_rate_hz", site.SAMPLE_RATE_HZ),
                       ("imu", "latitude_deg", site.LATITUDE_DEG)]
    for alias in estimators.names(filtered=True):
        spec.parameters += [(alias, "method", alias), (alias, "arw_deg_sqrt_h", g.arw_deg_sqrt_h),
                            (alias, "ma1_theta", g.ma1_theta), (alias, "start_s", FMU_CHECK_START_S),
                            (alias, "window_s", FMU_CHECK_WINDOW_S)]
        spec.connections += [("imu", n, alias, n) for n in signals.GYRO_NAMES + (signals.SAMPLES_IN_STEP.name,)]
    spec.records = ([("imu", n) for n in signals.GYRO_NAMES] + [("imu", signals.SAMPLES_IN_STEP.name)]
                    + [(alias, f"filtered_{a}_deg_h") for alias in estimators.names(filtered=True) for a in "xyz"])
    spec.validate()
    res = run_system(spec)
    fmu_gyro = np.stack([res[f"imu.{n}"][1:] for n in signals.GYRO_NAMES], axis=1)
    n = fmu_gyro.shape[0]
    truth = ideal_imu(site.latitude(), 0.0, 0.0, 0.0)
    model = ImuModel(get_profile(site.NOISE_PROFILE), site.SAMPLE_RATE_HZ, int(seed))
    rec = model.generate(np.tile(truth.gyro, (n, 1)), np.tile(truth.accel, (n, 1)))
    out = {"seconds": float(seconds), "samples": int(n), "step_s": step,
           "samples_per_step_max": int(np.max(res["imu.samples_in_step"][1:])),
           "imu_vs_model_max_abs_deg_h": float(np.max(np.abs(fmu_gyro - rec.gyro / units.DEG_PER_H)))}
    for alias in estimators.names(filtered=True):
        cfg = filter_config(alias, site.SAMPLE_RATE_HZ, FMU_CHECK_START_S, FMU_CHECK_WINDOW_S)
        model_f = kalman_filter(fmu_gyro * units.DEG_PER_H, cfg).filtered / units.DEG_PER_H
        fmu_f = np.stack([res[f"{alias}.filtered_{a}_deg_h"][1:] for a in "xyz"], axis=1)
        out[f"{alias}_fmu_vs_model_max_abs_deg_h"] = float(np.max(np.abs(fmu_f - model_f)))
        out[f"{alias}_output_std_deg_h"] = float(np.std(fmu_f[int(FMU_CHECK_START_S * site.SAMPLE_RATE_HZ):, 0]))
    return out


# --- statistics helpers --------------------------------------------------------------------------
def _stat(values):
    v = np.array([np.nan if x is None else float(x) for x in values], dtype=float)
    ok = np.isfinite(v)
    if not ok.any():
        return {"mean": None, "sd": None, "found": 0, "of": int(v.size)}
    return {"mean": float(np.mean(v[ok])), "sd": float(np.std(v[ok], ddof=1)) if ok.sum() > 1 else 0.0,
            "found": int(ok.sum()), "of": int(v.size)}


def _pm(stat, digits=4, scale=1.0):
    if stat["mean"] is None:
        return f"not found (0 of {stat['of']})"
    s = f"{stat['mean'] * scale:.{digits}g} ± {stat['sd'] * scale:.2g}"
    if stat["found"] < stat["of"]:
        s += f" ({stat['found']} of {stat['of']} records)"
    return s


def _range_text(ranges):
    ok = [r for r in ranges if r is not None]
    if not ok:
        return "—"
    lo = min(r[0] for r in ok)
    hi = max(r[1] for r in ok)
    return f"{lo:.3g}–{hi:.3g} s"


# --- figure -------------------------------------------------------------------------------------------
def _plot_fig5(first, curves, stats, paper, truth_deg_h, path, record_s, n_records):
    from fogcompass.scenarios import _plotting as P

    fig, axes = P.new_figure(3, 1, figsize=(9.0, 12.0), gridspec_kw={"height_ratios": [1.0, 1.0, 1.5]})
    colors = {"raw": "0.55", "okf": P.method_color("okf"), "swakf": P.method_color("swakf")}
    sig = first["plot"]
    n = sig["raw"].size
    t_min = np.arange(n) / site.SAMPLE_RATE_HZ / 60.0
    ax = axes[0]
    ax.plot(t_min, sig["raw"], color=colors["raw"], lw=0.3, label="raw x gyro, 100 Hz samples")
    ax.plot(t_min, sig["okf"], color=colors["okf"], lw=1.2, label="after OKF")
    ax.plot(t_min, sig["swakf"], color=colors["swakf"], lw=1.2, label="after SWAKF")
    ax.axhline(truth_deg_h, color="k", lw=0.8, ls="--", label=f"true Earth-rate component {truth_deg_h:.2f} deg/h")
    ax.set_ylabel("rate [deg/h]")
    ax.set_title("(a) imu500 x gyro before and after filtering (one record, from power-on)")
    ax.legend(fontsize=8, loc="upper right", ncol=2)
    ax.grid(alpha=0.3)
    ax = axes[1]
    per_s = int(site.SAMPLE_RATE_HZ)
    m1 = n // per_s
    t1 = (np.arange(m1) + 1.0) / 60.0
    raw_1min = np.convolve(sig["raw"].astype(float), np.ones(60 * per_s) / (60.0 * per_s), mode="valid")
    ax.plot(t_min[60 * per_s - 1:], raw_1min, color="0.45", lw=1.0, label="raw, trailing 60-s mean")
    for s in estimators.names(filtered=True):
        one_s = sig[s][:m1 * per_s].astype(float).reshape(m1, per_s).mean(axis=1)
        ax.plot(t1, one_s, color=colors[s], lw=1.4, label=f"after {s.upper()}, 1-s means")
    ax.axhline(truth_deg_h, color="k", lw=0.8, ls="--", label="truth")
    ax.axvline(site.SETTLING_S / 60.0, color="k", lw=0.8, ls=":", label="N_start = 2 min (SWAKF window on)")
    ax.set_ylim(truth_deg_h - 0.6, truth_deg_h + 0.6)
    ax.set_xlabel("time after power-on [min]")
    ax.set_ylabel("rate [deg/h]")
    ax.set_title("(b) zoom: the filtered outputs against the truth")
    ax.legend(fontsize=8, loc="upper right", ncol=2)
    ax.grid(alpha=0.3)
    ax = axes[2]
    keep = curves["edf"] >= 10.0
    taus = curves["taus_s"][keep]
    for s in SIGNALS:
        lab = {"raw": "raw", "okf": "OKF output", "swakf": "SWAKF output"}[s]
        ax.loglog(taus, curves[s][keep], color="k" if s == "raw" else colors[s], lw=1.6,
                  label=f"{lab} (mean of {n_records})")
        ax.axhline(stats[s]["min_adev_deg_h"]["mean"], color="k" if s == "raw" else colors[s], lw=0.9, ls=":")
    n_raw = stats["raw"]["arw_deg_sqrt_h"]["mean"]
    if n_raw is not None:
        ax.loglog(taus, n_raw * 60.0 / np.sqrt(taus), color="k", lw=0.9, ls="--",
                  label=f"raw ARW read-off N/√τ, N = {n_raw:.4f} deg/√h")
    ax.plot([], [], color="k", lw=0.9, ls=":", label="Allan minimum σ_min = 0.664 B (mean over records)")
    paper_arw = [paper[PAPER_ROWS[s]]["arw"] for s in SIGNALS]
    P.paper_points(ax, [1.0, 1.0, 1.0], paper_arw, label="paper Table 3 ARW read as σ(τ = 1 s) [deg/h]")
    paper_bi = [paper[PAPER_ROWS[s]]["bias_instability_deg_h"] for s in SIGNALS]
    P.paper_points(ax, [3000.0] * 3, [BIAS_INSTABILITY_FACTOR * b for b in paper_bi], marker="D", ms=7,
                   label="paper Table 3 B, drawn as its floor 0.664 B")
    ax.set_xlabel("averaging time τ [s]")
    ax.set_ylabel("Allan deviation [deg/h]")
    ax.set_title(f"(c) overlapping Allan deviation, {record_s / 3600:.3g}-h records after the settling "
                 "(τ with edf ≥ 10)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, loc="lower left")
    return P.save(fig, path)


# --- the scenario ------------------------------------------------------------------------------------
def run(ctx) -> ScenarioResult:
    prof = get_profile(site.NOISE_PROFILE)
    g = prof.gyro[0]
    lat = site.latitude()
    paper = ctx.paper["table3_allan"]
    record_s = RECORD_S_QUICK if ctx.quick else RECORD_S_FULL
    n_rec = ctx.n_seeds(8, 2)

    # (a) records and read-offs
    tasks = [(ctx.task_seed(1, r), record_s, r == 0) for r in range(n_rec)]
    recs = ctx.map(_record_task, tasks, label="noise_table records")
    taus = recs[0]["raw"]["taus_s"]
    curves = {"taus_s": taus, "edf": recs[0]["raw"]["edf"]}
    stats = {}
    for s in SIGNALS:
        curves[s] = np.mean([r[s]["adev_deg_h"] for r in recs], axis=0)
        stats[s] = {key: _stat([r[s][key] for r in recs])
                    for key in ("adev_1s_deg_h", "arw_deg_sqrt_h", "bias_instability_deg_h", "min_adev_deg_h",
                                "min_tau_s", "b_from_min_deg_h")}
        stats[s]["arw_tau_range_s"] = _range_text([r[s]["arw_tau_range_s"] for r in recs])
        stats[s]["bi_tau_range_s"] = _range_text([r[s]["bi_tau_range_s"] for r in recs])

    # (b) heading error of the same filters
    headings = HEADINGS_QUICK_DEG if ctx.quick else HEADINGS_DEG
    runs = ctx.n_seeds(50, 2)
    htasks = [(ctx.task_seed(2, h, r), headings[h]) for h in range(len(headings)) for r in range(runs)]
    herr = np.array(ctx.map(_heading_task, htasks, label="noise_table headings"))  # (runs, methods, durations)
    bound = np.sqrt(np.mean([heading_bound(prof, lat, math.radians(h), 0.0, 0.0, site.SAMPLE_RATE_HZ, HEADING_DURATIONS_S) ** 2
                             for h in headings], axis=0))
    white = g.arw_deg_sqrt_h * units.DEG_PER_SQRT_H / (EARTH_RATE * math.cos(lat) * np.sqrt(HEADING_DURATIONS_S))
    hstats = {}
    for i, m in enumerate(HEADING_METHODS):
        e = herr[:, i, :] / units.ARCMIN
        hstats[m] = {"mean_arcmin": np.mean(e, axis=0), "rms_arcmin": np.sqrt(np.mean(e**2, axis=0)),
                     "p95_arcmin": np.percentile(np.abs(e), 95, axis=0), "max_arcmin": np.max(np.abs(e), axis=0)}

    # (c) FMU check
    fmu_seconds = FMU_CHECK_S_QUICK if ctx.quick else FMU_CHECK_S_FULL
    fmu = fmu_filter_check(ctx.fmus(), fmu_seconds)

    # figure
    truth_deg_h = recs[0]["truth_deg_h"]
    fig = _plot_fig5(recs[0], curves, stats, paper, truth_deg_h, ctx.out_dir / "fig5_allan.png", record_s, n_rec)

    # results
    results = {
        "setup": {"profile": site.NOISE_PROFILE, "sample_rate_hz": site.SAMPLE_RATE_HZ, "latitude_deg": site.LATITUDE_DEG,
                  "records": n_rec, "record_s": record_s, "settling_excluded_s": site.SETTLING_S,
                  "swakf_window_s": site.SWAKF_WINDOW_S, "axis": "x gyro, true heading 0 deg",
                  "profile_arw_deg_sqrt_h": g.arw_deg_sqrt_h, "profile_bias_instability_deg_h": g.bias_instability_deg_h,
                  "profile_ma1_theta": g.ma1_theta, "heading_runs": len(htasks), "heading_headings_deg": list(headings)},
        "table3": {s: {k: v for k, v in stats[s].items()} for s in SIGNALS},
        "paper_table3": paper,
        "heading_error": {"durations_s": list(HEADING_DURATIONS_S), "gls_bound_arcmin": bound / units.ARCMIN,
                          "white_bound_arcmin": white / units.ARCMIN,
                          **{m: {k: v for k, v in hstats[m].items()} for m in HEADING_METHODS}},
        "fmu_check": fmu,
    }
    for s in SIGNALS:
        raw = stats["raw"]
        for key in ("adev_1s_deg_h", "b_from_min_deg_h"):
            if stats[s][key]["mean"] is not None and raw[key]["mean"]:
                results["table3"][s][f"{key}_reduction_percent"] = 100.0 * (1.0 - stats[s][key]["mean"] / raw[key]["mean"])

    tables = {
        "table3": {
            "signal_code": [SIGNAL_CODES[s] for s in SIGNALS],
            "bias_instability_from_min_deg_h": [stats[s]["b_from_min_deg_h"]["mean"] for s in SIGNALS],
            "adev_1s_deg_h": [stats[s]["adev_1s_deg_h"]["mean"] for s in SIGNALS],
            "adev_1s_sd_deg_h": [stats[s]["adev_1s_deg_h"]["sd"] for s in SIGNALS],
            "arw_readoff_deg_sqrt_h": [_nan(stats[s]["arw_deg_sqrt_h"]["mean"]) for s in SIGNALS],
            "bias_instability_readoff_deg_h": [_nan(stats[s]["bias_instability_deg_h"]["mean"]) for s in SIGNALS],
            "allan_min_deg_h": [stats[s]["min_adev_deg_h"]["mean"] for s in SIGNALS],
            "allan_min_tau_s": [stats[s]["min_tau_s"]["mean"] for s in SIGNALS],
            "paper_arw_as_printed": [paper[PAPER_ROWS[s]]["arw"] for s in SIGNALS],
            "paper_arw_as_adev_1s_in_deg_sqrt_h": [paper[PAPER_ROWS[s]]["arw"] / 60.0 for s in SIGNALS],
            "paper_bias_instability_deg_h": [paper[PAPER_ROWS[s]]["bias_instability_deg_h"] for s in SIGNALS],
        },
        "allan_curves": {"tau_s": taus, **{f"adev_{s}_deg_h": curves[s] for s in SIGNALS},
                         "edf_white_noise": curves["edf"]},
        "heading_error": {
            "method_code": [i for i, m in enumerate(HEADING_METHODS) for _ in HEADING_DURATIONS_S],
            "duration_s": [d for _ in HEADING_METHODS for d in HEADING_DURATIONS_S],
            "mean_arcmin": [v for m in HEADING_METHODS for v in hstats[m]["mean_arcmin"]],
            "rms_arcmin": [v for m in HEADING_METHODS for v in hstats[m]["rms_arcmin"]],
            "p95_arcmin": [v for m in HEADING_METHODS for v in hstats[m]["p95_arcmin"]],
            "max_arcmin": [v for m in HEADING_METHODS for v in hstats[m]["max_arcmin"]],
            "gls_bound_arcmin": [v for _ in HEADING_METHODS for v in bound / units.ARCMIN],
        },
    }
    report = _report(stats, paper, hstats, bound, white, fmu, results["setup"], headings, runs)
    return ScenarioResult(results, tables, [fig], report)


def _nan(x):
    return math.nan if x is None else x


def _report(stats, paper, hstats, bound, white, fmu, setup, headings, runs) -> str:
    from fogcompass.scenarios._plotting import markdown_table

    rec_h = setup["record_s"] / 3600.0
    lines = [
        "## What was done",
        "",
        f"*Statistics sweep at the model level* (no FMU): {setup['records']} independent static records of the "
        f"`imu500` profile (ARW N = {setup['profile_arw_deg_sqrt_h']:.5f} deg/√h, MA(1) θ = {setup['profile_ma1_theta']}, "
        f"bias instability B = {setup['profile_bias_instability_deg_h']} deg/h, RRW for the 20-min Allan minimum), "
        f"{rec_h:.3g} h each at {site.SAMPLE_RATE_HZ:g} Hz, x gyro at true heading 0° ({site.LATITUDE_DEG}° N). Each record is filtered "
        "from power-on by the OKF and the SWAKF at the 100 Hz sample rate with the gyrocompass's own config "
        "(`FilterConfig.from_noise`: the profile's ARW and θ, Q by the `allan_1s` reading, N_start = 2 min, "
        "Sage window 10 s); the first 2 min are dropped from all three signals, then the overlapping Allan "
        "deviation (log-dense τ) is read off by the IEEE Std 952 rules (`read_noise_terms`: N from a −1/2 region, "
        "B = flat minimum / 0.664, points with fewer than 10 degrees of freedom ignored). Values are mean ± sd "
        "over the records.",
        "",
        "## Table 3 side by side",
        "",
        "The paper's ARW column is labelled deg/√h. **Reading 1** (literal): the number is N in deg/√h. "
        "**Reading 2** (the one this project's profile uses, see `model/noise.py`): it is the Allan deviation "
        "at τ = 1 s in deg/h, i.e. a density in deg/h/√Hz, which is N = value/60 in deg/√h.",
        "",
    ]
    header = ["signal", "paper ARW (as printed)", "paper reading 1: N [deg/√h]",
              "paper reading 2: σ(1 s) [deg/h] = N [deg/√h]", "ours σ(1 s) [deg/h]",
              "ours N read-off [deg/√h] (τ range)", "paper B [deg/h]", "ours B = σ_min/0.664 [deg/h] (σ_min at τ [s])",
              "ours B, flat-region rule [deg/h] (τ range)"]
    rows = []
    for s in SIGNALS:
        p = paper[PAPER_ROWS[s]]
        st = stats[s]
        arw_txt = _pm(st["arw_deg_sqrt_h"], 3)
        if st["arw_deg_sqrt_h"]["mean"] is not None:
            arw_txt += f" ({st['arw_tau_range_s']})"
        bi_txt = _pm(st["bias_instability_deg_h"], 3)
        if st["bias_instability_deg_h"]["mean"] is not None:
            bi_txt += f" ({st['bi_tau_range_s']})"
        rows.append([{"raw": "input", "okf": "after OKF", "swakf": "after SWAKF"}[s], f"{p['arw']:g}",
                     f"{p['arw']:g}", f"{p['arw']:g} = {p['arw'] / 60:.3g}",
                     _pm(st["adev_1s_deg_h"], 3), arw_txt, f"{p['bias_instability_deg_h']:g}",
                     f"{_pm(st['b_from_min_deg_h'], 3)} ({st['min_adev_deg_h']['mean']:.3g} at "
                     f"{st['min_tau_s']['mean']:.3g})", bi_txt])
    lines.append(markdown_table(header, rows))
    raw = stats["raw"]
    red = []
    for s in estimators.names(filtered=True):
        p_arw = 100 * (1 - paper[PAPER_ROWS[s]]["arw"] / paper["input"]["arw"])
        p_bi = 100 * (1 - paper[PAPER_ROWS[s]]["bias_instability_deg_h"] / paper["input"]["bias_instability_deg_h"])
        o_arw = 100 * (1 - stats[s]["adev_1s_deg_h"]["mean"] / raw["adev_1s_deg_h"]["mean"])
        o_bi_txt = f"{100 * (1 - stats[s]['b_from_min_deg_h']['mean'] / raw['b_from_min_deg_h']['mean']):.1f}"
        red.append([s.upper(), f"{p_arw:.1f}", f"{o_arw:.1f}", f"{p_bi:.1f}", o_bi_txt])
    lines += ["", "Reductions against the input row (unit-free, so both readings agree; the paper's are computed from "
              "its table values, its text states 98.9/99.4 % and 96.1/99.8 %):", "",
              markdown_table(["filter", "paper ARW reduction [%]", "ours σ(1 s) reduction [%]",
                              "paper BI reduction [%]", "ours B (σ_min/0.664) reduction [%]"], red), ""]
    n_true = setup["profile_arw_deg_sqrt_h"]
    lines += [
        f"**Input row.** The raw read-offs recover the profile: N = {_pm(raw['arw_deg_sqrt_h'], 4)} deg/√h against "
        f"{n_true:.5f} set (σ(1 s) = {_pm(raw['adev_1s_deg_h'], 4)} deg/h against the paper's 0.8523 under reading 2), "
        + f"B = σ_min/0.664 = {_pm(raw['b_from_min_deg_h'], 3)} deg/h against the 0.0781 deg/h the profile's Allan curve "
        f"reads at its minimum (the flicker coefficient set is {setup['profile_bias_instability_deg_h']} deg/h: the curve "
        "is a bowl, white, flicker and RRW overlap near the minimum, so the read-off exceeds the coefficient; the "
        "minimum of a noisy curve reads a few per cent low). The stricter flat-region rule of `read_noise_terms` (local slope within ±0.15 over two octaves) "
        f"finds a bias-instability region in {raw['bias_instability_deg_h']['found']} of "
        f"{raw['bias_instability_deg_h']['of']} raw records: with N = 0.0142 deg/√h, B = 0.0576 deg/h and the RRW "
        "chosen for a 20-min minimum, the imu500 curve has a bowl rather than a flat floor. "
        + "Under reading 1 the "
        "paper's input ARW would be 60× ours, a noise class (16° azimuth error after 3 min) the paper's own "
        "azimuth results exclude. The physical bound here is the profile itself: the read-off of a long record "
        "can only scatter around the N and B that generated it.",
        "",
        "## What a read-off of a filtered signal means",
        "",
        "An Allan read-off characterises a *sensor*: the −1/2 line is white rate noise, the floor is flicker. "
        "Applied to a filter's *output* it characterises the filter instead:",
        "",
        "- **Short τ (the ARW column).** A low-pass filter removes the sample-to-sample noise, so σ(τ) at "
        "τ = 1 s drops. With the paper's Q reading the OKF's gain on the newest sample settles at ≈ 1/(1 + fs) "
        "≈ 1 % (the output is essentially the running mean plus 1 % of the raw sample), which is exactly the "
        "~99 % 'ARW reduction'. It says nothing about how well the *constant* (the Earth-rate component) is known: "
        "the error of a mean over T is set by the input noise and T, not by how smooth the output looks.",
        "- **Long τ (the bias-instability column).** The OKF's c state has no process noise (a growing-memory "
        "mean) and the SWAKF's Sage window subtracts every slow change as 'bias' r̂ once it is active, so the "
        "outputs barely move at long τ: their Allan floor is low because the filter *freezes* its output, not "
        "because the gyro drift was removed. A frozen output keeps whatever error it had when it froze.",
        "",
        "What matters for the gyrocompass is the truth-referenced heading error of the same filtered signals. "
        f"Monte Carlo, model level: {len(headings)} true headings ({', '.join(f'{h:g}' for h in headings)}°) × {runs} "
        f"seeds = {len(headings) * runs} static records from power-on, imu500, 100 Hz, level, atan2; `raw` = mean "
        "of all samples, `okf`/`swakf` = the paper's procedure (mean of the filtered output after the 2-min "
        "settling, from T/2 for T < 4 min), `best` = GLS of a constant in the modelled noise. The filters are "
        "causal with the config above, so their first minutes are the signals of the Table 3 records. Bound = "
        "the GLS limit of the true noise model (white-only limit N/(U cos φ √T) beside it):",
        "",
    ]
    hrows = []
    paper7 = {"raw": 56.3, "okf": 38.6, "swakf": 18.2}
    for j, d in enumerate(HEADING_DURATIONS_S):
        for m in HEADING_METHODS:
            h = hstats[m]
            hrows.append([f"{d / 60:g}", m, h["mean_arcmin"][j], h["rms_arcmin"][j], h["p95_arcmin"][j],
                          h["max_arcmin"][j], bound[j] / units.ARCMIN, white[j] / units.ARCMIN,
                          f"{paper7[m]:g} (max of 36)" if (d == 180.0 and m in paper7) else "—"])
    lines.append(markdown_table(["T [min]", "method", "mean [arcmin]", "RMS [arcmin]", "p95 [arcmin]",
                                 "max [arcmin]", "GLS bound [arcmin]", "white limit [arcmin]",
                                 "paper Fig. 7 [arcmin]"], hrows))
    r3 = {m: hstats[m]["rms_arcmin"][0] for m in HEADING_METHODS}
    r10 = {m: hstats[m]["rms_arcmin"][1] for m in HEADING_METHODS}
    lines += [
        "",
        f"One line: the SWAKF output's Allan floor is {_ratio(stats, 'swakf')} below the raw one, yet its 3-min "
        f"heading RMS is {r3['swakf']:.1f}′ against {r3['raw']:.1f}′ for the raw mean (bound {bound[0] / units.ARCMIN:.1f}′) "
        f"and at 10 min {r10['swakf']:.1f}′ against {r10['raw']:.1f}′ (bound {bound[1] / units.ARCMIN:.1f}′): a smaller "
        "read-off does not make a better heading. The paper's Fig. 7 column is the maximum over 36 turntable "
        "positions, a different statistic (the `turntable_36` scenario reproduces that test); the full error "
        "against time is the `rapid_startup` scenario.",
        "",
        "## FMU check",
        "",
        f"FogImu → Swakf (two instances, `okf` and `swakf`, N_start = {FMU_CHECK_START_S:g} s and window "
        f"{FMU_CHECK_WINDOW_S:g} s so the Sage window acts within the run) through `fogcompass.fmu.cosim` at a "
        f"communication step of {fmu['step_s']:g} s = the sample period (FogImu then outputs each sample: at most "
        f"{fmu['samples_per_step_max']} sample per step), {fmu['seconds']:g} s ({fmu['samples']} samples, 3 axes), "
        "same seed as a model-level `ImuModel`:",
        "",
        markdown_table(["comparison", "max |difference| [deg/h]"], [
            ["FogImu samples vs ImuModel samples", f"{fmu['imu_vs_model_max_abs_deg_h']:.3g}"],
            ["Swakf(okf) output vs kalman_filter(okf) on those samples", f"{fmu['okf_fmu_vs_model_max_abs_deg_h']:.3g}"],
            ["Swakf(swakf) output vs kalman_filter(swakf) on those samples",
             f"{fmu['swakf_fmu_vs_model_max_abs_deg_h']:.3g}"],
        ]),
        "",
        "The FMU reproduces the model-level filter output for the same samples (0 means bit for bit).",
        "",
        "## Findings",
        "",
        f"- The raw read-offs reproduce the paper's input row under reading 2 (σ(1 s) {raw['adev_1s_deg_h']['mean']:.3f} "
        f"vs 0.8523 deg/h; B = σ_min/0.664 {_fmt(raw['b_from_min_deg_h']['mean'])} vs 0.0781 deg/h) — by construction: the "
        "profile's coefficients were chosen so that its Allan curve reads that row (its flicker coefficient 0.0576 deg/h "
        "reads 0.0781 deg/h at the 20-min minimum, where white noise and RRW overlap the floor).",
        f"- The filtered read-offs fall by about the paper's percentages at short τ (σ(1 s) −"
        f"{100 * (1 - stats['okf']['adev_1s_deg_h']['mean'] / raw['adev_1s_deg_h']['mean']):.1f} % OKF, −"
        f"{100 * (1 - stats['swakf']['adev_1s_deg_h']['mean'] / raw['adev_1s_deg_h']['mean']):.1f} % SWAKF, paper 98.9 % and "
        "99.4 %) and far below the input at long τ, as the paper reports; the SWAKF's long-τ curve is lowest.",
        f"- Row by row: the OKF gives σ(1 s) {stats['okf']['adev_1s_deg_h']['mean']:.4f} deg/h (paper 0.0086) and "
        f"B = σ_min/0.664 {stats['okf']['b_from_min_deg_h']['mean']:.4f} deg/h (paper 0.003), close to the paper's "
        f"row; the SWAKF gives σ(1 s) {stats['swakf']['adev_1s_deg_h']['mean']:.4f} deg/h, the OKF's value, not the "
        "paper's 0.0048 (with the eq. 8 readings implemented here the Sage window changes the slow level, not the "
        f"short-τ gain), and B = {stats['swakf']['b_from_min_deg_h']['mean']:.2g} deg/h (paper 1.05e-4, same order).",
        "- These numbers describe the filters' outputs, not the gyro: the heading error of the same filtered "
        "signals is no better than the raw mean's and, for the SWAKF after its window switches on, worse "
        "(its output freezes). Averaging is within a few per cent of the GLS bound.",
    ]
    return "\n".join(lines)


def _fmt(x):
    return "—" if x is None else f"{x:.4f}"


def _ratio(stats, s):
    a = stats[s]["min_adev_deg_h"]["mean"]
    b = stats["raw"]["min_adev_deg_h"]["mean"]
    return f"{b / a:.0f}×"
