"""Noise-model identification: ACF, PACF, the Table 1 model choice, MA(1) -> AR(inf).

This is section 2.1 of the paper as plain functions on arrays:

1. :func:`acf` and :func:`pacf` (Yule-Walker PACF by the Durbin-Levinson
   recursion, :func:`pacf_from_acf`) with the +-1.96/sqrt(N) band of the paper's
   Fig. 1 (:func:`confidence_band`);
2. :func:`suggest_model` applies the paper's Table 1 (ACF/PACF "sharp cut-off"
   versus "gradual decay") with a stated statistical meaning of both phrases;
3. :func:`ma1_theta_from_r1` inverts eq. 3 for the invertible MA(1) root,
   :func:`white_from_moments` gives the white level and theta from the second moments of
   block means (the gyrocompass's estimate from its running sums), and
   :func:`ar_inf_coefficients` truncates the AR(inf) form of eq. 2 (Table 2);
4. :func:`identify_series` chains all of it for one series.

Nothing here depends on the unit of the series: the ACF/PACF are dimensionless,
and the AR constant ``c`` has the unit of the series' mean.

Sign convention of the MA(1) coefficient
----------------------------------------
The paper writes MA(1) as eq. 1, ``y_k = mu + e_k + theta e_{k-1}``, for which
``ACF(1) = theta / (1 + theta^2)`` (eq. 3): theta has the sign of ACF(1).  The
paper says its measured ACF(1) is *negative*, yet its Table 2 has
``phi_1 = theta = +0.0576``; with eqs. 1-3 that requires a *positive* ACF(1).
Box & Jenkins write MA(1) as ``y_k = e_k - theta e_{k-1}``, which flips the sign
and would reconcile a negative ACF(1) with a positive theta.  This module follows
eqs. 1-3 literally (``convention="paper"``, the default) and offers the
Box-Jenkins sign as ``convention="box-jenkins"``; it does not guess which one the
paper used.

References
----------
.. [1] N. T. Yen, N. S. Long, V. D. Ket, "An enhanced random noise suppression
   method for fiber optic gyroscopes to improve gyrocompass performance",
   J. Mil. Sci. Technol. 105 (2025) 52-59, doi:10.54939/1859-1043.j.mst.105.2025.52-59;
   section 2.1, eqs. 1-3, Tables 1-2, Fig. 1.
.. [2] G. E. P. Box, G. M. Jenkins, G. C. Reinsel, *Time Series Analysis:
   Forecasting and Control*, 4th ed., Wiley, 2008, ch. 2-3 (sample ACF,
   Bartlett's variance formula, PACF, model identification).
.. [3] P. J. Brockwell, R. A. Davis, *Time Series: Theory and Methods*, 2nd ed.,
   Springer, 1991, sec. 5.2 (Durbin-Levinson algorithm), sec. 7.2 (sample ACF).
"""

from __future__ import annotations

import enum
import math
import numbers
from dataclasses import dataclass

import numpy as np
from scipy import fft as sp_fft
from scipy import stats

__all__ = [
    "BAND_Z",
    "CHANCE_FRACTION",
    "TAIL_ALPHA",
    "ModelKind",
    "MaConvention",
    "ModelSuggestion",
    "ArCoefficients",
    "IdentifyResult",
    "acf",
    "pacf",
    "pacf_from_acf",
    "confidence_band",
    "suggest_model",
    "ma1_theta_from_r1",
    "white_from_moments",
    "THETA_LIMIT",
    "ar_inf_coefficients",
    "identify_series",
    "WhiteLevel",
    "identify_white",
]

#: two-sided 95 % normal quantile of the paper's Fig. 1 band, +-BAND_Z/sqrt(N)
BAND_Z = 1.96
#: fraction of white-noise lags expected outside the 95 % band by chance
CHANCE_FRACTION = 0.05
#: false-alarm level of each of the two white-tail tests in :func:`suggest_model`
TAIL_ALPHA = 0.01


class ModelKind(str, enum.Enum):
    """Model family chosen by :func:`suggest_model` (the paper's Table 1 rows)."""

    WHITE = "white"
    AR = "AR"
    MA = "MA"
    ARMA = "ARMA"


class MaConvention(str, enum.Enum):
    """Sign convention of the MA(1) coefficient (see the module docstring)."""

    #: eq. 1 of the paper: ``y_k = mu + e_k + theta e_{k-1}``
    PAPER = "paper"
    #: Box & Jenkins: ``y_k = mu + e_k - theta e_{k-1}``
    BOX_JENKINS = "box-jenkins"


