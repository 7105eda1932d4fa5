"""Gyrocompass FMU: levelling and heading from the six IMU signals.

The Gyrocompass runs on the sensor's sample clock (``sample_rate_hz``, the IMU's
rate), not on the master's steps: each communication step brings the mean of the
FogImu's samples of that step and their number (the ``samples_in_step`` input,
connected to FogImu's output of that name), and is processed as that many
samples (:class:`fogcompass.model.alignment_stream.GyrocompassStream`).  With a
step no longer than the sample period every estimator -- the paper's 100 Hz
OKF/SWAKF included -- sees the sensor's samples, and the outputs equal
``fogcompass align`` on those samples; with longer steps the estimators run at
the sample rate on the held step means (``raw`` stays exact; see that module).
Any sequence of steps is accepted.  A step whose ``samples_in_step`` is 0 (no new
IMU data, such as FogImu's initial outputs that a Jacobi-type master such as
libcosim passes at the first step) is skipped, so every master feeds the same
samples.

The heading and its sigma are recomputed every ``update_interval_s`` (and at
least every step when the step is longer); the noise prior (``noise_profile``) sets the
filters and the GLS and supplies bias instability, rate random walk and
run-to-run bias to sigma, the data the white level.  Every method is recursive:
O(1) memory and time per sample, every sample used, no duration limit (the
SWAKF's accumulators grow with the square of its window and are allocated, and
checked against a memory budget, at initialisation).

``aligned`` is raised only when the estimate can be used: sigma within the requirement and the
method's model holding -- for the static methods the motion test has at least
:data:`~fogcompass.model.gyrocompass.MIN_DECISION_BLOCKS` samples and step means and finds the
base static (``static`` is false while it cannot decide), and sigma is 180 deg (no estimate) until
the white level has that many step means behind it.  ``alignment_time_s`` is the start of the
current stretch of ``aligned`` (-1 while not aligned): a system that acts on it knows how long the
flag has held.  ``status_ok`` is false before the first step with samples, after a non-finite
input, and while the specific force is not gravity-like (an unconnected accelerometer).

``table_angle_deg`` is the IMU's angle on its table at the end of the step (an encoder; connect
Platform.table_angle_deg, 0 when unconnected).  Method ``indexed``
(:class:`fogcompass.model.rotation.IndexedGyrocompass`) estimates the Earth rate and the gyro bias
from the turning IMU, the angle of each sample interpolated from the previous step's angle; the
other methods take the angle as a fixed mount angle.  ``heading_deg`` is always the vehicle's
heading, the table's zero mark: the IMU's heading minus the table angle.
"""

from __future__ import annotations

import math

import numpy as np
from pythonfmu.enums import Fmi2Status

from fogcompass.fmu import contract
from fogcompass.fmu.slavebase import SAMPLE_CLOCK_SLACK, FogcompassSlave, require, state_number
from fogcompass.model import estimators, units
from fogcompass.model.alignment_stream import GyrocompassStream
from fogcompass.model.gyrocompass import LEVELLING_SPECIFIC_FORCE, GyrocompassConfig, check_latitude, sees_gravity
from fogcompass.model.noise import get_profile
from fogcompass.model.rotation import IndexedGyrocompass
from fogcompass.model.sample_clock import samples_due
from fogcompass.model.moving_base import AutoGyrocompass, SwayingGyrocompass
from fogcompass.model.signals import IMU_NAMES, INCREMENT_NAMES, TABLE_ANGLE

_IN = IMU_NAMES + (TABLE_ANGLE.name,) + INCREMENT_NAMES
_IN_ALL = _IN


