"""Rapid start-up: the paper's Fig. 6 procedure and the heading error against time after power-on.

Three parts, all on the ``imu500`` profile at the paper's test site (:mod:`fogcompass.model.site`, 100 Hz):

(a) **Fig. 6 procedure** (the paper's section 3.2).  Independent 20-minute static records
    (one per seed; each record's three gyro axes are three independent FOG signals), filtered
    from power-on with the OKF and the SWAKF (``FilterConfig.from_noise`` with the profile's
    ARW and theta, 2-min settling = the SWAKF's N_start, 10-s Sage window).  For every averaging
    duration 1..10 min, 500 datasets with seeded random start times: inside the whole record for
    the raw signal, inside 120..1200 s (after the settling) for the filtered signals.  Each
    dataset's mean is compared (i) with the record's own mean over the same span -- the paper's
    statistic -- and (ii) with the TRUE Earth-rate component on that axis.
(b) **Heading error against time** after power-on (1..10 min) by the truth-referenced Monte
    Carlo of :func:`fogcompass.model.evaluation.run_monte_carlo` (true headings x seeds), every
    method against the GLS bound; time for the RMS (and p95) error to reach 0.3 deg * sec(lat).
(c) **FMU chain** Platform -> FogImu -> Gyrocompass for 10 min per method, one sample per
    communication step (0.01 s: the paper's 100 Hz filters inside the chain): heading, error,
    reported sigma, time to 'aligned'.  :func:`run_fmu_chains` and
    :func:`plot_chain_errors` are also what ``fogcompass demo`` runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from fogcompass.model import estimators, site, units
from fogcompass.model.angles import wrap_deg
from fogcompass.model.earth import EARTH_RATE, ideal_imu
from fogcompass.scenarios import _plotting as P
from fogcompass.scenarios.runner import Progress, ScenarioResult

NAME = "rapid_startup"
TITLE = "Rapid start-up: the paper's Fig. 6 procedure and heading error against time after power-on"
DESCRIPTION = (f"{site.NOISE_PROFILE} at {site.LATITUDE_DEG} deg N, {site.SAMPLE_RATE_HZ:g} Hz: Fig. 6 bias-of-the-mean "
               "statistic (self- and truth-referenced), heading error vs time by Monte Carlo against the GLS bound, "
               "and the FMU chain per method.")

METHODS = estimators.names()
#: the paper's Fig. 6 signals: the raw one and the filter-then-average estimators
FIG6_METHODS = (estimators.Method.RAW.value, *estimators.names(filtered=True))
FIG6_RECORD_S = 1200.0
FIG6_DATASETS = 500
FIG6_DURATIONS_MIN = (1, 2, 3, 4, 5, 6, 7, 8, 9, 10)
MC_DURATIONS_S = tuple(60.0 * k for k in range(1, 11))
MC_HEADINGS_DEG = (0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0)
MC_HEADINGS_QUICK_DEG = (0.0, 90.0, 180.0, 270.0)
CHAIN_DURATION_S = 600.0
#: one IMU sample per communication step: the estimators see every sample
CHAIN_STEP_S = 1.0 / site.SAMPLE_RATE_HZ
DEMO_SEED = 2025
DEMO_HEADING_DEG = 30.0


# =============================================================================================
# (c) the FMU chain -- shared with ``fogcompass demo``
# =============================================================================================
@dataclass
class ChainRun:
    """One Platform -> FogImu -> Gyrocompass case, every method on the same FogImu seed.

    times_s : (n,) communication points [s]
    heading_deg, sigma_deg : method -> (n,) Gyrocompass heading and reported 1-sigma [deg]
    aligned_time_s : method -> time of the first 'aligned' [s] (NaN: not within the run)
    """

    seed: int
    true_heading_deg: float
    duration_s: float
    rate_hz: float
    profile: str
    methods: tuple
    times_s: np.ndarray
    heading_deg: dict = field(default_factory=dict)
    sigma_deg: dict = field(default_factory=dict)
    aligned_time_s: dict = field(default_factory=dict)

    def error_deg(self, method: str) -> np.ndarray:
        """Heading error against the platform's true heading, wrapped to +-180 deg."""
        return wrap_deg(self.heading_deg[method] - self.true_heading_deg)

    def at(self, method: str, t_s: float) -> tuple:
        """(heading, error, sigma) [deg] at the first communication point >= t_s."""
        k = min(int(np.searchsorted(self.times_s, t_s - 1e-9)), len(self.times_s) - 1)
        return float(self.heading_deg[method][k]), float(self.error_deg(method)[k]), float(self.sigma_deg[method][k])


def _chain_task(args):
    """One chain run (top-level, picklable): (fmu_dir, seed, heading, duration, rate, profile, method)."""
    from fogcompass.fmu.cosim import chain_spec, run_system

    fmu_dir, seed, heading_deg, duration_s, rate_hz, profile, method = args
    spec = chain_spec(fmu_dir, heading_deg=heading_deg, latitude_deg=site.LATITUDE_DEG, noise_profile=profile, seed=seed,
                      sample_rate_hz=rate_hz, method=method, step=1.0 / rate_hz, stop=duration_s)
    res = run_system(spec)
    t_al = float(res["compass.alignment_time_s"][-1])
    return (np.asarray(res.time), np.asarray(res["compass.heading_deg"]), np.asarray(res["compass.heading_sigma_deg"]),
            math.nan if t_al < 0 else t_al)