@dataclass(frozen=True)
class ModelSuggestion:
    """Outcome of the Table 1 rule.

    Attributes
    ----------
    model : str
        ``"white"``, ``"AR(p)"``, ``"MA(q)"`` with the order filled in, or
        ``"ARMA(p,q)"`` literally (Table 1 gives the family, not the orders,
        when both functions decay gradually).
    kind : ModelKind
        The family as an enum.
    acf_cutoff, pacf_cutoff : int or None
        Lag at which the ACF / PACF cuts off (``0``: no lag is significant, the
        function looks white); ``None``: no cut-off at a lag <= ``max_order``
        (gradual decay).
    band : float
        The +-1.96/sqrt(n) band half-width, dimensionless.
    reason : str
        One sentence saying why.
    """

    model: str
    kind: ModelKind
    acf_cutoff: int | None
    pacf_cutoff: int | None
    band: float
    reason: str


@dataclass(frozen=True, eq=False)
class ArCoefficients:
    """Truncated AR(inf) form of an MA(1) model (the paper's eq. 2).

    Attributes
    ----------
    phi : numpy.ndarray, shape (order,), dimensionless
        ``phi[i-1] = (-1)**(i+1) * theta**i`` for ``i = 1..order`` (read-only).
    c : float
        ``mean * (1 - sum(phi))``, in the unit of the series.
    theta : float
        The MA(1) coefficient (eq. 1 sign convention).
    order : int
        Truncation order.
    """

    phi: np.ndarray
    c: float
    theta: float
    order: int


@dataclass(frozen=True, eq=False)
class IdentifyResult:
    """Everything :func:`identify_series` finds for one series.

    Attributes
    ----------
    n : int
        Number of samples.
    acf, pacf : numpy.ndarray, shape (nlags + 1,), dimensionless
        Sample ACF and Yule-Walker PACF, lag 0 = 1 (read-only).
    band : float
        +-1.96/sqrt(n) band half-width.
    acf1 : float
        ``acf[1]``, the r_1 of eq. 3.
    ma1_theta : float
        Invertible MA(1) coefficient from eq. 3 (paper sign convention).
    ar_coefficients : numpy.ndarray, shape (order,), dimensionless
        The eq. 2 coefficients phi_1..phi_order (read-only).
    ar_constant : float
        ``c = mean(x) * (1 - sum(phi))``, in the unit of the series.
    suggested_model : str
        ``suggestion.model``.
    suggestion : ModelSuggestion
        The full Table 1 outcome.
    """

    n: int
    acf: np.ndarray
    pacf: np.ndarray
    band: float
    acf1: float
    ma1_theta: float
    ar_coefficients: np.ndarray
    ar_constant: float
    suggested_model: str
    suggestion: ModelSuggestion

    def to_dict(self) -> dict:
        """Return the result as plain JSON-able Python types (lists, floats, str).

        Returns
        -------
        dict
            Keys ``n, acf1, ma1_theta, ar_coefficients, ar_constant,
            suggested_model, model_kind, band, acf_cutoff, pacf_cutoff, reason,
            acf, pacf``.
        """
        return {
            "n": int(self.n),
            "acf1": float(self.acf1),
            "ma1_theta": float(self.ma1_theta),
            "ar_coefficients": [float(v) for v in self.ar_coefficients],
            "ar_constant": float(self.ar_constant),
            "suggested_model": str(self.suggested_model),
            "model_kind": self.suggestion.kind.value,
            "band": float(self.band),
            "acf_cutoff": _optional_int(self.suggestion.acf_cutoff),
            "pacf_cutoff": _optional_int(self.suggestion.pacf_cutoff),
            "reason": str(self.suggestion.reason),
            "acf": [float(v) for v in self.acf],
            "pacf": [float(v) for v in self.pacf],
        }


# ---------------------------------------------------------------------------
# validation helpers
# ---------------------------------------------------------------------------


def _optional_int(value: int | None) -> int | None:
    return None if value is None else int(value)


