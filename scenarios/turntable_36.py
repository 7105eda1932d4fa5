"""Turntable test of the paper's Fig. 7: 36 azimuth positions 10 deg apart, 3 minutes each.

The paper (section 3.3) levels a turntable at its test site (:mod:`fogcompass.model.site`), turns it through 36 positions
10 deg apart, computes the azimuth at each position from "a 3-minute data collection window
after powering on" with three methods (raw mean, OKF, SWAKF), and reports the maximum over the
positions of ``|(psi_k - psi_0) - k * 10 deg|``: 56.3 / 38.6 / 18.2 arcmin.

Readings measured here
----------------------
``independent``  (the main reading, the paper's wording) every position is a separate power-on:
                 an independent 180 s record of the ``imu500`` noise model from power-on.
``continuous``   the 36 positions are consecutive 180 s windows of ONE record: the sensor noise
                 (bias instability, rate random walk) continues across positions, the table turns
                 instantly between windows, and the gyrocompass and its filters restart at each
                 window.

Estimators (the gyrocompass of :mod:`fogcompass.model.gyrocompass`, 100 Hz): ``raw`` mean,
``best`` (GLS), ``okf``/``swakf`` filtered from power-on with the mean of the filtered signal
over T/2..T = 90..180 s (the gyrocompass' rule for T < 2 x 120 s settling), plus the variants
``okf_settled``/``swakf_settled``: mean of the filtered signal over 120..180 s (2-min settling +
1 min, the paper's Fig. 6 arithmetic "1 min + 2 min = 3 min").  Both heading formulas: ``atan2``
and the paper's eq. 9 (``acos``).  The statistics sweep over seeds runs at the model level
(``Context.map``); one seed's positions also run through the FMU chain and are compared with
the model level on the same noise.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fogcompass.model import estimators, site, units
from fogcompass.model.angles import wrap
from fogcompass.model.earth import ideal_imu
from fogcompass.model.sample_clock import samples_due, step_count
from fogcompass.scenarios import _plotting as P
from fogcompass.scenarios.runner import ScenarioResult

NAME = "turntable_36"
TITLE = "Turntable test (the paper's Fig. 7): 36 positions, 3 minutes each"
DESCRIPTION = (f"{site.NOISE_PROFILE} at {site.LATITUDE_DEG} deg N: max azimuth error over 36 positions 10 deg apart after 3 min, raw/okf/swakf/"
               "best, atan2 and eq. 9, distribution over seeds against the GLS bound, one seed through the FMU chain.")

WINDOW_S = 180.0
STEP_DEG = 10.0
POSITIONS = 36
METHODS = estimators.names()
#: plus the filter-then-average estimators averaged over the settled part only (120 s..T)
EXT_METHODS = METHODS + tuple(f"{m}_settled" for m in estimators.names(filtered=True))
FORMULAS = ("atan2", "acos")
READINGS = ("independent", "continuous")
FMU_QUICK_POSITIONS = (0, 12, 24)
BOUND_DRAWS = 4000
PAPER_KEYS = {"raw": "raw_average", "okf": "okf", "swakf": "swakf"}



def position_seed(base: int, seed_index: int, position: int) -> int:
    """FogImu/ImuModel seed (0 <= seed < 2**31) of one position's power-on."""
    return int(np.random.SeedSequence([int(base), 36, int(seed_index), int(position)]).generate_state(1)[0] >> 1)


def continuous_seed(base: int, seed_index: int) -> int:
    """Seed of the one long record of the ``continuous`` reading."""
    return int(np.random.SeedSequence([int(base), 37, int(seed_index)]).generate_state(1)[0] >> 1)


def _gyrocompass_config(method: str, formula: str):
    from fogcompass.model.gyrocompass import GyrocompassConfig
    from fogcompass.model.noise import get_profile

    return GyrocompassConfig(latitude=site.latitude(), method=method, formula=formula, settling_s=site.SETTLING_S,
                             swakf_window_s=site.SWAKF_WINDOW_S, noise=get_profile(site.NOISE_PROFILE).gyro[0],
                             on_motion="ignore")


# =============================================================================================
# model level: the estimators at 100 Hz, all positions at once
# =============================================================================================
def estimate_headings(gyro, accel, fs: float = site.SAMPLE_RATE_HZ) -> np.ndarray:
    """Headings [rad] of every estimator and formula for P static records of n samples.

    The estimators are those of :func:`fogcompass.model.gyrocompass.alignment_curve` at T = n/fs
    with the profile as noise prior (checked against it in the scenario), computed for all
    positions at once; plus the ``*_settled`` filter variants (mean over 120 s..T).

    Parameters
    ----------
    gyro, accel : (P, n, 3) [rad/s], [m/s^2]

    Returns
    -------
    (len(EXT_METHODS), len(FORMULAS), P)
    """
    from fogcompass.model.covariance import NoiseCovariance
    from fogcompass.model.gls import GlsEstimator
    from fogcompass.model.gyrocompass import heading_acos, heading_atan2, level
    from fogcompass.model.kalman import FilterConfig, kalman_filter
    from fogcompass.model.noise import get_profile

    g = get_profile(site.NOISE_PROFILE).gyro[0]
    n_pos, n, _ = gyro.shape
    z = gyro.transpose(1, 0, 2).reshape(n, n_pos * 3)  # channels: position-major, axis-minor
    rates = {"raw": z.mean(axis=0)}
    rates["best"] = GlsEstimator(NoiseCovariance.from_gyro_noise(g, fs), n).estimate(z).mean[-1]
    settle_n = int(round(site.SETTLING_S * fs))
    start = settle_n if n > 2 * settle_n else n // 2
    for m in estimators.names(filtered=True):
        cfg = FilterConfig.from_noise(g.arw_deg_sqrt_h * units.DEG_PER_SQRT_H, fs, g.ma1_theta, m,
                                      start_s=site.SETTLING_S, window_s=site.SWAKF_WINDOW_S)
        filt = kalman_filter(z, cfg).filtered
        rates[m] = filt[start:].mean(axis=0)
        rates[f"{m}_settled"] = filt[settle_n:].mean(axis=0)
    roll, pitch = level(accel.mean(axis=1))
    out = np.empty((len(EXT_METHODS), len(FORMULAS), n_pos))
    for m_i, m in enumerate(EXT_METHODS):
        r = rates[m].reshape(n_pos, 3)
        out[m_i, 0] = heading_atan2(r, roll, pitch)
        out[m_i, 1] = [heading_acos(r[k], float(roll[k]), float(pitch[k]), site.latitude()).heading for k in range(n_pos)]
    return out


