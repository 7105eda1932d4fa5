"""Beyond the paper: rapid start-up by turning the IMU -- indexed and rotation-modulated gyrocompassing.

One position cannot tell a gyro bias (run-to-run, and the slow part of the bias instability) from the
Earth rate: the static single-position gyrocompass on imu500 needs ~9 min for 0.3 deg sec(lat), whatever
the filter.  Turning the IMU about its vertical axis on a table of known angle moves the Earth-rate signal
away from zero frequency, where the bias and the flicker live; the ``indexed`` method
(:mod:`fogcompass.model.rotation`, the recursive GLS of Earth rate, bias and table-rate coupling) then
estimates heading and bias together.

Per profile (imu500, imu500 + 0.05 deg/h run-to-run bias, kvh1750 + 0.5 deg/h; the sensors' scale
factor (100 ppm) and misalignment (z towards x/y 0.2 mrad, x-y 0.1 mrad) included, illustrative), at the
paper's site and 100 Hz, a level-ish vehicle (pitch 0.3 deg, roll -0.2 deg) at headings spread over
the circle:

(a) **Monte Carlo (model level).**  Each run draws one sensor-error record (noise, bias, ...) and applies it
    to every schedule's true motion (the errors are linear in the true rate for these profiles -- checked
    per run set against :class:`~fogcompass.model.noise.ImuModel` on the moving truth).  Schedules: static (method ``best``, the
    single-position reference, on a longer static record), two positions (0/180 deg) and four positions
    (0/90/180/270 deg) with dwells that fill a 2, 2.5, 3 and 5 minute budget (slews at 10 deg/s peak),
    continuous rotation at 3, 6 and 12 deg/s (method ``indexed``).  Heading RMS and p95 against time,
    the time to the requirement (RMS, and per run: from when on its error stays inside), the estimator's
    own sigma -- the GLS covariance of the modelled noise, the bound of the motion -- its efficiency
    (sigma^2 / MSE) and coverage, the white limit ``N / (U cos(lat) sqrt(T))``.
(b) **FMU chain.**  Platform (``table_mode``) -> FogImu -> Gyrocompass (``method = indexed``, connected
    ``table_angle_deg``) at a 1 s step, one run per schedule, against a model twin: the same samples (the
    FogImu's interpolation of the platform outputs, the same seed) through
    :class:`~fogcompass.model.rotation.IndexedGyrocompass` block by block.  The FogImu has no misalignment
    or scale-factor parameters, so the chain runs the plain profile with its run-to-run bias override.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from fogcompass.model import site, units
from fogcompass.model.angles import wrap, wrap_deg
from fogcompass.model.covariance import NoiseCovariance
from fogcompass.model.earth import EARTH_RATE, ideal_imu, ideal_imu_sequential
from fogcompass.model.evaluation import heading_bound
from fogcompass.model.gls import GlsEstimator
from fogcompass.model.gyrocompass import GyrocompassConfig, heading_atan2, level
from fogcompass.model.noise import ImuModel, get_profile
from fogcompass.model.platform import PlatformConfig, platform_motion
from fogcompass.model.rotation import (IndexedGyrocompass, TableFilter, derotate, indexed_alignment, table_design,
                                        vertical_rate)
from fogcompass.model.table import TableSchedule
from fogcompass.scenarios.runner import ScenarioResult

NAME = "rotation_startup"
TITLE = "Beyond the paper: rapid start-up by turning the IMU (indexed and rotation-modulated gyrocompassing)"
DESCRIPTION = ("Static vs 2-position, 4-position and continuous rotation on imu500 (+0.05 deg/h run-to-run bias) "
               "and kvh1750: heading RMS vs time, time to 0.3 deg sec(lat), the GLS bound, efficiency and sigma "
               "coverage over many runs; the FMU chain with a rotating table equal to the model.")

#: (profile, run-to-run gyro bias 1-sigma [deg/h]); the goal is stated for the second
PROFILES = (("imu500", 0.0), ("imu500", 0.05), ("kvh1750", 0.5))
PROFILES_QUICK = (("imu500", 0.05),)
GOAL_PROFILE = ("imu500", 0.05)
GOAL_TIME_S = 150.0
#: sensor scale factor [ppm] and misalignment [mrad] added to every profile (illustrative)
SCALE_FACTOR_PPM = 100.0
MISALIGNMENT_Z_MRAD = 0.2
MISALIGNMENT_XY_MRAD = 0.1
PITCH_DEG, ROLL_DEG = 0.3, -0.2
SLEW_RATE_DEG_S = 10.0
CONTINUOUS_RATES_DEG_S = (3.0, 6.0, 12.0)
BUDGETS_S = (120.0, 150.0, 180.0, 300.0)
BUDGETS_QUICK_S = (150.0,)
SNAPSHOT_STEP_S = 2.0
STATIC_STEP_S = 10.0
STATIC_T_S = 1500.0
STATIC_T_QUICK_S = 300.0
BATCH = 100
FMU_STEP_S = 1.0
#: length of the FMU-chain runs [s] (compared with the model twin at GOAL_TIME_S)
FMU_STOP_S = 300.0
FMU_HEADING_DEG = 30.0
#: the schedule and seed of the demo's rotating start-up (the first FMU-chain case of the scenario)
DEMO_SCHEDULE = "cont_6"
DEMO_SEED = 2025


def scenario_profile(name: str, turn_on_deg_h: float):
    """The named profile with the run-to-run bias, scale factor and misalignment of this scenario."""
    z, xy = MISALIGNMENT_Z_MRAD, MISALIGNMENT_XY_MRAD
    mis = ((0.0, xy, z), (-xy, 0.0, z), (0.0, 0.0, 0.0))
    prof = get_profile(name).with_gyro(turn_on_bias_sigma_deg_h=float(turn_on_deg_h), scale_factor_ppm=SCALE_FACTOR_PPM)
    return dataclasses.replace(prof, gyro_misalignment_mrad=mis)


def label(name: str, turn_on: float) -> str:
    return name if turn_on == 0 else f"{name} + {turn_on:g} deg/h"


def schedules(budgets) -> list:
    """(key, title, TableSchedule or None for the static reference, budget or None) of the run."""
    slew2 = math.pi / 2.0 * math.pi / math.radians(SLEW_RATE_DEG_S)
    slew4 = slew2 / 2.0
    out = [("static", "static (one position, best)", None, None)]
    for b in budgets:
        out.append((f"pos2_{b:g}", f"2 positions, {(b - slew2) / 2:.1f} s dwell", TableSchedule(
            "positions", positions=2, dwell_s=(b - slew2) / 2.0, slew_rate=math.radians(SLEW_RATE_DEG_S)), b))
        out.append((f"pos4_{b:g}", f"4 positions, {(b - 3 * slew4) / 4:.1f} s dwell", TableSchedule(
            "positions", positions=4, dwell_s=(b - 3.0 * slew4) / 4.0, slew_rate=math.radians(SLEW_RATE_DEG_S)), b))
    for r in CONTINUOUS_RATES_DEG_S:
        out.append((f"cont_{r:g}", f"continuous {r:g} deg/s", TableSchedule("continuous", rate=math.radians(r)),
                    None))
    return out


def _linear_map(prof) -> tuple:
    """(A_gyro, A_accel): the sensed = A true + errors maps of ``prof`` (scale factor and misalignment)."""
    ag = np.eye(3) + np.asarray(prof.gyro_misalignment_mrad) * 1e-3 + np.diag([g.scale_factor_ppm * 1e-6 for g in prof.gyro])
    aa = np.eye(3) + np.asarray(prof.accel_misalignment_mrad) * 1e-3 + np.diag([a.scale_factor_ppm * 1e-6 for a in prof.accel])
    return ag, aa


def _indexed_headings(gyro, accel, angle, rate, design, snaps):
    """Vehicle headings (runs, S) of the indexed estimate at the snapshot ticks, h (runs, S, 2), P_h (S, 2, 2)
    and the de-rotated specific force (runs, n, 3)."""
    runs = gyro.shape[0]
    filt = TableFilter(design, runs=runs)
    h, p = filt.process(gyro[:, :, :2], angle, rate, snapshots=snaps)
    fv = derotate(accel, angle)
    cf = np.cumsum(fv, axis=1)[:, snaps]
    cnt = (snaps + 1.0)[None, :]
    f_mean = cf / cnt[..., None]
    w = np.stack([h[..., 0], h[..., 1], vertical_rate(h, f_mean, site.latitude())], axis=-1)
    roll, pitch = level(f_mean)
    return heading_atan2(w, roll, pitch), h, p, fv


def _children(seed_seq, n: int) -> list:
    """``n`` child seeds of ``seed_seq`` without changing it (``spawn`` counts on the object it is called on,
    so a task run twice in one process would draw other children the second time)."""
    fresh = np.random.SeedSequence(seed_seq.entropy, spawn_key=seed_seq.spawn_key, pool_size=seed_seq.pool_size)
    return fresh.spawn(n)


def _task_setup(p_i: int, quick: bool) -> tuple:
    """(profile, sample rate [Hz], latitude [rad]) of profile index ``p_i`` of the run."""
    name, turn_on = (PROFILES_QUICK if quick else PROFILES)[p_i]
    return scenario_profile(name, turn_on), site.SAMPLE_RATE_HZ, site.latitude()


def _run_task(args):
    """One batch of runs of one profile: heading errors (schedules, runs, S) [rad] and the sigma of run 0."""
    seed_seq, p_i, quick, n_runs, first_run = args
    prof, fs, lat = _task_setup(p_i, quick)
    sched = schedules(BUDGETS_QUICK_S if quick else BUDGETS_S)
    t_max = max(GOAL_TIME_S + 10.0, *(b for *_, b in sched if b is not None)) + 10.0
    n = int(round(t_max * fs))
    times = np.arange(10.0, t_max + 1e-9, SNAPSHOT_STEP_S)
    snaps = np.round(times * fs).astype(np.int64) - 1
    t_mid = (np.arange(n) + 0.5) / fs
    headings = np.radians((np.arange(first_run, first_run + n_runs) * 137.50776405) % 360.0)  # golden-angle spread
    children = _children(seed_seq, n_runs)
    ag, aa = _linear_map(prof)
    errs = np.empty((n_runs, n, 3))
    errs_a = np.empty((n_runs, n, 3))
    zero = np.zeros((n, 3))
    for r in range(n_runs):
        rec = ImuModel(prof, fs, np.random.default_rng(children[r])).generate(zero, zero)
        errs[r], errs_a[r] = rec.gyro, rec.accel
    cov = NoiseCovariance.from_gyro_noise(prof.gyro[0], fs)
    design = table_design(cov, bias_sigma=1.0 * units.DEG_PER_H, coupling_sigma=1e-3)
    config = GyrocompassConfig(latitude=lat, method="indexed", noise=prof.gyro[0], on_motion="ignore")
    out = {"errors": {}, "sigma": {}, "linearity_check": None}
    check_done = False
    for key, _title, table, _b in sched:
        if table is None:
            continue
        truth_g = np.empty((n_runs, n, 3))
        truth_a = np.empty((n_runs, n, 3))
        for r in range(n_runs):
            m = platform_motion(PlatformConfig(heading=float(headings[r]), pitch=math.radians(PITCH_DEG),
                                               roll=math.radians(ROLL_DEG), table=table), t_mid)
            tr = ideal_imu(lat, m.roll, m.pitch, m.heading, m.body_rate)
            truth_g[r], truth_a[r] = tr.gyro, tr.accel
            if not check_done and r == 0:
                # the errors are linear in the truth: ImuModel on the moving truth gives the same samples
                direct = ImuModel(prof, fs, np.random.default_rng(children[0])).generate(tr.gyro, tr.accel)
                out["linearity_check"] = float(np.max(np.abs(direct.gyro - (tr.gyro @ ag.T + errs[0]))))
                check_done = True
        gyro = truth_g @ ag.T + errs
        accel = truth_a @ aa.T + errs_a
        angle = table.angle(t_mid)
        rate = table.rate_at(t_mid)
        heading, h, p, fv = _indexed_headings(gyro, accel, angle, rate, design, snaps)
        out["errors"][key] = wrap(heading - headings[:, None])
        if first_run == 0:
            h0 = h[0]
            sig = []
            for i in range(len(snaps)):
                cnt = snaps[i] + 1
                fvx = fv[0, :cnt]
                sums = np.concatenate([[cnt, float(np.sum(gyro[0, :cnt, 2])), float(np.sum(rate[:cnt]))],
                                       fvx.sum(axis=0), (fvx * fvx).sum(axis=0)])
                sig.append(indexed_alignment(h0[i], p[i], sums, config, fs, cov).heading_sigma)
            out["sigma"][key] = np.array(sig)
    out["times_s"] = times
    return out


def _static_task(args):
    """Static single-position runs (method best): heading errors (runs, S) [rad] and sigma (S,)."""
    seed_seq, p_i, quick, n_runs, first_run = args
    prof, fs, lat = _task_setup(p_i, quick)
    t_max = STATIC_T_QUICK_S if quick else STATIC_T_S
    n = int(round(t_max * fs))
    times = np.arange(STATIC_STEP_S, t_max + 1e-9, STATIC_STEP_S)
    snaps = np.round(times * fs).astype(int) - 1
    headings = np.radians((np.arange(first_run, first_run + n_runs) * 137.50776405) % 360.0)
    children = _children(seed_seq, n_runs)
    gls = [GlsEstimator(NoiseCovariance.from_gyro_noise(prof.gyro[ax], fs), n) for ax in range(3)]
    errors = np.empty((n_runs, len(times)))
    for r in range(n_runs):
        tr = ideal_imu(lat, math.radians(ROLL_DEG), math.radians(PITCH_DEG), float(headings[r]))
        rec = ImuModel(prof, fs, np.random.default_rng(children[r])).generate(np.tile(tr.gyro, (n, 1)),
                                                                               np.tile(tr.accel, (n, 1)))
        w = np.stack([gls[ax].estimate(rec.gyro[:, ax]).mean[snaps] for ax in range(3)], axis=1)
        f = np.cumsum(rec.accel, axis=0)[snaps] / (snaps + 1.0)[:, None]
        roll, pitch = level(f)
        errors[r] = wrap(heading_atan2(w, roll, pitch) - headings[r])
    return {"errors": errors, "times_s": times}


def _stats(err_rad, sigma=None):
    e = np.abs(np.asarray(err_rad)) / units.ARCMIN
    out = {"rms_arcmin": float(np.sqrt(np.mean(e**2))), "p95_arcmin": float(np.percentile(e, 95)),
           "max_arcmin": float(np.max(e)), "mean_arcmin": float(np.mean(np.asarray(err_rad)) / units.ARCMIN)}
    if sigma is not None:
        s = sigma / units.ARCMIN
        out["sigma_arcmin"] = float(s)
        out["efficiency"] = float(s * s / np.mean(e**2))
        out["coverage_1sigma"] = float(np.mean(e <= s))
    return out


def _time_to(curve, times, req):
    """First time from which ``curve`` stays <= req up to the last time (NaN if never)."""
    ok = np.asarray(curve) <= req
    if not ok[-1]:
        return float("nan")
    bad = np.flatnonzero(~ok)
    return float(times[0] if bad.size == 0 else times[bad[-1] + 1])


def _per_run_times(errors, times, req):
    """Per run: the first time from which its |error| stays <= req (NaN if not by the last time)."""
    ok = np.abs(errors) <= req
    out = np.full(errors.shape[0], np.nan)
    for r in range(errors.shape[0]):
        if ok[r, -1]:
            bad = np.flatnonzero(~ok[r])
            out[r] = times[0] if bad.size == 0 else times[bad[-1] + 1]
    return out


def _p95_with_never(times):
    """95th percentile of per-run times where NaN means never (inf if more than 5 % never get there)."""
    t = np.sort(np.where(np.isfinite(times), times, np.inf))
    v = t[min(len(t) - 1, int(math.ceil(0.95 * len(t))) - 1)]
    return float(v)


def _white_limit(prof, t):
    return prof.gyro[0].arw_deg_sqrt_h * units.DEG_PER_SQRT_H / (EARTH_RATE * math.cos(site.latitude()) * np.sqrt(t))


# --- the FMU chain ---------------------------------------------------------------------------------
def _fmu_task(args):
    """One schedule through Platform -> FogImu -> Gyrocompass (indexed) at 1 s, and its model twin."""
    fmu_dir, name, turn_on, key, seed = args
    from fogcompass.fmu.cosim import chain_spec, run_system

    table = dict((k, t) for k, _, t, _ in schedules(BUDGETS_S))[key]
    stop = FMU_STOP_S
    platform = {"table_mode": table.kind.value, "table_positions": table.positions, "table_dwell_s": table.dwell_s,
                "table_slew_rate_deg_s": math.degrees(table.slew_rate), "table_rate_deg_s": math.degrees(table.rate)}
    spec = chain_spec(fmu_dir, heading_deg=FMU_HEADING_DEG, pitch_deg=PITCH_DEG, roll_deg=ROLL_DEG,
                      noise_profile=name, seed=int(seed), method="indexed", step=FMU_STEP_S, stop=stop,
                      platform=platform, imu={"turn_on_bias_sigma_deg_h": turn_on} if turn_on else None,
                      records=[("platform", "table_angle_deg"), ("compass", "heading_deg"),
                               ("compass", "heading_sigma_deg"), ("compass", "aligned"),
                               ("compass", "alignment_time_s")])
    res = run_system(spec)
    twin = _model_twin(name, turn_on, table, int(seed), GOAL_TIME_S)
    i_goal = int(np.argmin(np.abs(np.asarray(res.time) - GOAL_TIME_S)))
    fmu_heading = float(res["compass.heading_deg"][i_goal])
    return {"title": dict((k, t) for k, t, *_ in schedules(BUDGETS_S))[key],
            "time_s": np.asarray(res.time, dtype=float).tolist(),
            "error_arcmin": (wrap_deg(np.asarray(res["compass.heading_deg"]) - FMU_HEADING_DEG) * 60.0).tolist(),
            "sigma_arcmin": (np.asarray(res["compass.heading_sigma_deg"]) * 60.0).tolist(),
            "schedule": key, "profile": label(name, turn_on), "seed": int(seed), "T_s": stop,
            "fmu_heading_deg": fmu_heading, "model_heading_deg": twin.heading_deg,
            "fmu_minus_model_arcsec": float(wrap_deg(fmu_heading - twin.heading_deg) * 3600.0),
            "fmu_error_arcmin": float(wrap_deg(fmu_heading - FMU_HEADING_DEG) * 60.0),
            "fmu_sigma_arcmin": float(res["compass.heading_sigma_deg"][i_goal] * 60.0),
            "fmu_error_end_arcmin": float(wrap_deg(res["compass.heading_deg"][-1] - FMU_HEADING_DEG) * 60.0),
            "fmu_sigma_end_arcmin": float(res["compass.heading_sigma_deg"][-1] * 60.0),
            "model_sigma_arcmin": twin.sigma_arcmin,
            "fmu_alignment_time_s": float(res["compass.alignment_time_s"][-1]),
            "model_alignment_time_s": twin.alignment_time_s,
            "table_angle_end_deg": float(res["platform.table_angle_deg"][-1])}


def demo_task(fmu_dir) -> tuple:
    """The FMU-chain task of the demo's rotating start-up (the scenario's first FMU case)."""
    return (str(fmu_dir), site.NOISE_PROFILE, 0.0, DEMO_SCHEDULE, DEMO_SEED)


def run_demo_chain(fmu_dir, mapper=None) -> dict:
    """The demo's rotating start-up through the FMU chain (``mapper(func, tasks)`` runs the task list)."""
    tasks = [demo_task(fmu_dir)]
    (out,) = (mapper or (lambda f, t: [f(x) for x in t]))(_fmu_task, tasks)
    return out