def run_fmu_chains(fmu_dir, cases, duration_s: float = CHAIN_DURATION_S, rate_hz: float = site.SAMPLE_RATE_HZ,
                   profile: str = site.NOISE_PROFILE, methods=METHODS, mapper=None) -> list:
    """Run the FMU chain for every ``(seed, true_heading_deg)`` case and every method.

    Each run is Platform (static at the heading) -> FogImu (``profile``, ``seed``, ``rate_hz``)
    -> Gyrocompass (``method``, atan2, noise prior = the profile) at the paper's latitude, one
    sample per communication step (``1 / rate_hz``), ``duration_s`` from power-on: the
    Gyrocompass's estimators -- the paper's OKF/SWAKF included -- run on every sensor sample.

    Parameters
    ----------
    fmu_dir : Path
        Folder holding Platform.fmu, FogImu.fmu and Gyrocompass.fmu.
    cases : sequence of (int, float)
        FogImu seed and true heading [deg].
    mapper : callable(func, tasks) -> iterable, optional
        ``map``-like runner (the scenario passes ``Context.map``); default the built-in ``map``.

    Returns
    -------
    list of ChainRun
    """
    cases = [(int(s), float(h)) for s, h in cases]
    tasks = [(Path(fmu_dir), s, h, float(duration_s), float(rate_hz), profile, m) for s, h in cases for m in methods]
    outs = list((mapper or map)(_chain_task, tasks))
    runs = []
    for c_i, (seed, heading) in enumerate(cases):
        run = ChainRun(seed, heading, float(duration_s), float(rate_hz), profile, tuple(methods), np.empty(0))
        for m_i, m in enumerate(methods):
            times, h, s, t_al = outs[c_i * len(methods) + m_i]
            run.times_s = times
            run.heading_deg[m], run.sigma_deg[m], run.aligned_time_s[m] = h, s, t_al
        runs.append(run)
    return runs


def plot_chain_errors(runs, path, latitude_deg: float = site.LATITUDE_DEG) -> Path:
    """Heading error traces of FMU-chain runs (band: +-1 reported sigma).

    One run: every method in one panel.  Several runs: one panel per method, one trace per run.
    """
    req = site.requirement_deg(latitude_deg) * 60.0
    methods = runs[0].methods
    single = len(runs) == 1
    if single:
        fig, ax = P.new_figure(figsize=(8.5, 5.5))
        panels = [(ax, methods)]
    else:
        fig, axes = P.new_figure(2, 2, figsize=(11, 7.5), sharex=True, sharey=True)
        panels = [(ax, (m,)) for ax, m in zip(axes.ravel(), methods)]
    run0_rate = runs[0].rate_hz
    for ax, ms in panels:
        for r_i, run in enumerate(runs):
            valid = run.times_s >= 5.0  # the first estimate needs 4 samples
            t = run.times_s[valid] / 60.0
            for m in ms:
                err = run.error_deg(m)[valid] * 60.0
                sig = run.sigma_deg[m][valid] * 60.0
                color = P.method_color(m) if single else f"C{r_i}"
                label = f"{m}: error" if single else f"seed {run.seed}, true {run.true_heading_deg:g}°"
                ax.plot(t, err, color=color, lw=1.3, label=label)
                ax.fill_between(t, err - sig, err + sig, color=color, alpha=0.10)
        ax.axhspan(-req, req, color="k", alpha=0.06, label=f"requirement ±{req:.2f}′ (0.3° sec φ)")
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_ylim(-120, 120)
        ax.grid(alpha=0.3)
        ax.set_ylabel("heading error [arcmin] (band: ±1σ reported)")
        ax.legend(fontsize=8, loc="upper right")
        if not single:
            ax.set_title(f"{ms[0]} (Gyrocompass on every {run0_rate:g} Hz sample)", fontsize=10)
    for ax, _ in panels[-2:] if not single else panels:
        ax.set_xlabel("time after power-on [min]")
    run0 = runs[0]
    title = (f"FMU chain, {run0.profile} at {latitude_deg}° N, true heading {run0.true_heading_deg:g}°" if single else
             f"FMU chain Platform → FogImu → Gyrocompass, {run0.profile} at {latitude_deg}° N, {len(runs)} seeds")
    fig.suptitle(title, fontsize=11)
    return P.save(fig, path)


# =============================================================================================
# (a) the Fig. 6 procedure
# =============================================================================================
def _fig6_task(args):
    """One 20-min record: deviations of the dataset means [deg/h], shape (methods, durations, datasets, axes)."""
    from fogcompass.model.kalman import FilterConfig, kalman_filter
    from fogcompass.model.noise import get_profile, simulate_static

    seq, durations_min, n_datasets = args
    profile = get_profile(site.NOISE_PROFILE)
    lat = site.latitude()
    fs = site.SAMPLE_RATE_HZ
    noise_ss, start_ss = seq.spawn(2)
    rec = simulate_static(profile, FIG6_RECORD_S, fs, lat, 0.0, rng=np.random.default_rng(noise_ss))
    truth = ideal_imu(lat, 0.0, 0.0, 0.0).gyro
    g = profile.gyro[0]
    signals = {"raw": rec.gyro}
    for m in estimators.names(filtered=True):
        cfg = FilterConfig.from_noise(g.arw_deg_sqrt_h * units.DEG_PER_SQRT_H, fs, g.ma1_theta, m,
                                      start_s=site.SETTLING_S, window_s=site.SWAKF_WINDOW_S)
        signals[m] = kalman_filter(rec.gyro, cfg).filtered
    rng = np.random.default_rng(start_ss)
    n = rec.gyro.shape[0]
    settle_n = int(round(site.SETTLING_S * fs))
    shape = (len(FIG6_METHODS), len(durations_min), n_datasets, 3)
    dev = np.empty(shape)
    tdev = np.empty(shape)
    for m_i, m in enumerate(FIG6_METHODS):
        sig = signals[m]
        lo = 0 if m == "raw" else settle_n
        ref = sig[lo:].mean(axis=0)
        c = np.concatenate([np.zeros((1, 3)), np.cumsum(sig, axis=0)])
        for d_i, t_min in enumerate(durations_min):
            n_t = int(round(t_min * 60.0 * fs))
            starts = rng.integers(lo, n - n_t + 1, size=n_datasets)
            means = (c[starts + n_t] - c[starts]) / n_t
            dev[m_i, d_i] = (means - ref) / units.DEG_PER_H
            tdev[m_i, d_i] = (means - truth) / units.DEG_PER_H
    return dev, tdev


