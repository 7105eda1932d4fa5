"""FOG / IMU error model: per-axis gyro noise, 3-axis IMU, named profiles.

Every error term is set in IEEE Std 952 units (the field names carry them) and
converted once, here, to SI through :mod:`fogcompass.model.units`.

Gyro output of one axis at sample k (``t_k = k / fs`` after power-on)::

    y_k = (1 + s) w_k + m . w              scale factor s, misalignment m
        + b0 + b_turn_on                   fixed and run-to-run bias
        + A exp(-t_k / T_w)                warm-up drift after power-on
        + R t_k                            rate ramp
        + sigma_e (e_k + theta e_{k-1})    white rate noise coloured by MA(1), eq. 1
        + sum_j g_j,k                      bias instability (Gauss-Markov sum ~ 1/f)
        + r_k                              rate random walk
      then angle quantisation.

White rate noise and MA(1) (paper eq. 1)
    ``arw_deg_sqrt_h`` is the angle random walk N a user reads off the Allan
    curve, i.e. the *low-frequency* level of the coloured noise.  For
    ``e_k + theta e_{k-1}`` the variance of an m-sample mean tends to
    ``sigma_e^2 (1 + theta)^2 / m``, so ``sigma_e = N sqrt(fs) / (1 + theta)``
    and the Allan curve of the generated signal shows the N that was set.
Bias instability
    A sum of first-order Gauss-Markov processes whose Allan deviation is the
    flat flicker floor ``0.664 B`` of IEEE Std 952 (C.1.3; two-sided PSD
    ``B^2 / (2 pi f)``) over [``flicker_tau_min_s``, ``flicker_tau_max_s``].
    The correlation times ``T_j`` are spaced three per decade from
    ``tau_min / 1.89`` to ``tau_max / 1.89`` (a Gauss-Markov process peaks in
    Allan deviation at tau = 1.89 T).  Equal variances ``B^2 ln(r) / pi``
    give the flat floor only far from the ends of an infinite grid: on the
    finite grid the floor sags to 0.75-0.8 of 0.664 B at the ends of the
    range.  So the variances are fitted (:func:`flicker_components`) by
    non-negative least squares to the Allan variance of the sum, from the
    Gauss-Markov Allan variance ``s^2 (T/tau)^2 (2x - 3 + 4 e^-x - e^-2x)``,
    ``x = tau / T`` [4]: the floor is 0.664 B within 2.5 % over the whole
    range; the end components carry the flicker beyond it (about 3.6 times
    the interior variance) and their neighbours drop out.  The processes start
    from their stationary distribution, so there is no artificial transient.
Rate random walk
    ``r_k = r_{k-1} + K sqrt(dt) n_k`` starting at 0 at power-on.
Quantisation
    The output angle is quantised to multiples of the step ``d = sqrt(12) Q``
    (a pulse-counting sensor; Q is the IEEE Std 952 quantisation-noise
    coefficient, the standard deviation of the angle error) and differenced;
    the residual angle is carried, so no angle is lost (Allan slope -1,
    ``sigma = sqrt(3) Q / tau``).

Random numbers come from the counter-based generator of
:mod:`fogcompass.model.rng` (Philox4x64-10, ziggurat normals), indexed by the
sample number since power-on and the noise term (stream): a seed gives the
same realisation whatever the block sizes used to generate it, and the native
FogImu FMU, which uses the same generator and layout, gives the same samples.

References
----------
.. [1] IEEE Std 952-1997, "IEEE Standard Specification Format Guide and Test
   Procedure for Single-Axis Interferometric Fiber Optic Gyros", Annex C.
.. [2] Yen, Long, Ket, "An enhanced random noise suppression method for fiber
   optic gyroscopes to improve gyrocompass performance", J. Mil. Sci. Technol.
   105 (2025) 52-59, eq. 1 and Table 3.
.. [4] N. El-Sheimy, H. Hou, X. Niu, "Analysis and modeling of inertial sensors
   using Allan variance", IEEE Trans. Instrum. Meas. 57(1) (2008) 140-149,
   doi:10.1109/TIM.2007.908635 (Allan variance of a first-order Gauss-Markov
   process).
.. [3] KVH Industries, "1750 IMU" datasheet (doc. 12-0383): gyro ARW
   <= 0.012 deg/sqrt(h), bias instability <= 0.05 deg/h (1 sigma); accelerometer
   noise <= 0.12 mg/sqrt(Hz), bias instability <= 0.05 mg.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy.optimize import nnls

from fogcompass.model import units
from fogcompass.model.earth import ideal_imu
from fogcompass.model.rng import POWER_ON, SAMPLE, CounterRng

from fogcompass.model._numba import jit

__all__ = [
    "GyroNoise",
    "AccelNoise",
    "ImuProfile",
    "ImuModel",
    "ImuRecord",
    "simulate_static_chunks",
    "static_samples",
    "ImuParameters",
    "imu_parameters",
    "seed_from",
    "PROFILES",
    "get_profile",
    "profile_names",
    "flicker_components",
    "gm_allan_variance",
    "allan_variance_of",
    "simulate_static",
    "simulate_imu",
]

_GM_PER_DECADE = 3
_GM_ALLAN_PEAK = 1.89  # tau of the Allan-deviation peak of a Gauss-Markov process, in units of T
#: flat Allan deviation of flicker rate noise over B, sqrt(2 ln 2 / pi) (IEEE Std 952 C.1.3)
_FLICKER_ALLAN_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)


@dataclass(frozen=True)
class GyroNoise:
    """Error terms of one FOG axis, in IEEE Std 952 units.

    Attributes
    ----------
    arw_deg_sqrt_h : float
        Angle random walk N (Allan read-off) [deg/sqrt(h)].
    ma1_theta : float
        MA(1) colouring coefficient theta of the white noise (paper eq. 1), ``|theta| < 1``.
    bias_instability_deg_h : float
        Bias instability coefficient B (Allan floor 0.664 B) [deg/h].
    flicker_tau_min_s, flicker_tau_max_s : float
        Allan tau range [s] over which the bias-instability floor is flat.
    rrw_deg_h_sqrt_h : float
        Rate random walk K [deg/h/sqrt(h)].
    rate_ramp_deg_h_h : float
        Rate ramp R [deg/h/h].
    quantization_arcsec : float
        Angle quantisation-noise coefficient Q [arcsec] (IEEE Std 952); the
        quantiser step is ``sqrt(12) Q``.
    bias_deg_h : float
        Fixed bias [deg/h].
    turn_on_bias_sigma_deg_h : float
        1-sigma of the run-to-run bias drawn at power-on [deg/h].
    warmup_drift_deg_h : float
        Amplitude A of the warm-up drift ``A exp(-t / T_w)`` at power-on [deg/h].
    warmup_time_constant_s : float
        Warm-up time constant T_w [s].
    scale_factor_ppm : float
        Scale-factor error [ppm].
    """

    arw_deg_sqrt_h: float = 0.0
    ma1_theta: float = 0.0
    bias_instability_deg_h: float = 0.0
    flicker_tau_min_s: float = 10.0
    flicker_tau_max_s: float = 1.0e4
    rrw_deg_h_sqrt_h: float = 0.0
    rate_ramp_deg_h_h: float = 0.0
    quantization_arcsec: float = 0.0
    bias_deg_h: float = 0.0
    turn_on_bias_sigma_deg_h: float = 0.0
    warmup_drift_deg_h: float = 0.0
    warmup_time_constant_s: float = 300.0
    scale_factor_ppm: float = 0.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"GyroNoise.{f.name} must be a finite number, got {value!r}")
        for name in ("arw_deg_sqrt_h", "bias_instability_deg_h", "rrw_deg_h_sqrt_h",
                     "quantization_arcsec", "turn_on_bias_sigma_deg_h"):
            if getattr(self, name) < 0:
                raise ValueError(f"GyroNoise.{name} must be >= 0, got {getattr(self, name)!r}")
        if not abs(self.ma1_theta) < 1.0:
            raise ValueError(f"GyroNoise.ma1_theta must satisfy |theta| < 1 (invertible MA(1)), got {self.ma1_theta!r}")
        if not 0 < self.flicker_tau_min_s < self.flicker_tau_max_s:
            raise ValueError(
                "GyroNoise.flicker_tau_min_s must be > 0 and < flicker_tau_max_s, got "
                f"{self.flicker_tau_min_s!r} and {self.flicker_tau_max_s!r}"
            )
        if self.warmup_time_constant_s <= 0:
            raise ValueError(f"GyroNoise.warmup_time_constant_s must be > 0, got {self.warmup_time_constant_s!r}")


@dataclass(frozen=True)
class AccelNoise:
    """Error terms of one accelerometer axis.

    Attributes
    ----------
    vrw_m_s_sqrt_h : float
        Velocity random walk (white acceleration noise) [m/s/sqrt(h)].
    bias_m_s2 : float
        Fixed bias [m/s^2].
    bias_sigma_m_s2 : float
        1-sigma of the run-to-run bias drawn at power-on [m/s^2].
    scale_factor_ppm : float
        Scale-factor error [ppm].
    """

    vrw_m_s_sqrt_h: float = 0.0
    bias_m_s2: float = 0.0
    bias_sigma_m_s2: float = 0.0
    scale_factor_ppm: float = 0.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"AccelNoise.{f.name} must be a finite number, got {value!r}")
        for name in ("vrw_m_s_sqrt_h", "bias_sigma_m_s2"):
            if getattr(self, name) < 0:
                raise ValueError(f"AccelNoise.{name} must be >= 0, got {getattr(self, name)!r}")


def _zero_matrix():
    return ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@dataclass(frozen=True)
class ImuProfile:
    """A named 3-axis IMU error model.

    Attributes
    ----------
    name : str
        Profile name (``fogcompass simulate --profile NAME``).
    description : str
        One line, with the source of every number.
    gyro : tuple of 3 GyroNoise
        x, y, z gyro axes.
    accel : tuple of 3 AccelNoise
        x, y, z accelerometer axes.
    gyro_misalignment_mrad, accel_misalignment_mrad : 3x3 nested tuples
        Small-angle misalignment matrices [mrad]; the diagonal must be 0
        (scale factor is separate).  Sensed = (I + diag(s) + M) true.
    default_rate_hz : float
        Sample rate the profile's MA(1) theta refers to [Hz].
    """

    name: str
    description: str
    gyro: tuple = (GyroNoise(), GyroNoise(), GyroNoise())
    accel: tuple = (AccelNoise(), AccelNoise(), AccelNoise())
    gyro_misalignment_mrad: tuple = field(default_factory=_zero_matrix)
    accel_misalignment_mrad: tuple = field(default_factory=_zero_matrix)
    default_rate_hz: float = 100.0

    def __post_init__(self):
        if len(self.gyro) != 3 or not all(isinstance(g, GyroNoise) for g in self.gyro):
            raise ValueError(f"ImuProfile.gyro must be three GyroNoise, got {self.gyro!r}")
        if len(self.accel) != 3 or not all(isinstance(a, AccelNoise) for a in self.accel):
            raise ValueError(f"ImuProfile.accel must be three AccelNoise, got {self.accel!r}")
        for name in ("gyro_misalignment_mrad", "accel_misalignment_mrad"):
            m = np.asarray(getattr(self, name), dtype=float)
            if m.shape != (3, 3) or not np.all(np.isfinite(m)):
                raise ValueError(f"ImuProfile.{name} must be a finite 3x3 matrix, got {getattr(self, name)!r}")
            if np.any(np.diag(m) != 0):
                raise ValueError(f"ImuProfile.{name} must have a zero diagonal, got diagonal {np.diag(m).tolist()}")
        if not self.default_rate_hz > 0:
            raise ValueError(f"ImuProfile.default_rate_hz must be > 0, got {self.default_rate_hz!r}")

    def with_gyro(self, **overrides) -> "ImuProfile":
        """Copy with the same overrides applied to all three gyro axes."""
        gyros = tuple(dataclasses.replace(g, **overrides) for g in self.gyro)
        return dataclasses.replace(self, gyro=gyros)

    def with_accel(self, **overrides) -> "ImuProfile":
        """Copy with the same overrides applied to all three accelerometer axes."""
        accels = tuple(dataclasses.replace(a, **overrides) for a in self.accel)
        return dataclasses.replace(self, accel=accels)

    def to_dict(self) -> dict:
        """Plain-Python description (JSON-able)."""
        return dataclasses.asdict(self)


def _same3(item):
    return (item, item, item)


# --- named profiles -----------------------------------------------------------------------
#: The paper's Table 3 "ARW" column is labelled deg/sqrt(h).  Read literally,
#: 0.8523 deg/sqrt(h); read as the Allan deviation at tau = 1 s in deg/h, i.e.
#: a noise density of 0.8523 deg/h/sqrt(Hz) = 0.8523/60 = 0.014205 deg/sqrt(h).
#: The profile uses the second reading because (a) the paper puts the Allan
#: minimum near 20 min: with N = 0.0142 deg/sqrt(h) and B = 0.0576 deg/h the
#: white and flicker lines cross at tau ~ 500 s, with the literal reading only
#: at ~1e6 s; (b) its measured raw 3-min azimuth errors (max 56.3 arcmin over
#: 36 positions) match sigma ~ 16 arcmin of the second reading, against ~16 deg
#: of the literal one; (c) a navigation-grade FOG (TRS500 class) has ARW of
#: order 0.01 deg/sqrt(h).
IMU500_ARW_LITERAL_DEG_SQRT_H = 0.8523
IMU500_ARW_DEG_SQRT_H = 0.8523 / 60.0
IMU500_THETA = 0.0576
#: The paper's raw bias instability, 0.0781 deg/h, is an Allan read-off (the curve's
#: minimum / 0.664).  The imu500 curve is a bowl -- white noise and rate random walk
#: overlap the flicker floor near the minimum -- so the read-off exceeds the flicker
#: coefficient: B = 0.0781 itself would read 0.0944 deg/h.  The model coefficient
#: 0.0576 deg/h is the one whose curve reads the paper's 0.0781 deg/h; its minimum then
#: lies at 20 min, where the paper puts it (closed form: ``tests/test_noise.py``).
IMU500_BIAS_INSTABILITY_READOFF_DEG_H = 0.0781
IMU500_BIAS_INSTABILITY_DEG_H = 0.0576
#: Not given by the paper: chosen so the Allan minimum falls at 20 min as the
#: paper states (tau_min = sqrt(3) N / K with N = 0.8523 deg/h*sqrt(s)).
IMU500_RRW_DEG_H_SQRT_H = math.sqrt(3.0) * 0.8523 / 1200.0 * 60.0
#: Not given by the paper: the flat (bias-instability) part of the Allan curve is
#: taken to run from 10 s to 2000 s, ending near the paper's 20-min minimum.  With
#: it the GLS heading bound at 21 deg N falls below the manufacturer's 19.29 arcmin
#: after about 6 min of static data (340 s), within the SINS500K's 10-min spec.
IMU500_FLICKER_TAU_MAX_S = 2000.0
#: Not given by the paper: a navigation-grade accelerometer, 50 ug/sqrt(Hz).
IMU500_ACCEL_VRW_M_S_SQRT_H = 50.0 * units.MICRO_G * 60.0

_IMU500_GYRO = GyroNoise(
    arw_deg_sqrt_h=IMU500_ARW_DEG_SQRT_H,
    ma1_theta=IMU500_THETA,
    bias_instability_deg_h=IMU500_BIAS_INSTABILITY_DEG_H,
    flicker_tau_min_s=10.0,
    flicker_tau_max_s=IMU500_FLICKER_TAU_MAX_S,
    rrw_deg_h_sqrt_h=IMU500_RRW_DEG_H_SQRT_H,
)

PROFILES = {
    "imu500": ImuProfile(
        name="imu500",
        description=(
            "Optolink IMU500 as identified in the paper: Table 3 input row (ARW read as "
            "0.8523 deg/h/sqrt(Hz) = 0.0142 deg/sqrt(h); bias instability coefficient 0.0576 deg/h, "
            "whose Allan curve reads the table's 0.0781 deg/h), MA(1) theta = 0.0576 (Table 2); "
            "flicker flat 10..2000 s and RRW chosen for the 20-min Allan minimum; "
            "sample rate 100 Hz and accelerometers (50 ug/sqrt(Hz)) assumed."
        ),
        gyro=_same3(_IMU500_GYRO),
        accel=_same3(AccelNoise(vrw_m_s_sqrt_h=IMU500_ACCEL_VRW_M_S_SQRT_H)),
        default_rate_hz=100.0,
    ),
    "imu500-white": ImuProfile(
        name="imu500-white",
        description=(
            "The imu500 white rate noise and its MA(1) colouring only (ARW 0.0142 deg/sqrt(h), "
            "theta = 0.0576): no bias instability, no RRW; the case where averaging is optimal."
        ),
        gyro=_same3(GyroNoise(arw_deg_sqrt_h=IMU500_ARW_DEG_SQRT_H, ma1_theta=IMU500_THETA)),
        accel=_same3(AccelNoise(vrw_m_s_sqrt_h=IMU500_ACCEL_VRW_M_S_SQRT_H)),
        default_rate_hz=100.0,
    ),
    "kvh1750": ImuProfile(
        name="kvh1750",
        description=(
            "KVH 1750 tactical FOG IMU, datasheet maxima: gyro ARW 0.012 deg/sqrt(h), bias "
            "instability 0.05 deg/h; accelerometer 0.12 mg/sqrt(Hz), bias 0.05 mg (1 sigma, "
            "drawn at power-on); 1000 Hz."
        ),
        gyro=_same3(GyroNoise(arw_deg_sqrt_h=0.012, bias_instability_deg_h=0.05,
                              flicker_tau_min_s=10.0, flicker_tau_max_s=1.0e4)),
        accel=_same3(AccelNoise(vrw_m_s_sqrt_h=0.12 * units.MILLI_G * 60.0,
                                bias_sigma_m_s2=0.05 * units.MILLI_G)),
        default_rate_hz=1000.0,
    ),
    "ideal": ImuProfile(name="ideal", description="No errors at all (noise-free IMU).", default_rate_hz=100.0),
}


def profile_names() -> list:
    """Names of the built-in profiles."""
    return sorted(PROFILES)


def get_profile(name: str) -> ImuProfile:
    """Built-in profile by name.

    Raises
    ------
    ValueError
        If ``name`` is not a built-in profile (the message lists them).
    """
    try:
        return PROFILES[name]
    except (KeyError, TypeError):
        raise ValueError(f"profile must be one of {', '.join(profile_names())}; got {name!r}") from None


# --- the model ----------------------------------------------------------------------------
class FlickerComponents(NamedTuple):
    """Gauss-Markov approximation of flicker noise.

    correlation_times_s : (M,) correlation times T_j [s]
    sigma : (M,) standard deviation of each process [rad/s]
    """

    correlation_times_s: np.ndarray
    sigma: np.ndarray


#: smoothness penalty on the interior component variances of the flicker fit
_FLICKER_SMOOTHING = 0.03
#: tau points per fit of the flicker component variances
_FLICKER_FIT_POINTS = 200


def gm_allan_variance(sigma2, correlation_time_s, tau_s):
    """Allan variance of a first-order Gauss-Markov process of variance ``sigma2`` [u^2].

    ``sigma2 (T / tau)^2 (2 x - 3 + 4 exp(-x) - exp(-2 x))`` with ``x = tau / T`` (the
    continuous-time form; exact for T much longer than the sample interval), [4].
    """
    x = np.asarray(tau_s, dtype=float) / correlation_time_s
    return sigma2 * (4.0 * np.exp(-x) - np.exp(-2.0 * x) + 2.0 * x - 3.0) / (x * x)


def allan_variance_of(gyro: GyroNoise, tau_s):
    """Closed-form Allan variance [(rad/s)^2] of one axis' white, flicker and rate-random-walk terms.

    ``N^2 / tau`` (white noise at its Allan level) plus the Gauss-Markov sum of the flicker
    (:func:`gm_allan_variance`) plus ``K^2 tau / 3`` (IEEE Std 952 C.1); quantisation, ramp and
    the deterministic terms are left out.
    """
    tau = np.asarray(tau_s, dtype=float)
    n = gyro.arw_deg_sqrt_h * units.DEG_PER_SQRT_H
    k = gyro.rrw_deg_h_sqrt_h * units.DEG_PER_H_PER_SQRT_H
    total = n * n / tau + k * k * tau / 3.0
    if gyro.bias_instability_deg_h > 0:
        comps = flicker_components(gyro.bias_instability_deg_h * units.DEG_PER_H, gyro.flicker_tau_min_s,
                                   gyro.flicker_tau_max_s)
        for s, t in zip(comps.sigma, comps.correlation_times_s):
            total = total + gm_allan_variance(s * s, t, tau)
    return total


@functools.lru_cache(maxsize=64)
def _flicker_fit(tau_min_s: float, tau_max_s: float):
    t_lo = tau_min_s / _GM_ALLAN_PEAK
    t_hi = tau_max_s / _GM_ALLAN_PEAK
    decades = math.log10(t_hi / t_lo)
    m = max(2, int(math.ceil(decades * _GM_PER_DECADE)) + 1)
    times = np.geomspace(t_lo, t_hi, m)
    base = math.log(times[1] / times[0]) / math.pi
    taus = np.geomspace(tau_min_s, tau_max_s, _FLICKER_FIT_POINTS)
    target = _FLICKER_ALLAN_FACTOR**2
    a = np.column_stack([gm_allan_variance(1.0, t, taus) for t in times]) / target
    rows = [np.zeros(m)] * 0
    for i in range(1, m - 3):  # second differences of the interior variances
        r = np.zeros(m)
        r[i:i + 3] = (1.0, -2.0, 1.0)
        rows.append(r * _FLICKER_SMOOTHING / base)
    lhs = np.vstack([a] + rows) if rows else a
    rhs = np.concatenate([np.ones(len(taus)), np.zeros(len(rows))])
    w, _ = nnls(lhs, rhs)
    keep = w > 1e-9 * w.max()
    return times[keep], np.sqrt(w[keep])


def flicker_components(bias_instability: float, tau_min_s: float, tau_max_s: float) -> FlickerComponents:
    """Gauss-Markov processes whose sum has the Allan deviation of flicker rate noise.

    Parameters
    ----------
    bias_instability : float
        Flicker coefficient B [rad/s] (two-sided PSD ``B^2 / (2 pi f)``,
        IEEE Std 952 C.1.3; Allan floor 0.664 B).
    tau_min_s, tau_max_s : float
        Allan tau range [s] over which the deviation is flat at 0.664 B.

    Returns
    -------
    FlickerComponents
        Correlation times (three per decade from ``tau_min / 1.89`` to ``tau_max / 1.89``,
        those the fit leaves a variance) and standard deviations ``B sqrt(w_j)``, with
        ``w_j`` fitted by non-negative least squares (a small smoothness penalty on the
        interior) so that the Allan deviation of the sum, :func:`gm_allan_variance`, is
        0.664 B within 2.5 % for tau in [tau_min_s, tau_max_s] (see the module docstring).
    """
    times, factors = _flicker_fit(float(tau_min_s), float(tau_max_s))
    return FlickerComponents(times.copy(), bias_instability * factors)


class ImuRecord(NamedTuple):
    """Sampled IMU output.

    time_s : (n,) time since power-on [s]
    gyro : (n, 3) angular rate [rad/s]
    accel : (n, 3) specific force [m/s^2]
    """

    time_s: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray


def seed_from(rng) -> int:
    """The counter-generator seed of ``rng``: an integer seed itself, else one drawn from a Generator.

    Parameters
    ----------
    rng : int, numpy.random.Generator or CounterRng
        An integer ``0 <= rng < 2**64`` is the seed; a Generator gives one 64-bit draw
        (deterministic for a seeded Generator).
    """
    if isinstance(rng, CounterRng):
        return rng.seed
    if isinstance(rng, np.random.Generator):
        return int(rng.integers(0, 2**64, dtype=np.uint64))
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) and 0 <= int(rng) < 2**64:
        return int(rng)
    raise ValueError(f"rng must be an integer seed 0 .. 2**64-1, a numpy.random.Generator or a CounterRng, got {rng!r}")


#: samples generated per kernel call (bounds the temporary normal-deviate block)
_CHUNK = 65536
#: streams of the per-sample draws: white e (x, y, z), RRW steps, accelerometer noise, then the
#: Gauss-Markov components of x, y and z in order
STREAM_WHITE, STREAM_RRW, STREAM_ACCEL, STREAM_GM = 0, 3, 6, 9
#: power-on draws: gyro run-to-run bias (x, y, z), accelerometer run-to-run bias, e_{-1}, then the
#: initial Gauss-Markov states in the stream order of the per-sample draws
POWER_ON_TURN_ON, POWER_ON_ACCEL, POWER_ON_E_PREV, POWER_ON_GM = 0, 3, 6, 9



@jit
def _compose_kernel(k_start, n, w, true_gyro, true_accel, dt, sig_e, theta, rrw_step, ramp, quant, bias, turn_on,
                    warm_amp, warm_tau, gyro_m, gm_start, gm_count, gm_a, gm_b, accel_sig, accel_bias,
                    accel_turn_on, accel_m, e_prev, gm_state, rrw_state, quant_residual, gyro_out,
                    accel_out):  # pragma: no cover - compiled; tested via results
    """Sensed samples k_start .. k_start + n - 1 from the deviates w (n, streams); the native FogImu
    (fmu/native/core/fc_noise.c) performs the same operations in the same order."""
    err = np.empty(3)
    have_white = w.shape[1] > 0
    for i in range(n):
        t = float(k_start + i) * dt
        for ax in range(3):
            y = 0.0
            if have_white:
                e = w[i, STREAM_WHITE + ax]
                y = sig_e[ax] * (e + theta[ax] * e_prev[ax])
                e_prev[ax] = e
                rrw_state[ax] = rrw_state[ax] + rrw_step[ax] * w[i, STREAM_RRW + ax]
                y = y + rrw_state[ax]
                for j in range(gm_start[ax], gm_start[ax] + gm_count[ax]):
                    gm_state[j] = gm_a[j] * gm_state[j] + gm_b[j] * w[i, STREAM_GM + j]
                    y = y + gm_state[j]
            y = y + ((bias[ax] + turn_on[ax]) + ramp[ax] * t)
            if warm_amp[ax] != 0.0:
                y = y + warm_amp[ax] * math.exp(-t / warm_tau[ax])
            err[ax] = y
        for r in range(3):
            rate = (gyro_m[r, 0] * true_gyro[i, 0] + gyro_m[r, 1] * true_gyro[i, 1]) + gyro_m[r, 2] * true_gyro[i, 2]
            rate = rate + err[r]
            q = quant[r]
            if q != 0.0:
                angle = quant_residual[r] + rate * dt
                c = np.rint(angle / q)
                rate = c * q / dt
                quant_residual[r] = angle - c * q
            gyro_out[i, r] = rate
            f = (accel_m[r, 0] * true_accel[i, 0] + accel_m[r, 1] * true_accel[i, 1]) + accel_m[r, 2] * true_accel[i, 2]
            f = (f + accel_bias[r]) + accel_turn_on[r]
            if have_white:
                f = f + accel_sig[r] * w[i, STREAM_ACCEL + r]
            accel_out[i, r] = f


class ImuModel:
    """Stateful 3-axis FOG IMU that turns true readings into sensed ones.

    Sample k (since power-on) depends only on the seed, the profile, the rate and the
    true readings of samples 0..k: blocks of any length give the same samples bit for
    bit (the random deviates come from :mod:`fogcompass.model.rng`, indexed by sample
    and noise term, and every recursion runs sample by sample).  The native FogImu FMU
    draws from the same generator with the same layout and computes the same operations
    in the same order, so it reproduces these samples (to the last bits of libm's exp).
    The full state can be exported and restored, which repeats the output bit for bit.

    Parameters
    ----------
    profile : ImuProfile
        Error model.
    sample_rate_hz : float
        Output sample rate fs [Hz]; the white-noise level scales with it.
    rng : int, numpy.random.Generator or CounterRng
        The counter generator's seed (an integer ``0 <= seed < 2**64``), or a Generator
        from which one seed is drawn (:func:`seed_from`).

    Notes
    -----
    The MA(1) theta of a profile is defined per sample: at a sample rate other
    than ``profile.default_rate_hz`` the same theta is applied to the new
    sample sequence.  Noise terms of zero amplitude are not drawn (the layout
    of the others does not change).
    """

    def __init__(self, profile: ImuProfile, sample_rate_hz: float, rng):
        if not isinstance(profile, ImuProfile):
            raise ValueError(f"profile must be an ImuProfile, got {profile!r}")
        if not (isinstance(sample_rate_hz, (int, float)) and math.isfinite(sample_rate_hz) and sample_rate_hz > 0):
            raise ValueError(f"sample_rate_hz must be a finite number > 0, got {sample_rate_hz!r}")
        self.profile = profile
        self.sample_rate_hz = float(sample_rate_hz)
        self.dt = 1.0 / self.sample_rate_hz
        self.seed = seed_from(rng)
        self._rng = CounterRng(self.seed)
        p = imu_parameters(profile, self.sample_rate_hz)
        self._p = p
        self._streams = p.streams
        # power-on draws
        pw = self._rng.normals(POWER_ON, 0, 1, np.arange(p.streams)) if p.streams else np.zeros((1, 0))
        z = pw[0] if p.streams else np.zeros(STREAM_GM)
        self._turn_on = p.turn_on_sigma * z[POWER_ON_TURN_ON:POWER_ON_TURN_ON + 3] if p.streams else np.zeros(3)
        self._accel_turn_on = p.accel_turn_on_sigma * z[POWER_ON_ACCEL:POWER_ON_ACCEL + 3] if p.streams else np.zeros(3)
        self._e_prev = z[POWER_ON_E_PREV:POWER_ON_E_PREV + 3].copy() if p.streams else np.zeros(3)
        self._gm_state = p.gm_sigma * z[POWER_ON_GM:POWER_ON_GM + p.gm_a.size] if p.streams else np.zeros(0)
        self._rrw_state = np.zeros(3)
        self._quant_residual = np.zeros(3)
        self._k = 0  # samples generated since power-on

    @property
    def samples_generated(self) -> int:
        """Number of samples generated since power-on."""
        return self._k

    @property
    def parameters(self) -> "ImuParameters":
        """The per-sample constants of the model (SI units)."""
        return self._p

    def gyro_errors(self, n: int) -> np.ndarray:
        """Additive gyro errors of the next ``n`` samples (bias, drift, noise), without the quantiser.

        Advances the model like :meth:`generate` of a noise-free, error-free truth would
        (scale factor, misalignment and quantisation are left out).

        Returns
        -------
        numpy.ndarray, shape (n, 3)
            [rad/s].
        """
        if not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n must be an integer >= 0, got {n!r}")
        saved = self._p
        p = saved._replace(gyro_m=np.eye(3), accel_m=np.eye(3), quant=np.zeros(3))
        self._p = p
        try:
            return self.generate(np.zeros((int(n), 3)), np.zeros((int(n), 3))).gyro
        finally:
            self._p = saved

    def generate(self, true_gyro, true_accel) -> ImuRecord:
        """Sensed readings for the next block of true readings.

        Parameters
        ----------
        true_gyro : array_like, shape (n, 3)
            True angular rate w.r.t. inertial space, body axes [rad/s], one row
            per output sample (the mean rate over the sample interval).
        true_accel : array_like, shape (n, 3)
            True specific force, body axes [m/s^2].

        Returns
        -------
        ImuRecord
            ``time_s`` (n,) since power-on of each sample, ``gyro`` (n, 3)
            [rad/s], ``accel`` (n, 3) [m/s^2].
        """
        wg = np.ascontiguousarray(true_gyro, dtype=float)
        fa = np.ascontiguousarray(true_accel, dtype=float)
        if wg.ndim != 2 or wg.shape[1] != 3:
            raise ValueError(f"true_gyro must have shape (n, 3), got {wg.shape}")
        if fa.shape != wg.shape:
            raise ValueError(f"true_accel must have the shape of true_gyro {wg.shape}, got {fa.shape}")
        for name, arr in (("true_gyro", wg), ("true_accel", fa)):
            if not np.all(np.isfinite(arr)):
                bad = int(np.argwhere(~np.isfinite(arr))[0][0])
                raise ValueError(f"{name} must be finite; row {bad} is {arr[bad].tolist()}")
        n = wg.shape[0]
        t = (self._k + np.arange(n)) * self.dt
        gyro = np.empty((n, 3))
        accel = np.empty((n, 3))
        p = self._p
        for lo in range(0, n, _CHUNK):
            m = min(_CHUNK, n - lo)
            k = self._k + lo
            w = self._rng.normals(SAMPLE, k, m, np.arange(p.streams)) if p.streams else np.zeros((m, 0))
            _compose_kernel(k, m, w, wg[lo:lo + m], fa[lo:lo + m], self.dt, p.sig_e, p.theta, p.rrw_step, p.ramp,
                            p.quant, p.bias, self._turn_on, p.warm_amp, p.warm_tau, p.gyro_m, p.gm_start,
                            p.gm_count, p.gm_a, p.gm_b, p.accel_sig, p.accel_bias, self._accel_turn_on, p.accel_m,
                            self._e_prev, self._gm_state, self._rrw_state, self._quant_residual,
                            gyro[lo:lo + m], accel[lo:lo + m])
        self._k += n
        return ImuRecord(t, gyro, accel)

    # --- state export / restore ----------------------------------------------------------
    def get_state(self) -> dict:
        """Full internal state (copies): sample count, recursions, power-on draws."""
        return {
            "seed": self.seed,
            "e_prev": self._e_prev.copy(),
            "gm_state": self._gm_state.copy(),
            "rrw_state": self._rrw_state.copy(),
            "quant_residual": self._quant_residual.copy(),
            "k": self._k,
            "turn_on": self._turn_on.copy(),
            "accel_turn_on": self._accel_turn_on.copy(),
        }

    def set_state(self, state: dict) -> None:
        """Restore a state from :meth:`get_state` (of a model with the same profile and rate)."""
        gm = np.array(state["gm_state"], dtype=float).reshape(-1)
        if gm.shape != self._gm_state.shape:
            raise ValueError(f"state has {gm.size} Gauss-Markov states, this model {self._gm_state.size}")
        self.seed = int(state["seed"])
        self._rng = CounterRng(self.seed)
        self._e_prev = np.array(state["e_prev"], dtype=float)
        self._gm_state = gm
        self._rrw_state = np.array(state["rrw_state"], dtype=float)
        self._quant_residual = np.array(state["quant_residual"], dtype=float)
        self._k = int(state["k"])
        self._turn_on = np.array(state["turn_on"], dtype=float)
        self._accel_turn_on = np.array(state["accel_turn_on"], dtype=float)


class ImuParameters(NamedTuple):
    """Per-sample constants of :class:`ImuModel` at one sample rate (SI; arrays per axis x, y, z).

    sig_e : white innovation std sigma_e = N sqrt(fs) / (1 + theta) [rad/s]
    theta : MA(1) coefficient
    rrw_step : RRW step std K sqrt(dt) [rad/s]
    ramp : rate ramp [rad/s^2]
    quant : quantiser step sqrt(12) Q [rad] (0: none)
    bias : fixed bias [rad/s]
    turn_on_sigma : run-to-run bias 1-sigma [rad/s]
    warm_amp, warm_tau : warm-up drift amplitude [rad/s] and time constant [s]
    gyro_m : (3, 3) I + diag(scale factor) + misalignment
    gm_start, gm_count : (3,) first index and number of each axis' Gauss-Markov components
    gm_a, gm_b, gm_sigma : (M,) decay exp(-dt/T_j), drive sigma_j sqrt(1 - a_j^2), stationary sigma_j
    accel_sig, accel_bias, accel_turn_on_sigma : accelerometer white std, fixed bias, run-to-run 1-sigma [m/s^2]
    accel_m : (3, 3) I + diag(scale factor) + misalignment
    streams : number of per-sample deviate streams (0: noise-free, nothing is drawn)
    """

    sig_e: np.ndarray
    theta: np.ndarray
    rrw_step: np.ndarray
    ramp: np.ndarray
    quant: np.ndarray
    bias: np.ndarray
    turn_on_sigma: np.ndarray
    warm_amp: np.ndarray
    warm_tau: np.ndarray
    gyro_m: np.ndarray
    gm_start: np.ndarray
    gm_count: np.ndarray
    gm_a: np.ndarray
    gm_b: np.ndarray
    gm_sigma: np.ndarray
    accel_sig: np.ndarray
    accel_bias: np.ndarray
    accel_turn_on_sigma: np.ndarray
    accel_m: np.ndarray
    streams: int


def imu_parameters(profile: ImuProfile, sample_rate_hz: float) -> ImuParameters:
    """The per-sample constants of ``profile`` at ``sample_rate_hz`` (scalar libm arithmetic, so the
    native FogImu, which evaluates the same expressions, gets the same bits)."""
    fs = float(sample_rate_hz)
    dt = 1.0 / fs
    g = profile.gyro
    sig_e = np.array([x.arw_deg_sqrt_h * units.DEG_PER_SQRT_H * math.sqrt(fs) / (1.0 + x.ma1_theta) for x in g])
    theta = np.array([float(x.ma1_theta) for x in g])
    rrw_step = np.array([x.rrw_deg_h_sqrt_h * units.DEG_PER_H_PER_SQRT_H * math.sqrt(dt) for x in g])
    ramp = np.array([x.rate_ramp_deg_h_h * units.DEG_PER_H_PER_H for x in g])
    quant = np.array([x.quantization_arcsec * units.ARCSEC * math.sqrt(12.0) for x in g])
    bias = np.array([x.bias_deg_h * units.DEG_PER_H for x in g])
    turn_on = np.array([x.turn_on_bias_sigma_deg_h * units.DEG_PER_H for x in g])
    warm_amp = np.array([x.warmup_drift_deg_h * units.DEG_PER_H for x in g])
    warm_tau = np.array([float(x.warmup_time_constant_s) for x in g])
    gyro_m = _sensor_matrix([x.scale_factor_ppm for x in g], profile.gyro_misalignment_mrad)
    a_list, b_list, s_list, start, count = [], [], [], [], []
    for x in g:
        start.append(len(a_list))
        if x.bias_instability_deg_h > 0:
            comps = flicker_components(x.bias_instability_deg_h * units.DEG_PER_H, x.flicker_tau_min_s,
                                       x.flicker_tau_max_s)
            for t_j, s_j in zip(comps.correlation_times_s, comps.sigma):
                a_j = math.exp(-dt / float(t_j))
                a_list.append(a_j)
                b_list.append(float(s_j) * math.sqrt(1.0 - a_j * a_j))
                s_list.append(float(s_j))
        count.append(len(a_list) - start[-1])
    acc = profile.accel
    accel_sig = np.array([x.vrw_m_s_sqrt_h * units.M_S_PER_SQRT_H * math.sqrt(fs) for x in acc])
    accel_bias = np.array([float(x.bias_m_s2) for x in acc])
    accel_turn_on = np.array([float(x.bias_sigma_m_s2) for x in acc])
    accel_m = _sensor_matrix([x.scale_factor_ppm for x in acc], profile.accel_misalignment_mrad)
    noisy = (np.any(sig_e) or np.any(rrw_step) or a_list or np.any(turn_on) or np.any(accel_sig)
             or np.any(accel_turn_on))
    streams = STREAM_GM + len(a_list) if noisy else 0
    return ImuParameters(sig_e, theta, rrw_step, ramp, quant, bias, turn_on, warm_amp, warm_tau, gyro_m,
                         np.array(start, dtype=np.int64), np.array(count, dtype=np.int64), np.array(a_list),
                         np.array(b_list), np.array(s_list), accel_sig, accel_bias, accel_turn_on, accel_m,
                         int(streams))


def _sensor_matrix(scale_ppm, misalignment_mrad) -> np.ndarray:
    m = np.asarray(misalignment_mrad, dtype=float) * units.MRAD
    out = m.copy()
    for i in range(3):
        out[i, i] = 1.0 + scale_ppm[i] * units.PPM
    return out


def simulate_imu(profile: ImuProfile, sample_rate_hz: float, latitude: float, roll, pitch, heading,
                 body_rate=None, rng=0, height: float = 0.0) -> ImuRecord:
    """IMU output along an attitude trajectory.

    Parameters
    ----------
    profile : ImuProfile
        Error model.
    sample_rate_hz : float
        Sample rate [Hz].
    latitude : float
        Latitude [rad].
    roll, pitch, heading : array_like, shape (n,)
        Attitude at each sample [rad].
    body_rate : array_like, shape (n, 3), optional
        Body rate relative to NED in body axes [rad/s] (default zero).
    rng : numpy.random.Generator or int
        Generator or seed.
    height : float
        Ellipsoidal height [m].

    Returns
    -------
    ImuRecord
    """
    roll, pitch, heading = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (roll, pitch, heading))
    roll, pitch, heading = np.broadcast_arrays(roll, pitch, heading)
    n = roll.shape[0]
    rate = np.zeros((n, 3)) if body_rate is None else np.asarray(body_rate, dtype=float)
    truth = ideal_imu(latitude, roll, pitch, heading, rate, height)
    model = ImuModel(profile, sample_rate_hz, rng)
    return model.generate(truth.gyro, truth.accel)


def simulate_static(profile: ImuProfile, duration_s: float, sample_rate_hz: float, latitude: float,
                    heading: float, pitch: float = 0.0, roll: float = 0.0, rng=0, height: float = 0.0) -> ImuRecord:
    """IMU output of a static unit.

    Parameters
    ----------
    profile : ImuProfile
        Error model.
    duration_s : float
        Record length [s] (``round(duration_s * sample_rate_hz)`` samples).
    sample_rate_hz : float
        Sample rate [Hz].
    latitude, heading, pitch, roll : float
        Site latitude and the unit's attitude [rad].
    rng : numpy.random.Generator or int
        Generator or seed.
    height : float
        Ellipsoidal height [m].

    Returns
    -------
    ImuRecord
    """
    n = static_samples(duration_s, sample_rate_hz)
    truth = ideal_imu(latitude, roll, pitch, heading, height=height)
    model = ImuModel(profile, sample_rate_hz, rng)
    return model.generate(np.tile(truth.gyro, (n, 1)), np.tile(truth.accel, (n, 1)))


def static_samples(duration_s: float, sample_rate_hz: float) -> int:
    """``round(duration_s * sample_rate_hz)``, checked (finite, > 0, at least one sample)."""
    if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"duration_s must be a finite number > 0, got {duration_s!r}")
    if not (isinstance(sample_rate_hz, (int, float)) and math.isfinite(sample_rate_hz) and sample_rate_hz > 0):
        raise ValueError(f"sample_rate_hz must be a finite number > 0, got {sample_rate_hz!r}")
    product = duration_s * sample_rate_hz
    if not math.isfinite(product):
        raise ValueError(f"duration_s * sample_rate_hz = {duration_s!r} s x {sample_rate_hz!r} Hz is not a finite "
                         "number of samples")
    n = int(round(product))
    if n < 1:
        raise ValueError(f"duration_s * sample_rate_hz must give at least one sample, got {duration_s!r} s at "
                         f"{sample_rate_hz!r} Hz")
    return n


def simulate_static_chunks(profile: ImuProfile, duration_s: float, sample_rate_hz: float, latitude: float,
                           heading: float, pitch: float = 0.0, roll: float = 0.0, rng=0, height: float = 0.0,
                           chunk: int = 65536):
    """:func:`simulate_static` as an iterator of :class:`ImuRecord` chunks of ``chunk`` samples (the last one
    shorter): the same samples, in memory bounded by the chunk whatever the duration."""
    n = static_samples(duration_s, sample_rate_hz)
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk!r}")
    truth = ideal_imu(latitude, roll, pitch, heading, height=height)
    model = ImuModel(profile, sample_rate_hz, rng)
    done = 0
    while done < n:
        m = min(chunk, n - done)
        yield model.generate(np.tile(truth.gyro, (m, 1)), np.tile(truth.accel, (m, 1)))
        done += m
