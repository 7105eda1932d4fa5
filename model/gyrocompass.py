"""Static gyrocompassing: levelling and heading from averaged gyro and accelerometer signals.

Procedure (for an alignment time T after power-on, samples 0..n_T-1)
--------------------------------------------------------------------
1. Levelling: roll and pitch from the mean specific force,
   ``roll = atan2(-f_y, -f_z)``, ``pitch = atan2(f_x, sqrt(f_y^2 + f_z^2))``.
2. Earth-rate components: the three gyro signals are reduced to three constant
   estimates by one of the estimators of :mod:`fogcompass.model.estimators`
   (``raw``, ``okf``, ``swakf``, ``best``; :class:`~fogcompass.model.estimators.Method`), prepared on the record and
   evaluated at each alignment time.
3. Heading (:class:`Formula`):

   ``atan2``  the gyro vector is levelled, ``w_L = Ry(pitch) Rx(roll) w_b``
              (so ``w_L = U [cos(lat) cos(psi), -cos(lat) sin(psi), -sin(lat)]``),
              and ``psi = atan2(-w_L,y, w_L,x)``: valid at every heading;
   ``acos``   the paper's eq. 9 from the x gyro and the pitch,
              ``psi = acos((W_x - U sin(pitch) sin(lat)) / (U cos(pitch) cos(lat)))``
              (exact with roll: the x axis does not move with roll).  It gives
              psi and 360 deg - psi; the sign of the levelled y rate picks one.
              Its error is that of W_x divided by ``|sin(psi)|``: it loses all
              accuracy near 0 and 180 deg, where the y gyro also cannot pick
              the branch reliably.

Uncertainty
-----------
Every estimator is linear in the samples for given gains, ``sum_i w_i z_i``,
so its error variance is ``w^T C w`` (:mod:`fogcompass.model.covariance`)
with the weights of the estimator actually used (its weight terms,
:meth:`fogcompass.model.estimators.Estimator.weight_terms`).  C combines what the data show
and what they cannot show: the white level and MA(1) theta are estimated from
the samples themselves (variance and lag-1 autocorrelation); bias
instability, rate random walk and run-to-run bias -- invisible in a few
minutes of data -- come from the noise prior (a
:class:`~fogcompass.model.noise.GyroNoise`, e.g. the sensor's profile).
Without a prior only the white part is counted.  The heading sigma propagates
the variances of the six estimated means through the heading formula by a
central-difference Jacobian.  'Aligned' means ``sigma <= required accuracy``
(default 0.3 deg * sec(lat), the SINS500K specification), the motion test has
decided that the input is static and, for the filters, T >= 2 x the settling time.

What sigma and 'aligned' need (:data:`MIN_DECISION_BLOCKS`): the white level is
estimated from the data, so with fewer than 32 block means (samples, or the
step means a Gyrocompass FMU receives) sigma is infinite -- no estimate -- and
the motion test is undecided (``static`` False, ``motion_decided`` False), so
'aligned' cannot be raised on a record too short to check.  Levelling needs
gravity: a mean specific force outside 0.5 g .. 1.5 g
(:data:`LEVELLING_SPECIFIC_FORCE`, an unconnected or failed accelerometer)
gives an infinite sigma too, and so does motion (the static model does not
hold: the number would not be an uncertainty).

Limits
------
``|lat| > 80 deg`` (configurable) is refused: the horizontal Earth rate
``U cos(lat)`` that carries the heading information falls below 2.6 deg/h and
vanishes at the pole.  Motion (a segment-mean test on gyros and
accelerometers) warns, or raises with ``on_motion="error"``.

References
----------
.. [1] N. T. Yen, N. S. Long, V. D. Ket, J. Mil. Sci. Technol. 105 (2025) 52-59,
   eq. 9 and sections 3.2-3.3.
.. [2] D. H. Titterton, J. L. Weston, "Strapdown Inertial Navigation
   Technology", 2nd ed., IET (2004), sec. 10.2 (static alignment: levelling
   and gyrocompassing).
.. [3] P. D. Groves, "Principles of GNSS, Inertial, and Multisensor Integrated
   Navigation Systems", 2nd ed., Artech House (2013), sec. 5.6.
"""

from __future__ import annotations

import enum
import math
import warnings
from dataclasses import dataclass, field, replace

import numpy as np

from fogcompass.model import estimators, site, units
from fogcompass.model.angles import wrap as _wrap
from fogcompass.model.covariance import NoiseCovariance
from fogcompass.model.earth import EARTH_RATE
from fogcompass.model.estimators import EstimatorDesign, Method
from fogcompass.model.identify import THETA_LIMIT, white_from_moments
from fogcompass.model.noise import GyroNoise

