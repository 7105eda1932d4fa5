"""Beyond the paper: a constant gyro bias removed by indexing the IMU by 180 deg (two-position alignment).

A run-to-run gyro bias is unobservable in one position: its east component gives the heading
floor ``b / (U cos(lat))`` whatever the estimator.  Turning the IMU by 180 deg about the
vertical half-way (positions psi and psi + 180 deg, T/2 each) flips the horizontal Earth-rate
components in the body frame but not the bias, so :func:`fogcompass.model.indexing.two_position_heading`
solves for heading and bias together.

Two profiles with a run-to-run bias added (``profile.with_gyro(turn_on_bias_sigma_deg_h=...)``):
``imu500`` + 0.05 deg/h and ``kvh1750`` + 0.5 deg/h (1-sigma per power-on; both illustrative,
neither the paper nor the KVH datasheet gives a run-to-run figure), at the paper's test site
(:mod:`fogcompass.model.site`, 100 Hz).

(a) **Many-seed sweep (model level).**  Per run (true heading x seed): a static single-position
    record of T (methods raw, okf, swakf, best with the true noise prior, run-to-run bias
    included) and, per T, a two-position record -- the turntable motion of
    :func:`fogcompass.model.platform.platform_motion` (positions = 2, step 180 deg, dwell T/2,
    cosine slew with 10 deg/s peak, 28.3 s), one continuous noise realisation through the slew --
    reduced to the two dwell means (slew excluded).  Bound: the single-position GLS bound of the
    true model (with the bias floor) and, for the two-position estimate, its exact error sigma
    ``sqrt(w^T C w) / (U cos(lat))`` with its own weights (:func:`~fogcompass.model.indexing.two_position_sigma`; the bias
    cancels), beside the white limit ``N / (U cos(lat) sqrt(T))``.
(b) **FMU chain.**  Platform (turntable mode, positions = 2, step_deg = 180, dwell_s = T/2,
    slew 10 deg/s) -> FogImu (``turn_on_bias_sigma_deg_h`` override) at a 1 s step, recording
    the FogImu outputs; the two-position estimator on the recorded step means of the dwells
    (slew seconds excluded), for a few seeds, against a model-level twin with the same seed.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fogcompass.model import estimators, site, units
from fogcompass.model.angles import wrap
from fogcompass.model.covariance import NoiseCovariance, quadratic_form
from fogcompass.model.earth import EARTH_RATE, ideal_imu
from fogcompass.model.evaluation import heading_bound
from fogcompass.model.gyrocompass import GyrocompassConfig, alignment_curve
from fogcompass.model.indexing import index_weights, two_position_heading, two_position_sigma
from fogcompass.model.noise import ImuModel, get_profile
from fogcompass.model.platform import PlatformConfig, platform_motion
from fogcompass.scenarios.runner import ScenarioResult

NAME = "two_position"
TITLE = "Beyond the paper: two-position (180-deg indexed) gyrocompassing removes a constant gyro bias"
DESCRIPTION = ("imu500 + 0.05 deg/h and kvh1750 + 0.5 deg/h run-to-run gyro bias: single-position error (all methods) "
               "hits the bias floor, two positions (T/2 + T/2) remove it; model-level sweep and the turntable FMU chain.")

PROFILES = (("imu500", 0.05), ("kvh1750", 0.5))
METHODS = estimators.names()
T_FULL_S = (240.0, 360.0, 600.0, 1200.0)
T_QUICK_S = (360.0,)
HEADINGS_DEG = (0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0)
HEADINGS_QUICK_DEG = (0.0, 90.0, 180.0, 270.0)
SLEW_RATE_DEG_S = 10.0
FMU_T_S = 600.0
FMU_T_QUICK_S = 360.0
FMU_HEADING_DEG = 30.0



def bias_profile(name: str, turn_on_deg_h: float):
    """The named profile with a run-to-run gyro bias of ``turn_on_deg_h`` (1 sigma) on every axis."""
    return get_profile(name).with_gyro(turn_on_bias_sigma_deg_h=float(turn_on_deg_h))


def turntable(total_dwell_s: float, heading_deg: float) -> PlatformConfig:
    """Two positions, 180 deg apart, T/2 each (the Platform FMU's turntable mode)."""
    return PlatformConfig(mode="turntable", heading=math.radians(heading_deg), step=math.pi,
                          dwell_s=total_dwell_s / 2.0, slew_rate=math.radians(SLEW_RATE_DEG_S), positions=2)


def windows(total_dwell_s: float) -> tuple:
    """Whole seconds used: position A = [0, T/2), position B = [b0, b0 + T/2) with b0 = ceil(T/2 + slew).

    Returns (dwell_s, b_start_s, record_s).
    """
    dwell = total_dwell_s / 2.0
    if abs(dwell - round(dwell)) > 1e-9:
        raise ValueError(f"T/2 must be a whole number of seconds, got T = {total_dwell_s!r} s")
    slew = turntable(total_dwell_s, 0.0).slew_time_s
    b0 = math.ceil(dwell + slew)
    return float(round(dwell)), float(b0), float(b0 + round(dwell))


def bias_heading_error(bias, heading: float) -> float:
    """Heading error a body-fixed gyro bias gives in one position (level, atan2): ``-b_E / (U cos(lat))`` [rad].

    ``b_E = b_x sin(psi) + b_y cos(psi)`` is the bias's east component (body x points to psi).
    """
    b_east = bias[0] * math.sin(heading) + bias[1] * math.cos(heading)
    return float(-b_east / (EARTH_RATE * math.cos(site.latitude())))


def simulate_two_position(profile, total_dwell_s: float, heading_deg: float, rng):
    """Model-level two-position record; returns (dwell means A, B of gyro and accel, true turn-on bias)."""
    dwell, b0, rec_s = windows(total_dwell_s)
    fs = site.SAMPLE_RATE_HZ
    n = int(round(rec_s * fs))
    t_mid = (np.arange(n) + 0.5) / fs
    m = platform_motion(turntable(total_dwell_s, heading_deg), t_mid)
    truth = ideal_imu(site.latitude(), m.roll, m.pitch, m.heading, m.body_rate)
    model = ImuModel(profile, fs, rng)
    turn_on = model.get_state()["turn_on"]
    rec = model.generate(truth.gyro, truth.accel)
    na, nb0 = int(round(dwell * fs)), int(round(b0 * fs))
    a = slice(0, na)
    b = slice(nb0, nb0 + na)
    return (rec.gyro[a].mean(0), rec.gyro[b].mean(0), rec.accel[a].mean(0), rec.accel[b].mean(0), turn_on)


def _run_task(args):
    """One (profile, heading, seed): single-position methods at every T and the two-position estimate per T."""
    seed_seq, p_i, heading_deg, t_list = args
    name, turn_on = PROFILES[p_i]
    prof = bias_profile(name, turn_on)
    lat = site.latitude()
    psi = math.radians(heading_deg)
    children = seed_seq.spawn(1 + len(t_list))
    # single position: one static record of max(T)
    n = int(round(max(t_list) * site.SAMPLE_RATE_HZ))
    truth = ideal_imu(lat, 0.0, 0.0, psi)
    model = ImuModel(prof, site.SAMPLE_RATE_HZ, np.random.default_rng(children[0]))
    single_bias = model.get_state()["turn_on"]
    rec = model.generate(np.tile(truth.gyro, (n, 1)), np.tile(truth.accel, (n, 1)))
    accel_sigma = float(np.sqrt(np.mean([a.bias_sigma_m_s2**2 for a in prof.accel])))
    single = np.empty((len(METHODS), len(t_list)))
    for i, m in enumerate(METHODS):
        cfg = GyrocompassConfig(latitude=lat, method=m, noise=prof.gyro[0], accel_bias_sigma=accel_sigma,
                                on_motion="ignore")
        single[i] = wrap(alignment_curve(rec.gyro, rec.accel, site.SAMPLE_RATE_HZ, cfg, t_list).heading - psi)
    two = np.empty(len(t_list))
    bias_err = np.empty((len(t_list), 3))
    bias_true = np.empty((len(t_list), 3))
    for j, t in enumerate(t_list):
        ga, gb, fa, fb, b_true = simulate_two_position(prof, t, heading_deg, np.random.default_rng(children[1 + j]))
        res = two_position_heading(ga, gb, fa, fb, lat)
        two[j] = wrap(res.heading - psi)
        bias_err[j] = res.bias - b_true
        bias_true[j] = b_true
    return {"single": single, "two": two, "bias_err": bias_err, "bias_true": bias_true,
            "single_floor_pred": bias_heading_error(single_bias, psi)}


def _fmu_task(args):
    """Platform (turntable) -> FogImu at 1 s; two-position estimate from the recorded step means, and its model twin."""
    fmu_dir, p_i, seed, total_dwell_s, heading_deg = args
    from fogcompass.fmu.cosim import CHAIN_CONNECTIONS, SystemSpec, run_system

    name, turn_on = PROFILES[p_i]
    prof = bias_profile(name, turn_on)
    dwell, b0, rec_s = windows(total_dwell_s)
    d = Path(fmu_dir)
    spec = SystemSpec(fmus={"platform": d / "Platform.fmu", "imu": d / "FogImu.fmu"}, step=1.0, stop=rec_s)
    spec.parameters = [("platform", "mode", "turntable"), ("platform", "heading_deg", heading_deg),
                       ("platform", "positions", 2), ("platform", "step_deg", 180.0), ("platform", "dwell_s", dwell),
                       ("platform", "slew_rate_deg_s", SLEW_RATE_DEG_S),
                       ("imu", "noise_profile", name), ("imu", "seed", int(seed)), ("imu", "sample_rate_hz", site.SAMPLE_RATE_HZ),
                       ("imu", "latitude_deg", site.LATITUDE_DEG), ("imu", "turn_on_bias_sigma_deg_h", turn_on)]
    spec.connections = [c for c in CHAIN_CONNECTIONS if c[2] == "imu"]
    spec.records = ([("platform", "heading_deg")] + [("imu", f"gyro_{a}_deg_h") for a in "xyz"]
                    + [("imu", f"accel_{a}_m_s2") for a in "xyz"] + [("imu", "samples_in_step")])
    spec.validate()
    res = run_system(spec)
    gyro = np.stack([res[f"imu.gyro_{a}_deg_h"] for a in "xyz"], axis=1) * units.DEG_PER_H
    accel = np.stack([res[f"imu.accel_{a}_m_s2"] for a in "xyz"], axis=1)
    # recorded row k is the mean over the step (k-1, k]; A = steps ending 1..dwell, B = steps ending b0+1..b0+dwell
    ia = slice(1, int(dwell) + 1)
    ib = slice(int(b0) + 1, int(b0 + dwell) + 1)
    lat = site.latitude()
    fmu_res = two_position_heading(gyro[ia].mean(0), gyro[ib].mean(0), accel[ia].mean(0), accel[ib].mean(0), lat)
    ga, gb, fa, fb, b_true = simulate_two_position(prof, total_dwell_s, heading_deg, int(seed))
    model_res = two_position_heading(ga, gb, fa, fb, lat)
    heading_a = res["platform.heading_deg"][int(dwell)]
    heading_b = res["platform.heading_deg"][int(b0 + dwell)]
    psi = math.radians(heading_deg)
    return {"profile": name, "seed": int(seed), "T_s": total_dwell_s,
            "platform_heading_a_deg": float(heading_a), "platform_heading_b_deg": float(heading_b),
            "samples_in_step_min": int(np.min(res["imu.samples_in_step"][1:])),
            "fmu_error_arcmin": float(wrap(fmu_res.heading - psi) / units.ARCMIN),
            "model_error_arcmin": float(wrap(model_res.heading - psi) / units.ARCMIN),
            "fmu_minus_model_arcsec": float(wrap(fmu_res.heading - model_res.heading) / units.ARCSEC),
            "fmu_bias_deg_h": (fmu_res.bias / units.DEG_PER_H).tolist(),
            "true_bias_deg_h": (np.asarray(b_true) / units.DEG_PER_H).tolist(),
            "single_position_floor_arcmin": bias_heading_error(b_true, psi) / units.ARCMIN}


def _stats(err):
    e = np.asarray(err) / units.ARCMIN
    return {"mean_arcmin": float(np.mean(e)), "rms_arcmin": float(np.sqrt(np.mean(e**2))),
            "p95_arcmin": float(np.percentile(np.abs(e), 95)), "max_arcmin": float(np.max(np.abs(e)))}


def _bounds(prof, t_list, headings):
    """Single-position GLS bound (bias included, rms over headings), bias floor, two-position sigma, white limit."""
    lat = site.latitude()
    g = prof.gyro[0]
    horiz = EARTH_RATE * math.cos(lat)
    single = np.sqrt(np.mean([heading_bound(prof, lat, math.radians(h), 0.0, 0.0, site.SAMPLE_RATE_HZ, t_list) ** 2
                              for h in headings], axis=0))
    no_bias = prof.with_gyro(turn_on_bias_sigma_deg_h=0.0)
    single_nb = np.sqrt(np.mean([heading_bound(no_bias, lat, math.radians(h), 0.0, 0.0, site.SAMPLE_RATE_HZ, t_list) ** 2
                                 for h in headings], axis=0))
    cov = NoiseCovariance.from_gyro_noise(g, site.SAMPLE_RATE_HZ)
    two, bias_sd = [], []
    for t in t_list:
        dwell, b0, _ = windows(t)
        na, gap = int(round(dwell * site.SAMPLE_RATE_HZ)), int(round((b0 - dwell) * site.SAMPLE_RATE_HZ))
        two.append(two_position_sigma(cov, na, gap, na, lat))
        bias_sd.append(math.sqrt(quadratic_form(index_weights(na, gap, na, "sum"), cov.without_turn_on())))
    white = g.arw_deg_sqrt_h * units.DEG_PER_SQRT_H / (horiz * np.sqrt(np.asarray(t_list)))
    floor = g.turn_on_bias_sigma_deg_h * units.DEG_PER_H / horiz
    return {"single_gls": single, "single_gls_no_bias": single_nb, "two_sigma": np.array(two),
            "white": white, "floor": floor, "bias_error_sd": np.array(bias_sd)}


def _plot_rms(summary, t_list, path):
    from matplotlib.ticker import FuncFormatter

    from fogcompass.scenarios import _plotting as P

    fig, _ = P.new_figure(1, 1, figsize=(12.0, 6.8))
    fig.clf()
    gs = fig.add_gridspec(2, len(PROFILES), height_ratios=[4.0, 1.0])
    top = [fig.add_subplot(gs[0, i]) for i in range(len(PROFILES))]
    leg = fig.add_subplot(gs[1, :])
    leg.axis("off")
    t_min = np.asarray(t_list) / 60.0
    plain = FuncFormatter(lambda v, _: f"{v:g}")
    for ax, (name, turn_on) in zip(top, PROFILES):
        s = summary[name]
        b = s["bounds"]
        for m in METHODS:
            ax.plot(t_min, [s["single"][m][j]["rms_arcmin"] for j in range(len(t_list))], "o-",
                    color=P.method_color(m), lw=1.4, ms=5, label=f"one position, {m}")
        ax.plot(t_min, [s["two"][j]["rms_arcmin"] for j in range(len(t_list))], "s-", color="k", lw=2.0, ms=6,
                label="two positions (T/2 + T/2)")
        ax.plot(t_min, b["single_gls"] / units.ARCMIN, "x--", color="0.4", lw=1.2,
                label="one position: GLS bound (bias floor included)")
        ax.plot(t_min, b["single_gls_no_bias"] / units.ARCMIN, color="0.65", ls="--", lw=1.0,
                label="one position: GLS bound without the run-to-run bias")
        ax.axhline(b["floor"] / units.ARCMIN, color="0.4", ls=":", lw=1.4, label="bias floor b/(U cos φ)")
        ax.plot(t_min, b["two_sigma"] / units.ARCMIN, "+--", color="k", lw=1.0,
                label="two positions: exact σ of the estimator")
        ax.plot(t_min, b["white"] / units.ARCMIN, color="0.6", ls="-.", lw=1.0, label="white limit N/(U cos φ √T)")
        req = site.requirement(site.latitude()) / units.ARCMIN
        P.requirement_line(ax, req, f"{site.REQUIREMENT_AT_EQUATOR_DEG:g}° sec φ = {req:.2f}′ (SINS500K spec)",
                           color="r", lw=0.9)
        ax.set_yscale("log")
        values = [v for line in ax.get_lines() for v in np.atleast_1d(line.get_ydata()) if np.isfinite(v) and v > 0]
        ax.set_ylim(0.7 * min(values), 1.6 * max(values))
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_formatter(plain)
        ax.tick_params(axis="y", which="minor", labelsize=7)
        ax.set_xlabel("total dwell time T [min] (two positions: plus a 28.3-s slew)")
        ax.set_ylabel("RMS heading error [arcmin]")
        ax.set_title(f"{name} + run-to-run bias {turn_on:g} deg/h (1σ)")
        ax.grid(alpha=0.3, which="both")
        if len(t_list) == 1:
            ax.set_xlim(t_min[0] - 1.0, t_min[0] + 1.0)
    handles, labels = top[0].get_legend_handles_labels()
    leg.legend(handles, labels, loc="center", ncol=3, fontsize=8, frameon=False)
    return P.save(fig, path)


def _plot_bias(summary, path):
    from fogcompass.scenarios import _plotting as P

    fig, axes = P.new_figure(1, len(PROFILES), figsize=(11.0, 5.0))
    for ax, (name, turn_on) in zip(np.atleast_1d(axes), PROFILES):
        s = summary[name]
        true = s["bias_true_last"] / units.DEG_PER_H
        est = true + s["bias_err_last"] / units.DEG_PER_H
        for k, (axis, mk) in enumerate((("x", "o"), ("y", "^"))):
            ax.plot(true[:, k], est[:, k], mk, ms=4, alpha=0.6, label=f"{axis} gyro")
        lim = 1.1 * max(np.max(np.abs(true[:, :2])), np.max(np.abs(est[:, :2])))
        ax.plot([-lim, lim], [-lim, lim], color="k", lw=0.8, label="estimate = truth")
        ax.set_xlim(-lim, lim)
        ax.set_ylim(-lim, lim)
        ax.set_aspect("equal")
        ax.set_xlabel("true run-to-run bias [deg/h]")
        ax.set_ylabel("two-position estimate [deg/h]")
        rms = s["bias_rms_last"]
        ax.set_title(f"{name}, T = {s['T_last'] / 60:g} min: error RMS {rms:.3g} deg/h\n"
                     f"(predicted {s['bias_pred_last']:.3g} deg/h; bias 1σ {turn_on:g} deg/h)", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    return P.save(fig, path)


def run(ctx) -> ScenarioResult:
    t_list = T_QUICK_S if ctx.quick else T_FULL_S
    headings = HEADINGS_QUICK_DEG if ctx.quick else HEADINGS_DEG
    runs = ctx.n_seeds(15, 4)
    tasks = [(ctx.task_seed(p, h, r), p, headings[h], t_list)
             for p in range(len(PROFILES)) for h in range(len(headings)) for r in range(runs)]
    outs = ctx.map(_run_task, tasks, label="two_position runs")
    per = len(headings) * runs

    summary = {}
    for p, (name, turn_on) in enumerate(PROFILES):
        chunk = outs[p * per:(p + 1) * per]
        single = np.array([o["single"] for o in chunk])     # (runs, methods, T)
        two = np.array([o["two"] for o in chunk])           # (runs, T)
        bias_err = np.array([o["bias_err"] for o in chunk])  # (runs, T, 3)
        bias_true = np.array([o["bias_true"] for o in chunk])
        floor_pred = np.array([o["single_floor_pred"] for o in chunk])
        prof = bias_profile(name, turn_on)
        bounds = _bounds(prof, t_list, headings)
        j_last = len(t_list) - 1
        # how much of the single-position error the bias explains: corr with -b_E/(U cos lat)
        corr = float(np.corrcoef(single[:, 0, j_last], floor_pred)[0, 1])
        summary[name] = {
            "turn_on_bias_sigma_deg_h": turn_on,
            "single": {m: [_stats(single[:, i, j]) for j in range(len(t_list))] for i, m in enumerate(METHODS)},
            "two": [_stats(two[:, j]) for j in range(len(t_list))],
            "bounds": bounds,
            "bias_error_rms_deg_h": [float(np.sqrt(np.mean(bias_err[:, j, :2] ** 2)) / units.DEG_PER_H)
                                     for j in range(len(t_list))],
            "bias_error_rms_z_deg_h": [float(np.sqrt(np.mean(bias_err[:, j, 2] ** 2)) / units.DEG_PER_H)
                                       for j in range(len(t_list))],
            "bias_true_rms_deg_h": float(np.sqrt(np.mean(bias_true[:, :, :2] ** 2)) / units.DEG_PER_H),
            "corr_single_raw_vs_bias_floor": corr,
            "bias_true_last": bias_true[:, j_last, :], "bias_err_last": bias_err[:, j_last, :],
            "bias_rms_last": float(np.sqrt(np.mean(bias_err[:, j_last, :2] ** 2)) / units.DEG_PER_H),
            "bias_pred_last": float(bounds["bias_error_sd"][j_last] / units.DEG_PER_H), "T_last": t_list[j_last],
        }

    # FMU chain
    fmu_dir = ctx.fmus()
    fmu_seeds = ctx.n_seeds(4, 1) if ctx.seeds is None else min(ctx.seeds, 4)
    fmu_t = FMU_T_QUICK_S if ctx.quick else FMU_T_S
    ftasks = [(str(fmu_dir), p, 100 + s, fmu_t, FMU_HEADING_DEG) for p in range(len(PROFILES)) for s in range(fmu_seeds)]
    fmu = ctx.map(_fmu_task, ftasks, label="two_position FMU chain")

    figs = [_plot_rms(summary, t_list, ctx.out_dir / "two_position_rms.png"),
            _plot_bias(summary, ctx.out_dir / "two_position_bias.png")]

    results = {"setup": {"latitude_deg": site.LATITUDE_DEG, "sample_rate_hz": site.SAMPLE_RATE_HZ,
                         "profiles": [{"profile": n, "turn_on_bias_sigma_deg_h": b} for n, b in PROFILES],
                         "total_dwell_s": list(t_list), "headings_deg": list(headings), "seeds_per_heading": runs,
                         "runs_per_profile": per, "slew_rate_deg_s": SLEW_RATE_DEG_S,
                         "slew_s": turntable(600.0, 0.0).slew_time_s, "methods": list(METHODS)},
               "profiles": {n: {k: v for k, v in s.items() if k not in ("bias_true_last", "bias_err_last")}
                            for n, s in summary.items()},
               "fmu_chain": fmu}
    tables = {}
    for p, (name, _) in enumerate(PROFILES):
        s = summary[name]
        rows = {"total_dwell_s": [], "method_code": [], "mean_arcmin": [], "rms_arcmin": [], "p95_arcmin": [],
                "max_arcmin": [], "bound_arcmin": []}
        for j, t in enumerate(t_list):
            for i, m in enumerate(METHODS + ("two_position",)):
                st = s["two"][j] if m == "two_position" else s["single"][m][j]
                bound = s["bounds"]["two_sigma"][j] if m == "two_position" else s["bounds"]["single_gls"][j]
                rows["total_dwell_s"].append(t)
                rows["method_code"].append(i)
                for k in ("mean_arcmin", "rms_arcmin", "p95_arcmin", "max_arcmin"):
                    rows[k].append(st[k])
                rows["bound_arcmin"].append(bound / units.ARCMIN)
        tables[f"errors_{name}"] = rows
    tables["fmu_chain"] = {
        "profile_code": [p for p in range(len(PROFILES)) for _ in range(fmu_seeds)],
        "seed": [f["seed"] for f in fmu], "total_dwell_s": [f["T_s"] for f in fmu],
        "fmu_error_arcmin": [f["fmu_error_arcmin"] for f in fmu],
        "model_error_arcmin": [f["model_error_arcmin"] for f in fmu],
        "fmu_minus_model_arcsec": [f["fmu_minus_model_arcsec"] for f in fmu],
        "single_position_floor_arcmin": [f["single_position_floor_arcmin"] for f in fmu],
        "true_bias_x_deg_h": [f["true_bias_deg_h"][0] for f in fmu],
        "fmu_bias_x_deg_h": [f["fmu_bias_deg_h"][0] for f in fmu],
    }
    report = _report(summary, t_list, headings, runs, fmu, fmu_t)
    return ScenarioResult(results, tables, figs, report)


def _report(summary, t_list, headings, runs, fmu, fmu_t) -> str:
    from fogcompass.scenarios._plotting import markdown_table

    lat = site.latitude()
    req = site.requirement(lat) / units.ARCMIN
    lines = [
        "## What was done",
        "",
        "A constant (run-to-run) gyro bias b is unobservable in one position: its east component adds "
        "−b_E/(U cos φ) to the heading whatever the estimator (floor b/(U cos φ) for a 1σ bias b). Indexing the "
        "IMU by 180° about the vertical half-way flips the horizontal Earth-rate components in the body frame "
        "but not the bias: with positions ψ and ψ + 180°, T/2 each, the half-difference of the two dwell means "
        "is the horizontal Earth rate (→ heading) and the half-sum the bias "
        "(`fogcompass.model.indexing.two_position_heading`, general least-squares form for tilted units and any "
        "index angle).",
        "",
        "Profiles (bias values illustrative — neither the paper nor the KVH datasheet gives a run-to-run "
        "figure): " + "; ".join(f"`{n}` with `turn_on_bias_sigma_deg_h` = {b:g} deg/h (floor "
                                 f"{summary[n]['bounds']['floor'] / units.ARCMIN:.1f}′)" for n, b in PROFILES)
        + f". {site.SAMPLE_RATE_HZ:g} Hz, {site.LATITUDE_DEG}° N, level, atan2.",
        "",
        f"*Many-seed sweep, model level*: {len(headings)} true headings ({', '.join(f'{h:g}' for h in headings)}°) × "
        f"{runs} seeds = {len(headings) * runs} runs per profile. Single position: a static record of T, methods raw, "
        "okf, swakf and best with the true noise prior (bias included). Two positions: the Platform turntable "
        "motion (`platform_motion`, positions = 2, step 180°, dwell T/2, cosine slew with 10°/s peak = 28.3 s) "
        "with one continuous noise realisation, slew seconds excluded (B starts at the next whole second after "
        "the slew), so the two-position run takes T + 29 s in all. T = total dwell time.",
        "",
        "Bounds: single position — the GLS bound of the true noise model (white, MA(1), flicker, RRW and the "
        "bias; `evaluation.heading_bound`), which tends to the bias floor; two positions — the exact error σ "
        "of the half-difference estimator, √(wᵀCw)/(U cos φ) with its own sample weights and the true covariance "
        "(`indexing.two_position_sigma`; the bias cancels because the weights sum to zero). For white noise this "
        "equals N/(U cos φ √T), the single-position white limit; with adjacent windows it is σ_Allan(T/2)/√2, so "
        "bias instability enters only through the Allan deviation at T/2. It is the σ of this estimator, not a "
        "lower bound over all estimators.",
        "",
    ]
    for name, turn_on in PROFILES:
        s = summary[name]
        b = s["bounds"]
        rows = []
        for j, t in enumerate(t_list):
            for m in METHODS:
                st = s["single"][m][j]
                rows.append([f"{t / 60:g}", f"one position, {m}", st["mean_arcmin"], st["rms_arcmin"], st["p95_arcmin"],
                             st["max_arcmin"], f"{b['single_gls'][j] / units.ARCMIN:.2f} (GLS)"])
            st = s["two"][j]
            rows.append([f"{t / 60:g}", "**two positions**", st["mean_arcmin"], st["rms_arcmin"], st["p95_arcmin"],
                         st["max_arcmin"], f"{b['two_sigma'][j] / units.ARCMIN:.2f} (exact σ)"])
        lines += [f"### {name} + {turn_on:g} deg/h run-to-run bias", "",
                  f"Bias floor {b['floor'] / units.ARCMIN:.2f}′; single-position GLS bound without the bias "
                  + ", ".join(f"{v / units.ARCMIN:.2f}′" for v in b["single_gls_no_bias"])
                  + "; white limit " + ", ".join(f"{v / units.ARCMIN:.2f}′" for v in b["white"])
                  + f" (T = {', '.join(f'{t / 60:g}' for t in t_list)} min). Requirement {site.REQUIREMENT_AT_EQUATOR_DEG:g}° sec φ = {req:.2f}′.", "",
                  markdown_table(["T [min]", "estimate", "mean [arcmin]", "RMS [arcmin]", "p95 [arcmin]",
                                  "max [arcmin]", "bound [arcmin]"], rows), ""]
        j = len(t_list) - 1
        eff = (b["two_sigma"][j] / units.ARCMIN / s["two"][j]["rms_arcmin"]) ** 2
        lines += [
            "Estimated bias (x, y) against the true run-to-run bias: error RMS "
            + ", ".join(f"{v:.3g}" for v in s["bias_error_rms_deg_h"])
            + f" deg/h at T = {', '.join(f'{t / 60:g}' for t in t_list)} min, predicted "
            + ", ".join(f"{v / units.DEG_PER_H:.3g}" for v in b["bias_error_sd"])
            + f" deg/h (√(wᵀCw) of the half-sum weights, noise without the bias), against a true bias RMS of "
            f"{s['bias_true_rms_deg_h']:.3g} deg/h. z bias error RMS (from the known vertical Earth rate): "
            + ", ".join(f"{v:.3g}" for v in s["bias_error_rms_z_deg_h"]) + " deg/h. "
            f"The single-position raw error correlates with the bias-predicted −b_E/(U cos φ) at r = "
            f"{s['corr_single_raw_vs_bias_floor']:.2f} (T = {t_list[j] / 60:g} min); the two-position RMS at that T is "
            f"{s['two'][j]['rms_arcmin']:.2f}′ against its exact σ {b['two_sigma'][j] / units.ARCMIN:.2f}′ "
            f"(bound²/MSE = {eff:.2f}).",
            "",
        ]
    frows = [[f["profile"], str(f["seed"]), f"{f['T_s'] / 60:g}", f"{f['platform_heading_a_deg']:.2f} / {f['platform_heading_b_deg']:.2f}",
              f["fmu_error_arcmin"], f["model_error_arcmin"], f"{f['fmu_minus_model_arcsec']:.2g}",
              f["single_position_floor_arcmin"],
              f"{f['true_bias_deg_h'][0]:+.4f} / {f['fmu_bias_deg_h'][0]:+.4f}"] for f in fmu]
    lines += [
        "## FMU chain",
        "",
        f"Platform (mode turntable, positions = 2, step_deg = 180, dwell_s = T/2, slew_rate_deg_s = 10, heading "
        f"{FMU_HEADING_DEG:g}°) → FogImu (profile, seed, `turn_on_bias_sigma_deg_h` override, 100 Hz) through "
        f"`fogcompass.fmu.cosim` at a 1 s communication step for T = {fmu_t / 60:g} min + slew, recording the "
        "FogImu outputs (means of the 100 samples of each step); the two-position estimator on the step means of "
        "the two dwells (steps touching the slew excluded). Beside it a model-level twin: `ImuModel` with the same "
        "integer seed and the same platform motion, same sample windows. The single-position floor column is the "
        "heading error the true bias alone would give in one position.",
        "",
        markdown_table(["profile", "seed", "T [min]", "platform heading A / B [deg]", "FMU error [arcmin]",
                        "model twin error [arcmin]", "FMU − model [arcsec]", "one-position bias error [arcmin]",
                        "x bias true / FMU estimate [deg/h]"], frows),
        "",
        "The chain gives the model's estimate (the dwell samples are the same numbers; differences are rounding "
        "of the deg/h conversion), so the many-seed model-level sweep above is what the chain would give.",
        "",
        "## Findings",
        "",
    ]
    for name, turn_on in PROFILES:
        s = summary[name]
        j = len(t_list) - 1
        best_single = min(s["single"][m][j]["rms_arcmin"] for m in METHODS)
        lines.append(
            f"- `{name}` + {turn_on:g} deg/h: at T = {t_list[j] / 60:g} min every single-position method stays at or "
            f"above the bias floor (best RMS {best_single:.1f}′, floor {s['bounds']['floor'] / units.ARCMIN:.1f}′, GLS bound "
            f"{s['bounds']['single_gls'][j] / units.ARCMIN:.1f}′); two positions give {s['two'][j]['rms_arcmin']:.1f}′ RMS "
            f"(exact σ {s['bounds']['two_sigma'][j] / units.ARCMIN:.1f}′, white limit {s['bounds']['white'][j] / units.ARCMIN:.1f}′).")
    lines += [
        "- No filter (OKF, SWAKF) helps against a run-to-run bias in one position: it is a constant, which is "
        "what every one of them estimates. Indexing is a change of the *experiment*, not of the estimator.",
        "- Indexing also removes most of the bias-instability error: the half-difference of adjacent means sees "
        "flicker only through the Allan deviation at T/2, while one position's mean carries all of its low "
        "frequencies, so two positions beat the single-position bound even without a run-to-run bias "
        "(compare the 'GLS bound without the bias' line). The price is the slew (28 s here) and a turntable "
        "or indexing mechanism.",
        "- The paper's turntable test (Fig. 7) references every position to position 0; that cancels a constant "
        "heading offset but not a body-fixed gyro bias, whose heading error −b_E/(U cos φ) turns with the heading.",
    ]
    return "\n".join(lines)
