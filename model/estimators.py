"""The estimators of the Earth-rate components: one interface, one registry, read by every layer.

The CLI's ``--method`` choices, the Gyrocompass FMU's ``method`` parameter (both builds), the
Monte Carlo evaluation and the scenarios take the list of estimators from :data:`REGISTRY`;
adding an estimator is one :class:`Estimator` subclass here plus its registry entry.

===========  ==========================================================================
``raw``      the mean of the samples since power-on
``okf``      the paper's procedure with the OKF: filter from power-on, average the
             filtered signal after the settling time
``swakf``    the same with the SWAKF (eqs. 4-8)
``best``     the GLS (best linear unbiased) estimate of a constant in the modelled noise
``indexed``  the GLS of the Earth rate and the gyro bias from an IMU on a turning table of
             known angle (:mod:`fogcompass.model.rotation`; needs the table angle)
``swaying``  a Kalman filter on the IMU's increments (delta angles and velocities) that
             aligns on a swaying (moored) base as on a static one, with or without a
             turning table (:mod:`fogcompass.model.moving_base`)
``auto``     ``best`` while the motion test finds the base static, ``swaying`` once it
             finds motion (the Gyrocompass FMU; both run from power-on)
===========  ==========================================================================

``indexed`` is not a weighted mean of one record (its measurement model turns with the table):
its registry entry has ``table=True`` and no :class:`Estimator` class, and :func:`names` leaves it
out unless asked (``table=None`` or ``True``) -- the static comparisons list the others.  Nor are
``swaying`` and ``auto`` (``moving=True``: they integrate increments, not rates; ``moving=None`` lists
them).

The interface
-------------
An estimator is designed by an :class:`EstimatorDesign` (the noise model, the filter
settings) and *prepared* on one record of gyro samples from power-on
(:meth:`Estimator.prepare`); it then gives the estimate from the first ``n`` samples
(:meth:`Estimator.estimate`) and, per axis, its sample weights ``w`` (the estimate is
``w @ z[:n]``; for the SWAKF for the gains its run realised) and the terms of its error
variance (:meth:`Estimator.weight_terms`):

    var = s_e^2 ((1 + theta^2) a + 2 theta b) + c,
    a = sum w_k^2,  b = sum w_k w_{k-1},  c = w^T C_low w,

s_e and theta the white level and MA(1) coefficient (measured on the data by the caller),
C_low the covariance of the low-frequency noise (bias instability, rate random walk,
run-to-run bias) of :mod:`fogcompass.model.covariance`.

For alignment times T shorter than twice the settling time the filtered mean starts at T/2
(the paper's procedure is not defined there; :attr:`EstimatorInfo.filtered` estimators are
never reported as aligned before 2 x the settling time).

References
----------
.. [1] N. T. Yen, N. S. Long, V. D. Ket, J. Mil. Sci. Technol. 105 (2025) 52-59, eqs. 4-8
   and sections 3.2-3.3 (the OKF/SWAKF and the filter-then-average procedure).
.. [2] S. M. Kay, "Fundamentals of Statistical Signal Processing: Estimation Theory",
   Prentice Hall (1993), ch. 6 (BLUE).
"""

from __future__ import annotations

import abc
import enum
import functools
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from fogcompass.model.covariance import NoiseCovariance, quadratic_form
from fogcompass.model.gls import GlsEstimator
from fogcompass.model.kalman import FilterConfig, FilterKind, kalman_filter
from fogcompass.model.kalman_weights import filtered_mean_weights, gain_history

__all__ = [
    "Method",
    "EstimatorInfo",
    "EstimatorDesign",
    "WeightTerms",
    "Estimator",
    "RawMean",
    "FilteredMean",
    "OkfMean",
    "SwakfMean",
    "GlsMean",
    "REGISTRY",
    "names",
    "get",
    "prepare",
    "weight_terms",
    "filtered_start",
    "gls_estimator",
]


class Method(str, enum.Enum):
    """Estimator of the Earth-rate components (the keys of :data:`REGISTRY`)."""

    RAW = "raw"
    OKF = "okf"
    SWAKF = "swakf"
    BEST = "best"
    INDEXED = "indexed"
    SWAYING = "swaying"
    AUTO = "auto"