__all__ = [
    "Method",
    "Formula",
    "MotionPolicy",
    "MotionWarning",
    "GyrocompassConfig",
    "Alignment",
    "AlignmentCurve",
    "MotionCheck",
    "level",
    "heading_atan2",
    "heading_acos",
    "heading_from_means",
    "required_accuracy",
    "check_latitude",
    "detect_motion",
    "align",
    "alignment_curve",
    "white_from_moments",
    "estimator_design",
    "motion_segment_length",
    "MOTION_SEGMENTS",
    "MIN_DECISION_BLOCKS",
    "MOTION_NOISE_EXCESS",
    "LEVELLING_SPECIFIC_FORCE",
    "sees_gravity",
    "THETA_LIMIT",
    "DEFAULT_MAX_LATITUDE_DEG",
    "DEFAULT_SETTLING_S",
]

DEFAULT_MAX_LATITUDE_DEG = 80.0
DEFAULT_SETTLING_S = site.SETTLING_S
DEFAULT_SWAKF_WINDOW_S = site.SWAKF_WINDOW_S
#: segment-mean test: a scatter this many times the noise-predicted one means motion
MOTION_THRESHOLD = 8.0
_GYRO_MOTION_FLOOR = 1e-3 * units.DEG_PER_H
_ACCEL_MOTION_FLOOR = 1e-5
#: least and most mean specific force [m/s^2] levelling accepts (0.5 g .. 1.5 g, g = 9.80665 m/s^2); outside it
#: the accelerometers do not see gravity (unconnected, failed, free fall) and sigma is infinite
LEVELLING_SPECIFIC_FORCE = (0.5 * 9.80665, 1.5 * 9.80665)


class Formula(str, enum.Enum):
    """Heading formula."""

    ATAN2 = "atan2"
    ACOS = "acos"


class MotionPolicy(str, enum.Enum):
    """What to do when the input is not static."""

    WARN = "warn"
    ERROR = "error"
    IGNORE = "ignore"


class MotionWarning(UserWarning):
    """The IMU moved during the alignment window."""


def _enum(cls, name, value):
    try:
        return cls(value)
    except ValueError:
        raise ValueError(f"{name} must be one of {', '.join(m.value for m in cls)}, got {value!r}") from None


def required_accuracy(latitude: float) -> float:
    """Default heading requirement, 0.3 deg * sec(lat) [rad] (SINS500K; 19.29 arcmin at 21.03 deg).

    :func:`fogcompass.model.site.requirement`.
    """
    return site.requirement(latitude)


def check_latitude(latitude: float, max_latitude_deg: float = DEFAULT_MAX_LATITUDE_DEG) -> None:
    """Refuse latitudes where gyrocompassing is impossible or meaningless.

    Raises
    ------
    ValueError
        Naming the latitude and the horizontal Earth rate left there.
    """
    if not (isinstance(latitude, (int, float)) and math.isfinite(latitude)):
        raise ValueError(f"latitude must be a finite number [rad], got {latitude!r}")
    lat_deg = math.degrees(latitude)
    if abs(lat_deg) > 90.0:
        raise ValueError(f"latitude_deg = {lat_deg:g} is not a latitude (expected -90..90)")
    if abs(lat_deg) > max_latitude_deg:
        horizontal = EARTH_RATE * math.cos(latitude) / units.DEG_PER_H
        raise ValueError(
            f"latitude_deg = {lat_deg:g} is outside the usable range |lat| <= {max_latitude_deg:g} deg: "
            f"the horizontal Earth rate is only {horizontal:.3g} deg/h there, too small to gyrocompass"
        )


