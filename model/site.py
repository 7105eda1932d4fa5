"""The paper's test setup, written once: site, sample rate, settling, Sage window, requirement.

Every scenario, the demo, the CLI defaults, the FMU parameter defaults and the emulator take
these values from here; a test that checks a paper figure names them from here too.

Source: the paper (Yen, Long & Ket 2025), sections 3.2-3.3: the IMU500 on a levelled turntable
at the test site in Hanoi (21.0278 deg N), 100 Hz output, the filters settling for 2 minutes
(N_start) before their output is averaged, a Sage window of 10 s, and the SINS500K static
heading specification of 0.3 deg x sec(latitude) (its ref. [10]).
"""

from __future__ import annotations

import math

from fogcompass.model import units

__all__ = [
    "LATITUDE_DEG",
    "SAMPLE_RATE_HZ",
    "SETTLING_S",
    "SWAKF_WINDOW_S",
    "NOISE_PROFILE",
    "REQUIREMENT_AT_EQUATOR_DEG",
    "latitude",
    "requirement",
    "requirement_deg",
]

#: latitude of the paper's test site [deg N]
LATITUDE_DEG = 21.0278
#: IMU output rate of the paper's records [Hz]
SAMPLE_RATE_HZ = 100.0
#: filter settling time before the filtered output is averaged (the paper's N_start, 2 min) [s]
SETTLING_S = 120.0
#: length of the SWAKF's Sage window (eq. 8) [s]
SWAKF_WINDOW_S = 10.0
#: the noise profile (:mod:`fogcompass.model.noise`) of the paper's IMU500 records
NOISE_PROFILE = "imu500"
#: SINS500K static heading accuracy at the equator; it grows as sec(latitude) [deg]
REQUIREMENT_AT_EQUATOR_DEG = 0.3


def latitude() -> float:
    """The test site's latitude [rad]."""
    return math.radians(LATITUDE_DEG)


def requirement(latitude_rad: float) -> float:
    """The heading requirement 0.3 deg x sec(latitude) [rad] at ``latitude_rad`` [rad]."""
    return REQUIREMENT_AT_EQUATOR_DEG * units.DEG / math.cos(latitude_rad)


def requirement_deg(latitude_deg: float = LATITUDE_DEG) -> float:
    """The heading requirement 0.3 deg x sec(latitude) [deg] (19.29 arcmin at the test site)."""
    return REQUIREMENT_AT_EQUATOR_DEG / math.cos(math.radians(latitude_deg))