class Gyrocompass(FogcompassSlave):
    """Static gyrocompass: heading, its sigma and the 'aligned' decision."""

    description = (f"fogcompass Gyrocompass: levelling, {'/'.join(estimators.names(fmu=True, table=None))} "
                   "Earth-rate estimates, atan2 or eq. 9 heading")
    VARIABLES = contract.GYROCOMPASS

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._config = None
        self._stream = None
        self._last_update = None
        self._t0 = 0.0

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t0 = float(start_time)

    def exit_initialization_mode(self):
        self.check_declared()
        angle = float(getattr(self, TABLE_ANGLE.name))
        require(math.isfinite(angle), f"input {TABLE_ANGLE.name} = {angle:g} at initialisation is not finite")
        self._config, self._stream = _stream(self, math.radians(angle))
        self._uses_increments = estimators.get(self.method).moving
        self._increments_seen = False
        self._last_update = None
        self.alignment_time_s = -1.0
        self.aligned = False
        self.initialized = True

    def do_step(self, current_time, step_size):
        x = np.array([getattr(self, n) for n in _IN], dtype=float)
        if not np.all(np.isfinite(x)):
            self.status_ok = False
            self.aligned = False
            bad = _IN_ALL[int(np.flatnonzero(~np.isfinite(x))[0])]
            raise ValueError(f"input {bad} = {getattr(self, bad):g} at t = {current_time:g} s is not finite; "
                             "aligned = false")
        m = int(self.samples_in_step)
        if m <= 0:
            # no new IMU data behind the inputs (e.g. a Jacobi master passes FogImu's initial outputs at
            # the first step): nothing to add; outputs hold
            return True
        t = current_time + step_size
        if not (t - self._t0) * self.sample_rate_hz <= contract.MAX_SAMPLE_CLOCK:
            self.status_ok = False
            self.aligned = False
            raise ValueError(f"fmi2DoStep: the step to t = {t:g} s is {(t - self._t0) * self.sample_rate_hz:.3g} "
                             f"samples from the start at sample_rate_hz = {self.sample_rate_hz:g} Hz, beyond the sample "
                             f"clock's range ({contract.MAX_SAMPLE_CLOCK:.3g}); aligned = false")
        due = samples_due(t, self._t0, self.sample_rate_hz)
        if self._stream.received + m > due + SAMPLE_CLOCK_SLACK:
            self.status_ok = False
            self.aligned = False
            raise ValueError(f"samples_in_step inputs add up to {self._stream.received + m} samples by t = {t:g} s, "
                             f"more than sample_rate_hz = {self.sample_rate_hz:g} allows ({due}): set sample_rate_hz "
                             "to the IMU's sample rate")
        mount = math.radians(x[6])
        stream = self._stream
        if isinstance(stream, IndexedGyrocompass):
            stream.push_block(x[:3] * units.DEG_PER_H, x[3:6], m, mount)
        elif isinstance(stream, SwayingGyrocompass):
            stream.push_block(x[7:10], x[10:13], m)
        elif isinstance(stream, AutoGyrocompass):
            stream.push_block(x[:3] * units.DEG_PER_H, x[3:6], m, x[7:10], x[10:13])
        else:
            stream.push_block(x[:3] * units.DEG_PER_H, x[3:6], m)
        if not self._increments_seen and self._uses_increments and (np.any(x[7:13] != 0.0)):
            self._increments_seen = True
        if self._uses_increments and not self._increments_seen and stream.received == m:
            self.log(f"method = {self.method!r} integrates the IMU's increments, but delta_angle_*_rad and "
                     "delta_velocity_*_m_s are 0 at the first step with samples: connect them to FogImu's outputs of "
                     "the same names (until then the moving-base estimate has no gravity: sigma 180)",
                     Fmi2Status.warning)
        due = self._last_update is None or t - self._last_update >= self.update_interval_s - 1e-9 * max(1.0, t)
        if due:
            res = stream.result(mount) if self._uses_increments else stream.result()
            if res is not None:
                if isinstance(stream, IndexedGyrocompass) or getattr(res, "method", None) == "swaying":
                    mount = 0.0  # the vehicle's heading already
                self._last_update = t
                self.heading_deg = math.degrees((res.heading - mount) % (2.0 * math.pi)) % 360.0
                self.heading_sigma_deg = sigma_output_deg(res.heading_sigma)
                self.pitch_deg = math.degrees(res.pitch)
                self.roll_deg = math.degrees(res.roll)
                self.static = bool(res.static)
                self.alignment_time_s = stretch_start(bool(res.aligned), bool(self.aligned), self.alignment_time_s,
                                                      t - self._t0)
                self.aligned = bool(res.aligned)
        self.samples = self._stream.samples
        gravity = sees_gravity(x[3:6])
        if not gravity and (self.status_ok or self._stream.received == m):  # on the first step and on each change
            self.log(f"specific force ({x[3]:g}, {x[4]:g}, {x[5]:g}) m/s^2 at t = {current_time:g} s is not gravity "
                     f"({_F_LO:g} .. {_F_HI:g} m/s^2 in magnitude): are the accel inputs connected? status_ok = false",
                     Fmi2Status.warning)
        self.status_ok = gravity
        return True

    def internal_state(self):
        return {"stream": self._stream.get_state(), "last_update": self._last_update, "t0": self._t0,
                "increments_seen": bool(self._increments_seen)}

    def build_from_state(self, p, internal):
        config, stream = _stream(p, 0.0)
        stream.set_state(internal.get("stream"))
        last = internal.get("last_update")
        if last is not None:
            last = state_number(internal, "last_update")
        return {"_config": config, "_stream": stream, "_last_update": last, "_t0": state_number(internal, "t0"),
                "_uses_increments": estimators.get(p.method).moving,
                "_increments_seen": bool(internal.get("increments_seen", False))}


