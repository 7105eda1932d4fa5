"""Swakf FMU: the paper's OKF or SWAKF (eqs. 4-8) on three gyro channels.

The filter runs on the sensor's sample clock (``sample_rate_hz``, the IMU's rate):
each communication step brings the mean of the IMU's samples of that step and
their number (``samples_in_step``, connected to FogImu's output), and the filter
advances that many samples.  With a step no longer than the sample period it
filters the sensor's samples exactly as the paper does; with longer steps it runs
at the sample rate on the held step mean (its N_start, window and gains keep their
meaning in seconds).  The outputs are the mean of the filtered samples of the step
(``samples_out`` says how many); a step without samples holds them.  The AR(5)
model comes from ``ma1_theta`` (eq. 2) and the noise levels from
``arw_deg_sqrt_h`` (see fogcompass.model.kalman for the readings taken).
"""

from __future__ import annotations


import numpy as np

from fogcompass.fmu import contract
from fogcompass.fmu.slavebase import FogcompassSlave, require
from fogcompass.model import units
from fogcompass.model.kalman import FilterConfig, KalmanStream

_IN = ("gyro_x_deg_h", "gyro_y_deg_h", "gyro_z_deg_h")


class Swakf(FogcompassSlave):
    """OKF/SWAKF filter of three gyro signals."""

    description = "fogcompass Swakf: the paper's OKF/SWAKF filter (eqs. 4-8) on three gyro channels"
    VARIABLES = contract.SWAKF

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._stream = None

    def exit_initialization_mode(self):
        self.check_declared()
        fs = float(self.sample_rate_hz)
        require(self.window_s * fs >= 1.5, f"window_s = {self.window_s:g} s is less than 2 samples at "
                                           f"sample_rate_hz = {fs:g}")
        cfg = FilterConfig.from_noise(self.arw_deg_sqrt_h * units.DEG_PER_SQRT_H, fs, self.ma1_theta, self.method,
                                      start_s=self.start_s, window_s=self.window_s, q_scaling=self.q_scaling,
                                      residual=self.residual)
        self._stream = KalmanStream(cfg, channels=3)
        self.initialized = True

    def do_step(self, current_time, step_size):
        z = np.array([getattr(self, n) for n in _IN], dtype=float)
        if not np.all(np.isfinite(z)):
            self.filter_ok = False
            bad = _IN[int(np.flatnonzero(~np.isfinite(z))[0])]
            raise ValueError(f"input {bad} = {getattr(self, bad):g} at t = {current_time:g} s is not finite")
        require(step_size >= 0, f"communication step = {step_size:g} s must be >= 0")
        m = int(self.samples_in_step)
        if m <= 0:
            return True  # no new data behind the inputs: outputs hold
        res = self._stream.process(np.tile(z * units.DEG_PER_H, (m, 1)))
        filtered = np.zeros(3)
        r_hat = np.zeros(3)
        for i in range(m):  # sequential sums: the native Swakf adds in the same order
            filtered += res.filtered[i]
            r_hat += res.r_hat[i]
        filtered = filtered / m / units.DEG_PER_H
        r_hat = r_hat / m / units.DEG_PER_H
        self.filtered_x_deg_h, self.filtered_y_deg_h, self.filtered_z_deg_h = (float(v) for v in filtered)
        self.r_hat_x_deg_h, self.r_hat_y_deg_h, self.r_hat_z_deg_h = (float(v) for v in r_hat)
        self.samples_out = m
        self.filter_ok = True
        return True

    def internal_state(self):
        return {"stream": self._stream}

    def restore_internal_state(self, state):
        self._stream = state["stream"]
