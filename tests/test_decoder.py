"""Tests of fogcompass.hw.decoder: resync, incremental feeding, counters, robustness.

Tiers: hand-built closed cases (false header overlapping a real frame, bounded
buffer, counter bookkeeping), derandomised hypothesis properties (a good frame
in arbitrary garbage is found; any split of the stream gives the same frames
and counters; a frame with any single flipped bit is never emitted; sequence
gaps with the wrap at 128), a seeded fuzz run of 100 000 random and corrupted
streams (``numpy.random.default_rng(20250315)``), and the generated fast path
against the profile's plain checksum and an independent struct decode.
"""

import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fogcompass.hw.checksums import crc32_mpeg2_table
from fogcompass.hw.decoder import Decoder, DecoderStats, Frame, decode_all, verify_frame
from fogcompass.hw.profiles import builtin_profiles, encode_frame, load_profile, parse_profile

KVH = load_profile("kvh1750-a")
STIM = load_profile("stim300-93")
CSV = load_profile("ascii-csv")
BINARY = {"kvh1750-a": KVH, "stim300-93": STIM}
SETTINGS = dict(derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _frame(profile, k, rng=None):
    """A good frame with sequence k and values derived from k (or from rng)."""
    if rng is None:
        gyro = (1e-6 * k, -2e-6 * k, 3e-7)
        accel = (0.01 * (k % 7), -0.02, -9.80665)
    else:
        gyro = tuple(rng.uniform(-1e-3, 1e-3, 3))
        accel = tuple(rng.uniform(-15, 15, 3))
    return encode_frame(profile, gyro, accel, sequence=k, temperature=20 + k % 5)


def _stats_ok(stats: DecoderStats, profile, fed: int, buffered: int):
    assert stats.frames * profile.length + stats.bytes_skipped + buffered == fed


# --------------------------------------------------------------------------- closed cases


def test_false_header_overlapping_a_frame_resumes_one_byte_later():
    """A lone header right before a frame: the CRC fails at 0, the scan resumes at 1 and finds the frame at 4."""
    good = _frame(KVH, 3)
    frames, stats = decode_all(KVH, KVH.header + good)
    assert [f.raw for f in frames] == [good]
    assert stats.checksum_failures == 1 and stats.bytes_skipped == 4 and stats.frames == 1


def test_bad_frame_then_good_frame_counts_length_bytes_skipped():
    good = _frame(KVH, 1)
    bad = bytearray(_frame(KVH, 0))
    bad[10] ^= 0x01
    frames, stats = decode_all(KVH, bytes(bad) + good)
    assert [f.raw for f in frames] == [good]
    assert stats.checksum_failures == 1 and stats.bytes_skipped == 36


def test_frame_split_across_feeds_and_bounded_buffer():
    dec = Decoder(KVH)
    good = _frame(KVH, 9)
    assert dec.feed(b"\x00" * 1000 + good[:20]) == []
    assert dec.buffered == 20 and dec.stats.bytes_skipped == 1000
    frames = dec.feed(good[20:])
    assert len(frames) == 1 and frames[0].raw == good and dec.buffered == 0
    # garbage without a header keeps at most len(header) - 1 bytes (a possible header start)
    dec.feed(bytes(range(256)) * 40 + b"\xfe\x81")
    assert dec.buffered == 2
    dec.feed(b"\xff")
    assert dec.buffered == 3
    dec.feed(b"\x00")
    assert dec.buffered == 0
    # a header followed by less than a frame is the only thing ever held
    dec.feed(KVH.header + b"\x00" * 30)
    assert dec.buffered == 34 < KVH.length
    _stats_ok(dec.stats, KVH, 1000 + 36 + 256 * 40 + 2 + 1 + 1 + 34, dec.buffered)


def test_feed_accepts_bytes_like_and_rejects_other_types():
    good = _frame(KVH, 2)
    dec = Decoder("kvh1750-a")
    assert len(dec.feed(bytearray(good))) == 1 and len(dec.feed(memoryview(good))) == 1
    with pytest.raises(TypeError, match=r"Decoder\.feed: data = str object is not bytes-like \(expected bytes\)"):
        dec.feed("FE81FF55")


def test_sequence_gap_counting_closed_cases():
    def run(seqs, profile=KVH):
        data = b"".join(_frame(profile, s) for s in seqs)
        return decode_all(profile, data)[1]

    s = run([125, 126, 127, 0, 1])
    assert (s.sequence_gaps, s.frames_dropped) == (0, 0)
    s = run([126, 1])
    assert (s.sequence_gaps, s.frames_dropped) == (1, 2)
    s = run([5, 7, 10])
    assert (s.sequence_gaps, s.frames_dropped) == (2, 3)
    s = run([5, 5])  # a repeat reads as a full wrap
    assert (s.sequence_gaps, s.frames_dropped) == (1, 127)
    s = run([255, 0, 2], STIM)
    assert (s.sequence_gaps, s.frames_dropped) == (1, 1)
    # across feeds and reset
    dec = Decoder(KVH)
    dec.feed(_frame(KVH, 10))
    dec.feed(_frame(KVH, 12))
    assert dec.stats.frames_dropped == 1
    dec.reset()
    dec.feed(_frame(KVH, 50))
    assert dec.stats == DecoderStats(frames=1)
    dec.reset(keep_stats=True)
    dec.feed(_frame(KVH, 90))
    assert dec.stats == DecoderStats(frames=2)


def test_generated_fast_path_equals_plain_struct_decode():
    """The generated decoder == an independent struct.unpack decode with the table CRC (seeded frames)."""
    rng = np.random.default_rng(3)
    raw = b"".join(_frame(KVH, k, rng) for k in range(300))
    frames, _ = decode_all(KVH, raw)
    assert len(frames) == 300
    for k, fr in enumerate(frames):
        chunk = raw[36 * k : 36 * (k + 1)]
        vals = struct.unpack(">4x6fBBhI", chunk)
        assert crc32_mpeg2_table(chunk[:32]) == vals[9]
        assert fr.gyro == vals[0:3]
        assert fr.accel == tuple(v * 9.80665 for v in vals[3:6])
        assert (fr.status, fr.sequence, fr.temperature) == (vals[6], vals[7], float(vals[8]))


def _custom_profile(checksum_kind, order="little"):
    """A made-up profile exercising little-endian and mixed byte orders, u24/i24 and the small checksums."""
    size = {"sum8": 1, "crc8": 1, "sum16": 2, "crc32-mpeg2": 4, "none": 0}[checksum_kind]
    fields = [
        {"name": "gyro_x", "offset": 2, "type": "i24", "scale": 1e-7, "unit": "rad/s", "meaning": "rate", "axis": "x"},
        {"name": "gyro_y", "offset": 5, "type": "i24", "scale": 1e-7, "unit": "rad/s", "meaning": "rate", "axis": "y", "byte_order": "big"},
        {"name": "gyro_z", "offset": 8, "type": "i32", "scale": 1e-9, "unit": "rad/s", "meaning": "rate", "axis": "z"},
        {"name": "accel_x", "offset": 12, "type": "i16", "scale": 1.0, "unit": "mm/s", "meaning": "delta_velocity", "axis": "x"},
        {"name": "accel_y", "offset": 14, "type": "f64", "unit": "m/s", "meaning": "delta_velocity", "axis": "y"},
        {"name": "accel_z", "offset": 22, "type": "f32", "unit": "m/s", "meaning": "delta_velocity", "axis": "z", "byte_order": "big"},
        {"name": "aux", "offset": 26, "type": "u24", "scale": 0.5, "unit": "us"},
        {"name": "temperature", "offset": 29, "type": "i8", "unit": "degC", "meaning": "temperature"},
    ]
    data = {
        "name": f"custom-{checksum_kind}",
        "kind": "binary",
        "baud": 115200,
        "data_rate_hz": 100,
        "header": "AA55",
        "length": 33 + size,
        "byte_order": order,
        "field": fields,
        "status": {"offset": 30, "type": "u8", "default": 5},
        "sequence": {"offset": 31, "type": "u16", "byte_order": "big", "modulo": 1000},
        "checksum": {"kind": checksum_kind} if checksum_kind == "none" else {"kind": checksum_kind, "offset": 33, "start": 2, "stop": 33, "pad_to": 2},
    }
    return parse_profile(data, source="custom.toml")


@pytest.mark.parametrize("kind", ["sum8", "sum16", "crc8", "crc32-mpeg2", "none"])
def test_custom_layouts_round_trip_and_reject_corruption(kind):
    profile = _custom_profile(kind)
    rng = np.random.default_rng(17)
    frames = []
    for k in range(100):
        gyro = tuple(rng.uniform(-0.5, 0.5, 3))
        accel = (float(rng.integers(-3000, 3000)) * 1e-3, float(rng.normal()), 1.5)
        raw = encode_frame(profile, gyro, accel, sequence=k * 11, temperature=-12, fields={"aux": 12.5e-6})
        assert verify_frame(profile, raw)
        fr = decode_all(profile, raw)[0][0]
        assert fr.gyro[0] == pytest.approx(gyro[0], abs=0.5e-7) and fr.gyro[2] == pytest.approx(gyro[2], abs=0.5e-9)
        assert fr.accel == pytest.approx(accel, rel=1e-7, abs=0.5e-3)
        assert (fr.sequence, fr.status, fr.temperature) == ((k * 11) % 1000, 5, -12.0)
        assert fr.fields["aux"] == pytest.approx(12.5e-6, rel=1e-12)
        assert fr.accel_is_delta and not fr.gyro_is_delta
        frames.append(raw)
    # negative i24 in both byte orders
    fr = decode_all(profile, encode_frame(profile, (-1e-7, -2e-7, 0), (0, 0, 0)))[0][0]
    assert fr.gyro[:2] == pytest.approx((-1e-7, -2e-7))
    if kind != "none":
        bad = bytearray(frames[0])
        bad[20] ^= 0x10
        out, stats = decode_all(profile, bytes(bad) + frames[1])
        assert [f.raw for f in out] == [frames[1]] and stats.checksum_failures == 1


# --------------------------------------------------------------------------- hypothesis properties

PROFILE_NAMES = st.sampled_from(sorted(BINARY))


@st.composite
def garbage(draw, header: bytes, frame: bytes):
    """Random bytes, header copies, headers followed by junk, and prefixes of the frame."""
    piece = st.one_of(
        st.binary(max_size=60),
        st.just(header),
        st.binary(max_size=40).map(lambda b: header + b),
        st.integers(0, len(frame) - 1).map(lambda n: frame[:n]),
        st.integers(1, len(frame) - 1).map(lambda n: frame[n:]),
    )
    return b"".join(draw(st.lists(piece, max_size=6)))


@settings(max_examples=400, **SETTINGS)
@given(data=st.data(), name=PROFILE_NAMES, k=st.integers(0, 255))
def test_good_frame_inside_garbage_is_always_found(data, name, k):
    profile = BINARY[name]
    frame = _frame(profile, k)
    prefix = data.draw(garbage(profile.header, frame), label="prefix")
    suffix = data.draw(garbage(profile.header, frame), label="suffix")
    frames, stats = decode_all(profile, prefix + frame + suffix)
    assert frame in [f.raw for f in frames]
    assert all(verify_frame(profile, f.raw) for f in frames)
    _stats_ok(stats, profile, len(prefix) + len(frame) + len(suffix), 0)


@settings(max_examples=300, **SETTINGS)
@given(data=st.data(), name=st.sampled_from(sorted(BINARY) + ["ascii-csv"]))
def test_any_split_of_the_stream_gives_the_same_frames_and_counters(data, name):
    profile = CSV if name == "ascii-csv" else BINARY[name]
    ks = data.draw(st.lists(st.integers(0, 300), min_size=1, max_size=6), label="sequence numbers")
    parts = []
    for k in ks:
        frame = _frame(profile, k)
        parts.append(data.draw(garbage(profile.header or b"\n", frame), label="garbage"))
        parts.append(frame)
    stream = b"".join(parts)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=12), label="cuts"))
    one = Decoder(profile)
    whole = one.feed(stream)
    many = Decoder(profile)
    pieces = []
    for a, b in zip([0] + cuts, cuts + [len(stream)]):
        pieces += many.feed(stream[a:b])
    assert [f.raw for f in pieces] == [f.raw for f in whole]
    assert pieces == whole
    assert many.stats == one.stats and many.buffered == one.buffered
    assert many.flush() == one.flush() and many.stats == one.stats


