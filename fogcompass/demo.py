"""The main demo: rapid gyrocompass start-up through the FMU chain.

Builds the native FMUs (into ``build/fmu``, reused while their sources are unchanged:
:func:`fogcompass.fmu.cache.ensure_fmus`), runs Platform -> FogImu -> Gyrocompass for
10 minutes from power-on at the paper's test site (:mod:`fogcompass.model.site`: its
latitude, noise profile and sample rate, one sample per communication step, so every
estimator -- the paper's OKF/SWAKF included -- filters every sensor sample) once per
estimator of :mod:`fogcompass.model.estimators` on the same IMU noise (same seed), and
prints the true heading,
each estimate, its error and sigma every minute, the time to 'aligned', and
where the plot was written.  The chain runs and the plot are the FMU part of the
``rapid_startup`` scenario (the quick scenario's first case is this demo's run).

Then the rotating start-up: the same chain with the Platform's table turning the IMU
continuously (``table_mode = continuous``) and the Gyrocompass's ``indexed`` method, the first
FMU case of the ``rotation_startup`` scenario; it prints the heading, error and sigma every
30 s, the time to 'aligned' of both start-ups, and plots the two side by side.

Last the moored-ship start-up: the chain on the IMO A.424 / ISO 8728 dynamic test motion (5 deg / 6 s roll,
3 deg / 7.5 s pitch, 1 deg yaw sway, heave, surge, the IMU 2.3 m above the roll axis) at a 1 s step, the
static ``best`` beside ``auto`` (best until the motion test sees the sway, then the swaying method on the
FogImu's increments); it prints both every minute and plots their errors with the sigma bands.
"""

from __future__ import annotations

import math
from pathlib import Path

from fogcompass.model import estimators, site


