"""Named unit-conversion constants (multiply an edge value by one to get SI).

Every conversion between the units used at the edges of fogcompass (CLI, CSV,
FMU variables) and the SI/radian units used inside :mod:`fogcompass.model`
goes through one of these names.

Examples
--------
>>> rate_rad_s = 15.0 * DEG_PER_H          # 15 deg/h in rad/s
>>> arw_rad_sqrt_s = 0.01 * DEG_PER_SQRT_H  # 0.01 deg/sqrt(h) in rad/sqrt(s)
"""

import math
from typing import NamedTuple

#: one degree in radians
DEG = math.pi / 180.0
#: one arc-minute in radians
ARCMIN = DEG / 60.0
#: one arc-second in radians
ARCSEC = DEG / 3600.0
#: one hour in seconds
HOUR = 3600.0
#: one minute in seconds
MINUTE = 60.0

#: 1 deg/s in rad/s
DEG_PER_S = DEG
#: 1 deg/h in rad/s
DEG_PER_H = DEG / HOUR
#: angle random walk: 1 deg/sqrt(h) in rad/sqrt(s)
DEG_PER_SQRT_H = DEG / math.sqrt(HOUR)
#: white rate noise density: 1 deg/h/sqrt(Hz) in rad/sqrt(s); equals 1/60 deg/sqrt(h)
DEG_PER_H_PER_SQRT_HZ = DEG_PER_H
#: rate random walk: 1 deg/h/sqrt(h) in rad/s/sqrt(s)
DEG_PER_H_PER_SQRT_H = DEG_PER_H / math.sqrt(HOUR)
#: rate ramp: 1 deg/h/h in rad/s^2
DEG_PER_H_PER_H = DEG_PER_H / HOUR
#: velocity random walk: 1 m/s/sqrt(h) in m/s/sqrt(s)
M_S_PER_SQRT_H = 1.0 / math.sqrt(HOUR)
#: standard gravity (used only to convert g-units from datasheets/frames)
STANDARD_GRAVITY = 9.80665
#: 1 micro-g in m/s^2
MICRO_G = 1e-6 * STANDARD_GRAVITY
#: 1 milli-g in m/s^2
MILLI_G = 1e-3 * STANDARD_GRAVITY
#: 1 ppm (scale factor) as a fraction
PPM = 1e-6
#: 1 mrad in rad
MRAD = 1e-3


class Unit(NamedTuple):
    """One unit of the edges (CLI, CSV columns, FMU variables, frame profiles).

    * ``quantity``: what it measures (the FMI ``quantity`` of an FMU variable in this unit)
    * ``factor``: SI value = value x factor
    * ``base``: SI base-unit exponents {kg, m, s, A, K, mol, cd, rad} for an FMI ``BaseUnit``;
      None where the unit has no plain SI base form written (noise densities, degC)
    """

    quantity: str
    factor: float
    base: dict | None


#: every unit fogcompass reads or writes at an edge, by its symbol; the one table the FMU model
#: descriptions, the frame profiles and the CSV column suffixes are derived from
UNITS = {
    "rad": Unit("Angle", 1.0, {"rad": 1}),
    "mrad": Unit("Angle", MRAD, {"rad": 1}),
    "urad": Unit("Angle", 1e-6, {"rad": 1}),
    "deg": Unit("Angle", DEG, {"rad": 1}),
    "arcsec": Unit("Angle", ARCSEC, {"rad": 1}),
    "rad/s": Unit("AngularVelocity", 1.0, {"rad": 1, "s": -1}),
    "mrad/s": Unit("AngularVelocity", MRAD, {"rad": 1, "s": -1}),
    "deg/s": Unit("AngularVelocity", DEG_PER_S, {"rad": 1, "s": -1}),
    "deg/h": Unit("AngularVelocity", DEG_PER_H, {"rad": 1, "s": -1}),
    "m/s2": Unit("Acceleration", 1.0, {"m": 1, "s": -2}),
    "g": Unit("Acceleration", STANDARD_GRAVITY, {"m": 1, "s": -2}),
    "mg": Unit("Acceleration", MILLI_G, {"m": 1, "s": -2}),
    "ug": Unit("Acceleration", MICRO_G, {"m": 1, "s": -2}),
    "m/s": Unit("Velocity", 1.0, {"m": 1, "s": -1}),
    "mm/s": Unit("Velocity", 1e-3, {"m": 1, "s": -1}),
    "m": Unit("Length", 1.0, {"m": 1}),
    "s": Unit("Time", 1.0, {"s": 1}),
    "ms": Unit("Time", 1e-3, {"s": 1}),
    "us": Unit("Time", 1e-6, {"s": 1}),
    "Hz": Unit("Frequency", 1.0, {"s": -1}),
    "degC": Unit("Temperature", 1.0, None),
    "deg/sqrt(h)": Unit("AngleRandomWalk", DEG_PER_SQRT_H, None),
    "deg/h/sqrt(h)": Unit("RateRandomWalk", DEG_PER_H_PER_SQRT_H, None),
    "1": Unit("Dimensionless", 1.0, None),
}


def factor(unit: str) -> float:
    """SI value = value x ``factor(unit)``.

    Raises
    ------
    ValueError
        Naming the unit and the known ones.
    """
    try:
        return UNITS[unit].factor
    except KeyError:
        raise ValueError(f"unknown unit {unit!r}; expected one of {', '.join(UNITS)}") from None