class _Twin(NamedTuple):
    """The model twin's heading [deg] and sigma [arcmin] at the goal time, its first 'aligned' [s] (-1: none)."""

    heading_deg: float
    sigma_arcmin: float
    alignment_time_s: float


def _model_twin(name, turn_on, table, seed, stop):
    """The chain's samples rebuilt at model level (the FogImu's linear interpolation of the platform outputs
    at the sample mid-times, the same seed) and fed to IndexedGyrocompass block by block as the FMU is."""
    fs = site.SAMPLE_RATE_HZ
    lat = site.latitude()
    prof = get_profile(name)
    if turn_on:
        prof = prof.with_gyro(turn_on_bias_sigma_deg_h=turn_on)
    pc = PlatformConfig(heading=math.radians(FMU_HEADING_DEG), pitch=math.radians(PITCH_DEG),
                        roll=math.radians(ROLL_DEG), table=table)
    steps = int(round(stop / FMU_STEP_S))
    t_end = np.arange(steps + 1) * FMU_STEP_S
    m = platform_motion(pc, t_end)
    outs = np.stack([np.degrees(m.roll), np.degrees(m.pitch), np.degrees(m.heading),
                     *np.degrees(m.body_rate).T], axis=1)
    table_deg = np.degrees(m.table_angle) % 360.0
    from fogcompass.fmu.slavebase import accumulate_rows  # the FogImu's summation order

    per = int(round(FMU_STEP_S * fs))
    model = ImuModel(prof, fs, seed)
    gc = IndexedGyrocompass(GyrocompassConfig(latitude=lat, method="indexed", noise=get_profile(name).gyro[0],
                                              on_motion="ignore"), fs, initial_angle=math.radians(table_deg[0]))
    aligned_at = -1.0
    res = None
    for j in range(1, steps + 1):
        prev, now = outs[j - 1], outs[j]
        k = np.arange((j - 1) * per, j * per)
        frac = np.clip(((k + 0.5) / fs - t_end[j - 1]) / FMU_STEP_S, 0.0, 1.0)
        att = prev[None, :] + frac[:, None] * (now - prev)[None, :]
        att[:, 2] = prev[2] + frac * wrap_deg(now[2] - prev[2])
        truth = ideal_imu_sequential(lat, att, 0.0)
        rec = model.generate(truth.gyro, truth.accel)
        acc = np.zeros(6)
        accumulate_rows(acc, rec.gyro, rec.accel)
        gyro = acc[:3] / per / units.DEG_PER_H
        gc.push_block(gyro * units.DEG_PER_H, acc[3:] / per, per, math.radians(table_deg[j]))
        res = gc.result()
        if res is not None and res.aligned and aligned_at < 0:
            aligned_at = float(t_end[j])
    return _Twin(math.degrees(res.heading) % 360.0, math.degrees(res.heading_sigma) * 60.0, aligned_at)


