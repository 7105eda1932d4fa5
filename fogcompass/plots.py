"""Figures of the command line and the scenarios (matplotlib, Agg backend, PNG)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fogcompass.model import units  # noqa: E402

__all__ = ["plot_acf_pacf", "plot_allan", "plot_allan_readoffs"]


def _save(fig, path) -> Path:
    from fogcompass.atomic import atomic_path

    path = Path(path)
    try:
        with atomic_path(path, suffix=path.suffix) as tmp:
            fig.savefig(tmp, dpi=120)
    finally:
        plt.close(fig)
    return path


def plot_acf_pacf(result, path, title: str = "") -> Path:
    """ACF and PACF stems with the +-1.96/sqrt(N) band (the paper's Fig. 1 layout).

    Parameters
    ----------
    result : fogcompass.model.identify.IdentifyResult
    path : str or Path
        PNG file to write.
    """
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    lags = np.arange(len(result.acf))
    for ax, values, name in ((axes[0], result.acf, "ACF"), (axes[1], result.pacf, "PACF")):
        ax.vlines(lags[1:], 0.0, values[1:], color="C0")
        ax.plot(lags[1:], values[1:], "o", color="C0", ms=4)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.axhspan(-result.band, result.band, color="C1", alpha=0.25, label=f"±1.96/√N = ±{result.band:.4f}")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("lag [samples]")
    axes[0].set_title(title or f"suggested model: {result.suggested_model}, ACF(1) = {result.acf1:.4f}")
    fig.tight_layout()
    return _save(fig, path)


def plot_allan(taus_s, adev, path, adev_lo=None, adev_hi=None, lines=(), unit: str = "deg/h",
               title: str = "", curves=()) -> Path:
    """Log-log Allan deviation with its confidence band and the read-off lines.

    Parameters
    ----------
    taus_s, adev : array_like, shape (k,)
        Averaging times [s] and deviation [unit].
    path : str or Path
        PNG file to write.
    adev_lo, adev_hi : array_like, shape (k,), optional
        Confidence bounds.
    lines : sequence of (label, taus, values)
        Read-off lines to draw (dashed).
    curves : sequence of (label, taus, adev)
        Extra Allan curves (e.g. filtered outputs) on the same axes.
    """
    fig, ax = plt.subplots(figsize=(8, 5.5))
    taus_s = np.asarray(taus_s)
    ax.loglog(taus_s, adev, "o-", ms=3, label="Allan deviation", color="C0")
    if adev_lo is not None and adev_hi is not None:
        ax.fill_between(taus_s, adev_lo, adev_hi, color="C0", alpha=0.2, label="confidence band")
    for i, (label, t, a) in enumerate(curves):
        ax.loglog(t, a, "o-", ms=3, label=label, color=f"C{i + 4}")
    for i, (label, t, v) in enumerate(lines):
        ax.loglog(t, v, "--", lw=1.2, color=f"C{i + 1}", label=label)
    ax.set_xlabel("averaging time τ [s]")
    ax.set_ylabel(f"σ(τ) [{unit}]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_allan_readoffs(result, terms, path, title: str = "", curves=()) -> Path:
    """Allan deviation (in deg/h) with the IEEE Std 952 read-off lines drawn.

    Parameters
    ----------
    result : fogcompass.model.allan.AllanResult
        Computed from a rate in rad/s.
    terms : fogcompass.model.allan.NoiseTerms
        Read-offs of ``result`` (SI values).
    path : str or Path
        PNG file to write.
    curves : sequence of (label, taus_s, adev_deg_h)
        Extra curves.
    """
    tt = np.asarray(result.taus_s)
    dh = units.DEG_PER_H
    lines = []
    if terms.quantization is not None:
        q = terms.quantization.value
        lines.append((f"Q = {q / units.ARCSEC:.4g} arcsec", tt, np.sqrt(3.0) * q / tt / dh))
    if terms.arw is not None:
        n = terms.arw.value
        lines.append((f"ARW N = {n / units.DEG_PER_SQRT_H:.4g} deg/√h", tt, n / np.sqrt(tt) / dh))
    if terms.bias_instability is not None:
        b = terms.bias_instability.value
        lines.append((f"0.664 B, B = {b / dh:.4g} deg/h", tt, np.full_like(tt, 0.664 * b / dh)))
    if terms.rrw is not None:
        k = terms.rrw.value
        lines.append((f"RRW K = {k / units.DEG_PER_H_PER_SQRT_H:.4g} deg/h/√h", tt, k * np.sqrt(tt / 3.0) / dh))
    if terms.rate_ramp is not None:
        r = terms.rate_ramp.value
        lines.append((f"R = {r / units.DEG_PER_H_PER_H:.4g} deg/h/h", tt, r * tt / np.sqrt(2.0) / dh))
    adev = np.asarray(result.adev) / dh
    top, bottom = adev.max() * 3.0, adev.min() / 3.0
    lines = [(lab, t, np.where((v > bottom) & (v < top), v, np.nan)) for lab, t, v in lines]
    return plot_allan(tt, adev, path, np.asarray(result.adev_lo) / dh, np.asarray(result.adev_hi) / dh,
                      lines, "deg/h", title, curves)
