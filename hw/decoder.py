"""Incremental frame decoder: bytes in, checked frames out, for any frame profile.

>>> from fogcompass.hw.decoder import Decoder
>>> from fogcompass.hw.codec import encode_frame
>>> from fogcompass.hw.profiles import load_profile
>>> profile = load_profile("kvh1750-a")
>>> frame = encode_frame(profile, gyro=(1e-5, 0.0, 0.0), accel=(0.0, 0.0, -9.80665), sequence=3)
>>> dec = Decoder(profile)
>>> dec.feed(b"\\x00garbage" + frame[:10]), len(dec.feed(frame[10:]))
([], 1)
>>> dec.stats.frames, dec.stats.bytes_skipped
(1, 8)

Binary frames
-------------
:meth:`Decoder.feed` appends the new bytes to the (at most one) buffered
partial frame, jumps to the next header with :meth:`bytes.find`, takes
``profile.length`` bytes and checks the checksum.  A good frame is decoded and
the scan continues after it.  On a bad checksum the scan resumes at the byte
*after the false header start*, not ``length`` bytes later, so a real frame
that begins inside the rejected bytes is still found.  What is left at the end
is the longest tail that can still become a frame: from a header start with too
few bytes (less than ``length``), or the longest suffix that is a prefix of the
header.  Memory is therefore bounded by one frame, whatever the input.

``feed`` never raises on any byte content (a non-bytes-like argument is a
``TypeError``) and never emits a frame whose checksum fails.  With checksum
kind ``none`` every header + length is accepted: such profiles cannot resync
reliably.

Counters (:class:`DecoderStats`)
--------------------------------
``frames``
    Good frames emitted.
``checksum_failures``
    Complete candidate frames (header found, ``length`` bytes present) whose
    checksum failed.
``bytes_skipped``
    Bytes discarded while hunting for a header, including the bytes of frames
    that failed the checksum except the ones re-scanned (the false header
    start byte is discarded at once; the bytes after it are scanned again and
    counted when they are discarded in turn).  At any time
    ``frames * length + bytes_skipped + decoder.buffered`` equals the bytes fed.
``sequence_gaps``, ``frames_dropped``
    Between two consecutive good frames with sequence numbers ``a`` then
    ``b``, ``d = (b - a - 1) mod modulo`` frames are missing; if ``d > 0`` it is
    one gap of ``d`` dropped frames.  (A repeated frame, ``b == a``, reads as
    ``modulo - 1`` dropped: the counter cannot tell it from a wrap.)  The first
    frame after construction or :meth:`Decoder.reset` starts the count.
``ascii_errors``
    ASCII lines that did not parse (wrong column count, not a number, not
    finite, not ASCII, too long).

ASCII frames
------------
The stream is split at ``"\\n"`` (a trailing ``"\\r"`` is dropped), every line
is split at the profile's delimiter and the mapped columns are parsed as
decimal numbers.  Blank lines and comment lines are skipped silently;
unparsable lines count in ``ascii_errors``.  For ASCII ``bytes_skipped``
counts the bytes of every line that gave no frame, and ``Frame.raw`` is the
line with its terminator.  A partial line longer than ``max_line_bytes`` is
discarded up to the next ``"\\n"`` (one error).

Decoding one frame (the generated field unpacker, the checksum check, the ASCII line
parser) is :mod:`fogcompass.hw.codec`; this module finds the frames in the stream.

Speed
-----
CRC-32/MPEG-2 is checked without a Python loop over bytes: :meth:`Decoder.feed` bit-reverses
the whole buffer with one :meth:`bytes.translate` and the codec's generated check compares
``binascii.crc32`` of a candidate frame with the bit-reversed stored CRC (the identity is in
:mod:`fogcompass.hw.checksums`).  ``benchmarks/bench_decoder.py`` measures it (target
>= 200 000 frames/s for ``kvh1750-a``).
"""

from __future__ import annotations

from dataclasses import dataclass

from . import checksums as _ck
from .codec import AsciiLineCodec, Frame, compile_binary, encode_frame, verify_frame
from .profiles import ChecksumKind, FrameKind, FrameProfile, load_profile

__all__ = ["Decoder", "DecoderStats", "Frame", "decode_all", "encode_frame", "verify_frame"]


@dataclass
class DecoderStats:
    """Decoder counters (see the module docstring for their exact definitions)."""

    frames: int = 0
    checksum_failures: int = 0
    bytes_skipped: int = 0
    sequence_gaps: int = 0
    frames_dropped: int = 0
    ascii_errors: int = 0


# --------------------------------------------------------------------------- decoder


