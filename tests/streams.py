"""Synthetic live streams: what a serial reader receives, with receive times made up instead of measured.

A test that feeds real-time frames through a pty measures the machine as much as the code: a scheduler delay
or a garbage-collector pause while the stream runs changes which bytes arrive together and when.  The
functions here turn an emulator's log (:attr:`fogcompass.hw.emulator.Emulator.sent`, from a run into memory)
into the read chunks of an idle machine -- or of a reader held up at a chosen moment -- so the indexing and
accounting built on receive times can be tested exactly.  :func:`wait_until` is the one polling wait of the
tests that do use a real port.
"""

import contextlib
import threading
import time


def wait_until(cond, timeout):
    """Poll ``cond()`` every 10 ms for up to ``timeout`` [s] (a safety net, not a timing target); its last value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def reader_chunks(sent, rate_hz, t0=1000.0, burst_s=0.005, latency_s=0.001, stall=None):
    """The read chunks ``[(receive_time, bytes)]`` a reader sees of the emulator's log ``sent``.

    The frames due in each ``burst_s`` (the emulator's burst interval) make one chunk, received ``latency_s``
    after the burst's last frame was due; ``t0`` [s] is the receive time of the stream's start.
    ``stall = (at_s, length_s)``: the reader is held up for ``length_s`` from ``at_s`` on (seconds since the
    start) and then reads the backlog in one chunk, as :class:`fogcompass.hw.reader.SerialReader` drains it,
    received at the end of the stall.  Frames lost in a pause (no wire bytes) are not in any chunk.
    """
    chunks = []
    for s in sent:
        if not s.wire:
            continue
        t = (int(s.index / rate_hz // burst_s) + 1) * burst_s + latency_s
        if stall is not None and stall[0] <= t < stall[0] + stall[1]:
            t = stall[0] + stall[1] + latency_s
        t += t0
        if chunks and chunks[-1][0] == t:
            chunks[-1][1].append(s.wire)
        else:
            chunks.append((t, [s.wire]))
    return [(t, b"".join(parts)) for t, parts in chunks]


@contextlib.contextmanager
def start_when_reader_opens(em, path, delay=0.2):
    """Within the block, start the emulator as soon as a SerialReader thread on ``path`` exists (+ ``delay`` for its
    open); the watching thread ends with the block, so the emulator is never started after it (or after a close)."""
    done = threading.Event()

    def run():
        while not done.wait(0.005):
            if any(t.name == f"SerialReader({path})" for t in threading.enumerate()):
                if not done.wait(delay):
                    em.start()
                return

    watcher = threading.Thread(target=run, name=f"start-when-reader-opens({path})")
    watcher.start()
    try:
        yield
    finally:
        done.set()
        watcher.join()
