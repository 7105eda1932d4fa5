"""Platform FMU: static base, turntable or swaying (moored-ship) motion, with a table turning the IMU.

Outputs the attitude and the body rates (FRD, relative to NED) at the end of
every communication step, and in initialisation mode the values at the start time (computed from the
parameters set so far at every get).  ``roll_deg``, ``pitch_deg`` and ``heading_deg`` are
outputs with ``initial="exact"``: their start values, settable before
initialisation, are the platform's mean (static/sway) or first (turntable)
attitude.  ``table_mode`` puts a table on the platform turning the IMU about the vehicle's z axis
(:class:`fogcompass.model.table.TableSchedule`: static, ``table_positions`` indexed positions or a
continuous rotation); the attitude outputs are then the IMU's and ``table_angle_deg`` the table
encoder's reading, 0..360 deg.
"""

from __future__ import annotations

import math

import numpy as np

from fogcompass.fmu import contract
from fogcompass.fmu.slavebase import FogcompassSlave, require, state_array, state_number
from fogcompass.model.platform import PlatformConfig, PlatformMode, platform_motion
from fogcompass.model.signals import IMU_ACCEL, TABLE_ANGLE
from fogcompass.model.table import TableKind, TableSchedule

_D = math.radians


class Platform(FogcompassSlave):
    """Platform attitude and body rates (static | turntable | sway)."""

    description = "fogcompass Platform: static, turntable or sway motion of the IMU mount"
    VARIABLES = contract.PLATFORM

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._config = None
        self._attitude0 = (0.0, 0.0, 0.0)
        self._t0 = 0.0

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t0 = float(start_time)

    def exit_initialization_mode(self):
        self.check_declared()
        self._config = _config(self, (self.roll_deg, self.pitch_deg, self.heading_deg))
        self._attitude0 = (float(self.roll_deg), float(self.pitch_deg), float(self.heading_deg))
        self._publish(self._t0)
        self.initialized = True

    def initial_outputs(self):
        """The outputs at the start time from the parameters set so far (initialisation mode): the body rates of a
        sway or a turning table are not zero at t0, and a master that reads initial outputs must see them.
        The attitude outputs are left as set: they are the start values (initial exact) the motion starts from,
        and at t0 the motion's attitude is that start attitude."""
        try:
            self.check_declared()
            self._config = _config(self, (self.roll_deg, self.pitch_deg, self.heading_deg))
        except ValueError:
            return  # not a valid parameter set yet: fmi2ExitInitializationMode names the problem
        self._publish(self._t0, attitude=False)

    def _publish(self, t, attitude: bool = True):
        m = platform_motion(self._config, np.array([t - self._t0]))
        if attitude:
            self.roll_deg = math.degrees(float(m.roll[0]))
            self.pitch_deg = math.degrees(float(m.pitch[0]))
            self.heading_deg = math.degrees(float(m.heading[0]))
        self.rate_x_deg_s, self.rate_y_deg_s, self.rate_z_deg_s = (math.degrees(float(v)) for v in m.body_rate[0])
        for sig, value in zip(IMU_ACCEL, m.accel[0]):
            setattr(self, sig.name, float(value))
        setattr(self, TABLE_ANGLE.name, math.degrees(float(m.table_angle[0])) % 360.0)

    def do_step(self, current_time, step_size):
        self._publish(current_time + step_size)
        return True

    def internal_state(self):
        return {"t0": self._t0, "attitude0_deg": np.array(self._attitude0, dtype=float)}

    def build_from_state(self, p, internal):
        att = state_array(internal, "attitude0_deg", (3,))
        return {"_config": _config(p, tuple(float(a) for a in att)), "_attitude0": tuple(float(a) for a in att),
                "_t0": state_number(internal, "t0")}


def _config(p, attitude_deg) -> PlatformConfig:
    """The motion of parameters ``p`` from the first attitude (roll, pitch, heading) [deg]."""
    roll, pitch, heading = attitude_deg
    for name, value in zip(("roll_deg", "pitch_deg", "heading_deg"), attitude_deg):
        require(math.isfinite(value), f"{name} = {value:g} is not finite")
    require(abs(pitch) < 90.0, f"pitch_deg = {pitch:g} must satisfy |pitch| < 90")
    return PlatformConfig(
        mode=PlatformMode(p.mode), heading=_D(heading), pitch=_D(pitch), roll=_D(roll), step=_D(p.step_deg),
        dwell_s=p.dwell_s, slew_rate=_D(p.slew_rate_deg_s), positions=int(p.positions),
        sway_amplitude=(_D(p.sway_roll_amplitude_deg), _D(p.sway_pitch_amplitude_deg), _D(p.sway_yaw_amplitude_deg)),
        sway_period_s=(p.sway_roll_period_s, p.sway_pitch_period_s, p.sway_yaw_period_s),
        table=_table(p),
        heave_amplitude_m=p.heave_amplitude_m, heave_period_s=p.heave_period_s, surge_amplitude_m=p.surge_amplitude_m,
        surge_period_s=p.surge_period_s, lateral_amplitude_m=p.lateral_amplitude_m, lateral_period_s=p.lateral_period_s,
        lever_arm_m=(p.lever_arm_x_m, p.lever_arm_y_m, p.lever_arm_z_m),
    )


def _table(p) -> TableSchedule | None:
    """The table of parameters ``p`` (None for table_mode = static)."""
    kind = TableKind(p.table_mode)
    if kind is TableKind.STATIC:
        return None
    require(kind is not TableKind.CONTINUOUS or p.table_rate_deg_s != 0,
            "table_rate_deg_s = 0 is not a rotation: table_mode = 'continuous' needs a non-zero rate")
    return TableSchedule(kind, positions=int(p.table_positions), dwell_s=float(p.table_dwell_s),
                         slew_rate=_D(p.table_slew_rate_deg_s), rate=_D(p.table_rate_deg_s))