class Decoder:
    """Incremental decoder for one frame profile.

    Parameters
    ----------
    profile : FrameProfile or str or path-like
        The profile, or a built-in name / TOML path for
        :func:`fogcompass.hw.profiles.load_profile`.

    Attributes
    ----------
    profile : FrameProfile
    stats : DecoderStats
        Counters since construction or the last :meth:`reset`.

    Examples
    --------
    >>> dec = Decoder("kvh1750-a")
    >>> frames = dec.feed(b"")
    >>> frames, dec.buffered
    ([], 0)
    """

    def __init__(self, profile):
        if not isinstance(profile, FrameProfile):
            profile = load_profile(profile)
        self.profile = profile
        self.stats = DecoderStats()
        self._buf = b""
        self._last_seq: int | None = None
        self._discarding = False  # ASCII: inside an over-long line
        if profile.kind is FrameKind.BINARY:
            self._make, self._check, self._source = compile_binary(profile)
            self._needs_rbuf = profile.checksum.kind is ChecksumKind.CRC32_MPEG2
        else:
            self._line = AsciiLineCodec(profile)

    # ------------------------------------------------------------------ public

    @property
    def buffered(self) -> int:
        """Bytes held back for the next :meth:`feed` (less than one frame / one line)."""
        return len(self._buf)

    def reset(self, keep_stats: bool = False) -> None:
        """Drop the buffered bytes and the sequence history; zero the counters unless ``keep_stats``."""
        self._buf = b""
        self._last_seq = None
        self._discarding = False
        if not keep_stats:
            self.stats = DecoderStats()

    def flush(self) -> list[Frame]:
        """End of stream: decode a final unterminated ASCII line; discard what is buffered.

        The discarded bytes count in ``stats.bytes_skipped``.  Returns the frames
        (only ASCII can produce one).
        """
        frames: list[Frame] = []
        if self.profile.kind is FrameKind.ASCII and self._buf and not self._discarding:
            frames = self.feed(b"\n")
            # the added terminator is not a received byte
            if frames:
                last = frames[-1]
                frames[-1] = last._replace(raw=last.raw[:-1])
            else:
                self.stats.bytes_skipped -= 1
        self.stats.bytes_skipped += len(self._buf)
        self._buf = b""
        self._discarding = False
        return frames

    def feed(self, data) -> list[Frame]:
        """Decode the frames completed by ``data``.

        Parameters
        ----------
        data : bytes-like
            The next bytes of the stream (any length, any content).

        Returns
        -------
        list of Frame
            Frames that passed their checksum, in stream order.
        """
        if not isinstance(data, bytes):
            try:
                data = bytes(memoryview(data))
            except TypeError:
                raise TypeError(f"Decoder.feed: data = {type(data).__name__} object is not bytes-like (expected bytes)") from None
        if not data:
            return []
        if self.profile.kind is FrameKind.BINARY:
            return self._feed_binary(data)
        return self._feed_ascii(data)

    # ------------------------------------------------------------------ binary

    def _feed_binary(self, data: bytes) -> list[Frame]:
        buf = self._buf + data if self._buf else data
        rbuf = buf.translate(_ck.BITREV_TABLE) if self._needs_rbuf else buf
        profile = self.profile
        header = profile.header
        hlen = len(header)
        length = profile.length
        find = buf.find
        make = self._make
        check = self._check
        n = len(buf)
        last_pos = n - length  # last position where a complete frame can start
        frames: list[Frame] = []
        append = frames.append
        skipped = 0
        failures = 0
        pos = 0
        while True:
            p = find(header, pos)
            if p < 0:
                keep = _header_prefix_tail(buf, max(pos, n - hlen + 1), header)
                skipped += n - keep - pos
                self._buf = buf[n - keep :] if keep else b""
                break
            skipped += p - pos
            if p > last_pos:
                self._buf = buf[p:]
                break
            if check(buf, rbuf, p):
                append(make(buf, p))
                pos = p + length
            else:
                failures += 1
                skipped += 1
                pos = p + 1
        st = self.stats
        st.frames += len(frames)
        st.bytes_skipped += skipped
        st.checksum_failures += failures
        if profile.sequence is not None and frames:
            self._count_sequence(frames)
        return frames

    def _count_sequence(self, frames: list[Frame]) -> None:
        modulo = self.profile.sequence.modulo
        last = self._last_seq
        gaps = 0
        dropped = 0
        for fr in frames:
            s = fr.sequence
            if last is not None:
                d = (s - last - 1) % modulo
                if d:
                    gaps += 1
                    dropped += d
            last = s
        self._last_seq = last
        self.stats.sequence_gaps += gaps
        self.stats.frames_dropped += dropped

    # ------------------------------------------------------------------ ascii

    def _feed_ascii(self, data: bytes) -> list[Frame]:
        st = self.stats
        buf = self._buf + data if self._buf else data
        frames: list[Frame] = []
        start = 0
        limit = self.profile.max_line_bytes
        comment = self._line.comment
        parse = self._line.decode
        while True:
            nl = buf.find(b"\n", start)
            if nl < 0:
                break
            raw = buf[start : nl + 1]
            start = nl + 1
            if self._discarding:
                self._discarding = False
                st.bytes_skipped += len(raw)
                continue
            line = raw[:-1]
            if line.endswith(b"\r"):
                line = line[:-1]
            if not line.strip() or (comment and line.startswith(comment)):
                st.bytes_skipped += len(raw)
                continue
            frame = None if len(raw) > limit else parse(line, raw)
            if frame is None:
                st.ascii_errors += 1
                st.bytes_skipped += len(raw)
                continue
            frames.append(frame)
        rest = buf[start:]
        if len(rest) > limit:
            if not self._discarding:
                st.ascii_errors += 1
            self._discarding = True
            st.bytes_skipped += len(rest)
            rest = b""
        elif self._discarding:
            st.bytes_skipped += len(rest)
            rest = b""
        self._buf = rest
        st.frames += len(frames)
        if self.profile.sequence is not None and frames:
            self._count_sequence(frames)
        return frames


def _header_prefix_tail(buf: bytes, lo: int, header: bytes) -> int:
    """Length of the longest suffix of ``buf`` starting at or after ``lo`` that is a proper prefix of ``header``."""
    n = len(buf)
    for start in range(max(lo, 0), n):
        if header.startswith(buf[start:]):
            return n - start
    return 0


def decode_all(profile, data) -> tuple[list[Frame], DecoderStats]:
    """Decode a complete recording: :meth:`Decoder.feed` then :meth:`Decoder.flush`.

    Parameters
    ----------
    profile : FrameProfile or str or path-like
    data : bytes-like

    Returns
    -------
    frames : list of Frame
    stats : DecoderStats
        With everything left over at the end counted in ``bytes_skipped``.
    """
    dec = Decoder(profile)
    frames = dec.feed(data)
    frames += dec.flush()
    return frames, dec.stats