class WeightTerms(NamedTuple):
    """The terms of an estimate's error variance (module docstring).

    a : sum of the squared weights [1]
    b : sum of the products of neighbouring weights [1]
    c : variance of the estimate in the low-frequency noise [(rad/s)^2]
    """

    a: float
    b: float
    c: float

    def variance(self, white_sigma: float, theta: float) -> float:
        """Error variance [(rad/s)^2] for white level ``white_sigma`` [rad/s] and MA(1) ``theta``."""
        return white_sigma**2 * ((1.0 + theta * theta) * self.a + 2.0 * theta * self.b) + self.c


def weight_terms(w, cov_low: NoiseCovariance) -> WeightTerms:
    """The :class:`WeightTerms` of sample weights ``w``, shape (n,), in the low-frequency noise ``cov_low``."""
    return WeightTerms(float(np.dot(w, w)), float(np.dot(w[1:], w[:-1])), quadratic_form(w, cov_low))


@dataclass(frozen=True)
class EstimatorDesign:
    """What an estimator is designed with, besides the record it is prepared on.

    Attributes
    ----------
    sample_rate_hz : float
        fs of the samples [Hz].
    noise : NoiseCovariance
        Noise model of one gyro axis: the GLS weights are designed for it, and its
        low-frequency part (:attr:`noise_low`) gives the ``c`` term of the variance.
    filter_arw : float
        ARW the OKF/SWAKF are designed for [rad/sqrt(s)] (floored at 1e-30).
    filter_theta : float
        MA(1) theta the OKF/SWAKF are designed for.
    settling_s : float
        Filter settling time [s] (the paper's N_start); the filtered mean starts there.
    swakf_window_s : float
        Sage window length [s].
    filter_options : tuple of (str, value)
        Extra keyword arguments of :meth:`~fogcompass.model.kalman.FilterConfig.from_noise`.
    capacity : int
        Longest record [samples] the cached gains cover (at least the record's length).
    """

    sample_rate_hz: float
    noise: NoiseCovariance
    filter_arw: float
    filter_theta: float
    settling_s: float
    swakf_window_s: float
    filter_options: tuple = ()
    capacity: int = 0
    noise_low: NoiseCovariance = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        c = self.noise
        object.__setattr__(self, "noise_low", NoiseCovariance(c.sample_rate_hz, 0.0, 0.0, c.gm_sigma,
                                                              c.gm_correlation_times_s, c.rrw_step, c.turn_on_sigma))

    @property
    def settle_n(self) -> int:
        """The settling time in samples."""
        return int(round(self.settling_s * self.sample_rate_hz))

    def filter_config(self, kind) -> FilterConfig:
        """The OKF or SWAKF (``kind``, a :class:`~fogcompass.model.kalman.FilterKind`) of this design."""
        return FilterConfig.from_noise(max(self.filter_arw, 1e-30), self.sample_rate_hz, self.filter_theta,
                                       FilterKind(kind), start_s=self.settling_s, window_s=self.swakf_window_s,
                                       **dict(self.filter_options))


class Estimator(abc.ABC):
    """An estimator of the three Earth-rate components, prepared on one record (the interface).

    Subclasses set :attr:`method` and implement ``_prepare``, :meth:`estimate` and
    :meth:`weights`; :meth:`weight_terms` defaults to the terms of :meth:`weights`.
    """

    #: the registry key
    method: Method

    def __init__(self, design: EstimatorDesign, n: int):
        self.design = design
        #: samples of the record it was prepared on
        self.samples = n
        #: samples the cached gains and weights cover
        self.capacity = max(n, int(design.capacity))

    @classmethod
    def prepare(cls, gyro, design: EstimatorDesign) -> "Estimator":
        """Prepare on a record.

        Parameters
        ----------
        gyro : numpy.ndarray, shape (n, 3)
            Angular rate from power-on, body FRD [rad/s], finite.
        design : EstimatorDesign
        """
        est = cls(design, gyro.shape[0])
        est._prepare(gyro)
        return est

    @abc.abstractmethod
    def _prepare(self, gyro) -> None:
        """Run over the record once (running sums, filters)."""

    @abc.abstractmethod
    def estimate(self, n: int) -> np.ndarray:
        """The estimate from samples 0..n-1, shape (3,) [rad/s], ``4 <= n <= samples``."""

    @abc.abstractmethod
    def weights(self, n: int, axis: int) -> np.ndarray:
        """Sample weights of :meth:`estimate` on ``axis``: ``estimate(n)[axis] == w @ gyro[:n, axis]``, shape (n,)."""

    def weight_terms(self, n: int, axis: int) -> WeightTerms:
        """The :class:`WeightTerms` of the estimate from ``n`` samples on ``axis``."""
        return weight_terms(self.weights(n, axis), self.design.noise_low)


