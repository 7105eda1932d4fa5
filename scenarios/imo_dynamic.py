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

What this scenario does not have yet: a moving-base method (the swaying-base alignment in the FMU), so on the
moving base every method here must simply never claim alignment.
"""

from __future__ import annotations

import math

import numpy as np

from fogcompass.model import site, units
from fogcompass.model.alignment_stream import GyrocompassStream
from fogcompass.model.earth import ideal_imu_sequential
from fogcompass.model.gyrocompass import GyrocompassConfig, required_accuracy
from fogcompass.model.noise import ImuModel, get_profile
from fogcompass.model.platform import PlatformConfig, platform_motion
from fogcompass.model.rotation import IndexedGyrocompass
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
#: method -> the table it needs
METHODS = {"raw": False, "best": False, "indexed": True}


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


def record(motion: str, heading_deg: float, table: bool, duration_s: float, seed):
    """(gyro (n, 3) [rad/s], accel (n, 3) [m/s^2], table angle at each sample's end (n,) [rad], vehicle heading at
    each sample's end (n,) [rad]) of one run."""
    n = int(round(duration_s * FS))
    cfg = platform(motion, heading_deg, table)
    m = platform_motion(cfg, (np.arange(n) + 0.5) / FS)
    att = np.column_stack([np.degrees(m.roll), np.degrees(m.pitch), np.degrees(m.heading), np.degrees(m.body_rate),
                           m.accel])
    truth = ideal_imu_sequential(math.radians(LAT_DEG), att)
    rec = ImuModel(get_profile(PROFILE), FS, seed).generate(truth.gyro, truth.accel)
    end = platform_motion(cfg, (np.arange(n) + 1.0) / FS)
    return rec.gyro, rec.accel, end.table_angle, end.vehicle_heading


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
    indexed = METHODS[method]
    stream = IndexedGyrocompass(cfg, FS, initial_angle=0.0) if indexed else GyrocompassStream(cfg, FS)
    times, err, sig, flag = [], [], [], []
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
    return np.array(times), np.array(err), np.array(sig), np.array(flag, dtype=bool)


def _task(args):
    seed, motion, run, duration, steps = args
    heading_seed, plain_seed, table_seed = (int(x) for x in seed.generate_state(3, dtype=np.uint64))
    heading = float(np.random.default_rng(heading_seed).uniform(0.0, 360.0))
    out = {"motion": motion, "run": run, "heading_deg": heading, "methods": {}}
    for table in (False, True):
        methods = [m for m, t in METHODS.items() if t is table]
        gyro, accel, table_end, heading_end = record(motion, heading, table, duration,
                                                     table_seed if table else plain_seed)
        for method in methods:
            per = {}
            for step in steps:
                t, e, s, a = stream_run(method, gyro, accel, table_end, heading_end, step)
                first = np.flatnonzero(a)
                per[step] = {"t": t, "err": e, "sigma": s, "aligned": a,
                             "first_aligned_s": float(t[first[0]]) if first.size else math.nan}
            out["methods"][method] = per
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
                per = [o["methods"][method][step] for o in runs]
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

    colors = {"raw": method_color("raw"), "best": method_color("best"), "indexed": "C4"}

    fig, axes = new_figure(len(motions), 1, figsize=(9.0, 2.6 * len(motions)), sharex=True, squeeze=False)
    for ax, motion in zip(axes[:, 0], motions):
        run0 = next(o for o in outs if o["motion"] == motion)
        for method in METHODS:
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
    figs = [_plot(outs, motions, steps[-1], req, ctx.out_dir / "imo_dynamic_error_vs_time.png")]
    # the CSV holds numbers: the motion and method as their positions in MOTIONS and METHODS
    csv = {"motion_code": [list(MOTIONS).index(m) for m in table["motion"]],
           "method_code": [list(METHODS).index(m) for m in table["method"]]}
    csv.update({k: v for k, v in table.items() if k not in ("motion", "method")})
    results = {"setup": {"profile": PROFILE, "sample_rate_hz": FS, "latitude_deg": LAT_DEG, "duration_s": duration,
                         "steps_s": list(steps), "runs_per_motion": runs, "update_interval_s": UPDATE_S,
                         "motions": {m: MOTIONS[m] for m in motions}, "yaw_deg": YAW_DEG,
                         "yaw_period_s": YAW_PERIOD_S, "surge_m": SURGE_M, "surge_period_s": SURGE_PERIOD_S,
                         "lever_arm_m": list(LEVER_ARM_M), "table_rate_deg_s": TABLE_RATE_DEG_S,
                         "requirement_arcmin": req / units.ARCMIN, "methods": list(METHODS)},
               "flag": [{k: table[k][i] for k in table} for i in range(len(table["motion"]))]}
    return ScenarioResult(results, {"aligned_flag": csv}, figs, _report(table, runs, duration, req))


def _report(table, runs, duration, req) -> str:
    from fogcompass.scenarios._plotting import fmt, markdown_table

    rows = []
    for i in range(len(table["motion"])):
        rows.append([table["motion"][i], table["method"][i], f"{table['step_s'][i]:g}",
                     f"{table['runs_aligned'][i]}/{table['runs'][i]}", str(table["aligned_points"][i]),
                     fmt(table["within_3_sigma_pct"][i], 2), str(table["beyond_5_sigma"][i]),
                     str(table["beyond_3_req"][i]), str(table["runs_beyond_3_sigma"][i]),
                     str(table["runs_beyond_3_req"][i]), fmt(table["median_first_aligned_s"][i], 0),
                     fmt(table["final_rms_arcmin"][i], 2), fmt(table["final_coverage_1sigma_pct"][i], 0)])
    moving = [i for i, m in enumerate(table["motion"]) if m != "static"]
    false_aligned = sum(table["aligned_points"][i] for i in moving)
    static = [i for i, m in enumerate(table["motion"]) if m == "static"]
    worst3 = min((table["within_3_sigma_pct"][i] for i in static if table["aligned_points"][i]), default=math.nan)
    beyond5 = sum(table["beyond_5_sigma"][i] for i in range(len(table["motion"])))
    worst_runs = max((table["runs_beyond_3_req"][i] for i in static), default=0)
    lines = [
        f"{runs} runs per motion, {duration:g} s each, imu500 at {FS:g} Hz, {LAT_DEG} deg N, the true heading drawn "
        "uniformly per run; the flag as the Gyrocompass FMU computes it (its stream on the step means, updated every "
        f"{UPDATE_S:g} s). Requirement {req / units.ARCMIN:.2f}'.",
        "",
        f"**Moving base:** {false_aligned} aligned points over every moving-base motion, method and step (the flag "
        "must never be raised there while no method models the motion). **Static base:** at the aligned points the "
        f"error is within 3 sigma at >= {fmt(worst3, 2)} % (worst method and step); points beyond 5 sigma, anywhere: "
        f"{beyond5}. Beyond 3 x the requirement: at most {worst_runs} of {runs} runs per method and step touch it. "
        "With sigma at the requirement when 'aligned' rises, 3 x the requirement is 3 sigma, which an honest "
        "Gaussian error passes at 0.27 % of independent points; the points of one run are strongly correlated (the "
        "error changes slowly), so a few runs give all of them.",
        "",
        markdown_table(["motion", "method", "step s", "runs aligned", "aligned points", "within 3 sigma %",
                        "> 5 sigma", "> 3 req", "runs > 3 sigma", "runs > 3 req", "median first aligned s",
                        "final RMS '", "final 1-sigma cover %"], rows),
        "",
        "'final RMS' is the error at the end of the run, against the true heading. On the moving base it is no "
        "measure of a method: the motions' periods all divide 600 s, so the plain mean (raw) happens to average "
        "the sway out exactly at the end; in between its error is degrees (the figure).",
        "",
        "The moving-base alignment itself (a method that gives a calibrated heading on the swaying base) is not in "
        "the FMU yet; this scenario measures that until then no method claims one.",
    ]
    return "\n".join(lines)