# --- figures -------------------------------------------------------------------------------------------
def _plot_errors(summary, sched, path):
    from fogcompass.scenarios import _plotting as P

    names = list(summary)
    fig, axes = P.new_figure(1, len(names), figsize=(6.0 * len(names) + 1.0, 5.6))
    axes = np.atleast_1d(axes)
    req = site.requirement(site.latitude()) / units.ARCMIN
    colors = {"static": "k", "pos2": "tab:blue", "pos4": "tab:green", "cont": "tab:red"}
    for ax, nm in zip(axes, names):
        s = summary[nm]
        ax.axhspan(0.0, req, color="tab:green", alpha=0.08, label=f"requirement ≤ {req:.2f}′ (0.3° sec φ)")
        st = s["static"]
        ax.plot(st["times_s"], st["rms_arcmin"], "k-", lw=1.8, label="static, best: RMS")
        ax.plot(st["times_s"], st["bound_arcmin"], "k:", lw=1.0, label="static: GLS bound")
        shown = [k for k, _, t, b in sched if t is not None and (b is None or b == GOAL_TIME_S)]
        styles = ["-", "--", "-.", ":"]
        for i, key in enumerate(shown):
            c = s["schedules"][key]
            fam = key.split("_")[0]
            ax.plot(c["times_s"], c["rms_arcmin"], color=colors.get(fam, "0.5"), ls=styles[i % 4], lw=1.5,
                    label=f"{c['title']}: RMS")
            ax.plot(c["times_s"], c["sigma_arcmin"], color=colors.get(fam, "0.5"), ls=styles[i % 4], lw=0.7,
                    alpha=0.6)
        ax.plot(st["times_s"], s["white_arcmin_static"], color="0.6", ls="-.", lw=1.0, label="white limit N/(U cos φ √T)")
        ax.axvline(GOAL_TIME_S, color="r", lw=0.8, ls="--", label=f"{GOAL_TIME_S:g} s goal")
        ax.axvline(180.0, color="0.4", lw=0.8, ls=":", label="paper's 3-min claim")
        ax.set_xlim(0, min(900.0, float(st["times_s"][-1])))
        ax.set_ylim(0, 90)
        ax.set_xlabel("time after power-on [s]")
        ax.set_ylabel("heading error [arcmin] (thin: the estimator's σ)")
        ax.set_title(nm)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper right")
    return P.save(fig, path)