@functools.lru_cache(maxsize=64)
def _uniform_low_variance(cov_low: NoiseCovariance, n: int) -> float:
    return quadratic_form(np.full(n, 1.0 / n), cov_low)


class RawMean(Estimator):
    """``raw``: the mean of the samples since power-on."""

    method = Method.RAW

    def _prepare(self, gyro):
        self._sums = np.cumsum(gyro, axis=0)

    def estimate(self, n):
        return self._sums[n - 1] / n

    def weights(self, n, axis):
        return np.full(n, 1.0 / n)

    def weight_terms(self, n, axis):
        return WeightTerms(1.0 / n, (n - 1) / n**2, _uniform_low_variance(self.design.noise_low, n))


@functools.lru_cache(maxsize=8)
def gls_estimator(cov: NoiseCovariance, n_max: int) -> GlsEstimator:
    """The :class:`~fogcompass.model.gls.GlsEstimator` of ``cov`` for up to ``n_max`` samples (cached)."""
    return GlsEstimator(cov, n_max)


@functools.lru_cache(maxsize=64)
def _gls_weight_terms(cov: NoiseCovariance, n_max: int, n: int, cov_low: NoiseCovariance) -> WeightTerms:
    return weight_terms(gls_estimator(cov, n_max).weights(n), cov_low)


class GlsMean(Estimator):
    """``best``: the GLS (best linear unbiased) estimate of a constant in ``design.noise``."""

    method = Method.BEST

    def _prepare(self, gyro):
        self._mean = gls_estimator(self.design.noise, self.capacity).estimate(gyro).mean

    def estimate(self, n):
        return self._mean[n - 1].copy()

    def weights(self, n, axis):
        return gls_estimator(self.design.noise, self.capacity).weights(n)

    def weight_terms(self, n, axis):
        return _gls_weight_terms(self.design.noise, self.capacity, n, self.design.noise_low)


@functools.lru_cache(maxsize=8)
def _okf_gains(config: FilterConfig, n: int):
    return gain_history(config, np.full(n, config.r))


@functools.lru_cache(maxsize=16)
def _okf_weight_terms(config: FilterConfig, n_max: int, start: int, stop: int,
                      cov_low: NoiseCovariance) -> WeightTerms:
    return weight_terms(filtered_mean_weights(config, _okf_gains(config, n_max), start, stop), cov_low)


def filtered_start(n: int, settle_n: int) -> int:
    """First filtered sample the filtered mean of ``n`` samples averages: the settling time
    ``settle_n`` [samples] once ``n > 2 settle_n``, else ``n // 2``."""
    return settle_n if n > 2 * settle_n else n // 2


class FilteredMean(Estimator):
    """The paper's procedure: filter from power-on, then the mean of the filtered signal.

    The mean runs over samples ``start .. n-1``, ``start`` the settling time once
    ``n > 2 x settling``, else ``n // 2`` (:meth:`start`).
    """

    #: the filter run
    kind: FilterKind

    def _prepare(self, gyro):
        self.filter_config = self.design.filter_config(self.kind)
        self._run = kalman_filter(gyro, self.filter_config)
        self._sums = np.cumsum(self._run.filtered, axis=0)

    def start(self, n: int) -> int:
        """First filtered sample the mean of ``n`` samples averages (:func:`filtered_start`)."""
        return filtered_start(n, self.design.settle_n)

    def estimate(self, n):
        start = self.start(n)
        return (self._sums[n - 1] - (self._sums[start - 1] if start > 0 else 0.0)) / (n - start)

    @abc.abstractmethod
    def _gains(self, axis):
        """Gain history of the run on ``axis``, shape (capacity or n, p + 1)."""

    def weights(self, n, axis):
        return filtered_mean_weights(self.filter_config, self._gains(axis), self.start(n), n)


class OkfMean(FilteredMean):
    """``okf``: the OKF (constant R: the same gains on every axis and every record), then the mean."""

    method = Method.OKF
    kind = FilterKind.OKF

    def _gains(self, axis):
        return _okf_gains(self.filter_config, self.capacity)

    def weight_terms(self, n, axis):
        return _okf_weight_terms(self.filter_config, self.capacity, self.start(n), n, self.design.noise_low)


