"""The estimators of the Earth-rate components: one registry, read by every layer.

The CLI's ``--method`` choices, the Gyrocompass FMU's ``method`` parameter (both builds), the
Monte Carlo evaluation and the scenarios take the list of estimators from :data:`REGISTRY`;
adding an estimator is one entry here plus its implementation.

========  ==========================================================================
``raw``   the mean of the samples since power-on
``okf``   the paper's procedure with the OKF: filter from power-on, average the
          filtered signal after the settling time
``swakf`` the same with the SWAKF (eqs. 4-8)
``best``  the GLS (best linear unbiased) estimate of a constant in the modelled noise
========  ==========================================================================
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

__all__ = ["Method", "EstimatorInfo", "REGISTRY", "names", "get"]


class Method(str, enum.Enum):
    """Estimator of the Earth-rate components (the keys of :data:`REGISTRY`)."""

    RAW = "raw"
    OKF = "okf"
    SWAKF = "swakf"
    BEST = "best"


@dataclass(frozen=True)
class EstimatorInfo:
    """What the rest of fogcompass needs to know of one estimator.

    name : the registry key (a :class:`Method` value)
    title : a few words for tables and plot legends
    filtered : the paper's filter-then-average procedure: its estimate is only defined (and
        may only be reported aligned) after twice the settling time
    fmu : offered by the Gyrocompass FMU (both builds)
    """

    name: str
    title: str
    filtered: bool
    fmu: bool = True


#: estimator name -> its description, in the order tables and plots list them
REGISTRY = {
    Method.RAW.value: EstimatorInfo(Method.RAW.value, "mean of the raw samples", filtered=False),
    Method.OKF.value: EstimatorInfo(Method.OKF.value, "OKF, then the mean after settling", filtered=True),
    Method.SWAKF.value: EstimatorInfo(Method.SWAKF.value, "SWAKF, then the mean after settling", filtered=True),
    Method.BEST.value: EstimatorInfo(Method.BEST.value, "GLS of a constant in the modelled noise", filtered=False),
}


def names(*, filtered: bool | None = None, fmu: bool | None = None) -> tuple:
    """Estimator names in registry order, optionally only the (un)filtered or FMU ones."""
    return tuple(k for k, v in REGISTRY.items()
                 if (filtered is None or v.filtered == filtered) and (fmu is None or v.fmu == fmu))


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