@dataclass(frozen=True)
class GyrocompassConfig:
    """Settings of the gyrocompass.

    Attributes
    ----------
    latitude : float
        Site latitude [rad].
    method : Method or str
        ``raw``, ``okf``, ``swakf`` or ``best`` (default).
    formula : Formula or str
        ``atan2`` (default) or ``acos`` (the paper's eq. 9).
    required_accuracy : float or None
        Heading requirement [rad]; None means 0.3 deg * sec(lat).
    settling_s : float
        Filter settling time [s] (the paper: 2 min); also the SWAKF's N_start.
    swakf_window_s : float
        Sage window length [s].
    noise : GyroNoise or None
        Noise prior of the gyros: its bias instability, rate random walk and
        run-to-run bias enter sigma (and the ``best`` weights); its ARW and
        theta set the filters and the ``best`` weights.  None: white noise
        only, level and theta estimated from the first ``settling_s`` of data.
    accel_bias_sigma : float
        Run-to-run accelerometer bias 1-sigma [m/s^2] (levelling error).
    max_latitude_deg : float
        Usable latitude range.
    on_motion : MotionPolicy or str
        ``warn`` (default), ``error`` or ``ignore``.
    filter_options : tuple of (str, value)
        Extra keyword arguments of :meth:`~fogcompass.model.kalman.FilterConfig.from_noise`
        (``q_scaling``, ``residual``, ``process_noise`` ...).
    white_from_data : bool
        Take the white level and theta for the filters and the ``best``
        weights from the first ``settling_s`` of data even when a prior is
        given (the prior then supplies only the low-frequency terms) -- for
        inputs whose sampling differs from the prior's, such as the
        communication-step means an FMU receives.
    """

    latitude: float
    method: Method = Method.BEST
    formula: Formula = Formula.ATAN2
    required_accuracy: float | None = None
    settling_s: float = DEFAULT_SETTLING_S
    swakf_window_s: float = DEFAULT_SWAKF_WINDOW_S
    noise: GyroNoise | None = None
    accel_bias_sigma: float = 0.0
    max_latitude_deg: float = DEFAULT_MAX_LATITUDE_DEG
    on_motion: MotionPolicy = MotionPolicy.WARN
    filter_options: tuple = field(default_factory=tuple)
    white_from_data: bool = False

    def __post_init__(self):
        set_ = object.__setattr__
        check_latitude(self.latitude, self.max_latitude_deg)
        set_(self, "method", _enum(Method, "method", self.method))
        set_(self, "formula", _enum(Formula, "formula", self.formula))
        set_(self, "on_motion", _enum(MotionPolicy, "on_motion", self.on_motion))
        if self.required_accuracy is not None and not (math.isfinite(self.required_accuracy) and self.required_accuracy > 0):
            raise ValueError(f"required_accuracy must be > 0 [rad], got {self.required_accuracy!r}")
        for name in ("settling_s", "swakf_window_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0 [s], got {v!r}")
        if self.noise is not None and not isinstance(self.noise, GyroNoise):
            raise ValueError(f"noise must be a GyroNoise or None, got {self.noise!r}")
        if not (math.isfinite(self.accel_bias_sigma) and self.accel_bias_sigma >= 0):
            raise ValueError(f"accel_bias_sigma must be >= 0 [m/s^2], got {self.accel_bias_sigma!r}")
        if isinstance(self.filter_options, dict):
            set_(self, "filter_options", tuple(sorted(self.filter_options.items())))

    @property
    def requirement(self) -> float:
        """The heading requirement in force [rad]."""
        return required_accuracy(self.latitude) if self.required_accuracy is None else self.required_accuracy


# --- levelling and heading formulas ---------------------------------------------------------
def level(accel_mean):
    """Roll and pitch [rad] from the mean specific force, shape (..., 3) [m/s^2] (FRD)."""
    f = np.asarray(accel_mean, dtype=float)
    roll = np.arctan2(-f[..., 1], -f[..., 2])
    pitch = np.arctan2(f[..., 0], np.hypot(f[..., 1], f[..., 2]))
    return roll, pitch


def _levelled(gyro, roll, pitch):
    g = np.asarray(gyro, dtype=float)
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    wx, wy, wz = g[..., 0], g[..., 1], g[..., 2]
    # Rx(roll) then Ry(pitch): w_L = Ry Rx w_b
    y1 = cr * wy - sr * wz
    z1 = sr * wy + cr * wz
    x2 = cp * wx + sp * z1
    return x2, y1


def heading_atan2(gyro, roll, pitch):
    """Heading [rad, 0..2 pi) from the levelled horizontal Earth-rate components.

    Parameters
    ----------
    gyro : array_like, shape (..., 3)
        Mean angular rate, body FRD [rad/s].
    roll, pitch : float or array_like
        Attitude [rad].
    """
    x, y = _levelled(gyro, roll, pitch)
    return np.mod(np.arctan2(-y, x), 2.0 * np.pi)


@dataclass(frozen=True)
class AcosHeading:
    """Heading by the paper's eq. 9.

    heading : branch picked by the sign of the levelled y rate [rad]
    candidates : (psi, 2 pi - psi) [rad]
    argument : the acos argument before clipping to [-1, 1]
    gain : ``1 / |sin(psi)|``, the factor by which eq. 9 amplifies x-gyro errors
    """

    heading: float
    candidates: tuple
    argument: float
    gain: float