def _fig6_expected(durations_min) -> dict:
    """Model predictions for the raw statistic and the bounds [deg/h] at each duration."""
    from fogcompass.model.covariance import NoiseCovariance, quadratic_form
    from fogcompass.model.gls import GlsEstimator
    from fogcompass.model.noise import get_profile

    g = get_profile(site.NOISE_PROFILE).gyro[0]
    fs = site.SAMPLE_RATE_HZ
    n = int(round(FIG6_RECORD_S * fs))
    cov = NoiseCovariance.from_gyro_noise(g, fs)
    gls = GlsEstimator(cov, n)
    expected, gls_sigma, gls_settled, white = [], [], [], []
    for t_min in durations_min:
        n_t = int(round(t_min * 60.0 * fs))
        var = []
        for start in np.linspace(0, n - n_t, 9).round().astype(int):
            w = np.full(n, -1.0 / n)
            w[start:start + n_t] += 1.0 / n_t
            var.append(quadratic_form(w, cov))
        expected.append(math.sqrt(float(np.mean(var))) / units.DEG_PER_H)
        gls_sigma.append(math.sqrt(gls.variance(n_t)) / units.DEG_PER_H)
        gls_settled.append(math.sqrt(gls.variance(n_t + int(round(site.SETTLING_S * fs)))) / units.DEG_PER_H)
        white.append(g.arw_deg_sqrt_h * units.DEG_PER_SQRT_H / math.sqrt(t_min * 60.0) / units.DEG_PER_H)
    return {"expected_raw_dev_rms_deg_h": expected, "gls_sigma_deg_h": gls_sigma,
            "gls_sigma_settling_plus_t_deg_h": gls_settled, "white_sigma_deg_h": white}


def _first_at_or_below(values, durations, threshold):
    hit = np.flatnonzero(np.asarray(values) <= threshold)
    return float(durations[hit[0]]) if hit.size else math.nan


def _run_fig6(ctx) -> dict:
    n_rec = ctx.n_seeds(50, 3)
    durations = list(FIG6_DURATIONS_MIN)
    tasks = [(ctx.task_seed(1, r), durations, FIG6_DATASETS) for r in range(n_rec)]
    outs = ctx.map(_fig6_task, tasks, label="fig6 records")
    dev = np.stack([o[0] for o in outs])    # (R, m, d, N, ax)
    tdev = np.stack([o[1] for o in outs])
    # (m, d, signals = R * ax, N)
    dev = dev.transpose(1, 2, 0, 4, 3).reshape(len(FIG6_METHODS), len(durations), n_rec * 3, FIG6_DATASETS)
    tdev = tdev.transpose(1, 2, 0, 4, 3).reshape(dev.shape)
    rms_per = np.sqrt(np.mean(dev**2, axis=-1))
    max_per = np.abs(dev).max(axis=-1)
    tmax_per = np.abs(tdev).max(axis=-1)
    out = {"records": n_rec, "signals": n_rec * 3, "datasets": FIG6_DATASETS, "durations_min": durations,
           "record_s": FIG6_RECORD_S, "methods": list(FIG6_METHODS)}
    for m_i, m in enumerate(FIG6_METHODS):
        out[m] = {
            "dev_rms_deg_h": rms_per[m_i].mean(axis=-1),
            "dev_rms_pooled_deg_h": np.sqrt(np.mean(dev[m_i] ** 2, axis=(-1, -2))),
            "dev_rms_p05_deg_h": np.percentile(rms_per[m_i], 5, axis=-1),
            "dev_rms_p95_deg_h": np.percentile(rms_per[m_i], 95, axis=-1),
            "dev_max_deg_h": max_per[m_i].mean(axis=-1),
            "dev_max_p05_deg_h": np.percentile(max_per[m_i], 5, axis=-1),
            "dev_max_p95_deg_h": np.percentile(max_per[m_i], 95, axis=-1),
            "truth_mean_deg_h": tdev[m_i].mean(axis=(-1, -2)),
            "truth_rms_deg_h": np.sqrt(np.mean(tdev[m_i] ** 2, axis=(-1, -2))),
            "truth_p95_deg_h": np.percentile(np.abs(tdev[m_i]).reshape(len(durations), -1), 95, axis=-1),
            "truth_max_deg_h": np.abs(tdev[m_i]).max(axis=(-1, -2)),
            "truth_max_per_record_deg_h": tmax_per[m_i].mean(axis=-1),
        }
    out.update(_fig6_expected(durations))
    paper = ctx.paper["fig6_bias_of_mean"]
    thr_paper = paper["raw_mean_over_10_min_deg_h"]
    d = np.asarray(durations, dtype=float)
    reach = {}
    for stat in ("dev_rms_deg_h", "dev_max_deg_h", "truth_rms_deg_h", "truth_max_per_record_deg_h"):
        own = float(out["raw"][stat][durations.index(10)])
        reach[stat] = {"raw_10min_value_deg_h": own,
                       "paper_threshold": {m: _first_at_or_below(out[m][stat], d, thr_paper) for m in FIG6_METHODS},
                       "own_raw_10min_threshold": {m: _first_at_or_below(out[m][stat], d, own) for m in FIG6_METHODS}}
    out["minutes_to_reach"] = reach
    return out


# =============================================================================================
# (b) heading error against time
# =============================================================================================
def _run_heading_mc(ctx):
    from fogcompass.model.evaluation import MonteCarloSpec, run_monte_carlo

    runs = ctx.n_seeds(100, 3)
    headings = MC_HEADINGS_QUICK_DEG if ctx.quick else MC_HEADINGS_DEG
    base = int(ctx.task_seed(2).generate_state(1)[0])
    spec = MonteCarloSpec(profile=site.NOISE_PROFILE, latitude=site.latitude(),
                          headings=tuple(math.radians(h) for h in headings),
                          runs=runs, durations_s=MC_DURATIONS_S, sample_rate_hz=site.SAMPLE_RATE_HZ, methods=METHODS,
                          formula="atan2", seed=base, settling_s=site.SETTLING_S)
    progress = Progress("heading Monte Carlo", len(headings) * runs)
    res = run_monte_carlo(spec, workers=ctx.workers, progress=lambda done, total: progress.update())
    d = np.asarray(MC_DURATIONS_S)
    out = {"headings_deg": list(headings), "runs_per_heading": runs, "runs": len(headings) * runs,
           "durations_s": list(MC_DURATIONS_S), "base_seed": base,
           "requirement_arcmin": res.requirement / units.ARCMIN,
           "bound_rms_arcmin": np.sqrt(np.mean(res.bound**2, axis=0)) / units.ARCMIN,
           "white_bound_arcmin": res.white_bound / units.ARCMIN,
           "bias_floor_arcmin": res.bias_floor / units.ARCMIN}
    out["time_bound_reaches_requirement_s"] = _first_at_or_below(out["bound_rms_arcmin"], d, out["requirement_arcmin"])
    for i, m in enumerate(METHODS):
        s = res.stats_for(m)
        a = np.abs(res.errors[:, :, i, :]).reshape(-1, len(d))
        entry = s.to_dict(units.ARCMIN)
        entry.pop("method")
        entry = {("mean_sigma_arcmin" if k == "mean_sigma" else f"{k}_arcmin" if k in ("mean", "rms", "p95", "max")
                  else k): v for k, v in entry.items()}
        entry["time_rms_to_requirement_s"] = entry.pop("time_to_requirement_s")
        entry["time_p95_to_requirement_s"] = _first_at_or_below(np.percentile(a, 95, axis=0), d, res.requirement)
        out[m] = entry
    return out, res