def _records(reading: str, base: int, seed_index: int, positions):
    """(P, n, 3) gyro and accel of the positions' 180 s windows."""
    from fogcompass.model.noise import ImuModel, get_profile, simulate_static

    profile = get_profile(site.NOISE_PROFILE)
    n = int(round(WINDOW_S * site.SAMPLE_RATE_HZ))
    gyro = np.empty((len(positions), n, 3))
    accel = np.empty_like(gyro)
    model = None
    if reading == "continuous":
        model = ImuModel(profile, site.SAMPLE_RATE_HZ, continuous_seed(base, seed_index))
    for i, k in enumerate(positions):
        heading = math.radians(STEP_DEG * k)
        if model is None:
            rec = simulate_static(profile, WINDOW_S, site.SAMPLE_RATE_HZ, site.latitude(), heading,
                                  rng=position_seed(base, seed_index, k))
        else:
            truth = ideal_imu(site.latitude(), 0.0, 0.0, heading)
            rec = model.generate(np.tile(truth.gyro, (n, 1)), np.tile(truth.accel, (n, 1)))
        gyro[i], accel[i] = rec.gyro, rec.accel
    return gyro, accel


def _sweep_task(args):
    """One seed of one reading: headings (EXT_METHODS, FORMULAS, 36) [rad]."""
    base, seed_index, reading = args
    gyro, accel = _records(reading, base, seed_index, range(POSITIONS))
    return estimate_headings(gyro, accel)


def _check_task(args):
    """alignment_curve at T = 180 s for the given positions of sweep seed 0 (independent reading)."""
    from fogcompass.model.gyrocompass import alignment_curve

    base, positions = args
    gyro, accel = _records("independent", base, 0, positions)
    out = np.empty((len(METHODS), len(FORMULAS), len(positions)))
    for m_i, m in enumerate(METHODS):
        for f_i, f in enumerate(FORMULAS):
            for i in range(len(positions)):
                c = alignment_curve(gyro[i], accel[i], site.SAMPLE_RATE_HZ, _gyrocompass_config(m, f), [WINDOW_S])
                out[m_i, f_i, i] = c.heading[0]
    return out


def relative_errors(headings, positions=None) -> np.ndarray:
    """Error of the deviation from position 0 against k * 10 deg [rad], (..., P); position 0 itself is 0."""
    h = np.asarray(headings, dtype=float)
    k = np.arange(h.shape[-1]) if positions is None else np.asarray(positions)
    return wrap(wrap(h - h[..., :1]) - np.radians(STEP_DEG * k))


def absolute_errors(headings, positions=None) -> np.ndarray:
    """Heading minus the true heading k * 10 deg [rad], (..., P)."""
    h = np.asarray(headings, dtype=float)
    k = np.arange(h.shape[-1]) if positions is None else np.asarray(positions)
    return wrap(h - np.radians(STEP_DEG * k))


# =============================================================================================
# the bound: an estimator at the GLS variance, pushed through the heading formula
# =============================================================================================
def _bound(seq) -> dict:
    """Max-error distribution [arcmin] of a GLS-efficient estimator (independent power-ons)."""
    from fogcompass.model.covariance import NoiseCovariance
    from fogcompass.model.evaluation import heading_bound
    from fogcompass.model.gls import GlsEstimator
    from fogcompass.model.gyrocompass import heading_acos, heading_atan2, level
    from fogcompass.model.noise import get_profile

    profile = get_profile(site.NOISE_PROFILE)
    n = int(round(WINDOW_S * site.SAMPLE_RATE_HZ))
    gyro_var = np.array([GlsEstimator(NoiseCovariance.from_gyro_noise(g, site.SAMPLE_RATE_HZ), n).variance(n)
                         for g in profile.gyro])
    accel_var = np.array([(a.vrw_m_s_sqrt_h * units.M_S_PER_SQRT_H) ** 2 / WINDOW_S + a.bias_sigma_m_s2**2
                          for a in profile.accel])
    rng = np.random.default_rng(seq)
    psi = np.radians(STEP_DEG * np.arange(POSITIONS))
    truth = ideal_imu(site.latitude(), np.zeros(POSITIONS), np.zeros(POSITIONS), psi)
    gy = truth.gyro[None] + rng.standard_normal((BOUND_DRAWS, POSITIONS, 3)) * np.sqrt(gyro_var)
    ac = truth.accel[None] + rng.standard_normal((BOUND_DRAWS, POSITIONS, 3)) * np.sqrt(accel_var)
    roll, pitch = level(ac)
    heads = np.empty((len(FORMULAS), BOUND_DRAWS, POSITIONS))
    heads[0] = heading_atan2(gy, roll, pitch)
    for d in range(BOUND_DRAWS):
        for k in range(POSITIONS):
            heads[1, d, k] = heading_acos(gy[d, k], float(roll[d, k]), float(pitch[d, k]), site.latitude()).heading
    out = {"draws": BOUND_DRAWS, "gls_gyro_sigma_deg_h": np.sqrt(gyro_var) / units.DEG_PER_H}
    sig = {f: np.array([heading_bound(profile, site.latitude(), float(p), 0.0, 0.0, site.SAMPLE_RATE_HZ, [WINDOW_S], f)[0]
                        for p in psi])
           for f in FORMULAS}
    for f_i, f in enumerate(FORMULAS):
        mx = np.abs(relative_errors(heads[f_i])[:, 1:]).max(axis=1) / units.ARCMIN
        ab = absolute_errors(heads[f_i]) / units.ARCMIN
        out[f] = {"max_mean_arcmin": float(mx.mean()), "max_median_arcmin": float(np.median(mx)),
                  "max_p95_arcmin": float(np.percentile(mx, 95)), "max_draws_arcmin": mx,
                  "sigma_linear_arcmin": sig[f] / units.ARCMIN,
                  "rms_by_position_arcmin": np.sqrt(np.mean(ab**2, axis=0)),
                  "relative_sigma_linear_arcmin": np.sqrt(sig[f] ** 2 + sig[f][0] ** 2) / units.ARCMIN}
    return out


