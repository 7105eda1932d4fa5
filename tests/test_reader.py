"""SerialReader through real pseudo-terminals, loop:// and socket:// on 127.0.0.1: frames, overruns, status, reconnect.

No assertion times the machine: waits are safety nets (``WAIT_S``) that end as soon as their condition holds, and
the only durations checked are lower bounds that no load can break (a port is not called silent before its timeout).
"""

import socket
import threading
import time

import pytest
import serial

from fogcompass.hw import HardwareError, PortError
from fogcompass.hw.emulator import Emulator
from fogcompass.hw.profiles import load_profile
from fogcompass.hw.reader import PortStatus, SerialReader, receive_clock, split_port_url
from streams import wait_until

KVH = load_profile("kvh1750-a")
#: the port is open: CONNECTED, or SILENT when no byte came for longer than the timeout (the test thread was held up)
OPEN = (PortStatus.CONNECTED, PortStatus.SILENT)
#: safety net of every wait on a live port [s] (ends as soon as the condition holds)
WAIT_S = 30.0


@pytest.mark.pty
def test_pty_frames_arrive_and_counts_match_what_was_sent():
    with Emulator(KVH, noise_profile="imu500", seed=1, log_frames=True, write_timeout_s=WAIT_S) as em:
        path = em.port_name
        with SerialReader(path, "kvh1750-a") as reader:
            assert reader.wait_status(OPEN, WAIT_S)
            assert reader.baud == 921600 and reader.timeout == KVH.timeout_s
            start = receive_clock()
            em.start(max_frames=1500)
            frames = reader.wait_frames(1500, timeout=WAIT_S)
            assert em.wait(WAIT_S)
            assert wait_until(lambda: reader.stats.bytes_read >= em.counters.bytes_written, WAIT_S)
            st = reader.stats
    assert len(frames) == 1500 == em.counters.frames_generated
    assert [f.raw for _, f in frames] == [s.frame for s in em.sent]
    assert st.bytes_read == em.counters.bytes_written == 1500 * 36
    assert (st.frames, st.checksum_failures, st.bytes_skipped, st.frames_dropped, st.overruns, st.queued) == (
        1500, 0, 0, 0, 0, 0)
    assert st.status is PortStatus.CLOSED or st.status is PortStatus.CONNECTED
    times = [t for t, _ in frames]
    # real time: frame k is not received before k / 1000 s after the start (the receive clock resolves ~0.2 us)
    assert times == sorted(times) and all(t - start >= k / 1000.0 - 1e-6 for k, t in enumerate(times))
    assert st.cpu_time_s > 0.0  # the reader thread's own CPU time is measured (its size: benchmarks/bench_emulator.py)


def test_loop_url_object_is_read_like_a_port():
    """A pyserial loop:// object: the emulator writes into it, the reader reads it back."""
    port = serial.serial_for_url("loop://", timeout=0.05)
    em = Emulator(KVH, noise_profile="ideal", port=port, log_frames=True)
    try:
        with SerialReader(port, KVH) as reader:
            assert reader.wait_status(OPEN, WAIT_S)
            em.start(max_frames=200)
            frames = reader.wait_frames(200, timeout=WAIT_S)
    finally:
        em.stop()
    assert [f.raw for _, f in frames] == [s.frame for s in em.sent]
    assert port.is_open  # an object passed in stays open: the caller owns it
    port.close()


def test_url_query_parameters_are_the_readers_and_the_rest_goes_to_pyserial():
    assert split_port_url("/dev/ttyUSB0?baud=115200&timeout=0.25") == ("/dev/ttyUSB0", 115200, 0.25)
    assert split_port_url("loop://?logging=debug&baud=9600") == ("loop://?logging=debug", 9600, None)
    assert split_port_url("socket://127.0.0.1:7") == ("socket://127.0.0.1:7", None, None)
    r = SerialReader("loop://?baud=57600&timeout=0.3", KVH)
    assert (r.baud, r.timeout) == (57600, 0.3)
    r = SerialReader("loop://?baud=57600", KVH, baud=19200, timeout=2.0)  # arguments win
    assert (r.baud, r.timeout) == (19200, 2.0)
    with pytest.raises(PortError, match=r"port 'loop://\?baud=fast': baud = 'fast' must be a positive integer"):
        SerialReader("loop://?baud=fast", KVH)
    with pytest.raises(PortError, match="timeout = '-1' must be a number > 0"):
        SerialReader("loop://?timeout=-1", KVH)
    with pytest.raises(ValueError, match="queue_frames = 0 must be >= 1"):
        SerialReader("loop://", KVH, queue_frames=0)
    assert issubclass(PortError, HardwareError)


@pytest.mark.pty
def test_overrun_is_counted_when_the_queue_is_tiny():
    with Emulator(KVH, noise_profile="ideal", write_timeout_s=WAIT_S) as em:
        with SerialReader(em.port_name, KVH, queue_frames=10) as reader:
            assert reader.wait_status(OPEN, WAIT_S)
            em.start(max_frames=500)
            assert em.wait(WAIT_S)
            assert wait_until(lambda: reader.stats.frames == 500, WAIT_S)
            st = reader.stats
            frames = reader.frames()
    assert (st.frames, st.queued, st.overruns) == (500, 10, 490)
    assert [f.sequence for _, f in frames] == list(range(10))  # the first 10 were kept, later ones counted