def heading_acos(gyro, roll, pitch, latitude) -> AcosHeading:
    """Heading by the paper's eq. 9 from the x gyro and the pitch, branch from the y gyro.

    Parameters
    ----------
    gyro : array_like, shape (3,)
        Mean angular rate, body FRD [rad/s].
    roll, pitch, latitude : float
        [rad].
    """
    g = np.asarray(gyro, dtype=float)
    arg = (g[0] - EARTH_RATE * math.sin(pitch) * math.sin(latitude)) / (EARTH_RATE * math.cos(pitch) * math.cos(latitude))
    psi = math.acos(min(1.0, max(-1.0, arg)))
    _, y = _levelled(g, roll, pitch)
    heading = psi if -y >= 0 else 2.0 * math.pi - psi
    s = abs(math.sin(psi))
    return AcosHeading(float(heading % (2.0 * math.pi)), (psi, (2.0 * math.pi - psi) % (2.0 * math.pi)),
                       float(arg), math.inf if s == 0 else 1.0 / s)


def heading_from_means(formula: Formula, gyro, accel, latitude) -> float:
    """The heading [rad] of ``formula`` from mean gyro (3,) [rad/s] and accelerometer (3,) [m/s^2] readings, levelled
    by the accelerometers, at ``latitude`` [rad]."""
    roll, pitch = level(accel)
    if formula is Formula.ATAN2:
        return float(heading_atan2(gyro, roll, pitch))
    return heading_acos(gyro, float(roll), float(pitch), latitude).heading


def sees_gravity(accel_mean) -> bool:
    """The mean specific force (3,) [m/s^2] has the magnitude of gravity (:data:`LEVELLING_SPECIFIC_FORCE`): the
    accelerometers can level (the native build's FC_LEVEL_F_MIN/MAX test, summed in the same order)."""
    lo, hi = LEVELLING_SPECIFIC_FORCE
    return bool(lo <= math.sqrt(sum(float(a) * float(a) for a in accel_mean)) <= hi)


def _heading_sigma(formula, gyro, accel, latitude, gyro_var, accel_var) -> float:
    """Propagate the variances of the six means through the heading formula (inf: no estimate, a heading
    that is not finite or a mean specific force outside :data:`LEVELLING_SPECIFIC_FORCE`)."""
    if not sees_gravity(accel):
        return math.inf
    base = heading_from_means(formula, gyro, accel, latitude)
    total = 0.0
    for vec, var, step in ((gyro, gyro_var, 1e-3 * EARTH_RATE), (accel, accel_var, 1e-6 * 9.8)):
        for i in range(3):
            if var[i] <= 0:
                continue
            up = np.array(vec, dtype=float)
            dn = np.array(vec, dtype=float)
            up[i] += step
            dn[i] -= step
            if vec is gyro:
                d = _wrap(heading_from_means(formula, up, accel, latitude) - heading_from_means(formula, dn, accel, latitude))
            else:
                d = _wrap(heading_from_means(formula, gyro, up, latitude) - heading_from_means(formula, gyro, dn, latitude))
            total += (float(d) / (2.0 * step)) ** 2 * var[i]
    if not math.isfinite(base):
        return math.inf
    return math.sqrt(total)


# --- motion --------------------------------------------------------------------------------
@dataclass(frozen=True)
class MotionCheck:
    """Result of the static test.

    Attributes
    ----------
    static : bool
        True only when the test decided and found no motion.
    gyro_ratio, accel_ratio : float
        Largest scatter of segment means over its noise-predicted value.
    message : str
    decided : bool
        False when the record is too short to test (fewer than :data:`MIN_DECISION_BLOCKS` samples); ``static``
        is False then.
    """

    static: bool
    gyro_ratio: float
    accel_ratio: float
    message: str
    decided: bool = True


#: the motion test cuts the record into MOTION_SEGMENTS..2*MOTION_SEGMENTS-1 segments of a power-of-two length
MOTION_SEGMENTS = 16
#: motion when the gyro noise level from (block) differences exceeds the prior's white level this many times
#: (motion within a block inflates the differences of block means; a static unit gives 0.9-1.4x)
MOTION_NOISE_EXCESS = 3.0
#: least number of block means (samples, or an FMU's step means) behind a white level and a motion decision:
#: with fewer, sigma is infinite and the motion test undecided, so 'aligned' stays false
MIN_DECISION_BLOCKS = 2 * MOTION_SEGMENTS


def motion_segment_length(n: int) -> int:
    """Segment length L of the motion test for n samples: the power of two with 16 L <= n < 32 L (1 below 32)."""
    seg = 1
    while 2 * MOTION_SEGMENTS * seg <= n:
        seg *= 2
    return seg


