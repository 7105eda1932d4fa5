"""The frame codec (fogcompass.hw.codec): one frame to and from SI values, for every shipped frame profile.

Seeded round trips: random SI values (seed 13) encoded with ``encode_frame`` and decoded with the codec's
generated binary decoder or its ASCII line parser come back within half a count of every integer field (the
quantisation of ``round(value / si_factor)``), to float32 precision for ``f32`` fields, exactly for ``f64`` and
to 2 ulps for ASCII (``repr`` round-trips a float; dividing by the SI factor and multiplying back rounds twice).
The stream decoder (``hw.decoder``) gives the same frames as the codec.
"""

import numpy as np
import pytest

from fogcompass.hw import codec, decoder, profiles
from fogcompass.hw.codec import (AsciiLineCodec, Frame, checksum, compile_binary, encode_frame, stored_checksum,
                                 verify_frame)
from fogcompass.hw.decoder import decode_all
from fogcompass.hw.profiles import UNITS, FieldType, FrameKind, builtin_profiles, load_profile
from fogcompass.model import units

SEED = 13
N_FRAMES = 200


def _tolerance(spec, value):
    """How far the decoded SI value of ``spec`` may be from ``value``."""
    if spec.type is None:  # ascii: the decimal text is repr(value / si_factor), exact; x / f * f is within 2 ulps
        return abs(value) * 2.0**-51
    if spec.type is FieldType.F64:
        return 0.0
    if spec.type is FieldType.F32:
        return abs(value) * 2.0**-23 + abs(spec.si_factor) * 1e-45
    return abs(spec.si_factor) / 2.0 * (1.0 + 1e-12)


def _random_frame(profile, rng):
    """SI values that fit every field of ``profile``: gyro, accel, temperature and the other fields."""
    values = {}
    for spec in profile.fields:
        if spec.type is not None and not spec.type.is_float:
            bits = spec.type.bits - (1 if spec.type.signed else 0)
            top = (2**bits - 1) * 0.9
            raw = rng.uniform(-top if spec.type.signed else 0.0, top)
        else:
            raw = rng.normal(scale=100.0)
        values[spec.name] = raw * spec.si_factor
    return values


@pytest.mark.parametrize("name", builtin_profiles())
def test_encode_then_decode_returns_the_values_for_every_shipped_profile(name):
    profile = load_profile(name)
    rng = np.random.default_rng(SEED)
    modulo = profile.sequence.modulo if profile.sequence is not None else None
    raws, sent = [], []
    for k in range(N_FRAMES):
        values = _random_frame(profile, rng)
        status = None if profile.status is None else int(rng.integers(0, 2**8))
        raws.append(encode_frame(profile, [0, 0, 0], [0, 0, 0], sequence=k, status=status, fields=values))
        sent.append((values, status, k % modulo if modulo else None))
    if profile.kind is FrameKind.BINARY:
        make, check, _ = compile_binary(profile)
        frames = []
        for raw in raws:
            assert len(raw) == profile.length and verify_frame(profile, raw)
            assert check(raw, raw.translate(codec.BITREV_TABLE), 0)
            frames.append(make(raw, 0))
    else:
        line_codec = AsciiLineCodec(profile)
        frames = [line_codec.decode(raw[:-1], raw) for raw in raws]
    for frame, raw, (values, status, seq) in zip(frames, raws, sent):
        assert isinstance(frame, Frame) and frame.raw == raw
        for spec in profile.fields:
            assert abs(frame.fields[spec.name] - values[spec.name]) <= _tolerance(spec, values[spec.name]), spec.name
        assert frame.gyro == tuple(frame.fields[s.name] for s in profile.gyro_fields)
        assert frame.accel == tuple(frame.fields[s.name] for s in profile.accel_fields)
        assert frame.status == (status if profile.status is not None else None)
        assert frame.sequence == seq
    # the stream decoder finds the same frames in the concatenated stream
    stream_frames, stats = decode_all(profile, b"".join(raws))
    assert stream_frames == frames and stats.frames == N_FRAMES and stats.bytes_skipped == 0


def test_encode_is_quantised_to_the_nearest_count():
    """kvh1750-a temperature is an i16 in degC: 25.4 degC is 25 counts; stim300-93 rates are i24 scaled counts."""
    kvh = load_profile("kvh1750-a")
    frame = decode_all(kvh, encode_frame(kvh, (0, 0, 0), (0, 0, 0), temperature=25.4))[0][0]
    assert frame.temperature == 25.0
    stim = load_profile("stim300-93")
    lsb = stim.gyro_fields[0].si_factor
    frame = decode_all(stim, encode_frame(stim, (3.4 * lsb, 0, 0), (0, 0, 0)))[0][0]
    assert frame.gyro[0] == pytest.approx(3.0 * lsb, rel=1e-15)


@pytest.mark.parametrize("name", ["kvh1750-a", "stim300-93"])
def test_checksum_functions_agree_with_the_stored_value_and_the_fast_check(name):
    profile = load_profile(name)
    raw = bytearray(encode_frame(profile, (1e-4, -2e-4, 3e-4), (0.1, -0.2, 9.8), sequence=5))
    ck = profile.checksum
    assert checksum(ck, raw) == stored_checksum(ck, raw) == ck.compute(raw) == ck.stored(raw)
    make, check, _ = compile_binary(profile)
    raw[ck.start + 1] ^= 0x10  # one bit of the covered range
    raw = bytes(raw)
    assert checksum(ck, raw) != stored_checksum(ck, raw)
    assert not check(raw, raw.translate(codec.BITREV_TABLE), 0) and not verify_frame(profile, raw)


def test_ascii_line_codec_refuses_what_does_not_parse():
    profile = load_profile("ascii-csv")
    line_codec = AsciiLineCodec(profile)
    good = encode_frame(profile, (1e-5, 2e-5, 3e-5), (0.1, 0.2, -9.8))
    assert line_codec.decode(good[:-1], good).gyro[1] == pytest.approx(2e-5, rel=1e-15)
    for bad in (b"1,2", b"1,2,x,4,5,6", b"1,2,nan,4,5,6", "1,2,3,4,5,\u00e96".encode()):
        assert line_codec.decode(bad, bad + b"\n") is None
    with pytest.raises(ValueError, match=r"AsciiLineCodec: profile 'kvh1750-a' has kind = 'binary' \(expected 'ascii'\)"):
        AsciiLineCodec(load_profile("kvh1750-a"))


def test_the_old_import_paths_are_the_codec():
    assert profiles.encode_frame is codec.encode_frame
    assert decoder.encode_frame is codec.encode_frame and decoder.Frame is codec.Frame
    assert decoder.verify_frame is codec.verify_frame
    with pytest.raises(AttributeError, match="has no attribute 'nosuch'"):
        profiles.nosuch  # noqa: B018


def test_the_frame_units_are_the_model_units():
    """hw.profiles.UNITS is derived from model.units.UNITS: the same factors, grouped by dimension."""
    for name, (dim, factor) in UNITS.items():
        assert units.UNITS[name].factor == factor
    assert list(UNITS) == ["rad", "mrad", "urad", "deg", "arcsec", "rad/s", "mrad/s", "deg/s", "deg/h", "m/s2", "g",
                           "mg", "ug", "m/s", "mm/s", "degC", "s", "ms", "us", "1"]
    assert "m" not in UNITS and "Hz" not in UNITS  # no frame field is a length or a frequency
