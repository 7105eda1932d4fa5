"""AR(p)-model Kalman filters for one gyro channel: OKF, SWAKF and Sage-Husa.

Section 2.2 of the paper (eqs. 4-8, the SWAKF flowchart of Fig. 3).  The state is the AR(p)
form of the noise model (eq. 2, ``p = 5`` in the paper), ``x_k = [y_k, .., y_{k-p+1}, c]``,
with the companion transition of eq. 4 and the measurement ``z_k = H x_k + v_k`` of eqs. 5-6.
:class:`FilterKind` picks the filter: ``okf`` (constant R), ``swakf`` (from ``n_start`` on, the
Sage window of the last ``n_window`` residuals gives ``r_hat`` and ``R_hat``, eq. 8) or
``sage-husa`` (forgetting factor, the paper's ref. [6] baseline).  Where the paper is ambiguous
each reading is a parameter: the residual of eq. 8 (:class:`Residual`), the Q scaling
(:class:`QScaling`), G versus Q (:class:`ProcessNoise`), the initial state and the OKF's R.

:class:`KalmanStream` runs one numba-compiled kernel (plain Python without numba, the same
numbers) over blocks of samples for several channels; :func:`kalman_filter` runs it on a whole
record, so batch and streaming agree bit for bit.  The filters are unit-agnostic; inside
:mod:`fogcompass.model` rates are rad/s and variances (rad/s)^2.

Theory and the readings taken: docs/kalman.md

References
----------
.. [1] N. T. Yen, N. S. Long, V. D. Ket, J. Mil. Sci. Technol. 105 (2025) 52-59,
   doi:10.54939/1859-1043.j.mst.105.2025.52-59; section 2.2, eqs. 4-8, Fig. 3, Table 3.
.. [2] S. Gao, W. Wei, Y. Zhong, A. Subic, IEEE Trans. Aerosp. Electron. Syst. 51(2) (2015)
   1488-1500 (Sage windowing, the paper's ref. [9]).
.. [3] J. Sun et al., Sensors 16(7) (2016) 1073 (Sage-Husa baseline, the paper's ref. [6]).
.. [4] A. P. Sage, G. W. Husa, Proc. Joint Automatic Control Conf. (1969) 760-769.
"""

from __future__ import annotations

import enum
import math
import numbers
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from fogcompass.model.identify import ar_inf_coefficients

from fogcompass.model._numba import HAVE_NUMBA, jit

__all__ = [
    "HAVE_NUMBA",
    "DEFAULT_R_FLOOR_FRACTION",
    "MAX_STEP",
    "VARIANCE_RANGE",
    "MAX_ORDER",
    "MEMORY_BUDGET_BYTES",
    "FilterKind",
    "Residual",
    "ProcessNoise",
    "QScaling",
    "FilterConfig",
    "FilterResult",
    "KalmanStream",
    "kalman_filter",
    "default_measurement_variance",
    "process_noise_variance",
    "transition_matrix",
    "process_noise_matrix",
]


#: default floor of the estimated measurement variance, as a fraction of R0
DEFAULT_R_FLOOR_FRACTION = 1e-6

#: largest step index (n_start, a restored step) the int64 kernel takes, with room to count on
MAX_STEP = 2**62
#: variances (r, q, r_floor, p0_scale * r) are kept in this range [(rad/s)^2]: outside it the covariance
#: arithmetic (products of two variances) under- or overflows
VARIANCE_RANGE = (1e-200, 1e100)
#: largest AR order p: theta**p underflows long before, and the work grows as p**2 per sample
MAX_ORDER = 100
#: memory a stream may allocate for its window ring and covariances [bytes], checked before allocating
MEMORY_BUDGET_BYTES = 2 * 1024**3

# method codes inside the kernel
_OKF, _SWAKF, _SAGE_HUSA = 0, 1, 2


class FilterKind(str, enum.Enum):
    """Which filter :class:`KalmanStream` runs (the kind of filter, not the gyrocompass estimator)."""

    #: plain Kalman filter with constant R (the paper's "OKF")
    OKF = "okf"
    #: Sage sliding-window adaptive KF (eq. 8)
    SWAKF = "swakf"
    #: classical Sage-Husa adaptive KF with a forgetting factor (ref. [6])
    SAGE_HUSA = "sage-husa"


class Residual(str, enum.Enum):
    """Which residual feeds the Sage window of eq. 8."""

    #: ``z_j - H x_hat_j`` with the filtered (posterior) estimate, as eq. 8 is written
    POSTERIOR = "posterior"
    #: ``z_j - H x_prior_j``, the innovation, as in Sage-Husa estimators
    PRIOR = "prior"


class ProcessNoise(str, enum.Enum):
    """How Q enters the covariance prediction."""

    #: ``F P F^T + diag(q x p, 0)``, Q as the paper writes it
    PAPER = "paper"
    #: ``F P F^T + G Q G^T = F P F^T + diag(q, 0, .., 0)``, as eq. 4 implies
    GQG = "gqg"


