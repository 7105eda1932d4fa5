"""Overlapping Allan deviation of rate data and the IEEE Std 952 read-offs.

:func:`overlapping_adev` computes the overlapping Allan deviation (OADEV) of a
series of rate samples (gyro output, any unit: the deviation comes out in the
unit of the input) with chi-squared confidence bounds.  Its taus and values
equal ``allantools.oadev(rate, rate=fs, data_type="freq", taus=...)`` for the
``"octave"`` and ``"decade"`` grids and for explicit taus.

:func:`read_noise_terms` reads the five IEEE Std 952 noise terms off the curve:
quantization Q, angle random walk N, bias instability B, rate random walk K and
rate ramp R, each with the tau range it was read from, or ``None`` when its
slope region is not in the curve.

Estimator
---------
With ``y_k`` the rate samples (k = 0..n-1), ``tau0 = 1 / fs`` and the phase
(integrated rate) ``x_j = tau0 * C_j``, ``C_j = sum_{k<j} (y_k - mean(y))``
(j = 0..n, so ``C_0 = 0``: N = n + 1 phase points), the overlapping Allan
variance at ``tau = m tau0`` is::

    sigma^2(tau) = 1 / (2 tau^2 (N - 2m)) * sum_{i=0}^{N-2m-1} (x_{i+2m} - 2 x_{i+m} + x_i)^2
                 = 1 / (2 m^2 (N - 2m))   * sum_i ((C_{i+2m} - C_{i+m}) - (C_{i+m} - C_i))^2

The second line is what is computed: ``C_{i+m} - C_i`` is the sum of the m
rates of one block, so the bracket is (m times) the difference of two adjacent
m-sample averages, and no ``tau0`` enters.  ``C`` is a compensated (TwoSum)
running sum of the mean-removed rate, so each ``C_j`` carries about one
rounding error instead of one that grows with j, and the two block sums are
formed before their difference.  A numba kernel does one pass per m
without temporaries; without numba (``HAVE_NUMBA`` False) a vectorised numpy
path gives the same numbers (to about 1e-13 relative: only the summation order
of the squares differs).

References
----------
.. [1] IEEE Std 952-1997, "IEEE Standard Specification Format Guide and Test
   Procedure for Single-Axis Interferometric Fiber Optic Gyros", Annex C
   (Allan variance method): C.1.1 quantization noise, C.1.2 angle random walk,
   C.1.3 bias instability, C.1.4 rate random walk, C.1.5 rate ramp.  Its PSDs
   are two-sided: white rate noise of two-sided PSD N^2 gives
   sigma^2 = N^2 / tau.
.. [2] W. J. Riley, "Handbook of Frequency Stability Analysis", NIST Special
   Publication 1065 (2008): section 5.2.4, overlapping Allan variance,
   eq. (11) (phase form, used above); confidence intervals: chi-squared
   bounds, eq. (45), and the simple-fit EDF of the overlapping Allan
   variance, Table 5.
.. [3] D. A. Howe, D. W. Allan, J. A. Barnes, "Properties of signal sources
   and measurement methods", Proc. 35th Annual Frequency Control Symposium
   (1981): origin of the EDF approximations tabulated in [2].
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from fogcompass.model._numba import HAVE_NUMBA, jit

__all__ = [
    "HAVE_NUMBA",
    "TauGrid",
    "AllanResult",
    "ReadOff",
    "NoiseTerms",
    "overlapping_adev",
    "read_noise_terms",
    "BIAS_INSTABILITY_FACTOR",
]


#: sqrt(2 ln 2 / pi) = 0.6643: the flat Allan deviation of bias instability
#: (flicker rate noise) in units of B, IEEE Std 952 C.1.3.
BIAS_INSTABILITY_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)

#: log-spaced averaging factors per decade for ``taus="log-dense"``
LOG_DENSE_PER_DECADE = 15

#: local log-log slope tolerance of a read-off region (default of read_noise_terms)
SLOPE_TOLERANCE = 0.15
#: minimum number of slope grid points (i.e. two slope segments) in a region
MIN_REGION_POINTS = 3
#: points with fewer equivalent degrees of freedom are not used by the read-offs
MIN_READOFF_EDF = 10.0
#: slope grid: consecutive grid taus at least this ratio apart
SLOPE_GRID_RATIO = 2.0
#: an interior minimum read as bias instability without a flat region must have
#: the curve above it by this many standard deviations of ln adev on the short-tau
#: side and by RIGHT_RISE_SIGMAS on the long-tau side
LEFT_RISE_SIGMAS = 3.0
RIGHT_RISE_SIGMAS = 1.0
#: assumed rms deviation of ln(adev) from the ideal power law beyond the
#: statistical scatter (fit weights, see read_noise_terms Notes)
MODEL_SCATTER = 0.02
#: points within this fraction above the minimum form the tau range of such a minimum
MINIMUM_BAND = 0.10

# block of terms summed separately before adding to the total (limits the
# rounding error of the sum of squares to ~(block + n / block) ulp)
_BLOCK = 1024


class TauGrid(str, enum.Enum):
    """Named tau grids of :func:`overlapping_adev` (equal to their strings)."""

    #: m = 1, 2, 4, 8, ... (as allantools ``"octave"``)
    OCTAVE = "octave"
    #: m = 1, 2, 4, 10, 20, 40, 100, ... (as allantools ``"decade"``)
    DECADE = "decade"
    #: about ``LOG_DENSE_PER_DECADE`` log-spaced integer m per decade, unique
    LOG_DENSE = "log-dense"
    #: every m = 1, 2, 3, ..., m_max
    ALL = "all"


@dataclass(frozen=True, eq=False)
class AllanResult:
    """Overlapping Allan deviation at k averaging times.

    Attributes
    ----------
    taus_s : ndarray, shape (k,)
        Averaging times tau = m / sample_rate_hz [s], increasing.
    adev : ndarray, shape (k,)
        Overlapping Allan deviation [unit of the input rate].
    adev_lo, adev_hi : ndarray, shape (k,)
        Lower and upper bounds of the two-sided ``confidence`` interval
        [unit of the input rate] (chi-squared with ``edf`` degrees of freedom).
    n_terms : ndarray of int, shape (k,)
        Number of overlapping second differences, ``N - 2m`` with ``N = n + 1``.
    edf : ndarray, shape (k,)
        Equivalent degrees of freedom, white-rate-noise approximation.
    m : ndarray of int, shape (k,)
        Averaging factors, ``taus_s = m / sample_rate_hz``.
    sample_rate_hz : float
        Sample rate of the input [Hz].
    n_samples : int
        Number of rate samples n.
    confidence : float
        Confidence level of ``adev_lo``/``adev_hi`` (0.683 = one sigma).
    """

    taus_s: np.ndarray
    adev: np.ndarray
    adev_lo: np.ndarray
    adev_hi: np.ndarray
    n_terms: np.ndarray
    edf: np.ndarray
    m: np.ndarray
    sample_rate_hz: float
    n_samples: int
    confidence: float


@dataclass(frozen=True)
class ReadOff:
    """One IEEE Std 952 noise term read off an Allan deviation curve.

    Attributes
    ----------
    value : float
        The coefficient, in the unit given by :class:`NoiseTerms`.
    tau_min_s, tau_max_s : float
        Tau range [s] it was read from (equal for a single point).
    slope : float
        The nominal log-log slope of the term (-1, -1/2, 0, +1/2, +1), which
        is the fixed slope of the fitted line.
    """

    value: float
    tau_min_s: float
    tau_max_s: float
    slope: float

    def to_dict(self) -> dict:
        """Plain-float dict ``{"value", "tau_min_s", "tau_max_s", "slope"}``."""
        return {
            "value": float(self.value),
            "tau_min_s": float(self.tau_min_s),
            "tau_max_s": float(self.tau_max_s),
            "slope": float(self.slope),
        }


@dataclass(frozen=True)
class NoiseTerms:
    """The IEEE Std 952 read-offs; a term is ``None`` when not found.

    Units are those of the input rate ("u", e.g. rad/s):

    Attributes
    ----------
    quantization : ReadOff or None
        Q [u s] (rad for rad/s input), slope -1, ``sigma = sqrt(3) Q / tau``.
    arw : ReadOff or None
        N [u sqrt(s)] (rad/sqrt(s)), slope -1/2, ``sigma = N / sqrt(tau)``.
    bias_instability : ReadOff or None
        B [u] (rad/s), flat minimum, ``sigma_min = 0.664 B``.
    rrw : ReadOff or None
        K [u / sqrt(s)] (rad/s/sqrt(s)), slope +1/2, ``sigma = K sqrt(tau / 3)``.
    rate_ramp : ReadOff or None
        R [u / s] (rad/s^2), slope +1, ``sigma = R tau / sqrt(2)``.
    """

    quantization: ReadOff | None
    arw: ReadOff | None
    bias_instability: ReadOff | None
    rrw: ReadOff | None
    rate_ramp: ReadOff | None

    def to_dict(self) -> dict:
        """Term values as plain floats or None, keyed by field name (JSON-ready).

        The tau ranges are in ``ReadOff.to_dict()`` of each term.
        """
        return {
            name: (None if term is None else float(term.value))
            for name, term in (
                ("quantization", self.quantization),
                ("arw", self.arw),
                ("bias_instability", self.bias_instability),
                ("rrw", self.rrw),
                ("rate_ramp", self.rate_ramp),
            )
        }


# --- the sum of squared second differences, two interchangeable paths ---------------------


def _compensated_cumsum(y: np.ndarray) -> np.ndarray:
    """Running sum with a leading zero, each entry rounded once (numpy path).

    ``np.cumsum`` is the sequential float64 recurrence ``s_k = s_{k-1} + y_k``;
    the exact rounding error of each step (TwoSum) is accumulated separately and
    added back, which is bitwise what the numba kernel does.
    """
    s = np.cumsum(y)
    prev = np.empty_like(s)
    prev[0] = 0.0
    prev[1:] = s[:-1]
    bb = s - prev
    err = (prev - (s - bb)) + (y - bb)
    out = np.empty(y.size + 1)
    out[0] = 0.0
    out[1:] = s + np.cumsum(err)
    return out


def _oadev_sums_numpy(y: np.ndarray, mean: float, ms: np.ndarray) -> np.ndarray:
    """Sum over i of ((C[i+2m] - C[i+m]) - (C[i+m] - C[i]))^2 for each m (numpy).

    ``C`` is the compensated running sum of ``y - mean`` with a leading zero.

    Parameters
    ----------
    y : ndarray, shape (n,)
        Rate samples, float64 [u].
    mean : float
        Mean of ``y`` [u], removed before summing.
    ms : ndarray of int64, shape (k,)
        Averaging factors, 1 <= m <= (n - 1) // 2.

    Returns
    -------
    ndarray, shape (k,)
        The sums [u^2].
    """
    c = _compensated_cumsum(y - mean)
    out = np.empty(ms.size)
    for j, m in enumerate(ms):
        nt = c.size - 2 * m
        mid = c[m:m + nt]
        d = (c[2 * m:] - mid) - (mid - c[:nt])
        out[j] = np.dot(d, d)
    return out


if HAVE_NUMBA:

    @jit
    def _oadev_sums_numba(y, mean, ms):  # pragma: no cover - compiled; tested against numpy
        """Same as :func:`_oadev_sums_numpy` (bitwise the same running sum), one pass per m."""
        n = y.size
        c = np.empty(n + 1)
        c[0] = 0.0
        s = 0.0
        comp = 0.0
        for k in range(n):
            b = y[k] - mean
            t = s + b
            bb = t - s
            comp += (s - (t - bb)) + (b - bb)
            s = t
            c[k + 1] = s + comp
        out = np.empty(ms.size)
        for j in range(ms.size):
            m = ms[j]
            nt = n + 1 - 2 * m
            total = 0.0
            for start in range(0, nt, _BLOCK):
                cnt = min(_BLOCK, nt - start)
                # views indexed by a non-negative range variable: no wraparound checks
                c0 = c[start:start + cnt]
                c1 = c[start + m:start + m + cnt]
                c2 = c[start + 2 * m:start + 2 * m + cnt]
                part = 0.0
                for i in range(cnt):
                    d = (c2[i] - c1[i]) - (c1[i] - c0[i])
                    part += d * d
                total += part
            out[j] = total
        return out


# --- input checks and tau grids ---------------------------------------------------------------


def _check_rate(rate) -> np.ndarray:
    y = np.asarray(rate, dtype=np.float64)
    if y.ndim != 1:
        raise ValueError(f"rate must be a 1-D array of shape (n,), got shape {y.shape}")
    if y.size < 3:
        raise ValueError(f"rate must have at least 3 samples for one Allan deviation point, got {y.size}")
    # a non-finite sample makes the sum non-finite (a finite overflow only costs the full check)
    if not math.isfinite(float(np.sum(y))):
        bad = np.flatnonzero(~np.isfinite(y))
        if bad.size:
            k = int(bad[0])
            raise ValueError(f"rate must be finite, got {y[k]} at index {k} (first non-finite sample)")
    return y


def _check_positive(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}") from None
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {v}")
    return v


def _averaging_factors(n: int, sample_rate_hz: float, taus) -> np.ndarray:
    """Sorted unique averaging factors m (int64) with at least 2 terms each.

    With N = n + 1 phase points an m has ``N - 2m >= 2`` terms iff
    ``m <= (n - 1) // 2``; allantools computes larger m and then drops the
    results with fewer than 2 terms, so the sets agree.
    """
    m_max = (n - 1) // 2
    if isinstance(taus, str):
        try:
            grid = TauGrid(taus)
        except ValueError:
            names = ", ".join(repr(g.value) for g in TauGrid)
            raise ValueError(f"taus must be one of {names} or an array of taus in seconds, got {taus!r}") from None
        if grid is TauGrid.OCTAVE:
            ms = 2 ** np.arange(int(math.log2(m_max)) + 1, dtype=np.int64)
        elif grid is TauGrid.DECADE:
            decades = 10 ** np.arange(int(math.log10(m_max)) + 1, dtype=np.int64)
            ms = (decades[:, None] * np.array([1, 2, 4], dtype=np.int64)).ravel()
        elif grid is TauGrid.LOG_DENSE:
            span = math.log10(m_max)
            num = int(math.ceil(LOG_DENSE_PER_DECADE * span)) + 1
            ms = np.round(np.logspace(0.0, span, num)).astype(np.int64)
        else:
            ms = np.arange(1, m_max + 1, dtype=np.int64)
        ms = np.unique(ms[(ms >= 1) & (ms <= m_max)])
        return ms
    try:
        t = np.atleast_1d(np.asarray(taus, dtype=np.float64)).ravel()
    except (TypeError, ValueError):
        raise ValueError(f"taus must be a keyword or an array of taus in seconds, got {taus!r}") from None
    with np.errstate(invalid="ignore"):
        m = np.round(t * sample_rate_hz)  # as allantools: round(tau * rate)
        keep = np.isfinite(m) & (m >= 1) & (m <= m_max)
    if not keep.any():
        raise ValueError(
            f"taus: no valid tau remains after rounding to multiples of tau0 = {1.0 / sample_rate_hz:g} s "
            f"and keeping {1.0 / sample_rate_hz:g} s <= tau <= {m_max / sample_rate_hz:g} s "
            f"(n = {n} samples); got {_preview(t)}"
        )
    return np.unique(m[keep].astype(np.int64))


def _preview(values: np.ndarray, count: int = 8) -> str:
    """Short text of an array for error messages."""
    head = ", ".join(f"{v:g}" for v in values[:count])
    return f"[{head}{', ...' if values.size > count else ''}] ({values.size} values)"


def _edf_white(n_phase: int, m: np.ndarray) -> np.ndarray:
    """Simple-fit EDF of the overlapping Allan variance for white FM (NIST SP 1065 Table 5)."""
    big_n = float(n_phase)
    mf = m.astype(np.float64)
    return (3.0 * (big_n - 1.0) / (2.0 * mf) - 2.0 * (big_n - 2.0) / big_n) * (4.0 * mf**2 / (4.0 * mf**2 + 5.0))


# --- public API -------------------------------------------------------------------------------


def overlapping_adev(rate, sample_rate_hz: float, taus="octave", confidence: float = 0.683) -> AllanResult:
    """Overlapping Allan deviation of rate samples with chi-squared bounds.

    Parameters
    ----------
    rate : array_like, shape (n,)
        Rate samples (e.g. gyro output) [any unit u, e.g. rad/s], uniformly
        sampled, n >= 3, all finite.
    sample_rate_hz : float
        Sample rate [Hz], > 0; tau0 = 1 / sample_rate_hz.
    taus : {"octave", "decade", "log-dense", "all"} or TauGrid or array_like
        Averaging times.  ``"octave"``: m = 1, 2, 4, ...; ``"decade"``:
        m = 1, 2, 4, 10, 20, 40, ... (both as allantools); ``"log-dense"``:
        about 15 log-spaced integer m per decade; ``"all"``: every m.  An
        array gives taus [s], shape (p,): each is rounded to the nearest
        multiple m of tau0 (``round(tau * sample_rate_hz)``, as allantools),
        duplicates merged, and taus outside ``1 <= m <= (n - 1) // 2`` (the
        range with at least two overlapping differences) or not finite dropped.
    confidence : float
        Two-sided confidence level of ``adev_lo``/``adev_hi`` in (0, 1);
        0.683 (default) is the one-sigma interval.

    Returns
    -------
    AllanResult
        ``taus_s``, ``adev``, ``adev_lo``, ``adev_hi`` [u], ``n_terms``,
        ``edf``, all shape (k,).

    Raises
    ------
    ValueError
        If ``rate`` is not 1-D, has fewer than 3 samples or a non-finite
        sample (the message names the first bad index); if
        ``sample_rate_hz`` or ``confidence`` is out of range; if ``taus`` is
        an unknown keyword or no explicit tau remains.

    Notes
    -----
    The estimator is NIST SP 1065 eq. (11) on the phase ``x = tau0 *
    cumsum(rate - mean)`` with a leading zero (N = n + 1 phase points), in the
    cumsum-of-rate form of the module docstring; ``n_terms = N - 2m``.  The
    result equals ``allantools.oadev(rate, rate=sample_rate_hz,
    data_type="freq", taus=...)`` (about 1e-13 relative).

    The bounds are ``adev_lo = adev * sqrt(edf / chi2.ppf((1 + c) / 2, edf))``
    and ``adev_hi = adev * sqrt(edf / chi2.ppf((1 - c) / 2, edf))``,
    ``c = confidence`` (NIST SP 1065 eq. (45)), with the simple-fit EDF for white FM noise (NIST
    SP 1065 Table 5), ``edf = (3 (N-1) / (2m) - 2 (N-2) / N) * 4 m^2 / (4 m^2 + 5)``.
    This EDF assumes white rate noise (the ARW region); for other noise types
    it is an approximation (too optimistic for random walk at long tau).

    References
    ----------
    .. [1] W. J. Riley, NIST SP 1065 (2008), section 5.2.4 eq. (11);
       eq. (45) and Table 5.
    .. [2] IEEE Std 952-1997, Annex C.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> res = overlapping_adev(rng.normal(0.0, 1e-3, 100_000), 100.0)
    >>> res.taus_s[:3]
    array([0.01, 0.02, 0.04])
    """
    fs = _check_positive("sample_rate_hz", sample_rate_hz)
    try:
        c = float(confidence)
    except (TypeError, ValueError):
        c = math.nan
    if not (0.0 < c < 1.0):
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")
    y = _check_rate(rate)
    n = y.size
    ms = _averaging_factors(n, fs, taus)

    y = np.ascontiguousarray(y)
    mean = float(np.mean(y))
    sums = _oadev_sums_numba(y, mean, ms) if HAVE_NUMBA else _oadev_sums_numpy(y, mean, ms)

    n_terms = (n + 1) - 2 * ms
    adev = np.sqrt(sums / (2.0 * n_terms)) / ms
    edf = _edf_white(n + 1, ms)
    chi2_hi = chi2.ppf(0.5 * (1.0 + c), edf)
    chi2_lo = chi2.ppf(0.5 * (1.0 - c), edf)
    adev_lo = adev * np.sqrt(edf / chi2_hi)
    adev_hi = adev * np.sqrt(edf / chi2_lo)

    arrays = (ms / fs, adev, adev_lo, adev_hi, n_terms, edf, ms)
    for a in arrays:
        a.setflags(write=False)
    return AllanResult(*arrays, sample_rate_hz=fs, n_samples=n, confidence=c)


# --- read-offs --------------------------------------------------------------------------------

# (field, nominal slope, coefficient = factor * (fitted value of sigma * tau^-slope at tau = 1 s))
_SLOPE_TERMS = (
    ("quantization", -1.0, 1.0 / math.sqrt(3.0)),  # sigma = sqrt(3) Q / tau
    ("arw", -0.5, 1.0),                              # sigma = N / sqrt(tau)
    ("rrw", 0.5, math.sqrt(3.0)),                    # sigma = K sqrt(tau / 3)
    ("rate_ramp", 1.0, math.sqrt(2.0)),              # sigma = R tau / sqrt(2)
)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(first, last) segment indices of the runs of True in ``mask``."""
    runs = []
    start = None
    for i, ok in enumerate(mask):
        if ok and start is None:
            start = i
        elif not ok and start is not None:
            runs.append((start, i - 1))
            start = None
    if start is not None:
        runs.append((start, len(mask) - 1))
    return runs