_F_LO, _F_HI = LEVELLING_SPECIFIC_FORCE
_NO_SIGMA = next(v.max for v in contract.GYROCOMPASS if v.name == "heading_sigma_deg")


def sigma_output_deg(sigma: float) -> float:
    """heading_sigma_deg of a sigma [rad]: in degrees, 180 (no estimate) for a larger or non-finite one."""
    deg = math.degrees(sigma)
    return deg if deg < _NO_SIGMA else _NO_SIGMA


def stretch_start(aligned: bool, was_aligned: bool, start_s: float, now_s: float) -> float:
    """alignment_time_s after an update: the time the current aligned stretch began, -1 when not aligned."""
    if not aligned:
        return -1.0
    return start_s if was_aligned and start_s >= 0 else now_s


def _stream(p, table_angle):
    """(GyrocompassConfig, stream) of parameters ``p``: a GyrocompassStream, or for method indexed an
    IndexedGyrocompass starting at ``table_angle`` [rad]."""
    check_latitude(math.radians(p.latitude_deg))
    info = estimators.get(p.method)
    if info.moving:
        require(p.noise_profile != "none", f"method = {p.method!r} needs a noise prior to set up its filter: "
                "noise_profile = 'none'")
        profile = get_profile(p.noise_profile)
        require(p.turn_on_bias_sigma_deg_h >= 0 or p.turn_on_bias_sigma_deg_h == -1.0,
                f"turn_on_bias_sigma_deg_h = {p.turn_on_bias_sigma_deg_h:g} must be >= 0 (or -1 for the profile value)")
        if p.turn_on_bias_sigma_deg_h >= 0:
            profile = profile.with_gyro(turn_on_bias_sigma_deg_h=float(p.turn_on_bias_sigma_deg_h))
        lat = math.radians(p.latitude_deg)
        req = None if p.required_accuracy_deg == 0 else math.radians(p.required_accuracy_deg)
        sway = SwayingGyrocompass(lat, profile, float(p.sample_rate_hz), required_accuracy=req,
                                  position_sigma_m=float(p.sway_position_sigma_m))
        config = GyrocompassConfig(latitude=lat, method="best", formula=p.formula, required_accuracy=req,
                                   settling_s=p.settling_s, swakf_window_s=p.swakf_window_s,
                                   noise=get_profile(p.noise_profile).gyro[0], on_motion="ignore")
        if info.name == "swaying":
            return config, sway
        return config, AutoGyrocompass(GyrocompassStream(config, float(p.sample_rate_hz)), sway)
    prior = None if p.noise_profile == "none" else get_profile(p.noise_profile).gyro[0]
    require(not (prior is None and estimators.get(p.method).filtered),
            f"method = {p.method!r} needs a noise prior to set up its filter: noise_profile = 'none'")
    config = GyrocompassConfig(
        latitude=math.radians(p.latitude_deg), method=p.method, formula=p.formula,
        required_accuracy=None if p.required_accuracy_deg == 0 else math.radians(p.required_accuracy_deg),
        settling_s=p.settling_s, swakf_window_s=p.swakf_window_s, noise=prior, on_motion="ignore",
    )
    if estimators.get(p.method).table:
        require(prior is not None, f"method = {p.method!r} needs a noise prior to design its filter: "
                "noise_profile = 'none'")
        return config, IndexedGyrocompass(config, float(p.sample_rate_hz),
                                          bias_sigma=p.bias_prior_deg_h * units.DEG_PER_H, initial_angle=table_angle)
    return config, GyrocompassStream(config, float(p.sample_rate_hz))
