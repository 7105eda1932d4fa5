"""Shared fixtures and markers: the FMUs are built once per test run and binary; no test leaves work running.

Markers (registered in pyproject.toml; the default run runs every test, ``-m`` selects):

* ``fmu``: the test builds or runs FMUs -- given to every test that uses :func:`fmu_builds` (also through
  ``nat`` / ``py``) by :func:`pytest_collection_modifyitems`, and set by hand where a module builds its own;
* ``pty``: the test opens a pseudo-terminal (an emulator on a pty, a reader of one);
* ``slow``: the test (or the module fixture it is the first user of) takes more than about 5 s here.

A fixture decorated with :func:`needs.marks_users` passes its marks to every test that uses it.
"""

import fcntl
import os
import signal
import threading
import time
import warnings

import pytest

from fogcompass.fmu.build import BINARIES, build_fmus

#: the two builds of the one contract: the native C FMUs and the pythonfmu slaves behind the shim
BUILDS = ("native", "shim")


def _shared_root(tmp_path_factory):
    """The temporary folder every process of this run shares.

    Under pytest-xdist each worker has its own base folder (``.../pytest-N/popen-gwK``) below the run's
    (``.../pytest-N``), which the workers share; without xdist the base folder is the run's own.
    """
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@pytest.fixture(scope="session")
def fmu_builds(tmp_path_factory):
    """``fmu_builds(binary)``: a folder with all four FMUs of that binary for this host, built on first use.

    ``binary`` is one of :data:`fogcompass.fmu.build.BINARIES`.  The build happens once per test run: the
    first process (xdist worker) that asks builds it under an exclusive ``fcntl.flock`` of a lock file in
    the shared folder, and every other process waits for that lock and then finds the build complete.
    The folder is shared: tests read the FMUs in it and write nothing there.
    """
    root = _shared_root(tmp_path_factory)
    built = {}

    def get(binary: str):
        if binary not in BINARIES:
            raise ValueError(f"binary must be one of {', '.join(BINARIES)}, got {binary!r}")
        if binary not in built:
            d = root / f"fmus_{binary}"
            complete = root / f"fmus_{binary}.complete"
            with open(root / f"fmus_{binary}.lock", "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file is closed
                if not complete.exists():
                    build_fmus(d, binary=binary, platforms="host")
                    complete.write_text("", encoding="utf-8")
            built[binary] = d
        return built[binary]

    return get


@pytest.fixture(scope="session")
def scenario_out(fmu_builds, tmp_path_factory):
    """``scenario_out(name, python=False)``: a fresh output folder for a scenario run whose FMU cache (the
    runner's ``FMU_CACHE`` beside it) already holds the session's FMUs, stamped fresh
    (``fogcompass.fmu.cache.adopt_fmus``), so the run does not build them again (12 s of compiling per scenario
    module): ``fmu/`` the native build, and with ``python`` ``fmu-python/`` the Python build."""
    from fogcompass.fmu.build import FMU_NAMES
    from fogcompass.fmu.cache import adopt_fmus
    from fogcompass.scenarios.runner import FMU_CACHE

    def make(name: str, python: bool = False):
        out = tmp_path_factory.mktemp(name)
        cache = out.parent / FMU_CACHE  # where run_scenario looks for the FMUs of a run into ``out``
        if not (cache / "fmu").is_dir():
            adopt_fmus(fmu_builds("native"), cache / "fmu", FMU_NAMES, "native")
        if python and not (cache / "fmu-python").is_dir():
            adopt_fmus(fmu_builds("shim"), cache / "fmu-python", FMU_NAMES, "shim")
        return out

    return make


@pytest.fixture(scope="module")
def nat(fmu_builds):
    """The folder of the native FMUs."""
    return fmu_builds("native")


@pytest.fixture(scope="module")
def py(fmu_builds):
    """The folder of the Python build's FMUs (pythonfmu slaves behind the shim)."""
    return fmu_builds("shim")


#: the modules that take longest (--durations on 2 cores, longest first): they are started first, so that
#: the other modules fill the workers up around them instead of one long module ending the run alone
LONGEST_MODULES = ("test_scenario_turntable_36.py", "test_scenario_rapid_startup.py", "test_native_fmu.py",
                   "test_platforms.py", "test_hw_fmu.py", "test_libcosim.py", "test_faults_fmu.py")


def pytest_xdist_auto_num_workers(config):
    """``-n auto`` (the default, see pyproject.toml): one worker per CPU, plus one.

    About a sixth of the suite's time is spent waiting rather than computing -- real-time pseudo-terminal
    streams, emulator pacing, reconnect back-offs -- so one worker more than the CPUs keeps every core busy
    while a worker waits.  ``-n N`` on the command line still chooses N.
    """
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    return cpus + 1


def pytest_collection_modifyitems(config, items):
    """Mark each test with the marks of the fixtures it uses (``fmu`` for :func:`fmu_builds`, and the marks
    that :func:`needs.marks_users` put on a fixture), then order the modules: :data:`LONGEST_MODULES`, the
    other modules with a ``slow`` test, the rest.

    The order matters for pytest-xdist (``--dist loadfile --no-loadscope-reorder`` hands out whole modules in
    collection order).  Within a module the order is kept.
    """
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        names = set()
        if "fmu_builds" in info.names_closure:
            names.add("fmu")
        for name in info.names_closure:
            for fixturedef in info.name2fixturedefs.get(name, ())[-1:]:
                names.update(getattr(fixturedef.func, "test_marks", ()))
        for name in sorted(names):
            if item.get_closest_marker(name) is None:
                item.add_marker(name)
    slow_modules = {item.path.name for item in items if item.get_closest_marker("slow") is not None}

    def rank(item):
        name = item.path.name
        if name in LONGEST_MODULES:
            return LONGEST_MODULES.index(name)
        return len(LONGEST_MODULES) + (name not in slow_modules)

    items.sort(key=rank)  # stable: keeps the order within a module and among the other modules


# --- nothing left running ---------------------------------------------------------------------------------
# A thread, child process or pseudo-terminal a test leaves behind keeps working (an emulator at 1 kHz, a reader
# polling every 20 ms, a worker pool) and slows or disturbs every later test.  Each test is checked after its
# fixtures are torn down: whatever it started must have ended by then.

#: threads that libraries keep for the life of the process, idle between uses (name prefixes):
#: dask.distributed's offload executor (``distributed.utils._offload_executor``, started by a Client)
LIBRARY_THREADS = ("Dask-Offload",)
#: child processes that the standard library keeps for the life of the process (command-line parts):
#: multiprocessing's resource tracker (started by the first semaphore of a spawn/forkserver context)
LIBRARY_CHILDREN = ("multiprocessing.resource_tracker", "multiprocessing.forkserver")
#: how long a thread or child process that is ending is waited for before it counts as left running [s]
GRACE_S = 5.0


def _proc_stat(pid: int):
    """(state, ppid) of a process from /proc, or None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read().decode(errors="replace")
    except OSError:
        return None
    fields = stat[stat.rfind(")") + 2:].split()  # the command name in parentheses may contain spaces
    return fields[0], int(fields[1])


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return "?"


def _running_children() -> set:
    """Pids of the running (not exited) child processes of this process (Linux /proc; empty elsewhere)."""
    me = os.getpid()
    out = set()
    try:
        names = os.listdir("/proc")
    except OSError:
        return out
    for name in names:
        if name.isdigit():
            st = _proc_stat(int(name))
            if st is not None and st[1] == me and st[0] not in ("Z", "X"):
                out.add(int(name))
    return out


def _pty_fds() -> set:
    """``(fd, target)`` of this process's open pseudo-terminal descriptors (master /dev/ptmx, slaves /dev/pts/N)."""
    out = set()
    try:
        fds = os.listdir("/proc/self/fd")
    except OSError:
        return out
    for fd in fds:
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target == "/dev/ptmx" or target.startswith("/dev/pts/"):
            out.add((int(fd), target))
    return out


def _alive_threads() -> set:
    return {t for t in threading.enumerate() if t.is_alive() and not t.name.startswith(LIBRARY_THREADS)}


@pytest.fixture(autouse=True)
def nothing_left_running(request):
    """Fail a test that leaves a thread (daemon or not), a child process or a pseudo-terminal behind.

    Library-owned singletons (``LIBRARY_THREADS``, ``LIBRARY_CHILDREN``) are allowed.  A test that opens a
    pseudo-terminal in this process without the ``pty`` mark gets a warning.  Threads and processes
    that are ending get ``GRACE_S`` seconds; a child process still running after that is killed (by its pid)
    so that it cannot disturb the next test.
    """
    threads = _alive_threads()
    children = _running_children()
    ptys = _pty_fds()
    opened = []
    real_openpty = os.openpty

    def counting_openpty():
        opened.append(True)
        return real_openpty()

    os.openpty = counting_openpty  # pty.openpty and the emulator call it through the module
    try:
        yield
    finally:
        os.openpty = real_openpty
    if opened and request.node.get_closest_marker("pty") is None:
        warnings.warn(pytest.PytestWarning(f"{request.node.nodeid} opens a pseudo-terminal but is not marked "
                                           "pty (add @pytest.mark.pty)"))
    deadline = time.monotonic() + GRACE_S
    left_threads = []
    for t in _alive_threads() - threads:
        try:
            t.join(max(0.0, deadline - time.monotonic()))
        except RuntimeError:  # a thread started outside Python cannot be joined
            pass
        if t.is_alive():
            left_threads.append(t)
    new_children = _running_children() - children
    while new_children and time.monotonic() < deadline:
        time.sleep(0.05)
        new_children = _running_children() - children
    left_children = {pid: _cmdline(pid) for pid in new_children}
    left_children = {pid: cmd for pid, cmd in left_children.items() if not any(s in cmd for s in LIBRARY_CHILDREN)}
    left_ptys = sorted(_pty_fds() - ptys)
    if not (left_threads or left_children or left_ptys):
        return
    lines = [f"thread {t.name!r} ({'daemon' if t.daemon else 'non-daemon'}) is still running" for t in left_threads]
    for pid, cmd in sorted(left_children.items()):
        lines.append(f"child process {pid} ({cmd[:200]}) is still running; killed now")
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    lines += [f"pseudo-terminal fd {fd} -> {target} is still open" for fd, target in left_ptys]
    pytest.fail("the test left work running after it ended (stop, join and close what it starts, in a finally "
                "or a fixture that cleans up):\n  " + "\n  ".join(lines), pytrace=False)
