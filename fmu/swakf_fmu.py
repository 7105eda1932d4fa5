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
from fogcompass.fmu.slavebase import (SAMPLE_CLOCK_SLACK, FogcompassSlave, accumulate_rows, require, state_array,
                                      state_number)
from fogcompass.model import units
from fogcompass.model.kalman import FilterConfig, KalmanStream
from fogcompass.model.sample_clock import samples_due
from fogcompass.model.signals import GYRO_NAMES

_IN = GYRO_NAMES


class Swakf(FogcompassSlave):
    """OKF/SWAKF filter of three gyro signals."""

    description = "fogcompass Swakf: the paper's OKF/SWAKF filter (eqs. 4-8) on three gyro channels"
    VARIABLES = contract.SWAKF

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._stream = None
        self._t0 = 0.0

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t0 = float(start_time)

    def exit_initialization_mode(self):
        self.check_declared()
        self._stream = _stream(self)
        self.initialized = True

    def do_step(self, current_time, step_size):
        z = np.array([getattr(self, n) for n in _IN], dtype=float)
        if not np.all(np.isfinite(z)):
            self.filter_ok = False
            bad = _IN[int(np.flatnonzero(~np.isfinite(z))[0])]
            raise ValueError(f"input {bad} = {getattr(self, bad):g} at t = {current_time:g} s is not finite")
        m = int(self.samples_in_step)
        if m <= 0:
            return True  # no new data behind the inputs: outputs hold
        t = current_time + step_size
        due = samples_due(t, self._t0, self.sample_rate_hz)
        if self._stream.step + m > due + SAMPLE_CLOCK_SLACK:
            self.filter_ok = False
            raise ValueError(f"samples_in_step inputs add up to {self._stream.step + m} samples by t = {t:g} s, "
                             f"more than sample_rate_hz = {self.sample_rate_hz:g} allows ({due}): set sample_rate_hz "
                             "to the IMU's sample rate")
        acc = np.zeros(6)
        for lo in range(0, m, _CHUNK):  # bounded memory whatever the step
            res = self._stream.process(np.tile(z * units.DEG_PER_H, (min(_CHUNK, m - lo), 1)))
            accumulate_rows(acc, res.filtered, res.r_hat)  # in sample order, as the native Swakf
        filtered = acc[:3] / m / units.DEG_PER_H
        r_hat = acc[3:] / m / units.DEG_PER_H
        self.filtered_x_deg_h, self.filtered_y_deg_h, self.filtered_z_deg_h = (float(v) for v in filtered)
        self.r_hat_x_deg_h, self.r_hat_y_deg_h, self.r_hat_z_deg_h = (float(v) for v in r_hat)
        self.samples_out = m
        self.filter_ok = True
        return True

    def internal_state(self):
        st = self._stream.get_state()
        return {**{k: st[k] for k in _STATE_KEYS}, "t0": self._t0}

    def build_from_state(self, p, internal):
        stream = _stream(p)
        ref = stream.get_state()
        state = {"config": ref["config"], "channels": ref["channels"],
                 "step": state_number(internal, "step", int, 0),
                 "forgetting_power": state_number(internal, "forgetting_power", float, 0.0, 1.0)}
        for key in ("x", "P", "window", "window_sums", "sage_husa"):
            state[key] = state_array(internal, key, ref[key].shape)
        stream.set_state(state)
        return {"_stream": stream, "_t0": state_number(internal, "t0")}


_STATE_KEYS = ("step", "x", "P", "window", "window_sums", "sage_husa", "forgetting_power")
#: samples filtered per chunk of a long step
_CHUNK = 65536


def _stream(p) -> KalmanStream:
    fs = float(p.sample_rate_hz)
    require(p.window_s * fs >= 1.5, f"window_s = {p.window_s:g} s is less than 2 samples at "
                                    f"sample_rate_hz = {fs:g}")
    cfg = FilterConfig.from_noise(p.arw_deg_sqrt_h * units.DEG_PER_SQRT_H, fs, p.ma1_theta, p.method,
                                  start_s=p.start_s, window_s=p.window_s, q_scaling=p.q_scaling,
                                  residual=p.residual)
    return KalmanStream(cfg, channels=3)