# =============================================================================================
# the FMU chain: one seed, each position a separate power-on; and its model-level replica
# =============================================================================================
def _fmu_spec(fmu_dir, seed: int, heading_deg: float):
    """Platform (static) -> FogImu -> one Gyrocompass per (method, formula), 180 s, 1 s step."""
    from fogcompass.fmu.cosim import chain_spec

    spec = chain_spec(fmu_dir, heading_deg=heading_deg, latitude_deg=site.LATITUDE_DEG, noise_profile=site.NOISE_PROFILE,
                      seed=seed, sample_rate_hz=site.SAMPLE_RATE_HZ, method="raw", formula="atan2", step=1.0, stop=WINDOW_S)
    base_params = [(v, val) for a, v, val in spec.parameters if a == "compass" and v not in ("method", "formula")]
    base_conns = [(sa, sv, dv) for sa, sv, da, dv in spec.connections if da == "compass"]
    path = spec.fmus.pop("compass")
    spec.parameters = [p for p in spec.parameters if p[0] != "compass"]
    spec.connections = [c for c in spec.connections if c[2] != "compass"]
    records = [("platform", "heading_deg")]
    for m in METHODS:
        for f in FORMULAS:
            alias = f"compass_{m}_{f}"
            spec.fmus[alias] = path
            spec.parameters += [(alias, v, val) for v, val in base_params] + [(alias, "method", m), (alias, "formula", f)]
            spec.connections += [(sa, sv, alias, dv) for sa, sv, dv in base_conns]
            records += [(alias, "heading_deg"), (alias, "heading_sigma_deg")]
    spec.records = records
    spec.validate()
    return spec


def _fmu_task(args):
    """One position through the FMU chain: headings and sigmas [deg] at 180 s, (METHODS, FORMULAS)."""
    from fogcompass.fmu.cosim import run_system

    fmu_dir, seed, heading_deg = args
    res = run_system(_fmu_spec(fmu_dir, seed, heading_deg))
    h = np.array([[res[f"compass_{m}_{f}.heading_deg"][-1] for f in FORMULAS] for m in METHODS])
    s = np.array([[res[f"compass_{m}_{f}.heading_sigma_deg"][-1] for f in FORMULAS] for m in METHODS])
    return h, s


def fogimu_step_means(seed: int, heading_deg: float, duration_s: float = WINDOW_S, step_s: float = 1.0):
    """What the FogImu FMU outputs for a static Platform: the per-step means, [deg/h] and [m/s^2], and counts.

    The same ImuModel, seed, block sizes (one block per step) and truth computation as
    :mod:`fogcompass.fmu.fog_imu_fmu` (the Platform's heading output, converted as the FMUs do).
    """
    from fogcompass.model.noise import ImuModel, get_profile
    from fogcompass.model.platform import PlatformConfig, PlatformMode, platform_motion

    model = ImuModel(get_profile(site.NOISE_PROFILE), site.SAMPLE_RATE_HZ, int(seed))
    pf = PlatformConfig(mode=PlatformMode.STATIC, heading=math.radians(heading_deg), pitch=0.0, roll=0.0)
    h_out = math.degrees(float(platform_motion(pf, np.array([0.0])).heading[0]))
    steps = step_count(duration_s, step_s)
    gyro = np.empty((steps, 3))
    accel = np.empty((steps, 3))
    counts = np.empty(steps, dtype=int)
    generated = 0
    for k in range(steps):
        total = samples_due((k + 1) * step_s, 0.0, site.SAMPLE_RATE_HZ)
        n = total - generated
        att = np.array([0.0, 0.0, h_out, 0.0, 0.0, 0.0])
        rad = np.radians(np.tile(att, (n, 1)))
        truth = ideal_imu(site.latitude(), rad[:, 0], rad[:, 1], rad[:, 2], rad[:, 3:6], 0.0)
        rec = model.generate(truth.gyro, truth.accel)
        generated = total
        g_sum = np.zeros(3)
        a_sum = np.zeros(3)
        for i in range(n):  # sequential sums, as the FogImu FMU
            g_sum += rec.gyro[i]
            a_sum += rec.accel[i]
        gyro[k] = g_sum / n / units.DEG_PER_H
        accel[k] = a_sum / n
        counts[k] = n
    return gyro, accel, counts


def _replica_task(args):
    """Model-level replica of one FMU position: GyrocompassStream on the 1 s means and counts, as the Gyrocompass FMU."""
    from fogcompass.model.alignment_stream import GyrocompassStream

    seed, heading_deg = args
    gyro, accel, counts = fogimu_step_means(seed, heading_deg)
    h = np.empty((len(METHODS), len(FORMULAS)))
    s = np.empty_like(h)
    for m_i, m in enumerate(METHODS):
        for f_i, f in enumerate(FORMULAS):
            stream = GyrocompassStream(_gyrocompass_config(m, f), site.SAMPLE_RATE_HZ)
            for k in range(gyro.shape[0]):
                stream.push_block(gyro[k] * units.DEG_PER_H, accel[k], int(counts[k]))
            res = stream.result()
            h[m_i, f_i], s[m_i, f_i] = math.degrees(res.heading), math.degrees(res.heading_sigma)
    return h, s


