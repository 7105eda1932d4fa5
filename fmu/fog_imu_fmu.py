"""FogImu FMU: the FOG IMU noise model (or, later, a live or recorded IMU stream).

Inputs are the platform attitude and body rates; they are interpolated
linearly over each communication step, from the value at the previous
communication point (at the first step: the value set at initialisation) to
the current one.  The sensor samples on its own clock, at ``sample_rate_hz``
from power-on (t = start time), whatever steps the master takes (variable
steps are allowed): a step from t to t + h produces the samples whose
intervals end in (t, t + h] -- none skipped, none doubled -- and the outputs
are the MEAN of those samples (a step of one sample period outputs the sample
itself; a step with no new sample holds the previous outputs).
``samples_in_step`` says how many were averaged: connect it to the
Gyrocompass and Swakf, which run their estimators on the sensor's sample clock
(their ``sample_rate_hz``).  The native FogImu (``--binary native``) draws the
same random numbers in the same order (:mod:`fogcompass.model.rng`) and gives
the same samples.

``source``: ``simulated`` (the noise model of ``profile``), ``serial:<url>?...``
(a live IMU on a serial port) or ``replay:<path>?...`` (a recording made with
``fogcompass record``); the grammar is in :mod:`fogcompass.hw.source`.

Live and replayed sources (:class:`fogcompass.hw.source.LiveSource`): the
port or recording is opened in exit_initialization_mode; the FRAME PROFILE of
the source string (``profile=`` there, default ``kvh1750-a``) and its nominal
data rate ``profile.data_rate_hz`` (or ``rate=``) replace ``profile`` and
``sample_rate_hz`` -- as do latitude, seed and the noise overrides, which
then have no effect, and the inputs (attitude, body rates) are ignored.  A
step from t to t + h consumes the frames due in that interval by the nominal
data rate, waiting for the hardware (at most the profile timeout without a
frame), converts delta angles/velocities to rates with the nominal frame
interval (not the receive timestamps), and outputs their mean in the same
units as the simulated source.  ``sensor_ok`` is false for a step with a
missing frame, a frame with bad status bits or a silent/disconnected port;
``frames_dropped`` counts the frames due since the source opened that did not
arrive (lost by the sequence counter or a silence, or still missing).  Frames that arrive beyond a
step stay queued for the next one.  The FMU state of a live source cannot be
serialised and a restored state keeps reading the live stream (hardware
cannot be rewound).
"""

from __future__ import annotations

import math

import numpy as np

from fogcompass.fmu import contract
from fogcompass.fmu.slavebase import FogcompassSlave, accumulate_rows, require, state_array, state_number
from fogcompass.model import units
from fogcompass.model.earth import ideal_imu_sequential
from fogcompass.model.noise import ImuModel, get_profile

_SOURCES = ("simulated",)
_INPUTS = ("roll_deg", "pitch_deg", "heading_deg", "rate_x_deg_s", "rate_y_deg_s", "rate_z_deg_s")
_OUT = ("gyro_x_deg_h", "gyro_y_deg_h", "gyro_z_deg_h", "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2")


