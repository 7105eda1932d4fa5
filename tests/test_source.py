"""The FogImu source registry (fogcompass.hw.source): one interface, one class per scheme, no FMU.

The simulated source is checked against the noise model it drives (seed 3, a static platform, one sample per
step); the frame streams against a short recording.  The FMU chain runs of every scheme are in test_fmu.py,
test_native_fmu.py and test_hw_fmu.py.
"""

import inspect
import math
import types
import warnings

import numpy as np
import pytest

from fogcompass.hw.codec import encode_frame
from fogcompass.hw.profiles import load_profile
from fogcompass.hw.recorder import Recorder
from fogcompass.hw.source import (SOURCES, LiveSource, ReplaySource, SerialSource, SimulatedSource, Source,
                                  SourceInputError, SourceKind, StepResult, parse_source, restore_source, source_class,
                                  source_for_url)
from fogcompass.model import earth, units
from fogcompass.model.noise import ImuModel, get_profile
from fogcompass.model.site import LATITUDE_DEG

KVH = load_profile("kvh1750-a")
INTERFACE = ("open", "close", "step", "get_state", "restore", "frames_lost", "port_status", "__enter__", "__exit__")


def _params(**kw):
    """The FogImu parameters a source reads (the contract's start values, seed 3)."""
    base = dict(noise_profile="imu500", seed=3, sample_rate_hz=100.0, latitude_deg=LATITUDE_DEG, height_m=0.0,
                arw_deg_sqrt_h=-1.0, bias_instability_deg_h=-1.0, rrw_deg_h_sqrt_h=-1.0, turn_on_bias_sigma_deg_h=-1.0,
                override_theta=False, ma1_theta=0.0576, sensor_ok=True, source="simulated")
    return types.SimpleNamespace(**{**base, **kw})


@pytest.fixture
def recording(tmp_path):
    """2000 kvh1750-a frames of a unit at rest at heading 10 deg, received 1 ms apart."""
    path = tmp_path / "r.fcrec"
    truth = earth.ideal_imu(math.radians(LATITUDE_DEG), 0.0, 0.0, math.radians(10.0))
    with Recorder(path, KVH.name) as rec:
        for k in range(2000):
            rec.write(100.0 + k / 1000.0, encode_frame(KVH, truth.gyro / 1000.0, truth.accel, sequence=k))
    return path, truth


# --- the registry ------------------------------------------------------------------------------------------
def test_the_registry_has_one_class_per_scheme_with_the_interface():
    assert {k.value: c for k, c in SOURCES.items()} == {"simulated": SimulatedSource, "serial": SerialSource,
                                                        "replay": ReplaySource}
    for cls in SOURCES.values():
        assert issubclass(cls, Source) and not inspect.isabstract(cls)
        assert all(hasattr(cls, name) for name in INTERFACE)


@pytest.mark.parametrize("text", ["usb:/dev/ttyUSB0", "serial", "simulated:x", " simulated", ""])
def test_an_unknown_scheme_is_refused_naming_the_known_ones(text):
    with pytest.raises(ValueError) as err:
        source_for_url(text, params=_params())
    msg = str(err.value)
    assert msg.startswith(f"source = {text!r} is not 'simulated', 'serial:<url>?...' or 'replay:<path>?...'")
    assert msg.endswith("(known schemes: simulated, serial, replay)")


@pytest.mark.parametrize("text,cls", [
    ("simulated", SimulatedSource),
    ("serial:/dev/ttyUSB0?frame_profile=stim300-93&baud=460800", SerialSource),
    ("serial:loop://", SerialSource),
    ("replay:runs/x.fcrec?rate=500", ReplaySource),
])
def test_each_scheme_gives_an_object_of_the_interface(text, cls):
    src = source_for_url(text, start_time=2.5, params=_params())
    assert type(src) is cls and source_class(text) is cls and isinstance(src, Source)
    assert src.spec == parse_source(text) and src.start_time == 2.5
    assert src.frames_lost == 0 and src.port_status is None  # not opened
    src.close()  # closing an unopened source is allowed