# =============================================================================================
# figures
# =============================================================================================
def _plot_fig7(err0, fmu_err, fmu_pos, paper, req_arcmin, path) -> Path:
    pos = STEP_DEG * np.arange(POSITIONS)
    fig, axes = P.new_figure(2, 1, figsize=(11, 10), sharex=True)
    for f_i, (ax, f) in enumerate(zip(axes, FORMULAS)):
        notes = []
        for m_i, m in enumerate(METHODS):
            c = P.method_color(m)
            e = err0[m_i, f_i] / units.ARCMIN
            ax.plot(pos, e, "-o", color=c, ms=3.5, lw=1.2, label=f"{m} (model level, 100 Hz)")
            fe = fmu_err[m_i, f_i] / units.ARCMIN
            ax.plot(STEP_DEG * np.asarray(fmu_pos), fe, "o", mfc="none", mec=c, ms=9, mew=1.4,
                    label=f"{m} (FMU chain, 1 s step means)")
            notes.append(f"{m} {np.abs(e[1:]).max():.1f}′ (FMU {np.abs(fe[1:]).max():.1f}′)")
        ax.axhspan(-req_arcmin, req_arcmin, color="k", alpha=0.07, label=f"manufacturer ±{req_arcmin:.2f}′")
        for m, key in PAPER_KEYS.items():
            v = paper[key]
            ax.plot([356, 356], [-v, v], "*", color=P.method_color(m), ms=12, mec="k", mew=0.6,
                    label=f"paper's max ±{v}′ ({m})")
        ax.axhline(0.0, color="k", lw=0.8)
        ax.grid(alpha=0.3)
        ax.set_ylabel("azimuth error [arcmin]")
        ax.set_title(("atan2 (levelled two-axis)" if f == "atan2" else "acos: the paper's eq. 9 (x gyro + pitch)")
                     + " — error = (ψ_k − ψ_0) − k·10°, one seed", fontsize=10)
        ax.text(0.01, 0.02, "max |error| over the positions: " + ", ".join(notes), transform=ax.transAxes,
                fontsize=7.5, va="bottom", bbox=dict(facecolor="white", alpha=0.85, edgecolor="0.7"))
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=7.5, bbox_to_anchor=(0.5, 0.0))
    axes[1].set_xlabel("turntable position [deg]")
    axes[1].set_xticks(np.arange(0, 361, 30))
    fig.suptitle(f"Fig. 7 procedure: {site.NOISE_PROFILE} at {site.LATITUDE_DEG}° N, 3 min after power-on at each position",
                 fontsize=11)
    fig.tight_layout(rect=(0, 0.09, 1, 1))
    return P.save(fig, path, tight=False)


def _plot_distribution(maxerr, bound, paper, req_arcmin, path) -> Path:
    fig, axes = P.new_figure(1, 2, figsize=(14, 6.2))
    labels = list(EXT_METHODS)
    for f_i, (ax, f) in enumerate(zip(axes, FORMULAS)):
        data, pos, colors = [], [], []
        for i, m in enumerate(labels):
            m_i = EXT_METHODS.index(m)
            for r_i, reading in enumerate(READINGS):
                data.append(maxerr[reading][m_i, f_i] / units.ARCMIN)
                pos.append(i * 3 + r_i)
                colors.append((P.method_color(m), r_i))
        data.append(bound[f]["max_draws_arcmin"])
        pos.append(len(labels) * 3)
        colors.append(("0.4", 0))
        bp = ax.boxplot(data, positions=pos, widths=0.8, whis=(5, 95), showfliers=False, patch_artist=True)
        for patch, (c, r_i) in zip(bp["boxes"], colors):
            patch.set_facecolor(c)
            patch.set_alpha(0.55 if r_i == 0 else 0.25)
            if r_i == 1:
                patch.set_hatch("//")
        for med in bp["medians"]:
            med.set_color("k")
        for i, m in enumerate(labels):
            if m in PAPER_KEYS:
                P.paper_points(ax, [i * 3 + 0.5], [paper[PAPER_KEYS[m]]], label="paper's max" if i == 0 else None)
        P.requirement_line(ax, req_arcmin, label=f"manufacturer {req_arcmin:.2f}′")
        ax.set_xticks([i * 3 + 0.5 for i in range(len(labels))] + [len(labels) * 3])
        ax.set_xticklabels(labels + ["GLS bound"], rotation=20, fontsize=8)
        ax.set_ylabel("max |azimuth error| over 36 positions [arcmin]")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both", axis="y")
        ax.set_title("atan2 (levelled two-axis)" if f == "atan2" else "acos: the paper's eq. 9", fontsize=10)
        from matplotlib.patches import Patch

        handles, _ = ax.get_legend_handles_labels()
        handles += [Patch(facecolor="0.6", alpha=0.55, label="independent power-ons"),
                    Patch(facecolor="0.6", alpha=0.25, hatch="//", label="one continuous run")]
        ax.legend(handles=handles, fontsize=8, loc="lower right")
    n_seeds = len(maxerr["independent"][0, 0])
    fig.suptitle(f"Max |azimuth error| over 36 positions after 3 min, {n_seeds} seeds per reading "
                 f"(box 25-75 %, whiskers 5-95 %); GLS bound = {BOUND_DRAWS} draws of a GLS-efficient estimator",
                 fontsize=10)
    return P.save(fig, path)


def _plot_rms_by_position(abserr, bound, path) -> Path:
    pos = STEP_DEG * np.arange(POSITIONS)
    fig, ax = P.new_figure(figsize=(10, 5.5))
    ls = {"atan2": "-", "acos": "--"}
    for f_i, f in enumerate(FORMULAS):
        for m in ("raw", "best"):
            m_i = EXT_METHODS.index(m)
            rms = np.sqrt(np.mean(abserr[m_i, f_i] ** 2, axis=0)) / units.ARCMIN
            ax.plot(pos, rms, ls[f], marker="o", ms=3, color=P.method_color(m), label=f"{m}, {f}: RMS over seeds")
        ax.plot(pos, bound[f]["rms_by_position_arcmin"], ls[f], color="k", lw=2, alpha=0.45,
                label=f"GLS-efficient estimator, {f}")
    ax.set_yscale("log")
    ax.set_xticks(np.arange(0, 361, 30))
    ax.set_xlabel("true heading [deg]")
    ax.set_ylabel("RMS |heading − truth| [arcmin]")
    ax.set_title("Truth-referenced RMS error by position, independent power-ons, 3 min: eq. 9 (acos) loses "
                 "accuracy near 0° and 180°", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8, ncol=2)
    return P.save(fig, path)


# =============================================================================================
# run
# =============================================================================================
def _rrw_heading_arcmin(t_s: float) -> float:
    """Heading-equivalent [arcmin] of the rate random walk's 1-sigma K*sqrt(t) of the profile."""
    from fogcompass.model.earth import EARTH_RATE
    from fogcompass.model.noise import get_profile

    k = get_profile(site.NOISE_PROFILE).gyro[0].rrw_deg_h_sqrt_h * units.DEG_PER_H_PER_SQRT_H
    return k * math.sqrt(t_s) / (EARTH_RATE * math.cos(site.latitude())) / units.ARCMIN


