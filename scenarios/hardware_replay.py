"""Scenario ``hardware_replay``: the turntable fed through the hardware adapter's replay source.

For each turntable position a static IMU stream is written as serial frames
(``kvh1750-a``: float32 delta angles and g, CRC-32/MPEG-2, sequence counter) into a
lossless recording (``fogcompass record`` format), from the same noise model, seed
and sample rate the simulated FogImu uses.  The recording is then played through
the FogImu FMU with ``source = replay:<file>?rate=<Hz>`` -> Gyrocompass FMU, and the
same chain is run with ``source = simulated`` and the same seed.  The two must
agree to the float32 quantisation of the frame fields.  Positions 10 deg apart,
3-minute windows from power-on (independent power-ons, as in ``turntable_36``),
the paper's test site (:mod:`fogcompass.model.site`), imu500 noise, method ``best`` (atan2).

The frames are written as the emulator (``fogcompass emulate``) writes them --
the same :class:`~fogcompass.model.noise.ImuModel` stream, delta angle = rate /
frame rate -- but into a file without real-time pacing, so the scenario does not
take 36 x 3 minutes of wall time; the live pseudo-terminal path (emulator ->
serial reader -> FogImu) is exercised by ``tests/test_hw_fmu.py``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from fogcompass.model import site
from fogcompass.model.angles import wrap_deg
from fogcompass.scenarios.runner import ScenarioResult

NAME = "hardware_replay"
TITLE = "Hardware replay: the turntable through recorded serial frames, against the simulated source"
DESCRIPTION = ("36 positions written as kvh1750-a frames into recordings, replayed through FogImu (source replay:) "
               "-> Gyrocompass, compared with the simulated source for the same seed")

#: the frame profile of the recorded serial frames (:mod:`fogcompass.hw.profiles`)
PROFILE = "kvh1750-a"


def write_recording(path: Path, heading_deg: float, seed: int, duration_s: float,
                    rate_hz: float = site.SAMPLE_RATE_HZ, noise_profile: str = site.NOISE_PROFILE,
                    latitude_deg: float = site.LATITUDE_DEG, chunk: int = 64) -> dict:
    """Frames of a static IMU (the emulator's stream) into a recording; returns counts."""
    from fogcompass.hw.profiles import encode_frame, load_profile
    from fogcompass.hw.recorder import Recorder
    from fogcompass.model.earth import ideal_imu
    from fogcompass.model.noise import ImuModel, get_profile

    profile = load_profile(PROFILE)
    n = int(round(duration_s * rate_hz))
    truth = ideal_imu(math.radians(latitude_deg), 0.0, 0.0, math.radians(heading_deg))
    model = ImuModel(get_profile(noise_profile), rate_hz, int(seed))
    rec = model.generate(np.tile(truth.gyro, (n, 1)), np.tile(truth.accel, (n, 1)))
    gyro = rec.gyro / rate_hz if profile.gyro_is_delta else rec.gyro
    accel = rec.accel / rate_hz if profile.accel_is_delta else rec.accel
    t0 = 1.7e9
    with Recorder(path, PROFILE, start_time=t0, metadata={"generator": "fogcompass scenario hardware_replay",
                                                          "rate_hz": rate_hz, "seed": int(seed),
                                                          "heading_deg": heading_deg}) as out:
        for start in range(0, n, chunk):
            data = b"".join(encode_frame(profile, gyro[k], accel[k], sequence=k) for k in range(start, min(n, start + chunk)))
            out.write(t0 + (start + chunk) / rate_hz, data)
    return {"frames": n, "bytes": n * profile.length}


def _position_task(args):
    fmu_dir, out_dir, k, heading, seed, duration, method = args
    from fogcompass.fmu.cosim import chain_spec, run_system

    path = Path(out_dir) / "recordings" / f"position_{k:02d}.fcrec"
    counts = write_recording(path, heading, seed, duration)
    records = [("compass", "heading_deg"), ("compass", "heading_sigma_deg"), ("imu", "sensor_ok"),
               ("imu", "frames_dropped"), ("imu", "samples_in_step")]
    common = dict(heading_deg=heading, seed=seed, sample_rate_hz=site.SAMPLE_RATE_HZ, method=method, step=1.0,
                  stop=duration, latitude_deg=site.LATITUDE_DEG, records=records)
    sim = run_system(chain_spec(fmu_dir, **common))
    rep = run_system(chain_spec(fmu_dir, imu={"source": f"replay:{path}?rate={site.SAMPLE_RATE_HZ:g}"}, **common))
    return {
        "position": k, "heading_deg": heading, "seed": seed,
        "simulated_deg": float(sim["compass.heading_deg"][-1]), "replay_deg": float(rep["compass.heading_deg"][-1]),
        "sigma_deg": float(sim["compass.heading_sigma_deg"][-1]),
        "replay_sensor_ok": bool(np.all(rep["imu.sensor_ok"][1:] == 1)),
        "replay_frames_dropped": int(rep["imu.frames_dropped"][-1]),
        "replay_samples": int(np.sum(rep["imu.samples_in_step"])), "frames_written": counts["frames"],
    }


def run(ctx) -> ScenarioResult:
    from fogcompass.scenarios import _plotting as P

    n_pos = 6 if ctx.quick else 36
    step = 360.0 / n_pos
    duration = 60.0 if ctx.quick else 180.0
    method = "best"
    fmu_dir = ctx.fmus(python=True)  # the replay source needs the Python build
    tasks = [(str(fmu_dir), str(ctx.out_dir), k, k * step, 1000 * (ctx.seed + 1) + k, duration, method)
             for k in range(n_pos)]
    rows = ctx.map(_position_task, tasks, label="positions")
    heading = np.array([r["heading_deg"] for r in rows])
    sim = np.array([r["simulated_deg"] for r in rows])
    rep = np.array([r["replay_deg"] for r in rows])
    sigma = np.array([r["sigma_deg"] for r in rows])
    diff = wrap_deg(rep - sim)
    rel_sim = wrap_deg((sim - sim[0]) - (heading - heading[0]))
    rel_rep = wrap_deg((rep - rep[0]) - (heading - heading[0]))
    max_rel_sim = float(np.max(np.abs(rel_sim[1:]))) * 60.0
    max_rel_rep = float(np.max(np.abs(rel_rep[1:]))) * 60.0
    dropped = int(sum(r["replay_frames_dropped"] for r in rows))
    all_ok = all(r["replay_sensor_ok"] for r in rows)
    samples_ok = all(r["replay_samples"] == r["frames_written"] for r in rows)

    fig, axes = P.new_figure(1, 2, (13, 4.8))
    ax = axes[0]
    ax.plot(heading, wrap_deg(sim - heading) * 60.0, "o-", label="simulated source", color="C0")
    ax.plot(heading, wrap_deg(rep - heading) * 60.0, "x--", label="replay source (recorded frames)", color="C3")
    ax.fill_between(heading, -sigma * 60.0, sigma * 60.0, color="C0", alpha=0.12, label="±1σ reported")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("true heading [deg]")
    ax.set_ylabel("heading error [arcmin]")
    ax.set_title(f"{n_pos} positions, {duration:g} s after power-on, method {method}")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[1]
    ax.semilogy(heading, np.maximum(np.abs(diff) * 3600.0, 1e-9), "s-", color="C2")
    ax.set_xlabel("true heading [deg]")
    ax.set_ylabel("|replay - simulated| [arcsec]")
    ax.set_title("difference between the two sources (float32 frame fields)")
    ax.grid(alpha=0.3, which="both")
    fig_path = P.save(fig, ctx.out_dir / "replay_vs_simulated.png")

    results = {
        "positions": n_pos, "duration_s": duration, "rate_hz": site.SAMPLE_RATE_HZ, "frame_profile": PROFILE,
        "method": method,
        "max_abs_difference_deg": float(np.max(np.abs(diff))),
        "max_relative_error_simulated_arcmin": max_rel_sim, "max_relative_error_replay_arcmin": max_rel_rep,
        "frames_dropped": dropped, "sensor_ok_everywhere": all_ok, "every_frame_used": samples_ok,
        "paper_max_error_arcmin": ctx.paper["fig7_max_azimuth_error_arcmin_at_3_min"],
        "rows": rows,
    }
    table = {
        "position": [r["position"] for r in rows], "true_heading_deg": heading.tolist(),
        "simulated_heading_deg": sim.tolist(), "replay_heading_deg": rep.tolist(),
        "difference_arcsec": (diff * 3600.0).tolist(), "sigma_deg": sigma.tolist(),
        "frames_dropped": [r["replay_frames_dropped"] for r in rows],
    }
    paper = ctx.paper["fig7_max_azimuth_error_arcmin_at_3_min"]
    report = f"""
## What was run

{n_pos} turntable positions {step:g} deg apart, each a separate power-on with its own seed; {duration:g} s of
{site.NOISE_PROFILE} data at {site.SAMPLE_RATE_HZ:g} Hz, {site.LATITUDE_DEG} deg N.  For each position the IMU stream was written as `{PROFILE}`
frames into a recording (`recordings/position_KK.fcrec`, the `fogcompass record` format) and played through
Platform -> FogImu (`source = replay:<file>?rate={site.SAMPLE_RATE_HZ:g}`) -> Gyrocompass (method `{method}`, atan2,
1 s communication step); the same chain ran with `source = simulated` and the same seed.

## Result

| quantity | value |
|---|---|
| largest replay - simulated heading difference | {np.max(np.abs(diff)) * 3600.0:.3g} arcsec |
| frames dropped (all recordings) | {dropped} |
| sensor_ok at every step | {all_ok} |
| every recorded frame used | {samples_ok} |
| max relative error over the positions, simulated source | {max_rel_sim:.2f} arcmin |
| max relative error over the positions, replay source | {max_rel_rep:.2f} arcmin |
| paper, Fig. 7 (raw / OKF / SWAKF) | {paper['raw_average']} / {paper['okf']} / {paper['swakf']} arcmin |

The replayed frames give the simulated result: the only difference is the float32 storage of the delta angles
and specific forces in the frames.  One seed is one draw of the max-error statistic; `turntable_36` gives its
distribution over seeds and the bound.
"""
    return ScenarioResult(results, {"replay_vs_simulated": table}, [fig_path], report)
