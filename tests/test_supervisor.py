"""``fogcompass cosim`` supervises the process its FMUs run in (issue 23, items 12, 13 and 16): an FMU that crashes
is reported by component, call and step with exit 1; Ctrl-C or SIGTERM during an FMU call that does not return ends
the command promptly (exit 130 / 143) with an existing output intact; temporary folders never outlive the command.
The misbehaving FMU is the FogImu's model description with a binary built from tests/native/bad_fmu.c."""

import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from fogcompass.calltrace import CallTrace, create_trace, read_trace
from needs import require_tool
from supervised import wait_for_call

HERE = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def bad_fmu(nat, tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    require_tool("cc", cc is not None, "no C compiler to build the misbehaving FMU")
    if not sys.platform.startswith("linux"):
        pytest.skip("the misbehaving FMU is built for linux64 only")
    d = tmp_path_factory.mktemp("bad")
    so = d / "FogImu.so"
    subprocess.run([cc, "-shared", "-fPIC", "-O0", "-o", str(so), str(HERE / "native" / "bad_fmu.c")], check=True)
    fmu = d / "Bad.fmu"
    with zipfile.ZipFile(nat / "FogImu.fmu") as src, zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            if item.filename.startswith("binaries/"):
                continue
            dst.writestr(item, src.read(item.filename))
        dst.write(so, "binaries/linux64/FogImu.so")
    return fmu


def _cosim(bad_fmu, tmp_path, mode, *extra, stop=10):
    system = tmp_path / "sys.txt"
    system.write_text(f"fmu imu {bad_fmu}\nrecord imu.gyro_x_deg_h\nstep 1\nstop {stop}\n", encoding="utf-8")
    tmp = tmp_path / "tmp"
    tmp.mkdir(exist_ok=True)
    env = dict(os.environ, BAD_FMU_MODE=mode, TMPDIR=str(tmp))
    return tmp, subprocess.Popen([sys.executable, "-m", "fogcompass", "cosim", str(system), *extra],
                                 stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def test_the_misbehaving_fmu_behaves_when_told_to(bad_fmu, tmp_path):
    tmp, proc = _cosim(bad_fmu, tmp_path, "none", "-o", str(tmp_path / "o.csv"))
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert (tmp_path / "o.csv").read_text().count("\n") == 12  # the header and t = 0 .. 10 s
    assert list(tmp.iterdir()) == []


@pytest.mark.parametrize("mode, where", [
    ("instantiate", "in fmi2Instantiate of component 'imu'"),
    ("step", "in fmi2DoStep of component 'imu' (step 3, t = 2 s)"),
])
def test_a_crashing_fmu_is_named_and_leaves_no_temporary_files(bad_fmu, tmp_path, mode, where):
    out_csv = tmp_path / "o.csv"
    out_csv.write_text("earlier results\n", encoding="utf-8")
    tmp, proc = _cosim(bad_fmu, tmp_path, mode, "-o", str(out_csv))
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert f"an FMU crashed the co-simulation (SIGSEGV) {where}; nothing written" in err
    assert out_csv.read_text() == "earlier results\n"
    assert list(tmp.iterdir()) == []  # the unpacked FMU and the trace are gone


@pytest.mark.parametrize("sig, status, word", [(signal.SIGINT, 130, "interrupted"),
                                               (signal.SIGTERM, 143, "terminated (SIGTERM)")])
def test_a_signal_ends_a_run_held_inside_an_fmu_call(bad_fmu, tmp_path, sig, status, word):
    """The FMU's second step spins for 60 s and returns only then: the command ends anyway, after the grace time."""
    out_csv = tmp_path / "o.csv"
    out_csv.write_text("earlier results\n", encoding="utf-8")
    tmp, proc = _cosim(bad_fmu, tmp_path, "hang", "-o", str(out_csv), stop=5)
    assert wait_for_call(tmp, "fmi2DoStep", 1), "the run never reached its second step"  # now spinning in it
    t0 = time.monotonic()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=50)  # well inside the 60 s the call would take
    latency = time.monotonic() - t0
    print(f"signal to exit: {latency:.2f} s")
    assert proc.returncode == status, err
    assert f"{word}: the run was stopped in fmi2DoStep of component 'imu' (step 2, t = 1 s)" in err
    assert out_csv.read_text() == "earlier results\n"
    assert not list(tmp_path.glob(".o.csv.*.part"))
    assert list(tmp.iterdir()) == []


def test_the_trace_records_the_last_call(tmp_path):
    path = tmp_path / "trace"
    create_trace(path)
    assert read_trace(path) is None
    tr = CallTrace(path)
    tr.call("platform", "fmi2Instantiate")
    tr.call("imu" * 40, "fmi2DoStep", 41, 41.0)
    tr.close()
    got = read_trace(path)
    assert got == {"component": ("imu" * 40)[:64], "call": "fmi2DoStep", "step": 41, "t": 41.0}
    (tmp_path / "junk").write_bytes(b"x" * 200)
    assert read_trace(tmp_path / "junk") is None
    assert read_trace(tmp_path / "missing") is None


def test_a_signal_while_the_child_starts_up_ends_the_run_without_a_traceback(bad_fmu, tmp_path):
    """Ctrl-C as soon as the supervisor has started its child (which is then still importing, or just past it):
    exit 130 and one line, never the KeyboardInterrupt traceback of an interrupted import."""
    tmp, proc = _cosim(bad_fmu, tmp_path, "hang", stop=5)
    deadline = time.monotonic() + 60
    while not list(tmp.glob("fogcompass_run_*/trace")) and time.monotonic() < deadline:
        time.sleep(0.005)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and err.count("\n") == 1, err
    assert "fogcompass cosim: interrupted: the run was stopped " in err
    assert list(tmp.iterdir()) == []
