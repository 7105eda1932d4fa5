"""Scenario imo_dynamic: can a system trust ``aligned``?  The Gyrocompass's flag on a static base and under the
IMO A.424 / ISO 8728 dynamic test motion, for every method the FMU offers on that base and every step size.

Motions (``MOTIONS``): a static base, and three harmonic roll and pitch motions of the marine gyro-compass
dynamic test (periods 6 / 10 / 15 s, amplitudes 5 / 3 / 1 deg), each with a 1 deg yaw sway, heave and surge
and the IMU 2.3 m above the roll axis (0.22 m/s^2 of horizontal acceleration at the IMU for the 6 s / 5 deg
motion, the test's limit); with the continuous 6 deg/s table for method ``indexed``.  imu500 noise, 100 Hz,
21.0278 deg N, true heading drawn uniformly per run.

Each run is the truth of the motion sampled at 100 Hz (:func:`~fogcompass.model.platform.platform_motion`,
:func:`~fogcompass.model.earth.ideal_imu_sequential`) through the imu500 noise model, cut into the step means
the Gyrocompass FMU receives at communication steps of 0.01 / 0.1 / 1 s (``STEPS_S``) and fed to the FMU's own
stream (:class:`~fogcompass.model.alignment_stream.GyrocompassStream`,
:class:`~fogcompass.model.rotation.IndexedGyrocompass`; the FMUs equal them to 1e-9, ``tests/test_native_fmu.py``)
with the FMU's update every second.  At every update where ``aligned`` is true the error is compared with the
reported sigma and the requirement: the flag may be trusted when ``|error| <= 3 sigma`` holds at >= 99 % of those
points and none has ``|error| > 5 sigma`` or ``> 3 x requirement``.

The moving-base methods: ``swaying`` (:mod:`fogcompass.model.moving_base`, fed the increments the FogImu outputs at
each step, :func:`~fogcompass.model.strapdown.block_increments`), the same with the turning table
(``swaying+table``), and ``auto`` (best until its motion test decides motion, then swaying: composed from the two
runs exactly as the FMU's auto switches).  Their targets table gives the RMS over the runs against the sensor-noise
bound of the same trajectory (:func:`~fogcompass.model.moving_base.heading_bound`), the efficiency, the coverage and
the time from which the RMS stays within the requirement.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from fogcompass.model import site, units
from fogcompass.model.alignment_stream import GyrocompassStream
from fogcompass.model.earth import ideal_imu_sequential
from fogcompass.model.gyrocompass import GyrocompassConfig, required_accuracy
from fogcompass.model.noise import ImuModel, get_profile
from fogcompass.model.platform import PlatformConfig, platform_motion
from fogcompass.model.moving_base import SwayingGyrocompass, heading_bound
from fogcompass.model.rotation import IndexedGyrocompass
from fogcompass.model.strapdown import block_increments
from fogcompass.model.table import TableKind, TableSchedule
from fogcompass.scenarios.runner import ScenarioResult

NAME = "imo_dynamic"
TITLE = "Beyond the paper: an aligned flag a system can trust, static and under the IMO dynamic test motion"
DESCRIPTION = ("Static base and the IMO A.424 / ISO 8728 roll-pitch test motions (6/10/15 s, 5/3/1 deg, 1 deg yaw, "
               "heave, surge, 0.22 m/s^2 at the IMU), imu500: how often each method's aligned flag is raised, and "
               "whether the error at those points stays within 3 sigma, at 0.01/0.1/1 s steps.")

PROFILE = "imu500"
FS = site.SAMPLE_RATE_HZ
LAT_DEG = site.LATITUDE_DEG
DURATION_S = 600.0
DURATION_QUICK_S = 400.0
STEPS_S = (0.01, 0.1, 1.0)
STEPS_QUICK_S = (0.1, 1.0)
UPDATE_S = 1.0
TABLE_RATE_DEG_S = 6.0
LEVER_ARM_M = (0.0, 0.0, -2.3)
#: name -> (roll amplitude deg, roll period s, pitch amplitude deg, pitch period s, heave m, heave period s)
MOTIONS = {
    "static": None,
    "imo_6s_5deg": (5.0, 6.0, 3.0, 7.5, 0.5, 8.0),
    "imo_10s_3deg": (3.0, 10.0, 2.0, 12.0, 0.5, 10.0),
    "imo_15s_1deg": (1.0, 15.0, 1.0, 18.0, 0.3, 12.0),
}
MOTIONS_QUICK = ("static", "imo_6s_5deg")
YAW_DEG, YAW_PERIOD_S = 1.0, 20.0
SURGE_M, SURGE_PERIOD_S = 0.3, 12.0
#: method (as the tables name it) -> (the Gyrocompass method, runs with the turning table)
METHODS = {"raw": ("raw", False), "best": ("best", False), "indexed": ("indexed", True),
           "swaying": ("swaying", False), "swaying+table": ("swaying", True), "auto": ("auto", False)}
#: the moving-base methods (runs of every seed); the static methods run on the first STATIC_RUNS seeds
MOVING = ("swaying", "swaying+table", "auto")
STATIC_RUNS = 200
#: run-to-run gyro bias of the table runs (data and prior) [deg/h]: the rotating start-up's case
TABLE_TURN_ON_DEG_H = 0.05
#: evaluation times of the targets table [s]
EVAL_S = (100.0, 150.0, 200.0, 300.0, 340.0, 400.0, 500.0, 600.0)


def platform(motion: str, heading_deg: float, table: bool) -> PlatformConfig:
    """The platform of ``motion`` (a key of :data:`MOTIONS`) at mean heading ``heading_deg``, with the
    continuous table when ``table``."""
    sched = TableSchedule(TableKind.CONTINUOUS, rate=math.radians(TABLE_RATE_DEG_S)) if table else None
    spec = MOTIONS[motion]
    if spec is None:
        return PlatformConfig(heading=math.radians(heading_deg), table=sched)
    roll_a, roll_t, pitch_a, pitch_t, heave, heave_t = spec
    return PlatformConfig(mode="sway", heading=math.radians(heading_deg), table=sched,
                          sway_amplitude=(math.radians(roll_a), math.radians(pitch_a), math.radians(YAW_DEG)),
                          sway_period_s=(roll_t, pitch_t, YAW_PERIOD_S), heave_amplitude_m=heave,
                          heave_period_s=heave_t, surge_amplitude_m=SURGE_M, surge_period_s=SURGE_PERIOD_S,
                          lever_arm_m=LEVER_ARM_M)


def record(motion: str, heading_deg: float, table: bool, duration_s: float, seed, noise: bool = True,
           translation: bool = True):
    """(gyro (n, 3) [rad/s], accel (n, 3) [m/s^2], table angle at each sample's end (n,) [rad], vehicle heading at
    each sample's end (n,) [rad]) of one run (``noise=False``: the true readings; ``translation=False``: without the
    heave, surge and lever arm)."""
    n = int(round(duration_s * FS))
    cfg = platform(motion, heading_deg, table)
    if not translation and cfg.mode != "static":
        cfg = dataclasses.replace(cfg, heave_amplitude_m=0.0, surge_amplitude_m=0.0, lever_arm_m=(0.0, 0.0, 0.0))
    m = platform_motion(cfg, (np.arange(n) + 0.5) / FS)
    att = np.column_stack([np.degrees(m.roll), np.degrees(m.pitch), np.degrees(m.heading), np.degrees(m.body_rate),
                           m.accel])
    truth = ideal_imu_sequential(math.radians(LAT_DEG), att)
    end = platform_motion(cfg, (np.arange(n) + 1.0) / FS)
    if not noise:
        return truth.gyro, truth.accel, end.table_angle, end.vehicle_heading
    rec = ImuModel(profile(table), FS, seed).generate(truth.gyro, truth.accel)
    return rec.gyro, rec.accel, end.table_angle, end.vehicle_heading


def profile(table: bool):
    """The noise of a run (and the moving-base method's prior): imu500, with the run-to-run bias on the table runs."""
    p = get_profile(PROFILE)
    return p.with_gyro(turn_on_bias_sigma_deg_h=TABLE_TURN_ON_DEG_H) if table else p


def _config(method: str) -> GyrocompassConfig:
    return GyrocompassConfig(latitude=math.radians(LAT_DEG), method=method, noise=get_profile(PROFILE).gyro[0],
                             on_motion="ignore")


def stream_run(method: str, gyro, accel, table_end, heading_end, step_s: float):
    """The FMU's stream on the step means: (update times (k,) [s], error (k,) [rad], sigma (k,) [rad],
    aligned (k,) bool)."""
    m = int(round(step_s * FS))
    n = gyro.shape[0] // m * m
    blocks = n // m
    zs = gyro[:n].reshape(blocks, m, 3).mean(axis=1)
    fs = accel[:n].reshape(blocks, m, 3).mean(axis=1)
    per_update = max(1, int(round(UPDATE_S / step_s)))
    cfg = _config(method)
    indexed = method == "indexed"
    stream = IndexedGyrocompass(cfg, FS, initial_angle=0.0) if indexed else GyrocompassStream(cfg, FS)
    times, err, sig, flag, moved = [], [], [], [], []
    for b0 in range(0, blocks, per_update):
        b1 = min(blocks, b0 + per_update)
        if not indexed:
            stream.push_blocks(zs[b0:b1], fs[b0:b1], np.full(b1 - b0, m, dtype=np.int64))
        elif m == 1:  # one sample per step: the same ticks as push_block with the angle at the sample's end
            mid = table_end[b0:b1] - 0.5 / FS * math.radians(TABLE_RATE_DEG_S)
            stream.push(zs[b0:b1], fs[b0:b1], mid)
        else:
            for b in range(b0, b1):
                stream.push_block(zs[b], fs[b], m, float(table_end[(b + 1) * m - 1]))
        res = stream.result()
        if res is None:
            continue
        k = b1 * m - 1
        times.append((k + 1) / FS)
        err.append(float((res.heading - heading_end[k] + math.pi) % (2 * math.pi) - math.pi))
        sig.append(float(res.heading_sigma))
        flag.append(bool(res.aligned))
        moved.append(bool(getattr(res, "motion_decided", True) and not res.static))
    return np.array(times), np.array(err), np.array(sig), np.array(flag, dtype=bool), np.array(moved, dtype=bool)


def sway_run(gyro, accel, table_end, heading_end, step_s: float, table: bool):
    """The swaying method (:class:`~fogcompass.model.moving_base.SwayingGyrocompass`) on the increments the FogImu
    outputs at ``step_s``: (update times, error, sigma, aligned) as :func:`stream_run`."""
    m = int(round(step_s * FS))
    inc = block_increments(gyro, accel, FS, m)
    blocks = inc.shape[0]
    per_update = max(1, int(round(UPDATE_S / step_s)))
    stream = SwayingGyrocompass(math.radians(LAT_DEG), profile(table), FS)
    times, err, sig, flag = [], [], [], []
    for b0 in range(0, blocks, per_update):
        b1 = min(blocks, b0 + per_update)
        stream.push_blocks(inc[b0:b1, :3], inc[b0:b1, 3:], np.full(b1 - b0, m, dtype=np.int64))
        k = b1 * m - 1
        res = stream.result(float(table_end[k]))
        if res is None:
            continue
        times.append((k + 1) / FS)
        err.append(float((res.heading - heading_end[k] + math.pi) % (2 * math.pi) - math.pi))
        sig.append(float(res.heading_sigma))
        flag.append(bool(res.aligned))
    return np.array(times), np.array(err), np.array(sig), np.array(flag, dtype=bool)


def auto_of(best, sway):
    """Method auto from the best and swaying runs on the same blocks (both run from power-on, as in the FMU):
    best's output until its motion test decides motion, the swaying method's from then on (latched)."""
    t_b, e_b, s_b, a_b, moved = best
    at = {t: i for i, t in enumerate(sway[0])}
    out_t, out_e, out_s, out_a = [], [], [], []
    moving = False
    for i, t in enumerate(t_b):
        moving = moving or bool(moved[i])
        if moving:
            j = at.get(t)
            if j is None:
                continue
            out_t.append(t)
            out_e.append(sway[1][j])
            out_s.append(sway[2][j])
            out_a.append(sway[3][j])
        else:
            out_t.append(t)
            out_e.append(e_b[i])
            out_s.append(s_b[i])
            out_a.append(a_b[i])
    return np.array(out_t), np.array(out_e), np.array(out_s), np.array(out_a, dtype=bool)


def _task(args):
    seed, motion, run, duration, steps = args
    heading_seed, plain_seed, table_seed = (int(x) for x in seed.generate_state(3, dtype=np.uint64))
    heading = float(np.random.default_rng(heading_seed).uniform(0.0, 360.0))
    out = {"motion": motion, "run": run, "heading_deg": heading, "methods": {}}
    static_too = run < STATIC_RUNS

    def entry(t, e, s, a):
        first = np.flatnonzero(a)
        return {"t": t, "err": e, "sigma": s, "aligned": a,
                "first_aligned_s": float(t[first[0]]) if first.size else math.nan}

    for table in (False, True):
        gyro, accel, table_end, heading_end = record(motion, heading, table, duration,
                                                     table_seed if table else plain_seed)
        for name, (method, needs_table) in METHODS.items():
            if needs_table is not table or name == "auto" or (name not in MOVING and not static_too):
                continue
            per = {}
            for step in steps:
                if method == "swaying":
                    per[step] = entry(*sway_run(gyro, accel, table_end, heading_end, step, table))
                else:
                    res = stream_run(method, gyro, accel, table_end, heading_end, step)
                    per[step] = entry(*res[:4])
                    if name == "best":
                        per[step]["moved"] = res[4]
            out["methods"][name] = per
        if not table and static_too:
            out["methods"]["auto"] = {
                step: entry(*auto_of((*(out["methods"]["best"][step][k] for k in ("t", "err", "sigma", "aligned")),
                                      out["methods"]["best"][step]["moved"]),
                                     tuple(out["methods"]["swaying"][step][k] for k in ("t", "err", "sigma",
                                                                                         "aligned"))))
                for step in steps}
    return out


def _summary(outs, motions, steps, req):
    """Per motion, method and step: the flag's statistics over all runs."""
    table = {k: [] for k in ("motion", "method", "step_s", "runs", "runs_aligned", "aligned_points",
                             "within_3_sigma_pct", "beyond_5_sigma", "beyond_3_req", "runs_beyond_3_sigma",
                             "runs_beyond_3_req", "max_error_over_sigma",
                             "median_first_aligned_s", "final_rms_arcmin", "final_sigma_rms_arcmin",
                             "final_coverage_1sigma_pct")}
    for motion in motions:
        runs = [o for o in outs if o["motion"] == motion]
        for method in METHODS:
            for step in steps:
                per = [o["methods"][method][step] for o in runs if method in o["methods"]]
                a = np.concatenate([p["aligned"] for p in per])
                e = np.concatenate([p["err"] for p in per])[a]
                s = np.concatenate([p["sigma"] for p in per])[a]
                ratio = np.abs(e) / s if a.any() else np.zeros(0)
                final_e = np.array([p["err"][-1] for p in per])
                final_s = np.array([p["sigma"][-1] for p in per])
                firsts = np.array([p["first_aligned_s"] for p in per])
                table["motion"].append(motion)
                table["method"].append(method)
                table["step_s"].append(step)
                table["runs"].append(len(per))
                table["runs_aligned"].append(int(np.sum(np.isfinite(firsts))))
                table["aligned_points"].append(int(a.sum()))
                table["within_3_sigma_pct"].append(float(100.0 * np.mean(ratio <= 3.0)) if ratio.size else math.nan)
                table["beyond_5_sigma"].append(int(np.sum(ratio > 5.0)))
                table["beyond_3_req"].append(int(np.sum(np.abs(e) > 3.0 * req)))
                table["runs_beyond_3_sigma"].append(int(sum(bool(np.any(np.abs(p["err"][p["aligned"]])
                                                                        > 3.0 * p["sigma"][p["aligned"]]))
                                                            for p in per)))
                table["runs_beyond_3_req"].append(int(sum(bool(np.any(np.abs(p["err"][p["aligned"]]) > 3.0 * req))
                                                          for p in per)))
                table["max_error_over_sigma"].append(float(ratio.max()) if ratio.size else math.nan)
                table["median_first_aligned_s"].append(float(np.nanmedian(firsts)) if np.isfinite(firsts).any()
                                                       else math.nan)
                table["final_rms_arcmin"].append(float(np.sqrt(np.mean(final_e**2))) / units.ARCMIN)
                fin = np.isfinite(final_s)
                table["final_sigma_rms_arcmin"].append(float(np.sqrt(np.mean(final_s[fin] ** 2))) / units.ARCMIN
                                                       if fin.any() else math.nan)
                table["final_coverage_1sigma_pct"].append(float(100.0 * np.mean(np.abs(final_e[fin]) <= final_s[fin]))
                                                          if fin.any() else math.nan)
    return table


def _plot(outs, motions, step, req, path):
    from fogcompass.scenarios._plotting import method_color, new_figure, requirement_line, save

    colors = {"raw": method_color("raw"), "best": method_color("best"), "indexed": "C4", "swaying": "C1",
              "swaying+table": "C5", "auto": "C6"}

    fig, axes = new_figure(len(motions), 1, figsize=(9.0, 2.6 * len(motions)), sharex=True, squeeze=False)
    for ax, motion in zip(axes[:, 0], motions):
        run0 = next(o for o in outs if o["motion"] == motion)
        for method in METHODS:
            if method == "auto":
                continue  # best on the static base, swaying on the moving one (bit for bit): drawn there
            p = run0["methods"][method][step]
            err = np.degrees(np.abs(p["err"])) * 60.0
            ax.semilogy(p["t"], np.maximum(err, 1e-3), color=colors[method], lw=1.0,
                        label=f"{method} |error|")
            sig = np.degrees(np.minimum(p["sigma"], math.pi)) * 60.0
            ax.semilogy(p["t"], sig, color=colors[method], lw=0.8, ls=":", label=f"{method} sigma")
            if math.isfinite(p["first_aligned_s"]):
                ax.axvline(p["first_aligned_s"], color=colors[method], lw=0.8, ls="--")
        requirement_line(ax, math.degrees(req) * 60.0, "requirement 0.3 deg sec(lat)")
        ax.set_ylabel("arcmin")
        ax.set_title(f"{motion} (one run, step {step:g} s; dashed: first 'aligned')", fontsize=9)
    axes[0, 0].legend(fontsize=7, ncol=3, loc="upper right")
    axes[-1, 0].set_xlabel("time after power-on [s]")
    return save(fig, path)


def rms_curve(outs, motion, method, step):
    """(update times, RMS error over the runs, RMS sigma over the runs with a finite one, runs) [s, rad, rad]."""
    per = [o["methods"][method][step] for o in outs if o["motion"] == motion and method in o["methods"]]
    n = min(p["t"].size for p in per)
    e = np.array([p["err"][-n:] for p in per])
    sg = np.array([p["sigma"][-n:] for p in per])
    fin = np.isfinite(sg)
    count = fin.sum(axis=0)
    s2 = np.where(fin, sg, 0.0) ** 2
    srms = np.where(count > 0, np.sqrt(s2.sum(axis=0) / np.maximum(count, 1)), np.nan)  # nan: no run has a sigma
    return per[0]["t"][-n:], np.sqrt(np.mean(e**2, axis=0)), srms, e, sg


def first_below(t, rms, limit) -> float:
    """The first time from which the RMS curve stays at or below ``limit`` (nan: never)."""
    above = np.flatnonzero(~(rms <= limit))
    if above.size == 0:
        return float(t[0])
    return float(t[above[-1] + 1]) if above[-1] + 1 < t.size else math.nan


def bounds(motions, duration):
    """The sensor-noise heading bound (:func:`~fogcompass.model.moving_base.heading_bound`) per motion and table
    flag at :data:`EVAL_S` and on the 1 s grid, from one run's per-sample increments."""
    out = {}
    grid = np.arange(UPDATE_S, duration + 1e-9, UPDATE_S)
    for motion in motions:
        for table in (False, True):
            gyro, accel, table_end, _ = record(motion, 0.0, table, duration, None, noise=False, translation=False)
            inc = block_increments(gyro, accel, FS, 1)
            b = heading_bound(inc[:, :3], inc[:, 3:], np.ones(inc.shape[0], dtype=np.int64), math.radians(LAT_DEG),
                              profile(table), FS, grid, table_end)
            out[(motion, table)] = (grid, b)
    return out


def _targets(outs, motions, steps, req, bnd):
    """Per motion, moving-base method and step: RMS, sigma, coverage and efficiency at EVAL_S; the time the RMS
    stays within the requirement; the static best's time on the static base for comparison."""
    rows = []
    t_best = {}
    for step in steps:
        t, rms, _, _, _ = rms_curve(outs, "static", "best", step) if "static" in motions else (None,) * 5
        t_best[step] = first_below(t, rms, req) if t is not None else math.nan
    for motion in motions:
        for method in ("best", "swaying", "swaying+table", "auto"):
            if method == "best" and motion != "static":
                continue
            table = METHODS[method][1]
            grid, b = bnd[(motion, table)]
            for step in steps:
                t, rms, srms, e, sg = rms_curve(outs, motion, method, step)
                row = {"motion": motion, "method": method, "step_s": step, "runs": int(e.shape[0]),
                       "t_req_s": first_below(t, rms, req), "t_best_static_s": t_best[step]}
                for te in EVAL_S:
                    if te > t[-1] + 1e-9:
                        continue
                    i = int(np.argmin(np.abs(t - te)))
                    j = int(np.argmin(np.abs(grid - t[i])))
                    key = f"{te:g}"
                    row[f"rms_{key}"] = float(rms[i]) / units.ARCMIN
                    row[f"sigma_{key}"] = float(srms[i]) / units.ARCMIN
                    fin = np.isfinite(sg[:, i])
                    row[f"cover_{key}"] = float(100.0 * np.mean(np.abs(e[fin, i]) <= sg[fin, i])) if fin.any() else math.nan
                    row[f"bound_{key}"] = float(b[j]) / units.ARCMIN
                    row[f"eff_{key}"] = float(b[j] ** 2 / rms[i] ** 2)
                rows.append(row)
    return rows


def _plot_rms(outs, motions, step, req, bnd, path):
    from fogcompass.scenarios._plotting import method_color, new_figure, requirement_line, save

    fig, axes = new_figure(len(motions), 1, figsize=(9.0, 2.6 * len(motions)), sharex=True, squeeze=False)
    for ax, motion in zip(axes[:, 0], motions):
        for method, color in (("swaying", "C1"), ("swaying+table", "C5"), ("best", method_color("best"))):
            if method == "best" and motion != "static":
                continue
            t, rms, srms, e, _ = rms_curve(outs, motion, method, step)
            arc = 60.0 * np.degrees(1.0)
            ax.semilogy(t, rms * arc, color=color, lw=1.2, label=f"{method} RMS error ({e.shape[0]} runs)")
            ax.semilogy(t, srms * arc, color=color, lw=0.8, ls=":", label=f"{method} RMS sigma")
            grid, b = bnd[(motion, METHODS[method][1])]
            if method != "best":
                ax.semilogy(grid, b * arc, color=color, lw=0.8, ls="-.", label=f"{method} bound")
            tr = first_below(t, rms, req)
            if math.isfinite(tr):
                ax.axvline(tr, color=color, lw=0.8, ls="--")
        requirement_line(ax, math.degrees(req) * 60.0, "requirement 0.3 deg sec(lat)")
        ax.set_ylim(3.0, 3000.0)
        ax.set_ylabel("arcmin")
        ax.set_title(f"{motion}: RMS over the runs, step {step:g} s (dashed: RMS within the requirement from then on)",
                     fontsize=9)
    axes[0, 0].legend(fontsize=7, ncol=3, loc="upper right")
    axes[-1, 0].set_xlabel("time after power-on [s]")
    return save(fig, path)


def run(ctx) -> ScenarioResult:
    motions = MOTIONS_QUICK if ctx.quick else tuple(MOTIONS)
    steps = STEPS_QUICK_S if ctx.quick else STEPS_S
    duration = DURATION_QUICK_S if ctx.quick else DURATION_S
    runs = ctx.n_seeds(800, 4)
    tasks = [(ctx.task_seed(i, r), motion, r, duration, steps)
             for i, motion in enumerate(motions) for r in range(runs)]
    outs = ctx.map(_task, tasks, label="imo_dynamic runs")
    req = required_accuracy(math.radians(LAT_DEG))
    table = _summary(outs, motions, steps, req)
    bnd = bounds(motions, duration)
    targets = _targets(outs, motions, steps, req, bnd)
    figs = [_plot(outs, motions, steps[-1], req, ctx.out_dir / "imo_dynamic_error_vs_time.png"),
            _plot_rms(outs, motions, steps[-1], req, bnd, ctx.out_dir / "imo_dynamic_rms_vs_time.png")]
    # the CSV holds numbers: the motion and method as their positions in MOTIONS and METHODS
    csv = {"motion_code": [list(MOTIONS).index(m) for m in table["motion"]],
           "method_code": [list(METHODS).index(m) for m in table["method"]]}
    csv.update({k: v for k, v in table.items() if k not in ("motion", "method")})
    results = {"setup": {"profile": PROFILE, "sample_rate_hz": FS, "latitude_deg": LAT_DEG, "duration_s": duration,
                         "steps_s": list(steps), "runs_per_motion": runs, "update_interval_s": UPDATE_S,
                         "motions": {m: MOTIONS[m] for m in motions}, "yaw_deg": YAW_DEG,
                         "yaw_period_s": YAW_PERIOD_S, "surge_m": SURGE_M, "surge_period_s": SURGE_PERIOD_S,
                         "lever_arm_m": list(LEVER_ARM_M), "table_rate_deg_s": TABLE_RATE_DEG_S,
                         "requirement_arcmin": req / units.ARCMIN, "methods": list(METHODS),
                         "static_runs": min(runs, STATIC_RUNS), "table_turn_on_deg_h": TABLE_TURN_ON_DEG_H},
               "flag": [{k: table[k][i] for k in table} for i in range(len(table["motion"]))],
               "targets": targets}
    tcsv = {"motion_code": [list(MOTIONS).index(r["motion"]) for r in targets],
            "method_code": [list(METHODS).index(r["method"]) for r in targets]}
    for k in sorted({k for r in targets for k in r} - {"motion", "method"}):
        tcsv[k] = [r.get(k, math.nan) for r in targets]
    return ScenarioResult(results, {"aligned_flag": csv, "moving_base_targets": tcsv}, figs,
                          _report(table, runs, duration, req, targets))


def _report(table, runs, duration, req, targets=()) -> str:
    from fogcompass.scenarios._plotting import fmt, markdown_table

    rows = []
    for i in range(len(table["motion"])):
        rows.append([table["motion"][i], table["method"][i], f"{table['step_s'][i]:g}",
                     f"{table['runs_aligned'][i]}/{table['runs'][i]}", str(table["aligned_points"][i]),
                     fmt(table["within_3_sigma_pct"][i], 2), str(table["beyond_5_sigma"][i]),
                     str(table["beyond_3_req"][i]), str(table["runs_beyond_3_sigma"][i]),
                     str(table["runs_beyond_3_req"][i]), fmt(table["median_first_aligned_s"][i], 0),
                     fmt(table["final_rms_arcmin"][i], 2), fmt(table["final_coverage_1sigma_pct"][i], 0)])
    static_methods = [m for m in METHODS if m not in MOVING]
    moving = [i for i, m in enumerate(table["motion"]) if m != "static" and table["method"][i] in static_methods]
    false_aligned = sum(table["aligned_points"][i] for i in moving)
    flagged = [i for i in range(len(table["motion"])) if table["aligned_points"][i]]
    worst3 = min((table["within_3_sigma_pct"][i] for i in flagged), default=math.nan)
    beyond5 = sum(table["beyond_5_sigma"][i] for i in range(len(table["motion"])))
    worst_runs = max((table["runs_beyond_3_req"][i] for i in flagged), default=0)
    lines = [
        f"{runs} runs per motion ({min(runs, STATIC_RUNS)} for the static methods raw, best, indexed and for auto, "
        f"whose best half they need), {duration:g} s each, imu500 at {FS:g} Hz ({TABLE_TURN_ON_DEG_H:g} deg/h "
        f"run-to-run gyro bias on the table runs), {LAT_DEG} deg N, the true heading drawn uniformly per run; the "
        f"flag as the Gyrocompass FMU computes it (its streams on the step means or increments, updated every "
        f"{UPDATE_S:g} s). Requirement {req / units.ARCMIN:.2f}'.",
        "",
        f"**Static methods on the moving base:** {false_aligned} aligned points over every moving-base motion and "
        "step (they must never claim alignment there). **Every method, every motion:** at the aligned points the "
        f"error is within 3 sigma at >= {fmt(worst3, 2)} % (worst method, motion and step); points beyond 5 "
        f"sigma: {beyond5}. Beyond 3 x the requirement: at most {worst_runs} runs per method, motion and step touch "
        "it. With sigma at the requirement when 'aligned' rises, 3 x the requirement is 3 sigma, which an honest "
        "Gaussian error passes at 0.27 % of independent points; the points of one run are strongly correlated (the "
        "error changes slowly), so a few runs give all of them.",
        "",
        markdown_table(["motion", "method", "step s", "runs aligned", "aligned points", "within 3 sigma %",
                        "> 5 sigma", "> 3 req", "runs > 3 sigma", "runs > 3 req", "median first aligned s",
                        "final RMS '", "final 1-sigma cover %"], rows),
        "",
        "'final RMS' is the error at the end of the run, against the true heading. For the static methods on the "
        "moving base it is no measure: the motions' periods all divide 600 s, so the plain mean (raw) happens to "
        "average the sway out exactly at the end; in between its error is degrees (the figure).",
    ]
    if targets:
        trows = []
        for r in targets:
            def at(k, t, d=1):
                return fmt(r.get(f"{k}_{t:g}", math.nan), d)
            trows.append([r["motion"], r["method"], f"{r['step_s']:g}", str(r["runs"]), fmt(r["t_req_s"], 0),
                          fmt(r["t_best_static_s"], 0),
                          *(f"{at('rms', t)} / {at('bound', t)} / {at('eff', t, 2)} / {at('cover', t, 0)}"
                            for t in (150.0, 300.0, 400.0, 600.0))])
        lines += [
            "",
            "**The moving-base method.** RMS error over the runs, the sensor-noise bound (the heading sigma of the "
            "same filter on the same trajectory with the base's own motion known: "
            "`fogcompass.model.moving_base.heading_bound`), the efficiency bound^2 / MSE and the 1-sigma coverage "
            "(%), at 150 / 300 / 400 / 600 s; 't req' is the time from which the RMS stays within the requirement, "
            "'best static' the same for method best on the static base at that step.",
            "",
            markdown_table(["motion", "method", "step s", "runs", "t req s", "best static s",
                            "150 s: RMS' / bound' / eff / cover", "300 s", "400 s", "600 s"], trows),
        ]
    return "\n".join(lines)