def plot_demo(static_time_s, static_error_arcmin, static_sigma_arcmin, rot: dict, path, static_aligned_s=math.nan):
    """The demo's second figure: the static (best) and the rotating (indexed) start-up through the FMU chain
    (one run each; ``static_aligned_s`` the static run's first 'aligned' [s], NaN: none)."""
    from fogcompass.scenarios import _plotting as P

    fig, ax = P.new_figure(1, 1, figsize=(9.0, 5.2))
    req = site.requirement(site.latitude()) / units.ARCMIN
    ax.axhspan(-req, req, color="tab:green", alpha=0.08, label=f"requirement ±{req:.2f}′ (0.3° sec φ)")
    ts, es, ss = (np.asarray(v, dtype=float) for v in (static_time_s, static_error_arcmin, static_sigma_arcmin))
    ax.plot(ts, es, "k-", lw=1.2, label="static, best: error")
    ax.fill_between(ts, -ss, ss, color="k", alpha=0.08, label="static: ±σ")
    tr, er, sr = (np.asarray(rot[k], dtype=float) for k in ("time_s", "error_arcmin", "sigma_arcmin"))
    keep = sr < 170.0 * 60.0
    ax.plot(tr[keep], er[keep], "tab:red", lw=1.5, label=f"rotating table ({rot['title']}), indexed: error")
    ax.fill_between(tr[keep], -sr[keep], sr[keep], color="tab:red", alpha=0.12, label="rotating: ±σ")
    for t, c, name in ((rot["fmu_alignment_time_s"], "tab:red", "rotating"), (static_aligned_s, "k", "static")):
        if math.isfinite(t) and t >= 0:
            ax.axvline(t, color=c, ls="--", lw=0.9, label=f"{name}: aligned (σ ≤ requirement) at {t:.0f} s")
    ax.set_ylim(-4.0 * req, 4.0 * req)
    ax.set_xlim(0.0, float(max(ts[-1], tr[-1])))
    ax.set_xlabel("time after power-on [s]")
    ax.set_ylabel("heading error [arcmin]")
    ax.set_title("Rapid start-up through the FMU chain: one position vs a rotating table\n(one run each; "
                 "statistics over 800 runs: fogcompass scenario run rotation_startup)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    return P.save(fig, path)


def _plot_bars(summary, sched, path):
    from fogcompass.scenarios import _plotting as P

    names = list(summary)
    keys = ["static"] + [k for k, _, t, b in sched if t is not None and (b is None or b == GOAL_TIME_S)]
    fig, ax = P.new_figure(1, 1, figsize=(11.0, 5.0))
    width = 0.8 / len(names)
    x = np.arange(len(keys))
    for i, nm in enumerate(names):
        s = summary[nm]
        vals = [s["static"]["time_to_spec_rms_s"] if k == "static" else s["schedules"][k]["time_to_spec_rms_s"]
                for k in keys]
        bars = [v if np.isfinite(v) else 0.0 for v in vals]
        rect = ax.bar(x + (i - (len(names) - 1) / 2) * width, bars, width, label=nm)
        for rct, v in zip(rect, vals):
            ax.text(rct.get_x() + rct.get_width() / 2, rct.get_height() + 5, f"{v:.0f}" if np.isfinite(v) else "not\nreached",
                    ha="center", va="bottom", fontsize=7)
    ax.axhline(GOAL_TIME_S, color="r", lw=0.8, ls="--", label=f"{GOAL_TIME_S:g} s goal")
    ax.axhline(180.0, color="0.4", lw=0.8, ls=":", label="paper's 3-min claim")
    titles = ["static (best)"] + [summary[names[0]]["schedules"][k]["title"] for k in keys[1:]]
    ax.set_xticks(x)
    ax.set_xticklabels(titles, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("time to RMS ≤ 0.3° sec φ [s]")
    ax.set_title("Time to the requirement after power-on (RMS over the runs; 0 = not reached in the record)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    return P.save(fig, path)


# --- the run ---------------------------------------------------------------------------------------------
def run(ctx) -> ScenarioResult:
    quick = ctx.quick
    plist = PROFILES_QUICK if quick else PROFILES
    budgets = BUDGETS_QUICK_S if quick else BUDGETS_S
    sched = schedules(budgets)
    runs = ctx.n_seeds(800, 32)
    static_runs = min(runs, ctx.n_seeds(200, 8))
    batch = min(BATCH, runs)
    tasks = [(ctx.task_seed(p, b0), p, quick, min(batch, runs - b0), b0)
             for p in range(len(plist)) for b0 in range(0, runs, batch)]
    outs = ctx.map(_run_task, tasks, label="rotation_startup runs")
    sbatch = min(25, static_runs)
    stasks = [(ctx.task_seed(1000 + p, b0), p, quick, min(sbatch, static_runs - b0), b0)
              for p in range(len(plist)) for b0 in range(0, static_runs, sbatch)]
    souts = ctx.map(_static_task, stasks, label="rotation_startup static runs")
    req = site.requirement(site.latitude())
    lat = site.latitude()
    summary = {}
    for p, (name, turn_on) in enumerate(plist):
        nm = label(name, turn_on)
        prof = scenario_profile(name, turn_on)
        mine = [o for t, o in zip(tasks, outs) if t[1] == p]
        times = mine[0]["times_s"]
        s = {"profile": name, "turn_on_bias_sigma_deg_h": turn_on, "runs": runs,
             "linearity_check_rad_s": max(o["linearity_check"] for o in mine), "schedules": {}}
        for key, title, table, budget in sched:
            if table is None:
                continue
            err = np.concatenate([o["errors"][key] for o in mine], axis=0)
            sigma = mine[0]["sigma"][key]
            per_t = [_stats(err[:, i], sigma[i]) for i in range(len(times))]
            rms = np.array([q["rms_arcmin"] for q in per_t])
            p95 = np.array([q["p95_arcmin"] for q in per_t])
            per_run = _per_run_times(err, times, req)
            i_goal = int(np.argmin(np.abs(times - GOAL_TIME_S)))
            entry = {"title": title, "table": table.describe(), "budget_s": budget, "times_s": times,
                     "rms_arcmin": rms, "p95_arcmin": p95, "sigma_arcmin": sigma / units.ARCMIN,
                     "white_arcmin": _white_limit(prof, times) / units.ARCMIN,
                     "time_to_spec_rms_s": _time_to(rms, times, req / units.ARCMIN),
                     "time_to_spec_sigma_s": _time_to(sigma, times, req),
                     "per_run_time_to_spec_s": {"median": float(np.nanmedian(per_run)) if np.any(np.isfinite(per_run)) else float("nan"),
                                                "p95": _p95_with_never(per_run),
                                                "reached_fraction": float(np.mean(np.isfinite(per_run)))},
                     "at_goal": per_t[i_goal]}
            if budget is not None:
                entry["at_budget"] = per_t[int(np.argmin(np.abs(times - budget)))]
            s["schedules"][key] = entry
        # static reference
        smine = [o for t, o in zip(stasks, souts) if t[1] == p]
        st_times = smine[0]["times_s"]
        serr = np.concatenate([o["errors"] for o in smine], axis=0)
        bound = np.sqrt(np.mean([heading_bound(prof, lat, math.radians(h), math.radians(PITCH_DEG),
                                               math.radians(ROLL_DEG), site.SAMPLE_RATE_HZ, st_times) ** 2
                                 for h in (0.0, 45.0, 90.0, 135.0)], axis=0))
        srms = np.sqrt(np.mean((serr / units.ARCMIN) ** 2, axis=0))
        i_goal = int(np.argmin(np.abs(st_times - GOAL_TIME_S)))
        s["static"] = {"runs": int(serr.shape[0]), "times_s": st_times, "rms_arcmin": srms,
                       "p95_arcmin": np.percentile(np.abs(serr) / units.ARCMIN, 95, axis=0),
                       "bound_arcmin": bound / units.ARCMIN,
                       "time_to_spec_rms_s": _time_to(srms, st_times, req / units.ARCMIN),
                       "time_to_spec_bound_s": _time_to(bound, st_times, req),
                       "at_goal": _stats(serr[:, i_goal], bound[i_goal])}
        s["white_arcmin_static"] = _white_limit(prof, st_times) / units.ARCMIN
        # best schedule per budget
        best = {}
        for b in (120.0, 180.0, 300.0):
            cands = {k: e for k, e in s["schedules"].items() if e["budget_s"] in (None, b)}
            at = {}
            for k, e in cands.items():
                i = int(np.argmin(np.abs(e["times_s"] - b)))
                if abs(e["times_s"][i] - b) < 1e-6:
                    at[k] = e["rms_arcmin"][i]
            if at:
                k = min(at, key=at.get)
                best[f"{b:g}"] = {"schedule": k, "title": s["schedules"][k]["title"], "rms_arcmin": float(at[k])}
        s["best_per_budget"] = best
        summary[nm] = s

    # FMU chain: the demo's case (site profile), then one run per schedule of the goal budget on the goal profile
    fmu_dir = ctx.fmus()
    gp = plist.index(GOAL_PROFILE) if GOAL_PROFILE in plist else 0
    fkeys = [k for k, _, t, b in sched if t is not None and (b is None or b == GOAL_TIME_S)]
    if quick:
        fkeys = [k for k in fkeys if k in ("pos4_150",)]
    ftasks = [demo_task(fmu_dir)] + [(str(fmu_dir), *GOAL_PROFILE, k, DEMO_SEED + 1 + i) for i, k in enumerate(fkeys)]
    fmu = ctx.map(_fmu_task, ftasks, label="rotation_startup FMU chain")

    figs = [_plot_errors(summary, sched, ctx.out_dir / "rotation_errors.png"),
            _plot_bars(summary, sched, ctx.out_dir / "rotation_time_to_spec.png")]
    goal = _goal(summary[label(*plist[gp])])
    results = {"setup": {"latitude_deg": site.LATITUDE_DEG, "sample_rate_hz": site.SAMPLE_RATE_HZ,
                         "requirement_arcmin": req / units.ARCMIN, "goal_time_s": GOAL_TIME_S,
                         "profiles": [{"profile": n, "turn_on_bias_sigma_deg_h": b} for n, b in plist],
                         "scale_factor_ppm": SCALE_FACTOR_PPM, "misalignment_z_mrad": MISALIGNMENT_Z_MRAD,
                         "misalignment_xy_mrad": MISALIGNMENT_XY_MRAD, "pitch_deg": PITCH_DEG, "roll_deg": ROLL_DEG,
                         "runs": runs, "static_runs": static_runs, "slew_rate_deg_s": SLEW_RATE_DEG_S,
                         "schedules": {k: {"title": t, "table": tb.describe() if tb else "static", "budget_s": b}
                                       for k, t, tb, b in sched}},
               "profiles": summary, "fmu_chain": fmu,
               "goal": goal, "paper": {"fig7_max_azimuth_error_arcmin_at_3_min":
                                              ctx.paper["fig7_max_azimuth_error_arcmin_at_3_min"],
                                              "fig6_total_startup_time_min":
                                              ctx.paper["fig6_bias_of_mean"]["total_startup_time_to_reach_it_min"]}}
    tables = {}
    for p, (name, turn_on) in enumerate(plist):
        s = summary[label(name, turn_on)]
        rows = {"schedule_code": [], "time_s": [], "rms_arcmin": [], "p95_arcmin": [], "sigma_arcmin": [],
                "white_arcmin": []}
        for i, (key, e) in enumerate(s["schedules"].items()):
            for j, t in enumerate(e["times_s"]):
                rows["schedule_code"].append(i + 1)
                rows["time_s"].append(t)
                for c in ("rms_arcmin", "p95_arcmin", "sigma_arcmin", "white_arcmin"):
                    rows[c].append(e[c][j])
        st = s["static"]
        for j, t in enumerate(st["times_s"]):
            rows["schedule_code"].append(0)
            rows["time_s"].append(t)
            rows["rms_arcmin"].append(st["rms_arcmin"][j])
            rows["p95_arcmin"].append(st["p95_arcmin"][j])
            rows["sigma_arcmin"].append(st["bound_arcmin"][j])
            rows["white_arcmin"].append(s["white_arcmin_static"][j])
        tables[f"errors_{name}_{turn_on:g}".replace(".", "p")] = rows
    report = _report(summary, sched, fmu, goal, ctx, runs, static_runs)
    return ScenarioResult(results, tables, figs, report)


def _goal(s) -> dict:
    """The issue's goal on the goal profile: the schedules meeting it at the goal time."""
    req = site.requirement(site.latitude()) / units.ARCMIN
    out = {}
    for key, e in s["schedules"].items():
        g = e["at_goal"]
        out[key] = {"rms_arcmin": g["rms_arcmin"], "efficiency": g["efficiency"], "coverage_1sigma":
                    g["coverage_1sigma"], "meets": bool(g["rms_arcmin"] <= req and g["efficiency"] >= 0.9
                                                        and abs(g["coverage_1sigma"] - 0.68) <= 0.05)}
    return out


def _secs(v) -> str:
    return f"{v:.0f}" if np.isfinite(v) else "not in the record"


def _report(summary, sched, fmu, goal, ctx, runs, static_runs) -> str:
    from fogcompass.scenarios._plotting import markdown_table

    req = site.requirement(site.latitude()) / units.ARCMIN
    paper = ctx.paper
    lines = ["## What was done", "",
             __doc__.split("\n\n", 1)[1].strip(), "",
             f"{runs} runs per profile and schedule ({static_runs} static runs, records of "
             f"{(STATIC_T_QUICK_S if ctx.quick else STATIC_T_S) / 60:g} min); requirement 0.3° sec φ = {req:.2f}′; "
             f"goal: RMS ≤ {req:.2f}′ at {GOAL_TIME_S:g} s with efficiency σ²/MSE ≥ 0.9 and 68 ± 5 % of the runs "
             "inside ±σ. σ of the indexed method is its own covariance (the GLS covariance of the modelled noise: "
             "the bound of the motion); the static σ is the GLS bound of the true model (`evaluation.heading_bound`).",
             ""]
    for nm, s in summary.items():
        rows = []
        st = s["static"]
        g = st["at_goal"]
        rows.append(["static (best)", g["rms_arcmin"], g["p95_arcmin"], g["sigma_arcmin"], g["efficiency"],
                     g["coverage_1sigma"], "—", st["time_to_spec_rms_s"], st["time_to_spec_bound_s"], "—"])
        for key, e in s["schedules"].items():
            g = e["at_goal"]
            pr = e["per_run_time_to_spec_s"]
            at_b = "—" if e["budget_s"] is None else (f"{e['at_budget']['rms_arcmin']:.2f} / "
                                                       f"{e['at_budget']['sigma_arcmin']:.2f} at {e['budget_s']:g} s")
            rows.append([e["title"], g["rms_arcmin"], g["p95_arcmin"], g["sigma_arcmin"], g["efficiency"],
                         g["coverage_1sigma"], at_b, e["time_to_spec_rms_s"], e["time_to_spec_sigma_s"],
                         f"{_secs(pr['median'])} ({100 * pr['reached_fraction']:.0f} % inside by the end)"])
        lines += [f"### {nm}", "",
                  f"At {GOAL_TIME_S:g} s after power-on (white limit {_white_limit(scenario_profile(s['profile'], s['turn_on_bias_sigma_deg_h']), GOAL_TIME_S) / units.ARCMIN:.2f}′); "
                  "the indexed schedules that fill a budget also at the end of their budget; times to the requirement "
                  "from the RMS curve, from σ (the estimator's own 'aligned'), and per run (the time from which its "
                  "error stays inside to the record's end; the share of runs inside at the end):", "",
                  markdown_table(["schedule", "RMS [′]", "p95 [′]", "σ [′]", "σ²/MSE", "in ±σ",
                                  "RMS / σ at its budget [′]", "RMS ≤ req from [s]", "σ ≤ req from [s]",
                                  "per run, median [s]"], rows), ""]
        best = s["best_per_budget"]
        lines += ["Best schedule per budget (lowest RMS at the budget's time): "
                  + "; ".join(f"{float(b) / 60:g} min: {v['title']} ({v['rms_arcmin']:.2f}′)" for b, v in best.items()),
                  ""]
    frows = [[f["schedule"], f["profile"], str(f["seed"]), f["fmu_error_arcmin"], f["fmu_sigma_arcmin"],
              f"{f['fmu_minus_model_arcsec']:.2g}", f["fmu_alignment_time_s"], f["model_alignment_time_s"]]
             for f in fmu]
    lines += ["## FMU chain", "",
              f"Platform (`table_mode`, vehicle heading {FMU_HEADING_DEG:g}°, pitch {PITCH_DEG:g}°, roll {ROLL_DEG:g}°) "
              f"→ FogImu → Gyrocompass (`method = indexed`, `table_angle_deg` connected) through `fogcompass.fmu.cosim` "
              f"at a {FMU_STEP_S:g} s step for {FMU_STOP_S:g} s; the model twin feeds the same samples to "
              f"`IndexedGyrocompass` block by block; compared at {GOAL_TIME_S:g} s.", "",
              markdown_table(["schedule", "profile", "seed", "FMU error [′]", "FMU σ [′]", "FMU − model [″]",
                              "FMU aligned at [s]", "model aligned at [s]"], frows), ""]
    gname = label(*GOAL_PROFILE)
    lines += ["## Findings", ""]
    if gname in summary:
        s = summary[gname]
        meets = [k for k, v in goal.items() if v["meets"]]
        st = s["static"]
        lines.append(
            f"- `{gname}`: at {GOAL_TIME_S:g} s the static single position gives {st['at_goal']['rms_arcmin']:.1f}′ RMS "
            f"(GLS bound {st['at_goal']['sigma_arcmin']:.1f}′; it reaches {req:.2f}′ "
            + (f"after {st['time_to_spec_bound_s'] / 60:.1f} min by the bound" if np.isfinite(st["time_to_spec_bound_s"])
               else "not within the record") + "). "
            + ("Schedules meeting the goal (RMS, efficiency, coverage): "
               + ", ".join(f"{s['schedules'][k]['title']} ({goal[k]['rms_arcmin']:.2f}′, σ²/MSE {goal[k]['efficiency']:.2f}, "
                           f"{100 * goal[k]['coverage_1sigma']:.0f} % in ±σ)" for k in meets)
               if meets else "No schedule meets the whole goal in this run."))
    lines.append(f"- The paper claims a 3-minute start-up with the SWAKF (Fig. 7: max {paper['fig7_max_azimuth_error_arcmin_at_3_min']['swakf']}′ "
                 "over its 36 positions at 3 min); filtering one position cannot reach it on this noise (scenario "
                 "`rapid_startup`), turning the IMU does — it changes the experiment, not the estimator.")
    lines.append("- Continuous rotation approaches the white limit; indexing pays for its slews (no Earth-rate "
                 "information is lost during them, but the table-rate coupling m is estimated from them).")
    return "\n".join(lines)