def test_live_source_gives_the_class_of_the_scheme(recording):
    path, _ = recording
    assert type(LiveSource(f"replay:{path}")) is ReplaySource and type(LiveSource("serial:loop://")) is SerialSource
    with pytest.raises(ValueError, match=r"source = 'simulated': LiveSource needs a serial: or replay: source"):
        LiveSource("simulated")
    with pytest.raises(ValueError, match=r"source = 'usb:x': unknown source kind 'usb'"):
        LiveSource("usb:x")
    with pytest.raises(ValueError, match=r"source = 'replay:x.fcrec': SerialSource needs a serial:<url>\?\.\.\. source"):
        SerialSource("replay:x.fcrec")


# --- the deprecated key profile= ----------------------------------------------------------------------------
def test_the_deprecated_key_profile_still_names_the_frame_profile_and_warns(recording):
    path, _ = recording
    text = f"replay:{path}?profile=kvh1750-a"
    with pytest.warns(DeprecationWarning, match=r"key 'profile' is deprecated, use 'frame_profile'"):
        spec = parse_source(text)
    assert spec == parse_source(f"replay:{path}?frame_profile=kvh1750-a") and spec.deprecated == ("profile",)
    logged = []
    with pytest.warns(DeprecationWarning):
        src = source_for_url(text, log=lambda message, warning: logged.append((message, warning)))
    with src:
        assert src.profile.name == "kvh1750-a" and src.step(0.0, 1.0).frames == 1000
    assert logged == [(f"source = {text!r}: key 'profile' is deprecated, use 'frame_profile' (the frame profile; "
                       "the FogImu's noise profile is its parameter noise_profile)", True)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the new key: no warning
        parse_source(f"replay:{path}?frame_profile=kvh1750-a")
    with pytest.raises(ValueError, match=r"key 'frame_profile' given twice"), pytest.warns(DeprecationWarning):
        parse_source("serial:/dev/x?profile=a&frame_profile=b")


# --- simulated ----------------------------------------------------------------------------------------------
def test_simulated_source_outputs_the_noise_models_samples():
    """A static platform at heading 30 deg, one sample per 0.01 s step: the outputs are the model's samples."""
    inputs = np.array([0.0, 0.0, 30.0, 0.0, 0.0, 0.0])
    src = source_for_url("simulated", params=_params()).open(inputs)
    res = [src.step(k * 0.01, 0.01, inputs) for k in range(50)]
    src.close()
    truth = earth.ideal_imu(math.radians(LATITUDE_DEG), 0.0, 0.0, math.radians(30.0))
    rec = ImuModel(get_profile("imu500"), 100.0, 3).generate(np.tile(truth.gyro, (50, 1)), np.tile(truth.accel, (50, 1)))
    np.testing.assert_allclose([r.gyro_deg_h for r in res], rec.gyro / units.DEG_PER_H, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose([r.accel_m_s2 for r in res], rec.accel, rtol=1e-12, atol=1e-15)
    assert all(isinstance(r, StepResult) and r.frames == r.expected == 1 and r.sensor_ok for r in res)
    assert res[-1].time_s == 0.5 and res[-1].frames_dropped == 0


def test_simulated_source_holds_without_a_sample_and_refuses_a_bad_input():
    inputs = np.zeros(6)
    src = source_for_url("simulated", params=_params()).open(inputs)
    first = src.step(0.0, 0.015, inputs)
    held = src.step(0.015, 0.001, inputs)
    assert first.frames == 1 and (held.frames, held.gyro_deg_h, held.time_s, held.sensor_ok) == (0, None, 0.01, True)
    bad = inputs.copy()
    bad[4] = math.nan
    with pytest.raises(SourceInputError, match=r"input rate_y_deg_s = nan at t = 0.016 s is not finite; outputs held"):
        src.step(0.016, 0.01, bad)
    assert src.step(0.016, 0.0, inputs).sensor_ok is False  # no sample due: the step holds sensor_ok = false
    with pytest.raises(ValueError, match=r"input heading_deg = inf at initialisation is not finite"):
        source_for_url("simulated", params=_params()).open([0, 0, math.inf, 0, 0, 0])
    with pytest.raises(ValueError, match=r"SimulatedSource.open: inputs = None is not the 9 platform inputs \(roll_deg, .*accel_d_m_s2\) or the "
                       r"first 6 of them"):
        source_for_url("simulated", params=_params()).open()
    with pytest.raises(ValueError, match=r"arw_deg_sqrt_h = -0.5 must be >= 0 \(or -1 for the profile value\)"):
        source_for_url("simulated", params=_params(arw_deg_sqrt_h=-0.5)).open(inputs)


def test_simulated_source_restores_its_state_and_continues_with_the_same_numbers():
    rng = np.random.default_rng(5)
    inputs = [np.array([*rng.normal(size=2), rng.uniform(0, 360), *rng.normal(size=3)]) for _ in range(20)]
    src = source_for_url("simulated", start_time=1.0, params=_params(seed=8)).open(inputs[0])
    for k in range(10):
        src.step(1.0 + 0.3 * k, 0.3, inputs[k])
    state = src.get_state()
    assert state["source"] == "simulated" and state["generated"] == 300
    again = restore_source(state, _params(seed=8), current=None, text="simulated")
    assert type(again) is SimulatedSource and again is not src
    for k in range(10, 20):
        assert again.step(1.0 + 0.3 * k, 0.3, inputs[k]) == src.step(1.0 + 0.3 * k, 0.3, inputs[k])
    with pytest.raises(ValueError, match=r"the FMU state's noise seed 8 is not seed = 9"):
        restore_source(state, _params(seed=9), current=None, text="simulated")
    with pytest.raises(ValueError, match=r"the FMU state's source 'simulated' does not fit source = 'replay:x'"):
        restore_source(state, _params(source="replay:x"), current=None, text="replay:x")
    with pytest.raises(ValueError, match=r"the FMU state's source 'none' does not fit source = 'simulated'"):
        restore_source({"source": "none"}, _params(), current=None, text="simulated")


# --- frame streams ------------------------------------------------------------------------------------------
def test_a_stream_is_kept_across_a_state_restore_and_cannot_be_rewound(recording):
    path, truth = recording
    text = f"replay:{path}"
    with source_for_url(text) as src:
        r = src.step(0.0, 1.0)
        assert r.frames == 1000 and r.sensor_ok
        np.testing.assert_allclose(r.gyro_deg_h, truth.gyro / units.DEG_PER_H, rtol=1e-6)
        assert src.get_state() == {"source": "live"}
        assert restore_source(src.get_state(), _params(source=text), current=src, text=text) is src
        for current in (None, source_for_url("simulated", params=_params())):
            with pytest.raises(ValueError, match=r"can only be restored in the instance that is reading that source"):
                restore_source({"source": "live"}, _params(source=text), current=current, text=text)
    assert src.get_state() == {"source": "none"}  # closed
    with pytest.raises(ValueError, match=r"can only be restored in the instance"):
        restore_source({"source": "live"}, _params(source=text), current=src, text=text)


def test_a_stream_logs_its_missing_frames(recording):
    path, _ = recording
    logged = []
    with source_for_url(f"replay:{path}", log=lambda m, w: logged.append((m, w))) as src:
        src.step(0.0, 1.5)
        src.step(1.5, 1.0)  # the recording ends at 2 s
    assert logged == [("t = 1.5 s: 500 of 1000 frames missing, 0 with bad status; frames_dropped = 500", True)]


def test_source_kinds_are_the_registry_keys():
    assert [k.value for k in SourceKind] == [k.value for k in SOURCES]