@pytest.mark.pty
def test_silent_port_reports_silent_after_the_timeout_and_recovers():
    with Emulator(KVH, noise_profile="ideal") as em:
        t0 = time.monotonic()  # before the reader opens the port: SILENT cannot come earlier than t0 + timeout
        with SerialReader(em.port_name, KVH, timeout=0.2) as reader:
            assert reader.wait_status(OPEN, WAIT_S)
            assert reader.wait_status(PortStatus.SILENT, WAIT_S)
            assert time.monotonic() - t0 >= 0.2
            assert "no data from" in reader.stats.last_error and "0.2 s" in reader.stats.last_error
            em.start(max_frames=100)
            assert reader.wait_status(PortStatus.CONNECTED, WAIT_S)
            assert len(reader.wait_frames(100, timeout=WAIT_S)) == 100


@pytest.mark.pty
def test_closing_the_pty_master_reports_disconnected():
    em = Emulator(KVH, noise_profile="ideal")
    path = em.open()
    try:
        with SerialReader(path, KVH, min_backoff_s=0.05, max_backoff_s=0.2) as reader:
            assert reader.wait_status(OPEN, WAIT_S)
            em.start()
            assert len(reader.wait_frames(50, timeout=WAIT_S)) == 50
            em.close()  # unplugged: the pty disappears
            assert reader.wait_status(PortStatus.DISCONNECTED, WAIT_S)
            err = reader.stats.last_error
            assert path in err and ("read from" in err or "cannot open" in err)
            time.sleep(0.3)  # it keeps retrying, bounded by the backoff, and stays DISCONNECTED
            assert reader.status is PortStatus.DISCONNECTED
    finally:
        em.close()
    # close() joined the thread (it raises HardwareError if the thread does not end within its timeout)
    assert reader.status is PortStatus.CLOSED
    assert not any(t.name == f"SerialReader({path})" for t in threading.enumerate())


def test_a_missing_device_without_reconnect_stays_disconnected():
    with SerialReader("/dev/does-not-exist-fogcompass", KVH, reconnect=False) as reader:
        assert reader.wait_status(PortStatus.DISCONNECTED, WAIT_S)
        assert "cannot open /dev/does-not-exist-fogcompass" in reader.stats.last_error
        assert reader.wait_frames(1, timeout=0.1) == []


#: the test server's pause between accepting a connection and its first frame [s]
START_DELAY_S = 0.3


class _Server:
    """A TCP server on 127.0.0.1 that streams an emulator to whoever connects (:meth:`stop` ends all of it)."""

    def __init__(self, port=0):
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", port))
        self.sock.listen(1)
        self.port = self.sock.getsockname()[1]
        self.conn = None
        self.em = None
        self._lock = threading.Lock()
        self._stopped = False
        self._thread = threading.Thread(target=self._serve, name=f"_Server({self.port})")
        self._thread.start()

    def _serve(self):
        try:
            conn, _ = self.sock.accept()
        except OSError:
            return

        class _Out:
            def write(self_, data):
                conn.sendall(data)
                return len(data)

        # pyserial's socket:// open() empties the input buffer right after connecting, so bytes sent at once could
        # be discarded there (under load, frame 0 was): like a device that starts streaming when it is asked to,
        # wait a moment after the connection before the first frame
        time.sleep(START_DELAY_S)
        with self._lock:  # stop() either sees the emulator or prevents it from starting
            self.conn = conn
            if self._stopped:
                return
            self.em = Emulator(KVH, noise_profile="ideal", port=_Out())
            self.em.start()

    def stop(self):
        with self._lock:
            self._stopped = True
            if self.em is not None:
                self.em.stop()
        for s in (self.conn, self.sock):
            if s is not None:
                try:
                    s.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                s.close()
        self._thread.join(WAIT_S)


def test_socket_server_stopped_and_restarted_reconnects():
    server = _Server()
    url = f"socket://127.0.0.1:{server.port}"
    try:
        with SerialReader(url, KVH, min_backoff_s=0.05, max_backoff_s=0.2) as reader:
            assert len(reader.wait_frames(200, timeout=WAIT_S)) == 200
            assert reader.status is PortStatus.CONNECTED and reader.stats.reconnects == 0
            server.stop()  # the device goes away
            assert reader.wait_status(PortStatus.DISCONNECTED, WAIT_S)
            assert url in reader.stats.last_error
            time.sleep(0.3)  # refused while nobody listens: still DISCONNECTED
            assert reader.status is PortStatus.DISCONNECTED
            reader.frames()
            server = _Server(server.port)  # it comes back on the same port
            assert reader.wait_status(PortStatus.CONNECTED, WAIT_S)
            frames = reader.wait_frames(200, timeout=WAIT_S)
            assert len(frames) == 200 and reader.stats.reconnects == 1
            assert frames[0][1].sequence == 0  # a fresh stream from the restarted device
    finally:
        server.stop()
