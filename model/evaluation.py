"""Truth-referenced Monte Carlo evaluation of the gyrocompass against the physical limit.

For a noise profile, a latitude, a set of true headings and seeds, every run
simulates a static record from power-on, aligns it with every method at every
alignment time, and compares the heading with the truth.  Per method and
alignment time the harness reports the mean, RMS, 95th percentile and maximum
of the error, the mean reported sigma, the fraction of runs whose error lies
inside +-sigma (68.3 % if sigma is calibrated) and the efficiency
``bound^2 / MSE`` against the GLS bound of the true noise model
(:mod:`fogcompass.model.gls`), with the white-noise limit
``N / (U cos(lat) sqrt(T))`` and the single-position bias floor
``sigma_b / (U cos(lat))`` beside it (DESIGN.md, "Honest evaluation").

Runs are independent tasks seeded by ``SeedSequence([seed, heading index, run
index])``: results do not depend on the number of worker processes.

References
----------
.. [1] DESIGN.md of fogcompass, "Honest evaluation".
.. [2] S. M. Kay, "Fundamentals of Statistical Signal Processing: Estimation
   Theory", Prentice Hall (1993), ch. 3 (Cramer-Rao bound) and ch. 6 (BLUE).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from fogcompass.model import estimators, site, units
from fogcompass.model.angles import wrap
from fogcompass.model.covariance import NoiseCovariance
from fogcompass.model.earth import EARTH_RATE, ideal_imu, normal_gravity
from fogcompass.model.gyrocompass import Formula, GyrocompassConfig, _heading_sigma, alignment_curve
from fogcompass.model.noise import ImuModel, ImuProfile, get_profile
from fogcompass.model.parallel import max_workers, process_pool

__all__ = ["MonteCarloSpec", "MethodStats", "MonteCarloResult", "run_monte_carlo", "heading_bound",
           "MEMORY_BUDGET_BYTES", "BYTES_PER_SAMPLE", "BYTES_PER_RUN"]

#: memory a Monte Carlo may use (all workers together) [bytes]; checked before anything is allocated
MEMORY_BUDGET_BYTES = 2 * 1024**3
#: peak memory of one run per sample of its longest alignment time [bytes] (measured: about 620 with every
#: method; the record, its filtered copy, the running sums and the GLS gains)
BYTES_PER_SAMPLE = 1024
#: memory kept per finished run besides its result arrays [bytes] (task tuple, result objects)
BYTES_PER_RUN = 1024
#: fewest samples an alignment time must hold
_MIN_SAMPLES = 4


@dataclass(frozen=True)
class MonteCarloSpec:
    """What to simulate.

    Attributes
    ----------
    profile : str or ImuProfile
    latitude : float [rad]
    headings : tuple of float [rad]
    runs : int
        Seeds per heading.
    durations_s : tuple of float
        Alignment times after power-on [s].
    sample_rate_hz : float
    methods : tuple of str
        Estimator names (default every one of :data:`fogcompass.model.estimators.REGISTRY`).
    formula : str
    pitch, roll : float [rad]
    seed : int
        Base seed.
    settling_s : float
    use_prior : bool
        Give the gyrocompass the profile's gyro noise as its prior.
    """

    profile: object
    latitude: float
    headings: tuple
    runs: int
    durations_s: tuple = (60.0, 120.0, 180.0, 240.0, 300.0, 360.0, 420.0, 480.0, 540.0, 600.0)
    sample_rate_hz: float = site.SAMPLE_RATE_HZ
    methods: tuple = estimators.names()
    formula: str = "atan2"
    pitch: float = 0.0
    roll: float = 0.0
    seed: int = 0
    settling_s: float = site.SETTLING_S
    use_prior: bool = True

    def resolved_profile(self) -> ImuProfile:
        return self.profile if isinstance(self.profile, ImuProfile) else get_profile(self.profile)

    def samples_per_run(self) -> int:
        """Samples simulated per run: the longest alignment time at the sample rate (call :meth:`validate` first)."""
        return int(round(max(self.durations_s) * self.sample_rate_hz))

    def memory_bytes(self, workers: int = 1) -> int:
        """Estimated peak memory of :func:`run_monte_carlo` with ``workers`` processes [bytes]."""
        total = len(self.headings) * self.runs
        per_run = BYTES_PER_RUN + 16 * len(self.methods) * len(self.durations_s)
        return min(workers, total) * self.samples_per_run() * BYTES_PER_SAMPLE + total * per_run

    def validate(self, workers: int = 1) -> None:
        """Check every field and the memory budget before anything runs.

        Raises
        ------
        ValueError
            Naming the field, its value and what was expected (or the memory needed against
            :data:`MEMORY_BUDGET_BYTES`).
        """
        def real(v):
            return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(v)

        if not isinstance(self.runs, int) or isinstance(self.runs, bool) or self.runs < 1:
            raise ValueError(f"runs must be an integer >= 1, got {self.runs!r}")
        if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
            raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
        if workers > max_workers():
            raise ValueError(f"workers = {workers} is more than {max_workers()} (4 per CPU of this machine, at least "
                             "8): more processes only oversubscribe the cores")
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        for name in ("latitude", "pitch", "roll", "sample_rate_hz", "settling_s"):
            if not real(getattr(self, name)):
                raise ValueError(f"{name} must be a finite number, got {getattr(self, name)!r}")
        if not self.sample_rate_hz > 0:
            raise ValueError(f"sample_rate_hz must be > 0 [Hz], got {self.sample_rate_hz!r}")
        for name in ("headings", "durations_s", "methods"):
            if len(getattr(self, name)) == 0:
                raise ValueError(f"{name} must not be empty")
        for h in self.headings:
            if not real(h):
                raise ValueError(f"headings must be finite [rad], got {h!r}")
        fs = float(self.sample_rate_hz)
        for d in self.durations_s:
            if not (real(d) and d > 0):
                raise ValueError(f"durations_s must be finite numbers > 0 [s], got {d!r}")
            if d * fs > 2**62:
                raise ValueError(f"durations_s {d:g} s at sample_rate_hz {fs:g} Hz is {d * fs:.3g} samples, not a "
                                 "countable record")
            if round(d * fs) < _MIN_SAMPLES:
                raise ValueError(f"durations_s {d:g} s at sample_rate_hz {fs:g} Hz is {round(d * fs)} sample(s); an "
                                 f"alignment needs at least {_MIN_SAMPLES} ({_MIN_SAMPLES / fs:g} s)")
        self.resolved_profile()
        for method in self.methods:
            GyrocompassConfig(latitude=self.latitude, method=method, formula=self.formula, settling_s=self.settling_s)
        need = self.memory_bytes(workers)
        if need > MEMORY_BUDGET_BYTES:
            n, total = self.samples_per_run(), len(self.headings) * self.runs
            raise ValueError(f"{total} run(s) of {n:.3g} samples (the longest alignment time {max(self.durations_s):g} s "
                             f"at sample_rate_hz {fs:g} Hz) on {min(workers, total)} worker(s) need about "
                             f"{need / 2**30:.3g} GiB, more than the {MEMORY_BUDGET_BYTES / 2**30:g} GiB budget")


def heading_bound(profile: ImuProfile, latitude: float, heading: float, pitch: float, roll: float,
                  sample_rate_hz: float, durations_s, formula=Formula.ATAN2) -> np.ndarray:
    """GLS bound of the heading error [rad] for the true noise model at each duration.

    The variance of the best linear unbiased estimate of each gyro axis' constant
    (run-to-run bias included), with the accelerometer noise of the profile for
    levelling, propagated through the heading formula.
    """
    fs = float(sample_rate_hz)
    counts = np.round(np.asarray(durations_s, dtype=float) * fs).astype(int)
    truth = ideal_imu(latitude, roll, pitch, heading)
    g = normal_gravity(latitude)
    out = np.empty(len(counts))
    n_max = int(counts.max())
    gls = [estimators.gls_estimator(NoiseCovariance.from_gyro_noise(profile.gyro[ax], fs), n_max) for ax in range(3)]
    for i, n in enumerate(counts):
        gyro_var = np.array([gls[ax].variance(int(n)) for ax in range(3)])
        accel_var = np.array([(a.vrw_m_s_sqrt_h * units.M_S_PER_SQRT_H) ** 2 / (n / fs) + a.bias_sigma_m_s2**2
                              for a in profile.accel])
        out[i] = _heading_sigma(Formula(formula), truth.gyro, truth.accel, latitude, gyro_var, accel_var)
    del g
    return out


def _run_task(args):
    spec, h_i, r_i = args
    profile = spec.resolved_profile()
    fs = spec.sample_rate_hz
    heading = spec.headings[h_i]
    rng = np.random.default_rng(np.random.SeedSequence([int(spec.seed), int(h_i), int(r_i)]))
    n = int(round(max(spec.durations_s) * fs))
    truth = ideal_imu(spec.latitude, spec.roll, spec.pitch, heading)
    model = ImuModel(profile, fs, rng)
    rec = model.generate(np.tile(truth.gyro, (n, 1)), np.tile(truth.accel, (n, 1)))
    errors = np.empty((len(spec.methods), len(spec.durations_s)))
    sigmas = np.empty_like(errors)
    accel_sigma = float(np.sqrt(np.mean([a.bias_sigma_m_s2**2 for a in profile.accel])))
    for m_i, method in enumerate(spec.methods):
        cfg = GyrocompassConfig(latitude=spec.latitude, method=method, formula=spec.formula,
                                settling_s=spec.settling_s, noise=profile.gyro[0] if spec.use_prior else None,
                                accel_bias_sigma=accel_sigma, on_motion="ignore")
        curve = alignment_curve(rec.gyro, rec.accel, fs, cfg, spec.durations_s)
        errors[m_i] = wrap(curve.heading - heading)
        sigmas[m_i] = curve.heading_sigma
    return errors, sigmas


@dataclass(frozen=True)
class MethodStats:
    """Statistics of one method against alignment time (arrays over durations, [rad])."""

    method: str
    mean: np.ndarray
    rms: np.ndarray
    p95: np.ndarray
    max: np.ndarray
    mean_sigma: np.ndarray
    within_sigma: np.ndarray
    efficiency: np.ndarray
    efficiency_ci: np.ndarray
    time_to_requirement_s: float

    def to_dict(self, scale: float = 1.0) -> dict:
        """Plain floats, angles divided by ``scale`` (e.g. units.DEG)."""
        return {
            "method": self.method,
            "mean": (self.mean / scale).tolist(),
            "rms": (self.rms / scale).tolist(),
            "p95": (self.p95 / scale).tolist(),
            "max": (self.max / scale).tolist(),
            "mean_sigma": (self.mean_sigma / scale).tolist(),
            "within_sigma": self.within_sigma.tolist(),
            "efficiency": self.efficiency.tolist(),
            "efficiency_ci95": self.efficiency_ci.tolist(),
            "time_to_requirement_s": self.time_to_requirement_s,
        }


@dataclass(frozen=True)
class MonteCarloResult:
    """Outcome of :func:`run_monte_carlo`.

    errors : (headings, runs, methods, durations) heading error [rad]
    sigmas : same shape, reported sigma [rad]
    bound : (headings, durations) GLS bound [rad]
    white_bound : (durations,) N / (U cos(lat) sqrt(T)) [rad]
    bias_floor : float, run-to-run bias floor [rad]
    stats : tuple of MethodStats
    requirement : float [rad]
    """

    spec: MonteCarloSpec
    errors: np.ndarray
    sigmas: np.ndarray
    bound: np.ndarray
    white_bound: np.ndarray
    bias_floor: float
    stats: tuple
    requirement: float
    extra: dict = field(default_factory=dict)

    def stats_for(self, method: str) -> MethodStats:
        for s in self.stats:
            if s.method == method:
                return s
        raise KeyError(method)

    def table(self, scale: float = units.ARCMIN, unit: str = "arcmin") -> str:
        """Plain-text table of every method against alignment time."""
        lines = []
        d = self.spec.durations_s
        head = "T [s]  " + "  ".join(f"{t:>7.0f}" for t in d)
        lines.append(f"heading error [{unit}] vs alignment time; bound = GLS limit of the true noise model")
        lines.append(head)
        lines.append("bound  " + "  ".join(f"{v:7.2f}" for v in np.sqrt(np.mean(self.bound**2, axis=0)) / scale))
        lines.append("white  " + "  ".join(f"{v:7.2f}" for v in self.white_bound / scale))
        for s in self.stats:
            lines.append(f"{s.method:<6} RMS " + " ".join(f"{v:7.2f}" for v in s.rms / scale))
            lines.append(f"{'':<6} eff " + " ".join(f"{v:7.2f}" for v in s.efficiency))
            lines.append(f"{'':<6} in±σ" + " ".join(f"{v:7.2f}" for v in s.within_sigma))
        return "\n".join(lines)


def _stats(method, err, sig, bound_var, durations, requirement):
    # err, sig: (headings*runs, durations)
    a = np.abs(err)
    mse = np.mean(err**2, axis=0)
    n = err.shape[0]
    eff = bound_var / mse
    # 95 % interval of bound/MSE from the chi-square spread of the MSE estimate (Gaussian errors)
    rel = 1.96 * math.sqrt(2.0 / n)
    ci = np.stack([eff / (1 + rel), eff / max(1e-12, 1 - rel)], axis=1)
    rms = np.sqrt(mse)
    hit = np.flatnonzero(rms <= requirement)
    return MethodStats(method, np.mean(err, axis=0), rms, np.percentile(a, 95, axis=0), a.max(axis=0),
                       np.mean(sig, axis=0), np.mean(a <= sig, axis=0), eff, ci,
                       float(durations[hit[0]]) if hit.size else math.nan)


def run_monte_carlo(spec: MonteCarloSpec, workers: int = 1, progress=None) -> MonteCarloResult:
    """Run the truth-referenced Monte Carlo.

    Parameters
    ----------
    spec : MonteCarloSpec
    workers : int
        Worker processes (1: in this process).  Results are identical for any count.
    progress : callable(done, total), optional
        Called after each finished run.
    """
    spec.validate(workers)
    profile = spec.resolved_profile()
    tasks = [(spec, h, r) for h in range(len(spec.headings)) for r in range(spec.runs)]
    workers = min(workers, len(tasks))
    results = [None] * len(tasks)
    if workers == 1:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1):
            for i, t in enumerate(tasks):
                results[i] = _run_task(t)
                if progress:
                    progress(i + 1, len(tasks))
    else:
        with process_pool(workers) as pool:
            chunk = max(1, len(tasks) // (8 * workers))
            for i, res in enumerate(pool.map(_run_task, tasks, chunksize=chunk)):
                results[i] = res
                if progress:
                    progress(i + 1, len(tasks))
    nh, nr = len(spec.headings), spec.runs
    nm, nd = len(spec.methods), len(spec.durations_s)
    errors = np.array([r[0] for r in results]).reshape(nh, nr, nm, nd)
    sigmas = np.array([r[1] for r in results]).reshape(nh, nr, nm, nd)
    bound = np.array([heading_bound(profile, spec.latitude, h, spec.pitch, spec.roll, spec.sample_rate_hz,
                                    spec.durations_s, spec.formula) for h in spec.headings])
    horizontal = EARTH_RATE * math.cos(spec.latitude)
    arw = np.sqrt(np.mean([g.arw_deg_sqrt_h**2 for g in profile.gyro])) * units.DEG_PER_SQRT_H
    white = arw / (horizontal * np.sqrt(np.asarray(spec.durations_s, dtype=float)))
    floor = float(np.sqrt(np.mean([g.turn_on_bias_sigma_deg_h**2 for g in profile.gyro]))) * units.DEG_PER_H / horizontal
    requirement = GyrocompassConfig(latitude=spec.latitude).requirement
    bound_var = np.mean(bound**2, axis=0)
    stats = tuple(
        _stats(m, errors[:, :, i, :].reshape(nh * nr, nd), sigmas[:, :, i, :].reshape(nh * nr, nd), bound_var,
               np.asarray(spec.durations_s), requirement)
        for i, m in enumerate(spec.methods)
    )
    return MonteCarloResult(spec, errors, sigmas, bound, white, floor, stats, requirement)