def _summary(x_arcmin) -> dict:
    x = np.asarray(x_arcmin, dtype=float)
    return {"mean_arcmin": float(x.mean()), "median_arcmin": float(np.median(x)),
            "p95_arcmin": float(np.percentile(x, 95)), "min_arcmin": float(x.min()), "max_arcmin": float(x.max())}


def run(ctx) -> ScenarioResult:
    out_dir = Path(ctx.out_dir)
    paper = ctx.paper["fig7_max_azimuth_error_arcmin_at_3_min"]
    req_arcmin = ctx.paper["manufacturer_reference"]["heading_accuracy_arcmin"]
    n_seeds = ctx.n_seeds(200, 6)
    base = int(ctx.task_seed(36).generate_state(1)[0])
    fmu_positions = tuple(FMU_QUICK_POSITIONS) if ctx.quick else tuple(range(POSITIONS))

    # --- statistics sweep (model level) ---------------------------------------------------
    tasks = [(base, s, r) for r in READINGS for s in range(n_seeds)]
    outs = ctx.map(_sweep_task, tasks, label="turntable seeds")
    heads = {r: np.stack(outs[i * n_seeds:(i + 1) * n_seeds], axis=-2) for i, r in enumerate(READINGS)}  # (M, F, S, 36)
    rel = {r: relative_errors(h) for r, h in heads.items()}
    absr = {r: absolute_errors(h) for r, h in heads.items()}
    maxerr = {r: np.abs(e[..., 1:]).max(axis=-1) for r, e in rel.items()}  # (M, F, S)
    bound = _bound(ctx.task_seed(36, 1))

    # --- consistency: the vectorised estimators equal alignment_curve ---------------------
    check_pos = list(FMU_QUICK_POSITIONS)
    check = ctx.map(_check_task, [(base, [k]) for k in check_pos], label="alignment_curve check")
    check = np.concatenate(check, axis=-1)  # (METHODS, F, len(check_pos))
    sweep_same = heads["independent"][:len(METHODS), :, 0, :][..., check_pos]
    check_diff_deg = float(np.degrees(np.abs(wrap(check - sweep_same))).max())

    # --- FMU chain, one seed ----------------------------------------------------------------
    fmu_dir = ctx.fmus()
    seeds = [position_seed(base, 0, k) for k in fmu_positions]
    fmu = ctx.map(_fmu_task, [(fmu_dir, s, STEP_DEG * k) for s, k in zip(seeds, fmu_positions)], label="FMU positions")
    rep = ctx.map(_replica_task, [(s, STEP_DEG * k) for s, k in zip(seeds, fmu_positions)], label="FMU replica")
    fmu_h = np.stack([h for h, _ in fmu], axis=-1)   # (METHODS, F, P) [deg]
    fmu_s = np.stack([s for _, s in fmu], axis=-1)
    rep_h = np.stack([h for h, _ in rep], axis=-1)
    rep_s = np.stack([s for _, s in rep], axis=-1)
    model_h = np.degrees(heads["independent"][:len(METHODS), :, 0, :][..., list(fmu_positions)])
    d_rep = np.abs(wrap(np.radians(fmu_h - rep_h))) / units.ARCMIN
    d_rep_sigma = np.abs(fmu_s - rep_s) * 60.0
    d_model = np.abs(wrap(np.radians(fmu_h - model_h))) / units.ARCMIN
    fmu_rel = relative_errors(np.radians(fmu_h), fmu_positions)
    fmu_max = np.abs(fmu_rel[..., 1:]).max(axis=-1) / units.ARCMIN

    # --- numbers -----------------------------------------------------------------------------
    stats = {}
    for r in READINGS:
        stats[r] = {}
        for f_i, f in enumerate(FORMULAS):
            stats[r][f] = {}
            for m_i, m in enumerate(EXT_METHODS):
                e = {"max_error": _summary(maxerr[r][m_i, f_i] / units.ARCMIN),
                     "abs_error_rms_arcmin": float(np.sqrt(np.mean(absr[r][m_i, f_i] ** 2)) / units.ARCMIN),
                     "abs_error_rms_excluding_0_180_arcmin": float(np.sqrt(np.mean(
                         np.delete(absr[r][m_i, f_i], [0, 18], axis=-1) ** 2)) / units.ARCMIN),
                     "share_of_seeds_below_manufacturer": float(np.mean(maxerr[r][m_i, f_i] / units.ARCMIN <= req_arcmin))}
                for mm, key in PAPER_KEYS.items():
                    if m == mm:
                        e["share_of_seeds_at_or_below_paper"] = float(np.mean(maxerr[r][m_i, f_i] / units.ARCMIN
                                                                            <= paper[key]))
                stats[r][f][m] = e
    gls_rms = {f: float(np.sqrt(np.mean(bound[f]["sigma_linear_arcmin"] ** 2))) for f in FORMULAS}
    results = {
        "setup": {"profile": site.NOISE_PROFILE, "latitude_deg": site.LATITUDE_DEG, "sample_rate_hz": site.SAMPLE_RATE_HZ,
                  "window_s": WINDOW_S, "positions": POSITIONS, "step_deg": STEP_DEG, "seeds": n_seeds,
                  "base_seed": base, "settling_s": site.SETTLING_S, "swakf_window_s": site.SWAKF_WINDOW_S,
                  "methods": list(EXT_METHODS), "formulas": list(FORMULAS), "readings": list(READINGS),
                  "okf_swakf_mean_window_s": [WINDOW_S / 2, WINDOW_S], "settled_mean_window_s": [site.SETTLING_S, WINDOW_S]},
        "max_error": stats,
        "bound": {f: {k: v for k, v in bound[f].items() if k != "max_draws_arcmin"} for f in FORMULAS}
        | {"draws": BOUND_DRAWS, "gls_gyro_sigma_deg_h": bound["gls_gyro_sigma_deg_h"],
           "gls_heading_sigma_rms_arcmin": gls_rms},
        "alignment_curve_check": {"positions": check_pos, "max_abs_difference_deg": check_diff_deg},
        "fmu": {"positions": list(fmu_positions), "fogimu_seeds": seeds,
                "heading_deg": {m: {f: fmu_h[m_i, f_i] for f_i, f in enumerate(FORMULAS)} for m_i, m in enumerate(METHODS)},
                "max_error_arcmin": {m: {f: fmu_max[m_i, f_i] for f_i, f in enumerate(FORMULAS)}
                                     for m_i, m in enumerate(METHODS)},
                "vs_replica_max_abs_heading_diff_arcmin": {m: float(d_rep[m_i].max()) for m_i, m in enumerate(METHODS)},
                "vs_replica_max_abs_sigma_diff_arcmin": {m: float(d_rep_sigma[m_i].max()) for m_i, m in enumerate(METHODS)},
                "vs_model_100hz_max_abs_heading_diff_arcmin": {m: {f: float(d_model[m_i, f_i].max())
                                                                   for f_i, f in enumerate(FORMULAS)}
                                                               for m_i, m in enumerate(METHODS)}},
        "paper": {"fig7_max_azimuth_error_arcmin_at_3_min": paper,
                  "manufacturer_reference": ctx.paper["manufacturer_reference"]},
    }

    # --- tables ------------------------------------------------------------------------------
    tables = {}
    col = {"seed_index": np.arange(n_seeds)}
    for r in READINGS:
        for f_i, f in enumerate(FORMULAS):
            for m_i, m in enumerate(EXT_METHODS):
                col[f"{r}_{f}_{m}_max_arcmin"] = maxerr[r][m_i, f_i] / units.ARCMIN
    tables["max_error_by_seed"] = col
    rows = list(EXT_METHODS) + ["gls_bound"]
    col = {"row_index": np.arange(len(rows))}
    for r in READINGS:
        for f in FORMULAS:
            for k in ("mean", "median", "p95"):
                col[f"{r}_{f}_max_{k}_arcmin"] = [stats[r][f][m]["max_error"][f"{k}_arcmin"] for m in EXT_METHODS] + \
                                                 [bound[f][f"max_{k}_arcmin"]]
    col["paper_max_arcmin"] = [paper.get(PAPER_KEYS.get(m, ""), math.nan) for m in EXT_METHODS] + [math.nan]
    col["manufacturer_arcmin"] = [req_arcmin] * len(rows)
    tables["max_error_summary"] = col
    results["max_error_summary_row_order"] = rows
    col = {"position_deg": STEP_DEG * np.arange(POSITIONS)}
    fmu_full = np.full((len(METHODS), len(FORMULAS), POSITIONS), np.nan)
    fmu_full[..., list(fmu_positions)] = fmu_rel
    for f_i, f in enumerate(FORMULAS):
        for m_i, m in enumerate(EXT_METHODS):
            col[f"model_{m}_{f}_error_arcmin"] = rel["independent"][m_i, f_i, 0] / units.ARCMIN
        for m_i, m in enumerate(METHODS):
            col[f"fmu_{m}_{f}_error_arcmin"] = fmu_full[m_i, f_i] / units.ARCMIN
    col["gls_sigma_atan2_arcmin"] = bound["atan2"]["sigma_linear_arcmin"]
    col["gls_sigma_acos_arcmin"] = bound["acos"]["sigma_linear_arcmin"]
    tables["fig7_one_seed"] = col
    col = {"position_deg": STEP_DEG * np.asarray(fmu_positions, dtype=float), "fogimu_seed": seeds}
    for m_i, m in enumerate(METHODS):
        for f_i, f in enumerate(FORMULAS):
            col[f"fmu_{m}_{f}_heading_deg"] = fmu_h[m_i, f_i]
            col[f"replica_{m}_{f}_diff_arcmin"] = wrap(np.radians(fmu_h[m_i, f_i] - rep_h[m_i, f_i])) / units.ARCMIN
            col[f"model100hz_{m}_{f}_diff_arcmin"] = wrap(np.radians(fmu_h[m_i, f_i] - model_h[m_i, f_i])) / units.ARCMIN
    tables["fmu_vs_model"] = col

    figures = [_plot_fig7(rel["independent"][:, :, 0, :], fmu_rel, fmu_positions, paper, req_arcmin,
                          out_dir / "fig7_error_vs_position.png"),
               _plot_distribution(maxerr, bound, paper, req_arcmin, out_dir / "max_error_distribution.png"),
               _plot_rms_by_position(absr["independent"], bound, out_dir / "rms_error_by_position.png")]
    report = _report(results, stats, bound, paper, req_arcmin, n_seeds, ctx.quick)
    return ScenarioResult(results, tables, figures, report)