# =============================================================================================
# figures
# =============================================================================================
def _plot_fig6(f6, paper, path) -> Path:
    d = np.asarray(f6["durations_min"], dtype=float)
    fig, axes = P.new_figure(1, 2, figsize=(13, 7.2))
    ax = axes[0]
    for m in FIG6_METHODS:
        c = P.method_color(m)
        e = f6[m]
        ax.plot(d, e["dev_rms_deg_h"], "-o", color=c, ms=4, label=f"{m}: RMS of deviation")
        ax.fill_between(d, e["dev_rms_p05_deg_h"], e["dev_rms_p95_deg_h"], color=c, alpha=0.12)
        ax.plot(d, e["dev_max_deg_h"], "--s", color=c, ms=4, label=f"{m}: max |deviation| of 500")
    ax.plot(d, f6["expected_raw_dev_rms_deg_h"], ":", color="k", lw=1.3, label="raw RMS predicted by the noise model")
    pv = paper["raw_mean_over_10_min_deg_h"]
    reach = paper["minutes_of_data_to_reach_it"]
    P.paper_points(ax, [reach["raw"], reach["okf"], reach["swakf"]], [pv, pv, pv],
                   label=f"paper: {pv} °/h reached at raw 10, OKF 4, SWAKF 1 min")
    ax.set_yscale("log")
    ax.set_xlabel("averaging duration [min]")
    ax.set_ylabel("deviation of the dataset mean from the record mean [deg/h]")
    ax.set_title("Paper's statistic (self-referenced; band: 5-95 % over records)", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2)
    ax = axes[1]
    for m in FIG6_METHODS:
        c = P.method_color(m)
        e = f6[m]
        ax.plot(d, e["truth_rms_deg_h"], "-o", color=c, ms=4, label=f"{m}: RMS of (mean − truth)")
        ax.plot(d, e["truth_max_per_record_deg_h"], "--s", color=c, ms=4, label=f"{m}: max |mean − truth| of 500")
    ax.plot(d, f6["gls_sigma_deg_h"], ":", color="k", lw=1.5, label="GLS bound σ(T): T of data from power-on")
    ax.plot(d, f6["gls_sigma_settling_plus_t_deg_h"], "-.", color="k", lw=1.0,
            label="GLS σ(120 s + T): filtered datasets have seen ≥ this")
    P.paper_points(ax, [reach["raw"], reach["okf"], reach["swakf"]], [pv, pv, pv], label="paper's points (as left)")
    P.requirement_line(ax, EARTH_RATE * site.REQUIREMENT_AT_EQUATOR_DEG * units.DEG / units.DEG_PER_H,
                       label="U·0.3° = 0.0788 °/h (gives 0.3° sec φ heading error)", color="0.3")
    ax.set_yscale("log")
    ax.set_xlabel("averaging duration [min]")
    ax.set_ylabel("deviation of the dataset mean from the TRUE rate [deg/h]")
    ax.set_title("Truth-referenced counterpart (same datasets)", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=2)
    fig.suptitle(f"Fig. 6 procedure: {f6['records']} records × 3 axes of 20 min, {site.NOISE_PROFILE} at "
                 f"{site.LATITUDE_DEG}° N, {site.SAMPLE_RATE_HZ:g} Hz; {f6['datasets']} datasets per duration", fontsize=11)
    return P.save(fig, path)


def _plot_heading_rms(mc, path) -> Path:
    t = np.asarray(mc["durations_s"]) / 60.0
    fig, axes = P.new_figure(1, 2, figsize=(13, 5.4))
    ax = axes[0]
    for m in METHODS:
        ax.plot(t, mc[m]["rms_arcmin"], "-o", color=P.method_color(m), ms=4, label=f"{m}: RMS")
        ax.plot(t, mc[m]["p95_arcmin"], ":", color=P.method_color(m), lw=1.2, label=f"{m}: p95")
    ax.plot(t, mc["bound_rms_arcmin"], "k-", lw=2.2, alpha=0.5, label="GLS bound (true noise model)")
    ax.plot(t, mc["white_bound_arcmin"], "k:", lw=1.0, label="white-noise limit N/(U cos φ √T)")
    P.requirement_line(ax, mc["requirement_arcmin"], label=f"requirement 0.3° sec φ = {mc['requirement_arcmin']:.2f}′")
    P.paper_points(ax, [3.0], [mc["requirement_arcmin"]], label="paper: SWAKF meets it at 3 min")
    P.paper_points(ax, [10.0], [mc["requirement_arcmin"]], label="manufacturer: 10 min", marker="D", color="0.5", ms=8)
    ax.set_xlabel("alignment time after power-on [min]")
    ax.set_ylabel("heading error [arcmin]")
    ax.set_ylim(0, max(80.0, 1.05 * max(max(mc[m]["p95_arcmin"]) for m in METHODS)))
    ax.set_title(f"Truth-referenced Monte Carlo: {mc['runs']} runs ({len(mc['headings_deg'])} headings × "
                 f"{mc['runs_per_heading']} seeds), atan2", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, ncol=2, loc="upper right")
    ax = axes[1]
    for m in METHODS:
        ax.plot(t, mc[m]["efficiency"], "-o", color=P.method_color(m), ms=4, label=f"{m}: efficiency bound²/MSE")
        ax.plot(t, mc[m]["within_sigma"], "--", color=P.method_color(m), lw=1.0, label=f"{m}: coverage of ±σ")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.axhline(0.683, color="k", lw=0.8, ls=":", label="68.3 % (calibrated σ)")
    ax.set_ylim(0, min(3.0, max(1.4, 1.1 * max(max(mc[m]["efficiency"]) for m in METHODS))))
    ax.set_xlabel("alignment time after power-on [min]")
    ax.set_ylabel("efficiency / coverage")
    ax.set_title("Efficiency against the GLS bound and coverage of the reported σ", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, ncol=2, loc="lower left")
    return P.save(fig, path)


