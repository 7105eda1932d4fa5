"""Platform FMU: static base, turntable or swaying (moored-ship) motion.

Outputs the attitude and the body rates (FRD, relative to NED) at the end of
every communication step.  ``roll_deg``, ``pitch_deg`` and ``heading_deg`` are
outputs with ``initial="exact"``: their start values, settable before
initialisation, are the platform's mean (static/sway) or first (turntable)
attitude.
"""

from __future__ import annotations

import math

import numpy as np

from fogcompass.fmu import contract
from fogcompass.fmu.slavebase import FogcompassSlave, require
from fogcompass.model.platform import PlatformConfig, PlatformMode, platform_motion

_D = math.radians


class Platform(FogcompassSlave):
    """Platform attitude and body rates (static | turntable | sway)."""

    description = "fogcompass Platform: static, turntable or sway motion of the IMU mount"
    VARIABLES = contract.PLATFORM

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._config = None
        self._t0 = 0.0

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t0 = float(start_time)

    def exit_initialization_mode(self):
        self.check_declared()
        for name in ("roll_deg", "pitch_deg", "heading_deg"):
            require(math.isfinite(getattr(self, name)), f"{name} = {getattr(self, name):g} is not finite")
        require(abs(self.pitch_deg) < 90.0, f"pitch_deg = {self.pitch_deg:g} must satisfy |pitch| < 90")
        self._config = PlatformConfig(
            mode=PlatformMode(self.mode), heading=_D(self.heading_deg), pitch=_D(self.pitch_deg),
            roll=_D(self.roll_deg), step=_D(self.step_deg), dwell_s=self.dwell_s, slew_rate=_D(self.slew_rate_deg_s),
            positions=int(self.positions),
            sway_amplitude=(_D(self.sway_roll_amplitude_deg), _D(self.sway_pitch_amplitude_deg),
                            _D(self.sway_yaw_amplitude_deg)),
            sway_period_s=(self.sway_roll_period_s, self.sway_pitch_period_s, self.sway_yaw_period_s),
        )
        self._publish(self._t0)
        self.initialized = True

    def _publish(self, t):
        m = platform_motion(self._config, np.array([t - self._t0]))
        self.roll_deg = math.degrees(float(m.roll[0]))
        self.pitch_deg = math.degrees(float(m.pitch[0]))
        self.heading_deg = math.degrees(float(m.heading[0]))
        self.rate_x_deg_s, self.rate_y_deg_s, self.rate_z_deg_s = (math.degrees(float(v)) for v in m.body_rate[0])

    def do_step(self, current_time, step_size):
        self._publish(current_time + step_size)
        return True

    def internal_state(self):
        return {"config": self._config, "t0": self._t0}

    def restore_internal_state(self, state):
        self._config = state["config"]
        self._t0 = state["t0"]