def detect_motion(gyro, accel, sample_rate_hz: float, segments: int = MOTION_SEGMENTS,
                  threshold: float = MOTION_THRESHOLD, gyro_allowance: float = 0.0,
                  gyro_white: float = 0.0) -> MotionCheck:
    """Segment-mean test for a static IMU.

    The record is cut into K segments of L samples, L the power of two with
    ``segments * L <= n < 2 * segments * L`` (so ``segments <= K < 2 segments``; a
    recursive implementation keeps 2 x ``segments`` running sums and merges them
    pairwise as the record doubles); on a static unit the scatter of the segment
    means of every axis is what the short-term noise predicts (estimated from first
    differences).  A ratio above ``threshold`` on any axis means motion (rotation,
    sway, vibration, a bump).

    Parameters
    ----------
    gyro : array_like, shape (n, 3) [rad/s]
    accel : array_like, shape (n, 3) [m/s^2]
    sample_rate_hz : float
    segments : int
        Least number of segments (default 16).
    gyro_allowance : float
        Extra allowed std of gyro segment means (slow bias wander) [rad/s].
    gyro_white : float
        The prior's white level of a sample difference over sqrt(2), ``s_e (1 + |theta|)`` [rad/s]; a gyro noise
        level above :data:`MOTION_NOISE_EXCESS` times it is motion too (0: not tested).
    """
    gyro = np.asarray(gyro, dtype=float)
    accel = np.asarray(accel, dtype=float)
    n = gyro.shape[0]
    seg = 1
    while 2 * segments * seg <= n:
        seg *= 2
    if n < 2 * segments:
        return MotionCheck(False, 0.0, 0.0, f"record too short for the motion test ({n} samples, "
                           f"{2 * segments} needed): undecided, not aligned", decided=False)
    count = n // seg
    ratios = []
    excess = 0.0
    for data, floor, allowance in ((gyro, _GYRO_MOTION_FLOOR, gyro_allowance), (accel, _ACCEL_MOTION_FLOOR, 0.0)):
        d = data[: seg * count].reshape(count, seg, 3)
        means = d.sum(axis=1) / seg
        noise = np.std(np.diff(data, axis=0), axis=0) / math.sqrt(2.0)
        predicted = np.sqrt(noise**2 / seg + allowance**2 + floor**2)
        ratios.append(float(np.max(np.std(means, axis=0) / predicted)))
        if data is gyro and gyro_white > 0:
            excess = float(np.max(noise)) / gyro_white
    static = max(ratios) <= threshold and excess <= MOTION_NOISE_EXCESS
    msg = ("static" if static else
           f"the IMU is not static: segment-mean scatter {ratios[0]:.1f}x (gyro) and {ratios[1]:.1f}x (accel) "
           f"the noise prediction, threshold {threshold:g}x; gyro noise {excess:.1f}x the prior's white level, "
           f"threshold {MOTION_NOISE_EXCESS:g}x")
    return MotionCheck(static, ratios[0], ratios[1], msg)


# --- the data's white level -----------------------------------------------------------------
class _WhiteLevel:
    """MA(1) white level and theta of the data at every sample count, from running sums per axis.

    The sums are of ``z - z_0`` (a shift leaves variance and autocovariance unchanged and avoids
    cancellation): ``S1 = sum z``, ``S2 = sum z^2``, ``S11 = sum_{k>=1} z_k z_{k-1}``.  With the
    mean ``m = S1 / n`` the centred moments are ``S2 - 2 m S1 + n m^2`` and
    ``S11 - m (2 S1 - z_0 - z_{n-1}) + (n - 1) m^2``, and
    :func:`~fogcompass.model.identify.white_from_moments` with blocks of one sample gives
    s_e and theta.
    """

    def __init__(self, gyro):
        self._shifted = shifted = gyro - gyro[0]
        self._c1 = np.cumsum(shifted, axis=0)
        self._c2 = np.cumsum(shifted * shifted, axis=0)
        self._c11 = np.concatenate([np.zeros((1, 3)), np.cumsum(shifted[1:] * shifted[:-1], axis=0)])

    def at(self, n: int, axis: int) -> tuple:
        """(s_e [rad/s], theta) of samples 0..n-1 of ``axis``."""
        s1, s2, s11 = self._c1[n - 1, axis], self._c2[n - 1, axis], self._c11[n - 1, axis]
        first, last = self._shifted[0, axis], self._shifted[n - 1, axis]
        mean = s1 / n
        big_s2 = s2 - 2.0 * mean * s1 + mean * mean * n
        big_s11 = s11 - mean * (2.0 * s1 - first - last) + (n - 1) * mean * mean
        return white_from_moments(big_s2, big_s11, n, n)


