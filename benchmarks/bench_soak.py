"""Soak: memory and time per step stay flat over long runs (issue "Reliability", bounded memory).

1. The native Platform -> FogImu -> Gyrocompass chain at 100 Hz in the C master
   (``fogcompass.fmu.native.host``), communication step 0.01 s (one sample per step) and 1 s (100
   samples per step), for 24 simulated hours (``--quick``: 10 min), static imu500, heading 30 deg, the
   Gyrocompass recomputing every 1 s (``update_interval_s = 1``), each method of ``--methods``.  The
   host prints its resident set size and the loop's wall time at 25 marks; from them:
   ``rss_growth_mb_per_h`` (least-squares slope of RSS over simulated hours) and
   ``step_time_ratio_last_vs_first`` (mean wall time of the last quarter of the segments over the
   first quarter), both from the first mark after 300 s on (the okf/swakf early phase -- a gain
   buffer filling, the Sage window not yet in use -- ends at 2 x 120 s settling; in a short run,
   from the second half).  Run it on a quiet machine: the segments of the fast methods take a
   fraction of a second, and another job's load shows in the ratio.
2. The model streams (``GyrocompassStream`` of every method, fed one block of 100 samples per
   simulated second from ``simulate_static_chunks``) for 7 simulated days (``--quick``: 1 h, and not
   the SWAKF, whose O(W) work per sample makes a week take hours):
   the stream's state in bytes at the start and the end (its arrays: the memory it holds), the
   stream's own wall time per sample in the last seventh of the run over the first (a day each in
   the full run), and the final heading error.

Goal: rss_growth_mb_per_h < 0.1 and step_time_ratio_last_vs_first < 1.2 everywhere.

Prints, last line: ``bench_soak: chain_rss_growth_mb_per_h=<max over runs> chain_step_time_ratio=<max>
stream_state_growth_bytes=<max> stream_time_ratio=<max> final_heading_error_arcmin=<max |error|> ...``.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from fogcompass.model import site
from fogcompass.model.angles import wrap_deg

HEADING_DEG = 30.0
MARKS = 25


def _chain(host, fmu_dir, tmp, method, step, hours):
    from fogcompass.fmu.cosim import chain_spec
    from fogcompass.fmu.native.host import host_script

    stop = hours * 3600.0
    spec = chain_spec(fmu_dir, heading_deg=HEADING_DEG, sample_rate_hz=site.SAMPLE_RATE_HZ, step=step, stop=stop, seed=3,
                      method=method, compass={"update_interval_s": 1.0})
    spec.records = [("compass", "heading_deg"), ("compass", "heading_sigma_deg")]
    marks = np.linspace(0.0, stop, MARKS)[1:]
    label = f"{method}_{step:g}".replace(".", "p")
    script = Path(tmp) / f"soak_{label}.txt"
    script.write_text(host_script(spec, Path(tmp) / f"u_{label}") + "".join(f"rss {float(m)!r}\n" for m in marks),
                      encoding="utf-8")
    proc = subprocess.run([str(host), str(script)], capture_output=True, text=True, env={}, timeout=6 * 3600)
    if proc.returncode != 0:
        raise RuntimeError(f"C master failed ({proc.returncode}): {proc.stderr[-2000:]}")
    rows, result = [], {}
    for ln in proc.stdout.splitlines():
        w = ln.split()
        if w[0] == "RSS":
            rows.append((float(w[1]), int(w[2]), float(w[3])))
        elif w[0] == "RESULT":
            result[w[1]] = float(w[2])
    t = np.array([r[0] for r in rows]) / 3600.0
    rss_mb = np.array([r[1] for r in rows]) / 1024.0
    wall = np.array([r[2] for r in rows])
    # after the warm-up: the okf/swakf early phase (n <= 2 settle_n: a gain buffer filling, the Sage window
    # not yet used) ends at 240 s; the fit and the first segment start at the first mark after 300 s
    # (or in the second half of a short run)
    first = int(np.searchsorted(t, min(300.0 / 3600.0, t[len(t) // 2]), side="left"))
    first = min(first, len(t) - 3)
    growth = float(np.polyfit(t[first:], rss_mb[first:], 1)[0])
    seg = np.diff(wall)[first:]
    q = max(1, len(seg) // 4)  # the last quarter of the segments over the first (one segment is noisy)
    ratio = float(np.mean(seg[-q:]) / np.mean(seg[:q]))
    err = wrap_deg(result["compass.heading_deg"] - HEADING_DEG) * 60.0
    return {"growth": growth, "ratio": ratio, "error_arcmin": err, "sigma_arcmin": result["compass.heading_sigma_deg"] * 60,
            "rss_mb": (float(rss_mb[0]), float(rss_mb[-1])), "wall_s": float(wall[-1]), "hours": hours}


def _stream(method, days):
    from fogcompass.model.alignment_stream import GyrocompassStream
    from fogcompass.model.gyrocompass import GyrocompassConfig
    from fogcompass.model.noise import get_profile, simulate_static_chunks

    fs, lat = site.SAMPLE_RATE_HZ, site.latitude()
    prof = get_profile(site.NOISE_PROFILE)
    cfg = GyrocompassConfig(latitude=lat, method=method, noise=prof.gyro[0], on_motion="ignore")
    stream = GyrocompassStream(cfg, fs)

    def held():
        return sum(v.nbytes for v in _arrays(stream))
    start_bytes = None
    chunk = 86400  # samples per chunk (864 s): whole 1 s blocks; 100 chunks per simulated day
    per_chunk = []
    for rec in simulate_static_chunks(prof, days * 86400.0, fs, lat, math.radians(HEADING_DEG), rng=11,
                                      chunk=chunk):
        g = rec.gyro.reshape(-1, 100, 3).mean(axis=1)
        a = rec.accel.reshape(-1, 100, 3).mean(axis=1)
        t0 = time.perf_counter()
        for i in range(g.shape[0]):
            stream.push_block(g[i], a[i], 100)
            if i % 60 == 59:
                stream.result()  # a heading every simulated minute, as a master would read it
        per_chunk.append((time.perf_counter() - t0) / rec.gyro.shape[0])  # per sample
        if start_bytes is None:
            start_bytes = held()
    # the stream's own time per sample (not the noise generator's): last seventh of the run over the
    # first (after the first chunk, which compiles the kernels and holds the early phase)
    k = max(1, (len(per_chunk) - 1) // 7)
    ratio = float(np.mean(per_chunk[-k:]) / np.mean(per_chunk[1:1 + k])) if len(per_chunk) > 2 else float("nan")
    per_chunk = np.array(per_chunk) * chunk
    res = stream.result()
    err = wrap_deg(math.degrees(res.heading) - HEADING_DEG) * 60.0
    return {"bytes": (start_bytes, held()), "ratio": ratio, "error_arcmin": err,
            "sigma_arcmin": math.degrees(res.heading_sigma) * 60.0, "stream_s": float(np.sum(per_chunk)),
            "days": days}


def _arrays(obj, seen=None):
    """Every numpy array an object holds (attributes, dicts, lists), once each."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return []
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        return [obj]
    out = []
    if isinstance(obj, dict):
        items = obj.values()
    elif isinstance(obj, (list, tuple)):
        items = obj
    elif hasattr(obj, "__dict__") and not isinstance(obj, type) and type(obj).__module__.startswith("fogcompass"):
        items = vars(obj).values()
    else:
        return []
    for v in items:
        out += _arrays(v, seen)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="10 min chains and 1 h streams without the SWAKF stream (about a minute)")
    ap.add_argument("--methods", default="best,okf,swakf",
                    help="Gyrocompass methods to soak, comma separated (default best,okf,swakf)")
    ap.add_argument("--hours", type=float, help="simulated hours of the chains (default 24; --quick 1/6)")
    ap.add_argument("--days", type=float, help="simulated days of the streams (default 7; --quick 1/24)")
    args = ap.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    hours = args.hours or (1.0 / 6.0 if args.quick else 24.0)
    days = args.days or (1.0 / 24.0 if args.quick else 7.0)
    from fogcompass.fmu.build import build_fmus
    from fogcompass.fmu.native.host import compile_host

    chains, streams = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        nat = Path(tmp) / "native"
        build_fmus(nat, names=("Platform", "FogImu", "Gyrocompass"), binary="native", platforms="host")
        host = compile_host(Path(tmp) / "host")
        for method in methods:
            for step in (0.01, 1.0):
                r = chains[(method, step)] = _chain(host, nat, tmp, method, step, hours)
                print(f"chain {method:5s} step {step:4g} s, {hours:g} h at 100 Hz: wall {r['wall_s']:.1f} s, RSS "
                      f"{r['rss_mb'][0]:.1f} -> {r['rss_mb'][1]:.1f} MB, growth {r['growth']:+.4f} MB/h, step time "
                      f"last/first segment {r['ratio']:.2f}, final heading error {r['error_arcmin']:+.2f}' "
                      f"(sigma {r['sigma_arcmin']:.2f}')", flush=True)
    # the SWAKF stream costs O(W) per sample (W = 1000 window samples: ~0.2 ms in Python): full run only
    for method in ("raw",) + tuple(m for m in methods if m != "swakf" or not args.quick):
        r = streams[method] = _stream(method, days)
        print(f"stream {method:5s}, {days:g} simulated days at 100 Hz (1 s blocks): state {r['bytes'][0]} -> "
              f"{r['bytes'][1]} bytes, stream time {r['stream_s']:.1f} s, last/first seventh {r['ratio']:.2f}, "
              f"final heading error {r['error_arcmin']:+.2f}' (sigma {r['sigma_arcmin']:.2f}')",
              flush=True)
    growth = max(r["growth"] for r in chains.values())
    ratio = max(r["ratio"] for r in chains.values())
    sgrowth = max(r["bytes"][1] - r["bytes"][0] for r in streams.values())
    sratio = max((r["ratio"] for r in streams.values() if not math.isnan(r["ratio"])), default=float("nan"))
    err = max(abs(r["error_arcmin"]) for r in list(chains.values()) + list(streams.values()))
    print(f"bench_soak: chain_rss_growth_mb_per_h={growth:.4f} chain_step_time_ratio={ratio:.2f} "
          f"stream_state_growth_bytes={sgrowth} stream_time_ratio={sratio:.2f} final_heading_error_arcmin={err:.2f} "
          f"chain_hours={hours:g} stream_days={days:g} methods={','.join(methods)} "
          f"goal_met={growth < 0.1 and ratio < 1.2 and (math.isnan(sratio) or sratio < 1.2)}")


if __name__ == "__main__":
    main()