def _best_region(slopes, nominal, tol, min_points, weights):
    """Grid-index range (a, b) of the longest run of slopes within tol of nominal.

    A run must span at least ``min_points`` grid points; ties go to the run
    with the larger summed weight (the better determined one).  None if no run.
    """
    best = None
    best_key = None
    for s0, s1 in _runs(np.abs(slopes - nominal) <= tol):
        a, b = s0, s1 + 1  # segment s joins grid points s and s + 1
        if b - a + 1 < min_points:
            continue
        key = (b - a + 1, float(weights[a:b + 1].sum()))
        if best_key is None or key > best_key:
            best, best_key = (a, b), key
    return best


def read_noise_terms(
    result: AllanResult,
    *,
    slope_tol: float = SLOPE_TOLERANCE,
    min_points: int = MIN_REGION_POINTS,
    min_edf: float = MIN_READOFF_EDF,
) -> NoiseTerms:
    """IEEE Std 952 noise terms read off an overlapping Allan deviation curve.

    Parameters
    ----------
    result : AllanResult
        Output of :func:`overlapping_adev` (rate unit u).
    slope_tol : float
        A slope region is a run of local log-log slopes within ``slope_tol``
        of the term's nominal slope (default 0.15, so the bands around
        -1, -1/2, 0, +1/2, +1 do not overlap).
    min_points : int
        Minimum number of slope-grid points in a region (default 3, i.e. two
        consecutive slope segments of at least an octave each).
    min_edf : float
        Points with fewer equivalent degrees of freedom are ignored (default
        10: the noisy tail, where the one-sigma scatter of a white-noise adev
        exceeds about 22 %; it keeps tau <= about N / 8).

    Returns
    -------
    NoiseTerms
        ``quantization`` Q [u s], ``arw`` N [u sqrt(s)], ``bias_instability``
        B [u], ``rrw`` K [u/sqrt(s)], ``rate_ramp`` R [u/s]; each a
        :class:`ReadOff` or ``None`` when its region is not in the curve.
        Never raises on a valid AllanResult.

    Notes
    -----
    Rules (logarithms natural, slopes in log-log):

    1. Points: finite ``adev > 0`` with ``edf >= min_edf``.
    2. Slope grid: the first point, then each next point whose tau is at
       least 2 times that of the previous grid point.  For ``"octave"`` and
       ``"decade"`` taus that is every point; denser grids (``"log-dense"``,
       ``"all"``) are thinned to about one point per octave, so a local slope
       always spans at least an octave and the read-offs do not depend on how
       densely the curve was sampled.  Everything below uses the grid points
       only; local slopes are taken between consecutive grid points.
    3. Weights: ``w = 1 / (1 / (2 edf) + 0.02^2)``: the variance of
       ln(adev) is about 1 / (2 edf) (white noise), plus an assumed 2 % rms
       departure of each point from the ideal power law, so the few shortest
       taus (where coloured or band-limited noise bends the curve) do not
       decide a fit alone.
    4. Slope terms (Q: -1, N: -1/2, K: +1/2, R: +1): the region is the
       longest run of consecutive local slopes within ``slope_tol`` of the
       nominal slope spanning at least ``min_points`` grid points (ties: the
       larger summed weight).  For white rate noise the N run covers the
       short-tau part of the curve.  A line of the nominal slope is fitted by
       weighted least squares to ln(adev) over the region's grid points; its
       value at tau = 1 s, sigma1, gives N = sigma1, Q = sigma1 / sqrt(3),
       K = sqrt(3) sigma1, R = sqrt(2) sigma1.  The range reported is the
       region's.  There is no fallback: with no such run the term is ``None``.
    5. Bias instability: B = min(adev) / 0.664, where 0.664 =
       sqrt(2 ln 2 / pi) is the flat Allan deviation of flicker rate noise of
       two-sided PSD B^2 / (2 pi f) (IEEE Std 952 C.1.3; one-sided
       B^2 / (pi f)).  (a) If there is a flat region (as in 4, nominal slope
       0) the minimum is taken over it and its range is reported.  (b) Else
       the minimum of the grid counts if it is interior and the curve lies
       above it by more than 3 standard deviations of ln(adev)
       (``sqrt(1/(2 edf_i) + 1/(2 edf_k))``) at some shorter tau and by more
       than 1 at some longer tau (a resolved bowl, e.g. ARW meeting RRW); the
       range is the contiguous grid points within 10 % of the minimum.
       (c) Else ``None``.  The minimum of a noisy flat curve is biased low (for
       a pure flicker floor with the default ``min_edf`` by about 6 % on
       average).

    The EDF used is that of white rate noise, so the weights are heuristic for
    other noise types.  A false region in the noisy tail of a pure white or
    random-walk curve occurs in about 1 % of records.  Read-offs assume the
    terms are separated in tau; where two terms overlap, a region shrinks to
    the taus where one slope dominates (to within ``slope_tol``), and a term
    whose region is shorter than ``min_points`` grid points is not reported.

    References
    ----------
    .. [1] IEEE Std 952-1997, Annex C.1 (C.1.1 quantization, C.1.2 ARW,
       C.1.3 bias instability, C.1.4 RRW, C.1.5 rate ramp).
    .. [2] W. J. Riley, NIST SP 1065 (2008), Table 5 (EDF).
    """
    none = NoiseTerms(None, None, None, None, None)
    try:
        taus = np.asarray(result.taus_s, dtype=np.float64)
        adev = np.asarray(result.adev, dtype=np.float64)
        edf = np.asarray(result.edf, dtype=np.float64)
    except (AttributeError, TypeError, ValueError):
        return none
    if not (taus.ndim == adev.ndim == edf.ndim == 1 and taus.size == adev.size == edf.size):
        return none
    used = np.isfinite(taus) & (taus > 0) & np.isfinite(adev) & (adev > 0) & np.isfinite(edf) & (edf > 0)
    used &= edf >= min_edf
    taus, adev, edf = taus[used], adev[used], edf[used]
    order = np.argsort(taus, kind="stable")
    taus, adev, edf = taus[order], adev[order], edf[order]
    grid = []
    for i in range(taus.size):
        if not grid or taus[i] >= taus[grid[-1]] * SLOPE_GRID_RATIO * (1.0 - 1e-9):
            grid.append(i)
    if len(grid) < 2:
        return none
    taus, adev, edf = taus[grid], adev[grid], edf[grid]
    lt, la = np.log(taus), np.log(adev)
    slopes = np.diff(la) / np.diff(lt)
    # weight of ln(adev): statistical variance 1 / (2 edf) plus a model scatter
    weights = 1.0 / (0.5 / edf + MODEL_SCATTER**2)

    found: dict[str, ReadOff | None] = {}
    for name, nominal, factor in _SLOPE_TERMS:
        reg = _best_region(slopes, nominal, slope_tol, min_points, weights)
        if reg is None:
            found[name] = None
            continue
        a, b = reg
        w = weights[a:b + 1]
        level = float(np.sum(w * (la[a:b + 1] - nominal * lt[a:b + 1])) / np.sum(w))
        found[name] = ReadOff(factor * math.exp(level), float(taus[a]), float(taus[b]), nominal)

    found["bias_instability"] = None
    reg = _best_region(slopes, 0.0, slope_tol, min_points, weights)
    if reg is not None:
        a, b = reg
        found["bias_instability"] = ReadOff(
            float(adev[a:b + 1].min()) / BIAS_INSTABILITY_FACTOR, float(taus[a]), float(taus[b]), 0.0
        )
    else:
        k = int(np.argmin(adev))
        if 0 < k < adev.size - 1:
            z = (la - la[k]) / np.sqrt(0.5 / edf + 0.5 / edf[k])
            if z[:k].max() > LEFT_RISE_SIGMAS and z[k + 1:].max() > RIGHT_RISE_SIGMAS:
                a = k
                while a > 0 and adev[a - 1] <= adev[k] * (1.0 + MINIMUM_BAND):
                    a -= 1
                b = k
                while b < adev.size - 1 and adev[b + 1] <= adev[k] * (1.0 + MINIMUM_BAND):
                    b += 1
                found["bias_instability"] = ReadOff(
                    float(adev[k]) / BIAS_INSTABILITY_FACTOR, float(taus[a]), float(taus[b]), 0.0
                )
    return NoiseTerms(**found)
