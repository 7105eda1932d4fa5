"""Waiting for a supervised ``fogcompass cosim`` run (fogcompass.supervisor) to reach an FMU call: what the child
reaches when depends on the machine's load, so a test that signals it waits for the call instead of sleeping."""

import time

from fogcompass.calltrace import read_trace


def wait_for_call(tmp, call, step, timeout=120.0):
    """Poll the supervised run's trace (in its private folder under ``tmp``) until the child is in ``call`` of
    ``step`` (0-based): what the child reaches when depends on the machine's load, so the test waits for it."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for trace in tmp.glob("fogcompass_run_*/trace"):
            got = read_trace(trace)
            if got is not None and got["call"] == call and got["step"] >= step:
                return True
        time.sleep(0.05)
    return False