class QScaling(str, enum.Enum):
    """Reading of "sigma = ARW from the Allan variance" (see the module docstring)."""

    #: sigma = Allan deviation at tau = 1 s: ``Q = N^2 * 1 s^-1``
    ALLAN_1S = "allan_1s"
    #: sigma = per-sample std of white noise of density N: ``Q = N^2 fs``
    PER_SAMPLE = "per_sample"


def _enum(cls, name: str, value):
    try:
        return cls(value)
    except ValueError:
        allowed = ", ".join(repr(m.value) for m in cls)
        raise ValueError(f"{name} must be one of {allowed}, got {name}={value!r}") from None


def _check_real(name: str, value, *, minimum: float | None = None, strict: bool = True,
                maximum: float | None = None, max_strict: bool = True) -> float:
    expect = "a finite real number"
    if minimum is not None:
        expect += f" {'>' if strict else '>='} {minimum:g}"
    if maximum is not None:
        expect += f" and {'<' if max_strict else '<='} {maximum:g}"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be {expect}, got {name}={value!r}")
    out = float(value)
    ok = math.isfinite(out)
    if ok and minimum is not None:
        ok = out > minimum if strict else out >= minimum
    if ok and maximum is not None:
        ok = out < maximum if max_strict else out <= maximum
    if not ok:
        raise ValueError(f"{name} must be {expect}, got {name}={value!r}")
    return out