def estimator_design(config: GyrocompassConfig, sample_rate_hz: float, white: tuple | None = None,
                     capacity: int = 0) -> EstimatorDesign:
    """The :class:`~fogcompass.model.estimators.EstimatorDesign` of ``config``.

    With a noise prior (and ``white_from_data`` False) the prior designs everything; otherwise
    ``white`` -- (s_e [rad/s], theta) of the first ``settling_s`` of data -- sets the white
    level and theta (the prior, if any, then supplies only the low-frequency terms).

    Parameters
    ----------
    config : GyrocompassConfig
    sample_rate_hz : float
        [Hz].
    white : (float, float), optional
        Needed when ``config.noise`` is None or ``config.white_from_data``.
    capacity : int
        Longest record [samples] the cached gains should cover.
    """
    fs = float(sample_rate_hz)
    prior = config.noise
    if prior is not None and not config.white_from_data:
        cov = NoiseCovariance.from_gyro_noise(prior, fs)
        arw, theta = prior.arw_deg_sqrt_h * units.DEG_PER_SQRT_H, prior.ma1_theta
    else:
        if white is None:
            raise ValueError("white must be the (s_e, theta) of the data when config.noise is None or "
                             "config.white_from_data is set, got None")
        s_e, th = white
        if prior is not None:
            cov = NoiseCovariance.from_gyro_noise(prior, fs, white_sigma=max(s_e, 1e-30), theta=th)
        else:
            cov = NoiseCovariance(fs, max(s_e, 1e-30), th)
        arw, theta = cov.white_density, cov.theta
    return EstimatorDesign(fs, cov, arw, theta, config.settling_s, config.swakf_window_s,
                           config.filter_options, int(capacity))


class _Levelling:
    """Mean specific force and the variance of that mean at every sample count (running sums)."""

    def __init__(self, accel, bias_sigma: float):
        self._sum = np.cumsum(accel, axis=0)
        shifted = accel - accel[0]
        self._c1 = np.cumsum(shifted, axis=0)
        self._c2 = np.cumsum(shifted * shifted, axis=0)
        self._bias_var = bias_sigma**2

    def at(self, n: int) -> tuple:
        """(mean [m/s^2], variance of the mean [(m/s^2)^2]) of samples 0..n-1, shape (3,) each."""
        c1 = self._c1[n - 1]
        return self._sum[n - 1] / n, np.maximum(self._c2[n - 1] - c1 * c1 / n, 0.0) / n / n + self._bias_var


@dataclass(frozen=True)
class AlignmentCurve:
    """Gyrocompass outputs at several alignment times from one record.

    Attributes
    ----------
    times_s : (k,) alignment times T after power-on [s]
    heading : (k,) heading [rad, 0..2 pi)
    heading_sigma : (k,) its estimated 1-sigma [rad]
    roll, pitch : (k,) [rad]
    rate : (k, 3) estimated Earth-rate components, body axes [rad/s]
    rate_sigma : (k, 3) their 1-sigma [rad/s]
    aligned : (k,) bool
    static : bool
        The motion test decided and found no motion.
    method, formula : str
    requirement : float [rad]
    alignment_time_s : float
        First T of ``times_s`` at which ``aligned`` (NaN if never).
    warnings : tuple of str
    """

    times_s: np.ndarray
    heading: np.ndarray
    heading_sigma: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    rate: np.ndarray
    rate_sigma: np.ndarray
    aligned: np.ndarray
    static: bool
    method: str
    formula: str
    requirement: float
    alignment_time_s: float
    warnings: tuple = ()
    motion_decided: bool = True


@dataclass(frozen=True)
class Alignment:
    """Gyrocompass result for one alignment time.

    heading, heading_sigma, roll, pitch : float [rad]
    aligned : bool
    method, formula : str
    duration_s : float
    rate, rate_sigma : (3,) [rad/s]
    static : bool (the motion test decided and found no motion; False while undecided)
    requirement : float [rad]
    acos : AcosHeading or None (with formula acos)
    warnings : tuple of str
    motion_decided : bool (the motion test had enough data to decide, :data:`MIN_DECISION_BLOCKS`)
    """

    heading: float
    heading_sigma: float
    roll: float
    pitch: float
    aligned: bool
    method: str
    formula: str
    duration_s: float
    rate: np.ndarray
    rate_sigma: np.ndarray
    static: bool
    requirement: float
    acos: AcosHeading | None = None
    warnings: tuple = ()
    motion_decided: bool = True


def _check_record(gyro, accel, sample_rate_hz):
    gyro = np.asarray(gyro, dtype=float)
    accel = np.asarray(accel, dtype=float)
    if gyro.ndim != 2 or gyro.shape[1] != 3:
        raise ValueError(f"gyro must have shape (n, 3), got {gyro.shape}")
    if accel.shape != gyro.shape:
        raise ValueError(f"accel must have the shape of gyro {gyro.shape}, got {accel.shape}")
    if not (isinstance(sample_rate_hz, (int, float)) and math.isfinite(sample_rate_hz) and sample_rate_hz > 0):
        raise ValueError(f"sample_rate_hz must be a finite number > 0, got {sample_rate_hz!r}")
    for name, arr in (("gyro", gyro), ("accel", accel)):
        if not np.all(np.isfinite(arr)):
            i, j = np.argwhere(~np.isfinite(arr))[0]
            raise ValueError(f"{name} sample {int(i)} (axis {'xyz'[int(j)]}) is {float(arr[i, j])}; all samples must be finite")
    return gyro, accel


