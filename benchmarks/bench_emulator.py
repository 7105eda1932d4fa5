"""Benchmark: real-time pacing of the IMU emulator at 1 kHz on a pseudo-terminal, and its CPU.

Run ``python benchmarks/bench_emulator.py`` (about 1.5 min) or with ``--quick`` (well under a minute).

Setup (the configuration of the hardware-adapter tests): :class:`~fogcompass.hw.emulator.Emulator`
(``kvh1750-a`` frames, ``imu500`` noise, seed ``SEED``) streams in its background thread through a real
pseudo-terminal to a :class:`~fogcompass.hw.reader.SerialReader` thread of the same process, for
``--seconds`` (30 s; quick 5 s) at the profile's 1000 Hz, in two runs:

``idle``
    nothing else runs in the process;
``gc``
    the same, while the main thread holds a heap of ``--heap`` extra objects (about the size of the test
    suite's heap by the time it reaches the emulator tests) and runs a full garbage collection of it every
    second -- the stop-the-world pause a large process takes now and then.  It shows what such a pause does to
    the pacing, the cause of the old test failures (``tests/test_emulator.py`` no longer times anything).

Figures, per run: the achieved frame rate (frames over the time between the first and the last send) against
the requested rate, with their ratio; the arrival lag of frame k (its receive time minus k / rate, minus the
median lag) as 50th / 90th / 99th percentile and maximum of its magnitude, also in frame periods; the same for
the send times the emulator logs; bursts that started late; the CPU time of the emulator thread and of the
reader thread over the wall time; the garbage-collector pauses in the run.  Frames lost, corrupted or out of
order make the exit status 1.

Targets (formerly asserted by the test ``test_sustains_1khz_kvh_in_real_time_on_a_pty``), for the idle run:
90th percentile lag < 50 ms, maximum lag < 500 ms, emulator CPU < 50 % of one core.

The last line printed is the summary::

    bench_emulator: rate_hz=... achieved_hz=... rate_ratio=... lag_p90_ms=... lag_max_ms=... lag_p90_periods=...
    emulator_cpu_pct=... reader_cpu_pct=... gc_lag_p90_ms=... gc_lag_max_ms=... gc_pause_max_ms=... gc_ratio=...
    frames_lost=... targets_met=...

with ``rate_ratio = achieved_hz / rate_hz`` and ``gc_ratio = gc_lag_max_ms / lag_max_ms``.
"""

from __future__ import annotations

import argparse
import gc
import sys
import time

import numpy as np

from fogcompass.hw.emulator import Emulator
from fogcompass.hw.profiles import load_profile
from fogcompass.hw.reader import PortStatus, SerialReader

SEED = 20250401
#: extra objects of the gc run: ~0.7 million tracked objects, a full collection of 0.1-0.2 s here
HEAP = 300_000
TARGET_P90_S = 0.05
TARGET_MAX_S = 0.5
TARGET_CPU = 0.5
#: safety net of the waits [s]
WAIT_S = 60.0


class _GcPauses:
    """Durations of the garbage collector's full (generation 2) collections while installed."""

    def __init__(self):
        self.pauses = []
        self._t = None

    def __call__(self, phase, info):
        if phase == "start":
            self._t = time.perf_counter()
        elif info["generation"] == 2 and self._t is not None:
            self.pauses.append(time.perf_counter() - self._t)

    def __enter__(self):
        gc.callbacks.append(self)
        return self

    def __exit__(self, *exc):
        gc.callbacks.remove(self)


def stream(profile, seconds: float, heap: int) -> dict:
    """One run: ``seconds`` of frames through a pty; returns its figures (see the module docstring)."""
    ballast = [{"k": i, "v": [i, str(i)]} for i in range(heap)]  # gc-tracked: dicts, lists
    gc.collect()
    em = Emulator(profile, noise_profile="imu500", seed=SEED, log_frames=True, write_timeout_s=WAIT_S)
    with em, _GcPauses() as pauses:
        with SerialReader(em.port_name, profile) as reader:
            if not reader.wait_status((PortStatus.CONNECTED, PortStatus.SILENT), WAIT_S):
                raise RuntimeError(f"{em.port_name} did not open: {reader.stats.last_error}")
            wall0 = time.perf_counter()
            em.start(duration_s=seconds)
            if heap:  # the gc run's load: a full collection every second, in this (the main) thread
                while not em.wait(1.0):
                    gc.collect()
            else:
                em.wait(seconds + WAIT_S)
            deadline = time.monotonic() + WAIT_S
            while reader.stats.bytes_read < em.counters.bytes_written and time.monotonic() < deadline:
                time.sleep(0.01)
            wall = time.perf_counter() - wall0
            frames = reader.frames()
            st = reader.stats
    del ballast
    c = em.counters
    n = c.frames_generated
    ok = (len(frames) == n == int(round(seconds * em.rate_hz)) and c.bytes_discarded == 0
          and st.checksum_failures == 0 and st.frames_dropped == 0 and st.overruns == 0
          and [f.raw for _, f in frames] == [s.frame for s in em.sent])
    k = np.arange(len(frames))
    recv = np.array([t for t, _ in frames])
    lag = (recv - recv[0]) - k / em.rate_hz
    lag = np.abs(lag - np.median(lag))
    sent = np.array([s.time for s in em.sent])
    send_lag = (sent - sent[0]) - np.arange(len(sent)) / em.rate_hz
    send_lag = np.abs(send_lag - np.median(send_lag))
    span = sent[-1] - sent[0]
    return {
        "ok": ok, "frames": n, "received": len(frames), "lost": n - len(frames), "rate_hz": em.rate_hz,
        "achieved_hz": (n - 1) / span if span > 0 else float("nan"),
        "lag": {q: float(np.percentile(lag, q)) for q in (50, 90, 99)} | {"max": float(lag.max())},
        "send_lag": {q: float(np.percentile(send_lag, q)) for q in (50, 90, 99)} | {"max": float(send_lag.max())},
        "late_bursts": c.late_bursts, "emulator_cpu": c.cpu_time_s / c.elapsed_s, "reader_cpu": st.cpu_time_s / wall,
        "gc_pauses": list(pauses.pauses), "heap": heap,
    }


