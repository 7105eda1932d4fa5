"""Real-time factor of the Platform -> FogImu -> Gyrocompass chain at the IMU rate, both binaries.

One sample per communication step (step = 1 / sample rate), static imu500 alignment, method best:

1. the native FMUs in the C master (``fogcompass.fmu.native.host``), 100 Hz and 1 kHz: the wall
   time of the step loop, and in separate runs the wall time of each FMU's doStep calls (two clock
   reads per call, ~40 ns, included); the median of three runs each;
2. the native FMUs in the fogcompass fmpy master (``fogcompass cosim``) at a 0.01 s step, with the
   master's own share of the wall time (everything outside the FMUs' doStep calls);
3. the Python build (pythonfmu slaves behind the fogcompass shim) in the same fmpy master at 0.01 s.

4. the moving-base methods (swaying, auto) against best on the moored-ship chain in the C master, 100 Hz, one
   sample per step: wall time per step and the Gyrocompass's doStep.

Targets (issue "Native FMUs"): C master >= 10,000x real time at 100 Hz and >= 1,000x at 1 kHz;
FogImu and Gyrocompass (best) doStep <= 1 us for one sample; fmpy master >= 200x at 0.01 s.  Issue 22: the
chain with the swaying method within 2x best per step.

Prints, last line: ``bench_cosim: native_rtf_100hz_c=... native_rtf_1khz_c=... native_rtf_100hz_fmpy=...
pythonfmu_rtf_100hz_fmpy=... ratio_fmpy=... fogimu_us=... gyrocompass_us=... platform_us=...
fmpy_master_share=... swaying_step_us=... best_sway_step_us=... swaying_over_best=... auto_over_best=...
gyrocompass_swaying_us=... simulated_s=...`` (rtf = simulated time / wall time of the step loop).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

#: C-master runs per configuration (the median is reported)
REPEATS = 3


def _c_master(host, fmu_dir, rate, stop, tmp, timing, method="best", platform=None):
    from fogcompass.fmu.cosim import chain_spec
    from fogcompass.fmu.native.host import host_script

    spec = chain_spec(fmu_dir, sample_rate_hz=rate, step=1.0 / rate, stop=stop, seed=1, method=method,
                      platform=platform)
    spec.records = [("compass", "heading_deg"), ("compass", "heading_sigma_deg")]
    script = Path(tmp) / f"chain_{int(rate)}_{timing}_{method}.txt"
    script.write_text(host_script(spec, Path(tmp) / f"x{int(rate)}{timing}{method}", timing=timing),
                      encoding="utf-8")
    proc = subprocess.run([str(host), str(script)], capture_output=True, text=True, env={}, timeout=3600)
    if proc.returncode != 0:
        raise RuntimeError(f"C master failed ({proc.returncode}): {proc.stderr[-2000:]}")
    loop, steps, per = None, None, {}
    heading = None
    for ln in proc.stdout.splitlines():
        w = ln.split()
        if w[0] == "TIMING":
            loop, steps = float(w[1]), int(w[2])
        elif w[0] == "TIMING_FMU":
            per[w[1]] = float(w[2])
        elif w[0] == "RESULT" and w[1] == "compass.heading_deg":
            heading = float(w[2])
    return loop, steps, per, heading


def _fmpy_master(fmu_dir, rate, step, stop):
    from fogcompass.fmu.cosim import chain_spec, run_system

    spec = chain_spec(fmu_dir, sample_rate_hz=rate, step=step, stop=stop, seed=1, method="best")
    res = run_system(spec, timing=True)
    return res.loop_seconds, res.step_seconds, float(res["compass.heading_deg"][-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter runs (under a minute in all)")
    args = ap.parse_args(argv)
    c_stop = 120.0 if args.quick else 3600.0
    fmpy_stop = 60.0 if args.quick else 600.0
    py_stop = 10.0 if args.quick else 60.0
    from fogcompass.fmu.build import build_fmus
    from fogcompass.fmu.native.host import compile_host

    names = ("Platform", "FogImu", "Gyrocompass")
    with tempfile.TemporaryDirectory() as tmp:
        nat = Path(tmp) / "native"
        py = Path(tmp) / "shim"
        build_fmus(nat, names=names, binary="native", platforms="host")
        build_fmus(py, names=names, binary="shim")
        host = compile_host(Path(tmp) / "host")
        out = {}
        _c_master(host, nat, 100.0, 10.0, tmp, "loop")  # warm-up (page cache, CPU clock)
        for rate in (100.0, 1000.0):
            runs = [_c_master(host, nat, rate, c_stop, tmp, "loop") for _ in range(REPEATS)]
            loop = float(np.median([r[0] for r in runs]))
            heading = runs[0][3]
            timed = [_c_master(host, nat, rate, c_stop, tmp, "fmu") for _ in range(REPEATS)]
            per = {k: float(np.median([r[2][k] / r[1] for r in timed])) * 1e6 for k in timed[0][2]}
            out[rate] = (c_stop / loop, per)
            print(f"C master, native, {rate:6.0f} Hz, one sample per step, {c_stop:g} s simulated: loop {loop:.3f} s, "
                  f"RTF {c_stop / loop:,.0f}; doStep per sample: "
                  + ", ".join(f"{k} {v:.3f} us" for k, v in out[rate][1].items())
                  + f"; final heading {heading:.3f} deg")
        # the moving-base methods on the moored ship, against best on the same chain, 100 Hz, one sample a step
        sway = {"mode": "sway"}
        moving = {}
        for method in ("best", "swaying", "auto"):
            loops = [_c_master(host, nat, 100.0, c_stop, tmp, "loop", method, sway)[0] for _ in range(REPEATS)]
            timed = [_c_master(host, nat, 100.0, c_stop, tmp, "fmu", method, sway) for _ in range(REPEATS)]
            compass = float(np.median([r[2]["compass"] / r[1] for r in timed])) * 1e6
            moving[method] = (float(np.median(loops)), compass)
            print(f"C master, native, moored ship, 100 Hz, method {method}: loop {moving[method][0]:.3f} s "
                  f"({moving[method][0] / (c_stop * 100.0) * 1e6:.3f} us per step), Gyrocompass doStep "
                  f"{compass:.3f} us")
        _fmpy_master(nat, 100.0, 0.01, 2.0)  # warm-up (imports)
        wall, spent, heading = _fmpy_master(nat, 100.0, 0.01, fmpy_stop)
        share = 1.0 - sum(spent.values()) / wall
        rtf_fmpy = fmpy_stop / wall
        print(f"fmpy master, native, 100 Hz, step 0.01 s, {fmpy_stop:g} s simulated: loop {wall:.3f} s, RTF "
              f"{rtf_fmpy:,.0f}; FMU doStep {sum(spent.values()):.3f} s, master's own share {share:.0%}; "
              f"final heading {heading:.3f} deg")
        _fmpy_master(py, 100.0, 0.01, 1.0)  # warm-up (numba caches)
        wall_py, spent_py, heading_py = _fmpy_master(py, 100.0, 0.01, py_stop)
        rtf_py = py_stop / wall_py
        print(f"fmpy master, pythonfmu (shim), 100 Hz, step 0.01 s, {py_stop:g} s simulated: loop {wall_py:.3f} s, "
              f"RTF {rtf_py:,.1f}; FMU doStep {sum(spent_py.values()):.3f} s; final heading {heading_py:.3f} deg")
    per = out[100.0][1]
    print(f"bench_cosim: native_rtf_100hz_c={out[100.0][0]:.0f} native_rtf_1khz_c={out[1000.0][0]:.0f} "
          f"native_rtf_100hz_fmpy={rtf_fmpy:.1f} pythonfmu_rtf_100hz_fmpy={rtf_py:.2f} "
          f"ratio_fmpy={rtf_fmpy / rtf_py:.1f} fogimu_us={per['imu']:.3f} gyrocompass_us={per['compass']:.3f} "
          f"platform_us={per['platform']:.3f} fmpy_master_share={share:.2f} "
          f"swaying_step_us={moving['swaying'][0] / (c_stop * 100.0) * 1e6:.3f} "
          f"best_sway_step_us={moving['best'][0] / (c_stop * 100.0) * 1e6:.3f} "
          f"swaying_over_best={moving['swaying'][0] / moving['best'][0]:.2f} "
          f"auto_over_best={moving['auto'][0] / moving['best'][0]:.2f} "
          f"gyrocompass_swaying_us={moving['swaying'][1]:.3f} simulated_s={c_stop:g}")


if __name__ == "__main__":
    os.environ.setdefault("PYTHONHASHSEED", "0")
    main()