def alignment_curve(gyro, accel, sample_rate_hz: float, config: GyrocompassConfig, times_s,
                    capacity: int | None = None) -> AlignmentCurve:
    """Heading and its sigma at several alignment times from one static record.

    Parameters
    ----------
    gyro : array_like, shape (n, 3)
        Angular rate from power-on, body FRD [rad/s].
    accel : array_like, shape (n, 3)
        Specific force [m/s^2].
    sample_rate_hz : float
        [Hz].
    config : GyrocompassConfig
    times_s : array_like, shape (k,)
        Alignment times after power-on [s], each <= n / fs.
    capacity : int, optional
        Longest record [samples] the cached gains should cover (a streaming
        caller passes its buffer size so gains are computed once).

    Returns
    -------
    AlignmentCurve
    """
    gyro, accel = _check_record(gyro, accel, sample_rate_hz)
    fs = float(sample_rate_hz)
    times = np.atleast_1d(np.asarray(times_s, dtype=float))
    n_total = gyro.shape[0]
    counts = np.round(times * fs).astype(int)
    if np.any(counts < 4) or np.any(counts > n_total):
        raise ValueError(f"times_s must lie in [{4 / fs:g}, {n_total / fs:g}] s for this record, got {times.tolist()}")
    n_max = int(counts.max())
    gyro = gyro[:n_max]
    accel = accel[:n_max]
    notes = []
    info = estimators.get(config.method)
    if info.table:
        raise ValueError(f"method {info.name} needs the table angle: use align(..., table_angle=...) or "
                         "fogcompass.model.rotation.IndexedGyrocompass")
    settle_n = int(round(config.settling_s * fs))

    white = _WhiteLevel(gyro)
    first_white = None
    if config.noise is None or config.white_from_data:
        first_white = white.at(max(4, min(settle_n, n_max)), 0)
    if config.noise is None:
        notes.append("no noise prior: sigma counts the white noise seen in the data only "
                     "(bias instability and run-to-run bias not included)")
    design = estimator_design(config, fs, first_white, max(n_max, int(capacity or 0)))
    estimator = info.estimator.prepare(gyro, design)
    levelling = _Levelling(accel, config.accel_bias_sigma)

    k = len(times)
    out_heading = np.empty(k)
    out_sigma = np.empty(k)
    out_roll = np.empty(k)
    out_pitch = np.empty(k)
    out_rate = np.empty((k, 3))
    out_rate_sigma = np.empty((k, 3))
    for t_i, n in enumerate(counts):
        n = int(n)
        # level
        f_mean, f_var = levelling.at(n)
        out_roll[t_i], out_pitch[t_i] = level(f_mean)
        # estimate
        rate = estimator.estimate(n)
        # heading
        out_heading[t_i] = heading_from_means(config.formula, rate, f_mean, config.latitude)
        # sigma: the estimate's weight terms with the data's white level, through the heading formula
        rate_var = np.array([estimator.weight_terms(n, ax).variance(*white.at(n, ax)) for ax in range(3)])
        out_sigma[t_i] = _heading_sigma(config.formula, rate, f_mean, config.latitude, rate_var, f_var)
        if n < MIN_DECISION_BLOCKS:  # too few samples to estimate the white level: no sigma
            out_sigma[t_i] = math.inf
        out_rate[t_i], out_rate_sigma[t_i] = rate, np.sqrt(rate_var)

    f_last = levelling.at(int(counts[-1]))[0]
    if not sees_gravity(f_last):
        lo, hi = LEVELLING_SPECIFIC_FORCE
        notes.append(f"the mean specific force is {float(np.linalg.norm(f_last)):.4g} m/s^2, not gravity ({lo:.3g} .. "
                     f"{hi:.3g} m/s^2 in magnitude): the accelerometers cannot level (columns not the IMU's, not in "
                     "m/s^2, or a failed sensor?); no estimate (sigma inf)")
    cov_low = design.noise_low
    allowance = 0.0
    if cov_low.gm_sigma or cov_low.rrw_step:
        allowance = math.sqrt(sum(s * s for s in cov_low.gm_sigma) + cov_low.rrw_step**2 * n_max)
    white_ref = design.noise.white_sigma * (1.0 + abs(design.noise.theta)) if config.noise is not None else 0.0
    motion = detect_motion(gyro, accel, fs, gyro_allowance=allowance, gyro_white=white_ref)
    if not motion.decided:
        notes.append(motion.message)
    elif not motion.static:
        out_sigma[:] = math.inf  # the static model does not hold: no estimate
        if config.on_motion is MotionPolicy.ERROR:
            raise ValueError(motion.message)
        if config.on_motion is MotionPolicy.WARN:
            warnings.warn(motion.message, MotionWarning, stacklevel=2)
        notes.append(motion.message)
    settled = counts > 2 * settle_n if info.filtered else np.ones(k, dtype=bool)
    aligned = (out_sigma <= config.requirement) & settled & motion.static & np.isfinite(out_heading)
    first = np.flatnonzero(aligned)
    t_aligned = float(times[first[0]]) if first.size else math.nan
    return AlignmentCurve(times, out_heading, out_sigma, out_roll, out_pitch, out_rate, out_rate_sigma,
                          aligned, motion.static, config.method.value, config.formula.value, config.requirement,
                          t_aligned, tuple(notes), motion.decided)