class FogImu(FogcompassSlave):
    """FOG IMU: gyro and accelerometer outputs, mean over each communication step."""

    description = "fogcompass FogImu: FOG IMU noise model (sensor clock from power-on; means over each communication step)"
    VARIABLES = contract.FOG_IMU

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._model = None
        self._t0 = 0.0
        self._prev = None
        self._generated = 0
        self._live = None
        self._live_port = None

    def setup_experiment(self, start_time, stop_time, tolerance):
        self._t0 = float(start_time)

    def exit_initialization_mode(self):
        require(self.source in _SOURCES or self.source.startswith(("serial:", "replay:")),
                f"source = {self.source!r} is not 'simulated', 'serial:<url>?...' or 'replay:<path>?...'")
        if self.source != "simulated":
            self._open_live()
            return
        self.check_declared()
        model = _model(self)
        prev = self._inputs()
        if not np.all(np.isfinite(prev)):
            bad = _INPUTS[int(np.flatnonzero(~np.isfinite(prev))[0])]
            raise ValueError(f"input {bad} = {getattr(self, bad):g} at initialisation is not finite")
        self._model, self._generated, self._prev = model, 0, prev
        self.initialized = True

    # --- live and replayed sources (fogcompass.hw) ------------------------------------------
    def _open_live(self):
        from fogcompass.hw.source import LiveSource, parse_source

        spec = parse_source(self.source)
        self._close_live()
        live = LiveSource(spec, start_time=self._t0)
        live.open()
        self._live = live
        self._live_port = None
        self.frames_dropped = 0
        self.samples_in_step = 0
        self.sensor_ok = True
        self.initialized = True

    def _close_live(self):
        live, self._live = self._live, None
        if live is not None:
            live.close()

    def _step_live(self, current_time, step_size):
        from fogcompass.hw.reader import PortStatus
        from pythonfmu.enums import Fmi2Status

        res = self._live.step(current_time, step_size)
        if res.gyro_deg_h is not None:
            self.gyro_x_deg_h, self.gyro_y_deg_h, self.gyro_z_deg_h = res.gyro_deg_h
            self.accel_x_m_s2, self.accel_y_m_s2, self.accel_z_m_s2 = res.accel_m_s2
        self.samples_in_step = int(res.frames)
        self.time_since_power_on_s = float(res.time_s)
        self.sensor_ok = bool(res.sensor_ok)
        self.frames_dropped = int(res.frames_dropped)
        port = self._live.last_status
        if port is not self._live_port and port is not None:
            if port is not PortStatus.CONNECTED:
                why = self._live.reader.stats.last_error if self._live.reader is not None else ""
                self.log(f"t = {current_time:g} s: port {port.value}{': ' + why if why else ''}", Fmi2Status.warning)
            elif self._live_port is not None:
                self.log(f"t = {current_time:g} s: port connected again", Fmi2Status.ok)
            self._live_port = port
        if res.missing or res.invalid:
            self.log(f"t = {current_time:g} s: {res.missing} of {res.expected} frames missing, {res.invalid} with bad "
                     f"status; frames_dropped = {res.frames_dropped}", Fmi2Status.warning)
        return True

    def terminate(self):
        self._close_live()

    def __del__(self):
        try:
            self._close_live()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass

    def _inputs(self):
        return np.array([getattr(self, n) for n in _INPUTS], dtype=float)

    def do_step(self, current_time, step_size):
        if self._live is not None:
            return self._step_live(current_time, step_size)
        now = self._inputs()
        if not np.all(np.isfinite(now)):
            self.sensor_ok = False
            bad = _INPUTS[int(np.flatnonzero(~np.isfinite(now))[0])]
            raise ValueError(f"input {bad} = {getattr(self, bad):g} at t = {current_time:g} s is not finite; "
                             "outputs held, sensor_ok = false")
        prev = self._prev
        fs = self._model.sample_rate_hz
        t_end = current_time + step_size - self._t0
        total = int(math.floor(t_end * fs + 1e-7))
        n = total - self._generated
        self._prev = now
        if n <= 0:
            self.samples_in_step = 0
            return True
        # sample k covers [k/fs, (k+1)/fs): the inputs are interpolated at its mid-time; generated and summed
        # in chunks, so a step of any length runs in bounded memory
        t_step0 = current_time - self._t0
        d_heading = (now[2] - prev[2] + 180.0) % 360.0 - 180.0
        lat = math.radians(self.latitude_deg)
        acc = np.zeros(6)
        for lo in range(self._generated, total, _CHUNK):
            k = np.arange(lo, min(lo + _CHUNK, total))
            mid = (k + 0.5) / fs
            frac = np.clip((mid - t_step0) / step_size, 0.0, 1.0) if step_size > 0 else np.ones(k.size)
            att = prev[None, :] + frac[:, None] * (now - prev)[None, :]
            att[:, 2] = prev[2] + frac * d_heading
            truth = ideal_imu_sequential(lat, att, self.height_m)
            rec = self._model.generate(truth.gyro, truth.accel)
            accumulate_rows(acc, rec.gyro, rec.accel)  # in sample order: the native FogImu adds the same way
            self._generated = int(k[-1]) + 1
        gyro = acc[:3] / n / units.DEG_PER_H
        accel = acc[3:] / n
        self.gyro_x_deg_h, self.gyro_y_deg_h, self.gyro_z_deg_h = (float(v) for v in gyro)
        self.accel_x_m_s2, self.accel_y_m_s2, self.accel_z_m_s2 = (float(v) for v in accel)
        self.samples_in_step = int(n)
        self.time_since_power_on_s = float(total / fs)
        self.sensor_ok = True
        return True

    def internal_state(self):
        if self._live is not None:
            return {"source": "live"}
        if self._model is None:
            return {"source": "none"}
        m = self._model.get_state()
        return {"source": "simulated", "t0": self._t0, "prev": np.asarray(self._prev, dtype=float),
                "generated": int(self._generated),
                "model": {k: (np.asarray(v) if isinstance(v, np.ndarray) else v) for k, v in m.items()}}

    def build_from_state(self, p, internal):
        source = internal.get("source")
        if source == "live":
            if self._live is None or p.source != self.source:
                raise ValueError("the FMU state of a serial or replay source can only be restored in the instance "
                                 "that is reading that source (hardware cannot be rewound)")
            return {}
        if source != "simulated" or p.source != "simulated":
            raise ValueError(f"the FMU state's source {source!r} does not fit source = {p.source!r}")
        model = _model(p)
        ms = internal.get("model")
        if not isinstance(ms, dict):
            raise ValueError("the FMU state lacks the noise model's state")
        ref = model.get_state()
        clean = {}
        for key, value in ref.items():
            if key in ("k", "seed"):
                clean[key] = state_number(ms, key, int, 0)
            else:
                clean[key] = state_array(ms, key, np.shape(value))
        if clean["seed"] != int(p.seed):
            raise ValueError(f"the FMU state's noise seed {clean['seed']} is not seed = {p.seed}")
        model.set_state(clean)
        generated = state_number(internal, "generated", int, 0)
        if generated != clean["k"]:
            raise ValueError(f"the FMU state has {generated} samples generated but a model at sample {clean['k']}")
        return {"_model": model, "_generated": generated, "_t0": state_number(internal, "t0"),
                "_prev": state_array(internal, "prev", (len(_INPUTS),)), "_live": None}


#: samples generated per chunk of a long step
_CHUNK = 65536


def _model(p) -> ImuModel:
    """The noise model of parameters ``p`` (the profile with the overrides)."""
    profile = get_profile(p.profile)
    overrides = {}
    for name in ("arw_deg_sqrt_h", "bias_instability_deg_h", "rrw_deg_h_sqrt_h", "turn_on_bias_sigma_deg_h"):
        v = getattr(p, name)
        require(v >= 0 or v == -1.0, f"{name} = {v:g} must be >= 0 (or -1 for the profile value)")
        if v >= 0:
            overrides[name] = float(v)
    if p.override_theta:
        overrides["ma1_theta"] = float(p.ma1_theta)
    if overrides:
        profile = profile.with_gyro(**overrides)
    return ImuModel(profile, float(p.sample_rate_hz), int(p.seed))