class SwakfMean(FilteredMean):
    """``swakf``: the SWAKF (eqs. 4-8), then the mean; its weights are those of the gains it realised."""

    method = Method.SWAKF
    kind = FilterKind.SWAKF

    def _prepare(self, gyro):
        super()._prepare(gyro)
        self._axis_gains = [None, None, None]

    def _gains(self, axis):
        if self._axis_gains[axis] is None:
            self._axis_gains[axis] = gain_history(self.filter_config, self._run.R_hat[:, axis])
        return self._axis_gains[axis]


@dataclass(frozen=True)
class EstimatorInfo:
    """What the rest of fogcompass needs to know of one estimator.

    * ``name``: the registry key (a :class:`Method` value)
    * ``title``: a few words for tables and plot legends
    * ``filtered``: the paper's filter-then-average procedure: its estimate is only defined (and
      may only be reported aligned) after twice the settling time, and it needs a noise
      prior (or the data's first settling time) to design its filter
    * ``fmu``: offered by the Gyrocompass FMU (both builds)
    * ``estimator``: the :class:`Estimator` subclass that implements it (None for ``indexed``)
    * ``table``: needs the table angle (:mod:`fogcompass.model.rotation`)
    * ``moving``: works on a moving (swaying) base from the IMU's increments (delta angles and velocities,
      :mod:`fogcompass.model.moving_base`); not a weighted mean of one record
    """

    name: str
    title: str
    filtered: bool
    fmu: bool = True
    estimator: type | None = None
    table: bool = False
    moving: bool = False


#: estimator name -> its description, in the order tables and plots list them
REGISTRY = {
    Method.RAW.value: EstimatorInfo(Method.RAW.value, "mean of the raw samples", filtered=False,
                                    estimator=RawMean),
    Method.OKF.value: EstimatorInfo(Method.OKF.value, "OKF, then the mean after settling", filtered=True,
                                    estimator=OkfMean),
    Method.SWAKF.value: EstimatorInfo(Method.SWAKF.value, "SWAKF, then the mean after settling", filtered=True,
                                      estimator=SwakfMean),
    Method.BEST.value: EstimatorInfo(Method.BEST.value, "GLS of a constant in the modelled noise", filtered=False,
                                     estimator=GlsMean),
    Method.INDEXED.value: EstimatorInfo(Method.INDEXED.value, "GLS of Earth rate and bias on a turning table",
                                        filtered=False, table=True),
    Method.SWAYING.value: EstimatorInfo(Method.SWAYING.value, "Kalman filter on the increments, any base at its "
                                        "mooring", filtered=False, moving=True),
    Method.AUTO.value: EstimatorInfo(Method.AUTO.value, "best while the base is static, swaying when it moves",
                                     filtered=False, moving=True),
}


def names(*, filtered: bool | None = None, fmu: bool | None = None, table: bool | None = False,
          moving: bool | None = False) -> tuple:
    """Estimator names in registry order, optionally only the (un)filtered or FMU ones; the table methods
    (``indexed``) only with ``table=None`` (all) or ``True``, the moving-base ones (``swaying``, ``auto``) only
    with ``moving=None`` or ``True``."""
    return tuple(k for k, v in REGISTRY.items()
                 if (filtered is None or v.filtered == filtered) and (fmu is None or v.fmu == fmu)
                 and (table is None or v.table == table) and (moving is None or v.moving == moving))


def get(name) -> EstimatorInfo:
    """The :class:`EstimatorInfo` of ``name`` (a string or a :class:`Method`).

    Raises
    ------
    ValueError
        ``method must be one of raw, okf, swakf, best, got 'x'``.
    """
    key = name.value if isinstance(name, Method) else name
    try:
        return REGISTRY[key]
    except (KeyError, TypeError):
        raise ValueError(f"method must be one of {', '.join(REGISTRY)}, got {name!r}") from None


def prepare(name, gyro, design: EstimatorDesign) -> Estimator:
    """The estimator ``name`` (a string or a :class:`Method`) prepared on ``gyro`` (shape (n, 3) [rad/s]).

    Raises
    ------
    ValueError
        For ``indexed``, which needs the table angle (:class:`fogcompass.model.rotation.IndexedGyrocompass`).
    """
    info = get(name)
    if info.estimator is None:
        raise ValueError(f"method {info.name} needs the table angle: use fogcompass.model.rotation")
    return info.estimator.prepare(gyro, design)