def align(gyro, accel, sample_rate_hz: float, config: GyrocompassConfig, duration_s: float | None = None,
          table_angle=None) -> Alignment:
    """Gyrocompass alignment from the first ``duration_s`` seconds of a static record.

    Parameters
    ----------
    gyro : array_like, shape (n, 3)
        Angular rate from power-on, body FRD [rad/s].
    accel : array_like, shape (n, 3)
        Specific force [m/s^2].
    sample_rate_hz : float
        [Hz].
    config : GyrocompassConfig
    duration_s : float, optional
        Alignment time [s]; default the whole record.
    table_angle : array_like, shape (n,), optional
        Angle of the IMU on its table at each sample [rad] (clockwise seen from above, 0 at the vehicle's
        forward mark).  Required by method ``indexed``; with another method it must be constant (one
        position) and the heading returned is the vehicle's, the IMU's minus that angle.

    Returns
    -------
    Alignment
        ``heading`` is the vehicle's (the table's zero mark) when ``table_angle`` is given.

    Raises
    ------
    ValueError
        On a bad record, ``indexed`` without ``table_angle``, or a turning table with a static method.
    """
    gyro, accel = _check_record(gyro, accel, sample_rate_hz)
    n_total = gyro.shape[0]
    if duration_s is None:
        duration_s = n_total / sample_rate_hz
    info = estimators.get(config.method)
    theta = None
    if table_angle is not None:
        theta = np.asarray(table_angle, dtype=float).reshape(-1)
        if theta.shape != (n_total,):
            raise ValueError(f"table_angle must have one angle per sample ({n_total}), got shape {theta.shape}")
        if not np.all(np.isfinite(theta)):
            i = int(np.flatnonzero(~np.isfinite(theta))[0])
            raise ValueError(f"table_angle is {theta[i]} at sample {i}; it must be finite")
    if info.table:
        if theta is None:
            raise ValueError(f"method {info.name} needs the table angle of each sample (table_angle; the CSV "
                             "column table_angle_deg)")
        from fogcompass.model.rotation import IndexedGyrocompass

        n = int(round(duration_s * sample_rate_hz))
        if not 4 <= n <= n_total:
            raise ValueError(f"duration_s must lie in [{4 / sample_rate_hz:g}, {n_total / sample_rate_hz:g}] s for "
                             f"this record, got {duration_s!r}")
        stream = IndexedGyrocompass(config, sample_rate_hz, initial_angle=float(theta[0]))
        stream.push(gyro[:n], accel[:n], theta[:n])
        return stream.result()
    res = _alignment(alignment_curve(gyro, accel, sample_rate_hz, config, [duration_s]), config)
    if theta is None:
        return res
    spread = float(np.max(np.abs(_wrap(theta - theta[0]))))
    if spread > 1e-9:
        raise ValueError(f"the table turns ({math.degrees(spread):.3g} deg from its first angle): method "
                         f"{info.name} needs one position; use method indexed")
    return replace(res, heading=float((res.heading - theta[0]) % (2.0 * math.pi)))


def _alignment(curve: AlignmentCurve, config: GyrocompassConfig) -> Alignment:
    """The single-time :class:`Alignment` of a one-point curve."""
    acos = None
    if config.formula is Formula.ACOS:
        acos = heading_acos(curve.rate[0], float(curve.roll[0]), float(curve.pitch[0]), config.latitude)
    return Alignment(float(curve.heading[0]), float(curve.heading_sigma[0]), float(curve.roll[0]),
                     float(curve.pitch[0]), bool(curve.aligned[0]), curve.method, curve.formula,
                     float(curve.times_s[0]), curve.rate[0], curve.rate_sigma[0], curve.static,
                     curve.requirement, acos, curve.warnings, curve.motion_decided)


def with_method(config: GyrocompassConfig, method) -> GyrocompassConfig:
    """Copy of ``config`` with another estimator."""
    return replace(config, method=method)