# =============================================================================================
# report
# =============================================================================================
def _minutes(x) -> str:
    return "not within 10 min" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x / 60.0:g} min"


def _report(f6, mc, chains, chain_info, paper, quick) -> str:
    pv = paper["fig6_bias_of_mean"]["raw_mean_over_10_min_deg_h"]
    req = mc["requirement_arcmin"]
    horiz = EARTH_RATE * math.cos(site.latitude()) / units.DEG_PER_H
    d = f6["durations_min"]
    lines = []
    lines.append("## Setup and readings\n")
    lines.append(
        f"- Profile `{site.NOISE_PROFILE}` (the paper's Table 3 input row; its ARW 0.8523 is read as the Allan "
        f"deviation at τ = 1 s in deg/h, i.e. 0.8523 deg/h/√Hz = 0.0142 deg/√h; the literal deg/√h reading would be 60× larger "
        f"and inconsistent with the paper's 20-min Allan minimum), latitude {site.LATITUDE_DEG}° N, "
        f"{site.SAMPLE_RATE_HZ:g} Hz, level, static. Earth rate U = 15.04107 deg/h (the paper rounds it to 15.0412); "
        f"horizontal component U cos φ = {horiz:.4f} deg/h.")
    lines.append(
        f"- Filters exactly as `fogcompass.model.kalman` implements eqs. 4-8: `FilterConfig.from_noise(ARW, 100 Hz, "
        f"theta=0.0576)` (AR(5) from theta, R from the ARW, Q = ARW²·1 s⁻¹ — the `allan_1s` reading), SWAKF "
        f"N_start = {site.SETTLING_S:g} s (the paper's 2-min settling), Sage window {site.SWAKF_WINDOW_S:g} s, posterior residuals.")
    lines.append(
        "- Fig. 6 unit reading: the paper's y axis and its 0.0795 figure are in deg/h (a rate). Its \"bias "
        "instability of the mean\" is not defined beyond \"comparing these means to a reference value\"; both "
        "candidate statistics are reported. The heading equivalent of a rate error δ on the north axis is "
        f"δ/(U cos φ): 0.0795 deg/h ↔ {0.0795 / horiz * 180 * 60 / math.pi / 1:.2f}′ of heading — the manufacturer's "
        "0.3°·sec φ corresponds to a rate error of U·0.3° = 0.0788 deg/h, which is evidently what the 0.0795 level stands for.")
    lines.append("")
    # ---------------------------------------------------------------- (a)
    lines.append("## (a) Fig. 6 procedure: deviation of dataset means\n")
    lines.append(
        f"How obtained: {f6['records']} independent 20-min records (seeds) × 3 gyro axes = {f6['signals']} FOG "
        f"signals, {f6['datasets']} datasets per duration with seeded uniform random start times. Raw: starts in "
        f"0..1200−T s, reference = the mean of the whole record. OKF/SWAKF: the whole record is filtered from "
        f"power-on; starts in 120..1200−T s (after the 2-min settling), reference = the mean of the filtered signal "
        f"over 120..1200 s. Per signal the RMS of the {f6['datasets']} deviations from the reference (the standard "
        f"deviation about the reference value) and their max |deviation| are computed, then averaged over the "
        f"signals (5-95 % spread over signals in `fig6_bias_of_mean.csv`). Truth-referenced counterpart: the same "
        f"dataset means minus the TRUE Earth-rate component on that axis, pooled over all datasets (RMS, p95, max) "
        f"and the per-signal max |mean − truth| averaged over signals.\n")
    rows = []
    for i, t in enumerate(d):
        row = [f"{t}"]
        for m in FIG6_METHODS:
            row += [f"{f6[m]['dev_rms_deg_h'][i]:.4f}", f"{f6[m]['dev_max_deg_h'][i]:.4f}"]
        row += [f"{f6['raw']['dev_rms_pooled_deg_h'][i]:.4f}", f"{f6['expected_raw_dev_rms_deg_h'][i]:.4f}"]
        row += [("**0.0795**" if t == 10 else "—")]
        rows.append(row)
    lines.append("Paper's (self-referenced) statistic [deg/h]:\n")
    lines.append(P.markdown_table(
        ["T [min]", "raw RMS dev", "raw max |dev|", "okf RMS dev", "okf max |dev|", "swakf RMS dev",
         "swakf max |dev|", "raw RMS pooled", "raw RMS predicted (noise model)", "paper"], rows))
    lines.append("")
    rows = []
    for i, t in enumerate(d):
        row = [f"{t}"]
        for m in FIG6_METHODS:
            row += [f"{f6[m]['truth_rms_deg_h'][i]:.4f}", f"{f6[m]['truth_p95_deg_h'][i]:.4f}",
                    f"{f6[m]['truth_max_per_record_deg_h'][i]:.4f}"]
        row += [f"{f6['gls_sigma_deg_h'][i]:.4f}", f"{f6['gls_sigma_settling_plus_t_deg_h'][i]:.4f}",
                f"{f6['white_sigma_deg_h'][i]:.4f}"]
        rows.append(row)
    lines.append("Truth-referenced counterpart [deg/h] (same datasets). Bounds: GLS σ(T) of a constant from T of "
                 "data from power-on in the true noise model (the bound of a raw T-minute mean; the white-noise part "
                 "N/√T beside it); a filtered dataset mean ending at t has used all data 0..t, t ≥ 120 s + T, so its "
                 "bound is σ(t) ≤ GLS σ(120 s + T):\n")
    lines.append(P.markdown_table(
        ["T [min]", "raw RMS", "raw p95", "raw max", "okf RMS", "okf p95", "okf max", "swakf RMS", "swakf p95",
         "swakf max", "GLS σ(T)", "GLS σ(120 s + T)", "white N/√T"], rows))
    lines.append("\n(RMS and p95 pooled over all datasets of all signals; \"max\" = the max |mean − truth| over the "
                 "500 datasets of one signal, averaged over the signals, like the self-referenced max above.)")
    lines.append("")
    reach = f6["minutes_to_reach"]
    lines.append("Averaging minutes needed to reach the level (first duration at or below it; paper: raw 10, OKF 4, "
                 "SWAKF 1 (+2 min settling = 3 min from power-on)):\n")
    rows = []
    names = {"dev_rms_deg_h": "RMS deviation (self-ref.)", "dev_max_deg_h": "max |deviation| (self-ref.)",
             "truth_rms_deg_h": "RMS vs truth", "truth_max_per_record_deg_h": "max |mean − truth|"}
    for stat, label in names.items():
        r = reach[stat]
        for thr_name, thr_label in (("paper_threshold", f"paper's {pv}"),
                                    ("own_raw_10min_threshold", f"own raw 10-min value {r['raw_10min_value_deg_h']:.4f}")):
            rows.append([label, thr_label] + [("> 10" if math.isnan(r[thr_name][m]) else f"{r[thr_name][m]:g}")
                                              for m in FIG6_METHODS])
    lines.append(P.markdown_table(["statistic", "level [deg/h]", "raw [min]", "okf [min]", "swakf [min]"], rows))
    lines.append("")
    raw10_rms = reach["dev_rms_deg_h"]["raw_10min_value_deg_h"]
    raw10_max = reach["dev_max_deg_h"]["raw_10min_value_deg_h"]
    closer = "max |deviation|" if abs(raw10_max - pv) < abs(raw10_rms - pv) else "RMS deviation"
    i10 = d.index(10)
    sw, ok, rw = f6["swakf"], f6["okf"], f6["raw"]
    lines.append("Findings (a):\n")
    lines.append(
        f"- Which statistic is the paper's: our raw 10-min values are RMS {raw10_rms:.4f} and max {raw10_max:.4f} "
        f"deg/h against the paper's {pv}; the **{closer}** is the closer reading and is the one compared with "
        f"0.0795 (the other is given beside it). Check of the simulation: the raw RMS deviation pooled over all "
        f"signals is {rw['dev_rms_pooled_deg_h'][i10]:.4f} deg/h at 10 min against "
        f"{f6['expected_raw_dev_rms_deg_h'][i10]:.4f} predicted from the noise model's covariance (w^T C w of "
        f"window-mean minus record-mean weights, averaged over start times).")
    lines.append(
        f"- With the paper's statistic the filters look far better than averaging, as in the paper: at 1 min the "
        f"SWAKF's RMS deviation is {sw['dev_rms_deg_h'][0]:.5f} and the OKF's {ok['dev_rms_deg_h'][0]:.5f} deg/h "
        f"against raw {rw['dev_rms_deg_h'][0]:.4f}.")
    lines.append(
        f"- This statistic measures how constant a signal is around its own record mean, not how close it is to the "
        f"truth. The SWAKF output freezes after N_start (its window bias r̂ absorbs every slow change) and the OKF "
        f"output is a growing-memory mean, so both are nearly constant after the settling and score well. Against "
        f"the TRUE rate the same datasets give RMS {sw['truth_rms_deg_h'][0]:.4f} (SWAKF) and "
        f"{ok['truth_rms_deg_h'][0]:.4f} (OKF) deg/h at 1 min, {sw['truth_rms_deg_h'][i10]:.4f} and "
        f"{ok['truth_rms_deg_h'][i10]:.4f} at 10 min, against raw {rw['truth_rms_deg_h'][0]:.4f} → "
        f"{rw['truth_rms_deg_h'][i10]:.4f}: the filtered level is set by the data before ~2 min (SWAKF) or the "
        f"whole record so far (OKF: a growing-memory mean, hence its good truth-referenced score — it has used "
        f"≥ 120 s + T of data, bound {f6['gls_sigma_settling_plus_t_deg_h'][0]:.4f} deg/h at T = 1 min). "
        f"The paper's \"SWAKF reaches 0.0795 deg/h after 1 min\" is a statement about constancy, not accuracy; "
        f"part (b) measures the accuracy of the heading it gives.")
    lines.append("")
    # ---------------------------------------------------------------- (b)
    lines.append("## (b) Heading error against time after power-on\n")
    lines.append(
        f"How obtained: `run_monte_carlo` (truth-referenced), {site.NOISE_PROFILE}, {site.LATITUDE_DEG}° N, "
        f"{site.SAMPLE_RATE_HZ:g} Hz, level, atan2 formula, true headings {', '.join(f'{h:g}' for h in mc['headings_deg'])}° × "
        f"{mc['runs_per_heading']} seeds = {mc['runs']} runs (base seed {mc['base_seed']}), alignment times 1..10 min "
        f"from power-on on the same record; okf/swakf: filter from power-on, mean of the filtered signal from 120 s "
        f"to T (from T/2 for T < 240 s); best: GLS of a constant in the modelled noise; σ: the gyrocompass' own "
        f"reported sigma. Bound: GLS limit of the true noise model (RMS over the headings). Efficiency = bound²/MSE "
        f"(95 % interval ±{1.96 * math.sqrt(2.0 / mc['runs']) * 100:.0f} % from {mc['runs']} runs); coverage = share "
        f"of runs with |error| ≤ reported σ (68.3 % if calibrated).\n")
    rows = []
    for i, t in enumerate(mc["durations_s"]):
        row = [f"{t / 60:g}", f"{mc['bound_rms_arcmin'][i]:.2f}", f"{mc['white_bound_arcmin'][i]:.2f}"]
        for m in METHODS:
            e = mc[m]
            row += [f"{e['mean_arcmin'][i]:+.1f} / {e['rms_arcmin'][i]:.2f} / {e['p95_arcmin'][i]:.1f} / "
                    f"{e['max_arcmin'][i]:.1f}"]
        rows.append(row)
    lines.append("Heading error [arcmin], each cell mean / RMS / p95 / max:\n")
    lines.append(P.markdown_table(["T [min]", "GLS bound", "white limit"] + list(METHODS), rows))
    lines.append("")
    rows = []
    for i, t in enumerate(mc["durations_s"]):
        row = [f"{t / 60:g}"]
        for m in METHODS:
            e = mc[m]
            row += [f"{e['efficiency'][i]:.2f} / {e['within_sigma'][i] * 100:.0f} % / {e['mean_sigma_arcmin'][i]:.1f}"]
        rows.append(row)
    lines.append("Efficiency / coverage of ±σ / mean reported σ [arcmin]:\n")
    lines.append(P.markdown_table(["T [min]"] + list(METHODS), rows))
    lines.append("")
    rows = [["RMS ≤ requirement"] + [_minutes(mc[m]["time_rms_to_requirement_s"]) for m in METHODS]
            + [_minutes(mc["time_bound_reaches_requirement_s"]), "SWAKF 3 min; manufacturer 10 min"],
            ["p95 ≤ requirement"] + [_minutes(mc[m]["time_p95_to_requirement_s"]) for m in METHODS] + ["—", "—"]]
    lines.append(f"Time for the heading error to reach 0.3°·sec φ = {req:.2f}′ (manufacturer's 19.29′):\n")
    lines.append(P.markdown_table(["criterion"] + list(METHODS) + ["GLS bound", "paper"], rows))
    lines.append("")
    i3 = mc["durations_s"].index(180.0)
    i10 = mc["durations_s"].index(600.0)
    sw_rms, raw_rms, best_rms = (np.asarray(mc[m]["rms_arcmin"]) for m in ("swakf", "raw", "best"))
    beats = [t / 60 for t, s, r in zip(mc["durations_s"], sw_rms, raw_rms) if s < r]
    lines.append("Findings (b):\n")
    lines.append(
        f"- At 3 min the RMS errors are raw {raw_rms[i3]:.1f}′, okf {mc['okf']['rms_arcmin'][i3]:.1f}′, swakf "
        f"{sw_rms[i3]:.1f}′, best {best_rms[i3]:.1f}′ against the bound {mc['bound_rms_arcmin'][i3]:.1f}′ and the "
        f"requirement {req:.2f}′: the paper's 3-minute start-up with the SWAKF is "
        f"{'not ' if sw_rms[i3] > req else ''}reproduced on this noise model"
        f"{' — no estimator can do it, the bound itself is above the requirement at 3 min' if mc['bound_rms_arcmin'][i3] > req else ''}.")
    lines.append(
        f"- SWAKF vs plain averaging (measured): the SWAKF's RMS error is lower than raw at "
        f"{'no alignment time' if not beats else ', '.join(f'{b:g}' for b in beats) + ' min'}; at 10 min it is "
        f"{sw_rms[i10]:.1f}′ against raw {raw_rms[i10]:.1f}′ (efficiency {mc['swakf']['efficiency'][i10]:.2f} vs "
        f"{mc['raw']['efficiency'][i10]:.2f}); its heading stops improving once r̂ is active. Efficiency of plain "
        f"averaging {min(mc['raw']['efficiency']):.2f}..{max(mc['raw']['efficiency']):.2f}, of best "
        f"{min(mc['best']['efficiency']):.2f}..{max(mc['best']['efficiency']):.2f}, of the OKF "
        f"{min(mc['okf']['efficiency']):.2f}..{max(mc['okf']['efficiency']):.2f} over 1..10 min "
        f"(95 % interval of each value ±{1.96 * math.sqrt(2.0 / mc['runs']) * 100:.0f} %)"
        f"{': averaging is close to the physical limit' if min(mc['raw']['efficiency']) > 0.85 else ''}.")
    t_raw = mc["raw"]["time_rms_to_requirement_s"]
    lines.append(
        f"- The RMS error of raw/best reaches the requirement after {_minutes(t_raw)} / "
        f"{_minutes(mc['best']['time_rms_to_requirement_s'])} (GLS bound: {_minutes(mc['time_bound_reaches_requirement_s'])})"
        f"{', consistent with the manufacturer' + chr(39) + 's 10 min' if not math.isnan(t_raw) and 420 <= t_raw <= 600 else ''}; "
        f"what keeps it from falling faster is the bias instability and rate random walk (a single position cannot "
        f"separate a slow bias from the Earth rate; no filter removes it).")
    if quick:
        lines.append(f"- Quick run: {mc['runs']} runs only — the RMS figures carry a ±{100 / math.sqrt(2 * mc['runs']):.0f} % "
                     f"(1σ) sampling uncertainty; run without `--quick` for the stated numbers.")
    lines.append("")
    # ---------------------------------------------------------------- (c)
    lines.append("## (c) FMU chain Platform → FogImu → Gyrocompass\n")
    lines.append(
        f"How obtained: `fogcompass.fmu.cosim.chain_spec` + `run_system` (fmpy), FMUs from `{chain_info['fmu_dir']}`, "
        f"{len(chains)} case(s) (FogImu seed, true heading), {site.NOISE_PROFILE}, {site.SAMPLE_RATE_HZ:g} Hz samples, "
        f"one sample per communication step ({1.0 / site.SAMPLE_RATE_HZ:g} s), {CHAIN_DURATION_S / 60:g} min from "
        f"power-on, one run per method on the same FogImu seed. The Gyrocompass runs on the sensor's sample clock, so every estimator -- the paper's "
        f"OKF and SWAKF included -- filters the 100 Hz samples, exactly as `fogcompass align` does on the same "
        f"samples. `fogcompass demo` runs the first case ({DEMO_SEED} + 1000·seed, {DEMO_HEADING_DEG:g}°) with the "
        f"same code.\n")
    rows = []
    for run in chains:
        for m in run.methods:
            _, e3, s3 = run.at(m, 180.0)
            _, e10, s10 = run.at(m, run.duration_s)
            t_al = run.aligned_time_s[m]
            rows.append([f"{run.seed}", f"{run.true_heading_deg:g}", m, f"{e3 * 60:+.1f} ± {s3 * 60:.1f}",
                         f"{e10 * 60:+.1f} ± {s10 * 60:.1f}", "not aligned" if math.isnan(t_al) else f"{t_al:g}"])
    lines.append("Error ± reported σ [arcmin] at 3 and 10 min, time to 'aligned' [s]:\n")
    lines.append(P.markdown_table(["FogImu seed", "true heading [deg]", "method", "3 min", "10 min",
                                   "aligned at [s]"], rows))
    lines.append("")
    lines.append(
        "One case is one noise realisation: these traces show the chain working and its outputs, not accuracy — "
        "the accuracy figures are the Monte Carlo of part (b). 'aligned' = reported σ ≤ 0.3°·sec φ, static, and for "
        "okf/swakf T ≥ 2 × 120 s; it relies on σ being calibrated (coverage in part (b)).")
    return "\n".join(lines)


