"""FogImu FMU: the FOG IMU noise model, or a live or recorded IMU stream.

``source`` selects where the IMU data come from, by scheme (:func:`fogcompass.hw.source.source_for_url`,
the grammar and the registry are in :mod:`fogcompass.hw.source`):

``simulated``
    The noise model of ``noise_profile`` (:class:`fogcompass.hw.source.SimulatedSource`).  Inputs are
    the platform attitude and body rates; they are interpolated linearly over each communication
    step, from the value at the previous communication point (at the first step: the value set at
    initialisation) to the current one.  The sensor samples on its own clock, at ``sample_rate_hz``
    from power-on (t = start time), whatever steps the master takes (variable steps are allowed): a
    step from t to t + h produces the samples whose intervals end in (t, t + h] -- none skipped,
    none doubled -- and the outputs are the MEAN of those samples (a step of one sample period
    outputs the sample itself; a step with no new sample holds the previous outputs).  The native
    FogImu (``--binary native``) draws the same random numbers in the same order
    (:mod:`fogcompass.model.rng`) and gives the same samples.
``serial:<url>?...``, ``replay:<path>?...``
    A live IMU on a serial port, or a recording made with ``fogcompass record``
    (:class:`fogcompass.hw.source.SerialSource`, :class:`~fogcompass.hw.source.ReplaySource`).  The
    port or recording is opened in exit_initialization_mode; the FRAME PROFILE of the source string
    (``frame_profile=`` there, default ``kvh1750-a``; ``profile=`` is a deprecated alias, logged as a
    warning) and its nominal data rate ``profile.data_rate_hz`` (or ``rate=``) replace
    ``noise_profile`` and ``sample_rate_hz`` -- as do latitude, seed and the noise overrides, which
    then have no effect, and the inputs (attitude, body rates) are ignored.  A step from t to t + h
    consumes the frames due in that interval by the nominal data rate, waiting for the hardware (at
    most the profile timeout without a frame), converts delta angles/velocities to rates with the
    nominal frame interval (not the receive timestamps), and outputs their mean in the same units as
    the simulated source.  ``sensor_ok`` is false for a step with a missing frame, a frame with bad
    status bits or a silent/disconnected port; ``frames_dropped`` counts the frames due since the
    source opened that did not arrive (lost by the sequence counter or a silence, or still missing).
    Frames that arrive beyond a step stay queued for the next one.  The FMU state of a live source
    cannot be serialised and a restored state keeps reading the live stream (hardware cannot be
    rewound).

The delta angle and delta velocity outputs (``delta_angle_*_rad``, ``delta_velocity_*_m_s``) are the step's
samples as one coning- and sculling-compensated increment (:mod:`fogcompass.model.strapdown`; the corrections
run across step boundaries, so any step gives the sample-by-sample integration to rounding); 0 for a step without
samples.  The Gyrocompass's ``swaying`` and ``auto`` methods integrate them.

``samples_in_step`` says how many samples or frames were averaged: connect it to the Gyrocompass and
Swakf, which run their estimators on the sensor's sample clock (their ``sample_rate_hz``).  The slave
only marshals: the source does the work.

``table_encoder_deg`` (the table encoder, Platform.table_angle_deg) comes out unchanged as
``table_angle_deg`` at every step, with that step's samples: the samples of a step end at the step's end
and so does the angle, and a master that delays the FogImu's outputs (a Jacobi master such as libcosim
passes every output one step late) delays the angle with them, so the Gyrocompass pairs the right angle
with each block in every master.  (Connected straight from the Platform, the angle would reach the
Gyrocompass one step before the samples it belongs to under Jacobi: degrees of heading error at 6 deg/s.)
"""

from __future__ import annotations

import weakref

import numpy as np
from pythonfmu.enums import Fmi2Status

from fogcompass.fmu import contract
from fogcompass.fmu.slavebase import FogcompassSlave, check_step_clock, weak_method
from fogcompass.hw.source import SourceInputError, restore_source, source_for_url
from fogcompass.model.signals import IMU_NAMES, INCREMENT_NAMES, PLATFORM_NAMES, TABLE_ANGLE

_INPUTS = PLATFORM_NAMES
_OUT = IMU_NAMES


class FogImu(FogcompassSlave):
    """FOG IMU: gyro and accelerometer outputs, mean over each communication step."""

    description = "fogcompass FogImu: FOG IMU noise model (sensor clock from power-on; means over each communication step)"
    VARIABLES = contract.FOG_IMU

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._t0 = 0.0
        self._source = None

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t0 = float(start_time)

    def _log_source(self, message: str, warning: bool) -> None:
        self.log(message, Fmi2Status.warning if warning else Fmi2Status.ok)

    def _inputs(self):
        return np.array([getattr(self, n) for n in _INPUTS], dtype=float)

    def exit_initialization_mode(self):
        source = source_for_url(self.source, start_time=self._t0, params=weakref.proxy(self),
                                log=weak_method(self._log_source))  # weak: the source is part of self
        self._close_source()
        self._source = source.open(self._inputs())
        self._pass_encoder("at initialisation")
        self.frames_dropped = 0
        self.samples_in_step = 0
        self.sensor_ok = True
        self.initialized = True

    def do_step(self, current_time, step_size):
        self._pass_encoder(f"at t = {current_time:g} s")
        check_step_clock(self, current_time, step_size, self._t0, self._clock_rate(), "outputs held, sensor_ok = false",
                         "sensor_ok")
        try:
            res = self._source.step(current_time, step_size, self._inputs())
        except SourceInputError:
            self.sensor_ok = False
            raise
        if res.gyro_deg_h is not None:
            for name, value in zip(_OUT, res.gyro_deg_h + res.accel_m_s2):
                setattr(self, name, value)
        for name, value in zip(INCREMENT_NAMES, res.increment if res.increment is not None else (0.0,) * 6):
            setattr(self, name, value)
        self.samples_in_step = int(res.frames)
        self.time_since_power_on_s = float(res.time_s)
        self.sensor_ok = bool(res.sensor_ok)
        self.frames_dropped = int(res.frames_dropped)
        return True

    def _clock_rate(self) -> float:
        """The rate of the sample clock: the source's (a live source's frame rate) or sample_rate_hz."""
        src = self._source
        rate = getattr(src, "rate_hz", None) or getattr(getattr(src, "model", None), "sample_rate_hz", None)
        return float(rate) if rate else float(self.sample_rate_hz)

    def _pass_encoder(self, when: str):
        """table_angle_deg = the table_encoder_deg input (checked first: a NaN stops the step before any sample)."""
        angle = float(getattr(self, contract.TABLE_ENCODER))
        if not np.isfinite(angle):
            self.sensor_ok = False
            raise ValueError(f"input {contract.TABLE_ENCODER} = {angle:g} {when} is not finite; outputs held, "
                             "sensor_ok = false")
        setattr(self, TABLE_ANGLE.name, angle)

    def _close_source(self):
        source, self._source = self._source, None
        if source is not None:
            source.close()

    def terminate(self):
        if self._source is not None:
            self._source.close()  # a simulated source keeps its state (for a terminated FMU's state)

    def __del__(self):
        try:
            self._close_source()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    def internal_state(self):
        return {"source": "none"} if self._source is None else self._source.get_state()

    def build_from_state(self, p, internal):
        return {"_source": restore_source(internal, p, current=self._source, text=self.source, log=weak_method(self._log_source))}