@settings(max_examples=400, **SETTINGS)
@given(name=PROFILE_NAMES, k=st.integers(0, 255), bit=st.integers(0, 38 * 8 - 1), neighbours=st.booleans())
def test_single_flipped_bit_is_never_emitted(name, k, bit, neighbours):
    profile = BINARY[name]
    bit %= profile.length * 8
    good = _frame(profile, k)
    bad = bytearray(good)
    bad[bit // 8] ^= 1 << (bit % 8)
    bad = bytes(bad)
    before, after = (_frame(profile, k + 1), _frame(profile, k + 2)) if neighbours else (b"", b"")
    frames, stats = decode_all(profile, before + bad + after)
    raws = [f.raw for f in frames]
    assert bad not in raws
    assert raws == [r for r in (before, after) if r]
    assert stats.bytes_skipped == profile.length
    if bit // 8 >= len(profile.header):
        assert stats.checksum_failures >= 1  # header intact: its CRC was checked and failed
    # (header destroyed: no candidate at its start; its bytes were skipped while hunting)


@settings(max_examples=300, **SETTINGS)
@given(seqs=st.lists(st.integers(0, 127), min_size=1, max_size=40))
def test_sequence_gaps_wrap_at_128(seqs):
    stream = b"".join(_frame(KVH, s) for s in seqs)
    frames, stats = decode_all(KVH, stream)
    assert [f.sequence for f in frames] == seqs
    # independent model: count the missing counter values between neighbours by stepping
    gaps = dropped = 0
    for a, b in zip(seqs, seqs[1:]):
        missing = 0
        nxt = (a + 1) % 128
        while nxt != b:
            missing += 1
            nxt = (nxt + 1) % 128
        gaps += missing > 0
        dropped += missing
    assert (stats.sequence_gaps, stats.frames_dropped) == (gaps, dropped)


@settings(max_examples=300, **SETTINGS)
@given(blob=st.binary(max_size=400), name=st.sampled_from(builtin_profiles()))
def test_arbitrary_bytes_never_raise(blob, name):
    profile = load_profile(name)
    dec = Decoder(profile)
    frames = dec.feed(blob[: len(blob) // 2]) + dec.feed(blob[len(blob) // 2 :]) + dec.flush()
    assert all(isinstance(f, Frame) for f in frames)
    if profile.kind.value == "binary":
        assert all(verify_frame(profile, f.raw) for f in frames)
        _stats_ok(dec.stats, profile, len(blob), 0)
    else:
        assert dec.stats.bytes_skipped + sum(len(f.raw) for f in frames) == len(blob)


def test_ascii_over_long_line_is_discarded_to_the_next_newline():
    dec = Decoder(CSV)
    good = b"1,2,3,4,5,6\n"
    frames = dec.feed(b"9" * 600) + dec.feed(b"9" * 600) + dec.feed(b"9,9\n" + good)
    assert [f.raw for f in frames] == [good]
    assert dec.stats.ascii_errors == 1 and dec.stats.bytes_skipped == 1204 and dec.buffered == 0


# --------------------------------------------------------------------------- fuzz

N_FUZZ_STREAMS = 100_000


def _fuzz_pool(profile, rng, n):
    """n good frames with consecutive sequence numbers 0..n-1 (n a multiple of the modulo)."""
    return [_frame(profile, k, rng) for k in range(n)]


@pytest.mark.slow
def test_fuzz_random_and_corrupted_streams():
    """100 000 seeded streams of good frames, garbage, bit flips, dropped bytes and truncations.

    Asserts: feed never raises; every emitted frame re-checks with the table
    CRC; the emitted frames are exactly the uncorrupted ones, in order (an
    uncorrupted frame is found whatever surrounds it; a false frame would need
    a 32-bit CRC collision); the byte, checksum-failure and sequence counters
    are consistent.
    """
    rng = np.random.default_rng(20250315)
    pools = {"kvh1750-a": (KVH, _fuzz_pool(KVH, rng, 256)), "stim300-93": (STIM, _fuzz_pool(STIM, rng, 256))}
    names = ["kvh1750-a", "stim300-93"]
    total_frames = total_failures = 0
    n_streams = N_FUZZ_STREAMS
    # bulk random draws (per stream: profile, frame count, start, ops, split)
    which = rng.integers(0, 2, n_streams)
    nframes = rng.integers(0, 6, n_streams)
    starts = rng.integers(0, 256, n_streams)
    ops = rng.random((n_streams, 6))
    positions = rng.integers(0, 1 << 30, (n_streams, 6, 3))
    garbage_len = rng.integers(0, 24, (n_streams, 7))
    garbage_kind = rng.random((n_streams, 7))
    noise = rng.integers(0, 256, 1 << 20, dtype=np.uint8).tobytes()
    cuts = rng.integers(0, 1 << 30, (n_streams, 2))
    for i in range(n_streams):
        profile, pool = pools[names[which[i]]]
        L = profile.length
        hlen = len(profile.header)
        parts = []
        size = 0
        placed = []  # (start offset in the stream, pool index k, was it corrupted, header intact + bit flipped)
        for j in range(nframes[i] + 1):
            g = int(garbage_len[i, j])
            if g:
                off = int(positions[i, j % 6, 0]) % (len(noise) - g)
                junk = noise[off : off + g]
                if garbage_kind[i, j] < 0.3:
                    junk = profile.header + junk  # a false header start
                parts.append(junk)
                size += len(junk)
            if j == nframes[i]:
                break
            k = (int(starts[i]) + j) % 256
            frame = pool[k]
            u = ops[i, j]
            p0 = int(positions[i, j, 0])
            flipped_checked = False
            if u < 0.55:
                piece = frame
            elif u < 0.75:  # one bit flipped
                bit = p0 % (L * 8)
                bad = bytearray(frame)
                bad[bit // 8] ^= 1 << (bit % 8)
                piece = bytes(bad)
                flipped_checked = bit // 8 >= hlen
            elif u < 0.9:  # one byte dropped
                d = p0 % L
                piece = frame[:d] + frame[d + 1 :]
            else:  # truncated (the rest of the frame lost)
                piece = frame[: p0 % L]
            placed.append((size, k, piece != frame, flipped_checked))
            parts.append(piece)
            size += len(piece)
        stream = b"".join(parts)
        # expected: every placed frame whose good bytes occur in the stream at (or next to) its place -- an
        # uncorrupted frame, or a dropped-byte/truncated one whose missing byte happens to equal the byte
        # before or after it -- taken left to right without overlap: the frames a correct decoder must
        # emit (barring 32-bit CRC collisions)
        found = []
        for start, k, _, _ in placed:
            pos = stream.find(pool[k], max(0, start - L), start + 2 * L)
            if pos >= 0:
                found.append((pos, k))
        expected = []
        spans = []
        end = 0
        for pos, k in sorted(found):
            if pos >= end:
                expected.append((k, pool[k]))
                spans.append((pos, pos + L))
                end = pos + L
        must_fail = sum(1 for start, _, _, chk in placed if chk and not any(a <= start < b for a, b in spans))
        assert sum(not c for _, _, c, _ in placed) <= len(expected) + 1
        dec = Decoder(profile)
        a, b = sorted(int(c) % (len(stream) + 1) for c in cuts[i])
        frames = dec.feed(stream[:a]) + dec.feed(stream[a:b]) + dec.feed(stream[b:])
        assert dec.buffered < L
        frames += dec.flush()
        raws = [f.raw for f in frames]
        for raw in raws:
            assert crc32_mpeg2_table(raw[:34] + b"\x00\x00" if L == 38 else raw[:32]) == int.from_bytes(raw[-4:], "big")
        assert raws == [r for _, r in expected], i
        st_ = dec.stats
        assert st_.frames == len(frames)
        assert st_.frames * L + st_.bytes_skipped == len(stream)
        assert st_.checksum_failures >= must_fail
        if expected:
            ks = [k for k, _ in expected]
            span = (ks[-1] - ks[0]) % 256 + 1
            mod = profile.sequence.modulo
            assert st_.frames_dropped == sum((b - a - 1) % mod for a, b in zip(ks, ks[1:]))
            assert st_.frames_dropped == span - len(ks)  # fewer than 128 frames a stream
            assert st_.sequence_gaps == sum((b - a - 1) % mod > 0 for a, b in zip(ks, ks[1:]))
        else:
            assert st_.sequence_gaps == st_.frames_dropped == 0
        total_frames += len(frames)
        total_failures += st_.checksum_failures
    # the run exercised both outcomes a lot
    assert total_frames > 100_000 and total_failures > 50_000