def run_demo(output_dir: Path, seed: int = 2025, heading_deg: float = 30.0, duration_s: float = 600.0,
             rate_hz: float = site.SAMPLE_RATE_HZ, fmu_dir: Path = Path("build/fmu")) -> int:
    """Run the demo; returns the exit status (0).

    The chain runs and the plot are those of the ``rapid_startup`` scenario's FMU part
    (:func:`fogcompass.scenarios.rapid_startup.run_fmu_chains`, ``plot_chain_errors``).
    """
    from fogcompass.fmu.cache import ensure_fmus
    from fogcompass.scenarios.rapid_startup import plot_chain_errors, run_fmu_chains

    methods = estimators.names()
    output_dir = Path(output_dir)
    fmu_dir, binary, note = ensure_fmus(fmu_dir)
    print(f"fogcompass demo: FMU chain Platform -> FogImu -> Gyrocompass from {fmu_dir} ({binary} binary) {note}".rstrip())
    print(f"  {site.NOISE_PROFILE} profile, {rate_hz:g} Hz samples, one sample per {1.0 / rate_hz:g} s communication step, "
          f"{duration_s / 60:g} min from power-on, latitude {site.LATITUDE_DEG} deg, seed {seed}")
    (run,) = run_fmu_chains(fmu_dir, [(seed, heading_deg)], duration_s=duration_s, rate_hz=rate_hz, methods=methods)
    requirement = site.requirement_deg()
    print(f"  true heading {heading_deg:g} deg; requirement {site.REQUIREMENT_AT_EQUATOR_DEG:g} deg * sec(lat) = "
          f"{requirement:.4f} deg")
    print("  t [min] " + "".join(f"{m:>25}" for m in methods))
    for minute in range(1, int(duration_s // 60) + 1):
        cells = []
        for m in methods:
            h, err, s = run.at(m, 60.0 * minute)
            cells.append(f"{h:8.3f} {err:+7.3f} ± {s:.3f}")
        print(f"  {minute:7d} " + "".join(f"{c:>25}" for c in cells))
    print("  (estimate deg, error deg ± reported 1-sigma deg)")
    for m in methods:
        t = run.aligned_time_s[m]
        print(f"  {m:<6} time to 'aligned': " + ("not within the run" if math.isnan(t) else f"{t:g} s"))
    print(f"  the Gyrocompass runs on the sensor's sample clock: okf/swakf filter every {rate_hz:g} Hz sample, as the "
          "paper does; 'fogcompass evaluate' gives the statistics over many runs")
    path = plot_chain_errors([run], output_dir / "rapid_startup.png", site.LATITUDE_DEG)
    print(f"  plot: {path}")
    _rotating(fmu_dir, run, output_dir)
    _moored(fmu_dir, output_dir, seed, heading_deg, duration_s)
    return 0


#: the demo's moored ship: the IMO dynamic test motion (scenarios/imo_dynamic.py, motion imo_6s_5deg)
MOORED_SHIP = {"mode": "sway", "sway_roll_amplitude_deg": 5.0, "sway_roll_period_s": 6.0,
               "sway_pitch_amplitude_deg": 3.0, "sway_pitch_period_s": 7.5, "sway_yaw_amplitude_deg": 1.0,
               "sway_yaw_period_s": 20.0, "heave_amplitude_m": 0.5, "heave_period_s": 8.0, "surge_amplitude_m": 0.3,
               "surge_period_s": 12.0, "lever_arm_z_m": -2.3}


def _moored(fmu_dir, output_dir, seed, heading_deg, duration_s) -> None:
    """The moored-ship start-up: best and auto on the IMO dynamic test motion, 1 s steps."""
    import numpy as np

    from fogcompass.fmu.cosim import chain_spec, run_system

    print(f"fogcompass demo: moored-ship start-up, IMO dynamic test motion (roll 5 deg / 6 s, pitch 3 deg / 7.5 s, "
          f"yaw 1 deg / 20 s, heave 0.5 m, surge 0.3 m, IMU 2.3 m above the roll axis), 1 s communication step, "
          f"seed {seed}")
    runs = {}
    for method in ("best", "auto"):
        spec = chain_spec(fmu_dir, heading_deg=heading_deg, seed=seed, method=method, step=1.0, stop=duration_s,
                          platform=MOORED_SHIP)
        spec.records = [("platform", "heading_deg"), ("compass", "heading_deg"), ("compass", "heading_sigma_deg"),
                        ("compass", "aligned"), ("compass", "alignment_time_s"), ("compass", "static")]
        runs[method] = run_system(spec)
    print("  t [min]                       best (static)                auto (swaying once moving)")
    t = runs["best"].time
    err = {m: (r["compass.heading_deg"] - r["platform.heading_deg"] + 180.0) % 360.0 - 180.0 for m, r in runs.items()}
    for minute in range(1, int(duration_s // 60) + 1):
        i = int(np.argmin(np.abs(t - 60.0 * minute)))
        cells = []
        for m, r in runs.items():
            sig = r["compass.heading_sigma_deg"][i]
            cells.append(f"{r['compass.heading_deg'][i]:8.3f} {err[m][i]:+8.3f} ± "
                         + ("no estimate" if sig >= 180.0 else f"{sig:.3f}"))
        print(f"  {minute:7d} " + "".join(f"{c:>36}" for c in cells))
    print("  (estimate deg, error deg ± reported 1-sigma deg; true heading "
          f"{heading_deg:g} deg plus the 1 deg yaw sway)")
    for m, r in runs.items():
        a = r["compass.alignment_time_s"]
        when = a[a >= 0]
        print(f"  {m:<5} time to 'aligned': " + (f"{when[0]:g} s" if when.size else "not within the run")
              + f"; static (the method's model holds) at the end: {'yes' if r['compass.static'][-1] else 'no'}")
    path = _plot_moored(t, err, {m: r["compass.heading_sigma_deg"] for m, r in runs.items()},
                        {m: r["compass.alignment_time_s"] for m, r in runs.items()}, output_dir / "moored_ship.png")
    print(f"  plot: {path}")


def _plot_moored(t, err, sigma, align, path):
    import numpy as np

    from fogcompass.scenarios._plotting import new_figure, requirement_line, save

    fig, (top, bottom) = new_figure(2, 1, figsize=(9.0, 6.4), sharex=True)
    req = site.requirement_deg() * 60.0
    colors = {"best": "C0", "auto": "C3"}
    for m in ("best", "auto"):
        top.plot(t, err[m], color=colors[m], lw=1.1, label=f"{m}: error")
    top.set_ylabel("heading error [deg]")
    top.set_title("moored ship (IMO dynamic test motion), one run: the static best has no estimate (sigma 180) and "
                  "swings by tens of degrees", fontsize=9)
    top.legend(fontsize=7, loc="upper right")
    e = err["auto"] * 60.0
    s = np.where(sigma["auto"] >= 180.0, np.nan, sigma["auto"] * 60.0)
    bottom.plot(t, e, color=colors["auto"], lw=1.2, label="auto: error")
    bottom.fill_between(t, -s, s, color=colors["auto"], alpha=0.2, lw=0, label="auto: ±1 sigma (gap: no estimate)")
    a = align["auto"][align["auto"] >= 0]
    if a.size:
        bottom.axvline(a[0], color=colors["auto"], ls="--", lw=0.9, label=f"auto: aligned from {a[0]:g} s")
    requirement_line(bottom, req, f"±requirement {req:.1f}'")
    requirement_line(bottom, -req)
    bottom.set_ylim(-4 * req, 4 * req)
    bottom.set_xlabel("time after power-on [s]")
    bottom.set_ylabel("heading error [arcmin]")
    bottom.set_title("auto: best while the motion test cannot tell, then the swaying method on the increments",
                     fontsize=9)
    bottom.legend(fontsize=7, loc="upper right", ncol=2)
    return save(fig, path)
def _rotating(fmu_dir, static_run, output_dir) -> None:
    """The rotating start-up (the rotation_startup scenario's first FMU case) beside the static best."""
    import numpy as np

    from fogcompass.scenarios import rotation_startup as rot

    res = rot.run_demo_chain(fmu_dir)
    print(f"fogcompass demo: rotating start-up, {res['title']} (Platform table_mode, Gyrocompass method indexed), "
          f"{res['profile']} profile, seed {res['seed']}, {rot.FMU_STEP_S:g} s communication step")
    print(f"  true vehicle heading {rot.FMU_HEADING_DEG:g} deg (the table's zero mark)")
    print("  t [s]   heading [deg]   error [deg]   sigma [deg]")
    t = np.asarray(res["time_s"])
    for target in np.arange(30.0, t[-1] + 1e-9, 30.0):
        i = int(np.argmin(np.abs(t - target)))
        err = res["error_arcmin"][i] / 60.0
        print(f"  {t[i]:5.0f}   {(rot.FMU_HEADING_DEG + err) % 360.0:13.3f}   {err:+11.3f}   "
              f"{res['sigma_arcmin'][i] / 60.0:11.3f}")
    static_t = static_run.aligned_time_s["best"]
    rot_t = res["fmu_alignment_time_s"]
    print("  time to 'aligned' (sigma <= requirement): static best "
          + ("not within the run" if math.isnan(static_t) else f"{static_t:g} s")
          + ", rotating table indexed " + ("not within the run" if rot_t < 0 else f"{rot_t:g} s"))
    path = rot.plot_demo(static_run.times_s, static_run.error_deg("best") * 60.0, static_run.sigma_deg["best"] * 60.0,
                         res, output_dir / "rotation_startup.png", static_aligned_s=static_t)
    print(f"  plot: {path}")