def _check_int(name: str, value, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_step(name: str, value: int) -> int:
    if value > MAX_STEP:
        raise ValueError(f"{name} = {value:.3g} samples is beyond the largest step index the filter counts "
                         f"to (2**62 = {MAX_STEP:.3g})")
    return value


def _check_variance(name: str, value: float, lower: bool = False) -> float:
    """A variance [(rad/s)^2] inside :data:`VARIANCE_RANGE` (``lower``: also its lower end; 0 passes otherwise)."""
    lo, hi = VARIANCE_RANGE
    if value > hi or (lower and value < lo):
        raise ValueError(f"{name} = {value!r} (rad/s)^2 is outside [{lo:g}, {hi:g}], where the covariance "
                         "arithmetic under- or overflows")
    return value


def _check_stationary(phi: np.ndarray) -> None:
    """The AR(p) part must be stationary: every eigenvalue of its companion matrix inside the unit circle."""
    p = phi.size
    comp = np.zeros((p, p))
    comp[0] = phi
    if p > 1:
        comp[1:, :-1] = np.eye(p - 1)
    radius = float(np.max(np.abs(np.linalg.eigvals(comp))))
    if not radius < 1.0:
        raise ValueError(f"phi = {tuple(float(v) for v in phi)!r} is not a stationary AR model (the largest root "
                         f"of z**p - phi_1 z**(p-1) - ... - phi_p has modulus {radius:.6g}, must be < 1): the "
                         "adaptive filters diverge on it")


# ---------------------------------------------------------------------------
# noise-level helpers
# ---------------------------------------------------------------------------


def default_measurement_variance(arw: float, sample_rate_hz: float, theta: float = 0.0) -> float:
    """Per-sample variance of MA(1)-coloured white noise whose Allan ARW is N.

    With the noise model of :mod:`fogcompass.model.noise`,
    ``w_k = sigma_e (e_k + theta e_{k-1})`` and ``sigma_e = N sqrt(fs) / (1 + theta)``
    (N is the low-frequency level read off the Allan curve), so
    ``var(w_k) = sigma_e^2 (1 + theta^2) = N^2 fs (1 + theta^2) / (1 + theta)^2``.

    Parameters
    ----------
    arw : float
        Angle random walk N, rad/sqrt(s), ``>= 0``.
    sample_rate_hz : float
        Sample rate fs, Hz, ``> 0``.
    theta : float, optional
        MA(1) coefficient (eq. 1 sign), dimensionless, ``|theta| < 1``.  Default 0.

    Returns
    -------
    float
        Variance in (rad/s)^2.

    Raises
    ------
    ValueError
        If an argument is out of range (the name and value are given).

    References
    ----------
    The paper's eq. 1 and Table 3; IEEE Std 952-1997, Annex C (ARW).
    """
    arw = _check_real("arw", arw, minimum=0.0, strict=False)
    fs = _check_real("sample_rate_hz", sample_rate_hz, minimum=0.0)
    theta = _check_real("theta", theta, minimum=-1.0, maximum=1.0)
    return arw * arw * fs * (1.0 + theta * theta) / (1.0 + theta) ** 2


def process_noise_variance(arw: float, sample_rate_hz: float,
                           q_scaling: str | QScaling = QScaling.ALLAN_1S) -> float:
    """Process-noise variance ``sigma^2`` of Q from the Allan ARW (the paper's Q).

    Parameters
    ----------
    arw : float
        Angle random walk N, rad/sqrt(s), ``>= 0``.
    sample_rate_hz : float
        Sample rate fs, Hz, ``> 0``.
    q_scaling : {"allan_1s", "per_sample"} or QScaling, optional
        ``"allan_1s"`` (default): ``N^2 * 1 s^-1`` (sigma is the Allan deviation
        at tau = 1 s); ``"per_sample"``: ``N^2 fs``.

    Returns
    -------
    float
        ``sigma^2`` in (rad/s)^2.

    Raises
    ------
    ValueError
        If an argument is out of range or ``q_scaling`` is unknown.

    References
    ----------
    The paper's section 2.2 (Q below eq. 6); IEEE Std 952-1997, Annex C.
    """
    arw = _check_real("arw", arw, minimum=0.0, strict=False)
    fs = _check_real("sample_rate_hz", sample_rate_hz, minimum=0.0)
    scaling = _enum(QScaling, "q_scaling", q_scaling)
    if scaling is QScaling.ALLAN_1S:
        return arw * arw * 1.0  # times 1 s^-1: the Allan variance at tau = 1 s
    return arw * arw * fs


# ---------------------------------------------------------------------------
# configuration
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class FilterConfig:
    """Immutable settings of one filter (all channels share them).

    Strings are accepted for the enum fields and converted; ``phi`` is stored
    as a tuple of floats.

    Attributes
    ----------
    phi : tuple of float, length 1 <= p <= MAX_ORDER, dimensionless
        AR coefficients ``phi_1 .. phi_p`` (eq. 2; the paper's p = 5) of a
        stationary AR model (every root of ``z**p - phi_1 z**(p-1) - ... - phi_p``
        inside the unit circle, as the AR(inf) form of an invertible MA(1) is).
        The state has ``p + 1`` elements.
    r : float
        Measurement variance R0, (rad/s)^2, in :data:`VARIANCE_RANGE`: the OKF's R
        and the adaptive filters' R before they adapt.
    q : float
        Process-noise variance ``sigma^2``, (rad/s)^2, ``>= 0`` and at most
        ``VARIANCE_RANGE[1]``.
    method : FilterKind or str, optional
        ``"okf"``, ``"swakf"`` (default) or ``"sage-husa"``.
    n_start : int, optional
        Step index from which r_hat/R_hat are used, ``0 <= n_start <= MAX_STEP``.
        Default 12000 (2 min at 100 Hz, the paper's stabilisation time).
    n_window : int, optional
        Sage window length N in samples, ``>= 2``, its ring (8 bytes per sample
        and channel) within :data:`MEMORY_BUDGET_BYTES`.  Default 1000 (10 s at
        100 Hz).
    residual : Residual or str, optional
        ``"posterior"`` (default) or ``"prior"``; see the module docstring.
    process_noise : ProcessNoise or str, optional
        ``"paper"`` (default) or ``"gqg"``.
    r_floor : float or None, optional
        Floor of R_hat, (rad/s)^2, ``> 0``; ``None`` (default) means
        ``DEFAULT_R_FLOOR_FRACTION * r`` (see :attr:`measurement_floor`).
    p0_scale : float, optional
        ``P_0 = p0_scale * r * I``, ``> 0``, with ``p0_scale * r`` in
        :data:`VARIANCE_RANGE`.  Default 1.
    forgetting : float, optional
        Sage-Husa forgetting factor b, ``0 < b < 1`` (typically 0.95-0.999).
        Default 0.99.  Unused by OKF and SWAKF.
    """

    phi: tuple
    r: float
    q: float
    method: FilterKind = FilterKind.SWAKF
    n_start: int = 12000
    n_window: int = 1000
    residual: Residual = Residual.POSTERIOR
    process_noise: ProcessNoise = ProcessNoise.PAPER
    r_floor: float | None = None
    p0_scale: float = 1.0
    forgetting: float = 0.99

    def __post_init__(self):
        set_ = object.__setattr__
        try:
            phi = None if isinstance(self.phi, str) else np.asarray(self.phi, dtype=float)
        except (TypeError, ValueError):
            phi = None
        if phi is None or phi.ndim != 1 or phi.size < 1:
            raise ValueError(
                f"phi must be a 1-D sequence of p >= 1 AR coefficients, got phi={self.phi!r}"
            )
        bad = np.flatnonzero(~np.isfinite(phi))
        if bad.size:
            raise ValueError(f"phi must be finite, got phi[{bad[0]}]={phi[bad[0]]}")
        if phi.size > MAX_ORDER:
            raise ValueError(f"phi has {phi.size} AR coefficients, at most MAX_ORDER = {MAX_ORDER}")
        _check_stationary(phi)
        set_(self, "phi", tuple(float(v) for v in phi))
        set_(self, "r", _check_variance("r", _check_real("r", self.r, minimum=0.0), lower=True))
        set_(self, "q", _check_variance("q", _check_real("q", self.q, minimum=0.0, strict=False)))
        set_(self, "method", _enum(FilterKind, "method", self.method))
        set_(self, "n_start", _check_step("n_start", _check_int("n_start", self.n_start, 0)))
        set_(self, "n_window", _check_int("n_window", self.n_window, 2))
        if self.n_window * 8 > MEMORY_BUDGET_BYTES:
            raise ValueError(f"n_window = {self.n_window} samples needs a window ring of "
                             f"{self.n_window * 8 / 2**30:.3g} GiB per channel, more than the "
                             f"{MEMORY_BUDGET_BYTES / 2**30:g} GiB budget")
        set_(self, "residual", _enum(Residual, "residual", self.residual))
        set_(self, "process_noise", _enum(ProcessNoise, "process_noise", self.process_noise))
        if self.r_floor is not None:
            set_(self, "r_floor", _check_variance("r_floor", _check_real("r_floor", self.r_floor, minimum=0.0)))
        set_(self, "p0_scale", _check_real("p0_scale", self.p0_scale, minimum=0.0))
        lo, hi = VARIANCE_RANGE
        if not lo <= self.p0_scale * self.r <= hi:
            raise ValueError(f"P_0 = p0_scale * r = {self.p0_scale!r} * {self.r!r} = {self.p0_scale * self.r:g} "
                             f"(rad/s)^2 is outside [{lo:g}, {hi:g}], where the covariance arithmetic under- or "
                             "overflows")
        set_(self, "forgetting", _check_real("forgetting", self.forgetting, minimum=0.0,
                                             maximum=1.0))

    @property
    def order(self) -> int:
        """AR order p (the state has ``p + 1`` elements)."""
        return len(self.phi)

    @property
    def measurement_floor(self) -> float:
        """The floor actually applied to R_hat, (rad/s)^2."""
        return DEFAULT_R_FLOOR_FRACTION * self.r if self.r_floor is None else self.r_floor

    @classmethod
    def from_noise(cls, arw_rad_sqrt_s: float, sample_rate_hz: float, theta: float,
                   method: str | FilterKind = FilterKind.SWAKF, *, start_s: float = 120.0,
                   window_s: float = 10.0, order: int = 5,
                   q_scaling: str | QScaling = QScaling.ALLAN_1S, q: float | None = None,
                   r: float | None = None, **kwargs) -> "FilterConfig":
        """Build a config from the gyro's Allan ARW and MA(1) theta.

        ``phi`` from :func:`~fogcompass.model.identify.ar_inf_coefficients`
        (eq. 2), ``r`` from :func:`default_measurement_variance`, ``q`` from
        :func:`process_noise_variance`; ``n_start = round(start_s * fs)`` and
        ``n_window = round(window_s * fs)``.

        Parameters
        ----------
        arw_rad_sqrt_s : float
            Angle random walk N, rad/sqrt(s), ``> 0``.
        sample_rate_hz : float
            Sample rate fs, Hz, ``> 0``.
        theta : float
            MA(1) coefficient, eq. 1 sign, ``|theta| < 1``.
        method : FilterKind or str, optional
            Default ``"swakf"``.
        start_s : float, optional
            Time after which the window estimates are used, s, ``>= 0``.
            Default 120 (the paper's 2 min).
        window_s : float, optional
            Window length, s; must give ``n_window >= 2``.  Default 10.
        order : int, optional
            AR truncation order p, ``>= 1``.  Default 5.
        q_scaling : QScaling or str, optional
            Default ``"allan_1s"``.
        q, r : float, optional
            Override the derived variances, (rad/s)^2.
        **kwargs
            Further :class:`FilterConfig` fields (``residual``,
            ``process_noise``, ``r_floor``, ``p0_scale``, ``forgetting``).

        Returns
        -------
        FilterConfig

        Raises
        ------
        ValueError
            On any out-of-range value (name and value in the message).

        References
        ----------
        The paper's eqs. 2, 4-8 and Table 3.
        """
        arw = _check_real("arw_rad_sqrt_s", arw_rad_sqrt_s, minimum=0.0)
        fs = _check_real("sample_rate_hz", sample_rate_hz, minimum=0.0)
        start_s = _check_real("start_s", start_s, minimum=0.0, strict=False)
        window_s = _check_real("window_s", window_s, minimum=0.0)
        if not isinstance(order, bool) and isinstance(order, numbers.Integral) and order > MAX_ORDER:
            raise ValueError(f"order must be an integer in 1..{MAX_ORDER} (MAX_ORDER), got order={order!r}")
        for name, seconds in (("start_s", start_s), ("window_s", window_s)):
            if seconds * fs > MAX_STEP:
                raise ValueError(f"{name} = {seconds:g} s at sample_rate_hz = {fs:g} is {seconds * fs:.3g} samples, "
                                 f"beyond the largest step index the filter counts to (2**62 = {MAX_STEP:.3g})")
        ar = ar_inf_coefficients(theta, order)
        if r is None:
            r = default_measurement_variance(arw, fs, theta)
        if q is None:
            q = process_noise_variance(arw, fs, q_scaling)
        else:
            _enum(QScaling, "q_scaling", q_scaling)
        n_window = int(round(window_s * fs))
        if n_window < 2:
            raise ValueError(
                f"window_s * sample_rate_hz must give n_window >= 2 samples, got "
                f"window_s={window_s} at sample_rate_hz={fs} (n_window={n_window})"
            )
        return cls(phi=tuple(ar.phi), r=r, q=q, method=method,
                   n_start=int(round(start_s * fs)), n_window=n_window, **kwargs)


def transition_matrix(phi) -> np.ndarray:
    """The companion transition matrix F of eq. 4 for AR(p) coefficients.

    Parameters
    ----------
    phi : array_like, shape (p,), dimensionless
        AR coefficients phi_1..phi_p.

    Returns
    -------
    numpy.ndarray, shape (p + 1, p + 1)
        First row ``[phi_1 .. phi_p, 1]``, ``F[i, i-1] = 1`` for ``i = 1..p-1``,
        ``F[p, p] = 1``.

    References
    ----------
    The paper's eq. 4.
    """
    phi = np.asarray(phi, dtype=float).ravel()
    p = phi.size
    f = np.zeros((p + 1, p + 1))
    f[0, :p] = phi
    f[0, p] = 1.0
    for i in range(1, p):
        f[i, i - 1] = 1.0
    f[p, p] = 1.0
    return f


def process_noise_matrix(config: FilterConfig) -> np.ndarray:
    """The matrix added to ``F P F^T`` in the prediction, per ``config.process_noise``.

    Parameters
    ----------
    config : FilterConfig

    Returns
    -------
    numpy.ndarray, shape (p + 1, p + 1), (rad/s)^2
        ``diag(q x p, 0)`` for ``"paper"``, ``diag(q, 0, .., 0)`` for ``"gqg"``.

    References
    ----------
    The paper's eq. 4 (G) and the Q given below eq. 6.
    """
    return np.diag(_q_diagonal(config))


def _q_diagonal(config: FilterConfig) -> np.ndarray:
    p = config.order
    qd = np.zeros(p + 1)
    if config.process_noise is ProcessNoise.PAPER:
        qd[:p] = config.q
    else:
        qd[0] = config.q
    return qd


# ---------------------------------------------------------------------------
# the kernel
# ---------------------------------------------------------------------------


def _advance(z, out, x, P, g, buf, sums, sh, aux, step0,
             phi, qd, r0, r_floor, p0_scale, method, n_start, n_window, use_prior, forgetting):
    """Advance all channels over a block; returns the new step counter.

    z : (m, C) measurements; out : (5, m, C) filtered, r_hat, R_used, K_0, c_hat;
    x : (C, n) state; P : (C, n, n) covariance (kept symmetric); g : (n,) scratch;
    phi : (p,) tuple, qd : (n,) tuple of Q's diagonal (tuples make p a compile-time
    constant for numba, one specialisation per order, so the short loops unroll);
    buf : (n_window, C) residual ring; sums : (C, 2) sum e, sum e^2 of the ring;
    sh : (C, 2) Sage-Husa r, R; aux : (1,) running b**(j+1) of Sage-Husa;
    step0 : absolute index of z[0].  Nothing is allocated.

    Predict and update are fused: with ``u = P f`` (f the first row of F) the
    predicted covariance is ``Pp[0, 0] = f.u + q_0``, ``Pp[i, 0] = u[m(i)]``
    and ``Pp[i, j] = P[m(i), m(j)] + q_i delta_ij`` for ``i, j >= 1``, where
    ``m(i) = i - 1`` (``i < p``) and ``m(p) = p``; the posterior is
    ``Pp - g g^T / S`` with ``g = Pp[:, 0]``.  Writing the upper triangle in
    descending order reads only old (not yet overwritten) upper-triangle values.
    """
    m = z.shape[0]
    nch = z.shape[1]
    p = len(phi)  # phi, qd are tuples: p is a compile-time constant, loops unroll
    n = p + 1
    one_minus_sum_phi = 1.0
    for i in range(p):
        one_minus_sum_phi -= phi[i]
    inv_w = 1.0 / n_window
    bpow = aux[0]
    d = 0.0
    step = step0
    pos = step0 % n_window
    for t in range(m):
        k = step
        window_on = method == 1 and k >= n_start and k >= n_window
        sh_on = method == 2 and k >= n_start
        if sh_on:
            bpow = bpow * forgetting
            d = (1.0 - forgetting) / (1.0 - bpow)
        refresh = pos == n_window - 1
        for ch in range(nch):
            zk = z[t, ch]
            if k == 0:
                # initial state and covariance (reading 5); no prediction before z_0
                for i in range(p):
                    x[ch, i] = zk
                x[ch, p] = zk * one_minus_sum_phi
                for i in range(n):
                    for j in range(n):
                        P[ch, i, j] = 0.0
                    P[ch, i, i] = p0_scale * r0
                for i in range(n):
                    g[i] = P[ch, i, 0]
                xp0 = zk
            else:
                # g = first column of F P F^T + Q, from u = P f: u[p] first
                gp = P[ch, p, p]
                for j in range(p):
                    gp += P[ch, p, j] * phi[j]
                g00 = gp
                for i in range(p - 1, -1, -1):
                    acc = P[ch, i, p]
                    for j in range(p):
                        acc += P[ch, i, j] * phi[j]
                    g00 += phi[i] * acc
                    if i < p - 1:
                        g[i + 1] = acc  # Pp[i + 1, 0] = u[i]; u[p - 1] enters g_0 only
                g[p] = gp
                g[0] = g00 + qd[0]
                # state prediction
                y0 = x[ch, p]
                for j in range(p):
                    y0 += phi[j] * x[ch, j]
                for i in range(p - 1, 0, -1):
                    x[ch, i] = x[ch, i - 1]
                x[ch, 0] = y0
                xp0 = y0
            pp00 = g[0]
            # measurement bias and variance for this step
            if window_on:
                rh = sums[ch, 0] * inv_w
                rk = sums[ch, 1] * inv_w - rh * rh
                if rk < r_floor:
                    rk = r_floor
            elif sh_on:
                rh = sh[ch, 0]
                eps = zk - xp0 - rh
                rk = (1.0 - d) * sh[ch, 1] + d * (eps * eps - pp00)
                if rk < r_floor:
                    rk = r_floor
                sh[ch, 0] = (1.0 - d) * rh + d * (zk - xp0)
                sh[ch, 1] = rk
            else:
                rh = 0.0
                rk = r0
            s = pp00 + rk
            inv_s = 1.0 / s
            innov = zk - xp0 - rh
            for i in range(n):
                x[ch, i] += g[i] * inv_s * innov
            if k == 0:
                for i in range(n):
                    ki = g[i] * inv_s
                    for j in range(i, n):
                        v = P[ch, i, j] - ki * g[j]
                        P[ch, i, j] = v
                        P[ch, j, i] = v
            else:
                # fused covariance prediction and update (descending order)
                kp = g[p] * inv_s
                P[ch, p, p] = P[ch, p, p] + qd[p] - kp * g[p]
                for i in range(p - 1, 0, -1):
                    ki = g[i] * inv_s
                    v = P[ch, i - 1, p] - ki * g[p]
                    P[ch, i, p] = v
                    P[ch, p, i] = v
                    for j in range(p - 1, i, -1):
                        v = P[ch, i - 1, j - 1] - ki * g[j]
                        P[ch, i, j] = v
                        P[ch, j, i] = v
                    P[ch, i, i] = P[ch, i - 1, i - 1] + qd[i] - ki * g[i]
                k0 = g[0] * inv_s
                for j in range(1, n):
                    v = g[j] - k0 * g[j]
                    P[ch, 0, j] = v
                    P[ch, j, 0] = v
                P[ch, 0, 0] = g[0] - k0 * g[0]
            # residual ring for the Sage window (eq. 8)
            if use_prior:
                e = zk - xp0
            else:
                e = zk - x[ch, 0]
            old = buf[pos, ch]
            buf[pos, ch] = e
            sums[ch, 0] += e - old
            sums[ch, 1] += e * e - old * old
            if refresh:
                s1 = 0.0
                s2 = 0.0
                for i in range(n_window):
                    v = buf[i, ch]
                    s1 += v
                    s2 += v * v
                sums[ch, 0] = s1
                sums[ch, 1] = s2
            out[0, t, ch] = x[ch, 0]
            out[1, t, ch] = rh
            out[2, t, ch] = rk
            out[3, t, ch] = g[0] * inv_s
            out[4, t, ch] = x[ch, p]
        step += 1
        pos += 1
        if pos == n_window:
            pos = 0
    aux[0] = bpow
    return step


_advance = jit(_advance)


# ---------------------------------------------------------------------------
# results, streaming object, batch front end
# ---------------------------------------------------------------------------


class FilterResult(NamedTuple):
    """Per-sample outputs of a filter run; every field has the shape of the input.

    Attributes
    ----------
    filtered : numpy.ndarray, rad/s
        ``H x_hat``, the filtered (posterior) estimate of y_k.
    r_hat : numpy.ndarray, rad/s
        Measurement bias removed at each step (0 while not adapting).
    R_hat : numpy.ndarray, (rad/s)^2
        Measurement variance used at each step (R0 while not adapting).
    gain : numpy.ndarray, dimensionless
        First component K_0 of the Kalman gain.
    c_hat : numpy.ndarray, rad/s
        Estimate of the AR constant c (eq. 2).
    """

    filtered: np.ndarray
    r_hat: np.ndarray
    R_hat: np.ndarray
    gain: np.ndarray
    c_hat: np.ndarray


_STATE_KEYS = ("step", "x", "P", "window", "window_sums", "sage_husa", "forgetting_power")


class KalmanStream:
    """Sample-by-sample (or block-by-block) OKF/SWAKF/Sage-Husa for several channels.

    All channels (axes, Monte Carlo runs, positions) share one config and
    advance together; each is filtered independently and gives bit for bit
    what it gives alone.

    Parameters
    ----------
    config : FilterConfig
    channels : int, optional
        Number of independent channels, ``>= 1``.  Default 1.

    Examples
    --------
    >>> cfg = FilterConfig(phi=(0.0576, -0.0033, 0.00019, -1.1e-5, 6.34e-7),
    ...                    r=1e-8, q=1e-10, method="okf")
    >>> stream = KalmanStream(cfg)
    >>> res = stream.process(np.zeros((10, 1)))
    >>> res.filtered.shape
    (10, 1)

    References
    ----------
    The paper's eqs. 4-8 and Fig. 3; Gao et al. (2015) for the Sage window;
    Sun et al. (2016) for Sage-Husa.
    """

    def __init__(self, config: FilterConfig, channels: int = 1):
        if not isinstance(config, FilterConfig):
            raise ValueError(f"config must be a FilterConfig, got {type(config).__name__}")
        self._config = config
        self._channels = _check_int("channels", channels, 1)
        n = config.order + 1
        need = 8 * self._channels * (config.n_window + n * n + n + 4)
        if need > MEMORY_BUDGET_BYTES:
            raise ValueError(f"a filter of {self._channels} channel(s) with n_window = {config.n_window} and AR order "
                             f"{config.order} needs {need / 2**30:.3g} GiB of state, more than the "
                             f"{MEMORY_BUDGET_BYTES / 2**30:g} GiB budget")
        self._phi = tuple(float(v) for v in config.phi)
        self._qd = tuple(float(v) for v in _q_diagonal(config))
        self._method = {FilterKind.OKF: _OKF, FilterKind.SWAKF: _SWAKF,
                        FilterKind.SAGE_HUSA: _SAGE_HUSA}[config.method]
        self._g = np.zeros(n)
        self._step = 0
        self._x = np.zeros((self._channels, n))
        self._P = np.zeros((self._channels, n, n))
        self._buf = np.zeros((config.n_window, self._channels))
        self._sums = np.zeros((self._channels, 2))
        self._sh = np.zeros((self._channels, 2))
        self._sh[:, 0] = 0.0
        self._sh[:, 1] = config.r
        self._aux = np.ones(1)

    @property
    def config(self) -> FilterConfig:
        """The filter settings."""
        return self._config

    @property
    def channels(self) -> int:
        """Number of channels."""
        return self._channels

    @property
    def step(self) -> int:
        """Number of samples processed so far (absolute index of the next one)."""
        return self._step

    def _as_block(self, block) -> tuple[np.ndarray, tuple]:
        if np.iscomplexobj(block):
            raise ValueError("block must be real, got a complex array")
        try:
            arr = np.asarray(block, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"block must be numeric, got {block!r:.80}") from None
        nch = self._channels
        if arr.ndim == 0 and nch == 1:
            return arr.reshape(1, 1), ()
        if arr.ndim == 1 and arr.shape[0] == nch:
            return arr.reshape(1, nch), (nch,)
        if arr.ndim == 2 and arr.shape[1] == nch:
            return arr, arr.shape
        raise ValueError(
            f"block must be one sample of shape ({nch},)"
            f"{' or a scalar' if nch == 1 else ''} or a block of shape (m, {nch}), "
            f"got shape {arr.shape}"
        )

    def process(self, block) -> FilterResult:
        """Filter one sample or a block and keep the state for the next call.

        Parameters
        ----------
        block : float or array_like, shape (channels,) or (m, channels), rad/s
            One sample (a scalar when ``channels == 1``) or ``m >= 0`` samples.
            Must be finite.

        Returns
        -------
        FilterResult
            Each field has the shape of ``block``.

        Raises
        ------
        ValueError
            On a wrong shape, or a non-finite value (the first bad sample index
            within the block, its absolute step and the channel are named).  The
            state is unchanged when an error is raised, so no data are lost.
        """
        z, shape = self._as_block(block)
        finite = np.isfinite(z)
        if not finite.all():
            t, ch = (int(v) for v in np.argwhere(~finite)[0])
            raise ValueError(
                f"block must be finite, got block[{t}, {ch}]={z[t, ch]} at sample index "
                f"{t} (absolute step {self._step + t}), channel {ch}"
            )
        z = np.ascontiguousarray(z)
        m = z.shape[0]
        out = np.empty((5, m, self._channels))
        if m:
            cfg = self._config
            self._step = int(_advance(
                z, out, self._x, self._P, self._g, self._buf, self._sums, self._sh,
                self._aux, self._step, self._phi, self._qd, cfg.r, cfg.measurement_floor,
                cfg.p0_scale, self._method, cfg.n_start, cfg.n_window,
                cfg.residual is Residual.PRIOR, cfg.forgetting,
            ))
        return FilterResult(*(out[i].reshape(shape) for i in range(5)))

    def get_state(self) -> dict:
        """Deep copy of everything the filter carries between calls.

        Returns
        -------
        dict
            ``config`` (FilterConfig), ``channels`` (int), ``step`` (int),
            ``x`` (channels, p+1), ``P`` (channels, p+1, p+1), ``window``
            (n_window, channels) residual ring, ``window_sums`` (channels, 2)
            running sums of e and e^2, ``sage_husa`` (channels, 2) recursive
            r and R, ``forgetting_power`` (float, running b**(j+1)).
        """
        return {
            "config": self._config,
            "channels": self._channels,
            "step": self._step,
            "x": self._x.copy(),
            "P": self._P.copy(),
            "window": self._buf.copy(),
            "window_sums": self._sums.copy(),
            "sage_husa": self._sh.copy(),
            "forgetting_power": float(self._aux[0]),
        }

    def set_state(self, state: dict) -> None:
        """Restore a state from :meth:`get_state` exactly (outputs then repeat bit for bit).

        Parameters
        ----------
        state : dict
            As returned by :meth:`get_state` of a stream with the same config
            and channel count.

        Raises
        ------
        ValueError
            If a key is missing, the config or channel count differs, or an
            array has the wrong shape or non-finite values.
        """
        if not isinstance(state, dict):
            raise ValueError(f"state must be a dict from get_state(), got {type(state).__name__}")
        missing = [key for key in ("config", "channels", *_STATE_KEYS) if key not in state]
        if missing:
            raise ValueError(f"state is missing key(s) {missing}")
        if state["config"] != self._config:
            raise ValueError(
                f"state was saved with a different config: got {state['config']!r}, "
                f"expected {self._config!r}"
            )
        if state["channels"] != self._channels:
            raise ValueError(
                f"state has channels={state['channels']!r}, expected channels={self._channels}"
            )
        step = _check_step("state['step']", _check_int("state['step']", state["step"], 0))
        arrays = {}
        for key, current in (("x", self._x), ("P", self._P), ("window", self._buf),
                             ("window_sums", self._sums), ("sage_husa", self._sh)):
            arr = np.array(state[key], dtype=np.float64)
            if arr.shape != current.shape:
                raise ValueError(
                    f"state['{key}'] must have shape {current.shape}, got {arr.shape}"
                )
            if not np.isfinite(arr).all():
                raise ValueError(f"state['{key}'] must be finite")
            arrays[key] = arr
        bpow = _check_real("state['forgetting_power']", state["forgetting_power"],
                           minimum=0.0, maximum=1.0, max_strict=False)
        self._step = step
        self._x[...] = arrays["x"]
        self._P[...] = arrays["P"]
        self._buf[...] = arrays["window"]
        self._sums[...] = arrays["window_sums"]
        self._sh[...] = arrays["sage_husa"]
        self._aux[0] = bpow

    def __repr__(self) -> str:
        return (f"KalmanStream(method={self._config.method.value!r}, "
                f"channels={self._channels}, step={self._step})")


def kalman_filter(z, config: FilterConfig) -> FilterResult:
    """Run an OKF / SWAKF / Sage-Husa filter over a whole record.

    Implemented with :class:`KalmanStream`, so the numbers equal a streaming run
    over any split of ``z`` into blocks, bit for bit.

    Parameters
    ----------
    z : array_like, shape (n,) or (n, channels), rad/s
        Raw gyro samples ``z_k = y_k`` (eq. 5); columns are independent
        channels (axes, Monte Carlo runs, positions).  Must be finite.
    config : FilterConfig

    Returns
    -------
    FilterResult
        Each field has the shape of ``z``.

    Raises
    ------
    ValueError
        If ``z`` is not 1-D or 2-D with at least one channel, or has a
        non-finite value (the first bad index and channel are named).

    References
    ----------
    The paper's eqs. 4-8 and Fig. 3; Gao et al. (2015), Sage windowing;
    Sun et al. (2016), Sage-Husa.
    """
    if np.iscomplexobj(z):
        raise ValueError("z must be real, got a complex array")
    try:
        arr = np.asarray(z, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"z must be a numeric array, got {z!r:.80}") from None
    if arr.ndim not in (1, 2) or (arr.ndim == 2 and arr.shape[1] < 1):
        raise ValueError(
            f"z must have shape (n,) or (n, channels) with channels >= 1, got shape {arr.shape}"
        )
    z2 = arr.reshape(arr.shape[0], -1) if arr.ndim == 2 else arr.reshape(-1, 1)
    finite = np.isfinite(z2)
    if not finite.all():
        t, ch = (int(v) for v in np.argwhere(~finite)[0])
        where = f"z[{t}, {ch}]" if arr.ndim == 2 else f"z[{t}]"
        raise ValueError(
            f"z must be finite, got {where}={z2[t, ch]} at index {t}, channel {ch}"
        )
    res = KalmanStream(config, z2.shape[1]).process(z2)
    return FilterResult(*(field.reshape(arr.shape) for field in res))