# =============================================================================================
# report
# =============================================================================================
def _report(results, stats, bound, paper, req, n_seeds, quick) -> str:
    fm = results["fmu"]
    gls_rms = results["bound"]["gls_heading_sigma_rms_arcmin"]
    L = []
    L.append("## Setup and readings\n")
    L.append(
        f"- {POSITIONS} positions {STEP_DEG:g}° apart (true headings 0..350°), level, {site.NOISE_PROFILE} profile (the paper's "
        f"Table 3 input row; ARW 0.8523 read as deg/h/√Hz = 0.0142 deg/√h), {site.LATITUDE_DEG}° N, {site.SAMPLE_RATE_HZ:g} Hz, "
        f"a {WINDOW_S:g} s window from power-on at each position; {n_seeds} seeds (base seed "
        f"{results['setup']['base_seed']}). Error of position k = (ψ_k − ψ_0) − k·10°, the paper's definition; "
        f"the statistic is max_k |error_k| over the 35 positions k = 1..35.")
    L.append(
        "- **Reading used (main): `independent`** — \"a 3-minute data collection window after powering on\": every "
        "position is its own power-on with independent noise. **Alternative: `continuous`** — one 108-min record, "
        "consecutive 3-min windows at the 36 table positions, sensor noise (bias instability, RRW) continuing, the "
        "table turning instantly between windows, the gyrocompass and filters restarted at each window.")
    L.append(
        "- Estimators at 100 Hz: `raw` mean, `best` GLS, `okf`/`swakf` filtered from power-on (AR(5), `allan_1s` Q, "
        "N_start 120 s, 10-s Sage window) with the mean of the filtered signal over 90..180 s (the gyrocompass' rule "
        "for T < 2×120 s); `okf_settled`/`swakf_settled` = mean over 120..180 s (2-min settling + 1 min, the paper's "
        "Fig. 6 arithmetic). Formulas: `atan2` (levelled two-axis) and `acos` (the paper's eq. 9, branch from the y "
        f"gyro). The vectorised sweep estimators equal `alignment_curve` on the same records to "
        f"{results['alignment_curve_check']['max_abs_difference_deg']:.1e}° (checked at positions "
        f"{', '.join(str(k) for k in results['alignment_curve_check']['positions'])} of seed 0).")
    L.append(
        f"- Bound: an estimator with the GLS variance of a constant in the true noise model on each gyro axis "
        f"(σ = {', '.join(f'{v:.4f}' for v in bound['gls_gyro_sigma_deg_h'])} deg/h for 180 s) and the accelerometer "
        f"noise, Gaussian and independent per position, pushed through the same heading formula; its max over the 35 "
        f"relative errors (which share position 0's error, so the variance of error_k is σ_k² + σ_0²) is computed "
        f"from {BOUND_DRAWS} draws. For atan2 σ_k = {gls_rms['atan2']:.2f}′ "
        f"at every heading, so σ of error_k = {math.sqrt(2) * gls_rms['atan2']:.2f}′.")
    L.append(
        "- Unit reading of the paper's Fig. 7: azimuth error in arcminutes; its three numbers are the max over the "
        "36 positions of one test run each (one realisation), compared here with the distribution of that max over "
        "seeds.")
    L.append("")
    L.append("## Max azimuth error over the 36 positions [arcmin]\n")
    L.append(f"Distribution over {n_seeds} seeds: mean / median / p95. Paper: one run each. Manufacturer (SINS500K, "
             f"10-min alignment): {req}′.\n")
    for f in FORMULAS:
        rows = []
        for m in EXT_METHODS:
            cells = [f"`{m}`"]
            for r in READINGS:
                e = stats[r][f][m]["max_error"]
                cells.append(f"{e['mean_arcmin']:.1f} / {e['median_arcmin']:.1f} / {e['p95_arcmin']:.1f}")
            key = PAPER_KEYS.get(m)
            cells.append(f"{paper[key]}" if key else "—")
            share = stats["independent"][f][m].get("share_of_seeds_at_or_below_paper")
            cells.append("—" if share is None else f"{share * 100:.0f} %")
            cells.append(f"{stats['independent'][f][m]['share_of_seeds_below_manufacturer'] * 100:.0f} %")
            rows.append(cells)
        b = bound[f]
        rows.append(["GLS bound", f"{b['max_mean_arcmin']:.1f} / {b['max_median_arcmin']:.1f} / {b['max_p95_arcmin']:.1f}",
                     "(independent only)", "—", "—", "—"])
        L.append(f"**{f}**" + (" (the paper's eq. 9)" if f == "acos" else "") + ":\n")
        L.append(P.markdown_table(["method", "independent power-ons", "one continuous run", "paper",
                                   "seeds ≤ paper (indep.)", f"seeds ≤ {req}′ (indep.)"], rows))
        L.append("")
    L.append("Truth-referenced RMS of the per-position heading error (independent power-ons, all seeds × 36 "
             "positions) [arcmin], beside the bound (the GLS-efficient estimator's draws through the same formula; "
             "for atan2 it equals the linearised GLS σ, for acos the linearisation fails at 0° and 180°):\n")
    rows = []
    for m in EXT_METHODS:
        rows.append([f"`{m}`"] + [f"{stats['independent'][f][m]['abs_error_rms_arcmin']:.2f}" for f in FORMULAS]
                    + [f"{stats['independent'][f][m]['abs_error_rms_excluding_0_180_arcmin']:.2f}" for f in FORMULAS])
    rows.append(["GLS-efficient estimator"]
                + [f"{float(np.sqrt(np.mean(bound[f]['rms_by_position_arcmin'] ** 2))):.2f}" for f in FORMULAS]
                + [f"{float(np.sqrt(np.mean(np.delete(bound[f]['rms_by_position_arcmin'], [0, 18]) ** 2))):.2f}"
                   for f in FORMULAS])
    L.append(P.markdown_table(["method", "atan2", "acos", "atan2 without 0°/180°", "acos without 0°/180°"], rows))
    L.append("")
    # findings
    ind = stats["independent"]
    raw_a, sw_a, okf_a, best_a = (ind["atan2"][m]["max_error"] for m in ("raw", "swakf", "okf", "best"))
    raw_c, sw_c = (ind["acos"][m]["max_error"] for m in ("raw", "swakf"))
    sw_beats = sw_a["median_arcmin"] < raw_a["median_arcmin"]
    L.append("## Findings\n")
    L.append(
        f"- atan2, independent power-ons: the median max error is raw {raw_a['median_arcmin']:.1f}′, okf "
        f"{okf_a['median_arcmin']:.1f}′, swakf {sw_a['median_arcmin']:.1f}′, best {best_a['median_arcmin']:.1f}′ "
        f"against the bound's median {bound['atan2']['max_median_arcmin']:.1f}′ (mean "
        f"{bound['atan2']['max_mean_arcmin']:.1f}′). The paper's 56.3 / 38.6 / 18.2′ are single runs; "
        f"{ind['atan2']['raw'].get('share_of_seeds_at_or_below_paper', 0) * 100:.0f} % of our raw runs, "
        f"{ind['atan2']['okf'].get('share_of_seeds_at_or_below_paper', 0) * 100:.0f} % of the OKF runs and "
        f"{ind['atan2']['swakf'].get('share_of_seeds_at_or_below_paper', 0) * 100:.0f} % of the SWAKF runs are at or "
        f"below them. No estimator can reach 18.2′ reliably: even a GLS-efficient one has a median max error of "
        f"{bound['atan2']['max_median_arcmin']:.1f}′ and exceeds the manufacturer's {req}′ in "
        f"{float(np.mean(bound['atan2']['max_draws_arcmin'] > req)) * 100:.0f} % of the draws.")
    L.append(
        f"- SWAKF vs plain averaging (measured): the SWAKF's median max error is "
        f"{'lower' if sw_beats else 'not lower'} than raw ({sw_a['median_arcmin']:.1f}′ vs {raw_a['median_arcmin']:.1f}′, "
        f"atan2); its per-position RMS error is {ind['atan2']['swakf']['abs_error_rms_arcmin']:.1f}′ against raw "
        f"{ind['atan2']['raw']['abs_error_rms_arcmin']:.1f}′ and best {ind['atan2']['best']['abs_error_rms_arcmin']:.1f}′ "
        f"(GLS σ {results['bound']['gls_heading_sigma_rms_arcmin']['atan2']:.1f}′). The paper's ordering raw > OKF > "
        f"SWAKF is {'reproduced' if raw_a['median_arcmin'] > okf_a['median_arcmin'] > sw_a['median_arcmin'] else 'not reproduced'} "
        f"on this noise model.")
    L.append(
        f"- acos (eq. 9) loses accuracy near 0° and 180°: its error is the x-gyro error divided by |sin ψ|, and at 0° "
        f"(the reference position) it is of order √(2 δ/(U cos φ)) rad for an x-gyro error δ. Its median max error is "
        f"raw {raw_c['median_arcmin']:.0f}′, swakf {sw_c['median_arcmin']:.0f}′ (bound {bound['acos']['max_median_arcmin']:.0f}′), "
        f"against {raw_a['median_arcmin']:.0f}′ / {sw_a['median_arcmin']:.0f}′ with atan2; the per-position RMS at 0° "
        f"and 180° is {float(np.sqrt(np.mean(bound['acos']['rms_by_position_arcmin'][[0, 18]] ** 2))):.0f}′ even for a "
        f"GLS-efficient estimator (figure `rms_error_by_position.png`). Since the paper's reference position is 0°, "
        f"its 56.3 / 38.6 / 18.2′ cannot come from eq. 9 as written at this noise level; its raw 56.3′ is of the "
        f"magnitude of our two-axis (atan2) raw results.")
    cont = stats["continuous"]["atan2"]
    c_med, i_med = cont["raw"]["max_error"]["median_arcmin"], raw_a["median_arcmin"]
    rrw_arcmin = _rrw_heading_arcmin(POSITIONS * WINDOW_S)
    verdict = ("about the same as" if abs(c_med - i_med) < 0.1 * i_med else
               "larger than" if c_med > i_med else "smaller than")
    L.append(
        f"- One continuous run (noise continuing across positions): median max error raw {c_med:.1f}′, swakf "
        f"{cont['swakf']['max_error']['median_arcmin']:.1f}′, best {cont['best']['max_error']['median_arcmin']:.1f}′ "
        f"(atan2) — {verdict} with independent power-ons ({i_med:.1f}′ raw). Correlated noise does not cancel in "
        f"ψ_k − ψ_0 (a body-fixed slow bias maps to a heading-dependent error), and the rate random walk keeps "
        f"growing through the 108-min run instead of restarting at each power-on: K·√t after "
        f"{POSITIONS * WINDOW_S / 60:.0f} min is {rrw_arcmin:.1f}′ of heading-equivalent (K = the profile's RRW). "
        f"The GLS bound above is for independent power-ons only.")
    L.append(
        f"- The filter window matters little: okf/swakf over 120..180 s (`*_settled`) give median max "
        f"{ind['atan2']['okf_settled']['max_error']['median_arcmin']:.1f}′ / "
        f"{ind['atan2']['swakf_settled']['max_error']['median_arcmin']:.1f}′ against "
        f"{okf_a['median_arcmin']:.1f}′ / {sw_a['median_arcmin']:.1f}′ over 90..180 s.")
    if quick:
        L.append(f"- Quick run: {n_seeds} seeds only; the p95 columns are rough. Run without `--quick` for the stated "
                 f"numbers.")
    L.append("")
    L.append("## One seed through the FMU chain\n")
    L.append(
        f"Platform (static at the position's heading) → FogImu ({site.NOISE_PROFILE}, {site.SAMPLE_RATE_HZ:g} Hz, seed = that position's "
        f"seed of sweep seed 0) → one Gyrocompass FMU per method and formula, {WINDOW_S:g} s, 1 s communication step, "
        f"each position a separate power-on; positions {', '.join(f'{STEP_DEG * k:g}' for k in fm['positions'])}°. "
        f"Each 1 s step brings the Gyrocompass FMU FogImu's step MEAN of 100 samples and their count; it runs on the "
        f"sensor's 100 Hz sample clock, processing the step as 100 ticks holding the mean (FMI 2.0 carries one value "
        f"per step). Two model-level comparisons on the same noise:\n")
    rows = []
    for m in METHODS:
        rows.append([f"`{m}`", f"{fm['vs_replica_max_abs_heading_diff_arcmin'][m]:.1e}",
                     f"{fm['vs_replica_max_abs_sigma_diff_arcmin'][m]:.1e}",
                     " / ".join(f"{fm['vs_model_100hz_max_abs_heading_diff_arcmin'][m][f]:.3g}" for f in FORMULAS),
                     " / ".join(f"{fm['max_error_arcmin'][m][f]:.1f}" for f in FORMULAS)])
    L.append(P.markdown_table(["method", "replica on 1 s means: max |Δψ| [′]", "max |Δσ| [′]",
                               "model at 100 Hz: max |Δψ| atan2 / acos [′]", "FMU max error atan2 / acos [′]"], rows))
    L.append("")
    L.append(
        "- *Replica on 1 s means*: the FogImu step means and counts recomputed from the same `ImuModel`, seed and "
        "100-sample blocks, fed to `GyrocompassStream.push_block` with the FMU's configuration — the same code path, "
        "so the FMU numbers are reproduced (differences at the rounding level) for every method.")
    L.append(
        "- *Model at 100 Hz* (the statistics sweep): `raw` agrees to rounding (the mean of the held means is the mean "
        "of the samples); `best` differs slightly (its GLS weighs the held ticks, not the samples within a step); "
        "`okf`/`swakf` differ more: at the 100 Hz sample clock they filter the held step means, not the samples (the "
        "SWAKF's Sage window sees no scatter within a step). A 0.01 s step gives every estimator the samples "
        "(`rapid_startup`, `fogcompass demo`). With acos every difference is amplified by 1/|sin ψ| near 0° and 180°.")
    if len(fm["positions"]) < POSITIONS:
        L.append(f"- Quick run: {len(fm['positions'])} of the 36 positions through the FMU chain; the FMU max error "
                 f"is over those positions only.")
    return "\n".join(L)
