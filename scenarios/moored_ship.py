"""The paper's stated next step: gyrocompassing on a swaying base (a moored ship).

Sea states (roll / pitch / yaw amplitude and period; illustrative values for a moored ship, not
measured data; "light" is the Platform FMU's default sway)::

    static     no motion (reference)
    light      roll 2 deg / 8 s,  pitch 1 deg / 6 s, yaw 0.5 deg / 15 s
    moderate   roll 5 deg / 10 s, pitch 2 deg / 7 s, yaw 1 deg / 20 s
    moderate + heave/surge (model level only): plus heave 1 m / 10 s and surge 0.5 m / 12 s

The IMU sits at the centre of rotation (no lever-arm accelerations); heave and surge are
neglected except in the last state, and the Platform FMU has no linear motion.

(a) **Many-seed sweep (model level, 100 Hz).**  Per run: a true mean heading, random sway phases,
    an imu500 record from power-on; the four static methods (``raw``, ``okf``, ``swakf``,
    ``best``, atan2, :func:`fogcompass.model.gyrocompass.alignment_curve`, its motion detector
    reported) and the swaying-base method :func:`fogcompass.model.swaying.inertial_alignment_curve`
    on the same full-rate samples, at T = 3, 5, 10 min.  Static methods are scored against the
    mean heading (they estimate a constant), the swaying-base method against the true heading at
    the end of the window (what it estimates).  Bound: the static GLS bound of the noise model.
(b) **FMU chain for the static methods.**  Platform (sway) -> FogImu -> four Gyrocompass instances
    (one per method, same IMU samples) at a 0.1 s communication step, one run per T with the
    Gyrocompass updating exactly at T; its ``static`` and ``aligned`` outputs are reported.
(c) **Chain step study** (noise-free ``ideal`` IMU): Platform -> FogImu recorded at 1 s, 0.1 s and
    0.01 s steps; the static mean and the swaying-base method on the recorded step means.  The
    swaying-base method needs full-rate samples (it integrates the attitude through the sway):
    the FMU chain passes step means, which is exact only when the step equals the sample period.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fogcompass.model import estimators, signals, site, units
from fogcompass.model.angles import wrap, wrap_deg
from fogcompass.model.earth import EARTH_RATE, dcm_body_to_nav, ideal_imu
from fogcompass.model.evaluation import heading_bound
from fogcompass.model.gyrocompass import GyrocompassConfig, alignment_curve, heading_atan2, level
from fogcompass.model.noise import ImuModel, get_profile
from fogcompass.model.platform import PlatformConfig, platform_motion
from fogcompass.model.swaying import WHITE_NOISE_FACTOR, WHITE_NOISE_FACTOR_NO_OFFSET, inertial_alignment_curve
from fogcompass.scenarios.runner import ScenarioResult

NAME = "moored_ship"
TITLE = "The paper's next step: gyrocompassing on a swaying base (moored ship)"
DESCRIPTION = ("imu500 on a swaying base (light/moderate sea states): the static methods degrade, the inertial-frame "
               "(gravity in inertial space) alignment recovers the heading; model-level sweep, FMU chain, chain-step study.")

METHODS = estimators.names()
#: name -> (amplitudes roll, pitch, yaw [deg], periods [s], heave (amplitude m, period s), surge (m, s))
SEA_STATES = {
    "static": ((0.0, 0.0, 0.0), (8.0, 6.0, 15.0), None, None),
    "light": ((2.0, 1.0, 0.5), (8.0, 6.0, 15.0), None, None),
    "moderate": ((5.0, 2.0, 1.0), (10.0, 7.0, 20.0), None, None),
    "moderate+heave": ((5.0, 2.0, 1.0), (10.0, 7.0, 20.0), (1.0, 10.0), (0.5, 12.0)),
}
FMU_STATES = ("static", "light", "moderate")
T_S = (180.0, 300.0, 600.0)
T_QUICK_S = (180.0, 300.0)
HEADINGS_DEG = (0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0)
HEADINGS_QUICK_DEG = (30.0, 210.0)
FMU_STEP_S = 0.1
FMU_HEADING_DEG = 30.0
STUDY_STEPS_S = (1.0, 0.1, 0.01)
STUDY_STEPS_QUICK_S = (1.0, 0.1)
STUDY_STATE = "moderate"
CURVE_EVERY_S = 1.0



def sway_config(state: str, heading_deg: float, phase=(0.0, 0.0, 0.0)) -> PlatformConfig:
    amp, per, _, _ = SEA_STATES[state]
    return PlatformConfig(mode="sway", heading=math.radians(heading_deg),
                          sway_amplitude=tuple(math.radians(a) for a in amp), sway_period_s=per,
                          sway_phase=tuple(float(p) for p in phase))


def simulate_sway(profile, state: str, heading_deg: float, duration_s: float, rng, phase=(0.0, 0.0, 0.0),
                  heave_phase=(0.0, 0.0)):
    """Full-rate IMU record on the swaying base (samples at mid-interval times); returns (record, config)."""
    cfg = sway_config(state, heading_deg, phase)
    n = int(round(duration_s * site.SAMPLE_RATE_HZ))
    t = (np.arange(n) + 0.5) / site.SAMPLE_RATE_HZ
    m = platform_motion(cfg, t)
    truth = ideal_imu(site.latitude(), m.roll, m.pitch, m.heading, m.body_rate)
    accel = truth.accel
    _, _, heave, surge = SEA_STATES[state]
    if heave is not None or surge is not None:
        a_n = np.zeros((n, 3))
        if heave is not None:
            w = 2.0 * math.pi / heave[1]
            a_n[:, 2] = -heave[0] * w * w * np.sin(w * t + heave_phase[0])
        if surge is not None:
            w = 2.0 * math.pi / surge[1]
            a = -surge[0] * w * w * np.sin(w * t + heave_phase[1])
            a_n[:, 0] += a * math.cos(cfg.heading)
            a_n[:, 1] += a * math.sin(cfg.heading)
        c_nb = np.swapaxes(dcm_body_to_nav(m.roll, m.pitch, m.heading), -1, -2)
        accel = accel + np.einsum("nij,nj->ni", c_nb, a_n)
    rec = ImuModel(profile, site.SAMPLE_RATE_HZ, rng).generate(truth.gyro, accel)
    return rec, cfg


# --- (a) model-level sweep ----------------------------------------------------------------------------
def _sweep_task(args):
    seed_seq, state, heading_deg, t_list = args
    prof = get_profile(site.NOISE_PROFILE)
    rng = np.random.default_rng(seed_seq)
    phase = rng.uniform(0.0, 2.0 * math.pi, 3)
    hphase = rng.uniform(0.0, 2.0 * math.pi, 2)
    rec, cfg = simulate_sway(prof, state, heading_deg, max(t_list), rng, phase, hphase)
    lat = site.latitude()
    psi = math.radians(heading_deg)
    static_err = np.empty((len(METHODS), len(t_list)))
    flagged = np.empty(len(METHODS), dtype=bool)
    for i, m in enumerate(METHODS):
        gc = GyrocompassConfig(latitude=lat, method=m, noise=prof.gyro[0], on_motion="ignore")
        curve = alignment_curve(rec.gyro, rec.accel, site.SAMPLE_RATE_HZ, gc, t_list)
        static_err[i] = wrap(curve.heading - psi)
        flagged[i] = not curve.static
    sway = inertial_alignment_curve(rec.gyro, rec.accel, site.SAMPLE_RATE_HZ, lat, t_list)
    published = inertial_alignment_curve(rec.gyro, rec.accel, site.SAMPLE_RATE_HZ, lat, t_list, velocity_offset=False)
    truth_end = platform_motion(cfg, np.asarray(t_list))
    sway_err = wrap(sway.heading - truth_end.heading)
    sway_err_initial = wrap(sway.initial_heading - platform_motion(cfg, [0.0]).heading[0])
    return {"static": static_err, "flagged": flagged, "sway": sway_err, "sway_initial": sway_err_initial,
            "sway_published": wrap(published.heading - truth_end.heading), "sway_residual_rms": sway.residual_rms}


def _curve_task(args):
    """One record: static raw/best heading and the swaying-base heading every second (for the figure)."""
    seed_seq, state, heading_deg, duration_s = args
    prof = get_profile(site.NOISE_PROFILE)
    rng = np.random.default_rng(seed_seq)
    phase = rng.uniform(0.0, 2.0 * math.pi, 3)
    rec, cfg = simulate_sway(prof, state, heading_deg, duration_s, rng, phase)
    lat = site.latitude()
    times = np.arange(10.0, duration_s + 1e-9, CURVE_EVERY_S)
    psi = math.radians(heading_deg)
    out = {"times_s": times}
    for m in ("raw", "best"):
        gc = GyrocompassConfig(latitude=lat, method=m, noise=prof.gyro[0], on_motion="ignore")
        out[m] = wrap(alignment_curve(rec.gyro, rec.accel, site.SAMPLE_RATE_HZ, gc, times).heading - psi)
    sway = inertial_alignment_curve(rec.gyro, rec.accel, site.SAMPLE_RATE_HZ, lat, times)
    out["sway"] = wrap(sway.heading - platform_motion(cfg, times).heading)
    return out


# --- (b) FMU chain for the static methods ----------------------------------------------------------
def _fmu_static_task(args):
    fmu_dir, state, seed, t_end = args
    from fogcompass.fmu.cosim import CHAIN_CONNECTIONS, SystemSpec, run_system

    amp, per, _, _ = SEA_STATES[state]
    d = Path(fmu_dir)
    fmus = {"platform": d / "Platform.fmu", "imu": d / "FogImu.fmu"}
    for m in METHODS:
        fmus[f"gc_{m}"] = d / "Gyrocompass.fmu"
    spec = SystemSpec(fmus=fmus, step=FMU_STEP_S, stop=float(t_end))
    params = [("platform", "mode", "sway"), ("platform", "heading_deg", FMU_HEADING_DEG)]
    for ax, a, p in zip(("roll", "pitch", "yaw"), amp, per):
        params += [("platform", f"sway_{ax}_amplitude_deg", a), ("platform", f"sway_{ax}_period_s", p)]
    params += [("imu", "noise_profile", site.NOISE_PROFILE), ("imu", "seed", int(seed)),
               ("imu", "sample_rate_hz", site.SAMPLE_RATE_HZ),
               ("imu", "latitude_deg", site.LATITUDE_DEG)]
    # the first estimate needs 4 samples (t = 4 steps); updating every T - 4 steps puts the last update at T
    first = 4 * FMU_STEP_S
    for m in METHODS:
        params += [(f"gc_{m}", "method", m), (f"gc_{m}", "noise_profile", site.NOISE_PROFILE),
                   (f"gc_{m}", "latitude_deg", site.LATITUDE_DEG),
                   (f"gc_{m}", "update_interval_s", float(t_end) - first)]
    spec.parameters = params
    spec.connections = [c for c in CHAIN_CONNECTIONS if c[2] == "imu"]
    for m in METHODS:
        spec.connections += [(sa, sv, f"gc_{m}", dv) for sa, sv, da, dv in CHAIN_CONNECTIONS if da == "compass"]
    spec.records = [(f"gc_{m}", v) for m in METHODS for v in ("heading_deg", "heading_sigma_deg", "static",
                                                              "aligned", "samples")]
    spec.validate()
    res = run_system(spec)
    out = {"state": state, "seed": int(seed), "T_s": float(t_end)}
    for m in METHODS:
        out[m] = {"error_arcmin": float(wrap_deg(res[f"gc_{m}.heading_deg"][-1] - FMU_HEADING_DEG) * 60.0),
                  "sigma_arcmin": float(res[f"gc_{m}.heading_sigma_deg"][-1] * 60.0),
                  "static": bool(res[f"gc_{m}.static"][-1]), "aligned": bool(res[f"gc_{m}.aligned"][-1]),
                  "samples": int(res[f"gc_{m}.samples"][-1])}
    return out


# --- (c) chain step study --------------------------------------------------------------------------
def _study_task(args):
    fmu_dir, profile, seed, step, t_list, state = args
    from fogcompass.fmu.cosim import CHAIN_CONNECTIONS, SystemSpec, run_system

    amp, per, _, _ = SEA_STATES[state]
    d = Path(fmu_dir)
    spec = SystemSpec(fmus={"platform": d / "Platform.fmu", "imu": d / "FogImu.fmu"}, step=float(step),
                      stop=float(max(t_list)))
    params = [("platform", "mode", "sway"), ("platform", "heading_deg", FMU_HEADING_DEG)]
    for ax, a, p in zip(("roll", "pitch", "yaw"), amp, per):
        params += [("platform", f"sway_{ax}_amplitude_deg", a), ("platform", f"sway_{ax}_period_s", p)]
    params += [("imu", "noise_profile", profile), ("imu", "seed", int(seed)), ("imu", "sample_rate_hz", site.SAMPLE_RATE_HZ),
               ("imu", "latitude_deg", site.LATITUDE_DEG)]
    spec.parameters = params
    spec.connections = [c for c in CHAIN_CONNECTIONS if c[2] == "imu"]
    spec.records = [("imu", n) for n in signals.IMU_NAMES]
    spec.validate()
    res = run_system(spec)
    gyro = np.stack([res[f"imu.{n}"][1:] for n in signals.GYRO_NAMES], axis=1) * units.DEG_PER_H
    accel = np.stack([res[f"imu.{n}"][1:] for n in signals.ACCEL_NAMES], axis=1)
    fs = 1.0 / step
    lat = site.latitude()
    cfg = sway_config(state, FMU_HEADING_DEG)
    truth_end = platform_motion(cfg, np.asarray(t_list)).heading
    psi = math.radians(FMU_HEADING_DEG)
    counts = [int(round(t * fs)) for t in t_list]
    raw_fmu = np.array([wrap(float(heading_atan2(gyro[:n].mean(0), *level(accel[:n].mean(0)))) - psi) for n in counts])
    sway_fmu = wrap(inertial_alignment_curve(gyro, accel, fs, lat, t_list).heading - truth_end)
    # model-level twin: same seed, same (phase 0) motion, full-rate samples
    rec, _ = simulate_sway(get_profile(profile), state, FMU_HEADING_DEG, max(t_list), int(seed))
    n100 = [int(round(t * site.SAMPLE_RATE_HZ)) for t in t_list]
    raw_model = np.array([wrap(float(heading_atan2(rec.gyro[:n].mean(0), *level(rec.accel[:n].mean(0)))) - psi)
                          for n in n100])
    sway_model = wrap(inertial_alignment_curve(rec.gyro, rec.accel, site.SAMPLE_RATE_HZ, lat, t_list).heading - truth_end)
    return {"profile": profile, "seed": int(seed), "step_s": float(step), "state": state,
            "raw_fmu_arcmin": raw_fmu / units.ARCMIN, "raw_model_arcmin": raw_model / units.ARCMIN,
            "sway_fmu_arcmin": sway_fmu / units.ARCMIN, "sway_model_arcmin": sway_model / units.ARCMIN}


# --- statistics and figures --------------------------------------------------------------------------
def _stats(err):
    e = np.asarray(err) / units.ARCMIN
    return {"mean_arcmin": float(np.mean(e)), "rms_arcmin": float(np.sqrt(np.mean(e**2))),
            "p95_arcmin": float(np.percentile(np.abs(e), 95)), "max_arcmin": float(np.max(np.abs(e)))}


def _legend_row_figure(ncols: int, figsize, legend_height: float = 1.0):
    """A figure with ``ncols`` plot axes in a row and one legend axes spanning them below."""
    from fogcompass.scenarios import _plotting as P

    fig, _ = P.new_figure(1, 1, figsize=figsize)
    fig.clf()
    gs = fig.add_gridspec(2, ncols, height_ratios=[4.0, legend_height])
    axes = [fig.add_subplot(gs[0, i]) for i in range(ncols)]
    leg = fig.add_subplot(gs[1, :])
    leg.axis("off")
    return fig, axes, leg


def _plot_rms(summary, t_list, bound, path):
    from matplotlib.ticker import FuncFormatter

    from fogcompass.scenarios import _plotting as P

    states = list(summary)
    fig, axes, leg = _legend_row_figure(len(states), (3.6 * len(states), 5.6))
    t_min = np.asarray(t_list) / 60.0
    plain = FuncFormatter(lambda v, _: f"{v:g}")
    req = site.requirement(site.latitude()) / units.ARCMIN
    for ax, state in zip(axes, states):
        s = summary[state]
        for m in METHODS:
            ax.plot(t_min, [x["rms_arcmin"] for x in s["static"][m]], "o-", color=P.method_color(m), lw=1.3, ms=4,
                    label=f"static method: {m}")
        ax.plot(t_min, [x["rms_arcmin"] for x in s["sway"]], "s-", color="k", lw=2.0, ms=5,
                label="swaying-base (inertial-frame) method")
        ax.plot(t_min, [x["rms_arcmin"] for x in s["sway_published"]], "s--", color="0.3", lw=1.2, ms=4,
                mfc="none", label="swaying-base, no velocity offset (as published)")
        ax.plot(t_min, bound / units.ARCMIN, "--", color="0.4", lw=1.2, label="static GLS bound (no motion)")
        P.requirement_line(ax, req, f"{site.REQUIREMENT_AT_EQUATOR_DEG:g}° sec φ = {req:.2f}′", color="r", lw=0.9)
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(plain)
        ax.set_ylim(5.0, 1.5e4)
        ax.set_xlabel("alignment time T [min]")
        ax.set_title(state, fontsize=11)
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("RMS heading error [arcmin]")
    handles, labels = axes[0].get_legend_handles_labels()
    leg.legend(handles, labels, loc="center", ncol=4, fontsize=8, frameon=False)
    return P.save(fig, path)


def _broken(t, err_deg):
    """Insert NaN where a wrapped angle jumps by more than 180 deg (no vertical lines in the plot)."""
    t = np.asarray(t, dtype=float)
    e = np.asarray(err_deg, dtype=float)
    jumps = np.flatnonzero(np.abs(np.diff(e)) > 180.0) + 1
    return np.insert(t, jumps, np.nan), np.insert(e, jumps, np.nan)


def _plot_curves(curves, path):
    from fogcompass.scenarios import _plotting as P

    n = len(curves)
    fig, axes = P.new_figure(n, 2, figsize=(12.0, 3.1 * n), sharex=True)
    axes = np.atleast_2d(axes)
    req = site.requirement(site.latitude()) / units.ARCMIN
    for row, (state, c) in zip(axes, curves.items()):
        t = c["times_s"] / 60.0
        ax = row[0]
        for key, label, color, ls in (("raw", "static raw (mean)", P.method_color("raw"), "-"),
                                      ("best", "static best (GLS)", P.method_color("best"), "--"),
                                      ("sway", "swaying-base method", "k", "-")):
            ax.plot(*_broken(t, c[key] / units.DEG), color=color, ls=ls, lw=1.6 if key == "sway" else 0.9, label=label)
        ax.set_ylim(-180, 180)
        ax.set_yticks([-180, -90, 0, 90, 180])
        ax.set_ylabel("heading error [deg]")
        ax.set_title(f"{state}: all methods [deg]", fontsize=10)
        ax.grid(alpha=0.3)
        if state == next(iter(curves)):
            ax.legend(fontsize=8, loc="upper right", ncol=1, title="(same styles in every panel)", title_fontsize=7)
        ax = row[1]
        if state == "static":
            ax.plot(t, c["best"] / units.ARCMIN, color=P.method_color("best"), lw=0.9, ls="--", label="static best (GLS)")
        ax.plot(t, c["sway"] / units.ARCMIN, color="k", lw=1.6, label="swaying-base method")
        ax.axhspan(-req, req, color="g", alpha=0.10, label=f"±{site.REQUIREMENT_AT_EQUATOR_DEG:g}° sec φ = ±{req:.2f}′")
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_ylim(-150, 150)
        ax.set_ylabel("heading error [arcmin]")
        ax.set_title(f"{state}: zoom [arcmin]", fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("alignment time T [min] (estimate from [0, T], every 1 s)")
    fig.suptitle("One imu500 record per sea state (model level, 100 Hz, mean heading 30°, random sway phases)",
                 fontsize=11)
    return P.save(fig, path)


# --- the scenario ------------------------------------------------------------------------------------
def run(ctx) -> ScenarioResult:
    prof = get_profile(site.NOISE_PROFILE)
    lat = site.latitude()
    t_list = T_QUICK_S if ctx.quick else T_S
    headings = HEADINGS_QUICK_DEG if ctx.quick else HEADINGS_DEG
    runs = ctx.n_seeds(10, 2)
    states = list(SEA_STATES)

    # (a) model-level sweep
    # common random numbers: run (h, r) has the same IMU noise and sway phases in every sea state
    tasks = [(ctx.task_seed(0, h, r), state, headings[h], t_list)
             for state in states for h in range(len(headings)) for r in range(runs)]
    outs = ctx.map(_sweep_task, tasks, label="moored_ship sweep")
    per = len(headings) * runs
    summary = {}
    for s_i, state in enumerate(states):
        chunk = outs[s_i * per:(s_i + 1) * per]
        st = np.array([o["static"] for o in chunk])
        flagged = np.array([o["flagged"] for o in chunk])
        sw = np.array([o["sway"] for o in chunk])
        sw0 = np.array([o["sway_initial"] for o in chunk])
        swp = np.array([o["sway_published"] for o in chunk])
        summary[state] = {
            "static": {m: [_stats(st[:, i, j]) for j in range(len(t_list))] for i, m in enumerate(METHODS)},
            "motion_flagged_fraction": {m: float(np.mean(flagged[:, i])) for i, m in enumerate(METHODS)},
            "sway": [_stats(sw[:, j]) for j in range(len(t_list))],
            "sway_initial": [_stats(sw0[:, j]) for j in range(len(t_list))],
            "sway_published": [_stats(swp[:, j]) for j in range(len(t_list))],
            "sway_residual_rms_m_s": [float(np.mean([o["sway_residual_rms"][j] for o in chunk]))
                                      for j in range(len(t_list))],
        }
    bound = np.sqrt(np.mean([heading_bound(prof, lat, math.radians(h), 0.0, 0.0, site.SAMPLE_RATE_HZ, t_list) ** 2
                             for h in headings], axis=0))
    white = prof.gyro[0].arw_deg_sqrt_h * units.DEG_PER_SQRT_H / (EARTH_RATE * math.cos(lat) * np.sqrt(np.asarray(t_list)))

    # error-vs-time curves for the figure (model level, one record per sea state)
    c_states = ("static", "light", "moderate")
    ctasks = [(ctx.task_seed(90, i), st, FMU_HEADING_DEG, max(t_list)) for i, st in enumerate(c_states)]
    curves = dict(zip(c_states, ctx.map(_curve_task, ctasks, label="moored_ship curves")))

    # (b) FMU chain, static methods
    fmu_dir = str(ctx.fmus())
    fmu_seeds = ctx.n_seeds(3, 1) if ctx.seeds is None else min(ctx.seeds, 3)
    fmu_t = (t_list[0],) if ctx.quick else t_list
    ftasks = [(fmu_dir, st, 200 + s, t) for st in FMU_STATES for s in range(fmu_seeds) for t in fmu_t]
    fmu = ctx.map(_fmu_static_task, ftasks, label="moored_ship FMU chain")

    # (c) chain step study
    steps = STUDY_STEPS_QUICK_S if ctx.quick else STUDY_STEPS_S
    stasks = [(fmu_dir, "ideal", 0, step, t_list, STUDY_STATE) for step in steps]
    if not ctx.quick:
        stasks.append((fmu_dir, site.NOISE_PROFILE, 300, 0.01, t_list, STUDY_STATE))
    study = ctx.map(_study_task, stasks, label="moored_ship chain steps")

    figs = [_plot_rms(summary, t_list, bound, ctx.out_dir / "moored_ship_rms.png"),
            _plot_curves(curves, ctx.out_dir / "moored_ship_error_vs_time.png")]

    results = {
        "setup": {"profile": site.NOISE_PROFILE, "sample_rate_hz": site.SAMPLE_RATE_HZ, "latitude_deg": site.LATITUDE_DEG,
                  "sea_states": {k: {"amplitude_deg": v[0], "period_s": v[1], "heave_m_s": v[2], "surge_m_s": v[3]}
                                 for k, v in SEA_STATES.items()},
                  "durations_s": list(t_list), "headings_deg": list(headings), "seeds_per_heading": runs,
                  "runs_per_state": per, "fmu_step_s": FMU_STEP_S, "fmu_seeds": fmu_seeds,
                  "white_noise_factor": WHITE_NOISE_FACTOR},
        "model_level": summary,
        "static_gls_bound_arcmin": bound / units.ARCMIN,
        "white_limit_arcmin": white / units.ARCMIN,
        "fmu_chain": fmu,
        "chain_step_study": study,
    }
    tables = {}
    rows = {"state_code": [], "duration_s": [], "method_code": [], "mean_arcmin": [], "rms_arcmin": [],
            "p95_arcmin": [], "max_arcmin": [], "static_gls_bound_arcmin": []}
    for s_i, state in enumerate(states):
        for j, t in enumerate(t_list):
            for i, m in enumerate(METHODS + ("swaying_base", "swaying_base_no_offset")):
                st = (summary[state]["sway"][j] if m == "swaying_base" else
                      summary[state]["sway_published"][j] if m == "swaying_base_no_offset" else summary[state]["static"][m][j])
                rows["state_code"].append(s_i)
                rows["duration_s"].append(t)
                rows["method_code"].append(i)
                for k in ("mean_arcmin", "rms_arcmin", "p95_arcmin", "max_arcmin"):
                    rows[k].append(st[k])
                rows["static_gls_bound_arcmin"].append(bound[j] / units.ARCMIN)
    tables["model_level_errors"] = rows
    frows = {"state_code": [], "seed": [], "duration_s": [], "method_code": [], "error_arcmin": [],
             "sigma_arcmin": [], "static_flag": [], "aligned_flag": []}
    for f in fmu:
        for i, m in enumerate(METHODS):
            frows["state_code"].append(states.index(f["state"]))
            frows["seed"].append(f["seed"])
            frows["duration_s"].append(f["T_s"])
            frows["method_code"].append(i)
            frows["error_arcmin"].append(f[m]["error_arcmin"])
            frows["sigma_arcmin"].append(f[m]["sigma_arcmin"])
            frows["static_flag"].append(float(f[m]["static"]))
            frows["aligned_flag"].append(float(f[m]["aligned"]))
    tables["fmu_chain"] = frows
    srows = {"step_s": [], "noise_free": [], "duration_s": [], "raw_fmu_arcmin": [], "raw_model_arcmin": [],
             "sway_fmu_arcmin": [], "sway_model_arcmin": []}
    for s in study:
        for j, t in enumerate(t_list):
            srows["step_s"].append(s["step_s"])
            srows["noise_free"].append(1.0 if s["profile"] == "ideal" else 0.0)
            srows["duration_s"].append(t)
            for k in ("raw_fmu_arcmin", "raw_model_arcmin", "sway_fmu_arcmin", "sway_model_arcmin"):
                srows[k].append(s[k][j])
    tables["chain_step_study"] = srows
    report = _report(summary, t_list, headings, runs, bound, white, fmu, study, fmu_seeds)
    return ScenarioResult(results, tables, figs, report)


def _report(summary, t_list, headings, runs, bound, white, fmu, study, fmu_seeds) -> str:
    from fogcompass.scenarios._plotting import markdown_table

    req = site.requirement(site.latitude()) / units.ARCMIN
    tt = ", ".join(f"{t / 60:g}" for t in t_list)
    lines = [
        "## What was done",
        "",
        "The paper's conclusion names gyrocompassing 'in dynamic conditions' as the next phase. Here the imu500 "
        f"(the paper's noise, 100 Hz, {site.LATITUDE_DEG}° N) sits on a moored ship. Sea states (illustrative, not measured; "
        "'light' is the Platform FMU's default sway):",
        "",
        markdown_table(["sea state", "roll [deg / s]", "pitch [deg / s]", "yaw [deg / s]", "heave, surge [m / s]"],
                       [[k, f"{v[0][0]:g} / {v[1][0]:g}", f"{v[0][1]:g} / {v[1][1]:g}", f"{v[0][2]:g} / {v[1][2]:g}",
                         "—" if v[2] is None else f"{v[2][0]:g} / {v[2][1]:g}, {v[3][0]:g} / {v[3][1]:g}"]
                        for k, v in SEA_STATES.items()]),
        "",
        "Sinusoidal roll, pitch and yaw about the mean attitude (level, mean heading ψ₀) with periods of seconds; "
        "the IMU at the centre of rotation (no lever-arm accelerations); heave and surge neglected except in "
        "the last state (model level only: the Platform FMU has no linear motion).",
        "",
        "**The swaying-base method** (`fogcompass.model.swaying`): inertial-frame coarse alignment with gravity in "
        "inertial space as the reference (Gu, El-Sheimy, Hassan, Syed, IEEE/ION PLANS 2008; the two-vector form "
        "Qin, Yan, Gu, Zheng 2005; many integrated vectors as in Wu & Pan, IEEE TAES 49(2) 2013). "
        "C_bⁿ(t) = C_i0ⁿ(t) C_b0^i0 C_b^b0(t): the attitude change relative to the initial body frame b0 is "
        "integrated from the gyros (quaternion, two-sample coning correction), specific force is projected into "
        "b0 and integrated to velocity-like vectors (rotation and sculling compensation), compared every 1 s with "
        "the closed-form integral of gravity rotating with the Earth in the initial NED frame i0, and Wahba's "
        "problem over all vectors is solved by SVD (Markley 1988) for C_b0^i0; the heading reported is that at the "
        "end of the window. One extension of the published method (default, `velocity_offset=True`): the base's "
        "unknown velocity at t = 0 (heave/surge) is estimated as a constant offset of the vectors (mean removal "
        "before the SVD, the Kabsch form); the published form without it is shown beside. Error model "
        "(linearised, level): a constant east gyro bias gives −ε_E/(U cos φ) as in static gyrocompassing; white "
        f"gyro noise gives {WHITE_NOISE_FACTOR:.3f} × N/(U cos φ √T) ({WHITE_NOISE_FACTOR_NO_OFFSET:.3f} × without "
        "the offset; joint least-squares fit of tilt, heading and offset to the integrated attitude random walk, "
        "vectors uniform on [0, T]); an east accelerometer bias gives a_E tan φ / g; oscillating linear "
        "accelerations leave a bounded velocity error whose effect falls as 1/T² (without the offset the initial "
        "velocity adds a constant one); sway-rate × scale-factor/misalignment rectification and lever arms are "
        "not modelled.",
        "",
        f"*(a) Many-seed sweep, model level*: per sea state {len(headings)} mean headings × {runs} seeds = "
        f"{len(headings) * runs} runs, each with random sway (and heave/surge) phases, the same noise and phases "
        "in every sea state (common random numbers, so the states differ by the motion only); 100 Hz samples at mid-interval "
        "times (the mean over each sample interval). The static methods are scored against the mean heading ψ₀ "
        "(they estimate a constant; the yaw amplitude is ≤ 1°), the swaying-base method against the true heading "
        "at the end of the window. Bound: the static GLS bound of the noise model (no motion), the reference "
        f"for any method; the white limit N/(U cos φ √T) is {', '.join(f'{v / units.ARCMIN:.2f}' for v in white)}′ "
        f"at T = {tt} min. RMS [arcmin] (mean, p95, max in `model_level_errors.csv`):",
        "",
    ]
    header = ["sea state", "T [min]"] + [f"static {m}" for m in METHODS] + ["swaying-base", "swaying-base, no offset",
                                                                           "static GLS bound",
                                                                           "motion flagged (static methods)"]
    rows = []
    for state, s in summary.items():
        for j, t in enumerate(t_list):
            flag = s["motion_flagged_fraction"]
            rows.append([state, f"{t / 60:g}"] + [s["static"][m][j]["rms_arcmin"] for m in METHODS]
                        + [s["sway"][j]["rms_arcmin"], s["sway_published"][j]["rms_arcmin"], bound[j] / units.ARCMIN,
                           f"{100 * min(flag.values()):.0f}–{100 * max(flag.values()):.0f} %"])
    lines += [markdown_table(header, rows), ""]
    st0 = summary["static"]
    lines += [
        "Swaying-base method in detail (mean / RMS / p95 / max [arcmin]) and its ratio to the static GLS bound:",
        "",
        markdown_table(["sea state", "T [min]", "mean", "RMS", "p95", "max", "RMS / static GLS bound",
                        "initial heading RMS [arcmin]", "Wahba residual rms [m/s]"],
                       [[state, f"{t / 60:g}", s["sway"][j]["mean_arcmin"], s["sway"][j]["rms_arcmin"],
                         s["sway"][j]["p95_arcmin"], s["sway"][j]["max_arcmin"],
                         f"{s['sway'][j]['rms_arcmin'] / (bound[j] / units.ARCMIN):.2f}",
                         s["sway_initial"][j]["rms_arcmin"], f"{s['sway_residual_rms_m_s'][j]:.3g}"]
                        for state, s in summary.items() for j, t in enumerate(t_list)]),
        "",
    ]
    # FMU chain: one row per (sea state, T), the seeds' errors side by side
    frows = []
    for state in FMU_STATES:
        for t in sorted({f["T_s"] for f in fmu}):
            runs_ = [f for f in fmu if f["state"] == state and f["T_s"] == t]
            if not runs_:
                continue
            cells = [" / ".join(f"{f[m]['error_arcmin']:.0f}" for f in runs_) for m in METHODS]
            sig = " / ".join(f"{f['raw']['sigma_arcmin']:.0f}" for f in runs_)
            moving = sum(1 for f in runs_ for m in METHODS if not f[m]["static"])
            aligned = sum(1 for f in runs_ for m in METHODS if f[m]["aligned"])
            frows.append([state, f"{t / 60:g}"] + cells + [sig, f"{moving} of {len(runs_) * len(METHODS)}",
                                                            f"{aligned} of {len(runs_) * len(METHODS)}"])
    lines += [
        "## FMU chain (static methods)",
        "",
        f"Platform (mode sway, the sea state's amplitudes and periods, phases 0, mean heading {FMU_HEADING_DEG:g}°) → "
        f"FogImu (imu500, 100 Hz) → four Gyrocompass instances (raw, okf, swakf, best; prior imu500) on the same "
        f"IMU outputs, through `fogcompass.fmu.cosim` at a {FMU_STEP_S:g} s communication step (the Gyrocompass then "
        "runs on 0.1-s means at 10 Hz; why not 1 s: see the step study below). One run per T; each Gyrocompass "
        "updates at its first estimate (4 steps) and then exactly at T (`update_interval_s` = T − 0.4 s). "
        f"{fmu_seeds} seed(s) per sea state (IMU seeds {', '.join(str(200 + k) for k in range(fmu_seeds))}, errors "
        "listed in that order); the sway phases are fixed (0) in the FMU, so these are single realisations of the "
        "motion — the statistics are the model-level sweep above. 'moving' counts the Gyrocompass `static` output "
        "false, 'aligned' its `aligned` output true, over seeds × methods.",
        "",
        markdown_table(["sea state", "T [min]"] + [f"{m} error [arcmin]" for m in METHODS]
                       + ["raw reported σ [arcmin]", "moving", "aligned"], frows),
        "",
    ]
    # step study
    srows = []
    for st_ in study:
        for j, t in enumerate(t_list):
            srows.append(["noise-free" if st_["profile"] == "ideal" else f"imu500 seed {st_['seed']}",
                          f"{st_['step_s']:g}", f"{t / 60:g}", st_["raw_fmu_arcmin"][j], st_["raw_model_arcmin"][j],
                          st_["sway_fmu_arcmin"][j], st_["sway_model_arcmin"][j]])
    ideal = {st_["step_s"]: st_ for st_ in study if st_["profile"] == "ideal"}
    coarse = max(ideal)
    lines += [
        "## Chain step study",
        "",
        f"Platform ({STUDY_STATE}, phases 0, heading {FMU_HEADING_DEG:g}°) → FogImu recorded at several communication "
        "steps; the static mean (atan2 of the levelled mean gyro, = the Gyrocompass's `raw`) and the swaying-base "
        "method on the recorded step means, beside the same two on the model's full-rate 100 Hz samples of the "
        "same motion and seed (model twin). Errors [arcmin]:",
        "",
        markdown_table(["IMU", "step [s]", "T [min]", "static mean, FMU", "static mean, model twin",
                        "swaying-base, FMU means", "swaying-base, model twin"], srows),
        "",
        "FogImu interpolates its attitude and body-rate inputs linearly across each communication step (and "
        "its first step holds the inputs of t = 1 step), so with a step that is not small against the sway "
        "periods the gyro's integrated rate and the attitude that drives the Earth-rate and gravity projection "
        f"disagree: at a {coarse:g} s step the chain's static mean differs from the full-rate model by "
        f"{max(abs(a - b) for a, b in zip(ideal[coarse]['raw_fmu_arcmin'], ideal[coarse]['raw_model_arcmin'])):.0f}′, "
        f"and the swaying-base method on {coarse:g}-s means is off by up to "
        f"{max(abs(v) for v in ideal[coarse]['sway_fmu_arcmin']):.1f}′ even without noise (its velocity offset absorbs "
        "most of the inconsistency). At 0.1 s both agree with the model to a fraction of an arcminute, and at the "
        "sample period (0.01 s: FogImu outputs each sample) the chain reproduces the full-rate model, noise "
        "included.",
        "",
        "## Findings",
        "",
    ]
    light, mod = summary["light"], summary["moderate"]
    j = len(t_list) - 1
    mod_raw = ", ".join(f"{x['rms_arcmin']:.0f}" for x in mod["static"]["raw"])
    stat_raw = ", ".join(f"{x['rms_arcmin']:.1f}" for x in st0["static"]["raw"])
    lines.append(
        f"- The static methods fail on a swaying base: RMS error of the raw mean {mod_raw}′ (moderate) against "
        f"{stat_raw}′ on a static base at T = {tt} min; every static method is in the degrees. The mean body rate "
        "over T is the net attitude change divided by T (up to 2A/T: 24 deg/h for 2° over 10 min, against the "
        "14 deg/h horizontal Earth rate), so the error swings with the sway phase at the window's end (figure "
        "`moored_ship_error_vs_time.png`) and decays only as 1/T. The OKF and SWAKF do not help (they estimate the "
        "same constant).")
    notes = []
    for state in ("light", "moderate"):
        per = SEA_STATES[state][1]
        for k, t in enumerate(t_list):
            if _whole_periods(per, t):
                notes.append(f"{state} at T = {t / 60:g} min (raw RMS {summary[state]['static']['raw'][k]['rms_arcmin']:.1f}′)")
    swakf_note = [state for state in ("light", "moderate") if _whole_periods(SEA_STATES[state][1], 120.0)]
    if notes or swakf_note:
        parts = []
        if notes:
            parts.append("the raw mean is unaffected for " + "; ".join(notes))
        if swakf_note:
            parts.append("the SWAKF, which freezes its output at N_start = 120 s, has a smaller error in the "
                         + ", ".join(swakf_note) + " state because 120 s is a whole number of those periods")
        lines.append(
            "- Coincidences of the illustrative periods, not robustness: over a window that is a whole number of "
            "every sway period the net attitude change is zero, so " + "; and ".join(parts)
            + ". A second earlier or later the error is degrees again (see the error-vs-time figure); a real sea "
            "has a spectrum, not three lines.")
    lines.append(
        f"- The motion detector on the 100 Hz samples flags every swaying run "
        f"({100 * min(light['motion_flagged_fraction'].values()):.0f} % light, "
        f"{100 * min(mod['motion_flagged_fraction'].values()):.0f} % moderate) and no static run "
        f"({100 * max(st0['motion_flagged_fraction'].values()):.0f} %). " + _fmu_flag_sentence(fmu)
        + " Its data-based σ is also degrees under sway, so `aligned` stays false either way.")
    cost = [st0["sway"][k]["rms_arcmin"] / st0["static"]["best"][k]["rms_arcmin"] for k in range(len(t_list))]
    lines.append(
        f"- The swaying-base method recovers the heading: RMS {light['sway'][j]['rms_arcmin']:.1f}′ (light) and "
        f"{mod['sway'][j]['rms_arcmin']:.1f}′ (moderate) at {t_list[j] / 60:g} min, the same as on a static base "
        f"({st0['sway'][j]['rms_arcmin']:.1f}′; same noise, so the difference is the motion's effect) and "
        f"{st0['sway'][j]['rms_arcmin'] / (bound[j] / units.ARCMIN):.2f}× the static GLS bound "
        f"({bound[j] / units.ARCMIN:.1f}′). Against the best static estimate on a static base it costs "
        f"{', '.join(f'{100 * (c - 1):.0f}' for c in cost)} % at T = {tt} min (white-noise factor "
        f"{WHITE_NOISE_FACTOR:.3f}; imu500's flicker dominates, which both methods see alike). It is within "
        f"0.3° sec φ = {req:.2f}′ in RMS only when the static bound is (imu500's bias instability limits both).")
    if "moderate+heave" in summary:
        h = summary["moderate+heave"]
        with_heave = ", ".join(f"{x['rms_arcmin']:.1f}" for x in h["sway"])
        without = ", ".join(f"{x['rms_arcmin']:.1f}" for x in mod["sway"])
        published = ", ".join(f"{x['rms_arcmin']:.1f}" for x in h["sway_published"])
        lines.append(
            f"- Heave (1 m / 10 s) and surge (0.5 m / 12 s): with the velocity offset the swaying-base RMS is "
            f"{with_heave}′ at T = {tt} min against {without}′ without heave/surge — the linear motion costs nothing; "
            f"the published form (base assumed at rest at t = 0) gives {published}′: the surge's initial velocity "
            "(up to 0.26 m/s) against the east-going gravity drift g U cos φ T²/2 (11 m/s after 3 min) is a "
            "heading error that falls only as 1/T².")
    lines.append(
        "- The swaying-base method needs the full-rate gyro samples in principle: it integrates the attitude "
        "through the sway, and the FMU chain passes communication-step means. Measured (step study): exact at "
        "the sample period, a fraction of an arcminute at 0.1 s, a few arcminutes at 1 s for this sea state. "
        "The many-seed results are model level on the full-rate samples of the same noise model; the FMU chain "
        "at 0.01 s gives the same numbers for the same seed.")
    return "\n".join(lines)


def _whole_periods(periods, t, tol=1e-9) -> bool:
    """True when t is a whole number of every period (the net sway attitude change over [0, t] is zero)."""
    return all(abs(t / p - round(t / p)) < tol for p in periods)


def _fmu_flag_sentence(fmu) -> str:
    sway = [f for f in fmu if f["state"] != "static"]
    stat = [f for f in fmu if f["state"] == "static"]
    n_sway = sum(1 for f in sway for m in METHODS if not f[m]["static"])
    n_stat = sum(1 for f in stat for m in METHODS if not f[m]["static"])
    n_al = sum(1 for f in sway for m in METHODS if f[m]["aligned"])
    return (f"In the FMU chain (0.1-s means) the Gyrocompass reports motion in {n_sway} of {len(sway) * len(METHODS)} "
            f"swaying cases and in {n_stat} of {len(stat) * len(METHODS)} static ones, and declares `aligned` in "
            f"{n_al} swaying cases.")