# =============================================================================================
# run
# =============================================================================================
def chain_cases(ctx) -> list:
    """FMU-chain cases (FogImu seed, true heading) of the scenario; the first is the demo's."""
    n = 1 if ctx.quick else 3
    return [((DEMO_SEED + 1000 * int(ctx.seed) + i) % 2**31, (DEMO_HEADING_DEG + 100.0 * i) % 360.0) for i in range(n)]


def run(ctx) -> ScenarioResult:
    out_dir = Path(ctx.out_dir)
    paper = ctx.paper
    f6 = _run_fig6(ctx)
    mc, _ = _run_heading_mc(ctx)
    fmu_dir = ctx.fmus()
    chains = run_fmu_chains(fmu_dir, chain_cases(ctx), mapper=lambda f, t: ctx.map(f, t, label="FMU chain runs"))
    chain_info = {"fmu_dir": str(fmu_dir)}

    figures = [_plot_fig6(f6, paper["fig6_bias_of_mean"], out_dir / "fig6_bias_of_mean.png"),
               _plot_heading_rms(mc, out_dir / "heading_rms_vs_time.png"),
               plot_chain_errors(chains, out_dir / "fmu_chain_errors.png")]

    tables = {}
    col = {"duration_min": np.asarray(f6["durations_min"], dtype=float)}
    for m in FIG6_METHODS:
        for k in ("dev_rms_deg_h", "dev_rms_pooled_deg_h", "dev_rms_p05_deg_h", "dev_rms_p95_deg_h", "dev_max_deg_h", "dev_max_p05_deg_h",
                  "dev_max_p95_deg_h", "truth_mean_deg_h", "truth_rms_deg_h", "truth_p95_deg_h", "truth_max_deg_h",
                  "truth_max_per_record_deg_h"):
            col[f"{m}_{k}"] = f6[m][k]
    for k in ("expected_raw_dev_rms_deg_h", "gls_sigma_deg_h", "gls_sigma_settling_plus_t_deg_h", "white_sigma_deg_h"):
        col[k] = f6[k]
    col["paper_raw_10min_deg_h"] = np.where(np.asarray(f6["durations_min"]) == 10,
                                            paper["fig6_bias_of_mean"]["raw_mean_over_10_min_deg_h"], np.nan)
    tables["fig6_bias_of_mean"] = col
    col = {"time_s": np.asarray(mc["durations_s"]), "bound_rms_arcmin": mc["bound_rms_arcmin"],
           "white_bound_arcmin": mc["white_bound_arcmin"],
           "requirement_arcmin": np.full(len(mc["durations_s"]), mc["requirement_arcmin"])}
    for m in METHODS:
        for k in ("mean_arcmin", "rms_arcmin", "p95_arcmin", "max_arcmin", "mean_sigma_arcmin"):
            col[f"{m}_{k}"] = mc[m][k]
        col[f"{m}_efficiency"] = mc[m]["efficiency"]
        col[f"{m}_coverage"] = mc[m]["within_sigma"]
    tables["heading_vs_time"] = col
    col = {"time_s": chains[0].times_s}
    for c_i, run_ in enumerate(chains):
        for m in run_.methods:
            col[f"case{c_i}_{m}_error_arcmin"] = run_.error_deg(m) * 60.0
            col[f"case{c_i}_{m}_sigma_arcmin"] = run_.sigma_deg[m] * 60.0
    tables["fmu_chain_traces"] = col
    col = {"case": [], "fogimu_seed": [], "true_heading_deg": [], "method_index": [], "error_3min_arcmin": [],
           "sigma_3min_arcmin": [], "error_10min_arcmin": [], "sigma_10min_arcmin": [], "aligned_time_s": []}
    chain_results = []
    for c_i, run_ in enumerate(chains):
        per = {}
        for m_i, m in enumerate(run_.methods):
            h3, e3, s3 = run_.at(m, 180.0)
            h10, e10, s10 = run_.at(m, run_.duration_s)
            for k, v in (("case", c_i), ("fogimu_seed", run_.seed), ("true_heading_deg", run_.true_heading_deg),
                         ("method_index", m_i), ("error_3min_arcmin", e3 * 60), ("sigma_3min_arcmin", s3 * 60),
                         ("error_10min_arcmin", e10 * 60), ("sigma_10min_arcmin", s10 * 60),
                         ("aligned_time_s", run_.aligned_time_s[m])):
                col[k].append(v)
            per[m] = {"heading_10min_deg": h10, "error_3min_arcmin": e3 * 60, "sigma_3min_arcmin": s3 * 60,
                      "error_10min_arcmin": e10 * 60, "sigma_10min_arcmin": s10 * 60,
                      "aligned_time_s": run_.aligned_time_s[m]}
        chain_results.append({"fogimu_seed": run_.seed, "true_heading_deg": run_.true_heading_deg, "methods": per})
    tables["fmu_chain_summary"] = col

    results = {
        "setup": {"profile": site.NOISE_PROFILE, "latitude_deg": site.LATITUDE_DEG,
                  "sample_rate_hz": site.SAMPLE_RATE_HZ,
                  "settling_s": site.SETTLING_S, "swakf_window_s": site.SWAKF_WINDOW_S, "methods": list(METHODS),
                  "method_index_order": list(METHODS), "requirement_arcmin": site.requirement_deg() * 60.0},
        "fig6": f6,
        "heading_vs_time": mc,
        "fmu_chain": {"duration_s": CHAIN_DURATION_S, "step_s": CHAIN_STEP_S,
                      "note": "one sample per step: the Gyrocompass FMU's estimators run on every 100 Hz sample",
                      "cases": chain_results},
        "paper": {"fig6_bias_of_mean": paper["fig6_bias_of_mean"],
                  "manufacturer_reference": paper["manufacturer_reference"]},
    }
    report = _report(f6, mc, chains, chain_info, paper, ctx.quick)
    return ScenarioResult(results, tables, figures, report)