def _report(name: str, r: dict) -> None:
    period = 1.0 / r["rate_hz"]
    lag, send = r["lag"], r["send_lag"]
    pauses = r["gc_pauses"]
    print(f"{name}: {r['frames']} frames sent, {r['received']} received, lost {r['lost']}; "
          f"{'all intact and in order' if r['ok'] else 'ERROR: frames lost, corrupted or out of order'}")
    print(f"  rate: requested {r['rate_hz']:.1f} Hz, achieved {r['achieved_hz']:.3f} Hz "
          f"(ratio {r['achieved_hz'] / r['rate_hz']:.5f})")
    print(f"  arrival lag |receive - k/rate - median|: p50 {1e3 * lag[50]:.1f} ms, p90 {1e3 * lag[90]:.1f} ms, "
          f"p99 {1e3 * lag[99]:.1f} ms, max {1e3 * lag['max']:.1f} ms (p90 = {lag[90] / period:.1f} frame periods)")
    print(f"  send lag (emulator's log):                p50 {1e3 * send[50]:.1f} ms, p90 {1e3 * send[90]:.1f} ms, "
          f"p99 {1e3 * send[99]:.1f} ms, max {1e3 * send['max']:.1f} ms; late bursts {r['late_bursts']}")
    print(f"  CPU: emulator thread {100 * r['emulator_cpu']:.1f} %, reader thread {100 * r['reader_cpu']:.1f} % "
          f"of one core")
    print(f"  full garbage collections in the run: {len(pauses)}"
          + (f", longest {1e3 * max(pauses):.0f} ms" if pauses else "")
          + (f" (heap of {r['heap']:,} extra objects, collected every second)" if r["heap"] else ""))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="5 s runs instead of 30 s (well under a minute)")
    parser.add_argument("--seconds", type=float, default=None, help="length of each run [s] (default 30, quick 5)")
    parser.add_argument("--heap", type=int, default=HEAP, help=f"extra objects of the gc run (default {HEAP})")
    args = parser.parse_args(argv)
    seconds = args.seconds or (5.0 if args.quick else 30.0)
    profile = load_profile("kvh1750-a")
    print(f"profile {profile.name} at {profile.data_rate_hz:g} Hz, {profile.length} bytes a frame, imu500 noise, "
          f"seed {SEED}, {seconds:g} s a run, emulator and reader threads in one process")
    Emulator(profile, noise_profile="imu500", seed=SEED).run(max_frames=100)  # warm-up: numba compile/cache load

    idle = stream(profile, seconds, 0)
    _report("idle", idle)
    loaded = stream(profile, seconds, args.heap)
    _report("gc", loaded)

    lag90, lagmax = idle["lag"][90], idle["lag"]["max"]
    met = lag90 < TARGET_P90_S and lagmax < TARGET_MAX_S and idle["emulator_cpu"] < TARGET_CPU
    print(f"targets (idle run): p90 lag < {1e3 * TARGET_P90_S:.0f} ms, max < {1e3 * TARGET_MAX_S:.0f} ms, emulator CPU "
          f"< {100 * TARGET_CPU:.0f} %: {'met' if met else 'NOT met'}")
    gc_ratio = loaded["lag"]["max"] / lagmax if lagmax > 0 else float("inf")
    print(f"full collections every second stretch the worst lag {gc_ratio:.1f}x "
          f"({1e3 * lagmax:.0f} -> {1e3 * loaded['lag']['max']:.0f} ms)")
    summary = {
        "rate_hz": f"{idle['rate_hz']:.0f}",
        "achieved_hz": f"{idle['achieved_hz']:.3f}",
        "rate_ratio": f"{idle['achieved_hz'] / idle['rate_hz']:.5f}",
        "lag_p90_ms": f"{1e3 * lag90:.1f}",
        "lag_max_ms": f"{1e3 * lagmax:.1f}",
        "lag_p90_periods": f"{lag90 * idle['rate_hz']:.1f}",
        "emulator_cpu_pct": f"{100 * idle['emulator_cpu']:.1f}",
        "reader_cpu_pct": f"{100 * idle['reader_cpu']:.1f}",
        "gc_lag_p90_ms": f"{1e3 * loaded['lag'][90]:.1f}",
        "gc_lag_max_ms": f"{1e3 * loaded['lag']['max']:.1f}",
        "gc_pause_max_ms": f"{1e3 * max(loaded['gc_pauses'], default=0.0):.0f}",
        "gc_ratio": f"{gc_ratio:.1f}",
        "frames_lost": str(idle["lost"] + loaded["lost"]),
        "targets_met": str(met),
    }
    print("bench_emulator: " + " ".join(f"{k}={v}" for k, v in summary.items()))
    return 0 if idle["ok"] and loaded["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
