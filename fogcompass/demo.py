"""The main demo: rapid gyrocompass start-up through the FMU chain.

Builds the native FMUs (into ``build/fmu``, reused while newer than the sources),
runs Platform -> FogImu -> Gyrocompass for 10 minutes from power-on at the paper's
test site (21.0278 deg N, imu500 profile, 100 Hz, one sample per 0.01 s
communication step, so every estimator -- the paper's OKF/SWAKF included --
filters every sensor sample) once per estimator on the same IMU noise (same
seed), and prints the true heading,
each estimate, its error and sigma every minute, the time to 'aligned', and
where the plot was written.  The chain runs and the plot are the FMU part of the
``rapid_startup`` scenario (the quick scenario's first case is this demo's run).
"""

from __future__ import annotations

import math
from pathlib import Path

PAPER_LATITUDE_DEG = 21.0278
METHODS = ("raw", "okf", "swakf", "best")


def _fmus_fresh(fmu_dir: Path, names) -> bool:
    import fogcompass

    src = [p for p in Path(fogcompass.__file__).resolve().parent.parent.rglob("*")
           if p.suffix in (".py", ".c", ".h") and p.parent.name in ("model", "fmu", "shim", "native", "src", "host")]
    newest = max((p.stat().st_mtime for p in src), default=0.0)
    return all((fmu_dir / f"{n}.fmu").is_file() and (fmu_dir / f"{n}.fmu").stat().st_mtime > newest for n in names)


def ensure_fmus(fmu_dir: Path, names=("Platform", "FogImu", "Gyrocompass"), binary: str = "native") -> tuple:
    """Build the FMUs unless up to date; returns (dir, binary used, note).

    ``binary="native"`` (default): the C FMUs; without a C compiler the Python build (pythonfmu's
    stock binary) is used instead and the note says so.  ``binary="shim"``: the Python build
    behind the fogcompass shim (what the FogImu's serial/replay sources need).
    """
    from fogcompass.fmu.build import build_fmus

    fmu_dir = Path(fmu_dir)
    if _fmus_fresh(fmu_dir, names):
        return fmu_dir, "existing", ""
    if binary != "native":
        build_fmus(fmu_dir, names=names, binary=binary)
        return fmu_dir, binary, ""
    try:
        build_fmus(fmu_dir, names=names, binary="native", platforms="host")
        return fmu_dir, "native", ""
    except Exception as exc:  # noqa: BLE001 - no C compiler: the Python build still runs here
        build_fmus(fmu_dir, names=names, binary="pythonfmu")
        return fmu_dir, "pythonfmu", f"(native build unavailable: {exc}; using the Python FMUs)"


def run_demo(output_dir: Path, seed: int = 2025, heading_deg: float = 30.0, duration_s: float = 600.0,
             rate_hz: float = 100.0, fmu_dir: Path = Path("build/fmu")) -> int:
    """Run the demo; returns the exit status (0).

    The chain runs and the plot are those of the ``rapid_startup`` scenario's FMU part
    (:func:`fogcompass.scenarios.rapid_startup.run_fmu_chains`, ``plot_chain_errors``).
    """
    from fogcompass.scenarios.rapid_startup import plot_chain_errors, requirement_deg, run_fmu_chains

    output_dir = Path(output_dir)
    fmu_dir, binary, note = ensure_fmus(fmu_dir)
    print(f"fogcompass demo: FMU chain Platform -> FogImu -> Gyrocompass from {fmu_dir} ({binary} binary) {note}".rstrip())
    print(f"  imu500 profile, {rate_hz:g} Hz samples, one sample per {1.0 / rate_hz:g} s communication step, "
          f"{duration_s / 60:g} min from power-on, latitude {PAPER_LATITUDE_DEG} deg, seed {seed}")
    (run,) = run_fmu_chains(fmu_dir, [(seed, heading_deg)], duration_s=duration_s, rate_hz=rate_hz, methods=METHODS)
    requirement = requirement_deg(PAPER_LATITUDE_DEG)
    print(f"  true heading {heading_deg:g} deg; requirement 0.3 deg * sec(lat) = {requirement:.4f} deg")
    print("  t [min] " + "".join(f"{m:>25}" for m in METHODS))
    for minute in range(1, int(duration_s // 60) + 1):
        cells = []
        for m in METHODS:
            h, err, s = run.at(m, 60.0 * minute)
            cells.append(f"{h:8.3f} {err:+7.3f} ± {s:.3f}")
        print(f"  {minute:7d} " + "".join(f"{c:>25}" for c in cells))
    print("  (estimate deg, error deg ± reported 1-sigma deg)")
    for m in METHODS:
        t = run.aligned_time_s[m]
        print(f"  {m:<6} time to 'aligned': " + ("not within the run" if math.isnan(t) else f"{t:g} s"))
    print(f"  the Gyrocompass runs on the sensor's sample clock: okf/swakf filter every {rate_hz:g} Hz sample, as the "
          "paper does; 'fogcompass evaluate' gives the statistics over many runs")
    path = plot_chain_errors([run], output_dir / "rapid_startup.png", PAPER_LATITUDE_DEG)
    print(f"  plot: {path}")
    return 0
