"""The signal contract: the names and units of the IMU and platform signals, written once.

The same names are the CSV columns (:mod:`fogcompass.datafile`), the ports of the FMUs (both
builds, :mod:`fogcompass.fmu.contract`), the connections of the co-simulation chain
(:mod:`fogcompass.fmu.cosim`) and the columns the CLI reads and writes.  A name carries its
unit as a suffix (``_deg_h``, ``_m_s2``, ``_deg``, ``_deg_s``); :data:`UNIT_SUFFIX` maps each
unit of :data:`fogcompass.model.units.UNITS` used here to its suffix.

Body axes are FRD (x forward, y right, z down); the platform attitude is heading (clockwise
from true north), pitch (nose up) and roll (right wing down), see :mod:`fogcompass.model`.
"""

from __future__ import annotations

from typing import NamedTuple

from fogcompass.model.units import UNITS

__all__ = [
    "Signal",
    "TIME",
    "GYRO",
    "ACCEL",
    "IMU",
    "IMU_NAMES",
    "GYRO_NAMES",
    "ACCEL_NAMES",
    "IMU_COLUMNS",
    "ATTITUDE",
    "BODY_RATE",
    "PLATFORM",
    "PLATFORM_NAMES",
    "IMU_ACCEL",
    "SAMPLES_IN_STEP",
    "DELTA_ANGLE",
    "DELTA_VELOCITY",
    "INCREMENT",
    "INCREMENT_NAMES",
    "TABLE_ANGLE",
    "UNIT_SUFFIX",
    "by_name",
]


class Signal(NamedTuple):
    """One named signal.

    name : the column / port name, unit suffix included
    unit : a key of :data:`fogcompass.model.units.UNITS`, or None (a count)
    description : what it is, in a few words
    """

    name: str
    unit: str | None
    description: str


#: unit -> the suffix a signal name ends with
UNIT_SUFFIX = {"s": "_s", "deg": "_deg", "deg/s": "_deg_s", "deg/h": "_deg_h", "rad/s": "_rad_s", "m/s2": "_m_s2",
               "rad": "_rad", "m/s": "_m_s"}

#: time since power-on, the first CSV column
TIME = Signal("time_s", "s", "time since power-on")
#: the three gyro rates (body FRD)
GYRO = tuple(Signal(f"gyro_{a}_deg_h", "deg/h", f"angular rate about body {a}") for a in "xyz")
#: the three accelerometer readings, specific force (body FRD)
ACCEL = tuple(Signal(f"accel_{a}_m_s2", "m/s2", f"specific force along body {a}") for a in "xyz")
#: the IMU signals in port order: gyro x, y, z then accel x, y, z
IMU = GYRO + ACCEL
GYRO_NAMES = tuple(s.name for s in GYRO)
ACCEL_NAMES = tuple(s.name for s in ACCEL)
IMU_NAMES = GYRO_NAMES + ACCEL_NAMES
#: the columns of an IMU record: time_s then the IMU signals
IMU_COLUMNS = (TIME.name,) + IMU_NAMES

#: platform attitude, in the FMU port order roll, pitch, heading
ATTITUDE = (
    Signal("roll_deg", "deg", "roll, right wing down"),
    Signal("pitch_deg", "deg", "pitch, nose up"),
    Signal("heading_deg", "deg", "heading, clockwise from true north"),
)
#: body rates relative to NED (body FRD)
BODY_RATE = tuple(Signal(f"rate_{a}_deg_s", "deg/s", f"body rate about {a} relative to NED") for a in "xyz")
#: acceleration of the IMU relative to the Earth, NED (heave, surge, lever-arm terms; 0 at rest)
IMU_ACCEL = tuple(Signal(f"accel_{a}_m_s2", "m/s2", f"acceleration of the IMU relative to the Earth, {d} (NED)")
                  for a, d in (("n", "north"), ("e", "east"), ("d", "down")))
#: the platform signals the FogImu takes in: attitude, body rates, then the IMU's acceleration
PLATFORM = ATTITUDE + BODY_RATE + IMU_ACCEL
#: their names
PLATFORM_NAMES = tuple(s.name for s in PLATFORM)

#: the IMU's increments of one communication step (coning- and sculling-compensated, :mod:`fogcompass.model.strapdown`):
#: the body's rotation over the step as a rotation vector, and the specific force integrated over the step in the
#: body frame at the step's start
DELTA_ANGLE = tuple(Signal(f"delta_angle_{a}_rad", "rad", f"rotation of the body over the step, body {a}")
                    for a in "xyz")
DELTA_VELOCITY = tuple(Signal(f"delta_velocity_{a}_m_s", "m/s", f"specific force integrated over the step, body {a}")
                       for a in "xyz")
INCREMENT = DELTA_ANGLE + DELTA_VELOCITY
INCREMENT_NAMES = tuple(s.name for s in INCREMENT)

#: samples behind the IMU outputs of one communication step (0: none, outputs held)
SAMPLES_IN_STEP = Signal("samples_in_step", None, "samples behind the outputs of the last step")

#: the angle of the IMU on its table (an encoder): clockwise seen from above, 0 at the vehicle's forward mark
TABLE_ANGLE = Signal("table_angle_deg", "deg", "IMU angle on its table, clockwise from the vehicle's forward mark")

_ALL = {s.name: s for s in (TIME, *IMU, *PLATFORM, *INCREMENT, SAMPLES_IN_STEP, TABLE_ANGLE)}


def by_name(name: str) -> Signal:
    """The :class:`Signal` called ``name``.

    Raises
    ------
    KeyError
        Naming the signal and the known ones.
    """
    try:
        return _ALL[name]
    except KeyError:
        raise KeyError(f"no signal {name!r}; known signals: {', '.join(_ALL)}") from None


def _check() -> None:
    for s in _ALL.values():
        if s.unit is not None:
            if s.unit not in UNITS:
                raise AssertionError(f"signal {s.name}: unit {s.unit!r} is not in fogcompass.model.units.UNITS")
            if not s.name.endswith(UNIT_SUFFIX[s.unit]):
                raise AssertionError(f"signal {s.name}: name does not end with {UNIT_SUFFIX[s.unit]!r}")


_check()