def _check_int(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer >= {minimum}, got {name}={value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {name}={value}")
    return int(value)


def _check_scalar(name: str, value) -> float:
    if isinstance(value, bool) or np.ndim(value) != 0:
        raise ValueError(f"{name} must be a real scalar, got {name}={value!r}")
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real scalar, got {name}={value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {name}={out}")
    return out


def _check_finite_1d(name: str, values) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"{name} must be 1-D, got an array of shape {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"{name} must be finite, got {name}[{i}]={arr[i]} "
            f"({bad.size} non-finite value(s), first at index {i})"
        )
    return arr


def _check_series(x, nlags) -> tuple[np.ndarray, int]:
    nlags = _check_int("nlags", nlags, 1)
    arr = _check_finite_1d("x", x)
    if arr.size <= nlags:
        raise ValueError(
            f"x must be longer than nlags (len(x) > nlags), got len(x)={arr.size} "
            f"with nlags={nlags}"
        )
    if np.ptp(arr) == 0.0:
        raise ValueError(f"x must not be constant, got all {arr.size} values equal to {arr[0]}")
    return arr, nlags


def _check_correlogram(name: str, values) -> np.ndarray:
    arr = _check_finite_1d(name, values)
    if arr.size < 2:
        raise ValueError(f"{name} must hold lags 0..nlags with nlags >= 1, got length {arr.size}")
    if abs(arr[0] - 1.0) > 1e-9:
        raise ValueError(f"{name}[0] must be 1 (lag 0 of a normalised function), got {arr[0]}")
    return arr


# ---------------------------------------------------------------------------
# ACF, PACF, band
# ---------------------------------------------------------------------------


def acf(x, nlags: int = 40) -> np.ndarray:
    """Sample autocorrelation function (biased estimator), computed by FFT.

    ``r_k = sum_{t=0}^{n-1-k} (x_t - m)(x_{t+k} - m) / sum_{t=0}^{n-1} (x_t - m)^2``
    with ``m`` the sample mean.  The biased (1/n) normalisation keeps the
    sequence positive semi-definite, so :func:`pacf_from_acf` always succeeds on
    it.  The FFT (zero-padded to at least ``2n - 1``, so there is no circular
    wrap) agrees with the direct sum to rounding error.

    Parameters
    ----------
    x : array_like, shape (n,), any unit
        The series, equally spaced in time; finite, not constant.
    nlags : int, optional
        Largest lag, ``1 <= nlags < n``.  Default 40.

    Returns
    -------
    numpy.ndarray, shape (nlags + 1,), dimensionless
        ``r_0 = 1, r_1, ..., r_nlags``.

    Raises
    ------
    ValueError
        If ``x`` is not 1-D, has a non-finite value (the first index is named),
        has ``len(x) <= nlags``, is constant, or ``nlags < 1``.

    References
    ----------
    Box, Jenkins & Reinsel (2008), sec. 2.1.5; Brockwell & Davis (1991), sec. 7.2;
    the paper's section 2.1 and Fig. 1.
    """
    arr, nlags = _check_series(x, nlags)
    n = arr.size
    d = arr - arr.mean()
    nfft = sp_fft.next_fast_len(2 * n - 1, real=True)
    spectrum = sp_fft.rfft(d, nfft)
    acov = sp_fft.irfft(spectrum.real**2 + spectrum.imag**2, nfft)[: nlags + 1]
    return acov / acov[0]


def pacf_from_acf(r) -> np.ndarray:
    """Partial autocorrelation from an autocorrelation sequence (Durbin-Levinson).

    With ``phi_11 = r_1``, ``v_1 = 1 - r_1^2`` and for ``k = 2..m``::

        phi_kk  = (r_k - sum_{j=1}^{k-1} phi_{k-1,j} r_{k-j}) / v_{k-1}
        phi_kj  = phi_{k-1,j} - phi_kk phi_{k-1,k-j},   j = 1..k-1
        v_k     = v_{k-1} (1 - phi_kk^2)

    the PACF at lag k is ``phi_kk`` (the last Yule-Walker AR(k) coefficient).

    Parameters
    ----------
    r : array_like, shape (m + 1,), dimensionless
        Autocorrelations at lags 0..m, ``r[0] = 1``, ``m >= 1``; must be positive
        definite (any sample ACF from :func:`acf` of a non-degenerate series is).

    Returns
    -------
    numpy.ndarray, shape (m + 1,), dimensionless
        ``1, phi_11, phi_22, ..., phi_mm``.

    Raises
    ------
    ValueError
        If ``r`` is not 1-D and finite, ``r[0] != 1``, or the sequence is not
        positive definite (``|phi_kk| >= 1`` at some lag, named in the message).

    References
    ----------
    Brockwell & Davis (1991), sec. 5.2, Proposition 5.2.1; Box, Jenkins & Reinsel
    (2008), sec. 3.2.5 and appendix A3.2.
    """
    r = _check_correlogram("r", r)
    m = r.size - 1
    out = np.empty(m + 1)
    out[0] = 1.0
    phi = np.zeros(m)  # phi[:k] holds phi_{k,1..k}
    v = 1.0
    for k in range(1, m + 1):
        num = r[k] - np.dot(phi[: k - 1], r[k - 1 : 0 : -1])
        pkk = num / v
        if not abs(pkk) < 1.0:
            raise ValueError(
                f"r must be a positive-definite autocorrelation sequence, but the "
                f"Durbin-Levinson recursion gives |phi_kk|={abs(pkk):.6g} >= 1 at lag k={k}"
            )
        if k > 1:
            prev = phi[: k - 1].copy()
            phi[: k - 1] = prev - pkk * prev[::-1]
        phi[k - 1] = pkk
        v *= 1.0 - pkk * pkk
        out[k] = pkk
    return out


def pacf(x, nlags: int = 40) -> np.ndarray:
    """Sample partial autocorrelation (Yule-Walker, via Durbin-Levinson on :func:`acf`).

    Parameters
    ----------
    x : array_like, shape (n,), any unit
        The series; finite, not constant.
    nlags : int, optional
        Largest lag, ``1 <= nlags < n``.  Default 40.

    Returns
    -------
    numpy.ndarray, shape (nlags + 1,), dimensionless
        Lag 0 = 1, then phi_11 .. phi_{nlags,nlags}.

    Raises
    ------
    ValueError
        As :func:`acf`.

    References
    ----------
    Brockwell & Davis (1991), sec. 5.2; Box, Jenkins & Reinsel (2008), sec. 3.2.5;
    the paper's section 2.1 and Fig. 1.
    """
    return pacf_from_acf(acf(x, nlags))


def confidence_band(n: int) -> float:
    """Half-width of the +-1.96/sqrt(N) white-noise band of the paper's Fig. 1.

    Parameters
    ----------
    n : int
        Number of samples, ``n >= 1``.

    Returns
    -------
    float
        ``1.96 / sqrt(n)``, dimensionless.

    References
    ----------
    Box, Jenkins & Reinsel (2008), sec. 2.1.6 (large-lag standard error);
    the paper's Fig. 1.
    """
    n = _check_int("n", n, 1)
    return BAND_Z / math.sqrt(n)


# ---------------------------------------------------------------------------
# Table 1
# ---------------------------------------------------------------------------


def _tail_is_white(z: np.ndarray) -> bool:
    """Whether standardised values ``z`` (shape (m,)) look like white noise.

    Two tests at level :data:`TAIL_ALPHA` each: the number of ``|z| > 1.96`` is
    at most the ``1 - TAIL_ALPHA`` quantile of Binomial(m, 0.05), and
    ``max |z|`` is below the Bonferroni bound ``Phi^-1(1 - TAIL_ALPHA / (2m))``.
    """
    m = z.size
    if m == 0:
        return True
    abs_z = np.abs(z)
    allowed = stats.binom.ppf(1.0 - TAIL_ALPHA, m, CHANCE_FRACTION)
    z_max = stats.norm.isf(TAIL_ALPHA / (2.0 * m))
    return bool(np.count_nonzero(abs_z > BAND_Z) <= allowed and abs_z.max() <= z_max)


def _cutoff(values: np.ndarray, n: int, max_order: int, bartlett: bool) -> int | None:
    """Smallest lag L in 0..max_order at which ``values`` cut off, else None.

    ``values`` has shape (nlags + 1,) with lag 0 first.  Lag L (L >= 1) must be
    outside the band scaled for order L-1, and lags L+1..nlags, scaled for order
    L, must pass :func:`_tail_is_white`.  With ``bartlett`` (ACF) the scale for
    order L is ``sqrt((1 + 2 sum_{j<=L} r_j^2) / n)``; otherwise (PACF) 1/sqrt(n).
    """
    nlags = values.size - 1
    scale = np.full(nlags + 1, 1.0 / math.sqrt(n))
    if bartlett:
        scale = np.sqrt((1.0 + 2.0 * np.concatenate(([0.0], np.cumsum(values[1:] ** 2)))) / n)
    for lag in range(max_order + 1):
        if lag > 0 and abs(values[lag]) <= BAND_Z * scale[lag - 1]:
            continue
        if _tail_is_white(values[lag + 1 :] / scale[lag]):
            return lag
    return None


def _order_model(kind: ModelKind, order: int) -> tuple[str, ModelKind]:
    if order == 0:
        return "white", ModelKind.WHITE
    return f"{kind.value}({order})", kind


def suggest_model(acf_values, pacf_values, n: int, max_order: int = 10) -> ModelSuggestion:
    """Choose AR / MA / ARMA / white from an ACF and a PACF (the paper's Table 1).

    Definitions (``nlags = len(acf_values) - 1``, all tests two-sided):

    *Cut-off at lag L* (``1 <= L <= max_order``): lag L lies outside the 95 %
    band for order L-1 (see below), and lags ``L+1..nlags`` are consistent with white noise, i.e. (a) at
    most the binomial margin of them lie outside the band -- the
    ``1 - TAIL_ALPHA`` (99 %) quantile of Binomial(nlags - L, 0.05), the chance
    fraction of 5 % plus a margin -- and (b) none exceeds the Bonferroni bound
    ``Phi^-1(1 - TAIL_ALPHA / (2 (nlags - L)))`` (about 3.6 for 40 lags), so a
    strong lag cannot hide inside the chance count.  The cut-off is the smallest
    such L.  For the PACF the band is +-1.96/sqrt(n) (Quenouille's
    ``var = 1/n`` beyond the AR order); for the ACF, beyond a candidate MA order L
    the band is Bartlett's ``+-1.96 sqrt((1 + 2 sum_{j<=L} r_j^2) / n)``, which is
    the paper's band for L = 0 and widens with the retained lags.  The reported
    ``band`` is always the paper's +-1.96/sqrt(n).

    *Cut-off at lag 0*: all lags ``1..nlags`` pass (a) and (b) -- nothing is
    significant beyond chance; the function looks white.

    *Gradual decay*: no cut-off at any lag ``<= max_order``.

    Decision (Table 1, with AR(0) = MA(0) = white):

    * ACF decays, PACF cuts at p -> ``"AR(p)"``;
    * ACF cuts at q, PACF decays -> ``"MA(q)"``;
    * both decay -> ``"ARMA(p,q)"`` (family only; Table 1 gives no orders);
    * both cut off (a finite AR(p) or MA(q) eventually "cuts" both at large
      enough lags, because the decaying one drops into the band) -> the lower
      order wins: ACF order < PACF order -> MA, PACF order < ACF order -> AR;
    * equal orders L -> the function whose lag L+1 is closer to zero is the one
      that truly cuts off: ``|acf[L+1]| < |pacf[L+1]|`` -> ``"MA(L)"``, else
      ``"AR(L)"`` (exact ties go to AR);
    * any rule that yields order 0 -> ``"white"``.

    For white noise the chance of a non-white answer is at most about
    ``2 * TAIL_ALPHA`` (= 2 %) per function, and since the answer is "white"
    whenever either function passes, in practice about 1-2 %.

    Parameters
    ----------
    acf_values : array_like, shape (nlags + 1,), dimensionless
        Sample ACF, lag 0 = 1 (from :func:`acf`).
    pacf_values : array_like, shape (nlags + 1,), dimensionless
        Sample PACF, lag 0 = 1 (from :func:`pacf`), same length.
    n : int
        Number of samples the functions were estimated from, ``n >= 1``.
    max_order : int, optional
        Largest order called a cut-off, ``1 <= max_order < nlags``.  Default 10.

    Returns
    -------
    ModelSuggestion

    Raises
    ------
    ValueError
        On non-finite values, a lag 0 that is not 1, different lengths, or
        ``n`` / ``max_order`` out of range.

    References
    ----------
    The paper's Table 1 and section 2.1; Box, Jenkins & Reinsel (2008),
    sec. 6.2 (identification, Bartlett and Quenouille standard errors).
    """
    r = _check_correlogram("acf_values", acf_values)
    p = _check_correlogram("pacf_values", pacf_values)
    if r.size != p.size:
        raise ValueError(
            f"acf_values and pacf_values must have the same length, got "
            f"len(acf_values)={r.size} and len(pacf_values)={p.size}"
        )
    n = _check_int("n", n, 1)
    max_order = _check_int("max_order", max_order, 1)
    nlags = r.size - 1
    if max_order >= nlags:
        raise ValueError(
            f"max_order must be < nlags so a tail is left to test, got "
            f"max_order={max_order} with nlags={nlags}"
        )
    band = confidence_band(n)
    q_cut = _cutoff(r, n, max_order, bartlett=True)
    p_cut = _cutoff(p, n, max_order, bartlett=False)

    if q_cut is None and p_cut is None:
        model, kind = "ARMA(p,q)", ModelKind.ARMA
        reason = (
            f"Both the ACF and the PACF decay gradually (no cut-off at a lag <= "
            f"{max_order}), so Table 1 gives a mixed ARMA(p,q) model."
        )
    elif q_cut is None:
        model, kind = _order_model(ModelKind.AR, p_cut)
        reason = (
            f"The ACF decays gradually while the PACF cuts off at lag {p_cut}, "
            f"so Table 1 gives {model}."
        )
    elif p_cut is None:
        model, kind = _order_model(ModelKind.MA, q_cut)
        reason = (
            f"The ACF cuts off at lag {q_cut} while the PACF decays gradually, "
            f"so Table 1 gives {model}."
        )
    elif min(q_cut, p_cut) == 0:
        model, kind = "white", ModelKind.WHITE
        which = "ACF" if q_cut == 0 else "PACF"
        reason = (
            f"No lag of the {which} is significant beyond chance at the "
            f"+-{BAND_Z}/sqrt({n}) band, so the series is white."
        )
    elif q_cut != p_cut:
        if q_cut < p_cut:
            model, kind = _order_model(ModelKind.MA, q_cut)
        else:
            model, kind = _order_model(ModelKind.AR, p_cut)
        reason = (
            f"Both cut off (ACF at lag {q_cut}, PACF at lag {p_cut}); the lower "
            f"order wins, giving {model}."
        )
    else:
        lag = q_cut + 1
        if abs(r[lag]) < abs(p[lag]):
            model, kind = _order_model(ModelKind.MA, q_cut)
        else:
            model, kind = _order_model(ModelKind.AR, p_cut)
        reason = (
            f"Both cut off at lag {q_cut}; at lag {lag} |ACF|={abs(r[lag]):.3g} and "
            f"|PACF|={abs(p[lag]):.3g}, the smaller one marks the true cut-off, "
            f"giving {model}."
        )
    return ModelSuggestion(
        model=model, kind=kind, acf_cutoff=q_cut, pacf_cutoff=p_cut, band=band, reason=reason
    )


# ---------------------------------------------------------------------------
# eq. 3 and eq. 2
# ---------------------------------------------------------------------------


def ma1_theta_from_r1(r1: float, convention: str | MaConvention = "paper") -> float:
    """Invertible MA(1) coefficient from the lag-1 autocorrelation (inverse of eq. 3).

    Eq. 3, ``r1 = theta / (1 + theta^2)``, has the two roots theta and 1/theta;
    the invertible one (``|theta| < 1``) is
    ``theta = (1 - sqrt(1 - 4 r1^2)) / (2 r1)``, evaluated here in the
    cancellation-free form ``2 r1 / (1 + sqrt(1 - 4 r1^2))`` (theta = 0 at r1 = 0).

    Sign convention: with the paper's eq. 1, ``y_k = mu + e_k + theta e_{k-1}``,
    theta has the sign of ACF(1).  (The paper reports a negative ACF(1) but a
    positive theta = phi_1 = 0.0576 in Table 2, which fits eqs. 1-3 only with a
    positive ACF(1).)  ``convention="box-jenkins"`` uses
    ``y_k = mu + e_k - theta e_{k-1}`` and returns the negated value.

    Parameters
    ----------
    r1 : float
        Lag-1 autocorrelation, dimensionless, ``|r1| < 0.5``.
    convention : {"paper", "box-jenkins"} or MaConvention, optional
        Sign convention of theta.  Default ``"paper"`` (eq. 1).

    Returns
    -------
    float
        theta, dimensionless, ``|theta| < 1``.

    Raises
    ------
    ValueError
        If ``r1`` is not finite or ``|r1| >= 0.5`` (no real invertible MA(1)
        has such an ACF(1)), or ``convention`` is unknown.

    References
    ----------
    The paper's eqs. 1 and 3; Box, Jenkins & Reinsel (2008), sec. 3.3.3
    (MA(1) with the minus-sign convention).
    """
    try:
        conv = MaConvention(convention)
    except ValueError:
        allowed = ", ".join(repr(c.value) for c in MaConvention)
        raise ValueError(
            f"convention must be one of {allowed}, got convention={convention!r}"
        ) from None
    if isinstance(r1, bool) or np.ndim(r1) != 0:
        raise ValueError(f"r1 must be a real scalar, got r1={r1!r}")
    r1 = float(r1)
    if not (math.isfinite(r1) and abs(r1) < 0.5):
        raise ValueError(f"|r1| must be < 0.5 for a real MA(1) theta, got r1={r1:.6g}")
    theta = 2.0 * r1 / (1.0 + math.sqrt(1.0 - 4.0 * r1 * r1))
    return -theta if conv is MaConvention.BOX_JENKINS else theta


#: largest |ACF(1)| the white-level estimator takes (an MA(1) has |ACF(1)| < 0.5)
_R1_LIMIT = 0.49
#: largest ``|theta|`` :func:`white_from_moments` returns: the MA(1) theta of ACF(1) = +-0.49
THETA_LIMIT = ma1_theta_from_r1(_R1_LIMIT)


def white_from_moments(s2: float, s11: float, n: int, blocks: int) -> tuple:
    """MA(1) white level and theta from the second moments of block means.

    For ``blocks`` consecutive block means ``z_b`` of ``m_b`` samples each (``n = sum m_b``)
    of MA(1) noise ``s_e (e_k + theta e_{k-1})``, ``m_b^2 var(z_b) = s_e^2 ((1 + theta)^2
    m_b - 2 theta)`` and ``m_b m_{b+1} cov(z_b, z_{b+1}) = s_e^2 theta``.  With
    ``s2 = sum m_b^2 (z_b - z)^2`` and ``s11 = sum m_b m_{b+1} (z_b - z)(z_{b+1} - z)``
    (z the overall mean) the moment equations give, with ``rho = s11 / s2`` and
    ``kappa = blocks / n``: ``rho ((1 + theta)^2 - 2 theta kappa) = theta kappa``, the
    quadratic ``theta^2 + beta theta + 1 = 0`` (``beta = 2 - 2 kappa - kappa / rho``)
    whose invertible root is taken (clipped to :data:`THETA_LIMIT`), and
    ``s_e^2 = s2 / ((1 + theta)^2 n - 2 theta blocks)``.  For blocks of one sample
    (``blocks == n``) this is the usual estimator: ``theta / (1 + theta^2)`` equals the
    lag-one autocorrelation ``rho``, clipped to +-0.49 -- :func:`ma1_theta_from_r1` of
    the clipped ``rho`` in exact arithmetic.

    Parameters
    ----------
    s2, s11 : float
        The weighted second moments above [unit of z squared].
    n : int
        Samples behind the block means.
    blocks : int
        Number of block means, ``1 <= blocks <= n``.

    Returns
    -------
    (float, float)
        s_e [unit of z] and theta; (0, 0) when ``s2 <= 0`` or ``n < 3``.

    Notes
    -----
    The root is not computed by :func:`ma1_theta_from_r1` when ``blocks == n``: the two
    evaluation orders agree only to rounding (they differ in the last bits for about 40 %
    of random ``rho``, most near the clip), and the gyrocompass, its stream (both FMU
    builds) and the scenario results are held to this function's bits.  Only
    :data:`THETA_LIMIT` is shared: it is :func:`ma1_theta_from_r1` at ACF(1) = 0.49,
    bit for bit the constant the gyrocompass used.
    """
    if not s2 > 0 or n < 3:
        return 0.0, 0.0
    rho = s11 / s2
    kappa = blocks / n
    if rho == 0.0:
        theta = 0.0
    else:
        beta = 2.0 - 2.0 * kappa - kappa / rho
        disc = beta * beta - 4.0
        if disc < 0.0:
            theta = math.copysign(THETA_LIMIT, rho)
        else:
            theta = -2.0 / (beta + math.copysign(math.sqrt(disc), beta))
        theta = max(-THETA_LIMIT, min(THETA_LIMIT, theta))
    return math.sqrt(s2 / ((1.0 + theta) ** 2 * n - 2.0 * theta * blocks)), theta


def ar_inf_coefficients(theta: float, order: int = 5, mean: float = 0.0) -> ArCoefficients:
    """Truncated AR(inf) form of the MA(1) model (the paper's eq. 2, Table 2).

    Inverting eq. 1 (``e_k = (y_k - mu) - theta e_{k-1}``) and substituting
    repeatedly gives ``y_k = sum_i phi_i y_{k-i} + c + e_k`` with
    ``phi_i = (-1)**(i+1) theta**i`` and ``c = mu (1 - sum_i phi_i)``; the series
    converges for ``|theta| < 1`` and is cut at ``order`` (the paper uses 5).

    Parameters
    ----------
    theta : float
        MA(1) coefficient in the eq. 1 convention, dimensionless, ``|theta| < 1``.
    order : int, optional
        Truncation order, ``>= 1``.  Default 5.
    mean : float, optional
        Mean mu of the series, in its unit.  Default 0.

    Returns
    -------
    ArCoefficients
        ``phi`` (shape (order,)), ``c`` (unit of ``mean``), ``theta``, ``order``.

    Raises
    ------
    ValueError
        If ``theta`` is not finite or ``|theta| >= 1`` (not invertible), ``order``
        is not an integer >= 1, or ``mean`` is not finite.

    References
    ----------
    The paper's eq. 2 and Table 2; Box, Jenkins & Reinsel (2008), sec. 3.1.3
    (invertibility).
    """
    theta = _check_scalar("theta", theta)
    if not abs(theta) < 1.0:
        raise ValueError(
            f"|theta| must be < 1 for an invertible MA(1) (AR(inf) form), got theta={theta:.6g}"
        )
    order = _check_int("order", order, 1)
    mean = _check_scalar("mean", mean)
    i = np.arange(1, order + 1)
    phi = -((-theta) ** i)
    phi.setflags(write=False)
    c = mean * (1.0 - float(phi.sum()))
    return ArCoefficients(phi=phi, c=c, theta=theta, order=order)


def identify_series(x, nlags: int = 40, order: int = 5) -> IdentifyResult:
    """Run the paper's section 2.1 on one series: ACF/PACF, Table 1, eq. 3, eq. 2.

    The Table 1 suggestion uses ``max_order = min(10, nlags - 1)``.  The MA(1)
    coefficient and the AR(order) coefficients are computed whatever Table 1
    suggests (the paper's pipeline assumes MA(1)); check ``suggested_model``.

    Parameters
    ----------
    x : array_like, shape (n,), any unit (e.g. rad/s)
        The series; finite, not constant, longer than ``nlags``.
    nlags : int, optional
        Largest ACF/PACF lag, ``>= 2`` (a cut-off needs a tail).  Default 40.
    order : int, optional
        AR(inf) truncation order, ``1 <= order < len(x)``.  Default 5 (the paper's).

    Returns
    -------
    IdentifyResult
        ``ar_constant`` is in the unit of ``x``; everything else dimensionless.

    Raises
    ------
    ValueError
        As :func:`acf`; and if ``|ACF(1)| >= 0.5``, because then the series is
        not MA(1)-like and eq. 3 has no real invertible root.

    References
    ----------
    The paper's section 2.1, eqs. 1-3, Tables 1-2, Fig. 1.
    """
    nlags = _check_int("nlags", nlags, 2)
    order = _check_int("order", order, 1)
    arr, nlags = _check_series(x, nlags)
    if order >= arr.size:
        raise ValueError(f"order must be < len(x) (an AR model of the series' own length or longer says nothing), "
                         f"got order={order} with len(x)={arr.size}")
    r = acf(arr, nlags)
    p = pacf_from_acf(r)
    n = arr.size
    suggestion = suggest_model(r, p, n, max_order=min(10, nlags - 1))
    acf1 = float(r[1])
    try:
        theta = ma1_theta_from_r1(acf1)
    except ValueError:
        raise ValueError(
            f"the series is not MA(1)-like: |ACF(1)| must be < 0.5 for eq. 3 to have "
            f"a real invertible theta, got ACF(1)={acf1:.6g} "
            f"(Table 1 suggests {suggestion.model})"
        ) from None
    ar = ar_inf_coefficients(theta, order, mean=float(arr.mean()))
    r.setflags(write=False)
    p.setflags(write=False)
    return IdentifyResult(
        n=n,
        acf=r,
        pacf=p,
        band=suggestion.band,
        acf1=acf1,
        ma1_theta=theta,
        ar_coefficients=ar.phi,
        ar_constant=ar.c,
        suggested_model=suggestion.model,
        suggestion=suggestion,
    )


@dataclass(frozen=True)
class WhiteLevel:
    """The white-noise level of a series, as :func:`identify_white` reads it.

    arw : angle random walk N [unit of the series x sqrt(s)] (rad/sqrt(s) for a rate in rad/s), 0 for a
        constant series
    ma1_theta : MA(1) coefficient theta (eq. 3, the paper's sign convention), dimensionless, 0 for a
        constant series
    """

    arw: float
    ma1_theta: float


def identify_white(x, sample_rate_hz: float) -> WhiteLevel:
    """White-noise level and MA(1) theta of a series from its variance and lag-1 autocorrelation.

    The series is read as MA(1), ``y_k = mu + e_k + theta e_{k-1}`` (eq. 1): theta from ACF(1) by
    :func:`ma1_theta_from_r1` (ACF(1) clipped to +-0.49, so every series gives an invertible theta), the
    innovation deviation ``sigma_e = sqrt(var / (1 + theta^2))``, and the ARW of the white noise with the
    MA(1) spectrum's level at zero frequency, ``N = sigma_e (1 + theta) / sqrt(sample_rate_hz)``.  This is
    how ``fogcompass filter`` identifies the filter noise levels from the first ``--start`` seconds of a
    column.

    Parameters
    ----------
    x : numpy.ndarray, shape (n,), n >= 2, a rate (e.g. rad/s)
        The series (used as given: finite values expected).
    sample_rate_hz : float
        Its sample rate [Hz], > 0.

    Returns
    -------
    WhiteLevel
        ``arw`` in [unit of x * sqrt(s)], ``ma1_theta`` dimensionless; both 0 for a constant series.

    References
    ----------
    The paper's eqs. 1 and 3; IEEE Std 952-1997, annex C (ARW as the level of the white rate noise).
    """
    d = x - x.mean()
    var = float(np.dot(d, d) / d.size)
    if var <= 0:
        return WhiteLevel(0.0, 0.0)
    r1 = float(np.dot(d[1:], d[:-1]) / d.size / var)
    theta = ma1_theta_from_r1(max(-0.49, min(0.49, r1)))
    sigma_e = math.sqrt(var / (1.0 + theta * theta))
    return WhiteLevel(sigma_e * (1.0 + theta) / math.sqrt(sample_rate_hz), theta)
